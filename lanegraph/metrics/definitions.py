"""What both metric variants share: the distance thresholds, how a curve is sampled, and the formulas
from accumulated counters to M-F, Detect and C-F (docs/design.md, "Metrics").

Coordinates are STSU's normalised BEV of the target grid
(:meth:`~lanegraph.geometry.bev_grid.BEVGrid.normalized_from_metric`).
"""

from __future__ import annotations

import numpy as np

from lanegraph.geometry.bezier import bernstein_basis

THRESHOLDS = np.linspace(0.01, 0.10, 10)  # normalised-BEV distances at which points count as matched
N_POINTS = 100  # samples per curve, t = k / 99
CURVE_BASIS = bernstein_basis(3, np.linspace(0.0, 1.0, N_POINTS))  # (100, 3): control points (3, 2) → points (100, 2)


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
