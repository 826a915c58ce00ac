"""Robots stepped through a map model (crm_agent.model_sim): the contract's dynamics on the
model's walls, the model's symbols, not the map's colours."""

import numpy as np

from crm_agent.lookahead import MapModel
from crm_agent.model_sim import ModelSim, walls_grid
from sapientino_contract.dynamics import Dynamics, RobotState, step
from sapientino_contract.maps import parse_map

# 6 x 4 with walls and two colours
MAP = parse_map('|  #  r|\n|  #   |\n| b    |\n|    # |\n')
DYN = Dynamics()


def test_poses_follow_the_contract_s_dynamics_through_the_walls():
    sim_model = ModelSim(MapModel.from_grid(MAP), DYN)
    rng = np.random.default_rng(3)
    starts = [(0.0, 0.0, 0.0, 0.0), (1.0, 1.0, 90.0, 0.3), (4.0, 2.0, 180.0, 0.1),
              (5.0, 3.0, 270.0, 0.4)]
    actions = rng.integers(0, 5, size=(40, len(starts)))
    sim = sim_model.start(*(np.array(c) for c in zip(*starts)))
    states = [RobotState(x, y, t, v) for x, y, t, v in starts]
    for row in actions:
        sim.step(row)
        states = [step(MAP, DYN, s, int(a))[0] for s, a in zip(states, row)]
        np.testing.assert_allclose(sim.x, [s.x for s in states], atol=1e-9)
        np.testing.assert_allclose(sim.y, [s.y for s in states], atol=1e-9)
        np.testing.assert_allclose(sim.v, [s.v for s in states], atol=1e-9)


def test_a_cell_reports_what_the_model_learned_there_and_nothing_before():
    model = MapModel.from_grid(MAP)
    sim_model = ModelSim(model, DYN)
    first = sim_model.codes()
    assert (first == -1).all()                    # nothing entered yet: no events at all
    assert sim_model.codes() is first             # kept while the model's version stays
    # blue at (1, 2): a robot at (1, 1.2) heading down (270 deg) at full speed enters it
    sim = sim_model.start([1.0], [1.2], [270.0], [DYN.v_max])
    assert sim.step([4])[0] == -1                 # not learned yet: no event
    assert model.observe(np.array([1.0]), np.array([1.0]), np.array([1.0]), np.array([2.0]),
                         7) == 1
    codes = sim_model.codes()
    assert codes is not first and codes[2, 1] == 7
    sim = sim_model.start([1.0], [1.2], [270.0], [DYN.v_max])
    assert sim.step([4])[0] == 7                  # the model's symbol, not the map's colour


def test_the_walls_grid_has_the_walls_only():
    grid = walls_grid(np.asarray(MAP.blocked_grid, dtype=bool))
    assert (np.asarray(grid.blocked_grid) == np.asarray(MAP.blocked_grid)).all()
    assert (grid.colour_code_grid == -1).all()
