"""crm_agent.options: one definition per option, projected onto flags and node parameters."""

import argparse
from dataclasses import dataclass, field

import pytest

from crm_agent.agent_options import AgentOptions, ConfigError, dynamics_defaults
from crm_agent.options import (RunOptions, add_arguments, field_help, from_arguments,
                               parameter_table, parse_bool)
from sapientino_contract.dynamics import DEFAULT_DYNAMICS, Dynamics


@dataclass
class Example:
    episodes: int = 10
    """training episodes"""
    crm: bool = True
    """counterfactual experiences"""
    robots: list[str] = field(default_factory=lambda: [''])
    """robot namespaces"""
    rate: float = 0.5
    """a rate,
    over two lines"""


def test_help_is_the_string_under_each_field():
    assert field_help(Example) == {'episodes': 'training episodes',
                                   'crm': 'counterfactual experiences',
                                   'robots': 'robot namespaces', 'rate': 'a rate, over two lines'}


def test_flags_with_one_boolean_convention_round_trip():
    parser = argparse.ArgumentParser()
    add_arguments(parser, Example, exclude=('robots',))
    args = parser.parse_args(['--episodes', '3', '--no-crm', '--rate', '0.25'])
    assert from_arguments(Example, args, exclude=('robots',)) == Example(3, False, [''], 0.25)
    assert parser.parse_args([]).crm is True and parser.parse_args(['--crm']).crm is True
    with pytest.raises(SystemExit):
        parser.parse_args(['--crm', 'false'])     # not a second boolean form


def test_only_some_fields_become_flags():
    parser = argparse.ArgumentParser()
    add_arguments(parser, Example, only=('crm', 'rate'))
    assert vars(parser.parse_args(['--no-crm'])) == {'crm': False, 'rate': 0.5}
    with pytest.raises(SystemExit):
        parser.parse_args(['--episodes', '3'])
    with pytest.raises(ValueError, match="Example has no option 'seed'"):
        add_arguments(argparse.ArgumentParser(), Example, only=('seed',))


def test_parameters_take_the_same_defaults_and_help():
    table = parameter_table(Example, overrides={'rate': 0.1})
    assert table['episodes'] == (10, 'training episodes')
    assert table['robots'] == ([''], 'robot namespaces') and table['rate'][0] == 0.1


@pytest.mark.parametrize('text, value', [('true', True), ('False', False), ('1', True),
                                         (' off ', False), (True, True), (0, False)])
def test_parse_bool(text, value):
    assert parse_bool(text) is value


def test_parse_bool_refuses_what_it_does_not_know():
    with pytest.raises(ValueError, match="double_dqn must be true or false, got 'maybe'"):
        parse_bool('maybe', 'double_dqn')


def agent_parameters(**changes):
    values = {name: default for name, (default, _) in parameter_table(AgentOptions).items()}
    return {**values, **changes}


def test_agent_options_from_parameters_name_the_bad_one():
    assert AgentOptions.from_parameters(agent_parameters()) == AgentOptions()
    for changes, message in [({'mode': 'fly'}, "parameter 'mode' must be one of train, eval"),
                             ({'episodes': -1}, "'episodes' must be a non-negative integer"),
                             ({'accel': 0.0}, "'accel' must be a positive number"),
                             ({'crm': 'yes'}, "'crm' must be true or false"),
                             ({'robots': ['a', '/a']}, 'lists a namespace twice'),
                             ({'mode': 'eval'}, "needs parameter 'checkpoint'"),
                             ({'episode_reset': 'teleport'}, "'episode_reset' must be"),
                             ({'learn_fraction': 1.5}, "'learn_fraction' must be in"),
                             ({'turn_deg': 400.0}, 'dynamics parameters: turn_deg')]:
        with pytest.raises(ConfigError, match=message):
            AgentOptions.from_parameters(agent_parameters(**changes))


def test_agent_dynamics_defaults_are_the_contract_or_the_checkpoint():
    options = AgentOptions.from_parameters(agent_parameters(accel=0.2))
    assert options.dynamics == Dynamics(accel=0.2)
    assert AgentOptions().dynamics == DEFAULT_DYNAMICS
    assert dynamics_defaults(Dynamics(turn_deg=45.0)) == {
        'v_max': 0.4, 'turn_deg': 45.0, 'accel': 0.1, 'dt': 1.0}


def test_the_options_every_run_has_are_defined_once():
    from sapientino_train.headless_trainer import TrainerOptions
    from sapientino_train.offline_trainer import OfflineOptions

    shared = field_help(RunOptions)
    for cls in (AgentOptions, TrainerOptions, OfflineOptions):
        assert issubclass(cls, RunOptions)
        assert {name: field_help(cls)[name] for name in shared} == shared
    parser = argparse.ArgumentParser()
    add_arguments(parser, TrainerOptions)
    assert parser.parse_args(['--no-crm', '--seed', '3']).crm is False
