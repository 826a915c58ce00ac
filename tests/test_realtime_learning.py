"""Real-time training cores (no ROS): a tick's composed events, learning between ticks, the
episodes of robots that cannot reset, the schedule of training and greedy episodes."""

import itertools

import numpy as np
import pytest

from automaton_monitor.monitor import EpisodeMonitor
from automaton_monitor.shaping import RewardSettings, transition_reward
from automaton_monitor.task import Task
from crm_agent.crm import decision_states
from crm_agent.dqn import DQNConfig
from crm_agent.learner import Learner
from crm_agent.lockstep import Odometry
from crm_agent.realtime import Drive, EpisodeEnd, Hold, Phase, RealtimeAgent, RealtimeLearning
from crm_agent.realtime_learning import EpisodeSchedule, TickClock, compose_tick, tick_step
from sapientino_contract.dfa_step import decode_dfa_step, encode_dfa_step
from sapientino_contract.features import OBS_DIM

TASKS = ['blue,green', 'red,green,blue']


def records_of(task: Task, events, episode=1):
    """The monitor's own ``dfa/step`` records (realtime mode) of a sequence of colour events,
    through the wire format; the monitor starts in its initial state."""
    monitor = EpisodeMonitor(task, 'realtime')
    monitor.reset()
    out = []
    for event in events:
        record = monitor.on_colour(event)
        if record is not None:
            out.append(decode_dfa_step(record.to_array(), task.n_states))
    return out


def event_record(task: Task, event: str, step: int = 0):
    """A ``dfa/step`` record of ``event`` as the monitor encodes it (every state's row)."""
    rows = [(r.u_next, r.reward, r.terminal, r.success) for r in task.counterfactual(event)]
    first = rows[task.initial]
    return decode_dfa_step(encode_dfa_step(1, step, task.initial, *first, rows), task.n_states)


@pytest.mark.parametrize('shaping', ['none', 'potential'])
@pytest.mark.parametrize('task_string', TASKS)
def test_a_tick_composes_its_events_exactly_from_every_dfa_state(task_string, shaping):
    task = Task.from_task_string(task_string, RewardSettings(shaping=shaping))
    colours = list(task.propositions) + ['white']
    for length in range(0, 4):
        for events in itertools.product(colours, repeat=length):
            records = [event_record(task, e, k) for k, e in enumerate(events)]
            table = compose_tick(task, records)
            for u in range(task.n_states):
                v = u
                for e in events:
                    v = task.step(v, e).u_next
                assert int(table[u, 0]) == v, (events, u)
                if task.is_terminal_state[u]:
                    assert table[u, 1] == 0.0 and table[u, 2] == 1.0
                    continue
                if not events:
                    expected = task.step(u, None).reward
                else:
                    expected = transition_reward(task.dfa, task.reward_settings, task.potential,
                                                 task.distance, u, v)
                assert table[u, 1] == pytest.approx(expected), (events, u)
                assert bool(table[u, 2]) == bool(task.is_terminal_state[v])
                assert bool(table[u, 3]) == (v in task.dfa.accepting)
            if length == 1:   # one event: exactly that event's own row from every state
                np.testing.assert_allclose(table, records[0].table)


def test_the_tick_reward_counts_one_step_cost_and_the_goal_once():
    task = Task.from_task_string('blue,green', RewardSettings(shaping='none'))
    step = tick_step(task, 0, records_of(task, ['blue', 'green']))
    assert step.next_dfa_state in task.dfa.accepting and step.terminal and step.success
    settings = task.reward_settings
    assert step.reward == pytest.approx(settings.step_cost + settings.goal_reward)


def odom(stamp, x=0.0):
    features = np.zeros(OBS_DIM, np.float32)
    features[0] = x
    return Odometry(features, 0.2, stamp)


class FixedLearner(Learner):
    """A real learner whose actions are fixed (FORWARD), to follow what is stored."""

    def act(self, obs, dfa_state, greedy=False):
        return np.ones(len(np.atleast_2d(obs)), dtype=np.int64)


def learning_agent(task_string='blue,green', episodes=3, max_steps=50, crm=True, eval_every=0):
    task = Task.from_task_string(task_string, RewardSettings(shaping='none'))
    description = task.to_description()
    decision = decision_states(task.n_states, description['accepting'],
                               description['failure'])
    learner = FixedLearner(OBS_DIM, task.n_states, DQNConfig(learning_starts=10_000), 0)
    learning = RealtimeLearning(learner, task, decision, crm, eval_every, 1)
    agent = RealtimeAgent(['a'], None, episodes, max_steps, task.initial,
                          description['accepting'], description['failure'], None, learning,
                          train=True)
    return agent, task, learner, decision


def start(agent, monitor_episode=1, stamp=1):
    assert agent.begin('a')
    agent.monitor_reset_done('a', monitor_episode)
    agent.robot_reset_done('a', moved=False)
    agent.on_odometry('a', odom(stamp), 0.0)


