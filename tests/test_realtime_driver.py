"""crm_agent.realtime_driver: agent_node's real-time control ticks, episode ends and resume,
without ROS (a greedy RealtimeAgent, Trigger clients that answer at once, a recording port)."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np

from crm_agent.agent_options import AgentOptions
from crm_agent.episode_resets import RealtimeResets, ResetClients
from crm_agent.lockstep import Odometry
from crm_agent.realtime import Phase, RealtimeAgent
from crm_agent.realtime_driver import DriverPort, RealtimeDriver, not_holding
from crm_agent.realtime_learning import TickClock

# 'blue, green': 0 start, 1 blue seen, 2 goal (accepting), 3 failure
ACCEPTING, FAILURE = [2], [3]


class Done:
    """A future that is already answered."""

    def __init__(self, response) -> None:
        self.response = response

    def add_done_callback(self, callback) -> None:
        callback(self)

    def result(self):
        return self.response


class Answering:
    """A Trigger client that answers every call at once (the monitor numbers its episodes)."""

    def __init__(self, ready: bool = True) -> None:
        self.ready, self.calls = ready, 0

    def service_is_ready(self) -> bool:
        return self.ready

    def call_async(self, request) -> Done:
        self.calls += 1
        return Done(SimpleNamespace(success=True, message=json.dumps({'episode': self.calls})))


class Run:
    def __init__(self, robots=('a',), episodes=2, episode_reset='auto', policy=None,
                 robot_can_reset=True) -> None:
        self.o = AgentOptions(mode='eval', robots=list(robots), lockstep=False,
                              episodes=episodes, episode_reset=episode_reset, odom_timeout=0.5)
        # the policy: FORWARD (1) in state 0, LEFT (0) elsewhere
        self.agent = RealtimeAgent(robots, policy or (lambda features, u: 1 if u == 0 else 0),
                                   episodes, 10, initial_state=0, accepting=ACCEPTING,
                                   failure=FAILURE)
        self.dfa = {n: Answering() for n in robots}
        self.robot = {n: Answering(robot_can_reset) for n in robots}
        self.warnings, self.errors, self.infos, self.sent, self.rows = [], [], [], [], []
        resets = RealtimeResets(self.agent, ResetClients(self.dfa, self.robot, object),
                                self.warnings.append)
        outputs = SimpleNamespace(
            learner=SimpleNamespace(env_steps=7, updates=3, epsilon=0.5),
            report=SimpleNamespace(elapsed=1.25), episode_over=self.rows.append)
        port = DriverPort(lambda n, action, v: self.sent.append((n, action, v)),
                          lambda n: self.sent.append((n, 'stop')), self.warn, self.infos.append,
                          lambda n: self.robot[n].ready, lambda n: f'{n}/resume_episode')
        self.clock = TickClock(0.1)
        self.driver = RealtimeDriver(self.o, self.agent, outputs, resets, self.clock, port)

    def warn(self, text: str, error: bool = False) -> None:
        (self.errors if error else self.warnings).append(text)

    def odometry(self, name: str, stamp: int, now: float, v: float = 0.2) -> None:
        self.agent.on_odometry(name, Odometry(np.zeros(6, np.float32), v, stamp), now)


def test_a_tick_drives_the_robots_with_fresh_odometry_and_stops_the_others():
    t = Run(robots=('a', 'b'))
    assert t.driver.begin({'a': 0, 'b': 0}) is False
    assert t.dfa['a'].calls == t.robot['a'].calls == 1          # monitor, then the robot
    assert t.agent.robots['a'].phase == Phase.RUNNING
    t.odometry('a', 1, now=0.0, v=0.3)
    assert t.driver.tick(0.1) is False
    assert t.sent == [('a', 1, 0.3), ('b', 'stop')]
    assert t.warnings == ["robot 'b': no fresh odometry (or DFA state): holding still"]
    assert t.clock.ticks == 1 and not t.errors


def test_an_episode_end_is_reported_and_the_next_episode_reset_until_the_budget_is_spent():
    t = Run(episodes=2)
    t.driver.begin({'a': 0})
    t.odometry('a', 1, now=0.0)
    t.driver.tick(0.1)
    t.agent.on_dfa_state('a', 2)                                # the goal
    assert t.driver.tick(0.2) is False
    assert t.sent[-1] == ('a', 'stop')
    row = t.rows[0]
    assert (row['episode'], row['robot'], row['length'], row['success'], row['greedy']) == (
        1, 'a', 1, True, True)
    assert (row['env_steps'], row['updates'], row['epsilon'], row['wall_s']) == (7, 3, 0.0, 1.25)
    assert np.isnan(row['return'])                              # greedy driving has none
    assert t.dfa['a'].calls == t.robot['a'].calls == 2          # the next episode began
    t.odometry('a', 2, now=0.2)
    t.agent.on_dfa_state('a', 3)                                # failure ends the last one
    assert t.driver.tick(0.3) is True
    assert [r['success'] for r in t.rows] == [True, False] and t.dfa['a'].calls == 2


def test_continue_keeps_the_robot_where_it_stands():
    t = Run(episode_reset='continue')
    t.driver.begin({'a': 0})
    t.agent.on_dfa_state('a', 2)                                # at the goal
    t.odometry('a', 1, now=0.0)
    t.driver.tick(0.1)
    assert t.dfa['a'].calls == 2 and t.robot['a'].calls == 0


def test_hold_waits_for_resume_and_resume_answers_whether_it_started():
    t = Run(episode_reset='hold')
    t.driver.begin({'a': 0})
    t.agent.on_dfa_state('a', 2)                                # at the goal
    t.odometry('a', 1, now=0.0)
    assert t.driver.resume('a') == (False, not_holding('a'))    # not between episodes yet
    t.driver.tick(0.1)
    assert t.infos == ["robot 'a': episode over; holding still until a/resume_episode is "
                       "called (std_srvs/Trigger)"]
    assert t.agent.robots['a'].phase == Phase.HOLDING and t.dfa['a'].calls == 1
    assert t.driver.resume('a') == (True, "robot 'a': next episode started")
    assert t.dfa['a'].calls == 2 and t.robot['a'].calls == 0   # not moved: where it was put
    assert t.agent.robots['a'].phase == Phase.RUNNING


def test_a_robot_whose_tick_fails_holds_still_and_the_others_go_on():
    def policy(features, u):
        raise RuntimeError('no policy')

    t = Run(robots=('a', 'b'), policy=policy)
    t.driver.begin({'a': 0, 'b': 0})
    t.odometry('a', 1, now=0.0)
    t.driver.tick(0.1)
    assert t.errors == ["robot 'a': control failed (RuntimeError('no policy'))"]
    assert t.sent == [('a', 'stop'), ('b', 'stop')]
