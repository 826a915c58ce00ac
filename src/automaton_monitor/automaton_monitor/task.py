"""The task: a DFA with its reward, as a stateless step function and as numpy tables.

No ROS here, and no flloat unless the task is built from a formula string
(:meth:`Task.from_task_string`); :meth:`Task.from_description` rebuilds the identical task from
the JSON description alone.

Symbols. A colour event is mapped to a symbol index: 0 = no event (also ``None``, ``''`` and any
colour that is not a proposition of the formula), ``i + 1`` = ``propositions[i]``. The tables
``next_state[u, sym]``, ``reward[u, sym]``, ``terminal[u, sym]`` and ``success[u, sym]`` hold
the step function for every DFA state and symbol, so a vectorised trainer does CRM by indexing
``table[:, sym]`` (every u-bar at once).

Transitions out of a terminal state (goal or failure) do not happen in an episode; their rows
are absorbing: ``u_next = u``, reward 0, terminal, ``success`` = whether ``u`` is accepting.
CRM should only use the rows of non-terminal u-bar (``~task.is_terminal_state``).
"""

from __future__ import annotations

from typing import Iterable, NamedTuple

import numpy as np

from automaton_monitor.description import make_description, parse_description
from automaton_monitor.dfa import Dfa, dfa_from_task_string
from automaton_monitor.shaping import RewardSettings, potentials, transition_reward


class StepResult(NamedTuple):
    """One DFA transition: next state, reward (per step, unitless), episode over, goal reached."""

    u_next: int
    reward: float
    terminal: bool
    success: bool


class Task:
    """A DFA plus reward settings: ``step(u, colour_event)`` and the tables behind it."""

    def __init__(self, dfa: Dfa, reward_settings: RewardSettings | None = None,
                 formula: str = '', formula_kind: str = 'ldlf') -> None:
        self.dfa = dfa
        self.reward_settings = reward_settings or RewardSettings()
        self.formula = formula
        self.formula_kind = formula_kind
        self.distance = dfa.distance_to_accept()
        self.potential = potentials(dfa, self.reward_settings)
        self._symbols = {name: i + 1 for i, name in enumerate(dfa.propositions)}
        n, m = dfa.n_states, len(dfa.labels)
        self.next_state = np.zeros((n, m), dtype=np.int64)
        self.reward = np.zeros((n, m), dtype=np.float64)
        self.terminal = np.zeros((n, m), dtype=bool)
        self.success = np.zeros((n, m), dtype=bool)
        #: Per state: the episode is over in it (accepting or failure).
        self.is_terminal_state = np.array([dfa.is_terminal(u) for u in range(n)], dtype=bool)
        accepting = set(dfa.accepting)
        for u in range(n):
            for sym, label in enumerate(dfa.labels):
                if self.is_terminal_state[u]:
                    v, r, done, ok = u, 0.0, True, u in accepting
                else:
                    v = dfa.transitions[u][label]
                    r = transition_reward(dfa, self.reward_settings, self.potential,
                                          self.distance, u, v)
                    done, ok = bool(self.is_terminal_state[v]), v in accepting
                self.next_state[u, sym] = v
                self.reward[u, sym] = r
                self.terminal[u, sym] = done
                self.success[u, sym] = ok
        for table in (self.next_state, self.reward, self.terminal, self.success,
                      self.is_terminal_state):
            table.setflags(write=False)

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def from_task_string(cls, task: str, reward_settings: RewardSettings | None = None) -> Task:
        """Build from an LDLf/LTLf formula or a colour list (uses flloat; cached per formula).

        Raises :class:`automaton_monitor.formula.FormulaError`.
        """
        dfa, formula = dfa_from_task_string(task)
        return cls(dfa, reward_settings, formula.source.strip(), formula.kind)

    def to_description(self) -> dict:
        """The JSON-ready description (format ``sapientino-dfa/1``)."""
        return make_description(self.dfa, self.reward_settings, self.formula, self.formula_kind)

    @classmethod
    def from_description(cls, description: dict) -> Task:
        """Rebuild from :meth:`to_description` output (no flloat needed).

        Raises :class:`automaton_monitor.description.DescriptionError` naming the bad field.
        """
        dfa, settings, formula, kind = parse_description(description)
        return cls(dfa, settings, formula, kind)

    # -- the step function --------------------------------------------------------------------

    @property
    def n_states(self) -> int:
        return self.dfa.n_states

    @property
    def initial(self) -> int:
        return self.dfa.initial

    @property
    def propositions(self) -> tuple[str, ...]:
        return self.dfa.propositions

    @property
    def n_symbols(self) -> int:
        """1 + number of propositions (symbol 0 = no event)."""
        return len(self.dfa.labels)

    def symbol_index(self, colour_event: str | None) -> int:
        """0 for no event or a colour that is not a proposition, else 1 + its index."""
        return self._symbols.get(colour_event, 0) if colour_event else 0

    def symbol_index_for_colours(self, names: Iterable[str]) -> np.ndarray:
        """Symbol index per colour name (e.g. a map's colour code -> symbol), int64."""
        return np.array([self.symbol_index(name) for name in names], dtype=np.int64)

    def step(self, u: int, colour_event: str | None) -> StepResult:
        """The transition from DFA state ``u`` on a step with this colour event (stateless)."""
        if not 0 <= u < self.n_states:
            raise ValueError(f'DFA state {u} is not in 0..{self.n_states - 1}')
        return self._result(u, self.symbol_index(colour_event))

    def counterfactual(self, colour_event: str | None) -> list[StepResult]:
        """``step(u_bar, colour_event)`` for every u_bar (index = u_bar), for CRM."""
        sym = self.symbol_index(colour_event)
        return [self._result(u, sym) for u in range(self.n_states)]

    def _result(self, u: int, sym: int) -> StepResult:
        return StepResult(int(self.next_state[u, sym]), float(self.reward[u, sym]),
                          bool(self.terminal[u, sym]), bool(self.success[u, sym]))
