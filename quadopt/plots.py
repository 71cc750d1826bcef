"""Figures of the report, drawn from results (compute returns data; plotting consumes it).

Every function builds and returns a matplotlib :class:`~matplotlib.figure.Figure` (or draws
into the axes it is given) with the Agg backend, so nothing needs a screen; callers save it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from quadopt.errors import expect_type

if TYPE_CHECKING:
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d import Axes3D

    from quadopt.occupancy import OccupancyGrid
    from quadopt.planning import PlanResult
    from quadopt.world import World

__all__ = ["plot_world", "plot_plan"]

_DEFAULT_BLOCK_COLOR = (0.55, 0.55, 0.6)


def _figure(**kw: Any) -> Figure:
    from matplotlib.figure import Figure

    return Figure(**kw)  # a bare Figure renders with Agg, needs no pyplot and no screen


def _box_faces(lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    c = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]])
    idx = [(0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (2, 3, 7, 6), (1, 2, 6, 5), (0, 3, 7, 4)]
    return [c[list(f)] for f in idx]


def plot_world(ax: Axes3D, world: World, alpha: float = 0.35, bounds: bool = True,
               equal_aspect: bool = True) -> Axes3D:
    """Draw ``world``'s boxes (their colours, translucent) and its bounds into 3D axes ``ax``.

    Args:
        ax: a matplotlib 3D axes (``projection="3d"``).
        world: the map; axes in m.
        alpha: opacity of the boxes, in [0, 1].
        bounds: draw the bounds as a wire box.
        equal_aspect: scale the axes equally (the world's proportions).
    Returns:
        ``ax``.
    """
    from mpl_toolkits.mplot3d import Axes3D
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from quadopt.world import World

    expect_type(ax, Axes3D, "plot_world: ax (3D axes: projection='3d')")
    expect_type(world, World, "plot_world: world")
    lo_b, hi_b = world.bounds_lower, world.bounds_upper
    for k in range(world.n_blocks):
        lo = np.maximum(world.blocks_lower[k], lo_b)
        hi = np.minimum(world.blocks_upper[k], hi_b)
        if np.any(hi < lo):
            continue
        block_color = world.colors[k] if k < len(world.colors) else None
        color = block_color if block_color is not None else _DEFAULT_BLOCK_COLOR
        ax.add_collection3d(Poly3DCollection(_box_faces(lo, hi), facecolors=[(*color, alpha)],
                                             edgecolors=[(*color, min(1.0, alpha + 0.3))], linewidths=0.3))
    if bounds:
        c = np.array([[x, y, z] for x in (lo_b[0], hi_b[0]) for y in (lo_b[1], hi_b[1])
                      for z in (lo_b[2], hi_b[2])])
        for i in range(8):
            for j in range(i + 1, 8):
                if np.count_nonzero(c[i] != c[j]) == 1:
                    ax.plot(*zip(c[i], c[j]), color="0.3", linewidth=0.6)
    ax.set_xlim(lo_b[0], hi_b[0])
    ax.set_ylim(lo_b[1], hi_b[1])
    ax.set_zlim(lo_b[2], hi_b[2])
    if equal_aspect:
        ax.set_box_aspect(tuple(float(v) for v in (hi_b - lo_b)))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    return ax


def plot_plan(world: World, result: PlanResult, grid: OccupancyGrid | None = None,
              title: str | None = None) -> Figure:
    """3D view of a plan as in the report's maze figures.

    The world's boxes, the dense path in red, the pruned waypoints as purple dots joined by a
    thin purple line, start and goal marked.

    Args:
        world: the map, m.
        result: a planner's result (an unsolved one draws the world only, with a note).
        grid: the grid planned on, for the title's resolution and margin (optional).
        title: figure title (default: planner, world, lengths).
    Returns:
        the figure.
    """
    from quadopt.planning import PlanResult

    expect_type(result, PlanResult, "plot_plan: result")
    fig = _figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    plot_world(ax, world)
    if result.success:
        p, w = result.path, result.waypoints
        assert w is not None  # a solved result is drawn after the pruning stage gave its waypoints
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color="red", linewidth=1.5, label=f"path {result.path_length_m:.2f} m")
        ax.plot(w[:, 0], w[:, 1], w[:, 2], color="purple", linewidth=0.8, alpha=0.6)
        ax.scatter(w[:, 0], w[:, 1], w[:, 2], color="purple", s=25, depthshade=False,
                   label=f"{w.shape[0]} waypoints, {result.pruned_length_m:.2f} m")
        ax.scatter(*w[0], color="green", s=50, marker="o", depthshade=False, label="start")
        ax.scatter(*w[-1], color="black", s=60, marker="*", depthshade=False, label="goal")
        ax.legend(loc="upper left", fontsize=8)
    if title is None:
        title = f"{result.planner} on {world.name}: {result.status.value}"
        if grid is not None:
            r = grid.resolution
            rs = f"{r[0]:g}" if np.all(r == r[0]) else "x".join(f"{v:g}" for v in r)
            title += f" ({rs} m grid, {grid.margin:g} m margin)"
    ax.set_title(title, fontsize=10)
    return fig
