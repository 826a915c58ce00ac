"""agent_node: lockstep pairing (core, scrambled arrival order) and real processes over DDS.

The end-to-end tests start sim_node, monitor_node and agent_node as separate processes on an
isolated domain, train a few hundred steps, and prove that every stored transition is exactly
aligned: the colour events and odometry the test itself recorded are replayed through the DFA
and compared with each real transition the agent stored.
"""

import csv
import json
import signal

import numpy as np
import pytest
import torch

from sapientino_contract.dfa_step import DfaStep
from crm_agent.dqn import DQNConfig
from crm_agent.learner import Learner
from crm_agent.lockstep import Act, EpisodeOver, LockstepAgent, Odometry, Phase, RobotLockstep
from sapientino_contract.features import OBS_DIM, Extent
from transition_replay import check_episode, features_of

torch.set_num_threads(1)

# -- core: pairing by step index, whatever the arrival order across topics ---------------------

N_STATES = 3  # 0 start, 1 blue seen, 2 goal; symbols: '' , blue, green
NEXT = {0: {'': 0, 'blue': 1, 'green': 0}, 1: {'': 1, 'blue': 1, 'green': 2}}


def record(episode, step, u, event):
    table = []
    for u_bar in range(N_STATES):
        v = NEXT.get(u_bar, {}).get(event, u_bar)
        table.append([v, 1.0 if v == 2 and u_bar != 2 else -0.01, float(v == 2), float(v == 2)])
    v = NEXT[u][event]
    return DfaStep(episode, step, u, v, table[u][1], v == 2, v == 2, np.array(table))


def odom(k):
    return Odometry(np.full(OBS_DIM, k, dtype=np.float32), v=0.1 * k)


def test_pairing_is_by_index_not_arrival_order():
    learner = Learner(OBS_DIM, N_STATES, DQNConfig(learning_starts=10_000), seed=0)
    logged = []
    agent = LockstepAgent(learner, np.array([0, 1]), use_crm=True, max_episode_steps=50,
                          train=True, episodes=1, transition_log=logged.append)
    assert agent.next_episode() is False
    robot = RobotLockstep('r')
    robot.begin_reset()
    robot.on_record(record(4, 0, 0, ''))          # a stale record of another episode
    robot.monitor_reset_done(5)
    robot.on_odometry(odom(0))                    # odometry #0 before the reset response
    assert robot.take_ready() is None
    robot.on_record(record(5, 0, 0, ''))
    assert robot.take_ready() is None             # still resetting: response not seen yet
    robot.sim_reset_done()
    events = ['', '', 'blue', '', 'green']
    u = 0
    outcomes = []
    step0 = robot.take_ready()
    outcomes.append(agent.process(robot, step0))
    for k, event in enumerate(events[1:], start=1):
        # Alternate which half arrives first; a record from the old episode is interleaved.
        rec = record(5, k, u, event)
        if k % 2:
            robot.on_record(rec)
            robot.on_record(record(4, k, 0, 'green'))
            assert robot.take_ready() is None
            robot.on_odometry(odom(k))
        else:
            robot.on_odometry(odom(k))
            assert robot.take_ready() is None
            robot.on_record(rec)
        step = robot.take_ready()
        assert step.index == k and step.record.step == k
        np.testing.assert_array_equal(step.odometry.features, odom(k).features)
        outcomes.append(agent.process(robot, step))
        u = rec.next_dfa_state
    assert all(isinstance(o, Act) for o in outcomes[:-1])
    assert isinstance(outcomes[-1], EpisodeOver) and outcomes[-1].row['success']
    assert robot.phase == Phase.OVER and agent.misaligned == 0
    assert robot.dropped_records >= 2
    assert [row['step'] for row in logged] == [1, 2, 3, 4]
    assert [row['dfa_state'] for row in logged] == [0, 0, 1, 1]
    assert [row['next_dfa_state'] for row in logged] == [0, 1, 1, 2]
    assert [row['obs'].split()[0] for row in logged] == ['0', '1', '2', '3']
    assert [row['next_obs'].split()[0] for row in logged] == ['1', '2', '3', '4']
    assert learner.env_steps == 4 and len(learner.buffer) == 4 * 2  # CRM: 2 decision states
    assert [a.action for a in outcomes[:-1]] == [int(r['action']) for r in logged]


