"""DQN for the gated-expert network: hyperparameters, epsilon schedule and one update step.

No ROS here. Read top to bottom against Mnih et al. (2015) with the double-DQN target of
van Hasselt et al. (2016):

    a*     = argmax_a Q_online(s', u', a)
    target = r + gamma * (1 - terminal) * Q_target(s', u', a*)
    loss   = Huber(Q_online(s, u, a) - target)

``terminal`` is 1 only for goal or failure: a time-limit truncation still bootstraps.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import math
import textwrap
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from crm_agent.network import GatedExpertQNetwork
from crm_agent.replay_buffer import Batch, Transitions


@dataclass
class DQNConfig:
    """Every learning hyperparameter; each field is also a CLI flag and a node parameter."""

    hidden: int = 64
    """units per expert block in each of the two hidden layers"""
    gamma: float = 0.99
    """discount factor; keep it equal to the task's shaping gamma (potential shaping needs it)"""
    learning_rate: float = 1e-3
    """Adam step size (at the start of the decay)"""
    learning_rate_end: float = 1e-4
    """Adam step size after the linear decay (equal to learning_rate = no decay)"""
    learning_rate_decay_steps: int = 20_000
    """environment steps (all robots together) of the linear learning-rate decay (0 = none)"""
    batch_size: int = 128
    """experiences per gradient step"""
    buffer_size: int = 200_000
    """replay buffer capacity in experiences (CRM stores one per decision state per step)"""
    learning_starts: int = 500
    """environment steps (all robots together) before the first gradient step"""
    train_every: int = 1
    """environment steps (all robots together) between training rounds"""
    gradient_steps: int = 2
    """gradient steps per training round (2 per env step learned in fewer episodes than 1)"""
    target_update_every: int = 1
    """gradient steps between target-network updates"""
    tau: float = 0.01
    """target update rate: 1.0 = hard copy, below 1 = Polyak averaging"""
    policy_tau: float = 0.0005
    """the greedy policy (evaluations, best.pt, greedy and real-time robots) acts with a Polyak
    average of the online weights, moved this fraction towards them per gradient step (weight
    averaging, Nikishin et al. 2018); 1 = act with the online weights themselves"""
    double_dqn: bool = True
    """pick the next action with the online network, value it with the target network"""
    advantage_learning: float = 0.2
    """action-gap increase alpha in [0, 1): the target minus alpha * (V(s) - Q(s, a)) of the
    target network (advantage learning, Bellemare et al. 2016); 0 = the plain DQN target"""
    idle_penalty: float = 0.02
    """subtracted from the target of an experience that changed nothing (next features and
    DFA state equal to the current ones, e.g. NOP at rest); an optimal policy never idles, so
    it keeps the optimal policy and widens the idle actions' gap beyond one step's worth"""
    idle_tolerance: float = 0.0
    """largest change of any feature that still counts as "changed nothing" for the idle
    penalty (0 = exact equality, what the simulator gives; set it above the odometry noise of
    a real robot, e.g. 0.01, or the penalty never fires there)"""
    bound_bootstrap: bool = True
    """clip the bootstrapped next-state value to the bounds of any return from its DFA state,
    which the task's reward settings give (crm_agent.return_bounds); stops Q-values running
    away past anything the task can pay. No effect where the task gives no bounds"""
    huber_delta: float = 1.0
    """Huber loss threshold: quadratic below it, linear above"""
    max_grad_norm: float = 10.0
    """gradient clipping by global norm (0 = off)"""
    epsilon_start: float = 1.0
    """exploration rate at the first step"""
    epsilon_end: float = 0.05
    """exploration rate after the decay"""
    epsilon_decay_steps: int = 10_000
    """environment steps (all robots together) of the linear epsilon decay"""
    lookahead: int = 3
    """greedy actions look this many steps ahead through a model of the robot (the dynamics
    contract, the occupancy map, the cells where colours were seen) and ask the policy network
    only for the values at the ends (crm_agent.lookahead); 0 = plain greedy. Training actions
    stay epsilon-greedy on the online network"""
    lookahead_margin: float = 0.02
    """the lookahead chooses only among first actions whose policy Q-value is within this of
    the best (a trust region around the network's own choice)"""

    #: What a stored configuration without the field ran with: fields added later whose
    #: default changes what the learner does (see :meth:`from_stored`).
    ABSENT_IN_OLD_RUNS = {'bound_bootstrap': False, 'policy_tau': 1.0, 'lookahead': 0}

    def validate(self) -> None:
        """Raise ValueError naming the first bad hyperparameter."""
        checks = [
            ('hidden', self.hidden >= 1), ('gamma', 0.0 <= self.gamma <= 1.0),
            ('learning_rate', self.learning_rate > 0),
            ('learning_rate_end', self.learning_rate_end > 0),
            ('learning_rate_decay_steps', self.learning_rate_decay_steps >= 0),
            ('batch_size', self.batch_size >= 1),
            ('buffer_size', self.buffer_size >= 1), ('learning_starts', self.learning_starts >= 0),
            ('train_every', self.train_every >= 1), ('gradient_steps', self.gradient_steps >= 0),
            ('target_update_every', self.target_update_every >= 1),
            ('tau', 0.0 < self.tau <= 1.0), ('policy_tau', 0.0 < self.policy_tau <= 1.0),
            ('huber_delta', self.huber_delta > 0),
            ('advantage_learning', 0.0 <= self.advantage_learning < 1.0),
            ('idle_penalty', self.idle_penalty >= 0.0),
            ('idle_tolerance', self.idle_tolerance >= 0.0),
            ('max_grad_norm', self.max_grad_norm >= 0),
            ('epsilon_start', 0.0 <= self.epsilon_start <= 1.0),
            ('epsilon_end', 0.0 <= self.epsilon_end <= 1.0),
            ('epsilon_decay_steps', self.epsilon_decay_steps >= 0),
            ('lookahead', 0 <= self.lookahead <= 6),
            ('lookahead_margin', self.lookahead_margin >= 0.0),
        ]
        for name, ok in checks:
            if not ok:
                raise ValueError(f'DQN hyperparameter {name}={getattr(self, name)!r} is out of '
                                 f'range ({field_help()[name]})')

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_stored(cls, data: dict) -> DQNConfig:
        """A configuration stored by a run or checkpoint (all fields of its time): a field added
        since counts as what that run did, :attr:`ABSENT_IN_OLD_RUNS`, or else its default."""
        return cls.from_dict({**cls.ABSENT_IN_OLD_RUNS, **data})

    @classmethod
    def from_dict(cls, data: dict) -> DQNConfig:
        """Known fields only (unknown keys raise, so a typo is not silently ignored)."""
        known = {f.name: f.type for f in fields(cls)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ValueError(f'unknown DQN hyperparameter(s): {", ".join(unknown)}')
        config = cls()
        for name, value in data.items():
            setattr(config, name, _coerce(name, value))
        config.validate()
        return config


def _coerce(name: str, value):
    default = getattr(DQNConfig(), name)
    if isinstance(default, bool):
        if isinstance(value, str):
            return value.strip().lower() in ('1', 'true', 'yes', 'on')
        return bool(value)
    return type(default)(value)


def field_help() -> dict[str, str]:
    """Field name -> its docstring line (the string literal under each field, as CleanRL/tyro)."""
    source = textwrap.dedent(inspect.getsource(DQNConfig))
    body = ast.parse(source).body[0].body
    helps: dict[str, str] = {}
    for node, following in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(following, ast.Expr)
                and isinstance(following.value, ast.Constant)):
            helps[node.target.id] = str(following.value.value).strip()
    return helps


