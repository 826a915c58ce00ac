"""The task DFA as plain data, and its construction from a formula with flloat.

No ROS here, and :class:`Dfa` itself needs no flloat: an agent or an offline tool rebuilds it
from the JSON description.

The alphabet. A step's interpretation is ``{colour}`` on a colour event and empty otherwise, so
a DFA over propositions P only ever reads 1 + |P| labels: ``''`` (no proposition true) and each
single proposition. A colour event naming a colour that is not a proposition of the formula
makes no proposition true, so it reads ``''``.

From flloat's automaton to :class:`Dfa` (:func:`dfa_from_automaton`):

1. each state's successor on each label is computed by flloat/pythomata's own guard evaluation
   (``SymbolicDFA.get_successor`` with a complete interpretation); a missing transition means
   rejection and goes to an explicit sink;
2. failure states are those from which no accepting state is reachable (graph search);
3. the episode ends at the first accepting or failure state, so those states are made absorbing
   (what follows them never matters) and merged: all accepting states are one "goal" class, all
   failure states one "failure" class. The seed's LDLf form ``<...>end`` has a state after the
   accepting one (any further step falsifies "the trace ends here"); it becomes unreachable;
4. equivalent states are merged (Moore partition refinement, cheap for these sizes), so the
   LDLf form, an equivalent LTLf form and the shorthand give the same DFA;
5. states are numbered breadth-first from the initial state (initial = 0, labels in the order
   ``''`` then the sorted propositions); unreachable states are dropped. Nothing depends on
   flloat's numbering, which varies between runs.

Two shortcuts around flloat's translation, which grows quickly with the formula (tens of
seconds for a six-colour list, minutes on a loaded machine):

- a colour list is built directly (:func:`colour_sequence_dfa`): its LDLf expansion is a chain
  whose canonical DFA is known; it equals flloat's (``tests/test_colour_sequence.py``);
- every other formula is translated by flloat's construction over our alphabet only, without
  sympy (:mod:`automaton_monitor.translation`, several times faster than flloat's
  ``to_automaton``), and its
  canonical DFA is kept in the on-disk cache of
  :mod:`automaton_monitor.dfa_cache` (keyed by the formula text, its grammar and the
  translator's version), so only the first process that meets a formula pays the translation.
"""

from __future__ import annotations

import functools
from collections import deque
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

from automaton_monitor import dfa_cache
from automaton_monitor.formula import (
    FormulaError, TaskFormula, classify_task, formula_propositions, parse_formula)
from automaton_monitor.translation import macrostate_automaton

#: The label of a step in which no proposition of the formula is true.
NO_EVENT = ''


@dataclass(frozen=True)
class Dfa:
    """A complete DFA over the labels ``''`` and each proposition.

    ``transitions[u][label]`` is the next state; every state has every label. States are
    ``0 .. n_states-1``. ``failure`` lists the states from which no accepting state is
    reachable. In DFAs built here accepting and failure states are absorbing.
    """

    n_states: int
    initial: int
    accepting: tuple[int, ...]
    failure: tuple[int, ...]
    propositions: tuple[str, ...]
    transitions: tuple[dict[str, int], ...]

    def __post_init__(self) -> None:
        if self.n_states < 1:
            raise ValueError(f'n_states must be at least 1, got {self.n_states}')
        if list(self.propositions) != sorted(set(self.propositions)):
            raise ValueError(f'propositions must be sorted and distinct: {self.propositions}')
        if NO_EVENT in self.propositions:
            raise ValueError('the empty label cannot be a proposition')
        for name, states in (('initial', (self.initial,)), ('accepting', self.accepting),
                             ('failure', self.failure)):
            for u in states:
                if not 0 <= u < self.n_states:
                    raise ValueError(f'{name} state {u} is not in 0..{self.n_states - 1}')
        if set(self.accepting) & set(self.failure):
            raise ValueError('a state cannot be accepting and failure: '
                             f'{sorted(set(self.accepting) & set(self.failure))}')
        if len(self.transitions) != self.n_states:
            raise ValueError(f'{len(self.transitions)} transition rows for {self.n_states} states')
        for u, row in enumerate(self.transitions):
            if set(row) != set(self.labels):
                raise ValueError(f'state {u} has labels {sorted(row)}, expected {self.labels}')
            for label, v in row.items():
                if not 0 <= v < self.n_states:
                    raise ValueError(f'transition {u} --{label!r}--> {v}: no such state')

    @property
    def labels(self) -> tuple[str, ...]:
        """The alphabet in symbol-index order: ``''`` then the propositions."""
        return (NO_EVENT,) + self.propositions

    def label(self, colour_event: str | None) -> str:
        """The label a colour event reads: the colour if it is a proposition, else ``''``."""
        return colour_event if colour_event in self.propositions else NO_EVENT

    def step(self, u: int, colour_event: str | None) -> int:
        """The next DFA state after a step with this colour event (``None``/``''`` = none)."""
        return self.transitions[u][self.label(colour_event)]

    def is_terminal(self, u: int) -> bool:
        """Whether the episode is over in state ``u`` (goal or failure)."""
        return u in self.accepting or u in self.failure

    def distance_to_accept(self) -> list[int | None]:
        """Per state, the fewest DFA transitions to an accepting state; ``None`` if none."""
        return distances_to(self.transitions, self.accepting)

    def computed_failure(self) -> tuple[int, ...]:
        """The failure states derived from the graph (to check a stored ``failure``)."""
        return tuple(u for u, d in enumerate(self.distance_to_accept()) if d is None)

    def to_dict(self) -> dict:
        """JSON-ready fields (the DFA cache's entry; :meth:`from_dict` reads it back)."""
        return {'n_states': self.n_states, 'initial': self.initial,
                'accepting': list(self.accepting), 'failure': list(self.failure),
                'propositions': list(self.propositions),
                'transitions': [dict(row) for row in self.transitions]}

    @classmethod
    def from_dict(cls, data: Any) -> Dfa:
        """Rebuild from :meth:`to_dict`; ValueError/TypeError/KeyError on anything else
        (including stored failure states that disagree with the graph)."""
        if not isinstance(data, dict):
            raise TypeError(f'expected an object, got {type(data).__name__}')
        rows = data['transitions']
        if not isinstance(rows, list) or not all(isinstance(row, dict) for row in rows):
            raise TypeError('transitions must be a list of objects')
        for row in rows:
            for label, v in row.items():
                if not isinstance(v, int) or isinstance(v, bool):
                    raise TypeError(f'transition target {v!r} on {label!r} is not a state')
        dfa = cls(_int(data['n_states']), _int(data['initial']),
                  tuple(_int(u) for u in data['accepting']),
                  tuple(_int(u) for u in data['failure']),
                  tuple(str(p) for p in data['propositions']),
                  tuple(dict(row) for row in rows))
        if dfa.failure != dfa.computed_failure():
            raise ValueError(f'failure states {dfa.failure} disagree with the graph '
                             f'{dfa.computed_failure()}')
        return dfa