def test_schedule_interleaves_greedy_evaluations():
    learner = Learner(OBS_DIM, N_STATES, DQNConfig(), seed=0)
    agent = LockstepAgent(learner, np.array([0, 1]), True, 10, train=True, episodes=4,
                          eval_every=2, eval_episodes=1)
    kinds = []
    robot = RobotLockstep('r')
    while (greedy := agent.next_episode()) is not None:
        kinds.append(greedy)
        robot.greedy = greedy
        agent._finish(robot)
    assert kinds == [False, False, True, False, False, True]
    assert agent.all_started and learner.episodes == 4


# -- real processes ----------------------------------------------------------------------------

def _graph_with_recorders(g, sim_params, task='blue,green'):
    from nav_msgs.msg import Odometry as OdometryMsg
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from sapientino_launch.process_group import ros_args

    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    g.start_node('sim_node', 'sapientino_sim', 'sim_node',
                 ros_args(params={'mode': 'lockstep', **sim_params}))
    g.start_node('monitor_node', 'automaton_monitor', 'monitor_node',
                 ros_args(params={'task': task, 'mode': 'lockstep'}))
    colours = g.collect(String, 'colour', qos)
    odoms = g.collect(OdometryMsg, 'odom', qos)
    g.spin_until(lambda: g.node.count_publishers('colour') >= 1
                 and g.node.count_publishers('odom') >= 1
                 and g.node.count_publishers('dfa/step') >= 1, what='sim and monitor up')
    return colours, odoms


def _start_agent(g, tmp_path, name='agent_node', **params):
    from sapientino_launch.process_group import ros_args

    base = {'mode': 'train', 'run_dir': str(tmp_path / 'run'), 'seed': 3,
            'record_transitions': True, 'eval_every': 0}
    base.update(params)
    return g.start_node(name, 'crm_agent', 'agent_node', ros_args(params=base))


def _wait_exit(g, proc, timeout=90.0):
    g.spin_until(lambda: not proc.alive(), timeout=timeout, what=f'{proc.name} to exit')
    return proc.popen.returncode


def test_lockstep_training_through_dds_is_aligned_and_learns(ros_graph, tmp_path):
    from automaton_monitor.task import Task

    from crm_agent.checkpoint import load_checkpoint

    g = ros_graph
    colours, odoms = _graph_with_recorders(g, {'map': 'map2_easy', 'random_start': True,
                                               'seed': 5})
    agent = _start_agent(g, tmp_path, episodes=3, max_episode_steps=80, learning_starts=40,
                         batch_size=32, hidden=16, gradient_steps=1, lookahead=2)
    code = _wait_exit(g, agent)
    log = agent.log_path.read_text(errors='replace')
    assert code == 0, log
    assert "look 2 steps ahead through the map topic's walls" in log
    run = tmp_path / 'run'
    summary = json.loads((run / 'summary.json').read_text())
    rows = list(csv.DictReader((run / 'transitions.csv').open()))
    checkpoint = load_checkpoint(run / 'checkpoints' / 'last.pt')
    description = checkpoint.dfa_description
    task = Task.from_description(description)
    decision = int((~task.is_terminal_state).sum())

    # Learning happened: a few hundred steps, CRM multiples in the buffer, weights moved.
    assert summary['episodes'] == 3 and summary['misaligned_steps'] == 0
    assert summary['env_steps'] == len(rows) > 100
    assert summary['replay_buffer'] == summary['env_steps'] * decision
    assert summary['updates'] == summary['env_steps'] - 40 + 1
    # The learner clipped to the bounds of the monitor's reward, and said so.
    assert 'return bounds per DFA state: 0: [-2, 0.99], 1: [-2.5, 0.49]' in log
    np.testing.assert_allclose(checkpoint.learner.return_bounds.high[:2], [0.99, 0.49],
                               atol=1e-6)
    # The map model: the map topic's walls, and what entering each cell gave, learned from
    # the monitor's records -- in agreement with the map wherever a robot went.
    from sapientino_contract.maps import load_map

    grid = load_map('map2_easy')
    model = checkpoint.map_model
    assert checkpoint.learner.lookahead is not None
    assert (model.walls == grid.blocked_grid).all()
    seen = np.argwhere(model.symbols >= 0)
    assert len(seen) > 5
    for row, col in seen:
        want = task.symbol_index(grid.colour_at(col, row))
        assert (task.next_state[:, model.symbols[row, col]] == task.next_state[:, want]).all()
    initial = Learner(OBS_DIM, task.n_states, checkpoint.learner.config, seed=3)
    assert not torch.equal(initial.q_net.w1, checkpoint.learner.q_net.w1)
    assert len(checkpoint.learner.buffer) == summary['replay_buffer']

    # Alignment proof: split the recorded streams into episodes (L steps = L + 1 messages),
    # replay the colour events through the DFA and compare with every stored transition.
    episodes = {}
    for row in rows:
        episodes.setdefault(int(row['monitor_episode']), []).append(row)
    assert len(episodes) == 3
    g.spin_until(lambda: len(colours) == len(odoms) == sum(len(e) + 1
                                                          for e in episodes.values()),
                 what='every colour and odom message recorded')
    extent = Extent(9, 4)
    offset = 0
    for number in sorted(episodes):
        steps = episodes[number]
        events = [m.data for m in colours[offset:offset + len(steps) + 1]]
        features = [features_of(m, extent) for m in odoms[offset:offset + len(steps) + 1]]
        offset += len(steps) + 1
        check_episode(task, steps, events, features, decision, max_episode_steps=80)


