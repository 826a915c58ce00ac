"""crm_agent.run_outputs: what an agent_node run writes per episode and at its end, without
ROS (a run built by agent_setup.build_agent on a real task, rows handed in)."""

from __future__ import annotations

import csv
import json
from types import SimpleNamespace

import torch

from automaton_monitor.task import Task
from crm_agent.agent_options import AgentOptions
from crm_agent.agent_setup import build_agent
from crm_agent.checkpoint import load_checkpoint
from crm_agent.dqn import DQNConfig
from crm_agent.latched_inputs import LatchedInputs
from crm_agent.realtime_learning import TickClock
from crm_agent.run_outputs import RunOutputs
from crm_agent.run_report import episode_row
from sapientino_contract.features import Extent

torch.set_num_threads(1)
DESCRIPTION = Task.from_task_string('blue,green').to_description()
EXTENT = Extent(7, 5)


def outputs(tmp_path, checkpoint=None, **options):
    o = AgentOptions(run_dir=str(tmp_path), **options)
    run = build_agent(o, DQNConfig(), DESCRIPTION, EXTENT, None, None, {})
    inputs = LatchedInputs(EXTENT, o.v_max, gamma=0.99)
    inputs.on_description('', json.dumps(DESCRIPTION))
    lines = []
    return run, RunOutputs(o, run, inputs, checkpoint, TickClock(o.control_period),
                           lines.append), lines


def row(number: int, greedy: bool, success: bool = False) -> dict:
    return episode_row(number, '', 0, 0, 5, -1.0, success, 0.0 if greedy else 1.0, greedy, 0.5)


def rows(path) -> list[dict]:
    with open(path, newline='') as f:
        return list(csv.DictReader(f))


def test_real_time_training_checkpoints_evaluates_and_summarises(tmp_path):
    run, out, lines = outputs(tmp_path, lockstep=False, episodes=4, checkpoint_every=2,
                              eval_episodes=1)
    last = tmp_path / 'checkpoints' / 'last.pt'
    schedule = run.realtime.schedule
    for number in (1, 2):
        schedule.next()
        schedule.finish(False)
        out.episode_over(row(number, greedy=False))
        assert last.exists() == (number == 2)                   # every 2 training episodes
    saved = load_checkpoint(last)
    assert saved.metadata['source'] == 'agent_node' and saved.metadata['robots'] == ['']
    out.episode_over(row(1, greedy=True, success=True))
    assert len(rows(tmp_path / 'episodes.csv')) == 3
    evaluation = rows(tmp_path / 'evaluations.csv')
    assert len(evaluation) == 1 and float(evaluation[0]['success_rate']) == 1.0
    assert len(lines) == 3 and lines[0].startswith('control: 0 ticks, 0 missed deadlines')
    assert out.finished_train == 2
    summary = out.finish(interrupted=True, aborted=1)
    assert summary['checkpoint'] == str(last) and summary['interrupted'] is True
    assert summary['episodes'] == 2 and summary['restarted_episodes'] == 1
    assert summary['control']['control_ticks'] == 0 and summary['dropped_records'] == 0
    assert json.loads((tmp_path / 'summary.json').read_text()) == summary


def test_an_evaluation_saves_nothing_and_names_the_checkpoint_it_drove(tmp_path):
    run, out, lines = outputs(tmp_path, SimpleNamespace(path='/robots/policy.pt'),
                              mode='eval', episodes=2, checkpoint_every=1)
    out.episode_over(row(1, greedy=True, success=True))
    out.episode_over(row(2, greedy=True))
    assert out.save() is None and not (tmp_path / 'checkpoints').exists()
    assert not (tmp_path / 'evaluations.csv').exists() or not rows(tmp_path / 'evaluations.csv')
    summary = out.finish(interrupted=False, aborted=0)
    assert summary['checkpoint'] == '/robots/policy.pt' and summary['episodes'] == 2
    assert summary['greedy_success_rate'] == 0.5 and 'control' not in summary
    assert lines == []


def test_the_transition_log_is_closed_at_the_end(tmp_path):
    run, out, _ = outputs(tmp_path, record_transitions=True)
    transitions = run.transition_file
    assert transitions is not None and not transitions.closed
    out.finish(interrupted=False, aborted=0)
    assert transitions.closed and out.transition_file is None
