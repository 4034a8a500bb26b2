"""The reference metrics of STSU and the paper: M-F, Detect and C-F, accumulated over a dataset.

Definitions (docs/design.md §6.3, reproduced exactly, quirks included):

1. Coordinates are STSU's normalised BEV: x_n = (x + 25)/50, y_n = (50 − z)/49 (for the default
   target grid). Predicted lanes with existence > ``exist_thresh`` (0.3) are kept. Every kept curve
   and every ground-truth curve (its 3-control-point Bezier) is sampled at 100 points, t = k/99.
2. Each kept prediction is assigned to the ground-truth lane whose control points are nearest in
   mean squared distance — many-to-one, no threshold, direction-sensitive.
3. For thresholds t = 0.01 … 0.10 and every prediction with its assigned lane: TP_t counts the
   prediction's points closer than t to the lane's points, FP_t the others, FN_t the lane's points
   farther than t from the prediction's. A sample with no kept prediction adds 100 · #GT to every
   FN_t. (So a lane that no prediction is assigned to adds nothing when the sample has some
   prediction, and a lane assigned k predictions counts k times.)
4. P_t = TP/(TP + FP + 1e-4), R_t = TP/(TP + FN + 1e-4); M-F = 2·P̄·R̄/(P̄ + R̄ + 0.001).
5. Detect = Σ (distinct lanes assigned at least one prediction) / (Σ #GT + 0.001).
6. C-F: every kept ordered pair (i, j) with edge probability > ``assoc_thresh`` (0.4), self-pairs
   included, is a TP when i and j are assigned to the same lane or to lanes g → h connected in the
   ground truth, else an FP. Every ground-truth edge g → h is an FN unless some prediction assigned
   to g has such an edge to some prediction assigned to h. C-P = TP/(TP + FP + 1e-4),
   C-R = TP/(TP + FN + 1e-4), C-F = 2·C-P·C-R/(C-P + C-R + 0.001).

A sample without ground-truth lanes (not covered by STSU's definitions; our choice): each kept
prediction adds its 100 points to every FP_t, each kept predicted pair with edge probability above
the threshold is a C-F false positive, and nothing is added to Detect.
"""

from __future__ import annotations

import numpy as np

from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.metrics.definitions import (
    CURVE_BASIS,
    N_POINTS,
    THRESHOLDS,
    check_lane_count,
    row_blocks,
    summarize,
)