def test_ctrl_c_saves_the_checkpoint_and_exits_cleanly(ros_graph, tmp_path):
    g = ros_graph
    _graph_with_recorders(g, {'map': 'map2_easy'})
    agent = _start_agent(g, tmp_path, episodes=1000, record_transitions=False,
                         learning_starts=20, hidden=16, max_episode_steps=60)
    g.spin_until(lambda: 'agent_node: train ' in agent.log_path.read_text(errors='replace'),
                 timeout=60, what='a first finished episode')
    # Lockstep counts every odometry message as a step: its subscription stays reliable
    # (real-time mode subscribes best-effort, tests/test_realtime_eval.py).
    # The harness learns of the subscription by discovery, which may lag behind the agent.
    from rclpy.qos import ReliabilityPolicy
    g.spin_until(lambda: bool(g.subscription_reliabilities('odom', 'agent_node')),
                 timeout=30, what="agent_node's odom QoS")
    assert g.subscription_reliabilities('odom', 'agent_node') == [ReliabilityPolicy.RELIABLE]
    agent.popen.send_signal(signal.SIGINT)
    code = _wait_exit(g, agent, timeout=30)
    assert code == 0, agent.log_path.read_text(errors='replace')
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['interrupted'] is True and summary['episodes'] >= 1
    assert (tmp_path / 'run' / 'checkpoints' / 'last.pt').is_file()


def test_headless_checkpoint_drives_agent_node_in_eval_mode(ros_graph, tmp_path):
    from sapientino_train.headless_trainer import TrainerOptions, train

    result = train(TrainerOptions(map='map2_easy', episodes=2, robots=2, max_episode_steps=30,
                                  eval_every=0, eval_starts=4, run_dir=str(tmp_path / 'h'),
                                  tensorboard=False, quiet=True),
                   DQNConfig(hidden=16, learning_starts=10, batch_size=16))
    g = ros_graph
    _graph_with_recorders(g, {'map': 'map2_easy'})
    agent = _start_agent(g, tmp_path, mode='eval', checkpoint=result.last_checkpoint,
                         episodes=2, max_episode_steps=40, record_transitions=False)
    code = _wait_exit(g, agent)
    assert code == 0, agent.log_path.read_text(errors='replace')
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['mode'] == 'eval' and summary['greedy_episodes'] == 2
    assert summary['updates'] == result.updates  # evaluation does not learn
    assert summary['checkpoint'] == result.last_checkpoint


def test_bad_parameters_fail_with_a_named_error(ros_graph, tmp_path):
    g = ros_graph
    cases = [({'mode': 'eval'}, "needs parameter 'checkpoint'"),
             ({'learning_rate': -1.0}, 'learning_rate'),
             ({'mode': 'fly'}, "parameter 'mode' must be one of train, eval"),
             ({'checkpoint': str(tmp_path / 'nope.pt')}, 'nope.pt: no such file')]
    # Started together (each exits at once); waited on directly, not through the graph.
    agents = [_start_agent(g, tmp_path, name=f'agent{i}', **params)
              for i, (params, _) in enumerate(cases)]
    for agent, (_, message) in zip(agents, cases):
        assert agent.popen.wait(timeout=60) == 2
        assert message in agent.log_path.read_text(errors='replace')


