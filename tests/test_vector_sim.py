"""The numpy stepper equals the scalar dynamics bit for bit (sapientino_contract.vector_sim)."""

import math

import numpy as np
import pytest

from sapientino_contract.dynamics import Dynamics, RobotState, start_event, step, step_command
from sapientino_contract.maps import COLOUR_NAMES, SEED_MAPS, load_map, parse_map
from sapientino_contract.vector_sim import VectorSim, speed_levels


def code(grid, event):
    return -1 if event is None else grid.colour_names.index(event)


@pytest.mark.parametrize('name', sorted(SEED_MAPS))
def test_vector_equals_scalar_on_random_action_sequences(name):
    grid = load_map(name)
    dyn = Dynamics()
    rng = np.random.default_rng(sorted(SEED_MAPS).index(name))
    n = 64
    sim = VectorSim(grid, dyn, n)
    x, y, theta = sim.random_starts(rng, n)
    start_codes = sim.reset(np.arange(n), x, y, theta)
    states = [RobotState(float(x[i]), float(y[i]), float(theta[i]), 0.0) for i in range(n)]
    assert start_codes.tolist() == [code(grid, start_event(grid, s)) for s in states]
    events = 0
    for _ in range(250):
        actions = rng.integers(0, 5, n)
        codes = sim.step(actions)
        for i in range(n):
            states[i], event = step(grid, dyn, states[i], int(actions[i]))
            assert codes[i] == code(grid, event)
            s = states[i]
            assert (s.x, s.y, s.theta_deg, s.v) == (sim.x[i], sim.y[i], sim.theta_deg[i],
                                                    sim.v[i])
            events += event is not None
    assert events > 0                          # the sequences do reach coloured cells


def test_vector_equals_scalar_for_continuous_commands():
    grid = load_map('map3_hard')
    dyn = Dynamics(turn_deg=17.0, v_max=0.9)
    rng = np.random.default_rng(7)
    n = 32
    sim = VectorSim(grid, dyn, n)
    states = [RobotState(2.0, 2.0, 90.0, 0.0)] * n
    for _ in range(120):
        dtheta = rng.uniform(-40, 40, n)
        v_cmd = rng.uniform(-0.2, 1.2, n)
        codes = sim.step_command(dtheta, v_cmd)
        for i in range(n):
            states[i], event = step_command(grid, dyn, states[i], float(dtheta[i]),
                                            float(v_cmd[i]))
            assert codes[i] == code(grid, event)
            s = states[i]
            assert (s.x, s.y, s.theta_deg, s.v) == (sim.x[i], sim.y[i], sim.theta_deg[i],
                                                    sim.v[i])


def test_colour_codes_index_the_sorted_legend():
    grid = parse_map('|    |\n|    |\n|  y |\n', initial_cell=(2, 0))
    sim = VectorSim(grid, Dynamics(v_max=1.0), 2)
    sim.reset([0, 1], [2.0, 0.0], [1.0, 0.0], [270.0, 0.0])
    codes = sim.step_command(0.0, [1.0, 0.0])
    assert codes.tolist() == [COLOUR_NAMES.index('yellow'), -1]
    assert grid.colour_names[codes[0]] == 'yellow'


def test_random_starts_are_free_uncoloured_cells_and_turn_multiples():
    grid = load_map('map3_hard')
    dyn = Dynamics(turn_deg=45.0)
    sim = VectorSim(grid, dyn, 1)
    x, y, theta = sim.random_starts(np.random.default_rng(0), 2000)
    cells = set(zip(x.astype(int).tolist(), y.astype(int).tolist()))
    allowed = {c for c in grid.free_cells() if grid.colour_at(*c) is None}
    assert cells == allowed                    # every allowed cell drawn, nothing else
    assert set(theta.tolist()) == {45.0 * k for k in range(8)}
    assert math.isclose(float(np.mean(theta)), 157.5, abs_tol=10.0)


def test_speed_levels_are_the_speeds_forward_reaches_from_rest():
    assert speed_levels(Dynamics()).tolist() == [0.0, 0.1, 0.2, 0.3, 0.4]
    dyn = Dynamics(accel=0.15, v_max=0.4)
    grid = parse_map('|' + ' ' * 40 + '|\n', initial_cell=(0, 0))
    sim = VectorSim(grid, dyn, 1)
    sim.reset([0], 0.0, 0.0, 0.0)
    reached = [float(sim.v[0])]
    for _ in range(5):
        sim.step([1])                          # FORWARD along the open row
        reached.append(float(sim.v[0]))
    assert speed_levels(dyn).tolist() == sorted(set(reached)) == [0.0, 0.15, 0.3, 0.4]
    assert speed_levels(Dynamics(v_min=0.25, v_max=0.4)).tolist() == [0.0, 0.25, 0.35, 0.4]


