"""What ``agent_node`` still waits for before it builds the learner (no ROS here).

Besides the task (``dfa/description``) and the map's extent (:mod:`crm_agent.latched_inputs`):
lockstep needs every robot's ``dfa/reset`` and ``reset``. Real-time mode needs ``dfa/reset``
(the first episode starts a new task episode, whatever a previous run left in the monitor),
the robot's ``reset`` when ``episode_reset`` is ``service``, and the monitor's latched
``dfa/state``: once that old value is in, the state published after the reset is the only
newer one. Where a map publisher exists, its map is waited for too: the walls of the map the
robot is really on, not a checkpoint's map model because it was there first.
"""

from __future__ import annotations

from typing import Callable, Container, Iterable

from crm_agent.episode_resets import ResetClients, robot_topic


def missing_inputs(robot_names: Iterable[str], lockstep: bool, episode_reset: str,
                   clients: ResetClients, dfa_states_heard: Container[str], map_seen: bool,
                   map_publishers: Callable[[str], int]) -> list[str]:
    """The services and topics not there yet, as ``service NAME`` / ``topic NAME``, in the
    robots' order; ``map_publishers(topic)``: how many publishers ``topic`` has."""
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
    return missing
