#!/usr/bin/env python3
"""A minimal third-party robot that speaks the Sapientino contract, using none of our packages.

It stands for "your robot": it subscribes ``cmd_vel`` (geometry_msgs/Twist) and publishes
``odom`` (nav_msgs/Odometry, frame ``odom`` -> ``base_link``) and ``colour`` (std_msgs/String, only
when the robot enters a coloured cell), in real time on a timer, like a robot with a floor-colour
sensor. Its motion model is written here from the contract (unicycle with the Twist held between
control messages), not imported, so the agent is tested against an independent implementation.

    python3 examples/third_party_robot.py --map-file my.map --rate 10 --time-scale 10

``--time-scale`` runs the model faster than the wall clock (10 = ten model seconds per wall
second) so tests finish quickly; a real robot runs at 1.

``--reset random`` offers a ``reset`` service (std_srvs/Trigger) that puts the robot on a random
free, uncoloured cell with a random heading, as a simulator or an operator could; ``--reset
start`` puts it back on ``--start``; without it (the default, like most real robots) there is
no ``reset`` and the agent starts each episode where the robot stands.

Sensor faults, to test what a real robot's sensors do (all off by default): ``--odom-noise S``
adds Gaussian noise of S metres to the reported position; ``--odom-every N`` publishes only
every N-th odometry (slower than ``--rate``); ``--colour-miss P`` loses an entry event with
probability P, ``--colour-twice P`` reports it twice, ``--colour-neighbour P`` reports, on
entering an uncoloured cell next to a coloured one, that neighbour's colour.

The map is only used to know where colours and walls are, as a floor sensor and bumpers would.
"""

from __future__ import annotations

import argparse
import math
import random
import sys

import rclpy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Trigger

COLOURS = {'r': 'red', 'g': 'green', 'b': 'blue', 'y': 'yellow', 'p': 'pink', 'o': 'orange'}
MAP2_EASY = ['b        ', '         ', '         ', '        g']


def read_map(path: str | None) -> list[str]:
    if path is None:
        return MAP2_EASY
    rows = []
    with open(path, encoding='utf-8') as handle:
        for line in handle:
            line = line.rstrip('\n')
            if line.startswith('|') and line.endswith('|'):
                rows.append(line[1:-1])
    return rows


