"""The viewer's ROS-free core: DFA graph layout, success counting, action decoding, scenes."""

import re

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from automaton_monitor.task import Task
from crm_agent.twist import Action, action_to_twist
from sapientino_contract.dfa_step import DfaStep
from sapientino_contract.q_values import decode_q_values, encode_q_values
from sapientino_viewer.dfa_graph import SPACING, dfa_graph
from sapientino_viewer.robot_view import ACTION_NAMES, RobotView, action_from_twist
from sapientino_viewer.scene import dfa_scene, trail_scene


def record(episode, step, u_next=0, terminal=False, success=False):
    return DfaStep(episode, step, 0, u_next, -0.1, terminal, success, np.zeros((3, 4)))


def test_dfa_graph_orders_states_by_distance_to_the_goal():
    description = Task.from_task_string('blue,red,green').to_description()
    graph = dfa_graph(description)
    initial = graph.node(description['initial'])
    goal = graph.node(description['accepting'][0])
    assert initial.kind == 'initial' and goal.kind == 'accepting'
    assert goal.x - initial.x == pytest.approx(3 * SPACING)     # 3 colours to go
    # one edge per advance, labelled with its colour; no self-loops drawn
    labels = sorted(e.label for e in graph.edges)
    assert labels == ['blue', 'green', 'red']
    assert all(e.source != e.target for e in graph.edges)


def test_dfa_graph_puts_failure_states_on_their_own_row():
    description = Task.from_task_string('F(blue) & G(!red)').to_description()
    graph = dfa_graph(description)
    failures = [n for n in graph.nodes if n.kind == 'failure']
    assert failures, description
    others = [n for n in graph.nodes if n.kind != 'failure']
    assert all(f.y < min(o.y for o in others) for f in failures)
    assert any('red' in e.label for e in graph.edges)


def test_dfa_graph_rejects_inconsistent_descriptions():
    description = Task.from_task_string('blue').to_description()
    description['distance'] = description['distance'][:-1]
    with pytest.raises(ValueError, match='distances'):
        dfa_graph(description)


def test_success_rate_counts_goal_failure_and_time_limit_once_per_episode():
    view = RobotView('')
    for step in range(3):
        view.on_step(record(1, step))
    view.on_step(record(1, 3, u_next=2, terminal=True, success=True))
    view.on_step(record(1, 4, u_next=2, terminal=True, success=True))   # absorbing rows
    view.on_step(record(2, 0))
    view.on_step(record(2, 1, terminal=True))                            # failure
    view.on_step(record(3, 0))
    view.on_step(record(4, 0))                                           # 3 hit the time limit
    summary = view.outcomes.summary()
    assert (summary['episodes_ended'], summary['successes'], summary['failures'],
            summary['time_limits']) == (3, 1, 1, 1)
    assert summary['success_rate'] == pytest.approx(1 / 3)
    assert summary['episode'] == 4


def test_recent_success_rate_uses_the_window():
    view = RobotView('', window=2)
    outcomes = [True, False, True, True]
    for episode, success in enumerate(outcomes):
        view.on_step(record(episode, 0, terminal=True, success=success))
    summary = view.outcomes.summary()
    assert summary['recent_window'] == 2 and summary['recent_success_rate'] == 1.0
    assert summary['success_rate'] == pytest.approx(0.75)


@pytest.mark.parametrize('v_last', [0.0, 0.1, 0.3, 0.4])
@pytest.mark.parametrize('action', list(Action))
def test_action_from_twist_inverts_the_agents_conversion(action, v_last):
    command = action_to_twist(action, v_last)
    decoded = action_from_twist(command.linear_x, command.angular_z, v_last)
    assert decoded == ACTION_NAMES[action] == action.name


