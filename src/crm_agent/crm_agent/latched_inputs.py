"""The task and the map the robots announce, as ``agent_node`` keeps them (no ROS here).

Every robot namespace latches its task (``dfa/description``, from its monitor) and usually its
map (``map``, an OccupancyGrid from the simulator or the robot's driver). The agent runs one
task on one map extent:

* the first usable description is the task; another robot's different task is an error
  (ignored: all robots share one task); the same robot's description heard again is a peer's
  return (:mod:`crm_agent.peer_return`), handed back to the node;
* the extent is the parameters' or the checkpoint's when given, else the first map's; a map of
  another size is a warning; the first map with one value per cell gives the walls the
  lookahead's map model starts from.

:meth:`LatchedInputs.on_description` and :meth:`LatchedInputs.on_map` return a :class:`Heard`:
what the node logs and, for an input heard again, the :class:`Announcement` it acts on.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from crm_agent.agent_setup import gamma_warning, parse_description
from crm_agent.checkpoint import task_key
from crm_agent.episode_resets import robot_topic
from crm_agent.lookahead import walls_from_occupancy
from crm_agent.peer_return import Announcement, PeerReturns, map_key
from sapientino_contract.features import Extent


class Heard(NamedTuple):
    """``notes``: (level 'info' / 'warning' / 'error', text) to log; ``announcement``: set when
    the robot's input was heard before (a returned or changed peer), else None."""

    notes: list[tuple[str, str]]
    announcement: Announcement | None = None


class LatchedInputs:
    """``extent``: the parameters' or checkpoint's (None: the first map's). ``v_max`` scales
    the velocity features of a map's extent; ``gamma`` is the learner's (checked against the
    monitor's shaping)."""

    def __init__(self, extent: Extent | None, v_max: float, gamma: float) -> None:
        self.description: dict | None = None
        self.extent = extent
        self.v_max, self.gamma = v_max, gamma
        self.map_walls: np.ndarray | None = None   # from the first robot's map topic
        self.map_seen = False                      # a map message arrived (usable or not)
        self.peers = PeerReturns()                 # latched announcements: a restarted peer

    def on_description(self, robot: str, text: str) -> Heard:
        topic = robot_topic(robot, 'dfa/description')
        try:
            description = parse_description(text)
        except ValueError as error:
            return Heard([('error', f'{topic}: {error}')])
        announcement = self.peers.announced(robot, 'task', task_key(description))
        if announcement is not Announcement.FIRST:
            return Heard([], announcement)
        notes = []
        if self.description is None:
            self.description = description
            warning = gamma_warning(description, self.gamma)
            if warning:
                notes.append(('warning', warning))
        elif task_key(description) != task_key(self.description):
            notes.append(('error', f'{topic} describes a different task than the first robot: '
                                   f'ignored (all robots must share one task)'))
        return Heard(notes)

    def on_map(self, robot: str, width: int, height: int, resolution: float,
               data: Sequence[int]) -> Heard:
        topic = robot_topic(robot, 'map')
        try:
            extent = Extent(int(width), int(height), self.v_max)
        except ValueError as error:
            return Heard([('error', f'{topic}: {error}')])
        announcement = self.peers.announced(robot, 'map', map_key(
            extent.width, extent.height, np.asarray(data, dtype=np.int8).tobytes()))
        if announcement is not Announcement.FIRST:
            return Heard([], announcement)
        notes = []
        if abs(resolution - 1.0) > 1e-9:
            notes.append(('warning', f'{topic} resolution is {resolution} m; features assume '
                                     f'1 m cells'))
        self.map_seen = True
        if self.map_walls is None and len(data) == extent.width * extent.height:
            self.map_walls = walls_from_occupancy(extent.width, extent.height, data)
        if self.extent is None:
            self.extent = extent
        elif (extent.width, extent.height) != (self.extent.width, self.extent.height):
            notes.append(('warning', f'{topic} is {extent.width} x {extent.height} cells, the '
                                     f'agent uses {self.extent.width} x {self.extent.height} '
                                     f'(checkpoint or parameters)'))
        return Heard(notes)
