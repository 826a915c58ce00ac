"""The map prior per action (crm_agent.action_prior, ``DQNConfig.prior_actions``)."""

import shutil

import numpy as np

from crm_agent.action_prior import ActionPrior
from crm_agent.dqn import DQNConfig, td_target
from crm_agent.learner import Learner
from crm_agent.lookahead import MapModel, attach_lookahead, snapped_pose
from crm_agent.model_sim import walls_grid
from crm_agent.map_prior import MapPrior
from crm_agent.prior_cache import PriorCache, batch_prior
from crm_agent.replay_buffer import ReplayBuffer, Transitions
from sapientino_contract.dynamics import Dynamics, RobotState, step
from sapientino_contract.features import OBS_DIM, map_state_features
# the state prior's map and task (9 x 5: a wall, a row of yellow with blue at its end; never
# yellow, blue then red) and its ``task`` fixture
from test_map_prior import EXTENT, GAMMA, MAP, task  # noqa: F401


def poses(rng, n):
    """Random poses all over the map's free cells, at the headings and speeds robots have."""
    free = np.array(MAP.free_cells(), dtype=np.float64)
    cell = free[rng.integers(0, len(free), n)]
    x = np.clip(cell[:, 0] + rng.choice([-0.4, -0.2, 0.0, 0.2, 0.4], n), 0, MAP.cols - 1)
    y = np.clip(cell[:, 1] + rng.choice([-0.4, -0.2, 0.0, 0.2, 0.4], n), 0, MAP.rows - 1)
    theta = rng.integers(0, 12, n) * 30.0
    v = rng.choice([0.0, 0.1, 0.2, 0.3, 0.4], n)
    return x, y, theta, v


def reference(prior: MapPrior, model: MapModel, task, x, y, theta, v, u, action):
    """One robot, one action, the slow way: the contract's scalar step through the walls, the
    event the model's colours give, then the state prior where it lands."""
    dyn = Dynamics(v_max=EXTENT.v_max)
    after, _ = step(walls_grid(model.walls), dyn, RobotState(x, y, theta, v), action)
    col, row = int(np.rint(after.x)), int(np.rint(after.y))
    entered = (col, row) != (int(np.rint(x)), int(np.rint(y)))
    symbol = int(model.symbols[row, col]) if entered and model.symbols[row, col] > 0 else 0
    reward = task.reward[u, symbol]
    if task.terminal[u, symbol]:
        return reward
    obs = map_state_features(np.array([after.x]), np.array([after.y]),
                             np.array([after.theta_deg]), np.array([after.v]), EXTENT)
    return reward + GAMMA * prior.values(obs, np.array([task.next_state[u, symbol]]))[0]


def test_each_action_is_its_step_then_the_state_prior(task):
    rng = np.random.default_rng(0)
    model = MapModel.from_grid(MAP, task)
    state = MapPrior(model, task.next_state, task.reward, task.terminal, EXTENT, GAMMA)
    prior = ActionPrior(state)
    x, y, theta, v = poses(rng, 60)
    u = rng.integers(0, task.n_states, 60)
    u = np.where(task.terminal[u, 0], task.initial, u)      # decision states only
    obs = map_state_features(x, y, theta, v, EXTENT).astype(np.float32)
    values = prior.values(obs, u)
    assert values.shape == (60, 5) and values.dtype == np.float32
    # the reference starts from the pose the features tell (float32: on a cell boundary the
    # last bits decide the cell, for the robot's odometry and the prior alike)
    x, y, theta, v = snapped_pose(obs, EXTENT, Dynamics(v_max=EXTENT.v_max))
    want = np.array([[reference(state, model, task, x[i], y[i], theta[i], v[i], u[i], a)
                      for a in range(5)] for i in range(60)])
    np.testing.assert_allclose(values, want, rtol=0, atol=2e-5)
    assert prior.table() is state.table()


