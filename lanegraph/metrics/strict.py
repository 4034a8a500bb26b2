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
from lanegraph.metrics.definitions import (
    N_POINTS,
    THRESHOLDS,
    check_lane_count,
    check_shared_distances,
    curve_samples,
    kept_pair_distances,
    nearest_distances,
    pair_blocks,
    summarize,
)


def _codes(pairs: np.ndarray, n: int) -> np.ndarray:
    """Index pairs (E, 2) of n lanes → one integer each, i · n + j."""
    return pairs[:, 0].astype(np.int64) * n + pairs[:, 1]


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

    def update(self, pred: LaneGraph, gt: LaneGraph,
               distances: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Add one sample; a graph above :data:`~lanegraph.metrics.definitions.MAX_LANES_PER_SAMPLE` lanes is
        refused. ``distances``: this sample's
        :func:`~lanegraph.metrics.definitions.kept_pair_distances` where the caller formed them already (else formed here)."""
        check_lane_count(len(pred), pred.sample_id, "predictions")
        check_lane_count(len(gt), gt.sample_id, "ground truth")
        self.samples += 1
        kept = np.nonzero(pred.scores > self.exist_thresh)[0]
        n_p, n_g = len(kept), len(gt)
        self.gt_lanes += n_g
        match = np.full(n_p, -1)
        if n_p and n_g:
            if distances is None:
                distances = kept_pair_distances(pred, gt, self.exist_thresh, self.grid)
            if distances is not None:  # every pair's distances at once
                check_shared_distances(distances, n_p, n_g)
                cost = (distances[0].mean(-1) + distances[1].mean(-1)) / 2
            else:  # too many pairs to hold: the (P, G) cost in blocks of pairs, so that memory stays bounded
                pp, gp = curve_samples(pred.control_points[kept], self.grid), curve_samples(gt.control_points, self.grid)
                cost = np.empty((n_p, n_g))
                for rows, cols in pair_blocks(n_p, n_g):
                    a2b, b2a = nearest_distances(pp[rows, None], gp[None, cols])  # (p, g, 100) each
                    cost[rows, cols] = (a2b.mean(-1) + b2a.mean(-1)) / 2
            rows, cols = linear_sum_assignment(cost)
            ok = cost[rows, cols] <= self.gate
            match[rows[ok]] = cols[ok]
            if distances is not None:
                a2b, b2a = distances[0][rows[ok], cols[ok]], distances[1][rows[ok], cols[ok]]  # (M, 100)
            else:  # the matched pairs' distances again, pair by pair
                pairs = [nearest_distances(pp[i:i + 1, None], gp[None, j:j + 1]) for i, j in zip(rows[ok], cols[ok])]
                a2b = np.array([x[0, 0] for x, _ in pairs]).reshape(-1, N_POINTS)
                b2a = np.array([y[0, 0] for _, y in pairs]).reshape(-1, N_POINTS)
            tp = (a2b[..., None] < THRESHOLDS).sum(axis=(0, 1))
            self.tp += tp
            self.fp += a2b.size - tp
            self.fn += (b2a[..., None] > THRESHOLDS).sum(axis=(0, 1))
        n_matched = int((match >= 0).sum())
        self.matched += n_matched
        self.fp += N_POINTS * (n_p - n_matched)
        self.fn += N_POINTS * (n_g - n_matched)
        # Connectivity, i ≠ j only; over arrays of the edges (E may be P²), each pair coded as one integer.
        gt_codes = np.unique(_codes(gt.edges[gt.edges[:, 0] != gt.edges[:, 1]], n_g))
        is_kept = np.zeros(len(pred), bool)
        is_kept[kept] = True
        match_of = np.full(len(pred), -1)  # every kept predicted lane's matched ground-truth lane, or −1
        match_of[kept] = match
        a, b = pred.edges[:, 0], pred.edges[:, 1]
        e = pred.edges[(a != b) & (pred.edge_scores > self.assoc_thresh) & is_kept[a] & is_kept[b]]
        ga, gb = match_of[e[:, 0]], match_of[e[:, 1]]
        both = (ga >= 0) & (gb >= 0)
        code = _codes(np.stack([ga, gb], axis=1), n_g)
        hit = both & np.isin(code, gt_codes)
        found = np.unique(code[hit])  # a ground-truth edge found twice counts once ...
        self.c_tp += len(found)
        self.c_fp += int((~hit).sum())  # ... but every predicted edge that is not one is an FP
        self.c_fn += len(gt_codes) - len(found)

    def compute(self) -> dict:
        out = summarize(self.tp, self.fp, self.fn, self.matched, self.gt_lanes, self.c_tp, self.c_fp, self.c_fn,
                        self.samples)
        return {**out, "gate": self.gate}
