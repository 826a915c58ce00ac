"""The recorder on a full disk: ./run.sh records onto a small tmpfs the test mounts (as root).

The disk fills up during the training, as it does when another program takes the space: once
the first odometry is on the disk, the test fills what is left. The recorder names the bag in a
clear error, the training goes on to its end, and what was written is recovered with
``bag recover`` once there is space (here: a copy off the tmpfs).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

from test_respawn import AGENT, finish
from test_run_sh import ROOT, assert_no_survivors

EPISODES = 60
BAG_TOOL = ROOT / 'ros_ws' / 'install' / 'sapientino_bag' / 'lib' / 'sapientino_bag' / 'bag'


@pytest.fixture
def tiny_disk(tmp_path):
    """A 4 MiB tmpfs; skipped with the reason where it cannot be mounted."""
    mount_point = tmp_path / 'tiny'
    mount_point.mkdir()
    if os.geteuid() != 0:
        pytest.skip('mounting a tmpfs needs root')
    done = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=4m', 'tmpfs', str(mount_point)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {done.stderr.strip() or done.returncode}')
    try:
        yield mount_point
    finally:
        subprocess.run(['umount', '-l', str(mount_point)], capture_output=True)


def odometry_on_disk(disk: Path) -> bool:
    """True once a complete chunk with an ``/odom`` message is in one of the bag's files."""
    from mcap.records import Channel, Message
    from sapientino_bag.mcap_scan import McapScan

    for path in disk.glob('*/*.mcap'):
        odom = set()
        for record in McapScan(path).records():
            if isinstance(record, Channel) and record.topic == '/odom':
                odom.add(record.id)
            elif isinstance(record, Message) and record.channel_id in odom:
                return True
    return False


def fill(disk: Path) -> None:
    """Take every free byte of ``disk`` (the way another program would)."""
    block = b'\0' * 4096
    with open(disk / 'filler', 'wb', buffering=0) as handle:
        try:
            while True:
                handle.write(block)
        except OSError:
            pass


def test_a_full_disk_stops_the_recording_not_the_training(tmp_path, tiny_disk):
    from sapientino_bag.bag_reader import BagReader
    from sapientino_bag.metadata import read_metadata

    run_dir, out = tmp_path / 'run', tmp_path / 'run_sh.out'
    with open(out, 'w') as handle:
        proc = subprocess.Popen(
            [str(ROOT / 'run.sh'), '--run-dir', str(run_dir), '--bag-dir', str(tiny_disk),
             '--episodes', str(EPISODES), '--max-episode-steps', '40', *AGENT], cwd=ROOT,
            stdout=handle, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while not odometry_on_disk(tiny_disk):
            assert proc.poll() is None, 'the run ended before any odometry reached the disk'
            assert time.monotonic() < deadline, 'no odometry on the disk after 240 s'
            time.sleep(0.2)
        assert not (run_dir / 'summary.json').exists(), 'training ended before the disk filled'
        fill(tiny_disk)
        text = finish(proc, out)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, text
    summary = json.loads((run_dir / 'summary.json').read_text())
    assert summary['episodes'] == EPISODES and summary['interrupted'] is False
    (bag,) = [p for p in tiny_disk.iterdir() if p.is_dir()]
    log = (run_dir / 'logs' / 'recorder_node.log').read_text(errors='replace')
    assert f'{bag}: cannot write {bag.name}_0.mcap: No space left on device' in log, log
    assert f'bag recover {bag}' in log and 'the other nodes go on' in log
    assert 'bag left incomplete' in log
    # Space again: a copy off the full disk is recovered with the user's command.
    copy = tmp_path / bag.name
    shutil.copytree(bag, copy)
    done = subprocess.run([str(BAG_TOOL), 'recover', str(copy)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr + done.stdout
    metadata = read_metadata(copy)
    messages = list(BagReader(copy).messages())
    assert metadata.message_count == len(messages) > 0
    assert any(m.topic == '/odom' for m in messages)
    assert_no_survivors(run_dir)
