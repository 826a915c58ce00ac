"""Foxglove scene messages (3D panel) for the derived channels: the trail and the DFA graph.

No ROS here; plain data in (:mod:`sapientino_viewer.robot_view`,
:mod:`sapientino_viewer.dfa_graph`), ``foxglove.messages.SceneUpdate`` out, in frame ``odom`` so
they overlay the map and odometry.
"""

from __future__ import annotations

from collections.abc import Iterable

from foxglove.messages import (Color, LinePrimitive, LinePrimitiveLineType, Pose, Point3,
                               Quaternion, SceneEntity, SceneUpdate, SpherePrimitive,
                               TextPrimitive, Timestamp, Vector3)

from sapientino_viewer.dfa_graph import DfaGraph

FRAME = 'odom'
TRAIL_COLOUR = Color(r=1.0, g=0.55, b=0.0, a=1.0)
STATE_COLOURS = {
    'initial': Color(r=0.55, g=0.55, b=0.6, a=1.0),
    'intermediate': Color(r=0.55, g=0.55, b=0.6, a=1.0),
    'accepting': Color(r=0.2, g=0.75, b=0.3, a=1.0),
    'failure': Color(r=0.8, g=0.2, b=0.2, a=1.0),
}
CURRENT_COLOUR = Color(r=1.0, g=0.85, b=0.0, a=1.0)
EDGE_COLOUR = Color(r=0.8, g=0.8, b=0.85, a=0.8)
TEXT_COLOUR = Color(r=1.0, g=1.0, b=1.0, a=1.0)
IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


def _timestamp(time_ns: int) -> Timestamp:
    return Timestamp(sec=time_ns // 1_000_000_000, nsec=time_ns % 1_000_000_000)


def _pose(x: float, y: float, z: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=IDENTITY)


def trail_scene(points: Iterable[tuple[float, float]], time_ns: int,
                entity_id: str = 'trail') -> SceneUpdate:
    """The current episode's path as one line strip slightly above the map."""
    line = LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=_pose(0.0, 0.0, 0.05),
                         thickness=0.06, scale_invariant=False, color=TRAIL_COLOUR,
                         points=[Point3(x=float(x), y=float(y), z=0.0) for x, y in points])
    return SceneUpdate(entities=[SceneEntity(timestamp=_timestamp(time_ns), frame_id=FRAME,
                                             id=entity_id, frame_locked=True, lines=[line])])


def dfa_scene(graph: DfaGraph, current: int | None, time_ns: int,
              entity_id: str = 'dfa') -> SceneUpdate:
    """The DFA: a sphere per state (the current one yellow and larger), a line per edge with
    the colours that take it, the formula above."""
    spheres, texts, lines = [], [], []
    for node in graph.nodes:
        here = node.state == current
        size = 0.7 if here else 0.45
        spheres.append(SpherePrimitive(
            pose=_pose(node.x, node.y), size=Vector3(x=size, y=size, z=size),
            color=CURRENT_COLOUR if here else STATE_COLOURS[node.kind]))
        texts.append(TextPrimitive(pose=_pose(node.x, node.y - 0.5, 0.3), billboard=True,
                                   font_size=0.3, color=TEXT_COLOUR,
                                   text=f'{node.state} {node.kind}'))
    for edge in graph.edges:
        a, b = graph.node(edge.source), graph.node(edge.target)
        lines.append(LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=_pose(0, 0, 0),
                                   thickness=0.04, color=EDGE_COLOUR,
                                   points=[Point3(x=a.x, y=a.y), Point3(x=b.x, y=b.y)]))
        texts.append(TextPrimitive(pose=_pose((a.x + b.x) / 2, (a.y + b.y) / 2 + 0.25, 0.3),
                                   billboard=True, font_size=0.25, color=EDGE_COLOUR,
                                   text=edge.label))
    top = max((n.y for n in graph.nodes), default=0.0)
    texts.append(TextPrimitive(pose=_pose(0.0, top + 0.8, 0.3), billboard=True, font_size=0.3,
                               color=TEXT_COLOUR, text=f'task: {graph.formula}'))
    return SceneUpdate(entities=[SceneEntity(
        timestamp=_timestamp(time_ns), frame_id=FRAME, id=entity_id, frame_locked=True,
        spheres=spheres, lines=lines, texts=texts)])
