"""Lockstep pairing of one robot's odometry and DFA step records, by step index (no ROS here).

docs/interfaces.md: in lockstep training every ``cmd_vel`` is one simulator step k -> k+1; the
simulator publishes ``odom`` #k+1 and ``colour`` #k+1, the monitor turns the colour into
``dfa/step`` with ``step == k+1``. The agent acts again only when it holds BOTH odometry #k+1
and record #k+1. Nothing relies on order across topics:

* odometry is counted per episode, from the moment the agent sends the simulator's ``reset``
  request: the simulator publishes odometry #0 *before* it answers, so #0 may arrive before
  the response; in lockstep nothing of the previous episode is in flight by then (the agent
  sent no command after the last step it received);
* records carry ``(episode, step)``; the monitor's episode number comes from its ``dfa/reset``
  response, and records of any other episode are dropped.

:class:`RobotLockstep` holds one robot's episode: it stores what arrived, hands out aligned
steps in order (:meth:`take_ready`), and turns each pair of consecutive steps into the real
transition ``(s_k, u_k, a_k, s_{k+1}, record_{k+1})``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from crm_agent.crm import crm_from_rows
from crm_agent.loop_breaker import for_learner as loop_breaker_for, greedy_actions
from crm_agent.map_learning import MapLearning
from crm_agent.realtime_learning import EpisodeSchedule
from sapientino_contract.dfa_step import DfaStep


class Phase(Enum):
    IDLE = 'idle'                        # no episode (before the first, or after the last)
    RESETTING_MONITOR = 'resetting_monitor'
    RESETTING_SIM = 'resetting_sim'      # reset request sent; odometry #0 may already be here
    RUNNING = 'running'                  # waiting for step k (odometry #k and record #k)
    OVER = 'over'                        # goal, failure or time limit reached


@dataclass
class Odometry:
    """What the agent uses of one ``odom`` message: features and the forward speed (m/s)."""

    features: np.ndarray
    v: float
    stamp_ns: int = 0


@dataclass
class AlignedStep:
    """Step k of the episode: odometry #k and record #k (record.step == k)."""

    index: int
    odometry: Odometry
    record: DfaStep


