"""Real-time mode: the episodes of robots driven on a timer (no ROS here).

:class:`RealtimeAgent` is the episode logic of ``agent_node`` with ``lockstep:=false``, as
:mod:`crm_agent.lockstep` is for lockstep: per robot a :class:`Phase` (resetting, running,
over), the step count against the time limit, and on every control tick one decision --
:class:`Drive` (an action), :class:`Hold` (a zero Twist, and why) or :class:`EpisodeEnd`. The
node converts messages, calls the services the core asks for and publishes what it decides.

Which odometry message is the robot's latest measurement: in real-time mode
(``lockstep:=false``, docs/robot_integration.md) the agent acts on a timer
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
from dataclasses import dataclass, field
from enum import Enum
from typing import Callable, Iterable

import numpy as np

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


class Phase(Enum):
    """Where one robot's real-time episode is."""

    RESETTING = 'resetting'   # dfa/reset (and the robot's reset) asked, not answered: hold still
    RUNNING = 'running'       # driving: one action per control tick
    OVER = 'over'             # its episode is over and no other one follows: hold still


@dataclass
class Drive:
    """Publish the Twist of ``action`` (``v_last``: the speed of the odometry acted on)."""

    action: int
    v_last: float


@dataclass
class Hold:
    """Publish a zero Twist; ``reason`` says why (``waiting`` = no fresh odometry or DFA state,
    a warning; ``resetting`` and ``over`` are expected)."""

    reason: str


@dataclass
class EpisodeEnd:
    """The robot's episode ended on this tick (it holds still): goal, failure or time limit."""

    robot: str
    length: int
    success: bool


@dataclass
class RealtimeRobot:
    """One robot in real-time mode: its latest inputs and its episode."""

    name: str
    phase: Phase = Phase.RESETTING
    steps: int = 0                      # actions taken this episode
    dfa_state: int | None = None        # the monitor's latest (latched dfa/state)
    odometry: LatestOdometry = field(default_factory=LatestOdometry)


Policy = Callable[[np.ndarray, int], int]
"""(features [6], DFA state) -> action: the greedy policy."""


class RealtimeAgent:
    """Greedy real-time episodes of several robots, ``episodes`` of them in all.

    The reset protocol of one episode: :meth:`begin` (True: the caller calls the monitor's
    ``dfa/reset``), :meth:`monitor_reset_done` (the caller calls the robot's ``reset`` if it
    offers one), :meth:`robot_reset_done` (now it drives). A robot that cannot reset starts
    where it stands (:meth:`robot_reset_done` right after the monitor's reset).
    """

    def __init__(self, robots: Iterable[str], policy: Policy, episodes: int,
                 max_episode_steps: int, initial_state: int, accepting: Iterable[int],
                 failure: Iterable[int],
                 odometry: dict[str, LatestOdometry] | None = None) -> None:
        """``odometry``: each robot's :class:`LatestOdometry`, when the caller already holds
        some (odometry offered before the task was known)."""
        odometry = odometry or {}
        self.robots = {name: RealtimeRobot(name, odometry=odometry.get(name, LatestOdometry()))
                       for name in robots}
        self.policy = policy
        self.episodes = int(episodes)
        self.max_episode_steps = int(max_episode_steps)
        self.initial_state = int(initial_state)
        self.accepting = frozenset(int(u) for u in accepting)
        self.terminal = self.accepting | frozenset(int(u) for u in failure)
        self.started = 0    # episodes begun, all robots together
        self.finished = 0

    @property
    def done(self) -> bool:
        """Every robot is over: nothing more to drive."""
        return all(r.phase == Phase.OVER for r in self.robots.values())

    def begin(self, name: str) -> bool:
        """Start ``name``'s next episode if the budget has one (True: reset the monitor now);
        else the robot is over (False)."""
        robot = self.robots[name]
        if self.started >= self.episodes:
            robot.phase = Phase.OVER
            return False
        self.started += 1
        robot.phase = Phase.RESETTING
        return True

    def monitor_reset_done(self, name: str) -> None:
        """The monitor is back in the initial state (it also republishes ``dfa/state``, which
        may arrive before or after its answer; both say the same)."""
        self.robots[name].dfa_state = self.initial_state

    def robot_reset_done(self, name: str, moved: bool = True) -> None:
        """The robot was put back (``moved``: drive only from odometry that arrives from now
        on, and a source may restart its clock), or cannot be (it starts where it stands)."""
        robot = self.robots[name]
        if moved:
            robot.odometry.forget()
        robot.steps = 0
        robot.phase = Phase.RUNNING

    def on_odometry(self, name: str, odometry: Odometry, received_s: float) -> bool:
        """Offer odometry (False: dropped as not newer than the held one)."""
        return self.robots[name].odometry.offer(odometry, received_s)

    def on_dfa_state(self, name: str, dfa_state: int) -> None:
        self.robots[name].dfa_state = int(dfa_state)

    def control(self, name: str, now_s: float, odom_timeout_s: float
                ) -> Drive | Hold | EpisodeEnd:
        """The decision of one control tick for ``name`` at ``now_s`` (monotonic s)."""
        robot = self.robots[name]
        odometry = robot.odometry.fresh(now_s, odom_timeout_s)
        u = robot.dfa_state
        if odometry is None or u is None:
            return Hold('waiting')
        if robot.phase != Phase.RUNNING:
            return Hold(robot.phase.value)
        if u in self.terminal or robot.steps >= self.max_episode_steps:
            robot.phase = Phase.OVER
            self.finished += 1
            return EpisodeEnd(name, robot.steps, u in self.accepting)
        action = int(self.policy(odometry.features, u))
        robot.steps += 1
        return Drive(action, odometry.v)
