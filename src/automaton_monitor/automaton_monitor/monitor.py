"""The monitor's episode bookkeeping: DFA state, episode number, step index, the step record.

No ROS here; ``monitor_node`` converts messages and calls this.

Modes:

- ``'lockstep'`` (training): every colour message is one simulator step, including ``''`` (no
  colour entered). Each gives exactly one :class:`StepRecord`, whose ``step`` is the number of
  colour messages since the reset minus one (step 0 = the start cell's event that the sim
  publishes on reset). After a terminal transition the DFA stays in the terminal state; further
  messages still give one record each (absorbing rows: reward 0, terminal), so the agent's
  pairing by step index never breaks.
- ``'realtime'`` (a real robot that reports colours only when they happen): ``''`` is ignored;
  every other event is one step. After a terminal transition the monitor stays put and ignores
  events until the next reset. Realtime assumes a stutter-invariant task (a step with no
  proposition leaves the DFA state unchanged), true of every "visit colours in order" task.

An event naming a colour that is neither a proposition of the task nor a colour of the map is
*unknown*: it reads as no event (the node logs it, throttled).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

from automaton_monitor.formula import PROPOSITION_PATTERN
from automaton_monitor.task import StepResult, Task
from sapientino_contract.dfa_step import decode_dfa_step, encode_dfa_step

MONITOR_MODES = ('lockstep', 'realtime')



@dataclass(frozen=True)
class StepRecord:
    """One monitor output: the real transition of a step and the table for every u-bar."""

    episode: int
    step: int
    u: int
    result: StepResult
    counterfactual: tuple[StepResult, ...]

    def to_array(self) -> list[float]:
        """The ``dfa/step`` data (:mod:`sapientino_contract.dfa_step`)."""
        r = self.result
        return encode_dfa_step(self.episode, self.step, self.u, r.u_next, r.reward, r.terminal,
                               r.success, self.counterfactual)

    @classmethod
    def from_array(cls, data: Sequence[float]) -> StepRecord:
        """Decode ``dfa/step`` data (the inverse of :meth:`to_array`)."""
        step = decode_dfa_step(data)
        rows = tuple(StepResult(int(row[0]), float(row[1]), bool(row[2] > 0.5),
                                bool(row[3] > 0.5)) for row in step.table)
        return cls(step.episode, step.step, step.dfa_state,
                   StepResult(step.next_dfa_state, step.reward, step.terminal, step.success),
                   rows)


class EpisodeMonitor:
    """The task's DFA state over one episode at a time (see the module docstring for modes)."""

    def __init__(self, task: Task, mode: str = 'lockstep',
                 map_colours: Iterable[str] | None = None, debounce_s: float = 0.0) -> None:
        """``debounce_s`` (realtime mode): the same colour again within this many seconds of
        the last event is a sensor reporting one entry twice, and is dropped (0: off)."""
        if mode not in MONITOR_MODES:
            raise ValueError(f'mode must be one of {", ".join(MONITOR_MODES)}, got {mode!r}')
        if not debounce_s >= 0.0:
            raise ValueError(f'debounce must be >= 0 s, got {debounce_s!r}')
        self.debounce_s = float(debounce_s)
        self.last_event: tuple[str, float] | None = None   # (colour, time s) of the last one
        self.debounced = 0
        self.task = task
        self.mode = mode
        self.map_colours: frozenset[str] | None = None
        if map_colours is not None:
            self.set_map_colours(map_colours)
        self.episode = 0
        self.steps = 0  # records made since the reset
        self.dfa_state = task.initial

    def set_map_colours(self, colours: Iterable[str]) -> list[str]:
        """Record the map's colours; return the task's propositions that are not among them."""
        self.map_colours = frozenset(colours)
        return [p for p in self.task.propositions if p not in self.map_colours]

    @property
    def done(self) -> bool:
        """Whether the episode has reached a goal or failure state."""
        return bool(self.task.is_terminal_state[self.dfa_state])

    def reset(self) -> int:
        """Back to the initial state at step 0 of a new episode; return the episode number."""
        self.episode += 1
        self.steps = 0
        self.dfa_state = self.task.initial
        return self.episode

    def is_unknown(self, colour_event: str) -> bool:
        """Neither a proposition nor (where known) a map colour, or not a colour name at all."""
        if not colour_event or colour_event in self.task.propositions:
            return False
        if not PROPOSITION_PATTERN.fullmatch(colour_event):
            return True
        return self.map_colours is not None and colour_event not in self.map_colours

    def on_colour(self, colour_event: str, now_s: float | None = None) -> StepRecord | None:
        """Process one ``colour`` message (received at ``now_s``, monotonic s: the debounce's
        clock); return the record to publish, or ``None``."""
        event = None if self.is_unknown(colour_event) else (colour_event or None)
        if self.mode == 'realtime' and (event is None or self.done):
            return None
        if self.mode == 'realtime' and self.debounce_s > 0.0 and now_s is not None:
            last, self.last_event = self.last_event, (event, now_s)
            if last is not None and last[0] == event and now_s - last[1] < self.debounce_s:
                self.debounced += 1
                return None
        u = self.dfa_state
        record = StepRecord(self.episode, self.steps, u, self.task.step(u, event),
                            tuple(self.task.counterfactual(event)))
        self.dfa_state = record.result.u_next
        self.steps += 1
        return record
