"""PostMerge (the paper's Algorithm 1): merge single-frame estimates of several frames into the reference frame.

In words: every frame's lanes are moved into the reference frame's cam-ground BEV with the
relative poses; lanes with existence below ``prob_thresh`` are dropped. The direction of a lane is
the unit vector from its first to its last control point. For every reference lane i and every
lane j of another frame whose direction agrees (dot product above ``dir_thresh``), both sampled at
100 points: if more than half of i's points have a point of j within ``dist_thresh`` metres, j
continues i — forward when j lies nearer i's end than i's start, else backward. Three rules keep
the baseline fair to the ground truth it is scored against and its graph true to its geometry
(docs/postmerge.md):

- **Refit.** The merged lane is the least-squares quadratic (:func:`~lanegraph.geometry.bezier.fit_bezier`,
  chord-length start, ends pinned) through i's samples followed by j's samples beyond i's end
  (forward; backward: j's samples before i's start, then i's), evenly resampled to at most 40
  points. "Beyond" is past the line through i's end normal to its end tangent. In the overlap i's
  own samples stand for both: the reference is the frame scored, and both sets side by side, up to
  ``dist_thresh`` apart, would zigzag in travel order. A j that adds no sample leaves i as it is.
  (Until this change i became [i's start, j's middle, j's end], a poor curve when the two overlap
  only partly.)
- **View clip.** A lane so extended is clipped to ``area`` — the reference camera's view region
  (:func:`~lanegraph.graph.clipping.view_region`: the target area within the horizontal field of
  view), which the labels are clipped to — keeping the longest stretch inside, cut exactly at the
  border and refitted. A piece seen from a frame 20 m ahead reaches 20 m past the area and beside the
  field of view, where no ground truth can be. Given a :class:`BEVGrid` (the default, for callers
  without a camera) the rectangle is used.
- **Edges follow their ends.** An edge i→k between two lanes of the reference survives, with its
  probability, unless the merge pulled the end of i and the start of k apart by more than
  ``dist_thresh`` (their distance after the merge exceeds their distance before it by more than
  that); self-pairs stay. An edge says that i's end is where k's start is: an end moved by less than
  the merge distance still touches, one moved farther (typically i extended over k) does not.

The paper gives no values for the thresholds. The defaults — an existence of 0.3 as in the
metrics, directions within 18° (cos 0.95), 1.5 m — were chosen on synthetic validation predictions
of a single-frame model by ``lanegraph bench postmerge`` (:func:`lanegraph.experiments.postmerge_tuning.choose_thresholds`;
the table and the reasons are in docs/postmerge.md; they were measured before the three rules above).
"""

from __future__ import annotations

import numpy as np

from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.geometry.bezier import evaluate_bezier, fit_bezier, polyline_length, resample_polyline
from lanegraph.geometry.rigid_transform import transform_points
from lanegraph.graph.clipping import ConvexRegion, clip_polyline
from lanegraph.graph.lane_graph import LaneGraph

