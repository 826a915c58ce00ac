"""Learning in real time: one transition per control tick, learning between ticks (no ROS here).

A robot that is not stepped in lockstep reports a colour only when it enters a coloured cell
(the monitor in ``mode:=realtime`` turns each into one ``dfa/step`` record), and the agent acts
on a timer. One control tick is one step of the learning problem: the transition goes from the
previous tick's (features, DFA state, action) to this tick's features, and its label is the
sequence of colour events that arrived in between (none, one or several).

**The composition of a tick** (:func:`compose_tick`). The DFA transition of a tick is the
events' transitions applied in order, from every DFA state u-bar (CRM): ``u-bar -> row_1[u-bar]
-> row_2[...] -> ...``, each row taken from that event's own counterfactual table as the
monitor computed it, so the composition is exact for every start state. The reward of a tick is
that of one step ``u-bar -> v`` of the task (``automaton_monitor.shaping.transition_reward``):
one step cost, the goal or failure reward when ``v`` is accepting or a failure, and the
potential shaping ``gamma * Phi(v) - Phi(u-bar)`` (telescoping over the events, discounted once:
the tick is one decision). A tick with no event is the task's step with no event. With a single
event this is exactly the event's own row. Once a state is terminal, later events of the same
tick change nothing (the monitor's rows are absorbing there).

**Deadlines** (:class:`TickClock`). The command of a tick goes out first; gradient steps run
after it, one at a time, only while the tick's learning budget (a fraction of the control
period) lasts; steps the schedule asked for but that did not fit are done in later ticks (the
learner's schedule counts what is owed). A tick that starts more than ``late_factor`` periods
after the previous one missed its deadline; the clock counts those and the worst interval, and
whether learning of the previous tick ran past the deadline.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from automaton_monitor.shaping import transition_reward
from automaton_monitor.task import Task
from sapientino_contract.dfa_step import DfaStep


def compose_tick(task: Task, records: Sequence[DfaStep]) -> np.ndarray:
    """The counterfactual table ``[n_states, 4]`` (``u_next, reward, terminal, success`` per
    DFA state u-bar) of one control tick whose colour events gave ``records`` (in order)."""
    n = task.n_states
    if not records:
        return np.stack([task.next_state[:, 0], task.reward[:, 0], task.terminal[:, 0],
                         task.success[:, 0]], axis=1).astype(np.float64)
    state = np.arange(n, dtype=np.int64)
    for record in records:
        if record.table.shape[0] != n:
            raise ValueError(f'dfa/step record has {record.table.shape[0]} DFA states, the '
                             f'task {n}')
        state = np.rint(record.table[state, 0]).astype(np.int64)
    accepting = set(task.dfa.accepting)
    table = np.zeros((n, 4), dtype=np.float64)
    for u in range(n):
        v = int(state[u])
        if task.is_terminal_state[u]:
            table[u] = (u, 0.0, 1.0, float(u in accepting))
            continue
        reward = transition_reward(task.dfa, task.reward_settings, task.potential,
                                   task.distance, u, v)
        table[u] = (v, reward, float(task.is_terminal_state[v]), float(v in accepting))
    return table


def tick_step(task: Task, dfa_state: int, records: Sequence[DfaStep], episode: int = 0,
              step: int = 0) -> DfaStep:
    """The tick as one :class:`DfaStep` from the robot's real DFA state ``dfa_state`` (what
    :func:`crm_agent.crm.crm_from_rows` turns into experiences)."""
    table = compose_tick(task, records)
    u_next, reward, terminal, success = table[int(dfa_state)]
    return DfaStep(int(episode), int(step), int(dfa_state), int(u_next), float(reward),
                   bool(terminal), bool(success), table)


@dataclass
class TickClock:
    """Control-tick timing and the learning budget between ticks (monotonic seconds)."""

    period: float
    learn_fraction: float = 0.5   # share of the period gradient steps may use after a command
    late_factor: float = 1.5      # a tick this many periods after the previous one is late
    ticks: int = 0
    missed: int = 0               # ticks that started late
    missed_after_learning: int = 0   # ... whose previous tick's learning ran past its budget
    max_interval: float = 0.0
    deferred: int = 0             # gradient steps owed at a tick's end (summed over ticks)
    learn_s: float = 0.0          # time spent in gradient steps
    step_estimate: float = 0.0    # how long the next gradient step will take (s)
    last_start: float | None = None
    _overran: bool = False

    def start(self, now: float) -> None:
        """A control tick starts at ``now``."""
        if self.last_start is not None:
            interval = now - self.last_start
            self.max_interval = max(self.max_interval, interval)
            if interval > self.late_factor * self.period:
                self.missed += 1
                self.missed_after_learning += int(self._overran)
        self.ticks += 1
        self.last_start = now
        self._overran = False

    def learn(self, due: Callable[[], int], step: Callable[[], None],
              clock: Callable[[], float]) -> int:
        """Run ``step`` (one gradient step) while ``due()`` > 0 and the tick's budget lasts;
        returns how many ran. A step starts only if the estimate of its duration (from
        the steps before, across ticks) still fits the budget."""
        if self.last_start is None:
            return 0
        deadline = self.last_start + self.learn_fraction * self.period
        done = 0
        while due() > 0:
            now = clock()
            if now + self.step_estimate > deadline:
                break
            step()
            spent = clock() - now
            # Slow steps count at once, fast ones lower the estimate slowly (a loaded machine).
            self.step_estimate = max(spent, 0.8 * self.step_estimate + 0.2 * spent)
            self.learn_s += spent
            done += 1
        after = clock()
        self._overran = after > self.last_start + self.period
        owed = due()
        if owed and not done:
            # Nothing fitted: an estimate from one slow step must not starve learning for
            # good, so it shrinks until a step is tried again.
            self.step_estimate *= 0.8
        self.deferred += owed
        return done

    def summary(self) -> dict:
        """What ``summary.json`` reports about the control timing."""
        return {'control_ticks': self.ticks, 'missed_deadlines': self.missed,
                'missed_deadlines_after_learning': self.missed_after_learning,
                'max_tick_interval_s': round(self.max_interval, 4) if self.ticks > 1 else None,
                'learning_s': round(self.learn_s, 3),
                'deferred_update_ticks': self.deferred}


class EpisodeSchedule:
    """Training and greedy evaluation episodes in the order ``agent_node`` runs them.

    ``episodes`` training episodes (in eval mode: greedy ones); after every ``eval_every``
    finished training episodes, ``eval_episodes`` greedy episodes come next.
    """

    def __init__(self, train: bool, episodes: int, eval_every: int = 0,
                 eval_episodes: int = 1) -> None:
        self.train = train
        self.episodes = int(episodes)
        self.eval_every = int(eval_every)
        self.eval_episodes = int(eval_episodes)
        self.started_train = self.finished_train = 0
        self.started_greedy = self.finished_greedy = 0
        self.pending_greedy = 0

    def next(self) -> bool | None:
        """Greedy (True), training (False), or None when no episode is left to start."""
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

    def finish(self, greedy: bool) -> int:
        """An episode ended; returns its number among its kind."""
        if greedy:
            self.finished_greedy += 1
            return self.finished_greedy
        self.finished_train += 1
        if (self.eval_every > 0 and self.eval_episodes > 0
                and self.finished_train % self.eval_every == 0):
            self.pending_greedy += self.eval_episodes
        return self.finished_train

    def restart(self, greedy: bool) -> None:
        """An episode abandoned before its end is handed out again by :meth:`next` (in train
        mode an abandoned evaluation comes back before the next training episode)."""
        if greedy:
            self.started_greedy -= 1
            if self.train:
                self.pending_greedy += 1
        else:
            self.started_train -= 1

    def state(self) -> dict:
        """The counters a checkpoint stores (:meth:`resume` goes on from them)."""
        return {'finished_train': self.finished_train, 'finished_greedy': self.finished_greedy,
                'pending_greedy': self.pending_greedy}

    def resume(self, state: dict) -> None:
        """Continue from :meth:`state`: the episodes finished then count, the rest follow;
        episodes under way when it was stored are begun again."""
        self.started_train = self.finished_train = int(state['finished_train'])
        self.started_greedy = self.finished_greedy = int(state['finished_greedy'])
        self.pending_greedy = int(state['pending_greedy'])

    @property
    def all_started(self) -> bool:
        """No episode is left to start (robots finishing their last one may still run)."""
        if not self.train:
            return self.started_greedy >= self.episodes
        return self.started_train >= self.episodes and self.pending_greedy == 0
