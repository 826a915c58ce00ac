"""The ``agent/q_values`` wire format: the agent's Q-values of the state it acted in (no ROS here).

A ``std_msgs/Float32MultiArray`` per action the agent sends (docs/interfaces.md)::

    [dfa_state, action, greedy,          <- header (``layout.data_offset`` = 3)
     q(LEFT), q(FORWARD), q(RIGHT), q(BACKWARD), q(NOP)]

``action`` is the action sent on ``cmd_vel`` (:class:`sapientino_contract.dynamics.Action`
numbering); ``greedy`` is 1.0 in a greedy (evaluation) episode, where the values are the policy
network's, and 0.0 in a training episode, where they are the online network's and ``action``
may be an exploratory one (it then differs from the argmax). ``layout.dim = [{label:
"action", size: n_actions, stride: n_actions}]``; :data:`ACTION_LABEL` names the actions in
order. The agent encodes with :func:`encode_q_values`; the viewer decodes with
:func:`decode_q_values`. Nothing else reads the array by index.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from sapientino_contract.dynamics import Action

#: Numbers before the Q-values: dfa_state, action, greedy (``layout.data_offset``).
HEADER_LENGTH = 3
#: ``layout.dim[0].label``.
DIM_LABEL = 'action'
#: The actions in the order of the values.
ACTION_NAMES = tuple(a.name for a in Action)


class QValues(NamedTuple):
    """One ``agent/q_values`` message decoded."""

    dfa_state: int
    action: int           # the action sent on cmd_vel
    greedy: bool          # a greedy episode (policy network) or a training one (online network)
    values: np.ndarray    # float32 [n_actions]

    @property
    def best(self) -> int:
        """The action of the highest value (the first of equal ones, as ``argmax``)."""
        return int(np.argmax(self.values))

    @property
    def explored(self) -> bool:
        """The action sent is not the highest-valued one (exploration, or a lookahead)."""
        return self.action != self.best


def encode_q_values(dfa_state: int, action: int, greedy: bool,
                    values: Sequence[float]) -> list[float]:
    """The ``data`` of an ``agent/q_values`` message."""
    return [float(dfa_state), float(action), float(bool(greedy)),
            *(float(v) for v in values)]


def decode_q_values(data: Sequence[float], data_offset: int = HEADER_LENGTH,
                    n_actions: int = len(Action)) -> QValues:
    """Decode ``Float32MultiArray.data`` of ``agent/q_values``; ValueError naming the problem."""
    values = np.asarray(data, dtype=np.float32)
    if values.ndim != 1 or data_offset != HEADER_LENGTH or \
            values.shape[0] != HEADER_LENGTH + n_actions:
        raise ValueError(f'agent/q_values has {values.size} numbers with data_offset '
                         f'{data_offset}; expected {HEADER_LENGTH} + {n_actions}')
    if not np.all(np.isfinite(values)):
        raise ValueError('agent/q_values contains non-finite numbers')
    dfa_state, action = values[0], values[1]
    if dfa_state < 0 or dfa_state != np.round(dfa_state):
        raise ValueError(f'agent/q_values: dfa_state {dfa_state} is not a state number')
    if not 0 <= action < n_actions or action != np.round(action):
        raise ValueError(f'agent/q_values: action {action} is not in 0..{n_actions - 1}')
    return QValues(int(dfa_state), int(action), bool(values[2] > 0.5),
                   values[HEADER_LENGTH:].copy())
