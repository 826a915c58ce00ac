"""Real-time mode: which odometry message is the robot's latest measurement (no ROS here).

In real-time mode (``lockstep:=false``, docs/robot_integration.md) the agent acts on a timer
from the newest odometry. Messages can arrive out of order (best-effort transport, several
paths, a driver flushing a buffer) or repeat a measurement (a driver that re-sends its last
sample when the sensor stalls). :class:`LatestOdometry` therefore orders by the measurement's
``header.stamp``, not by arrival, and counts staleness from the arrival of the newest accepted
message, so repeats do not keep a stalled sensor looking alive.

(Lockstep mode does not use this: there odometry is paired with the monitor's records by
count, see :mod:`crm_agent.lockstep`.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from crm_agent.lockstep import Odometry


@dataclass
class LatestOdometry:
    """The newest odometry of one robot and when it arrived.

    A message is accepted if its stamp is newer than the held one's, or if it is unstamped
    (``stamp_ns == 0``: such a source gives no order, so arrival order is all there is).
    """

    odometry: Odometry | None = None
    received_s: float = -math.inf     # arrival of ``odometry`` (monotonic clock, s)
    dropped: int = 0                  # messages refused as older than or equal to the held one

    def offer(self, odometry: Odometry, received_s: float) -> bool:
        """Hold ``odometry``, received at ``received_s`` (s), if it is newer; False: dropped."""
        held = self.odometry
        if held is not None and odometry.stamp_ns != 0 and odometry.stamp_ns <= held.stamp_ns:
            self.dropped += 1
            return False
        self.odometry = odometry
        self.received_s = received_s
        return True

    def fresh(self, now_s: float, timeout_s: float) -> Odometry | None:
        """The held odometry if it arrived at most ``timeout_s`` before ``now_s`` (s), else
        None (stale, or none yet)."""
        if self.odometry is None or now_s - self.received_s > timeout_s:
            return None
        return self.odometry

    def forget(self) -> None:
        """Drop the held odometry and its stamp: after the robot was moved by a reset, only
        a message that arrives later describes it (and a source may restart its clock)."""
        self.odometry = None
        self.received_s = -math.inf

    @property
    def held_stamp_ns(self) -> int | None:
        """Stamp of the held odometry (ns), None when nothing is held."""
        return None if self.odometry is None else self.odometry.stamp_ns
