"""Pictures of a lane graph in the bird's-eye view (matplotlib).

The view is drawn as a driver would read a map: forward (z) up, right (x) right, the camera at
the bottom centre. Each lane is a curve with an arrowhead in its direction of travel and a dot
at its start; each edge i → j is a curved dashed arrow from the last third of lane i to the
first third of lane j, so edges stay visible even where the two lanes touch.
"""

from __future__ import annotations

import numpy as np

from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.graph.lane_graph import LaneGraph


def lane_colors(n: int) -> np.ndarray:
    """n distinct RGB colours (n, 3) in [0, 1], stable for a given n."""
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    return np.array([cmap(i % 20)[:3] for i in range(n)])


def plot_bev(
    graph: LaneGraph,
    ax=None,
    grid: BEVGrid = TARGET_GRID,
    title: str | None = None,
    reference: LaneGraph | None = None,
    min_score: float = 0.0,
    show_edges: bool = True,
    half_fov_rad: float | None = None,
):
    """Draw ``graph`` (lanes with score > ``min_score``) in BEV metres on ``ax`` (a new figure if None).

    ``reference`` (e.g. the ground truth) is drawn underneath in thick light grey;
    ``half_fov_rad`` draws the camera's field-of-view wedge. Returns the axes.
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch, Rectangle

    if ax is None:
        _, ax = plt.subplots(figsize=(5.2, 5.6), dpi=110)
    (x0, x1), (z0, z1) = grid.x_range_m, grid.z_range_m
    ax.add_patch(Rectangle((x0, z0), x1 - x0, z1 - z0, fill=False, ec="0.6", lw=0.8, ls=":"))
    if half_fov_rad is not None:
        reach = z1 / np.cos(half_fov_rad)
        for sign in (-1, 1):
            ax.plot([0, sign * reach * np.sin(half_fov_rad)], [0, reach * np.cos(half_fov_rad)], color="0.75", lw=0.8)
    ax.plot([0], [0], marker="^", color="k", ms=8, zorder=5)

    if reference is not None and len(reference):
        for pts in reference.sample_points(60):
            ax.plot(pts[:, 0], pts[:, 1], color="0.82", lw=6, solid_capstyle="round", zorder=1)

    shown = graph.thresholded(min_score) if min_score > 0 else graph
    pts_all = shown.sample_points(60)
    colors = lane_colors(len(shown))
    for i, pts in enumerate(pts_all):
        alpha = float(np.clip(0.35 + 0.65 * shown.scores[i], 0, 1))
        ax.plot(pts[:, 0], pts[:, 1], color=colors[i], lw=2.2, alpha=alpha, zorder=3)
        ax.plot(pts[0, 0], pts[0, 1], "o", color=colors[i], ms=4, alpha=alpha, zorder=4)
        ax.add_patch(
            FancyArrowPatch(
                tuple(pts[-8]), tuple(pts[-1]), arrowstyle="-|>", mutation_scale=14, color=colors[i], alpha=alpha,
                lw=0, zorder=4,
            )
        )
    if show_edges:
        for (i, j), p in zip(shown.edges, shown.edge_scores):
            if i == j:
                continue
            start, end = pts_all[i][40], pts_all[j][20]
            ax.add_patch(
                FancyArrowPatch(
                    tuple(start), tuple(end), connectionstyle="arc3,rad=0.35", arrowstyle="-|>", mutation_scale=10,
                    color="k", ls="--", lw=0.9, alpha=float(np.clip(p, 0.2, 1.0)), zorder=6,
                )
            )
    ax.set_xlim(x0 - 1, x1 + 1)
    ax.set_ylim(min(z0, 0) - 1, z1 + 1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, right)")
    ax.set_ylabel("z (m, forward)")
    n_edges = int(np.sum(shown.edges[:, 0] != shown.edges[:, 1])) if len(shown.edges) else 0
    ax.set_title(title if title is not None else f"{len(shown)} lanes, {n_edges} edges", fontsize=10)
    ax.grid(True, color="0.92", lw=0.5)
    return ax


def save_bev_plot(graph: LaneGraph, path, **kwargs) -> None:
    """:func:`plot_bev` into a PNG file."""
    import matplotlib.pyplot as plt

    ax = plot_bev(graph, **kwargs)
    ax.figure.tight_layout()
    ax.figure.savefig(path)
    plt.close(ax.figure)


def plot_labels_on_map(map_centerlines: list[np.ndarray], graphs: list[LaneGraph], world_from_cam_grounds: list[np.ndarray],
                       ax=None, grid: BEVGrid = TARGET_GRID, half_fov_rad: float | None = None, title: str | None = None):
    """Labels of several views drawn back in the map's world frame (x, y) over the map's centerlines.

    ``map_centerlines`` (N_i, ≥2) in world metres, drawn thin grey; each view's lanes (colours by
    view), its target area ∩ field of view and its camera position. Lanes that lie on grey lines are
    labels that agree with the map. Returns the axes.
    """
    import matplotlib.pyplot as plt

    from lanegraph.geometry.rigid_transform import transform_points

    if ax is None:
        _, ax = plt.subplots(figsize=(8, 8), dpi=110)
    for c in map_centerlines:
        ax.plot(c[:, 0], c[:, 1], color="0.65", lw=0.8, zorder=1)
    colors = lane_colors(max(len(graphs), 1))
    (x0, x1), (_, z1) = grid.x_range_m, grid.z_range_m
    for k, (g, pose) in enumerate(zip(graphs, world_from_cam_grounds)):
        def to_world(xz):
            xz = np.asarray(xz, dtype=np.float64).reshape(-1, 2)
            return transform_points(pose, np.stack([xz[:, 0], np.zeros(len(xz)), xz[:, 1]], axis=1))[:, :2]

        if half_fov_rad is not None:
            t = np.tan(half_fov_rad)
            wedge = [[0.0, 0.0], [max(x0, -z1 * t), z1], [min(x1, z1 * t), z1], [0.0, 0.0]]
            w = to_world(wedge)
            ax.plot(w[:, 0], w[:, 1], color=colors[k], lw=0.6, ls=":", zorder=2)
        for pts in g.sample_points(40):
            w = to_world(pts)
            ax.plot(w[:, 0], w[:, 1], color=colors[k], lw=2.0, alpha=0.85, zorder=3)
            ax.annotate("", xy=tuple(w[-1]), xytext=tuple(w[-5]), arrowprops=dict(arrowstyle="-|>", color=colors[k], lw=0),
                        zorder=4)
        eye = to_world([[0.0, 0.0]])[0]
        ax.plot(*eye, marker="o", color=colors[k], ms=5, zorder=5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, map frame)")
    ax.set_ylabel("y (m, map frame)")
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(True, color="0.93", lw=0.5)
    return ax
