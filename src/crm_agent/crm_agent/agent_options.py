"""The options of ``agent_node``: each defined once, declared as its ROS parameters (no ROS here).

The node declares every field of :class:`AgentOptions` and of
:class:`crm_agent.dqn.DQNConfig` as a parameter (:func:`crm_agent.options.parameter_table`) and
reads them back with :meth:`AgentOptions.from_parameters`, which checks types and ranges and
raises :class:`ConfigError` naming the parameter. The dynamics constants default to the
contract's (:data:`sapientino_contract.dynamics.DEFAULT_DYNAMICS`), or to the checkpoint's when
one is given (:func:`dynamics_defaults`): a policy trained with other dynamics drives with them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from crm_agent.options import RunOptions
from sapientino_contract.dynamics import DEFAULT_DYNAMICS, Dynamics

MODES = ('train', 'eval')
#: What follows a real-time episode's end (``episode_reset``): the robot's ``reset`` service,
#: zero Twists until an operator resumes (``hold``), or the next episode from where the robot
#: stands (``continue``); ``auto`` = ``service`` when the robot offers one, else ``continue``.
EPISODE_RESETS = ('auto', 'service', 'hold', 'continue')
#: Fields whose default is the checkpoint's dynamics (when a checkpoint is given).
DYNAMICS_FIELDS = ('v_max', 'turn_deg', 'accel', 'dt')


class ConfigError(ValueError):
    """A parameter that stops start-up; the message names it."""


@dataclass
class AgentOptions(RunOptions):
    """What ``agent_node`` runs (the DQN itself is in DQNConfig; seed, crm and
    max_episode_steps are :class:`crm_agent.options.RunOptions`')."""

    mode: str = 'train'
    """train (learning; lockstep or real time) or eval (greedy, from a checkpoint)"""
    episodes: int = 150
    """training episodes (eval mode: greedy episodes)"""
    robots: list[str] = field(default_factory=lambda: [''])
    """robot namespaces; [''] = this node's own namespace"""
    run_dir: str = ''
    """output folder: checkpoints/, episodes.csv, summary.json, ..."""
    checkpoint: str = ''
    """checkpoint to resume training from or to evaluate"""
    resume: bool = False
    """with checkpoint: continue that run (its episode schedule; run_dir keeps the history up
    to the checkpoint) instead of training `episodes` more from its weights"""
    eval_every: int = 10
    """greedy evaluation episodes after every this many training episodes"""
    eval_episodes: int = 1
    """greedy episodes per evaluation"""
    checkpoint_every: int = 50
    """save checkpoints/last.pt every this many training episodes"""
    save_buffer: bool = True
    """store the replay buffer in checkpoints (exact resume)"""
    lockstep: bool = True
    """one cmd_vel per simulator step (false: drive on a timer)"""
    control_period: float = 0.1
    """real-time mode: seconds between commands"""
    odom_timeout: float = 0.5
    """real-time mode: odometry older than this (s) -> zero Twist"""
    odom_predict: bool = True
    """real-time mode: a tick with no newer odometry than the last one acted on acts on the
    pose the last command predicts (the contract's dynamics; odometry slower than the control
    rate), not on the old pose again"""
    step_timeout: float = 10.0
    """lockstep: restart an episode stuck this long (s)"""
    map_width: int = 0
    """map width in cells (0 = from the map topic or the checkpoint)"""
    map_height: int = 0
    """map height in cells (0 = from the map topic or the checkpoint)"""
    v_max: float = DEFAULT_DYNAMICS.v_max
    """top robot speed, m/s (feature scale; default: the checkpoint's)"""
    turn_deg: float = DEFAULT_DYNAMICS.turn_deg
    """heading change of LEFT/RIGHT, degrees (default: the checkpoint's)"""
    accel: float = DEFAULT_DYNAMICS.accel
    """speed change of FORWARD/BACKWARD, m/s (default: the checkpoint's)"""
    dt: float = DEFAULT_DYNAMICS.dt
    """simulator step, s (default: the checkpoint's)"""
    record_transitions: bool = False
    """write every real transition to run_dir/transitions.csv"""
    realtime_lookahead: bool = False
    """real-time mode: greedy actions look ahead too (off: a robot moving between decisions is
    not the discrete-step model the lookahead steps through; plain greedy)"""
    torch_threads: int = 1
    """torch CPU threads (1: small networks gain nothing from more)"""
    episode_reset: str = 'auto'
    """real-time mode, after an episode: service (the robot's reset), hold (zero Twist until
    the agent's resume service is called), continue (from where it stands); auto: service if
    the robot offers one, else continue"""
    q_values: bool = True
    """publish ns/agent/q_values: the Q-values of each state acted in and the action
    (computed only while the topic has a subscriber, e.g. the viewer)"""
    wait_for_recorder: str = ''
    """a recorder's node name (e.g. recorder): before the first step, wait until that node
    subscribes to every robot's step topics, so that its bag holds the run from its first step
    (./run.sh sets it when it records); empty: no recorder to wait for"""
    learn_fraction: float = 0.5
    """real-time training: share of the control period gradient steps may use after the
    command went out (0 < f <= 1; what does not fit is done in later periods)"""

    @property
    def train(self) -> bool:
        return self.mode == 'train'

    @property
    def robot_names(self) -> list[str]:
        return [str(ns).strip('/') for ns in self.robots] or ['']

    @property
    def dynamics(self) -> Dynamics:
        return Dynamics(turn_deg=self.turn_deg, accel=self.accel, v_max=self.v_max, dt=self.dt)

    @classmethod
    def from_parameters(cls, values: dict) -> AgentOptions:
        """Options from the node's parameter values; ConfigError naming the first bad one."""
        known = {f.name for f in fields(cls)}
        p = {name: value for name, value in values.items() if name in known}
        if p['mode'] not in MODES:
            raise ConfigError(f"parameter 'mode' must be one of {', '.join(MODES)}, "
                              f"got {p['mode']!r}")
        for f in fields(cls):
            value = p[f.name]
            if f.type == 'int' and (isinstance(value, bool) or not isinstance(value, int)
                                    or value < 0):
                raise ConfigError(f'parameter {f.name!r} must be a non-negative integer, got '
                                  f'{value!r}')
            if f.type == 'float':
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                        math.isfinite(value) and value > 0):
                    raise ConfigError(f'parameter {f.name!r} must be a positive number, got '
                                      f'{value!r}')
                p[f.name] = float(value)
            if f.type == 'bool' and not isinstance(value, bool):
                raise ConfigError(f'parameter {f.name!r} must be true or false, got {value!r}')
        if not isinstance(p['robots'], (list, tuple)) or not all(
                isinstance(ns, str) for ns in p['robots']):
            raise ConfigError(f"parameter 'robots' must be a list of namespaces, got "
                              f"{p['robots']!r}")
        p['robots'] = list(p['robots'])
        if p['episode_reset'] not in EPISODE_RESETS:
            raise ConfigError(f"parameter 'episode_reset' must be one of "
                              f"{', '.join(EPISODE_RESETS)}, got {p['episode_reset']!r}")
        if p['learn_fraction'] > 1.0:
            raise ConfigError(f"parameter 'learn_fraction' must be in (0, 1], got "
                              f"{p['learn_fraction']!r}")
        if p['resume'] and not (p['checkpoint'] and p['mode'] == 'train'):
            raise ConfigError("parameter 'resume' needs mode 'train' and a 'checkpoint'")
        if p['resume'] and not p['lockstep']:
            raise ConfigError("parameter 'resume' continues a lockstep run's schedule; "
                              "real-time training continues from 'checkpoint' without it")
        if p['episodes'] < 1 or p['max_episode_steps'] < 1:
            raise ConfigError("parameters 'episodes' and 'max_episode_steps' must be >= 1")
        options = cls(**p)
        names = options.robot_names
        if len(set(names)) != len(names):
            raise ConfigError(f"parameter 'robots' lists a namespace twice: {names}")
        if not options.train and not options.checkpoint:
            raise ConfigError("mode 'eval' needs parameter 'checkpoint'")
        try:
            options.dynamics
        except ValueError as error:
            raise ConfigError(f'dynamics parameters: {error}') from None
        return options


def dynamics_defaults(dynamics: Dynamics) -> dict[str, float]:
    """Parameter defaults of the dynamics fields from ``dynamics`` (a checkpoint's)."""
    return {name: getattr(dynamics, name) for name in DYNAMICS_FIELDS}
