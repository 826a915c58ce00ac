"""sim_node as a real process over DDS: lockstep protocol, realtime mode, parameters."""

import json
import math
import signal

from geometry_msgs.msg import Twist
from nav_msgs.msg import OccupancyGrid, Odometry
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from sapientino_launch.process_group import ros_args, tail
from sapientino_contract.dynamics import Action, Dynamics, initial_state, step, to_ros
from sapientino_contract.maps import load_map

STEP_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


def twist(linear_x=0.0, angular_z=0.0):
    msg = Twist()
    msg.linear.x = linear_x
    msg.angular.z = angular_z
    return msg


def action_twist(action, v_last, dyn):
    """The agent-side conversion of docs/interfaces.md."""
    turn = math.radians(dyn.turn_deg) / dyn.dt
    angular = {Action.LEFT: turn, Action.RIGHT: -turn}.get(action, 0.0)
    linear = v_last + {Action.FORWARD: dyn.accel, Action.BACKWARD: -dyn.accel}.get(action, 0.0)
    return twist(linear, angular)


def test_lockstep_steps_colours_reset_and_bad_twists(ros_graph):
    g = ros_graph
    reset = g.node.create_client(Trigger, 'reset')   # before its server (RosHarness.call)
    g.start_node('sim', 'sapientino_sim', 'sim_node',
                 ros_args(params={'map': 'map3_hard', 'mode': 'lockstep'}))
    odom = g.collect(Odometry, 'odom', STEP_QOS)
    colour = g.collect(String, 'colour', STEP_QOS)
    clock = g.collect(Clock, 'clock', STEP_QOS)
    cmd = g.node.create_publisher(Twist, 'cmd_vel', STEP_QOS)
    g.wait_matched(cmd)
    g.spin_until(lambda: g.node.count_publishers('colour') >= 1, what='colour publisher')
    g.spin_until(lambda: g.node.count_publishers('odom') >= 1, what='odom publisher')

    # late joiners get the latched map: 11 x 6, walls 100 (bottom map row = first grid row)
    maps = g.collect(OccupancyGrid, 'map', LATCHED_QOS)
    markers = g.collect(MarkerArray, 'map_markers', LATCHED_QOS)
    g.spin_until(lambda: maps and markers, what='latched map and markers')
    grid_msg = maps[0]
    assert (grid_msg.info.width, grid_msg.info.height, grid_msg.info.resolution) == (11, 6, 1.0)
    assert grid_msg.header.frame_id == 'odom'
    assert list(grid_msg.data[:11]) == [100] * 11                 # map row 5: all wall
    assert grid_msg.data[1 * 11 + 5] == 100 and grid_msg.data[4 * 11 + 5] == 0
    cubes = {m.ns: (m.pose.position.x, m.pose.position.y) for m in markers[0].markers if m.ns}
    assert cubes == {'blue': (5.0, 4.0), 'red': (2.0, 2.0), 'green': (7.0, 2.0)}

    response = g.call(reset, Trigger.Request())
    assert response.success
    assert json.loads(response.message) == {'episode': 1, 'x': 2.0, 'y': 2.0, 'theta_deg': 90.0,
                                            'v': 0.0}
    g.spin_until(lambda: len(odom) == 1 and len(colour) == 1, what='step 0')
    assert colour[0].data == ''
    first = odom[0]
    assert (first.header.frame_id, first.child_frame_id) == ('odom', 'base_link')
    assert (first.pose.pose.position.x, first.pose.pose.position.y) == (2.0, 3.0)
    assert first.pose.covariance[0] > 0.0 and first.twist.twist.linear.x == 0.0
    t0 = first.header.stamp.sec + first.header.stamp.nanosec * 1e-9

    # 6 x RIGHT (heading 270, towards the red cell below), then FORWARD until red
    grid, dyn = load_map('map3_hard'), Dynamics()
    state = initial_state(grid)
    actions = [Action.RIGHT] * 6 + [Action.FORWARD] * 3 + [Action.NOP]
    for k, action in enumerate(actions, start=1):
        cmd.publish(action_twist(action, odom[-1].twist.twist.linear.x, dyn))
        g.spin_until(lambda: len(odom) == k + 1 and len(colour) == k + 1, what=f'step {k}')
        state, event = step(grid, dyn, state, action)
        x_ros, y_ros, yaw = to_ros(grid, state)
        msg = odom[-1]
        assert (msg.pose.pose.position.x, msg.pose.pose.position.y) == (x_ros, y_ros)
        assert msg.twist.twist.linear.x == state.v
        assert math.isclose(2 * math.atan2(msg.pose.pose.orientation.z,
                                           msg.pose.pose.orientation.w) % (2 * math.pi),
                            yaw % (2 * math.pi), abs_tol=1e-9)
        assert colour[-1].data == (event or '')
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        assert stamp == t0 + k                                      # 1 s of sim time per step
    assert [c.data for c in colour[1:]] == [''] * 8 + ['red', '']
    assert odom[6].twist.twist.angular.z == -math.radians(30)     # last yaw rate, rad/s
    g.spin_until(lambda: len(clock) >= len(odom), what='clock')

    # bad Twists: each still makes exactly one step (so lockstep clients never hang)
    n = len(odom)
    bad = [twist(float('nan'), 0.0), twist(0.1, float('inf')), twist(1e308, -1e308),
           twist(-float('inf'), float('nan'))]
    for i, msg in enumerate(bad, start=1):
        cmd.publish(msg)
        g.spin_until(lambda: len(odom) == n + i and len(colour) == n + i, what='bad twist step')
    g.check_alive()
    assert all(math.isfinite(m.pose.pose.position.x) for m in odom)
    state, _ = step(grid, dyn, state, Action.NOP)                   # NaN: stepped as NOP
    assert (odom[n].pose.pose.position.x, odom[n].pose.pose.position.y) == to_ros(grid,
                                                                                 state)[:2]
    assert 0.0 <= odom[-1].twist.twist.linear.x <= 0.4

    # second reset: step 0 again, episode 2, the previous episode's steps are all delivered
    response = g.call(reset, Trigger.Request())
    assert json.loads(response.message)['episode'] == 2
    g.spin_until(lambda: len(odom) == n + 5 and len(colour) == n + 5, what='step 0 again')
    assert (odom[-1].pose.pose.position.x, odom[-1].pose.pose.position.y) == (2.0, 3.0)
    assert odom[-1].twist.twist.linear.x == 0.0 and colour[-1].data == ''
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in odom]
    assert all(a < b for a, b in zip(stamps, stamps[1:])), 'a reset reused a stamp'
    log = tail(g.group.processes[0].log_path, 50)
    assert 'non-finite cmd_vel' in log
    # SIGINT: a clean exit with status 0
    sim = g.group.processes[0]
    sim.popen.send_signal(signal.SIGINT)
    assert sim.popen.wait(timeout=15) == 0, tail(sim.log_path)


