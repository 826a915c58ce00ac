"""Replaying only the robot-facing topics of a recording into a live monitor reproduces its DFA.

A lockstep run is recorded (sim_node, monitor_node and recorder_node as processes; this test is
the agent: it drives the robot along fixed action lists, one of them the planner's shortest
blue-then-green path), the recording graph is stopped, and a fresh ``monitor_node`` with the
same task gets the robot topics back from ``replay BAG --episode K --topics /odom /colour
/cmd_vel``. Episode boundaries are made deterministic by replaying one episode at a time (the
episode index the recorder stored in the bag) and calling the monitor's ``dfa/reset`` until its
episode number is the recorded one before each. Every reproduced ``dfa/step`` record (episode,
step, u, u_next, reward, flags and the counterfactual table) must equal the recorded one exactly.
A bag recorded by ``./run.sh`` in this test session and the committed ``bags/sample`` (recorded
before the index existed: the table comes from a scan) get the same check.
"""

from __future__ import annotations

import csv
import json
import signal
from pathlib import Path

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from crm_agent.twist import Action, action_to_twist
from sapientino_bag.bag_reader import BagReader
from sapientino_bag.episode_index import bag_episodes
from run_sh_bag import run_sh_bag, wait_answered  # noqa: F401
from sapientino_launch.process_group import ros_args

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / 'bags' / 'sample'
STEP_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
ROBOT_TOPICS = ('/odom', '/colour')      # what the monitor consumes
REPLAYED = ('/odom', '/colour', '/cmd_vel')     # the robot-facing contract
TASK = 'blue,green'
L, F, R, N = Action.LEFT, Action.FORWARD, Action.RIGHT, Action.NOP
# sapientino_sim.planner.plan(map2_easy, blue,green): blue entered at step 11, green at 31.
SHORTEST = [L, L, F, F, F, L, F, R, R, R, R, R, F, R, F, F, F, F, F, R,
            F, F, F, F, F, F, F, F, F, F, R]
EPISODES = [SHORTEST, SHORTEST[:14] + [N] * 6, [N] * 8]


def finished(ros_graph, proc) -> None:
    """A child that ended as it should: no longer part of the harness' liveness checks."""
    ros_graph.group.processes.remove(proc)


def stop(ros_graph, proc) -> None:
    proc.popen.send_signal(signal.SIGINT)
    assert proc.popen.wait(20) == 0, f'{proc.name} did not exit cleanly on SIGINT'
    finished(ros_graph, proc)


def subscribed_by(ros_graph, topic: str, node_name: str) -> bool:
    return any(info.node_name == node_name
               for info in ros_graph.node.get_subscriptions_info_by_topic(topic))


def drive_lockstep(ros_graph, episodes: list[list[Action]], monitor_reset, sim_reset) -> list:
    """Be the agent: reset (monitor, then sim) and step each action list in lockstep."""
    g = ros_graph
    cmd = g.node.create_publisher(Twist, 'cmd_vel', STEP_QOS)
    odom = g.collect(Odometry, 'odom', STEP_QOS)
    records = g.collect(Float64MultiArray, 'dfa/step', STEP_QOS)
    # Everything matched before the first step: the sim's step 0 is not published again.
    for topic in ('/odom', '/colour', '/dfa/step', '/cmd_vel', '/dfa/description'):
        g.spin_until(lambda t=topic: subscribed_by(g, t, 'recorder'), 30,
                     f'the recorder to subscribe to {topic}')
    g.spin_until(lambda: subscribed_by(g, '/colour', 'monitor_node'), 30, 'monitor on colour')
    g.wait_matched(cmd)
    for actions in episodes:
        assert g.call(monitor_reset, Trigger.Request()).success
        n_odom, n_records = len(odom), len(records)
        assert g.call(sim_reset, Trigger.Request()).success
        for k in range(len(actions) + 1):
            g.spin_until(lambda k=k: len(odom) == n_odom + k + 1
                         and len(records) == n_records + k + 1, 20, f'step {k}')
            if k < len(actions):
                twist = action_to_twist(actions[k], odom[-1].twist.twist.linear.x)
                msg = Twist()
                msg.linear.x, msg.angular.z = twist.linear_x, twist.angular_z
                cmd.publish(msg)
    return [list(r.data) for r in records]


