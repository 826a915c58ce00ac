"""PNG of recorded trajectories drawn on the recorded map, coloured by episode.

No ROS here: the map comes from the bag's latched ``map`` (nav_msgs/OccupancyGrid: walls dark)
and ``map_markers`` (visualization_msgs/MarkerArray: coloured cells) messages, decoded; the
trajectories from :mod:`sapientino_bag.episodes`. Coordinates are ROS ``odom`` metres. Each
trajectory's colour is its episode number on one colour scale, with a colour bar; a circle
marks its start, a star the end of a successful episode. Only the episodes asked for are
drawn (:func:`episodes_to_draw`: by default the last ten and the first success), so a long run
is not one tangle.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

CUBE = 1
DEFAULT_LAST = 10


def episodes_to_draw(episodes: list, ranges: list[tuple[int, int]] | None = None,
                     last: int = DEFAULT_LAST) -> list:
    """Per robot namespace: the episodes in ``ranges`` (inclusive), or by default its last
    ``last`` episodes and its first successful one; in episode order."""
    chosen = []
    for namespace in sorted({e.namespace for e in episodes}):
        mine = [e for e in episodes if e.namespace == namespace]
        if ranges is not None:
            picked = [e for e in mine if any(lo <= e.episode <= hi for lo, hi in ranges)]
        else:
            picked = mine[-last:]
            first_success = next((e for e in mine if e.success), None)
            if first_success is not None and first_success.episode < picked[0].episode:
                picked = [first_success] + picked
        chosen += picked
    return chosen


def draw_map(ax, grid=None, markers=None) -> None:
    """The map on ``ax`` in ``odom`` metres: ``grid`` an OccupancyGrid-like object (walls
    dark), ``markers`` a MarkerArray-like one (a coloured square per CUBE marker)."""
    from matplotlib.patches import Rectangle

    if grid is not None and grid.info.width and grid.info.height:
        res = grid.info.resolution or 1.0
        ox, oy = grid.info.origin.position.x, grid.info.origin.position.y
        cells = np.asarray(grid.data, dtype=float).reshape(grid.info.height, grid.info.width)
        occupied = np.where(cells < 0, 0.3, cells / 100.0)
        ax.imshow(occupied, cmap='Greys', vmin=0, vmax=1, origin='lower', interpolation='none',
                  extent=(ox, ox + res * grid.info.width, oy, oy + res * grid.info.height))
    for marker in getattr(markers, 'markers', []) or []:
        if marker.type != CUBE:
            continue
        c, p, s = marker.color, marker.pose.position, marker.scale
        ax.add_patch(Rectangle((p.x - s.x / 2, p.y - s.y / 2), s.x or 1.0, s.y or 1.0,
                               color=(c.r, c.g, c.b), alpha=max(0.3, min(1.0, c.a or 1.0)),
                               zorder=1))


def trajectory_figure(episodes, grid=None, markers=None, title: str = ''):
    """The matplotlib figure (map, one line per episode, colour bar ``episode``)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from mpl_toolkits.axes_grid1 import make_axes_locatable

    fig, ax = plt.subplots(figsize=(7.5, 6))
    draw_map(ax, grid, markers)
    numbers = [e.episode for e in episodes] or [0]
    scale = ScalarMappable(Normalize(min(numbers), max(max(numbers), min(numbers) + 1)),
                           plt.get_cmap('viridis'))
    for ep in episodes:
        if not ep.trajectory:
            continue
        xy = np.asarray(ep.trajectory)
        colour = scale.to_rgba(ep.episode)
        ax.plot(xy[:, 0], xy[:, 1], '-', color=colour, lw=1.4, alpha=0.85, zorder=2,
                label=f'{ep.namespace} ep {ep.episode}{" (success)" if ep.success else ""}')
        ax.plot(xy[0, 0], xy[0, 1], 'o', color=colour, ms=4, zorder=3)
        if ep.success:
            ax.plot(xy[-1, 0], xy[-1, 1], '*', color=colour, mec='black', ms=11, zorder=4)
    ax.set_aspect('equal')
    # a colour bar as tall as the map (an equal-aspect map is often wider than high)
    bar = fig.colorbar(scale, cax=make_axes_locatable(ax).append_axes('right', '4%', pad=0.15))
    bar.set_label('episode')
    if len(numbers) <= 12:
        bar.set_ticks(sorted(set(numbers)))
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.set_title(title or 'recorded trajectories')
    if 0 < len(episodes) <= 12:
        ax.legend(fontsize=7, loc='upper right')
    fig.tight_layout()
    return fig


def draw_trajectories(path: Path, episodes, grid=None, markers=None, title: str = '') -> Path:
    """Write the PNG; ``grid`` an OccupancyGrid-like object, ``markers`` a MarkerArray-like."""
    import matplotlib.pyplot as plt

    fig = trajectory_figure(episodes, grid, markers, title)
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
