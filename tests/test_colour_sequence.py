"""The colour list's DFA built directly is flloat's: same language, compared by product search.

The comparison is against flloat's *raw* automaton of the LDLf expansion (pythomata's guard
evaluation, no canonicalisation of ours in between), over every label of the alphabet, with the
episode's semantics: a run ends at the first accepting state, so the product is not explored
past a pair where either side accepts, and both sides must accept at the same time.
"""

from collections import deque

import pytest

from automaton_monitor.dfa import (
    NO_EVENT, colour_sequence_dfa, dfa_from_automaton, dfa_from_task_string)
from automaton_monitor.formula import classify_task, formula_propositions, parse_formula


def flloat_automaton(task: str):
    formula = classify_task(task)
    parsed = parse_formula(formula)
    return parsed.to_automaton(), formula_propositions(parsed), formula


def first_difference(dfa, automaton, labels):
    """A label sequence on which the two disagree (episodic acceptance), or None."""
    interpretation = {label: {p: p == label for p in labels if p} for label in labels}
    dead = object()  # flloat leaves rejecting transitions out: they go to a dead state

    def flloat_step(s, label):
        if s is dead:
            return dead
        successor = automaton.get_successor(s, interpretation[label])
        return dead if successor is None else successor

    def flloat_accepts(s):
        return s is not dead and s in automaton.accepting_states

    start = (dfa.initial, automaton.initial_state)
    seen = {start}
    queue = deque([(start, ())])
    while queue:
        (u, s), word = queue.popleft()
        ours, theirs = u in dfa.accepting, flloat_accepts(s)
        if ours != theirs:
            return word
        if ours:
            continue  # the episode is over
        for label in labels:
            pair = (dfa.step(u, label), flloat_step(s, label))
            if pair not in seen:
                seen.add(pair)
                queue.append((pair, word + (label,)))
    return None


LISTS = [
    ('blue',),
    ('green',),
    ('blue', 'green'),
    ('green', 'blue'),
    ('blue', 'blue'),              # a repeated colour: two visits
    ('blue', 'red', 'green'),
    ('red', 'blue', 'red'),
    ('blue', 'red', 'yellow', 'green'),
    ('blue', 'green', 'blue', 'green'),
]


@pytest.mark.parametrize('colours', LISTS, ids=','.join)
def test_direct_dfa_has_flloats_language(colours):
    automaton, propositions, formula = flloat_automaton(','.join(colours))
    ours = colour_sequence_dfa(colours)
    assert ours.propositions == propositions
    labels = (NO_EVENT,) + propositions
    assert first_difference(ours, automaton, labels) is None
    # And the canonical forms are identical, state numbers included.
    assert ours == dfa_from_automaton(automaton, propositions)
    assert ours.n_states == len(colours) + 1 and ours.failure == ()


def test_product_search_finds_a_difference():
    """The comparison can fail: blue,green against the automaton of green,blue."""
    automaton, propositions, _ = flloat_automaton('green,blue')
    word = first_difference(colour_sequence_dfa(('blue', 'green')), automaton,
                            (NO_EVENT,) + propositions)
    assert word is not None and word[-1] in ('blue', 'green')


def test_a_wrong_colour_is_not_a_failure():
    dfa = colour_sequence_dfa(('blue', 'red', 'green'))
    u = dfa.step(dfa.initial, 'green')  # out of turn: ignored
    assert u == dfa.initial
    u = dfa.step(dfa.step(u, 'blue'), 'blue')  # blue again: still waiting for red
    assert u == 1 and not dfa.is_terminal(u)


def test_the_shorthand_uses_the_direct_construction(monkeypatch):
    from automaton_monitor import dfa as dfa_module

    def no_flloat(formula):
        raise AssertionError('flloat called for a colour list')

    monkeypatch.setattr(dfa_module, 'translate_with_flloat', no_flloat)
    dfa, formula = dfa_from_task_string('blue,red,yellow,green,pink,orange')
    assert formula.kind == 'colours'
    assert formula.colours == ('blue', 'red', 'yellow', 'green', 'pink', 'orange')
    assert dfa.n_states == 7 and dfa.accepting == (6,)
    assert dfa.distance_to_accept() == [6, 5, 4, 3, 2, 1, 0]
