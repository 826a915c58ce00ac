"""Playback control: pause, rate, seek, play-next and burst, as ``ros2 bag play`` offers them.

No ROS here: the player's services and parameters call these methods, and its loop asks
:meth:`PlaybackControl.due` when the next message goes out. Times are bag time in ns and wall
time in s (monotonic clock). While paused, bag time stands still; ``step(n)`` (play next,
burst) lets the next ``n`` messages out at once, and bag time moves to the last of them.
A seek is a request the loop takes (:meth:`take_seek`) and starts again from.
"""

from __future__ import annotations

from sapientino_bag.playback import PlaybackClock


class PlaybackControl:
    def __init__(self, start_ns: int, rate: float, paused: bool, now: float):
        self.clock = PlaybackClock(start_ns, now, rate)
        self.paused = paused
        self.paused_at_ns: int | None = start_ns if paused else None
        self.steps = 0          # messages to let out at once while paused
        self._seek_ns: int | None = None

    @property
    def rate(self) -> float:
        return self.clock.rate

    def bag_time(self, now: float) -> int:
        return self.paused_at_ns if self.paused else self.clock.bag_time(now)

    def pause(self, now: float) -> None:
        if not self.paused:
            self.paused_at_ns, self.paused = self.clock.bag_time(now), True

    def resume(self, now: float) -> None:
        if self.paused:
            self.clock = self.clock.at(self.paused_at_ns, now)
            self.paused, self.paused_at_ns, self.steps = False, None, 0

    def set_rate(self, rate: float, now: float) -> None:
        if not rate > 0:
            raise ValueError(f'rate must be > 0, got {rate}')
        self.clock = self.clock.at(self.clock.bag_time(now) if not self.paused
                                   else self.paused_at_ns, now, rate)

    def start_window(self, start_ns: int, now: float) -> None:
        """A new span of bag time begins at ``now`` (or stands at its start while paused)."""
        self.clock = self.clock.at(start_ns, now)
        if self.paused:
            self.paused_at_ns = start_ns

    def step(self, n: int = 1) -> bool:
        """Let the next ``n`` messages out now; only while paused (False otherwise)."""
        if not self.paused or n < 1:
            return False
        self.steps += n
        return True

    def seek(self, bag_time_ns: int) -> None:
        self._seek_ns = bag_time_ns

    @property
    def seek_pending(self) -> bool:
        return self._seek_ns is not None

    def take_seek(self) -> int | None:
        target, self._seek_ns = self._seek_ns, None
        return target

    def due(self, log_time_ns: int, now: float, message: bool = True) -> float | None:
        """Seconds until bag time ``log_time_ns`` is reached: 0 = now, None = paused with no
        step left. For a ``message`` that goes out, a paused step is used up (the end of a
        window, ``message=False``, is passed on the way without using one)."""
        if self.paused:
            if not self.steps:
                return None
            self.steps -= message
            self.paused_at_ns = log_time_ns
            return 0.0
        return max(0.0, self.clock.wall_time(log_time_ns) - now)
