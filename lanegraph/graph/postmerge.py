"""PostMerge (the paper's Algorithm 1): merge single-frame estimates of several frames into the reference frame.

In words: every frame's lanes are moved into the reference frame's cam-ground BEV with the
relative poses; lanes with existence below ``prob_thresh`` are dropped. The direction of a lane is
the unit vector from its first to its last control point. For every reference lane i and every
lane j of another frame whose direction agrees (dot product above ``dir_thresh``), both sampled at
100 points: if more than half of i's points have a point of j within ``dist_thresh`` metres, j
continues i — when j lies nearer i's end than i's start, i becomes [i's start, j's middle, j's end],
otherwise [j's start, j's middle, i's end]. The reference frame's edges are kept. A lane so extended
is then clipped to the reference's target area (the longest stretch of it inside, refitted): a
piece seen from a frame 20 m ahead reaches 20 m past the area, where no ground truth can be.

The paper gives no values for the thresholds. The defaults — an existence of 0.3 as in the
metrics, directions within 18° (cos 0.95), 1.5 m — were chosen on synthetic validation predictions
of a single-frame model by ``lanegraph bench postmerge`` (:func:`lanegraph.experiments.postmerge_tuning.choose_thresholds`;
the table and the reasons are in docs/postmerge.md).
"""

from __future__ import annotations

import numpy as np

from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.geometry.bezier import evaluate_bezier, fit_bezier
from lanegraph.geometry.rigid_transform import transform_points
from lanegraph.graph.lane_graph import LaneGraph


def move_to_reference(graph: LaneGraph, ref_ground_from_ground: np.ndarray) -> LaneGraph:
    """A graph's control points carried from its cam-ground frame into the reference one (4×4 rigid).

    Bezier curves are affine-invariant, so moving the control points moves the curves exactly
    (the out-of-plane part of the motion is dropped: both frames' BEVs are ground planes).
    """
    cp = graph.control_points.reshape(-1, 2)
    pts = np.stack([cp[:, 0], np.zeros(len(cp)), cp[:, 1]], axis=1)
    moved = transform_points(np.asarray(ref_ground_from_ground, dtype=np.float64), pts)[:, [0, 2]]
    return LaneGraph(moved.reshape(-1, 3, 2), graph.scores, graph.edges, graph.edge_scores, graph.sample_id)


def _direction(cp: np.ndarray) -> np.ndarray:
    d = cp[..., -1, :] - cp[..., 0, :]
    return d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)


def postmerge(
    graphs: list[LaneGraph], ref_ground_from_ground: list[np.ndarray], ref_index: int, prob_thresh: float = 0.3,
    dir_thresh: float = 0.95, dist_thresh_m: float = 1.5, area: BEVGrid | None = TARGET_GRID,
) -> LaneGraph:
    """Merge per-frame graphs (each in its own cam-ground frame) into the reference frame ``ref_index``.

    ``ref_ground_from_ground[k]`` (4, 4) maps frame k's cam-ground frame into the reference one
    (identity for the reference itself). Returns the reference's lanes extended by the others',
    extended lanes clipped to ``area`` (None: not clipped).
    """
    if not 0 <= ref_index < len(graphs) or len(ref_ground_from_ground) != len(graphs):
        raise ValueError("postmerge: need one transform per graph and a reference index among them")
    moved = [move_to_reference(g, t) for g, t in zip(graphs, ref_ground_from_ground)]
    ref = moved[ref_index]
    keep = ref.scores >= prob_thresh
    ref = ref.subgraph(keep)
    others = np.concatenate([m.control_points[m.scores >= prob_thresh] for k, m in enumerate(moved) if k != ref_index]
                            or [np.zeros((0, 3, 2))])
    cps = ref.control_points.copy()
    extended = np.zeros(len(cps), dtype=bool)
    if len(others):
        other_pts = evaluate_bezier(others, 100)  # (J, 100, 2)
        other_dir = _direction(others)
        for i in range(len(cps)):
            for j in range(len(others)):
                if _direction(cps[i]) @ other_dir[j] <= dir_thresh:
                    continue
                pts_i = evaluate_bezier(cps[i], 100)
                d = np.linalg.norm(pts_i[:, None, :] - other_pts[j][None], axis=-1).min(axis=1)
                if (d <= dist_thresh_m).mean() <= 0.5:
                    continue
                centre = other_pts[j].mean(axis=0)
                if np.linalg.norm(centre - cps[i, -1]) < np.linalg.norm(centre - cps[i, 0]):
                    cps[i] = [cps[i, 0], others[j, 1], others[j, 2]]
                else:
                    cps[i] = [others[j, 0], others[j, 1], cps[i, 2]]
                extended[i] = True
    if area is not None:
        for i in np.flatnonzero(extended):
            cps[i] = clip_lane_to_area(cps[i], area, fallback=ref.control_points[i])
    return LaneGraph(cps, ref.scores, ref.edges, ref.edge_scores, ref.sample_id)


def clip_lane_to_area(cp: np.ndarray, area: BEVGrid, fallback: np.ndarray, samples: int = 100) -> np.ndarray:
    """A Bezier lane (3, 2) cut to the longest stretch of it inside ``area`` and refitted
    (``fallback`` when less than a tenth of it is inside)."""
    pts = evaluate_bezier(cp, samples)
    inside = area.contains(pts)
    if inside.all():
        return cp
    # Longest run of consecutive inside samples.
    edges = np.diff(np.concatenate([[0], inside.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    if not len(starts) or (ends - starts).max() < samples // 10:
        return fallback
    k = int(np.argmax(ends - starts))
    return fit_bezier(pts[starts[k]:ends[k]], 3, pin_endpoints=True)
