"""crm_agent.lockstep_driver: agent_node's lockstep rounds, episode starts, watchdog and
episodes cut by a returned peer, without ROS (a real learner, Trigger clients the test answers
at once or holds, a recording port, a clock the test moves)."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import torch

from crm_agent.agent_options import AgentOptions
from crm_agent.dqn import DQNConfig
from crm_agent.episode_resets import ResetClients
from crm_agent.learner import Learner
from crm_agent.lockstep import LockstepAgent, Odometry, Phase
from crm_agent.lockstep_driver import LockstepDriver, LockstepPort
from crm_agent.reset_gate import ResetGate
from sapientino_contract.dfa_step import DfaStep
from sapientino_contract.features import OBS_DIM

torch.set_num_threads(1)

N_STATES = 3


class Done:
    """A future that is already answered."""

    def __init__(self, response) -> None:
        self.response = response

    def add_done_callback(self, callback) -> None:
        callback(self)

    def result(self):
        return self.response


class Answering:
    """A Trigger client that answers every call at once (a monitor numbers its episodes)."""

    def __init__(self) -> None:
        self.calls = 0

    def service_is_ready(self) -> bool:
        return True

    def call_async(self, request) -> Done:
        self.calls += 1
        return Done(SimpleNamespace(success=True, message=json.dumps({'episode': self.calls})))


def record(episode: int, step: int, terminal: bool = False) -> DfaStep:
    table = np.array([[u_bar, -0.01, 0.0, 0.0] for u_bar in range(N_STATES)])
    table[2] = [2, 0.0, 1.0, 1.0]
    return DfaStep(episode, step, 0, 0, -0.01, terminal, False, table)


class Run:
    def __init__(self, robots=('a', 'b'), episodes=3, max_episode_steps=1000, train=True,
                 step_timeout=10.0) -> None:
        self.o = AgentOptions(robots=list(robots), episodes=episodes, step_timeout=step_timeout,
                              mode='train' if train else 'eval')
        learner = Learner(OBS_DIM, N_STATES, DQNConfig(hidden=8, learning_starts=10_000), seed=0)
        self.agent = LockstepAgent(learner, np.array([0, 1]), use_crm=True,
                                   max_episode_steps=max_episode_steps, train=train,
                                   episodes=episodes)
        self.dfa = {n: Answering() for n in robots}
        self.sim = {n: Answering() for n in robots}
        self.now = 100.0
        self.sent, self.rows, self.warnings, self.errors = [], [], [], []
        outputs = SimpleNamespace(report=SimpleNamespace(elapsed=1.23456),
                                  episode_over=self.rows.append)
        port = LockstepPort(lambda n, action, v: self.sent.append((n, action, v)), self.warn,
                            self.warnings.append)
        self.driver = LockstepDriver(self.o, self.agent, outputs,
                                     ResetClients(self.dfa, self.sim, object), port,
                                     ResetGate(1.0, 4.0), lambda: self.now)

    def warn(self, text: str, error: bool = False) -> None:
        (self.errors if error else self.warnings).append(text)

    def step(self, name: str, k: int, terminal: bool = False) -> None:
        """Odometry #k and record #k of robot ``name``'s current monitor episode."""
        self.driver.on_odometry(name, Odometry(np.full(OBS_DIM, 0.01 * k, np.float32), 0.1))
        self.driver.on_record(name, record(self.dfa[name].calls, k, terminal))


def test_begin_resets_every_robot_and_a_round_waits_for_all_of_them():
    t = Run()
    t.driver.begin()
    assert all(r.phase is Phase.RUNNING for r in t.driver.robots.values())
    assert [c.calls for c in (*t.dfa.values(), *t.sim.values())] == [1, 1, 1, 1]
    t.step('a', 0)
    assert t.sent == []                                   # b's step 0 is not in yet
    assert 'other robots' in t.driver.robots['a'].waiting_for
    t.step('b', 0)
    assert [(n, v) for n, _, v in t.sent] == [('a', 0.1), ('b', 0.1)]
    features, u, greedy = t.driver.acted_from('a')
    assert np.allclose(features, 0.0) and u == 0 and greedy is False


