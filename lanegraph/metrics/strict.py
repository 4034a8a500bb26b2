"""A stricter variant of the lane-graph metrics, to read beside STSU's (never instead of them).

What differs from :mod:`lanegraph.metrics.stsu`:

- **One-to-one matching.** Kept predictions and ground-truth lanes are matched by the Hungarian
  algorithm on the symmetric mean nearest-point distance between their 100 samples (normalised
  BEV), and a pair only counts when that distance is at most ``gate`` (default 0.05 ≈ 2.5 m).
  STSU assigns every prediction to its nearest lane by control points, many-to-one, with no gate.
- **Every miss counts.** An unmatched prediction adds its 100 points to FP_t; an unmatched
  ground-truth lane adds its 100 points to FN_t (STSU adds nothing for a lane no prediction is
  assigned to, and counts a lane matched k times k times).
- **No credit for self-pairs.** Connectivity counts only pairs i ≠ j; a predicted edge is a TP only
  when both ends are matched and their lanes are connected in the ground truth.

Prefer it when duplicates, missed lanes or trivially "correct" self-edges would flatter a model:
STSU's numbers reward predicting many copies of easy lanes; these do not. Keys are those of
:class:`~lanegraph.metrics.stsu.STSUMetrics`; Detect here is matched lanes / ground-truth lanes.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.metrics.definitions import CURVE_BASIS, N_POINTS, THRESHOLDS, summarize


def _nearest(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-point distances a→b and b→a for point sets (..., 100, 2) paired along the leading axes."""
    d2 = (a**2).sum(-1)[..., :, None] + (b**2).sum(-1)[..., None, :] - 2.0 * a @ np.swapaxes(b, -1, -2)
    d = np.sqrt(np.maximum(d2, 0.0))
    return d.min(axis=-1), d.min(axis=-2)


class StrictMetrics:
    """Accumulate :meth:`update` over samples, then :meth:`compute`."""

    def __init__(self, exist_thresh: float = 0.3, assoc_thresh: float = 0.4, gate: float = 0.05,
                 grid: BEVGrid = TARGET_GRID) -> None:
        self.exist_thresh, self.assoc_thresh, self.gate, self.grid = exist_thresh, assoc_thresh, gate, grid
        self.tp = np.zeros(len(THRESHOLDS))
        self.fp = np.zeros(len(THRESHOLDS))
        self.fn = np.zeros(len(THRESHOLDS))
        self.matched = self.gt_lanes = self.samples = 0
        self.c_tp = self.c_fp = self.c_fn = 0

    def update(self, pred: LaneGraph, gt: LaneGraph) -> None:
        self.samples += 1
        kept = np.nonzero(pred.scores > self.exist_thresh)[0]
        n_p, n_g = len(kept), len(gt)
        self.gt_lanes += n_g
        pp = CURVE_BASIS @ self.grid.normalized_from_metric(pred.control_points[kept])  # (P, 100, 2)
        gp = CURVE_BASIS @ self.grid.normalized_from_metric(gt.control_points)  # (G, 100, 2)
        match = np.full(n_p, -1)
        if n_p and n_g:
            a2b, b2a = _nearest(pp[:, None], gp[None])  # (P, G, 100) each
            cost = (a2b.mean(-1) + b2a.mean(-1)) / 2
            rows, cols = linear_sum_assignment(cost)
            ok = cost[rows, cols] <= self.gate
            match[rows[ok]] = cols[ok]
            a2b, b2a = a2b[rows[ok], cols[ok]], b2a[rows[ok], cols[ok]]  # (M, 100)
            tp = (a2b[..., None] < THRESHOLDS).sum(axis=(0, 1))
            self.tp += tp
            self.fp += a2b.size - tp
            self.fn += (b2a[..., None] > THRESHOLDS).sum(axis=(0, 1))
        n_matched = int((match >= 0).sum())
        self.matched += n_matched
        self.fp += N_POINTS * (n_p - n_matched)
        self.fn += N_POINTS * (n_g - n_matched)
        # Connectivity, i ≠ j only.
        index = {int(k): pos for pos, k in enumerate(kept)}
        gt_edges = {(int(a), int(b)) for a, b in gt.edges if a != b}
        found = set()
        for (a, b), p in zip(pred.edges, pred.edge_scores):
            if a == b or p <= self.assoc_thresh or int(a) not in index or int(b) not in index:
                continue
            ga, gb = match[index[int(a)]], match[index[int(b)]]
            if ga >= 0 and gb >= 0 and (int(ga), int(gb)) in gt_edges:
                if (int(ga), int(gb)) not in found:
                    self.c_tp += 1
                    found.add((int(ga), int(gb)))
            else:
                self.c_fp += 1
        self.c_fn += len(gt_edges - found)

    def compute(self) -> dict:
        out = summarize(self.tp, self.fp, self.fn, self.matched, self.gt_lanes, self.c_tp, self.c_fp, self.c_fn,
                        self.samples)
        return {**out, "gate": self.gate}
