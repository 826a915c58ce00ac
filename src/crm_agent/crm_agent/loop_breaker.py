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

Exact repeats are not the only loops: at a wall or the border the clamp moves the robot a few
hundredths of a cell per step, so a robot that turns and pushes against it comes back to
*nearly* the same state over and over and wanders there until the time limit (gen08, seed 0,
its final policy: 26 of 101 evaluation starts ended so in the top-left corner, docs/
experiments.md, 2026-12-24). With an ``extent`` and a ``resolution`` (cells,
``DQNConfig.loop_resolution``) the breaker also keys each choice by the robot's *pose*: its
position to ``resolution`` cells, heading to the degree, speed to 0.01 m/s and the DFA state.
Re-entering a pose it left earlier in the episode, the robot does not take an action it took
on an earlier entry (until every action was taken on entering it); steps that stay in the pose
(driving straight through it, which in real time takes several ticks) are free.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence

import numpy as np

from sapientino_contract.features import pose_from_features


class LoopBreaker:
    """Per robot (any hashable key), the actions taken from each state since its last
    :meth:`reset`; with ``extent`` and ``resolution`` > 0 also on each entry into a pose."""

    def __init__(self, n_actions: int = 5, extent=None, resolution: float = 0.0) -> None:
        self.n_actions = int(n_actions)
        self.extent = extent
        self.resolution = float(resolution) if extent is not None else 0.0
        self._tried: dict[Hashable, dict[bytes, np.ndarray]] = {}
        self._entered: dict[Hashable, dict[bytes, np.ndarray]] = {}
        self._pose: dict[Hashable, bytes] = {}   # each robot's pose at its last choice
        self.broken = 0       # choices the restriction changed (diagnostics, reports)

    def reset(self, robot: Hashable) -> None:
        """A new episode of ``robot``: nothing tried yet."""
        self._tried.pop(robot, None)
        self._entered.pop(robot, None)
        self._pose.pop(robot, None)

    @staticmethod
    def _key(obs: np.ndarray, dfa_state: int) -> bytes:
        return np.asarray(obs, dtype=np.float32).tobytes() + int(dfa_state).to_bytes(4, 'little')

    def _pose_keys(self, obs: np.ndarray, u: np.ndarray) -> list[bytes] | None:
        """Each row's pose: (column, row) // resolution, heading (deg), speed (cm/s), DFA
        state; None without a resolution."""
        if self.resolution <= 0.0:
            return None
        x, y, theta, v = pose_from_features(obs, self.extent)
        pose = np.stack([np.floor(x / self.resolution), np.floor(y / self.resolution),
                         np.round(theta) % 360, np.round(v * 100), u], axis=1)
        return [row.tobytes() for row in pose.astype(np.int64)]

    def _keys(self, robots: Sequence[Hashable], obs: np.ndarray, dfa_state: np.ndarray
              ) -> tuple[list[bytes], list[bytes] | None]:
        """Each robot's exact-state key and pose key (None without a resolution)."""
        obs = np.asarray(obs, dtype=np.float32).reshape(len(robots), -1)
        u = np.asarray(dfa_state).reshape(-1)
        return [self._key(obs[i], u[i]) for i in range(len(robots))], self._pose_keys(obs, u)

    def allowed(self, robots: Sequence[Hashable], obs: np.ndarray, dfa_state: np.ndarray
                ) -> np.ndarray | None:
        """bool ``[B, n_actions]``: the actions not yet taken from each robot's state (all,
        for a state not met before or one every action was taken from), and among them those
        not taken on an earlier entry into the pose it has just re-entered (where that leaves
        any); None when no robot is restricted."""
        return self._allowed(robots, *self._keys(robots, obs, dfa_state))

    def _allowed(self, robots: Sequence[Hashable], keys: list[bytes],
                 poses: list[bytes] | None) -> np.ndarray | None:
        out = None
        for i, robot in enumerate(robots):
            mask = None
            tried = self._tried.get(robot, {}).get(keys[i])
            if tried is not None and not tried.all():
                mask = ~tried
            if poses is not None and poses[i] != self._pose.get(robot):
                entered = self._entered.get(robot, {}).get(poses[i])
                if entered is not None and not entered.all():
                    narrower = ~entered if mask is None else mask & ~entered
                    if narrower.any():
                        mask = narrower
            if mask is None:
                continue
            if out is None:
                out = np.ones((len(robots), self.n_actions), dtype=bool)
            out[i] = mask
        return out

    @staticmethod
    def _take(states: dict[bytes, np.ndarray], key: bytes, action: int, n: int) -> None:
        taken = states.get(key)
        if taken is None or taken.all():
            taken = states[key] = np.zeros(n, dtype=bool)
        taken[action] = True

    def record(self, robots: Sequence[Hashable], obs: np.ndarray, dfa_state: np.ndarray,
               actions: np.ndarray) -> None:
        """The actions the robots took from these states."""
        self._record(robots, *self._keys(robots, obs, dfa_state), actions)

    def _record(self, robots: Sequence[Hashable], keys: list[bytes], poses: list[bytes] | None,
                actions: np.ndarray) -> None:
        for i, robot in enumerate(robots):
            action = int(actions[i])
            self._take(self._tried.setdefault(robot, {}), keys[i], action, self.n_actions)
            if poses is not None and poses[i] != self._pose.get(robot):
                self._take(self._entered.setdefault(robot, {}), poses[i], action,
                           self.n_actions)
                self._pose[robot] = poses[i]

    def act(self, choose, robots: Sequence[Hashable], obs: np.ndarray,
            dfa_state: np.ndarray) -> np.ndarray:
        """``choose(obs, u, allowed)`` -> actions (e.g. ``Learner.act(..., greedy=True,
        allowed=...)``), restricted to the actions not yet taken; records what was taken.
        The robots' keys are computed once for both."""
        keys = self._keys(robots, obs, dfa_state)
        allowed = self._allowed(robots, *keys)
        actions = np.asarray(choose(obs, dfa_state, allowed), dtype=np.int64)
        if allowed is not None:
            self.broken += int(np.count_nonzero(allowed.sum(1) < self.n_actions))
        self._record(robots, *keys, actions)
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
    with a loop breaker of its own when ``learner.config.break_loops`` (by pose too when the
    learner knows its map's extent, ``learner.extent``, and ``config.loop_resolution`` > 0)."""
    breaker = for_learner(learner, getattr(learner, 'extent', None))

    def policy(obs: np.ndarray, dfa_state: np.ndarray) -> np.ndarray:
        return greedy_actions(learner, breaker, range(len(dfa_state)), obs, dfa_state)
    policy.breaker = breaker
    return policy


def for_learner(learner, extent=None) -> LoopBreaker | None:
    """The loop breaker ``learner.config`` asks for (None with ``break_loops`` off)."""
    config = learner.config
    if not getattr(config, 'break_loops', False):
        return None
    return LoopBreaker(learner.n_actions, extent, getattr(config, 'loop_resolution', 0.0))
