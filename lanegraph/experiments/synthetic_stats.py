"""Statistics of the synthetic benchmark: what the labels contain and how much of them a camera sees.

The visibility numbers are the argument for video: of the labelled area (the lanes' surface in
the target area), how much does the reference frame itself see unoccluded, and how much does
at least one frame within ±2 s see (past only, future only, both)? A cell counts as seen by a
frame when its ground point projects inside that frame's image, in front of the camera, and the
frame's object-id image shows ground there (no vehicle, building or tree in the way).
"""

from __future__ import annotations

import sys

import numpy as np

from lanegraph.geometry.rigid_transform import invert_rigid, transform_points
from lanegraph.graph.clipping import ConvexRegion
from lanegraph.graph.raster import rasterize_lane_areas
from lanegraph.sim.renderer import GROUND_ID


def _seen(seq, pos: int, world_pts: np.ndarray, ids_cache: dict) -> np.ndarray:
    if pos not in ids_cache:
        ids_cache[pos] = seq.render(pos, with_ids=True)[1]
    ids = ids_cache[pos]
    cam = transform_points(invert_rigid(seq.true_world_from_cam(pos)), world_pts)
    uvw = cam @ seq.camera.K.T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.round(uvw[:, :2] / uvw[:, 2:3])
    h, w = ids.shape
    ok = (cam[:, 2] > 0.5) & np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    seen = np.zeros(len(world_pts), bool)
    u, v = uv[ok, 0].astype(int), uv[ok, 1].astype(int)
    seen[ok] = ids[v, u] == GROUND_ID
    return seen


def sequence_stats(seq, keyframe_step: int = 4, window_s: float = 2.0, frame_step: int = 6) -> list[dict]:
    """Per sampled keyframe of a :class:`~lanegraph.sim.world.SyntheticSequence`: counts and seen cells."""
    grid = seq.config.grid
    centers = grid.cell_centers()
    region = ConvexRegion.from_grid(grid).intersect(ConvexRegion.field_of_view(seq.camera.horizontal_fov_rad / 2))
    rate = seq.config.rate_hz
    keys = [p for p, f in enumerate(seq.frames) if f.keyframe][::keyframe_step]
    ids_cache: dict = {}
    rows = []
    for pos in keys:
        graph = seq.label(pos)
        world_from_ground = seq.world_from_cam_ground(pos)
        # At a junction: a junction or roundabout centre lies in the labelled view.
        junctions = np.array(seq.network.junction_centers).reshape(-1, 2)
        if len(junctions):
            local = transform_points(invert_rigid(world_from_ground),
                                     np.concatenate([junctions, np.zeros((len(junctions), 1))], axis=1))[:, [0, 2]]
            at_junction = bool(region.contains(local).any())
        else:
            at_junction = False
        area = rasterize_lane_areas(graph, grid) > 0
        pts = centers[area]
        world = seq.ground_points_world(pos, pts)
        ref_seen = _seen(seq, pos, world, ids_cache) if len(pts) else np.zeros(0, bool)
        past = ref_seen.copy()
        future = ref_seen.copy()
        step = max(int(round(window_s * rate / frame_step)), 1)
        for k in range(1, step + 1):
            for sign, acc in ((-1, past), (1, future)):
                other = pos + sign * k * frame_step
                if 0 <= other < len(seq.frames) and len(pts):
                    acc |= _seen(seq, other, world, ids_cache)
        rows.append({
            "sample_id": graph.sample_id,
            "lanes": len(graph),
            "edges": int(np.sum(graph.edges[:, 0] != graph.edges[:, 1])) if len(graph.edges) else 0,
            "at_junction": at_junction,
            "area_cells": int(area.sum()),
            "seen_ref": int(ref_seen.sum()),
            "seen_past": int(past.sum()),
            "seen_future": int(future.sum()),
            "seen_any": int((past | future).sum()),
        })
        for p in [p for p in ids_cache if p < pos - step * frame_step]:
            del ids_cache[p]
    return rows


