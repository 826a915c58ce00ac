"""Smoke run of the benchmark command (bench/bench.py --quick) as a subprocess, and the SB3
baseline's DFA wrapper against the task it wraps."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'bench'))


def test_bench_quick_writes_tables_curves_and_runs(tmp_path):
    out, temp = tmp_path / 'bench', tmp_path / 'temp'
    temp.mkdir()
    env = {**os.environ, 'OMP_NUM_THREADS': '1', 'TMPDIR': str(temp)}
    proc = subprocess.run([sys.executable, str(ROOT / 'bench' / 'bench.py'), '--quick',
                           '--out', str(out)], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = (out / 'results.md').read_text()
    for needle in ('| map1_easy | ours + CRM |', '| map1_easy | ours, no CRM |',
                   '| map1_easy | SB3 DQN |', '### Issue 7 targets', '### Reference optimum'):
        assert needle in results
    png = (out / 'curves_map1_easy.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n'
    runs = sorted(p.name for p in (out / 'runs').glob('*.json'))
    assert runs == ['map1_easy_crm_s0.json', 'map1_easy_nocrm_s0.json', 'map1_easy_sb3_s0.json']
    for name in runs:
        record = json.loads((out / 'runs' / name).read_text())
        assert record['evaluations'], name
        assert record['evaluations'][-1]['episodes'] == 6  # 5 random starts + the fixed start
    planner = json.loads((out / 'planner.json').read_text())
    assert planner['map1_easy@0.1']['steps'] == 16
    assert not list(temp.glob('SB3-*')), 'the SB3 run left its logger folder in the temp dir'


def test_bench_rejects_an_unknown_map(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / 'bench' / 'bench.py'), '--maps', 'nope',
                           '--out', str(tmp_path)], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert "'nope' is not a map of the seed suite" in proc.stderr


def test_run_summary_reports_the_wall_time_of_the_first_solved_evaluation():
    from report import run_summary

    def row(episode, solved, wall_s):
        return {'episode': episode, 'env_steps': 100 * episode, 'success_rate': 1.0 if solved
                else 0.5, 'mean_length': 40.0, 'fixed_start_success': True,
                'fixed_start_length': 40, 'solved': solved, 'wall_s': wall_s}

    record = {'evaluations': [row(10, False, 3.0), row(20, True, 7.5), row(30, False, 11.0),
                              row(40, True, 15.0)], 'episodes': 40, 'env_steps': 4000}
    summary = run_summary(record)
    assert summary['first_solved_wall_s'] == 7.5   # the first >= 95 %, not the strict solve
    assert summary['solved_episode'] == 40
    record['evaluations'] = record['evaluations'][:1]
    assert run_summary(record)['first_solved_wall_s'] is None


def test_dfa_wrapper_matches_the_task_step_by_step():
    from automaton_monitor.task import Task
    from sb3_baseline import make_env

    task = Task.from_task_string('blue,green')
    env = make_env('map2_easy', task, max_episode_steps=40, random_start=False)
    obs, info = env.reset(seed=0)
    assert obs.shape == (6 + task.n_states,)
    assert obs[6 + task.initial] == 1.0 and obs[6:].sum() == 1.0
    u = info['dfa_state']
    rng = np.random.default_rng(0)
    for t in range(40):
        obs, reward, terminated, truncated, info = env.step(int(rng.integers(0, 5)))
        expected = task.step(u, info['colour_event'])
        assert reward == pytest.approx(expected.reward)
        assert terminated == expected.terminal
        u = expected.u_next
        assert obs[6 + u] == 1.0
        if terminated:
            break
    assert truncated or terminated
    assert truncated == (not terminated and t == 39)


def test_greedy_trace_follows_the_planner_to_the_goal(tmp_path):
    from crm_agent.checkpoint import load_checkpoint
    from crm_agent.dqn import DQNConfig
    from sapientino_train.headless_trainer import TrainerOptions, train

    # Any checkpoint will do: --follow-plan steps the planner's actions whatever the network
    # (this one without its buffer, for --coverage's error below).
    train(TrainerOptions(map='map1_easy', episodes=1, robots=1, max_episode_steps=10,
                         eval_every=0, eval_starts=1, run_dir=str(tmp_path / 'run'),
                         save_buffer=False, tensorboard=False, quiet=True),
          DQNConfig(learning_starts=0))
    checkpoint = tmp_path / 'run' / 'checkpoints' / 'last.pt'
    proc = subprocess.run([sys.executable, str(ROOT / 'bench' / 'greedy_trace.py'),
                           str(checkpoint), '--map', 'map1_easy', '--follow-plan',
                           '--resolution', '0.1'], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    assert lines[0] == 'planner: 16 steps from this start'
    steps = [line for line in lines if ' plan ' in line]
    assert len(steps) == 16
    assert lines[-1] == 'episode over after 16 steps: goal'
    # --failures: the same checkpoint (one training episode) fails most evaluation starts.
    proc = subprocess.run([sys.executable, str(ROOT / 'bench' / 'greedy_trace.py'),
                           str(checkpoint), '--map', 'map1_easy', '--failures'], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    listed, summary, values = proc.stdout.strip().splitlines()
    failed = json.loads(listed.split(': ', 1)[1].split(' (')[0])
    assert f'({len(failed)} of 101;' in listed and len(failed) > 50
    dithering = int(summary.split(': ')[1].split(' of ')[0])
    assert 0 <= dithering <= len(failed) and summary.endswith('DFA states at the end: [0]')
    assert values.startswith('largest greedy Q along the evaluation: ')
    assert 'its return bound 0.99;' in values  # map1_easy: one decision state, Phi = 0
    # --coverage: the stored experiences near each step of the planner's path.
    trace = [sys.executable, str(ROOT / 'bench' / 'greedy_trace.py'), '--map', 'map1_easy',
             '--follow-plan', '--resolution', '0.1']
    proc = subprocess.run([*trace, str(checkpoint), '--coverage', '0.1'], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and 'holds no replay buffer' in proc.stderr
    train(TrainerOptions(map='map1_easy', episodes=1, robots=1, max_episode_steps=10,
                         eval_every=0, eval_starts=1, run_dir=str(tmp_path / 'kept'),
                         save_buffer=True, tensorboard=False, quiet=True),
          DQNConfig(learning_starts=0))
    kept = tmp_path / 'kept' / 'checkpoints' / 'last.pt'
    buffer = load_checkpoint(kept).learner.buffer.transitions()
    assert buffer.size == 10
    lines = {}
    for tol in ('100', '0'):
        proc = subprocess.run([*trace, str(kept), '--coverage', tol], cwd=ROOT,
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr[-3000:]
        lines[tol] = [line for line in proc.stdout.splitlines() if ' plan ' in line]
    first_action = int(lines['100'][0].split(' plan ')[1].split()[0])
    # every feature within 100: all ten experiences (one decision state), those of the action
    assert lines['100'][0].endswith(f' buf 10/{int((buffer.action == first_action).sum())}')
    # within 0: only exact matches, and the planner's path is not where this episode went
    assert sum(line.endswith(' buf 0/0') for line in lines['0']) >= 14


def test_greedy_trace_value_report_flags_values_above_the_return_bounds():
    import importlib.util

    import numpy as np

    from crm_agent.return_bounds import ReturnBounds

    spec = importlib.util.spec_from_file_location('greedy_trace',
                                                  ROOT / 'bench' / 'greedy_trace.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    bounds = ReturnBounds(np.array([-2.0, -2.5], np.float32), np.array([0.99, 0.49], np.float32))
    steps = [(np.array([0.4, 0.6]), np.array([0, 1])), (np.array([30.0]), np.array([0]))]
    report = module.value_report(steps, bounds)
    assert report == ('largest greedy Q along the evaluation: 30 (DFA state 0), its return '
                      "bound 0.99; 2 of 3 steps valued above their DFA state's bound (by at "
                      'most 29)')
    assert module.value_report(steps[:1], None).endswith('the task gives no return bounds')


def test_clearance_optima_prints_a_row_per_map():
    proc = subprocess.run([sys.executable, str(ROOT / 'bench' / 'clearance_optima.py'),
                           '--maps', 'map1_easy', '--clearances', '0,0.3', '--resolution',
                           '0.1'], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    assert lines[0].startswith('| map | clearance 0 | clearance 0.3 |')
    assert lines[2].startswith('| map1_easy | 16 | 16 |')


def test_bench_dqn_overrides_reach_our_runs_and_guard_resume(tmp_path):
    out = tmp_path / 'bench'
    env = {**os.environ, 'OMP_NUM_THREADS': '1'}
    command = [sys.executable, str(ROOT / 'bench' / 'bench.py'), '--quick', '--configs', 'crm',
               '--out', str(out)]
    ours = ['--dqn', 'epsilon_end=0.2', '--dqn', 'hidden=8', '--random-start-speed', '0.5']

    def bench(*args):
        return subprocess.run([*command, *args], cwd=ROOT, env=env, capture_output=True,
                              text=True, timeout=120)

    proc = bench(*ours)
    assert proc.returncode == 0, proc.stderr[-3000:]
    record = json.loads((out / 'runs' / 'map1_easy_crm_s0.json').read_text())
    assert record['hyperparameters']['epsilon_end'] == 0.2
    assert record['hyperparameters']['hidden'] == 8
    assert record['random_start_speed'] == 0.5
    # Resuming with other hyperparameters would mix two configurations in one table.
    proc = bench('--resume', '--random-start-speed', '0.5')
    assert proc.returncode == 2
    assert 'other DQN hyperparameters' in proc.stderr
    # A run made before a field existed (not in its JSON) counts that field at its default.
    path = out / 'runs' / 'map1_easy_crm_s0.json'
    del record['hyperparameters']['idle_tolerance']
    path.write_text(json.dumps(record))
    proc = bench('--resume', *ours)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert 'bench: 0 runs (1 kept)' in proc.stdout
    # ... except a field whose default changed what the learner does: a run made before
    # bounded bootstrapping existed ran without it, so it is not this configuration.
    del record['hyperparameters']['bound_bootstrap']
    path.write_text(json.dumps(record))
    proc = bench('--resume', *ours)
    assert proc.returncode == 2
    assert 'other DQN hyperparameters' in proc.stderr
    # The share of moving starts is part of a run's configuration too; a run stored without
    # it started every episode at rest.
    record['hyperparameters']['bound_bootstrap'] = True
    path.write_text(json.dumps(record))
    proc = bench('--resume', *ours[:4])                    # the default share, 0
    assert proc.returncode == 2 and 'share of moving starts' in proc.stderr
    del record['random_start_speed']
    path.write_text(json.dumps(record))
    proc = bench('--resume', *ours[:4])
    assert proc.returncode == 0 and 'bench: 0 runs (1 kept)' in proc.stdout, proc.stderr[-3000:]
    proc = bench('--resume', *ours)
    assert proc.returncode == 2 and 'share of moving starts' in proc.stderr
    assert bench('--random-start-speed', '1.5').returncode == 2
    proc = subprocess.run([*command, '--dqn', 'epsilon_ned=0.2'], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert 'epsilon_ned' in proc.stderr


def test_lookahead_probe_at_horizon_0_is_the_plain_greedy_evaluation(tmp_path, capsys):
    import lookahead_probe
    from automaton_monitor.task import Task
    from crm_agent.checkpoint import load_checkpoint
    from crm_agent.dqn import DQNConfig
    from crm_agent.loop_breaker import rollout_policy
    from sapientino_train.evaluation import evaluate
    from sapientino_train.headless_trainer import TrainerOptions, train
    from sapientino_contract.maps import load_map

    result = train(TrainerOptions(map='map1_easy', episodes=4, robots=4, max_episode_steps=60,
                                  eval_every=0, eval_starts=2, run_dir=str(tmp_path),
                                  quiet=True, tensorboard=False),
                   DQNConfig(hidden=16, batch_size=16, learning_starts=20, lookahead=0))
    assert lookahead_probe.main([result.last_checkpoint, '--map', 'map1_easy', '--horizon', '0'
                                 ]) == 0
    row = json.loads(capsys.readouterr().out.splitlines()[0])
    loaded = load_checkpoint(result.last_checkpoint)
    plain = evaluate(rollout_policy(loaded.learner), load_map('map1_easy'),
                     Task.from_description(loaded.dfa_description))
    assert (row['success_rate'], row['fixed_start_length']) == (
        round(plain.success_rate, 4), plain.fixed_start_length)
    assert row['model'] == 'checkpoint'  # the trainer kept its map model
    assert lookahead_probe.main([result.last_checkpoint, '--map', 'map1_easy', '--horizon', '2',
                                 '--margin', 'inf', '--true-map']) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[0])['model'] == 'true map'


@pytest.fixture
def torch_threads():
    """Restores torch's thread count after a test that sets it."""
    import torch
    threads = torch.get_num_threads()
    yield torch
    torch.set_num_threads(threads)


