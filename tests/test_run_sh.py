"""./run.sh end to end: the whole graph as real processes, summary, Ctrl-C, a dying node.

Every node the launcher starts carries ``--params-file <run_dir>/params/...`` on its command
line, so scanning /proc for the run directory finds any process that outlived the launcher.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def processes_mentioning(text: str) -> list[tuple[int, str]]:
    found = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / 'cmdline').read_bytes().replace(b'\0', b' ').decode()
            state = (entry / 'stat').read_text().split()[2]
        except OSError:
            continue
        if text in cmdline and state != 'Z':
            found.append((int(entry.name), cmdline))
    return found


def start_run(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen, Path, Path]:
    run_dir, bag_dir = tmp_path / 'run', tmp_path / 'bags'
    argv = [str(ROOT / 'run.sh'), '--run-dir', str(run_dir), '--bag-dir', str(bag_dir), *extra]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    return proc, run_dir, bag_dir


def wait_for(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.1)


def assert_no_survivors(run_dir: Path) -> None:
    deadline = time.monotonic() + 5
    while processes_mentioning(str(run_dir)):
        assert time.monotonic() < deadline, \
            f'processes outlived run.sh: {processes_mentioning(str(run_dir))}'
        time.sleep(0.1)


def test_run_sh_trains_and_summarises(tmp_path):
    proc, run_dir, bag_dir = start_run(tmp_path, '--episodes', '3', '--max-episode-steps', '40',
                                       '--no-crm', '--seed', '5')
    try:
        out, _ = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, out
    summary = json.loads((run_dir / 'summary.json').read_text())
    assert summary['episodes'] == 3 and summary['crm'] is False, summary
    assert (run_dir / 'params' / 'agent.yaml').read_text().count('seed: 5') == 1
    assert 'Summary' in out and str(run_dir) in out
    assert list(run_dir.rglob('*.pt')), 'no checkpoint written'
    assert (run_dir / 'learning_curve.png').exists()
    bags = list(bag_dir.glob('*/metadata.yaml'))
    assert len(bags) == 1, f'expected one finalised bag in {bag_dir}: {out}'
    assert_no_survivors(run_dir)


def test_ctrl_c_stops_everything_and_keeps_the_checkpoint(tmp_path):
    proc, run_dir, _ = start_run(tmp_path, '--episodes', '1000')
    try:
        # Wait until the agent is training (its first episode has ended and been logged).
        wait_for(lambda: (run_dir / 'episodes.csv').exists()
                 and len((run_dir / 'episodes.csv').read_text().splitlines()) >= 2,
                 180, 'the first logged episode')
        os.killpg(proc.pid, signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, out
    assert list(run_dir.rglob('*.pt')), f'no checkpoint after Ctrl-C:\n{out}'
    assert_no_survivors(run_dir)


def test_a_dying_node_is_named_and_the_rest_stop(tmp_path):
    proc, run_dir, _ = start_run(tmp_path, '--episodes', '1000', '--no-record')
    try:
        wait_for(lambda: any('monitor_node' in cmd for _, cmd in
                             processes_mentioning(str(run_dir))), 60, 'monitor_node to start')
        wait_for(lambda: (run_dir / 'episodes.csv').exists(), 180, 'training to start')
        pid = next(pid for pid, cmd in processes_mentioning(str(run_dir))
                   if 'monitor_node' in cmd)
        os.kill(pid, signal.SIGKILL)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1, out
    assert 'monitor_node died' in out
    assert_no_survivors(run_dir)


def test_moving_starts_default_to_the_headless_trainers_share():
    from sapientino_train.headless_trainer import TrainerOptions
    from sapientino_launch.train import RANDOM_START_SPEED, parse_args

    assert parse_args(['--random-start']).random_start_speed == RANDOM_START_SPEED == \
        TrainerOptions().random_start_speed


def test_flags_that_are_node_options_come_from_their_dataclass_fields():
    from crm_agent.agent_options import AgentOptions
    from crm_agent.options import field_help
    from sapientino_launch.train import AGENT_FLAGS, START_FLAGS, build_parser, parse_args
    from sapientino_sim.simulator import SimConfig

    actions = {action.dest: action for action in build_parser()._actions}
    defaults = vars(parse_args([]))
    for cls, names in ((AgentOptions, AGENT_FLAGS), (SimConfig, START_FLAGS)):
        for name in names:
            assert defaults[name] == getattr(cls(), name), name
            assert actions[name].help.startswith(field_help(cls)[name]), name
            assert actions[name].option_strings[0] == '--' + name.replace('_', '-')
    # one boolean form, --x / --no-x; the forms users typed before keep working
    assert parse_args(['--no-crm']).crm is False and parse_args(['--crm']).crm is True
    assert parse_args(['--no-record']).record is False and parse_args([]).record is True
    assert parse_args(['--random-start']).random_start is True
    assert parse_args(['--respawn']).respawn is True and parse_args([]).respawn is False
    with pytest.raises(SystemExit):
        parse_args(['--crm', 'false'])


def test_a_launch_json_written_before_the_boolean_forms_resumes_the_same(tmp_path):
    from sapientino_launch.train import parse_args, resumed_args

    (tmp_path / 'checkpoints').mkdir()
    (tmp_path / 'checkpoints' / 'last.pt').write_bytes(b'')
    (tmp_path / 'launch.json').write_text(json.dumps(
        {'map': 'map3_easy', 'episodes': 30, 'no_crm': True, 'no_record': True, 'bag': None}))
    args, checkpoint, layout = resumed_args(parse_args(['--resume', str(tmp_path)]))
    assert (args.crm, args.record, args.episodes, args.map) == (False, False, 30, 'map3_easy')
    assert checkpoint == tmp_path.resolve() / 'checkpoints' / 'last.pt'
    assert not hasattr(args, 'no_crm') and layout.bag_dir is None


@pytest.mark.parametrize('bad', [['--robots', '0'], ['--map', 'no_such_map'],
                                 ['--random-start-speed', '2']])
def test_bad_arguments_fail_before_starting_nodes(tmp_path, bad):
    proc, run_dir, _ = start_run(tmp_path, *bad)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert not processes_mentioning(str(run_dir))
