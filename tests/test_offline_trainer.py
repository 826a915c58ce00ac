"""Offline learning from bags: action recovery, episode reconstruction, CRM relabelling, CLI.

The bag is recorded inside the test: sim_node, monitor_node and recorder_node as real processes,
this test's client as a scripted driver that speaks the agent's lockstep protocol with known
actions (including one Twist that matches no action and one time-limit truncation).
"""

from __future__ import annotations

import json
import math
import os
import signal

import numpy as np
import pytest
import torch

from crm_agent.checkpoint import load_checkpoint
from crm_agent.crm import tables_from_task
from crm_agent.loop_breaker import rollout_policy
from sapientino_contract.features import yaw_from_quaternion
from sapientino_train.evaluation import evaluate
from sapientino_train.offline_trainer import (OfflineError, RecordedEpisode, RecordedStep,
                                       action_from_twist, build_dataset, episode_transitions,
                                       main, read_bag, relabel_episode)
from crm_agent.twist import Action, TwistCommand, action_to_twist

torch.set_num_threads(1)

#: Blue two rows above the start (2, 2): three FORWARDs heading 90 reach it.
MAP_TEXT = '|     |\n|  b  |\n|     |\n'
L, F, R, B, N = (int(a) for a in (Action.LEFT, Action.FORWARD, Action.RIGHT, Action.BACKWARD,
                                  Action.NOP))
# Episode 1: every action, ends on blue (goal). Episode 2: a bad Twist at index 2, then the
# driver's time limit (truncation). Episode 3: straight to the goal.
BAD = TwistCommand(0.05, 0.1)       # neither one turn nor one speed step
EPISODES = [[L, R, N, F, B, F, F, F], [L, F, BAD, F, R], [F, F, F]]


@pytest.mark.parametrize('v_last', [0.0, 0.1, 0.3, 0.4])
def test_every_action_is_recovered_from_its_twist(v_last):
    for action in Action:
        twist = action_to_twist(action, v_last)
        assert action_from_twist(twist, v_last) == action
    # Other dynamics constants are options of the recovery.
    twist = action_to_twist(Action.LEFT, v_last, turn_deg=45.0, dt=0.5)
    assert action_from_twist(twist, v_last, turn_deg=45.0, dt=0.5) == Action.LEFT


@pytest.mark.parametrize('twist', [
    TwistCommand(0.2, math.radians(30)),     # turn and speed change at once
    TwistCommand(0.1, math.radians(15)),     # half a turn
    TwistCommand(0.15, 0.0),                 # half a speed step
    TwistCommand(0.1, -math.radians(60)),    # two turns
])
def test_twists_that_match_no_action(twist):
    assert action_from_twist(twist, v_last=0.1) is None


def test_yaw_from_the_sims_quaternion():
    for yaw in np.linspace(-math.pi + 1e-9, math.pi, 13):
        assert yaw_from_quaternion(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)) == \
            pytest.approx(yaw, abs=1e-12)


# ---- a real recording --------------------------------------------------------------------

def _log_has(proc, text):
    return proc.log_path.exists() and text in proc.log_path.read_text(errors='replace')


def _recorded_counts(bag) -> dict[str, int]:
    """Messages per step topic in the complete chunks of a bag that is still being written."""
    from sapientino_bag.bag_reader import BagReader
    from sapientino_bag.errors import BagError

    if not any(bag.glob('*.mcap')):
        return {}
    try:
        topics = BagReader(bag).topics
    except BagError:
        return {}
    return {t: topics[t].message_count if t in topics else 0
            for t in ('/odom', '/dfa/step', '/colour', '/cmd_vel')}


