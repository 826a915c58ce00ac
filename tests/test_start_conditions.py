"""crm_agent.start_conditions: the services and topics agent_node waits for before it builds
the learner, without ROS (fake service clients)."""

from __future__ import annotations

from crm_agent.episode_resets import ResetClients
from crm_agent.start_conditions import missing_inputs


class Client:
    def __init__(self, srv_name: str, ready: bool) -> None:
        self.srv_name, self.ready = srv_name, ready

    def service_is_ready(self) -> bool:
        return self.ready


def clients(dfa_ready=(), reset_ready=(), robots=('robot1', 'robot2')) -> ResetClients:
    return ResetClients({n: Client(f'/{n}/dfa/reset', n in dfa_ready) for n in robots},
                        {n: Client(f'/{n}/reset', n in reset_ready) for n in robots}, object)


def no_publishers(topic: str) -> int:
    return 0


def test_lockstep_waits_for_both_services_of_every_robot():
    missing = missing_inputs(['robot1', 'robot2'], True, 'auto', clients(dfa_ready={'robot1'}),
                             {}, False, no_publishers)
    assert missing == ['service /robot1/reset', 'service /robot2/dfa/reset',
                       'service /robot2/reset']
    ready = clients({'robot1', 'robot2'}, {'robot1', 'robot2'})
    assert missing_inputs(['robot1', 'robot2'], True, 'auto', ready, {}, False,
                          no_publishers) == []


def test_real_time_waits_for_the_monitor_and_its_latched_state_and_the_reset_if_asked():
    c = clients(dfa_ready={'robot1'}, robots=('robot1',))
    assert missing_inputs(['robot1'], False, 'auto', c, {}, False, no_publishers) == [
        'topic robot1/dfa/state']                               # the robot's reset: optional
    assert missing_inputs(['robot1'], False, 'service', c, {'robot1': 0}, False,
                          no_publishers) == ['service /robot1/reset']
    assert missing_inputs(['robot1'], False, 'hold', c, {'robot1': 0}, False,
                          no_publishers) == []


def test_a_published_map_is_waited_for_until_it_is_seen():
    c = clients({'robot1'}, {'robot1'}, robots=('robot1',))
    publishers = {'robot1/map': 1}.get
    assert missing_inputs(['robot1'], True, 'auto', c, {}, False,
                          lambda topic: publishers(topic, 0)) == ['topic robot1/map']
    assert missing_inputs(['robot1'], True, 'auto', c, {}, True,
                          lambda topic: publishers(topic, 0)) == []


def test_a_recorder_to_wait_for_must_be_on_every_step_topic_of_every_robot():
    c = clients({'robot1', 'robot2'}, {'robot1', 'robot2'})
    on = {'robot1/cmd_vel', 'robot1/odom', 'robot1/colour', 'robot1/dfa/step',
          'robot1/dfa/reward', 'robot2/odom'}

    def subscriber_nodes(topic: str) -> set[str]:
        return {'sim_node', 'recorder'} if topic in on else {'sim_node'}

    missing = missing_inputs(['robot1', 'robot2'], True, 'auto', c, {}, False, no_publishers,
                             'recorder', subscriber_nodes)
    assert missing == [f'recorder recorder on robot2/{t}'
                       for t in ('cmd_vel', 'colour', 'dfa/step', 'dfa/reward')]
    on |= {f'robot2/{t}' for t in ('cmd_vel', 'colour', 'dfa/step', 'dfa/reward')}
    assert missing_inputs(['robot1', 'robot2'], True, 'auto', c, {}, False, no_publishers,
                          'recorder', subscriber_nodes) == []
    # no recorder named: nothing to wait for
    assert missing_inputs(['robot1', 'robot2'], True, 'auto', c, {}, False, no_publishers,
                          '', lambda topic: set()) == []
