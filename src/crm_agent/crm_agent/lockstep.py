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
from crm_agent.features import pose_from_features
from crm_agent.lookahead import symbol_of_table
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

    @property
    def waiting_for(self) -> str:
        """What the robot is waiting for (for timeouts and diagnostics)."""
        if self.phase != Phase.RUNNING:
            return self.phase.value
        k = self.next_index
        missing = [what for what, have in (('odom', k in self.odometry),
                                           ('dfa/step', k in self.records)) if not have]
        return f'step {k}: ' + (' and '.join(missing) or 'nothing')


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
    episodes the next ``eval_episodes`` episodes are greedy evaluations (not learned from).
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
        self.episodes = int(episodes)
        self.eval_every = int(eval_every)
        self.eval_episodes = int(eval_episodes)
        self.transition_log = transition_log   # callable(dict) or None
        self.started_train = self.finished_train = 0
        self.started_greedy = self.finished_greedy = 0
        self.pending_greedy = 0
        self.misaligned = 0                    # records whose u disagreed with ours (must be 0)
        self.peer_restarts = 0                 # episodes cut by a peer's restart, begun again
        # crm_agent.lookahead.MapModel learned from every step (what entering a cell gives);
        # the symbols come from the records' tables and ``task_tables`` = the task's
        # (next_state, reward) arrays; ``extent`` turns features back into positions.
        self.map_model = map_model if task_tables is not None and extent is not None else None
        self.extent = extent
        self.task_tables = task_tables

    # -- the episode schedule ----------------------------------------------------------------

    def next_episode(self) -> bool | None:
        """Greedy (True), training (False) or no more episodes (None) for a robot that is free."""
        if not self.train:
            if self.started_greedy < self.episodes:
                self.started_greedy += 1
                return True
            return None
        if self.pending_greedy > 0:
            self.pending_greedy -= 1
            self.started_greedy += 1
            return True
        if self.started_train < self.episodes:
            self.started_train += 1
            return False
        return None

    @property
    def all_started(self) -> bool:
        """No episode is left to start (robots finishing their last one may still run)."""
        if not self.train:
            return self.started_greedy >= self.episodes
        return self.started_train >= self.episodes and self.pending_greedy == 0

    def restart(self, greedy: bool) -> None:
        """An episode abandoned before its end (a step timed out) is started again."""
        if greedy:
            self.started_greedy -= 1
            if self.train:
                self.pending_greedy += 1
        else:
            self.started_train -= 1

    def schedule_state(self) -> dict:
        """The episode schedule's counters, stored in checkpoints (a resumed run goes on)."""
        return {'finished_train': self.finished_train, 'finished_greedy': self.finished_greedy,
                'pending_greedy': self.pending_greedy}

    def resume(self, schedule: dict) -> None:
        """Continue the schedule a checkpoint stored (:meth:`schedule_state`): the episodes
        finished then count, the rest of ``episodes`` follow; episodes under way when the
        checkpoint was written are begun again."""
        self.started_train = self.finished_train = int(schedule['finished_train'])
        self.started_greedy = self.finished_greedy = int(schedule['finished_greedy'])
        self.pending_greedy = int(schedule['pending_greedy'])
        if self.learner.episodes != self.finished_train:
            raise ValueError(f'the checkpoint counts {self.learner.episodes} training '
                             f'episodes, its schedule {self.finished_train}')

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

    # -- one aligned step --------------------------------------------------------------------

    def process(self, robot: RobotLockstep, step: AlignedStep) -> Act | EpisodeOver:
        record = step.record
        over = False
        if step.index == 0:
            # Step 0 is the start cell's event: no action led to it, nothing to learn.
            robot.dfa_state = record.next_dfa_state
            over = record.terminal
            robot.success = record.success
        else:
            if record.dfa_state != robot.dfa_state:
                self.misaligned += 1
            learn = self.train and not robot.greedy
            experiences = self._crm_from_rows(
                robot.last_odometry.features, robot.last_action, step.odometry.features, record,
                self.decision_states, self.use_crm)
            if learn:
                self.learner.observe(experiences, env_steps=1)
            if self.map_model is not None:
                self._learn_map(robot.last_odometry.features, step.odometry.features, record)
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
            over = record.terminal or robot.steps >= self.max_episode_steps
        if over:
            robot.phase = Phase.OVER
            return EpisodeOver(robot.name, self._finish(robot))
        action = int(self.learner.act(step.odometry.features[None], np.array([robot.dfa_state]),
                                      greedy=robot.greedy or not self.train)[0])
        robot.last_odometry = step.odometry
        robot.last_action = action
        return Act(robot.name, action, step.odometry.v)

    def _learn_map(self, features: np.ndarray, next_features: np.ndarray,
                   record: DfaStep) -> None:
        next_state, reward = self.task_tables
        symbol = symbol_of_table(record.table, next_state, reward, self.decision_states)
        if symbol is None:
            return
        x0, y0, _, _ = pose_from_features(features, self.extent)
        x1, y1, _, _ = pose_from_features(next_features, self.extent)
        self.map_model.observe(x0, y0, x1, y1, symbol)

    def _finish(self, robot: RobotLockstep) -> dict:
        learner = self.learner
        if robot.greedy:
            self.finished_greedy += 1
            number = self.finished_greedy
        else:
            self.finished_train += 1
            learner.episodes += 1
            number = self.finished_train
            if (self.train and self.eval_every > 0 and self.eval_episodes > 0
                    and self.finished_train % self.eval_every == 0):
                self.pending_greedy += self.eval_episodes
        return {'episode': number, 'robot': robot.name, 'env_steps': learner.env_steps,
                'updates': learner.updates, 'length': robot.steps,
                'return': robot.episode_return, 'success': robot.success,
                'epsilon': 0.0 if robot.greedy else learner.epsilon, 'greedy': robot.greedy}