class STSUMetrics:
    """Accumulate :meth:`update` over samples, then :meth:`compute` the dataset-wide numbers."""

    def __init__(self, exist_thresh: float = 0.3, assoc_thresh: float = 0.4, grid: BEVGrid = TARGET_GRID) -> None:
        self.exist_thresh, self.assoc_thresh, self.grid = exist_thresh, assoc_thresh, grid
        self.tp = np.zeros(len(THRESHOLDS))
        self.fp = np.zeros(len(THRESHOLDS))
        self.fn = np.zeros(len(THRESHOLDS))
        self.detected = 0
        self.gt_lanes = 0
        self.c_tp = self.c_fp = self.c_fn = 0
        self.samples = 0

    def update(self, pred: LaneGraph, gt: LaneGraph) -> None:
        """Add one sample: a predicted and a ground-truth graph in the same cam-ground frame (metres).
        A graph above :data:`~lanegraph.metrics.definitions.MAX_LANES_PER_SAMPLE` lanes is refused."""
        check_lane_count(len(pred), pred.sample_id, "predictions")
        check_lane_count(len(gt), gt.sample_id, "ground truth")
        self.samples += 1
        keep = pred.scores > self.exist_thresh
        kept = np.nonzero(keep)[0]
        n_gt = len(gt)
        self.gt_lanes += n_gt
        # Predicted adjacency among kept lanes (edge probability above the threshold).
        adj = np.zeros((len(pred), len(pred)), bool)
        if len(pred.edges):
            strong = pred.edge_scores > self.assoc_thresh
            adj[pred.edges[strong, 0], pred.edges[strong, 1]] = True
        adj = adj[np.ix_(kept, kept)]
        gt_adj = np.zeros((n_gt, n_gt), bool)
        if len(gt.edges):
            gt_adj[gt.edges[:, 0], gt.edges[:, 1]] = True
        if not len(kept):
            self.fn += N_POINTS * n_gt
            self.c_fn += int(gt_adj.sum())
            return
        pred_cp = self.grid.normalized_from_metric(pred.control_points[kept])  # (P, 3, 2)
        if n_gt == 0:
            self.fp += N_POINTS * len(kept)
            self.c_fp += int(adj.sum())
            return
        gt_cp = self.grid.normalized_from_metric(gt.control_points)  # (G, 3, 2)
        assigned = np.empty(len(kept), np.int64)  # (P,)
        t2 = THRESHOLDS**2
        for rows, lanes, pred_to_gt, gt_to_pred in assigned_point_distances(pred_cp, gt_cp):
            assigned[rows] = lanes
            pred_to_gt, gt_to_pred = pred_to_gt.ravel(), gt_to_pred.ravel()  # squared, (p·100,)
            # Counts per threshold without a (points × thresholds) array: how many thresholds each distance beats.
            below = np.cumsum(np.bincount(np.searchsorted(t2, pred_to_gt, side="right"), minlength=len(t2) + 1))[:-1]
            self.tp += below  # d < t
            self.fp += len(pred_to_gt) - below
            at_most = np.cumsum(np.bincount(np.searchsorted(t2, gt_to_pred, side="left"), minlength=len(t2) + 1))[:-1]
            self.fn += len(gt_to_pred) - at_most  # d > t
        self.detected += len(np.unique(assigned))
        # Connectivity.
        gi, gj = assigned[:, None], assigned[None, :]
        correct = (gi == gj) | gt_adj[gi, gj]  # (P, P)
        self.c_tp += int((adj & correct).sum())
        self.c_fp += int((adj & ~correct).sum())
        # A GT edge g → h is found when some pred on g links to some pred on h.
        ii, jj = np.nonzero(adj)
        found = np.zeros((n_gt, n_gt), bool)
        found[assigned[ii], assigned[jj]] = True
        self.c_fn += int((gt_adj & ~found).sum())

    def compute(self) -> dict:
        """The metrics as fractions (keys of docs/design.md §5) plus per-threshold precision and recall."""
        return summarize(self.tp, self.fp, self.fn, self.detected, self.gt_lanes, self.c_tp, self.c_fp, self.c_fn,
                         self.samples)

    def counters(self) -> list[float]:
        """Everything accumulated as one flat list (tp, fp, fn per threshold, then detected, gt_lanes, c_tp,
        c_fp, c_fn, samples): the counters of several sample sets add up to those of their union, and
        :func:`summarize_counters` turns any such sum into the metrics."""
        return [*map(float, self.tp), *map(float, self.fp), *map(float, self.fn), float(self.detected),
                float(self.gt_lanes), float(self.c_tp), float(self.c_fp), float(self.c_fn), float(self.samples)]


def assigned_point_distances(pred_cp: np.ndarray, gt_cp: np.ndarray):
    """STSU's assignment and point distances (steps 1–3 of the module docstring), in blocks of predictions
    (bounded memory). ``pred_cp`` (P, 3, 2), ``gt_cp`` (G, 3, 2), G ≥ 1, in normalised BEV. Yields
    (rows (a slice of the P), their assigned lanes (p,), each prediction point's squared distance to its
    lane's nearest point (p, 100), each lane point's squared distance to the prediction's nearest (p, 100))."""
    pred_pts, gt_pts = CURVE_BASIS @ pred_cp, CURVE_BASIS @ gt_cp  # (P, 100, 2), (G, 100, 2)
    # Assignment: mean squared distance between control points, many-to-one, no gate.
    assigned = np.empty(len(pred_cp), np.int64)  # (P,)
    for rows in row_blocks(len(pred_cp), len(gt_cp), scale=64):  # 48 bytes a pair
        cost = ((pred_cp[rows, None] - gt_cp[None]) ** 2).sum(-1).mean(-1)  # (p, G)
        assigned[rows] = np.argmin(cost, axis=1)
    for rows in row_blocks(len(pred_cp), 1):
        a, b = pred_pts[rows], gt_pts[assigned[rows]]  # (p, 100, 2) each
        # Squared distances of all point pairs through one batched matrix product.
        d2 = (a**2).sum(-1)[:, :, None] + (b**2).sum(-1)[:, None, :] - 2.0 * a @ b.transpose(0, 2, 1)
        np.maximum(d2, 0.0, out=d2)
        yield rows, assigned[rows], d2.min(axis=2), d2.min(axis=1)


def summarize_counters(counters) -> dict:
    """:meth:`STSUMetrics.counters` (or a sum of them) → the metrics of :func:`summarize`."""
    c = np.asarray(counters, dtype=np.float64)
    k = len(THRESHOLDS)
    if c.shape != (3 * k + 6,):
        raise ValueError(f"expected {3 * k + 6} counters, got shape {c.shape}")
    detected, gt_lanes, c_tp, c_fp, c_fn, samples = c[3 * k:]
    return summarize(c[:k], c[k:2 * k], c[2 * k:3 * k], detected, gt_lanes, c_tp, c_fp, c_fn, int(samples))
