"""Teaching the map model what entering a cell gave, from the monitor's records (no ROS).

The lookahead, the shield, the map prior and the value ceiling all read the agent's
:class:`crm_agent.lookahead.MapModel`: the walls (from the ``map`` topic) and, for each cell,
the task symbol a robot got on entering it. Every driver of the agent teaches it the same way,
from a transition's features before and after and the counterfactual table of what happened
in between (``dfa/step``'s rows; in real time the table of a control tick's records composed,
:func:`crm_agent.realtime_learning.tick_step`): :class:`MapLearning`. A model that learned no
colours values every place at the task's living cost, and the value ceiling then holds every
bootstrapped value there: without this, learning in real time stood still.
"""

from __future__ import annotations

import numpy as np

from crm_agent.lookahead import NO_EVENT, symbol_of_table
from sapientino_contract.features import Extent, pose_from_features

#: Distinct tables whose symbol is remembered (a task has a few; a monitor with other rules
#: could make unboundedly many).
MAX_TABLES = 4096


class MapLearning:
    """``learn(features, next_features, table)``: record in ``model`` the symbol a move into
    another cell gave. ``task_tables``: the task's ``(next_state, reward)`` arrays, which the
    table's symbol is read against in the ``decision_states``.

    ``realtime``: a colour's record may arrive a tick after the odometry that crossed into its
    cell, so a tick with a colour event marks the cell the robot is in when it arrives (a robot
    moves less than a cell per tick), crossing or not, and a tick without one never erases a
    colour the model holds; in lockstep every step's record belongs to that step."""

    def __init__(self, model, extent: Extent, task_tables, decision_states,
                 realtime: bool = False) -> None:
        self.model = model
        self.realtime = bool(realtime)
        self.extent = extent
        self.next_state, self.reward = task_tables
        self.decision_states = np.asarray(decision_states, dtype=np.int64)
        self.symbols: dict[bytes, int | None] = {}   # a table's bytes -> its symbol

    def learn(self, features: np.ndarray, next_features: np.ndarray, table: np.ndarray) -> None:
        """Most steps stay in their cell and teach nothing (skipped before reading the table);
        the symbol of a table is looked up once per distinct table, not matched again at every
        step; a table no single symbol explains (two colours within one real-time tick, a
        monitor with other rules) teaches nothing."""
        x, y, _, _ = pose_from_features(np.stack([features, next_features]), self.extent)
        crossed = np.rint(x[0]) != np.rint(x[1]) or np.rint(y[0]) != np.rint(y[1])
        if not crossed and not self.realtime:
            return
        table = np.asarray(table)
        key = table.tobytes()
        if key not in self.symbols:
            if len(self.symbols) >= MAX_TABLES:
                self.symbols.clear()
            self.symbols[key] = symbol_of_table(table, self.next_state, self.reward,
                                                self.decision_states)
        symbol = self.symbols[key]
        if symbol is None:
            return
        if not self.realtime:
            self.model.observe(x[:1], y[:1], x[1:], y[1:], symbol)
        elif symbol != NO_EVENT:
            self.model.mark(x[1:], y[1:], symbol)
        else:
            self.model.observe(x[:1], y[:1], x[1:], y[1:], symbol, keep_colours=True)
