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
import textwrap
from dataclasses import dataclass, fields
from typing import NamedTuple

import torch
import torch.nn.functional as F

from crm_agent.network import GatedExpertQNetwork
from crm_agent.replay_buffer import Batch


@dataclass
class DQNConfig:
    """Every learning hyperparameter; each field is also a CLI flag and a node parameter."""

    hidden: int = 64
    """units per expert block in each of the two hidden layers"""
    gamma: float = 0.99
    """discount factor; keep it equal to the task's shaping gamma (potential shaping needs it)"""
    learning_rate: float = 1e-3
    """Adam step size"""
    batch_size: int = 128
    """experiences per gradient step"""
    buffer_size: int = 200_000
    """replay buffer capacity in experiences (CRM stores one per decision state per step)"""
    learning_starts: int = 500
    """environment steps (all robots together) before the first gradient step"""
    train_every: int = 1
    """environment steps (all robots together) between training rounds"""
    gradient_steps: int = 1
    """gradient steps per training round"""
    target_update_every: int = 1
    """gradient steps between target-network updates"""
    tau: float = 0.01
    """target update rate: 1.0 = hard copy, below 1 = Polyak averaging"""
    double_dqn: bool = True
    """pick the next action with the online network, value it with the target network"""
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

    def validate(self) -> None:
        """Raise ValueError naming the first bad hyperparameter."""
        checks = [
            ('hidden', self.hidden >= 1), ('gamma', 0.0 <= self.gamma <= 1.0),
            ('learning_rate', self.learning_rate > 0), ('batch_size', self.batch_size >= 1),
            ('buffer_size', self.buffer_size >= 1), ('learning_starts', self.learning_starts >= 0),
            ('train_every', self.train_every >= 1), ('gradient_steps', self.gradient_steps >= 0),
            ('target_update_every', self.target_update_every >= 1),
            ('tau', 0.0 < self.tau <= 1.0), ('huber_delta', self.huber_delta > 0),
            ('max_grad_norm', self.max_grad_norm >= 0),
            ('epsilon_start', 0.0 <= self.epsilon_start <= 1.0),
            ('epsilon_end', 0.0 <= self.epsilon_end <= 1.0),
            ('epsilon_decay_steps', self.epsilon_decay_steps >= 0),
        ]
        for name, ok in checks:
            if not ok:
                raise ValueError(f'DQN hyperparameter {name}={getattr(self, name)!r} is out of '
                                 f'range ({field_help()[name]})')

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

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


class UpdateInfo(NamedTuple):
    """What one gradient step reports (plain floats, for logging)."""

    td_loss: float
    q_mean: float


def td_target(q_net: GatedExpertQNetwork, target_net: GatedExpertQNetwork, batch: Batch,
              config: DQNConfig) -> torch.Tensor:
    """The (double-)DQN target ``[B]``, without gradient."""
    with torch.no_grad():
        next_target = target_net(batch.next_obs, batch.next_dfa_state)
        if config.double_dqn:
            next_action = q_net(batch.next_obs, batch.next_dfa_state).argmax(dim=1)
        else:
            next_action = next_target.argmax(dim=1)
        next_value = next_target.gather(1, next_action[:, None]).squeeze(1)
        # Easy to overlook: only goal/failure stop bootstrapping; the time limit does not.
        return batch.reward + config.gamma * (1.0 - batch.terminal) * next_value


def update(q_net: GatedExpertQNetwork, target_net: GatedExpertQNetwork,
           optimizer: torch.optim.Optimizer, batch: Batch, config: DQNConfig) -> UpdateInfo:
    """One gradient step on ``batch`` (the target network is updated separately)."""
    target = td_target(q_net, target_net, batch, config)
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
