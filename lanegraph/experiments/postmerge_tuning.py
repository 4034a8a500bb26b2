"""Choosing PostMerge's three thresholds on validation predictions of a single-frame model.

Every frame a sample uses is predicted once, alone (its own cam-ground BEV), by the one prediction
loop (:func:`~lanegraph.inference.predict.predict_dataset` with PostMerge); then each threshold
combination merges those graphs for every sample and is scored with STSU's metrics. The choice is
made by :func:`choose_thresholds`. Run on a validation split — never on test. ``lanegraph bench
postmerge`` prints the table and can write it as Markdown.
"""

from __future__ import annotations

import itertools
import sys

import torch

from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.graph.postmerge_settings import PostMergeThresholds
from lanegraph.metrics.score import score_graphs

DEFAULT_GRID = {"prob": (0.3, 0.5, 0.7), "direction": (0.8, 0.9, 0.95), "distance_m": (0.25, 0.5, 0.75, 1.5)}


@torch.no_grad()
def tune_postmerge(checkpoint: str, data: str = "synthetic:val", limit: int | None = 10, past: int = 1, future: int = 1,
                   spacing_s: float = 2.0, grid: dict | None = None, progress: bool = True) -> dict:
    """Score PostMerge on every combination of ``grid`` (keys prob, direction, distance_m); returns
    ``{"rows": [...], "best": {...}, "single_frame": metrics of the reference frame alone, ...}``."""
    from tqdm import tqdm

    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset, open_sequences
    from lanegraph.inference.predict import predict_dataset
    from lanegraph.models.checkpoint import load_model

    grid = grid or DEFAULT_GRID
    model, _, _ = load_model(checkpoint)
    ds = LaneGraphDataset(open_sequences(data, "val", limit), FrameSampling(past, future, spacing_s=spacing_s))
    # Each frame predicted alone once (predict_dataset shares a frame between the samples that use it);
    # every threshold combination then re-merges the same single-frame graphs.
    predictions = list(predict_dataset(model, ds, "postmerge", progress=progress,
                                       desc="postmerge: single-frame predictions"))
    truths = [p.sample.truth() for p in predictions]
    frames = [p.frames for p in predictions]

    def alone(f, sid: str) -> LaneGraph:
        g = f.graphs[f.ref_index]
        return LaneGraph(g.control_points, g.scores, g.edges, g.edge_scores, sample_id=sid)

    single = score_graphs(truths, [alone(f, t.sample_id) for f, t in zip(frames, truths)])
    rows = []
    combos = list(itertools.product(grid["prob"], grid["direction"], grid["distance_m"]))
    for prob, direction, dist in tqdm(combos, desc="postmerge: thresholds", disable=not progress, file=sys.stderr):
        thresholds = PostMergeThresholds(prob, direction, dist)
        m = score_graphs(truths, [f.merged(thresholds, t.sample_id) for f, t in zip(frames, truths)])
        rows.append({"prob": prob, "direction": direction, "distance_m": dist,
                     **{k: m[k] for k in ("M-F", "Detect", "C-F")}})
    best = choose_thresholds(rows)
    return {"rows": rows, "best": best, "single_frame": {k: single[k] for k in ("M-F", "Detect", "C-F")},
            "samples": len(predictions), "data": data, "limit": limit,
            "frames": {"past": past, "future": future, "spacing_s": spacing_s}, "checkpoint": str(checkpoint)}


def choose_thresholds(rows: list[dict], prob: float = 0.3) -> dict:
    """The chosen row: existence threshold ``prob`` (the metrics' own, so PostMerge decides the same
    lanes as the single-frame scores it is compared with), then the direction and distance with the
    best mean of M-F, Detect and C-F (ties: M-F).

    Why not M-F alone: raising the existence threshold raises M-F by dropping lanes (precision up,
    Detect and C-F down) without merging anything, and with it fixed M-F alone prefers merging
    nothing; the mean weighs what merging is for, connectivity, as much as geometry.
    """
    pool = [r for r in rows if abs(r["prob"] - prob) < 1e-9] or rows
    return max(pool, key=lambda r: (round((r["M-F"] + r["Detect"] + r["C-F"]) / 3, 6), r["M-F"]))


def tuning_markdown(result: dict, command: str) -> str:
    """The tuning table as a Markdown document."""
    lines = [
        "# PostMerge thresholds", "",
        f"Chosen on `{result['data']}` (first {result['limit']} sequences, {result['samples']} samples; "
        f"{result['frames']['past']} past + {result['frames']['future']} future frames, "
        f"{result['frames']['spacing_s']} s apart) with the single-frame predictions of `{result['checkpoint']}`.", "",
        f"Command: `{command}`", "",
        f"Reference frame alone: M-F {100 * result['single_frame']['M-F']:.2f} %, Detect "
        f"{100 * result['single_frame']['Detect']:.2f} %, C-F {100 * result['single_frame']['C-F']:.2f} %.", "",
        "| prob | direction (cos) | distance (m) | M-F % | Detect % | C-F % |", "|---|---|---|---|---|---|",
    ]
    best = result["best"]
    for r in sorted(result["rows"], key=lambda r: -r["M-F"]):
        mark = " **(chosen)**" if r is best or r == best else ""
        lines.append(f"| {r['prob']} | {r['direction']} | {r['distance_m']} | {100 * r['M-F']:.2f}{mark} | "
                     f"{100 * r['Detect']:.2f} | {100 * r['C-F']:.2f} |")
    return "\n".join(lines) + "\n"
