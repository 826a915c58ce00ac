"""The ROS-free pieces behind respawn, resume and a full disk (the real-process tests are in
test_respawn.py, test_resume.py and test_disk_full.py)."""

from __future__ import annotations

import csv
import errno
import os

import numpy as np
import pytest
import torch
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message

from crm_agent.dqn import DQNConfig
from crm_agent.learner import Learner
from crm_agent.lockstep import LockstepAgent, Phase, RobotLockstep
from crm_agent.peer_return import Announcement, PeerReturns, map_key
from crm_agent.run_log import RunLog, drop_rows_after
from sapientino_bag import mcap_writer
from sapientino_bag.bag_reader import BagReader
from sapientino_bag.errors import BagError
from sapientino_bag.mcap_writer import BagWriter, TopicSpec
from sapientino_bag.metadata import read_metadata
from sapientino_bag.recover import recover_bag
from sapientino_contract.features import OBS_DIM

torch.set_num_threads(1)
T0 = 1_700_000_000_000_000_000


def test_a_latched_input_heard_again_is_a_return_and_a_change_is_told_apart():
    peers = PeerReturns()
    grid = map_key(9, 4, bytes(36))
    assert peers.announced('r1', 'map', grid) is Announcement.FIRST
    assert peers.announced('r2', 'map', map_key(9, 4, bytes(36))) is Announcement.FIRST
    assert peers.announced('r1', 'map', map_key(9, 4, bytes(36))) is Announcement.SAME
    assert peers.announced('r1', 'map', map_key(9, 4, b'\x64' + bytes(35))) \
        is Announcement.CHANGED
    assert peers.announced('r1', 'task', (3, '[]')) is Announcement.FIRST
    assert peers.announced('r1', 'task', (3, '[[1]]')) is Announcement.CHANGED
    assert peers.total_returns == 1 and peers.returns == {('r1', 'map'): 1}


def _agent(episodes=4, eval_every=2):
    learner = Learner(OBS_DIM, 3, DQNConfig(hidden=8), seed=0)
    return LockstepAgent(learner, np.array([0, 1]), True, 10, train=True, episodes=episodes,
                         eval_every=eval_every, eval_episodes=1)


def test_an_episode_cut_by_a_returning_peer_is_counted_and_handed_out_again():
    agent = _agent()
    robot = RobotLockstep('r')
    assert agent.cut_by_peer(robot) is False            # idle: nothing was cut
    assert agent.next_episode() is False
    robot.begin_reset(greedy=False)
    generation = robot.reset_generation
    robot.monitor_reset_done(1)
    robot.sim_reset_done()
    assert robot.phase is Phase.RUNNING
    assert agent.cut_by_peer(robot) is True and agent.peer_restarts == 1
    assert agent.started_train == 0
    assert agent.next_episode() is False                 # the same kind again
    robot.begin_reset(greedy=False)
    assert robot.reset_generation == generation + 1       # older service answers are ignored


def test_the_schedule_resumes_where_the_checkpoint_left_it():
    agent = _agent(episodes=6)
    robot = RobotLockstep('r')
    kinds = []
    for _ in range(3):   # two training episodes, then the evaluation they made due
        kinds.append(greedy := agent.next_episode())
        robot.greedy = greedy
        agent._finish(robot)
    assert kinds == [False, False, True]
    stored = agent.schedule_state()
    resumed = _agent(episodes=6)
    resumed.learner.episodes = agent.learner.episodes
    resumed.resume(stored)
    rest = []
    while (greedy := resumed.next_episode()) is not None:
        rest.append(greedy)
        robot.greedy = greedy
        resumed._finish(robot)
    assert rest == [False, False, True, False, False, True]
    assert resumed.finished_train == 6
    with pytest.raises(ValueError, match='counts 0 training episodes, its schedule 2'):
        _agent().resume(stored)


def test_resuming_drops_the_history_after_the_checkpoint(tmp_path):
    log = RunLog(tmp_path, tensorboard=False)
    for episode, greedy in ((1, False), (2, False), (1, True), (3, False), (2, True)):
        log.episode({'episode': episode, 'robot': '', 'env_steps': 0, 'updates': 0,
                     'length': 1, 'return': 0.0, 'success': False, 'epsilon': 0.0,
                     'greedy': greedy, 'wall_s': 0.0})
    log.evaluation({'episode': 2, 'env_steps': 0, 'updates': 0, 'success_rate': 0.0,
                    'mean_length': 1.0})
    log.evaluation({'episode': 3, 'env_steps': 0, 'updates': 0, 'success_rate': 0.0,
                    'mean_length': 1.0})
    log.close()
    assert drop_rows_after(tmp_path, train_episodes=2, greedy_episodes=1) == 3
    rows = list(csv.DictReader((tmp_path / 'episodes.csv').open()))
    assert [(r['episode'], r['greedy']) for r in rows] == [('1', '0'), ('2', '0'), ('1', '1')]
    assert [r['episode'] for r in csv.DictReader((tmp_path / 'evaluations.csv').open())] \
        == ['2']
    assert drop_rows_after(tmp_path, 2, 1) == 0