@dataclass
class RobotLockstep:
    """One robot's lockstep episode bookkeeping (see the module docstring)."""

    name: str
    phase: Phase = Phase.IDLE
    monitor_episode: int | None = None
    next_index: int = 0
    greedy: bool = False                  # an evaluation episode: act greedily, do not learn
    odometry: dict[int, Odometry] = field(default_factory=dict)
    odometry_count: int = 0               # odometry messages since the simulator reset request
    records: dict[int, DfaStep] = field(default_factory=dict)
    dropped_records: int = 0
    # Incremented by every begin_reset: a service answer that arrives for an older reset
    # (a request to a node that died and came back) is recognised by it and ignored.
    reset_generation: int = 0
    # the current episode's running values
    dfa_state: int = 0
    last_odometry: Odometry | None = None
    last_action: int | None = None
    episode_return: float = 0.0
    steps: int = 0                        # actions taken this episode
    success: bool = False
    # The aligned step taken out and held until its round is complete (take_round).
    held: AlignedStep | None = None

    # -- reset protocol ----------------------------------------------------------------------

    def begin_reset(self, greedy: bool = False) -> None:
        """Called right before sending ``dfa/reset``: forget everything of the last episode."""
        self.phase = Phase.RESETTING_MONITOR
        self.reset_generation += 1
        self.monitor_episode = None
        self.greedy = greedy
        self.odometry.clear()
        self.odometry_count = 0
        self.records.clear()
        self.next_index = 0
        self.last_odometry = None
        self.last_action = None
        self.episode_return = 0.0
        self.steps = 0
        self.success = False
        self.held = None

    def monitor_reset_done(self, monitor_episode: int) -> None:
        """The monitor answered ``dfa/reset`` with its new episode number; records of other
        episodes that were buffered are dropped. The caller now sends the simulator reset."""
        self.monitor_episode = int(monitor_episode)
        stale = [k for k, r in self.records.items() if r.episode != self.monitor_episode]
        for k in stale:
            del self.records[k]
        self.dropped_records += len(stale)
        self.odometry.clear()  # counting starts with the simulator reset request
        self.odometry_count = 0
        self.phase = Phase.RESETTING_SIM

    def sim_reset_done(self) -> None:
        """The simulator answered ``reset`` (odometry #0 was published before the answer)."""
        if self.phase == Phase.RESETTING_SIM:
            self.phase = Phase.RUNNING

    # -- messages ----------------------------------------------------------------------------

    def on_odometry(self, odometry: Odometry) -> None:
        """Odometry arrives in order (reliable, one publisher): its index is its count."""
        if self.phase in (Phase.RESETTING_SIM, Phase.RUNNING):
            self.odometry[self.odometry_count] = odometry
            self.odometry_count += 1

    def on_record(self, record: DfaStep) -> None:
        if self.monitor_episode is not None and record.episode != self.monitor_episode:
            self.dropped_records += 1
            return
        if record.step >= self.next_index:
            self.records[record.step] = record

    def take_ready(self) -> AlignedStep | None:
        """The next aligned step when both halves are here (in step order), else None."""
        if self.phase != Phase.RUNNING or self.monitor_episode is None:
            return None
        k = self.next_index
        if k not in self.odometry or k not in self.records:
            return None
        step = AlignedStep(k, self.odometry.pop(k), self.records.pop(k))
        self.next_index += 1
        return step

    def hold_ready(self) -> bool:
        """Take the next aligned step out and hold it for its round; True when one is held."""
        if self.held is None:
            self.held = self.take_ready()
        return self.held is not None

    @property
    def waiting_for(self) -> str:
        """What the robot is waiting for (for timeouts and diagnostics)."""
        if self.phase != Phase.RUNNING:
            return self.phase.value
        if self.held is not None:
            return f'step {self.held.index}: the other robots of its round'
        k = self.next_index
        missing = [what for what, have in (('odom', k in self.odometry),
                                           ('dfa/step', k in self.records)) if not have]
        return f'step {k}: ' + (' and '.join(missing) or 'nothing')


def take_round(robots) -> list[tuple[RobotLockstep, AlignedStep]]:
    """One round of lockstep steps: the held step of every robot (:meth:`RobotLockstep.
    hold_ready`), once no running robot is still waiting for its step; else ``[]``. Robots
    that are resetting or idle do not hold a round up (they join the next one)."""
    robots = list(robots)
    if any(r.phase == Phase.RUNNING and r.held is None for r in robots):
        return []
    steps = []
    for robot in robots:
        if robot.held is not None:
            steps.append((robot, robot.held))
            robot.held = None
    return steps


# ---- what the agent does with aligned steps -------------------------------------------------

@dataclass
class Act:
    """Publish the Twist of ``action`` for ``robot`` (``v_last`` from its latest odometry)."""

    robot: str
    action: int
    v_last: float


@dataclass
class EpisodeOver:
    """``robot``'s episode ended; the caller starts the next one or idles the robot."""

    robot: str
    row: dict


TRANSITION_FIELDS = ('robot', 'monitor_episode', 'step', 'dfa_state', 'action', 'reward',
                     'next_dfa_state', 'terminal', 'success', 'obs', 'next_obs', 'stored')


