"""Offline learning: train the agent from recorded bags alone, no simulator (issue 5).

A bag recorded during a lockstep training run (``./run.sh``) holds, per robot namespace, every
``odom``, ``cmd_vel``, ``colour`` and ``dfa/step`` message and the latched ``dfa/description``
and ``map``. This module turns them back into the agent's experiences and trains on them:

1. **Episodes.** Messages are merged in source-time order (the bag's publish time: one host
   clock, so the lockstep causality ``cmd_vel`` #k -> ``odom`` #k+1 -> ``colour`` #k+1 ->
   ``dfa/step`` k+1 holds even where the recorder's receive order does not). Each ``dfa/step``
   record (episode, step k) closes one step: the ``odom`` and ``colour`` published since the
   previous record are step k's, the ``cmd_vel`` is the command of step k-1 -> k.
2. **Transitions.** Step k -> k+1 pairs ``odom`` #k, the ``cmd_vel`` sent after it, ``odom``
   #k+1 and the colour event of step k+1 (``colour`` #k+1, or, when that message is missing,
   the label implied by the ``dfa/step`` table). The discrete action is the one whose Twist
   (:func:`crm_agent.twist.action_to_twist` from the speed of ``odom`` #k) equals the recorded
   one; Twists that match no action are counted and their step is skipped.
3. **Relabelling.** The DFA is rebuilt from the recorded description
   (``Task.from_description``); the real DFA state is re-run from the initial state over the
   colour events, and the real rows must equal the recorded ``dfa/step`` rows (mismatches are
   counted and reported). CRM (:func:`crm_agent.crm.crm_from_tables`) then makes one experience
   per decision state. Episodes end at the DFA's goal or failure (terminal) or at the time
   limit / end of recording (truncation: still bootstrapped).
4. **Training.** A :class:`~crm_agent.learner.Learner` with the recorded number of DFA states
   runs ``--updates`` DQN updates (:func:`crm_agent.dqn.update`) on a replay buffer holding the
   whole dataset, then is saved in the checkpoint format of ``agent_node`` and evaluated
   greedily (:mod:`sapientino_train.evaluation`) on the recorded map.

No rclpy node here; messages are decoded with rclpy's deserializer through
:class:`sapientino_bag.bag_reader.BagReader`.

    train_offline bags/20240607_120000_map2_easy --out runs/offline_map2 --updates 20000
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import torch

from automaton_monitor.description import DescriptionError
from automaton_monitor.task import Task
from crm_agent.checkpoint import save_checkpoint
from crm_agent.crm import (CounterfactualTables, concat_transitions, crm_from_tables,
                           decision_states, tables_from_task)
from crm_agent.dqn import DQNConfig
from crm_agent.options import RunOptions, add_arguments, from_arguments
from crm_agent.learner import Learner
from crm_agent.lookahead import MapModel, attach_lookahead, walls_from_occupancy
from crm_agent.loop_breaker import rollout_policy
from crm_agent.replay_buffer import Transitions
from crm_agent.run_report import RunReport
from crm_agent.return_bounds import describe as describe_bounds, return_bounds
from crm_agent.twist import Action, TwistCommand, action_to_twist
from sapientino_bag.bag_reader import BagReader
from sapientino_bag.errors import BagError
from sapientino_contract.dfa_step import DfaStep, decode_dfa_step
from sapientino_contract.dynamics import DEFAULT_DYNAMICS, Dynamics
from sapientino_contract.features import (Extent, OBS_DIM, odometry_features_batch,
                                          yaw_from_quaternion)
from sapientino_contract.maps import (BLANK, COLOUR_LEGEND, DEFAULT_INITIAL_CELL, MapError, WALL,
                                      load_map, parse_map)
from sapientino_train.evaluation import EVAL_SEED, EvalResult, evaluate

#: Topics read from a bag, relative to a robot namespace.
STEP_TOPIC = 'dfa/step'
DESCRIPTION_TOPIC = 'dfa/description'
TOPIC_TYPES = {
    'odom': 'nav_msgs/msg/Odometry',
    'cmd_vel': 'geometry_msgs/msg/Twist',
    'colour': 'std_msgs/msg/String',
    STEP_TOPIC: 'std_msgs/msg/Float64MultiArray',
    DESCRIPTION_TOPIC: 'std_msgs/msg/String',
    'map': 'nav_msgs/msg/OccupancyGrid',
    'map_markers': 'visualization_msgs/msg/MarkerArray',
}
#: A recorded Twist equals an action's Twist within this (m/s and rad/s): the agent computes
#: them in float64 and they travel as float64, so only rounding-level differences are allowed.
TWIST_TOLERANCE = 1e-6


class OfflineError(ValueError):
    """A bag (or option) that cannot be learnt from; the message names the bag and the problem."""


# ---- 1. reading a bag ----------------------------------------------------------------------

@dataclass(frozen=True)
class OdometrySample:
    """What the agent uses of one ``odom`` message: REP-103 pose and forward speed."""

    x_ros: float   # m
    y_ros: float   # m
    yaw: float     # rad
    v: float       # m/s, twist.twist.linear.x


@dataclass
class RecordedStep:
    """Step k of a recorded episode: the monitor's record and the messages published with it."""

    record: DfaStep
    odom: OdometrySample | None = None      # odom #k (None: not in the bag)
    colour: str | None = None               # colour #k data ('' = no event; None: missing)
    command: TwistCommand | None = None     # the cmd_vel sent after odom #k (None: none)


