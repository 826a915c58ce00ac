"""What a training run writes: episodes.csv, evaluations.csv, TensorBoard events, summary.json.

No ROS here; shared by ``agent_node`` and the headless trainer so both runs look the same.
TensorBoard tags follow CleanRL: ``charts/episodic_return``, ``charts/episode_length``,
``charts/success``, ``charts/epsilon``, ``charts/SPS``, ``losses/td_loss``, ``losses/q_values``,
``eval/success_rate``, ``eval/mean_length`` (x axis: environment steps).
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

EPISODE_FIELDS = ('episode', 'robot', 'env_steps', 'updates', 'length', 'return', 'success',
                  'epsilon', 'greedy', 'wall_s')
EVALUATION_FIELDS = ('episode', 'env_steps', 'updates', 'success_rate', 'random_success_rate',
                     'mean_length', 'mean_success_length', 'fixed_start_success',
                     'fixed_start_length', 'episodes', 'solved', 'failures', 'failure_rate',
                     'wall_s')


class RunLogError(ValueError):
    """A run folder's CSV whose header is not the one this version writes (names the file)."""


def append_csv(path: Path, columns: tuple[str, ...]) -> tuple:
    """Open ``path`` for appending rows of ``columns``: (handle, csv.DictWriter).

    A new or empty file gets the header; an existing one keeps its rows (a run resumed into
    the same folder continues the history) and must carry the same header.
    """
    path = Path(path)
    existing = path.read_text().splitlines()[:1] if path.is_file() else []
    if existing and existing[0].strip() and next(csv.reader(existing)) != list(columns):
        raise RunLogError(f'{path}: header {existing[0]!r} is not {",".join(columns)!r}; '
                          f'cannot append to it (move it away or pick another run folder)')
    handle = path.open('a', newline='')
    writer = csv.DictWriter(handle, fieldnames=columns, extrasaction='ignore')
    if not existing or not existing[0].strip():
        writer.writeheader()
        handle.flush()
    return handle, writer


def drop_rows_after(run_dir: str | Path, train_episodes: int, greedy_episodes: int) -> int:
    """Resuming from a checkpoint: forget the rows of episodes after it (they are run again),
    so ``episodes.csv`` and ``evaluations.csv`` tell the history the checkpoint continues.
    Returns how many rows were dropped; each file is rewritten atomically."""
    dropped = 0
    for name, keep in (('episodes.csv', lambda r: int(r['episode']) <= (
            greedy_episodes if r['greedy'] in ('1', 'True') else train_episodes)),
            ('evaluations.csv', lambda r: int(r['episode']) <= train_episodes)):
        path = Path(run_dir) / name
        if not path.is_file():
            continue
        with path.open(newline='') as handle:
            reader = csv.DictReader(handle)
            columns, rows = reader.fieldnames, list(reader)
        kept = [r for r in rows if keep(r)]
        if len(kept) == len(rows) or columns is None:
            continue
        dropped += len(rows) - len(kept)
        tmp = path.with_name(path.name + '.tmp')
        with tmp.open('w', newline='') as handle:
            writer = csv.DictWriter(handle, fieldnames=columns)
            writer.writeheader()
            writer.writerows(kept)
        os.replace(tmp, path)
    return dropped


class RunLog:
    """Append-only run outputs under ``run_dir`` (nothing is written when it is None).

    Opening a folder that already holds ``episodes.csv`` / ``evaluations.csv`` appends to them
    (a resumed run keeps its history); ``summary.json`` is rewritten at the end.
    """

    def __init__(self, run_dir: str | Path | None, tensorboard: bool = True) -> None:
        self.run_dir = Path(run_dir) if run_dir else None
        self._writer = None
        self._files = {}
        if self.run_dir is None:
            return
        self.run_dir.mkdir(parents=True, exist_ok=True)
        for name, columns in (('episodes.csv', EPISODE_FIELDS),
                              ('evaluations.csv', EVALUATION_FIELDS)):
            self._files[name] = append_csv(self.run_dir / name, columns)
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
                self._writer = SummaryWriter(str(self.run_dir / 'tensorboard'))
            except ImportError:  # tensorboard is optional: CSVs carry the same numbers
                self._writer = None

    def _row(self, name: str, row: dict) -> None:
        if name in self._files:
            handle, writer = self._files[name]
            writer.writerow({k: _plain(v, bool_as_int=True) for k, v in row.items()})
            handle.flush()

    def scalar(self, tag: str, value: float, step: int) -> None:
        if self._writer is not None and value is not None and math.isfinite(value):
            self._writer.add_scalar(tag, value, step)

    def episode(self, row: dict) -> None:
        """One finished training episode (keys of :data:`EPISODE_FIELDS`)."""
        self._row('episodes.csv', row)
        step = int(row['env_steps'])
        self.scalar('charts/episodic_return', float(row['return']), step)
        self.scalar('charts/episode_length', float(row['length']), step)
        self.scalar('charts/success', float(row['success']), step)
        self.scalar('charts/epsilon', float(row['epsilon']), step)

    def evaluation(self, row: dict) -> None:
        """One greedy evaluation (keys of :data:`EVALUATION_FIELDS`)."""
        self._row('evaluations.csv', row)
        step = int(row['env_steps'])
        self.scalar('eval/success_rate', float(row['success_rate']), step)
        self.scalar('eval/mean_length', float(row['mean_length']), step)
        if 'failure_rate' in row:
            self.scalar('eval/failure_rate', float(row['failure_rate']), step)

    def write_summary(self, summary: dict) -> Path | None:
        if self.run_dir is None:
            return None
        path = self.run_dir / 'summary.json'
        path.write_text(json.dumps({k: _plain(v) for k, v in summary.items()}, indent=2) + '\n')
        return path

    def close(self) -> None:
        for handle, _ in self._files.values():
            handle.close()
        self._files = {}
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def _plain(value, bool_as_int: bool = False):
    """numpy scalars -> plain values, nan -> None (JSON has no nan), bools -> 0/1 in CSVs."""
    if hasattr(value, 'item'):
        value = value.item()
    if isinstance(value, bool):
        return int(value) if bool_as_int else value
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
