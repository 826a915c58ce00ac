"""PNG learning curve from a run's ``episodes.csv`` and ``evaluations.csv`` (no ROS here)."""

from __future__ import annotations

import csv
from pathlib import Path


def _mean(values: list[float]) -> float:
    return sum(values) / len(values)


def read_csv(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with path.open(newline='') as handle:
        return list(csv.DictReader(handle))


def training_rows(rows: list[dict]) -> list[dict]:
    """The training episodes of ``episodes.csv``, in order.

    agent_node logs its greedy episodes in the same file (``greedy`` = 1, numbered on their own),
    so plotting every row would draw the curve back and forth.
    """
    return [row for row in rows if row.get('greedy', '0') in ('0', '')]


def plot_learning_curve(run_dir: str | Path, png: str | Path | None = None,
                        title: str = '') -> Path | None:
    """Training success (running mean) and greedy evaluation success against episodes.

    Returns the PNG path, or None when there is nothing to plot or matplotlib is missing.
    """
    run_dir = Path(run_dir)
    episodes = training_rows(read_csv(run_dir / 'episodes.csv'))
    evaluations = read_csv(run_dir / 'evaluations.csv')
    if not episodes and not evaluations:
        return None
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    png = Path(png) if png else run_dir / 'learning_curve.png'
    fig, (ax_success, ax_length) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    if episodes:
        index = [int(row['episode']) for row in episodes]
        success = [float(row['success']) for row in episodes]
        window = 10
        running = [_mean(success[max(0, i - window + 1):i + 1]) for i in range(len(success))]
        ax_success.plot(index, running, label=f'training success (running mean of {window})',
                        color='tab:blue', alpha=0.7)
        ax_length.plot(index, [int(row['length']) for row in episodes], '.',
                       label='training episode length', color='tab:blue', alpha=0.4)
    if evaluations:
        index = [int(row['episode']) for row in evaluations]
        ax_success.plot(index, [float(row['success_rate']) for row in evaluations], 'o-',
                        label='greedy evaluation success', color='tab:green')
        ax_length.plot(index, [float(row['mean_length']) for row in evaluations], 'o-',
                       label='greedy mean length', color='tab:green')
    ax_success.axhline(0.95, color='grey', linestyle='--', linewidth=0.8)
    ax_success.set_ylabel('success rate')
    ax_success.set_ylim(-0.05, 1.05)
    ax_success.legend(loc='lower right', fontsize=8)
    ax_length.set_ylabel('steps')
    ax_length.set_xlabel('training episodes')
    ax_length.legend(loc='upper right', fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return png