@dataclass
class RecordedEpisode:
    """One episode of one robot, steps in order (``steps[i].record.step`` ascending)."""

    bag: str
    namespace: str
    episode: int
    steps: list[RecordedStep] = field(default_factory=list)


@dataclass
class RobotRecording:
    """Everything one robot namespace of one bag contributes."""

    bag: str
    namespace: str
    description: dict
    map_size: tuple[int, int] | None          # (width, height) in cells, from the map topic
    map_text: str | None                      # the map in the ASCII format (map + markers)
    episodes: list[RecordedEpisode]
    problems: Counter = field(default_factory=Counter)


def _odometry_sample(msg) -> OdometrySample:
    pose = msg.pose.pose
    q = pose.orientation
    return OdometrySample(float(pose.position.x), float(pose.position.y),
                          yaw_from_quaternion(q.x, q.y, q.z, q.w),
                          float(msg.twist.twist.linear.x))


def robot_namespaces(topics) -> list[str]:
    """Namespaces ('/', '/robot1/', ...) that have a ``dfa/step`` topic in the bag."""
    suffix = '/' + STEP_TOPIC
    return sorted(name[:-len(STEP_TOPIC)] for name in topics if name.endswith(suffix))


def map_text_from_messages(grid_msg, markers_msg) -> str:
    """The map in the ASCII format from the ``map`` OccupancyGrid and ``map_markers``.

    Walls are cells of occupancy >= 50 (:func:`crm_agent.lookahead.walls_from_occupancy`);
    each ADD marker (namespace = colour name) colours the cell under its position.
    """
    width, height = int(grid_msg.info.width), int(grid_msg.info.height)
    walls = walls_from_occupancy(width, height, list(grid_msg.data))
    cells = [[WALL if walls[row, col] else BLANK for col in range(width)]
             for row in range(height)]
    letters = {name: letter for letter, name in COLOUR_LEGEND.items()}
    for marker in (markers_msg.markers if markers_msg is not None else []):
        if marker.action != 0 or marker.ns not in letters:   # 0 = ADD
            continue
        col = int(round(marker.pose.position.x))
        row = height - 1 - int(round(marker.pose.position.y))
        if 0 <= col < width and 0 <= row < height:
            cells[row][col] = letters[marker.ns]
    return ''.join('|' + ''.join(line) + '|\n' for line in cells)


