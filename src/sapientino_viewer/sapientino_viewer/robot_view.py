"""What the viewer derives for one robot from its topics: trail, DFA state, action, success rate.

No ROS and no Foxglove here: the node decodes messages into plain values and calls this; what
comes out is plain data (lists of points, dicts) that :mod:`sapientino_viewer.scene` and the
node turn into Foxglove messages.

- **trail**: the positions (REP-103, metres) of the current episode, from ``odom``; a new episode
  (``dfa/step`` with step 0) starts a new trail, from the reset's odometry when it came before
  the step (each step's odometry precedes its ``dfa/step`` in lockstep), else empty.
- **DFA state**: the latest ``dfa/step`` ``u_next`` (or ``dfa/state``), with the graph of
  ``dfa/description``.
- **action**: the discrete action a ``cmd_vel`` Twist stands for, decoded against the last
  odometry speed (the inverse of the agent's action-to-Twist conversion, docs/interfaces.md).
- **Q-values**: the agent's ``agent/q_values`` (:mod:`sapientino_contract.q_values`): the value
  of each action in the state it acted in, the action sent and the highest-valued one.
- **success rate**: episodes that ended (goal, failure, or a new episode without a terminal
  step: the time limit), counted since the viewer started watching this robot; also over the
  last ``window`` episodes.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from sapientino_contract.dfa_step import DfaStep
from sapientino_contract.q_values import ACTION_NAMES, QValues

from sapientino_viewer.dfa_graph import DfaGraph, dfa_graph
#: Speeds closer than this count as equal (the agent rounds nothing; odometry is float64).
SPEED_TOLERANCE = 1e-6


def action_from_twist(linear_x: float, angular_z: float, v_last: float) -> str:
    """The discrete action of a lockstep Twist: turning by the sign of ``angular.z``, else the
    speed change against the last odometry speed ``v_last`` (m/s)."""
    if angular_z > 0.0:
        return 'LEFT'
    if angular_z < 0.0:
        return 'RIGHT'
    if linear_x > v_last + SPEED_TOLERANCE:
        return 'FORWARD'
    if linear_x < v_last - SPEED_TOLERANCE:
        return 'BACKWARD'
    return 'NOP'


@dataclass
class EpisodeOutcomes:
    """Success counts over the episodes that ended since watching began."""

    window: int = 100
    ended: int = 0
    successes: int = 0
    failures: int = 0
    time_limits: int = 0
    recent: deque = field(default_factory=deque)
    episode: int | None = None
    episode_ended: bool = False

    def on_step(self, record: DfaStep) -> None:
        if record.episode != self.episode:
            if self.episode is not None and not self.episode_ended:
                self._end('time_limit')
            self.episode, self.episode_ended = record.episode, False
        if record.terminal and not self.episode_ended:
            self._end('success' if record.success else 'failure')

    def _end(self, outcome: str) -> None:
        self.episode_ended = True
        self.ended += 1
        self.successes += outcome == 'success'
        self.failures += outcome == 'failure'
        self.time_limits += outcome == 'time_limit'
        self.recent.append(outcome == 'success')
        while len(self.recent) > self.window:
            self.recent.popleft()

    def summary(self) -> dict:
        return {
            'episode': self.episode if self.episode is not None else -1,
            'episodes_ended': self.ended, 'successes': self.successes,
            'failures': self.failures, 'time_limits': self.time_limits,
            'success_rate': self.successes / self.ended if self.ended else 0.0,
            'recent_success_rate': sum(self.recent) / len(self.recent) if self.recent else 0.0,
            'recent_window': len(self.recent),
        }


class RobotView:
    """The derived state of one robot namespace ('' or e.g. 'robot1')."""

    def __init__(self, namespace: str, trail_length: int = 2000, window: int = 100) -> None:
        self.namespace = namespace
        self.trail: deque[tuple[float, float]] = deque(maxlen=trail_length)
        self.graph: DfaGraph | None = None
        self.description: dict | None = None
        self.dfa_state: int | None = None
        self.step: int | None = None
        self.v_last = 0.0
        self.action: dict | None = None
        self.q_values: dict | None = None
        self.outcomes = EpisodeOutcomes(window=window)
        self.changed: set[str] = set()     # which derived channels have news
        self.odometry_since_step = False   # an odometry came after the last dfa/step

    def on_odometry(self, x: float, y: float, v: float) -> None:
        self.trail.append((x, y))
        self.v_last = v
        self.odometry_since_step = True
        self.changed.add('trail')

    def on_description(self, description: dict) -> None:
        self.graph = dfa_graph(description)
        self.description = description
        self.changed.add('dfa')

    def on_dfa_state(self, state: int) -> None:
        if state != self.dfa_state:
            self.dfa_state = state
            self.changed.add('dfa')

    def on_step(self, record: DfaStep) -> None:
        if record.step == 0:
            # The monitor's step 0 follows the reset, whose odometry #0 may already be here:
            # it is if an odometry came after the previous step (else the last point is where
            # the previous episode ended, and the reset's odometry is still on its way).
            last = self.trail[-1] if self.trail and self.odometry_since_step else None
            self.trail.clear()
            if last is not None:
                self.trail.append(last)
            self.changed.add('trail')
        self.odometry_since_step = False
        self.step = record.step
        self.outcomes.on_step(record)
        self.on_dfa_state(record.next_dfa_state)
        self.changed.add('success_rate')

    def on_cmd_vel(self, linear_x: float, angular_z: float, v_last: float | None = None) -> None:
        """A Twist sent when the last odometry speed was ``v_last`` (default: the latest)."""
        v_last = self.v_last if v_last is None else v_last
        self.action = {'action': action_from_twist(linear_x, angular_z, v_last),
                       'linear_x': linear_x, 'angular_z': angular_z, 'v_last': v_last,
                       'q_values_available': self.q_values is not None}
        self.changed.add('action')

    def on_q_values(self, q: QValues) -> None:
        """The agent's values of the state it acted in: one number per action name (a Plot
        panel reads ``.LEFT`` ...), the action sent, the highest-valued one."""
        self.q_values = {**{name: float(v) for name, v in zip(ACTION_NAMES, q.values)},
                         'action': ACTION_NAMES[q.action], 'best': ACTION_NAMES[q.best],
                         'explored': q.explored, 'greedy': q.greedy, 'dfa_state': q.dfa_state,
                         'action_index': q.action}
        self.changed.add('q_values')

    def dfa_summary(self) -> dict:
        """The current DFA state in words, for a Raw Messages or Plot panel."""
        u = self.dfa_state if self.dfa_state is not None else -1
        summary = {'state': u, 'step': self.step if self.step is not None else -1,
                   'kind': '', 'distance_to_goal': -1, 'formula': '', 'n_states': 0}
        if self.graph is not None:
            summary.update(formula=self.graph.formula, n_states=len(self.graph.nodes))
            if 0 <= u < len(self.graph.nodes):
                node = self.graph.node(u)
                summary.update(kind=node.kind, distance_to_goal=(
                    node.distance if node.distance is not None else -1))
        return summary

    def take_changes(self) -> set[str]:
        changed, self.changed = self.changed, set()
        return changed