def test_shield_eval_table_has_every_setting_of_every_checkpoint(tmp_path, capsys, torch_threads):
    import shield_eval
    from automaton_monitor.task import Task
    from crm_agent.checkpoint import load_checkpoint
    from crm_agent.dqn import DQNConfig
    from crm_agent.loop_breaker import rollout_policy
    from sapientino_train.evaluation import evaluate
    from sapientino_train.headless_trainer import TrainerOptions, train
    from sapientino_contract.maps import load_map

    out = tmp_path / 'bench_out'     # a bench.py folder: runs/<map>_<config>_s<seed>/
    # The trainer's thread count (train_headless and bench.py train at 1) and the evaluation
    # protocol shield_eval runs: 100 random starts, episodes of 500 steps.
    torch = torch_threads
    torch.set_num_threads(1)
    result = train(TrainerOptions(map='map1_easy', episodes=4, robots=4, max_episode_steps=500,
                                  eval_every=0, eval_starts=100,
                                  run_dir=str(out / 'runs' / 'map1_easy_crm_s0'), quiet=True,
                                  tensorboard=False),
                   DQNConfig(hidden=16, batch_size=16, learning_starts=20))
    (out / 'planner.json').write_text(json.dumps({'map1_easy@0.1': {'steps': 16}}))
    torch.set_num_threads(2)        # what a fresh process has on this machine's two cores
    assert shield_eval.main([result.last_checkpoint, '--horizons', '3', '0',
                             '--break-loops', 'on', 'off', '--lookaheads', '0', '3',
                             '--margins', '0.02', '--table']) == 0
    assert torch.get_num_threads() == 1
    text = capsys.readouterr().out
    rows = [json.loads(line) for line in text.splitlines() if line.startswith('{')]
    assert len(rows) == 8
    assert len({(r['shield'], r['break_loops'], r['lookahead']) for r in rows}) == 8
    # the stored settings act as the trainer's own evaluation does
    loaded = load_checkpoint(result.last_checkpoint)
    plain = evaluate(rollout_policy(loaded.learner), load_map('map1_easy'),
                     Task.from_description(loaded.dfa_description))
    stored = next(r for r in rows if (r['shield'], r['break_loops'], r['lookahead']) ==
                  (3, 'on', 3))
    assert (stored['success'], stored['fixed_start_length']) == (
        round(plain.success_rate, 3), plain.fixed_start_length)
    # at the trainer's thread count, so its numbers are the trainer's final evaluation's
    final = result.evaluations[-1]
    assert (stored['success'], stored['fixed_start_length']) == (
        round(final['success_rate'], 3), final['fixed_start_length'])
    assert abs(stored['mean_length'] - final['mean_length']) <= 0.05 + 1e-9   # rounded to 0.1
    table = text[text.index('| run |'):].splitlines()
    assert len(table) == 3 and table[0].count('shield ') == 8
    cells = table[2].strip('| ').split(' | ')
    assert cells[0] == 'map1_easy_crm_s0' and len(cells) == 9
    for row, cell in zip(rows, cells[1:]):
        fixed = (f"{row['fixed_start_length'] / 16:.2f} x" if row['fixed_start_success']
                 else 'fixed start failed')
        assert cell == f"{100 * row['success']:.0f} % / {row['failures']} / {fixed}"