def read_bag(path: str | Path) -> list[RobotRecording]:
    """Every robot namespace of one bag as recorded episodes; OfflineError naming the bag."""
    bag = str(path)
    try:
        reader = BagReader(path)
    except BagError as exc:
        raise OfflineError(str(exc)) from None
    topics = reader.topics
    namespaces = robot_namespaces(topics)
    if not namespaces:
        raise OfflineError(f'{bag}: no {STEP_TOPIC} topic (was monitor_node recorded?)')
    wanted = []
    for ns in namespaces:
        for name, type_name in TOPIC_TYPES.items():
            topic = ns + name
            if topic in topics:
                if topics[topic].type != type_name:
                    raise OfflineError(f'{bag}: topic {topic} has type {topics[topic].type}, '
                                       f'expected {type_name}')
                wanted.append(topic)
    # Per namespace: (sort key, order, kind, payload); decoded once, sorted by source time.
    events: dict[str, list] = {ns: [] for ns in namespaces}
    latched: dict[str, dict] = {ns: {} for ns in namespaces}
    try:
        for order, (message, msg) in enumerate(reader.decoded(wanted)):
            ns = next(n for n in namespaces if message.topic.startswith(n)
                      and message.topic[len(n):] in TOPIC_TYPES)
            kind = message.topic[len(ns):]
            if kind in (DESCRIPTION_TOPIC, 'map', 'map_markers'):
                latched[ns].setdefault(kind, msg)   # the first one: a task does not change
                continue
            if kind == 'odom':
                payload = _odometry_sample(msg)
            elif kind == 'cmd_vel':
                payload = TwistCommand(float(msg.linear.x), float(msg.angular.z))
            elif kind == 'colour':
                payload = str(msg.data)
            else:
                payload = (int(msg.layout.data_offset), np.asarray(msg.data, dtype=np.float64))
            # Source time (one clock for all nodes of a run) keeps lockstep causality.
            key = message.publish_time or message.log_time
            events[ns].append((key, order, kind, payload))
    except BagError as exc:
        raise OfflineError(str(exc)) from None
    return [_robot_recording(bag, ns, events[ns], latched[ns]) for ns in namespaces]


def _robot_recording(bag: str, ns: str, events: list, latched: dict) -> RobotRecording:
    where = f'{bag}: {ns}'
    if DESCRIPTION_TOPIC not in latched:
        raise OfflineError(f'{where}{DESCRIPTION_TOPIC} is not in the bag (the task is unknown)')
    try:
        description = json.loads(latched[DESCRIPTION_TOPIC].data)
    except ValueError as exc:
        raise OfflineError(f'{where}{DESCRIPTION_TOPIC} is not JSON ({exc})') from None
    if not isinstance(description, dict) or not isinstance(description.get('n_states'), int):
        raise OfflineError(f'{where}{DESCRIPTION_TOPIC} has no integer n_states')
    n_states = description['n_states']
    map_size = map_text = None
    if 'map' in latched:
        info = latched['map'].info
        if abs(info.resolution - 1.0) > 1e-9:
            raise OfflineError(f'{where}map has resolution {info.resolution} m, expected 1 m '
                               'cells')
        map_size = (int(info.width), int(info.height))
        map_text = map_text_from_messages(latched['map'], latched.get('map_markers'))
    events.sort(key=lambda e: (e[0], e[1]))
    problems: Counter = Counter()
    episodes: list[RecordedEpisode] = []
    current: RecordedEpisode | None = None
    odoms: list[OdometrySample] = []
    colours: list[str] = []
    commands: list[TwistCommand] = []
    for _key, _order, kind, payload in events:
        if kind == 'odom':
            odoms.append(payload)
            continue
        if kind == 'colour':
            colours.append(payload)
            continue
        if kind == 'cmd_vel':
            commands.append(payload)
            continue
        offset, data = payload
        try:
            record = decode_dfa_step(data, n_states, offset)
        except ValueError:
            problems['malformed dfa/step records'] += 1
            odoms, colours, commands = [], [], []
            continue
        step = RecordedStep(record)
        # The messages since the previous record belong to this step (lockstep: one each).
        step.odom = odoms[0] if len(odoms) == 1 else None
        step.colour = colours[0] if len(colours) == 1 else None
        if len(odoms) > 1 or len(colours) > 1:
            problems['steps with several odom/colour messages (not lockstep?)'] += 1
        continues = (current is not None and record.episode == current.episode
                     and record.step == current.steps[-1].record.step + 1)
        if continues:
            if len(commands) == 1:
                current.steps[-1].command = commands[0]
            elif commands:
                problems['steps with several cmd_vel messages'] += 1
        else:
            if commands and current is not None:
                problems['cmd_vel messages after the last step of an episode'] += len(commands)
            if current is not None and record.episode == current.episode:
                problems['gaps in the dfa/step indices'] += 1
            current = RecordedEpisode(bag, ns, record.episode)
            episodes.append(current)
        current.steps.append(step)
        odoms, colours, commands = [], [], []
    return RobotRecording(bag, ns, description, map_size, map_text, episodes, problems)


# ---- 2. and 3. transitions, relabelled -----------------------------------------------------

