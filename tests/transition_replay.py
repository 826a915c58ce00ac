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
                  may_be_cut: bool = False, first_step: int = 1) -> None:
    """One episode's rows (steps 1..L) against events #0..#L and odometry features #0..#L.

    ``first_step`` > 1: the rows from that step on, against the events and features from the
    step before it on (the episode's head is not in the stream); the DFA state it starts from is
    then the first row's own."""
    assert len(events) == len(features) == len(steps) + 1
    u = (task.step(task.initial, events[0] or None).u_next if first_step == 1
         else int(steps[0]['dfa_state']))
    for j, row in enumerate(steps, start=1):  # row j: events and features #j-1 -> #j
        expected = task.step(u, events[j] or None)
        assert int(row['step']) == first_step + j - 1
        assert int(row['dfa_state']) == u
        assert int(row['next_dfa_state']) == expected.u_next
        assert float(row['reward']) == pytest.approx(expected.reward, abs=1e-12)
        assert (row['terminal'] == 'True') == expected.terminal
        np.testing.assert_allclose(floats(row['obs']), features[j - 1], atol=1e-6)
        np.testing.assert_allclose(floats(row['next_obs']), features[j], atol=1e-6)
        assert int(row['stored']) == decision
        u = expected.u_next
    if not may_be_cut and max_episode_steps is not None:
        assert steps[-1]['terminal'] == 'True' or len(steps) + first_step - 1 == max_episode_steps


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
                         decision: int, max_episode_steps: int, lost_heads: int = 0
                         ) -> tuple[int, int]:
    """Every episode of ``rows`` is a window of the robot's recorded ``steps``, and replays
    through the DFA; returns how many episodes were cut (ended neither by the task nor by the
    time limit, as when a peer died) and how many lost their head. The window is found by the
    odometry itself.

    ``lost_heads``: at most this many episodes may begin before the stream does -- their first
    (at most :data:`MAX_LOST_HEAD`) steps missing from the bag, the rest a window of it. A
    respawned simulator's first episode can: the recorder's subscription matches the new
    process's publisher a moment after the agent's does, and a volatile publisher's samples
    from before a match are not delivered to it."""
    features = np.array([f for f, _ in steps])
    cut = headless = 0
    for episode in episodes_of(rows):
        obs = np.array([floats(r['obs']) for r in episode] + [floats(episode[-1]['next_obs'])])
        head = 0
        for head in range(0, min(MAX_LOST_HEAD, len(episode) - 1) + 1):
            n = len(obs) - head
            starts = [i for i in range(len(steps) - n + 1)
                      if np.allclose(features[i:i + n], obs[head:], atol=1e-6)]
            if starts or head >= (MAX_LOST_HEAD if headless < lost_heads else 0):
                break
        assert starts, (f'episode of robot {episode[0]["robot"]!r} (monitor episode '
                        f'{episode[0]["monitor_episode"]}, {len(episode)} steps) matches no '
                        f'run of recorded odometry'
                        + (f' (nor with its first {MAX_LOST_HEAD} steps left out)'
                           if headless < lost_heads else '')
                        + f'; {_longest_matches(features, obs)}')
        headless += head > 0
        i = starts[0]
        ended = episode[-1]['terminal'] == 'True' or len(episode) == max_episode_steps
        cut += not ended
        check_episode(task, episode[head:], [e for _, e in steps[i:i + n]],
                      list(features[i:i + n]), decision, max_episode_steps, may_be_cut=True,
                      first_step=head + 1)
    return cut, headless


def _longest_matches(features: np.ndarray, obs: np.ndarray) -> str:
    """How much of an unmatched episode the stream holds: its longest matching head and tail."""
    def longest(part) -> int:
        return max((k for k in range(1, len(obs) + 1) for i in range(len(features) - k + 1)
                    if np.allclose(features[i:i + k], part(k), atol=1e-6)), default=0)
    return (f'longest head in the stream {longest(lambda k: obs[:k])} of {len(obs)} '
            f'observations, longest tail {longest(lambda k: obs[len(obs) - k:])}')


#: The most steps an episode's head may be missing from a stream (:func:`check_against_stream`).
MAX_LOST_HEAD = 3


def check_chained(rows: list[dict]) -> None:
    """Within each episode, step k+1 starts where step k ended (observation and DFA state):
    a stale or doubled odometry message would break the chain."""
    for episode in episodes_of(rows):
        for k, (row, nxt) in enumerate(zip(episode, episode[1:]), start=1):
            assert int(row['step']) == k and int(nxt['step']) == k + 1
            np.testing.assert_allclose(floats(nxt['obs']), floats(row['next_obs']), atol=1e-6)
            assert int(nxt['dfa_state']) == int(row['next_dfa_state'])
