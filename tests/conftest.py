"""Shared fixtures. ROS discovery is localhost-only for the whole test session."""

import atexit
import os
import shutil
import tempfile

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

# Translated DFAs go to a cache of this test session (inherited by the processes tests start),
# not to the user's ~/.cache: a test never depends on what an earlier run left there.
if 'SAPIENTINO_DFA_CACHE' not in os.environ:
    _dfa_cache = tempfile.mkdtemp(prefix='sapientino-dfa-cache-')
    os.environ['SAPIENTINO_DFA_CACHE'] = _dfa_cache
    atexit.register(shutil.rmtree, _dfa_cache, ignore_errors=True)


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