def test_a_lookahead_checkpoint_takes_the_same_greedy_path_through_the_graph(ros_graph, tmp_path):
    from crm_agent.checkpoint import load_checkpoint
    from crm_agent.loop_breaker import rollout_policy
    from sapientino_train.evaluation import evaluate
    from sapientino_train.headless_trainer import TrainerOptions, train
    from automaton_monitor.task import Task
    from sapientino_contract.maps import load_map

    result = train(TrainerOptions(map='map1_easy', episodes=30, robots=8, eval_every=0,
                                  eval_starts=4, run_dir=str(tmp_path / 'h'), seed=0,
                                  tensorboard=False, quiet=True), DQNConfig(lookahead=3))
    loaded = load_checkpoint(result.last_checkpoint)
    assert loaded.learner.lookahead is not None
    fixed = evaluate(rollout_policy(loaded.learner), load_map('map1_easy'),
                     Task.from_description(loaded.dfa_description), n_random=0, max_steps=60)
    assert fixed.fixed_start_success, 'the headless policy should reach blue from the start'
    g = ros_graph
    _graph_with_recorders(g, {'map': 'map1_easy'}, task='blue')
    agent = _start_agent(g, tmp_path, mode='eval', checkpoint=result.last_checkpoint,
                         episodes=1, max_episode_steps=60, record_transitions=False)
    code = _wait_exit(g, agent)
    log = agent.log_path.read_text(errors='replace')
    assert code == 0, log
    assert 'look 3 steps ahead' in log
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['greedy_success_rate'] == 1.0
    assert summary['mean_greedy_steps'] == fixed.fixed_start_length


