"""crm_agent.realtime.RealtimeAgent: the real-time episode logic of agent_node, without ROS."""

import numpy as np

from crm_agent.lockstep import Odometry
from crm_agent.realtime import Drive, EpisodeEnd, Hold, Phase, RealtimeAgent

# 'blue, green': 0 start, 1 blue seen, 2 goal (accepting), 3 failure
ACCEPTING, FAILURE = [2], [3]


def agent(episodes=2, max_steps=3, robots=('a',)):
    # the policy: FORWARD (1) in state 0, LEFT (0) elsewhere
    return RealtimeAgent(robots, lambda features, u: 1 if u == 0 else 0, episodes, max_steps,
                         initial_state=0, accepting=ACCEPTING, failure=FAILURE)


def odom(stamp, v=0.2):
    return Odometry(np.zeros(6, np.float32), v, stamp)


def running(a, name='a', now=0.0):
    assert a.begin(name)
    a.monitor_reset_done(name)
    a.robot_reset_done(name)
    a.on_odometry(name, odom(1), now)


def test_holds_still_until_the_reset_is_answered_and_odometry_is_fresh():
    a = agent()
    a.on_odometry('a', odom(1), 0.0)
    assert a.control('a', 0.0, 0.5) == Hold('waiting')      # no DFA state yet
    assert a.begin('a') and a.robots['a'].phase == Phase.RESETTING
    a.monitor_reset_done('a')
    assert a.control('a', 0.0, 0.5) == Hold('resetting')
    a.robot_reset_done('a')                                 # the robot moved: old odometry gone
    assert a.control('a', 0.0, 0.5) == Hold('waiting')
    a.on_odometry('a', odom(2, v=0.3), 1.0)
    assert a.control('a', 1.2, 0.5) == Drive(1, 0.3)
    assert a.control('a', 1.6, 0.5) == Hold('waiting')      # 0.6 s old: stale


def test_a_robot_that_cannot_reset_keeps_its_odometry():
    a = agent()
    a.on_odometry('a', odom(1), 0.0)
    a.begin('a')
    a.monitor_reset_done('a')
    a.robot_reset_done('a', moved=False)
    assert a.control('a', 0.1, 0.5) == Drive(1, 0.2)


def test_the_dfa_state_picks_the_action_and_the_goal_ends_the_episode():
    a = agent()
    running(a)
    assert a.control('a', 0.0, 1.0).action == 1
    a.on_dfa_state('a', 1)
    assert a.control('a', 0.0, 1.0).action == 0
    a.on_dfa_state('a', 2)
    assert a.control('a', 0.0, 1.0) == EpisodeEnd('a', 2, True)
    assert a.robots['a'].phase == Phase.OVER and a.finished == 1
    assert a.control('a', 0.0, 1.0) == Hold('over')


def test_failure_and_the_time_limit_end_an_episode_unsuccessfully():
    a = agent(max_steps=2)
    running(a)
    a.on_dfa_state('a', 3)
    assert a.control('a', 0.0, 1.0) == EpisodeEnd('a', 0, False)
    running(a)
    assert isinstance(a.control('a', 0.0, 1.0), Drive)
    assert isinstance(a.control('a', 0.0, 1.0), Drive)
    assert a.control('a', 0.0, 1.0) == EpisodeEnd('a', 2, False)


def test_the_episode_budget_is_shared_by_the_robots_and_then_all_are_over():
    a = agent(episodes=2, robots=('a', 'b', 'c'))
    assert a.begin('a') and a.begin('b')
    assert not a.begin('c') and a.robots['c'].phase == Phase.OVER
    assert not a.done
    for name in ('a', 'b'):
        a.monitor_reset_done(name)
        a.robot_reset_done(name)
        a.on_odometry(name, odom(1), 0.0)
        a.on_dfa_state(name, 2)
        assert isinstance(a.control(name, 0.0, 1.0), EpisodeEnd)
    assert a.done and a.started == a.finished == 2


def test_greedy_episodes_through_a_loop_breaker_do_not_repeat_an_action_from_a_state():
    from crm_agent.loop_breaker import LoopBreaker

    def policy(features, u, allowed):           # FORWARD unless told otherwise
        return 1 if allowed is None else int(np.flatnonzero(allowed[0])[0])
    a = RealtimeAgent(['a'], policy, 2, 10, initial_state=0, accepting=ACCEPTING,
                      failure=FAILURE, loops=LoopBreaker(5))
    running(a)
    # the same odometry every tick (a robot that does not move): every action once, then anew
    assert [a.control('a', 0.0, 1.0).action for _ in range(7)] == [1, 0, 2, 3, 4, 1, 0]
    a.on_dfa_state('a', 2)
    assert isinstance(a.control('a', 0.0, 1.0), EpisodeEnd)
    running(a)                                  # a new episode: nothing taken yet
    assert a.control('a', 0.0, 1.0).action == 1
