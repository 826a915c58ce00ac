"""Greedy acting that does not repeat itself: no action twice from the same state in an episode.

Why: the contract's dynamics are deterministic, and so is a greedy policy of the observation
and the DFA state. A greedy robot that comes back to a state it has already acted from this
episode and takes the same action again repeats the same steps forever -- the *dithering* of
the generated benchmark's failing episodes (at rest, LEFT at heading 270, RIGHT at 300, LEFT
at 270 ..., Q-values of the two turns a few hundredths apart: BENCHMARKS.md, "Generated
suite"), which then time out. Such a loop earns nothing; any other action from that state is
worth at least trying.

:class:`LoopBreaker` keeps, per robot and episode, the actions greedy acting took from each
exact state (the observation's float32 bytes and the DFA state). :meth:`LoopBreaker.allowed`
gives the actions not yet taken from each robot's current state, which the learner's greedy
choice (the argmax, the lookahead's trust region, within the shield's safe actions) is then
restricted to; once every action was taken from a state, all are allowed again. On a robot
whose odometry is noisy, states do not repeat exactly and nothing changes.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence

import numpy as np


class LoopBreaker:
    """Per robot (any hashable key), the actions taken from each state since its last
    :meth:`reset`."""

    def __init__(self, n_actions: int = 5) -> None:
        self.n_actions = int(n_actions)
        self._tried: dict[Hashable, dict[bytes, np.ndarray]] = {}
        self.broken = 0       # choices the restriction changed (diagnostics, reports)

    def reset(self, robot: Hashable) -> None:
        """A new episode of ``robot``: nothing tried yet."""
        self._tried.pop(robot, None)

    @staticmethod
    def _key(obs: np.ndarray, dfa_state: int) -> bytes:
        return np.asarray(obs, dtype=np.float32).tobytes() + int(dfa_state).to_bytes(4, 'little')

    def allowed(self, robots: Sequence[Hashable], obs: np.ndarray, dfa_state: np.ndarray
                ) -> np.ndarray | None:
        """bool ``[B, n_actions]``: the actions not yet taken from each robot's state (all,
        for a state not met before or one every action was taken from); None when no robot
        is back in a state it acted from."""
        obs = np.asarray(obs, dtype=np.float32).reshape(len(robots), -1)
        u = np.asarray(dfa_state).reshape(-1)
        out = None
        for i, robot in enumerate(robots):
            tried = self._tried.get(robot, {}).get(self._key(obs[i], u[i]))
            if tried is None or tried.all():
                continue
            if out is None:
                out = np.ones((len(robots), self.n_actions), dtype=bool)
            out[i] = ~tried
        return out

    def record(self, robots: Sequence[Hashable], obs: np.ndarray, dfa_state: np.ndarray,
               actions: np.ndarray) -> None:
        """The actions the robots took from these states."""
        obs = np.asarray(obs, dtype=np.float32).reshape(len(robots), -1)
        u = np.asarray(dfa_state).reshape(-1)
        for i, robot in enumerate(robots):
            states = self._tried.setdefault(robot, {})
            key = self._key(obs[i], u[i])
            tried = states.get(key)
            if tried is None or tried.all():
                tried = states[key] = np.zeros(self.n_actions, dtype=bool)
            tried[int(actions[i])] = True

    def act(self, choose, robots: Sequence[Hashable], obs: np.ndarray,
            dfa_state: np.ndarray) -> np.ndarray:
        """``choose(obs, u, allowed)`` -> actions (e.g. ``Learner.act(..., greedy=True,
        allowed=...)``), restricted to the actions not yet taken; records what was taken."""
        allowed = self.allowed(robots, obs, dfa_state)
        actions = np.asarray(choose(obs, dfa_state, allowed), dtype=np.int64)
        if allowed is not None:
            self.broken += int(np.count_nonzero(allowed.sum(1) < self.n_actions))
        self.record(robots, obs, dfa_state, actions)
        return actions


def greedy_actions(learner, breaker: LoopBreaker | None, robots: Sequence[Hashable],
                   obs: np.ndarray, dfa_state: np.ndarray) -> np.ndarray:
    """``learner``'s greedy actions (crm_agent.learner.Learner), through ``breaker`` when
    given."""
    if breaker is None:
        return learner.act(obs, dfa_state, greedy=True)
    return breaker.act(lambda o, u, allowed: learner.act(o, u, greedy=True, allowed=allowed),
                       robots, obs, dfa_state)


def rollout_policy(learner):
    """A policy ``(obs [B, 6], u [B]) -> actions [B]`` for one batch of greedy episodes, row i
    being episode i throughout (sapientino_train.evaluation): the learner's greedy actions,
    with a loop breaker of its own when ``learner.config.break_loops``."""
    breaker = LoopBreaker(learner.n_actions) if learner.config.break_loops else None

    def policy(obs: np.ndarray, dfa_state: np.ndarray) -> np.ndarray:
        return greedy_actions(learner, breaker, range(len(dfa_state)), obs, dfa_state)
    policy.breaker = breaker
    return policy
