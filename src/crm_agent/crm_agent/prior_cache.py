"""The map prior of the replay buffer's experiences, computed once per experience (no ROS).

Every gradient step needs the prior (:class:`crm_agent.map_prior.MapPrior`) of its batch's
states and next states. Computed afresh for each batch, that interpolation cost about a third
of a gradient step on a 12 x 10 map (cProfile, docs/experiments.md). An experience's prior
changes only when its slot is written again or when the prior's plan is solved again (a colour
seen for the first time: a few times per run), so this cache keeps the two values per slot of
the buffer and computes only the ones it does not have. The values are those
:meth:`MapPrior.values` gives (the same function on the same rows), so training is unchanged.
"""

from __future__ import annotations

import numpy as np

from crm_agent.replay_buffer import ReplayBuffer, Transitions


def batch_prior(prior, batch: Transitions) -> tuple[np.ndarray, np.ndarray]:
    """The prior of every row of ``batch``, computed now: ``(of obs, of next_obs)``, float32
    ``[B]`` each, or ``[B, n_actions]`` for a prior per action (what :class:`PriorCache`
    keeps). One call on both halves: a prior's cost on the few stale rows of a batch is
    mostly per call, not per row (each row's value is its own, whatever the batch)."""
    n = len(batch.obs)
    both = prior.values(np.concatenate([batch.obs, batch.next_obs]),
                        np.concatenate([batch.dfa_state, batch.next_dfa_state]))
    return both[:n], both[n:]


class PriorCache:
    """``values(prior, buffer, index)``: the prior of the experiences in the buffer's slots
    ``index`` as ``(of obs, of next_obs)``, float32 ``[B]`` (or ``[B, n_actions]``) each;
    only the slots it does not have (or that were written since) are taken from the buffer and
    computed.

    ``prior``: a :class:`~crm_agent.map_prior.MapPrior` or anything with its two methods,
    ``values(obs, dfa_state)`` and ``table()``, whose result is a new object whenever the values
    change (the cache drops everything when it sees another one)."""

    def __init__(self, capacity: int) -> None:
        # zeros: resident only as the buffer's slots are drawn; [capacity] for a state prior,
        # [capacity, n_actions] for a prior per action (crm_agent.action_prior), made on the
        # first values
        self.capacity = int(capacity)
        self.of_obs: np.ndarray | None = None
        self.of_next: np.ndarray | None = None
        #: the buffer's write serial each cached slot was computed for (0 = none)
        self.serial = np.zeros(capacity, dtype=np.int64)
        self._prior = None
        self._table = None
        self.computed = 0      # experiences whose prior was computed (for tests and probes)

    def values(self, prior, buffer: ReplayBuffer, index: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        table = prior.table()
        if prior is not self._prior or table is not self._table:
            self._prior, self._table = prior, table
            self.serial = np.zeros(self.serial.size, dtype=np.int64)
        # a batch may draw a slot twice: each stale slot is computed once
        stale = np.unique(index[self.serial[index] != buffer.serial[index]])
        if stale.size:
            of_obs, of_next = batch_prior(prior, buffer.take(stale))
            if self.of_obs is None or self.of_obs.shape[1:] != of_obs.shape[1:]:
                # first values, or another prior (its serials were reset above: every slot of
                # this batch is stale already)
                shape = (self.capacity,) + of_obs.shape[1:]
                self.of_obs = np.zeros(shape, dtype=np.float32)
                self.of_next = np.zeros(shape, dtype=np.float32)
            self.of_obs[stale], self.of_next[stale] = of_obs, of_next
            self.serial[stale] = buffer.serial[stale]
            self.computed += stale.size
        return self.of_obs[index], self.of_next[index]
