"""The on-disk DFA cache: hits skip flloat, bad entries are rebuilt with a warning, and a second
process starts the task without importing flloat."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from automaton_monitor import dfa as dfa_module
from automaton_monitor import dfa_cache
from automaton_monitor.dfa import Dfa, build_dfa
from automaton_monitor.dfa_cache import CACHE_ENV, DfaCacheWarning
from automaton_monitor.formula import classify_task

FORMULA = 'F(blue & X F green)'


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    directory = tmp_path / 'dfa-cache'
    monkeypatch.setenv(CACHE_ENV, str(directory))
    build_dfa.cache_clear()  # the in-process cache would hide the disk
    yield directory
    build_dfa.cache_clear()


def entries(directory: Path) -> list[Path]:
    return sorted(directory.glob('*.json')) if directory.is_dir() else []


def forbid_flloat(monkeypatch):
    def no_flloat(formula):
        raise AssertionError(f'flloat called for {formula.text!r}')

    monkeypatch.setattr(dfa_module, 'translate_with_flloat', no_flloat)


def test_second_build_reads_the_cache(cache_dir, monkeypatch):
    first = build_dfa(classify_task(FORMULA))
    [entry] = entries(cache_dir)
    stored = json.loads(entry.read_text())
    assert stored['key']['formula'] == FORMULA and stored['key']['parser'] == 'ltlf'
    build_dfa.cache_clear()
    forbid_flloat(monkeypatch)
    assert build_dfa(classify_task(FORMULA)) == first


@pytest.mark.parametrize('damage', [
    'not json {',
    json.dumps({'format': 'sapientino-dfa-cache/1'}),
    'wrong key',
    'bad dfa',
    'failure disagrees',
])
def test_a_corrupt_entry_is_rebuilt_with_a_warning(cache_dir, damage):
    good = build_dfa(classify_task(FORMULA))
    [entry] = entries(cache_dir)
    stored = json.loads(entry.read_text())
    if damage == 'wrong key':
        stored['key']['formula'] = 'F red'
        text = json.dumps(stored)
    elif damage == 'bad dfa':
        stored['dfa']['transitions'][0]['blue'] = 99
        text = json.dumps(stored)
    elif damage == 'failure disagrees':
        stored['dfa']['failure'] = [0]
        stored['dfa']['accepting'] = []
        text = json.dumps(stored)
    else:
        text = damage
    entry.write_text(text)
    build_dfa.cache_clear()
    with pytest.warns(DfaCacheWarning, match='corrupt DFA cache entry'):
        assert build_dfa(classify_task(FORMULA)) == good
    # Rewritten: the next build reads it without a warning.
    assert json.loads(entry.read_text())['dfa'] == good.to_dict()


def test_an_unwritable_cache_only_warns(tmp_path, monkeypatch):
    blocker = tmp_path / 'a-file'
    blocker.write_text('not a directory')
    monkeypatch.setenv(CACHE_ENV, str(blocker / 'dfa'))
    build_dfa.cache_clear()
    try:
        with pytest.warns(DfaCacheWarning, match='cannot write DFA cache entry'):
            dfa = build_dfa(classify_task(FORMULA))
    finally:
        build_dfa.cache_clear()
    assert dfa.n_states == 3


def test_off_disables_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, 'off')
    assert dfa_cache.cache_directory() is None
    assert dfa_cache.store({'formula': 'x'}, {}) is None


def test_default_location_follows_xdg(tmp_path, monkeypatch):
    monkeypatch.delenv(CACHE_ENV, raising=False)
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    assert dfa_cache.cache_directory() == tmp_path / 'sapientino' / 'dfa'


def test_another_translator_version_is_another_entry(cache_dir, monkeypatch):
    build_dfa(classify_task(FORMULA))
    monkeypatch.setattr(dfa_cache, 'translator_version', lambda: '99.0')
    build_dfa.cache_clear()
    forbid_flloat(monkeypatch)
    with pytest.raises(AssertionError, match='flloat called'):
        build_dfa(classify_task(FORMULA))


def test_colour_lists_need_no_cache(cache_dir):
    build_dfa(classify_task('blue,red,green'))
    assert entries(cache_dir) == []


def test_entries_round_trip_through_dfa_from_dict():
    dfa = build_dfa(classify_task('G(!yellow) & F(blue & X F green)'))
    assert dfa.failure  # this task has a failure state
    assert Dfa.from_dict(json.loads(json.dumps(dfa.to_dict()))) == dfa


STARTUP = '''
import sys, time
start = time.monotonic()
from automaton_monitor.task import Task
task = Task.from_task_string(sys.argv[1])
print(time.monotonic() - start, task.n_states, 'flloat' in sys.modules)
'''


def test_a_second_process_starts_the_task_from_the_cache(tmp_path):
    """What the monitor, the agent and every trainer do at start-up, in fresh processes."""
    env = dict(os.environ, **{CACHE_ENV: str(tmp_path / 'shared-cache')})

    def start_task():
        out = subprocess.run([sys.executable, '-c', STARTUP, FORMULA], env=env, check=True,
                             capture_output=True, text=True, timeout=300).stdout.split()
        return float(out[0]), int(out[1]), out[2] == 'True'

    _, states, imported = start_task()
    assert states == 3 and imported  # translated by flloat
    seconds, states, imported = start_task()
    assert states == 3 and not imported  # read back: flloat not even imported
    assert seconds < 5.0, seconds  # < 1 s unloaded (BENCHMARKS.md); generous for CI
