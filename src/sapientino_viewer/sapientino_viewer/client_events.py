"""What Foxglove clients ask of the server, handed from the server's threads to the node.

No ROS here. The Foxglove SDK calls a server listener from its own threads; the node must touch
rclpy only from its executor, so the listener only records the request (a thread-safe queue and
an event) and wakes the node (an rclpy guard condition, whose trigger is thread-safe); the node
acts on it in its executor.

Client publishing is refused twice: the server does not offer the ``clientPublish``
capability unless it is switched on, and this listener drops client channels and data when it
is off, whatever a client sends.
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass


@dataclass(frozen=True)
class ClientAdvertise:
    client: int
    channel: int
    topic: str
    encoding: str
    schema_name: str


@dataclass(frozen=True)
class ClientUnadvertise:
    client: int
    channel: int


@dataclass(frozen=True)
class ClientData:
    client: int
    channel: int
    data: bytes


class ClientEvents:
    """A Foxglove ``ServerListener``: subscription changes wake the node; client publishing is
    queued only when ``allow_publish`` is true."""

    def __init__(self, allow_publish: bool = False, wake=lambda: None) -> None:
        self.allow_publish = allow_publish
        self.wake = wake        # called from the server's threads: must be thread-safe
        self.subscriptions_changed = threading.Event()
        self.published: queue.SimpleQueue = queue.SimpleQueue()
        self.refused = 0        # client messages dropped because publishing is off

    def on_subscribe(self, client, channel) -> None:
        self.subscriptions_changed.set()
        self.wake()

    def on_unsubscribe(self, client, channel) -> None:
        self.subscriptions_changed.set()
        self.wake()

    def on_client_advertise(self, client, channel) -> None:
        if not self.allow_publish:
            self.refused += 1
            return
        self.published.put(ClientAdvertise(client.id, channel.id, channel.topic,
                                           channel.encoding, channel.schema_name))
        self.wake()

    def on_client_unadvertise(self, client, client_channel_id: int) -> None:
        if self.allow_publish:
            self.published.put(ClientUnadvertise(client.id, client_channel_id))

    def on_message_data(self, client, client_channel_id: int, data: bytes) -> None:
        if not self.allow_publish:
            self.refused += 1
            return
        self.published.put(ClientData(client.id, client_channel_id, bytes(data)))
        self.wake()

    def pending(self) -> list:
        items = []
        while True:
            try:
                items.append(self.published.get_nowait())
            except queue.Empty:
                return items
