"""Lockstep driving: steps in, rounds of commands out, episodes begun again (no ROS here).

:class:`LockstepDriver` keeps every robot's :class:`crm_agent.lockstep.RobotLockstep`. It files
odometry #k and ``dfa/step`` #k as they come; once every running robot holds its next aligned
step the round goes (:func:`crm_agent.lockstep.take_round`): all actions in one forward pass
(:class:`crm_agent.lockstep.LockstepAgent`), the commands out, the finished episodes reported
(:class:`crm_agent.run_outputs.RunOutputs`) and the next ones begun
(:class:`crm_agent.episode_resets.LockstepResets`), then the gradient steps the schedule owes
while the simulators and monitors answer.

Faults restart episodes, never the node: a round that fails restarts its robots' episodes; the
watchdog (:meth:`LockstepDriver.check_progress`) restarts the episode of a robot that waited
``step_timeout`` s for a step; an episode a returned peer cut is begun again
(:meth:`LockstepDriver.peer_returned`; the reset waits as :class:`crm_agent.reset_gate.ResetGate`
says). The run is :attr:`LockstepDriver.done` once no episode is left to start and every robot
idles.

The ROS side is handed in as :class:`LockstepPort` (publishing a command, logging) and the
robots' Trigger clients (:class:`crm_agent.episode_resets.ResetClients`).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from crm_agent.agent_options import AgentOptions
from crm_agent.episode_resets import LockstepResets, ResetClients
from crm_agent.lockstep import (Act, EpisodeOver, LockstepAgent, Odometry, Phase, RobotLockstep,
                                take_round)
from crm_agent.reset_gate import PEER_RETURN_GRACE_S, STALE_STEP_DRAIN_S, ResetGate
from crm_agent.run_outputs import RunOutputs
from sapientino_contract.dfa_step import DfaStep


@dataclass(frozen=True)
class LockstepPort:
    """What the driver asks of the node, per robot name."""

    drive: Callable[[str, int, float], None]   # publish the Twist of (action, v_last)
    warn: Callable[..., None]                  # warn(text, error=False), throttled
    warning: Callable[[str], None]             # a warning, every time


class LockstepDriver:
    """The lockstep episodes of every robot of a run."""

    def __init__(self, options: AgentOptions, agent: LockstepAgent, outputs: RunOutputs,
                 clients: ResetClients, port: LockstepPort, gate: ResetGate | None = None,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        self.o, self.agent, self.outputs, self.port = options, agent, outputs, port
        self.monotonic = monotonic
        self.robots = {name: RobotLockstep(name) for name in options.robot_names}
        self.progress_at = {name: monotonic() for name in options.robot_names}
        self.gate = gate or ResetGate(PEER_RETURN_GRACE_S, STALE_STEP_DRAIN_S)
        self.resets = LockstepResets(self.robots, self.gate, clients, self.progress_at,
                                     functools.partial(port.warn, error=True), self.advance,
                                     monotonic)
        self.aborted = 0      # episodes the watchdog restarted
        self.done = False     # no episode left and every robot idle

    def begin(self) -> None:
        """Every robot's first episode."""
        for name in self.robots:
            self.start_episode(name)

    def start_episode(self, name: str) -> None:
        """Begin ``name``'s next episode of the schedule, or idle it when none is left."""
        greedy = self.agent.next_episode()
        if greedy is None:
            self.robots[name].phase = Phase.IDLE
            if self.agent.all_started and all(r.phase == Phase.IDLE
                                              for r in self.robots.values()):
                self.done = True
            return
        self.resets.start(name, greedy)

    # -- steps in ----------------------------------------------------------------------------

    def on_odometry(self, name: str, odometry: Odometry) -> None:
        """Counted, not ordered by stamp: message #k is step k (crm_agent.lockstep)."""
        self.robots[name].on_odometry(odometry)
        self.advance(name)

    def on_record(self, name: str, record: DfaStep) -> None:
        self.robots[name].on_record(record)
        self.advance(name)

    def advance(self, name: str) -> None:
        """Hold the robot's next aligned step; once every running robot holds one, the round
        goes (:meth:`run_round`)."""
        if self.robots[name].hold_ready():
            self.progress_at[name] = self.monotonic()
        self.run_round()

    def run_round(self) -> None:
        """All actions in one forward pass, the commands out, the finished episodes reported
        and their successors begun, then the gradient steps the schedule owes."""
        steps = take_round(self.robots.values())
        if not steps:
            return
        try:
            outcomes = self.agent.process_round(steps)
            for outcome in outcomes:
                if isinstance(outcome, Act):
                    self.port.drive(outcome.robot, outcome.action, outcome.v_last)
            for outcome in outcomes:
                if isinstance(outcome, EpisodeOver):
                    wall_s = round(self.outputs.report.elapsed, 3)
                    self.outputs.episode_over(dict(outcome.row, wall_s=wall_s))
                    self.start_episode(outcome.robot)
        except Exception as error:  # never die of a message: log and restart the episodes
            for robot, _ in steps:
                if robot.phase not in (Phase.RUNNING, Phase.OVER):
                    continue   # already in its next episode
                self.port.warn(f'robot {robot.name!r}: step failed ({error!r}); restarting '
                               f'the episode', error=True)
                self.agent.restart(robot.greedy)
                self.start_episode(robot.name)
            return
        try:
            self.agent.learn()
        except Exception as error:  # the robots go on; the schedule asks again next round
            self.port.warn(f'gradient steps failed ({error!r})', error=True)

    def acted_from(self, name: str) -> tuple[np.ndarray, int, bool]:
        """What ``name``'s latest action was chosen from: its features, its DFA state, and
        whether it was greedy (:mod:`crm_agent.q_value_publisher`)."""
        robot = self.robots[name]
        return robot.last_odometry.features, robot.dfa_state, robot.greedy or not self.o.train

    # -- faults ------------------------------------------------------------------------------

    def peer_returned(self, name: str, announced: str, peer: str) -> None:
        """``announced`` (a topic of robot ``name``) was latched again, unchanged: its ``peer``
        restarted. The episode it cut, if any, is begun again once the robot's services are
        back, and the other robots' round no longer waits for this one."""
        if not self.agent.cut_by_peer(self.robots[name]):
            return
        self.port.warning(f'robot {name!r}: {announced} announced again, unchanged: the {peer} '
                          f'restarted; restarting the episode it cut '
                          f'({self.agent.peer_restarts} so far)')
        self.gate.peer_returned(name, self.monotonic())
        self.start_episode(name)
        self.run_round()

    def check_progress(self, now: float) -> None:
        """The watchdog (monotonic ``now``): held resets that became due go out; a robot that
        waited ``step_timeout`` s for a step gets its episode restarted."""
        self.resets.poll(now)
        for name, robot in self.robots.items():
            if robot.phase in (Phase.IDLE, Phase.OVER) or robot.held is not None:
                continue   # a held step waits for its round, not for a message
            if now - self.progress_at[name] > self.o.step_timeout:
                self.aborted += 1
                self.port.warning(
                    f'robot {name!r}: nothing for {self.o.step_timeout:.0f} s while waiting '
                    f'for {robot.waiting_for}; restarting the episode')
                self.agent.restart(robot.greedy)
                self.gate.step_timed_out(name)
                self.start_episode(name)
        self.run_round()   # the robots whose round waited for a restarted one go on