def test_every_tick_stores_one_crm_relabelled_transition_with_its_composed_events():
    agent, task, learner, decision = learning_agent()
    start(agent)
    assert agent.control('a', 0.0, 1.0) == Drive(1, 0.2)      # tick 1: nothing to learn yet
    assert len(learner.buffer) == 0
    agent.on_odometry('a', odom(2, x=0.5), 0.1)
    assert isinstance(agent.control('a', 0.1, 1.0), Drive)    # tick 2: no event in between
    assert len(learner.buffer) == len(decision) and learner.env_steps == 1
    for record in records_of(task, ['blue', 'green']):        # both within one period
        assert agent.on_record('a', record)
    agent.on_odometry('a', odom(3, x=0.9), 0.2)
    end = agent.control('a', 0.2, 1.0)
    assert isinstance(end, EpisodeEnd) and end.success and not end.greedy
    assert learner.env_steps == 2 and len(learner.buffer) == 2 * len(decision)
    stored = learner.buffer.transitions()
    last = slice(len(decision), 2 * len(decision))
    np.testing.assert_array_equal(stored.dfa_state[last], decision)
    expected = compose_tick(task, records_of(task, ['blue', 'green']))
    np.testing.assert_array_equal(stored.next_dfa_state[last], expected[decision, 0])
    np.testing.assert_allclose(stored.reward[last], expected[decision, 1], rtol=1e-6)
    assert stored.next_obs[-1][0] == pytest.approx(0.9) and stored.obs[-1][0] == pytest.approx(0.5)
    assert stored.terminal[len(decision)] == 1.0         # from u = 0: blue, green = the goal
    settings = task.reward_settings
    assert end.episode_return == pytest.approx(2 * settings.step_cost + settings.goal_reward)
    assert learner.episodes == 1 and agent.misaligned == 0


def test_crm_off_stores_the_real_transition_only():
    agent, task, learner, _ = learning_agent(crm=False)
    start(agent)
    agent.control('a', 0.0, 1.0)
    agent.on_record('a', records_of(task, ['blue'])[0])
    agent.on_odometry('a', odom(2), 0.1)
    agent.control('a', 0.1, 1.0)
    stored = learner.buffer.transitions()
    assert len(learner.buffer) == 1 and stored.dfa_state[0] == 0
    assert stored.next_dfa_state[0] == task.step(0, 'blue').u_next


def test_records_of_another_monitor_episode_or_repeated_are_dropped():
    agent, task, learner, _ = learning_agent()
    start(agent, monitor_episode=2)
    blue = records_of(task, ['blue'], episode=1)[0]
    assert not agent.on_record('a', blue._replace(episode=1))     # the last episode's
    assert agent.on_record('a', blue._replace(episode=2))
    assert not agent.on_record('a', blue._replace(episode=2))     # the same step again
    assert agent.dropped_records == 2
    agent.control('a', 0.0, 1.0)
    assert agent.robots['a'].dfa_state == task.step(0, 'blue').u_next


def test_the_time_limit_ends_an_episode_after_its_last_transition_is_stored():
    agent, task, learner, decision = learning_agent(max_steps=2)
    start(agent)
    for k in range(2):
        agent.on_odometry('a', odom(2 + k), 0.1 * k)
        assert isinstance(agent.control('a', 0.1 * k, 1.0), Drive)
    agent.on_odometry('a', odom(9), 0.3)
    end = agent.control('a', 0.3, 1.0)
    assert end == EpisodeEnd('a', 2, False, end.episode_return, False)
    assert learner.env_steps == 2
    assert not learner.buffer.transitions().terminal.any()   # a time limit is not terminal


def test_greedy_evaluation_episodes_are_not_learned_from():
    agent, task, learner, _ = learning_agent(episodes=2, eval_every=1, max_steps=1)
    start(agent)
    agent.control('a', 0.0, 1.0)
    agent.on_odometry('a', odom(2), 0.1)
    assert not agent.control('a', 0.1, 1.0).greedy      # training episode, 1 step stored
    assert agent.after_episode('a', 'continue', False) == 'continue'
    assert agent.robots['a'].greedy                        # the evaluation comes next
    agent.monitor_reset_done('a', 2)
    agent.robot_reset_done('a', moved=False)
    agent.on_odometry('a', odom(3), 0.2)
    agent.control('a', 0.2, 1.0)
    agent.on_odometry('a', odom(4), 0.3)
    assert agent.control('a', 0.3, 1.0).greedy
    assert learner.env_steps == 1


