"""The viewer as a real process, read by Foxglove's own client (@foxglove/ws-protocol in Node).

The client subscribes to odom, dfa/state and cmd_vel, decodes what arrives with
@foxglove/rosmsg2-serialization against the schema the server advertised, and the values must
be those the nodes published (sim_node and monitor_node in lockstep, cmd_vel from this test).
"""

import json
import math
import signal
import socket
import subprocess
import time
from pathlib import Path

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int32
from std_srvs.srv import Trigger

from sapientino_bag.bag_reader import BagReader
from sapientino_launch.process_group import ros_args
from test_run_sh import assert_no_survivors, start_run, wait_for
from viewer_support import node_client, start_viewer

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_BAG = ROOT / 'bags' / 'sample'
LAYOUT = ROOT / 'foxglove' / 'sapientino_layout.json'

STEP_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
TOPICS = ['/odom', '/dfa/state', '/cmd_vel']


def events(log_path):
    lines = log_path.read_text().splitlines() if log_path.exists() else []
    return [json.loads(line) for line in lines if line.startswith('{')]


def lockstep_graph(g):
    """sim_node and monitor_node in lockstep on map2_easy ('blue,green'); this test's odom and
    dfa/state collectors and its cmd_vel publisher, once dfa/state is latched."""
    g.start_node('sim', 'sapientino_sim', 'sim_node',
                 ros_args(params={'map': 'map2_easy', 'mode': 'lockstep'}))
    g.start_node('monitor', 'automaton_monitor', 'monitor_node',
                 ros_args(params={'task': 'blue,green', 'mode': 'lockstep'}))
    odom = g.collect(Odometry, 'odom', STEP_QOS)
    states = g.collect(Int32, 'dfa/state', LATCHED_QOS)
    cmd = g.node.create_publisher(Twist, 'cmd_vel', STEP_QOS)
    g.spin_until(lambda: g.node.count_publishers('dfa/state') >= 1 and states,
                 timeout=60.0, what='dfa/state latched')
    return odom, states, cmd


def test_foxglove_client_decodes_what_the_nodes_published(ros_graph):
    g = ros_graph
    odom, states, cmd = lockstep_graph(g)
    reset = g.node.create_client(Trigger, 'dfa/reset')
    viewer, address = start_viewer(g)
    assert address.startswith('ws://127.0.0.1:')
    client = g.group.start('client', [*node_client(), 'subscribe', address, ','.join(TOPICS),
                                      '3', '60'])

    # The viewer subscribes to a topic only once a client subscribed to its channel.
    g.spin_until(lambda: all(g.node.count_subscribers(t) >= 2 for t in ('odom', 'cmd_vel'))
                 and g.node.count_subscribers('dfa/state') >= 2, timeout=40.0,
                 what='the viewer subscribing for the client')
    g.wait_matched(cmd, 2, timeout=40.0)    # this test's cmd_vel reaches the sim and the viewer
    sent = []
    for i in range(6):
        msg = Twist()
        msg.linear.x = 0.1 * (i + 1) if i < 4 else 0.4
        msg.angular.z = (-1.0) ** i * math.radians(30)
        cmd.publish(msg)
        sent.append((msg.linear.x, msg.angular.z))
        g.spin_until(lambda: len(odom) >= i + 1, what=f'odometry of step {i + 1}')
    # dfa/state is latched and published at every reset. That this node sees the viewer's
    # reader does not mean the monitor's writer matched it yet (each process discovers on its
    # own): a reset published before that match reaches the viewer only as the latched sample.
    # So reset until the client has its three messages, each reset waiting for one more.
    def client_states() -> int:
        return sum(1 for e in events(client.log_path)
                   if e['event'] == 'message' and e['topic'] == '/dfa/state')

    for _ in range(10):
        if client.popen.poll() is not None:
            break
        before = client_states()
        assert g.call(reset, Trigger.Request()).success
        deadline = time.monotonic() + 5.0
        g.spin_until(lambda: client.popen.poll() is not None or client_states() > before
                     or time.monotonic() > deadline, timeout=40.0,
                     what='the Foxglove client receiving dfa/state')
    g.spin_until(lambda: client.popen.poll() is not None, timeout=40.0,
                 what='the Foxglove client receiving 3 messages of each topic')
    assert client.popen.returncode == 0, client.log_path.read_text()[-3000:]

    lines = events(client.log_path)
    advertised = {e['topic']: e for e in lines if e['event'] == 'advertise'}
    assert advertised['/odom']['schemaName'] == 'nav_msgs/msg/Odometry'
    assert advertised['/odom']['schemaEncoding'] == 'ros2msg'
    assert advertised['/odom']['encoding'] == 'cdr'
    for derived in ('/viewer/trail', '/viewer/dfa_graph', '/viewer/success_rate'):
        assert derived in advertised
    info = next(e['info'] for e in lines if e['event'] == 'serverInfo')
    assert 'clientPublish' not in info['capabilities']

    got = {t: [e['decoded'] for e in lines if e['event'] == 'message' and e['topic'] == t]
           for t in TOPICS}
    by_stamp = {(m.header.stamp.sec, m.header.stamp.nanosec): m for m in odom}
    for decoded in got['/odom']:
        stamp = decoded['header']['stamp']
        published = by_stamp[(stamp['sec'], stamp['nanosec'])]
        assert decoded['header']['frame_id'] == published.header.frame_id == 'odom'
        assert decoded['child_frame_id'] == published.child_frame_id
        p, q = decoded['pose']['pose']['position'], published.pose.pose.position
        assert (p['x'], p['y'], p['z']) == (q.x, q.y, q.z)
        assert decoded['twist']['twist']['linear']['x'] == published.twist.twist.linear.x
        assert len(decoded['pose']['covariance']) == 36
    assert [d['data'] for d in got['/dfa/state']][:1] == [states[-1].data]
    decoded_cmds = [(d['linear']['x'], d['angular']['z']) for d in got['/cmd_vel']]
    assert decoded_cmds == sent[:len(decoded_cmds)]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(('127.0.0.1', port)) == 0


