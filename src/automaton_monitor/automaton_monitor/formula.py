"""The task string: an LDLf formula, an LTLf formula or a colour-list shorthand.

No ROS here. Parsing and the formula -> automaton translation are flloat's (``LDLfParser``,
``LTLfParser``, ``formula.to_automaton()``); this module only decides which parser a task string
goes to, expands the shorthand, and turns the parser's exceptions into :class:`FormulaError`
with the parser's message and position.

Which kind a task string is:

- it contains ``<`` or ``[`` -> LDLf (``<!blue*; blue; !green*; green>end``);
- it is a comma-separated list of lower-case names (``blue,green``, ``blue``) -> the colour
  shorthand, expanded to the seed's LDLf form :func:`colour_sequence_formula`. A single name is
  therefore the shorthand (visit that colour), not the LTLf atom "blue holds at step 0";
- anything else -> LTLf (``F(blue & X F green)``).
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from typing import Any

FORMULA_KINDS = ('ldlf', 'ltlf', 'colours')

#: flloat's proposition names: lower-case start, then lower-case letters, digits, ``_``.
PROPOSITION_PATTERN = re.compile(r'[a-z][a-z0-9_]*')

#: Words the flloat grammars reserve (case-insensitive for end/last); a colour cannot be one.
RESERVED_WORDS = frozenset({'end', 'last', 'tt', 'ff', 'true', 'false'})


# lark puts the position into its message; we report it once, in our own words.
_LARK_POSITION = re.compile(r',?\s*at line \d+,? col(?:umn)? \d+\.?')


class FormulaError(ValueError):
    """A task string that cannot be turned into a DFA.

    ``line`` and ``column`` are 1-based positions in ``formula`` when the parser reported one.
    """

    def __init__(self, message: str, formula: str = '', line: int | None = None,
                 column: int | None = None) -> None:
        super().__init__(message)
        self.formula = formula
        self.line = line
        self.column = column


@dataclass(frozen=True)
class TaskFormula:
    """A classified task string.

    ``text`` is the formula handed to flloat (the LDLf expansion for the shorthand), ``kind`` one
    of :data:`FORMULA_KINDS`, ``source`` the task string as the user wrote it, ``colours`` the
    shorthand's colour names in order (empty for a formula).
    """

    text: str
    kind: str
    source: str
    colours: tuple[str, ...] = ()

    @property
    def parser_kind(self) -> str:
        """Which flloat grammar parses ``text``: ``'ldlf'`` or ``'ltlf'``."""
        return 'ltlf' if self.kind == 'ltlf' else 'ldlf'


def colour_sequence_formula(colours: list[str] | tuple[str, ...]) -> str:
    """The seed's LDLf form for "visit these colours in this order".

    ``['blue', 'green']`` -> ``<!blue*; blue; !green*; green>end``: any steps without blue, a
    blue step, any steps without green, a green step, and the trace ends (the episode stops at
    acceptance, so "ends" costs nothing).
    """
    if not colours:
        raise FormulaError('the colour list is empty: name at least one colour')
    for name in colours:
        if not PROPOSITION_PATTERN.fullmatch(name):
            raise FormulaError(
                f'colour name {name!r} is not a valid proposition (lower-case letter, then '
                'lower-case letters, digits or _)', ','.join(colours))
        if name.lower() in RESERVED_WORDS:
            raise FormulaError(f'colour name {name!r} is a reserved word of the formula '
                               f'language ({", ".join(sorted(RESERVED_WORDS))})',
                               ','.join(colours))
    return '<' + '; '.join(f'!{name}*; {name}' for name in colours) + '>end'


def classify_task(task: str) -> TaskFormula:
    """Decide the kind of ``task`` (see the module docstring) and expand the shorthand."""
    text = task.strip()
    if not text:
        raise FormulaError('the task is empty: give a formula or a colour list such as '
                           "'blue,green'", task)
    if '<' in text or '[' in text:
        return TaskFormula(text, 'ldlf', task)
    names = [name.strip() for name in text.split(',')]
    if all(PROPOSITION_PATTERN.fullmatch(name) for name in names):
        return TaskFormula(colour_sequence_formula(names), 'colours', task, tuple(names))
    return TaskFormula(text, 'ltlf', task)


def parse_formula(formula: TaskFormula) -> Any:
    """Parse ``formula.text`` with flloat; return the flloat formula object.

    Raises :class:`FormulaError` with the parser's message, line and column.
    """
    from lark.exceptions import LarkError, UnexpectedInput

    language = 'LTLf' if formula.parser_kind == 'ltlf' else 'LDLf'
    try:
        return _parser(formula.parser_kind)(formula.text)
    except UnexpectedInput as error:
        # lark's message is several lines (expected tokens); its first line names the problem.
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else 'syntax error'
        first_line = _LARK_POSITION.sub('', first_line).replace("Token('$END', '')",
                                                                'end of formula')
        context = error.get_context(formula.text).rstrip('\n')
        raise FormulaError(
            f'cannot parse {language} formula {formula.text!r}: {first_line} '
            f'(line {error.line}, column {error.column})\n{context}',
            formula.text, error.line, error.column) from error
    except (LarkError, ValueError, AssertionError) as error:
        raise FormulaError(f'cannot parse {language} formula {formula.text!r}: {error}',
                           formula.text) from error


@functools.lru_cache(maxsize=None)
def _parser(parser_kind: str) -> Any:
    # Building a flloat parser compiles its lark grammar (tens of ms): do it once per kind.
    if parser_kind == 'ltlf':
        from flloat.parser.ltlf import LTLfParser
        return LTLfParser()
    from flloat.parser.ldlf import LDLfParser
    return LDLfParser()


def formula_propositions(parsed: Any) -> tuple[str, ...]:
    """The propositions (atoms) of a parsed flloat formula, sorted."""
    return tuple(sorted(str(label) for label in parsed.find_labels()))
