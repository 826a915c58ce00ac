"""``ns/agent/q_values``: the Q-values of the state each action was chosen in, for watching.

Part of the node side of ``agent_node`` (it holds rclpy publishers); the wire format is
:mod:`sapientino_contract.q_values`. One message per action sent on ``ns/cmd_vel``: the DFA
state, the action, whether the episode is greedy, and the values the action was chosen from --
the policy network's in greedy episodes, the online network's in training ones (where the
action may be an exploratory one). The values are computed again for the message (one forward
pass of one row) and only while the topic has a subscriber: nobody watching costs one
subscription count per action. Parameter ``q_values`` (default true) switches the topics off.
"""

from __future__ import annotations

import numpy as np

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float32MultiArray, MultiArrayDimension

from sapientino_contract.q_values import DIM_LABEL, HEADER_LENGTH, encode_q_values

TOPIC = 'agent/q_values'
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


class QValuePublisher:
    """One ``agent/q_values`` publisher per robot namespace (none when ``enabled`` is false).

    ``topic_of(robot, name)`` makes the robot's topic name (the node's namespacing rule)."""

    def __init__(self, node: Node, robots, topic_of, enabled: bool = True) -> None:
        self.publishers = {name: node.create_publisher(Float32MultiArray,
                                                       topic_of(name, TOPIC), QOS)
                           for name in robots} if enabled else {}

    def watched(self, robot: str) -> bool:
        publisher = self.publishers.get(robot)
        return publisher is not None and publisher.get_subscription_count() > 0

    def publish(self, robot: str, learner, features: np.ndarray, dfa_state: int, action: int,
                greedy: bool) -> None:
        """The values of ``(features, dfa_state)`` that ``action`` was chosen from; nothing
        when nobody subscribes."""
        if not self.watched(robot):
            return
        obs, u = np.asarray(features, dtype=np.float32)[None], np.array([int(dfa_state)])
        values = (learner.policy_values if greedy else learner.q_values)(obs, u)[0]
        msg = Float32MultiArray()
        msg.layout.data_offset = HEADER_LENGTH
        msg.layout.dim = [MultiArrayDimension(label=DIM_LABEL, size=len(values),
                                              stride=len(values))]
        msg.data = encode_q_values(dfa_state, action, greedy, values)
        self.publishers[robot].publish(msg)
