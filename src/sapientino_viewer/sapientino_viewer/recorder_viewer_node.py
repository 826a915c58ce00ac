"""The recorder and the viewer in one process: what ``./run.sh --view`` starts when it records.

A viewer in its own process subscribes to every topic a client watches, so every publisher of
the lockstep chain (sim, monitor, agent) sends each message to one more process, and the viewer
takes each one again; on a machine whose cores the graph already fills that comes straight out
of the training rate. Here the viewer forwards the very bytes the recorder takes
(:attr:`sapientino_bag.recorder_node.RecorderNode.batch_listeners`): no second reader of a
recorded volatile topic exists, and nothing is taken twice. Latched topics and topics the
recorder does not record keep a subscription of the viewer's (:class:`ViewerNode`).

Parameters: the recorder's (:mod:`sapientino_bag.recorder_node`) and the viewer's
(:mod:`sapientino_viewer.viewer_node`) under their own names, e.g. ``output``, ``port``,
``host``. SIGINT/SIGTERM stop the viewer and close the bag.
"""

from __future__ import annotations

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from sapientino_bag.errors import BagError
from sapientino_bag.recorder_node import RecorderNode
from sapientino_contract.node_main import run_node
from sapientino_viewer.viewer_node import ViewerNode


def make_nodes() -> RecorderNode:
    """The recorder, with its viewer as ``recorder.viewer`` (parameters go to both)."""
    recorder = RecorderNode()
    try:
        recorder.viewer = ViewerNode(recorder=recorder)
    except BaseException:
        recorder.close()
        raise
    return recorder


def spin_both(recorder: Node, stop_requested) -> None:
    executor = SingleThreadedExecutor()
    executor.add_node(recorder)
    executor.add_node(recorder.viewer)
    executor.spin()


def close_both(recorder: RecorderNode, interrupted: bool) -> None:
    viewer = recorder.viewer
    try:
        viewer.close()
        viewer.destroy_node()
    finally:
        recorder.close()


def main(args=None) -> None:
    run_node('recorder_viewer_node: error', make_nodes, args,
             config_errors=(BagError, OSError, ValueError), config_status=1,
             spin=spin_both, close=close_both)
