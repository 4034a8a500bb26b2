"""Running a trained model: one lane graph per reference frame, by the model or by PostMerge.

- :func:`predict_sample` — a collated sample (one reference frame with its past and future frames)
  → the model's lane graph of the reference frame (every query and every pair, with scores).
- :func:`predict_postmerge` — the same sample, but each frame predicted on its own by a
  single-frame model and the graphs merged into the reference frame (the paper's PostMerge).
- :func:`open_prediction_input` — what ``lanegraph predict --input`` accepts: a §4.2 dataset, one
  sequence folder, or a folder of images with ``camera.json`` and ``poses.jsonl``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lanegraph.errors import InputError
from lanegraph.geometry.cam_ground import cam_from_cam_ground
from lanegraph.geometry.camera import Camera
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.graph.postmerge import postmerge
from lanegraph.models.decoding import outputs_to_lane_graphs


@dataclass(frozen=True)
class PostMergeThresholds:
    """PostMerge's thresholds; the defaults were chosen on synthetic validation data (docs/postmerge.md)."""

    prob: float = 0.3
    direction: float = 0.95
    distance_m: float = 1.5


@torch.no_grad()
def predict_sample(model: torch.nn.Module, sample: dict) -> LaneGraph:
    """A collated batch of one sample → the model's lane graph of its reference frame (cam-ground BEV, metres)."""
    out = model(sample["images"], sample["K"], sample["cam_from_ref_ground"], sample["frame_mask"], ref=sample["ref"])
    return outputs_to_lane_graphs(out, sample_ids=sample["sample_id"])[0]


@torch.no_grad()
def predict_postmerge(model: torch.nn.Module, sample: dict, thresholds: PostMergeThresholds = PostMergeThresholds()) -> LaneGraph:
    """Each frame of a collated one-sample batch predicted alone, then merged into the reference frame.

    Frame t's prediction lies in its own cam-ground frame; ``inv(cam_from_ref_ground[t]) @
    cam_from_cam_ground`` carries it into the reference one.
    """
    mask = sample["frame_mask"][0]
    frames = torch.nonzero(mask).flatten()
    cam_from_own = torch.from_numpy(_cam_from_own_ground(sample["ego_from_cam"][0])).to(sample["K"].dtype)
    t = len(frames)
    images = sample["images"][0, frames][:, None]  # (T, 1, 3, H, W): T one-frame samples
    K = sample["K"][0, frames][:, None]
    own = cam_from_own.expand(t, 1, 4, 4)
    out = model(images, K, own)
    graphs = outputs_to_lane_graphs(out, sample_ids=[sample["sample_id"][0]] * t)
    rel = [np.linalg.inv(sample["cam_from_ref_ground"][0, f].double().numpy()) @ cam_from_own.double().numpy()
           for f in frames.tolist()]
    ref = int(sample["ref"][0])
    ref_index = frames.tolist().index(ref)
    merged = postmerge(graphs, rel, ref_index, thresholds.prob, thresholds.direction, thresholds.distance_m)
    merged.sample_id = sample["sample_id"][0]
    return merged


def _cam_from_own_ground(ego_from_cam: torch.Tensor) -> np.ndarray:
    """A frame's camera from its own cam-ground frame (4, 4)."""
    cam = Camera(np.eye(3), 1, 1, ego_from_cam.double().numpy())
    return cam_from_cam_ground(cam)


def open_prediction_input(path: str | Path, split: str | None = None) -> list:
    """Sequences to predict on: a §4.2 dataset folder (``split``, default every split), one sequence
    folder (``camera.json`` + ``frames.jsonl``), or an image folder (``camera.json`` + ``poses.jsonl``,
    lines ``{"image": ..., "timestamp_s": ..., "world_from_ego": 4x4}``), or ``synthetic:<split>``."""
    from lanegraph.data.sequence_format import (
        DiskSequence,
        open_split,
        read_dataset_index,
    )

    spec = str(path)
    if spec.startswith("synthetic:"):
        from lanegraph.data.synthetic_splits import benchmark_sequences

        return benchmark_sequences(spec.split(":", 1)[1])
    root = Path(path)
    if not root.exists():
        raise InputError(f"{root}: input not found")
    if (root / "dataset.json").exists():
        index = read_dataset_index(root)
        names = index.splits.keys() if split is None else [split]
        return [s for name in names for s in open_split(root, name)]
    if (root / "frames.jsonl").exists():
        return [DiskSequence(root)]
    if (root / "poses.jsonl").exists():
        return [DiskSequence(root, frames_file="poses.jsonl")]
    raise InputError(f"{root}: expected dataset.json (a dataset), frames.jsonl (a sequence) or camera.json with "
                     "poses.jsonl (an image folder)")


