"""The gated-expert Q-network (no ROS here).

The seed's network is a 2-hidden-layer MLP whose hidden layers have one block of H units per
DFA state; the block of the current DFA state is kept and the others are multiplied by zero
(a one-hot block mask), and a linear head gives one Q-value per action.

Here every block is stored as its own weight tensor, indexed by DFA state, which is the same
function with the same gradients and cheaper:

* layer 1: the masked full layer's block ``u`` only ever sees the observation, so it is a
  per-state ``[obs_dim, H]`` weight;
* layer 2: with the other blocks zeroed, block ``u`` of the output depends only on block ``u``
  of the input (the off-diagonal weights multiply zeros and never get a gradient), so only the
  diagonal blocks ``[H, H]`` exist;
* head: the head multiplies only block ``u``, so it is a per-state ``[H, n_actions]`` weight
  plus one bias shared by all states (the full head's single bias).

The per-state tensors hold ``n * (obs_dim*H + H + H*H + H + H*A)`` weights instead of the masked
MLP's ``(obs_dim + 1) * nH + (nH + 1) * nH + nH * A``: the off-diagonal blocks (never trained)
are simply not stored.

Forward computes every expert's layer as one dense matmul and then keeps the row of the active
DFA state; inactive experts therefore receive exactly zero gradient (tested).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
from torch import nn


def _init_uniform(tensor: torch.Tensor, fan_in: int) -> None:
    # The default nn.Linear initialisation (Kaiming-uniform with a = sqrt(5) gives this bound).
    bound = 1.0 / math.sqrt(fan_in)
    nn.init.uniform_(tensor, -bound, bound)


class GatedExpertQNetwork(nn.Module):
    """Q(obs, dfa_state) for ``n_actions`` actions, one expert block of ``hidden`` units per state.

    Parameters, stored input-major so that all experts of a layer are one matmul without a
    copy: ``w1`` ``[obs_dim, n, H]``, ``b1`` ``[n, H]``, ``w2`` ``[H, n, H]``, ``b2`` ``[n, H]``,
    ``w_head`` ``[H, n, A]``; ``b_head`` ``[A]`` is shared. State ``u``'s expert is
    ``w1[:, u]``, ``w2[:, u]``, ``w_head[:, u]`` (see :meth:`expert`).
    """

    def __init__(self, obs_dim: int, n_dfa_states: int, n_actions: int = 5,
                 hidden: int = 64) -> None:
        super().__init__()
        if obs_dim < 1 or n_dfa_states < 1 or n_actions < 1 or hidden < 1:
            raise ValueError(f'GatedExpertQNetwork sizes must be positive: obs_dim={obs_dim}, '
                             f'n_dfa_states={n_dfa_states}, n_actions={n_actions}, '
                             f'hidden={hidden}')
        self.obs_dim = obs_dim
        self.n_dfa_states = n_dfa_states
        self.n_actions = n_actions
        self.hidden = hidden
        n = n_dfa_states
        self.w1 = nn.Parameter(torch.empty(obs_dim, n, hidden))
        self.b1 = nn.Parameter(torch.empty(n, hidden))
        self.w2 = nn.Parameter(torch.empty(hidden, n, hidden))
        self.b2 = nn.Parameter(torch.empty(n, hidden))
        self.w_head = nn.Parameter(torch.empty(hidden, n, n_actions))
        self.b_head = nn.Parameter(torch.empty(n_actions))
        for weight, bias, fan_in in ((self.w1, self.b1, obs_dim), (self.w2, self.b2, hidden)):
            _init_uniform(weight, fan_in)
            _init_uniform(bias, fan_in)
        _init_uniform(self.w_head, hidden)
        _init_uniform(self.b_head, hidden)

    @staticmethod
    def _expert_layer(inputs: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None,
                      rows: torch.Tensor, dfa_state: torch.Tensor) -> torch.Tensor:
        """Every state's layer on inputs [B, I] as one matmul; keep the active one -> [B, O]."""
        size_in, n, size_out = weight.shape
        all_experts = inputs @ weight.view(size_in, n * size_out)
        if bias is not None:
            all_experts = all_experts + bias.view(n * size_out)
        return all_experts.view(-1, n, size_out)[rows, dfa_state]

    def forward(self, obs: torch.Tensor, dfa_state: torch.Tensor) -> torch.Tensor:
        """Q-values ``[B, n_actions]`` for observations ``[B, obs_dim]`` and DFA states ``[B]``."""
        dfa_state = dfa_state.long()
        rows = torch.arange(obs.shape[0], device=obs.device)
        h1 = torch.relu(self._expert_layer(obs, self.w1, self.b1, rows, dfa_state))
        h2 = torch.relu(self._expert_layer(h1, self.w2, self.b2, rows, dfa_state))
        return self._expert_layer(h2, self.w_head, None, rows, dfa_state) + self.b_head

    def expert(self, dfa_state: int) -> dict[str, torch.Tensor]:
        """The parameters of one DFA state's expert block (views, for inspection and tests)."""
        u = int(dfa_state)
        return {'w1': self.w1[:, u], 'b1': self.b1[u], 'w2': self.w2[:, u], 'b2': self.b2[u],
                'w_head': self.w_head[:, u]}

    def sizes(self) -> dict:
        """Constructor arguments (stored in checkpoints)."""
        return {'obs_dim': self.obs_dim, 'n_dfa_states': self.n_dfa_states,
                'n_actions': self.n_actions, 'hidden': self.hidden}


