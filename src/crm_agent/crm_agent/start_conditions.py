"""What ``agent_node`` still waits for before it builds the learner (no ROS here).

Besides the task (``dfa/description``) and the map's extent (:mod:`crm_agent.latched_inputs`):
lockstep needs every robot's ``dfa/reset`` and ``reset``. Real-time mode needs ``dfa/reset``
(the first episode starts a new task episode, whatever a previous run left in the monitor),
the robot's ``reset`` when ``episode_reset`` is ``service``, and the monitor's latched
``dfa/state``: once that old value is in, the state published after the reset is the only
newer one. Where a map publisher exists, its map is waited for too: the walls of the map the
robot is really on, not a checkpoint's map model because it was there first. With a recorder
to wait for (``wait_for_recorder``, set by ``./run.sh`` when it records), every robot's step
topics must have a subscription of that node: a recorder subscribes to a topic only once it
has discovered it, and in lockstep a short run can be over before then (a ``./run.sh`` bag
without ``cmd_vel`` was seen).
"""

from __future__ import annotations

from typing import Callable, Container, Iterable

from crm_agent.episode_resets import ResetClients, robot_topic


#: The topics of a robot's steps a recorder must have subscribed to before the first step.
RECORDED_STEP_TOPICS = ('cmd_vel', 'odom', 'colour', 'dfa/step', 'dfa/reward')


def missing_inputs(robot_names: Iterable[str], lockstep: bool, episode_reset: str,
                   clients: ResetClients, dfa_states_heard: Container[str], map_seen: bool,
                   map_publishers: Callable[[str], int], recorder: str = '',
                   subscriber_nodes: Callable[[str], Container[str]] = lambda topic: ()
                   ) -> list[str]:
    """The services and topics not there yet, as ``service NAME`` / ``topic NAME`` /
    ``recorder NODE on TOPIC``, in the robots' order; ``map_publishers(topic)``: how many
    publishers ``topic`` has; ``subscriber_nodes(topic)``: the names of the nodes subscribed
    to it (checked for ``recorder`` when one is given)."""
    missing = []
    for name in robot_names:
        services = [clients.dfa_reset[name]]
        if lockstep or episode_reset == 'service':
            services.append(clients.reset[name])
        missing += [f'service {c.srv_name}' for c in services if not c.service_is_ready()]
        if not lockstep and name not in dfa_states_heard:
            missing.append(f'topic {robot_topic(name, "dfa/state")}')
        if not map_seen and map_publishers(robot_topic(name, 'map')) > 0:
            missing.append(f'topic {robot_topic(name, "map")}')
        if recorder:
            missing += [f'recorder {recorder} on {robot_topic(name, t)}'
                        for t in RECORDED_STEP_TOPICS
                        if recorder not in subscriber_nodes(robot_topic(name, t))]
    return missing
