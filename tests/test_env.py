"""The gymnasium environment Sapientino-v0 (sapientino_sim.env)."""

import math

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sapientino_sim  # noqa: F401  (registers Sapientino-v0)
from sapientino_contract.dynamics import Action, Dynamics, initial_state, step
from sapientino_contract.maps import MapError, load_map


def test_registered_on_import_and_passes_the_env_checker():
    env = gymnasium.make('Sapientino-v0', map_name='map2_hard')
    check_env(env.unwrapped, skip_render_check=True)
    env = gymnasium.make('Sapientino-v0', map_name='map3_hard', random_start=True)
    check_env(env.unwrapped, skip_render_check=True)


def test_spaces_observation_and_info():
    env = gymnasium.make('Sapientino-v0', map_name='map1_easy')
    assert env.action_space == gymnasium.spaces.Discrete(5)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32
    np.testing.assert_allclose(obs, [2.0, 1.0, math.pi / 2, 0.0], rtol=1e-6)
    assert info == {'x': 2.0, 'y': 2.0, 'theta_deg': 90.0, 'v': 0.0, 'colour_event': None}
    obs, reward, terminated, truncated, info = env.step(int(Action.FORWARD))
    assert (reward, terminated, truncated) == (0.0, False, False)
    assert info['v'] == 0.1 and info['y'] == pytest.approx(1.9)
    assert obs[1] == pytest.approx(1.1, abs=1e-6)


def test_env_follows_the_dynamics_and_reports_colour_events():
    grid = load_map('map2_easy')
    dyn = Dynamics()
    env = gymnasium.make('Sapientino-v0', map_name='map2_easy')
    _, info = env.reset(seed=1)
    state = initial_state(grid)
    rng = np.random.default_rng(1)
    seen = set()
    for action in rng.integers(0, 5, 2000):
        state, event = step(grid, dyn, state, int(action))
        _, reward, terminated, _, info = env.step(int(action))
        assert (info['x'], info['y'], info['theta_deg'], info['v']) == (
            state.x, state.y, state.theta_deg, state.v)
        assert info['colour_event'] == event
        assert reward == 0.0 and not terminated
        seen.add(event)
    assert {'blue', 'green'} <= seen


def test_map_text_initial_cell_start_event_and_time_limit():
    env = gymnasium.make('Sapientino-v0', map_text='|r  |\n|   |\n', initial_cell=(0, 0),
                         max_episode_steps=3, v_max=0.3)
    _, info = env.reset()
    assert info['colour_event'] == 'red'
    assert env.unwrapped.dyn.v_max == 0.3
    truncated = [env.step(4)[3] for _ in range(3)]
    assert truncated == [False, False, True]


def test_bad_arguments_are_refused():
    with pytest.raises(MapError, match=r'<map_text>:1:3: unknown cell character'):
        gymnasium.make('Sapientino-v0', map_text='| x |\n')
    with pytest.raises(MapError, match='start cell'):
        gymnasium.make('Sapientino-v0', map_name='map1_easy', initial_cell=(9, 9))
    with pytest.raises(ValueError, match='accel'):
        gymnasium.make('Sapientino-v0', accel=-1.0)
    env = gymnasium.make('Sapientino-v0')
    env.reset()
    with pytest.raises(ValueError, match='action'):
        env.step(7)


def test_random_start_is_seeded_and_ansi_render():
    env = gymnasium.make('Sapientino-v0', map_name='map3_easy', random_start=True,
                         render_mode='ansi')
    first = [env.reset(seed=5)[1] for _ in range(1)] + [env.reset()[1] for _ in range(5)]
    again = [env.reset(seed=5)[1] for _ in range(1)] + [env.reset()[1] for _ in range(5)]
    assert first == again
    assert len({(i['x'], i['y'], i['theta_deg']) for i in first}) > 1
    assert all(i['colour_event'] is None for i in first)
    text = env.render()
    assert text.count('\n') == 4 and text.startswith('|')