def test_the_step_into_the_forbidden_colour_carries_the_tasks_penalty(task):
    """Driving down into the yellow row: FORWARD (faster, into yellow) is worth the failure
    reward and nothing after; every other action stays out and is worth more."""
    model = MapModel.from_grid(MAP, task)
    prior = ActionPrior(MapPrior(model, task.next_state, task.reward, task.terminal, EXTENT,
                                 GAMMA))
    yellow = task.symbol_index('yellow')
    failure = task.reward[task.initial, yellow]
    assert task.terminal[task.initial, yellow] and failure < 0
    found = 0
    for heading in range(0, 360, 30):
        obs = map_state_features(np.array([6.0]), np.array([1.3]), np.array([float(heading)]),
                                 np.array([0.1]), EXTENT)
        row = prior.values(obs, np.array([task.initial]))[0]
        into = np.isclose(row, failure, atol=1e-6)
        if into.any():
            found += 1
            assert (row[~into] > failure + 0.1).all(), (heading, row)
    assert found >= 1


def test_a_target_with_the_prior_is_the_target_of_the_shifted_network(task):
    """``td_target`` given a prior per action (of the next states and the states) is the
    target of a network whose output is the network's plus that prior, for every option that
    reads the Q-values: double DQN, advantage learning, bounded bootstrapping, idle penalty."""
    rng = np.random.default_rng(1)
    n, a = 64, 5
    weights = rng.normal(size=(OBS_DIM, a))
    table = rng.normal(size=(task.n_states, a))

    def online(obs, u):
        return obs @ weights + table[u]

    def target(obs, u):
        return 0.5 * obs @ weights - table[u]

    def prior_of(obs, u):
        return np.sin(obs @ rng_w) + u[:, None] * 0.1

    rng_w = rng.normal(size=(OBS_DIM, a))
    batch = Transitions(obs=rng.uniform(-1, 1, (n, OBS_DIM)), dfa_state=rng.integers(0, 3, n),
                        action=rng.integers(0, a, n), reward=rng.normal(size=n),
                        next_obs=rng.uniform(-1, 1, (n, OBS_DIM)),
                        next_dfa_state=rng.integers(0, 3, n),
                        terminal=(rng.random(n) < 0.2).astype(np.float64))
    batch.next_obs[:8] = batch.obs[:8]                   # idle experiences
    batch.next_dfa_state[:8] = batch.dfa_state[:8]
    bounds = (np.full(task.n_states, -1.5), np.full(task.n_states, 1.5))
    here, after = prior_of(batch.obs, batch.dfa_state), prior_of(batch.next_obs,
                                                                 batch.next_dfa_state)
    for double in (True, False):
        config = DQNConfig(double_dqn=double, advantage_learning=0.3, idle_penalty=0.05)
        got = td_target(online, target, batch, config, bounds, after, here)
        want = td_target(lambda o, u: online(o, u) + prior_of(o, u),
                         lambda o, u: target(o, u) + prior_of(o, u), batch, config, bounds)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        # and the prior matters: without it the target is another
        assert not np.allclose(td_target(online, target, batch, config, bounds), want)


def test_the_learner_adds_it_per_action_and_a_checkpoint_keeps_it(task, tmp_path):
    from crm_agent.checkpoint import load_checkpoint, save_checkpoint

    config = DQNConfig(hidden=8, prior_actions=True)
    learner = Learner(OBS_DIM, task.n_states, config, seed=0)
    model = MapModel.from_grid(MAP, task)
    attach_lookahead(learner, model, task, EXTENT)
    assert isinstance(learner.prior, ActionPrior)
    obs = map_state_features(np.array([0.0, 6.0]), np.array([0.0, 1.3]),
                             np.array([0.0, 270.0]), np.array([0.0, 0.1]), EXTENT)
    u = np.full(2, task.initial)
    raw = learner.fast.q_values(obs, u)
    np.testing.assert_allclose(learner.q_values(obs, u) - raw, learner.prior.values(obs, u),
                               atol=1e-6)
    path = tmp_path / 'prior.pt'
    save_checkpoint(path, learner, task.to_description(), EXTENT, map_model=model)
    loaded = load_checkpoint(path)
    assert loaded.learner.config.prior_actions and isinstance(loaded.learner.prior, ActionPrior)
    np.testing.assert_allclose(loaded.learner.q_values(obs, u), learner.q_values(obs, u),
                               atol=1e-6)
    # off by default and for runs stored before it existed
    # on by default (since 2026-12-25); off for a run stored before the option existed
    assert DQNConfig().prior_actions and not DQNConfig.from_stored({}).prior_actions


