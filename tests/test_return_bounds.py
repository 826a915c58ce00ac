"""crm_agent.return_bounds: bounds of any return per DFA state; the learner clips to them."""

import copy

import numpy as np
import pytest
import torch

from automaton_monitor.shaping import RewardSettings
from automaton_monitor.task import Task
from crm_agent.dqn import Batch, DQNConfig, td_target
from crm_agent.learner import Learner
from crm_agent.network import GatedExpertQNetwork
from crm_agent.return_bounds import return_bounds

torch.set_num_threads(1)


def test_default_two_colour_task_bounds():
    task = Task.from_task_string('blue,green')
    bounds = return_bounds(task.to_description(), 0.99)
    # States 0, 1, 2 = nothing yet, blue seen, accepting: Phi = 0, 0.5, 0.
    np.testing.assert_allclose(bounds.low[:2], [-2.0, -2.5], atol=1e-6)
    np.testing.assert_allclose(bounds.high[:2], [0.99, 0.49], atol=1e-6)


@pytest.mark.parametrize('settings, tight', [
    (RewardSettings(), True), (RewardSettings(shaping='none'), True),
    (RewardSettings(step_cost=0.0), True),
    (RewardSettings(step_cost=-0.02, goal_reward=2.0, failure_reward=-0.5, shaping_scale=2.0),
     True),
    (RewardSettings(gamma=0.9), True),
    # A step reward: wandering for ever pays, so the high bound adds it to the goal (loose).
    (RewardSettings(step_cost=0.01), False)])
def test_every_return_of_random_episodes_lies_within_the_bounds(settings, tight):
    """Random label sequences through the real reward table, from every decision state, until
    acceptance or failure (or 3 000 steps, when the rest is worth less than 1e-9)."""
    task = Task.from_task_string('blue,red,green', settings)
    bounds = return_bounds(task.to_description(), settings.gamma)
    rng = np.random.default_rng(0)
    decision = np.flatnonzero(~np.asarray(task.is_terminal_state))
    for start in decision:
        returns = []
        for episode in range(400):
            u, ret, discount = int(start), 0.0, 1.0
            # Half the episodes see a colour on 30 % of the steps, half on 1 % (long ones).
            p_event = 0.3 if episode % 2 else 0.01
            for _ in range(3000):
                symbol = int(rng.integers(1, task.n_symbols)) if rng.random() < p_event else 0
                ret += discount * float(task.reward[u, symbol])
                discount *= settings.gamma
                u = int(task.next_state[u, symbol])
                if task.is_terminal_state[u]:
                    break
            returns.append(ret)
        assert bounds.low[start] - 1e-5 <= min(returns)
        assert max(returns) <= bounds.high[start] + 1e-5
        # Not vacuous: the best random episode comes close to the high bound.
        spread = bounds.high[start] - bounds.low[start]
        assert not tight or bounds.high[start] - max(returns) < 0.3 * spread


def test_no_bounds_where_none_follow_from_the_description():
    seed = Task.from_task_string('blue', RewardSettings.seed_advance()).to_description()
    assert return_bounds(seed, 0.99) is None               # advance rewards can repeat
    plain = Task.from_task_string('blue').to_description()
    assert return_bounds(plain, 0.95) is None              # shaping gamma 0.99 != 0.95
    assert return_bounds({'n_states': 2}, 0.99) is None    # no reward settings at all
    broken = copy.deepcopy(plain)
    del broken['reward']['step_cost']
    with pytest.raises(ValueError, match='step_cost'):
        return_bounds(broken, 0.99)


def test_target_bootstraps_from_the_clipped_next_value():
    """A network whose values ran away (here: a head bias of 50) bootstraps from the bound of
    the next state's DFA state instead; with the option off it bootstraps from 50."""
    torch.manual_seed(0)
    net = GatedExpertQNetwork(6, 3, 5, 4)
    with torch.no_grad():
        net.b_head.fill_(50.0)
    obs = torch.zeros(3, 6)
    batch = Batch(obs, torch.tensor([0, 1, 1]), torch.tensor([1, 1, 1]), torch.full((3,), -0.01),
                  obs, torch.tensor([0, 1, 0]), torch.zeros(3))
    low, high = torch.tensor([-2.0, -2.5, 0.0]), torch.tensor([0.99, 0.49, 0.0])
    config = DQNConfig(advantage_learning=0.0, idle_penalty=0.0)
    clipped = td_target(net, net, batch, config, (low, high))
    torch.testing.assert_close(clipped, -0.01 + 0.99 * torch.tensor([0.99, 0.49, 0.99]))
    off = DQNConfig(advantage_learning=0.0, idle_penalty=0.0, bound_bootstrap=False)
    unclipped = td_target(net, net, batch, off, (low, high))
    assert bool((unclipped > 40).all())
    with torch.no_grad():
        net.b_head.fill_(-50.0)
    torch.testing.assert_close(td_target(net, net, batch, config, (low, high)),
                               -0.01 + 0.99 * torch.tensor([-2.0, -2.5, -2.0]))


def test_learner_checks_its_bounds_and_the_numpy_path_uses_them():
    learner = Learner(6, 3, DQNConfig(hidden=4, batch_size=8, learning_starts=0))
    with pytest.raises(ValueError, match='3 entries'):
        learner.set_return_bounds((np.zeros(2), np.ones(2)))
    with pytest.raises(ValueError, match='low bound is above'):
        learner.set_return_bounds((np.ones(3), np.zeros(3)))
    learner.set_return_bounds((np.full(3, -1.0), np.full(3, 0.5)))
    assert learner.fast is not None
    np.testing.assert_array_equal(learner.fast.bounds[1], np.full(3, 0.5, np.float32))
    learner.set_return_bounds(None)
    assert learner.fast.bounds is None and learner.return_bounds is None


def test_a_stored_configuration_without_the_field_ran_without_bounds(tmp_path):
    """Checkpoints and run files made before bounded bootstrapping existed resume as they ran."""
    stored = DQNConfig().to_dict()
    del stored['bound_bootstrap']
    assert DQNConfig.from_stored(stored).bound_bootstrap is False
    assert DQNConfig.from_dict({}).bound_bootstrap is True  # a new configuration: the default


def test_loaded_checkpoint_and_headless_trainer_set_the_task_bounds(tmp_path):
    from crm_agent.checkpoint import load_checkpoint, save_checkpoint
    from sapientino_contract.features import Extent
    from sapientino_train.headless_trainer import HeadlessTrainer, TrainerOptions

    trainer = HeadlessTrainer(TrainerOptions(map='map2_easy', episodes=1, quiet=True,
                                             tensorboard=False), DQNConfig(hidden=4))
    want = return_bounds(trainer.description, 0.99)
    np.testing.assert_array_equal(trainer.learner.return_bounds.high, want.high)
    path = save_checkpoint(tmp_path / 'c.pt', trainer.learner, trainer.description,
                           Extent(9, 4))
    loaded = load_checkpoint(path).learner
    np.testing.assert_array_equal(loaded.return_bounds.low, want.low)
    np.testing.assert_array_equal(loaded.fast.bounds[1], want.high)


def test_describe_names_each_decision_state_or_why_there_are_none():
    from crm_agent.return_bounds import describe

    bounds = return_bounds(Task.from_task_string('blue,green').to_description(), 0.99)
    assert describe(bounds, np.array([0, 1])) == (
        'return bounds per DFA state: 0: [-2, 0.99], 1: [-2.5, 0.49]')
    assert 'not clipped' in describe(None)
