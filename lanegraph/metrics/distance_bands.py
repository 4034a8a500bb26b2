"""M-F and C-F (edges) by distance ahead: how the scores fall off with z (docs/metrics.md, "By distance").

Bands of z (metres ahead, cam-ground frame): :data:`BANDS_M`, each [lo, hi) and the last [lo, hi].
Per band:

- **M-F**: STSU's definition (:mod:`lanegraph.metrics.stsu`: the same kept lanes, many-to-one
  assignment by control-point MSE, 100 samples a curve, thresholds and epsilons), each counter
  counting only the points in the band: TP_t and FP_t over the predicted points whose z is in it,
  FN_t over the ground-truth points in it (a lane assigned k predictions counting k times, as there);
  a sample with no kept prediction adds its ground-truth points in the band to every FN_t, one without
  ground-truth lanes its kept predictions' points in the band to every FP_t. A point in no band counts
  nowhere, so over lanes within z ∈ [0, 50] m the bands' counters add up to STSU's.
- **C-F (edges)**, **edge precision** and **edge recall**: C-F (edges)'s counts
  (:meth:`~lanegraph.metrics.edges.EdgeMetrics.match`), each placed in a band. A super-edge (s, t) lies
  at its junction: the end point (last control point) of g for the ground-truth edge g → h with
  S(g) = s, S(h) = t of the smallest (g, h) (by lane index); its TP or FN counts there. A predicted edge
  (i, j) lies at the midpoint of i's end point and j's start point; an FP counts there.
"""

from __future__ import annotations

import numpy as np

from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.metrics.definitions import CURVE_BASIS, THRESHOLDS, check_lane_count, summarize
from lanegraph.metrics.edges import EdgeMatch, EdgeMetrics, summarize_edge_counters
from lanegraph.metrics.stsu import assigned_point_distances

# Distance ahead (z, metres), [lo, hi) each, the last [lo, hi]: near, middle and far third of the target area.
BANDS_M = ((0.0, 15.0), (15.0, 30.0), (30.0, 50.0))


def band_label(band: tuple[float, float]) -> str:
    """(0.0, 15.0) → "0-15 m": the key of a band's numbers."""
    return f"{band[0]:g}-{band[1]:g} m"


def band_of(z: np.ndarray, bands: tuple[tuple[float, float], ...] = BANDS_M) -> np.ndarray:
    """The band of each distance ahead z (...) in metres, −1 where it is in none (same shape, int)."""
    z = np.asarray(z, dtype=np.float64)
    out = np.full(z.shape, -1)
    for k, (lo, hi) in enumerate(bands):
        last = k == len(bands) - 1
        out[(z >= lo) & ((z < hi) | (last & (z == hi)))] = k
    return out


