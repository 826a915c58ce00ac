"""`bag episodes --png`: trajectories coloured by episode (colour bar), only those asked for."""

import subprocess
import sys
from pathlib import Path

from matplotlib.colors import to_rgba

from sapientino_bag.episodes import Episode
from sapientino_bag.trajectory_plot import episodes_to_draw, trajectory_figure

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / 'bags' / 'sample'


def run(n=15, successes=(2, 9), namespace='/'):
    return [Episode(namespace, k, success=k in successes,
                    trajectory=[(0.0, 0.0), (float(k), 1.0)]) for k in range(1, n + 1)]


def test_by_default_the_last_ten_and_the_first_success_per_robot():
    assert [e.episode for e in episodes_to_draw(run())] == [2] + list(range(6, 16))
    assert [e.episode for e in episodes_to_draw(run(successes=(12,)))] == list(range(6, 16))
    assert [e.episode for e in episodes_to_draw(run(successes=()))] == list(range(6, 16))
    assert [e.episode for e in episodes_to_draw(run(), [(3, 4), (14, 20)])] == [3, 4, 14, 15]
    two = run(12, namespace='/r1') + run(3, namespace='/r2')
    assert [(e.namespace, e.episode) for e in episodes_to_draw(two)] == \
        [('/r1', 2)] + [('/r1', k) for k in range(3, 13)] + [('/r2', k) for k in (1, 2, 3)]


def test_each_episode_has_its_colour_on_a_colour_bar():
    import matplotlib.pyplot as plt

    episodes = episodes_to_draw(run())
    fig = trajectory_figure(episodes, title='t')
    try:
        ax, bar = fig.axes
        assert bar.get_ylabel() == 'episode'
        lines = [line for line in ax.get_lines() if line.get_linestyle() == '-']
        assert len(lines) == len(episodes)
        colours = [to_rgba(line.get_color()) for line in lines]
        assert len(set(colours)) == len(episodes)          # one colour per episode
        stars = [line for line in ax.get_lines() if line.get_marker() == '*']
        assert len(stars) == sum(e.success for e in episodes) == 2
    finally:
        plt.close(fig)


def bag_episodes(*args):
    return subprocess.run([sys.executable, '-c', 'from sapientino_bag.bag_cli import main; '
                           'main()', 'episodes', *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def test_bag_episodes_png_of_a_recorded_run(tmp_path):
    result = bag_episodes(SAMPLE, '--png', tmp_path / 'all.png')
    assert result.returncode == 0, result.stderr
    assert f'wrote {tmp_path / "all.png"}: episodes 1, 2, 3' in result.stdout
    result = bag_episodes(SAMPLE, '--png', tmp_path / 'one.png', '--episodes', '3')
    assert result.returncode == 0 and 'episodes 3\n' in result.stdout, result.stderr
    assert (tmp_path / 'one.png').stat().st_size > 10_000
    for args, problem in ((['--episodes', '2'], 'give --png too'),
                          (['--png', tmp_path / 'x.png', '--episodes', 'x'], '--episodes takes'),
                          (['--png', tmp_path / 'x.png', '--episodes', '7'], 'none of those')):
        result = bag_episodes(SAMPLE, *args)
        assert result.returncode != 0 and problem in result.stderr, result.stderr
        assert 'Traceback' not in result.stderr
