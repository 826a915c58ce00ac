"""Learning in real time through the graph (``agent_node mode:=train lockstep:=false``).

The robot is examples/third_party_robot.py (its own odometry rate, model time x 20, colour
events on entry only, no ``reset`` service) or ``sim_node mode:=realtime`` (which offers
``reset``); the monitor runs in ``realtime`` mode. What a policy learned is measured by the
evaluation protocol (sapientino_train.evaluation: greedy from the fixed start and 100 random
starts of the contract's model, which the example robot implements) on the checkpoint the run
saved -- the example robot cannot be put at a random start.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from automaton_monitor.task import Task
from crm_agent.checkpoint import load_checkpoint
from crm_agent.dqn import DQNConfig
from crm_agent.learner import Learner
from sapientino_contract.dynamics import Dynamics
from sapientino_contract.features import OBS_DIM
from sapientino_contract.maps import load_map
from sapientino_launch.process_group import ros_args
from sapientino_train.evaluation import evaluate

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / 'examples' / 'third_party_robot.py'
MAPS = ROOT / 'src' / 'sapientino_sim' / 'maps'
STEP_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
STARTUP_TIMEOUT = 60.0
# 20 model seconds per wall second and a command every 0.05 s: one command per model second,
# the step the contract's actions are made for; the robot integrates at 40 Hz (half-steps).
TIME_SCALE, ROBOT_RATE, CONTROL_PERIOD = 20, 40, 0.05


def start_robot(g, map_name: str, reset: str = 'none'):
    return g.start_python('third_party_robot', str(EXAMPLE), [
        '--map-file', str(MAPS / f'{map_name}.txt'), '--rate', str(ROBOT_RATE),
        '--time-scale', str(TIME_SCALE), '--reset', reset])


def start_sim(g, map_name: str, random_start: bool = True):
    """``sim_node mode:=realtime`` integrating like the example robot: a model step of
    ``TIME_SCALE / ROBOT_RATE`` model seconds every ``1 / ROBOT_RATE`` s (a simulator stepped
    at the control rate itself aliases against the agent's timer: a command is sometimes
    applied twice and the next one never)."""
    return g.start_node('sim_node', 'sapientino_sim', 'sim_node', ros_args(params={
        'map': map_name, 'mode': 'realtime', 'rate': float(ROBOT_RATE),
        'dt': TIME_SCALE / ROBOT_RATE, 'random_start': random_start}))


def start_monitor(g, task: str):
    g.start_node('monitor_node', 'automaton_monitor', 'monitor_node', ros_args(params={
        'task': task, 'mode': 'realtime'}))


def start_agent(g, run_dir: Path, map_name: str, **params):
    grid = load_map(map_name)
    return g.start_node('agent_node', 'crm_agent', 'agent_node', ros_args(params={
        'mode': 'train', 'lockstep': False, 'control_period': CONTROL_PERIOD,
        'odom_timeout': 0.5, 'map_width': grid.cols, 'map_height': grid.rows,
        'run_dir': str(run_dir), **params}))


def wait_exit(g, agent, timeout: float) -> dict:
    g.spin_until(lambda: not agent.alive(), timeout=timeout, what='agent_node to finish')
    log = agent.log_path.read_text(errors='replace')
    assert agent.popen.returncode == 0, log[-4000:]
    return json.loads((Path(agent_run_dir(agent)) / 'summary.json').read_text())


def agent_run_dir(agent) -> str:
    argv = agent.popen.args
    return next(a.split(':=', 1)[1] for a in argv if a.startswith('run_dir:='))


def success_rate(learner: Learner, task: Task, map_name: str) -> float:
    learner.lookahead = None   # real time acts plainly greedy
    return evaluate(lambda obs, u: learner.act(obs, u, greedy=True), load_map(map_name),
                    task, Dynamics()).success_rate


def test_training_from_scratch_in_real_time_on_a_third_party_robot(ros_graph, tmp_path):
    """map1_easy, task blue; the robot's own ``reset`` puts it on a random free cell
    (``episode_reset`` auto = service). What is checked is the learning machinery through the
    graph within test time: one stored experience per tick and decision state, gradient steps
    between ticks keeping up with the schedule on a loaded machine, the greedy evaluations
    through the robot, the timing report and a checkpoint that changed its greedy actions.
    How well it learns: the next test (150 episodes)."""
    g = ros_graph
    start_robot(g, 'map1_easy', reset='random')
    start_monitor(g, 'blue')
    agent = start_agent(g, tmp_path / 'run', 'map1_easy', episodes=12, max_episode_steps=60,
                        learning_starts=100, eval_every=6, seed=0)
    summary = wait_exit(g, agent, timeout=STARTUP_TIMEOUT + 240)
    assert summary['episodes'] == 12 and summary['greedy_episodes'] == 2, summary
    steps = summary['env_steps']
    assert steps >= 12, summary
    assert summary['replay_buffer'] == steps          # task blue: one decision state
    due = 2 * (steps - 100 + 1)                        # gradient_steps 2 from learning_starts
    assert summary['updates'] >= 0.5 * due, summary   # learning keeps up, most of it
    control = summary['control']
    assert control['control_ticks'] >= steps, control
    assert {'missed_deadlines', 'missed_deadlines_after_learning',
            'max_tick_interval_s', 'learning_s'} <= control.keys()
    assert summary['misaligned_steps'] == 0, summary
    trained = load_checkpoint(summary['checkpoint'])
    assert trained.learner.env_steps == steps and len(trained.learner.buffer) == steps
    initial = Learner(OBS_DIM, 2, DQNConfig(), 0)
    obs = trained.learner.buffer.transitions().obs[:200]
    u = np.zeros(len(obs), dtype=np.int64)
    changed = (trained.learner.act(obs, u, greedy=True) != initial.act(obs, u, greedy=True))
    # How far it moves in a few hundred real-time ticks depends on the machine's load (9.5 %
    # and more of these states seen); that it moved at all is what this test can hold.
    assert changed.mean() > 0.02, 'the greedy policy did not change'


@pytest.mark.parametrize('robot,map_name,task,episodes,max_steps', [
    ('example', 'map1_easy', 'blue', 150, 80),
    ('example', 'map2_easy', 'blue,green', 100, 120),
    ('sim', 'map1_easy', 'blue', 150, 80),
])
@pytest.mark.timeout(1200)
def test_real_time_training_from_scratch_reaches_90_percent(ros_graph, tmp_path, robot, map_name,
                                                            task, episodes, max_steps):
    """The issue's bar, the way bench/realtime_train.py runs it (BENCHMARKS.md, "Real-time
    training"): episodes from random free cells through the example robot or ``sim_node
    mode:=realtime`` (integrating as the robot does: a model step of ``dt`` 0.5 every 1/40 s),
    then the saved checkpoint greedy (plainly, as in real time) from the evaluation protocol's
    101 starts. About 400 s per run. The benchmark's learning curves (BENCHMARKS.md) first
    reached 90 % after 30-90 episodes, and 98-100 % at the end of 150 (map1_easy) and 200
    (map2_easy, 100 % from episode 50 on) episodes."""
    g = ros_graph
    if robot == 'sim':
        start_sim(g, map_name)
    else:
        start_robot(g, map_name, reset='random')
    start_monitor(g, task)
    agent = start_agent(g, tmp_path / 'run', map_name, episodes=episodes,
                        max_episode_steps=max_steps, learning_starts=200, eval_every=10,
                        eval_episodes=1, seed=0)
    # every episode to its time limit, plus 30 % for the resets and a loaded machine
    summary = wait_exit(g, agent, timeout=STARTUP_TIMEOUT + 1.3 * episodes * max_steps
                        * CONTROL_PERIOD)
    assert summary['episodes'] == episodes and summary['misaligned_steps'] == 0, summary
    trained = load_checkpoint(summary['checkpoint'])
    task_ = Task.from_description(trained.dfa_description)
    rate = success_rate(trained.learner, task_, map_name)
    assert rate >= 0.9, (rate, summary)


def test_hold_and_wait_until_the_operator_resumes(ros_graph, tmp_path):
    """``episode_reset:=hold``: after an episode the agent publishes zero Twists until an
    operator calls its ``resume_episode`` service; then the next episode drives."""
    g = ros_graph
    resume = g.node.create_client(Trigger, 'resume_episode')
    commands = g.collect(Twist, 'cmd_vel', STEP_QOS)
    start_robot(g, 'map1_easy')
    start_monitor(g, 'blue')
    agent = start_agent(g, tmp_path / 'run', 'map1_easy', episodes=2, max_episode_steps=5,
                        episode_reset='hold', learning_starts=10_000)
    g.spin_until(lambda: 'holding still until' in agent.log_path.read_text(errors='replace'),
                 timeout=STARTUP_TIMEOUT, what='the first episode to end and the agent to hold')
    held_from = len(commands)
    g.spin_until(lambda: len(commands) >= held_from + 10, what='ten commands while holding')
    assert all(m.linear.x == 0.0 and m.angular.z == 0.0 for m in commands[held_from:])
    assert agent.alive()
    response = g.call(resume, Trigger.Request())
    assert response.success, response.message
    assert not g.call(resume, Trigger.Request()).success      # not holding any more
    summary = wait_exit(g, agent, timeout=60)
    assert summary['episodes'] == 2 and summary['env_steps'] == 10, summary


def test_fine_tuning_a_headless_checkpoint_in_real_time(ros_graph, tmp_path):
    """A map3_hard policy trained headless (its checkpoint holds the replay buffer, the
    trainer's default) goes on learning through the third-party robot: counters, optimiser and
    buffer continue, it still reaches the goal through the robot, and from the evaluation
    starts it keeps >= 90 % (the issue's bar; without the buffer the same fine-tuning fell to
    55 %, BENCHMARKS.md)."""
    from sapientino_train.headless_trainer import TrainerOptions, train

    result = train(TrainerOptions(map='map3_hard', episodes=60, seed=0, run_dir=str(
        tmp_path / 'headless'), tensorboard=False, quiet=True), DQNConfig())
    trained = Path(result.best_checkpoint)
    headless = load_checkpoint(trained)
    task = Task.from_description(headless.dfa_description)
    before = success_rate(headless.learner, task, 'map3_hard')
    assert before >= 0.9 and len(headless.learner.buffer) > 0, before
    g = ros_graph
    start_robot(g, 'map3_hard', reset='random')
    start_monitor(g, 'blue,red,green')
    agent = start_agent(g, tmp_path / 'run', 'map3_hard', episodes=12, max_episode_steps=150,
                        checkpoint=str(trained), eval_every=6, eval_episodes=1)
    summary = wait_exit(g, agent, timeout=STARTUP_TIMEOUT + 300)
    log = agent.log_path.read_text(errors='replace')
    assert f'loaded {trained}' in log and 'holds no replay buffer' not in log
    tuned = load_checkpoint(summary['checkpoint'])
    assert summary['env_steps'] == tuned.learner.env_steps > headless.learner.env_steps
    assert tuned.learner.updates > headless.learner.updates
    assert len(tuned.learner.buffer) > len(headless.learner.buffer)
    assert summary['greedy_episodes'] == 2 and summary['greedy_success_rate'] == 1.0, summary
    after = success_rate(tuned.learner, task, 'map3_hard')
    assert after >= 0.9, (before, after)


def test_sim_node_in_realtime_mode_trains_with_its_reset_service(ros_graph, tmp_path):
    """``sim_node mode:=realtime`` offers ``reset``: every episode starts from its start
    cell (``episode_reset`` auto = service)."""
    g = ros_graph
    start_sim(g, 'map1_easy', random_start=False)
    odoms = g.collect(Odometry, 'odom', STEP_QOS)
    g.spin_until(lambda: odoms, timeout=STARTUP_TIMEOUT, what='the simulator up')
    start_monitor(g, 'blue')
    agent = start_agent(g, tmp_path / 'run', 'map1_easy', episodes=3, max_episode_steps=12,
                        learning_starts=20, eval_every=0)
    summary = wait_exit(g, agent, timeout=STARTUP_TIMEOUT + 60)
    assert summary['episodes'] == 3 and summary['updates'] > 0, summary
    start = odoms[0].pose.pose.position
    back = sum(1 for a, b in zip(odoms, odoms[1:])
               if (a.pose.pose.position.x, a.pose.pose.position.y) != (start.x, start.y)
               and (b.pose.pose.position.x, b.pose.pose.position.y) == (start.x, start.y))
    assert back >= 2, 'the robot was not put back to its start between episodes'