def colour_matches(monitor) -> int:
    """How many colour publishers ``monitor_node`` has said it matched (its log)."""
    return monitor.log_path.read_text(errors='replace').count('colour: publisher matched')


def recorded_episodes(bag: BagReader) -> list[tuple[int, list[list[float]], int, int]]:
    """Per recorded episode: (number, its dfa/step data, first and last robot-message log time).

    The robot topics come from one publisher (the sim), in publication order: each step is one
    odom and one colour, so an episode with n records owns the next 2 n robot messages.
    """
    records: dict[int, list[list[float]]] = {}
    for _, msg in bag.decoded(['/dfa/step']):
        records.setdefault(int(msg.data[0]), []).append(list(msg.data))
    robot = list(bag.messages(list(ROBOT_TOPICS)))
    episodes, used = [], 0
    for number, rows in records.items():
        assert [int(r[1]) for r in rows] == list(range(len(rows))), f'episode {number} steps'
        window = robot[used:used + 2 * len(rows)]
        assert sorted(m.topic for m in window) == sorted(list(ROBOT_TOPICS) * len(rows)), \
            f'episode {number}: the robot messages do not pair with its {len(rows)} records'
        episodes.append((number, rows, window[0].log_time, window[-1].log_time))
        used += len(window)
    assert used == len(robot), f'{len(robot) - used} robot messages after the last record'
    return episodes


def replay_into_fresh_monitor(ros_graph, bag_path: Path, task: str) -> None:
    """Replay each episode's robot-facing topics into a new monitor; compare its records."""
    g = ros_graph
    bag = BagReader(bag_path)
    episodes = recorded_episodes(bag)
    [(_, recorded_description)] = bag.decoded(['/dfa/description'])
    # Service clients before their servers start (see RosHarness.call).
    reset = g.node.create_client(Trigger, 'dfa/reset')
    resume = g.node.create_client(Trigger, '/replay/resume')
    is_paused = g.node.create_client(Trigger, '/replay/is_paused')
    monitor = g.start_node('monitor_replayed', 'automaton_monitor', 'monitor_node',
                           ros_args(params={'task': task, 'mode': 'lockstep'}))
    descriptions = g.collect(String, 'dfa/description', LATCHED_QOS)
    replayed_odom = g.collect(Odometry, 'odom', STEP_QOS)
    replayed_cmd = g.collect(Twist, 'cmd_vel', STEP_QOS)
    bag_start = bag.metadata.starting_time_ns
    records = g.collect(Float64MultiArray, 'dfa/step', STEP_QOS)
    g.spin_until(lambda: descriptions, 30, 'the fresh monitor\'s DFA description')
    assert descriptions[0].data == recorded_description.data, 'not the recorded task'

    indexed = {e.episode: e for e in bag_episodes(bag)[0]}
    episode_number = 0
    for index, (number, rows, first, last) in enumerate(episodes):
        while episode_number < number:
            episode_number = json.loads(g.call(reset, Trigger.Request()).message)['episode']
        assert episode_number == number, f'recorded episode {number} after {episode_number}'
        # the index's span of the episode holds its robot messages
        span = indexed[number]
        assert span.begin_ns <= first and last <= span.last_ns
        commands = len(list(bag.messages(['/cmd_vel'], max(span.begin_ns, bag_start),
                                         span.last_ns)))
        n_records, n_odom, n_cmd = len(records), len(replayed_odom), len(replayed_cmd)
        player = g.start_node(f'replay_{index}', 'sapientino_bag', 'replay', [
            str(bag_path), '--topics', *REPLAYED, '--wait-for-subscribers', '1',
            '--wait-topics', '/colour', '--start-paused', '--episode', str(number)])
        # Both sides of the match before the first message: the player waits until it sees the
        # monitor (--wait-for-subscribers); the monitor says when it sees the player.
        g.spin_until(lambda: colour_matches(monitor) > index, 30,
                     f'the monitor to match replay {index}')
        wait_answered(g, is_paused)
        assert not g.call(resume, Trigger.Request(), resend_every=2.0).success    # playing
        g.spin_until(lambda: player.popen.poll() is not None, 40, f'replay of episode {number}')
        assert player.popen.returncode == 0
        finished(g, player)
        g.spin_until(lambda: len(records) >= n_records + len(rows), 20,
                     f'{len(rows)} records of episode {number}')
        assert len(replayed_odom) - n_odom == len(rows)
        g.spin_until(lambda: len(replayed_cmd) - n_cmd == commands, 10, 'the cmd_vel replayed')
        reproduced = [list(r.data) for r in records[n_records:]]
        assert reproduced == rows, f'episode {number}: DFA records differ'
    stop(g, monitor)
    return episodes


