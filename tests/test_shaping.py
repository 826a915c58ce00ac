"""Reward shaping: potentials from the graph, telescoping, idling never pays, the seed's scheme."""

import math
import random

import numpy as np
import pytest

from automaton_monitor.shaping import RewardSettings, potentials
from automaton_monitor.task import Task

TASKS = ['blue', 'blue,green', 'blue,red,green', 'blue,red,yellow,green', '!green U blue',
         'G(!red) & F(blue & X F green)', 'F(blue) & F(green)']

SETTINGS = [RewardSettings(),
            RewardSettings(gamma=0.9, shaping_scale=2.0),
            RewardSettings(gamma=1.0, shaping_scale=0.5, step_cost=0.0),
            RewardSettings(gamma=0.95, shaping_scale=3.0, failure_reward=-5.0)]


def shaping_term(task_shaped, task_plain, u, sym):
    """F(u, sym): the shaped reward minus the same reward without shaping."""
    return task_shaped.reward[u, sym] - task_plain.reward[u, sym]


@pytest.mark.parametrize('task_string', TASKS)
def test_potential_from_distance(task_string):
    task = Task.from_task_string(task_string)
    phi = task.potential
    distance = task.distance
    assert (phi >= 0).all()
    assert (phi[task.is_terminal_state] == 0).all()
    d_max = max(d for d in distance if d is not None)
    for u, d in enumerate(distance):
        if not task.is_terminal_state[u]:
            assert phi[u] == pytest.approx((d_max - d) / d_max)
    # Closer to acceptance = higher potential.
    live = [u for u in range(task.n_states) if not task.is_terminal_state[u]]
    for a in live:
        for b in live:
            if distance[a] < distance[b]:
                assert phi[a] > phi[b]


@pytest.mark.parametrize('task_string', TASKS)
@pytest.mark.parametrize('settings', SETTINGS)
def test_idling_never_pays(task_string, settings):
    """Issue 7: staying in a DFA state must never earn more than the step cost."""
    task = Task.from_task_string(task_string, settings)
    assert (task.potential >= 0).all()
    for u in range(task.n_states):
        if task.is_terminal_state[u]:
            continue
        for sym in range(task.n_symbols):
            if task.next_state[u, sym] == u:
                assert task.reward[u, sym] <= settings.step_cost + 1e-12
                assert task.reward[u, sym] == pytest.approx(
                    settings.step_cost - (1 - settings.gamma) * task.potential[u])


def test_negative_shaping_scale_is_rejected():
    with pytest.raises(ValueError, match='standing still'):
        RewardSettings(shaping_scale=-1.0)


@pytest.mark.parametrize('task_string', TASKS)
@pytest.mark.parametrize('settings', SETTINGS)
def test_shaping_telescopes_along_any_path(task_string, settings):
    """sum_t gamma^t F_t = gamma^T Phi(u_T) - Phi(u_0), Phi(terminal) = 0, from any start."""
    shaped = Task.from_task_string(task_string, settings)
    plain = Task.from_task_string(task_string, RewardSettings(
        **{**settings.to_dict(), 'shaping': 'none'}))
    rng = random.Random(0)
    for start in range(shaped.n_states):
        if shaped.is_terminal_state[start]:
            continue
        for _ in range(40):
            u, total, t = start, 0.0, 0
            while not shaped.is_terminal_state[u] and t < 60:
                sym = rng.randrange(shaped.n_symbols)
                total += settings.gamma ** t * shaping_term(shaped, plain, u, sym)
                u = int(shaped.next_state[u, sym])
                t += 1
            phi_end = 0.0 if shaped.is_terminal_state[u] else shaped.potential[u]
            assert total == pytest.approx(settings.gamma ** t * phi_end - shaped.potential[start],
                                          abs=1e-9)


@pytest.mark.parametrize('k_colours', ['blue', 'blue,green', 'blue,red,green',
                                       'blue,red,yellow,green'])
def test_shaping_does_not_change_the_return_from_the_start(k_colours):
    """Phi(initial) = 0 in the seed tasks, so any episode's return is exactly the unshaped one."""
    settings = RewardSettings()
    shaped = Task.from_task_string(k_colours, settings)
    plain = Task.from_task_string(k_colours, RewardSettings(shaping='none'))
    assert shaped.potential[shaped.initial] == 0.0
    colours = k_colours.split(',')
    trace = []
    for colour in colours:
        trace += ['', 'pink', colour, '']
    returns = []
    for task in (shaped, plain):
        u, ret = task.initial, 0.0
        for t, event in enumerate(trace):
            result = task.step(u, event)
            ret += settings.gamma ** t * result.reward
            u = result.u_next
            if result.terminal:
                break
        assert result.success
        returns.append(ret)
    assert returns[0] == pytest.approx(returns[1], abs=1e-12)


def test_none_and_goal_and_failure_rewards():
    task = Task.from_task_string('!green U blue', RewardSettings(
        shaping='none', step_cost=-0.5, goal_reward=10.0, failure_reward=-7.0))
    assert task.step(0, '').reward == -0.5
    assert task.step(0, 'blue') == (task.dfa.accepting[0], 9.5, True, True)
    assert task.step(0, 'green') == (task.dfa.failure[0], -7.5, True, False)


def test_seed_advance_is_the_seeds_scheme():
    task = Task.from_task_string('blue,red,green', RewardSettings.seed_advance())
    u, rewards = 0, []
    for event in ['', 'blue', 'green', 'red', '', 'green']:
        result = task.step(u, event)
        rewards.append(result.reward)
        u = result.u_next
    # -1 per step, +500 per automaton advance, +1000 (not +500) on the goal step.
    assert rewards == [-1.0, 499.0, -1.0, 499.0, -1.0, 999.0]
    assert result.success


def test_potentials_zero_unless_potential_shaping():
    task = Task.from_task_string('blue,green')
    for kind in ('none', 'seed_advance'):
        assert not potentials(task.dfa, RewardSettings(shaping=kind)).any()


@pytest.mark.parametrize('bad, words', [
    (dict(shaping='magic'), 'shaping must be one of'),
    (dict(gamma=0.0), 'gamma'),
    (dict(gamma=1.5), 'gamma'),
    (dict(step_cost=math.inf), 'step_cost'),
    (dict(goal_reward=np.nan), 'goal_reward'),
])
def test_bad_settings(bad, words):
    with pytest.raises(ValueError, match=words):
        RewardSettings(**bad)
