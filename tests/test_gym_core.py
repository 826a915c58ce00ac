"""sapientino_gym's ROS-free core: observation, action Twists, step pairing."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from automaton_monitor.monitor import StepRecord
from automaton_monitor.task import StepResult
from crm_agent.agent_setup import odometry_from_message
from crm_agent.twist import Action, action_to_twist as agent_action_to_twist
from sapientino_contract.dynamics import Action as SimAction, action_command
from sapientino_contract.features import Extent, odometry_features
from sapientino_gym.action_twist import ACTION_NAMES, action_to_twist
from sapientino_gym.observation import observation
from sapientino_gym.ros_robot import odometry_of
from sapientino_gym.step_pairing import LockstepPairing, Odometry, RealtimeSteps
from sapientino_sim.sim_node import SimNode, _stamp
from sapientino_sim.simulator import SimConfig, Simulator


@pytest.mark.parametrize('pose', [(0.0, 0.0, 0.0, 0.0), (8.0, 3.0, math.pi, 0.4),
                                  (2.5, 1.25, -2.0, 0.2), (4.0, 2.0, math.pi / 2, 0.1)])
def test_observation_is_the_agents_features_plus_the_dfa_one_hot(pose):
    obs = observation(*pose, dfa_state=1, n_states=3, extent=Extent(9, 4))
    features = odometry_features(*pose, Extent(9, 4))
    assert np.array_equal(obs[:6], np.clip(features, -1, 1))
    assert obs[6:].tolist() == [0.0, 1.0, 0.0] and obs.dtype == np.float32


def test_observation_equals_the_agents_features_on_real_simulator_steps():
    """The odometry messages sim_node publishes, read by the gym and by agent_node: the same
    float32 numbers, bit for bit, over random episodes that hit walls and turn every way."""
    sim = Simulator(SimConfig(map='map3_hard', random_start=True, random_start_speed=0.5,
                              seed=4))
    extent = Extent(sim.grid.cols, sim.grid.rows)
    rng = np.random.default_rng(0)
    seen = []
    for _ in range(10):
        sim.reset()
        for _ in range(60):
            action = int(rng.integers(len(SimAction)))
            sim.step(*action_command(sim.dyn, sim.state, action))
            msg = SimNode._odometry(SimpleNamespace(sim=sim, _odom_msg=None),
                                   _stamp(sim.sim_time_ns))
            odom = odometry_of(msg)
            gym = observation(odom.x, odom.y, odom.yaw, odom.v, dfa_state=0, n_states=2,
                              extent=extent)
            agent = odometry_from_message(msg, extent).features
            assert np.array_equal(gym[:6], np.clip(agent, -1.0, 1.0)), (sim.state, gym, agent)
            seen.append(agent)
    seen = np.array(seen)
    # the walk covered the map and every heading and speed, so the comparison means something
    assert np.ptp(seen[:, 0]) > 0.5 and np.ptp(seen[:, 1]) > 0.5
    assert seen[:, 2].min() < -0.8 and seen[:, 3].max() > 0.8 and np.ptp(seen[:, 4]) > 1.0


def test_observation_rejects_a_dfa_state_outside_the_task():
    with pytest.raises(ValueError, match='DFA state 3'):
        observation(0, 0, 0, 0, dfa_state=3, n_states=3, extent=Extent(9, 4))


@pytest.mark.parametrize('v_last', [0.0, 0.1, 0.4])
@pytest.mark.parametrize('action', range(5))
def test_action_twists_are_the_contracts(action, v_last):
    assert ACTION_NAMES[action] == Action(action).name == SimAction(action).name
    assert action_to_twist(action, v_last) == tuple(agent_action_to_twist(action, v_last))


def record(episode, step, reward=-0.1):
    return StepRecord(episode, step, 0, StepResult(0, reward, False, False), ())


def test_lockstep_pairs_odometry_and_records_by_index_whatever_the_arrival_order():
    pairing = LockstepPairing()
    pairing.start_episode()
    pairing.on_odometry(Odometry(2.0, 1.0, 0.0, 0.0))       # #0 before the reset answer
    pairing.on_record(record(3, 1))                           # step 1 before step 0
    pairing.set_episode(4)                                    # the monitor said episode 4
    assert pairing.records == {}                              # episode 3's record dropped
    pairing.on_record(record(4, 0))
    assert pairing.pair(0)[0].x == 2.0 and pairing.pair(1) is None
    pairing.on_record(record(4, 1, reward=-0.5))
    assert pairing.pair(1) is None                            # odometry #1 not yet here
    pairing.on_odometry(Odometry(2.1, 1.0, 0.0, 0.1))
    odom, rec = pairing.pair(1)
    assert odom.x == 2.1 and rec.result.reward == -0.5


def test_realtime_keeps_the_newest_stamp_and_this_episodes_events():
    steps = RealtimeSteps()
    steps.forget(episode=2)
    steps.on_odometry(Odometry(1.0, 0.0, 0.0, 0.0, stamp_ns=20))
    steps.on_odometry(Odometry(0.5, 0.0, 0.0, 0.0, stamp_ns=10))   # older: dropped
    assert steps.latest.x == 1.0 and steps.received == 1
    steps.on_record(record(1, 5))
    steps.on_record(record(2, 1))
    assert [r.episode for r in steps.take_events()] == [2] and steps.take_events() == []
