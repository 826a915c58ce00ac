"""A robot's peers coming back: what their latched announcements say (no ROS here).

A simulator (or robot driver) announces its map on the latched ``map`` topic, a monitor its task
on the latched ``dfa/description`` topic. Transient-local durability delivers a publisher's
latched sample to every subscriber it matches, so a node that died and was started again (a
launcher's respawn) announces itself once more: the agent hears the same latched input a second
time. :class:`PeerReturns` keeps the first announcement of each input per robot and tells a
repetition (:attr:`Announcement.SAME`: the peer came back; the episode it cut is restarted)
from a change (:attr:`Announcement.CHANGED`: another map or task; the run cannot go on).
"""

from __future__ import annotations

from enum import Enum


class Announcement(Enum):
    FIRST = 'first'        # the first time this robot's input was heard
    SAME = 'same'          # heard again, unchanged: its publisher came back
    CHANGED = 'changed'    # heard again with other contents


class PeerReturns:
    """The first latched announcement of every (robot, input) pair and how often it returned.

    ``key`` is anything comparable that stands for the input's contents: for the task
    :func:`crm_agent.checkpoint.task_key` of the description (the DFA itself), for the map its
    size and cells (:func:`map_key`).
    """

    def __init__(self) -> None:
        self._first: dict[tuple[str, str], object] = {}
        self.returns: dict[tuple[str, str], int] = {}

    def announced(self, robot: str, what: str, key) -> Announcement:
        if (robot, what) not in self._first:
            self._first[(robot, what)] = key
            return Announcement.FIRST
        if self._first[(robot, what)] != key:
            return Announcement.CHANGED
        self.returns[(robot, what)] = self.returns.get((robot, what), 0) + 1
        return Announcement.SAME

    @property
    def total_returns(self) -> int:
        return sum(self.returns.values())


def map_key(width: int, height: int, cells: bytes) -> tuple:
    """A map announcement's contents: size in cells and the occupancy values."""
    return (int(width), int(height), bytes(cells))
