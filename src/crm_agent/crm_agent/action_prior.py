"""The map prior per action: one step of the contract's dynamics, then the state prior (no ROS).

Why: :class:`crm_agent.map_prior.MapPrior` values a state, the same for all five actions, so
the network must learn every difference between actions itself: ``Q - prior`` is then an
advantage, a few hundredths between a good and a wasted step and a large negative number for
the step into a forbidden colour, and that sharp, small-gapped function is what the trained
networks got wrong on the failure-state maps (docs/experiments.md, 2026-12-24: planning on the
map model alone reached every goal within 1.00-1.35 x of the optimum where the trained policies
took up to 3.6 x). :class:`ActionPrior` gives each action its own value,

    prior(s, a) = reward[u, e] + gamma * (not terminal[u, e]) * state_prior(s', next_state[u, e])

with ``s'`` the pose one step of ``a`` reaches through the walls the agent knows (the
contract's dynamics through the model, :class:`crm_agent.model_sim.ModelSim`, as the lookahead
and the shield step) and ``e`` the event its map model expects there. Where the model is right
the network's residual has nothing left to learn but the model's errors, the step into a
forbidden colour already carries the task's penalty, and a network at zero acts as the one-step
plan.

It is a reparametrisation of the Q-values like the state prior (any fixed function of state and
action added to the network's output and to the targets it bootstraps from leaves Q-learning's
fixed point where it was, Wiewiora 2003), switched on with ``DQNConfig.prior_actions``.
"""

from __future__ import annotations

import numpy as np

from crm_agent.lookahead import NO_EVENT, snapped_pose
from crm_agent.map_prior import MapPrior
from crm_agent.model_sim import ModelSim
from sapientino_contract.dynamics import Dynamics
from sapientino_contract.features import OBS_DIM, map_state_features


class ActionPrior:
    """``values(obs, u)``: float32 ``[B, n_actions]``, the prior of each action (module
    docstring) on top of ``state_prior``; ``table()`` is the state prior's (a new object
    whenever the values change, which :class:`crm_agent.prior_cache.PriorCache` watches)."""

    def __init__(self, state_prior: MapPrior, dyn: Dynamics | None = None,
                 n_actions: int = 5) -> None:
        self.state_prior = state_prior
        self.model = state_prior.model
        self.extent = state_prior.extent
        self.dyn = dyn or Dynamics(v_max=self.extent.v_max)
        self.n_actions = int(n_actions)
        self.gamma = state_prior.gamma
        self.sim = ModelSim(self.model, self.dyn)

    # what the rest of the learner reads off a prior
    @property
    def living_cost(self) -> bool:
        return self.state_prior.living_cost

    @property
    def weight(self) -> float:
        return self.state_prior.weight

    def table(self) -> np.ndarray:
        return self.state_prior.table()

    def values(self, obs: np.ndarray, dfa_state: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, OBS_DIM)
        u = np.asarray(dfa_state, dtype=np.int64).reshape(-1)
        n, a = obs.shape[0], self.n_actions
        if n == 0:
            return np.zeros((0, a), dtype=np.float32)
        prior = self.state_prior
        x, y, theta, v = snapped_pose(obs, self.extent, self.dyn)
        sim = self.sim.start(np.repeat(x, a), np.repeat(y, a), np.repeat(theta, a),
                             np.repeat(v, a))
        codes = sim.step(np.tile(np.arange(a), n))
        symbol = np.where(codes >= 0, codes, NO_EVENT)
        eu = np.repeat(u, a)
        # the reward is the task's, not weighted: the weight scales the state prior only
        reward = prior.reward[eu, symbol]
        go_on = ~prior.terminal[eu, symbol]
        after = prior.values(map_state_features(sim.x, sim.y, sim.theta_deg, sim.v,
                                                self.extent), prior.next_state[eu, symbol])
        value = reward + self.gamma * go_on * after
        return value.reshape(n, a).astype(np.float32)
