"""bench/throughput.py run as a user runs it: the relay, ./run.sh with learning, the headless
bound and the targets' verdicts, in one short run."""

import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_throughput_bench_measures_the_relay_the_graph_and_the_headless_bound(tmp_path):
    out = tmp_path / 'throughput.json'
    proc = subprocess.run(
        [sys.executable, str(ROOT / 'bench' / 'throughput.py'), '--steps', '800',
         '--relay-steps', '200', '--max-episode-steps', '100', '--robots', '1',
         '--recorder-robots', '--work-dir', str(tmp_path / 'runs'), '--out', str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    rows = {row['label']: row for row in json.loads(out.read_text())['rows']}
    graph = rows['learn_1_r0']
    # 800 steps budgeted (an early success ends an episode sooner), learning from step 500
    assert 500 < graph['env_steps'] <= 800 and graph['misaligned'] == 0
    assert graph['updates'] > 0
    assert rows['nolearn_r0']['updates'] == 0
    assert all(row['steps_per_s'] > 0 for row in rows.values())
    assert '| ./run.sh without learning / relay |' in proc.stdout
    assert ('| ./run.sh learning, 1 robot / min(relay, headless 1 robot) |' in proc.stdout)
    assert len(re.findall(r'\| (met|NOT met) \|$', proc.stdout, re.M)) >= 2
