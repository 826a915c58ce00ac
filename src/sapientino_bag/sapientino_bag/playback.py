"""Playback timing and order: when each recorded message is published again.

No ROS here. Bag time maps to wall time linearly: a message logged at ``t`` is published at
``wall_start + (t - window_start) / rate``. Playback is a list of windows of bag time
(:class:`PlaybackWindow`: the whole bag, ``--start-offset``/``--duration``, or episodes),
played back to back. Latched topics' state goes first: for each latched topic its last message
logged at or before the window start (or its first message if there is none) is published
before anything else (:meth:`sapientino_bag.bag_reader.BagReader.latched_state`), so a
late-starting replay still brings the map and the task description; :class:`WithoutState`
then leaves those messages out of the timed stream.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Generic, Hashable, Iterable, NamedTuple, TypeVar

M = TypeVar('M')


@dataclass(frozen=True)
class PlaybackClock:
    """Linear map between bag time (ns) and wall time (s, monotonic clock)."""

    bag_start_ns: int
    wall_start: float
    rate: float = 1.0

    def __post_init__(self):
        if not self.rate > 0:
            raise ValueError(f'--rate must be > 0, got {self.rate}')

    def wall_time(self, log_time_ns: int) -> float:
        return self.wall_start + (log_time_ns - self.bag_start_ns) / 1e9 / self.rate

    def bag_time(self, wall: float) -> int:
        return self.bag_start_ns + int((wall - self.wall_start) * self.rate * 1e9)

    def at(self, bag_time_ns: int, wall: float, rate: float | None = None) -> 'PlaybackClock':
        """The same playback re-anchored: ``bag_time_ns`` is due at ``wall`` (seek, rate)."""
        return PlaybackClock(bag_time_ns, wall, self.rate if rate is None else rate)


class PlaybackWindow(NamedTuple):
    """A span of bag time to play, both ends included (ns since the epoch)."""

    start_ns: int
    end_ns: int
    label: str = ''

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) / 1e9


def _message_key(message) -> Hashable:
    return message.topic, message.log_time, message.data


class WithoutState(Generic[M]):
    """The timed stream less the latched messages already published first (each once).

    A plain iterator, not a generator: dropping it part-way never closes ``messages`` (closing
    a generator that delegates with ``yield from`` closes the bag reader's stream under it).
    """

    def __init__(self, state: Iterable[M], messages: Iterable[M],
                 key: Callable[[M], Hashable] = _message_key):
        self._skip = {key(m) for m in state}
        self._messages = iter(messages)
        self._key = key

    def __iter__(self) -> 'WithoutState[M]':
        return self

    def __next__(self) -> M:
        while True:
            message = next(self._messages)
            if self._skip:
                key = self._key(message)
                if key in self._skip:
                    self._skip.discard(key)
                    continue
            return message


def changed_state(state: Iterable[M], published: dict[str, Hashable],
                  key: Callable[[M], Hashable] = _message_key,
                  topic: Callable[[M], str] = lambda m: m.topic) -> list[M]:
    """The latched messages of ``state`` not already published as the topic's last message.

    Between two windows only what changed goes out again (a new map), not every latched topic;
    ``published`` (topic -> key) is updated.
    """
    fresh = []
    for message in state:
        if published.get(topic(message)) != key(message):
            fresh.append(message)
            published[topic(message)] = key(message)
    return fresh



def windows_from(windows: list[PlaybackWindow], bag_time_ns: int) -> list[PlaybackWindow]:
    """What is left to play after a seek to ``bag_time_ns``: the windows that end at or after
    it, the first one cut to start there (a time before every window: all of them)."""
    left = [w for w in windows if w.end_ns >= bag_time_ns]
    if left and left[0].start_ns < bag_time_ns:
        left[0] = left[0]._replace(start_ns=bag_time_ns)
    return left
