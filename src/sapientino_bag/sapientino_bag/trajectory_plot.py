"""PNG of recorded trajectories drawn on the recorded map.

No ROS here: the map comes from the bag's latched ``map`` (nav_msgs/OccupancyGrid: walls dark)
and ``map_markers`` (visualization_msgs/MarkerArray: coloured cells) messages, decoded; the
trajectories from :mod:`sapientino_bag.episodes`. Coordinates are ROS ``odom`` metres.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

CUBE = 1


def draw_trajectories(path: Path, episodes, grid=None, markers=None, title: str = '') -> Path:
    """Write the PNG; ``grid`` an OccupancyGrid-like object, ``markers`` a MarkerArray-like."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, ax = plt.subplots(figsize=(7, 6))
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
    cmap = plt.get_cmap('viridis')
    for i, ep in enumerate(episodes):
        if not ep.trajectory:
            continue
        xy = np.asarray(ep.trajectory)
        colour = cmap(i / max(1, len(episodes) - 1))
        ax.plot(xy[:, 0], xy[:, 1], '-', color=colour, lw=1.2, alpha=0.8, zorder=2,
                label=f'{ep.namespace} ep {ep.episode}{" ✓" if ep.success else ""}'
                if len(episodes) <= 12 else None)
        ax.plot(xy[0, 0], xy[0, 1], 'o', color=colour, ms=4, zorder=3)
    ax.set_aspect('equal')
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.set_title(title or 'recorded trajectories')
    if 0 < len(episodes) <= 12:
        ax.legend(fontsize=7, loc='upper right')
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
