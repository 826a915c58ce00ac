"""Our translation (flloat's construction over the one-proposition alphabet, minimal models
without sympy) gives the DFA of flloat's own to_automaton."""

import pytest

from automaton_monitor.dfa import dfa_from_automaton, translate_with_flloat
from automaton_monitor.formula import FormulaError, classify_task, formula_propositions, \
    parse_formula

FORMULAS = [
    '!green U blue',
    'G(!yellow) & F blue',
    'F blue & F red',
    '(!yellow U blue) & F red',
    'F(blue & X F green)',
    'G(!red) & F(blue & X F green)',
    '<!blue*; blue; !green*; green>end',
    '<true*; blue; true*; green>tt',
    'X blue',       # blue exactly at the second step
    'G(blue)',      # accepting at once: the empty trace satisfies it
    'F(blue & !blue)',  # unsatisfiable
]


@pytest.mark.parametrize('text', FORMULAS)
def test_same_dfa_as_flloats_to_automaton(text):
    formula = classify_task(text)
    parsed = parse_formula(formula)
    reference = dfa_from_automaton(parsed.to_automaton(), formula_propositions(parsed))
    assert translate_with_flloat(formula) == reference


def test_failure_states_are_found():
    dfa = translate_with_flloat(classify_task('G(!yellow) & F(blue & X F red)'))
    assert dfa.failure and dfa.step(dfa.initial, 'yellow') in dfa.failure
    assert dfa.n_states == 4  # blue to go, red to go, goal, failure


def test_minimal_models_absorb_and_distribute():
    from flloat.pl import PLAnd, PLAtomic, PLFalse, PLOr, PLTrue

    from automaton_monitor.translation import _minimal_models

    a, b, c = PLAtomic('a'), PLAtomic('b'), PLAtomic('c')
    models = _minimal_models(PLAnd([PLOr([a, b]), PLOr([a, c])]))
    assert models == {frozenset({a}), frozenset({b, c})}  # (a | b) & (a | c) = a | (b & c)
    assert _minimal_models(PLOr([a, PLAnd([a, b])])) == {frozenset({a})}
    assert _minimal_models(PLAnd([a, PLFalse()])) == frozenset()
    assert _minimal_models(PLOr([PLTrue(), a])) == {frozenset()}


def test_a_formula_outside_the_positive_fragment_uses_flloats_step(monkeypatch):
    from automaton_monitor import translation

    def not_positive(formula):
        raise translation._NotPositive('test')

    monkeypatch.setattr(translation, '_minimal_models', not_positive)
    formula = classify_task('G(!yellow) & F blue')
    parsed = parse_formula(formula)
    assert translate_with_flloat(formula) == dfa_from_automaton(
        parsed.to_automaton(), formula_propositions(parsed))


def test_a_parse_error_is_a_formula_error():
    with pytest.raises(FormulaError, match='line 1'):
        translate_with_flloat(classify_task('F(blue &'))