def test_realtime_mode_steps_on_a_timer_and_publishes_only_events(ros_graph):
    g = ros_graph
    client = g.node.create_client(SetParameters, 'sim_node/set_parameters')  # before the sim
    g.start_node('sim', 'sapientino_sim', 'sim_node',
                 ros_args(params={'map': 'map3_hard', 'mode': 'realtime', 'rate': 50.0,
                                  'initial_theta_deg': 270.0}))
    odom = g.collect(Odometry, 'odom', STEP_QOS)
    colour = g.collect(String, 'colour', STEP_QOS)
    cmd = g.node.create_publisher(Twist, 'cmd_vel', STEP_QOS)
    g.spin_until(lambda: len(odom) >= 5, what='odometry without any command')
    assert odom[-1].pose.pose.position.y == 3.0                  # holding still at the start
    g.wait_matched(cmd)
    cmd.publish(twist(0.3, 0.0))
    # y_ros 3 -> down through red (row 3), stopped by the wall row 5 at map row 4.4
    g.spin_until(lambda: 'red' in [c.data for c in colour], what='red event')
    g.spin_until(lambda: odom[-1].twist.twist.linear.x == 0.0
                 and odom[-1].pose.pose.position.y < 1.0, what='wall stop')
    assert abs(odom[-1].pose.pose.position.y - (5 - 4.4)) < 1e-9
    assert [c.data for c in colour] == ['red']                   # events only, no ''

    # runtime parameters: invalid refused with the name, valid accepted, mode read-only

    def set_param(name, value):
        request = SetParameters.Request()
        kind = ParameterType.PARAMETER_STRING if isinstance(value, str) else \
            ParameterType.PARAMETER_DOUBLE
        pv = ParameterValue(type=kind)
        if isinstance(value, str):
            pv.string_value = value
        else:
            pv.double_value = value
        request.parameters = [Parameter(name=name, value=pv)]
        return g.call(client, request).results[0]

    result = set_param('accel', -1.0)
    assert not result.successful and "'accel'" in result.reason
    result = set_param('map', 'no_such_map')
    assert not result.successful and "'map'" in result.reason
    assert set_param('v_max', 0.2).successful
    assert not set_param('mode', 'lockstep').successful
    use_sim_time = SetParameters.Request(parameters=[Parameter(
        name='use_sim_time', value=ParameterValue(type=ParameterType.PARAMETER_BOOL,
                                                  bool_value=False))])
    assert g.call(client, use_sim_time).results[0].successful     # rclpy's own parameter
    g.check_alive()