def add_config_arguments(parser: argparse.ArgumentParser, defaults: DQNConfig | None = None
                         ) -> None:
    """One ``--flag`` per DQNConfig field (``--learning-rate``), help from its docstring."""
    defaults = defaults or DQNConfig()
    helps = field_help()
    group = parser.add_argument_group('DQN hyperparameters')
    for f in fields(DQNConfig):
        flag = '--' + f.name.replace('_', '-')
        default = getattr(defaults, f.name)
        if isinstance(default, bool):
            group.add_argument(flag, type=lambda s: s.lower() in ('1', 'true', 'yes', 'on'),
                               default=default, metavar='BOOL',
                               help=f'{helps.get(f.name, "")} (default: {default})')
        else:
            group.add_argument(flag, type=type(default), default=default,
                               help=f'{helps.get(f.name, "")} (default: {default})')


def config_from_args(args: argparse.Namespace) -> DQNConfig:
    config = DQNConfig.from_dict({f.name: getattr(args, f.name) for f in fields(DQNConfig)})
    return config


def epsilon_at(config: DQNConfig, env_steps: int) -> float:
    """Linear decay from ``epsilon_start`` to ``epsilon_end`` over ``epsilon_decay_steps``."""
    if config.epsilon_decay_steps == 0:
        return config.epsilon_end
    fraction = min(env_steps / config.epsilon_decay_steps, 1.0)
    return config.epsilon_start + fraction * (config.epsilon_end - config.epsilon_start)


