"""Which discovered topics the recorder records (like ``ros2 bag record -a``/topic list).

No ROS here. With no topic list every topic is recorded, ``/rosout`` and ``/parameter_events``
included (as ``ros2 bag record -a`` does) but hidden topics (a name component starting with
``_``, e.g. service introspection topics) are not, unless asked for. ``exclude`` is a regular
expression searched in the topic name.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field


def is_hidden(topic: str) -> bool:
    return any(part.startswith('_') for part in topic.split('/') if part)


def absolute(topic: str, namespace: str = '/') -> str:
    """Resolve a relative topic name against a namespace ('/odom', 'odom' -> '/ns/odom')."""
    if topic.startswith('/'):
        return topic
    return f'{namespace.rstrip("/")}/{topic}'


@dataclass
class TopicSelection:
    topics: list[str] = field(default_factory=list)   # absolute names; empty = all
    exclude: str = ''
    include_hidden: bool = False

    def __post_init__(self):
        try:
            self._exclude = re.compile(self.exclude) if self.exclude else None
        except re.error as exc:
            raise ValueError(f'parameter exclude: invalid regular expression '
                             f'{self.exclude!r} ({exc})') from None

    def wants(self, topic: str) -> bool:
        if self.topics:
            selected = topic in self.topics
        else:
            selected = self.include_hidden or not is_hidden(topic)
        return selected and not (self._exclude and self._exclude.search(topic))