def _int(value: Any) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise TypeError(f'{value!r} is not an integer')
    return value


def distances_to(transitions: Iterable[dict[str, int]],
                 targets: Iterable[int]) -> list[int | None]:
    """Breadth-first distances (in transitions) from every state to the nearest target."""
    rows = list(transitions)
    predecessors: list[set[int]] = [set() for _ in rows]
    for u, row in enumerate(rows):
        for v in row.values():
            predecessors[v].add(u)
    distance: list[int | None] = [None] * len(rows)
    queue = deque()
    for t in targets:
        distance[t] = 0
        queue.append(t)
    while queue:
        v = queue.popleft()
        for u in predecessors[v]:
            if distance[u] is None:
                distance[u] = distance[v] + 1
                queue.append(u)
    return distance


def dfa_from_automaton(automaton: Any, propositions: tuple[str, ...]) -> Dfa:
    """Turn a pythomata ``SymbolicDFA`` over ``propositions`` into a canonical :class:`Dfa`.

    See the module docstring for the steps. Guards are evaluated by pythomata.
    """
    labels = (NO_EVENT,) + tuple(propositions)
    interpretations = {label: {p: p == label for p in propositions} for label in labels}
    states = sorted(automaton.states)
    index = {s: i for i, s in enumerate(states)}
    sink = len(states)  # explicit rejecting sink for undefined transitions
    rows: list[dict[str, int]] = []
    for s in states:
        row = {}
        for label in labels:
            successor = automaton.get_successor(s, interpretations[label])
            row[label] = sink if successor is None else index[successor]
        rows.append(row)
    rows.append({label: sink for label in labels})
    accepting = {index[s] for s in automaton.accepting_states}
    failure = {u for u, d in enumerate(distances_to(rows, accepting)) if d is None}
    initial = index[automaton.initial_state]
    return canonical_dfa(rows, initial, accepting, failure, tuple(propositions))


def canonical_dfa(rows: list[dict[str, int]], initial: int, accepting: set[int],
                  failure: set[int], propositions: tuple[str, ...]) -> Dfa:
    """Make terminal states absorbing, merge equivalent states, renumber breadth-first."""
    labels = (NO_EVENT,) + propositions
    rows = [({label: u for label in labels} if u in accepting or u in failure else dict(row))
            for u, row in enumerate(rows)]
    block = _equivalence_classes(rows, accepting, failure, labels)
    # Breadth-first over the quotient from the initial class.
    order: dict[int, int] = {block[initial]: 0}
    representative: dict[int, int] = {block[initial]: initial}
    queue = deque([initial])
    while queue:
        u = queue.popleft()
        for label in labels:
            v = rows[u][label]
            if block[v] not in order:
                order[block[v]] = len(order)
                representative[block[v]] = v
                queue.append(v)
    by_number = sorted(order, key=order.get)
    transitions = tuple({label: order[block[rows[representative[b]][label]]] for label in labels}
                        for b in by_number)
    accepting_out = tuple(sorted(order[b] for b in order if representative[b] in accepting))
    failure_out = tuple(sorted(order[b] for b in order if representative[b] in failure))
    return Dfa(len(by_number), 0, accepting_out, failure_out, propositions, transitions)


