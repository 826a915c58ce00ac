"""monitor_node over DDS: lockstep records, reset, latched topics, realtime, bad input."""

import json

import pytest

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, Float64MultiArray, Int32, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from automaton_monitor.monitor import StepRecord
from sapientino_contract.dfa_step import HEADER_LENGTH as STEP_HEADER
from automaton_monitor.task import Task
from sapientino_launch.process_group import ros_args, tail

STEP_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


def start_monitor(g, name='monitor', **params):
    reset = g.node.create_client(Trigger, 'dfa/reset')   # before its server (RosHarness.call)
    proc = g.start_node(name, 'automaton_monitor', 'monitor_node', ros_args(params=params))
    colour = g.node.create_publisher(String, 'colour', STEP_QOS)
    steps = g.collect(Float64MultiArray, 'dfa/step', STEP_QOS)
    rewards = g.collect(Float64, 'dfa/reward', STEP_QOS)
    g.wait_matched(colour)
    g.spin_until(lambda: g.node.count_publishers('dfa/step') >= 1, what='dfa/step publisher')
    g.wait_service(reset)
    return proc, colour, steps, rewards, reset


def log_contains(proc, text):
    return proc.log_path.exists() and text in proc.log_path.read_text(errors='replace')


def test_lockstep_records_reset_and_latched_topics(ros_graph):
    g = ros_graph
    proc, colour, steps, rewards, reset = start_monitor(
        g, task='blue,green', mode='lockstep', map_colours=['blue', 'green', 'red'])
    task = Task.from_task_string('blue,green')

    response = g.call(reset, Trigger.Request())
    assert response.success and json.loads(response.message) == {'episode': 1}
    # Step 0 is the start cell's event; 'pink' is not a map colour (unknown -> no event) and
    # 'red' a map colour outside the task (no event, no warning); '' after the goal still
    # gets its record (absorbing row).
    events = ['', 'blue', 'pink', 'red', '', 'green', '']
    for event in events:
        colour.publish(String(data=event))
    g.spin_until(lambda: len(steps) == len(events) and len(rewards) == len(events),
                 what='one dfa/step and dfa/reward per colour message')

    u = task.initial
    for k, (msg, event) in enumerate(zip(steps, events)):
        assert msg.layout.data_offset == STEP_HEADER
        assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [
            ('dfa_state', 3, 12), ('u_next,reward,terminal,success', 4, 4)]
        assert len(msg.data) == STEP_HEADER + 4 * task.n_states
        record = StepRecord.from_array(msg.data)
        step_event = None if event == 'pink' else event
        assert (record.episode, record.step, record.u) == (1, k, u)
        assert record.result == task.step(u, step_event)
        assert list(record.counterfactual) == task.counterfactual(step_event)
        assert rewards[k].data == record.result.reward
        u = record.result.u_next
    assert [StepRecord.from_array(m.data).result.terminal for m in steps] == [
        False, False, False, False, False, True, True]
    assert StepRecord.from_array(steps[5].data).result.success
    g.spin_until(lambda: log_contains(proc, "unknown colour 'pink'"), what='unknown warning')
    assert not log_contains(proc, "unknown colour 'red'")

    # A late subscriber gets the latched description and the current state (the goal).
    descriptions = g.collect(String, 'dfa/description', LATCHED_QOS)
    states = g.collect(Int32, 'dfa/state', LATCHED_QOS)
    g.spin_until(lambda: descriptions and states, what='latched description and state')
    rebuilt = Task.from_description(json.loads(descriptions[0].data))
    assert rebuilt.to_description() == task.to_description()
    assert states[-1].data == task.dfa.accepting[0]

    # Reset: new episode, state back to initial, step indices from 0 again.
    history = g.collect(Int32, 'dfa/state', QoSProfile(
        depth=50, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    g.spin_until(lambda: history, what='the latched state, again')
    response = g.call(reset, Trigger.Request())
    assert json.loads(response.message) == {'episode': 2}
    g.spin_until(lambda: states[-1].data == task.initial, what='dfa/state reset')
    for event in ['blue', 'not a colour!', 'x' * 10000]:
        colour.publish(String(data=event))
    g.spin_until(lambda: len(steps) == len(events) + 3, what='records after reset')
    records = [StepRecord.from_array(m.data) for m in steps[len(events):]]
    assert [(r.episode, r.step, r.u, r.result.u_next) for r in records] == [
        (2, 0, 0, 1), (2, 1, 1, 1), (2, 2, 1, 1)]
    g.spin_until(lambda: states[-1].data == 1, what='dfa/state follows the steps')
    # Published at the reset and when a step changes the state, not at the two steps that
    # stay in state 1; a second reset is the sync point.
    g.call(reset, Trigger.Request())
    g.spin_until(lambda: len(history) >= 4, what='dfa/state of the second reset')
    assert [m.data for m in history] == [task.dfa.accepting[0], task.initial, 1, task.initial]
    g.check_alive()  # malformed events did not kill the node


def test_realtime_ignores_empty_events_and_stays_put_after_the_goal(ros_graph):
    g = ros_graph
    markers_pub = g.node.create_publisher(MarkerArray, 'map_markers', LATCHED_QOS)
    markers = MarkerArray()
    for i, name in enumerate(['blue', 'yellow']):
        markers.markers.append(Marker(ns=name, id=i, action=Marker.ADD))
    markers_pub.publish(markers)
    proc, colour, steps, rewards, reset = start_monitor(
        g, task='blue,green', mode='realtime', shaping='none')
    # Colours come from the latched map_markers: green is not on this map.
    g.spin_until(lambda: log_contains(proc, "['green'] are not colours of the map"),
                 what='warning about a proposition missing from the map')
    states = g.collect(Int32, 'dfa/state', LATCHED_QOS)
    g.spin_until(lambda: states, what='latched state')
    assert states[-1].data == 0

    # 'yellow' is a map colour outside the task: a step that reads "no proposition".
    for event in ['', 'blue', '', '', 'yellow', 'green']:
        colour.publish(String(data=event))
    g.spin_until(lambda: len(steps) == 3 and len(rewards) == 3,
                 what='records for the non-empty events')
    records = [StepRecord.from_array(m.data) for m in steps]
    assert [(r.episode, r.step, r.u, r.result.u_next) for r in records] == [
        (0, 0, 0, 1), (0, 1, 1, 1), (0, 2, 1, 2)]
    assert records[-1].result.terminal and records[-1].result.success
    assert [r.data for r in rewards] == pytest.approx([-0.01, -0.01, 0.99])
    g.spin_until(lambda: states[-1].data == 2, what='latched state kept current')
    # After the goal the monitor stays put until a reset.
    colour.publish(String(data='blue'))
    g.spin_until(lambda: log_contains(proc, 'event ignored until dfa/reset'),
                 what='event after the goal ignored')
    assert len(steps) == 3 and states[-1].data == 2
    assert json.loads(g.call(reset, Trigger.Request()).message) == {'episode': 1}
    g.spin_until(lambda: states[-1].data == 0, what='state after reset')
    colour.publish(String(data='blue'))
    g.spin_until(lambda: len(steps) == 4, what='first record of episode 1')
    last = StepRecord.from_array(steps[-1].data)
    assert (last.episode, last.step, last.u, last.result.u_next) == (1, 0, 0, 1)
    g.spin_until(lambda: states[-1].data == 1, what='latched state follows')


def test_bad_formula_stops_start_up_with_the_position(ros_graph):
    proc = ros_graph.start_node('monitor', 'automaton_monitor', 'monitor_node',
                                ros_args(params={'task': 'F(blue & X F green'}))
    assert proc.popen.wait(timeout=30) == 2
    log = tail(proc.log_path)
    assert "parameter 'task'" in log
    assert 'line 1, column 14' in log
    assert 'F(blue & X F green' in log


# -- the core behind the node (no ROS) -------------------------------------------------------

def test_episode_monitor_lockstep_counts_every_message():
    from automaton_monitor.monitor import EpisodeMonitor

    monitor = EpisodeMonitor(Task.from_task_string('blue'), 'lockstep', ['blue', 'red'])
    assert monitor.reset() == 1
    records = [monitor.on_colour(e) for e in ['', 'red', 'pink', 'blue', '', 'blue']]
    assert [r.step for r in records] == [0, 1, 2, 3, 4, 5]
    assert [r.result.u_next for r in records] == [0, 0, 0, 1, 1, 1]
    assert [r.result.terminal for r in records] == [False] * 3 + [True] * 3
    assert [r.result.reward for r in records[4:]] == [0.0, 0.0]  # absorbing after the goal
    assert monitor.is_unknown('pink') and not monitor.is_unknown('red')
    assert monitor.is_unknown('Not A Colour') and not monitor.is_unknown('')
    assert monitor.reset() == 2 and monitor.dfa_state == 0 and monitor.steps == 0


def test_episode_monitor_realtime_skips_empty_and_stays_put():
    from automaton_monitor.monitor import EpisodeMonitor

    monitor = EpisodeMonitor(Task.from_task_string('blue,green'), 'realtime')
    assert monitor.map_colours is None  # unknown map: any well-formed colour name is accepted
    assert monitor.on_colour('') is None
    assert not monitor.is_unknown('pink')
    assert [monitor.on_colour(e).step for e in ['blue', 'pink', 'green']] == [0, 1, 2]
    assert monitor.done
    assert monitor.on_colour('blue') is None and monitor.dfa_state == 2


def test_step_record_array_round_trip():
    from automaton_monitor.monitor import EpisodeMonitor

    task = Task.from_task_string('!green U blue')
    monitor = EpisodeMonitor(task)
    record = monitor.on_colour('green')
    data = record.to_array()
    assert data[:STEP_HEADER] == [0.0, 0.0, 0.0, float(task.dfa.failure[0]),
                                  task.step(0, 'green').reward, 1.0, 0.0]
    assert StepRecord.from_array(data) == record
    with pytest.raises(ValueError, match='expected 7'):
        StepRecord.from_array(data[:-1])
