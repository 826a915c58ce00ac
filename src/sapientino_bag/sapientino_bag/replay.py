"""``replay BAG``: publish a bag's recorded bytes with the recorded timing (like ros2 bag play).

Thin adapter over :mod:`sapientino_bag.playback` (timing, order) and
:mod:`sapientino_bag.bag_reader`. Publishers offer the recorded QoS (latched topics:
transient-local, depth 1, published first); ``--clock HZ`` publishes ``/clock`` from bag time;
Ctrl-C stops cleanly. At the end it waits (up to 5 s) until reliable subscribers acknowledged
every message, so nothing is lost when the process exits.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time
from dataclasses import replace

import rclpy
from ament_index_python.packages import PackageNotFoundError, get_package_prefix
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from std_srvs.srv import Trigger

from sapientino_bag.bag_reader import BagReader, message_class
from sapientino_bag.errors import BagError
from sapientino_bag.playback import PlaybackClock, playback_order
from sapientino_bag.qos_profile import adapt_offer_to_recorded
from sapientino_bag.recorder_node import qos_to_rclpy

QUEUE_DEPTH = 100


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='replay', description=__doc__.split('\n')[0])
    parser.add_argument('bag', help='bag folder or .mcap file')
    parser.add_argument('--rate', type=float, default=1.0, help='speed factor (default 1)')
    parser.add_argument('--loop', action='store_true', help='start again at the end')
    parser.add_argument('--topics', nargs='+', default=None, metavar='T',
                        help='only these topics (recorded names)')
    parser.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                        help='skip the first S seconds of the bag')
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help='play only S seconds of bag time from the start offset '
                        "(ros2 bag play's --playback-duration; default: to the end)")
    parser.add_argument('--clock', type=float, nargs='?', const=40.0, default=0.0, metavar='HZ',
                        help='publish /clock from bag time at HZ (default 40 when given)')
    parser.add_argument('--remap', nargs='+', default=[], metavar='OLD:=NEW',
                        help='publish a recorded topic under another name')
    parser.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                        help='before starting, wait until every played topic (and /clock) '
                        'has N subscribers')
    parser.add_argument('--wait-timeout', type=float, default=30.0, metavar='S',
                        help='give up waiting for subscribers after S seconds (error)')
    parser.add_argument('--start-paused', action='store_true',
                        help='start paused: nothing is published until ~/resume is called '
                        "(ros2 bag play's --start-paused)")
    parser.add_argument('--view', nargs='?', type=int, const=8765, default=None, metavar='PORT',
                        help='watch it in Foxglove: start the viewer (sapientino_viewer) on '
                        'ws://127.0.0.1:PORT (default 8765); playback starts once a client '
                        'subscribes')
    args = parser.parse_args(argv)
    if not args.rate > 0:
        parser.error(f'--rate must be > 0, got {args.rate}')
    if args.start_offset < 0:
        parser.error('--start-offset must be >= 0')
    if args.duration is not None and not args.duration >= 0:
        parser.error(f'--duration must be >= 0, got {args.duration}')
    try:
        args.remap = dict(r.split(':=', 1) for r in args.remap)
    except ValueError:
        parser.error('--remap takes OLD:=NEW')
    return args


class Progress:
    """One status line: \\r-updated on a terminal, a plain line every 5 s otherwise."""

    def __init__(self, total_s: float, stream=sys.stderr):
        self.total_s, self.stream = total_s, stream
        self.tty = stream.isatty()
        self.last = 0.0

    def show(self, bag_s: float, count: int, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self.last < (0.25 if self.tty else 5.0):
            return
        self.last = now
        text = f'[replay] {bag_s:7.2f} / {self.total_s:.2f} s  {count} messages'
        self.stream.write(f'\r{text}\x1b[K' if self.tty else text + '\n')
        self.stream.flush()


class Player(Node):
    """Publishers for the bag's topics; publishing is driven by :meth:`play`."""

    def __init__(self, bag: BagReader, args: argparse.Namespace):
        super().__init__('replay')
        self.bag, self.args = bag, args
        topics = bag.topics
        selected = args.topics if args.topics is not None else list(topics)
        unknown = [t for t in selected if t not in topics]
        if unknown:
            raise BagError(bag.path, f'no topic {", ".join(unknown)} in this bag')
        self.publishers_by_topic = {}
        self.latched: set[str] = set()
        for name in selected:
            info = topics[name]
            qos = adapt_offer_to_recorded(info.offered_qos_profiles, QUEUE_DEPTH)
            if qos.latched:
                qos = replace(qos, depth=1)
                if info.message_count:
                    self.latched.add(name)
            msg_type = message_class(info.type, bag.path, name)
            self.publishers_by_topic[name] = self.create_publisher(
                msg_type, args.remap.get(name, name), qos_to_rclpy(qos))
        self.clock_publisher = None
        if args.clock > 0:
            from rosgraph_msgs.msg import Clock
            self.clock_publisher = self.create_publisher(Clock, '/clock', 1)
        # Pause control, as ros2 bag play's services (std_srvs/Trigger here): bag time stands
        # still while paused and playback continues where it stopped.
        self.services_executor = SingleThreadedExecutor(context=self.context)
        self.services_executor.add_node(self)
        self.paused = args.start_paused
        self.paused_since = time.monotonic() if self.paused else None
        self.create_service(Trigger, '~/pause', lambda req, res: self._set_paused(True, res))
        self.create_service(Trigger, '~/resume', lambda req, res: self._set_paused(False, res))
        self.create_service(Trigger, '~/toggle_paused',
                            lambda req, res: self._set_paused(not self.paused, res))
        self.create_service(Trigger, '~/is_paused', self._is_paused)

    def _set_paused(self, paused: bool, response):
        if paused and not self.paused:
            self.paused_since = time.monotonic()
        self.paused = paused
        return self._is_paused(None, response)

    def _is_paused(self, _request, response):
        response.success, response.message = self.paused, 'paused' if self.paused else 'playing'
        return response

    def wait_while_paused(self) -> float:
        """Serve the services until resumed; returns how long playback stood still (s)."""
        if not self.paused:
            return 0.0
        while self.paused and self.context.ok():
            self.services_executor.spin_once(timeout_sec=0.05)
        stood = time.monotonic() - self.paused_since
        self.paused_since = None
        return stood

    def wait_for_subscribers(self) -> None:
        count, deadline = self.args.wait_for_subscribers, time.monotonic() + \
            self.args.wait_timeout
        while count > 0:
            publishers = dict(self.publishers_by_topic)
            if self.clock_publisher is not None:
                publishers['/clock'] = self.clock_publisher
            missing = [t for t, p in publishers.items() if p.get_subscription_count() < count]
            if not missing:
                return
            if time.monotonic() > deadline:
                raise BagError(self.bag.path, f'no {count} subscriber(s) on '
                                              f'{", ".join(missing)} after '
                                              f'{self.args.wait_timeout:.0f} s')
            self.services_executor.spin_once(timeout_sec=0.05)

    def publish_clock(self, bag_time_ns: int) -> None:
        from rosgraph_msgs.msg import Clock
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(bag_time_ns, 1_000_000_000)
        self.clock_publisher.publish(msg)

    def play_once(self, first: bool) -> int:
        """Publish the bag once; returns the number of messages published."""
        meta = self.bag.metadata
        start_ns = meta.starting_time_ns + int(self.args.start_offset * 1e9)
        end_ns = meta.end_time_ns if self.args.duration is None else \
            min(meta.end_time_ns, start_ns + int(self.args.duration * 1e9))
        state, timed = playback_order(self.bag.messages(self.publishers_by_topic),
                                      self.latched if first else set(), start_ns)
        count = 0
        self.wait_while_paused()
        for message in state:
            self.publishers_by_topic[message.topic].publish(message.data)
            count += 1
        clock = PlaybackClock(start_ns, time.monotonic(), self.args.rate)
        progress = Progress(max(0.0, (end_ns - start_ns) / 1e9))
        clock_period = 1.0 / self.args.clock if self.clock_publisher else None
        next_clock = served = time.monotonic()
        for message in timed:
            if message.log_time > end_ns:
                break
            due = clock.wall_time(message.log_time)
            while True:
                if not self.context.ok():
                    return count
                now = time.monotonic()
                if now - served >= 0.05:     # the pause services, also at high rates
                    self.services_executor.spin_once(timeout_sec=0.0)
                    served = now
                if self.paused:
                    stood = self.wait_while_paused()
                    clock = replace(clock, wall_start=clock.wall_start + stood)
                    due, next_clock, now = due + stood, next_clock + stood, time.monotonic()
                if clock_period is not None and now >= next_clock:
                    self.publish_clock(clock.bag_time(now))
                    next_clock += clock_period
                if now >= due:
                    break
                wake = due if clock_period is None else min(due, next_clock)
                self.services_executor.spin_once(timeout_sec=min(0.05, max(0.0, wake - now)))
                served = time.monotonic()
            self.publishers_by_topic[message.topic].publish(message.data)
            count += 1
            progress.show((message.log_time - start_ns) / 1e9, count)
        progress.show(max(0.0, (end_ns - start_ns) / 1e9), count, force=True)
        return count

    def play(self) -> int:
        self.wait_for_subscribers()
        total, first = 0, True
        while self.context.ok():
            total += self.play_once(first)
            first = False
            if not self.args.loop:
                break
        for publisher in self.publishers_by_topic.values():
            publisher.wait_for_all_acked(Duration(seconds=5.0))
        if sys.stderr.isatty():
            sys.stderr.write('\n')
        return total


