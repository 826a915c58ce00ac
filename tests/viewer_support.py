"""Shared by the viewer tests: start the viewer on a free port and read the address it prints."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from sapientino_launch.process_group import ros_args

CLIENT_DIR = Path(__file__).parent / 'foxglove_client'
ADDRESS = re.compile(r'Foxglove WebSocket server on (ws://[^ ]+)')


def start_viewer(ros_graph, name: str = 'viewer', executable: str = 'viewer_node', **params):
    proc = ros_graph.start_node(name, 'sapientino_viewer', executable,
                                ros_args(params={'port': 0, **params}))
    found = []

    def printed() -> bool:
        ros_graph.check_alive()
        found[:] = ADDRESS.findall(proc.log_path.read_text()) if proc.log_path.exists() else []
        return bool(found)

    ros_graph.spin_until(printed, timeout=60.0, what='the viewer printing its address')
    return proc, found[0]


def node_client() -> list[str]:
    """``node client.js`` (Foxglove's own client); skips the test if node or the packages are
    missing (scripts/setup_env.sh installs them with npm ci when npm exists)."""
    node = shutil.which('node')
    if node is None:
        pytest.skip('node is not installed: the Foxglove client test needs Node.js (>= 18)')
    if not (CLIENT_DIR / 'node_modules' / '@foxglove' / 'ws-protocol').is_dir():
        pytest.skip(f'npm packages missing in {CLIENT_DIR}: run `npm ci` there '
                    '(scripts/setup_env.sh does it when npm exists)')
    return [node, str(CLIENT_DIR / 'client.js')]