def test_replayed_robot_topics_reproduce_the_recorded_dfa_states(ros_graph):
    g = ros_graph
    bag_path = g.tmp_path / 'bag'
    monitor_reset = g.node.create_client(Trigger, 'dfa/reset')   # before their servers
    sim_reset = g.node.create_client(Trigger, 'reset')
    recorder = g.start_node('recorder', 'sapientino_bag', 'recorder_node', ros_args(
        params={'output': str(bag_path), 'chunk_interval': 0.2}))
    sim = g.start_node('sim', 'sapientino_sim', 'sim_node',
                       ros_args(params={'map': 'map2_easy', 'mode': 'lockstep'}))
    monitor = g.start_node('monitor', 'automaton_monitor', 'monitor_node',
                           ros_args(params={'task': TASK, 'mode': 'lockstep'}))
    driven = drive_lockstep(g, EPISODES, monitor_reset, sim_reset)
    # A run that exercises the DFA: blue then green (success), blue only, nothing.
    assert driven[len(SHORTEST)][3] != driven[len(SHORTEST)][2] and driven[len(SHORTEST)][6]
    for proc in (sim, monitor, recorder):     # the recorder last, as run.sh does
        stop(g, proc)
    bag = BagReader(bag_path)
    assert [list(m.data) for _, m in bag.decoded(['/dfa/step'])] == driven
    assert bag.topics['/cmd_vel'].message_count == sum(map(len, EPISODES))

    episodes = replay_into_fresh_monitor(g, bag_path, TASK)
    assert [(n, len(rows)) for n, rows, _, _ in episodes] == \
        [(i + 1, len(a) + 1) for i, a in enumerate(EPISODES)]


def test_a_run_sh_recording_replays_to_the_same_dfa_states(ros_graph, run_sh_bag):
    assert bag_episodes(BagReader(run_sh_bag))[1], 'the recorder stored no episode index'
    episodes = replay_into_fresh_monitor(ros_graph, run_sh_bag, TASK)
    assert [n for n, _, _, _ in episodes] == [1, 2]


def test_a_run_sh_bag_holds_every_step_of_the_run_from_the_first(run_sh_bag):
    """The agent starts stepping only once the recorder has the step topics: every step of
    episodes.csv has its cmd_vel and dfa/step in the bag (a short run once ended before the
    recorder had found cmd_vel)."""
    run_dir = run_sh_bag.parent.parent / 'run'
    with open(run_dir / 'episodes.csv', newline='') as f:
        steps = sum(int(row['length']) for row in csv.DictReader(f))
    counts = BagReader(run_sh_bag).summaries[0].topics
    assert steps > 0
    for topic in ('/cmd_vel', '/odom', '/dfa/step'):
        assert topic in counts and counts[topic].message_count >= steps, (topic, steps)


def test_the_sample_recording_replays_to_the_same_dfa_states(ros_graph):
    episodes = replay_into_fresh_monitor(ros_graph, SAMPLE, TASK)
    assert len(episodes) >= 2
    # the sample shows the DFA moving (a colour of the task visited), not only step 0 states
    assert any(row[2] != row[3] for _, rows, _, _ in episodes for row in rows)
