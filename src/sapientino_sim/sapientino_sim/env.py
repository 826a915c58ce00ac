"""The gymnasium environment ``Sapientino-v0`` (headless path for fast training, other RL libs).

No ROS here. ``gymnasium.make("Sapientino-v0", map_name="map2_easy")`` (or ``map_text=...``).

- Actions: ``Discrete(5)`` in the order of :class:`sapientino_contract.dynamics.Action`
  (LEFT, FORWARD, RIGHT, BACKWARD, NOP).
- Observation: ``Box(float32)`` ``[x_ros, y_ros, yaw, v]`` (m, m, rad in (-pi, pi], m/s), the
  same quantities a ROS agent reads from ``odom``.
- ``info`` on every reset and step: ``x``, ``y`` (map column and row), ``theta_deg``, ``v`` and
  ``colour_event`` (colour name or None; at reset the start cell's colour).
- Reward is always 0 and ``terminated`` always False: the robot only reports colour events; the
  temporal task, its reward and its end live in the automaton (``automaton_monitor.task``),
  which a wrapper or the agent applies to ``info["colour_event"]``. Truncation comes from
  ``max_episode_steps`` (gymnasium's TimeLimit) when given to ``make``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sapientino_contract.dynamics import (Action, DEFAULT_DYNAMICS, Dynamics, RobotState,
                                          initial_state, start_event, step, to_ros, wrap_degrees)
from sapientino_contract.maps import DEFAULT_INITIAL_CELL, GridMap, load_map, parse_map
from sapientino_contract.vector_sim import random_starts


class SapientinoEnv(gym.Env):
    """One robot on a Sapientino map; see the module docstring for spaces and info."""

    metadata = {'render_modes': ['ansi'], 'render_fps': 1}

    def __init__(self, map_name: str | None = None, map_text: str | None = None,
                 initial_cell: tuple[int, int] | None = None, initial_theta_deg: float = 90.0,
                 random_start: bool = False, render_mode: str | None = None,
                 turn_deg: float = DEFAULT_DYNAMICS.turn_deg,
                 accel: float = DEFAULT_DYNAMICS.accel, v_min: float = DEFAULT_DYNAMICS.v_min,
                 v_max: float = DEFAULT_DYNAMICS.v_max, dt: float = DEFAULT_DYNAMICS.dt,
                 grid: GridMap | None = None) -> None:
        given = [g for g in (map_name, map_text, grid) if g is not None]
        if len(given) > 1:
            raise ValueError('give one of map_name, map_text or grid')
        cell = DEFAULT_INITIAL_CELL if initial_cell is None else tuple(initial_cell)
        if grid is not None:
            self.grid = grid
        elif map_text is not None:
            self.grid = parse_map(map_text, source='<map_text>', initial_cell=cell)
        else:
            self.grid = load_map(map_name or 'map1_easy', initial_cell=cell)
        if render_mode is not None and render_mode not in self.metadata['render_modes']:
            raise ValueError(f'render_mode must be one of {self.metadata["render_modes"]}')
        if not math.isfinite(initial_theta_deg):
            raise ValueError(f'initial_theta_deg must be finite, got {initial_theta_deg}')
        self.dyn = Dynamics(turn_deg=turn_deg, accel=accel, v_min=v_min, v_max=v_max, dt=dt)
        self.initial_theta_deg = float(initial_theta_deg)
        self.random_start = bool(random_start)
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(len(Action))
        high = np.array([self.grid.cols - 1, self.grid.rows - 1, math.pi, self.dyn.v_max],
                        dtype=np.float32)
        low = np.array([0.0, 0.0, -math.pi, self.dyn.v_min], dtype=np.float32)
        self.observation_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self.state: RobotState = initial_state(self.grid, self.initial_theta_deg)

    def _observation(self) -> np.ndarray:
        x_ros, y_ros, yaw = to_ros(self.grid, self.state)
        return np.array([x_ros, y_ros, yaw, self.state.v], dtype=np.float32)

    def _info(self, colour_event: str | None) -> dict[str, Any]:
        s = self.state
        return {'x': s.x, 'y': s.y, 'theta_deg': s.theta_deg, 'v': s.v,
                'colour_event': colour_event}

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Back to the start (the initial cell, or a random free uncoloured cell and heading).

        ``options`` may override the start: ``{"cell": (col, row), "theta_deg": t}``.
        """
        super().reset(seed=seed)
        options = options or {}
        if 'cell' in options:
            col, row = options['cell']
            if self.grid.is_blocked(col, row):
                raise ValueError(f'start cell {(col, row)} is a wall or outside the grid')
            theta = float(options.get('theta_deg', self.initial_theta_deg))
            self.state = RobotState(float(col), float(row), wrap_degrees(theta), 0.0)
        elif self.random_start:
            x, y, theta = random_starts(self.grid, self.dyn, self.np_random, 1)
            self.state = RobotState(float(x[0]), float(y[0]), float(theta[0]), 0.0)
        else:
            self.state = initial_state(self.grid, self.initial_theta_deg)
        return self._observation(), self._info(start_event(self.grid, self.state))

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self.action_space.contains(action):
            raise ValueError(f'action must be an int in 0..{len(Action) - 1}, got {action!r}')
        self.state, colour_event = step(self.grid, self.dyn, self.state, int(action))
        return self._observation(), 0.0, False, False, self._info(colour_event)

    def render(self) -> str | None:
        """``ansi``: the map with the robot's cell marked by an arrow for its heading."""
        if self.render_mode != 'ansi':
            return None
        rows = [list(row) for row in self.grid.cells]
        col, row = self.state.cell
        arrows = '>^<v'
        rows[row][col] = arrows[int(((self.state.theta_deg + 45.0) % 360.0) // 90.0)]
        return ''.join('|' + ''.join(r) + '|\n' for r in rows)