def action_from_twist(command: TwistCommand, v_last: float,
                      turn_deg: float = DEFAULT_DYNAMICS.turn_deg,
                      accel: float = DEFAULT_DYNAMICS.accel,
                      dt: float = DEFAULT_DYNAMICS.dt,
                      tolerance: float = TWIST_TOLERANCE) -> int | None:
    """The discrete action whose Twist (from the last odometry speed ``v_last``, m/s) equals
    ``command``, or None: angular.z sign gives LEFT/RIGHT, linear.x against ``v_last`` gives
    FORWARD/BACKWARD/NOP, and the magnitudes must be one turn / one speed step exactly."""
    for action in Action:
        expected = action_to_twist(action, v_last, turn_deg, accel, dt)
        if (abs(command.linear_x - expected.linear_x) <= tolerance
                and abs(command.angular_z - expected.angular_z) <= tolerance):
            return int(action)
    return None


def implied_symbol(record: DfaStep, tables: CounterfactualTables) -> int | None:
    """The colour symbol whose column of the DFA tables reproduces the record's table.

    Symbols with identical columns give identical experiences, so the first one is as good as
    any; None if no symbol fits (the record belongs to another task).
    """
    table = record.table
    for symbol in range(tables.next_state.shape[1]):
        if (np.array_equal(tables.next_state[:, symbol], table[:, 0])
                and np.array_equal(tables.terminal[:, symbol], table[:, 2] > 0.5)
                and np.allclose(tables.reward[:, symbol], table[:, 1], atol=1e-5)):
            return symbol
    return None


@dataclass
class RelabelledEpisode:
    """One episode relabelled from the description: DFA state and real row of every step."""

    symbol: np.ndarray        # int64 [L+1]: colour symbol of step k (0 = no event)
    dfa_state: np.ndarray     # int64 [L+1]: u before step k
    real_rows: list           # StepResult of step k from the rebuilt task
    mismatches: int           # steps whose real row differs from the recorded dfa/step row
    missing_colour: int       # steps whose colour message was missing (label from dfa/step)


def relabel_episode(episode: RecordedEpisode, task, tables: CounterfactualTables
                    ) -> RelabelledEpisode:
    """Re-run the DFA over the episode's colour events from the initial state (step 0) or, if
    the recording starts later, from the recorded state of its first step."""
    count = len(episode.steps)
    symbol = np.zeros(count, dtype=np.int64)
    dfa_state = np.zeros(count, dtype=np.int64)
    rows, mismatches, missing = [], 0, 0
    first = episode.steps[0].record
    u = task.initial if first.step == 0 else first.dfa_state
    for k, step in enumerate(episode.steps):
        record = step.record
        event = step.colour
        if event is None:
            missing += 1
            sym = implied_symbol(record, tables)
            event = task.propositions[sym - 1] if sym else None
        row = task.step(u, event)
        recorded = (record.dfa_state, record.next_dfa_state, record.reward, record.terminal,
                    record.success)
        if (u, row.u_next, row.reward, row.terminal, row.success) != recorded:
            mismatches += 1
        symbol[k], dfa_state[k] = task.symbol_index(event), u
        rows.append(row)
        u = row.u_next
    return RelabelledEpisode(symbol, dfa_state, rows, mismatches, missing)


@dataclass
class Dataset:
    """The experiences of all bags and what went into them (counts for the report)."""

    experiences: Transitions
    description: dict
    extent: Extent
    map_text: str | None
    start_cells: Counter
    real_steps: int = 0           # real transitions used
    episodes: int = 0             # recorded episodes with at least one transition
    successes: int = 0
    failures: int = 0
    truncations: int = 0          # time limit or end of recording (not terminal)
    skipped_twists: int = 0       # cmd_vel matching no action
    incomplete_steps: int = 0     # a message of the step missing from the bag
    relabel_mismatches: int = 0   # relabelled real rows != recorded dfa/step rows
    missing_colours: int = 0      # labels taken from dfa/step because colour was missing
    problems: Counter = field(default_factory=Counter)

    def summary(self) -> dict:
        return {'real_steps': self.real_steps, 'crm_experiences': self.experiences.size,
                'episodes': self.episodes, 'successes': self.successes,
                'failures': self.failures, 'truncations': self.truncations,
                'skipped_twists': self.skipped_twists,
                'incomplete_steps': self.incomplete_steps,
                'relabel_mismatches': self.relabel_mismatches,
                'missing_colours': self.missing_colours, 'problems': dict(self.problems)}