def test_an_episode_over_is_reported_and_the_next_begun_until_none_is_left():
    t = Run(robots=('a',), episodes=2, max_episode_steps=1)
    t.driver.begin()
    t.step('a', 0)
    t.step('a', 1)                                       # the time limit: episode over
    assert len(t.rows) == 1 and t.rows[0]['wall_s'] == 1.235 and t.rows[0]['episode'] == 1
    assert t.dfa['a'].calls == 2 and not t.driver.done   # the second episode was begun
    t.step('a', 0)
    t.step('a', 1)
    assert [r['episode'] for r in t.rows] == [1, 2]
    assert t.driver.robots['a'].phase is Phase.IDLE and t.driver.done
    assert t.dfa['a'].calls == 2                         # nothing more started


def test_the_watchdog_restarts_a_stuck_episode_and_drains_before_the_simulator_reset():
    t = Run(robots=('a', 'b'), step_timeout=10.0)
    t.driver.begin()
    t.step('a', 0)                  # a holds its step 0; b never sends one
    t.now += 5.0
    t.driver.check_progress(t.now)
    assert t.driver.aborted == 0
    t.now += 6.0
    t.driver.check_progress(t.now)
    assert t.driver.aborted == 1 and 'nothing for 10 s' in t.warnings[-1]
    assert t.dfa['b'].calls == 2 and t.sim['b'].calls == 1   # the simulator reset waits
    # a held its step (no timeout); its round no longer waits for the restarted b
    assert [n for n, _, _ in t.sent] == ['a'] and t.dfa['a'].calls == 1
    t.step('a', 1)                  # a resetting robot holds no round up
    assert [n for n, _, _ in t.sent] == ['a', 'a']
    t.now += 4.0
    t.driver.check_progress(t.now)
    assert t.sim['b'].calls == 2 and t.driver.robots['b'].phase is Phase.RUNNING
    assert t.driver.aborted == 1
    t.step('b', 0)                  # b runs again: the robots go on together
    assert len(t.sent) == 2
    t.step('a', 2)
    assert [n for n, _, _ in t.sent] == ['a', 'a', 'a', 'b']


def test_an_episode_a_returned_peer_cut_is_begun_again_after_the_grace():
    t = Run(robots=('a', 'b'))
    t.driver.begin()
    t.step('a', 0)
    t.driver.peer_returned('b', 'b/dfa/description', 'monitor')
    assert t.agent.peer_restarts == 1 and 'the monitor restarted' in t.warnings[-1]
    assert t.driver.robots['b'].phase is Phase.RESETTING_MONITOR and t.dfa['b'].calls == 1
    assert [n for n, _, _ in t.sent] == ['a']    # a's round no longer waits for b
    t.now += 1.5
    t.driver.check_progress(t.now)
    assert t.dfa['b'].calls == 2 and t.driver.robots['b'].phase is Phase.RUNNING
    t.driver.robots['a'].phase = Phase.IDLE
    t.driver.peer_returned('a', 'a/map', 'simulator')        # nothing under way: nothing cut
    assert t.agent.peer_restarts == 1


def test_a_round_that_fails_restarts_its_episodes_and_the_driver_goes_on():
    t = Run(robots=('a',))
    t.driver.begin()

    def fail(steps):
        raise RuntimeError('boom')

    t.agent.process_round = fail
    t.step('a', 0)
    assert t.sent == [] and 'step failed' in t.errors[-1] and t.dfa['a'].calls == 2
    assert t.agent.started_train == 1               # the same episode, begun again
    del t.agent.process_round
    t.step('a', 0)
    assert [n for n, _, _ in t.sent] == ['a']
