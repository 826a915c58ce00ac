"""The simulated robot behind ``sim_node``: configuration, episodes, sim time, Twist checks.

No ROS here: ``sim_node`` only converts messages and parameters to and from these calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from sapientino_contract.dynamics import (DEFAULT_DYNAMICS, DEG2RAD, Dynamics, RobotState,
                                          command_from_twist, round_turn, start_event,
                                          step_command, wrap_degrees)
from sapientino_contract.maps import GridMap, MapError, load_map
from sapientino_contract.vector_sim import random_start_speed, random_starts

MODES = ('lockstep', 'realtime')
#: Largest |linear.x| (m/s) passed on; anything larger is clipped to v_max by the dynamics
#: anyway, the bound only keeps the 1e-12 rounding away from float overflow.
MAX_ABS_LINEAR = 1.0e3


class ConfigError(ValueError):
    """An invalid sim_node parameter; ``parameter`` names it."""

    def __init__(self, parameter: str, problem: str) -> None:
        super().__init__(f"invalid parameter '{parameter}': {problem}")
        self.parameter = parameter


@dataclass(frozen=True)
class SimConfig:
    """Everything ``sim_node`` is parameterised with (the ROS parameter names)."""

    map: str = 'map1_easy'
    """Seed map name or path of a map file."""
    initial_cell: tuple[int, int] = (2, 2)
    """Start cell (column, row)."""
    initial_theta_deg: float = 90.0
    """Start heading, degrees (90 = towards row 0)."""
    random_start: bool = False
    """Start on a uniform free, uncoloured cell with a heading multiple of turn_deg."""
    random_start_speed: float = 0.0
    """With random_start: the share of episodes that start moving, at a speed drawn uniformly
    from those FORWARD reaches (0 = always at rest)."""
    seed: int = 0
    """Seed of the random starts."""
    turn_deg: float = DEFAULT_DYNAMICS.turn_deg
    accel: float = DEFAULT_DYNAMICS.accel
    v_min: float = DEFAULT_DYNAMICS.v_min
    v_max: float = DEFAULT_DYNAMICS.v_max
    dt: float = DEFAULT_DYNAMICS.dt
    mode: str = 'lockstep'
    """``lockstep`` (one step per cmd_vel) or ``realtime`` (a step every 1/rate s)."""
    rate: float = 10.0
    """Steps per wall-clock second in realtime mode, Hz."""

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def with_values(self, values: dict) -> 'SimConfig':
        """A copy with ``values`` (parameter name -> value) applied and checked."""
        unknown = set(values) - set(self.names())
        if unknown:
            name = sorted(unknown)[0]
            raise ConfigError(name, 'unknown parameter')
        config = replace(self, **values)
        config.build()
        return config

    def build(self) -> tuple[GridMap, Dynamics]:
        """Check every parameter; return the map and dynamics. Raises ConfigError."""
        for name in ('initial_theta_deg', 'turn_deg', 'accel', 'v_min', 'v_max', 'dt', 'rate'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(name, f'must be a number, got {value!r}')
            if not math.isfinite(value):
                raise ConfigError(name, f'must be finite, got {value!r}')
        if not isinstance(self.random_start, bool):
            raise ConfigError('random_start', f'must be true or false, got {self.random_start!r}')
        share = self.random_start_speed
        if isinstance(share, bool) or not isinstance(share, (int, float)) or \
                not 0.0 <= share <= 1.0:
            raise ConfigError('random_start_speed', f'must be a share in [0, 1], got {share!r}')
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError('seed', f'must be an integer >= 0, got {self.seed!r}')
        if self.mode not in MODES:
            raise ConfigError('mode', f'must be one of {", ".join(MODES)}, got {self.mode!r}')
        if not 0.0 < self.rate <= 10000.0:
            raise ConfigError('rate', f'must be in (0, 10000] Hz, got {self.rate!r}')
        cell = tuple(self.initial_cell)
        if len(cell) != 2 or any(isinstance(c, bool) or not isinstance(c, int) for c in cell):
            raise ConfigError('initial_cell',
                              f'must be two integers [column, row], got {self.initial_cell!r}')
        try:
            dyn = Dynamics(turn_deg=self.turn_deg, accel=self.accel, v_min=self.v_min,
                           v_max=self.v_max, dt=self.dt)
        except ValueError as err:
            raise ConfigError(str(err).split()[0], str(err)) from None
        if not isinstance(self.map, str) or not self.map:
            raise ConfigError('map', f'must be a seed map name or a file path, got {self.map!r}')
        try:
            grid = load_map(self.map, initial_cell=cell)
        except MapError as err:
            name = 'initial_cell' if 'start cell' in str(err) else 'map'
            raise ConfigError(name, str(err)) from None
        if self.random_start:
            try:
                random_starts(grid, dyn, np.random.default_rng(0), 1)
            except ValueError as err:
                raise ConfigError('random_start', str(err)) from None
        return grid, dyn


@dataclass(frozen=True)
class TwistCommand:
    """A Twist turned into a model command; ``problem`` says what was rejected or clamped."""

    dtheta_deg: float
    v_cmd: float
    problem: str | None = None


def twist_command(dyn: Dynamics, state: RobotState, linear_x: float,
                  angular_z: float) -> TwistCommand:
    """Twist (m/s, rad/s) -> model command, per docs/interfaces.md.

    Non-finite values are rejected: the step runs as NOP (heading and speed kept). Finite but
    absurd values are clamped: ``|angular_z * dt|`` to one full turn, ``|linear_x|`` to
    :data:`MAX_ABS_LINEAR` (above v_max either way).
    """
    if not (math.isfinite(linear_x) and math.isfinite(angular_z)):
        return TwistCommand(0.0, state.v, f'non-finite cmd_vel (linear.x={linear_x}, '
                                          f'angular.z={angular_z}) rejected: step as NOP')
    problem = None
    max_rate = 2.0 * math.pi / dyn.dt
    if abs(angular_z) > max_rate:
        problem = f'angular.z={angular_z} rad/s clamped to +-{max_rate:.6g} (one turn per step)'
        angular_z = math.copysign(max_rate, angular_z)
    if abs(linear_x) > MAX_ABS_LINEAR:
        problem = f'linear.x={linear_x} m/s is absurd, clamped to +-{MAX_ABS_LINEAR:g}'
        linear_x = math.copysign(MAX_ABS_LINEAR, linear_x)
    dtheta, v_cmd = command_from_twist(dyn, linear_x, angular_z)
    return TwistCommand(dtheta, v_cmd, problem)


class Simulator:
    """One robot: state, episode counter, per-episode step index and the simulated time."""

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.grid, self.dyn = config.build()
        self.rng = np.random.default_rng(config.seed)
        self.pending: SimConfig | None = None
        self.episode = 0
        self.step_index = 0
        self.total_steps = 0
        self.resets = 0
        self.yaw_rate = 0.0
        self.state = self._start_state()

    @property
    def sim_time_ns(self) -> int:
        """Simulated time in nanoseconds: ``dt`` per step and per reset since start-up.

        A reset takes one tick too, so step 0 of an episode is stamped after the last step of
        the one before: every odometry message of a run has a newer stamp than the last.
        """
        return round((self.total_steps + self.resets) * self.dyn.dt * 1e9)

    def _start_state(self) -> RobotState:
        if self.config.random_start:
            x, y, theta = random_starts(self.grid, self.dyn, self.rng, 1)
            speed = random_start_speed(self.dyn, self.rng, self.config.random_start_speed)
            return RobotState(float(x[0]), float(y[0]), float(theta[0]), speed)
        col, row = self.grid.initial_cell
        return RobotState(float(col), float(row), wrap_degrees(self.config.initial_theta_deg), 0.0)

    def reconfigure(self, config: SimConfig) -> None:
        """Take a checked configuration into use at the next :meth:`reset`."""
        self.pending = config

    def reset(self) -> str | None:
        """Start the next episode; returns the start cell's colour (the step-0 event)."""
        if self.pending is not None:
            seed_changed = self.pending.seed != self.config.seed
            self.config, self.pending = self.pending, None
            self.grid, self.dyn = self.config.build()
            if seed_changed:
                self.rng = np.random.default_rng(self.config.seed)
        self.episode += 1
        self.resets += 1
        self.step_index = 0
        self.yaw_rate = 0.0
        self.state = self._start_state()
        return start_event(self.grid, self.state)

    def step(self, dtheta_deg: float, v_cmd: float) -> str | None:
        """One step with a model command; returns the colour event."""
        self.state, colour_event = step_command(self.grid, self.dyn, self.state, dtheta_deg,
                                                v_cmd)
        self.yaw_rate = round_turn(dtheta_deg) * DEG2RAD / self.dyn.dt
        self.step_index += 1
        self.total_steps += 1
        return colour_event
