"""Simulator benchmark (a script, not a test): core, vectorised and ROS lockstep step rates.

Run from the repository root (the ROS workspace must be sourced for the lockstep part):

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/sim_bench.py'

Prints one table:
- core steps/s: ``dynamics.step`` for one robot (and the gymnasium env around it);
- vectorised robot-steps/s: ``VectorSim`` with 1,000 robots;
- lockstep steps/s of ``sim_node`` driven by a client over DDS (publish ``cmd_vel``, wait for
  ``odom`` and ``colour``), beside a bare relay node with the same message flow (each ``cmd_vel``
  answered by odom + colour + clock, no simulation) in the same run, so the difference is what
  the simulator node itself costs. ``python bench/sim_bench.py --relay`` runs that relay.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

STEP_DEPTH = 100


def bench_core(steps: int, map_name: str) -> tuple[float, float]:
    """(dynamics.step steps/s, gymnasium env steps/s) for one robot."""
    import gymnasium

    import sapientino_sim  # noqa: F401  (registers Sapientino-v0)
    from sapientino_contract.dynamics import Action, Dynamics, initial_state, step
    from sapientino_contract.maps import load_map

    grid, dyn = load_map(map_name), Dynamics()
    actions = [Action(a) for a in np.random.default_rng(0).integers(0, 5, steps).tolist()]
    state = initial_state(grid)
    start = time.perf_counter()
    for action in actions:
        state, _ = step(grid, dyn, state, action)
    core = steps / (time.perf_counter() - start)
    env = gymnasium.make('Sapientino-v0', map_name=map_name)
    env.reset(seed=0)
    ints = [int(a) for a in actions]
    start = time.perf_counter()
    for action in ints:
        env.step(action)
    return core, steps / (time.perf_counter() - start)


def bench_vector(n: int, steps: int, map_name: str) -> float:
    """Robot-steps/s of VectorSim with n robots."""
    from sapientino_contract.dynamics import Dynamics
    from sapientino_contract.maps import load_map
    from sapientino_contract.vector_sim import VectorSim

    grid = load_map(map_name)
    sim = VectorSim(grid, Dynamics(), n)
    rng = np.random.default_rng(0)
    sim.reset(np.arange(n), *sim.random_starts(rng, n))
    actions = rng.integers(0, 5, (steps, n))
    start = time.perf_counter()
    for a in actions:
        sim.step(a)
    return n * steps / (time.perf_counter() - start)


def _step_qos():
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=STEP_DEPTH, reliability=ReliabilityPolicy.RELIABLE)


def run_relay() -> None:
    """The bare relay: every cmd_vel answered with odom, colour, clock (no simulation)."""
    import rclpy
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.executors import ExternalShutdownException
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    rclpy.init()
    node = rclpy.create_node('bench_relay')
    qos = _step_qos()
    odom_pub = node.create_publisher(Odometry, 'odom', qos)
    colour_pub = node.create_publisher(String, 'colour', qos)
    clock_pub = node.create_publisher(Clock, 'clock', qos)
    count = [0]

    def relay(msg: Twist) -> None:
        count[0] += 1
        odom = Odometry()
        odom.header.stamp.sec = count[0]
        odom.header.frame_id = 'odom'
        odom.child_frame_id = 'base_link'
        odom.twist.twist.linear.x = min(max(msg.linear.x, 0.0), 0.4)
        odom_pub.publish(odom)
        colour_pub.publish(String(data=''))
        clock = Clock()
        clock.clock.sec = count[0]
        clock_pub.publish(clock)

    node.create_subscription(Twist, 'cmd_vel', relay, qos)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def drive_lockstep(domain_id: int, steps: int, timeout: float = 60.0, reply: str = 'colour',
                   probe: bool = False) -> float:
    """Client side: lockstep steps/s against whatever answers cmd_vel on ``domain_id``.

    A step ends when both ``odom`` and the ``reply`` topic (``colour``, or ``dfa/step`` behind a
    monitor) have answered it. ``probe``: before counting, send commands until a first reply
    comes back and drain what they left in flight (a relay behind another relay must have
    matched the middle hop too, which discovery on this side does not show).
    """
    import rclpy
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64MultiArray, String

    reply_type = {'colour': String, 'dfa/step': Float64MultiArray}[reply]
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node('bench_client', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    qos = _step_qos()
    odom: list = []
    replies = [0]
    node.create_subscription(Odometry, 'odom', odom.append, qos)
    node.create_subscription(reply_type, reply,
                             lambda _m: replies.__setitem__(0, replies[0] + 1), qos)
    cmd = node.create_publisher(Twist, 'cmd_vel', qos)
    rng = np.random.default_rng(0)
    turn = math.radians(30.0)

    def spin_until(condition, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise RuntimeError(f'timed out waiting for {what}')
            executor.spin_once(timeout_sec=0.1)

    def one_step(k: int) -> None:
        msg = Twist()
        action = int(rng.integers(0, 5))
        v_last = odom[-1].twist.twist.linear.x if odom else 0.0
        msg.angular.z = turn if action == 0 else -turn if action == 2 else 0.0
        msg.linear.x = v_last + (0.1 if action == 1 else -0.1 if action == 3 else 0.0)
        cmd.publish(msg)
        spin_until(lambda: len(odom) >= k and replies[0] >= k, f'step {k}')

    try:
        spin_until(lambda: cmd.get_subscription_count() >= 1
                   and node.count_publishers('odom') >= 1
                   and node.count_publishers(reply) >= 1, 'discovery')
        if probe:
            deadline = time.monotonic() + timeout
            while replies[0] == 0:
                if time.monotonic() > deadline:
                    raise RuntimeError(f'no {reply} after the probe commands')
                cmd.publish(Twist())
                executor.spin_once(timeout_sec=0.2)
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
            odom.clear()
            replies[0] = 0
        warmup = 50
        for k in range(1, warmup + 1):
            one_step(k)
        start = time.perf_counter()
        for k in range(warmup + 1, warmup + steps + 1):
            one_step(k)
        return steps / (time.perf_counter() - start)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def bench_lockstep(steps: int, map_name: str) -> tuple[float, float]:
    """(sim_node steps/s, relay steps/s), each on its own isolated domain, one after the other."""
    from sapientino_launch.process_group import ProcessGroup, ros_args
    from sapientino_launch.ros_domain import reserve_domain

    rates = []
    for target in ('sim_node', 'relay'):
        lease = reserve_domain()
        env = dict(os.environ)
        env.update(lease.env())
        group = ProcessGroup(env=env)
        try:
            if target == 'sim_node':
                group.start_node('sim', 'sapientino_sim', 'sim_node',
                                 ros_args(params={'map': map_name, 'mode': 'lockstep'}))
            else:
                group.start('relay', [sys.executable, os.path.abspath(__file__), '--relay'])
            rates.append(drive_lockstep(lease.domain_id, steps))
        finally:
            group.stop()
            lease.release()
    return rates[0], rates[1]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--relay', action='store_true', help='run the bare relay node')
    parser.add_argument('--map', default='map3_hard', help='map name (default map3_hard)')
    parser.add_argument('--core-steps', type=int, default=100_000)
    parser.add_argument('--robots', type=int, default=1000)
    parser.add_argument('--vector-steps', type=int, default=1000)
    parser.add_argument('--lockstep-steps', type=int, default=2000)
    parser.add_argument('--no-ros', action='store_true', help='skip the lockstep part')
    args = parser.parse_args(argv)
    if args.relay:
        run_relay()
        return
    core, env = bench_core(args.core_steps, args.map)
    vector = bench_vector(args.robots, args.vector_steps, args.map)
    rows = [
        ('core dynamics.step, 1 robot', f'{core:,.0f} steps/s'),
        ('gymnasium Sapientino-v0, 1 robot', f'{env:,.0f} steps/s'),
        (f'VectorSim, {args.robots:,} robots', f'{vector:,.0f} robot-steps/s'),
    ]
    if not args.no_ros:
        sim, relay = bench_lockstep(args.lockstep_steps, args.map)
        rows += [('sim_node lockstep over DDS', f'{sim:,.0f} steps/s'),
                 ('bare relay, same message flow', f'{relay:,.0f} steps/s'),
                 ('sim_node / relay', f'{sim / relay:.2f}')]
    width = max(len(name) for name, _ in rows)
    print(f'map {args.map}')
    for name, value in rows:
        print(f'{name:<{width}}  {value:>24}')


if __name__ == '__main__':
    main()
