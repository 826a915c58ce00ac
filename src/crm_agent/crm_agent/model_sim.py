"""Robots stepped through a map model: the contract's dynamics on the known walls (no ROS).

The lookahead (:mod:`crm_agent.lookahead`), the shield (:mod:`crm_agent.shield`) and the map
prior per action (:mod:`crm_agent.action_prior`) all ask the same question: where does this
action sequence take a robot, and which task symbols does it meet on the way, *by the agent's
model* -- the dynamics contract (``sapientino_contract.vector_sim.VectorSim``), the walls of the
occupancy map, and for each cell the symbol a robot saw on entering it (a cell never entered
gives none). :class:`ModelSim` answers it once for all three: it builds the walls-only grid,
keeps the model's event codes while the model's ``version`` stays, and starts a batch of
robots at given poses.
"""

from __future__ import annotations

import numpy as np

from sapientino_contract.dynamics import Dynamics
from sapientino_contract.maps import GridMap
from sapientino_contract.vector_sim import VectorSim


def walls_grid(walls: np.ndarray) -> GridMap:
    """A map with only the walls (bool ``[rows, cols]``): what the model steps through."""
    walls = np.asarray(walls, dtype=bool)
    cells = tuple(''.join('#' if w else ' ' for w in row) for row in walls)
    return GridMap(cells, walls.shape[1], walls.shape[0], initial_cell=(0, 0))


class ModelSim:
    """``start(x, y, theta, v)``: a :class:`VectorSim` of one robot per pose, on ``model``'s
    walls, each cell's entry reporting the model's symbol there (``-1``: none).

    ``model``: a :class:`crm_agent.lookahead.MapModel` (its walls fixed, its symbols learned;
    ``version`` counts their changes).
    """

    def __init__(self, model, dyn: Dynamics) -> None:
        self.model = model
        self.dyn = dyn
        self.grid = walls_grid(model.walls)
        self._codes: np.ndarray | None = None
        self._version = -1
        self._template = VectorSim(self.grid, dyn, 1)   # its tables, shared by every start

    def codes(self) -> np.ndarray:
        """The model's event codes (``MapModel.event_codes``), recomputed only when it changed."""
        if self._codes is None or self._version != self.model.version:
            self._codes = self.model.event_codes()
            self._version = self.model.version
        return self._codes

    def start(self, x, y, theta, v) -> VectorSim:
        """Robots at columns ``x``, rows ``y``, headings ``theta`` (degrees) and speeds ``v``
        (any the odometry reports, kept as they are), ready to ``step``."""
        x = np.asarray(x, dtype=np.float64)
        sim = self._template.with_robots(x.shape[0], codes=self.codes())
        sim.reset(np.arange(x.shape[0]), x, y, theta)
        sim.v = np.array(v, dtype=np.float64)
        return sim