def test_a_robot_placed_moving_goes_on_at_that_speed():
    grid = parse_map('|' + ' ' * 10 + '|\n', initial_cell=(0, 0))
    sim = VectorSim(grid, Dynamics(), 2)
    sim.reset([0, 1], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0], [0.3, 0.0])
    sim.step([4, 4])                           # NOP keeps the speed
    assert sim.v.tolist() == [0.3, 0.0]
    assert math.isclose(sim.x[0], 1.3) and sim.x[1] == 1.0
    with pytest.raises(ValueError, match=r'start speed must lie in \[0.0, 0.4\]'):
        sim.reset([0], 1.0, 0.0, 0.0, 0.5)
    # at rest is always a valid start, even where the dynamics have a minimum speed
    VectorSim(grid, Dynamics(v_min=0.2), 1).reset([0], 1.0, 0.0, 0.0)


def test_bad_actions_are_refused():
    sim = VectorSim(load_map('map1_easy'), Dynamics(), 3)
    with pytest.raises(ValueError, match='shape'):
        sim.step([0, 1])
    with pytest.raises(ValueError, match='0..4'):
        sim.step([0, 1, 5])


def test_a_model_s_own_event_codes_replace_the_map_s_colours():
    grid = parse_map('|    |\n|    |\n|  y |\n', initial_cell=(2, 0))
    codes = np.full((3, 4), -1, dtype=np.int64)
    codes[1, 2] = 7
    sim = VectorSim(grid, Dynamics(v_max=1.0), 1, codes=codes)
    sim.reset([0], [2.0], [0.0], [270.0])
    assert sim.step_command(0.0, 1.0).tolist() == [7]   # the model's code of cell (2, 1)
    assert sim.step_command(0.0, 1.0).tolist() == [-1]  # the model knows no colour at (2, 2)
    with pytest.raises(ValueError, match='codes must have shape'):
        VectorSim(grid, Dynamics(), 1, codes=np.zeros((2, 2), dtype=np.int64))


@pytest.mark.parametrize('theta,x,y', [(180.0, 3.0, 0.0), (0.0, 1.0, 0.0), (180.0, 3.0, 2.0),
                                       (0.0, 1.0, 2.0), (270.0, 0.0, 0.5), (90.0, 0.0, 1.5),
                                       (270.0, 4.0, 0.5), (90.0, 4.0, 1.5)])
def test_robots_moving_along_every_border_keep_their_speed(theta, x, y):
    """The four axis headings on the four borders, as the scalar stepper (no loss of speed)."""
    grid = parse_map('|     |\n|     |\n|     |\n')
    dyn = Dynamics()
    sim = VectorSim(grid, dyn, 1)
    sim.reset([0], x, y, theta, speed=0.1)
    state = RobotState(x, y, theta, 0.1)
    for _ in range(3):
        sim.step(np.array([4]))
        state, _ = step(grid, dyn, state, 4)
        assert (sim.x[0], sim.y[0], sim.theta_deg[0], sim.v[0]) == (state.x, state.y,
                                                                  state.theta_deg, state.v)
    assert sim.v[0] == 0.1


def test_a_sim_with_other_robots_steps_as_a_new_one_and_shares_the_heading_cache():
    grid = load_map('map3_hard')
    dyn = Dynamics()
    rng = np.random.default_rng(5)
    template = VectorSim(grid, dyn, 3)
    codes = np.full((grid.rows, grid.cols), -1, dtype=np.int64)
    codes[2, 3] = 4
    for n, own in ((7, None), (11, codes)):
        fresh, other = VectorSim(grid, dyn, n, codes=own), template.with_robots(n, codes=own)
        assert other.n == n
        for a, b in ((fresh.x, other.x), (fresh.y, other.y),
                     (fresh.theta_deg, other.theta_deg), (fresh.v, other.v)):
            assert np.array_equal(a, b)         # at the initial cell, like a new one
        x, y, theta = fresh.random_starts(rng, n)
        assert np.array_equal(fresh.reset(np.arange(n), x, y, theta),
                              other.reset(np.arange(n), x, y, theta))
        for _ in range(60):
            actions = rng.integers(0, 5, n)
            assert np.array_equal(fresh.step(actions), other.step(actions))
            for a, b in ((fresh.x, other.x), (fresh.y, other.y),
                         (fresh.theta_deg, other.theta_deg), (fresh.v, other.v)):
                assert np.array_equal(a, b)
    assert other._trig is template._trig and template._trig   # filled by the others' steps
    assert template.n == 3 and template.x.shape == (3,)        # the template is untouched
    with pytest.raises(ValueError, match='codes must have shape'):
        template.with_robots(2, codes=codes[:, :-1])
