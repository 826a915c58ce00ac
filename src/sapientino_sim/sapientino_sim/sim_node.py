"""ROS 2 node of the Sapientino simulator: cmd_vel in; odom, colour, clock and the map out.

Thin adapter: every decision lives in :mod:`sapientino_sim.simulator` and the dynamics; this
module converts messages and parameters and wires callbacks. Topics, services and the lockstep
protocol are documented in docs/interfaces.md and docs/sapientino_sim.md.
"""

from __future__ import annotations

import json
import math

from sapientino_contract.dynamics import to_ros
from sapientino_contract.maps import GridMap
from sapientino_contract.node_main import run_node
from sapientino_sim.simulator import ConfigError, SimConfig, Simulator, twist_command

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Twist
from nav_msgs.msg import OccupancyGrid, Odometry
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import ColorRGBA, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

STEP_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
WARN_PERIOD_S = 5.0
#: Odometry covariance diagonal (x, y, z, roll, pitch, yaw): the simulator is exact in the
#: plane (tiny variance, not 0, so consumers that invert it do not fail); z and the tilts are
#: not estimated (large variance, the REP-145 convention for unused axes).
_COVARIANCE = [1e-9, 1e-9, 1e6, 1e6, 1e6, 1e-9]
#: Marker colours of the legend colours (RGB).
COLOUR_RGB = {
    'red': (0.9, 0.1, 0.1), 'green': (0.1, 0.75, 0.2), 'blue': (0.1, 0.35, 0.95),
    'yellow': (0.95, 0.85, 0.1), 'pink': (0.95, 0.45, 0.7), 'orange': (1.0, 0.55, 0.05),
}


def _stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _diagonal(values: list[float]) -> list[float]:
    matrix = [0.0] * 36
    for i, value in enumerate(values):
        matrix[7 * i] = value
    return matrix


def occupancy_grid(grid: GridMap, stamp: Time) -> OccupancyGrid:
    """Walls as 100, free cells as 0; 1 m cells whose centres sit on integer ROS coordinates."""
    msg = OccupancyGrid()
    msg.header.frame_id = 'odom'
    msg.header.stamp = stamp
    msg.info.map_load_time = stamp
    msg.info.resolution = 1.0
    msg.info.width = grid.cols
    msg.info.height = grid.rows
    msg.info.origin.position.x = -0.5
    msg.info.origin.position.y = -0.5
    msg.info.origin.orientation.w = 1.0
    # OccupancyGrid rows run along +y_ros, i.e. from the bottom map row upwards.
    msg.data = [100 if grid.blocked_grid[grid.rows - 1 - j, i] else 0
                for j in range(grid.rows) for i in range(grid.cols)]
    return msg


def colour_markers(grid: GridMap, stamp: Time) -> MarkerArray:
    """One flat cube per coloured cell (namespace = colour name), frame odom."""
    markers = MarkerArray()
    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id = 'odom'
    markers.markers.append(clear)
    for marker_id, (col, row) in enumerate(
            (c, r) for r in range(grid.rows) for c in range(grid.cols)
            if grid.colour_at(c, r) is not None):
        name = grid.colour_at(col, row)
        marker = Marker(ns=name, id=marker_id, type=Marker.CUBE, action=Marker.ADD)
        marker.header.frame_id = 'odom'
        marker.header.stamp = stamp
        marker.pose.position.x = float(col)
        marker.pose.position.y = float(grid.rows - 1 - row)
        marker.pose.position.z = -0.01
        marker.pose.orientation.w = 1.0
        marker.scale.x = marker.scale.y = 1.0
        marker.scale.z = 0.02
        r, g, b = COLOUR_RGB.get(name, (0.5, 0.5, 0.5))
        marker.color = ColorRGBA(r=r, g=g, b=b, a=0.8)
        markers.markers.append(marker)
    return markers