def episode_transitions(episode: RecordedEpisode, relabelled: RelabelledEpisode, task,
                        tables: CounterfactualTables, extent: Extent, dynamics,
                        use_crm: bool = True) -> tuple[Transitions, dict]:
    """CRM experiences of one episode's usable steps, and counts: ``used``, ``skipped``
    (Twist matching no action), ``incomplete``, ``outcome`` (success, failure or truncated) and
    ``steps`` (the k of each used step k -> k+1, in order)."""
    keep, actions, skipped, incomplete = [], [], 0, 0
    outcome = 'truncated'
    for k in range(len(episode.steps) - 1):
        # Step k -> k+1 is decided in the state before step k+1 (after step k's event); once
        # that is a goal or failure the episode is over (later records are absorbing rows).
        if task.is_terminal_state[relabelled.dfa_state[k + 1]]:
            break
        step, after = episode.steps[k], episode.steps[k + 1]
        if step.odom is None or after.odom is None or step.command is None:
            incomplete += 1
            continue
        action = action_from_twist(step.command, step.odom.v, dynamics.turn_deg,
                                   dynamics.accel, dynamics.dt)
        if action is None:
            skipped += 1
            continue
        keep.append(k)
        actions.append(action)
    for k, row in enumerate(relabelled.real_rows):
        if row.terminal and not task.is_terminal_state[relabelled.dfa_state[k]]:
            outcome = 'success' if row.success else 'failure'
            break
    counts = {'used': len(keep), 'skipped': skipped, 'incomplete': incomplete,
              'outcome': outcome, 'steps': keep}
    if not keep:
        return _empty_transitions(), counts
    index = np.asarray(keep)
    before = [episode.steps[k].odom for k in keep]
    after = [episode.steps[k + 1].odom for k in keep]
    obs, next_obs = (odometry_features_batch(
        np.array([o.x_ros for o in samples]), np.array([o.y_ros for o in samples]),
        np.array([o.yaw for o in samples]), np.array([o.v for o in samples]), extent)
        for samples in (before, after))
    experiences = crm_from_tables(obs, relabelled.dfa_state[index + 1], np.asarray(actions),
                                  next_obs, relabelled.symbol[index + 1], tables, use_crm)
    return experiences, counts


def _empty_transitions() -> Transitions:
    return Transitions(np.zeros((0, OBS_DIM), np.float32), np.zeros(0, np.int64),
                       np.zeros(0, np.int64), np.zeros(0, np.float32),
                       np.zeros((0, OBS_DIM), np.float32), np.zeros(0, np.int64),
                       np.zeros(0, np.float32))


def start_cell(odom: OdometrySample, height: int) -> tuple[int, int]:
    """Map cell (column, row) of a pose: ``row = (height - 1) - y_ros`` (docs/interfaces.md)."""
    return int(round(odom.x_ros)), int((height - 1) - round(odom.y_ros))


