"""``replay BAG``: publish a bag's recorded bytes with the recorded timing (like ros2 bag play).

Thin adapter over :mod:`sapientino_bag.playback` (timing, order) and
:mod:`sapientino_bag.bag_reader`. Publishers offer the recorded QoS (latched topics:
transient-local, depth 1, published first on every pass); Ctrl-C stops cleanly. At the end it
waits (up to 5 s) until reliable subscribers acknowledged every message, so nothing is lost when
the process exits.

Control as ``ros2 bag play``'s, standard types only (core: :mod:`sapientino_bag.playback_control`):
services ``~/pause``, ``~/resume``, ``~/toggle_paused``, ``~/is_paused``, ``~/play_next``
(std_srvs/Trigger) and parameters ``rate``, ``seek`` (s from the bag's start),
``seek_episode`` and ``burst`` (N messages at once while paused).

Which clock wins: without ``--clock`` a recorded ``/clock`` (in a ``./run.sh`` bag the
simulator's sim time, 1 s per step from 0) is played like any other topic, so sim-time nodes
see the time they saw when recording. With ``--clock HZ`` the player's own ``/clock`` (bag
time: receive time, seconds since the epoch) wins and the recorded ``/clock`` is not played:
one publisher, one time base.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time
from dataclasses import replace

from ament_index_python.packages import PackageNotFoundError, get_package_prefix
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_srvs.srv import Trigger

from sapientino_bag.bag_reader import BagReader, message_class
from sapientino_bag.episode_index import bag_episodes, episode_window, parse_selection, select
from sapientino_bag.errors import BagError
from sapientino_bag.playback import PlaybackWindow, WithoutState, changed_state, windows_from
from sapientino_bag.playback_control import PlaybackControl
from sapientino_bag.qos_profile import adapt_offer_to_recorded
from sapientino_bag.recorder_node import qos_to_rclpy
from sapientino_contract.node_main import run_node

#: History of each replay publisher: a reliable publisher drops its oldest unacknowledged
#: message when the history is full, so a subscriber starved of CPU for a moment would miss
#: messages at the recorded rate with a short one.
QUEUE_DEPTH = 1000
CLOCK_TOPIC = '/clock'
# Topics every node publishes and nothing in the graph needs to hear from a replay.
INFRASTRUCTURE = ('/rosout', '/parameter_events')
# The robot-facing contract: what a replay into a live system must reach first.
ROBOT_FACING = ('odom', 'colour', 'cmd_vel')
# A looped pass lasts at least this long (s): a bag whose selected messages all lie at one
# instant must not spin.
MIN_PASS_S = 1.0


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog='replay', description=__doc__.split('\n')[0],
        epilog='control while playing: services ~/pause, ~/resume, ~/toggle_paused, '
        '~/is_paused, ~/play_next (std_srvs/Trigger); parameters rate, seek (s from the '
        "bag's start), seek_episode and burst (N messages, while paused), e.g. "
        '`ros2 param set /replay rate 2.0`')
    parser.add_argument('bag', help='bag folder or .mcap file')
    parser.add_argument('--rate', type=float, default=1.0, help='speed factor (default 1)')
    parser.add_argument('--loop', action='store_true',
                        help='start again at the end; every pass sends the latched state first '
                        f'and lasts the bag time it covers (at least {MIN_PASS_S:.0f} s)')
    parser.add_argument('--topics', nargs='+', default=None, metavar='T',
                        help='only these topics (recorded names)')
    parser.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                        help='skip the first S seconds of the bag')
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help='play only S seconds of bag time from the start offset '
                        "(ros2 bag play's --playback-duration; default: to the end)")
    parser.add_argument('--episode', metavar='K', default=None,
                        help='play only these episodes of the `bag episodes` table: K, K-L or '
                        'a comma list (back to back, latched state first); an indexed jump '
                        'when the bag stores its episode index')
    parser.add_argument('--successful', action='store_true',
                        help='play only successful episodes (of --episode, if given)')
    parser.add_argument('--robot', metavar='NS', default=None,
                        help='the robot namespace of --episode/--successful (needed when the '
                        'bag has several)')
    parser.add_argument('--clock', type=float, nargs='?', const=40.0, default=0.0, metavar='HZ',
                        help='publish /clock from bag time at HZ (default 40 when given); it '
                        'wins over a recorded /clock, which is then not played (without '
                        '--clock a recorded /clock is played as recorded)')
    parser.add_argument('--remap', nargs='+', default=[], metavar='OLD:=NEW',
                        help='publish a recorded topic under another name')
    parser.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                        help='before starting, wait until the topics that matter have N '
                        'subscribers: those of --wait-topics, else the robot-facing ones '
                        '(odom, colour, cmd_vel) that are played, else every played topic '
                        'but /rosout and /parameter_events (and /clock with --clock)')
    parser.add_argument('--wait-topics', nargs='+', default=None, metavar='T',
                        help='the topics --wait-for-subscribers waits for (recorded names)')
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
    try:
        args.episode = None if args.episode is None else parse_selection(args.episode)
    except ValueError as exc:
        parser.error(str(exc))
    by_episode = args.episode is not None or args.successful
    if by_episode and (args.start_offset or args.duration is not None):
        parser.error('--episode/--successful choose the time span: no --start-offset or '
                     '--duration with them')
    if args.robot is not None and not by_episode:
        parser.error('--robot goes with --episode or --successful')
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
        unknown = [t for t in selected + (args.wait_topics or []) if t not in topics]
        if unknown:
            raise BagError(bag.path, f'no topic {", ".join(unknown)} in this bag')
        if args.clock > 0 and CLOCK_TOPIC in selected:
            selected.remove(CLOCK_TOPIC)
            self.get_logger().warn('--clock: publishing bag time on /clock; the recorded '
                                   '/clock is not played')
        self.publishers_by_topic = {}
        self.latched = bag.latched_topics & set(selected)
        for name in selected:
            info = topics[name]
            qos = adapt_offer_to_recorded(info.offered_qos_profiles, QUEUE_DEPTH)
            if qos.latched:
                qos = replace(qos, depth=1)
            msg_type = message_class(info.type, bag.path, name)
            self.publishers_by_topic[name] = self.create_publisher(
                msg_type, args.remap.get(name, name), qos_to_rclpy(qos))
        self.clock_publisher = None
        if args.clock > 0:
            from rosgraph_msgs.msg import Clock
            self.clock_publisher = self.create_publisher(Clock, CLOCK_TOPIC, 1)
        self.windows = playback_windows(bag, args)
        self.control = PlaybackControl(self.windows[0].start_ns, args.rate, args.start_paused,
                                       time.monotonic())
        self.published_state: dict = {}
        self.count = 0
        self._episodes = None
        # Control as ros2 bag play's, with standard types only: std_srvs/Trigger services, and
        # parameters for what takes a number (`ros2 param set /replay rate 2.0`). Bag time
        # stands still while paused and playback continues where it stopped.
        self.services_executor = SingleThreadedExecutor(context=self.context)
        self.services_executor.add_node(self)
        self.create_service(Trigger, '~/pause', lambda req, res: self._set_paused(True, res))
        self.create_service(Trigger, '~/resume', lambda req, res: self._set_paused(False, res))
        self.create_service(Trigger, '~/toggle_paused',
                            lambda req, res: self._set_paused(not self.control.paused, res))
        self.create_service(Trigger, '~/is_paused', self._is_paused)
        self.create_service(Trigger, '~/play_next', self._play_next)
        for name, default in (('rate', float(args.rate)), ('seek', 0.0), ('seek_episode', 0),
                              ('burst', 0)):
            self.declare_parameter(name, default)
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _set_paused(self, paused: bool, response):
        if paused:
            self.control.pause(time.monotonic())
        else:
            self.control.resume(time.monotonic())
        return self._is_paused(None, response)

    def _is_paused(self, _request, response):
        paused = self.control.paused
        response.success, response.message = paused, 'paused' if paused else 'playing'
        return response

    def _play_next(self, _request, response):
        response.success = self.control.step(1)
        response.message = 'next message' if response.success else 'not paused'
        return response

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        """rate (live speed factor), seek (s from the bag's start), seek_episode (K), burst (N
        messages at once, while paused); all checked before any is applied."""
        actions = []
        meta = self.bag.metadata
        for p in parameters:
            if p.name == 'rate':
                if not p.value > 0:
                    return SetParametersResult(successful=False,
                                               reason=f'rate must be > 0, got {p.value}')
                actions.append(lambda v=p.value: self.control.set_rate(v, time.monotonic()))
            elif p.name == 'seek':
                if not 0 <= p.value <= meta.duration_ns / 1e9:
                    return SetParametersResult(
                        successful=False, reason=f'seek {p.value} s is not in the bag (0 to '
                                                 f'{meta.duration_ns / 1e9:.3f} s)')
                target = meta.starting_time_ns + int(p.value * 1e9)
                actions.append(lambda t=target: self.control.seek(t))
            elif p.name == 'seek_episode':
                try:
                    target = self._episode_start(int(p.value))
                except BagError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
                actions.append(lambda t=target: self.control.seek(t))
            elif p.name == 'burst':
                if not self.control.paused or p.value < 1:
                    return SetParametersResult(
                        successful=False, reason='burst takes N >= 1 messages, while paused')
                actions.append(lambda n=p.value: self.control.step(n))
        for action in actions:
            action()
        return SetParametersResult(successful=True)

    def _episode_start(self, number: int) -> int:
        """Where episode ``number`` (of --robot) starts among the windows played."""
        if self._episodes is None:
            self._episodes = bag_episodes(self.bag)[0]
        [episode] = select(self._episodes, [(number, number)], False, self.args.robot,
                           self.bag.path)
        meta = self.bag.metadata
        start = episode_window(episode, meta.starting_time_ns, meta.end_time_ns).start_ns
        if not any(w.start_ns <= start <= w.end_ns or w.label.endswith(f' episode {number}')
                   for w in self.windows):
            raise BagError(self.bag.path, f'episode {number} is not among those played')
        return start

    def wait_topics(self) -> list[str]:
        """The topics --wait-for-subscribers waits for (see its help)."""
        if self.args.wait_topics:
            return [t for t in self.args.wait_topics if t in self.publishers_by_topic]
        played = list(self.publishers_by_topic)
        robot = [t for t in played if t.rsplit('/', 1)[-1] in ROBOT_FACING]
        return robot or [t for t in played if t not in INFRASTRUCTURE]

    def wait_for_subscribers(self) -> None:
        count, deadline = self.args.wait_for_subscribers, time.monotonic() + \
            self.args.wait_timeout
        publishers = {t: self.publishers_by_topic[t] for t in self.wait_topics()}
        if self.clock_publisher is not None:
            publishers[CLOCK_TOPIC] = self.clock_publisher
        while count > 0:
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

    def wait_while_paused(self) -> bool:
        """Serve the services until resumed or a step is asked for (False: stop or seek)."""
        while self.control.paused and not self.control.steps and self.context.ok() and \
                not self.control.seek_pending:
            self.services_executor.spin_once(timeout_sec=0.05)
        return self.context.ok() and not self.control.seek_pending

    def wait_until(self, log_time_ns: int, message: bool = True) -> str:
        """Serve the services and publish /clock until bag time ``log_time_ns`` is due.

        Returns 'due', 'seek' (a seek was asked for) or 'stop' (shutdown)."""
        clock_period = 1.0 / self.args.clock if self.clock_publisher else None
        next_clock = served = time.monotonic()
        while True:
            if not self.context.ok():
                return 'stop'
            if self.control.seek_pending:
                return 'seek'
            now = time.monotonic()
            if now - served >= 0.05:     # the services, also at high rates
                self.services_executor.spin_once(timeout_sec=0.0)
                served = time.monotonic()
                continue
            if clock_period is not None and now >= next_clock and not self.control.paused:
                self.publish_clock(self.control.bag_time(now))
                next_clock = now + clock_period
            wait = self.control.due(log_time_ns, now, message)
            if wait == 0.0:
                return 'due'
            timeout = 0.05 if wait is None else min(0.05, wait)
            if clock_period is not None:
                timeout = min(timeout, max(0.0, next_clock - now))
            self.services_executor.spin_once(timeout_sec=timeout)
            served = time.monotonic()

    def play_window(self, window: PlaybackWindow, last: bool) -> str:
        """Latched state (what changed), then the window's messages on time.

        Returns 'done', 'seek' or 'stop' (as :meth:`wait_until`)."""
        if window.label:
            self.get_logger().info(f'playing {window.label}')
        state = self.bag.latched_state(self.latched, window.start_ns)
        if not self.wait_while_paused():
            return 'seek' if self.context.ok() else 'stop'
        for message in changed_state(state, self.published_state):
            self.publishers_by_topic[message.topic].publish(message.data)
            self.count += 1
        self.control.start_window(window.start_ns, time.monotonic())
        progress = Progress(window.duration_s)
        timed = WithoutState(state, self.bag.messages(self.publishers_by_topic,
                                                      window.start_ns, window.end_ns))
        for message in timed:
            outcome = self.wait_until(message.log_time)
            if outcome != 'due':
                return outcome
            self.publishers_by_topic[message.topic].publish(message.data)
            self.count += 1
            progress.show((message.log_time - window.start_ns) / 1e9, self.count)
        if not last:    # the pass lasts the bag time it covers
            end = window.end_ns
            if self.args.loop:
                end = max(end, window.start_ns + int(MIN_PASS_S * self.control.rate * 1e9))
            outcome = self.wait_until(end, message=False)
            if outcome != 'due':
                return outcome
        progress.show(window.duration_s, self.count, force=True)
        return 'done'

    def play(self) -> int:
        self.wait_for_subscribers()
        while self.context.ok():
            self.published_state = {}       # latched state first on every pass
            windows = list(self.windows)
            while windows:
                window = windows.pop(0)
                outcome = self.play_window(window, last=not windows and not self.args.loop)
                if outcome == 'seek':
                    windows = windows_from(self.windows, self.control.take_seek())
                elif outcome == 'stop':
                    break
            if not self.args.loop:
                break
        for publisher in self.publishers_by_topic.values():
            publisher.wait_for_all_acked(Duration(seconds=5.0))
        if sys.stderr.isatty():
            sys.stderr.write('\n')
        return self.count


def playback_windows(bag: BagReader, args: argparse.Namespace) -> list[PlaybackWindow]:
    """The spans of bag time to play: episodes, or ``--start-offset``/``--duration``."""
    meta = bag.metadata
    if args.episode is not None or args.successful:
        episodes, _indexed = bag_episodes(bag)
        chosen = select(episodes, args.episode, args.successful, args.robot, bag.path)
        return [episode_window(e, meta.starting_time_ns, meta.end_time_ns) for e in chosen]
    start_ns = meta.starting_time_ns + int(args.start_offset * 1e9)
    if start_ns > meta.end_time_ns:
        raise BagError(bag.path, f'--start-offset {args.start_offset} s is past the end of the '
                                 f'bag ({meta.duration_ns / 1e9:.3f} s)')
    end_ns = meta.end_time_ns if args.duration is None else \
        min(meta.end_time_ns, start_ns + int(args.duration * 1e9))
    return [PlaybackWindow(start_ns, end_ns)]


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


def make_player(args: argparse.Namespace) -> Player:
    bag = BagReader(args.bag)
    for problem in bag.problems:
        print(f'replay: warning: {problem}', file=sys.stderr)
    return Player(bag, args)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv if argv is None else argv
    # Split by hand: rcl would take our `--remap old:=new` for a (deprecated) ROS remap rule.
    cut = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    args = parse_args(argv[1:cut])
    viewer = start_viewer(args.view, argv[cut:]) if args.view is not None else None

    def play(player: Player, stop_requested) -> None:
        if viewer is not None:
            wait_for_viewer_client(player)
        count = player.play()
        player.get_logger().info(f'published {count} messages from {player.bag.path}')

    try:
        # A bad bag: one line 'replay: error: <file>: <problem>' and exit status 1, as every
        # bag command (docs/sapientino_bag.md); Ctrl-C stops cleanly (status 0).
        run_node('replay: error', lambda: make_player(args), argv[:1] + argv[cut:],
                 config_errors=(BagError,), config_status=1, spin=play,
                 close=lambda player, interrupted: player.services_executor.shutdown())
    finally:
        if viewer is not None:
            stop_viewer(viewer)
