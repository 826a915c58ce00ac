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

from crm_agent.agent_options import EPISODE_RESETS
from crm_agent.crm import crm_from_rows
from crm_agent.lockstep import Odometry
from crm_agent.loop_breaker import LoopBreaker, greedy_actions
from crm_agent.realtime_learning import EpisodeSchedule, tick_step
from sapientino_contract.dfa_step import DfaStep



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
    HOLDING = 'holding'       # episode over, waiting for an operator to resume: hold still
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
    episode_return: float | None = None   # learning only: the sum of the ticks' rewards
    greedy: bool = True


@dataclass
class RealtimeRobot:
    """One robot in real-time mode: its latest inputs and its episode."""

    name: str
    phase: Phase = Phase.RESETTING
    steps: int = 0                      # actions taken this episode
    dfa_state: int | None = None        # the monitor's latest (learning: composed from ticks)
    odometry: LatestOdometry = field(default_factory=LatestOdometry)
    greedy: bool = True                 # this episode acts greedily and is not learned from
    monitor_episode: int | None = None  # the monitor's episode number (from dfa/reset)
    records: list[DfaStep] = field(default_factory=list)   # dfa/step since the last tick
    last_record_step: int = -1
    last: tuple[np.ndarray, int, int] | None = None   # previous tick: features, u, action
    episode_return: float = 0.0
    acted_on: Odometry | None = None    # the measurement the last Drive started from
    acted: Odometry | None = None       # what it acted on (acted_on, or a prediction from it)


Policy = Callable[[np.ndarray, int], int]
"""(features [6], DFA state) -> action: the greedy policy."""


@dataclass
class RealtimeLearning:
    """What a learning :class:`RealtimeAgent` needs: the learner, the task (its step function
    composes a tick's events), the DFA's decision states and whether CRM relabels."""

    learner: object                     # crm_agent.learner.Learner
    task: object                        # automaton_monitor.task.Task
    decision_states: np.ndarray
    use_crm: bool = True
    eval_every: int = 0
    eval_episodes: int = 1
    #: teaches the agent's map model each tick's cell entries (crm_agent.map_learning), or None
    map_learning: object = None


