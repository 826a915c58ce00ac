"""The task DFA: seed tasks, goal and failure, LDLf / LTLf / shorthand alike, canonical form."""

import itertools
import random

import pytest

from automaton_monitor.dfa import Dfa, canonical_dfa, dfa_from_automaton, dfa_from_task_string
from automaton_monitor.formula import FormulaError, classify_task, parse_formula

SEED_COLOURS = {
    1: ('blue',),
    2: ('blue', 'green'),
    3: ('blue', 'red', 'green'),
    4: ('blue', 'red', 'yellow', 'green'),
}


def ltlf_sequence(colours):
    """The LTLf form of "visit these colours in order": F(c1 & X F(c2 & ...))."""
    formula = f'F {colours[-1]}'
    for colour in reversed(colours[:-1]):
        formula = f'F({colour} & X {formula})'
    return formula


def ldlf_sequence(colours):
    return '<' + '; '.join(f'!{c}*; {c}' for c in colours) + '>end'


def run(dfa, trace):
    """Episodic outcome of a trace: ('goal'|'failure'|'running', steps until it ended)."""
    u = dfa.initial
    for t, event in enumerate(trace):
        u = dfa.step(u, event)
        if u in dfa.accepting:
            return 'goal', t + 1
        if u in dfa.failure:
            return 'failure', t + 1
    return 'running', len(trace)


def same_behaviour(dfa_a, dfa_b, events, length):
    """Compare two DFAs on every event sequence up to ``length`` (not by state numbers)."""
    for n in range(length + 1):
        for trace in itertools.product(events, repeat=n):
            assert run(dfa_a, trace) == run(dfa_b, trace), trace


@pytest.mark.parametrize('k', [1, 2, 3, 4])
def test_seed_tasks(k):
    colours = SEED_COLOURS[k]
    dfa, formula = dfa_from_task_string(','.join(colours))
    assert formula.kind == 'colours'
    assert dfa.n_states == k + 1  # one state per colour still to visit, plus the goal
    assert dfa.initial == 0
    assert dfa.accepting == (k,)
    assert dfa.failure == ()
    assert dfa.propositions == tuple(sorted(colours))
    assert dfa.distance_to_accept() == list(range(k, -1, -1))
    # Accepted: the colours in order, with empty steps, repeats and other colours between.
    assert run(dfa, colours) == ('goal', k)
    noisy = []
    for colour in colours:
        noisy += [None, '', 'pink', colours[-1] if colour != colours[-1] else None, colour, colour]
    outcome, steps = run(dfa, noisy)
    assert outcome == 'goal'
    # Rejected (never reaches the goal): wrong order, a colour missing, nothing at all.
    if k > 1:
        assert run(dfa, tuple(reversed(colours)))[0] == 'running'
        assert run(dfa, colours[:-1])[0] == 'running'
        assert run(dfa, colours[1:])[0] == 'running'
    assert run(dfa, ['', None, 'orange'] * 5)[0] == 'running'


@pytest.mark.parametrize('k', [1, 2, 3, 4])
def test_ldlf_ltlf_and_shorthand_behave_the_same(k):
    colours = SEED_COLOURS[k]
    shorthand, _ = dfa_from_task_string(','.join(colours))
    ldlf, f1 = dfa_from_task_string(ldlf_sequence(colours))
    ltlf, f2 = dfa_from_task_string(ltlf_sequence(colours))
    assert (f1.kind, f2.kind) == ('ldlf', 'ltlf')
    events = ('', 'pink') + colours
    same_behaviour(shorthand, ldlf, events, 6)
    same_behaviour(shorthand, ltlf, events, 6)
    # The canonical form is unique, so the plain data is identical too.
    assert shorthand == ldlf == ltlf


def test_our_dfa_agrees_with_flloats_own_acceptance():
    """Independent oracle: the first prefix flloat's automaton accepts is where we say 'goal'."""
    formula = classify_task('!green U (blue & X F green)')
    automaton = parse_formula(formula).to_automaton()
    dfa, _ = dfa_from_task_string(formula.source)
    props = dfa.propositions

    def interpretation(event):
        return {p: p == event for p in props}

    for n in range(1, 5):
        for trace in itertools.product(('', 'blue', 'green'), repeat=n):
            prefixes = [automaton.accepts([interpretation(e) for e in trace[:t + 1]])
                        for t in range(n)]
            first = prefixes.index(True) + 1 if True in prefixes else None
            outcome, steps = run(dfa, trace)
            assert (steps if outcome == 'goal' else None) == first, trace


