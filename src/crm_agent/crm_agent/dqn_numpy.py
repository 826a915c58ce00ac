"""The DQN step of :mod:`crm_agent.dqn` in numpy: the learner's fast path on CPU (no ROS here).

For this small network a torch gradient step is dominated by per-operation overhead (about 40
autograd and optimiser operations of 5-20 us each); the same arithmetic in numpy takes a few
microseconds per operation. :class:`NumpyDQN` computes the target with the reference's own
:func:`~crm_agent.dqn.td_target`, then the Huber loss, the backward pass
(:func:`crm_agent.network.numpy_backward`), global-norm clipping, ``torch.optim.Adam``'s update
rule and the Polyak step. tests/test_dqn.py checks it against :func:`crm_agent.dqn.update`.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from crm_agent.dqn import DQNConfig, UpdateInfo, td_target
from crm_agent.network import (GatedExpertQNetwork, flatten_parameters, numpy_backward,
                               numpy_forward, views_like)
from crm_agent.replay_buffer import Transitions


class NumpyDQN:
    """:func:`~crm_agent.dqn.update` + clipping + Adam + :func:`~crm_agent.dqn.update_target`
    in numpy, on the torch tensors.

    The same arithmetic as the torch path (double-DQN target, Huber loss, global-norm clipping,
    ``torch.optim.Adam``'s update rule, Polyak averaging), several times faster for this small
    network because it avoids torch's per-operation overhead. The parameters of both networks
    are moved into flat buffers shared with the modules, and Adam's moments are shared with
    ``optimizer.state``, so checkpoints, ``agent_node`` and the torch :func:`update` (used by
    the offline trainer) see exactly the state this class trains. CPU only.
    """

    def __init__(self, q_net: GatedExpertQNetwork, target_net: GatedExpertQNetwork,
                 optimizer: torch.optim.Optimizer, config: DQNConfig) -> None:
        self.config = config
        self.q_net, self.target_net, self.optimizer = q_net, target_net, optimizer
        #: per-DFA-state (low, high) float32 arrays of any return, or None (see td_target)
        self.bounds: tuple[np.ndarray, np.ndarray] | None = None
        self.q_flat, self.q = flatten_parameters(q_net)
        self.t_flat, self.t = flatten_parameters(target_net)
        self.grad_flat = np.zeros_like(self.q_flat)
        self.grad = views_like(self.grad_flat, self.q)
        self.m_flat = np.zeros_like(self.q_flat)
        self.v_flat = np.zeros_like(self.q_flat)
        self._scratch = np.zeros_like(self.q_flat)
        self.params = list(q_net.parameters())
        self.attach_optimizer_state()
        # torch views of the flat buffers for the fused Adam kernel (None = numpy Adam).
        self._fused = ([torch.from_numpy(self.q_flat)], [torch.from_numpy(self.grad_flat)],
                       [torch.from_numpy(self.m_flat)], [torch.from_numpy(self.v_flat)],
                       [torch.tensor(0.0, dtype=torch.float32)])

    def attach_optimizer_state(self) -> None:
        """Make ``optimizer.state`` views of the moment buffers (after init or a load)."""
        m = views_like(self.m_flat, self.q)
        v = views_like(self.v_flat, self.q)
        names = dict(zip(self.params, ('w1', 'b1', 'w2', 'b2', 'w_head', 'b_head')))
        self._steps = []
        for param in self.params:
            name = names[param]
            old = self.optimizer.state.get(param, {})
            if 'exp_avg' in old:
                m[name][...] = old['exp_avg'].detach().numpy().reshape(m[name].shape)
                v[name][...] = old['exp_avg_sq'].detach().numpy().reshape(v[name].shape)
                step = torch.as_tensor(float(old['step']), dtype=torch.float32)
            else:
                m[name][...] = 0.0
                v[name][...] = 0.0
                step = torch.tensor(0.0, dtype=torch.float32)
            self.optimizer.state[param] = {
                'step': step, 'exp_avg': torch.from_numpy(m[name]),
                'exp_avg_sq': torch.from_numpy(v[name])}
            self._steps.append(step)

    def q_values(self, obs: np.ndarray, dfa_state: np.ndarray) -> np.ndarray:
        return numpy_forward(self.q, obs, dfa_state)[0]

    def update(self, batch: Transitions,
               prior: tuple[np.ndarray, np.ndarray] | None = None,
               ceiling: np.ndarray | None = None) -> UpdateInfo:
        """One gradient step on a numpy batch, then the target update when it is due.
        ``prior``: the value prior ``[B]`` of the batch's states and next states
        (crm_agent.map_prior), or ``[B, n_actions]`` each (crm_agent.action_prior); the
        network then learns ``Q - prior``. ``ceiling``: ``[B]``, the most the next states'
        values can be (crm_agent.value_ceiling)."""
        config = self.config
        size = batch.action.shape[0]
        rows = np.arange(size)
        here, after = prior if prior is not None else (None, None)
        target = td_target(lambda obs, u: numpy_forward(self.q, obs, u)[0],
                           lambda obs, u: numpy_forward(self.t, obs, u)[0], batch, config,
                           self.bounds, after, here, ceiling)
        q, cache = numpy_forward(self.q, batch.obs, batch.dfa_state)
        q_taken = q[rows, batch.action]
        if here is not None:
            q_taken = q_taken + (here[rows, batch.action] if here.ndim == 2 else here)
        diff = q_taken - target
        delta = config.huber_delta
        abs_diff = np.abs(diff)
        loss = np.where(abs_diff < delta, 0.5 * diff * diff, delta * (abs_diff - 0.5 * delta))
        grad_q = np.zeros_like(q)
        grad_q[rows, batch.action] = np.clip(diff, -delta, delta) / size
        numpy_backward(self.q, cache, grad_q, self.grad)
        grad = self.grad_flat
        if config.max_grad_norm > 0:
            norm = float(np.sqrt(np.dot(grad, grad)))
            coef = config.max_grad_norm / (norm + 1e-6)
            if coef < 1.0:
                grad *= np.float32(coef)
        self._adam(grad)
        return UpdateInfo(float(loss.mean()), float(q_taken.mean()))

    def _adam(self, grad: np.ndarray) -> None:
        """``torch.optim.Adam`` (no weight decay, no amsgrad) on the flat buffers.

        torch's fused Adam kernel on the one flat tensor is one pass over memory (about 7x
        faster than the same arithmetic as numpy operations); numpy is the fallback.
        """
        group = self.optimizer.param_groups[0]
        beta1, beta2 = group['betas']
        eps, lr = group['eps'], float(group['lr'])
        step = float(self._steps[0]) + 1.0
        for tensor in self._steps:
            tensor.fill_(step)
        if self._fused is not None:
            params, grads, m, v, steps = self._fused
            steps[0].fill_(step)
            try:
                torch._fused_adam_(params, grads, m, v, [], steps, lr=lr, beta1=beta1,
                                   beta2=beta2, weight_decay=0.0, eps=eps, amsgrad=False,
                                   maximize=False)
                return
            except (AttributeError, RuntimeError, TypeError):
                self._fused = None  # not in this torch build: numpy from now on
        m, v, scratch = self.m_flat, self.v_flat, self._scratch
        m += np.float32(1.0 - beta1) * (grad - m)
        v *= np.float32(beta2)
        np.multiply(grad, grad, out=scratch)
        scratch *= np.float32(1.0 - beta2)
        v += scratch
        step_size = lr / (1.0 - beta1 ** step)
        bias_correction2_sqrt = math.sqrt(1.0 - beta2 ** step)
        np.sqrt(v, out=scratch)
        scratch /= np.float32(bias_correction2_sqrt)
        scratch += np.float32(eps)
        np.divide(m, scratch, out=scratch)
        scratch *= np.float32(step_size)
        self.q_flat -= scratch

    def average_towards_online(self, flat: np.ndarray, tau: float) -> None:
        """``flat <- flat + tau * (online - flat)`` for a flat buffer of this network's layout
        (the learner's policy network, :func:`crm_agent.network.flatten_parameters`)."""
        np.subtract(self.q_flat, flat, out=self._scratch)
        self._scratch *= np.float32(tau)
        flat += self._scratch

    def update_target(self, tau: float) -> None:
        """Hard copy (tau = 1) or Polyak averaging, on the flat buffers."""
        if tau >= 1.0:
            self.t_flat[...] = self.q_flat
        else:
            self.t_flat *= np.float32(1.0 - tau)
            np.multiply(self.q_flat, np.float32(tau), out=self._scratch)
            self.t_flat += self._scratch