def test_what_follows_an_episode_on_robots_that_cannot_reset():
    agent, task, learner, _ = learning_agent(episodes=3, max_steps=1)

    def finish_episode():
        agent.on_odometry('a', odom(agent.robots['a'].odometry.held_stamp_ns + 1), 0.0)
        agent.control('a', 0.0, 1.0)
        agent.on_odometry('a', odom(agent.robots['a'].odometry.held_stamp_ns + 1), 0.0)
        assert isinstance(agent.control('a', 0.0, 1.0), EpisodeEnd)

    start(agent)
    finish_episode()
    assert agent.after_episode('a', 'auto', robot_can_reset=True) == 'reset'
    agent.monitor_reset_done('a', 2)
    agent.robot_reset_done('a', moved=False)
    finish_episode()
    assert agent.after_episode('a', 'hold', robot_can_reset=True) == 'hold'
    agent.on_odometry('a', odom(100), 0.0)
    assert agent.control('a', 0.0, 1.0) == Hold('holding')   # zero Twist until resumed
    assert agent.resume('a') and agent.robots['a'].phase == Phase.RESETTING
    assert not agent.resume('a')                             # not holding any more
    agent.monitor_reset_done('a', 3)
    agent.robot_reset_done('a', moved=False)
    finish_episode()
    assert agent.after_episode('a', 'continue', robot_can_reset=False) == 'over'
    assert agent.done
    with pytest.raises(ValueError, match='episode_reset must be one of'):
        agent.after_episode('a', 'teleport', False)


def test_auto_continues_from_where_a_robot_without_reset_stands():
    agent, *_ = learning_agent(episodes=2, max_steps=1)
    start(agent)
    agent.control('a', 0.0, 1.0)
    agent.on_odometry('a', odom(2), 0.0)
    agent.control('a', 0.0, 1.0)
    assert agent.after_episode('a', 'auto', robot_can_reset=False) == 'continue'


def test_the_schedule_interleaves_greedy_evaluations():
    schedule = EpisodeSchedule(True, 3, eval_every=2, eval_episodes=1)
    kinds = []
    while (greedy := schedule.next()) is not None:
        kinds.append(greedy)
        schedule.finish(greedy)
    assert kinds == [False, False, True, False]
    assert EpisodeSchedule(False, 2).next() is True


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_learning_stops_at_the_budget_and_owes_the_rest():
    clock, tick = FakeClock(), TickClock(period=0.1, learn_fraction=0.5)
    owed = [100]

    def step():
        clock.t += 0.01
        owed[0] -= 1

    tick.start(0.0)
    ran = tick.learn(lambda: owed[0], step, clock)
    assert 4 <= ran <= 5 and clock.t <= 0.05 + 1e-9     # 0.05 s of budget, 0.01 s a step
    assert tick.deferred == owed[0] and owed[0] == 100 - ran
    tick.start(0.1)
    assert tick.missed == 0


def test_a_late_tick_is_a_missed_deadline_and_learning_that_overran_is_named():
    clock, tick = FakeClock(), TickClock(period=0.1, learn_fraction=1.0)
    owed = [1]

    def slow_step():
        clock.t += 0.3     # one gradient step longer than the whole period
        owed[0] -= 1

    tick.start(0.0)
    tick.learn(lambda: owed[0], slow_step, clock)
    tick.start(0.3)
    tick.start(0.5)
    assert tick.missed == 2 and tick.missed_after_learning == 1
    summary = tick.summary()
    assert summary['missed_deadlines'] == 2 and summary['max_tick_interval_s'] == 0.3


def test_one_slow_step_does_not_stop_learning_for_good():
    clock, tick = FakeClock(), TickClock(period=0.1, learn_fraction=0.5)
    steps = []

    def step():   # the first step slowed by the machine, then normal ones
        clock.t += 0.2 if not steps else 0.01
        steps.append(1)

    ran = []
    for k in range(40):
        clock.t = max(clock.t, 0.1 * k)
        tick.start(clock.t)
        ran.append(tick.learn(lambda: 1, step, clock))
    assert ran[0] == 1 and sum(ran[1:5]) == 0      # the estimate (0.2 s) exceeds the budget
    assert sum(ran[20:]) >= 40                      # ... shrinks, and learning resumes


def test_the_monitors_debounce_drops_a_colour_reported_twice_but_not_a_re_entry():
    task = Task.from_task_string('blue,green', RewardSettings(shaping='none'))
    monitor = EpisodeMonitor(task, 'realtime', debounce_s=0.5)
    monitor.reset()
    assert monitor.on_colour('blue', 10.0) is not None
    assert monitor.on_colour('blue', 10.01) is None        # the same entry reported twice
    assert monitor.debounced == 1 and monitor.steps == 1
    assert monitor.on_colour('blue', 11.0) is not None     # a real re-entry, later
    assert monitor.on_colour('green', 11.05) is not None   # another colour is never held
    with pytest.raises(ValueError, match='debounce'):
        EpisodeMonitor(task, 'realtime', debounce_s=-1.0)