def reference_positions(seq, every: int | None = None) -> list[int]:
    """Frames to predict: every ``every``-th frame if given, else the keyframes (all frames if none is one)."""
    if every is not None:
        if every < 1:
            raise InputError(f"--every: expected >= 1, got {every}")
        return list(range(0, len(seq.frames), every))
    keys = [p for p, f in enumerate(seq.frames) if f.keyframe]
    return keys or list(range(len(seq.frames)))


def run_prediction(checkpoint: str | Path, input_path: str | Path, out_dir: str | Path, past: int | None = None,
                   future: int | None = None, spacing_s: float | None = None, method: str = "model",
                   every: int | None = None, max_pictures: int = 50, split: str | None = None,
                   progress: bool = True) -> dict:
    """``lanegraph predict``: lane graphs (``predictions.jsonl``) and pictures (``pictures/``) in ``out_dir``.

    Frame spacing defaults to the checkpoint's evaluation setting. Where the input has labels, the
    predictions are also scored (returned under ``metrics``).
    """
    from tqdm import tqdm

    from lanegraph.data.dataset import (
        FrameSampling,
        LaneGraphDataset,
        collate_samples,
        sample_truth,
    )
    from lanegraph.graph.files import write_lane_graphs
    from lanegraph.metrics.score import score_graphs
    from lanegraph.training.checkpoint import load_model
    from lanegraph.viz.prediction_picture import prediction_picture, write_picture

    if method not in ("model", "postmerge"):
        raise InputError(f"--method: expected model or postmerge, got {method!r}")
    model, config, _ = load_model(checkpoint)
    model.eval()
    d = config.data
    sampling = FrameSampling(d.past if past is None else past, d.future if future is None else future,
                             spacing_s=d.eval_spacing_s if spacing_s is None else spacing_s)
    seqs = open_prediction_input(input_path, split)
    for seq in seqs:
        if hasattr(seq, "check_images"):  # files on disk: refuse a bad image before anything is written
            seq.check_images()
    ds = LaneGraphDataset(seqs, sampling, positions=[reference_positions(s, every) for s in seqs])
    out = Path(out_dir)
    pictures = out / "pictures"
    pictures.mkdir(parents=True, exist_ok=True)
    preds, truths = [], []
    step = max(1, int(np.ceil(len(ds) / max_pictures))) if max_pictures > 0 else 0
    written, short = 0, 0
    for i in tqdm(range(len(ds)), desc="predict", disable=not progress, file=sys.stderr):
        raw = ds[i]
        short += raw["missing"] > 0  # the model runs on the frames it has
        s = collate_samples([raw])
        graph = predict_sample(model, s) if method == "model" else predict_postmerge(model, s)
        preds.append(graph)
        truth = None
        if raw["labelled"]:
            truth = sample_truth(raw)
            truths.append((truth, graph))
        if step and i % step == 0 and written < max_pictures:
            si, pos = ds.index[i]
            seq = seqs[si]
            image = raw["images"][raw["ref"]].permute(1, 2, 0).numpy()
            name = raw["sample_id"].replace("/", "_")
            write_picture(pictures / f"{name}.png", prediction_picture(image, seq.camera, graph, truth, raw["sample_id"]))
            written += 1
    write_lane_graphs(out / "predictions.jsonl", preds)
    result = {"samples": len(preds), "pictures": written, "predictions": str(out / "predictions.jsonl"),
              "frames": {"past": sampling.past, "future": sampling.future, "spacing_s": sampling.spacing_s},
              "method": method, "samples_with_missing_frames": short}
    if truths:
        result["metrics"] = score_graphs([t for t, _ in truths], [p for _, p in truths])
    return result