def test_moving_random_starts_reach_the_odometry_of_step_0(ros_graph):
    g = ros_graph
    reset = g.node.create_client(Trigger, 'reset')   # before its server (RosHarness.call)
    g.start_node('sim', 'sapientino_sim', 'sim_node', ros_args(params={
        'map': 'map3_hard', 'mode': 'lockstep', 'random_start': True,
        'random_start_speed': 1.0, 'seed': 3}))
    odom = g.collect(Odometry, 'odom', STEP_QOS)
    g.spin_until(lambda: g.node.count_publishers('odom') >= 1, what='odom publisher')
    for episode in (1, 2, 3):
        answer = json.loads(g.call(reset, Trigger.Request()).message)
        assert answer['episode'] == episode and answer['v'] in (0.1, 0.2, 0.3, 0.4)
        g.spin_until(lambda e=episode: len(odom) == e, what=f'step 0 of episode {episode}')
        assert odom[-1].twist.twist.linear.x == answer['v']


def test_invalid_start_parameters_exit_non_zero_naming_the_parameter(ros_graph):
    g = ros_graph
    procs = [
        g.start_node('bad_vmax', 'sapientino_sim', 'sim_node',
                     ros_args(params={'v_max': -0.5})),
        g.start_node('bad_mode', 'sapientino_sim', 'sim_node',
                     ros_args(params={'mode': 'fast'})),
        g.start_node('bad_cell', 'sapientino_sim', 'sim_node',
                     ros_args(params={'map': 'map3_hard', 'initial_cell': '[5,3]'})),
    ]
    expected = ["invalid parameter 'v_max'", "invalid parameter 'mode'",
                "invalid parameter 'initial_cell'"]
    for proc, text in zip(procs, expected):
        assert proc.popen.wait(timeout=30) == 2
        assert text in tail(proc.log_path), tail(proc.log_path)


# -- the node's rclpy-free core (sapientino_sim.simulator) and the Foxglove layout ----------

def test_config_errors_name_the_parameter(tmp_path):
    import pytest

    from sapientino_sim.simulator import ConfigError, SimConfig

    bad = tmp_path / 'bad.txt'
    bad.write_text('|  |\n|  z|\n')
    cases = [({'rate': 0.0}, 'rate'), ({'seed': -1}, 'seed'), ({'turn_deg': float('nan')},
             'turn_deg'), ({'initial_cell': (1,)}, 'initial_cell'), ({'map': str(bad)}, 'map'),
             ({'random_start': 'yes'}, 'random_start'), ({'dt': 'x'}, 'dt'),
             ({'colour': 1}, 'colour'), ({'random_start_speed': 1.5}, 'random_start_speed'),
             ({'random_start_speed': True}, 'random_start_speed')]
    for values, name in cases:
        with pytest.raises(ConfigError, match=f"invalid parameter '{name}'"):
            SimConfig().with_values(values)
    with pytest.raises(ConfigError, match=r"bad\.txt:2:4: unknown cell character 'z'"):
        SimConfig().with_values({'map': str(bad)})
    with pytest.raises(ConfigError, match="'random_start'.*no free uncoloured"):
        SimConfig().with_values({'map': str(_write(tmp_path, '|rg|\n|bb|\n|yy|\n')),
                                 'initial_cell': (0, 0), 'random_start': True})