def build_dataset(recordings: list[RobotRecording], dynamics, use_crm: bool = True,
                  extent: Extent | None = None) -> Dataset:
    """CRM experiences of every recorded episode, relabelled from the recorded description.

    Every recording must carry the same task; the feature extent comes from the recorded
    ``map`` (or ``extent`` where a bag has none). OfflineError naming the bag otherwise.
    """
    if not recordings:
        raise OfflineError('no recordings to learn from')
    first = recordings[0]
    description = first.description
    for rec in recordings[1:]:
        if rec.description != description:
            raise OfflineError(f'{rec.bag}: {rec.namespace}{DESCRIPTION_TOPIC} differs from '
                               f'the task of {first.bag} ({first.namespace}); learn one task '
                               'at a time')
    try:
        task = Task.from_description(description)
    except DescriptionError as exc:
        raise OfflineError(f'{first.bag}: {first.namespace}{DESCRIPTION_TOPIC}: {exc}') from None
    tables = tables_from_task(task)
    for rec in recordings:
        if rec.map_size is None:
            if extent is None:
                raise OfflineError(f'{rec.bag}: {rec.namespace}map is not in the bag; pass '
                                   '--map so the feature extent is known')
            continue
        size = Extent(rec.map_size[0], rec.map_size[1], dynamics.v_max)
        if extent is None:
            extent = size
        elif (size.width, size.height) != (extent.width, extent.height):
            raise OfflineError(f'{rec.bag}: {rec.namespace}map is {size.width} x {size.height} '
                               f'cells, expected {extent.width} x {extent.height}')
    parts: list[Transitions] = []
    dataset = Dataset(_empty_transitions(), description, extent,
                      next((r.map_text for r in recordings if r.map_text), None), Counter())
    for rec in recordings:
        dataset.problems.update(rec.problems)
        for episode in rec.episodes:
            relabelled = relabel_episode(episode, task, tables)
            dataset.relabel_mismatches += relabelled.mismatches
            dataset.missing_colours += relabelled.missing_colour
            experiences, counts = episode_transitions(episode, relabelled, task, tables, extent,
                                                      dynamics, use_crm)
            dataset.skipped_twists += counts['skipped']
            dataset.incomplete_steps += counts['incomplete']
            if counts['used'] == 0:
                continue
            parts.append(experiences)
            dataset.real_steps += counts['used']
            dataset.episodes += 1
            outcome = counts['outcome']
            dataset.successes += outcome == 'success'
            dataset.failures += outcome == 'failure'
            dataset.truncations += outcome == 'truncated'
            head = episode.steps[0]
            if head.record.step == 0 and head.odom is not None:
                dataset.start_cells[start_cell(head.odom, extent.height)] += 1
    if parts:
        dataset.experiences = concat_transitions(parts)
    return dataset


# ---- 4. training ----------------------------------------------------------------------------

@dataclass
class OfflineOptions(RunOptions):
    """What to learn from and how (the DQN itself is in DQNConfig; seed, crm and
    max_episode_steps -- of the evaluation episodes -- are
    :class:`crm_agent.options.RunOptions`')."""

    bags: list[str] = field(default_factory=list)
    """bag folders or .mcap files recorded by ./run.sh (same task in all)"""
    out: str = ''
    """output folder: checkpoints/last.pt (and best.pt), summary.json"""
    updates: int = 20_000
    """DQN gradient steps on the recorded experiences"""
    eval_every: int = 0
    """greedy evaluation every this many updates, keeping best.pt (0 = only at the end)"""
    eval_starts: int = 100
    """random starts of each greedy evaluation (plus the fixed start)"""
    eval_seed: int = EVAL_SEED
    """seed of the evaluation starts (the same as every online run's)"""
    map: str = ''
    """map for the evaluation (seed name or file); empty = rebuilt from the bag's map topics"""
    evaluate: bool = True
    """run the greedy evaluation on the simulator core (measurement only, not training)"""
    turn_deg: float = DEFAULT_DYNAMICS.turn_deg
    """heading change of LEFT/RIGHT of the recorded robot (degrees)"""
    accel: float = DEFAULT_DYNAMICS.accel
    """speed change of FORWARD/BACKWARD of the recorded robot (m/s per step)"""
    dt: float = DEFAULT_DYNAMICS.dt
    """step length of the recorded robot (s)"""
    v_max: float = DEFAULT_DYNAMICS.v_max
    """top speed of the recorded robot (m/s), the scale of the velocity features"""
    quiet: bool = False
    """no progress lines"""


@dataclass
class OfflineResult:
    dataset: dict
    updates: int
    wall_s: float
    evaluation: dict | None
    best: dict | None
    checkpoint: str
    best_checkpoint: str | None
    evaluations: list[dict] = field(default_factory=list)


def evaluation_map(options: OfflineOptions, dataset: Dataset, bag: str):
    """The GridMap to evaluate on: ``options.map`` or the map rebuilt from the bag, started in
    the cell every recorded episode started in (else the default start cell)."""
    cells = dataset.start_cells
    initial = next(iter(cells)) if len(cells) == 1 else DEFAULT_INITIAL_CELL
    try:
        if options.map:
            grid = load_map(options.map, initial_cell=initial if len(cells) == 1 else None)
        elif dataset.map_text:
            grid = parse_map(dataset.map_text, source=f'{bag} (map topics)', initial_cell=initial)
        else:
            return None
    except MapError as exc:
        raise OfflineError(f'evaluation map: {exc}') from None
    extent = dataset.extent
    if (grid.cols, grid.rows) != (extent.width, extent.height):
        raise OfflineError(f'--map {options.map} is {grid.cols} x {grid.rows} cells, the bags '
                           f'recorded {extent.width} x {extent.height}')
    return grid