def _odometry(i: int) -> bytes:
    msg = Odometry()
    msg.pose.pose.position.x = float(i)
    return serialize_message(msg)


def test_a_killed_bag_is_recovered_and_continued_in_a_new_split(tmp_path):
    folder = tmp_path / 'bag'
    killed = BagWriter(folder, chunk_interval=0.0)
    killed.add_topic(TopicSpec('/odom', 'nav_msgs/msg/Odometry'))
    for i in range(10):
        killed.write('/odom', _odometry(i), T0 + i)
    killed._file.stream.close()          # what SIGKILL leaves: no summary, no metadata.yaml
    with pytest.raises(BagError, match='not an empty folder'):
        BagWriter(folder)
    metadata, recovered = recover_bag(folder)
    assert len(recovered) == 1 and metadata.message_count == 10
    with BagWriter(folder, continue_from=metadata) as writer:
        writer.add_topic(TopicSpec('/odom', 'nav_msgs/msg/Odometry'))
        for i in range(10, 15):
            writer.write('/odom', _odometry(i), T0 + i)
    final = read_metadata(folder)
    assert [f.path for f in final.files] == ['bag_0.mcap', 'bag_1.mcap']
    assert final.message_count == 15 and final.topics[0].message_count == 15
    assert [m.log_time - T0 for m in BagReader(folder).messages()] == list(range(15))


def test_a_full_disk_stops_the_bag_with_a_named_error_and_leaves_it_recoverable(
        tmp_path, monkeypatch):
    folder = tmp_path / 'bag'
    budget = {'left': 6000}
    real_write = mcap_writer._UnbufferedFile.write

    def write(self, data):          # a disk with 6000 bytes free: the last write is partial
        if len(data) > budget['left']:
            real_write(self, bytes(data)[:budget['left']])
            budget['left'] = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        budget['left'] -= len(data)
        return real_write(self, data)

    monkeypatch.setattr(mcap_writer._UnbufferedFile, 'write', write)
    writer = BagWriter(folder, chunk_size=1500)
    writer.add_topic(TopicSpec('/odom', 'nav_msgs/msg/Odometry'))
    written = 0
    with pytest.raises(BagError) as error:
        for i in range(10_000):
            writer.write('/odom', _odometry(i), T0 + i)
            written += 1
    message = str(error.value)
    assert str(folder) in message and 'No space left on device' in message
    assert f'bag recover {folder}' in message
    with pytest.raises(BagError):
        writer.write('/odom', _odometry(0), T0)
    assert writer.dropped == 2
    with pytest.raises(BagError):
        writer.close()
    assert not (folder / 'metadata.yaml').exists()
    monkeypatch.undo()                                      # space again
    metadata, _ = recover_bag(folder)
    recovered = [m.log_time - T0 for m in BagReader(folder).messages()]
    assert 0 < len(recovered) <= written and recovered == list(range(len(recovered)))
    assert metadata.message_count == len(recovered)


def test_resets_wait_for_a_returned_peer_and_drain_after_a_timeout():
    from crm_agent.reset_gate import ResetGate

    gate = ResetGate(grace_s=1.0, drain_s=4.0)
    assert gate.may_reset('r1', 0.0, services_ready=True)
    assert gate.monitor_answered('r1', episode=3, generation=1, now=0.0) is None  # no fault
    gate.peer_returned('r1', now=10.0)
    assert not gate.may_reset('r1', 10.5, services_ready=True)      # grace
    assert not gate.may_reset('r1', 11.5, services_ready=False)     # services not back
    assert gate.waiting == {'r1'}
    assert gate.may_reset('r1', 11.5, services_ready=True) and not gate.waiting
    gate.step_timed_out('r2')
    assert gate.monitor_answered('r2', episode=7, generation=5, now=20.0) == 24.0
    assert gate.due_sim_resets(23.9, {'r2': 5}) == []
    ((robot, held),) = gate.due_sim_resets(24.0, {'r2': 5})
    assert robot == 'r2' and (held.episode, held.generation) == (7, 5)
    assert gate.due_sim_resets(30.0, {'r2': 5}) == []                # handed out once
    gate.step_timed_out('r2')
    gate.monitor_answered('r2', episode=8, generation=6, now=40.0)
    assert gate.due_sim_resets(50.0, {'r2': 7}) == [] and not gate.pending  # superseded
    assert gate.monitor_answered('r2', episode=9, generation=7, now=50.0) is None  # drained once