def _write(tmp_path, text):
    path = tmp_path / 'map.txt'
    path.write_text(text)
    return path


def test_twist_checks_reject_non_finite_and_clamp_absurd_values():
    from sapientino_contract.dynamics import Dynamics, RobotState
    from sapientino_sim.simulator import twist_command

    dyn, state = Dynamics(), RobotState(1.0, 1.0, 90.0, 0.3)
    command = twist_command(dyn, state, float('nan'), 0.0)
    assert (command.dtheta_deg, command.v_cmd) == (0.0, 0.3) and 'non-finite' in command.problem
    command = twist_command(dyn, state, 0.2, 1e9)
    assert command.dtheta_deg == 360.0 and 'angular.z' in command.problem
    command = twist_command(dyn, state, -1e300, 0.0)
    assert command.v_cmd == -1e3 and 'linear.x' in command.problem
    command = twist_command(dyn, state, 0.4, math.radians(30))
    assert command.problem is None and round(command.dtheta_deg, 9) == 30.0


def test_simulator_episodes_time_and_seeded_random_starts():
    from sapientino_sim.simulator import SimConfig, Simulator

    sim = Simulator(SimConfig(map='map3_hard', random_start=True, seed=4))
    starts = []
    for _ in range(6):
        assert sim.reset() is None                  # random starts are never on a colour
        starts.append(sim.state)
        sim.step(0.0, 0.1)
    # 6 resets and 6 steps: a reset takes a tick of sim time as a step does
    assert sim.episode == 6 and sim.step_index == 1 and sim.sim_time_ns == 12_000_000_000
    again = Simulator(SimConfig(map='map3_hard', random_start=True, seed=4))
    assert [again.reset() or again.state for _ in range(6)] == starts
    assert len(set(starts)) > 1
    # a change takes effect at the next reset
    sim.reconfigure(sim.config.with_values({'random_start': False, 'initial_theta_deg': 0.0}))
    sim.step(0.0, 0.1)
    sim.reset()
    assert (sim.state.x, sim.state.y, sim.state.theta_deg) == (2.0, 2.0, 0.0)


def test_random_starts_moving_for_the_configured_share():
    from sapientino_sim.simulator import SimConfig, Simulator

    def starts(**values):
        sim = Simulator(SimConfig(map='map3_hard', random_start=True, seed=1, **values))
        return [sim.reset() or sim.state for _ in range(400)]

    assert {s.v for s in starts()} == {0.0}
    half = starts(random_start_speed=0.5)
    assert 0.4 < sum(s.v > 0 for s in half) / len(half) < 0.6
    assert {s.v for s in half} == {0.0, 0.1, 0.2, 0.3, 0.4}   # the speeds FORWARD reaches
    assert {s.v for s in starts(random_start_speed=1.0)} == {0.1, 0.2, 0.3, 0.4}
    # the fixed start stays at rest
    sim = Simulator(SimConfig(map='map3_hard', random_start_speed=1.0))
    sim.reset()
    assert sim.state.v == 0.0


def test_foxglove_layout_shows_the_map_odometry_and_plots():
    from pathlib import Path

    layout = json.loads((Path(__file__).parents[1] / 'foxglove' / 'sapientino_layout.json')
                        .read_text())
    panels = layout['configById']
    three_d = next(v for k, v in panels.items() if k.startswith('3D!'))
    assert three_d['followTf'] == 'odom'
    assert {'/map', '/map_markers', '/odom'} <= set(three_d['topics'])
    plotted = {p['value'] for k, v in panels.items() if k.startswith('Plot!') for p in v['paths']}
    assert plotted == {'/odom.twist.twist.linear.x', '/dfa/state.data', '/dfa/reward.data',
                       # the live viewer's derived channel (sapientino_viewer)
                       '/viewer/success_rate.recent_success_rate',
                       '/viewer/success_rate.success_rate',
                       *(f'/viewer/q_values.{name}'
                         for name in ('LEFT', 'FORWARD', 'RIGHT', 'BACKWARD', 'NOP'))}
    text = json.dumps(layout['layout'])
    assert all(panel_id in text for panel_id in panels)        # every panel is placed
