"""The seeded map generator and the generated benchmark suite (bench/generated_suite).

The suite's map files are committed; these tests check they are what the generator makes from
the fixed specs (the small ones are regenerated here; every one loads and has a task with the
promised shape), and that a generated map is usable the way a user uses a map file: by
``train_headless --map FILE --task ...`` and ``./run.sh --map FILE --task ...``.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest

from automaton_monitor.task import Task
from sapientino_contract.dynamics import RobotState
from sapientino_sim.map_generator import (
    GENERATED_SUITE, GenerationError, MapSpec, draw_layout, generate, task_string)
from sapientino_contract.maps import DEFAULT_INITIAL_CELL, WALL, load_map
from sapientino_sim.planner import plan, verify_plan

ROOT = Path(__file__).resolve().parents[1]
SUITE_DIR = ROOT / 'bench' / 'generated_suite'
SUITE = json.loads((SUITE_DIR / 'suite.json').read_text())['maps']
SMALL = [spec for spec in GENERATED_SUITE if spec.cols * spec.rows <= 60]


def test_the_suite_covers_what_the_issue_asks():
    assert len(SUITE) >= 12 and [e['name'] for e in SUITE] == [s.name for s in GENERATED_SUITE]
    sizes = [tuple(e['size']) for e in SUITE]
    assert min(sizes) == (6, 4) and max(sizes) == (16, 12)
    assert {e['colours'] for e in SUITE} == {2, 3, 4, 5, 6}
    assert {e['kind'] for e in SUITE} == {'sequence', 'either', 'until', 'never'}
    for entry in SUITE:
        grid = load_map(SUITE_DIR / entry['map'])
        assert (grid.cols, grid.rows) == tuple(entry['size'])
        task = Task.from_task_string(entry['task'])
        assert set(task.propositions) <= set(grid.colours)
        assert bool(task.dfa.failure) == (entry['kind'] in ('until', 'never'))


@pytest.mark.parametrize('spec', SMALL, ids=lambda s: s.name)
def test_committed_small_maps_are_what_the_specs_generate(spec):
    generated = generate(spec)
    entry = next(e for e in SUITE if e['name'] == spec.name)
    assert generated.grid.to_text() == (SUITE_DIR / entry['map']).read_text()
    assert generated.task == entry['task'] and generated.optimum == entry['planner_steps']


def test_generation_is_seeded_and_the_plan_is_real():
    spec = MapSpec('t', 9, 6, 0.15, 3, 'never', 7)
    first, again = generate(spec), generate(spec)
    assert first.grid.to_text() == again.grid.to_text()
    assert generate(MapSpec('t', 9, 6, 0.15, 3, 'never', 8)).grid.to_text() != \
        first.grid.to_text()
    task = Task.from_task_string(first.task)
    result = plan(first.grid, task, resolution=0.1)
    assert result.steps == first.optimum
    col, row = DEFAULT_INITIAL_CELL
    assert verify_plan(first.grid, task, RobotState(float(col), float(row), 90.0, 0.0),
                       result.actions)


def test_layout_keeps_the_start_free_and_everything_connected():
    spec = MapSpec('t', 14, 10, 0.3, 4, 'until', 3)
    layout = draw_layout(spec, np.random.default_rng(0))
    assert layout is not None
    col, row = DEFAULT_INITIAL_CELL
    assert layout[row][col] == ' '
    text = ''.join(f'|{"".join(r)}|\n' for r in layout)
    assert text.count('y') >= 2  # the forbidden colour is a barrier of cells
    for letter in 'brg':
        assert text.count(letter) == 1
    # Every free cell is 4-connected to the start.
    free = {(c, r) for r in range(spec.rows) for c in range(spec.cols) if layout[r][c] != WALL}
    seen, todo = {(col, row)}, [(col, row)]
    while todo:
        c, r = todo.pop()
        for n in ((c + 1, r), (c - 1, r), (c, r + 1), (c, r - 1)):
            if n in free and n not in seen:
                seen.add(n)
                todo.append(n)
    assert seen == free


def test_task_kinds():
    assert task_string('sequence', ('blue', 'red')) == 'blue,red'
    assert task_string('either', ('blue', 'red')) == 'F blue & F red'
    assert task_string('until', ('blue', 'red', 'yellow')) == \
        '(!yellow U blue) & F(blue & X F red)'
    assert task_string('never', ('blue', 'yellow')) == 'G(!yellow) & F blue'


@pytest.mark.parametrize('spec, words', [
    (MapSpec('s', 4, 3, 0.1, 2, 'sequence', 0), 'too small'),
    (MapSpec('s', 8, 5, 0.9, 2, 'sequence', 0), 'wall density'),
    (MapSpec('s', 8, 5, 0.1, 7, 'sequence', 0), '7 colours'),
    (MapSpec('s', 8, 5, 0.1, 2, 'maze', 0), 'maze'),
])
def test_bad_specs_are_named(spec, words):
    with pytest.raises(GenerationError, match=words):
        generate(spec)


def run_tool(argv, tmp_path, timeout=300):
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, cwd=tmp_path)


def test_a_generated_map_file_trains_headless(tmp_path):
    """./ros2run ... generate_map --out FILE, then train_headless --map FILE (the user's path);
    the evaluations it writes count failure-state entries."""
    map_file = tmp_path / 'mine.txt'
    made = run_tool([str(ROOT / 'ros2run'), 'sapientino_sim', 'generate_map', '--cols', '8',
                     '--rows', '5', '--walls', '0.1', '--colours', '3', '--kind', 'never',
                     '--seed', '5', '--out', str(map_file)], tmp_path)
    assert made.returncode == 0, made.stderr
    task = made.stderr.split('task: ')[1].splitlines()[0]
    assert task == 'G(!yellow) & F(blue & X F red)'
    run_dir = tmp_path / 'run'
    trained = run_tool([str(ROOT / 'ros2run'), 'sapientino_train', 'train_headless', '--map',
                        str(map_file), '--task', task, '--episodes', '4',
                        '--robots', '2', '--max-episode-steps', '30', '--eval-every', '2',
                        '--eval-starts', '5', '--hidden', '8', '--learning-starts', '5',
                        '--no-tensorboard', '--run-dir', str(run_dir)], tmp_path)
    assert trained.returncode == 0, trained.stderr
    with (run_dir / 'evaluations.csv').open() as handle:
        rows = list(csv.DictReader(handle))
    assert rows and all(row['failures'] != '' and 0.0 <= float(row['failure_rate']) <= 1.0
                        for row in rows)
    summary = json.loads((run_dir / 'summary.json').read_text())
    assert 0.0 <= summary['best']['failure_rate'] <= 1.0  # the kept checkpoint's evaluation


def test_run_sh_trains_on_a_suite_map(tmp_path):
    entry = next(e for e in SUITE if e['kind'] == 'never')
    run_dir = tmp_path / 'run'
    proc = subprocess.Popen(
        [str(ROOT / 'run.sh'), '--map', f'bench/generated_suite/{entry["map"]}', '--task',
         entry['task'], '--episodes', '2', '--max-episode-steps', '30', '--no-record',
         '--run-dir', str(run_dir)], cwd=ROOT, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, out
    assert json.loads((run_dir / 'summary.json').read_text())['episodes'] == 2