def test_failure_states_are_detected():
    # Green before blue makes "!green U blue" unsatisfiable for the rest of the trace.
    dfa, _ = dfa_from_task_string('!green U blue')
    assert len(dfa.failure) == 1 and len(dfa.accepting) == 1
    assert run(dfa, ['', 'green', 'blue']) == ('failure', 2)
    assert run(dfa, ['', 'blue', 'green']) == ('goal', 2)
    assert dfa.distance_to_accept()[dfa.failure[0]] is None
    assert dfa.computed_failure() == dfa.failure
    # A safety part: touching red fails, blue wins.
    dfa, _ = dfa_from_task_string('G(!red) & F(blue)')
    assert run(dfa, ['red']) == ('failure', 1)
    assert run(dfa, ['', 'blue']) == ('goal', 2)
    # Terminal states are absorbing.
    for u in dfa.accepting + dfa.failure:
        assert set(dfa.transitions[u].values()) == {u}


def test_unknown_colours_read_as_no_event():
    dfa, _ = dfa_from_task_string('blue,green')
    for u in range(dfa.n_states):
        assert dfa.step(u, 'pink') == dfa.step(u, '') == dfa.step(u, None)


def test_numbering_does_not_depend_on_flloats():
    """Renumber flloat's states at random: the canonical DFA is the same."""
    from pythomata.impl.symbolic import SymbolicDFA

    formula = classify_task('!green U (blue & X F green)')
    automaton = parse_formula(formula).to_automaton()
    reference, _ = dfa_from_task_string(formula.source)
    rng = random.Random(3)
    for _ in range(3):
        states = sorted(automaton.states)
        shuffled = SymbolicDFA()
        new_states = [shuffled.create_state() for _ in states[:-1]] + [shuffled.initial_state]
        rng.shuffle(new_states)
        mapping = dict(zip(states, new_states))
        shuffled.set_initial_state(mapping[automaton.initial_state])
        for s in automaton.accepting_states:
            shuffled.set_accepting_state(mapping[s], True)
        for s, guard, t in automaton.get_transitions():
            shuffled.add_transition((mapping[s], guard, mapping[t]))
        assert dfa_from_automaton(shuffled, reference.propositions) == reference


def test_missing_transition_goes_to_a_failure_sink():
    from pythomata.impl.symbolic import SymbolicDFA
    from sympy import Symbol

    automaton = SymbolicDFA()
    goal = automaton.create_state()
    automaton.set_accepting_state(goal, True)
    # Only 'blue' is defined from the initial state: anything else rejects.
    automaton.add_transition((automaton.initial_state, Symbol('blue'), goal))
    dfa = dfa_from_automaton(automaton, ('blue', 'green'))
    assert dfa.n_states == 3
    assert run(dfa, ['blue']) == ('goal', 1)
    assert run(dfa, ['']) == ('failure', 1)
    assert run(dfa, ['green']) == ('failure', 1)


def test_equivalent_states_are_merged_and_unreachable_dropped():
    labels = ('', 'blue')
    rows = [{'': 1, 'blue': 2},  # 0: initial; 1 and 2 behave the same
            {'': 1, 'blue': 3},
            {'': 2, 'blue': 3},
            {'': 3, 'blue': 3},  # 3: goal
            {'': 0, 'blue': 0}]  # 4: unreachable
    dfa = canonical_dfa(rows, 0, {3}, set(), ('blue',))
    assert dfa.n_states == 3
    assert dfa.transitions == ({'': 1, 'blue': 1}, {'': 1, 'blue': 2}, {'': 2, 'blue': 2})
    assert dfa.labels == labels


def test_dfa_validation():
    with pytest.raises(ValueError, match='labels'):
        Dfa(1, 0, (0,), (), ('blue',), ({'': 0},))
    with pytest.raises(ValueError, match='no such state'):
        Dfa(1, 0, (0,), (), (), ({'': 3},))
    with pytest.raises(ValueError, match='sorted'):
        Dfa(1, 0, (0,), (), ('green', 'blue'), ({'': 0, 'green': 0, 'blue': 0},))


@pytest.mark.parametrize('task, words', [
    ('G(!red)', 'empty trace'),
    ('blue & !blue', 'unsatisfiable'),
    ('<!blue*; blue', 'line 1, column'),
])
def test_tasks_that_cannot_be_learned(task, words):
    with pytest.raises(FormulaError, match=words):
        dfa_from_task_string(task)
