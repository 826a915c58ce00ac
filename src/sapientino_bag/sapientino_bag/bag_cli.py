"""``bag``: inspect and repair bags.

    bag info BAG                      like `ros2 bag info` (also for a folder without metadata.yaml
                                      or a single damaged .mcap: reports what is readable)
    bag episodes BAG [--png OUT.png [--episodes K-L]]
                                      a table per episode (the index the recorder stored, else
                                      from dfa/step, colour and odom); a PNG of the
                                      trajectories on the recorded map, coloured by episode
    bag recover BAG                   rebuild a bag a killed recorder left (summary, metadata.yaml)

Errors are one line naming the file and the problem (exit status 1), never a traceback.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from sapientino_bag.bag_reader import BagReader
from sapientino_bag.errors import BagError


def _size(n: int) -> str:
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if n < 1024 or unit == 'GiB':
            return f'{n:.1f} {unit}' if unit != 'B' else f'{n} B'
        n /= 1024
    return f'{n} B'


def _stamp(ns: int) -> str:
    sec, nsec = divmod(ns, 1_000_000_000)
    return f'{time.strftime("%b %d %Y %H:%M:%S", time.localtime(sec))}.{nsec:09d} ' \
           f'({sec}.{nsec:09d})'


def info_text(bag: BagReader) -> str:
    """The `ros2 bag info` layout, plus any problems found."""
    meta = bag.metadata
    pad = ' ' * 19
    files = [s.path.name for s in bag.summaries]
    lines = [f'Files:             {files[0]}'] + [pad + f for f in files[1:]]
    lines += [
        f'Bag size:          {_size(bag.size)}',
        f'Storage id:        {meta.storage_identifier}',
        f'ROS Distro:        {meta.ros_distro or "unknown"}',
        f'Duration:          {meta.duration_ns / 1e9:.9f}s',
        f'Start:             {_stamp(meta.starting_time_ns)}',
        f'End:               {_stamp(meta.end_time_ns)}',
        f'Messages:          {meta.message_count}',
    ]
    topics = sorted(meta.topics, key=lambda t: t.name)
    width = max((len(t.name) for t in topics), default=0)
    for i, t in enumerate(topics):
        head = 'Topic information: ' if i == 0 else pad
        lines.append(f'{head}Topic: {t.name:<{width}} | Type: {t.type} | Count: '
                     f'{t.message_count} | Serialization Format: {t.serialization_format}')
    if not topics:
        lines.append('Topic information: ')
    lines += ['Service:           0', 'Service information: ']
    for problem in bag.problems:
        lines.append(f'Problem:           {problem}')
    return '\n'.join(lines)


def cmd_info(args) -> int:
    print(info_text(BagReader(args.bag)))
    return 0


def cmd_episodes(args) -> int:
    from sapientino_bag.episode_index import bag_episodes
    from sapientino_bag.episodes import episodes_from_messages, format_table

    bag = BagReader(args.bag)
    for problem in bag.problems:
        print(f'bag: warning: {problem}', file=sys.stderr)
    if not args.png:    # the stored index when there is one (no trajectories needed)
        episodes, _indexed = bag_episodes(bag)
        print(format_table(episodes))
        return 0
    wanted = [t for t in bag.topics if t.rsplit('/', 1)[-1] in ('step', 'colour', 'odom', 'map',
                                                                 'map_markers')]
    grid = markers = None
    stream = []
    for message, msg in bag.decoded(wanted):
        name = message.topic.rsplit('/', 1)[-1]
        if name == 'map' and message.type == 'nav_msgs/msg/OccupancyGrid':
            grid = grid or msg
        elif name == 'map_markers' and message.type == 'visualization_msgs/msg/MarkerArray':
            markers = markers or msg
        else:
            stream.append((message.topic, message.log_time, msg, message.publish_time))
    episodes = episodes_from_messages(stream)
    print(format_table(episodes))
    from sapientino_bag.trajectory_plot import draw_trajectories, episodes_to_draw

    drawn = episodes_to_draw(episodes, args.episodes) if episodes else []
    if args.episodes is not None and not drawn:
        raise BagError(bag.path, f'--episodes: none of those episodes is in the bag '
                                 f'({len(episodes)} episodes)')
    out = draw_trajectories(Path(args.png), drawn, grid, markers,
                            title=f'{bag.path.name}: {len(drawn)} of {len(episodes)} episodes')
    names = ', '.join(f'{e.episode}' + ('' if e.namespace == '/' else f' ({e.namespace})')
                      for e in drawn)
    print(f'wrote {out}: episodes {names or "none"}')
    return 0


def cmd_recover(args) -> int:
    from sapientino_bag.recover import recover_bag

    metadata, recovered = recover_bag(args.bag)
    for r in recovered:
        print(f'recovered {r.path}: {r.messages} messages in {r.chunks} complete chunks '
              f'({r.problem}); original kept as {r.path.name}.damaged')
    if not recovered:
        print('no damaged files')
    print(f'wrote metadata.yaml: {metadata.message_count} messages, {len(metadata.topics)} '
          f'topics, {len(metadata.files)} file(s)')
    return 0


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog='bag', description='Inspect and repair bags.')
    sub = parser.add_subparsers(dest='command', required=True)
    p = sub.add_parser('info', help='files, duration, messages and topics of a bag')
    p.add_argument('bag')
    p.set_defaults(run=cmd_info)
    p = sub.add_parser('episodes', help='per-episode table (and PNG) from a recorded run')
    p.add_argument('bag')
    p.add_argument('--png', help='write the trajectories on the map to this PNG, coloured by '
                   'episode (colour bar)')
    p.add_argument('--episodes', metavar='K', default=None,
                   help='the episodes the PNG draws: K, K-L or a comma list (default: the '
                   'last ten and the first success)')
    p.set_defaults(run=cmd_episodes)
    p = sub.add_parser('recover', help='rebuild summary and metadata.yaml after a crash')
    p.add_argument('bag')
    p.set_defaults(run=cmd_recover)
    args = parser.parse_args(argv)
    if getattr(args, 'episodes', None) is not None:
        from sapientino_bag.episode_index import parse_selection

        if not args.png:
            parser.error('--episodes chooses what --png draws: give --png too')
        try:
            args.episodes = parse_selection(args.episodes)
        except ValueError as exc:
            parser.error(str(exc).replace('--episode ', '--episodes '))
    try:
        code = args.run(args)
    except BagError as exc:
        print(f'bag {args.command}: error: {exc}', file=sys.stderr)
        code = 1
    except OSError as exc:
        print(f'bag {args.command}: error: {exc.filename or args.bag}: {exc.strerror}',
              file=sys.stderr)
        code = 1
    raise SystemExit(code)
