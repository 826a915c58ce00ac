"""crm_agent.episode_resets: the episode's reset calls, retried, without ROS (fake clients)."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest

from crm_agent.episode_resets import (LockstepResets, RealtimeResets, ResetClients,
                                      robot_topic, trigger_problem)
from crm_agent.lockstep import Phase, RobotLockstep
from crm_agent.realtime import Phase as RealtimePhase
from crm_agent.realtime import RealtimeAgent
from crm_agent.reset_gate import ResetGate


class Future:
    def __init__(self) -> None:
        self.callbacks, self.outcome = [], None

    def add_done_callback(self, callback) -> None:
        self.callbacks.append(callback)

    def result(self):
        if isinstance(self.outcome, Exception):
            raise self.outcome
        return self.outcome

    def finish(self, outcome) -> None:
        self.outcome = outcome
        for callback in self.callbacks:
            callback(self)


class Client:
    """A Trigger client whose calls the test answers, in any order."""

    def __init__(self, ready: bool = True) -> None:
        self.ready, self.calls = ready, []

    def service_is_ready(self) -> bool:
        return self.ready

    def call_async(self, request) -> Future:
        self.calls.append(Future())
        return self.calls[-1]


def ok(message: str = '') -> SimpleNamespace:
    return SimpleNamespace(success=True, message=message)


def episode(n: int) -> SimpleNamespace:
    return ok(json.dumps({'episode': n}))


class Lockstep:
    def __init__(self, names=('robot1',), grace_s=1.0, drain_s=4.0) -> None:
        self.now = 100.0
        self.robots = {n: RobotLockstep(n) for n in names}
        self.dfa = {n: Client() for n in names}
        self.sim = {n: Client() for n in names}
        self.gate = ResetGate(grace_s, drain_s)
        self.progress_at, self.warnings, self.done = {}, [], []
        self.resets = LockstepResets(self.robots, self.gate,
                                     ResetClients(self.dfa, self.sim, object),
                                     self.progress_at, self.warnings.append, self.done.append,
                                     clock=lambda: self.now)


def test_lockstep_reset_is_dfa_reset_then_the_simulator_then_running():
    t = Lockstep()
    t.resets.start('robot1', greedy=True)
    robot = t.robots['robot1']
    assert robot.phase == Phase.RESETTING_MONITOR and robot.greedy
    assert t.progress_at['robot1'] == 100.0 and not t.sim['robot1'].calls
    t.dfa['robot1'].calls[0].finish(episode(7))
    assert robot.phase == Phase.RESETTING_SIM and robot.monitor_episode == 7
    t.sim['robot1'].calls[0].finish(ok())
    assert robot.phase == Phase.RUNNING and t.done == ['robot1'] and not t.warnings


def test_lockstep_retries_an_unusable_monitor_answer_and_a_failed_simulator_reset():
    t = Lockstep()
    t.resets.start('robot1', greedy=False)
    t.dfa['robot1'].calls[0].finish(ok('not json'))
    assert 'robot1/dfa/reset: unusable response' in t.warnings[0]
    assert len(t.dfa['robot1'].calls) == 2                        # sent again at once
    t.dfa['robot1'].calls[1].finish(episode(3))
    t.sim['robot1'].calls[0].finish(RuntimeError('simulator gone'))
    assert "robot1/reset failed (simulator gone); retrying" == t.warnings[1]
    assert len(t.dfa['robot1'].calls) == 3 and t.robots['robot1'].reset_generation == 3
    t.dfa['robot1'].calls[2].finish(episode(4))
    t.sim['robot1'].calls[1].finish(ok())
    assert t.robots['robot1'].phase == Phase.RUNNING and t.done == ['robot1']


def test_lockstep_ignores_the_answers_to_a_superseded_reset():
    t = Lockstep()
    t.resets.start('robot1', greedy=False)
    t.resets.start('robot1', greedy=False)                        # a peer restarted
    t.dfa['robot1'].calls[0].finish(episode(1))                   # the old reset's answer
    assert t.robots['robot1'].phase == Phase.RESETTING_MONITOR and not t.sim['robot1'].calls
    t.dfa['robot1'].calls[1].finish(episode(2))
    t.resets.start('robot1', greedy=False)                        # again, before the sim
    t.sim['robot1'].calls[0].finish(ok())
    assert t.robots['robot1'].phase == Phase.RESETTING_MONITOR and t.done == []


def test_lockstep_waits_for_services_and_a_returned_peers_grace():
    t = Lockstep(names=('a', 'b'))
    t.sim['a'].ready = False
    t.gate.peer_returned('b', t.now)
    t.resets.start('a', greedy=False)
    t.resets.start('b', greedy=False)
    assert not t.dfa['a'].calls and not t.dfa['b'].calls and t.gate.waiting == {'a', 'b'}
    t.sim['a'].ready = True
    t.now += 0.5
    t.resets.poll(t.now)
    assert len(t.dfa['a'].calls) == 1 and not t.dfa['b'].calls   # b's grace not over
    t.now += 0.6
    t.resets.poll(t.now)
    assert len(t.dfa['b'].calls) == 1 and t.gate.waiting == set()


def test_lockstep_after_a_step_timeout_the_simulator_reset_waits_for_the_drain():
    t = Lockstep(drain_s=4.0)
    t.gate.step_timed_out('robot1')
    t.resets.start('robot1', greedy=False)
    t.dfa['robot1'].calls[0].finish(episode(5))
    assert not t.sim['robot1'].calls and t.progress_at['robot1'] == 104.0
    t.resets.poll(103.9)
    assert not t.sim['robot1'].calls
    t.resets.poll(104.0)
    assert len(t.sim['robot1'].calls) == 1 and t.robots['robot1'].monitor_episode == 5


class Realtime:
    def __init__(self, robot_can_reset: bool = True) -> None:
        self.agent = RealtimeAgent(['r'], policy=lambda obs, u, greedy: [0] * len(u),
                                   episodes=3, max_episode_steps=10, initial_state=0,
                                   accepting=(2,), failure=())
        self.dfa, self.robot = {'r': Client()}, {'r': Client(ready=robot_can_reset)}
        self.warnings = []
        self.resets = RealtimeResets(self.agent, ResetClients(self.dfa, self.robot, object),
                                     self.warnings.append)


def test_realtime_begin_resets_the_monitor_then_moves_the_robot():
    t = Realtime()
    t.resets.begin('r', 'auto')
    assert t.agent.robots['r'].phase == RealtimePhase.RESETTING and not t.robot['r'].calls
    t.dfa['r'].calls[0].finish(episode(9))
    assert t.agent.robots['r'].monitor_episode == 9 and len(t.robot['r'].calls) == 1
    t.robot['r'].calls[0].finish(ok())
    assert t.agent.robots['r'].phase == RealtimePhase.RUNNING and not t.warnings


@pytest.mark.parametrize('episode_reset, robot_can_reset', [('continue', True),
                                                            ('auto', False)])
def test_realtime_a_robot_that_does_not_move_starts_where_it_stands(episode_reset,
                                                                    robot_can_reset):
    t = Realtime(robot_can_reset)
    t.resets.begin('r', episode_reset)
    t.dfa['r'].calls[0].finish(ok('{}'))                          # no episode number: fine
    assert not t.robot['r'].calls and t.agent.robots['r'].phase == RealtimePhase.RUNNING
    assert t.agent.robots['r'].monitor_episode is None


def test_realtime_retries_from_the_monitor_after_any_failure():
    t = Realtime()
    t.resets.start('r', move=True)
    t.dfa['r'].calls[0].finish(SimpleNamespace(success=False, message='busy'))
    assert t.warnings == ["r/dfa/reset failed (success false: 'busy'); retrying"]
    t.dfa['r'].calls[1].finish(episode(1))
    t.robot['r'].calls[0].finish(None)
    assert t.warnings[1] == 'r/reset failed (no response); retrying'
    assert len(t.dfa['r'].calls) == 3                             # again from dfa/reset


def test_trigger_problem_and_topics():
    future = Future()
    future.finish(ValueError('x'))
    assert trigger_problem(future) == "ValueError('x')"
    future.finish(ok())
    assert trigger_problem(future) is None
    assert robot_topic('', 'reset') == 'reset' and robot_topic('/robot2/', 'dfa/reset') == (
        'robot2/dfa/reset')
