"""How long replay takes to reach episode K: the stored episode index vs. a scan.

Writes a synthetic bag shaped like a long ./run.sh recording (latched map and task, then per
step odometry, colour, dfa/step and cmd_vel, 1 ms apart), with the episode index stored as the
recorder stores it, then times what `replay --episode K` does before its first message: the
episode table, the latched state at the episode's start and the first message of its range;
against the same from a scan (table from decoding every record, and a read from the start up
to the episode). Run: python bench/episode_seek.py [--episodes 400] [--steps 150]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray, String
from geometry_msgs.msg import Twist

from sapientino_bag.bag_reader import BagReader
from sapientino_bag.episode_index import RECORD_NAME, episode_window, scan_episodes, to_record
from sapientino_bag.episodes import EpisodeTable
from sapientino_bag.mcap_writer import BagWriter, TopicSpec
from sapientino_bag.qos_profile import QosProfile

T0 = 1_700_000_000_000_000_000
MS = 1_000_000
LATCHED = QosProfile(history='keep_last', depth=1, durability='transient_local')


def write_bag(folder: Path, episodes: int, steps: int) -> int:
    table = EpisodeTable()
    odom, twist = serialize_message(Odometry()), serialize_message(Twist())
    with BagWriter(folder, file_metadata=lambda: {RECORD_NAME: to_record(table.episodes())}) \
            as writer:
        for name, kind in (('/map', 'std_msgs/msg/String'),
                           ('/dfa/description', 'std_msgs/msg/String')):
            writer.add_topic(TopicSpec(name, kind, [LATCHED]))
        for name, kind in (('/odom', 'nav_msgs/msg/Odometry'), ('/colour', 'std_msgs/msg/String'),
                           ('/dfa/step', 'std_msgs/msg/Float64MultiArray'),
                           ('/cmd_vel', 'geometry_msgs/msg/Twist')):
            writer.add_topic(TopicSpec(name, kind))
        t = T0 + 5000 * MS
        writer.write('/map', serialize_message(String(data='map')), t)
        writer.write('/dfa/description', serialize_message(String(data='{}')), t + 1)
        for episode in range(1, episodes + 1):
            for step in range(steps + 1):
                writer.write('/odom', odom, t)
                colour = String(data='')
                writer.write('/colour', serialize_message(colour), t + 1)
                table.add('/colour', t + 1, colour)
                record = Float64MultiArray(data=[episode, step, 0, 0, -0.01, step == steps, 0])
                writer.write('/dfa/step', serialize_message(record), t + 2)
                table.add('/dfa/step', t + 2, record)
                writer.write('/cmd_vel', twist, t + 3)
                t += MS
    return 2 + 4 * episodes * (steps + 1)


def to_first_message(bag: BagReader, episodes, number: int) -> float:
    started = time.perf_counter()
    meta = bag.metadata
    window = episode_window(next(e for e in episodes if e.episode == number),
                            meta.starting_time_ns, meta.end_time_ns)
    bag.latched_state(bag.latched_topics, window.start_ns)
    next(bag.messages(None, window.start_ns, window.end_ns))
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--episodes', type=int, default=400)
    parser.add_argument('--steps', type=int, default=150)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / 'bag'
        count = write_bag(folder, args.episodes, args.steps)
        size = sum(f.stat().st_size for f in folder.glob('*.mcap'))
        print(f'bag: {count} messages, {size / 2**20:.1f} MiB, {args.episodes} episodes')
        for number in (1, args.episodes // 2, args.episodes):
            started = time.perf_counter()
            bag = BagReader(folder)
            episodes = bag.episode_index()
            indexed = time.perf_counter() - started + to_first_message(bag, episodes, number)
            started = time.perf_counter()
            bag = BagReader(folder)
            episodes = scan_episodes(bag, trajectories=False)   # as replay scans
            scan_table = time.perf_counter() - started
            window = episode_window(episodes[number - 1], bag.metadata.starting_time_ns,
                                    bag.metadata.end_time_ns)
            started = time.perf_counter()
            for message in bag.messages():       # what a replay without ranges reads first
                if message.log_time >= window.start_ns:
                    break
            scan_read = time.perf_counter() - started
            print(f'episode {number:>4}: indexed {indexed * 1000:7.1f} ms   scan: table '
                  f'{scan_table * 1000:7.1f} ms + reading up to it {scan_read * 1000:7.1f} ms')


if __name__ == '__main__':
    main()
