"""Choosing PostMerge's three thresholds on validation predictions of a single-frame model.

Every frame a sample uses is predicted once, alone (its own cam-ground BEV), and cached; then each
threshold combination merges the cached graphs of every sample and is scored with STSU's metrics.
The choice is made by :func:`choose_thresholds`. Run on a validation split — never on test. ``lanegraph bench postmerge`` prints the table and can write it as Markdown.
"""

from __future__ import annotations

import itertools
import sys

import numpy as np
import torch

from lanegraph.geometry.bev_warp import cam_from_reference_ground
from lanegraph.geometry.cam_ground import cam_from_cam_ground
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.graph.postmerge import postmerge
from lanegraph.metrics.score import score_graphs

DEFAULT_GRID = {"prob": (0.3, 0.5, 0.7), "direction": (0.8, 0.9, 0.95), "distance_m": (0.25, 0.5, 0.75, 1.5)}


@torch.no_grad()
def tune_postmerge(checkpoint: str, data: str = "synthetic:val", limit: int | None = 10, past: int = 1, future: int = 1,
                   spacing_s: float = 2.0, grid: dict | None = None, progress: bool = True) -> dict:
    """Score PostMerge on every combination of ``grid`` (keys prob, direction, distance_m); returns
    ``{"rows": [...], "best": {...}, "single_frame": metrics of the reference frame alone, ...}``."""
    from tqdm import tqdm

    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset, open_sequences
    from lanegraph.models.decoding import outputs_to_lane_graphs
    from lanegraph.training.checkpoint import load_model

    grid = grid or DEFAULT_GRID
    model, _, _ = load_model(checkpoint)
    model.eval()
    seqs = open_sequences(data, "val", limit)
    ds = LaneGraphDataset(seqs, FrameSampling(past, future, spacing_s=spacing_s))
    cache: dict[tuple[int, int], LaneGraph] = {}
    samples = []  # (frame graphs, transforms into the reference, reference index, ground truth)
    for i in tqdm(range(len(ds)), desc="postmerge: single-frame predictions", disable=not progress, file=sys.stderr):
        si, ref_pos = ds.index[i]
        seq = seqs[si]
        positions, ref, _ = ds.frame_positions(i)
        cam = seq.camera
        own = cam_from_cam_ground(cam)
        K = torch.from_numpy(cam.K).float()[None, None]
        pose = torch.from_numpy(own).float()[None, None]
        graphs = []
        for p in positions:
            if (si, p) not in cache:
                image = torch.from_numpy(np.ascontiguousarray(seq.image(p).transpose(2, 0, 1)))[None, None]
                cache[(si, p)] = outputs_to_lane_graphs(model(image, K, pose))[0]
            graphs.append(cache[(si, p)])
        poses = np.stack([seq.frames[p].world_from_ego for p in positions])
        cam_from_ref = cam_from_reference_ground(cam.ego_from_cam, poses, seq.frames[ref_pos].world_from_ego)
        rel = [np.linalg.inv(c) @ own for c in cam_from_ref]  # frame's cam-ground → reference cam-ground
        label = seq.label(ref_pos)
        samples.append((graphs, rel, ref, LaneGraph(label.control_points, edges=np.argwhere(label.adjacency(0.5)),
                                                   sample_id=label.sample_id)))
    truths = [s[3] for s in samples]

    def named(g: LaneGraph, sid: str) -> LaneGraph:
        g.sample_id = sid
        return g

    single = score_graphs(truths, [named(LaneGraph(s[0][s[2]].control_points, s[0][s[2]].scores, s[0][s[2]].edges,
                                                   s[0][s[2]].edge_scores), s[3].sample_id) for s in samples])
    rows = []
    combos = list(itertools.product(grid["prob"], grid["direction"], grid["distance_m"]))
    for prob, direction, dist in tqdm(combos, desc="postmerge: thresholds", disable=not progress, file=sys.stderr):
        merged = [named(postmerge(g, r, ref, prob, direction, dist), t.sample_id) for g, r, ref, t in samples]
        m = score_graphs(truths, merged)
        rows.append({"prob": prob, "direction": direction, "distance_m": dist,
                     **{k: m[k] for k in ("M-F", "Detect", "C-F")}})
    best = choose_thresholds(rows)
    return {"rows": rows, "best": best, "single_frame": {k: single[k] for k in ("M-F", "Detect", "C-F")},
            "samples": len(samples), "data": data, "limit": limit,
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
