"""Many robots, one learner: two namespaced robots train one agent concurrently, no crosstalk.

``/robot1`` and ``/robot2`` each run a ``sim_node`` and a ``monitor_node`` (lockstep); one
``agent_node`` (``robots:=[robot1, robot2]``) acts for both and learns from both into one
replay buffer. Both sims load the same 9 x 4 map, split by a wall into two halves that no robot
can cross: robot1 starts in the left half *on the blue cell* (so its DFA is in state 1 from step
0 on), robot2 in the right half where there is no colour at all (its DFA stays in state 0).
So every transition tells where it came from: a robot1 transition has both positions in the
left half and DFA state 1, a robot2 transition the right half and state 0. Any mix-up of
topics between the robots (odometry of one paired with the other's DFA record, or the
other's previous step) shows as a transition that breaks this.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import torch

from sapientino_launch.process_group import ros_args

torch.set_num_threads(1)

SPLIT_MAP = """\
|    #    |
|    #    |
|  b #    |
|    #    |
"""
STARTS = {'robot1': [2, 2], 'robot2': [6, 2]}  # [column, row]
EXPECTED_DFA_STATE = {'robot1': 1, 'robot2': 0}  # blue,green: 1 = blue seen
EPISODES, MAX_STEPS = 6, 25
STARTUP_TIMEOUT = 60.0  # s: torch and flloat imports on a loaded 2-core machine


def side(features) -> int:
    """-1 = left half (x < 3.5 m), +1 = right half (x > 4.5 m): x feature = x / 8 * 2 - 1."""
    x = float(features[0])
    assert abs(x) > 0.1, f'position feature {x} is in the wall column'
    return -1 if x < 0 else 1


def floats(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split()], dtype=np.float32)


def test_two_namespaced_robots_train_one_agent_without_crosstalk(ros_graph, tmp_path):
    from crm_agent.checkpoint import load_checkpoint

    g = ros_graph
    map_file = tmp_path / 'split.map'
    map_file.write_text(SPLIT_MAP)
    for ns, start in STARTS.items():
        g.start_node(f'sim_node_{ns}', 'sapientino_sim', 'sim_node', ros_args(
            namespace=f'/{ns}', params={'map': str(map_file), 'mode': 'lockstep',
                                        'initial_cell': start}))
        g.start_node(f'monitor_node_{ns}', 'automaton_monitor', 'monitor_node', ros_args(
            namespace=f'/{ns}', params={'task': 'blue,green', 'mode': 'lockstep'}))
    run = tmp_path / 'run'
    agent = g.start_node('agent_node', 'crm_agent', 'agent_node', ros_args(params={
        'mode': 'train', 'robots': list(STARTS), 'episodes': EPISODES,
        'max_episode_steps': MAX_STEPS, 'run_dir': str(run), 'record_transitions': True,
        'save_buffer': True, 'eval_every': 0, 'seed': 1, 'learning_starts': 20,
        'batch_size': 16, 'hidden': 16}))
    g.spin_until(lambda: not agent.alive(), timeout=STARTUP_TIMEOUT + 60.0,
                 what='agent_node to finish its training episodes')
    log = agent.log_path.read_text(errors='replace')
    assert agent.popen.returncode == 0, log

    summary = json.loads((run / 'summary.json').read_text())
    rows = list(csv.DictReader((run / 'transitions.csv').open()))
    assert summary['episodes'] == EPISODES and summary['misaligned_steps'] == 0, summary
    assert summary['env_steps'] == len(rows)

    # Both robots took part, concurrently (their steps interleave, not one after the other).
    robots = [row['robot'] for row in rows]
    assert set(robots) == set(STARTS)
    first = {r: robots.index(r) for r in STARTS}
    last = {r: len(robots) - 1 - robots[::-1].index(r) for r in STARTS}
    assert first['robot2'] < last['robot1'] and first['robot1'] < last['robot2'], \
        'the robots did not run at the same time'

    # Each robot's transitions come only from its own topics.
    by_episode: dict[tuple[str, int], list[dict]] = {}
    for row in rows:
        robot = row['robot']
        expected_side = -1 if robot == 'robot1' else 1
        assert side(floats(row['obs'])) == expected_side, row
        assert side(floats(row['next_obs'])) == expected_side, row
        assert int(row['dfa_state']) == int(row['next_dfa_state']) == \
            EXPECTED_DFA_STATE[robot], row
        by_episode.setdefault((robot, int(row['monitor_episode'])), []).append(row)
    for (robot, _), steps in by_episode.items():
        assert [int(r['step']) for r in steps] == list(range(1, len(steps) + 1))
        for before, after in zip(steps, steps[1:]):  # one continuous trajectory per episode
            np.testing.assert_allclose(floats(before['next_obs']), floats(after['obs']),
                                       atol=1e-6)
    assert sum(1 for robot, _ in by_episode if robot == 'robot1') >= 2
    assert sum(1 for robot, _ in by_episode if robot == 'robot2') >= 2

    # One replay buffer holds both robots' experiences: with CRM two per step (DFA states 0
    # and 1 decide; 2 is the goal), in the order the steps were taken, each on its own side.
    buffer = load_checkpoint(run / 'checkpoints' / 'last.pt').learner.buffer.transitions()
    assert len(buffer) == 2 * len(rows) == summary['replay_buffer']
    for i, row in enumerate(rows):
        for j in (2 * i, 2 * i + 1):
            np.testing.assert_allclose(buffer.obs[j], floats(row['obs']), atol=1e-6)
            np.testing.assert_allclose(buffer.next_obs[j], floats(row['next_obs']), atol=1e-6)
        assert sorted(buffer.dfa_state[2 * i:2 * i + 2]) == [0, 1]
    assert not buffer.terminal.any()  # no goal reachable, and the time limit is not terminal
