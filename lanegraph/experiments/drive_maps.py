"""``lanegraph bench map``: drive-level maps of a benchmark split — the fused map against the raw union of
per-frame graphs, both scored against the true map within the area the camera saw — and what fusing costs
beside predicting.

For each sequence the model predicts every ``every``-th frame (the loop ``lanegraph map`` runs); how
steady those graphs are from one predicted frame to the next is measured
(:func:`~lanegraph.metrics.stability.sequence_stability`, pooled over the split); the same graphs are fused
(:func:`~lanegraph.graph.lane_map.fuse_drive`) and simply united
(:func:`~lanegraph.graph.lane_map.union_of_frames`), both cut to the seen area and scored
(:func:`~lanegraph.metrics.drive_map.score_drive_map`). Prediction and fusion are timed in the same run,
so ``fusion_over_predict`` is the share mapping adds to predicting the drive.

With ``cache`` (a folder), each drive's posed graphs are kept there as ``<sequence>.jsonl`` beside a
``<sequence>.json`` that says what made them (checkpoint, method, frames, window) and how long predicting
took; a later run with the same settings reads them instead of predicting again — an interrupted run
resumes, and other fusion settings are compared on the same graphs.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from lanegraph.errors import InputError

SCORES = (("GEO-F 1 m", lambda s: s["GEO"]["1m"]["F"]), ("GEO-F 2 m", lambda s: s["GEO"]["2m"]["F"]),
          ("TOPO-F", lambda s: s["TOPO"]["F"]), ("APLS", lambda s: s["APLS"]["APLS"]))


def bench_drive_maps(checkpoint: str, split: str = "test", limit: int | None = None, every: int = 5,
                     method: str = "model", past: int | None = None, future: int | None = None,
                     spacing_s: float | None = None, progress: bool = True, cache: str | Path | None = None,
                     settings=None, edges: str = "checkpoint") -> dict:
    """Fused and union maps of every sequence of ``synthetic:<split>`` (the first ``limit``); returns per-sequence
    scores, their means over sequences, and the time split between predicting and fusing. ``settings``: the
    fusion's (:class:`~lanegraph.graph.lane_map.FusionSettings`, its defaults when None). Each frame's edges are
    decided by the checkpoint's edge decoding (``edges`` "checkpoint"; "head": the head's probability at 0.4)."""
    from tqdm import tqdm

    from lanegraph.data.synthetic_splits import benchmark_sequences
    from lanegraph.geometry.bev_grid import TARGET_GRID
    from lanegraph.graph.clipping import view_region
    from lanegraph.graph.edge_decoding import resolve_decoding
    from lanegraph.graph.lane_map import FusionSettings, fuse_drive, union_of_frames
    from lanegraph.graph.seen_area import seen_area
    from lanegraph.graph.world_frame import graph_pose
    from lanegraph.inference.mapping import clip_lanes, drive_graphs, true_map
    from lanegraph.inference.predict import frame_window
    from lanegraph.metrics.drive_map import score_drive_map
    from lanegraph.metrics.stability import StabilityCounters, sequence_stability
    from lanegraph.models.checkpoint import load_model

    if every < 1:
        raise InputError(f"--every: expected >= 1, got {every}")
    seqs = benchmark_sequences(split, limit)
    if not seqs:
        raise InputError(f"synthetic:{split}: no sequence (--limit {limit})")
    model, config, metadata = load_model(checkpoint)
    decoding = resolve_decoding(metadata, method, edges, source=str(checkpoint))
    d = config.data
    past, future = frame_window(d.past, d.future, past, future, method)
    spacing = d.eval_spacing_s if spacing_s is None else spacing_s
    per, predict_s, fuse_s = {}, 0.0, 0.0
    settings = FusionSettings() if settings is None else settings
    stability = StabilityCounters()  # how steady the per-frame graphs are, consecutive predicted frames
    made_by = {"checkpoint": str(checkpoint), "method": method, "every": every,
               "window": {"past": past, "future": future, "spacing_s": spacing}, "edge_decoding": decoding.to_dict()}
    for seq in tqdm(seqs, desc="bench map", disable=not progress):
        graphs, seconds = _cached_graphs(cache, seq.name, made_by)
        if graphs is None:
            t0 = time.perf_counter()
            graphs = list(drive_graphs(model, seq, past, future, spacing, every, method, decoding=decoding))
            seconds = time.perf_counter() - t0
            _keep_graphs(cache, seq.name, made_by, graphs, seconds)
        t1 = time.perf_counter()
        fused = fuse_drive(graphs, settings, view_region(seq.camera, TARGET_GRID).polygon())
        fuse_s += time.perf_counter() - t1
        predict_s += seconds
        area = seen_area(seq.camera, [graph_pose(g) for g in graphs])
        truth = true_map(seq, area)
        steadiness = sequence_stability(graphs, seq.camera)
        stability.add(steadiness)
        per[seq.name] = {"fused": score_drive_map(clip_lanes(fused, area), truth),
                         "union": score_drive_map(clip_lanes(union_of_frames(graphs), area), truth),
                         "frames": len(graphs), "stability": steadiness.summary()}
    means = {kind: {label: float(np.mean([get(p[kind]) for p in per.values()])) for label, get in SCORES}
             for kind in ("fused", "union")}
    return {"checkpoint": checkpoint, "split": split, "sequences": len(per), "every": every, "method": method,
            "window": {"past": past, "future": future, "spacing_s": spacing}, "settings": settings.__dict__,
            "edge_decoding": decoding.to_dict(),
            "mean_over_sequences": means, "stability": stability.summary(),
            "predict_s": round(predict_s, 2), "fusion_s": round(fuse_s, 3),
            "fusion_over_predict": fuse_s / predict_s if predict_s else 0.0, "per_sequence": per}


def _cached_graphs(cache, name: str, made_by: dict):
    """(graphs, seconds predicting them) from ``cache`` if it holds this drive's graphs made the same way, else (None, 0)."""
    from lanegraph.graph.files import read_lane_graphs

    if cache is None or not (Path(cache) / f"{name}.json").exists():
        return None, 0.0
    record = json.loads((Path(cache) / f"{name}.json").read_text())
    if record.get("made_by") != made_by:
        raise InputError(f"{Path(cache) / name}.json: made by {record.get('made_by')}, not {made_by}; "
                         "give another --cache folder")
    return read_lane_graphs(Path(cache) / f"{name}.jsonl"), float(record["predict_s"])