class SimNode(Node):
    """The simulated robot; parameters are the fields of :class:`SimConfig`."""

    def __init__(self) -> None:
        super().__init__('sim_node')
        defaults = SimConfig()
        values = {}
        for name in SimConfig.names():
            default = getattr(defaults, name)
            if isinstance(default, tuple):
                default = list(default)
            # dynamic typing so that e.g. accel:=1 (an integer) reaches our own check and
            # gets a message naming the parameter instead of a type exception
            descriptor = ParameterDescriptor(dynamic_typing=True, read_only=(name == 'mode'))
            values[name] = self.declare_parameter(name, default, descriptor).value
        self.sim = Simulator(SimConfig().with_values(self._config_values(values)))
        self.odom_pub = self.create_publisher(Odometry, 'odom', STEP_QOS)
        self.colour_pub = self.create_publisher(String, 'colour', STEP_QOS)
        self.clock_pub = self.create_publisher(Clock, 'clock', STEP_QOS)
        self.map_pub = self.create_publisher(OccupancyGrid, 'map', LATCHED_QOS)
        self.markers_pub = self.create_publisher(MarkerArray, 'map_markers', LATCHED_QOS)
        self.cmd_sub = self.create_subscription(Twist, 'cmd_vel', self.on_cmd_vel, STEP_QOS)
        self.reset_srv = self.create_service(Trigger, 'reset', self.on_reset)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.latest_twist: tuple[float, float] | None = None
        self._odom_msg: Odometry | None = None   # filled again for every step (_odometry)
        self.timer = None
        self.lockstep = self.sim.config.mode == 'lockstep'
        self._start_timer()
        self._publish_map()
        config = self.sim.config
        self.get_logger().info(
            f'{config.mode} on {config.map} ({self.sim.grid.cols} x {self.sim.grid.rows}), '
            f'start {self.sim.grid.initial_cell}')

    # -- parameters -----------------------------------------------------------------------

    @staticmethod
    def _config_values(values: dict) -> dict:
        """ROS parameter values -> SimConfig field values (arrays become tuples)."""
        converted = dict(values)
        if 'initial_cell' in converted and converted['initial_cell'] is not None:
            try:
                converted['initial_cell'] = tuple(converted['initial_cell'])
            except TypeError:
                pass
        return converted

    def on_set_parameters(self, params) -> SetParametersResult:
        """Check a runtime change; valid changes take effect at the next reset."""
        # other parameters (use_sim_time, ...) are rclpy's, not ours to check
        changes = self._config_values({p.name: p.value for p in params
                                       if p.name in SimConfig.names()})
        if not changes:
            return SetParametersResult(successful=True)
        base = self.sim.pending or self.sim.config
        try:
            config = base.with_values(changes)
        except ConfigError as err:
            return SetParametersResult(successful=False, reason=str(err))
        self.sim.reconfigure(config)
        return SetParametersResult(successful=True)

    def _start_timer(self) -> None:
        if self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = None
        if not self.lockstep:
            self.timer = self.create_timer(1.0 / self.sim.config.rate, self.on_timer)

    # -- stepping -------------------------------------------------------------------------

    def on_cmd_vel(self, msg: Twist) -> None:
        if self.lockstep:
            self._step(msg.linear.x, msg.angular.z)
        else:
            self.latest_twist = (msg.linear.x, msg.angular.z)

    def on_timer(self) -> None:
        if self.latest_twist is None:
            self._step(0.0, 0.0)            # no command yet: hold still
        else:
            self._step(*self.latest_twist)

    def _step(self, linear_x: float, angular_z: float) -> None:
        command = twist_command(self.sim.dyn, self.sim.state, linear_x, angular_z)
        if command.problem:
            self.get_logger().warning(command.problem, throttle_duration_sec=WARN_PERIOD_S)
        colour_event = self.sim.step(command.dtheta_deg, command.v_cmd)
        self._publish_step(colour_event)

    def _publish_step(self, colour_event: str | None) -> None:
        """odom, then colour (every step in lockstep, events only in realtime), then clock."""
        stamp = _stamp(self.sim.sim_time_ns)
        self.odom_pub.publish(self._odometry(stamp))
        if self.lockstep or colour_event is not None:
            self.colour_pub.publish(String(data=colour_event or ''))
        self.clock_pub.publish(Clock(clock=stamp))

    def _odometry(self, stamp: Time) -> Odometry:
        """The step's odometry. One message object is filled again for every step (rclpy
        serialises it inside ``publish``): building a fresh ``Odometry`` and converting its
        two covariance lists cost more than the simulator step itself."""
        x_ros, y_ros, yaw = to_ros(self.sim.grid, self.sim.state)
        msg = self._odom_msg
        if msg is None:
            msg = self._odom_msg = Odometry()
            msg.header.frame_id = 'odom'
            msg.child_frame_id = 'base_link'
            msg.pose.covariance = _diagonal(_COVARIANCE)
            msg.twist.covariance = _diagonal(_COVARIANCE)
        msg.header.stamp = stamp
        position, orientation = msg.pose.pose.position, msg.pose.pose.orientation
        position.x, position.y = x_ros, y_ros
        orientation.z, orientation.w = math.sin(yaw / 2.0), math.cos(yaw / 2.0)
        twist = msg.twist.twist
        twist.linear.x, twist.angular.z = self.sim.state.v, self.sim.yaw_rate
        return msg

    # -- episodes -------------------------------------------------------------------------

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Teleport to the start and publish step 0 (odom #0, colour #0) before answering."""
        old_map, old_rate = self.sim.grid, self.sim.config.rate
        colour_event = self.sim.reset()
        if self.sim.grid != old_map:
            self._publish_map()
        if self.sim.config.rate != old_rate:
            self._start_timer()
        self._publish_step(colour_event)
        state = self.sim.state
        response.success = True
        response.message = json.dumps({'episode': self.sim.episode, 'x': state.x, 'y': state.y,
                                       'theta_deg': state.theta_deg, 'v': state.v})
        return response

    def _publish_map(self) -> None:
        stamp = _stamp(self.sim.sim_time_ns)
        self.map_pub.publish(occupancy_grid(self.sim.grid, stamp))
        self.markers_pub.publish(colour_markers(self.sim.grid, stamp))


def main(args: list[str] | None = None) -> None:
    run_node('sim_node', SimNode, args, config_errors=(ConfigError,))


if __name__ == '__main__':
    main()