def watch_run_sh(tmp_path, run_args: list[str], topics: str):
    """``./run.sh RUN_ARGS --view PORT`` watched by Foxglove's client (two messages of each of
    ``topics``), then Ctrl-C: ({topic: decoded messages}, run dir, bag root)."""
    port = free_port()
    proc, run_dir, bag_root = start_run(tmp_path, *run_args, '--view', str(port))
    try:
        wait_for(lambda: listening(port) or proc.poll() is not None, 150.0, 'the viewer')
        client = subprocess.run(
            [*node_client(), 'subscribe', f'ws://127.0.0.1:{port}', topics, '2', '150'],
            capture_output=True, text=True, timeout=180)
        assert client.returncode == 0, client.stdout[-3000:] + client.stderr[-2000:]
    finally:
        proc.send_signal(signal.SIGINT)
        output = proc.communicate(timeout=60)[0]
    assert f'Foxglove viewer on ws://127.0.0.1:{port}' in output
    got = {}
    for line in client.stdout.splitlines():
        if line.startswith('{'):
            e = json.loads(line)
            if e['event'] == 'message':
                got.setdefault(e['topic'], []).append(e['decoded'])
    return got, run_dir, bag_root


def test_run_sh_view_shows_training_live_with_derived_channels(tmp_path):
    """The user's path: ``./run.sh --view PORT``; Foxglove's client watches the run."""
    got, run_dir, _ = watch_run_sh(
        tmp_path, ['--episodes', '40', '--max-episode-steps', '60', '--no-record'],
        '/odom,/viewer/success_rate,/viewer/dfa,/viewer/trail,/viewer/action,'
        '/viewer/q_values,/agent/q_values')
    rates = got['/viewer/success_rate']
    assert all(0.0 <= r['success_rate'] <= 1.0 and r['episode'] >= 0 for r in rates)
    dfa = got['/viewer/dfa'][-1]
    assert dfa['formula'] == 'blue,green' and dfa['n_states'] == 3 and dfa['state'] in (0, 1, 2)
    assert {a['action'] for a in got['/viewer/action']} <= {
        'LEFT', 'FORWARD', 'RIGHT', 'BACKWARD', 'NOP'}
    assert all(t['byteLength'] > 0 for t in got['/viewer/trail'])
    # the agent's Q-values: raw (cdr, decoded against the advertised schema) and derived
    for raw in got['/agent/q_values']:
        assert raw['layout']['data_offset'] == 3 and len(raw['data']) == 3 + 5
        assert raw['layout']['dim'][0]['label'] == 'action'
    names = ['LEFT', 'FORWARD', 'RIGHT', 'BACKWARD', 'NOP']
    for q in got['/viewer/q_values']:
        values = [q[name] for name in names]
        assert all(math.isfinite(v) for v in values)
        assert q['best'] == names[values.index(max(values))]
        assert q['action'] == names[q['action_index']]
        assert q['explored'] == (q['action'] != q['best'])
    assert_no_survivors(run_dir)


