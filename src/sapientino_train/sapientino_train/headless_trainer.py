"""Headless trainer: the fast training path (issue 7). No ROS here.

The same cores as the ROS graph -- ``sapientino_contract.vector_sim.VectorSim`` for the robots,
``automaton_monitor.task.Task`` for the DFA and reward, :class:`crm_agent.learner.Learner` for
the agent -- without DDS in between: N robots are stepped at once in numpy, CRM relabels every
step from the task's tables, and the learner trains on the same schedule as in ``agent_node``
(counted in environment steps of all robots together). Checkpoints have the same format as the
node's and load in ``agent_node`` unchanged.

Every ``eval_every`` finished training episodes it runs the greedy evaluation of
:mod:`sapientino_train.evaluation` (100 random starts + the fixed start) and keeps the best
checkpoint.

    train_headless --map map2_easy --episodes 100 --seed 0 --run-dir runs/headless_map2
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import torch

from automaton_monitor.shaping import RewardSettings
from automaton_monitor.task import Task
from crm_agent.checkpoint import CheckpointError, load_checkpoint, save_checkpoint, task_key
from crm_agent.crm import crm_from_tables, tables_from_task
from crm_agent.dqn import DQNConfig
from crm_agent.options import RunOptions, add_arguments, from_arguments
from crm_agent.learner import Learner
from crm_agent.lookahead import MapModel, attach_lookahead
from crm_agent.loop_breaker import rollout_policy
from crm_agent.return_bounds import return_bounds
from crm_agent.run_report import RunReport, episode_row
from crm_agent.twist import Action
from sapientino_contract.dynamics import Dynamics
from sapientino_contract.features import Extent, OBS_DIM, map_state_features
from sapientino_contract.maps import SEED_TASKS, load_map
from sapientino_contract.vector_sim import VectorSim, random_start_speed
from sapientino_train.evaluation import EVAL_SEED, EvalResult, evaluate


@dataclass
class TrainerOptions(RunOptions):
    """What to train on and how the run is organised (the DQN itself is in DQNConfig; seed, crm
    and max_episode_steps are :class:`crm_agent.options.RunOptions`')."""

    map: str = 'map2_easy'
    """seed map name or path to a map file"""
    task: str = ''
    """LDLf/LTLf formula or colour list; empty = the map's seed task"""
    episodes: int = 100
    """training episodes, all robots together"""
    robots: int = 8
    """robots stepped at once"""
    random_start: bool = True
    """training episodes start on random free uncoloured cells and headings"""
    random_start_speed: float = 0.0
    """share of the random-start training episodes that also start moving, at a speed drawn
    uniformly from the speeds the robot can reach (0 = every episode starts at rest, as every
    evaluation does); more of the fast approaches to the colours get tried"""
    later_starts: float = 0.0
    """share of the training episodes that start in a later DFA state (drawn uniformly among
    those the task reaches from its start without ending), as if the robot had already met the
    task's first colours: the expert of each later state then learns from episodes of its own,
    not only from the counterfactual experiences of the first expert's path (a probe:
    docs/experiments.md, 2026-12-24, "why greedy success collapses"); evaluations always start
    in the task's initial state"""
    eval_every: int = 10
    """greedy evaluation every this many finished training episodes (0 = only at the end)"""
    eval_starts: int = 100
    """random starts of each evaluation (plus the fixed start)"""
    eval_seed: int = EVAL_SEED
    """seed of the evaluation starts (the same for every run)"""
    shaping: str = 'potential'
    """reward shaping of the task: potential, none or seed_advance"""
    stop_after_solved: int = 0
    """stop after this many consecutive solved evaluations (0 = run all episodes)"""
    run_dir: str = ''
    """output folder (episodes.csv, evaluations.csv, tensorboard/, checkpoints/); empty = none"""
    checkpoint: str = ''
    """checkpoint to start from (network, optimiser, counters, buffer if stored)"""
    save_buffer: bool = True
    """store the replay buffer in checkpoints/best.pt and last.pt: fine-tuning (agent_node
    with checkpoint:=) and resuming go on from it; without it a fine-tuned policy can forget
    what it learned (BENCHMARKS.md, "Real-time training")"""
    tensorboard: bool = True
    """write TensorBoard events under run_dir/tensorboard"""
    quiet: bool = False
    """no progress lines"""


@dataclass
class TrainResult:
    """Numbers of a finished run (also written to summary.json)."""

    episodes: int
    env_steps: int
    updates: int
    wall_s: float
    sps: float
    training_success_rate: float
    evaluations: list[dict] = field(default_factory=list)
    best: dict | None = None
    first_solved_episode: int | None = None
    first_solved_env_steps: int | None = None
    solved_from_episode: int | None = None
    """earliest evaluation from which every later evaluation is solved (None if the last isn't)"""
    best_checkpoint: str | None = None
    last_checkpoint: str | None = None

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def seed_task_string(map_name: str) -> str:
    if map_name not in SEED_TASKS:
        raise ValueError(f'--task is required for map {map_name!r} (not a seed map)')
    return ','.join(SEED_TASKS[map_name])


def later_states(task: Task) -> np.ndarray:
    """The DFA states other than the initial one that ``task`` reaches from it without ending
    (int64, sorted): where ``later_starts`` episodes may begin."""
    reached, todo = {int(task.initial)}, [int(task.initial)]
    while todo:
        u = todo.pop()
        for symbol in range(task.next_state.shape[1]):
            v = int(task.next_state[u, symbol])
            if not task.terminal[u, symbol] and v not in reached:
                reached.add(v)
                todo.append(v)
    return np.array(sorted(reached - {int(task.initial)}), dtype=np.int64)


def _better(result: EvalResult, best: dict | None) -> bool:
    if best is None:
        return True
    if result.success_rate != best['success_rate']:
        return result.success_rate > best['success_rate']
    return result.mean_length < best['mean_length']


class HeadlessTrainer:
    """One training run; :meth:`run` returns a :class:`TrainResult`."""

    def __init__(self, options: TrainerOptions, config: DQNConfig) -> None:
        if options.robots < 1 or options.episodes < 1 or options.max_episode_steps < 1:
            raise ValueError('robots, episodes and max_episode_steps must be positive')
        if not 0.0 <= options.random_start_speed <= 1.0:
            raise ValueError(f'random_start_speed must lie in [0, 1], got '
                             f'{options.random_start_speed}')
        if not 0.0 <= options.later_starts <= 1.0:
            raise ValueError(f'later_starts must lie in [0, 1], got {options.later_starts}')
        self.options = options
        # A checkpoint brings its own settings (network size, buffer, schedule), not the flags'.
        loaded = load_checkpoint(options.checkpoint) if options.checkpoint else None
        if loaded is not None:
            config = loaded.learner.config
        self.config = config
        self.grid = load_map(options.map)
        self.task_string = options.task or seed_task_string(options.map)
        # The potential-based shaping keeps the optimal policy only with the learner's gamma.
        self.task = Task.from_task_string(
            self.task_string, RewardSettings(shaping=options.shaping, gamma=config.gamma))
        self.description = self.task.to_description()
        self.dyn = Dynamics()
        self.extent = Extent(self.grid.cols, self.grid.rows, self.dyn.v_max)
        self.tables = tables_from_task(self.task)
        if loaded is not None:
            if task_key(loaded.dfa_description) != task_key(self.description):
                raise ValueError(f'checkpoint {options.checkpoint} was trained on task '
                                 f'{loaded.dfa_description.get("formula")!r}, not on '
                                 f'{self.task_string!r} (another DFA)')
            self.learner = loaded.learner
            loaded_model = loaded.map_model
        else:
            self.learner = Learner(OBS_DIM, self.task.n_states, config, options.seed)
            loaded_model = None
        # What the robots learn of the map as they go (the walls are the map's): greedy actions
        # with config.lookahead > 0 look ahead through it; kept in every checkpoint.
        if loaded_model is not None and loaded_model.walls.shape == self.grid.blocked_grid.shape:
            self.map_model = loaded_model
        else:
            self.map_model = MapModel.from_grid(self.grid)
        attach_lookahead(self.learner, self.map_model, self.task, self.extent, self.dyn)
        self.learner.set_return_bounds(return_bounds(self.description, config.gamma))
        self.sim = VectorSim(self.grid, self.dyn, options.robots)
        # Colour code (-1 = none, else index into colour_names) -> task symbol (0 = no event).
        self.symbol_of_code = np.append(
            self.task.symbol_index_for_colours(self.grid.colour_names), 0)
        self.start_rng = np.random.default_rng([options.seed, 1])  # own stream for the starts
        # Start speeds from a stream of their own: the start cells and headings stay the same.
        self.speed_rng = np.random.default_rng([options.seed, 2])
        # Later DFA starts from a stream of their own too: without them nothing else changes.
        self.later_rng = np.random.default_rng([options.seed, 3])
        self.later_states = later_states(self.task)
        self.report = RunReport(options.run_dir or None, '', options.tensorboard, options.quiet)
        self.checkpoint_dir = Path(options.run_dir) / 'checkpoints' if options.run_dir else None

    # -- episodes -----------------------------------------------------------------------------

    def _start(self, robots: np.ndarray) -> None:
        """Begin new episodes on ``robots`` while the episode budget lasts; idle the rest."""
        for robot in robots:
            if self.started >= self.options.episodes:
                self.active[robot] = False
                continue
            code = self.sim.reset([robot], *self.next_start())[0]
            symbol = self.symbol_of_code[code]
            if self.task.terminal[self.task.initial, symbol]:
                raise ValueError(f'{self.grid.source}: the start cell already ends the task '
                                 f'{self.task_string!r}')
            start = self.task.initial
            if self.options.later_starts and self.later_states.size \
                    and self.later_rng.random() < self.options.later_starts:
                later = int(self.later_rng.choice(self.later_states))
                if not self.task.terminal[later, symbol]:
                    start = later
            self.u[robot] = self.task.next_state[start, symbol]
            self.length[robot] = 0
            self.ret[robot] = 0.0
            self.active[robot] = True
            self.started += 1

    def next_start(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Where the next training episode starts: (x, y, theta_deg) arrays of one, speed."""
        if not self.options.random_start:
            col, row = self.grid.initial_cell
            return np.array([float(col)]), np.array([float(row)]), np.array([90.0]), 0.0
        x, y, theta = self.sim.random_starts(self.start_rng, 1)
        return x, y, theta, random_start_speed(self.dyn, self.speed_rng,
                                               self.options.random_start_speed)

    def _evaluate(self, wall_start: float) -> EvalResult:
        learner = self.learner
        result = evaluate(rollout_policy(learner), self.grid, self.task,
                          self.dyn, self.options.eval_starts, self.options.eval_seed,
                          self.options.max_episode_steps)
        row = {'episode': self.finished, 'env_steps': learner.env_steps,
               'updates': learner.updates, **result.to_dict(),
               'wall_s': round(time.monotonic() - wall_start, 3)}
        self.report.evaluation(row)
        if result.solved:
            self.solved_streak += 1
            if self.first_solved is None:
                self.first_solved = (self.finished, learner.env_steps)
        else:
            self.solved_streak = 0
        if _better(result, self.best):
            self.best = row
            if self.checkpoint_dir is not None:
                self.best_path = save_checkpoint(
                    self.checkpoint_dir / 'best.pt', learner, self.description, self.extent,
                    self.options.map, self._metadata(row),
                    include_buffer=self.options.save_buffer, map_model=self.map_model,
                    dynamics=self.dyn)
        elapsed = time.monotonic() - wall_start
        self.report.evaluation_progress(row, self.options.episodes, learner.epsilon,
                                        learner.env_steps / max(elapsed, 1e-9))
        return result

    def _metadata(self, evaluation: dict | None = None) -> dict:
        return {'source': 'headless_trainer', 'task': self.task_string, 'crm': self.options.crm,
                'random_start': self.options.random_start,
                'random_start_speed': self.options.random_start_speed,
                'later_starts': self.options.later_starts,
                'robots': self.options.robots,
                'seed': self.options.seed, 'episodes': self.finished,
                'evaluation': evaluation}

    # -- the loop -----------------------------------------------------------------------------

    def run(self) -> TrainResult:
        options, learner, task, sim = self.options, self.learner, self.task, self.sim
        n = options.robots
        self.u = np.zeros(n, dtype=np.int64)
        self.length = np.zeros(n, dtype=np.int64)
        self.ret = np.zeros(n, dtype=np.float64)
        self.active = np.zeros(n, dtype=bool)
        self.started = self.finished = 0
        self.evaluations = self.report.evaluations
        self.best: dict | None = None
        self.best_path: Path | None = None
        self.first_solved: tuple[int, int] | None = None
        self.solved_streak = 0
        start_env_steps = learner.env_steps
        wall_start = time.monotonic()
        last_eval_block = 0
        self._start(np.arange(n))
        obs = map_state_features(sim.x, sim.y, sim.theta_deg, sim.v, self.extent)
        while self.finished < options.episodes:
            idx = np.flatnonzero(self.active)
            actions = np.full(n, int(Action.NOP), dtype=np.int64)
            actions[idx] = learner.act(obs[idx], self.u[idx])
            old_x, old_y = sim.x[idx], sim.y[idx]
            symbol = self.symbol_of_code[sim.step(actions)]
            self.map_model.observe(old_x, old_y, sim.x[idx], sim.y[idx], symbol[idx])
            next_obs = map_state_features(sim.x, sim.y, sim.theta_deg, sim.v, self.extent)
            u, s = self.u[idx], symbol[idx]
            infos = learner.observe(crm_from_tables(obs[idx], u, actions[idx], next_obs[idx], s,
                                                    self.tables, options.crm), len(idx))
            if infos and learner.updates % 100 < len(infos):
                self.report.scalar('losses/td_loss', infos[-1].td_loss, learner.env_steps)
                self.report.scalar('losses/q_values', infos[-1].q_mean, learner.env_steps)
            terminal, success = task.terminal[u, s], task.success[u, s]
            self.ret[idx] += task.reward[u, s]
            self.length[idx] += 1
            self.u[idx] = task.next_state[u, s]
            ended_mask = terminal | (self.length[idx] >= options.max_episode_steps)
            ended = idx[ended_mask]
            for robot, ok in zip(ended, success[ended_mask]):
                self.finished += 1
                learner.episodes += 1
                self.report.episode(episode_row(
                    self.finished, int(robot), learner.env_steps, learner.updates,
                    int(self.length[robot]), float(self.ret[robot]), bool(ok), learner.epsilon,
                    False, time.monotonic() - wall_start))
            if len(ended):
                self._start(ended)
                next_obs[ended] = map_state_features(sim.x[ended], sim.y[ended],
                                                     sim.theta_deg[ended], sim.v[ended],
                                                     self.extent)
                block = self.finished // options.eval_every if options.eval_every else 0
                if block > last_eval_block and self.finished < options.episodes:
                    last_eval_block = block
                    self._evaluate(wall_start)
                    if (options.stop_after_solved
                            and self.solved_streak >= options.stop_after_solved):
                        break
                elapsed = time.monotonic() - wall_start
                self.report.scalar('charts/SPS', (learner.env_steps - start_env_steps) /
                                max(elapsed, 1e-9), learner.env_steps)
            obs = next_obs
        if not (options.stop_after_solved and self.solved_streak >= options.stop_after_solved):
            self._evaluate(wall_start)
        return self._finish(wall_start, start_env_steps)

    def _finish(self, wall_start: float, start_env_steps: int) -> TrainResult:
        learner = self.learner
        wall = time.monotonic() - wall_start
        last_path = None
        if self.checkpoint_dir is not None:
            last_path = save_checkpoint(self.checkpoint_dir / 'last.pt', learner,
                                        self.description, self.extent, self.options.map,
                                        self._metadata(self.evaluations[-1]),
                                        include_buffer=self.options.save_buffer,
                                        map_model=self.map_model, dynamics=self.dyn)
        solved_from = None
        for row in reversed(self.evaluations):
            if not row['solved']:
                break
            solved_from = row['episode']
        result = TrainResult(
            episodes=self.finished, env_steps=learner.env_steps, updates=learner.updates,
            wall_s=round(wall, 3),
            sps=round((learner.env_steps - start_env_steps) / max(wall, 1e-9), 1),
            training_success_rate=(float(np.mean(self.report.train_success))
                                   if self.report.train_success else 0.0),
            evaluations=self.evaluations, best=self.best,
            first_solved_episode=self.first_solved[0] if self.first_solved else None,
            first_solved_env_steps=self.first_solved[1] if self.first_solved else None,
            solved_from_episode=solved_from,
            best_checkpoint=str(self.best_path) if self.best_path else None,
            last_checkpoint=str(last_path) if last_path else None)
        summary = {'map': self.options.map, 'task': self.task_string, 'crm': self.options.crm,
                   'seed': self.options.seed, 'robots': self.options.robots,
                   **{k: v for k, v in result.to_dict().items() if k != 'evaluations'},
                   'config': self.config.to_dict()}
        self.report.finish(summary, f'{self.options.map}: {self.task_string} (headless)')
        return result


def train(options: TrainerOptions, config: DQNConfig | None = None) -> TrainResult:
    """Run one headless training (importable; the CLI is a thin wrapper)."""
    config = config or DQNConfig()  # the measured defaults, the same on every path
    config.validate()
    return HeadlessTrainer(options, config).run()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='train_headless',
        description='Train the gated-expert DQN (+CRM) headless on many simulated robots at '
                    'once; same cores and checkpoint format as agent_node.')
    add_arguments(parser, TrainerOptions)
    parser.add_argument('--threads', type=int, default=1,
                        help='torch CPU threads (default: 1)')
    add_arguments(parser, DQNConfig, 'DQN hyperparameters')
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    options = from_arguments(TrainerOptions, args)
    try:
        config = from_arguments(DQNConfig, args)
        result = train(options, config)
    except (ValueError, OSError, CheckpointError) as exc:  # MapError, FormulaError: ValueError
        print(f'train_headless: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('train_headless: interrupted', file=sys.stderr)
        return 130
    best = result.best or {}
    print(f'done: {result.episodes} episodes, {result.env_steps} env steps, {result.updates} '
          f'updates in {result.wall_s:.1f} s ({result.sps:.0f} env steps/s); best eval '
          f'success {best.get("success_rate", math.nan):.0%} at episode '
          f'{best.get("episode")}; first solved at episode {result.first_solved_episode}; '
          f'solved from episode {result.solved_from_episode}')
    if result.best_checkpoint:
        print(f'best checkpoint: {result.best_checkpoint}')
    if result.last_checkpoint:
        print(f'last checkpoint: {result.last_checkpoint}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
