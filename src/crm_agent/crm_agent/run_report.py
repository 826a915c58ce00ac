"""The report of a run, the same for ``agent_node`` and both trainers (no ROS here).

A :class:`RunReport` takes the rows of a run as they happen and writes them (through
:class:`crm_agent.run_log.RunLog`: ``episodes.csv``, ``evaluations.csv``, TensorBoard events),
prints the progress lines, and at the end writes ``summary.json`` and the learning curve
(``learning_curve.png``, :mod:`crm_agent.learning_curve`). Rows:

* an episode row (:data:`crm_agent.run_log.EPISODE_FIELDS`): :func:`episode_row`;
* an evaluation row (:data:`crm_agent.run_log.EVALUATION_FIELDS`): from the evaluation
  protocol's result (the trainers) or from the node's latest greedy episodes
  (:func:`evaluation_row_from_greedy`).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from crm_agent.learning_curve import plot_learning_curve
from crm_agent.run_log import RunLog

#: A greedy evaluation counts as solved at this success rate (the evaluation protocol's).
SOLVED_SUCCESS = 0.95
#: Training success in the progress lines: the mean over this many latest episodes.
RECENT_EPISODES = 20


def episode_row(episode: int, robot: str | int, env_steps: int, updates: int, length: int,
                episode_return: float, success: bool, epsilon: float, greedy: bool,
                wall_s: float) -> dict:
    """One row of ``episodes.csv``."""
    return {'episode': episode, 'robot': robot, 'env_steps': env_steps, 'updates': updates,
            'length': length, 'return': episode_return, 'success': bool(success),
            'epsilon': epsilon, 'greedy': bool(greedy), 'wall_s': round(wall_s, 3)}


def evaluation_row_from_greedy(greedy_rows: Sequence[dict], episode: int, env_steps: int,
                               updates: int) -> dict:
    """An ``evaluations.csv`` row from the latest greedy episodes (the node's evaluation:
    episodes from wherever the robot is put, no random-start protocol)."""
    ok = [bool(r['success']) for r in greedy_rows]
    last = greedy_rows[-1]
    lengths = [r['length'] for r in greedy_rows]
    return {'episode': episode, 'env_steps': env_steps, 'updates': updates,
            'success_rate': float(np.mean(ok)), 'random_success_rate': float('nan'),
            'mean_length': float(np.mean(lengths)),
            'mean_success_length': float(np.mean([r['length'] for r in greedy_rows
                                                  if r['success']])) if any(ok) else math.nan,
            'fixed_start_success': last['success'], 'fixed_start_length': last['length'],
            'episodes': len(greedy_rows), 'solved': float(np.mean(ok)) >= SOLVED_SUCCESS,
            'wall_s': last['wall_s']}


class RunReport:
    """Rows, progress lines and the final summary of one run under ``run_dir`` (None: only
    the progress lines). ``name`` prefixes the progress lines; ``quiet`` silences them."""

    def __init__(self, run_dir: str | Path | None, name: str, tensorboard: bool = True,
                 quiet: bool = False) -> None:
        self.run_dir = Path(run_dir) if run_dir else None
        self.name = name
        self.quiet = quiet
        self.log = RunLog(self.run_dir, tensorboard)
        self.started = time.monotonic()
        self.train_success: list[float] = []   # per finished training episode
        self.greedy_rows: list[dict] = []
        self.evaluations: list[dict] = []

    @property
    def elapsed(self) -> float:
        """Seconds since the report started (wall clock, monotonic)."""
        return time.monotonic() - self.started

    def recent_success(self) -> tuple[float, int]:
        """Mean training success of the latest episodes and how many they are."""
        recent = self.train_success[-RECENT_EPISODES:]
        return (float(np.mean(recent)) if recent else 0.0), len(recent)

    def episode(self, row: dict) -> None:
        """A finished episode (training or greedy)."""
        self.log.episode(row)
        if row['greedy']:
            self.greedy_rows.append(row)
        else:
            self.train_success.append(float(row['success']))

    def evaluation(self, row: dict) -> None:
        self.evaluations.append(row)
        self.log.evaluation(row)

    def scalar(self, tag: str, value: float, step: int) -> None:
        self.log.scalar(tag, value, step)

    def say(self, line: str) -> None:
        if not self.quiet:
            print(f'{self.name}: {line}' if self.name else line, flush=True)

    def episode_progress(self, row: dict, total: int, buffer_size: int,
                         steps_per_s: float) -> None:
        """The node's line per finished episode."""
        kind = 'greedy' if row['greedy'] else 'train '
        label = f' [{row["robot"]}]' if row['robot'] else ''
        mean, count = self.recent_success()
        self.say(f'{kind} episode {row["episode"]:4d}/{total}{label}  '
                 f'{"success" if row["success"] else "fail   "}  {row["length"]:4d} steps  '
                 f'return {row["return"]:7.3f}  eps {row["epsilon"]:.2f}  running success '
                 f'(last {count}) {mean:4.0%}  buffer {buffer_size}  {steps_per_s:.0f} steps/s')

    def evaluation_progress(self, row: dict, total: int, epsilon: float,
                            steps_per_s: float) -> None:
        """The trainers' line per evaluation."""
        mean, count = self.recent_success()
        fixed = row['fixed_start_length'] if row['fixed_start_success'] else 'fail'
        self.say(f'episode {row["episode"]:4d}/{total}  env steps {row["env_steps"]:7d}  eps '
                 f'{epsilon:.2f}  train success (last {count}) {mean:.0%}  eval success '
                 f'{row["success_rate"]:.0%}  mean len {row["mean_length"]:.1f}  fixed start '
                 f'{fixed}  SPS {steps_per_s:.0f}')

    def finish(self, summary: dict, title: str, curve: bool = True) -> Path | None:
        """Write ``summary.json``, close the logs, draw the learning curve (``curve``); the
        summary's path."""
        path = self.log.write_summary(summary)
        self.log.close()
        if self.run_dir is not None and curve:
            plot_learning_curve(self.run_dir, title=title)
        return path
