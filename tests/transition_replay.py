"""The alignment proof shared by the agent tests: stored transitions against the robot's own
streams, replayed through the DFA.

``transitions.csv`` (agent_node ``record_transitions:=true``) holds every real transition the
agent stored. Each one must be exactly the robot's step: ``obs`` / ``next_obs`` the features of
the simulator's odometry #k-1 / #k, and ``dfa_state`` / ``next_dfa_state`` / ``reward`` /
``terminal`` what the task's DFA gives for the simulator's colour event #k from the state the
earlier events led to. The streams come from the test's own subscriptions or from a bag the
system recorded (:func:`robot_steps_from_bag`).
"""

from __future__ import annotations

import numpy as np
import pytest

from sapientino_contract.features import Extent, odometry_features


def features_of(odom_msg, extent: Extent) -> np.ndarray:
    q = odom_msg.pose.pose.orientation
    yaw = float(np.arctan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y ** 2 + q.z ** 2)))
    return odometry_features(odom_msg.pose.pose.position.x, odom_msg.pose.pose.position.y, yaw,
                             odom_msg.twist.twist.linear.x, extent)


def floats(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split()])


def episodes_of(rows: list[dict]) -> list[list[dict]]:
    """Rows split into episodes: per robot, a new episode where ``step`` starts again at 1
    (a restarted monitor numbers its episodes from the start again)."""
    episodes, current = [], {}
    for row in rows:
        robot = row['robot']
        if int(row['step']) == 1 or robot not in current:
            current[robot] = []
            episodes.append(current[robot])
        current[robot].append(row)
    return episodes


def check_episode(task, steps: list[dict], events: list[str], features: list[np.ndarray],
                  decision: int, max_episode_steps: int | None = None,
                  may_be_cut: bool = False) -> None:
    """One episode's rows (steps 1..L) against events #0..#L and odometry features #0..#L."""
    assert len(events) == len(features) == len(steps) + 1
    u = task.step(task.initial, events[0] or None).u_next
    for k, row in enumerate(steps, start=1):
        expected = task.step(u, events[k] or None)
        assert int(row['step']) == k
        assert int(row['dfa_state']) == u
        assert int(row['next_dfa_state']) == expected.u_next
        assert float(row['reward']) == pytest.approx(expected.reward, abs=1e-12)
        assert (row['terminal'] == 'True') == expected.terminal
        np.testing.assert_allclose(floats(row['obs']), features[k - 1], atol=1e-6)
        np.testing.assert_allclose(floats(row['next_obs']), features[k], atol=1e-6)
        assert int(row['stored']) == decision
        u = expected.u_next
    if not may_be_cut and max_episode_steps is not None:
        assert steps[-1]['terminal'] == 'True' or len(steps) == max_episode_steps


def robot_steps_from_bag(bag: str, namespace: str, extent: Extent
                         ) -> list[tuple[np.ndarray, str]]:
    """The simulator's steps as a bag recorded them: (odometry features, colour event) pairs.

    The simulator publishes ``odom`` then ``colour`` for each step, so in publication (source
    time) order every odometry message is followed by its colour; a step whose colour is missing
    (the simulator was killed between the two) is left out. Steps of every simulator process
    that ran (a respawned one continues the stream)."""
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    from sapientino_bag.bag_reader import BagReader

    prefix = f'/{namespace}' if namespace else ''
    odom_topic, colour_topic = f'{prefix}/odom', f'{prefix}/colour'
    messages = sorted(BagReader(bag).messages([odom_topic, colour_topic]),
                      key=lambda m: m.publish_time)
    steps, pending = [], None
    for message in messages:
        if message.topic == odom_topic:
            pending = features_of(deserialize_message(message.data, Odometry), extent)
        elif pending is not None:
            steps.append((pending, deserialize_message(message.data, String).data))
            pending = None
    return steps


def check_against_stream(task, rows: list[dict], steps: list[tuple[np.ndarray, str]],
                         decision: int, max_episode_steps: int) -> int:
    """Every episode of ``rows`` is a window of the robot's recorded ``steps``, and replays
    through the DFA; returns how many episodes were cut (ended neither by the task nor by the
    time limit, as when a peer died). The window is found by the odometry itself."""
    features = np.array([f for f, _ in steps])
    cut = 0
    for episode in episodes_of(rows):
        obs = np.array([floats(r['obs']) for r in episode] + [floats(episode[-1]['next_obs'])])
        n = len(obs)
        starts = [i for i in range(len(steps) - n + 1)
                  if np.allclose(features[i:i + n], obs, atol=1e-6)]
        assert starts, (f'episode of robot {episode[0]["robot"]!r} (monitor episode '
                        f'{episode[0]["monitor_episode"]}, {len(episode)} steps) matches no '
                        f'run of recorded odometry')
        i = starts[0]
        ended = episode[-1]['terminal'] == 'True' or len(episode) == max_episode_steps
        cut += not ended
        check_episode(task, episode, [e for _, e in steps[i:i + n]], list(features[i:i + n]),
                      decision, max_episode_steps, may_be_cut=True)
    return cut


def check_chained(rows: list[dict]) -> None:
    """Within each episode, step k+1 starts where step k ended (observation and DFA state):
    a stale or doubled odometry message would break the chain."""
    for episode in episodes_of(rows):
        for k, (row, nxt) in enumerate(zip(episode, episode[1:]), start=1):
            assert int(row['step']) == k and int(nxt['step']) == k + 1
            np.testing.assert_allclose(floats(nxt['obs']), floats(row['next_obs']), atol=1e-6)
            assert int(nxt['dfa_state']) == int(row['next_dfa_state'])
