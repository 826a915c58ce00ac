"""The viewer's doors: it listens on 127.0.0.1 unless told otherwise, and a client can publish
into the ROS graph only when ``allow_client_publish`` is switched on."""

import json
import socket

from std_msgs.msg import String

from sapientino_launch.process_group import ros_args
from viewer_support import node_client, start_viewer


def listening_addresses(port: int) -> set[str]:
    """Local IPv4 addresses with a listening TCP socket on ``port`` (from /proc/net/tcp)."""
    found = set()
    for line in open('/proc/net/tcp').read().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, local_port = local.split(':')
        if state == '0A' and int(local_port, 16) == port:   # 0A = LISTEN
            found.add(socket.inet_ntoa(bytes.fromhex(address)[::-1]))
    return found


def port_of(address: str) -> int:
    return int(address.rsplit(':', 1)[1])


def test_listens_on_loopback_only_by_default_and_elsewhere_when_told(ros_graph):
    _, address = start_viewer(ros_graph)
    assert listening_addresses(port_of(address)) == {'127.0.0.1'}
    _, anywhere = start_viewer(ros_graph, 'viewer_any', host='0.0.0.0')
    assert anywhere.startswith('ws://0.0.0.0:')
    assert listening_addresses(port_of(anywhere)) == {'0.0.0.0'}


def client_lines(proc):
    return [json.loads(line) for line in proc.log_path.read_text().splitlines()
            if line.startswith('{')]


def test_client_publish_is_refused_unless_switched_on(ros_graph):
    g = ros_graph
    received = g.collect(String, 'chatter')
    _, closed = start_viewer(g)
    refused = g.group.start('client_refused', [*node_client(), 'publish', closed, '/chatter',
                                               'let me in', '60'])
    g.spin_until(lambda: sum(e['event'] in ('sent', 'sendFailed')
                             for e in client_lines(refused)) >= 10,
                 timeout=40.0, what='the client trying to publish 10 times')
    info = next(e['info'] for e in client_lines(refused) if e['event'] == 'serverInfo')
    assert 'clientPublish' not in info['capabilities']
    assert g.node.count_publishers('/chatter') == 0 and received == []

    _, opened = start_viewer(g, 'viewer_open', allow_client_publish=True)
    allowed = g.group.start('client_allowed', [*node_client(), 'publish', opened, '/chatter',
                                               'hello robot', '60'])
    g.spin_until(lambda: received, timeout=40.0, what='a client message on /chatter')
    info = next(e['info'] for e in client_lines(allowed) if e['event'] == 'serverInfo')
    assert 'clientPublish' in info['capabilities']
    assert {m.data for m in received} == {'hello robot'}


def test_subscribes_only_while_a_client_watches(ros_graph):
    """No client: the viewer advertises the topic but takes nothing from the graph; a client's
    subscription makes it subscribe; the client leaving makes it unsubscribe."""
    g = ros_graph
    chatter = g.node.create_publisher(String, 'chatter', 10)
    _, address = start_viewer(g)
    timer = g.node.create_timer(0.05, lambda: chatter.publish(String(data='hi')))
    # a client that subscribes to nothing: /chatter advertised, nothing taken from the graph
    idle = g.group.start('idle_client', [*node_client(), 'subscribe', address, '/none', '1',
                                         '60'])
    g.spin_until(lambda: any(e['event'] == 'advertise' and e['topic'] == '/chatter'
                             for e in client_lines(idle)), timeout=40.0,
                 what='/chatter advertised to the idle client')
    assert chatter.get_subscription_count() == 0
    client = g.group.start('client', [*node_client(), 'subscribe', address, '/chatter', '5',
                                      '60'])
    g.spin_until(lambda: client.popen.poll() is not None, timeout=40.0,
                 what='the client receiving 5 messages')
    assert client.popen.returncode == 0, client.log_path.read_text()[-2000:]
    assert [e['decoded'] for e in client_lines(client) if e['event'] == 'message'][:1] == [
        {'data': 'hi'}]
    g.spin_until(lambda: chatter.get_subscription_count() == 0, timeout=20.0,
                 what='the viewer unsubscribing after the client left')
    g.node.destroy_timer(timer)


def test_a_port_in_use_is_one_line_and_exit_status_1(ros_graph):
    _, address = start_viewer(ros_graph)
    second = ros_graph.start_node('viewer_same_port', 'sapientino_viewer', 'viewer_node',
                                  ros_args(params={'port': port_of(address)}))
    assert second.popen.wait(60) == 1
    log = second.log_path.read_text()
    assert 'viewer_node: error: ' in log and 'Traceback' not in log, log
