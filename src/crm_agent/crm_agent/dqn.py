"""DQN for the gated-expert network: hyperparameters, the TD target and one update step.

No ROS here. Read top to bottom against Mnih et al. (2015) with the double-DQN target of
van Hasselt et al. (2016):

    a*     = argmax_a Q_online(s', u', a)
    target = r + gamma * (1 - terminal) * Q_target(s', u', a*)
    loss   = Huber(Q_online(s, u, a) - target)

``terminal`` is 1 only for goal or failure: a time-limit truncation still bootstraps.

This is the reference: :func:`td_target` is written once and computes the target from torch
tensors or numpy arrays alike; :func:`update` is the torch gradient step. The learner trains
on CPU with :class:`crm_agent.dqn_numpy.NumpyDQN`, the same step in numpy (faster for this
small network), which calls the same :func:`td_target` and is tested against :func:`update`.
Flags and node parameters are made from :class:`DQNConfig` by :mod:`crm_agent.options`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Callable, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from crm_agent.network import GatedExpertQNetwork
from crm_agent.options import field_help, parse_bool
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
    buffer_size: int = 1_000_000
    """replay buffer capacity in experiences (CRM stores one per decision state per step; 80
    bytes each, resident as they are written). 200,000 wrapped within the budget on the large
    generated maps, and a policy that had solved the map then forgot the starts its own
    successful episodes no longer visited (BENCHMARKS.md, "replay buffer")"""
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

    shield: int = 3
    """tasks with a failure state: greedy actions (evaluation, greedy episodes, the lookahead's
    choice) are chosen among those from which some continuation of this many steps enters no
    failure state by the map model (crm_agent.shield); 0 = off. No effect on tasks without
    failure states"""
    shield_exploration: bool = False
    """the shield restricts the training actions too (epsilon-greedy, random ones included).
    Off by default: it solved two small generated maps but collapsed on the largest
    (BENCHMARKS.md, "Generated suite")"""

    break_loops: bool = True
    """greedy episodes never take an action twice from the same exact state (the contract's
    dynamics are deterministic: a repeat loops forever and times out); it changes only episodes
    that would otherwise time out in such a loop (crm_agent.loop_breaker)"""
    loop_resolution: float = 0.25
    """cells: with ``break_loops``, a greedy robot that re-enters a pose it left earlier in
    the episode (position to this many cells, heading to the degree, speed to 0.01 m/s, DFA
    state) does not take an action it took on entering it before: the near-repeats at a wall
    or the border that exact states miss; 0 = exact states only"""
    map_prior: float = 1.0
    """Q-values are the network's plus this weight times the value of a cell-level plan of the
    task through the map model (walls, colours seen; crm_agent.map_prior): potential-based
    shaping, the optimal policy unchanged; 0 = off. Needs the walls (the map topic or a
    checkpoint's map model); without them the Q-values are the network's alone"""
    prior_living_cost: bool = True
    """the map prior values staying put (and wandering where no colour is known) at the task's
    living cost of every step, and a cell move at the costs of its steps; False: staying at 0
    and a cell move at one step's reward (the rule before 2026-12-24, which went flat wherever
    the next colour was some ten cells away; what checkpoints made before then trained with)"""
    prior_actions: bool = True
    """the map prior per action (crm_agent.action_prior): each action's step through the
    contract's dynamics and the map model, its expected event's reward, then the state prior
    where it lands; False: the state prior, the same for every action, so the network learns
    every difference between actions (the default before 2026-12-25)"""
    value_ceiling: bool = True
    """clip the bootstrapped next-state value to the most any return from that place and DFA
    state can be by the map model (an optimistic plan: top speed, any heading, the colours
    seen; crm_agent.value_ceiling): no value the replay data can support is removed, the
    overestimates of experts trained mostly by counterfactual experiences are; False: targets
    bounded by the return bounds per DFA state only (the default before 2026-12-25)"""

    #: What a stored configuration without the field ran with: fields added later whose
    #: default changes what the learner does (see :meth:`from_stored`).
    ABSENT_IN_OLD_RUNS = {'bound_bootstrap': False, 'policy_tau': 1.0, 'lookahead': 0,
                          'shield': 0, 'break_loops': False, 'map_prior': 0.0,
                          'loop_resolution': 0.0, 'prior_living_cost': False,
                          'prior_actions': False, 'value_ceiling': False}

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
            ('shield', 0 <= self.shield <= 6), ('map_prior', self.map_prior >= 0.0),
            ('loop_resolution', self.loop_resolution >= 0.0),
        ]
        for name, ok in checks:
            if not ok:
                raise ValueError(f'DQN hyperparameter {name}={getattr(self, name)!r} is out of '
                                 f'range ({field_help(DQNConfig)[name]})')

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
        return parse_bool(value, name)
    return type(default)(value)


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


QValues = Callable[..., 'torch.Tensor | np.ndarray']
"""Q-values ``[B, n_actions]`` of observations ``[B, obs_dim]`` in DFA states ``[B]``: a
:class:`GatedExpertQNetwork` on tensors, or :func:`crm_agent.network.numpy_forward` on arrays."""


@torch.no_grad()
def td_target(online: QValues, target: QValues, batch: Batch | Transitions, config: DQNConfig,
              bounds=None, prior_next=None, prior_here=None, ceiling=None):
    """The (double-)DQN target ``[B]`` of ``batch``, without gradient.

    ``batch`` holds torch tensors (:class:`Batch`) or numpy arrays (:class:`Transitions`);
    ``online`` and ``target`` give Q-values of the same kind. ``bounds``: per-DFA-state
    ``(low, high)`` of any return (:mod:`crm_agent.return_bounds`); with
    ``config.bound_bootstrap`` the next state's value is clipped to its state's bounds.
    ``prior_next``: ``[B]``, the value prior of the next states (crm_agent.map_prior), added
    to ``online``'s and ``target``'s values there (the argmax is the same); the targets are then
    those of the Q-values with the prior, ``network + prior``. ``[B, n_actions]``: a prior per
    action (crm_agent.action_prior), added before the argmax; ``prior_here``, of the same shape
    for the batch's states, then enters advantage learning's gap (a per-state prior leaves the
    gap unchanged and is not needed). ``ceiling``: ``[B]``, the most the next states' values can
    be (crm_agent.value_ceiling); the bootstrapped value is clipped to it.
    """
    xp = torch if isinstance(batch.reward, torch.Tensor) else np
    rows = xp.arange(batch.action.shape[0], device=batch.action.device)
    next_target = target(batch.next_obs, batch.next_dfa_state)
    per_action = prior_next is not None and prior_next.ndim == 2
    if per_action:
        next_target = next_target + prior_next
    chooser = online(batch.next_obs, batch.next_dfa_state) if config.double_dqn else next_target
    if per_action and config.double_dqn:
        chooser = chooser + prior_next
    next_value = next_target[rows, chooser.argmax(1)]
    if prior_next is not None and not per_action:
        next_value = next_value + prior_next
    if bounds is not None and config.bound_bootstrap:
        low, high = bounds
        next_value = xp.minimum(xp.maximum(next_value, low[batch.next_dfa_state]),
                                high[batch.next_dfa_state])
    if ceiling is not None:
        next_value = xp.minimum(next_value, ceiling)
    # Easy to overlook: only goal/failure stop bootstrapping; the time limit does not.
    value = batch.reward + config.gamma * (1.0 - batch.terminal) * next_value
    if config.advantage_learning:
        # Advantage learning: widen the action gap by alpha * (V(s) - Q(s, a)) of the target net.
        here = target(batch.obs, batch.dfa_state)
        if prior_here is not None and prior_here.ndim == 2:
            here = here + prior_here
        gap = here[rows, here.argmax(1)] - here[rows, batch.action]
        value = value - config.advantage_learning * gap
    if config.idle_penalty:
        # An experience that changed nothing (NOP at rest, a push against a wall) pays extra.
        still = xp.abs(batch.next_obs - batch.obs) <= config.idle_tolerance
        idle = still.all(1) & (batch.next_dfa_state == batch.dfa_state)
        value = xp.where(idle, value - config.idle_penalty, value)
    return value


def update(q_net: GatedExpertQNetwork, target_net: GatedExpertQNetwork,
           optimizer: torch.optim.Optimizer, batch: Batch, config: DQNConfig,
           bounds: tuple[torch.Tensor, torch.Tensor] | None = None,
           prior: tuple[torch.Tensor, torch.Tensor] | None = None,
           ceiling: torch.Tensor | None = None) -> UpdateInfo:
    """One gradient step on ``batch`` (the target network is updated separately).
    ``prior``: the value prior ``[B]`` of the batch's states and next states
    (crm_agent.map_prior), or ``[B, n_actions]`` each (crm_agent.action_prior); the network
    then learns ``Q - prior``. ``ceiling``: ``[B]``, the most the next states' values can be
    (crm_agent.value_ceiling)."""
    here, after = prior if prior is not None else (None, None)
    target = td_target(q_net, target_net, batch, config, bounds, after, here, ceiling)
    q_taken = q_net(batch.obs, batch.dfa_state).gather(1, batch.action[:, None]).squeeze(1)
    if here is not None:
        q_taken = q_taken + (here.gather(1, batch.action[:, None]).squeeze(1)
                             if here.ndim == 2 else here)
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