def start_viewer(port: int, ros_argv: list[str]) -> subprocess.Popen:
    """The Foxglove viewer beside the replay (same process group: Ctrl-C stops both)."""
    try:
        prefix = get_package_prefix('sapientino_viewer')
    except PackageNotFoundError:
        raise SystemExit('replay: --view needs the package sapientino_viewer (not installed)')
    extra = ros_argv[1:] if ros_argv[:1] == ['--ros-args'] else []
    return subprocess.Popen([f'{prefix}/lib/sapientino_viewer/viewer_node', '--ros-args',
                             '-p', f'port:={port}', *extra], stdin=subprocess.DEVNULL)


def wait_for_viewer_client(player: Player) -> None:
    """Hold playback until the viewer subscribes to a played topic (it does so for a client)."""
    print('[replay] waiting for a Foxglove client to subscribe before playing', file=sys.stderr,
          flush=True)
    while player.context.ok() and not any(
            info.node_name == 'viewer' for p in player.publishers_by_topic.values()
            for info in player.get_subscriptions_info_by_topic(p.topic_name)):
        player.services_executor.spin_once(timeout_sec=0.05)


def stop_viewer(viewer: subprocess.Popen) -> None:
    if viewer.poll() is None:
        viewer.send_signal(signal.SIGINT)
    try:
        viewer.wait(5.0)
    except subprocess.TimeoutExpired:
        viewer.kill()
        viewer.wait()


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv if argv is None else argv
    # Split by hand: rcl would take our `--remap old:=new` for a (deprecated) ROS remap rule.
    cut = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    args = parse_args(argv[1:cut])
    rclpy.init(args=argv[:1] + argv[cut:])
    player = None
    viewer = start_viewer(args.view, argv[cut:]) if args.view is not None else None
    try:
        bag = BagReader(args.bag)
        for problem in bag.problems:
            print(f'replay: warning: {problem}', file=sys.stderr)
        player = Player(bag, args)
        if viewer is not None:
            wait_for_viewer_client(player)
        count = player.play()
        player.get_logger().info(f'published {count} messages from {bag.path}')
    except BagError as exc:
        print(f'replay: error: {exc}', file=sys.stderr)
        raise SystemExit(1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (RuntimeError, SystemError) as error:
        # On SIGINT rclpy's signal handler shuts the context down; a take already under way
        # then fails with a RuntimeError instead of ExternalShutdownException, or with a
        # SystemError caused by the KeyboardInterrupt when it lands in a message constructor
        # that rclpy's C++ take called.
        if rclpy.ok() and not isinstance(error.__cause__, KeyboardInterrupt):
            raise
        pass
    finally:
        if player is not None:
            player.services_executor.shutdown()
            player.destroy_node()
        rclpy.try_shutdown()
        if viewer is not None:
            stop_viewer(viewer)