def test_shield_cost_times_both_shields_and_restores_the_real_one(capsys):
    import shield_cost
    import crm_agent.shield as shield_module

    near = shield_module._near_boundary
    assert shield_cost.main(['--calls', '1']) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 12       # 3 speeds x 2 rounds x (before, after)
    assert {line.split(':')[1].split()[0] for line in lines} == {'before', 'after'}
    assert all(line.endswith('ms per call of 101 robots') for line in lines)
    assert shield_module._near_boundary is near


def test_bench_runs_the_generated_suite(tmp_path):
    """--suite generated: a generated map (file + task with a failure state) trains, the
    planner's optimum is of its task, and the tables report greedy failure entries."""
    out = tmp_path / 'bench'
    env = {**os.environ, 'OMP_NUM_THREADS': '1'}
    proc = subprocess.run([sys.executable, str(ROOT / 'bench' / 'bench.py'), '--quick',
                           '--suite', 'generated', '--maps', 'gen03_9x5_never3',
                           '--configs', 'crm', '--out', str(out)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = (out / 'results.md').read_text()
    for needle in ('| gen03_9x5_never3 | ours + CRM |', '### Issue 21 targets',
                   '`G(!yellow) & F(blue & X F red)`', 'no failure state entered',
                   '<= 1.3 x optimum'):
        assert needle in results, needle
    record = json.loads((out / 'runs' / 'gen03_9x5_never3_crm_s0.json').read_text())
    assert record['task'] == 'G(!yellow) & F(blue & X F red)'
    assert 'failure_rate' in record['evaluations'][-1]
    suite = json.loads((ROOT / 'bench' / 'generated_suite' / 'suite.json').read_text())
    entry = next(e for e in suite['maps'] if e['name'] == 'gen03_9x5_never3')
    planner = json.loads((out / 'planner.json').read_text())
    assert planner['gen03_9x5_never3@0.1']['steps'] == entry['planner_steps']
    # bench/compare_runs.py on that folder against a copy whose run solved nothing and whose
    # final policy entered a failure state from 2 starts: one row, before -> after, and counts
    before = tmp_path / 'before'
    shutil.copytree(out, before)
    old = json.loads((before / 'runs' / 'gen03_9x5_never3_crm_s0.json').read_text())
    for row in old['evaluations']:
        row['solved'] = False
    old['evaluations'][-1]['failures'] = 2
    (before / 'runs' / 'gen03_9x5_never3_crm_s0.json').write_text(json.dumps(old))
    proc = subprocess.run([sys.executable, str(ROOT / 'bench' / 'compare_runs.py'), str(before),
                           str(out)], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [line for line in proc.stdout.splitlines() if line.startswith('| gen03_9x5_never3 |')]
    assert len(rows) == 1
    cells = [cell.strip() for cell in rows[0].split('|')[1:-1]]
    assert cells[1] == '0'
    assert cells[2] == f'not solved -> **{record["solved_from_episode"] or "not solved"}**'
    assert cells[6] == f'2 -> {record["evaluations"][-1]["failures"]}'
    assert '- Solved: 0 -> ' in proc.stdout
    assert 'of 1 failure-state runs' in proc.stdout
    assert 'Final policies that entered a failure state: 1 -> ' in proc.stdout


def test_shield_eval_values_by_the_prior_alone_whatever_the_network(tmp_path, capsys,
                                                                   torch_threads):
    """``--values prior``: the evaluation is the map model's plan, the same with any weights."""
    import shield_eval
    from automaton_monitor.task import Task
    from crm_agent.checkpoint import load_checkpoint
    from crm_agent.dqn import DQNConfig
    from crm_agent.loop_breaker import rollout_policy
    from sapientino_train.evaluation import evaluate
    from sapientino_train.headless_trainer import TrainerOptions, train
    from sapientino_contract.maps import load_map

    torch = torch_threads
    torch.set_num_threads(1)
    out = tmp_path / 'bench_out'
    result = train(TrainerOptions(map='map2_easy', episodes=4, robots=4, max_episode_steps=100,
                                  eval_every=0, eval_starts=2,
                                  run_dir=str(out / 'runs' / 'map2_easy_crm_s0'), quiet=True,
                                  tensorboard=False),
                   DQNConfig(hidden=16, batch_size=16, learning_starts=20))
    assert shield_eval.main([result.last_checkpoint, '--horizons', '3',
                             '--values', 'prior', 'prior-leaves']) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()
            if line.startswith('{')]
    assert [r['values'] for r in rows] == ['prior', 'prior-leaves']

    # the same checkpoint with other weights: the prior alone acts the same
    loaded = load_checkpoint(result.last_checkpoint)
    learner = loaded.learner
    with torch.no_grad():
        for net in (learner.q_net, learner.policy_net):
            for parameter in net.parameters():
                parameter.normal_()
    if learner._policy_views is not None:     # the numpy copy greedy acting reads
        from crm_agent.network import flatten_parameters
        learner._policy_flat, learner._policy_views = flatten_parameters(learner.policy_net)
    obs = np.zeros((3, learner.q_net.obs_dim), dtype=np.float32)
    before = learner.policy_values(obs, np.zeros(3, dtype=np.int64))
    shield_eval.value_by(learner, 'prior')
    values = learner.policy_values(obs, np.zeros(3, dtype=np.int64))
    assert np.all(values == values[:, :1])            # every action of a state ties
    assert not np.allclose(values, before)
    task = Task.from_description(loaded.dfa_description)
    again = evaluate(rollout_policy(learner), load_map('map2_easy'), task)
    prior_row = rows[0]
    assert (prior_row['success'], prior_row['fixed_start_length']) == (
        round(again.success_rate, 3), again.fixed_start_length)
    assert abs(prior_row['mean_length'] - again.mean_length) <= 0.05 + 1e-9


def test_sigterm_ends_the_runs_of_every_worker(tmp_path):
    """``kill PID`` of a two-worker benchmark stops its workers too, as Ctrl-C does (they used
    to train their runs to the end, then wait for good)."""
    import signal
    import time

    out = tmp_path / 'bench'
    env = {**os.environ, 'OMP_NUM_THREADS': '1'}
    proc = subprocess.Popen([sys.executable, str(ROOT / 'bench' / 'bench.py'), '--maps',
                             'map1_easy', '--configs', 'crm', '--seeds', '2', '--workers', '2',
                             '--out', str(out)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, start_new_session=True)
    group = proc.pid
    try:
        logs = [out / 'runs' / f'map1_easy_crm_s{seed}' / 'episodes.csv' for seed in (0, 1)]
        deadline = time.monotonic() + 90
        while not all(p.is_file() and p.read_text().count('\n') > 1 for p in logs):
            assert proc.poll() is None, proc.stdout.read().decode()[-3000:]
            assert time.monotonic() < deadline, 'the workers did not start training'
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 128 + signal.SIGTERM
        deadline = time.monotonic() + 15
        while True:               # every process of the benchmark's group is gone
            try:
                os.killpg(group, 0)
            except ProcessLookupError:
                break
            assert time.monotonic() < deadline, 'a worker outlived the benchmark'
            time.sleep(0.2)
        assert not list((out / 'runs').glob('*.json'))   # no run was written as finished
    finally:
        try:
            os.killpg(group, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=10)


def test_value_drift_prints_the_values_at_each_evaluation(tmp_path):
    """bench/value_drift.py, as its docstring runs it: one JSON line per evaluation with the
    policy's and the prior's values at the cells asked for; a wall cell is refused by name."""
    script = str(ROOT / 'bench' / 'value_drift.py')
    env = {**os.environ, 'OMP_NUM_THREADS': '1'}
    proc = subprocess.run([sys.executable, script, 'map1_easy', '--episodes', '20',
                           '--dfa-state', '0', '--cells', '1,1', '3,2'], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith('{')]
    # every 10 episodes (the first once 10 have finished: robots finishing together may make it
    # 11) and at the end of the 20
    episodes = [line['episode'] for line in lines]
    assert len(episodes) == 2 and 10 <= episodes[0] < 20 and episodes[1] == 20, episodes
    for line in lines:
        assert line['cells'] == ['1,1', '3,2']
        assert len(line['q']) == len(line['prior']) == 2
        assert line['model_version'] > 0          # the model learned colours on the way
        # the prior of map1_easy's two-colour task: positive next to the colours
        assert all(-1.0 < v < 1.0 for v in line['q'] + line['prior'])
    from sapientino_contract.maps import load_map
    grid = load_map(str(ROOT / 'bench' / 'generated_suite' / 'gen07_12x10_never3.txt'))
    wall = next((c, r) for r in range(grid.rows) for c in range(grid.cols)
                if grid.blocked_grid[r][c])
    proc = subprocess.run([sys.executable, script, 'gen07_12x10_never3', '--cells',
                           f'{wall[0]},{wall[1]}'], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2
    assert f'cell {wall[0]},{wall[1]} is not a free cell of gen07_12x10_never3' in proc.stderr
    proc = subprocess.run([sys.executable, script, 'map1_easy', '--later-starts', '1.5',
                           '--cells', '1,1'], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2
    assert '--later-starts must be a share in [0, 1], got 1.5' in proc.stderr


def test_later_starts_reach_the_runs_and_their_records(tmp_path):
    out = tmp_path / 'bench'
    env = {**os.environ, 'OMP_NUM_THREADS': '1'}
    script = str(ROOT / 'bench' / 'bench.py')
    proc = subprocess.run([sys.executable, script, '--quick', '--maps', 'map2_easy', '--configs',
                           'crm', '--later-starts', '0.5', '--out', str(out)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    record = json.loads((out / 'runs' / 'map2_easy_crm_s0.json').read_text())
    assert record['later_starts'] == 0.5
    # --resume keeps it only for the same share
    again = subprocess.run([sys.executable, script, '--quick', '--maps', 'map2_easy', '--configs',
                            'crm', '--resume', '--out', str(out)], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 2 and '--later-starts' in again.stderr
    bad = subprocess.run([sys.executable, script, '--later-starts', '2', '--out', str(out)],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    assert '--later-starts must be a share in [0, 1], got 2.0' in bad.stderr