class RealtimeAgent:
    """Real-time episodes of several robots: greedy driving, or learning (``learning``).

    The reset protocol of one episode: :meth:`begin` (True: the caller calls the monitor's
    ``dfa/reset``), :meth:`monitor_reset_done` (the caller calls the robot's ``reset`` if it
    offers one), :meth:`robot_reset_done` (now it drives). A robot that cannot reset starts
    where it stands (:meth:`robot_reset_done` right after the monitor's reset).
    :meth:`after_episode` says what follows an episode's end (``episode_reset``).

    With ``learning``, the monitor's ``dfa/step`` records (:meth:`on_record`) are the DFA's
    truth: every control tick composes those that arrived since the previous tick
    (:func:`crm_agent.realtime_learning.tick_step`) into one transition from the previous
    tick's (features, DFA state, action), relabelled by CRM from every decision state and
    stored (training episodes only); actions are epsilon-greedy in training episodes. The
    caller runs the gradient steps after publishing (:class:`~crm_agent.realtime_learning.
    TickClock`). Without it, the latched ``dfa/state`` drives greedy episodes.
    """

    def __init__(self, robots: Iterable[str], policy: Policy, episodes: int,
                 max_episode_steps: int, initial_state: int, accepting: Iterable[int],
                 failure: Iterable[int],
                 odometry: dict[str, LatestOdometry] | None = None,
                 learning: RealtimeLearning | None = None, train: bool = False,
                 predict: Callable[[Odometry, int], Odometry] | None = None,
                 loops: LoopBreaker | None = None) -> None:
        """``odometry``: each robot's :class:`LatestOdometry`, when the caller already holds
        some (odometry offered before the task was known). ``train``: training episodes (with
        greedy evaluations, ``learning.eval_every``); needs ``learning``. ``predict``: a tick
        that finds no newer odometry than the last one driven from acts on ``predict(acted,
        action)`` instead (:mod:`crm_agent.odometry_prediction`); None: on the old one.
        ``loops``: greedy episodes through this loop breaker (:mod:`crm_agent.loop_breaker`;
        ``policy`` is then called with a third argument, the allowed actions or None)."""
        if train and learning is None:
            raise ValueError('real-time training needs a learner (learning=...)')
        odometry = odometry or {}
        self.robots = {name: RealtimeRobot(name, odometry=odometry.get(name, LatestOdometry()))
                       for name in robots}
        self.policy = policy
        self.learning = learning
        self.train = bool(train)
        self.predict = predict
        self.loops = loops
        self.predicted = 0        # ticks that acted on a predicted pose
        self.schedule = EpisodeSchedule(
            self.train, episodes, learning.eval_every if learning and train else 0,
            learning.eval_episodes if learning else 1)
        self.episodes = int(episodes)
        self.max_episode_steps = int(max_episode_steps)
        self.initial_state = int(initial_state)
        self.accepting = frozenset(int(u) for u in accepting)
        self.terminal = self.accepting | frozenset(int(u) for u in failure)
        self.started = 0    # episodes begun, all robots together
        self.finished = 0
        self.misaligned = 0       # learning: records whose u disagreed with the composed one
        self.dropped_records = 0  # learning: records of another monitor episode or repeated
        self.stored_steps = 0

    @property
    def done(self) -> bool:
        """Every robot is over: nothing more to drive."""
        return all(r.phase == Phase.OVER for r in self.robots.values())

    @property
    def more_episodes(self) -> bool:
        """Another episode can still be started."""
        return not self.schedule.all_started

    def begin(self, name: str) -> bool:
        """Start ``name``'s next episode if the budget has one (True: reset the monitor now);
        else the robot is over (False)."""
        robot = self.robots[name]
        greedy = self.schedule.next()
        if greedy is None:
            robot.phase = Phase.OVER
            return False
        self.started += 1
        robot.greedy = bool(greedy)
        robot.phase = Phase.RESETTING
        robot.monitor_episode = None
        robot.records.clear()
        robot.last = None
        robot.episode_return = 0.0
        if self.loops is not None:
            self.loops.reset(name)
        return True

    def after_episode(self, name: str, episode_reset: str, robot_can_reset: bool) -> str:
        """What follows ``name``'s finished episode: ``'over'`` (no episode left), ``'hold'``
        (:attr:`Phase.HOLDING` until :meth:`resume`), ``'reset'`` (the episode began: reset
        the monitor, then the robot) or ``'continue'`` (began: reset the monitor only, the
        robot starts where it stands)."""
        if episode_reset not in EPISODE_RESETS:
            raise ValueError(f'episode_reset must be one of {", ".join(EPISODE_RESETS)}, got '
                             f'{episode_reset!r}')
        if not self.more_episodes:
            self.robots[name].phase = Phase.OVER
            return 'over'
        if episode_reset == 'hold':
            self.robots[name].phase = Phase.HOLDING
            return 'hold'
        reset = episode_reset == 'service' or (episode_reset == 'auto' and robot_can_reset)
        if not self.begin(name):
            return 'over'
        return 'reset' if reset else 'continue'

    def resume(self, name: str) -> bool:
        """An operator resumes a holding robot: True = its next episode began (reset the
        monitor; the robot starts where the operator put it)."""
        robot = self.robots[name]
        if robot.phase != Phase.HOLDING:
            return False
        return self.begin(name)

    def monitor_reset_done(self, name: str, monitor_episode: int | None = None) -> None:
        """The monitor is back in the initial state (it also republishes ``dfa/state``, which
        may arrive before or after its answer; both say the same). ``monitor_episode``: its
        new episode number (records of other episodes are dropped)."""
        robot = self.robots[name]
        robot.dfa_state = self.initial_state
        robot.monitor_episode = monitor_episode
        kept = [r for r in robot.records if monitor_episode is None
                or r.episode == monitor_episode]
        self.dropped_records += len(robot.records) - len(kept)
        robot.records = kept
        robot.last_record_step = -1

    def robot_reset_done(self, name: str, moved: bool = True) -> None:
        """The robot was put back (``moved``: drive only from odometry that arrives from now
        on, and a source may restart its clock), or cannot be (it starts where it stands)."""
        robot = self.robots[name]
        if moved:
            robot.odometry.forget()
        robot.steps = 0
        robot.last = None
        robot.phase = Phase.RUNNING

    def on_odometry(self, name: str, odometry: Odometry, received_s: float) -> bool:
        """Offer odometry (False: dropped as not newer than the held one)."""
        return self.robots[name].odometry.offer(odometry, received_s)

    def on_dfa_state(self, name: str, dfa_state: int) -> None:
        """The latched ``dfa/state``: the DFA state of greedy driving. Learning composes the
        state from the records instead (a latched state may lead or lag them)."""
        if self.learning is None:
            self.robots[name].dfa_state = int(dfa_state)

    def on_record(self, name: str, record: DfaStep) -> bool:
        """A ``dfa/step`` record (learning). False: dropped (another monitor episode than the
        robot's, before the monitor answered, or a step already seen)."""
        robot = self.robots[name]
        if (self.learning is None or robot.monitor_episode is None
                or record.episode != robot.monitor_episode
                or record.step <= robot.last_record_step
                or robot.phase not in (Phase.RESETTING, Phase.RUNNING)):
            self.dropped_records += 1
            return False
        robot.last_record_step = record.step
        robot.records.append(record)
        return True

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
        measured = odometry
        # no newer odometry than the last Drive of this episode started from (acted_on and
        # acted are set together)
        if self.predict is not None and robot.last is not None and odometry is robot.acted_on:
            odometry = self.predict(robot.acted, robot.last[2])
            self.predicted += 1
        if self.learning is not None:
            u = self._fold_tick(robot, odometry)
        if u in self.terminal or robot.steps >= self.max_episode_steps:
            robot.phase = Phase.OVER
            self.finished += 1
            self.schedule.finish(robot.greedy)
            if self.learning is not None and not robot.greedy:
                self.learning.learner.episodes += 1
            return EpisodeEnd(name, robot.steps, u in self.accepting,
                              robot.episode_return if self.learning is not None else None,
                              robot.greedy)
        greedy = robot.greedy or not self.train
        if self.learning is not None and not (greedy and self.loops is not None):
            action = int(self.learning.learner.act(
                odometry.features[None], np.array([u]), greedy=greedy)[0])
        elif self.learning is not None:
            action = int(greedy_actions(self.learning.learner, self.loops, [name],
                                        odometry.features[None], np.array([u]))[0])
        elif self.loops is not None:
            action = int(self.loops.act(
                lambda obs, states, allowed: [self.policy(obs[0], int(states[0]), allowed)],
                [name], odometry.features[None], np.array([u]))[0])
        else:
            action = int(self.policy(odometry.features, u))
        robot.last = (odometry.features, u, action)
        robot.acted_on, robot.acted = measured, odometry
        robot.steps += 1
        return Drive(action, odometry.v)

    def _fold_tick(self, robot: RealtimeRobot, odometry: Odometry) -> int:
        """Compose the records since the last tick; store the tick's transition (training);
        returns the robot's DFA state now."""
        learning = self.learning
        u = int(robot.dfa_state)
        records, robot.records = robot.records, []
        if records and records[0].dfa_state != u:
            self.misaligned += 1
        step = tick_step(learning.task, u, records, robot.monitor_episode or 0, robot.steps)
        if robot.last is not None:
            features, last_u, action = robot.last
            if learning.map_learning is not None:
                learning.map_learning.learn(features, odometry.features, step.table)
            if not robot.greedy and self.train:
                experiences = crm_from_rows(features, action, odometry.features, step,
                                            learning.decision_states, learning.use_crm)
                learning.learner.store(experiences, env_steps=1)
                self.stored_steps += 1
            robot.episode_return += step.reward
        robot.dfa_state = step.next_dfa_state
        return robot.dfa_state