class DistanceBandMetrics:
    """Accumulate :meth:`update` over samples, then :meth:`compute` (or sum :meth:`counters`)."""

    def __init__(self, exist_thresh: float = 0.3, assoc_thresh: float = 0.4, gate: float = 0.05,
                 joint_angle_deg: float = 30.0, grid: BEVGrid = TARGET_GRID,
                 bands: tuple[tuple[float, float], ...] = BANDS_M) -> None:
        self.exist_thresh, self.assoc_thresh, self.grid, self.bands = exist_thresh, assoc_thresh, grid, bands
        self.rules = EdgeMetrics(exist_thresh, assoc_thresh, gate, joint_angle_deg, grid)
        k = len(THRESHOLDS)
        self.tp, self.fp, self.fn = np.zeros((len(bands), k)), np.zeros((len(bands), k)), np.zeros((len(bands), k))
        self.edges = np.zeros((len(bands), 3))  # edge tp, fp, fn per band
        self.samples = 0

    def update(self, pred: LaneGraph, gt: LaneGraph, distances: tuple[np.ndarray, np.ndarray] | None = None,
               match: EdgeMatch | None = None) -> None:
        """Add one sample: graphs in the same cam-ground frame (metres). ``distances`` and ``match`` as
        :meth:`EdgeMetrics.update` takes them (for the edge counts; the point counts need neither)."""
        check_lane_count(len(pred), pred.sample_id, "predictions")
        check_lane_count(len(gt), gt.sample_id, "ground truth")
        self.samples += 1
        self._points(pred, gt)
        self._edges(pred, gt, self.rules.match(pred, gt, distances) if match is None else match)

    def _count(self, bands: np.ndarray, index: np.ndarray | None = None) -> np.ndarray:
        """Points (n,) by band (−1: counted nowhere) → (bands, thresholds) counts: [b, t] = the points of band
        b whose ``index`` (n,) (a position among the thresholds, 0..len(THRESHOLDS)) is ≤ t; every point of
        the band at every threshold where ``index`` is None. One histogram, no (points × thresholds) array."""
        k = len(THRESHOLDS)
        idx = np.zeros(len(bands), np.int64) if index is None else index
        inside = bands >= 0
        hist = np.bincount(bands[inside] * (k + 1) + idx[inside], minlength=len(self.bands) * (k + 1))
        return np.cumsum(hist.reshape(len(self.bands), k + 1), axis=1)[:, :-1]

    def _points(self, pred: LaneGraph, gt: LaneGraph) -> None:
        """M-F's counters by band: STSU's (:meth:`~lanegraph.metrics.stsu.STSUMetrics.update`), the same
        arithmetic, each point counted in the band of its z."""
        kept = np.nonzero(pred.scores > self.exist_thresh)[0]
        gt_band = band_of(gt.control_points[..., 1] @ CURVE_BASIS.T, self.bands)  # (G, 100)
        if not len(kept):
            self.fn += self._count(gt_band.ravel())
            return
        pred_band = band_of(pred.control_points[kept, :, 1] @ CURVE_BASIS.T, self.bands)  # (P, 100)
        if not len(gt):
            self.fp += self._count(pred_band.ravel())
            return
        pred_cp = self.grid.normalized_from_metric(pred.control_points[kept])  # (P, 3, 2)
        gt_cp = self.grid.normalized_from_metric(gt.control_points)  # (G, 3, 2)
        t2 = THRESHOLDS**2
        for rows, lanes, pred_to_gt, gt_to_pred in assigned_point_distances(pred_cp, gt_cp):
            # [b, t]: points of band b closer than threshold t (TP), and of the lane's, at most t away.
            below = self._count(pred_band[rows].ravel(), np.searchsorted(t2, pred_to_gt.ravel(), side="right"))
            at_most = self._count(gt_band[lanes].ravel(), np.searchsorted(t2, gt_to_pred.ravel(), side="left"))
            self.tp += below
            self.fp += self._count(pred_band[rows].ravel()) - below
            self.fn += self._count(gt_band[lanes].ravel()) - at_most

    def _edges(self, pred: LaneGraph, gt: LaneGraph, match: EdgeMatch) -> None:
        """C-F (edges)'s counts by band: TP and FN at the super-edge's junction, FP at the predicted edge."""
        code, inside, found, _ = match.classified
        use = match.pair_scores > self.assoc_thresh
        # The junction of each super-edge: g's end point for its smallest ground-truth edge g → h.
        e = gt.edges[gt.edges[:, 0] != gt.edges[:, 1]]
        e = e[np.lexsort((e[:, 1], e[:, 0]))]
        of = match.lane_super
        apart = of[e[:, 0]] != of[e[:, 1]]
        codes, first = np.unique(of[e[apart, 0]] * match.n_super + of[e[apart, 1]], return_index=True)
        junction = band_of(gt.control_points[e[apart, 0][first], 2, 1], self.bands)  # (K,), codes == super_edges
        hit = np.isin(codes, code[use & found])
        n = len(self.bands)
        self.edges[:, 0] += np.bincount(junction[hit & (junction >= 0)], minlength=n)
        self.edges[:, 2] += np.bincount(junction[~hit & (junction >= 0)], minlength=n)
        fp = use & ~found & ~inside
        i, j = match.kept[match.pairs[fp, 0]], match.kept[match.pairs[fp, 1]]
        at = band_of((pred.control_points[i, 2, 1] + pred.control_points[j, 0, 1]) / 2, self.bands)
        self.edges[:, 1] += np.bincount(at[at >= 0], minlength=n)

    def counters(self) -> list[float]:
        """Per band tp, fp, fn per threshold, then edge tp, fp, fn; then samples: the counters of several
        sample sets add up to those of their union, and :func:`summarize_band_counters` turns any such sum
        into the metrics."""
        per_band = np.concatenate([self.tp, self.fp, self.fn, self.edges], axis=1)
        return [*map(float, per_band.ravel()), float(self.samples)]

    def compute(self) -> dict:
        return summarize_band_counters(self.counters(), self.bands)


def summarize_band_counters(counters, bands: tuple[tuple[float, float], ...] = BANDS_M) -> dict:
    """:meth:`DistanceBandMetrics.counters` (or a sum of them) → {band label: {"M-F", "mean_precision",
    "mean_recall" (STSU's formulas), "C-F (edges)", "edge precision", "edge recall" (C-F (edges)'s),
    "edge_tp", "edge_fp", "edge_fn"}}, nearest band first."""
    c = np.asarray(counters, dtype=np.float64)
    k = len(THRESHOLDS)
    width = 3 * k + 3
    if c.shape != (len(bands) * width + 1,):
        raise ValueError(f"expected {len(bands) * width + 1} counters, got shape {c.shape}")
    samples = int(c[-1])
    out = {}
    for band, row in zip(bands, c[:-1].reshape(len(bands), width)):
        m = summarize(row[:k], row[k:2 * k], row[2 * k:3 * k], 0, 0, 0, 0, 0, samples)
        e = summarize_edge_counters([*row[3 * k:], samples])
        out[band_label(band)] = {"M-F": m["M-F"], "mean_precision": m["mean_precision"],
                                 "mean_recall": m["mean_recall"], "C-F (edges)": e["C-F"], "edge precision": e["C-P"],
                                 "edge recall": e["C-R"], "edge_tp": e["tp"], "edge_fp": e["fp"], "edge_fn": e["fn"]}
    return out
