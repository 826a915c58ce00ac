"""The launcher's guarantees: isolated domains, and no child outlives its parent."""

import os
import signal
import subprocess
import sys
import textwrap
import time

from std_msgs.msg import String

from sapientino_launch.process_group import ProcessGroup
from sapientino_launch.ros_domain import reserve_domain


def test_reserved_domains_are_distinct():
    a, b = reserve_domain(), reserve_domain()
    try:
        assert a.domain_id != b.domain_id
        assert a.env()['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    finally:
        a.release()
        b.release()


def test_children_die_with_a_killed_parent(tmp_path):
    pid_file = tmp_path / 'child.pid'
    parent = textwrap.dedent(f"""
        import sys, time
        from sapientino_launch.process_group import ProcessGroup
        group = ProcessGroup()
        child = group.start('sleeper', [sys.executable, '-c', 'import time; time.sleep(60)'])
        open({str(pid_file)!r}, 'w').write(str(child.popen.pid))
        time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, '-c', parent], env=os.environ)
    deadline = time.monotonic() + 20
    while not pid_file.exists() or not pid_file.read_text():
        assert time.monotonic() < deadline
        time.sleep(0.05)
    child_pid = int(pid_file.read_text())
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 10
    while True:
        try:
            os.kill(child_pid, 0)
        except ProcessLookupError:
            break
        # A zombie is gone for our purposes once it is reaped by init; check its state.
        status = open(f'/proc/{child_pid}/stat').read().split()[2] if os.path.exists(
            f'/proc/{child_pid}/stat') else 'X'
        if status in ('Z', 'X'):
            break
        assert time.monotonic() < deadline, 'child outlived its SIGKILLed parent'
        time.sleep(0.05)


def test_stop_escalates_to_sigkill(tmp_path):
    group = ProcessGroup(log_dir=tmp_path)
    stubborn = group.start('stubborn', [sys.executable, '-c', textwrap.dedent("""
        import signal, time
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print('ready', flush=True)
        time.sleep(60)
    """)])
    deadline = time.monotonic() + 10
    while 'ready' not in (tmp_path / 'stubborn.log').read_text():
        assert time.monotonic() < deadline
        time.sleep(0.05)
    group.stop(timeout=0.5)
    assert not stubborn.alive()


def test_harness_sees_a_child_publisher(ros_graph):
    code = textwrap.dedent("""
        import rclpy
        from std_msgs.msg import String
        rclpy.init()
        node = rclpy.create_node('talker')
        pub = node.create_publisher(String, 'chatter', 10)
        node.create_timer(0.05, lambda: pub.publish(String(data='hello')))
        try:
            rclpy.spin(node)
        except KeyboardInterrupt:
            pass
        finally:
            node.destroy_node()
            rclpy.try_shutdown()
    """)
    ros_graph.group.start('talker', [sys.executable, '-c', code])
    received = ros_graph.collect(String, 'chatter')
    ros_graph.spin_until(lambda: len(received) >= 3, what='three chatter messages')
    assert received[0].data == 'hello'
