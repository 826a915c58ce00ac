"""Episodes of a recorded run: steps, return, success, colours visited, trajectory.

No ROS here: works on decoded messages by attribute (``Float64MultiArray.data``,
``String.data``, ``Odometry.pose.pose.position``). Topics are grouped by robot namespace
(``/robot1/dfa/step`` -> ``/robot1``). ``dfa/step`` records give the episode and step indices
(decoded by :func:`sapientino_contract.dfa_step.decode_dfa_step`).
``colour`` and ``odom`` messages carry no episode index; each belongs to the episode of the next
``dfa/step`` record logged after it (the monitor publishes a step only after the colour of that
step, and the simulator publishes odometry before the colour).

``steps`` is the last step index (step 0 is the reset), ``return`` the sum of the rewards of
steps 1..steps, ``success``/``terminal`` the flags of the last record.

Each episode also has its span of log time, what replaying it plays: from just after the
previous episode's last ``dfa/step`` record of the same robot (``begin_ns``; 0 for the first
episode: from the bag's start) to its own last record (``last_ns``). :class:`EpisodeTable`
builds the table incrementally (the recorder feeds it while recording, to store it in the bag).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable

from sapientino_contract.dfa_step import HEADER_LENGTH, decode_dfa_step

STEP_TOPIC, COLOUR_TOPIC, ODOM_TOPIC = 'dfa/step', 'colour', 'odom'


@dataclass
class Episode:
    namespace: str
    episode: int
    steps: int = 0
    episode_return: float = 0.0
    success: bool = False
    terminal: bool = False
    final_dfa_state: int = -1
    colours: list[str] = field(default_factory=list)
    trajectory: list[tuple[float, float]] = field(default_factory=list)   # ROS x, y (m)
    begin_ns: int = 0       # after the previous episode's last record (0: the bag's start)
    first_ns: int = 0       # log time of the first dfa/step record
    last_ns: int = 0        # log time of the last dfa/step record

    @property
    def key(self) -> tuple[str, int]:
        return self.namespace, self.episode


def _split(topic: str) -> tuple[str, str] | None:
    for suffix in (STEP_TOPIC, COLOUR_TOPIC, ODOM_TOPIC):
        if topic == '/' + suffix or topic.endswith('/' + suffix):
            return topic[:-len(suffix) - 1] or '/', suffix
    return None


class EpisodeTable:
    """Episodes built message by message; :meth:`add` takes them in log-time order."""

    def __init__(self):
        self._episodes: dict[tuple[str, int], Episode] = {}
        self._pending_colours: dict[str, list[str]] = {}
        self._pending_odom: dict[str, list[tuple[float, float]]] = {}
        self._last_record_ns: dict[str, int] = {}
        # namespace -> (publish time of its last dfa/step record, that record's episode)
        self._last_record: dict[str, tuple[int, Episode]] = {}

    @staticmethod
    def wants(topic: str) -> bool:
        return _split(topic) is not None

    def add(self, topic: str, log_time: int, msg, publish_time: int | None = None) -> None:
        """``publish_time``: the source timestamp where known (the recorder). Reception order
        across topics is not publication order: a step's ``colour``, published before the
        monitor's record of that step, can be received after it. A robot message published
        before the last record then belongs to that record's episode, whose span it extends,
        and not to the next one."""
        split = _split(topic)
        if split is None:
            return
        namespace, kind = split
        last = self._last_record.get(namespace)
        trailing = (kind != STEP_TOPIC and publish_time is not None and last is not None
                    and publish_time <= last[0])
        if trailing:
            ep = last[1]
            ep.last_ns = max(ep.last_ns, log_time)
            self._last_record_ns[namespace] = max(self._last_record_ns[namespace], log_time)
            if kind == COLOUR_TOPIC and msg.data:
                ep.colours.append(str(msg.data))
            elif kind == ODOM_TOPIC:
                p = msg.pose.pose.position
                ep.trajectory.append((float(p.x), float(p.y)))
        elif kind == COLOUR_TOPIC:
            self._pending_colours.setdefault(namespace, []).append(str(msg.data))
        elif kind == ODOM_TOPIC:
            p = msg.pose.pose.position
            self._pending_odom.setdefault(namespace, []).append((float(p.x), float(p.y)))
        else:
            try:
                record = decode_dfa_step(msg.data, data_offset=_data_offset(msg))
            except ValueError:
                return      # not a dfa/step record of our layout
            number, step = record.episode, record.step
            ep = self._episodes.get((namespace, number))
            if ep is None:
                previous = self._last_record_ns.get(namespace)
                ep = self._episodes[(namespace, number)] = Episode(
                    namespace, number, begin_ns=0 if previous is None else previous + 1,
                    first_ns=log_time)
            self._last_record_ns[namespace] = log_time
            self._last_record[namespace] = (log_time if publish_time is None else publish_time,
                                            ep)
            ep.last_ns = log_time
            ep.steps = max(ep.steps, step)
            if step >= 1:
                ep.episode_return += record.reward
            ep.final_dfa_state = record.next_dfa_state
            ep.terminal, ep.success = record.terminal, record.success
            ep.colours += [c for c in self._pending_colours.pop(namespace, []) if c]
            ep.trajectory += self._pending_odom.pop(namespace, [])

    def episodes(self) -> list[Episode]:
        return sorted(self._episodes.values(), key=lambda e: e.key)


def episodes_from_messages(messages: Iterable[tuple]) -> list[Episode]:
    """Episodes from ``(topic, log_time_ns, decoded message[, publish_time_ns])`` in log-time
    order (with the publish times, as the recorder's live table has them)."""
    table = EpisodeTable()
    for topic, log_time, msg, *publish_time in messages:
        table.add(topic, log_time, msg, publish_time[0] if publish_time else None)
    return table.episodes()


def _data_offset(msg) -> int:
    """``layout.data_offset`` of a decoded Float64MultiArray (7 when it has none)."""
    layout = getattr(msg, 'layout', None)
    offset = int(getattr(layout, 'data_offset', 0) or 0)
    return offset or HEADER_LENGTH


def format_table(episodes: list[Episode]) -> str:
    """A plain-text table, one block per robot namespace."""
    if not episodes:
        return 'no episodes (no dfa/step records in this bag)'
    lines = []
    for namespace in sorted({e.namespace for e in episodes}):
        lines.append(f'robot {namespace}')
        lines.append(f'{"episode":>7} {"steps":>6} {"return":>9} {"success":>7}  colours visited')
        for e in (e for e in episodes if e.namespace == namespace):
            lines.append(f'{e.episode:>7} {e.steps:>6} {e.episode_return:>9.3f} '
                         f'{"yes" if e.success else "no":>7}  {" ".join(e.colours) or "-"}')
        ok = [e for e in episodes if e.namespace == namespace]
        rate = sum(e.success for e in ok) / len(ok)
        lines.append(f'{len(ok)} episodes, success rate {rate:.2f}')
    return '\n'.join(lines)
