"""`bag episodes`: the per-episode table and the trajectory PNG from recorded topics."""

import subprocess
import sys

from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray, String

from sapientino_bag.episodes import episodes_from_messages, format_table
from sapientino_bag.mcap_writer import BagWriter, TopicSpec
from sapientino_contract.dfa_step import encode_dfa_step

T0 = 1_700_000_000_000_000_000
# (episode, colour of each step 0..n); the DFA accepts after red then blue
RUNS = [(0, ['', 'red', '', 'blue']), (1, ['green', '', ''])]


def step_record(episode, step, success, reward):
    # a two-state DFA: 0 -> 1 with this reward; state 1 absorbing
    table = [(1, reward, success, success), (1, 0.0, success, success)]
    return Float64MultiArray(data=encode_dfa_step(episode, step, 0, 1, reward, success, success,
                                                  table))


def recorded_run(folder):
    with BagWriter(folder) as writer:
        for name, kind in (('/map', 'nav_msgs/msg/OccupancyGrid'),
                           ('/robot1/odom', 'nav_msgs/msg/Odometry'),
                           ('/robot1/colour', 'std_msgs/msg/String'),
                           ('/robot1/dfa/step', 'std_msgs/msg/Float64MultiArray')):
            writer.add_topic(TopicSpec(name, kind))
        grid = OccupancyGrid()
        grid.info.width, grid.info.height, grid.info.resolution = 4, 3, 1.0
        grid.data = [0] * 11 + [100]
        t = T0
        writer.write('/map', serialize_message(grid), t)
        for episode, colours in RUNS:
            for step, colour in enumerate(colours):
                odom = Odometry()
                odom.pose.pose.position.x = float(step)
                odom.pose.pose.position.y = float(episode)
                last = step == len(colours) - 1
                success = float(last and episode == 0)
                for topic, msg in (('/robot1/odom', odom), ('/robot1/colour', String(data=colour)),
                                   ('/robot1/dfa/step',
                                    step_record(episode, step, success, 1.0 if step else 9.0))):
                    t += 1_000_000
                    writer.write(topic, serialize_message(msg), t)


def test_episode_table_from_decoded_messages():
    class Msg:
        def __init__(self, data):
            self.data = data

    stream = [('/colour', 0, Msg('red')), ('/dfa/step', 1, step_record(3, 0, 0.0, 5.0)),
              ('/colour', 2, Msg('')), ('/dfa/step', 3, step_record(3, 1, 1.0, -0.5))]
    [episode] = episodes_from_messages(stream)
    assert (episode.namespace, episode.episode, episode.steps) == ('/', 3, 1)
    assert episode.episode_return == -0.5 and episode.success and episode.colours == ['red']
    assert 'success rate 1.00' in format_table([episode])


def test_bag_episodes_prints_the_table_and_draws_the_png(tmp_path):
    recorded_run(tmp_path / 'run')
    png = tmp_path / 'run.png'
    result = subprocess.run([sys.executable, '-c', 'from sapientino_bag.bag_cli import main; '
                             'main()', 'episodes', str(tmp_path / 'run'), '--png', str(png)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == 'robot /robot1'
    assert lines[2].split() == ['0', '3', '3.000', 'yes', 'red', 'blue']
    assert lines[3].split() == ['1', '2', '2.000', 'no', 'green']
    assert '2 episodes, success rate 0.50' in result.stdout
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > 5000
