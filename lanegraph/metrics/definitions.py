"""What both metric variants share: the distance thresholds, how a curve is sampled, and the formulas
from accumulated counters to M-F, Detect and C-F (docs/design.md, "Metrics").

Coordinates are STSU's normalised BEV of the target grid
(:meth:`~lanegraph.geometry.bev_grid.BEVGrid.normalized_from_metric`).
"""

from __future__ import annotations

import numpy as np

from typing import TYPE_CHECKING

from lanegraph.errors import InputError
from lanegraph.geometry.bezier import bernstein_basis

if TYPE_CHECKING:
    from lanegraph.geometry.bev_grid import BEVGrid
    from lanegraph.graph.lane_graph import LaneGraph

THRESHOLDS = np.linspace(0.01, 0.10, 10)  # normalised-BEV distances at which points count as matched
N_POINTS = 100  # samples per curve, t = k / 99
CURVE_BASIS = bernstein_basis(3, np.linspace(0.0, 1.0, N_POINTS))  # (100, 3): control points (3, 2) → points (100, 2)
# Lanes per sample (predicted or ground truth) the metrics score; a real lane graph has tens. Matching is
# quadratic in the lanes (every prediction is compared with every lane), so a sample above the limit is
# refused rather than scored (docs/metrics.md, "Limits").
MAX_LANES_PER_SAMPLE = 500
# At most this many (prediction, lane) pairs have their 100 × 100 point distances formed at once (20 MB of
# float64, a few times that with the temporaries), so memory stays bounded whatever the lanes; blocks give
# the numbers one block would, pair by pair (and blocks that fit the caches are faster than one large one).
PAIRS_PER_BLOCK = 256
# Up to SHARED_BLOCKS × PAIRS_PER_BLOCK pairs, a sample's distances are formed once and shared by the metrics
# that need them (:func:`kept_pair_distances`): 1.6 kB a pair, 26 MB at the limit; above it each metric goes
# block by block.
SHARED_BLOCKS = 64


def check_lane_count(n_lanes: int, sample_id: str, source: str) -> None:
    """Refuse a sample of more than MAX_LANES_PER_SAMPLE lanes: one InputError naming ``source`` and the sample."""
    if n_lanes > MAX_LANES_PER_SAMPLE:
        raise InputError(f"{source}: sample {sample_id!r} has {n_lanes} lanes, above the limit of "
                         f"{MAX_LANES_PER_SAMPLE} lanes per sample that the metrics score (docs/metrics.md)")


def row_blocks(n_rows: int, per_row: int, scale: int = 1) -> list[slice]:
    """Consecutive slices of ``n_rows`` rows of ``per_row`` pairs each, at most ``scale`` × PAIRS_PER_BLOCK
    pairs a slice (at least one row; ``scale`` for what costs less memory a pair than 100 × 100 distances)."""
    step = max(1, scale * PAIRS_PER_BLOCK // max(per_row, 1))
    return [slice(i, min(i + step, n_rows)) for i in range(0, n_rows, step)]


def pair_blocks(n_a: int, n_b: int) -> list[tuple[slice, slice]]:
    """Blocks (rows of a, rows of b) that cover the n_a × n_b pairs once, each of at most PAIRS_PER_BLOCK
    pairs: all of b at once where that fits."""
    cols = row_blocks(n_b, 1)
    width = cols[0].stop - cols[0].start if cols else 1
    return [(rows, c) for rows in row_blocks(n_a, width) for c in cols]


def summarize(tp: np.ndarray, fp: np.ndarray, fn: np.ndarray, detected: int, gt_lanes: int, c_tp: int, c_fp: int,
              c_fn: int, samples: int) -> dict:
    """Counters → M-F, Detect, C-F and their parts (the formulas of docs/design.md §6.3, shared by both variants)."""
    p = tp / (tp + fp + 1e-4)
    r = tp / (tp + fn + 1e-4)
    mp, mr = float(p.mean()), float(r.mean())
    cp = c_tp / (c_tp + c_fp + 1e-4)
    cr = c_tp / (c_tp + c_fn + 1e-4)
    return {
        "M-F": 2 * mp * mr / (mp + mr + 0.001),
        "Detect": detected / (gt_lanes + 0.001),
        "C-F": 2 * cp * cr / (cp + cr + 0.001),
        "mean_precision": mp,
        "mean_recall": mr,
        "C-P": cp,
        "C-R": cr,
        "thresholds": THRESHOLDS.tolist(),
        "precision_at": p.tolist(),
        "recall_at": r.tolist(),
        "samples": samples,
        "gt_lanes": gt_lanes,
    }


def nearest_distances(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-point distances a→b (..., n) and b→a (..., m) for point sets a (..., n, 2) and b (..., m, 2)
    paired along their leading axes (broadcast)."""
    d2 = (a**2).sum(-1)[..., :, None] + (b**2).sum(-1)[..., None, :] - 2.0 * a @ np.swapaxes(b, -1, -2)
    np.maximum(d2, 0.0, out=d2)  # (..., n, m)
    # The root of the nearest squared distance, not the nearest of all roots: the same numbers (sqrt is
    # monotonic, correctly rounded), at n + m roots a pair instead of n × m.
    return np.sqrt(d2.min(axis=-1)), np.sqrt(d2.min(axis=-2))


def curve_samples(control_points: np.ndarray, grid: "BEVGrid") -> np.ndarray:
    """Quadratic Beziers (N, 3, 2) in metres (cam-ground) → their N_POINTS samples (N, 100, 2) in the
    normalised BEV of ``grid``."""
    return CURVE_BASIS @ grid.normalized_from_metric(control_points)


def pair_distances(pp: np.ndarray, gp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every pair of curves' nearest-point distances: pp (P, 100, 2) and gp (G, 100, 2) → a→b and b→a,
    (P, G, 100) each, formed PAIRS_PER_BLOCK pairs at a time (each pair's numbers do not depend on the block)."""
    a2b, b2a = np.empty((len(pp), len(gp), N_POINTS)), np.empty((len(pp), len(gp), N_POINTS))
    for r, c in pair_blocks(len(pp), len(gp)):
        a2b[r, c], b2a[r, c] = nearest_distances(pp[r, None], gp[None, c])
    return a2b, b2a


def kept_pair_distances(pred: "LaneGraph", gt: "LaneGraph", exist_thresh: float,
                        grid: "BEVGrid") -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`pair_distances` of one sample's kept predictions (score > ``exist_thresh``) and its
    ground-truth lanes, to hand to :meth:`StrictMetrics.update` and :meth:`EdgeMetrics.update` alike (they
    would form the same numbers each); None where there is no pair or more than SHARED_BLOCKS ×
    PAIRS_PER_BLOCK."""
    kept = np.nonzero(pred.scores > exist_thresh)[0]
    if not (len(kept) and len(gt)) or len(kept) * len(gt) > SHARED_BLOCKS * PAIRS_PER_BLOCK:
        return None
    return pair_distances(curve_samples(pred.control_points[kept], grid), curve_samples(gt.control_points, grid))


def check_shared_distances(distances, n_kept: int, n_gt: int) -> None:
    """Refuse distances handed to a metric that are not those of its kept predictions × ground-truth lanes."""
    shape = (n_kept, n_gt, N_POINTS)
    if distances[0].shape != shape or distances[1].shape != shape:
        raise ValueError(f"shared distances of shape {distances[0].shape}, {distances[1].shape}: expected {shape} "
                         "(kept predictions × ground-truth lanes × samples)")
