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


def _split(topic: str) -> tuple[str, str] | None:
    for suffix in (STEP_TOPIC, COLOUR_TOPIC, ODOM_TOPIC):
        if topic == '/' + suffix or topic.endswith('/' + suffix):
            return topic[:-len(suffix) - 1] or '/', suffix
    return None


def episodes_from_messages(messages: Iterable[tuple[str, int, object]]) -> list[Episode]:
    """Episodes from ``(topic, log_time_ns, decoded message)`` in log-time order."""
    episodes: dict[tuple[str, int], Episode] = {}
    pending_colours: dict[str, list[str]] = {}
    pending_odom: dict[str, list[tuple[float, float]]] = {}
    for topic, _log_time, msg in messages:
        split = _split(topic)
        if split is None:
            continue
        namespace, kind = split
        if kind == COLOUR_TOPIC:
            pending_colours.setdefault(namespace, []).append(str(msg.data))
        elif kind == ODOM_TOPIC:
            p = msg.pose.pose.position
            pending_odom.setdefault(namespace, []).append((float(p.x), float(p.y)))
        else:
            try:
                record = decode_dfa_step(msg.data, data_offset=_data_offset(msg))
            except ValueError:
                continue    # not a dfa/step record of our layout
            key = (namespace, record.episode)
            ep = episodes.setdefault(key, Episode(namespace, record.episode))
            ep.steps = max(ep.steps, record.step)
            if record.step >= 1:
                ep.episode_return += record.reward
            ep.final_dfa_state = record.next_dfa_state
            ep.terminal, ep.success = record.terminal, record.success
            ep.colours += [c for c in pending_colours.pop(namespace, []) if c]
            ep.trajectory += pending_odom.pop(namespace, [])
    return sorted(episodes.values(), key=lambda e: (e.namespace, e.episode))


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