def _equivalence_classes(rows: list[dict[str, int]], accepting: set[int], failure: set[int],
                         labels: tuple[str, ...]) -> list[int]:
    """Moore refinement: class id per state; starts from {goal}, {failure}, {the rest}."""
    block = [0 if u in accepting else 1 if u in failure else 2 for u in range(len(rows))]
    while True:
        signatures = [(block[u],) + tuple(block[rows[u][label]] for label in labels)
                      for u in range(len(rows))]
        numbering: dict[tuple, int] = {}
        refined = [numbering.setdefault(sig, len(numbering)) for sig in signatures]
        if len(numbering) == len(set(block)):
            return refined
        block = refined


def colour_sequence_dfa(colours: Sequence[str]) -> Dfa:
    """The canonical DFA of the colour list ``colours`` (visit them in this order), directly.

    The list expands to the seed's LDLf form (``<!blue*; blue; !red*; red>end``,
    :func:`automaton_monitor.formula.colour_sequence_formula`). Over our alphabet (a step reads
    ``''`` or one proposition) it is a chain: in state ``i`` (``colours[:i]`` done) a step
    reading ``colours[i]`` moves to ``i + 1``; every other label -- no event, a colour of the
    list out of turn -- stays in ``i`` (``!colour*`` lets it pass: a wrong colour is never a
    failure). State ``len(colours)`` accepts (``end``: the trace stops there, as the episode
    does). A repeated colour (``blue,blue``) takes two visits: leave it, enter it again.
    ``len(colours) + 1`` states, no failure state; equal to flloat's canonical DFA of the
    expansion (``tests/test_colour_sequence.py`` compares the languages).
    """
    if not colours:
        raise FormulaError('the colour list is empty: name at least one colour')
    propositions = tuple(sorted(set(colours)))
    labels = (NO_EVENT,) + propositions
    n = len(colours)
    rows = [{label: (i + 1 if label == colours[i] else i) for label in labels}
            for i in range(n)]
    rows.append({label: n for label in labels})  # accepting (made absorbing anyway)
    return canonical_dfa(rows, 0, {n}, set(), propositions)


def translate_with_flloat(formula: TaskFormula) -> Dfa:
    """flloat's translation of ``formula.text`` over our alphabet, made canonical (no cache).

    :func:`automaton_monitor.translation.macrostate_automaton` runs flloat's construction on
    the ``1 + |P|`` labels a step can read, without sympy; the result is the ``Dfa`` that
    :func:`dfa_from_automaton` makes of flloat's own ``to_automaton``
    (``tests/test_translation.py``), several times faster.

    Raises :class:`FormulaError` for a parse or translation error.
    """
    parsed = parse_formula(formula)
    propositions = formula_propositions(parsed)
    try:
        rows, accepting = macrostate_automaton(parsed, (NO_EVENT,) + propositions)
    except Exception as error:  # flloat raises plain exceptions from its translation
        raise FormulaError(f'flloat cannot translate {formula.text!r}: {error}',
                           formula.text) from error
    failure = {u for u, d in enumerate(distances_to(rows, accepting)) if d is None}
    return canonical_dfa(rows, 0, accepting, failure, propositions)


@functools.lru_cache(maxsize=64)
def build_dfa(formula: TaskFormula) -> Dfa:
    """The canonical DFA of a classified task formula.

    A colour list is built directly (:func:`colour_sequence_dfa`); a formula is read from the
    on-disk cache (:mod:`automaton_monitor.dfa_cache`) or translated by flloat and stored there.
    Also cached in the process, per formula.

    Raises :class:`FormulaError` for a parse error, and for a formula whose task is decided
    before the first step (the initial state accepts or can never accept).
    """
    if formula.kind == 'colours':
        return colour_sequence_dfa(formula.colours)
    key = dfa_cache.cache_key(formula.text, formula.parser_kind)
    dfa = dfa_cache.load(key, Dfa.from_dict)
    if dfa is not None:
        _check_decided(formula, dfa)
        return dfa
    dfa = translate_with_flloat(formula)
    _check_decided(formula, dfa)  # only tasks that can be learned are stored
    dfa_cache.store(key, dfa.to_dict())
    return dfa


def _check_decided(formula: TaskFormula, dfa: Dfa) -> None:
    if dfa.initial in dfa.accepting:
        raise FormulaError(f'{formula.text!r} is satisfied by the empty trace: the task would be '
                           'done before the first step', formula.text)
    if dfa.initial in dfa.failure:
        raise FormulaError(f'{formula.text!r} is unsatisfiable: no trace reaches acceptance',
                           formula.text)


def dfa_from_task_string(task: str) -> tuple[Dfa, TaskFormula]:
    """Classify ``task`` (formula or colour list) and build its DFA."""
    formula = classify_task(task)
    return build_dfa(formula), formula