def test_trail_restarts_with_each_episode_and_dfa_state_follows_the_steps():
    view = RobotView('', trail_length=3)
    for i in range(5):
        view.on_odometry(float(i), 0.0, 0.1)
    assert list(view.trail) == [(2.0, 0.0), (3.0, 0.0), (4.0, 0.0)]   # bounded
    view.on_step(record(2, 0, u_next=1))
    assert list(view.trail) == [(4.0, 0.0)] and view.dfa_state == 1
    assert view.take_changes() >= {'trail', 'dfa', 'success_rate'}
    assert view.take_changes() == set()


def test_a_new_episodes_trail_does_not_keep_where_the_last_one_ended():
    """The reset's step 0 before its odometry: the trail starts empty, not at the previous
    episode's last point; after it (the lockstep order), at the reset's odometry."""
    view = RobotView('')
    for i, position in enumerate([(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)]):
        view.on_odometry(*position, 0.1)
        view.on_step(record(0, i + 1, u_next=0))
    view.on_step(record(1, 0, u_next=0))        # the new episode's step first
    assert list(view.trail) == []
    view.on_odometry(5.0, 5.0, 0.0)
    assert list(view.trail) == [(5.0, 5.0)]
    view.on_step(record(1, 1, u_next=0))
    view.on_odometry(7.0, 7.0, 0.0)             # the next reset's odometry, then its step
    view.on_step(record(2, 0, u_next=0))
    assert list(view.trail) == [(7.0, 7.0)]


def decoded(scene):
    """A SceneUpdate as a Foxglove client reads it: protobuf against the advertised schema."""
    schema = scene.get_schema()
    assert (schema.name, schema.encoding) == ('foxglove.SceneUpdate', 'protobuf')
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(file)
    message = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return message.FromString(scene.encode())


def test_scenes_mark_the_current_state_and_carry_the_trail():
    graph = dfa_graph(Task.from_task_string('blue,green').to_description())
    entity = decoded(dfa_scene(graph, current=1, time_ns=5)).entities[0]
    assert entity.frame_id == 'odom' and len(entity.spheres) == 3
    sizes = [s.size.x for s in entity.spheres]
    assert sizes[1] > sizes[0] == sizes[2]          # the current state is drawn larger
    assert any(t.text == 'task: blue,green' for t in entity.texts)
    trail = decoded(trail_scene([(0.0, 1.0), (2.0, 3.0)], time_ns=7)).entities[0]
    assert [(p.x, p.y) for p in trail.lines[0].points] == [(0.0, 1.0), (2.0, 3.0)]


def test_q_values_round_trip_and_show_the_sent_and_the_best_action():
    data = encode_q_values(dfa_state=1, action=Action.RIGHT, greedy=False,
                           values=[0.5, 2.0, -1.0, 0.0, 1.5])
    q = decode_q_values(data)
    assert (q.dfa_state, q.action, q.greedy, q.best, q.explored) == (1, 2, False, 1, True)
    view = RobotView('')
    view.on_q_values(q)
    assert view.take_changes() == {'q_values'}
    assert view.q_values == {'LEFT': 0.5, 'FORWARD': 2.0, 'RIGHT': -1.0, 'BACKWARD': 0.0,
                             'NOP': 1.5, 'action': 'RIGHT', 'best': 'FORWARD',
                             'explored': True, 'greedy': False, 'dfa_state': 1,
                             'action_index': 2}
    view.on_cmd_vel(0.0, -0.5)
    assert view.action['q_values_available'] is True


@pytest.mark.parametrize('data, offset, problem', [
    ([0, 1, 1, 0.1, 0.2], 3, 'expected 3 + 5'),
    ([0, 1, 1, 0, 0, 0, 0, 0], 2, 'data_offset 2'),
    ([0, 7, 1, 0, 0, 0, 0, 0], 3, 'action 7.0 is not in 0..4'),
    ([0.5, 1, 1, 0, 0, 0, 0, 0], 3, 'dfa_state 0.5'),
    ([0, 1, 1, 0, float('nan'), 0, 0, 0], 3, 'non-finite'),
])
def test_q_values_decoding_names_the_problem(data, offset, problem):
    with pytest.raises(ValueError, match=re.escape(problem)):
        decode_q_values(data, offset)