class ThirdPartyRobot(Node):
    """Unicycle robot on a grid: x right, y up (REP-103), 1 cell = 1 m."""

    def __init__(self, rows: list[str], start_col: int, start_row: int, rate_hz: float,
                 time_scale: float, reset: str = 'none', seed: int = 0,
                 faults: argparse.Namespace | None = None) -> None:
        super().__init__('third_party_robot')
        self.rows = rows
        self.n_rows, self.n_cols = len(rows), len(rows[0])
        self.start = (start_col, start_row)
        self.random = random.Random(seed)
        self.reset_kind = reset
        self.faults = faults or argparse.Namespace(odom_noise=0.0, odom_every=1,
                                                   colour_miss=0.0, colour_twice=0.0,
                                                   colour_neighbour=0.0)
        self.fault_random = random.Random(seed + 1)
        self.ticks = 0
        self.x, self.y = float(start_col), float(self.n_rows - 1 - start_row)
        self.yaw, self.v, self.yaw_rate = math.pi / 2, 0.0, 0.0
        self.cmd = Twist()
        self.dt = time_scale / rate_hz  # model seconds per timer tick
        self.sim_time_ns = 0
        self.cell = self.cell_of(self.x, self.y)
        self.odom_pub = self.create_publisher(Odometry, 'odom', 10)
        self.colour_pub = self.create_publisher(String, 'colour', 10)
        self.create_subscription(Twist, 'cmd_vel', self.on_cmd_vel, 10)
        self.create_timer(1.0 / rate_hz, self.tick)
        if reset != 'none':
            self.create_service(Trigger, 'reset', self.on_reset)

    def on_reset(self, request, response):
        """Put the robot on its start cell or a random free, uncoloured one, standing still."""
        if self.reset_kind == 'random':
            free = [(c, r) for r in range(self.n_rows) for c in range(self.n_cols)
                    if self.rows[r][c] == ' ']
            col, row = self.random.choice(free)
            self.yaw = self.random.uniform(-math.pi, math.pi)
        else:
            (col, row), self.yaw = self.start, math.pi / 2
        self.x, self.y = float(col), float(self.n_rows - 1 - row)
        self.v, self.yaw_rate, self.cmd = 0.0, 0.0, Twist()
        self.cell = self.cell_of(self.x, self.y)
        self.publish_odom()
        response.success, response.message = True, f'at column {col}, row {row}'
        return response

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        return round(x), self.n_rows - 1 - round(y)  # (column, row)

    def char_at(self, cell: tuple[int, int]) -> str:
        col, row = cell
        if not (0 <= col < self.n_cols and 0 <= row < self.n_rows):
            return '#'
        return self.rows[row][col]

    def on_cmd_vel(self, msg: Twist) -> None:
        if all(math.isfinite(v) for v in (msg.linear.x, msg.angular.z)):
            self.cmd = msg

    def tick(self) -> None:
        self.yaw_rate = self.cmd.angular.z
        self.yaw = math.atan2(math.sin(self.yaw + self.yaw_rate * self.dt),
                              math.cos(self.yaw + self.yaw_rate * self.dt))
        self.v = min(max(self.cmd.linear.x, 0.0), 0.4)
        nx = self.x + self.v * self.dt * math.cos(self.yaw)
        ny = self.y + self.v * self.dt * math.sin(self.yaw)
        cell = self.cell_of(nx, ny)
        if self.char_at(cell) == '#':
            self.v = 0.0  # bumper: stay
        else:
            clamped_x = min(max(nx, 0.0), self.n_cols - 1.0)
            clamped_y = min(max(ny, 0.0), self.n_rows - 1.0)
            if (clamped_x, clamped_y) != (nx, ny):
                self.v = 0.0
            self.x, self.y = clamped_x, clamped_y
            if cell != self.cell:
                self.report_entry(cell)
            self.cell = cell
        self.sim_time_ns += int(self.dt * 1e9)
        self.ticks += 1
        if self.ticks % max(1, self.faults.odom_every) == 0:
            self.publish_odom()

    def report_entry(self, cell: tuple[int, int]) -> None:
        """The floor sensor on entering ``cell``, with the faults asked for."""
        f, rnd = self.faults, self.fault_random
        char = self.char_at(cell)
        if char not in COLOURS:
            col, row = cell
            near = [self.char_at((col + dc, row + dr)) for dc, dr in
                    ((1, 0), (-1, 0), (0, 1), (0, -1))]
            near = [c for c in near if c in COLOURS]
            if near and rnd.random() < f.colour_neighbour:
                self.colour_pub.publish(String(data=COLOURS[near[0]]))
            return
        if rnd.random() < f.colour_miss:
            return
        for _ in range(2 if rnd.random() < f.colour_twice else 1):
            self.colour_pub.publish(String(data=COLOURS[char]))

    def publish_odom(self) -> None:
        msg = Odometry()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = 'odom'
        msg.child_frame_id = 'base_link'
        noise = self.faults.odom_noise
        msg.pose.pose.position.x = self.x + (self.fault_random.gauss(0, noise) if noise else 0.0)
        msg.pose.pose.position.y = self.y + (self.fault_random.gauss(0, noise) if noise else 0.0)
        msg.pose.pose.orientation.z = math.sin(self.yaw / 2)
        msg.pose.pose.orientation.w = math.cos(self.yaw / 2)
        msg.twist.twist.linear.x = self.v
        msg.twist.twist.angular.z = self.yaw_rate
        self.odom_pub.publish(msg)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--map-file', default=None, help='ASCII map (default: map2_easy)')
    parser.add_argument('--start', default='2,2', help='start cell COL,ROW (default: 2,2)')
    parser.add_argument('--rate', type=float, default=1.0, help='odometry rate, Hz')
    parser.add_argument('--time-scale', type=float, default=1.0,
                        help='model seconds per wall second (1 = real time)')
    parser.add_argument('--reset', choices=('none', 'start', 'random'), default='none',
                        help='offer a reset service: back to --start, or to a random free cell')
    parser.add_argument('--seed', type=int, default=0, help='seed of the random resets')
    parser.add_argument('--odom-noise', type=float, default=0.0,
                        help='Gaussian noise on the reported position, m')
    parser.add_argument('--odom-every', type=int, default=1,
                        help='publish only every N-th odometry')
    parser.add_argument('--colour-miss', type=float, default=0.0,
                        help='probability that an entry event is lost')
    parser.add_argument('--colour-twice', type=float, default=0.0,
                        help='probability that an entry event is reported twice')
    parser.add_argument('--colour-neighbour', type=float, default=0.0,
                        help="probability of reporting a neighbouring cell's colour")
    args, ros_args = parser.parse_known_args(argv)
    col, row = (int(v) for v in args.start.split(','))
    rclpy.init(args=[sys.argv[0], *ros_args])
    node = ThirdPartyRobot(read_map(args.map_file), col, row, args.rate, args.time_scale,
                           args.reset, args.seed, args)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
