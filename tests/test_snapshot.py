"""``snapshot BAG -o PNG`` (sapientino_viewer.snapshot): what the viewer shows, drawn from a bag
without Foxglove, from the SceneUpdates the viewer sends."""

import subprocess
from pathlib import Path

from sapientino_bag.bag_reader import BagReader
from sapientino_viewer.snapshot import view_at_first_success

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_BAG = ROOT / 'bags' / 'sample'


def test_the_moment_drawn_is_the_end_of_the_first_successful_episode():
    view, time_ns = view_at_first_success(BagReader(SAMPLE_BAG))
    assert view.outcomes.successes == 1 and time_ns > 0
    assert view.dfa_summary()['kind'] == 'accepting'
    x, y = view.trail[-1]
    assert (round(x), round(y)) == (8, 0)         # map2_easy's green cell: the goal
    assert len(view.trail) > 10


def test_snapshot_command_writes_a_png(tmp_path):
    out = tmp_path / 'viewer.png'
    proc = subprocess.run([str(ROOT / 'ros2run'), 'sapientino_viewer', 'snapshot',
                           str(SAMPLE_BAG), '-o', str(out)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and out.stat().st_size > 20_000
    bad = subprocess.run([str(ROOT / 'ros2run'), 'sapientino_viewer', 'snapshot',
                          str(tmp_path / 'nothing'), '-o', str(out)], capture_output=True,
                         text=True, timeout=300)
    assert bad.returncode == 1 and 'snapshot: error:' in bad.stderr
