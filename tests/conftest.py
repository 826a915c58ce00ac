"""Shared fixtures. ROS discovery is localhost-only for the whole test session."""

import os

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


@pytest.fixture
def ros_graph(tmp_path):
    """An isolated ROS graph: unique domain, a client node, and children stopped at the end."""
    from ros_harness import close_harness, make_harness
    from sapientino_launch.ros_domain import reserve_domain

    harness = make_harness(reserve_domain(), tmp_path)
    try:
        yield harness
    finally:
        survivors = close_harness(harness)
        assert not survivors, f'processes outlived the test: {survivors}'
