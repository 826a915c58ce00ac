"""When a lockstep robot's episode reset may go out, after a fault (no ROS here).

An episode starts with ``dfa/reset`` (the monitor) and then ``reset`` (the simulator). After a
fault two waits keep the new episode's step count honest:

* **a peer came back** (:mod:`crm_agent.peer_return`): its services must be discovered, and the
  returned node must match its own peers (simulator <-> monitor) by discovery, which the agent
  cannot see -- a step 0 published before that is lost. ``dfa/reset`` waits ``grace_s``.
* **a step timed out** (a lost link): the command the stuck step was waiting on may still be in
  flight to the simulator; reliable DDS repairs it after a heartbeat (Fast DDS: 3 s) once the
  link is back. The monitor's answer proves the link is back; the simulator reset then waits
  ``drain_s``, so that command's step lands before the reset and is dropped (odometry counts
  only from the simulator reset request on, :class:`crm_agent.lockstep.RobotLockstep`).

Times are monotonic seconds handed in by the caller.
"""

from __future__ import annotations

from dataclasses import dataclass

#: After a peer came back, its episode's dfa/reset waits this long (and for its services).
PEER_RETURN_GRACE_S = 1.0
#: After a step timed out, the simulator reset waits this long once the monitor answered.
STALE_STEP_DRAIN_S = 4.0


@dataclass
class PendingSimReset:
    """A simulator reset held back by the drain: the monitor's episode and the reset it
    belongs to (``generation``, :attr:`crm_agent.lockstep.RobotLockstep.reset_generation`)."""

    episode: int
    generation: int
    due: float


class ResetGate:
    """Per robot: whether ``dfa/reset`` may be sent now, and which simulator resets are due."""

    def __init__(self, grace_s: float, drain_s: float) -> None:
        self.grace_s = float(grace_s)
        self.drain_s = float(drain_s)
        self._not_before: dict[str, float] = {}
        self._drain_next: set[str] = set()
        self.waiting: set[str] = set()          # robots whose dfa/reset is held back
        self.pending: dict[str, PendingSimReset] = {}

    def peer_returned(self, robot: str, now: float) -> None:
        self._not_before[robot] = now + self.grace_s

    def step_timed_out(self, robot: str) -> None:
        self._drain_next.add(robot)

    def may_reset(self, robot: str, now: float, services_ready: bool) -> bool:
        """True: send ``dfa/reset`` now. False: the robot waits (ask again later)."""
        if now < self._not_before.get(robot, 0.0) or not services_ready:
            self.waiting.add(robot)
            return False
        self.waiting.discard(robot)
        return True

    def monitor_answered(self, robot: str, episode: int, generation: int,
                         now: float) -> float | None:
        """None: send the simulator reset now; else the time it is due (held in
        :attr:`pending` until :meth:`due_sim_resets` hands it out)."""
        if robot not in self._drain_next:
            return None
        self._drain_next.discard(robot)
        self.pending[robot] = PendingSimReset(int(episode), int(generation), now + self.drain_s)
        return now + self.drain_s

    def due_sim_resets(self, now: float, generations: dict[str, int]
                       ) -> list[tuple[str, PendingSimReset]]:
        """Held simulator resets that are due now; those of a superseded reset are forgotten
        (``generations``: each robot's current reset generation)."""
        due = []
        for robot, held in list(self.pending.items()):
            if held.generation != generations.get(robot):
                del self.pending[robot]
            elif now >= held.due:
                del self.pending[robot]
                due.append((robot, held))
        return due
