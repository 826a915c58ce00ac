"""The episode index stored in a bag: the ``bag episodes`` table, so replaying episode K is an
indexed jump to its span of log time, not a scan.

No ROS here except :func:`scan_episodes` (decodes with rclpy through the reader). The index is
an MCAP metadata record named ``sapientino_bag.episodes`` (string map: ``version``,
``columns``, ``rows`` as JSON, one row per episode) that the recorder writes into every file
when it closes it (the table so far) and ``bag recover`` writes into the files it rebuilds.
A bag without it (recorded before, or by another recorder) is scanned instead.
"""

from __future__ import annotations

import json
import re
from typing import Iterable

from sapientino_bag.episodes import ODOM_TOPIC, Episode, EpisodeTable
from sapientino_bag.errors import BagError
from sapientino_bag.playback import PlaybackWindow

RECORD_NAME = 'sapientino_bag.episodes'
VERSION = '1'
COLUMNS = ('namespace', 'episode', 'begin_ns', 'first_ns', 'last_ns', 'steps',
           'episode_return', 'success', 'terminal', 'final_dfa_state', 'colours')


def to_record(episodes: Iterable[Episode]) -> dict[str, str]:
    """The metadata record of a table (trajectories are not stored: they are the odometry)."""
    rows = [[getattr(e, c) for c in COLUMNS] for e in episodes]
    return {'version': VERSION, 'columns': ','.join(COLUMNS), 'rows': json.dumps(rows)}


def from_record(record: dict[str, str], where: str = '') -> list[Episode]:
    """The table of a metadata record; BagError naming ``where`` if it is not one of ours."""
    try:
        columns = record['columns'].split(',')
        if record.get('version') != VERSION or columns != list(COLUMNS):
            raise ValueError(f'version {record.get("version")!r}, columns {columns}')
        return [Episode(**dict(zip(COLUMNS, row))) for row in json.loads(record['rows'])]
    except (KeyError, TypeError, ValueError) as exc:
        raise BagError(where, f'unreadable {RECORD_NAME} record ({exc})') from None


def scan_episodes(bag, trajectories: bool = True) -> list[Episode]:
    """The table from the recorded messages (dfa/step, colour, and odom for the trajectories):
    a full read."""
    table = EpisodeTable()
    topics = [t for t in bag.topics if table.wants(t)
              and (trajectories or not t.endswith(ODOM_TOPIC))]
    for message, msg in bag.decoded(topics):
        # the publish (source) time too, as the recorder's live table has it: a robot message
        # received after the record of its step belongs to that record's episode
        table.add(message.topic, message.log_time, msg, message.publish_time)
    return table.episodes()


def bag_episodes(bag) -> tuple[list[Episode], bool]:
    """(the bag's episodes without trajectories, whether they came from the stored index)."""
    stored = bag.episode_index()
    return (stored, True) if stored is not None else (scan_episodes(bag, False), False)


def parse_selection(text: str) -> list[tuple[int, int]]:
    """``'3'``, ``'3-5'``, ``'1,4-6'`` -> inclusive ranges; ValueError naming the problem."""
    ranges = []
    for part in text.split(','):
        match = re.fullmatch(r'\s*(\d+)\s*(?:-\s*(\d+)\s*)?', part)
        if not match:
            raise ValueError(f'--episode takes K, K-L or a comma list of them, got {text!r}')
        low = int(match.group(1))
        high = int(match.group(2)) if match.group(2) else low
        if high < low:
            raise ValueError(f'--episode {part.strip()}: the range is empty')
        ranges.append((low, high))
    return ranges


def select(episodes: list[Episode], ranges: list[tuple[int, int]] | None = None,
           successful: bool = False, namespace: str | None = None,
           where: str = '') -> list[Episode]:
    """The episodes asked for, in order; BagError naming the bag if there are none."""
    namespaces = sorted({e.namespace for e in episodes})
    if not episodes:
        raise BagError(where, 'no episodes (no dfa/step records in this bag)')
    if namespace is None:
        if len(namespaces) > 1:
            raise BagError(where, f'several robots ({", ".join(namespaces)}): choose one '
                                  'with --robot')
        namespace = namespaces[0]
    elif namespace not in namespaces:
        raise BagError(where, f'no robot {namespace} (robots: {", ".join(namespaces)})')
    chosen = [e for e in episodes if e.namespace == namespace]
    if ranges is not None:
        chosen = [e for e in chosen if any(lo <= e.episode <= hi for lo, hi in ranges)]
        missing = [f'{lo}' if lo == hi else f'{lo}-{hi}' for lo, hi in ranges
                   if not any(lo <= e.episode <= hi for e in chosen)]
        if missing:
            known = [e.episode for e in episodes if e.namespace == namespace]
            raise BagError(where, f'no episode {", ".join(missing)} of robot {namespace} '
                                  f'(episodes {min(known)}..{max(known)})')
    if successful:
        chosen = [e for e in chosen if e.success]
        if not chosen:
            raise BagError(where, f'no successful episode of robot {namespace}'
                                  + (' in the range asked for' if ranges else ''))
    return chosen


def episode_window(episode: Episode, bag_start_ns: int, bag_end_ns: int) -> PlaybackWindow:
    """The span of bag time that replays ``episode`` (clamped to the bag)."""
    start = max(episode.begin_ns, bag_start_ns)
    return PlaybackWindow(start, min(max(episode.last_ns, start), bag_end_ns),
                          f'{episode.namespace} episode {episode.episode}')