# ---- numpy path: the same function on flat numpy views of the parameters ---------------------
# A gradient step of this tiny network is dominated by per-operation overhead in torch (about
# 40 autograd/optimizer operations of 5-20 us each); numpy does the same arithmetic with a few
# microseconds per operation. The learner keeps the torch module as the owner of the
# parameters (state_dict, checkpoints, agent_node) and works on numpy views of them.

PARAMETER_NAMES = ('w1', 'b1', 'w2', 'b2', 'w_head', 'b_head')


def flatten_parameters(net: GatedExpertQNetwork) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Move every parameter of ``net`` into one contiguous float32 buffer, in place.

    The module's parameters become views of the buffer (the Parameter objects are kept, so an
    optimizer built on them still works); returns the buffer and a numpy view per parameter.
    Works on CPU only (numpy shares the memory).
    """
    params = [getattr(net, name) for name in PARAMETER_NAMES]
    total = sum(p.numel() for p in params)
    flat = torch.empty(total, dtype=torch.float32)
    views: dict[str, np.ndarray] = {}
    offset = 0
    flat_np = flat.numpy()
    for name, param in zip(PARAMETER_NAMES, params):
        size = param.numel()
        flat[offset:offset + size].copy_(param.detach().reshape(-1))
        param.data = flat[offset:offset + size].view_as(param)
        views[name] = flat_np[offset:offset + size].reshape(tuple(param.shape))
        offset += size
    return flat_np, views


def views_like(flat: np.ndarray, like: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Views of ``flat`` with the layout of ``like`` (a gradient or moment buffer)."""
    views, offset = {}, 0
    for name in PARAMETER_NAMES:
        size = like[name].size
        views[name] = flat[offset:offset + size].reshape(like[name].shape)
        offset += size
    return views


class ForwardCache(NamedTuple):
    """What the backward pass needs from a numpy forward pass (rows sorted by DFA state)."""

    obs: np.ndarray       # [B, obs_dim], sorted
    order: np.ndarray     # [B] sorted position -> original row
    segments: list        # (dfa_state, start, stop) of each state present
    h1: np.ndarray        # [B, H] after relu, sorted
    h2: np.ndarray        # [B, H] after relu, sorted


def numpy_forward(w: dict[str, np.ndarray], obs: np.ndarray, dfa_state: np.ndarray
                  ) -> tuple[np.ndarray, ForwardCache]:
    """Q-values ``[B, A]`` exactly as :meth:`GatedExpertQNetwork.forward`, in numpy.

    Rows are grouped by DFA state and each group goes through its own expert only, so the
    work is 1/n of the torch module's (which computes every expert and keeps one).
    """
    order = np.argsort(dfa_state, kind='stable')
    counts = np.bincount(dfa_state, minlength=w['b1'].shape[0])
    x = obs[order]
    batch, hidden = x.shape[0], w['b1'].shape[1]
    h1 = np.empty((batch, hidden), dtype=np.float32)
    h2 = np.empty((batch, hidden), dtype=np.float32)
    q_sorted = np.empty((batch, w['b_head'].shape[0]), dtype=np.float32)
    segments, start = [], 0
    for state in np.flatnonzero(counts).tolist():
        stop = start + int(counts[state])
        a = np.matmul(x[start:stop], w['w1'][:, state], out=h1[start:stop])
        a += w['b1'][state]
        np.maximum(a, 0.0, out=a)
        b = np.matmul(a, w['w2'][:, state], out=h2[start:stop])
        b += w['b2'][state]
        np.maximum(b, 0.0, out=b)
        np.matmul(b, w['w_head'][:, state], out=q_sorted[start:stop])
        segments.append((state, start, stop))
        start = stop
    q_sorted += w['b_head']
    q = np.empty_like(q_sorted)
    q[order] = q_sorted
    return q, ForwardCache(x, order, segments, h1, h2)


def numpy_backward(w: dict[str, np.ndarray], cache: ForwardCache, grad_q: np.ndarray,
                   grad: dict[str, np.ndarray]) -> None:
    """Write d loss / d parameters into ``grad`` for ``grad_q`` = d loss / d Q ``[B, A]``.

    Only the active expert of each row gets a gradient (the others are exactly zero), as in
    the torch module.
    """
    for value in grad.values():
        value[...] = 0.0
    g_q = grad_q[cache.order]
    grad['b_head'][...] = g_q.sum(axis=0)
    for state, start, stop in cache.segments:
        g = g_q[start:stop]
        h1, h2 = cache.h1[start:stop], cache.h2[start:stop]
        grad['w_head'][:, state] = h2.T @ g
        g_z2 = g @ w['w_head'][:, state].T
        g_z2 *= h2 > 0
        grad['w2'][:, state] = h1.T @ g_z2
        grad['b2'][state] = g_z2.sum(axis=0)
        g_z1 = g_z2 @ w['w2'][:, state].T
        g_z1 *= h1 > 0
        grad['w1'][:, state] = cache.obs[start:stop].T @ g_z1
        grad['b1'][state] = g_z1.sum(axis=0)
