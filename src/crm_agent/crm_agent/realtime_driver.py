"""Real-time driving on the control timer (``lockstep:=false``; no ROS here).

:class:`RealtimeDriver` runs one control tick of :class:`crm_agent.realtime.RealtimeAgent` for
every robot: it publishes each robot's decision (an action's Twist, or a zero Twist while
resetting, holding or over), reports an episode that ended (:class:`crm_agent.run_outputs.
RunOutputs`) and starts what follows it (``episode_reset``: reset the robot, continue where it
stands, or hold still until an operator calls ``resume_episode``), and in a training run spends
what is left of the period on gradient steps (:class:`crm_agent.realtime_learning.TickClock`).
A robot whose tick fails holds still; the others go on.

The ROS side is handed in as :class:`DriverPort`: publishing, logging and two questions about
the robot's services.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from crm_agent.agent_options import AgentOptions
from crm_agent.episode_resets import RealtimeResets
from crm_agent.realtime import Drive, EpisodeEnd, RealtimeAgent
from crm_agent.realtime_learning import TickClock
from crm_agent.run_outputs import RunOutputs
from crm_agent.run_report import episode_row


@dataclass(frozen=True)
class DriverPort:
    """What the driver asks of the node, per robot name."""

    drive: Callable[[str, int, float], None]   # publish the Twist of (action, v_last)
    stop: Callable[[str], None]                # publish a zero Twist
    warn: Callable[..., None]                  # warn(text, error=False), throttled
    info: Callable[[str], None]
    robot_can_reset: Callable[[str], bool]     # the robot's ``reset`` service is ready
    resume_service: Callable[[str], str]       # the name of its ``resume_episode`` service


def not_holding(name: str) -> str:
    """The answer of ``resume_episode`` for a robot that is not holding between episodes."""
    return f'robot {name!r} is not holding between episodes'


class RealtimeDriver:
    """The control ticks and episode ends of a real-time run."""

    def __init__(self, options: AgentOptions, realtime: RealtimeAgent, outputs: RunOutputs,
                 resets: RealtimeResets, clock: TickClock, port: DriverPort,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        self.o, self.realtime, self.outputs, self.resets = options, realtime, outputs, resets
        self.clock, self.port, self.monotonic = clock, port, monotonic

    def begin(self, dfa_states: dict[str, int]) -> bool:
        """Start every robot's first episode from the monitor's latched DFA state; True when
        nothing is left to drive."""
        for name in self.o.robot_names:
            self.realtime.on_dfa_state(name, dfa_states[name])
            self.resets.begin(name, self.o.episode_reset)
        return self.realtime.done

    def tick(self, now: float, stopping: bool = False) -> bool:
        """One control tick at ``now`` (monotonic s); ``stopping``: the run is stopping (no
        gradient steps). True when nothing is left to drive."""
        self.clock.start(now)
        port = self.port
        for name in self.o.robot_names:
            try:
                decision = self.realtime.control(name, now, self.o.odom_timeout)
                if isinstance(decision, Drive):
                    port.drive(name, decision.action, decision.v_last)
                    continue
                port.stop(name)
                if isinstance(decision, EpisodeEnd):
                    self.episode_end(decision)
                elif decision.reason == 'waiting':
                    port.warn(f'robot {name!r}: no fresh odometry (or DFA state): holding '
                              f'still')
            except Exception as error:
                port.warn(f'robot {name!r}: control failed ({error!r})', error=True)
                port.stop(name)
        if self.o.train and not (stopping or self.realtime.done):
            # Every command of this tick is out: learn in what is left of the period.
            learner = self.outputs.learner
            self.clock.learn(learner.updates_due, lambda: learner.train_due(max_updates=1),
                             self.monotonic)
        return self.realtime.done

    def episode_end(self, end: EpisodeEnd) -> None:
        """Report the episode that ended and start what follows it (``episode_reset``)."""
        learner, schedule = self.outputs.learner, self.realtime.schedule
        number = schedule.finished_greedy if end.greedy else schedule.finished_train
        row = episode_row(number, end.robot, learner.env_steps, learner.updates, end.length,
                          float('nan') if end.episode_return is None else end.episode_return,
                          end.success, 0.0 if end.greedy else learner.epsilon, end.greedy,
                          self.outputs.report.elapsed)
        self.outputs.episode_over(row)
        name = end.robot
        then = self.realtime.after_episode(name, self.o.episode_reset,
                                           self.port.robot_can_reset(name))
        if then == 'hold':
            self.port.info(
                f'robot {name!r}: episode over; holding still until '
                f'{self.port.resume_service(name)} is called (std_srvs/Trigger)')
        elif then in ('reset', 'continue'):
            self.resets.start(name, move=then == 'reset')

    def acted_from(self, name: str) -> tuple[np.ndarray, int, bool]:
        """What ``name``'s latest action was chosen from: its features, its DFA state, and
        whether it was greedy (:mod:`crm_agent.q_value_publisher`)."""
        robot = self.realtime.robots[name]
        features, u, _ = robot.last
        return features, u, robot.greedy or not self.o.train

    def resume(self, name: str) -> tuple[bool, str]:
        """An operator put the robot where its next episode starts (``hold``): (started, the
        service's answer)."""
        if not self.realtime.resume(name):
            return False, not_holding(name)
        self.resets.start(name, move=False)
        return True, f'robot {name!r}: next episode started'
