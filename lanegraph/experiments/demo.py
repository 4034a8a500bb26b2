"""``lanegraph demo``: the shipped checkpoint on a freshly generated synthetic clip.

A clip the model has never seen (a seed outside the benchmark's splits) is generated, every
keyframe is predicted from three frames (one past, one future, as the checkpoint was evaluated),
scored against the clip's exact labels, and drawn: each picture shows the graph projected into the
camera image beside its BEV plot over the ground truth (grey).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch

from lanegraph.errors import InputError
from lanegraph.shipped import shipped_checkpoint

# The committed checkpoint: package data (lanegraph/shipped/), so an installed lanegraph has it too.
SHIPPED_CHECKPOINT = shipped_checkpoint()
DEMO_SEED = 7_000_000  # far from the benchmark's seeds (train 100000+, val 200000+, test 300000+)


@torch.no_grad()  # a context, not a global switch: a caller (or a test in the same process) keeps its gradients
def run_demo(out_dir: str | Path, checkpoint: str | Path | None = None, seed: int = DEMO_SEED, duration_s: float = 12.0,
             progress: bool = True) -> dict:
    """Predict, score and draw a fresh synthetic clip; returns the metrics and what was written."""
    from lanegraph.atomic_files import atomic_write_text
    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
    from lanegraph.data.synthetic_splits import LazySyntheticSequence
    from lanegraph.graph.edge_decoding import EdgeDecoding
    from lanegraph.graph.files import write_lane_graphs
    from lanegraph.graph.world_frame import with_pose
    from lanegraph.inference.predict import decide, predict_dataset
    from lanegraph.metrics.score import score_graphs
    from lanegraph.models.checkpoint import load_model
    from lanegraph.sim.world import SynthConfig
    from lanegraph.viz.prediction_picture import prediction_picture, write_picture

    t0 = time.time()
    checkpoint = Path(checkpoint) if checkpoint is not None else SHIPPED_CHECKPOINT
    if not checkpoint.exists():
        raise InputError(f"{checkpoint}: checkpoint not found (the shipped one lives in the package, lanegraph/shipped/; "
                         "pass --checkpoint for another)")
    model, config, meta = load_model(checkpoint)
    model.eval()
    decoding = EdgeDecoding.of_checkpoint(meta, source=str(checkpoint))
    d = config.data
    clip = LazySyntheticSequence(seed, SynthConfig(duration_s=duration_s))
    ds = LaneGraphDataset([clip], FrameSampling(d.past, d.future, spacing_s=d.eval_spacing_s))
    out = Path(out_dir)
    pictures = out / "pictures"
    pictures.mkdir(parents=True, exist_ok=True)
    preds, truths, drawn = [], [], []
    for i, pred in enumerate(predict_dataset(model, ds, progress=progress, desc="demo", decoding=decoding)):
        graph, truth = pred.graph, pred.sample.truth()
        preds.append(graph)
        truths.append(truth)
        pic = out / "pictures" / f"{pred.sample.sample_id.replace('/', '_')}.png"
        title = f"t = {clip.frames[ds.index[i][1]].timestamp_s:.1f} s"
        write_picture(pic, prediction_picture(pred.sample.reference_image(), clip.camera, graph, truth, title,
                                              edge_threshold=decoding.edge_threshold))
        drawn.append(pic)
    metrics = score_graphs(truths, preds, decoding.exist_threshold, decoding.edge_threshold)
    # What predict writes: each frame's decided graph with its pose (the metrics above score every query).
    decided = [with_pose(decide(g, decoding), clip.frames[pos].world_from_ego, clip.camera.ego_from_cam, clip.frames[pos].timestamp_s)
               for g, (_, pos) in zip(preds, ds.index)]
    write_lane_graphs(out / "predictions.jsonl", decided)
    write_lane_graphs(out / "ground_truth.jsonl", truths)
    overview = out / "demo.png"
    _overview(drawn, overview)
    result = {
        "checkpoint": str(checkpoint), "clip_seed": seed, "frames": {"past": d.past, "future": d.future,
                                                                       "spacing_s": d.eval_spacing_s},
        "samples": len(preds), "M-F": metrics["M-F"], "Detect": metrics["Detect"], "C-F": metrics["C-F"],
        "seconds": round(time.time() - t0, 1),
        "written": {"overview": str(overview), "pictures": str(pictures), "predictions": str(out / "predictions.jsonl"),
                    "ground_truth": str(out / "ground_truth.jsonl"), "metrics": str(out / "metrics.json")},
    }
    atomic_write_text(out / "metrics.json", json.dumps({**result, "all_metrics": metrics}, indent=1) + "\n")
    return result


def _overview(pictures: list[Path], path: Path, n: int = 4) -> None:
    """Four of the pictures, evenly spread over the clip, stacked into one."""
    import cv2

    from lanegraph.viz.prediction_picture import write_picture

    if not pictures:
        return
    picks = [pictures[int(k)] for k in np.unique(np.linspace(0, len(pictures) - 1, min(n, len(pictures))).round())]
    rows = [cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB) for p in picks]
    width = min(r.shape[1] for r in rows)
    write_picture(path, np.concatenate([r[:, :width] for r in rows], axis=0))


def write_demo_drive(out_dir: str | Path, seed: int = DEMO_SEED, duration_s: float = 12.0) -> dict[str, Path]:
    """A fresh synthetic clip as a user's recording would come: ``drive.mp4`` (its frame rate),
    ``poses.jsonl`` (timestamp + world_from_ego 4×4 per frame) and ``camera.json``."""
    import cv2

    from lanegraph.atomic_files import atomic_write_text
    from lanegraph.data.synthetic_splits import LazySyntheticSequence
    from lanegraph.sim.world import SynthConfig

    cfg = SynthConfig(duration_s=duration_s)
    clip = LazySyntheticSequence(seed, cfg)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    video, partial = out / "drive.mp4", out / ".drive.partial.mp4"
    writer = cv2.VideoWriter(str(partial), cv2.VideoWriter_fourcc(*"mp4v"), cfg.rate_hz, (clip.camera.width, clip.camera.height))
    try:
        for pos in range(len(clip.frames)):
            writer.write(cv2.cvtColor(clip.image(pos), cv2.COLOR_RGB2BGR))
    finally:
        writer.release()
    partial.replace(video)
    # Frame times of the video are k / rate; the poses are given at the same times.
    poses = "".join(json.dumps({"timestamp_s": k / cfg.rate_hz, "world_from_ego": f.world_from_ego.tolist()}) + "\n"
                    for k, f in enumerate(clip.frames))
    atomic_write_text(out / "poses.jsonl", poses)
    atomic_write_text(out / "camera.json", json.dumps(clip.camera.to_dict(), indent=1) + "\n")
    return {"video": video, "poses": out / "poses.jsonl", "camera": out / "camera.json"}


def run_video_demo(out_dir: str | Path, checkpoint: str | Path | None = None, seed: int = DEMO_SEED,
                   duration_s: float = 12.0, progress: bool = True) -> dict:
    """``lanegraph demo --video``: a synthetic drive written as MP4 + poses + camera.json, then
    ``lanegraph predict --video`` on it (streaming, causal); a still of the overlay video as ``overlay.png``."""
    import cv2

    from lanegraph.inference.video import run_video_prediction
    from lanegraph.viz.prediction_picture import write_picture

    t0 = time.time()
    checkpoint = Path(checkpoint) if checkpoint is not None else SHIPPED_CHECKPOINT
    if not checkpoint.exists():
        raise InputError(f"{checkpoint}: checkpoint not found")
    out = Path(out_dir)
    files = write_demo_drive(out / "input", seed, duration_s)
    result = run_video_prediction(checkpoint=checkpoint, video=files["video"], poses=files["poses"],
                                  camera=files["camera"], out_dir=out, progress=progress)
    # A frame of the overlay video itself (read back from the MP4), two thirds through the drive.
    cap = cv2.VideoCapture(str(result["overlay"]))
    count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.set(cv2.CAP_PROP_POS_FRAMES, max(0, (2 * count) // 3))
    ok, frame = cap.read()
    cap.release()
    if not ok:
        raise InputError(f"{result['overlay']}: could not read back a frame of the overlay video")
    still = out / "overlay.png"
    write_picture(still, cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    return {**result, "input": {k: str(v) for k, v in files.items()}, "still": str(still),
            "seconds": round(time.time() - t0, 1)}
