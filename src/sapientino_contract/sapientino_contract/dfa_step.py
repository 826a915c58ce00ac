"""The ``dfa/step`` wire format: one step of the task as the monitor saw it (no ROS here).

A ``std_msgs/Float64MultiArray`` whose ``data`` is (docs/interfaces.md)::

    [episode, step, u, u_next, reward, terminal, success,      <- the real transition
     u_next(0), reward(0), terminal(0), success(0),             <- the counterfactual table:
     ...                                                           one row per DFA state u-bar
     u_next(n-1), reward(n-1), terminal(n-1), success(n-1)]

``layout.data_offset`` is the length of the real-transition header (7); booleans are 0.0 or
1.0. The monitor encodes with :func:`encode_dfa_step`; the agent, the offline trainer and the
bag tools decode with :func:`decode_dfa_step` (from the serialised message, what a raw
subscription hands over: :func:`dfa_step_from_cdr`). Nothing else reads the array by index.
"""

from __future__ import annotations

import math
from typing import Iterable, NamedTuple, Sequence

import numpy as np

from sapientino_contract.cdr_fields import float_array

#: Numbers of the real transition before the table: episode, step, u, u_next, reward,
#: terminal, success (``layout.data_offset``).
HEADER_LENGTH = 7
#: Columns of one counterfactual row.
ROW_WIDTH = 4
#: ``layout.dim[1].label``: the names of a row's columns.
ROW_LABEL = 'u_next,reward,terminal,success'


class DfaStep(NamedTuple):
    """One ``dfa/step`` message decoded: the real transition and the counterfactual table."""

    episode: int
    step: int             # 0 = the start cell's event at the reset
    dfa_state: int        # u before the step
    next_dfa_state: int   # u' after the step
    reward: float
    terminal: bool
    success: bool
    table: np.ndarray     # float64 [n_states, 4]: u_next, reward, terminal, success per u-bar

    @property
    def n_states(self) -> int:
        return int(self.table.shape[0])


def encode_dfa_step(episode: int, step: int, dfa_state: int, next_dfa_state: int,
                    reward: float, terminal: bool, success: bool,
                    table: Iterable[Sequence[float]]) -> list[float]:
    """The ``data`` of a ``dfa/step`` message; ``table`` one ``(u_next, reward, terminal,
    success)`` row per DFA state, in state order."""
    data = [float(episode), float(step), float(dfa_state), float(next_dfa_state), float(reward),
            float(bool(terminal)), float(bool(success))]
    for u_next, row_reward, row_terminal, row_success in table:
        data += [float(u_next), float(row_reward), float(bool(row_terminal)),
                 float(bool(row_success))]
    return data


def decode_dfa_step(data: Sequence[float], n_states: int | None = None,
                    data_offset: int = HEADER_LENGTH) -> DfaStep:
    """Decode ``Float64MultiArray.data`` of ``dfa/step``; ValueError naming the problem.

    ``n_states``: the DFA's number of states, when known (the table must have that many rows);
    ``None`` takes it from the length. ``data_offset``: the message's ``layout.data_offset``.
    """
    values = np.asarray(data, dtype=np.float64)
    if values.ndim != 1 or data_offset < HEADER_LENGTH or values.shape[0] < data_offset:
        raise ValueError(f'dfa/step has {values.size} numbers with data_offset {data_offset}; '
                         f'expected {HEADER_LENGTH} + {ROW_WIDTH} per DFA state')
    if n_states is None:
        n_states, rest = divmod(values.shape[0] - data_offset, ROW_WIDTH)
        if rest or n_states < 1:
            raise ValueError(f'dfa/step has {values.shape[0]} numbers with data_offset '
                             f'{data_offset}; expected {data_offset} + {ROW_WIDTH} per DFA state')
    expected = data_offset + ROW_WIDTH * n_states
    if values.shape[0] != expected:
        raise ValueError(f'dfa/step has {values.shape[0]} numbers with data_offset '
                         f'{data_offset}; expected {expected} for {n_states} DFA states')
    # Checked on a Python list: numpy's reductions cost more than the work on a few dozen
    # numbers (the agent and the viewer decode every step of every robot).
    numbers = values.tolist()
    if not math.isfinite(sum(numbers)) and not all(map(math.isfinite, numbers)):
        raise ValueError('dfa/step contains non-finite numbers')
    for state in numbers[2:4] + numbers[data_offset::ROW_WIDTH]:
        if not 0 <= state < n_states or state != int(state):
            raise ValueError(f'dfa/step names a DFA state outside 0..{n_states - 1}')
    return DfaStep(episode=int(numbers[0]), step=int(numbers[1]), dfa_state=int(numbers[2]),
                   next_dfa_state=int(numbers[3]), reward=numbers[4],
                   terminal=numbers[5] > 0.5, success=numbers[6] > 0.5,
                   table=values[data_offset:].reshape(n_states, ROW_WIDTH))


def dfa_step_from_cdr(data: bytes, n_states: int | None = None) -> DfaStep:
    """:func:`decode_dfa_step` of a serialised ``dfa/step`` message (its ``data_offset`` and
    numbers read at their CDR offsets, no rclpy message built); ValueError as there."""
    data_offset, values = float_array(data)
    return decode_dfa_step(values, n_states, data_offset)