def train_offline(options: OfflineOptions, config: DQNConfig | None = None) -> OfflineResult:
    """Read the bags, relabel, train ``options.updates`` steps, save and evaluate."""
    config = config or DQNConfig()
    if not options.bags:
        raise OfflineError('no bag given')
    if options.updates < 0:
        raise OfflineError(f'--updates must be >= 0, got {options.updates}')
    if not options.out:
        raise OfflineError('--out is required')
    try:
        dynamics = Dynamics(turn_deg=options.turn_deg, accel=options.accel, v_max=options.v_max,
                            dt=options.dt)
    except ValueError as exc:
        raise OfflineError(f'dynamics option: {exc}') from None
    say = (lambda *a: None) if options.quiet else (lambda *a: print(*a, flush=True))
    wall_start = time.monotonic()
    recordings = []
    for bag in options.bags:
        recordings += read_bag(bag)
    map_extent = None
    if options.map:
        try:
            grid = load_map(options.map)
        except MapError as exc:
            raise OfflineError(f'--map: {exc}') from None
        map_extent = Extent(grid.cols, grid.rows, dynamics.v_max)
    dataset = build_dataset(recordings, dynamics, options.crm, map_extent)
    info = dataset.summary()
    say(f'dataset: {info["real_steps"]} real steps, {info["crm_experiences"]} '
        f'{"CRM " if options.crm else ""}experiences, {info["episodes"]} episodes '
        f'({dataset.successes} success, {dataset.failures} failure, {dataset.truncations} '
        f'truncated) from {len(recordings)} robot recording(s) in {len(options.bags)} bag(s); '
        f'skipped: {dataset.skipped_twists} cmd_vel matching no action, '
        f'{dataset.incomplete_steps} incomplete steps; relabel mismatches: '
        f'{dataset.relabel_mismatches}')
    for problem, count in sorted(dataset.problems.items()):
        say(f'  note: {count} {problem}')
    if dataset.relabel_mismatches:
        say(f'  warning: {dataset.relabel_mismatches} relabelled steps differ from the '
            'recorded dfa/step rows (colour messages out of step?)')
    if dataset.real_steps == 0:
        raise OfflineError(f'{", ".join(options.bags)}: no usable transitions (a lockstep '
                           'recording of odom, cmd_vel, colour and dfa/step is needed)')
    task = Task.from_description(dataset.description)
    gamma = dataset.description.get('reward', {}).get('gamma')
    if gamma is not None and abs(float(gamma) - config.gamma) > 1e-12:
        say(f'  warning: the task shapes rewards with gamma {gamma}, the learner uses '
            f'{config.gamma} (potential shaping keeps the optimum only if they agree)')
    # The buffer holds the whole dataset: offline there is nothing newer to make room for.
    config.buffer_size = max(config.buffer_size, dataset.experiences.size)
    config.validate()
    learner = Learner(OBS_DIM, task.n_states, config, options.seed)
    learner.set_return_bounds(return_bounds(dataset.description, config.gamma))
    if config.bound_bootstrap:
        description = dataset.description
        decision = decision_states(task.n_states, description['accepting'],
                                   description['failure'])
        say(f'  {describe_bounds(learner.return_bounds, decision)}')
    learner.buffer.add_batch(dataset.experiences)
    learner.env_steps = dataset.real_steps
    learner.episodes = dataset.episodes
    # The map: what evaluations run on and what the lookahead looks through (walls from `map`,
    # colours from `map_markers`, or --map: every cell's entry read off the map).
    map_grid = evaluation_map(options, dataset, options.bags[0])
    grid = map_grid if options.evaluate else None
    if options.evaluate and grid is None:
        say('  note: no map to evaluate on (no map topics in the bag and no --map)')
    map_model = None
    learner.extent = dataset.extent      # the loop breaker's poses (crm_agent.loop_breaker)
    if map_grid is not None:
        map_model = MapModel.from_grid(map_grid, task)
        if attach_lookahead(learner, map_model, task, dataset.extent, dynamics) is not None:
            say(f'  greedy actions look {config.lookahead} steps ahead through the recorded map')
    elif config.lookahead > 0:
        say('  note: no map for the lookahead (no map topics in the bag and no --map): greedy '
            'actions are plain greedy')
    out = Path(options.out)
    checkpoints = out / 'checkpoints'
    report = RunReport(out, '', tensorboard=False, quiet=options.quiet)
    evaluations = report.evaluations
    best: dict | None = None
    best_path: Path | None = None
    metadata = {'source': 'offline_trainer', 'bags': [str(b) for b in options.bags],
                'crm': options.crm, 'seed': options.seed, 'dataset': info}

    def run_evaluation() -> dict:
        nonlocal best, best_path
        result: EvalResult = evaluate(rollout_policy(learner), grid,
                                      task, dynamics, options.eval_starts, options.eval_seed,
                                      options.max_episode_steps)
        row = {'episode': learner.episodes, 'env_steps': learner.env_steps,
               'updates': learner.updates, **result.to_dict(),
               'wall_s': round(time.monotonic() - wall_start, 3)}
        report.evaluation(row)
        if options.eval_every and (best is None or (row['success_rate'], -row['mean_length'])
                                   > (best['success_rate'], -best['mean_length'])):
            best = row
            best_path = save_checkpoint(checkpoints / 'best.pt', learner, dataset.description,
                                        dataset.extent, options.map, {**metadata,
                                                                      'evaluation': row},
                                        include_buffer=False, map_model=map_model,
                                        dynamics=dynamics)
        return row

    last_info = None
    for _ in range(options.updates):
        last_info = learner.train(1)[-1]
        if (grid is not None and options.eval_every and learner.updates % options.eval_every == 0
                and learner.updates < options.updates):
            row = run_evaluation()
            say(f'update {learner.updates:6d}/{options.updates}  td loss '
                f'{last_info.td_loss:.4f}  q {last_info.q_mean:.3f}  greedy success '
                f'{row["success_rate"]:.0%}  mean len {row["mean_length"]:.1f}')
    evaluation = run_evaluation() if grid is not None else None
    wall = time.monotonic() - wall_start
    last_path = save_checkpoint(checkpoints / 'last.pt', learner, dataset.description,
                                dataset.extent, options.map, {**metadata,
                                                              'evaluation': evaluation},
                                include_buffer=False, map_model=map_model, dynamics=dynamics)
    result = OfflineResult(info, learner.updates, round(wall, 3), evaluation, best,
                           str(last_path), str(best_path) if best_path else None, evaluations)
    summary = {'options': {f.name: getattr(options, f.name) for f in fields(options)},
               'config': config.to_dict(),
               'td_loss': last_info.td_loss if last_info else None,
               **{f.name: getattr(result, f.name) for f in fields(result)}}
    # One evaluation per --eval-every updates, all at the same episode count: no curve to draw.
    report.finish(summary, title='', curve=False)
    return result


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='train_offline',
        description='Train the gated-expert DQN from recorded bags alone (no simulator): every '
                    'recorded transition is relabelled with CRM from the recorded DFA '
                    'description; writes a checkpoint agent_node loads and evaluates it '
                    'greedily.')
    parser.add_argument('bags', nargs='+', metavar='BAG', help='bag folder or .mcap file')
    add_arguments(parser, OfflineOptions, exclude=('bags',), required=('out',))
    parser.add_argument('--threads', type=int, default=1, help='torch CPU threads (default: 1)')
    add_arguments(parser, DQNConfig, 'DQN hyperparameters')
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    options = from_arguments(OfflineOptions, args)
    try:
        result = train_offline(options, from_arguments(DQNConfig, args))
    except (OfflineError, ValueError, OSError) as exc:
        print(f'train_offline: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('train_offline: interrupted', file=sys.stderr)
        return 130
    evaluation = result.evaluation
    if evaluation is not None:
        fixed = (f'ok in {evaluation["fixed_start_length"]} steps'
                 if evaluation['fixed_start_success'] else 'fail')
        print(f'greedy evaluation: success {evaluation["success_rate"]:.1%} over '
              f'{evaluation["episodes"]} episodes (random starts '
              f'{evaluation["random_success_rate"]:.1%}, fixed start {fixed}), mean length '
              f'{evaluation["mean_length"]:.1f} steps, solved {evaluation["solved"]}')
    print(f'done: {result.updates} updates in {result.wall_s:.1f} s; checkpoint '
          f'{result.checkpoint}' + (f'; best {result.best_checkpoint}'
                                    if result.best_checkpoint else ''))
    return 0


if __name__ == '__main__':
    sys.exit(main())
