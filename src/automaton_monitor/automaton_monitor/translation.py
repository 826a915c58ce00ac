"""flloat's formula -> automaton construction, over our alphabet and without sympy.

No ROS here; flloat is imported only when a formula is translated (a cache hit, a colour list
and ``Task.from_description`` never need it).

flloat's ``to_automaton`` (``flloat/flloat.py``, 0.3) builds macrostates -- sets of sets of
"frozen" subformulas, a disjunction of conjunctions -- by stepping each with the formula's
``delta`` on *every* one of the ``2^|P|`` interpretations, turns each successor formula into
its models with sympy (``simplify_logic`` and ``satisfiable``: most of the time), then
determinises and minimises the symbolic automaton with sympy again. Here:

- only the ``1 + |P|`` labels a step can read are stepped (``''`` and each single
  proposition, :mod:`automaton_monitor.dfa`);
- the models are the minimal models of the successor formula, computed directly: the
  formulas are in negation normal form, so ``delta`` gives a positive combination of frozen
  subformulas and the constants (``PLAnd``, ``PLOr``, ``PLTrue``, ``PLFalse``, ``PLAtomic``),
  whose minimal models are its DNF with absorption. Any other node (not produced by flloat
  0.3's deltas) falls back to flloat's own sympy step for that macrostate;
- acceptance is flloat's test (``_is_true``); the macrostates already form a DFA, which the
  caller makes canonical (:func:`automaton_monitor.dfa.canonical_dfa` minimises it).

The canonical DFA is identical to the one of flloat's ``to_automaton``
(``tests/test_translation.py``): the macrostates may differ (flloat keeps sympy's models, not
only the minimal ones) but accept the same traces.
"""

from __future__ import annotations

from typing import Any

Models = frozenset  # a set of minimal models, each a frozenset of frozen subformulas


def macrostate_automaton(parsed: Any, labels: tuple[str, ...]
                         ) -> tuple[list[dict[str, int]], set[int]]:
    """The deterministic macrostate automaton of a parsed flloat formula over ``labels``
    (``''`` = no proposition true, else the one true proposition): transition rows
    (state 0 = initial) and the accepting states."""
    from flloat.flloat import _is_true
    from flloat.pl import PLAtomic, PLTrue

    nnf = parsed.to_nnf()
    initial = frozenset({frozenset({PLAtomic(nnf)})})
    interpretation = {label: ({label: True} if label else {}) for label in labels}
    number = {initial: 0}
    macrostates = [initial]
    accepting = {0} if nnf.delta({}, epsilon=True) == PLTrue() else set()
    reached: set[int] = set()  # as in to_automaton: every state reached is tested by _is_true
    rows: list[dict[str, int]] = []
    while len(rows) < len(macrostates):
        row = {}
        for label in labels:
            successor = _successor(macrostates[len(rows)], interpretation[label])
            if successor not in number:
                number[successor] = len(macrostates)
                macrostates.append(successor)
            v = row[label] = number[successor]
            if v not in reached:
                reached.add(v)
                if _is_true(successor):
                    accepting.add(v)
        rows.append(row)
    return rows, accepting


def _successor(macrostate: frozenset, interpretation: dict) -> frozenset:
    """The macrostate after one step: the union over its conjunctions of the minimal models
    of the conjunction of their deltas."""
    from flloat.flloat import _make_transition

    successor: set[frozenset] = set()
    for conjunction in macrostate:
        deltas = [frozen.s.delta(interpretation) for frozen in conjunction]
        try:
            successor |= _conjoin([_minimal_models(delta) for delta in deltas])
        except _NotPositive:
            return _make_transition(macrostate, interpretation)  # flloat's own (sympy) step
    return frozenset(successor)


class _NotPositive(Exception):
    """A delta formula outside the positive fragment (never seen with flloat 0.3)."""


def _minimal_models(formula: Any) -> Models:
    """Minimal models of a positive formula over frozen subformulas (DNF + absorption)."""
    from flloat.pl import PLAnd, PLAtomic, PLFalse, PLOr, PLTrue

    if isinstance(formula, PLTrue):
        return frozenset({frozenset()})
    if isinstance(formula, PLFalse):
        return frozenset()
    if isinstance(formula, PLOr):
        return _absorb(set().union(*(_minimal_models(f) for f in formula.formulas)))
    if isinstance(formula, PLAnd):
        return _conjoin([_minimal_models(f) for f in formula.formulas])
    if type(formula) is PLAtomic:
        return frozenset({frozenset({formula})})
    raise _NotPositive(type(formula).__name__)


def _conjoin(parts: list[Models]) -> Models:
    """Minimal models of a conjunction from those of its parts (empty list = true)."""
    models: set[frozenset] = {frozenset()}
    for part in parts:
        models = {a | b for a in models for b in part}
        if not models:
            return frozenset()
        models = set(_absorb(models))
    return frozenset(models)


def _absorb(models: set[frozenset]) -> Models:
    """Drop every model that contains another one (it adds nothing to the disjunction)."""
    ordered = sorted(models, key=len)
    kept: list[frozenset] = []
    for model in ordered:
        if not any(other <= model for other in kept):
            kept.append(model)
    return frozenset(kept)
