"""Task strings: which parser they go to, the shorthand expansion, parse errors with positions."""

import pytest

from automaton_monitor.formula import (
    FormulaError, classify_task, colour_sequence_formula, formula_propositions, parse_formula)


@pytest.mark.parametrize('task, kind', [
    ('blue', 'colours'),
    ('blue,green', 'colours'),
    (' blue , red,green ', 'colours'),
    ('<!blue*; blue; !green*; green>end', 'ldlf'),
    ('[true*]<blue>tt', 'ldlf'),
    ('F(blue & X F green)', 'ltlf'),
    ('F blue', 'ltlf'),
    ('!green U blue', 'ltlf'),
])
def test_classify(task, kind):
    assert classify_task(task).kind == kind
    assert classify_task(task).source == task


def test_shorthand_expands_to_the_seed_ldlf_form():
    assert colour_sequence_formula(['blue']) == '<!blue*; blue>end'
    assert classify_task('blue, green').text == '<!blue*; blue; !green*; green>end'
    assert classify_task('blue,red,yellow,green').text == (
        '<!blue*; blue; !red*; red; !yellow*; yellow; !green*; green>end')
    assert classify_task('blue,green').parser_kind == 'ldlf'


def test_formulas_parse_with_flloat_and_report_propositions():
    for task, props in [('blue,green', ('blue', 'green')),
                        ('F(blue & X F(red & X F green))', ('blue', 'green', 'red')),
                        ('<!blue*; blue>end', ('blue',))]:
        assert formula_propositions(parse_formula(classify_task(task))) == props


@pytest.mark.parametrize('task, line, column, words', [
    # LDLf without the closing '>': lark reports the end of the formula.
    ('<!blue*; blue; !green*; green', 1, 25, 'end of formula'),
    ('F(blue & X F green', 1, 14, 'end of formula'),
    # Upper-case letters are reserved for operators: the position is the offending character.
    ('F(Blue)', 1, 3, "No terminal matches 'B'"),
])
def test_parse_errors_carry_message_and_position(task, line, column, words):
    with pytest.raises(FormulaError) as caught:
        parse_formula(classify_task(task))
    error = caught.value
    assert (error.line, error.column) == (line, column)
    assert f'line {line}, column {column}' in str(error)
    assert words in str(error)
    assert error.formula == task


@pytest.mark.parametrize('task, words', [
    ('', 'empty'),
    ('   ', 'empty'),
    ('blue,end', 'reserved'),
    ('tt', 'reserved'),
])
def test_bad_task_strings(task, words):
    with pytest.raises(FormulaError, match=words):
        classify_task(task)


def test_colour_names_must_be_propositions():
    with pytest.raises(FormulaError, match='not a valid proposition'):
        colour_sequence_formula(['Blue'])
    with pytest.raises(FormulaError, match='empty'):
        colour_sequence_formula([])