def test_run_sh_view_while_recording_serves_from_the_recorders_process(tmp_path):
    """The default ``./run.sh --view PORT`` records: the viewer is the recorder's process, the
    client's odometry is the bag's, and the bag is complete after Ctrl-C."""
    got, run_dir, bag_root = watch_run_sh(
        tmp_path, ['--episodes', '200', '--max-episode-steps', '60'],
        '/odom,/viewer/dfa,/viewer/trail,/viewer/success_rate')
    logs = run_dir / 'logs'
    assert not (logs / 'viewer_node.log').exists()
    log = (logs / 'recorder_viewer_node.log').read_text()
    assert 'forwarding /odom (from the recorder)' in log and 'bag closed' in log, log[-3000:]
    assert got['/viewer/dfa'][-1]['formula'] == 'blue,green'
    (bag,) = [p for p in bag_root.iterdir() if p.is_dir()]
    recorded = {(m.header.stamp.sec, m.header.stamp.nanosec): m.pose.pose.position
                for _, m in BagReader(bag).decoded(['/odom'])}
    for odom in got['/odom']:
        stamp = odom['header']['stamp']
        position = recorded[(stamp['sec'], stamp['nanosec'])]
        assert (odom['pose']['pose']['position']['x'],
                odom['pose']['pose']['position']['y']) == (position.x, position.y)
    summary = json.loads((run_dir / 'summary.json').read_text())
    # every step's odometry is in the bag, each episode's first one (its reset) included
    assert len(recorded) >= summary['env_steps']
    assert_no_survivors(run_dir)


def layout_topics() -> set[str]:
    """Every topic a panel of foxglove/sapientino_layout.json reads."""
    layout = json.loads(LAYOUT.read_text())
    topics = set()
    for panel_id, config in layout['configById'].items():
        if panel_id.startswith('3D!'):
            topics |= set(config['topics'])
        elif panel_id.startswith('Plot!'):
            topics |= {p['value'].split('.')[0] for p in config['paths']}
        elif panel_id.startswith('RawMessages!'):
            topics.add(config['topicPath'])
    return topics


def test_replay_view_plays_a_bag_to_foxglove_with_every_topic_of_the_layout(ros_graph):
    """``replay BAG --view PORT``: playback waits for the client; the client decodes the bag's
    odometry, the derived channels work from a bag as live, and every topic the layout shows is
    advertised."""
    g = ros_graph
    bag = BagReader(SAMPLE_BAG)
    recorded = {(m.header.stamp.sec, m.header.stamp.nanosec): m
                for _, m in bag.decoded(['/odom'])}
    formula = json.loads(next(m for _, m in bag.decoded(['/dfa/description'])).data)['formula']
    port = free_port()
    replay = g.start_node('replay', 'sapientino_bag', 'replay',
                          [str(SAMPLE_BAG), '--view', str(port)])
    g.spin_until(lambda: 'waiting for a Foxglove client' in replay.log_path.read_text()
                 and f'Foxglove WebSocket server on ws://127.0.0.1:{port}'
                 in replay.log_path.read_text(), timeout=60.0, what='replay waiting for a client')
    client = g.group.start('client', [*node_client(), 'subscribe', f'ws://127.0.0.1:{port}',
                                      '/odom,/viewer/dfa,/viewer/success_rate', '1', '60'])
    g.spin_until(lambda: client.popen.poll() is not None, timeout=60.0,
                 what='the Foxglove client receiving the bag')
    assert client.popen.returncode == 0, client.log_path.read_text()[-3000:]
    lines = events(client.log_path)
    advertised = {e['topic'] for e in lines if e['event'] == 'advertise'}
    assert layout_topics() <= advertised, layout_topics() - advertised
    got = {}
    for e in lines:
        if e['event'] == 'message':
            got.setdefault(e['topic'], []).append(e['decoded'])
    for odom in got['/odom']:
        stamp = odom['header']['stamp']
        published = recorded[(stamp['sec'], stamp['nanosec'])].pose.pose.position
        assert (odom['pose']['pose']['position']['x'],
                odom['pose']['pose']['position']['y']) == (published.x, published.y)
    assert {d['formula'] for d in got['/viewer/dfa']} == {formula}