#: Points each lane is sampled at, for matching and for refitting.
N_SAMPLES = 100
#: At most this many evenly spaced points go into a refit: the fit's cost grows as their cube (200 points
#: take ~0.1 s each), and evenly spaced ones weigh every metre of the merged lane alike.
MAX_FIT_POINTS = 40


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
    dir_thresh: float = 0.95, dist_thresh_m: float = 1.5, area: ConvexRegion | BEVGrid | None = TARGET_GRID,
) -> LaneGraph:
    """Merge per-frame graphs (each in its own cam-ground frame) into the reference frame ``ref_index``.

    ``ref_ground_from_ground[k]`` (4, 4) maps frame k's cam-ground frame into the reference one
    (identity for the reference itself). ``area``, in the reference's cam-ground BEV: the reference
    camera's view region (what its labels are clipped to), a grid's rectangle, or None (no clip).
    Returns the reference's lanes, in order, extended by the others' (refitted, extended ones clipped
    to ``area``), with the reference's edges whose ends the merge did not pull apart.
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
        other_pts = evaluate_bezier(others, N_SAMPLES)  # (J, P, 2)
        other_dir = _direction(others)
        for i in range(len(cps)):
            for j in range(len(others)):
                if _direction(cps[i]) @ other_dir[j] <= dir_thresh:
                    continue
                pts_i = evaluate_bezier(cps[i], N_SAMPLES)
                d = np.linalg.norm(pts_i[:, None, :] - other_pts[j][None], axis=-1).min(axis=1)
                if (d <= dist_thresh_m).mean() <= 0.5:
                    continue
                centre = other_pts[j].mean(axis=0)
                forward = np.linalg.norm(centre - cps[i, -1]) < np.linalg.norm(centre - cps[i, 0])
                merged = merge_lanes(cps[i], other_pts[j], forward)
                if merged is not None:
                    cps[i] = merged
                    extended[i] = True
    if area is not None:
        for i in np.flatnonzero(extended):
            cps[i] = clip_lane_to_area(cps[i], area, fallback=ref.control_points[i])
    # An edge says i's end is k's start: one whose ends the merge pulled apart no longer describes the lanes.
    edges, edge_scores = edges_following_ends(ref.control_points, cps, ref.edges, ref.edge_scores, dist_thresh_m)
    return LaneGraph(cps, ref.scores, edges, edge_scores, ref.sample_id)


def _refit(points: np.ndarray) -> np.ndarray:
    """The least-squares quadratic (3, 2) through a polyline (M, 2) in travel order, ends pinned."""
    if len(points) > MAX_FIT_POINTS:
        points = resample_polyline(points, polyline_length(points) / (MAX_FIT_POINTS - 1) * 1.0001)
    return fit_bezier(points, 3, pin_endpoints=True)


def _unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else fallback


def merge_lanes(cp: np.ndarray, other_pts: np.ndarray, forward: bool, samples: int = N_SAMPLES) -> np.ndarray | None:
    """Lane ``cp`` (3, 2) continued by another lane's samples ``other_pts`` (P, 2, in travel order), same frame.

    ``forward``: the other lane's samples past the line through the lane's end normal to its end tangent
    follow the lane's own ``samples`` samples; else those before its start (normal to its start tangent)
    precede them. Returns the least-squares quadratic (3, 2) through that polyline (evenly resampled to at most
    :data:`MAX_FIT_POINTS`; chord-length start, ends pinned, so the lane keeps its own start or end exactly),
    or None when the other lane adds no sample.
    """
    pts = evaluate_bezier(cp, samples)
    chord = _unit(cp[-1] - cp[0], np.array([0.0, 1.0]))
    if forward:
        beyond = (other_pts - cp[-1]) @ _unit(cp[-1] - cp[-2], chord) > 0
        poly = np.concatenate([pts, other_pts[beyond]])
    else:
        beyond = (other_pts - cp[0]) @ _unit(cp[1] - cp[0], chord) < 0
        poly = np.concatenate([other_pts[beyond], pts])
    if not beyond.any():
        return None
    return _refit(poly)


def edges_following_ends(before: np.ndarray, after: np.ndarray, edges: np.ndarray, edge_scores: np.ndarray,
                         dist_thresh_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The edges (E, 2) of lanes ``before`` (N, 3, 2) that still hold for the same lanes ``after`` (N, 3, 2).

    Edge (i, k) holds unless the end of i and the start of k are farther apart after than before by
    more than ``dist_thresh_m``; self-pairs (i, i) always hold (they join no two ends). Returns the
    kept edges and their ``edge_scores`` (E,), unchanged.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    i, k = edges[:, 0], edges[:, 1]
    gap_before = np.linalg.norm(before[i, -1] - before[k, 0], axis=-1)
    gap_after = np.linalg.norm(after[i, -1] - after[k, 0], axis=-1)
    keep = (i == k) | (gap_after <= gap_before + dist_thresh_m)
    return edges[keep], np.asarray(edge_scores)[keep]


def clip_lane_to_area(cp: np.ndarray, area: ConvexRegion | BEVGrid, fallback: np.ndarray,
                      samples: int = N_SAMPLES) -> np.ndarray:
    """A Bezier lane (3, 2) cut to the longest stretch of it inside ``area`` and refitted, ends pinned.

    The lane is sampled at ``samples`` points and the polyline cut exactly where it crosses the
    border (:func:`~lanegraph.graph.clipping.clip_polyline`); a grid stands for its rectangle.
    ``fallback`` when the stretch is shorter than a tenth of the lane.
    """
    region = area if isinstance(area, ConvexRegion) else ConvexRegion.from_grid(area)
    pts = evaluate_bezier(cp, samples)
    if region.contains(pts).all():
        return cp
    pieces = [p.points for p in clip_polyline(pts, region)]
    lengths = [polyline_length(p) for p in pieces]
    if not pieces or max(lengths) < polyline_length(pts) / 10:
        return fallback
    return _refit(pieces[int(np.argmax(lengths))])
