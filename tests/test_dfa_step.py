"""sapientino_contract.dfa_step: the one encoder and decoder of the dfa/step array."""

import numpy as np
import pytest

from automaton_monitor.monitor import StepRecord
from automaton_monitor.task import StepResult
from sapientino_contract.dfa_step import HEADER_LENGTH, ROW_WIDTH, decode_dfa_step, encode_dfa_step

TABLE = [(1, -0.5, False, False), (2, 1.0, True, True), (2, 0.0, True, True)]


def test_encode_then_decode_gives_the_step_back():
    data = encode_dfa_step(4, 7, 0, 1, -0.5, False, False, TABLE)
    assert len(data) == HEADER_LENGTH + ROW_WIDTH * 3
    assert data[:HEADER_LENGTH] == [4.0, 7.0, 0.0, 1.0, -0.5, 0.0, 0.0]
    step = decode_dfa_step(data, n_states=3)
    assert (step.episode, step.step, step.dfa_state, step.next_dfa_state) == (4, 7, 0, 1)
    assert (step.reward, step.terminal, step.success, step.n_states) == (-0.5, False, False, 3)
    np.testing.assert_array_equal(step.table[1], [2, 1.0, 1.0, 1.0])
    inferred = decode_dfa_step(data)                         # the number of states from length
    assert inferred[:7] == step[:7] and np.array_equal(inferred.table, step.table)


def test_the_monitor_record_is_the_same_array():
    record = StepRecord(4, 7, 0, StepResult(1, -0.5, False, False),
                        tuple(StepResult(*row) for row in TABLE))
    assert record.to_array() == encode_dfa_step(4, 7, 0, 1, -0.5, False, False, TABLE)
    assert StepRecord.from_array(record.to_array()) == record


@pytest.mark.parametrize('data, n_states, message', [
    ([0.0] * 6, None, 'expected 7'),
    ([0.0] * 10, None, 'expected 7 \\+ 4 per DFA state'),
    ([0.0] * 11, 2, 'expected 15 for 2 DFA states'),
    ([0, 0, 0, 5, 0, 0, 0, 0, 0, 0, 0], 1, 'outside 0..0'),
    ([0, 0, 0, 0, float('nan'), 0, 0, 0, 0, 0, 0], 1, 'non-finite')])
def test_malformed_arrays_are_named(data, n_states, message):
    with pytest.raises(ValueError, match=message):
        decode_dfa_step(data, n_states)