class LockstepAgent:
    """Turns aligned steps into stored (CRM) experiences, actions and finished episodes.

    ``learner`` is a :class:`crm_agent.learner.Learner`; ``decision_states`` the DFA's
    non-terminal states (CRM's u-bar); ``train`` False = every episode greedy, nothing stored.
    Training episodes are budgeted by ``episodes``; after every ``eval_every`` finished training
    episodes the next ``eval_episodes`` episodes are greedy evaluations (not learned from; the
    order is :class:`crm_agent.realtime_learning.EpisodeSchedule`'s).

    **Acting before learning.** :meth:`process_round` stores the experiences of a round of
    steps (one per robot) and chooses the robots' next actions in one batched forward pass;
    it does not train. The caller publishes the commands and then calls :meth:`learn`, which
    runs the gradient steps the schedule owes (``learner.train_due``: the same updates per
    env step as the headless trainer) while the simulators and monitors answer. An action
    therefore uses weights that are at most one round of updates older.
    """

    def __init__(self, learner, decision_states: np.ndarray, use_crm: bool,
                 max_episode_steps: int, train: bool, episodes: int, eval_every: int = 0,
                 eval_episodes: int = 1, transition_log=None, map_model=None,
                 extent=None, task_tables=None) -> None:
        self._crm_from_rows = crm_from_rows
        self.learner = learner
        self.decision_states = np.asarray(decision_states, dtype=np.int64)
        self.use_crm = use_crm
        self.max_episode_steps = int(max_episode_steps)
        self.train = train
        self.schedule = EpisodeSchedule(train, episodes, eval_every, eval_episodes)
        self.transition_log = transition_log   # callable(dict) or None
        self.misaligned = 0                    # records whose u disagreed with ours (must be 0)
        self.peer_restarts = 0                 # episodes cut by a peer's restart, begun again
        # crm_agent.lookahead.MapModel learned from every step (what entering a cell gives);
        # the symbols come from the records' tables and ``task_tables`` = the task's
        # (next_state, reward) arrays; ``extent`` turns features back into positions.
        self.map_model = map_model if task_tables is not None and extent is not None else None
        self.extent = extent
        self.map_learning = (MapLearning(self.map_model, extent, task_tables,
                                         self.decision_states)
                             if self.map_model is not None else None)
        # greedy episodes do not repeat an action from a state (crm_agent.loop_breaker)
        self.loops = loop_breaker_for(learner, extent)

    # -- the episode schedule (crm_agent.realtime_learning.EpisodeSchedule) -------------------

    def next_episode(self) -> bool | None:
        """Greedy (True), training (False) or no more episodes (None) for a robot that is free."""
        return self.schedule.next()

    @property
    def all_started(self) -> bool:
        """No episode is left to start (robots finishing their last one may still run)."""
        return self.schedule.all_started

    @property
    def started_train(self) -> int:
        return self.schedule.started_train

    @property
    def finished_train(self) -> int:
        return self.schedule.finished_train

    @property
    def finished_greedy(self) -> int:
        return self.schedule.finished_greedy

    def restart(self, greedy: bool) -> None:
        """An episode abandoned before its end (a step timed out) is started again."""
        self.schedule.restart(greedy)

    def schedule_state(self) -> dict:
        """The episode schedule's counters, stored in checkpoints (a resumed run goes on)."""
        return self.schedule.state()

    def resume(self, schedule: dict) -> None:
        """Continue the schedule a checkpoint stored (:meth:`schedule_state`): the episodes
        finished then count, the rest of ``episodes`` follow; episodes under way when the
        checkpoint was written are begun again."""
        if self.learner.episodes != int(schedule['finished_train']):
            raise ValueError(f'the checkpoint counts {self.learner.episodes} training '
                             f'episodes, its schedule {schedule["finished_train"]}')
        self.schedule.resume(schedule)

    def cut_by_peer(self, robot: RobotLockstep) -> bool:
        """A peer of ``robot`` (its simulator or monitor) came back after dying: the episode
        under way (or being reset) lost messages with it and is abandoned -- what it stored
        stays, every stored step was aligned. True when one was under way: counted, and the
        caller starts it again (:meth:`next_episode` hands out the same kind)."""
        if robot.phase not in (Phase.RESETTING_MONITOR, Phase.RESETTING_SIM, Phase.RUNNING):
            return False
        self.peer_restarts += 1
        self.restart(robot.greedy)
        return True

    # -- aligned steps -----------------------------------------------------------------------

    def process(self, robot: RobotLockstep, step: AlignedStep) -> Act | EpisodeOver:
        """One robot's step (a round of one); the caller runs :meth:`learn` after acting."""
        return self.process_round([(robot, step)])[0]

    def process_round(self, steps: list[tuple[RobotLockstep, AlignedStep]]
                      ) -> list[Act | EpisodeOver]:
        """A round of aligned steps (at most one per robot): store what they teach, then the
        next actions of the robots whose episodes go on, one forward pass per kind (training
        or greedy). Outcomes in the order of ``steps``. No gradient step here: :meth:`learn`."""
        outcomes: list[Act | EpisodeOver | None] = []
        acting: dict[bool, list[int]] = {False: [], True: []}
        for i, (robot, step) in enumerate(steps):
            if self._observe(robot, step):
                robot.phase = Phase.OVER
                outcomes.append(EpisodeOver(robot.name, self._finish(robot)))
            else:
                outcomes.append(None)
                acting[robot.greedy or not self.train].append(i)
        for greedy, indices in acting.items():
            if not indices:
                continue
            obs = np.stack([steps[i][1].odometry.features for i in indices])
            states = np.array([steps[i][0].dfa_state for i in indices], dtype=np.int64)
            if greedy and self.loops is not None:
                names = [steps[i][0].name for i in indices]
                for i, name in zip(indices, names):
                    if steps[i][1].index == 0:          # the episode's first action
                        self.loops.reset(name)
                actions = greedy_actions(self.learner, self.loops, names, obs, states)
            else:
                actions = self.learner.act(obs, states, greedy=greedy)
            for i, action in zip(indices, actions):
                robot, step = steps[i]
                robot.last_odometry = step.odometry
                robot.last_action = int(action)
                outcomes[i] = Act(robot.name, int(action), step.odometry.v)
        return outcomes

    def learn(self) -> int:
        """The gradient steps the schedule owes now (after the round's commands went out);
        returns how many ran."""
        if not self.train:
            return 0
        return len(self.learner.train_due())

    def _observe(self, robot: RobotLockstep, step: AlignedStep) -> bool:
        """Book step ``step`` of ``robot`` (store its experiences); True when the episode is
        over."""
        record = step.record
        if step.index == 0:
            # Step 0 is the start cell's event: no action led to it, nothing to learn.
            robot.dfa_state = record.next_dfa_state
            robot.success = record.success
            return bool(record.terminal)
        if record.dfa_state != robot.dfa_state:
            self.misaligned += 1
        learn = self.train and not robot.greedy
        experiences = self._crm_from_rows(
            robot.last_odometry.features, robot.last_action, step.odometry.features, record,
            self.decision_states, self.use_crm)
        if learn:
            self.learner.store(experiences, env_steps=1)
        if self.map_learning is not None:
            self.map_learning.learn(robot.last_odometry.features, step.odometry.features,
                                    record.table)
        if self.transition_log is not None:
            self.transition_log({
                'robot': robot.name, 'monitor_episode': record.episode, 'step': record.step,
                'dfa_state': robot.dfa_state, 'action': robot.last_action,
                'reward': record.reward, 'next_dfa_state': record.next_dfa_state,
                'terminal': record.terminal, 'success': record.success,
                'obs': ' '.join(f'{v:.9g}' for v in robot.last_odometry.features),
                'next_obs': ' '.join(f'{v:.9g}' for v in step.odometry.features),
                'stored': experiences.size if learn else 0})
        robot.episode_return += record.reward
        robot.steps += 1
        robot.dfa_state = record.next_dfa_state
        robot.success = record.success
        return bool(record.terminal or robot.steps >= self.max_episode_steps)

    def _finish(self, robot: RobotLockstep) -> dict:
        learner = self.learner
        number = self.schedule.finish(robot.greedy)
        if not robot.greedy:
            learner.episodes += 1
        return {'episode': number, 'robot': robot.name, 'env_steps': learner.env_steps,
                'updates': learner.updates, 'length': robot.steps,
                'return': robot.episode_return, 'success': robot.success,
                'epsilon': 0.0 if robot.greedy else learner.epsilon, 'greedy': robot.greedy}