def test_eval_agent_publishes_the_q_values_of_each_state_it_acts_in(ros_graph, tmp_path):
    """A real agent_node over DDS: ``agent/q_values`` carries the checkpoint's Q-values of the
    odometry and DFA state each action was chosen in, and the action sent is their argmax
    (greedy, no lookahead); ``q_values:=false`` creates no such topic."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float32MultiArray

    from crm_agent.checkpoint import load_checkpoint
    from sapientino_contract.q_values import decode_q_values
    from sapientino_train.headless_trainer import TrainerOptions, train

    result = train(TrainerOptions(map='map2_easy', episodes=3, robots=2, max_episode_steps=30,
                                  eval_every=0, eval_starts=4, run_dir=str(tmp_path / 'h'),
                                  tensorboard=False, quiet=True),
                   DQNConfig(hidden=16, learning_starts=10, batch_size=16, lookahead=0,
                             break_loops=False))   # the argmax itself, even where it loops
    learner = load_checkpoint(result.last_checkpoint)
    g = ros_graph
    _, odoms = _graph_with_recorders(g, {'map': 'map2_easy'})
    q_messages = g.collect(Float32MultiArray, 'agent/q_values',
                           QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    silent = _start_agent(g, tmp_path, name='agent_silent', robots=['ghost'], q_values=False,
                          run_dir=str(tmp_path / 'silent'))
    # 20 episodes of 40 steps: the agent starts acting as soon as it has the DFA and the map,
    # and samples it publishes before it has matched this client's reader (volatile QoS), or
    # that are still in flight when it exits, never arrive; 800 actions leave far more than 40
    # in between whatever the discovery timing.
    agent = _start_agent(g, tmp_path, mode='eval', checkpoint=result.last_checkpoint,
                         episodes=20, max_episode_steps=40, record_transitions=False,
                         lookahead=0)
    # the client takes the messages while the agent runs, then what was still in flight after
    # it exited
    g.spin_until(lambda: len(q_messages) >= 40 or not agent.alive(), timeout=120,
                 what='the Q-values of 40 actions or the agent done')
    assert _wait_exit(g, agent) == 0, agent.log_path.read_text(errors='replace')
    g.spin_until(lambda: len(q_messages) >= 40, what='the Q-values of 40 actions',
                 require_alive=False)
    assert silent.alive() and g.node.count_publishers('ghost/cmd_vel') == 1
    assert g.node.count_publishers('ghost/agent/q_values') == 0

    decoded = [decode_q_values(m.data, m.layout.data_offset) for m in q_messages]
    assert all(q.greedy and q.action == q.best for q in decoded)
    assert [d.label for d in q_messages[0].layout.dim] == ['action']
    # Every message is the checkpoint's values of one odometry in order (the agent acts on
    # every odometry of an episode but its last).
    net = learner.learner
    remaining = iter([features_of(m, learner.extent) for m in odoms])
    for q in decoded:
        for features in remaining:
            expected = net.policy_values(features[None], np.array([q.dfa_state]))[0]
            if np.allclose(q.values, expected, rtol=1e-5, atol=1e-5):
                break
        else:
            raise AssertionError(f'no odometry in order has the values {q.values}')


@pytest.mark.parametrize('break_loops', [False, True])
def test_the_loop_breaker_takes_a_looping_greedy_robot_out_of_its_loop(ros_graph, tmp_path,
                                                                       break_loops):
    """The user's eval path (``agent_node mode:=eval`` in lockstep with ``sim_node``): a
    checkpoint whose greedy action is LEFT in every state turns the robot on the spot until the
    time limit; with the loop breaker (``break_loops``, on by default) the agent takes another
    action where a state comes back, and the robot leaves its cell."""
    from sapientino_contract.dynamics import Action
    from test_realtime_eval import scripted_checkpoint

    checkpoint = scripted_checkpoint(tmp_path / 'left.pt', {0: Action.LEFT, 1: Action.LEFT},
                                     break_loops=break_loops, lookahead=0)
    g = ros_graph
    _, odoms = _graph_with_recorders(g, {'map': 'map2_easy'})
    agent = _start_agent(g, tmp_path, mode='eval', checkpoint=str(checkpoint), episodes=1,
                         max_episode_steps=40, record_transitions=False)
    assert _wait_exit(g, agent) == 0, agent.log_path.read_text(errors='replace')
    g.spin_until(lambda: len(odoms) >= 40, what='the odometry of 40 steps',
                 require_alive=False)
    cells = {(round(m.pose.pose.position.x), round(m.pose.pose.position.y)) for m in odoms}
    headings = {round(m.pose.pose.orientation.z, 6) for m in odoms}
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    if break_loops:
        assert len(cells) > 1, cells
    else:
        assert len(cells) == 1 and len(headings) > 2, (cells, headings)
        assert summary['greedy_success_rate'] == 0.0 and summary['mean_greedy_steps'] == 40


def test_realtime_agent_publishes_the_q_values_it_drives_by(ros_graph, tmp_path):
    """Real-time mode (``lockstep:=false``, sim_node in real time): every driving command has
    its ``agent/q_values``, greedy, the scripted action of its DFA state and their argmax."""
    from geometry_msgs.msg import Twist
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float32MultiArray

    from sapientino_contract.dynamics import Action
    from sapientino_contract.q_values import decode_q_values
    from sapientino_launch.process_group import ros_args
    from test_realtime_eval import scripted_checkpoint

    g = ros_graph
    checkpoint = scripted_checkpoint(tmp_path / 'scripted.pt',
                                     {0: Action.FORWARD, 1: Action.LEFT})
    g.start_node('sim_node', 'sapientino_sim', 'sim_node', ros_args(params={
        'map': 'map2_easy', 'mode': 'realtime', 'rate': 20.0}))
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    q_messages = g.collect(Float32MultiArray, 'agent/q_values', qos)
    commands = g.collect(Twist, 'cmd_vel', qos)
    agent = g.start_node('agent_node', 'crm_agent', 'agent_node', ros_args(params={
        'mode': 'eval', 'lockstep': False, 'checkpoint': str(checkpoint),
        'control_period': 0.05, 'odom_timeout': 0.5, 'episodes': 1, 'max_episode_steps': 8,
        'run_dir': str(tmp_path / 'run')}))
    g.spin_until(lambda: g.node.count_subscribers('agent/q_values') >= 1
                 and g.node.count_publishers('agent/q_values') >= 1, timeout=60.0,
                 what='the q_values topic matched')
    g.start_node('monitor_node', 'automaton_monitor', 'monitor_node', ros_args(params={
        'task': 'blue,green', 'mode': 'realtime'}))
    g.spin_until(lambda: not agent.alive(), timeout=90.0, what='agent_node to drive')
    assert agent.popen.returncode == 0, agent.log_path.read_text(errors='replace')
    g.spin_until(lambda: len(q_messages) >= 8, what='the Q-values of 8 commands')
    driving = [m for m in commands if m.linear.x != 0.0 or m.angular.z != 0.0]
    decoded = [decode_q_values(m.data, m.layout.data_offset) for m in q_messages]
    assert len(decoded) == len(driving) == 8
    assert all(q.greedy and q.action == q.best == Action.FORWARD and q.dfa_state == 0
               for q in decoded)