def learning_rate_at(config: DQNConfig, env_steps: int) -> float:
    """Linear decay from ``learning_rate`` to ``learning_rate_end`` over the decay steps."""
    if config.learning_rate_decay_steps == 0:
        return config.learning_rate
    fraction = min(env_steps / config.learning_rate_decay_steps, 1.0)
    return config.learning_rate + fraction * (config.learning_rate_end - config.learning_rate)


class UpdateInfo(NamedTuple):
    """What one gradient step reports (plain floats, for logging)."""

    td_loss: float
    q_mean: float


def td_target(q_net: GatedExpertQNetwork, target_net: GatedExpertQNetwork, batch: Batch,
              config: DQNConfig, bounds: tuple[torch.Tensor, torch.Tensor] | None = None
              ) -> torch.Tensor:
    """The (double-)DQN target ``[B]``, without gradient.

    ``bounds``: per-DFA-state ``(low, high)`` of any return (:mod:`crm_agent.return_bounds`);
    with ``config.bound_bootstrap`` the next state's value is clipped to its state's bounds.
    """
    with torch.no_grad():
        next_target = target_net(batch.next_obs, batch.next_dfa_state)
        if config.double_dqn:
            next_action = q_net(batch.next_obs, batch.next_dfa_state).argmax(dim=1)
        else:
            next_action = next_target.argmax(dim=1)
        next_value = next_target.gather(1, next_action[:, None]).squeeze(1)
        if bounds is not None and config.bound_bootstrap:
            low, high = bounds
            next_value = torch.minimum(torch.maximum(next_value, low[batch.next_dfa_state]),
                                       high[batch.next_dfa_state])
        # Easy to overlook: only goal/failure stop bootstrapping; the time limit does not.
        target = batch.reward + config.gamma * (1.0 - batch.terminal) * next_value
        if config.advantage_learning:
            here = target_net(batch.obs, batch.dfa_state)
            gap = here.max(dim=1).values - here.gather(1, batch.action[:, None]).squeeze(1)
            target = target - config.advantage_learning * gap
        if config.idle_penalty:
            still = (batch.next_obs - batch.obs).abs() <= config.idle_tolerance
            idle = still.all(dim=1) & (batch.next_dfa_state == batch.dfa_state)
            target = target - config.idle_penalty * idle.to(target.dtype)
        return target


def update(q_net: GatedExpertQNetwork, target_net: GatedExpertQNetwork,
           optimizer: torch.optim.Optimizer, batch: Batch, config: DQNConfig,
           bounds: tuple[torch.Tensor, torch.Tensor] | None = None) -> UpdateInfo:
    """One gradient step on ``batch`` (the target network is updated separately)."""
    target = td_target(q_net, target_net, batch, config, bounds)
    q_taken = q_net(batch.obs, batch.dfa_state).gather(1, batch.action[:, None]).squeeze(1)
    loss = F.huber_loss(q_taken, target, delta=config.huber_delta)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if config.max_grad_norm > 0:
        torch.nn.utils.clip_grad_norm_(q_net.parameters(), config.max_grad_norm)
    optimizer.step()
    return UpdateInfo(float(loss.detach()), float(q_taken.detach().mean()))


