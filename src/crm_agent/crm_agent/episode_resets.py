"""The service calls that start an episode, sent again until they succeed (no ROS here).

An episode starts with two std_srvs/Trigger calls per robot: ``dfa/reset`` (the monitor starts
a new task episode and answers its number in JSON, ``{"episode": n}``), then ``reset`` (the
robot goes back to its start). A call that fails is logged and the episode's resets are sent
again from ``dfa/reset``: a node that died comes back, and the agent must not die with it.

* **lockstep** (:class:`LockstepResets`): both calls, every episode. Each reset is one
  generation of :class:`crm_agent.lockstep.RobotLockstep` (``begin_reset``); an answer to an
  older one (a peer restarted meanwhile) is ignored. After a fault
  :class:`crm_agent.reset_gate.ResetGate` holds ``dfa/reset`` back (a returned peer's grace) or
  the simulator reset (the drain after a step timeout); :meth:`LockstepResets.poll`, called by
  the node's watchdog, sends what became due. Once the simulator answered, ``on_reset_done``
  (the node: process the steps already in) is called.
* **real time** (:class:`RealtimeResets`): ``dfa/reset``, then the robot's ``reset`` when the
  episode moves the robot and the robot offers the service; each answer is told to
  :class:`crm_agent.realtime.RealtimeAgent`.

The ROS side is handed in: per robot a client of each service (anything with
``service_is_ready()`` and ``call_async(request)`` returning a future with
``add_done_callback(fn)`` and ``result()``, as rclpy's), the request type to instantiate, and
``warn(text)`` for the log.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Any, Callable

from crm_agent.lockstep import Phase, RobotLockstep
from crm_agent.realtime import RealtimeAgent
from crm_agent.reset_gate import ResetGate


@dataclass(frozen=True)
class ResetClients:
    """The two Trigger services of every robot: ``dfa/reset`` (monitor) and ``reset``."""

    dfa_reset: dict[str, Any]
    reset: dict[str, Any]
    request: Callable[[], Any]

    def call(self, service: dict[str, Any], name: str, done: Callable[[Any], None]) -> None:
        service[name].call_async(self.request()).add_done_callback(done)


def robot_topic(ns: str, name: str) -> str:
    """Robot ``ns``'s topic or service ``name`` (relative: the node's namespace applies)."""
    return f'{ns.strip("/")}/{name}' if ns.strip('/') else name


def trigger_problem(future) -> str | None:
    """Why a std_srvs/Trigger call failed, or None when it succeeded."""
    try:
        response = future.result()
    except Exception as error:  # a failed call must not kill the node
        return repr(error)
    if response is None:
        return 'no response'
    return None if response.success else f'success false: {response.message[:80]!r}'


def monitor_episode(future) -> int:
    """The episode number in a ``dfa/reset`` answer; any error if there is none."""
    return int(json.loads(future.result().message)['episode'])


class LockstepResets:
    """Lockstep: ``dfa/reset`` then the simulator's ``reset``, per robot and generation."""

    def __init__(self, robots: dict[str, RobotLockstep], gate: ResetGate,
                 clients: ResetClients, progress_at: dict[str, float],
                 warn: Callable[[str], None], on_reset_done: Callable[[str], None],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.robots, self.gate, self.clients = robots, gate, clients
        self.progress_at, self.warn, self.on_reset_done = progress_at, warn, on_reset_done
        self.clock = clock

    def start(self, name: str, greedy: bool) -> None:
        """Begin ``name``'s next episode (``greedy``: an evaluation episode)."""
        self.robots[name].begin_reset(greedy)
        self.progress_at[name] = self.clock()
        self.send(name)

    def send(self, name: str) -> None:
        """``dfa/reset`` now, unless the gate holds it back (then :meth:`poll` asks again)."""
        ready = (self.clients.dfa_reset[name].service_is_ready()
                 and self.clients.reset[name].service_is_ready())
        if not self.gate.may_reset(name, self.clock(), ready):
            return
        generation = self.robots[name].reset_generation
        self.clients.call(self.clients.dfa_reset, name,
                          lambda f: self._on_dfa_reset(name, f, generation))

    def _on_dfa_reset(self, name: str, future, generation: int) -> None:
        robot = self.robots[name]
        if generation != robot.reset_generation:
            return   # the answer to a reset that was superseded (a peer restarted)
        try:
            episode = monitor_episode(future)
        except Exception as error:  # a bad response must not kill the node
            self.warn(f'{robot_topic(name, "dfa/reset")}: unusable response ({error}); retrying')
            self.start(name, robot.greedy)
            return
        held_until = self.gate.monitor_answered(name, episode, generation, self.clock())
        if held_until is not None:   # after a step timeout: drain (crm_agent.reset_gate)
            self.progress_at[name] = held_until
            return
        self.send_sim_reset(name, episode, generation)

    def send_sim_reset(self, name: str, episode: int, generation: int) -> None:
        self.robots[name].monitor_reset_done(episode)
        self.clients.call(self.clients.reset, name,
                          lambda f: self._on_sim_reset(name, f, generation))

    def _on_sim_reset(self, name: str, future, generation: int) -> None:
        if generation != self.robots[name].reset_generation:
            return
        try:
            future.result()
        except Exception as error:
            self.warn(f'{robot_topic(name, "reset")} failed ({error}); retrying')
            self.start(name, self.robots[name].greedy)
            return
        self.robots[name].sim_reset_done()
        self.on_reset_done(name)

    def poll(self, now: float) -> None:
        """The watchdog's turn: held simulator resets that are due, held ``dfa/reset``s."""
        generations = {name: r.reset_generation for name, r in self.robots.items()}
        for name, held in self.gate.due_sim_resets(now, generations):
            self.send_sim_reset(name, held.episode, held.generation)
        for name in list(self.gate.waiting):
            if self.robots[name].phase == Phase.RESETTING_MONITOR:
                self.send(name)
            else:
                self.gate.waiting.discard(name)


class RealtimeResets:
    """Real time: ``dfa/reset``, then (when the episode moves the robot) its ``reset``."""

    def __init__(self, realtime: RealtimeAgent, clients: ResetClients,
                 warn: Callable[[str], None]) -> None:
        self.realtime, self.clients, self.warn = realtime, clients, warn

    def begin(self, name: str, episode_reset: str) -> None:
        """Start a real-time episode: a new task episode in the monitor, then the robot's
        ``reset`` if it offers one (and ``episode_reset`` is not ``continue`` or ``hold``); the
        robot holds still until both answered.

        The first episode of a run resets the monitor too: a robot that cannot reset is put
        back by hand, and the monitor may still hold the last run's goal state."""
        if self.realtime.begin(name):
            self.start(name, move=episode_reset in ('auto', 'service'))

    def start(self, name: str, move: bool = True) -> None:
        """``dfa/reset``, then (``move`` and the robot offers it) the robot's ``reset``."""
        def retry(service: str, why: str) -> None:
            self.warn(f'{robot_topic(name, service)} failed ({why}); retrying')
            self.start(name, move)

        def after_robot_reset(future) -> None:
            why = trigger_problem(future)
            if why:
                return retry('reset', why)
            self.realtime.robot_reset_done(name, moved=True)

        def after_dfa_reset(future) -> None:
            why = trigger_problem(future)
            if why:
                return retry('dfa/reset', why)
            try:
                episode = monitor_episode(future)
            except Exception:  # a monitor that does not number its episodes
                episode = None
            self.realtime.monitor_reset_done(name, episode)
            if move and self.clients.reset[name].service_is_ready():
                self.clients.call(self.clients.reset, name, after_robot_reset)
            else:  # a robot that cannot reset: the episode starts where it stands
                self.realtime.robot_reset_done(name, moved=False)

        self.clients.call(self.clients.dfa_reset, name, after_dfa_reset)
