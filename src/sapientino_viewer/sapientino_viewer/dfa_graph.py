"""The DFA of the task as a drawable graph: where each state sits, which edges join them.

No ROS and no Foxglove here. Input is the ``dfa/description`` JSON (docs/interfaces.md); the
layout is computed from the graph alone (distance to acceptance), never from the DFA library's
numbering. States are laid out left to right by decreasing distance to acceptance (the initial
state usually leftmost, the accepting states rightmost), states at the same distance stacked,
failure states (no accepting state reachable) on a row of their own below. Coordinates are in
metres of the ``odom`` frame, placed below the map (negative y) so the graph and the robot share
one 3D view.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

#: Metres between two states of the drawing.
SPACING = 1.5
#: y of the first row of states (the map's bottom row is y = 0).
TOP_Y = -2.0


@dataclass(frozen=True)
class StateNode:
    state: int
    x: float
    y: float
    kind: str           # 'initial', 'accepting', 'failure' or 'intermediate'
    distance: int | None


@dataclass(frozen=True)
class Edge:
    source: int
    target: int
    label: str          # the colours that take ``source`` to ``target``, '|'-joined


@dataclass(frozen=True)
class DfaGraph:
    nodes: tuple[StateNode, ...]
    edges: tuple[Edge, ...]
    formula: str

    def node(self, state: int) -> StateNode:
        return self.nodes[state]


def state_kind(state: int, description: dict) -> str:
    if state in description['accepting']:
        return 'accepting'
    if state in description['failure']:
        return 'failure'
    if state == description['initial']:
        return 'initial'
    return 'intermediate'


def dfa_graph(description: dict) -> DfaGraph:
    """Lay out the DFA of a ``dfa/description`` dict (KeyError/ValueError if malformed)."""
    n_states = int(description['n_states'])
    distance = list(description['distance'])
    transitions = list(description['transitions'])
    if len(distance) != n_states or len(transitions) != n_states:
        raise ValueError(f'DFA description: {n_states} states but {len(distance)} distances '
                         f'and {len(transitions)} transition rows')
    far = max((d for d in distance if d is not None), default=0)
    stacked: dict[int, int] = defaultdict(int)     # states already in each column
    position: dict[int, tuple[float, float]] = {}
    for state, d in enumerate(distance):
        if d is not None:
            column = far - int(d)
            position[state] = (SPACING * column, TOP_Y - SPACING * stacked[column])
            stacked[column] += 1
    failure_y = TOP_Y - SPACING * max(stacked.values(), default=0)
    for index, state in enumerate(s for s, d in enumerate(distance) if d is None):
        position[state] = (SPACING * index, failure_y)
    nodes = tuple(StateNode(s, *position[s], state_kind(s, description), distance[s])
                  for s in range(n_states))
    labels: dict[tuple[int, int], list[str]] = defaultdict(list)
    for source, row in enumerate(transitions):
        for label, target in sorted(row.items()):
            if int(target) != source:       # self-loops would only clutter the drawing
                labels[(source, int(target))].append(label or 'none')
    edges = tuple(Edge(s, t, '|'.join(names)) for (s, t), names in sorted(labels.items()))
    return DfaGraph(nodes, edges,
                    str(description.get('formula', '')))
