"""The JSON description of a task DFA (format ``sapientino-dfa/1``, docs/interfaces.md).

No ROS and no flloat here: an agent or an offline tool rebuilds the step function from this.

::

    {"format": "sapientino-dfa/1", "formula": "blue,green", "formula_kind": "colours",
     "propositions": ["blue", "green"], "n_states": 3, "initial": 0,
     "accepting": [2], "failure": [], "distance": [2, 1, 0],
     "transitions": [{"": 0, "blue": 1, "green": 0}, ...],
     "potential": [0.0, 0.5, 0.0],
     "reward": {"step_cost": -0.01, "goal_reward": 1.0, "failure_reward": -1.0,
                "shaping": "potential", "gamma": 0.99, "shaping_scale": 1.0,
                "advance_reward": 500.0}}

``formula`` is the task string as given (for ``colours`` the list; its LDLf expansion is
:func:`automaton_monitor.formula.colour_sequence_formula`). ``distance`` (``null`` = failure)
and ``potential`` are derived from the graph; :func:`parse_description` checks that they agree
with it, so a description cannot silently disagree with its own transitions.
"""

from __future__ import annotations

import json
import math
from dataclasses import fields
from typing import Any

from automaton_monitor.dfa import Dfa
from automaton_monitor.formula import FORMULA_KINDS
from automaton_monitor.shaping import RewardSettings, potentials

FORMAT = 'sapientino-dfa/1'

_FIELDS = ('format', 'formula', 'formula_kind', 'propositions', 'n_states', 'initial',
           'accepting', 'failure', 'distance', 'transitions', 'potential', 'reward')


class DescriptionError(ValueError):
    """A DFA description that cannot be used; the message names the field."""

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f'DFA description, field {field!r}: {problem}')
        self.field = field


def make_description(dfa: Dfa, settings: RewardSettings, formula: str,
                     formula_kind: str) -> dict:
    """The JSON-ready description of ``dfa`` rewarded with ``settings``."""
    return {
        'format': FORMAT,
        'formula': formula,
        'formula_kind': formula_kind,
        'propositions': list(dfa.propositions),
        'n_states': dfa.n_states,
        'initial': dfa.initial,
        'accepting': list(dfa.accepting),
        'failure': list(dfa.failure),
        'distance': dfa.distance_to_accept(),
        'transitions': [dict(row) for row in dfa.transitions],
        'potential': [float(p) for p in potentials(dfa, settings)],
        'reward': settings.to_dict(),
    }


def parse_description(description: Any) -> tuple[Dfa, RewardSettings, str, str]:
    """Validate a description; return ``(dfa, reward_settings, formula, formula_kind)``.

    Raises :class:`DescriptionError` naming the first field that is wrong.
    """
    if not isinstance(description, dict):
        raise DescriptionError('<root>',
                               f'expected a JSON object, got {type(description).__name__}')
    for name in _FIELDS:
        if name not in description:
            raise DescriptionError(name, 'missing')
    if description['format'] != FORMAT:
        raise DescriptionError('format', f'expected {FORMAT!r}, got {description["format"]!r}')
    formula = _typed(description, 'formula', str)
    formula_kind = _typed(description, 'formula_kind', str)
    if formula_kind not in FORMULA_KINDS:
        raise DescriptionError('formula_kind', f'must be one of {FORMULA_KINDS}, got '
                               f'{formula_kind!r}')
    propositions = _typed(description, 'propositions', list)
    if not all(isinstance(p, str) and p for p in propositions):
        raise DescriptionError('propositions', 'must be a list of non-empty strings')
    n_states = _integer(description, 'n_states')
    initial = _integer(description, 'initial')
    accepting = _integer_list(description, 'accepting')
    failure = _integer_list(description, 'failure')
    rows = _typed(description, 'transitions', list)
    transitions = []
    for u, row in enumerate(rows):
        if not isinstance(row, dict) or not all(
                isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool)
                for k, v in row.items()):
            raise DescriptionError(f'transitions[{u}]', 'must map labels to state numbers')
        transitions.append(dict(row))
    try:
        dfa = Dfa(n_states, initial, tuple(accepting), tuple(failure), tuple(propositions),
                  tuple(transitions))
    except ValueError as error:
        raise DescriptionError('transitions', str(error)) from error
    if tuple(failure) != dfa.computed_failure():
        raise DescriptionError('failure', f'{failure} disagrees with the transitions, which '
                               f'give {list(dfa.computed_failure())}')
    if description['distance'] != dfa.distance_to_accept():
        raise DescriptionError('distance', f'{description["distance"]} disagrees with the '
                               f'transitions, which give {dfa.distance_to_accept()}')
    settings = _reward_settings(description['reward'])
    potential = _typed(description, 'potential', list)
    expected = potentials(dfa, settings)
    if len(potential) != n_states or not all(
            isinstance(p, (int, float)) and math.isclose(p, e, rel_tol=1e-12, abs_tol=1e-12)
            for p, e in zip(potential, expected)):
        raise DescriptionError('potential', f'{potential} disagrees with the graph and the '
                               f'reward settings, which give {expected.tolist()}')
    return dfa, settings, formula, formula_kind


def to_json(description: dict) -> str:
    """Compact, key-ordered JSON (what ``dfa/description`` carries)."""
    return json.dumps(description, sort_keys=True, separators=(',', ':'))


def from_json(text: str) -> dict:
    """Parse description JSON; a syntax error is a :class:`DescriptionError`."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as error:
        raise DescriptionError('<root>', f'not JSON: {error}') from error


def _typed(description: dict, name: str, kind: type) -> Any:
    value = description[name]
    if not isinstance(value, kind):
        raise DescriptionError(name, f'expected {kind.__name__}, got {type(value).__name__}')
    return value


def _integer(description: dict, name: str) -> int:
    value = description[name]
    if not isinstance(value, int) or isinstance(value, bool):
        raise DescriptionError(name, f'expected an integer, got {value!r}')
    return value


def _integer_list(description: dict, name: str) -> list[int]:
    value = _typed(description, name, list)
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
        raise DescriptionError(name, f'expected a list of integers, got {value!r}')
    return value


def _reward_settings(value: Any) -> RewardSettings:
    if not isinstance(value, dict):
        raise DescriptionError('reward', f'expected an object, got {type(value).__name__}')
    known = {f.name for f in fields(RewardSettings)}
    unknown = set(value) - known
    if unknown:
        raise DescriptionError('reward', f'unknown setting(s) {sorted(unknown)}')
    missing = known - set(value)
    if missing:
        raise DescriptionError('reward', f'missing setting(s) {sorted(missing)}')
    for name in known - {'shaping'}:
        if not isinstance(value[name], (int, float)) or isinstance(value[name], bool):
            raise DescriptionError(f'reward.{name}', f'expected a number, got {value[name]!r}')
    try:
        return RewardSettings(**{name: (value[name] if name == 'shaping' else float(value[name]))
                                 for name in known})
    except ValueError as error:
        raise DescriptionError('reward', str(error)) from error
