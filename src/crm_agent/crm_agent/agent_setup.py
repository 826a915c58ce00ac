"""What ``agent_node`` decides at start-up, once the task and the map are known (no ROS here).

* the options: :func:`options_from_parameters` (the checkpoint first: the dynamics default to
  the one it was trained with), the map extent known before any map (:func:`initial_extent`);
* the task: :func:`parse_description` checks the monitor's ``dfa/description``
  (:func:`crm_agent.checkpoint.task_key` is what must agree between robots and with a
  checkpoint);
* the learner: the checkpoint's (same task) or a new one (:func:`make_learner`);
* the map model and lookahead greedy actions look through (:func:`attach_agent_lookahead`);
* everything a run needs, put together (:func:`build_agent`);
* the run's ``summary.json`` (:func:`agent_summary`).

Every function returns what the node logs; none logs itself.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Callable, NamedTuple, TextIO

import numpy as np

from automaton_monitor.task import Task
from crm_agent.agent_options import AgentOptions, ConfigError, dynamics_defaults
from crm_agent.checkpoint import (Checkpoint, CheckpointError, load_checkpoint, state_digest,
                                  task_key)
from crm_agent.crm import decision_states
from crm_agent.dqn import DQNConfig
from crm_agent.learner import Learner
from crm_agent.lockstep import TRANSITION_FIELDS, LockstepAgent, Odometry
from crm_agent.lookahead import UNSEEN, MapModel, attach_lookahead
from crm_agent.loop_breaker import for_learner as loop_breaker_for
from crm_agent.map_learning import MapLearning
from crm_agent.map_prior import map_prior_for
from crm_agent.odometry_prediction import OdometryPredictor
from crm_agent.options import parameter_table
from crm_agent.realtime import LatestOdometry, RealtimeAgent, RealtimeLearning
from crm_agent.return_bounds import describe as describe_bounds, return_bounds
from crm_agent.run_log import append_csv, drop_rows_after
from crm_agent.run_report import RunReport
from sapientino_contract.cdr_fields import odometry_fields
from sapientino_contract.features import OBS_DIM, Extent, odometry_features, yaw_from_quaternion


def options_from_parameters(declare: Callable[[dict], dict]
                            ) -> tuple[AgentOptions, DQNConfig, Checkpoint | None]:
    """The node's options, learner configuration and checkpoint (None: none given).

    ``declare(table)`` declares the parameters ``name -> (default, description)`` and returns
    their values (the node's ROS parameters). ``checkpoint`` is declared first: the dynamics
    parameters default to the checkpoint's, so a policy drives as it was trained. Raises
    :class:`ConfigError` naming the parameter.
    """
    table = parameter_table(AgentOptions)
    checkpoint_path = declare({'checkpoint': table.pop('checkpoint')})['checkpoint']
    checkpoint = None
    if checkpoint_path:
        try:
            checkpoint = load_checkpoint(checkpoint_path)
        except CheckpointError as error:
            raise ConfigError(f"parameter 'checkpoint': {error}") from None
        for name, value in dynamics_defaults(checkpoint.dynamics).items():
            table[name] = (value, table[name][1])
    values = {**declare(table), 'checkpoint': checkpoint_path}
    dqn = declare(parameter_table(DQNConfig))
    options = AgentOptions.from_parameters(values)
    try:
        config = DQNConfig.from_dict(dqn)
    except ValueError as error:
        raise ConfigError(str(error)) from None
    return options, config, checkpoint


def initial_extent(options: AgentOptions, checkpoint: Checkpoint | None) -> Extent | None:
    """The map extent before any map arrives: the parameters', else the checkpoint's."""
    if options.map_width and options.map_height:
        return Extent(options.map_width, options.map_height, options.v_max)
    return checkpoint.extent if checkpoint is not None else None


def parse_description(text: str) -> dict:
    """The DFA description JSON of ``dfa/description``; ValueError naming the problem."""
    try:
        description = json.loads(text)
        n = int(description['n_states'])
        accepting, failure = list(description['accepting']), list(description['failure'])
    except (ValueError, KeyError, TypeError) as error:
        raise ValueError(f'unusable DFA description ({error})') from None
    if n < 1 or any(not 0 <= int(u) < n for u in accepting + failure):
        raise ValueError('unusable DFA description (states outside 0..n_states-1)')
    return description


def odometry_from_message(msg, extent: Extent | None) -> Odometry:
    """What the agent uses of a ``nav_msgs/Odometry`` (read by attribute); ValueError naming
    the problem (a non-finite pose or twist, no map extent yet)."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    return _odometry(p.x, p.y, q.x, q.y, q.z, q.w, msg.twist.twist.linear.x, stamp, extent)


def odometry_from_cdr(data: bytes, extent: Extent | None) -> Odometry:
    """:func:`odometry_from_message` of the serialised message (what a raw subscription hands
    over): the fields are read at their CDR offsets (:mod:`sapientino_contract.cdr_fields`),
    no rclpy message is built. ValueError as there, or for bytes that are no Odometry."""
    stamp, (x, y, _, qx, qy, qz, qw), v = odometry_fields(data)
    return _odometry(x, y, qx, qy, qz, qw, v, stamp, extent)


def _odometry(x: float, y: float, qx: float, qy: float, qz: float, qw: float, v: float,
              stamp_ns: int, extent: Extent | None) -> Odometry:
    if not all(math.isfinite(c) for c in (x, y, qx, qy, qz, qw, v)):
        raise ValueError('non-finite pose or twist')
    if extent is None:
        raise ValueError('map extent not known yet')
    yaw = yaw_from_quaternion(qx, qy, qz, qw)
    return Odometry(odometry_features(x, y, yaw, v, extent), float(v), stamp_ns)


def gamma_warning(description: dict, gamma: float) -> str | None:
    """A warning when the monitor shapes with another gamma than the learner's."""
    shaping_gamma = description.get('reward', {}).get('gamma')
    if shaping_gamma is not None and description['reward'].get('shaping') == 'potential' and abs(
            float(shaping_gamma) - gamma) > 1e-12:
        return (f'the monitor shapes with gamma {shaping_gamma} but the learner uses gamma '
                f'{gamma}: potential shaping then changes the optimal policy')
    return None


def make_learner(options: AgentOptions, config: DQNConfig, description: dict,
                 checkpoint: Checkpoint | None) -> tuple[Learner, str | None]:
    """The checkpoint's learner (its task must be the monitor's) or a new one; and a line to
    log."""
    if checkpoint is None:
        return Learner(OBS_DIM, int(description['n_states']), config, options.seed), None
    if task_key(checkpoint.dfa_description) != task_key(description):
        raise ConfigError(
            f'checkpoint {options.checkpoint} was trained on task '
            f'{checkpoint.dfa_description.get("formula")!r} '
            f'({checkpoint.learner.n_dfa_states} DFA states); the monitor runs '
            f'{description.get("formula")!r} ({description["n_states"]} states)')
    learner = checkpoint.learner
    return learner, (f'loaded {options.checkpoint}: {learner.env_steps} env steps, '
                     f'{learner.episodes} episodes (its stored hyperparameters are used)')


def reconcile_map_model(stored: MapModel | None, map_walls: np.ndarray | None,
                        shape: tuple[int, int]
                        ) -> tuple[MapModel | None, str | None, tuple[str, str] | None]:
    """The map model of a run: the walls of the map the robot is really on (the ``map``
    topic's, ``map_walls``) win over a checkpoint's map model (``stored``); the colours the
    checkpoint learned are kept only in cells whose wall agrees. Returns the model (None: no
    walls known), where it came from, and what to log (``(level, text)`` or None)."""
    if stored is not None and stored.walls.shape != shape:
        stored = None
    if map_walls is not None and map_walls.shape != shape:
        map_walls = None
    if map_walls is None:
        return stored, None if stored is None else "the checkpoint's map model", None
    if stored is None:
        return MapModel(map_walls), "the map topic's walls", None
    differ = stored.walls != map_walls
    if not differ.any():
        return stored, "the checkpoint's map model (its walls are the map topic's)", None
    symbols = np.where(differ, UNSEEN, stored.symbols)
    cells = [f'(col {c}, row {r})' for r, c in np.argwhere(differ)[:5]]
    more = f' and {int(differ.sum()) - 5} more' if differ.sum() > 5 else ''
    kept = int(((symbols != UNSEEN) & ~differ).sum())
    return MapModel(map_walls, symbols), "the map topic's walls", (
        'warning', f"the map topic's walls differ from the checkpoint's map model in "
        f"{int(differ.sum())} cells: {', '.join(cells)}{more}; using the map topic's walls, "
        f'keeping the colours learned in {kept} cells where the walls agree')


def attach_agent_lookahead(learner: Learner, options: AgentOptions, task: Task, extent: Extent,
                           checkpoint: Checkpoint | None, map_walls: np.ndarray | None
                           ) -> tuple[MapModel | None, list[tuple[str, str]]]:
    """The map model greedy actions look ahead through (:func:`reconcile_map_model`: the
    ``map`` topic's walls win, the checkpoint's colours kept where the walls agree), attached
    to ``learner`` when its configuration and the mode ask for a lookahead (and with it the
    shield, crm_agent.shield). Returns the model and what to log, ``(level, text)`` with level
    ``info`` or ``warning``."""
    model, source, note = reconcile_map_model(
        checkpoint.map_model if checkpoint is not None else None, map_walls,
        (extent.height, extent.width))
    notes = [note] if note else []
    lookahead = learner.config.lookahead
    # the shield comes with the lookahead (crm_agent.lookahead.attach_lookahead), through the
    # model reconciled here: not the one a loaded checkpoint attached
    learner.lookahead = learner.shield = None
    # the value prior is part of the Q-values in every mode (the learner trained with it)
    learner.prior = map_prior_for(model, task, extent, learner.config.gamma,
                                  learner.config.map_prior, learner.config.prior_living_cost,
                                  learner.config.prior_actions, options.dynamics)
    from crm_agent.value_ceiling import value_ceiling_for
    learner.ceiling = (value_ceiling_for(model, task, extent, learner.config.gamma)
                       if learner.config.value_ceiling else None)
    if learner.config.map_prior > 0 and model is None:
        notes.append(('warning', f'map_prior {learner.config.map_prior} needs the walls (the '
                                 f'map topic) or a checkpoint with a map model; neither is '
                                 f'here: Q-values without the prior'))
    if lookahead <= 0:
        return model, notes
    if not options.lockstep and not options.realtime_lookahead:
        return model, notes + [(
            'info', f'real-time control: greedy actions are plain greedy, not '
            f"{lookahead} steps ahead (the robot moves between decisions, which the "
            f"lookahead's discrete steps do not model; realtime_lookahead:=true "
            f'looks ahead anyway)')]
    if model is None:
        return None, notes + [(
            'warning', f'lookahead {lookahead} needs the walls (the map topic) or a '
            f'checkpoint with a map model; neither is here: greedy actions are plain greedy')]
    attach_lookahead(learner, model, task, extent, options.dynamics)
    return model, notes + [('info', f'greedy actions look {lookahead} steps ahead through '
                                    f'{source}')]


class AgentRun(NamedTuple):
    """What :func:`build_agent` puts together for one ``agent_node`` run."""

    learner: Learner
    map_model: MapModel | None
    lockstep: LockstepAgent
    realtime: RealtimeAgent
    report: RunReport
    transition_file: TextIO | None       # run_dir/transitions.csv, open (record_transitions)
    notes: list[tuple[str, str]]         # (level, text) for the node's log, in order


def build_agent(options: AgentOptions, config: DQNConfig, description: dict, extent: Extent,
                checkpoint: Checkpoint | None, map_walls: np.ndarray | None,
                odometry: dict[str, LatestOdometry]) -> AgentRun:
    """The learner, map model, episode cores and report of a run on the monitor's task;
    ConfigError when the checkpoint does not fit the task."""
    notes: list[tuple[str, str]] = []
    learner, loaded = make_learner(options, config, description, checkpoint)
    if loaded:
        notes.append(('info', loaded))
    if checkpoint is not None and options.train and len(learner.buffer) == 0:
        notes.append(('warning', f'checkpoint {options.checkpoint} holds no replay buffer: '
                      'training goes on from an empty one and can forget what the policy '
                      'learned (fine-tuning on map3_hard: 100 % -> 55 %); save checkpoints '
                      'with their buffer (train_headless --save-buffer, the default)'))
    task = Task.from_description(description)
    map_model, map_notes = attach_agent_lookahead(learner, options, task, extent, checkpoint,
                                                  map_walls)
    notes += map_notes
    try:  # the bounds of the monitor's reward, which may differ from the checkpoint's
        bounds = return_bounds(description, learner.config.gamma)
    except ValueError as error:
        notes.append(('error', f'{error}; training without bounded bootstrapping'))
        bounds = None
    learner.set_return_bounds(bounds)
    n_states = int(description['n_states'])
    decision = decision_states(n_states, description['accepting'], description['failure'])
    # resume: the episode schedule the checkpoint stored (older checkpoints: its training
    # episodes, no evaluation pending); the run folder forgets the rows after it.
    schedule = None
    if options.resume:
        schedule = checkpoint.metadata.get('schedule') or {
            'finished_train': learner.episodes, 'finished_greedy': 0, 'pending_greedy': 0}
        if options.run_dir:
            Path(options.run_dir).mkdir(parents=True, exist_ok=True)
            drop_rows_after(options.run_dir, schedule['finished_train'],
                            schedule['finished_greedy'])
    report = RunReport(options.run_dir or None, 'agent_node')
    transition_file, transition_log = None, None
    if report.run_dir is not None and options.record_transitions:
        transition_file, writer = append_csv(report.run_dir / 'transitions.csv',
                                             TRANSITION_FIELDS)
        transition_log = writer.writerow
    lockstep = LockstepAgent(learner, decision, options.crm, options.max_episode_steps,
                             options.train, options.episodes, options.eval_every,
                             options.eval_episodes, transition_log, map_model, extent,
                             (task.next_state, task.reward))
    if schedule is not None:
        try:
            lockstep.resume(schedule)
        except ValueError as error:
            raise ConfigError(f"parameter 'checkpoint': {error}") from None
        notes.append(('info', f'resumed from {options.checkpoint}: {lockstep.finished_train} '
                              f'training episodes done, {learner.env_steps} env steps, '
                              f'{learner.updates} updates, replay buffer {len(learner.buffer)}, '
                              f'state digest {state_digest(learner)}'))
    # Real-time training composes each control tick's events through the task's step
    # function (crm_agent.realtime_learning); greedy real-time driving follows dfa/state.
    map_learning = (MapLearning(map_model, extent, (task.next_state, task.reward), decision,
                                realtime=True)
                    if map_model is not None and extent is not None else None)
    learning = RealtimeLearning(learner, task, decision, options.crm, options.eval_every,
                                options.eval_episodes, map_learning) if options.train else None
    realtime = RealtimeAgent(
        options.robot_names,
        lambda features, u, allowed=None: int(learner.act(features[None], np.array([u]),
                                                          greedy=True, allowed=allowed)[0]),
        options.episodes, options.max_episode_steps, int(description['initial']),
        description['accepting'], description['failure'], odometry, learning, options.train,
        OdometryPredictor(extent, options.dynamics,
                          None if map_model is None else map_model.walls).predict
        if options.odom_predict else None,
        loop_breaker_for(learner, extent))
    notes.append(('info', f'task {description.get("formula")!r}: {n_states} DFA states '
                          f'({len(decision)} decision states), map extent {extent.width} x '
                          f'{extent.height}; starting {options.episodes} {options.mode} '
                          f'episodes'))
    if learner.config.bound_bootstrap:
        notes.append(('info', describe_bounds(learner.return_bounds, decision)))
    return AgentRun(learner, map_model, lockstep, realtime, report, transition_file, notes)


def agent_summary(options: AgentOptions, report: RunReport, learner: Learner | None,
                  description: dict | None, episodes: int, misaligned: int, restarted: int,
                  peer_restarts: int, start_env_steps: int, interrupted: bool,
                  checkpoint_path) -> dict:
    """``summary.json`` of an ``agent_node`` run."""
    greedy = report.greedy_rows
    wall = report.elapsed
    train_success = report.train_success
    return {
        'mode': options.mode, 'interrupted': interrupted,
        'task': (description or {}).get('formula'),
        'crm': options.crm, 'robots': options.robot_names,
        'episodes': episodes,
        'success_rate': float(np.mean(train_success)) if train_success else (
            float(np.mean([r['success'] for r in greedy])) if greedy and not options.train
            else None),
        'greedy_episodes': len(greedy),
        'greedy_success_rate': float(np.mean([r['success'] for r in greedy]))
        if greedy else None,
        'mean_greedy_steps': float(np.mean([r['length'] for r in greedy])) if greedy else None,
        'env_steps': learner.env_steps if learner else 0,
        'updates': learner.updates if learner else 0,
        'replay_buffer': len(learner.buffer) if learner else 0,
        'steps_per_s': round((learner.env_steps - start_env_steps) / max(wall, 1e-9), 1)
        if learner else 0.0,
        'misaligned_steps': misaligned,
        'restarted_episodes': restarted + peer_restarts,
        'restarted_after_peer_return': peer_restarts,
        'wall_time_s': round(wall, 2),
        'checkpoint': str(checkpoint_path) if checkpoint_path else None,
    }