def record_bag(g, tmp_path):
    """Drive EPISODES through sim_node + monitor_node, recorded by recorder_node; the bag."""
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger

    from sapientino_launch.process_group import ros_args

    map_path = tmp_path / 'offline_map.txt'
    map_path.write_text(MAP_TEXT)
    bag = tmp_path / 'bag'
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    cmd = g.node.create_publisher(Twist, 'cmd_vel', qos)
    odoms = g.collect(Odometry, 'odom', qos)
    steps = g.collect(Float64MultiArray, 'dfa/step', qos)
    dfa_reset, sim_reset = (g.node.create_client(Trigger, name) for name in ('dfa/reset',
                                                                             'reset'))
    g.start_node('sim', 'sapientino_sim', 'sim_node',
                 ros_args(params={'map': str(map_path), 'mode': 'lockstep'}))
    g.start_node('monitor', 'automaton_monitor', 'monitor_node',
                 ros_args(params={'task': 'blue', 'mode': 'lockstep'}))
    recorder = g.start_node('recorder', 'sapientino_bag', 'recorder_node',
                            ros_args(params={'output': str(bag), 'discovery_period': 0.05,
                                                     'chunk_interval': 0.2}))
    for topic in ('/odom', '/cmd_vel', '/colour', '/dfa/step', '/dfa/description', '/map',
                  '/map_markers'):
        g.spin_until(lambda t=topic: _log_has(recorder, f'recording {t} '),
                     what=f'recorder subscribed to {topic}')
    g.wait_matched(cmd, 2)   # the sim and the recorder
    for subscription in list(g.node.subscriptions):    # this side matched too: no step 0 lost
        if subscription.topic_name in ('/odom', '/dfa/step'):
            g.wait_matched(subscription, 1)
    for actions in EPISODES:
        assert g.call(dfa_reset, Trigger.Request()).success
        n_odom, n_steps = len(odoms), len(steps)
        assert g.call(sim_reset, Trigger.Request()).success
        g.spin_until(lambda: len(odoms) > n_odom and len(steps) > n_steps, what='step 0')
        for action in actions:
            v_last = odoms[-1].twist.twist.linear.x
            twist = action if isinstance(action, TwistCommand) else action_to_twist(action,
                                                                                     v_last)
            n_odom, n_steps = len(odoms), len(steps)
            msg = Twist()
            msg.linear.x, msg.angular.z = twist.linear_x, twist.angular_z
            cmd.publish(msg)
            g.spin_until(lambda: len(odoms) > n_odom and len(steps) > n_steps, what='a step')
    # Stop the recorder only once its completed chunks hold every step (it may lag behind).
    counts = {'/odom': len(odoms), '/dfa/step': len(steps), '/colour': len(steps),
              '/cmd_vel': sum(len(a) for a in EPISODES)}
    g.spin_until(lambda: _recorded_counts(bag) == counts, what=f'{counts} in the open bag')
    os.killpg(recorder.popen.pid, signal.SIGINT)   # SIGINT finalises the bag
    assert recorder.popen.wait(timeout=20) == 0
    return bag, map_path, steps


def test_bag_to_relabelled_experiences_to_checkpoint(ros_graph, tmp_path, capsys):
    from automaton_monitor.monitor import StepRecord
    from automaton_monitor.task import Task
    from sapientino_contract.dynamics import Dynamics
    from sapientino_contract.maps import parse_map

    bag, map_path, live_steps = record_bag(ros_graph, tmp_path)
    ros_graph.group.stop()

    (recording,) = read_bag(bag)
    assert recording.namespace == '/'
    assert recording.map_size == (5, 3)
    assert recording.map_text == MAP_TEXT        # walls from map, colours from map_markers
    assert not recording.problems
    # Episodes and steps as driven: step 0 plus one step per command.
    assert [len(e.steps) for e in recording.episodes] == [len(a) + 1 for a in EPISODES]
    assert [e.episode for e in recording.episodes] == [1, 2, 3]
    task = Task.from_description(recording.description)
    tables = tables_from_task(task)
    recorded = [StepRecord.from_array(m.data) for m in live_steps]

    # Relabelled real rows equal the recorded dfa/step rows exactly.
    flat = []
    for episode in recording.episodes:
        relabelled = relabel_episode(episode, task, tables)
        assert relabelled.mismatches == 0 and relabelled.missing_colour == 0
        flat += [(episode.episode, step.record.step, int(u), row) for step, u, row in
                 zip(episode.steps, relabelled.dfa_state, relabelled.real_rows)]
    assert flat == [(r.episode, r.step, r.u, r.result) for r in recorded]

    # Transitions: known actions back, the bad Twist skipped, terminal only at the goal.
    dyn = Dynamics()
    dataset = build_dataset([recording], dyn, use_crm=False)
    expected_actions = [a for actions in EPISODES for a in actions if isinstance(a, int)]
    assert dataset.real_steps == len(expected_actions) == dataset.experiences.size
    assert dataset.experiences.action.tolist() == expected_actions
    assert (dataset.skipped_twists, dataset.incomplete_steps) == (1, 0)
    assert (dataset.episodes, dataset.successes, dataset.truncations) == (3, 2, 1)
    assert dataset.relabel_mismatches == 0
    ends = np.cumsum([len([a for a in e if isinstance(a, int)]) for e in EPISODES]) - 1
    terminal = np.zeros(dataset.real_steps)
    terminal[ends[[0, 2]]] = 1.0      # the goal steps; the truncated episode bootstraps
    assert dataset.experiences.terminal.tolist() == terminal.tolist()
    # Features: each transition starts where the previous one of its episode ended.
    x = dataset.experiences
    assert np.array_equal(x.next_obs[0], x.obs[1]) and np.array_equal(x.next_obs[6], x.obs[7])
    assert dataset.start_cells == {(2, 2): 3}

    # CRM: one experience per decision state of every real step.
    crm = build_dataset([recording], dyn, use_crm=True)
    k = int((~task.is_terminal_state).sum())
    assert crm.experiences.size == k * crm.real_steps and crm.real_steps == dataset.real_steps

    # Missing colour messages: the label comes from the dfa/step table, same experiences.
    for episode in recording.episodes:
        for step in episode.steps:
            step.colour = None
    again = build_dataset([recording], dyn, use_crm=True)
    assert again.missing_colours == sum(len(e.steps) for e in recording.episodes)
    assert again.relabel_mismatches == 0
    for a, b in zip(again.experiences, crm.experiences):
        assert np.array_equal(a, b)

    # The CLI: dataset size, checkpoint that agent_node/evaluation load, greedy result.
    out = tmp_path / 'offline'
    assert main([str(bag), '--out', str(out), '--updates', '300', '--seed', '1',
                 '--eval-starts', '5', '--max-episode-steps', '50']) == 0
    printed = capsys.readouterr().out
    assert (f'dataset: {dataset.real_steps} real steps, {crm.experiences.size} CRM '
            'experiences, 3 episodes') in printed
    assert '1 cmd_vel matching no action' in printed and 'greedy evaluation: success' in printed
    checkpoint = load_checkpoint(out / 'checkpoints' / 'last.pt')
    assert checkpoint.learner.updates == 300 and checkpoint.learner.n_dfa_states == task.n_states
    assert checkpoint.dfa_description == recording.description
    assert (checkpoint.extent.width, checkpoint.extent.height) == (5, 3)
    summary = json.loads((out / 'summary.json').read_text())
    grid = parse_map(MAP_TEXT)
    # The lookahead looks through the recorded map: its walls and its colours' symbols.
    assert 'steps ahead through the recorded map' in printed
    model = checkpoint.map_model
    assert checkpoint.learner.lookahead is not None
    assert (model.walls == grid.blocked_grid).all()
    for col, row in grid.free_cells():
        assert model.symbols[row, col] == task.symbol_index(grid.colour_at(col, row))
    # greedy as every evaluation acts (the loop breaker included), with the recorded dynamics
    result = evaluate(rollout_policy(checkpoint.learner), grid, task, checkpoint.dynamics,
                      n_random=5, max_steps=50)
    assert result.to_dict()['success_rate'] == summary['evaluation']['success_rate']


