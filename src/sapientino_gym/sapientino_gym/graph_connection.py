"""The environment's own way into the ROS graph: an rclpy context, one node, one executor.

Its own context, so an environment never disturbs the user's rclpy (or another environment);
the domain is the process's ``ROS_DOMAIN_ID`` unless ``domain_id`` is given. Waiting (for a
message, a service response) spins
this executor only, with a timeout whose error names what did not come.
"""

from __future__ import annotations

import itertools
import time
from typing import Callable

import rclpy
from rclpy.executors import SingleThreadedExecutor

_names = itertools.count()


class GraphConnection:
    def __init__(self, node_name: str = 'sapientino_gym', domain_id: int | None = None) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(f'{node_name}_{next(_names)}', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def wait_until(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise TimeoutError(f'sapientino_gym: no {what} within {timeout:g} s '
                                   '(is the robot / monitor running on this ROS domain?)')
            self.executor.spin_once(timeout_sec=0.05)

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def call(self, client, request, timeout: float):
        self.wait_until(client.service_is_ready, timeout, f'service {client.srv_name}')
        future = client.call_async(request)
        self.wait_until(future.done, timeout, f'response from {client.srv_name}')
        return future.result()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
