"""The reward of one DFA transition: step cost, goal/failure reward and shaping.

No ROS here.

``reward = step_cost + goal_reward [if the step reaches acceptance]
         + failure_reward [if it reaches a failure state] + shaping term``

Shaping kinds (``RewardSettings.shaping``):

- ``'potential'`` (default): ``F = gamma * Phi(u') - Phi(u)`` (Ng, Harada and Russell 1999),
  with ``Phi(u) = shaping_scale * (d_max - d(u)) / d_max`` from the DFA graph distance ``d(u)``
  to acceptance (``d_max`` the largest finite distance), and ``Phi := 0`` for terminal states
  (goal and failure). Why ``Phi(terminal) = 0``: along any episode ``u_0 .. u_T`` ending in a
  terminal state the discounted shaping terms telescope to ``gamma^T Phi(u_T) - Phi(u_0) =
  -Phi(u_0)``, a constant of the start state, so every policy's return changes by the same
  amount and the optimal policy is unchanged; with ``Phi(terminal) != 0`` the sum would depend
  on *when* the episode ends (the episodic caveat of Ng et al.). The initial state has
  ``d = d_max`` in the seed tasks, so ``Phi(u_0) = 0`` and returns from the start are exactly the
  unshaped ones. ``Phi >= 0`` everywhere, so a step that stays in ``u`` gets
  ``(gamma - 1) Phi(u) <= 0``: standing still never pays (a negative potential would pay
  ``(1 - gamma)|Phi|`` per idle step).
- ``'none'``: no shaping term.
- ``'seed_advance'``: the seed's ad-hoc scheme, kept under an honest name: ``advance_reward``
  (seed: +500) on a step that gets closer to acceptance without reaching it, the goal reward
  instead on the accepting step (seed: +1000), ``step_cost`` on every step (seed: -1). It is not
  potential-based, so it may change the optimal policy. :meth:`RewardSettings.seed_advance`
  gives the seed's values.

Defaults and why: ``goal_reward = 1`` and ``step_cost = -0.01`` keep returns O(1) for a DQN
(Huber loss, no reward scaling) while making every extra step cost 1 % of the goal, so shorter
paths are strictly better even where the goal's discounted value is small; ``failure_reward =
-1`` equals ``step_cost / (1 - gamma)``, the value of wandering forever, so ending an episode in
failure is never better than not ending it; ``gamma = 0.99`` (horizon ~100 steps, the scale of
the seed maps' optimal paths); ``shaping_scale = 1`` makes the shaping of one automaton advance
(about ``1 / d_max``) comparable to the goal reward.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from automaton_monitor.dfa import Dfa

SHAPING_KINDS = ('potential', 'none', 'seed_advance')


@dataclass(frozen=True)
class RewardSettings:
    """How a DFA transition is rewarded (rewards are per environment step, unitless)."""

    #: Added to every step's reward (a cost: negative).
    step_cost: float = -0.01
    #: Added on the step that reaches an accepting state.
    goal_reward: float = 1.0
    #: Added on the step that reaches a failure state (no acceptance reachable any more).
    failure_reward: float = -1.0
    #: One of :data:`SHAPING_KINDS`.
    shaping: str = 'potential'
    #: Discount factor of the potential-based term; should equal the learner's gamma.
    gamma: float = 0.99
    #: Potential of the state next to acceptance is ``shaping_scale * (d_max - 1) / d_max``.
    shaping_scale: float = 1.0
    #: ``'seed_advance'`` only: reward of a step that gets closer to acceptance.
    advance_reward: float = 500.0

    def __post_init__(self) -> None:
        if self.shaping not in SHAPING_KINDS:
            raise ValueError(f'shaping must be one of {", ".join(SHAPING_KINDS)}, '
                             f'got {self.shaping!r}')
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f'gamma must be in (0, 1], got {self.gamma}')
        if self.shaping_scale < 0.0:
            raise ValueError(f'shaping_scale must be >= 0 (a negative potential pays for '
                             f'standing still), got {self.shaping_scale}')
        for name in ('step_cost', 'goal_reward', 'failure_reward', 'gamma', 'shaping_scale',
                     'advance_reward'):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f'{name} must be finite, got {getattr(self, name)}')

    @classmethod
    def seed_advance(cls, gamma: float = 0.99) -> RewardSettings:
        """The seed's scheme: -1 per step, +500 per automaton advance, +1000 at the goal."""
        return cls(step_cost=-1.0, goal_reward=1000.0, failure_reward=0.0,
                   shaping='seed_advance', gamma=gamma, advance_reward=500.0)

    def to_dict(self) -> dict:
        return asdict(self)


def potentials(dfa: Dfa, settings: RewardSettings) -> np.ndarray:
    """``Phi(u)`` per state (float64, >= 0); zero for terminal states and unless 'potential'."""
    phi = np.zeros(dfa.n_states, dtype=np.float64)
    if settings.shaping != 'potential':
        return phi
    distance = dfa.distance_to_accept()
    d_max = max((d for d in distance if d is not None), default=0)
    if d_max == 0:
        return phi
    for u, d in enumerate(distance):
        if d is not None and not dfa.is_terminal(u):
            phi[u] = settings.shaping_scale * (d_max - d) / d_max
    return phi


def transition_reward(dfa: Dfa, settings: RewardSettings, phi: np.ndarray,
                      distance: list[int | None], u: int, u_next: int) -> float:
    """The reward of the transition ``u -> u_next`` from a non-terminal ``u``."""
    success = u_next in dfa.accepting
    failed = u_next in dfa.failure
    reward = settings.step_cost
    if success:
        reward += settings.goal_reward
    if failed:
        reward += settings.failure_reward
    if settings.shaping == 'potential':
        reward += settings.gamma * phi[u_next] - phi[u]
    elif settings.shaping == 'seed_advance' and not success and not failed:
        if distance[u_next] is not None and distance[u] is not None \
                and distance[u_next] < distance[u]:
            reward += settings.advance_reward
    return float(reward)
