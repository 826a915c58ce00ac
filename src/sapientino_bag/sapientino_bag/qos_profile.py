"""QoS profiles as rosbag2 stores them, and the recorder's choice of a QoS that matches offers.

No ROS here: the node converts ``rclpy.qos.QoSProfile`` to and from :class:`QosProfile`.
rosbag2 (metadata version 9, Jazzy) writes each publisher's offered profile with policy names as
strings (``keep_last``, ``reliable``, ``transient_local``, ``automatic``, ``unknown``) and
durations as ``{sec, nsec}``; "infinite" is RMW_DURATION_INFINITE = 2**63 - 1 ns.
"""

from __future__ import annotations

from dataclasses import dataclass

import yaml

from sapientino_bag import rosbag2_yaml

INFINITE_NS = 2**63 - 1
# Durations that older RMWs (Foxy) reported for "infinite"; rosbag2 reads them as infinite too.
_LEGACY_INFINITE = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF)}

HISTORY = ('system_default', 'keep_last', 'keep_all', 'unknown')
RELIABILITY = ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available')
DURABILITY = ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available')
LIVELINESS = ('system_default', 'automatic', 'deprecated', 'manual_by_topic', 'unknown',
              'best_available')


@dataclass(frozen=True)
class QosProfile:
    """One endpoint's QoS; policy names as in rosbag2's YAML, durations in nanoseconds."""

    history: str = 'keep_last'
    depth: int = 10
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = 'automatic'
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def to_rosbag2(self) -> dict:
        """The mapping rosbag2 writes for one profile (key order as rosbag2's)."""
        return {
            'history': self.history,
            'depth': self.depth,
            'reliability': self.reliability,
            'durability': self.durability,
            'deadline': _duration(self.deadline_ns),
            'lifespan': _duration(self.lifespan_ns),
            'liveliness': self.liveliness,
            'liveliness_lease_duration': _duration(self.liveliness_lease_duration_ns),
            'avoid_ros_namespace_conventions': self.avoid_ros_namespace_conventions,
        }

    @classmethod
    def from_rosbag2(cls, node: dict) -> 'QosProfile':
        """Parse one profile; integer policies (metadata version <= 8) are accepted too."""
        return cls(
            history=_policy(node.get('history', 'keep_last'), HISTORY),
            depth=int(node.get('depth', 10)),
            reliability=_policy(node.get('reliability', 'reliable'), RELIABILITY),
            durability=_policy(node.get('durability', 'volatile'), DURABILITY),
            deadline_ns=_nanoseconds(node.get('deadline')),
            lifespan_ns=_nanoseconds(node.get('lifespan')),
            liveliness=_policy(node.get('liveliness', 'automatic'), LIVELINESS),
            liveliness_lease_duration_ns=_nanoseconds(node.get('liveliness_lease_duration')),
            avoid_ros_namespace_conventions=bool(
                node.get('avoid_ros_namespace_conventions', False)),
        )

    @property
    def latched(self) -> bool:
        return self.durability == 'transient_local'


def _duration(ns: int) -> dict:
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def _nanoseconds(node: dict | None) -> int:
    if not node:
        return INFINITE_NS
    sec, nsec = int(node.get('sec', 0)), int(node.get('nsec', 0))
    if (sec, nsec) in _LEGACY_INFINITE:
        return INFINITE_NS
    return min(INFINITE_NS, sec * 1_000_000_000 + nsec)


def _policy(value, names: tuple[str, ...]) -> str:
    if isinstance(value, int):
        return names[value] if 0 <= value < len(names) else 'unknown'
    return str(value).lower()


def dump_profiles(profiles: list[QosProfile]) -> str:
    """The ``offered_qos_profiles`` string of an MCAP channel (YAML sequence, like rosbag2)."""
    if not profiles:
        return ''
    return rosbag2_yaml.dump([p.to_rosbag2() for p in profiles])


def load_profiles(text_or_list) -> list[QosProfile]:
    """Profiles from a channel's YAML string or an already parsed metadata.yaml list."""
    node = yaml.safe_load(text_or_list) if isinstance(text_or_list, str) else text_or_list
    if not node:
        return []
    if not isinstance(node, list):
        raise ValueError(f'offered_qos_profiles is not a YAML sequence: {text_or_list!r:.80}')
    return [QosProfile.from_rosbag2(item) for item in node]


def adapt_request_to_offers(offers: list[QosProfile], depth: int = 100) -> QosProfile:
    """The subscription QoS that receives from every publisher (rosbag2's rule).

    Reliable only if every publisher is reliable; transient-local only if every publisher is
    (so latched messages such as the map and the DFA description are in the bag).
    """
    reliable = bool(offers) and all(p.reliability == 'reliable' for p in offers)
    latched = bool(offers) and all(p.durability == 'transient_local' for p in offers)
    return QosProfile(history='keep_last', depth=depth,
                      reliability='reliable' if reliable else 'best_effort',
                      durability='transient_local' if latched else 'volatile')


def adapt_offer_to_recorded(offers: list[QosProfile], depth: int = 100) -> QosProfile:
    """The publisher QoS for playback: the recorded offer if all publishers agreed."""
    if not offers:
        return QosProfile(depth=depth)
    first = offers[0]
    same = all((p.reliability, p.durability, p.deadline_ns, p.liveliness,
                p.liveliness_lease_duration_ns) ==
               (first.reliability, first.durability, first.deadline_ns, first.liveliness,
                first.liveliness_lease_duration_ns) for p in offers)
    if not same:
        return QosProfile(depth=depth)
    reliability = first.reliability if first.reliability in ('reliable', 'best_effort') \
        else 'reliable'
    durability = first.durability if first.durability in ('volatile', 'transient_local') \
        else 'volatile'
    return QosProfile(history='keep_last', depth=depth, reliability=reliability,
                      durability=durability, deadline_ns=first.deadline_ns,
                      lifespan_ns=first.lifespan_ns, liveliness=first.liveliness,
                      liveliness_lease_duration_ns=first.liveliness_lease_duration_ns)
