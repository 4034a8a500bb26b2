"""What PostMerge's merging does to the lanes it extends: the measurement behind its M-F.

PostMerge (:mod:`lanegraph.graph.postmerge`) keeps the reference frame's lanes and extends some of them
with a piece another frame predicted. :func:`extension_effects` predicts evenly spaced frames of every
sequence with a single-frame model, merges each window, and compares every extended lane with itself as the
reference frame alone predicted it, under STSU's rules (:mod:`lanegraph.metrics.stsu`: assigned to the
ground-truth lane nearest by control points; a point counts at each threshold it is within): its precision and
recall, whether its assigned lane changed, and how many of its points lie outside the reference camera's view
region, where the ground truth — clipped to that region — has no lane. Lanes PostMerge leaves alone are the
single-frame model's own, so the extended ones carry the whole difference.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from lanegraph.geometry.bev_grid import TARGET_GRID
from lanegraph.metrics.definitions import CURVE_BASIS, THRESHOLDS

# The window PostMerge(3) merges: one past and one future frame around the reference.
PAST, FUTURE = 1, 1


@dataclass
class ExtensionTally:
    """Sums over the kept lanes of the predicted frames (existence above the metrics' 0.3).

    ``lanes`` kept lanes, ``extended`` those PostMerge extended; over the extended ones, ``precision_*`` and
    ``recall_*`` the sums of each lane's STSU precision and recall (mean over the thresholds) as the reference
    frame alone predicted it (``before``) and merged (``after``), ``reassigned`` how many are assigned to another
    ground-truth lane once merged, ``points_outside_*`` how many of their 100 sampled points lie outside the view
    region, ``length_*_m`` their summed length; ``samples`` the frames counted (those with ground truth)."""

    samples: int = 0
    lanes: int = 0
    extended: int = 0
    precision_before: float = 0.0
    precision_after: float = 0.0
    recall_before: float = 0.0
    recall_after: float = 0.0
    reassigned: int = 0
    points_outside_before: int = 0
    points_outside_after: int = 0
    length_before_m: float = 0.0
    length_after_m: float = 0.0


def lane_precision_recall(control_points: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each predicted lane (L, 3, 2) against the ground truth (G ≥ 1, 3, 2), both metres in the cam-ground
    BEV, as STSU's M-F counts it with that lane alone: (precision (L,), recall (L,), assigned lane (L,)).
    Per threshold t, TP counts the lane's points within t of its assigned lane's points, FP the others and FN
    the assigned lane's points farther than t from the lane's; precision TP/(TP + FP) and recall TP/(TP + FN),
    each averaged over the thresholds."""
    pred = TARGET_GRID.normalized_from_metric(control_points)
    gt = TARGET_GRID.normalized_from_metric(truth)
    assigned = ((pred[:, None] - gt[None]) ** 2).sum(-1).mean(-1).argmin(axis=1)
    a, b = CURVE_BASIS @ pred, CURVE_BASIS @ gt[assigned]  # (L, 100, 2) each
    d = np.sqrt(((a[:, :, None] - b[:, None]) ** 2).sum(-1))  # (L, 100, 100)
    tp = (d.min(axis=2)[..., None] < THRESHOLDS).sum(axis=1).astype(np.float64)  # (L, thresholds)
    fn = (d.min(axis=1)[..., None] > THRESHOLDS).sum(axis=1)
    precision = (tp / a.shape[1]).mean(axis=1)
    recall = np.divide(tp, tp + fn, out=np.zeros_like(tp), where=tp + fn > 0).mean(axis=1)
    return precision, recall, assigned


def _length_m(control_points: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(CURVE_BASIS @ control_points, axis=1), axis=-1).sum(axis=1)


def tally_extensions(before: np.ndarray, after: np.ndarray, truth: np.ndarray, region) -> ExtensionTally:
    """One frame: the kept lanes as the reference frame predicted them (L, 3, 2) and as PostMerge left them
    (L, 3, 2, the same order), the ground truth (G, 3, 2) and the reference's view region
    (:class:`~lanegraph.graph.clipping.ConvexRegion`) → its :class:`ExtensionTally` (an empty one without
    ground truth)."""
    if not len(truth):
        return ExtensionTally()
    t = ExtensionTally(samples=1, lanes=len(before))
    ext = np.abs(before - after).max(axis=(1, 2), initial=0.0) > 1e-6
    t.extended = int(ext.sum())
    if not t.extended:
        return t
    pb, rb, ab = lane_precision_recall(before[ext], truth)
    pa, ra, aa = lane_precision_recall(after[ext], truth)
    t.precision_before, t.precision_after = float(pb.sum()), float(pa.sum())
    t.recall_before, t.recall_after = float(rb.sum()), float(ra.sum())
    t.reassigned = int((ab != aa).sum())
    t.points_outside_before = int((~region.contains(CURVE_BASIS @ before[ext])).sum())
    t.points_outside_after = int((~region.contains(CURVE_BASIS @ after[ext])).sum())
    t.length_before_m, t.length_after_m = float(_length_m(before[ext]).sum()), float(_length_m(after[ext]).sum())
    return t


def _add(a: ExtensionTally, b: ExtensionTally) -> ExtensionTally:
    return ExtensionTally(**{k: v + getattr(b, k) for k, v in asdict(a).items()})


def extension_effects(checkpoint: str, seqs: list, spacing_s: float, frames_per_sequence: int,
                      progress: bool = False) -> dict:
    """PostMerge(3) of the single-frame model ``checkpoint`` on ``frames_per_sequence`` evenly spaced labelled
    frames of each of ``seqs``: the summed :class:`ExtensionTally` fields, with ``eval_s`` (seconds taken)."""
    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
    from lanegraph.geometry.camera import Camera
    from lanegraph.graph.clipping import view_region
    from lanegraph.graph.postmerge_settings import PostMergeThresholds
    from lanegraph.inference.predict import predict_dataset
    from lanegraph.metrics.stsu import STSUMetrics
    from lanegraph.models.checkpoint import load_model

    t0 = time.time()
    model, _, _ = load_model(checkpoint)
    ds = LaneGraphDataset(seqs, FrameSampling(PAST, FUTURE, spacing_s=spacing_s), frames_per_sequence=frames_per_sequence)
    keep_above, merge_keeps = STSUMetrics().exist_thresh, PostMergeThresholds().prob
    total = ExtensionTally()
    for pred in predict_dataset(model, ds, "postmerge", progress=progress, desc="postmerge extensions"):
        s, frames = pred.sample, pred.frames
        alone = frames.graphs[frames.ref_index]
        # PostMerge keeps the reference's lanes in order (those at or above its own threshold); the metrics keep
        # those above theirs, the same subset of both.
        alone = alone.subgraph(alone.scores >= merge_keeps)
        keep = pred.graph.scores > keep_above
        camera = Camera(s.K[s.ref].double().numpy(), s.images.shape[-1], s.images.shape[-2], s.ego_from_cam.double().numpy())
        total = _add(total, tally_extensions(alone.control_points[keep], pred.graph.control_points[keep],
                                             s.truth().control_points, view_region(camera)))
    return asdict(total) | {"eval_s": round(time.time() - t0, 1)}
