"""The learner shared by ``agent_node`` and the headless trainer (no ROS here).

It owns the online, target and policy networks, the optimiser, the replay buffer, the
exploration and sampling random generator and the counters, and decides when to train: every
``train_every`` environment steps (all robots together) it runs ``gradient_steps`` updates
once ``learning_starts`` environment steps have been seen. Callers hand it observations for B
robots at once and the experiences CRM made of their steps.

Greedy actions come from the *policy network*, a Polyak average of the online weights
(``config.policy_tau`` per gradient step; weight averaging as in Nikishin et al. 2018, "Improving
Stability in Deep Reinforcement Learning with Weight Averaging"). The online network's greedy
policy changes with every gradient step, so one evaluation can catch it on a bad step; the
average acts like the online network of the last ~1/policy_tau updates. Exploration
(epsilon-greedy training actions) and the TD targets still use the online and target networks.
With ``policy_tau = 1`` the policy network is the online network itself.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import torch

from crm_agent.blas_threads import set_blas_threads
from crm_agent.dqn import (DQNConfig, UpdateInfo, epsilon_at, learning_rate_at, update,
                           update_target)
from crm_agent.dqn_numpy import NumpyDQN
from crm_agent.network import GatedExpertQNetwork, flatten_parameters, numpy_forward
from crm_agent.prior_cache import PriorCache
from crm_agent.replay_buffer import ReplayBuffer, Transitions
from crm_agent.return_bounds import ReturnBounds
from crm_agent.torch_start import skip_dynamo_import


class Learner:
    """Gated-expert DQN agent for ``n_dfa_states`` DFA states and ``n_actions`` actions."""

    def __init__(self, obs_dim: int, n_dfa_states: int, config: DQNConfig, seed: int = 0,
                 n_actions: int = 5, device: str | torch.device = 'cpu') -> None:
        config.validate()
        self.config = config
        self.seed = int(seed)
        self.device = torch.device(device)
        # One seeding block: torch for the initial weights, numpy for exploration and sampling.
        torch.manual_seed(self.seed)
        self.rng = np.random.default_rng(self.seed)
        self.q_net = GatedExpertQNetwork(obs_dim, n_dfa_states, n_actions, config.hidden).to(
            self.device)
        self.target_net = copy.deepcopy(self.q_net)
        self.target_net.requires_grad_(False)
        if config.policy_tau < 1.0:
            self.policy_net = copy.deepcopy(self.q_net)
            self.policy_net.requires_grad_(False)
        else:
            self.policy_net = self.q_net
        # fused: one kernel for all parameters (several times faster on CPU for small nets).
        skip_dynamo_import()    # 2.5 s of start-up otherwise (crm_agent.torch_start)
        self.optimizer = torch.optim.Adam(self.q_net.parameters(), lr=config.learning_rate,
                                          fused=True)
        self.buffer = ReplayBuffer(config.buffer_size, obs_dim, self.device)
        # On CPU the numpy implementation of the same update is several times faster (torch's
        # per-operation overhead dominates this small network); it shares the parameters and
        # Adam's moments with the torch objects above, so checkpoints are unchanged.
        self.fast = (NumpyDQN(self.q_net, self.target_net, self.optimizer, config)
                     if self.device.type == 'cpu' else None)
        if self.fast is not None:
            set_blas_threads(torch.get_num_threads())
        self._policy_flat: np.ndarray | None = None
        self._policy_views: dict[str, np.ndarray] | None = None
        if self.fast is not None and self.policy_net is not self.q_net:
            self._policy_flat, self._policy_views = flatten_parameters(self.policy_net)
        self.env_steps = 0   # real environment steps, all robots together
        self.updates = 0     # gradient steps done
        self.episodes = 0    # finished training episodes (counted by the caller)
        self.last_update: UpdateInfo | None = None
        self.return_bounds: ReturnBounds | None = None
        #: ``crm_agent.lookahead.Lookahead`` that greedy actions use when ``config.lookahead``
        #: > 0 (set by the trainer or :func:`crm_agent.checkpoint.load_checkpoint`; a learner
        #: without one acts plainly greedy).
        self.lookahead = None
        #: crm_agent.shield.Shield (attached with the lookahead, ``config.shield``), or None
        self.shield = None
        #: crm_agent.map_prior.MapPrior added to every Q-value (``config.map_prior`` > 0;
        #: attached with the lookahead), or None
        self.prior = None
        #: crm_agent.value_ceiling.ValueCeiling every target clips its bootstrapped value to
        #: (``config.value_ceiling``; attached with the lookahead), or None
        self.ceiling = None
        #: the map's Extent (attached with the lookahead): greedy rollouts' loop breaker keys
        #: poses by it (crm_agent.loop_breaker)
        self.extent = None
        self._prior_cache: PriorCache | None = None
        self._bounds_t: tuple[torch.Tensor, torch.Tensor] | None = None

    def set_return_bounds(self, bounds: ReturnBounds | None) -> None:
        """Bounds of any return per DFA state (:func:`crm_agent.return_bounds.return_bounds`
        of the task); with ``config.bound_bootstrap`` every target clips its bootstrapped
        value to them. ``None`` = no bounds. Not stored in checkpoints: they follow from the
        task description, which is (``load_checkpoint`` sets them again)."""
        if bounds is not None:
            low, high = (np.asarray(b, dtype=np.float32) for b in bounds)
            if low.shape != (self.n_dfa_states,) or high.shape != low.shape:
                raise ValueError(f'return bounds need {self.n_dfa_states} entries each, got '
                                 f'{low.shape} and {high.shape}')
            if np.any(low > high):
                raise ValueError('return bounds: a low bound is above its high bound')
            bounds = ReturnBounds(low, high)
            self._bounds_t = (torch.from_numpy(low).to(self.device),
                              torch.from_numpy(high).to(self.device))
        else:
            self._bounds_t = None
        self.return_bounds = bounds
        if self.fast is not None:
            self.fast.bounds = None if bounds is None else (bounds.low, bounds.high)

    @property
    def n_actions(self) -> int:
        return self.q_net.n_actions

    @property
    def n_dfa_states(self) -> int:
        return self.q_net.n_dfa_states

    @property
    def epsilon(self) -> float:
        return epsilon_at(self.config, self.env_steps)

    def q_values(self, obs: np.ndarray, dfa_state: np.ndarray) -> np.ndarray:
        """Q-values [B, n_actions] (no gradient), the :attr:`prior` included."""
        if self.fast is not None:
            values = self.fast.q_values(np.asarray(obs, dtype=np.float32),
                                        np.asarray(dfa_state, dtype=np.int64))
        else:
            values = self._torch_values(self.q_net, obs, dfa_state)
        return self._with_prior(values, obs, dfa_state)

    def _with_prior(self, values: np.ndarray, obs, dfa_state) -> np.ndarray:
        if self.prior is None:
            return values
        prior = self.prior.values(np.asarray(obs, dtype=np.float32).reshape(
            -1, self.q_net.obs_dim), dfa_state)
        # a state prior [B] is the same for every action; a prior per action is [B, A]
        return values + (prior if prior.ndim == 2 else prior[:, None])

    def policy_values(self, obs: np.ndarray, dfa_state: np.ndarray) -> np.ndarray:
        """Q-values [B, n_actions] of the policy network, the one greedy actions follow."""
        if self.policy_net is self.q_net:
            return self.q_values(obs, dfa_state)
        if self._policy_views is not None:
            values = numpy_forward(self._policy_views, np.asarray(obs, dtype=np.float32),
                                   np.asarray(dfa_state, dtype=np.int64))[0]
        else:
            values = self._torch_values(self.policy_net, obs, dfa_state)
        return self._with_prior(values, obs, dfa_state)

    def _torch_values(self, net: GatedExpertQNetwork, obs: np.ndarray,
                      dfa_state: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            obs_t = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)
            u_t = torch.as_tensor(np.asarray(dfa_state, dtype=np.int64), device=self.device)
            return net(obs_t, u_t).cpu().numpy()

    def act(self, obs: np.ndarray, dfa_state: np.ndarray, greedy: bool = False,
            allowed: np.ndarray | None = None) -> np.ndarray:
        """Actions int64 [B] for B robots: epsilon-greedy on the online network's values, or
        greedy on the policy network's (:meth:`policy_values`).

        Greedy calls do not touch the random generator, so evaluation does not change training.
        With ``config.lookahead`` > 0 and a :attr:`lookahead` attached, greedy actions come from
        it (valued by the policy network). With a :attr:`shield`, greedy actions (and with
        ``config.shield_exploration`` the training ones) are chosen among its safe actions.
        ``allowed`` (greedy only): bool ``[B, n_actions]``, restricts the greedy choice further
        (crm_agent.loop_breaker) where it leaves a safe action.
        """
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.q_net.obs_dim)
        safe = (self.safe_actions(obs, dfa_state) if greedy or self.config.shield_exploration
                else None)
        if greedy and allowed is not None:
            allowed = np.asarray(allowed, dtype=bool)
            if safe is not None:
                both = safe & allowed
                allowed = np.where(both.any(axis=1, keepdims=True), both, safe)
            safe = allowed
        if greedy:
            if self.lookahead is not None and self.config.lookahead > 0:
                return self.lookahead.actions(self.policy_values, obs, dfa_state, safe)
            return _argmax(self.policy_values(obs, dfa_state), safe)
        actions = _argmax(self.q_values(obs, dfa_state), safe)
        explore = self.rng.random(actions.shape[0]) < self.epsilon
        random_actions = self.rng.integers(0, self.n_actions, size=actions.shape[0])
        if safe is not None:
            unsafe = np.nonzero(explore & ~safe[np.arange(len(actions)), random_actions])[0]
            for i in unsafe:      # a random action among the safe ones instead
                choices = np.nonzero(safe[i])[0]
                random_actions[i] = choices[self.rng.integers(0, len(choices))]
        return np.where(explore, random_actions, actions)

    def safe_actions(self, obs: np.ndarray, dfa_state: np.ndarray) -> np.ndarray | None:
        """The :attr:`shield`'s safe actions bool ``[B, n_actions]``; None when nothing is
        restricted (no shield, or every action safe for every robot)."""
        if self.shield is None:
            return None
        safe = self.shield.safe(obs, dfa_state)
        return None if safe.all() else safe

    def observe(self, experiences: Transitions, env_steps: int) -> list[UpdateInfo]:
        """Store experiences of ``env_steps`` real steps and train when the schedule says so."""
        self.store(experiences, env_steps)
        return self.train_due()

    def store(self, experiences: Transitions, env_steps: int) -> None:
        """Store experiences of ``env_steps`` real steps; no training (real time: the caller
        runs :meth:`train_due` when the control period leaves time)."""
        self.buffer.add_batch(experiences)
        self.env_steps += int(env_steps)

    def updates_due(self) -> int:
        """Gradient steps the schedule asks for now (deterministic in env_steps)."""
        config = self.config
        if self.env_steps < config.learning_starts or len(self.buffer) == 0:
            return 0
        rounds = (self.env_steps - config.learning_starts) // config.train_every + 1
        return max(rounds * config.gradient_steps - self.updates, 0)

    def train_due(self, max_updates: int | None = None) -> list[UpdateInfo]:
        """The gradient steps the schedule asks for now (at most ``max_updates``), at the
        scheduled learning rate."""
        due = self.updates_due()
        if max_updates is not None:
            due = min(due, int(max_updates))
        if due and self.config.learning_rate_decay_steps:
            for group in self.optimizer.param_groups:
                group['lr'] = learning_rate_at(self.config, self.env_steps)
        return self.train(due)

    def train(self, n_updates: int) -> list[UpdateInfo]:
        """``n_updates`` gradient steps now (target updates on their schedule); also offline."""
        infos = []
        fast = self.fast
        buffer, batch_size = self.buffer, self.config.batch_size
        for _ in range(n_updates):
            index = buffer.sample_index(batch_size, self.rng)
            if fast is not None:
                taken = buffer.take(index)
                info = fast.update(taken, self._batch_prior(index), self._ceiling_of(taken))
            else:
                batch = buffer.batch(index)
                prior = self._batch_prior(index)
                if prior is not None:
                    prior = tuple(torch.from_numpy(p).to(self.device) for p in prior)
                ceiling = self._ceiling_of(buffer.take(index)) if self.ceiling is not None \
                    else None
                if ceiling is not None:
                    ceiling = torch.from_numpy(ceiling).to(self.device)
                info = update(self.q_net, self.target_net, self.optimizer, batch, self.config,
                              self._bounds_t, prior, ceiling)
            self.updates += 1
            self._average_policy()
            if self.updates % self.config.target_update_every == 0:
                if fast is not None:
                    fast.update_target(self.config.tau)
                else:
                    update_target(self.q_net, self.target_net, self.config.tau)
            infos.append(info)
        if infos:
            self.last_update = infos[-1]
        return infos

    def _ceiling_of(self, batch: Transitions) -> np.ndarray | None:
        """The :attr:`ceiling` of the batch's next states ``[B]``, or None without one."""
        if self.ceiling is None:
            return None
        return self.ceiling.values(batch.next_obs, batch.next_dfa_state)

    def _batch_prior(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The :attr:`prior` of the states and next states in the buffer's slots ``index``, or
        None without one; computed once per stored experience
        (:class:`crm_agent.prior_cache.PriorCache`)."""
        if self.prior is None:
            return None
        if self._prior_cache is None:
            self._prior_cache = PriorCache(self.buffer.capacity)
        return self._prior_cache.values(self.prior, self.buffer, index)

    def _average_policy(self) -> None:
        """policy <- policy + policy_tau * (online - policy), after every gradient step."""
        if self.policy_net is self.q_net:
            return
        tau = self.config.policy_tau
        if self._policy_flat is not None:
            self.fast.average_towards_online(self._policy_flat, tau)
        else:
            with torch.no_grad():
                for policy_param, param in zip(self.policy_net.parameters(),
                                               self.q_net.parameters()):
                    policy_param.lerp_(param, tau)

    # ---- checkpoint support: tensors, plain numbers and JSON strings only (weights-only load)
    def state_dict(self, include_buffer: bool = True) -> dict:
        state = {
            'network_sizes': json.dumps(self.q_net.sizes()),
            'config': json.dumps(self.config.to_dict()),
            'seed': self.seed,
            'q_net': self.q_net.state_dict(),
            'target_net': self.target_net.state_dict(),
            'policy_net': self.policy_net.state_dict(),
            'optimizer': self.optimizer.state_dict(),
            'counters': {'env_steps': self.env_steps, 'updates': self.updates,
                         'episodes': self.episodes},
            'numpy_rng': json.dumps(self.rng.bit_generator.state),
            'torch_rng': torch.get_rng_state(),
        }
        if include_buffer:
            state['replay_buffer'] = self.buffer.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        sizes = json.loads(state['network_sizes'])
        if sizes != self.q_net.sizes():
            raise ValueError(f'checkpoint network {sizes} does not match this agent '
                             f'{self.q_net.sizes()}')
        self.q_net.load_state_dict(state['q_net'])
        self.target_net.load_state_dict(state['target_net'])
        if self.policy_net is not self.q_net:
            # A checkpoint of a learner without averaging acts with its online weights.
            self.policy_net.load_state_dict(state.get('policy_net', state['q_net']))
        self.optimizer.load_state_dict(state['optimizer'])
        if self.fast is not None:  # the load replaced the moment tensors: share them again
            self.fast.attach_optimizer_state()
        counters = state['counters']
        self.env_steps = int(counters['env_steps'])
        self.updates = int(counters['updates'])
        self.episodes = int(counters['episodes'])
        self.rng.bit_generator.state = json.loads(state['numpy_rng'])
        torch.set_rng_state(state['torch_rng'])
        if 'replay_buffer' in state:
            self.buffer.load_state_dict(state['replay_buffer'])

    @classmethod
    def from_state_dict(cls, state: dict, device: str | torch.device = 'cpu',
                        config: DQNConfig | None = None) -> Learner:
        """A learner rebuilt from a checkpoint (``config`` overrides the stored one, e.g. to
        continue with a different schedule)."""
        sizes = json.loads(state['network_sizes'])
        config = config or DQNConfig.from_stored(json.loads(state['config']))
        learner = cls(sizes['obs_dim'], sizes['n_dfa_states'], config, int(state['seed']),
                      sizes['n_actions'], device)
        learner.load_state_dict(state)
        return learner


def _argmax(values: np.ndarray, safe: np.ndarray | None) -> np.ndarray:
    """The best action per row, among the ``safe`` ones when given."""
    if safe is not None:
        values = np.where(safe, values, -np.inf)
    return values.argmax(axis=1).astype(np.int64)
