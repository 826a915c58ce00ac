"""Robots on another machine: two network namespaces joined by a veth pair (as root).

One namespace holds two robots (``sim_node`` + ``monitor_node`` under /robot1 and /robot2), the
other ``agent_node``; they discover each other only through ``ROS_STATIC_PEERS`` over UDP
(``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: Fast DDS's shared-memory transport would otherwise carry
the data through /dev/shm across the namespaces, and the veth would see no packet -- its
counters are checked). Then the link is cut for 5 s (``ip link set ... down``; the sch_netem
qdisc does not work here): the stuck lockstep episodes restart after ``step_timeout`` and the
training goes on to its end; in real-time evaluation the agent holds still while its odometry
is stale and drives on afterwards. Skipped with the reason where namespaces cannot be made.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import time
from pathlib import Path

import pytest

from sapientino_launch.process_group import ProcessGroup, find_executable, tail
from sapientino_launch.ros_domain import reserve_domain
from sapientino_launch.train import write_params
from transition_replay import check_chained

EPISODES, MAX_STEPS, STEP_TIMEOUT = 16, 40, 3.0
ROBOTS = ('robot1', 'robot2')


def ip(*args: str) -> str:
    done = subprocess.run(['ip', *args], capture_output=True, text=True, timeout=20)
    if done.returncode != 0:
        raise RuntimeError(f'ip {" ".join(args)}: {done.stderr.strip()}')
    return done.stdout


def packets(namespace: str, device: str) -> int:
    """Packets sent plus received on ``device``, read inside its namespace."""
    stats = json.loads(ip('-n', namespace, '-s', '-j', 'link', 'show', device))[0]['stats64']
    return int(stats['tx']['packets']) + int(stats['rx']['packets'])


@pytest.fixture
def two_hosts():
    """Namespaces 'robots' (10.213.x.1) and 'agent' (10.213.x.2) joined by a veth pair."""
    if os.geteuid() != 0:
        pytest.skip('network namespaces need root')
    tag = os.getpid() % 100000
    hosts = {'robots': (f'sapi_rob_{tag}', f'sr{tag}', f'10.213.{tag % 250}.1'),
             'agent': (f'sapi_agt_{tag}', f'sa{tag}', f'10.213.{tag % 250}.2')}
    made = []
    try:
        for namespace, _, _ in hosts.values():
            try:
                ip('netns', 'add', namespace)
            except RuntimeError as error:
                pytest.skip(f'cannot make a network namespace here: {error}')
            made.append(namespace)
        (ns_r, dev_r, addr_r), (ns_a, dev_a, addr_a) = hosts['robots'], hosts['agent']
        try:
            ip('link', 'add', dev_r, 'type', 'veth', 'peer', 'name', dev_a)
        except RuntimeError as error:
            pytest.skip(f'cannot make a veth pair here: {error}')
        for namespace, device, address in hosts.values():
            ip('link', 'set', device, 'netns', namespace)
            ip('-n', namespace, 'addr', 'add', f'{address}/24', 'dev', device)
            ip('-n', namespace, 'link', 'set', device, 'up')
            ip('-n', namespace, 'link', 'set', 'lo', 'up')
        yield hosts
    finally:
        for namespace in made:   # deleting a namespace deletes its end of the veth pair too
            subprocess.run(['ip', 'netns', 'del', namespace], capture_output=True)


def start_in(group: ProcessGroup, host: tuple, peer: tuple, name: str, package: str,
             executable: str, params: dict, params_dir: Path, namespace: str = ''):
    params_file = write_params(params_dir / f'{name}.yaml', params)
    argv = ['ip', 'netns', 'exec', host[0], str(find_executable(package, executable)),
            '--ros-args', '--params-file', str(params_file)]
    if namespace:
        argv += ['-r', f'__ns:=/{namespace}']
    return group.start(name, argv, extra_env={'ROS_STATIC_PEERS': peer[2]})


def wait_for(condition, timeout: float, what: str, group: ProcessGroup) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            logs = '\n'.join(f'--- {p.name}:\n{tail(p.log_path)}' for p in group.processes)
            raise AssertionError(f'timed out waiting for {what}\n{logs}')
        time.sleep(0.2)


def test_training_across_two_hosts_survives_a_cut_link(tmp_path, two_hosts):
    robots_host, agent_host = two_hosts['robots'], two_hosts['agent']
    lease = reserve_domain()
    group = ProcessGroup(log_dir=tmp_path / 'logs')
    group.env.update(lease.env())
    group.env.update({'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4',
                      'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'})
    run_dir, params_dir = tmp_path / 'run', tmp_path / 'params'
    episodes_csv = run_dir / 'episodes.csv'

    def logged() -> int:
        return len(episodes_csv.read_text().splitlines()) - 1 if episodes_csv.exists() else 0

    try:
        for index, robot in enumerate(ROBOTS):
            start_in(group, robots_host, agent_host, f'sim_{robot}', 'sapientino_sim',
                     'sim_node', {'map': 'map2_easy', 'mode': 'lockstep', 'seed': index},
                     params_dir, robot)
            start_in(group, robots_host, agent_host, f'monitor_{robot}', 'automaton_monitor',
                     'monitor_node', {'task': 'blue,green', 'mode': 'lockstep'}, params_dir,
                     robot)
        agent = start_in(group, agent_host, robots_host, 'agent_node', 'crm_agent',
                         'agent_node', {
                             'mode': 'train', 'robots': list(ROBOTS), 'episodes': EPISODES,
                             'max_episode_steps': MAX_STEPS, 'step_timeout': STEP_TIMEOUT,
                             'run_dir': str(run_dir), 'record_transitions': True,
                             'eval_every': 0, 'hidden': 16, 'learning_starts': 50,
                             'seed': 1}, params_dir)
        wait_for(lambda: logged() >= 4 or not agent.alive(), 240,
                 'training across the namespaces', group)
        assert agent.alive(), tail(agent.log_path, 40)
        before_cut = packets(robots_host[0], robots_host[1])
        assert before_cut > 1000, f'only {before_cut} packets on the veth: not over UDP?'
        assert packets(agent_host[0], agent_host[1]) > 1000

        ip('-n', robots_host[0], 'link', 'set', robots_host[1], 'down')
        cut_at = logged()
        time.sleep(5.0)                      # the outage itself, not a wait for something
        ip('-n', robots_host[0], 'link', 'set', robots_host[1], 'up')
        wait_for(lambda: not agent.alive(), 300, 'the training to finish after the cut', group)
        log = agent.log_path.read_text(errors='replace')
        assert agent.popen.returncode == 0, log[-3000:]
    finally:
        group.stop()
        lease.release()
    summary = json.loads((run_dir / 'summary.json').read_text())
    assert summary['episodes'] == EPISODES and summary['interrupted'] is False
    assert cut_at < EPISODES
    assert summary['restarted_episodes'] >= 1, summary
    assert f'nothing for {STEP_TIMEOUT:.0f} s while waiting' in log
    assert summary['misaligned_steps'] == 0
    assert packets(robots_host[0], robots_host[1]) > before_cut + 500
    rows = list(csv.DictReader((run_dir / 'transitions.csv').open()))
    assert {r['robot'] for r in rows} == set(ROBOTS)
    assert len(rows) == summary['env_steps']
    check_chained(rows)


def test_realtime_control_holds_still_while_the_link_is_cut_and_resumes(tmp_path, two_hosts):
    """Real-time eval across the namespaces: during the cut the agent's odometry goes stale
    and it holds still (zero Twist, logged); after it, it acts again and ends its episode,
    whose length counts only the ticks it acted on."""
    from test_realtime_eval import scripted_checkpoint

    from crm_agent.twist import Action

    robots_host, agent_host = two_hosts['robots'], two_hosts['agent']
    checkpoint = scripted_checkpoint(tmp_path / 'scripted.pt', {0: Action.LEFT, 1: Action.LEFT})
    lease = reserve_domain()
    group = ProcessGroup(log_dir=tmp_path / 'logs')
    group.env.update(lease.env())
    group.env.update({'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4',
                      'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'})
    run_dir, params_dir = tmp_path / 'run', tmp_path / 'params'
    ticks = 150   # control ticks with fresh odometry (0.1 s each): 15 s of acting
    try:
        start_in(group, robots_host, agent_host, 'sim_robot1', 'sapientino_sim', 'sim_node',
                 {'map': 'map2_easy', 'mode': 'realtime', 'rate': 10.0}, params_dir, 'robot1')
        start_in(group, robots_host, agent_host, 'monitor_robot1', 'automaton_monitor',
                 'monitor_node', {'task': 'blue,green', 'mode': 'realtime'}, params_dir,
                 'robot1')
        agent = start_in(group, agent_host, robots_host, 'agent_node', 'crm_agent',
                         'agent_node', {
                             'mode': 'eval', 'lockstep': False, 'checkpoint': str(checkpoint),
                             'robots': ['robot1'], 'episodes': 1, 'max_episode_steps': ticks,
                             'control_period': 0.1, 'odom_timeout': 0.5,
                             'run_dir': str(run_dir)}, params_dir)
        wait_for(lambda: 'starting 1 eval episodes' in agent.log_path.read_text(
            errors='replace') or not agent.alive(), 120, 'the agent to start', group)
        # Acting: odometry and commands flow over the veth (10 Hz each way).
        flowing = packets(robots_host[0], robots_host[1]) + 40
        wait_for(lambda: packets(robots_host[0], robots_host[1]) > flowing
                 or not agent.alive(), 60, 'odometry and commands over the veth', group)
        assert agent.alive(), tail(agent.log_path, 40)
        started_log = agent.log_path.read_text(errors='replace')
        ip('-n', robots_host[0], 'link', 'set', robots_host[1], 'down')
        time.sleep(5.0)                      # the outage itself, not a wait for something
        during = agent.log_path.read_text(errors='replace')[len(started_log):]
        ip('-n', robots_host[0], 'link', 'set', robots_host[1], 'up')
        wait_for(lambda: not agent.alive(), 120, 'the episode to end after the cut', group)
        log = agent.log_path.read_text(errors='replace')
        assert agent.popen.returncode == 0, log[-3000:]
    finally:
        group.stop()
        lease.release()
    assert "robot 'robot1': no fresh odometry (or DFA state): holding still" in during, during
    summary = json.loads((run_dir / 'summary.json').read_text())
    assert summary['greedy_episodes'] == 1 and summary['mean_greedy_steps'] == ticks
    assert summary['interrupted'] is False
    assert summary['wall_time_s'] > ticks * 0.1 + 4.0   # the outage did not count as ticks
