"""One definition per option, projected onto CLI flags and ROS parameters (no ROS here).

An option is a field of a dataclass with a type, a default and, on the line under it, a string
literal: its help (as CleanRL's ``Args`` and tyro read them)::

    @dataclass
    class DQNConfig:
        gamma: float = 0.99
        '''discount factor'''

From that one definition:

* :func:`add_arguments` makes the CLI flags (``gamma`` -> ``--gamma``; a boolean ``crm`` ->
  ``--crm`` / ``--no-crm``, the one boolean convention of every command line here);
* :func:`from_arguments` builds the dataclass back from the parsed flags;
* :func:`parameter_table` gives a node its parameters (name -> default, help); ROS parameters
  are typed, so a boolean there is ``true`` / ``false`` (``./run.sh --agent-param crm:=false``).

:func:`parse_bool` reads a boolean written as text (a stored configuration, a YAML file) and
refuses anything it does not know.
"""

from __future__ import annotations

import argparse
import ast
import functools
import inspect
import textwrap
from dataclasses import MISSING, dataclass, fields, is_dataclass
from typing import Any, Iterable

TRUE_WORDS = ('1', 'true', 'yes', 'on')
FALSE_WORDS = ('0', 'false', 'no', 'off')


@dataclass
class RunOptions:
    """The options every run has, defined once: ``agent_node``'s parameters, ``train_headless``'s
    and ``train_offline``'s flags (their option classes derive from this one)."""

    seed: int = 0
    """seed of the network initialisation, exploration and minibatch sampling"""
    crm: bool = True
    """counterfactual experiences for every DFA state (off: only the real transition)"""
    max_episode_steps: int = 500
    """time limit of an episode in steps (not a terminal state for the learner)"""


@functools.cache
def field_help(cls: type) -> dict[str, str]:
    """Field name -> the string literal under the field in the class body (its help)."""
    helps: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not is_dataclass(klass) or klass is object:
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        body = ast.parse(source).body[0].body
        for node, following in zip(body, body[1:]):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                    and isinstance(following, ast.Expr)
                    and isinstance(following.value, ast.Constant)
                    and isinstance(following.value.value, str)):
                helps[node.target.id] = ' '.join(str(following.value.value).split())
    return helps


def defaults(cls: type) -> dict[str, Any]:
    """Field name -> default value of every field of the dataclass ``cls``."""
    out = {}
    for f in fields(cls):
        if f.default is not MISSING:
            out[f.name] = f.default
        elif f.default_factory is not MISSING:
            out[f.name] = f.default_factory()
    return out


def flag(name: str) -> str:
    """The CLI flag of a field: ``max_episode_steps`` -> ``--max-episode-steps``."""
    return '--' + name.replace('_', '-')


def add_arguments(parser: argparse.ArgumentParser, cls: type, title: str | None = None,
                  overrides: dict[str, Any] | None = None,
                  exclude: Iterable[str] = (), required: Iterable[str] = (),
                  only: Iterable[str] | None = None) -> None:
    """One flag per field of ``cls`` (help from its docstring line, default shown).

    ``overrides``: defaults that differ from the class's (a command whose default run is
    another); ``exclude``: fields that get no flag; ``required``: flags that must be given;
    ``only``: flags for these fields alone (a command that passes a few options on)."""
    group = parser.add_argument_group(title) if title else parser
    helps = field_help(cls)
    values = {**defaults(cls), **(overrides or {})}
    exclude, required = set(exclude), set(required)
    names = {f.name for f in fields(cls)}
    if only is not None:
        unknown = sorted(set(only) - names)
        if unknown:
            raise ValueError(f'{cls.__name__} has no option {unknown[0]!r}')
        exclude |= names - set(only)
    for f in fields(cls):
        if f.name in exclude:
            continue
        default = values[f.name]
        text = f'{helps.get(f.name, "")} (default: {default!r})'
        if isinstance(default, bool):
            group.add_argument(flag(f.name), action=argparse.BooleanOptionalAction,
                               default=default, help=text)
        else:
            group.add_argument(flag(f.name), type=type(default), default=default, help=text,
                               required=f.name in required)


def from_arguments(cls: type, args: argparse.Namespace, exclude: Iterable[str] = ()):
    """The dataclass ``cls`` from parsed flags (``cls.from_dict`` when it has one, which
    validates)."""
    values = {f.name: getattr(args, f.name) for f in fields(cls) if f.name not in exclude}
    from_dict = getattr(cls, 'from_dict', None)
    return from_dict(values) if from_dict is not None else cls(**values)


def parameter_table(cls: type, overrides: dict[str, Any] | None = None
                    ) -> dict[str, tuple[Any, str]]:
    """Field name -> (default, help): what a node declares as its parameters."""
    helps = field_help(cls)
    values = {**defaults(cls), **(overrides or {})}
    return {f.name: (values[f.name], helps.get(f.name, '')) for f in fields(cls)}


def parse_bool(value: Any, name: str = 'value') -> bool:
    """A boolean from a bool, 0/1 or one of :data:`TRUE_WORDS` / :data:`FALSE_WORDS`;
    ValueError naming ``name`` otherwise."""
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)) and value in (0, 1):
        return bool(value)
    if isinstance(value, str):
        word = value.strip().lower()
        if word in TRUE_WORDS:
            return True
        if word in FALSE_WORDS:
            return False
    raise ValueError(f'{name} must be true or false, got {value!r}')