def test_the_cache_keeps_a_value_per_action(task):
    rng = np.random.default_rng(2)
    model = MapModel.from_grid(MAP, task)
    prior = ActionPrior(MapPrior(model, task.next_state, task.reward, task.terminal, EXTENT,
                                 GAMMA))
    buffer = ReplayBuffer(50, OBS_DIM)
    x, y, theta, v = poses(rng, 40)
    obs = map_state_features(x, y, theta, v, EXTENT).astype(np.float32)
    buffer.add_batch(Transitions(obs=obs, dfa_state=np.zeros(40, np.int64),
                                 action=rng.integers(0, 5, 40), reward=np.zeros(40, np.float32),
                                 next_obs=obs[::-1].copy(), next_dfa_state=np.zeros(40, np.int64),
                                 terminal=np.zeros(40, np.float32)))
    cache = PriorCache(50)
    index = rng.integers(0, 40, 32)
    got = cache.values(prior, buffer, index)
    want = batch_prior(prior, buffer.take(index))
    for g, w in zip(got, want):
        assert g.shape == (32, 5)
        np.testing.assert_array_equal(g, w)
    computed = cache.computed
    cache.values(prior, buffer, index)
    assert cache.computed == computed                     # nothing computed twice


def test_numpy_and_torch_learners_train_alike_with_it(task):
    """The fast numpy update and torch's, same seed and data, a prior per action: the same
    weights to float32 rounding."""
    rng = np.random.default_rng(3)
    x, y, theta, v = poses(rng, 300)
    obs = map_state_features(x, y, theta, v, EXTENT).astype(np.float32)
    data = Transitions(obs=obs, dfa_state=rng.integers(0, 2, 300),
                       action=rng.integers(0, 5, 300),
                       reward=np.full(300, -0.01, np.float32), next_obs=np.roll(obs, 1, 0),
                       next_dfa_state=rng.integers(0, 2, 300),
                       terminal=np.zeros(300, np.float32))
    config = DQNConfig(hidden=8, learning_starts=0, batch_size=32, prior_actions=True)

    def trained(fast: bool):
        learner = Learner(OBS_DIM, task.n_states, config, seed=0)
        if not fast:
            learner.fast, learner._policy_flat = None, None
        attach_lookahead(learner, MapModel.from_grid(MAP, task), task, EXTENT)
        learner.store(data, 300)
        learner.train(30)
        return learner.q_values(obs[:20], data.dfa_state[:20])

    np.testing.assert_allclose(trained(True), trained(False), rtol=0, atol=1e-4)


def train_headless_on_a_users_map(tmp_path, *flags: str):
    """``train_headless --map FILE --task blue FLAGS`` on a small map of a user's, briefly; the
    checkpoint it saved at the end, loaded."""
    import subprocess
    import sys

    from crm_agent.checkpoint import load_checkpoint

    map_file = tmp_path / 'corridor.txt'
    map_file.write_text('|      |\n| ###  |\n|     b|\n')
    done = subprocess.run(
        [sys.executable, '-m', 'sapientino_train.headless_trainer', '--map', str(map_file),
         '--task', 'blue', *flags, '--episodes', '12', '--robots', '4',
         '--max-episode-steps', '60', '--random-start', '--eval-starts', '4', '--hidden', '8',
         '--learning-starts', '20', '--no-tensorboard', '--seed', '1',
         '--run-dir', str(tmp_path / 'run')], capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    loaded = load_checkpoint(tmp_path / 'run' / 'checkpoints' / 'last.pt')
    shutil.rmtree(tmp_path / 'run')
    return loaded


def test_train_headless_with_prior_actions(tmp_path):
    """``train_headless --map FILE --task ...`` (a user's map, the defaults): the run trains,
    its checkpoint keeps the prior per action, and the loaded learner's Q-values carry it for
    the map model the run learned; ``--no-prior-actions`` gives the state prior instead."""
    plain = train_headless_on_a_users_map(tmp_path, '--no-prior-actions')
    assert not plain.learner.config.prior_actions
    assert isinstance(plain.learner.prior, MapPrior)
    loaded = train_headless_on_a_users_map(tmp_path)
    learner = loaded.learner
    assert learner.config.prior_actions and isinstance(learner.prior, ActionPrior)
    obs = map_state_features(np.array([4.0]), np.array([2.0]), np.zeros(1), np.zeros(1),
                             loaded.extent)
    u = np.zeros(1, np.int64)
    np.testing.assert_allclose(learner.q_values(obs, u) - learner.fast.q_values(obs, u),
                               learner.prior.values(obs, u), atol=1e-6)