def _keep_graphs(cache, name: str, made_by: dict, graphs, seconds: float) -> None:
    """Write a drive's graphs, then the record that marks them complete."""
    from lanegraph.atomic_files import atomic_write_text
    from lanegraph.graph.files import write_lane_graphs

    if cache is None:
        return
    Path(cache).mkdir(parents=True, exist_ok=True)
    write_lane_graphs(Path(cache) / f"{name}.jsonl", graphs)
    # The time unrounded: a rerun from the cache sums the same seconds and reports the same total (rounded
    # here, a sum could round to the next hundredth).
    atomic_write_text(Path(cache) / f"{name}.json", json.dumps({"made_by": made_by, "predict_s": seconds,
                                                                 "frames": len(graphs)}) + "\n")


def drive_maps_markdown(result: dict, command: str) -> str:
    """The means over sequences as a Markdown table, with the command that measured them."""
    st = result["stability"]
    head = "| map | " + " | ".join(label for label, _ in SCORES) + " |\n|---|" + "---|" * len(SCORES) + "\n"
    rows = "".join(f"| {kind} | " + " | ".join(f"{100 * result['mean_over_sequences'][kind][label]:.1f}"
                                               for label, _ in SCORES) + " |\n" for kind in ("fused", "union"))
    w = result["window"]
    return (f"Drive-level maps of `{result['checkpoint']}` ({result['method']}, {w['past']} past and {w['future']} "
            f"future frames) on synthetic:{result['split']} ({result['sequences']} sequences, every "
            f"{result['every']}th frame), means over sequences, %:\n\n{head}{rows}\n"
            f"Fusing cost {100 * result['fusion_over_predict']:.1f} % of the prediction time "
            f"({result['fusion_s']} s against {result['predict_s']} s). Per-frame graphs from one predicted frame "
            f"to the next (stability, pooled over the split): Chamfer {st['chamfer_m']:.2f} m, flicker "
            f"{100 * st['flicker']:.1f} %, edge flips {100 * st['edge_flips']:.1f} % ({st['frame_pairs']} frame pairs). "
            f"Command: `{command}`\n")
