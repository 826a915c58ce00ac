"""Preallocated replay buffer of (possibly counterfactual) experiences (no ROS here).

A numpy ring buffer: experiences are appended in batches (CRM adds one per DFA state, and the
headless trainer steps many robots at once) and sampled uniformly as a typed :class:`Batch` of
torch tensors, like SB3's ``ReplayBufferSamples``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch


class Transitions(NamedTuple):
    """Experiences as numpy arrays, leading dimension K (what CRM produces, what the buffer
    stores).

    ``terminal`` is 1.0 only for real terminations (goal or failure), never for the time limit:
    a truncated episode still bootstraps from ``next_obs``.
    """

    obs: np.ndarray             # float32 [K, obs_dim]
    dfa_state: np.ndarray       # int64 [K]
    action: np.ndarray          # int64 [K]
    reward: np.ndarray          # float32 [K]
    next_obs: np.ndarray        # float32 [K, obs_dim]
    next_dfa_state: np.ndarray  # int64 [K]
    terminal: np.ndarray        # float32 [K], 1.0 = goal or failure

    def __len__(self) -> int:  # type: ignore[override]
        return int(self.action.shape[0])

    @property
    def size(self) -> int:
        return int(self.action.shape[0])


class Batch(NamedTuple):
    """A sampled minibatch as torch tensors (same fields as :class:`Transitions`)."""

    obs: torch.Tensor             # float32 [B, obs_dim]
    dfa_state: torch.Tensor       # int64 [B]
    action: torch.Tensor          # int64 [B]
    reward: torch.Tensor          # float32 [B]
    next_obs: torch.Tensor        # float32 [B, obs_dim]
    next_dfa_state: torch.Tensor  # int64 [B]
    terminal: torch.Tensor        # float32 [B]


_FIELDS = Transitions._fields
_DTYPES = {'obs': np.float32, 'dfa_state': np.int64, 'action': np.int64,
           'reward': np.float32, 'next_obs': np.float32, 'next_dfa_state': np.int64,
           'terminal': np.float32}


class ReplayBuffer:
    """Ring buffer of ``capacity`` experiences of observation size ``obs_dim``."""

    def __init__(self, capacity: int, obs_dim: int, device: str | torch.device = 'cpu') -> None:
        if capacity < 1:
            raise ValueError(f'replay buffer capacity must be positive, got {capacity}')
        self.capacity = int(capacity)
        self.obs_dim = int(obs_dim)
        self.device = torch.device(device)
        self._arrays = {}
        for name in _FIELDS:
            shape = (self.capacity, self.obs_dim) if name in ('obs', 'next_obs') else (
                self.capacity,)
            self._arrays[name] = np.zeros(shape, dtype=_DTYPES[name])
        self.position = 0  # next slot to write
        self.size = 0      # number of valid slots
        self.added = 0     # experiences ever added (counts overwritten ones too)
        #: Per slot, a number no other write of this buffer object gets (0 = empty): what a
        #: cache of values derived from the stored experiences checks (crm_agent.prior_cache).
        #: Zeros, so that like the experiences it is resident only as the buffer fills.
        self.serial = np.zeros(self.capacity, dtype=np.int64)
        self._writes = 1

    def __len__(self) -> int:
        return self.size

    def add_batch(self, transitions: Transitions) -> None:
        """Append K experiences, overwriting the oldest when full."""
        count = added = transitions.size
        if count == 0:
            return
        obs = np.asarray(transitions.obs)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f'replay buffer expects obs of shape [K, {self.obs_dim}], '
                             f'got {obs.shape}')
        if count > self.capacity:  # only the newest capacity experiences survive anyway
            transitions = Transitions(*(np.asarray(a)[-self.capacity:] for a in transitions))
            count = self.capacity
        slots = (self.position + np.arange(count)) % self.capacity
        for name, values in zip(_FIELDS, transitions):
            self._arrays[name][slots] = values
        self._stamp(slots)
        self.position = int((self.position + count) % self.capacity)
        self.size = min(self.size + count, self.capacity)
        self.added += added

    def _stamp(self, slots: np.ndarray) -> None:
        self.serial[slots] = self._writes + np.arange(len(slots))
        self._writes += len(slots)

    def sample_index(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        """``batch_size`` slots drawn uniformly with replacement (int64 ``[B]``)."""
        if self.size == 0:
            raise ValueError('cannot sample from an empty replay buffer')
        return rng.integers(0, self.size, size=batch_size)

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """``batch_size`` experiences drawn uniformly with replacement, as torch tensors."""
        return self.batch(self.sample_index(batch_size, rng))

    def batch(self, index: np.ndarray) -> Batch:
        """The experiences in slots ``index`` as torch tensors."""
        return Batch(*(torch.from_numpy(self._arrays[name][index]).to(self.device)
                       for name in _FIELDS))

    def take(self, index: np.ndarray) -> Transitions:
        """The experiences in slots ``index`` as numpy arrays (copies)."""
        return Transitions(*(self._arrays[name][index] for name in _FIELDS))

    def transitions(self) -> Transitions:
        """The stored experiences, oldest first (a copy)."""
        if self.size < self.capacity:
            order = np.arange(self.size)
        else:
            order = (self.position + np.arange(self.capacity)) % self.capacity
        return Transitions(*(self._arrays[name][order].copy() for name in _FIELDS))

    def state_dict(self) -> dict:
        """Tensors and ints only, so checkpoints load with ``torch.load(weights_only=True)``."""
        state = {'capacity': self.capacity, 'obs_dim': self.obs_dim,
                 'position': self.position, 'size': self.size, 'added': self.added}
        for name in _FIELDS:
            state[name] = torch.from_numpy(self._arrays[name][:self.size].copy())
        return state

    def load_state_dict(self, state: dict) -> None:
        if int(state['obs_dim']) != self.obs_dim:
            raise ValueError(f'replay buffer in checkpoint has obs_dim {state["obs_dim"]}, '
                             f'this agent uses {self.obs_dim}')
        if int(state['capacity']) != self.capacity:
            raise ValueError(f'replay buffer in checkpoint has capacity {state["capacity"]}, '
                             f'this agent uses {self.capacity}')
        size = int(state['size'])
        for name in _FIELDS:
            self._arrays[name][:] = 0
            self._arrays[name][:size] = state[name].numpy()
        self.position = int(state['position'])
        self.size = size
        self.added = int(state['added'])
        self.serial = np.zeros(self.capacity, dtype=np.int64)
        self._stamp(np.arange(size))
