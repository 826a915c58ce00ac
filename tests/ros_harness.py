"""Real-process ROS tests: an isolated domain, a test client node and child processes.

Every test that starts ROS processes uses the ``ros_graph`` fixture (tests/conftest.py): it
reserves a unique domain id (localhost discovery only), runs a client node in this process on
that domain, and stops every child it started, failing the test if one outlives it.
Waits are for conditions (matched endpoints, received messages), never fixed sleeps.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from sapientino_launch.process_group import ManagedProcess, ProcessGroup, tail
from sapientino_launch.ros_domain import DomainLease

SRC = Path(__file__).resolve().parent.parent / 'src'


@dataclass
class RosHarness:
    node: Node
    executor: SingleThreadedExecutor
    group: ProcessGroup
    lease: DomainLease
    tmp_path: Path
    received: dict = field(default_factory=dict)

    @property
    def env(self) -> dict[str, str]:
        return self.group.env

    def start_node(self, name: str, package: str, executable: str,
                   args: list[str] = (), only_packages: set[str] | None = None
                   ) -> ManagedProcess:
        """``only_packages``: the workspace packages the process may find (its PYTHONPATH and
        AMENT_PREFIX_PATH lose every other one), e.g. a deployable agent without the simulator."""
        extra_env = None if only_packages is None else workspace_env_with_only(
            self.env, only_packages)
        return self.group.start_node(name, package, executable, list(args),
                                     extra_env=extra_env)

    def start_python(self, name: str, script: str, args: list[str] = ()) -> ManagedProcess:
        return self.group.start_python(name, script, list(args))

    def check_alive(self) -> None:
        for proc in self.group.dead():
            raise AssertionError(
                f'process {proc.name} exited with {proc.popen.returncode}:\n{tail(proc.log_path)}')

    def spin_until(self, condition: Callable[[], bool], timeout: float = 60.0,
                   what: str = 'condition', require_alive: bool = True) -> None:
        """Spin the client node until ``condition()`` holds; fail with ``what`` on timeout,
        and (``require_alive``) as soon as a child process has ended."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                logs = '\n'.join(f'--- {p.name}:\n{tail(p.log_path)}' for p in self.group.processes)
                raise AssertionError(f'timed out after {timeout:.0f} s waiting for {what}\n{logs}')
            # A child may have ended between the condition and here (the condition may be that
            # it ended): look at the condition again before calling that a failure.
            if self.group.dead() and condition():
                return
            if require_alive:
                self.check_alive()
            self.executor.spin_once(timeout_sec=0.05)

    def wait_matched(self, endpoint, count: int = 1, timeout: float = 60.0) -> None:
        """Wait until a publisher has ``count`` subscribers (or a subscription publishers)."""
        if hasattr(endpoint, 'get_subscription_count'):
            self.spin_until(lambda: endpoint.get_subscription_count() >= count, timeout,
                            f'{count} subscriber(s) on {endpoint.topic_name}')
        else:
            self.spin_until(lambda: endpoint.get_publisher_count() >= count, timeout,
                            f'{count} publisher(s) on {endpoint.topic_name}')

    def subscription_reliabilities(self, topic: str, node_name: str) -> list:
        """Reliability of each of ``node_name``'s subscriptions to ``topic`` as discovered from
        here (empty: none seen yet; discovery can lag behind the node's own view of the graph)."""
        return [info.qos_profile.reliability
                for info in self.node.get_subscriptions_info_by_topic(topic)
                if info.node_name == node_name]

    def wait_service(self, client, timeout: float = 60.0) -> None:
        self.spin_until(client.service_is_ready, timeout, f'service {client.srv_name}')

    def call(self, client, request, timeout: float = 60.0, resend_every: float | None = None):
        """Call a service and spin until its response arrives.

        Create ``client`` before starting the server's process. A server sends its response
        only to a client whose response reader it has discovered, and Fast DDS waits 100 ms
        for that before it drops the response ("failed to send response (timeout)"); a client
        created just before the call can be ready on its side (the server's endpoints are old)
        while the server has not yet discovered it. Clients that exist when the server starts
        are discovered with the rest of this process, seconds before any call -- usually: a
        full CI run still lost the first response to a client made that way (replay's
        is_paused, 2026-12-24).
        ``resend_every`` (s): for a query without side effects or an idempotent request (the
        replay's ``is_paused``, ``resume``: a second one answers what the first would have),
        send the request again at that interval until a response arrives; never for a request
        that does something again each time (a reset, a toggle, one message played).
        """
        self.wait_service(client, timeout)
        deadline = time.monotonic() + timeout
        futures = [client.call_async(request)]

        def answered() -> bool:
            return any(f.done() for f in futures)

        while resend_every is not None and not answered() and time.monotonic() < deadline:
            resend_at = min(time.monotonic() + resend_every, deadline)
            self.spin_until(lambda: answered() or time.monotonic() >= resend_at, timeout,
                            f'response from {client.srv_name}')
            if not answered() and time.monotonic() < deadline:
                futures.append(client.call_async(request))
        self.spin_until(answered, max(deadline - time.monotonic(), 0.0),
                        f'response from {client.srv_name}')
        return next(f for f in futures if f.done()).result()

    def collect(self, msg_type, topic: str, qos=10) -> list:
        """Subscribe and collect every message on ``topic`` into a list (returned)."""
        messages: list = []
        self.node.create_subscription(msg_type, topic, messages.append, qos)
        return messages


def workspace_env_with_only(env: dict[str, str], packages: set[str]) -> dict[str, str]:
    """PYTHONPATH and AMENT_PREFIX_PATH of ``env`` without the entries of workspace packages
    (``ros_ws/build/<pkg>``, ``ros_ws/install/<pkg>``) not in ``packages``."""
    workspace = {p.name for p in SRC.iterdir() if (p / 'package.xml').is_file()}
    dropped = workspace - set(packages)

    def keep(entry: str) -> bool:
        parts = Path(entry).parts
        return not any(part in dropped and parts[i - 1] in ('build', 'install')
                       for i, part in enumerate(parts) if i)

    return {name: os.pathsep.join(e for e in env.get(name, '').split(os.pathsep)
                                  if e and keep(e))
            for name in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}


def make_harness(lease: DomainLease, tmp_path: Path) -> RosHarness:
    env = dict(os.environ)
    env.update(lease.env())
    group = ProcessGroup(env=env, log_dir=tmp_path / 'logs')
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=lease.domain_id)
    node = rclpy.create_node('test_client', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    return RosHarness(node, executor, group, lease, tmp_path)


def close_harness(harness: RosHarness) -> list[str]:
    """Stop children and the client; return the names of children that had to be killed late."""
    harness.group.stop()
    survivors = [p.name for p in harness.group.processes if p.alive()]
    harness.executor.shutdown()
    harness.node.destroy_node()
    rclpy.try_shutdown(context=harness.node.context)
    harness.lease.release()
    return survivors
