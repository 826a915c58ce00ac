#!/usr/bin/env python3
"""Where one lockstep step's time goes in each node, without DDS (issue 18).

The real nodes' per-step work, called in this process (no subscriber, so a ``publish`` costs
its serialisation and rclpy's own overhead, not the network):

* ``sim_node``: ``on_cmd_vel`` = command conversion, the simulator step, building the
  ``Odometry`` and publishing odom + colour + clock;
* ``monitor_node``: ``on_colour`` = the DFA step, the counterfactual table, the ``dfa/step``
  message and publishing dfa/step + dfa/reward (+ dfa/state when the state changes);
* ``agent_node`` (the lockstep core): ``odom`` conversion (features) and ``dfa/step`` decoding
  from the CDR bytes its raw subscriptions hand over (and, for comparison, from an rclpy
  message deserialised from them, as before), CRM, the map model, the transition log (when
  on), acting (one forward pass) and the Twist.

Prints microseconds per step for each part; what a step costs through the graph beyond their
sum is DDS and the executors (compare ``bench/throughput.py``'s relay).

    bash -c 'source scripts/setup_env.sh && sapi_setup && nice -n 10 python bench/step_profile.py'
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np


def _per_step_us(fn, steps: int) -> float:
    start = time.perf_counter()
    for k in range(steps):
        fn(k)
    return (time.perf_counter() - start) / steps * 1e6


def profile_sim(map_name: str, steps: int) -> dict:
    from geometry_msgs.msg import Twist

    from sapientino_sim.sim_node import SimNode

    node = SimNode()
    rng = np.random.default_rng(0)
    twists = []
    for a in rng.integers(0, 5, steps):
        msg = Twist()
        msg.linear.x = 0.2 if a == 1 else 0.1
        msg.angular.z = math.radians(30.0) if a == 0 else 0.0
        twists.append(msg)
    node.on_reset(None, type('R', (), {})())
    sim = node.sim
    out = {'on_cmd_vel (all)': _per_step_us(lambda k: node.on_cmd_vel(twists[k]), steps)}
    out['  simulator step'] = _per_step_us(lambda k: sim.step(0.0, 0.1), steps)
    stamp = node.get_clock().now().to_msg()
    out['  build Odometry'] = _per_step_us(lambda k: node._odometry(stamp), steps)
    odom = node._odometry(stamp)
    out['  publish odom'] = _per_step_us(lambda k: node.odom_pub.publish(odom), steps)
    node.destroy_node()
    return out


def profile_monitor(steps: int) -> dict:
    from std_msgs.msg import String

    from automaton_monitor.monitor_node import MonitorNode, step_message

    node = MonitorNode()
    msgs = [String(data='') for _ in range(steps)]
    node.on_reset(None, type('R', (), {})())
    out = {'on_colour (all)': _per_step_us(lambda k: node.on_colour(msgs[k]), steps)}
    node.on_reset(None, type('R', (), {})())
    monitor = node.monitor
    records = []
    out['  DFA step + table'] = _per_step_us(
        lambda k: records.append(monitor.on_colour('', 0.0)), steps)
    out['  dfa/step message'] = _per_step_us(lambda k: step_message(records[k]), steps)
    msg = step_message(records[0])
    out['  publish dfa/step'] = _per_step_us(lambda k: node.step_pub.publish(msg), steps)
    out['  publish dfa/state'] = _per_step_us(lambda k: node._publish_state(), steps)
    node.destroy_node()
    return out


def profile_agent(map_name: str, steps: int, transition_log: bool) -> dict:
    from nav_msgs.msg import Odometry as OdometryMsg

    from automaton_monitor.task import Task
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64MultiArray

    from crm_agent.agent_setup import odometry_from_cdr, odometry_from_message
    from crm_agent.dqn import DQNConfig
    from sapientino_contract.features import OBS_DIM, Extent
    from crm_agent.learner import Learner
    from crm_agent.lockstep import LockstepAgent, RobotLockstep, take_round
    from crm_agent.lookahead import MapModel
    from crm_agent.twist import action_to_twist
    from sapientino_contract.dfa_step import decode_dfa_step, dfa_step_from_cdr
    from sapientino_contract.maps import SEED_TASKS, load_map
    from automaton_monitor.monitor import EpisodeMonitor
    from automaton_monitor.monitor_node import step_message

    grid = load_map(map_name)
    task = Task.from_task_string(','.join(SEED_TASKS[map_name]))
    extent = Extent(grid.cols, grid.rows, 0.4)
    learner = Learner(OBS_DIM, task.n_states, DQNConfig(learning_starts=10**9), seed=0)
    decision = np.array([u for u in range(task.n_states) if not task.is_terminal_state[u]])
    log = [] if transition_log else None
    tables = (task.next_state, task.reward)
    agent = LockstepAgent(learner, decision, True, 10**9, True, 10**6,
                          transition_log=None if log is None else log.append,
                          map_model=MapModel(np.zeros((grid.rows, grid.cols), dtype=bool)),
                          extent=extent, task_tables=tables)
    monitor = EpisodeMonitor(task, 'lockstep')
    messages = []
    for k in range(steps + 1):
        odom = OdometryMsg()
        odom.pose.pose.position.x = 2.0 + 0.01 * k
        odom.pose.pose.position.y = 3.0
        odom.pose.pose.orientation.w = 1.0
        odom.twist.twist.linear.x = 0.1
        messages.append((odom, step_message(monitor.on_colour('', 0.0))))
    raw = [(serialize_message(odom), serialize_message(rec)) for odom, rec in messages]

    out = {}
    # what agent_node did before its per-step subscriptions were raw: rclpy builds the
    # message from the bytes, then the agent reads it by attribute
    out['odom -> features, from an rclpy message (deserialised)'] = _per_step_us(
        lambda k: odometry_from_message(deserialize_message(raw[k][0], OdometryMsg), extent),
        steps)
    out['odom -> features, from the CDR bytes (agent_node)'] = _per_step_us(
        lambda k: odometry_from_cdr(raw[k][0], extent), steps)
    out['dfa/step decode, from an rclpy message (deserialised)'] = _per_step_us(
        lambda k: decode_dfa_step(deserialize_message(raw[k][1], Float64MultiArray).data,
                                  task.n_states, int(messages[k][1].layout.data_offset)), steps)
    out['dfa/step decode, from the CDR bytes (agent_node)'] = _per_step_us(
        lambda k: dfa_step_from_cdr(raw[k][1], task.n_states), steps)
    robot = RobotLockstep('r')
    agent.next_episode()
    robot.begin_reset()
    robot.monitor_reset_done(0)
    robot.sim_reset_done()

    def one(k: int) -> None:
        odom, rec = raw[k]
        robot.on_odometry(odometry_from_cdr(odom, extent))
        robot.on_record(dfa_step_from_cdr(rec, task.n_states))
        robot.hold_ready()
        [outcome] = agent.process_round(take_round([robot]))
        action_to_twist(outcome.action, outcome.v_last, 30.0, 0.1, 1.0)

    out['agent step (all, no gradient step)'] = _per_step_us(one, steps)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--map', default='map2_easy')
    parser.add_argument('--steps', type=int, default=5000)
    args = parser.parse_args(argv)
    import rclpy
    import torch

    torch.set_num_threads(1)
    from sapientino_contract.maps import SEED_TASKS

    rclpy.init(args=['--ros-args', '-p', f'map:={args.map}', '-p', 'mode:=lockstep',
                     '-p', f'task:={",".join(SEED_TASKS[args.map])}'])
    try:
        sections = [('sim_node', profile_sim(args.map, args.steps)),
                    ('monitor_node', profile_monitor(args.steps)),
                    ('agent_node core', profile_agent(args.map, args.steps, False)),
                    ('agent_node core, transition log on',
                     profile_agent(args.map, args.steps, True))]
    finally:
        rclpy.try_shutdown()
    print(f'map {args.map}, {args.steps} steps, microseconds per step\n')
    print('| node | part | us / step |')
    print('|---|---|---|')
    for node, parts in sections:
        for part, us in parts.items():
            print(f'| {node} | {part} | {us:.1f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
