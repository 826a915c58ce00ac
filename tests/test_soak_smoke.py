"""bench/soak.py as a user runs it, shortened to a few seconds of training with one robot."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_soak_reports_memory_alignment_and_bag_completeness(tmp_path):
    out = tmp_path / 'soak.json'
    proc = subprocess.run(
        [sys.executable, str(ROOT / 'bench' / 'soak.py'), '--robots', '1', '--minutes', '0.1',
         '--sample-every', '1', '--max-episode-steps', '30', '--agent-param', 'hidden:=16',
         '--work', str(tmp_path / 'work'), '--out', str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    result = json.loads(out.read_text())
    assert set(result['memory']) == {'agent_node', 'monitor_node', 'recorder_node', 'sim_node'}
    for node in result['memory'].values():
        assert node['start_mib'] > 10 and node['end_mib'] > 10
    assert len(result['samples']['agent_node']) >= 3
    counts = result['bag_counts']['/']
    assert counts['odom'] == counts['colour'] == counts['dfa/step'] > 0
    assert result['bag_complete'] and result['misaligned_steps'] == 0
    assert '| agent_node |' in proc.stdout and '| / |' in proc.stdout