def update_target(q_net: GatedExpertQNetwork, target_net: GatedExpertQNetwork,
                  tau: float) -> None:
    """Hard copy (tau = 1) or Polyak averaging ``target <- tau * online + (1 - tau) * target``."""
    with torch.no_grad():
        for target_param, param in zip(target_net.parameters(), q_net.parameters()):
            if tau >= 1.0:
                target_param.copy_(param)
            else:
                target_param.mul_(1.0 - tau).add_(param, alpha=tau)


def set_blas_threads(threads: int) -> bool:
    """Set the thread count of numpy's bundled OpenBLAS (True if it was found).

    The numpy update multiplies matrices of a few hundred rows: OpenBLAS's default of one
    thread per core makes them several times slower on a shared machine (threads spin and
    wait on each other), so the learner uses as many BLAS threads as torch threads.
    """
    import ctypes
    import glob
    import os

    libs = glob.glob(os.path.join(os.path.dirname(np.__file__) + '.libs', '*openblas*.so*'))
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in ('scipy_openblas_set_num_threads64_', 'openblas_set_num_threads64_',
                     'openblas_set_num_threads'):
            setter = getattr(lib, name, None)
            if setter is not None:
                setter(ctypes.c_int(max(1, int(threads))))
                return True
    return False


class NumpyDQN:
    """:func:`update` + clipping + Adam + :func:`update_target` in numpy, on the torch tensors.

    The same arithmetic as the torch path (double-DQN target, Huber loss, global-norm clipping,
    ``torch.optim.Adam``'s update rule, Polyak averaging), several times faster for this small
    network because it avoids torch's per-operation overhead. The parameters of both networks
    are moved into flat buffers shared with the modules, and Adam's moments are shared with
    ``optimizer.state``, so checkpoints, ``agent_node`` and the torch :func:`update` (used by
    the offline trainer) see exactly the state this class trains. CPU only.
    """

    def __init__(self, q_net: GatedExpertQNetwork, target_net: GatedExpertQNetwork,
                 optimizer: torch.optim.Optimizer, config: DQNConfig) -> None:
        from crm_agent.network import flatten_parameters, views_like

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
        from crm_agent.network import views_like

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
        from crm_agent.network import numpy_forward

        return numpy_forward(self.q, obs, dfa_state)[0]

    def update(self, batch: Transitions) -> UpdateInfo:
        """One gradient step on a numpy batch, then the target update when it is due."""
        from crm_agent.network import numpy_backward, numpy_forward

        config = self.config
        size = batch.action.shape[0]
        rows = np.arange(size)
        q_next_target, _ = numpy_forward(self.t, batch.next_obs, batch.next_dfa_state)
        if config.double_dqn:
            next_action = numpy_forward(self.q, batch.next_obs,
                                        batch.next_dfa_state)[0].argmax(axis=1)
        else:
            next_action = q_next_target.argmax(axis=1)
        next_value = q_next_target[rows, next_action]
        if self.bounds is not None and config.bound_bootstrap:
            low, high = self.bounds
            next_value = np.minimum(np.maximum(next_value, low[batch.next_dfa_state]),
                                    high[batch.next_dfa_state])
        target = batch.reward + config.gamma * (1.0 - batch.terminal) * next_value
        if config.advantage_learning:
            here, _ = numpy_forward(self.t, batch.obs, batch.dfa_state)
            target = target - config.advantage_learning * (
                here.max(axis=1) - here[rows, batch.action])
        if config.idle_penalty:
            still = np.abs(batch.next_obs - batch.obs) <= np.float32(config.idle_tolerance)
            idle = still.all(axis=1) & (batch.next_dfa_state == batch.dfa_state)
            target = target - np.float32(config.idle_penalty) * idle
        q, cache = numpy_forward(self.q, batch.obs, batch.dfa_state)
        q_taken = q[rows, batch.action]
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