def benchmark_stats(split: str = "val", limit: int | None = None, keyframe_step: int = 4, progress: bool = True) -> dict:
    """Aggregate :func:`sequence_stats` over a split of the synthetic benchmark."""
    from tqdm import tqdm

    from lanegraph.data.synthetic_splits import benchmark_sequences

    rows, layouts, left_hand = [], {}, 0
    seqs = benchmark_sequences(split, limit)
    for lazy in tqdm(seqs, desc=f"stats synthetic:{split}", disable=not progress, file=sys.stderr):
        seq = lazy.built
        layouts[seq.layout] = layouts.get(seq.layout, 0) + 1
        left_hand += seq.left_hand
        rows.extend(sequence_stats(seq, keyframe_step))
    lanes = np.array([r["lanes"] for r in rows])
    edges = np.array([r["edges"] for r in rows])
    area = sum(r["area_cells"] for r in rows)
    return {
        "split": split,
        "sequences": len(seqs),
        "frames": len(rows),
        "layouts": layouts,
        "left_hand_sequences": int(left_hand),
        "lanes_per_frame": {"mean": float(lanes.mean()), "median": float(np.median(lanes)), "max": int(lanes.max())},
        "edges_per_frame": {"mean": float(edges.mean()), "median": float(np.median(edges)), "max": int(edges.max())},
        "frames_without_lanes": int((lanes == 0).sum()),
        "share_at_junction": float(np.mean([r["at_junction"] for r in rows])),
        "seen_by_reference": sum(r["seen_ref"] for r in rows) / area,
        "seen_within_past_2s": sum(r["seen_past"] for r in rows) / area,
        "seen_within_future_2s": sum(r["seen_future"] for r in rows) / area,
        "seen_within_2s": sum(r["seen_any"] for r in rows) / area,
    }


def stats_markdown(s: dict, command: str) -> str:
    pct = lambda x: f"{100 * x:.1f} %"  # noqa: E731
    layouts = ", ".join(f"{k} {v}" for k, v in sorted(s["layouts"].items()))
    return f"""# The synthetic benchmark: statistics of its `{s['split']}` split

Made by `{command}` ({s['sequences']} sequences, every 4th keyframe: {s['frames']} labelled frames).

| | |
|---|---|
| layouts | {layouts}; {s['left_hand_sequences']} with left-hand traffic |
| lanes per frame | mean {s['lanes_per_frame']['mean']:.1f}, median {s['lanes_per_frame']['median']:.0f}, max {s['lanes_per_frame']['max']} |
| edges per frame | mean {s['edges_per_frame']['mean']:.1f}, median {s['edges_per_frame']['median']:.0f}, max {s['edges_per_frame']['max']} |
| frames without any lane | {s['frames_without_lanes']} |
| frames at a junction or roundabout (its centre in the labelled view) | {pct(s['share_at_junction'])} |

## How much of the labelled area a camera sees

The labelled area is the lanes' surface (centerlines drawn 3.5 m wide) inside the target area. A cell
is *seen* by a frame when its ground point is inside that frame's image and no vehicle, building or
tree hides it (from the renderer's object-id image, with the frame's true camera).

| seen by | share of the labelled area |
|---|---|
| the reference frame alone | {pct(s['seen_by_reference'])} |
| the reference or a frame up to 2 s before | {pct(s['seen_within_past_2s'])} |
| the reference or a frame up to 2 s after | {pct(s['seen_within_future_2s'])} |
| some frame within ±2 s | {pct(s['seen_within_2s'])} |

{_conclusion(s)}
"""


def _conclusion(s: dict) -> str:
    gain_past = s["seen_within_past_2s"] - s["seen_by_reference"]
    gain_future = s["seen_within_future_2s"] - s["seen_by_reference"]
    if abs(gain_future - gain_past) < 0.01:
        who = "past and future frames about equally"
    else:
        who = "future frames more" if gain_future > gain_past else "past frames more"
    return (f"Frames within ±2 s see {100 * (s['seen_within_2s'] - s['seen_by_reference']):.1f} points more of the "
            f"labelled area than the reference frame alone (past frames add {100 * gain_past:.1f}, future frames "
            f"{100 * gain_future:.1f}; {who}): what one frame misses behind traffic, at the edges of its view or "
            "too far away, others see. This is the room video leaves for a model that aggregates frames.")