def test_bad_bags_give_one_line_errors(tmp_path, capsys):
    assert main([str(tmp_path / 'missing'), '--out', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err
    assert err.startswith('train_offline: ') and 'missing' in err and 'Traceback' not in err
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all')
    assert main([str(junk), '--out', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err
    assert 'junk.mcap' in err and err.count('\n') == 1
    with pytest.raises(OfflineError, match='no recordings'):
        build_dataset([], None)


def test_transitions_stop_at_the_goal_and_skip_incomplete_steps():
    """Synthetic episode: records after the goal (absorbing rows) give no experiences."""
    from automaton_monitor.task import Task
    from sapientino_contract.dfa_step import decode_dfa_step
    from sapientino_contract.features import Extent
    from sapientino_train.offline_trainer import OdometrySample
    from sapientino_contract.dynamics import Dynamics

    task = Task.from_task_string('blue')
    tables = tables_from_task(task)
    colours = ['', '', 'blue', '', '']
    u, steps = task.initial, []
    for k, colour in enumerate(colours):
        row = task.step(u, colour or None)
        data = [1, k, u, row.u_next, row.reward, row.terminal, row.success]
        for r in task.counterfactual(colour or None):
            data += [r.u_next, r.reward, r.terminal, r.success]
        odom = None if k == 1 else OdometrySample(2.0, 0.0, math.pi / 2, 0.0)
        steps.append(RecordedStep(decode_dfa_step(data, task.n_states), odom, colour,
                                  action_to_twist(Action.FORWARD, 0.0)))
        u = row.u_next
    episode = RecordedEpisode('synthetic', '/', 1, steps)
    relabelled = relabel_episode(episode, task, tables)
    assert relabelled.mismatches == 0
    experiences, counts = episode_transitions(episode, relabelled, task, tables,
                                              Extent(5, 3), Dynamics(), use_crm=False)
    # 0->1 and 1->2 need odom #1 (missing); 2->3 is decided in the goal state: nothing left.
    assert counts == {'used': 0, 'skipped': 0, 'incomplete': 2, 'outcome': 'success',
                      'steps': []}
    steps[1].odom = OdometrySample(2.0, 0.0, math.pi / 2, 0.0)
    experiences, counts = episode_transitions(episode, relabelled, task, tables,
                                              Extent(5, 3), Dynamics(), use_crm=False)
    assert counts['steps'] == [0, 1] and experiences.terminal.tolist() == [0.0, 1.0]
