"""Playback timing and order: when each recorded message is published again.

No ROS here. Bag time maps to wall time linearly: a message logged at ``t`` is published at
``wall_start + (t - bag_start) / rate``, where ``bag_start`` is the bag's first log time plus
``start_offset``. Latched topics' state goes first: for each latched topic its last message
logged at or before ``bag_start`` (or its first message if there is none) is published before
anything else, so a late-starting replay still brings the map and the task description.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Iterator, TypeVar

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


def playback_order(messages: Iterable[M], latched: set[str], start_ns: int,
                   topic=lambda m: m.topic, log_time=lambda m: m.log_time
                   ) -> tuple[list[M], Iterator[M]]:
    """Split into (latched state to publish first, the timed stream from ``start_ns`` on).

    The timed stream is lazy; only messages before ``start_ns`` and the first latched message
    per topic are looked at eagerly, so long bags are not loaded into memory.
    """
    iterator = iter(messages)
    state: dict[str, M] = {}
    first_timed: list[M] = []
    for message in iterator:
        if log_time(message) >= start_ns:
            first_timed.append(message)
            break
        if topic(message) in latched:
            state[topic(message)] = message
    pending_latched = set(latched) - set(state)

    def timed() -> Iterator[M]:
        for message in _chain(first_timed, iterator):
            if topic(message) in pending_latched:
                pending_latched.discard(topic(message))
                continue        # already published first (see below)
            yield message

    if pending_latched:
        # Latched topics first heard after the start: pull their first message forward.
        buffered: list[M] = []
        wanted = set(pending_latched)
        for message in _chain(first_timed, iterator):
            buffered.append(message)
            if topic(message) in wanted:
                state.setdefault(topic(message), message)
                wanted.discard(topic(message))
            if not wanted:
                break
        first_timed[:] = buffered
    return list(state.values()), timed()


def _chain(head: list[M], tail: Iterator[M]) -> Iterator[M]:
    yield from list(head)
    yield from tail
