"""Which odometry and which monitor record make one environment step (no ROS here).

Lockstep (docs/interfaces.md, "Lockstep step protocol"): odometry messages are counted from the
moment the simulator's ``reset`` request is sent (the simulator publishes odometry #0 before it
answers); step ``k`` is odometry #k together with the ``dfa/step`` record whose ``step`` is
``k`` in the current episode. Nothing relies on the order across topics.

Real time (any other robot): the robot moves on its own clock; a step is "act, wait one control
period, read the newest odometry"; the monitor (``mode:=realtime``) publishes a record only for a
colour event, so the events received during the period are taken with it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from automaton_monitor.monitor import StepRecord


@dataclass(frozen=True)
class Odometry:
    """The parts of ``nav_msgs/Odometry`` the environment uses (metres, rad, m/s, ns)."""

    x: float
    y: float
    yaw: float
    v: float
    stamp_ns: int = 0


@dataclass
class LockstepPairing:
    """Odometry and records of the current episode, paired by step index."""

    episode: int | None = None
    odometry: list[Odometry] = field(default_factory=list)
    records: dict[int, StepRecord] = field(default_factory=dict)

    def start_episode(self, episode: int | None = None) -> None:
        """Call before sending the simulator's reset request: odometry #0 may come first."""
        self.episode = episode
        self.odometry.clear()
        self.records.clear()

    def set_episode(self, episode: int) -> None:
        """The monitor's episode number (its reset response); drops records of others."""
        self.episode = episode
        self.records = {k: r for k, r in self.records.items() if r.episode == episode}

    def on_odometry(self, odometry: Odometry) -> None:
        self.odometry.append(odometry)

    def on_record(self, record: StepRecord) -> None:
        if self.episode is None or record.episode == self.episode:
            self.records[record.step] = record

    def pair(self, step: int) -> tuple[Odometry, StepRecord] | None:
        """Odometry #step and the record of step ``step``, once both arrived."""
        if len(self.odometry) > step and step in self.records:
            return self.odometry[step], self.records[step]
        return None


@dataclass
class RealtimeSteps:
    """The newest odometry (by stamp; unstamped = by arrival) and the events since last taken."""

    latest: Odometry | None = None
    received: int = 0       # odometry messages accepted since :meth:`forget`
    episode: int | None = None
    events: list[StepRecord] = field(default_factory=list)

    def on_odometry(self, odometry: Odometry) -> None:
        if (self.latest is not None and odometry.stamp_ns != 0
                and odometry.stamp_ns <= self.latest.stamp_ns):
            return
        self.latest = odometry
        self.received += 1

    def on_record(self, record: StepRecord) -> None:
        if self.episode is None or record.episode == self.episode:
            self.events.append(record)

    def forget(self, episode: int | None = None) -> None:
        """After a reset: only later odometry describes the robot; only this episode counts."""
        self.latest, self.received, self.episode = None, 0, episode
        self.events.clear()

    def take_events(self) -> list[StepRecord]:
        events, self.events = self.events, []
        return events