def test_recorder_viewer_node_forwards_the_recorders_bytes_without_a_reader_of_its_own(
        ros_graph, tmp_path):
    """``recorder_viewer_node`` (what ``./run.sh --view`` starts when it records): a client
    watching ``/odom`` and ``/cmd_vel`` gets them decoded as published, while those topics have
    no reader but the recorder's (the viewer forwards what the recorder takes); the latched
    ``dfa/state`` keeps a reader of the viewer's, so a client connecting later still gets its
    value; the bag holds every message."""
    g = ros_graph
    odom, states, cmd = lockstep_graph(g)
    bag_dir = tmp_path / 'bag'
    viewer, address = start_viewer(g, name='recorder_viewer', executable='recorder_viewer_node',
                                   output=str(bag_dir))
    g.spin_until(lambda: 'recording /cmd_vel' in viewer.log_path.read_text()
                 and 'recording /odom' in viewer.log_path.read_text(), timeout=60.0,
                 what='the recorder subscribing')
    g.spin_until(lambda: g.node.count_subscribers('dfa/state') >= 2, timeout=40.0,
                 what='the recorder subscribing to dfa/state')
    readers = {t: g.node.count_subscribers(t) for t in ('odom', 'cmd_vel', 'dfa/state')}
    client = g.group.start('client', [*node_client(), 'subscribe', address, ','.join(TOPICS),
                                      '1', '60'])
    g.spin_until(lambda: 'forwarding /odom (from the recorder)' in viewer.log_path.read_text()
                 and 'forwarding /cmd_vel (from the recorder)' in viewer.log_path.read_text()
                 and 'forwarding /dfa/state\n' in viewer.log_path.read_text(), timeout=40.0,
                 what='the viewer forwarding for the client')
    sent = []
    for i in range(5):
        msg = Twist()
        msg.linear.x = 0.1 * (i + 1)
        msg.angular.z = (-1.0) ** i * math.radians(30)
        cmd.publish(msg)
        sent.append((msg.linear.x, msg.angular.z))
        g.spin_until(lambda: len(odom) >= i + 1, what=f'odometry of step {i + 1}')
        # no reader more than before the client came, except the viewer's of dfa/state
        assert {t: g.node.count_subscribers(t) for t in readers} == {
            **readers, 'dfa/state': readers['dfa/state'] + 1}
    g.spin_until(lambda: client.popen.poll() is not None, timeout=40.0,
                 what='the Foxglove client receiving each topic')
    assert client.popen.returncode == 0, client.log_path.read_text()[-3000:]
    lines = events(client.log_path)
    got = {t: [e['decoded'] for e in lines if e['event'] == 'message' and e['topic'] == t]
           for t in TOPICS}
    by_stamp = {(m.header.stamp.sec, m.header.stamp.nanosec): m for m in odom}
    for decoded in got['/odom']:
        stamp = decoded['header']['stamp']
        p, q = decoded['pose']['pose']['position'], \
            by_stamp[(stamp['sec'], stamp['nanosec'])].pose.pose.position
        assert (p['x'], p['y']) == (q.x, q.y)
    decoded_cmds = [(d['linear']['x'], d['angular']['z']) for d in got['/cmd_vel']]
    assert decoded_cmds and decoded_cmds == sent[:len(decoded_cmds)]
    assert [d['data'] for d in got['/dfa/state']][:1] == [states[-1].data]

    viewer.popen.send_signal(signal.SIGINT)
    g.spin_until(lambda: not viewer.alive(), timeout=30.0, what='recorder_viewer_node to exit',
                 require_alive=False)
    assert viewer.popen.returncode == 0, viewer.log_path.read_text()[-3000:]
    assert 'bag closed' in viewer.log_path.read_text()
    recorded = [m for _, m in BagReader(bag_dir).decoded(['/odom'])]
    assert [(m.pose.pose.position.x, m.pose.pose.position.y) for m in recorded] == \
        [(m.pose.pose.position.x, m.pose.pose.position.y) for m in odom]
    recorded_cmds = [(m.linear.x, m.angular.z) for _, m in BagReader(bag_dir).decoded(
        ['/cmd_vel'])]
    assert recorded_cmds == sent
