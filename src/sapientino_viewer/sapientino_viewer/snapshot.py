"""A picture of what the viewer shows, drawn from a bag: ``snapshot BAG -o PNG``.

The Foxglove app cannot run everywhere (no display, no browser), so this draws the viewer's 3D
panel without it: the map (the bag's ``map`` and ``map_markers``, drawn as
:func:`sapientino_bag.trajectory_plot.draw_map` draws them) and the very ``SceneUpdate``
messages the viewer sends a client -- the trail and the DFA graph, made by
:mod:`sapientino_viewer.scene` from a :class:`RobotView` fed the bag's messages as the node
feeds it (:func:`sapientino_viewer.robot_inputs.feed`), encoded and decoded again as protobuf
against the schema the viewer advertises. Beside it, the JSON of ``viewer/dfa`` and
``viewer/success_rate`` as Raw Messages panels show it. The moment drawn is the end of the
first successful episode (else the end of the bag). It is a rendering of the same data, not a
Foxglove screenshot: Foxglove's camera, fonts and grid look different.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from sapientino_bag.bag_reader import BagReader
from sapientino_bag.errors import BagError
from sapientino_bag.trajectory_plot import draw_map
from sapientino_viewer.robot_inputs import INPUT_ERRORS, ROBOT_INPUTS, feed
from sapientino_viewer.robot_view import RobotView
from sapientino_viewer.scene import dfa_scene, trail_scene

BACKGROUND = '#15161a'


def as_client_reads(scene):
    """A ``foxglove.messages.SceneUpdate`` as a Foxglove client decodes it (protobuf)."""
    schema = scene.get_schema()
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(file)
    message = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return message.FromString(scene.encode())


def view_at_first_success(reader: BagReader, namespace: str = '') -> tuple[RobotView, int]:
    """The robot's derived state at the end of its first successful episode (the last
    odometry before the next episode's first step), else at the end of the bag; and the log
    time (ns) of that moment."""
    view = RobotView(namespace)
    topics = {f'{namespace}/{name}': name for name in ROBOT_INPUTS}
    last_time = 0
    for message in reader.messages(list(topics)):
        name = topics[message.topic]
        if name == 'dfa/step' and view.outcomes.successes:
            break
        try:
            feed(view, name, message.data)
        except INPUT_ERRORS:
            continue
        last_time = message.log_time
    return view, last_time


def _rgba(colour) -> tuple[float, float, float, float]:
    return colour.r, colour.g, colour.b, colour.a


def draw_scene(ax, update) -> None:
    """The lines, spheres and texts of a decoded SceneUpdate on ``ax`` (top view, metres)."""
    for entity in update.entities:
        for line in entity.lines:
            ax.plot([p.x + line.pose.position.x for p in line.points],
                    [p.y + line.pose.position.y for p in line.points],
                    color=_rgba(line.color), lw=max(1.0, line.thickness * 40), zorder=3)
        for sphere in entity.spheres:
            ax.scatter([sphere.pose.position.x], [sphere.pose.position.y],
                       s=(sphere.size.x * 40) ** 2, color=[_rgba(sphere.color)], zorder=4,
                       edgecolors='none')
        for text in entity.texts:
            ax.update_datalim([(text.pose.position.x - 0.6, text.pose.position.y - 0.3),
                               (text.pose.position.x + 0.6, text.pose.position.y + 0.3)])
            ax.text(text.pose.position.x, text.pose.position.y, text.text,
                    color=_rgba(text.color), fontsize=text.font_size * 26, ha='center',
                    va='center', zorder=5)


def snapshot(bag: Path, output: Path, namespace: str = '') -> Path:
    """Write the PNG; BagError or ValueError naming the problem."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    reader = BagReader(bag)
    view, time_ns = view_at_first_success(reader, namespace)
    if view.graph is None:
        raise ValueError(f'{bag}: no {namespace}/dfa/description in the bag')
    latched = {m.topic: msg for m, msg in reader.decoded([f'{namespace}/map',
                                                          f'{namespace}/map_markers'])}
    scenes = [as_client_reads(trail_scene(view.trail, time_ns)),
              as_client_reads(dfa_scene(view.graph, view.dfa_state, time_ns))]
    fig = plt.figure(figsize=(11, 6.5), facecolor=BACKGROUND)
    ax = fig.add_axes((0.02, 0.04, 0.62, 0.9), facecolor=BACKGROUND)
    draw_map(ax, latched.get(f'{namespace}/map'), latched.get(f'{namespace}/map_markers'))
    for update in scenes:
        draw_scene(ax, update)
    if view.trail:
        x, y = view.trail[-1]
        ax.scatter([x], [y], marker='^', s=140, color='white', zorder=6)   # the odom arrow
    ax.set_aspect('equal')
    ax.autoscale_view()
    ax.margins(0.03)
    ax.tick_params(colors='#888888', labelsize=7)
    ax.set_title(f'3D panel (top view, frame odom): {namespace or "/"}map, '
                 f'{namespace}/viewer/trail, {namespace}/viewer/dfa_graph', color='#dddddd',
                 fontsize=9)
    for i, (channel, content) in enumerate((('viewer/dfa', view.dfa_summary()),
                                            ('viewer/success_rate', view.outcomes.summary()))):
        fig.text(0.67, 0.92 - i * 0.45, f'{namespace}/{channel}\n'
                 + json.dumps(content, indent=1), color='#dddddd', fontsize=8, va='top',
                 family='monospace')
    fig.text(0.67, 0.02, f'drawn by sapientino_viewer.snapshot from {Path(bag).name}\n'
             'from the SceneUpdates the viewer sends (not a Foxglove screenshot)',
             color='#888888', fontsize=7)
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(output, dpi=100, facecolor=BACKGROUND)
    plt.close(fig)
    return output


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='snapshot', description=__doc__.split('\n\n')[0])
    parser.add_argument('bag', type=Path, help='a bag folder or .mcap file')
    parser.add_argument('-o', '--output', type=Path, default=Path('viewer_snapshot.png'))
    parser.add_argument('--namespace', default='', help="robot namespace ('' or /robot1)")
    args = parser.parse_args(argv)
    try:
        path = snapshot(args.bag, args.output, args.namespace.rstrip('/'))
    except (BagError, ValueError, OSError) as error:
        print(f'snapshot: error: {error}', file=sys.stderr)
        return 1
    print(f'snapshot: wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
