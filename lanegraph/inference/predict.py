"""Running a trained model: one lane graph per reference frame, by the model or by PostMerge.

- :func:`predict_batch` — a :class:`~lanegraph.data.batch.Batch` → the model's lane graph of each
  sample's reference frame (every query and every pair, with scores).
- :func:`predict_frames` / :func:`predict_postmerge` — each frame of a one-sample batch predicted on
  its own by a single-frame model, and those graphs merged into the reference frame (the paper's
  PostMerge).
- :func:`predict_dataset` — the one prediction loop: every sample of a dataset, by either method.
  ``lanegraph eval``, ``lanegraph predict``, the trainer's validation and PostMerge tuning use it.
- :func:`run_prediction` — ``lanegraph predict --input``: a §4.2 dataset, one sequence folder, or a
  folder of images with ``camera.json`` and ``poses.jsonl`` → lane graphs and pictures.
"""

from __future__ import annotations

import contextlib
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
import torch

from lanegraph.data.batch import Batch, Sample, collate_samples
from lanegraph.errors import InputError
from lanegraph.geometry.bev_grid import TARGET_GRID
from lanegraph.geometry.cam_ground import cam_from_cam_ground
from lanegraph.geometry.camera import Camera
from lanegraph.graph.clipping import ConvexRegion, view_region
from lanegraph.graph.edge_decoding import EdgeDecoding, decode_edges, decided_graph, resolve_decoding
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.graph.postmerge import postmerge
from lanegraph.graph.postmerge_settings import PostMergeThresholds
from lanegraph.models.decoding import outputs_to_lane_graphs

METHODS = ("model", "postmerge")
# PostMerge merges the graphs of a window; a single-frame checkpoint's own window (one frame) would merge
# nothing, so without --past/--future it gets the paper's PostMerge(3) window: one frame before, one after.
POSTMERGE_WINDOW = (1, 1)


def frame_window(past_default: int, future_default: int, past: int | None, future: int | None,
                 method: str = "model") -> tuple[int, int]:
    """The frames (past, future) a prediction uses: those asked for, else the checkpoint's
    (``past_default``, ``future_default``) — except that "postmerge" on a one-frame window, with
    neither asked for, uses :data:`POSTMERGE_WINDOW`."""
    if method == "postmerge" and past is None and future is None and past_default == future_default == 0:
        return POSTMERGE_WINDOW
    return (past_default if past is None else past), (future_default if future is None else future)
# The decided graph's thresholds without a checkpoint's own edge decoding: the metrics' (lanegraph.metrics.stsu),
# so that scoring a decided file counts the same lanes and edges as scoring the full dump (except self-pairs,
# which STSU's C-F counts). A checkpoint's metadata may name its own (lanegraph.graph.edge_decoding).
EXIST_THRESHOLD, EDGE_THRESHOLD = EdgeDecoding().exist_threshold, EdgeDecoding().edge_threshold


@torch.no_grad()
def predict_batch(model: torch.nn.Module, batch: Batch) -> list[LaneGraph]:
    """A batch → the model's lane graph of each sample's reference frame (cam-ground BEV, metres)."""
    out = model(batch.images, batch.K, batch.cam_from_ref_ground, batch.frame_mask, ref=batch.ref)
    return outputs_to_lane_graphs(out, sample_ids=batch.sample_id)


@dataclass
class FramePredictions:
    """Each frame of one sample predicted alone: ``graphs[t]`` in frame t's own cam-ground BEV,
    ``ref_from_frame[t]`` (4, 4) carrying it into the reference's, ``ref_index`` the reference's place;
    ``view`` the reference camera's view region in its cam-ground BEV (None: the target area)."""

    graphs: list[LaneGraph]
    ref_from_frame: list[np.ndarray]
    ref_index: int
    view: ConvexRegion | None = None

    def merged(self, thresholds: PostMergeThresholds, sample_id: str) -> LaneGraph:
        """PostMerge of these graphs into the reference frame, extended lanes clipped to ``view``."""
        # The view, not the rectangle: the labels are clipped to it, so nothing merged beyond it can match.
        area = TARGET_GRID if self.view is None else self.view
        graph = postmerge(self.graphs, self.ref_from_frame, self.ref_index, thresholds.prob, thresholds.direction,
                          thresholds.distance_m, area)
        graph.sample_id = sample_id
        return graph


@torch.no_grad()
def predict_frames(model: torch.nn.Module, batch: Batch, known: Sequence[LaneGraph | None] | None = None
                   ) -> FramePredictions:
    """Each real frame of a one-sample batch predicted alone by a single-frame model.

    ``known[t]`` (if given and not None) is frame t's graph from an earlier sample that used the same
    frame: it is taken instead of predicting the frame again. Frame t's prediction lies in its own
    cam-ground frame; ``inv(cam_from_ref_ground[t]) @ cam_from_cam_ground`` carries it into the
    reference one.
    """
    if len(batch) != 1:
        raise ValueError(f"predict_frames: expected a batch of one sample, got {len(batch)}")
    mask = batch.frame_mask[0] if batch.frame_mask is not None else torch.ones(batch.images.shape[1], dtype=torch.bool)
    frames = torch.nonzero(mask).flatten().tolist()
    cam_from_own = torch.from_numpy(_cam_from_own_ground(batch.ego_from_cam[0])).to(batch.K.dtype)
    graphs: list[LaneGraph | None] = [known[t] if known is not None and t < len(known) else None for t in frames]
    todo = [k for k, g in enumerate(graphs) if g is None]
    if todo:
        idx = [frames[k] for k in todo]
        images = batch.images[0, idx][:, None]  # (N, 1, 3, H, W): N one-frame samples
        K = batch.K[0, idx][:, None]
        out = model(images, K, cam_from_own.expand(len(idx), 1, 4, 4))
        for k, g in zip(todo, outputs_to_lane_graphs(out, sample_ids=[batch.sample_id[0]] * len(idx))):
            graphs[k] = g
    own = cam_from_own.double().numpy()
    rel = [np.linalg.inv(batch.cam_from_ref_ground[0, f].double().numpy()) @ own for f in frames]
    ref = int(batch.ref[0])
    camera = Camera(batch.K[0, ref].detach().cpu().double().numpy(), int(batch.images.shape[-1]),
                    int(batch.images.shape[-2]), batch.ego_from_cam[0].detach().cpu().double().numpy())
    return FramePredictions(graphs, rel, frames.index(ref), view_region(camera, TARGET_GRID))


@torch.no_grad()
def predict_postmerge(model: torch.nn.Module, batch: Batch,
                      thresholds: PostMergeThresholds = PostMergeThresholds()) -> LaneGraph:
    """Each frame of a one-sample batch predicted alone, then merged into the reference frame."""
    return predict_frames(model, batch).merged(thresholds, batch.sample_id[0])


def _cam_from_own_ground(ego_from_cam: torch.Tensor) -> np.ndarray:
    """A frame's camera from its own cam-ground frame (4, 4)."""
    cam = Camera(np.eye(3), 1, 1, ego_from_cam.double().numpy())
    return cam_from_cam_ground(cam)


@dataclass
class Prediction:
    """One sample and its predicted graph; ``frames`` (PostMerge only) the single-frame graphs it merged."""

    sample: Sample
    graph: LaneGraph
    frames: FramePredictions | None = None


def predict_dataset(model: torch.nn.Module, dataset, method: str = "model",
                    thresholds: PostMergeThresholds = PostMergeThresholds(), device: torch.device | str | None = None,
                    progress: bool = False, desc: str = "predict", decoding: EdgeDecoding | None = None
                    ) -> Iterator[Prediction]:
    """Every sample of ``dataset`` (a :class:`~lanegraph.data.dataset.LaneGraphDataset`) predicted, in order.

    ``method`` "model" gives all of a sample's frames to the model; "postmerge" predicts each frame
    alone and merges the graphs with ``thresholds`` (a frame shared by consecutive samples of a
    sequence is predicted once). Samples go through the model one at a time (batch 1: the kernels,
    and so the numbers, do not depend on what else is in the batch). ``decoding`` (e.g. the checkpoint's,
    :meth:`EdgeDecoding.of_checkpoint`) rescores each graph's edges (after merging, for PostMerge);
    None leaves the head's probabilities.
    """
    from tqdm import tqdm

    if method not in METHODS:
        raise InputError(f"--method: expected model or postmerge, got {method!r}")
    model.eval()
    seen: tuple[int, dict[int, LaneGraph]] = (-1, {})  # (sequence, {frame position: its own graph})
    for i in tqdm(range(len(dataset)), desc=desc, disable=not progress, file=sys.stderr):
        sample = dataset[i]
        batch = collate_samples([sample])
        if device is not None:
            batch = batch.to(device)
        if method == "model":
            graph = predict_batch(model, batch)[0]
            yield Prediction(sample, graph if decoding is None else decode_edges(graph, decoding))
            continue
        si = dataset.index[i][0]
        positions = dataset.frame_positions(i)[0]
        if seen[0] != si:  # samples come sequence by sequence: keep only this one's frames
            seen = (si, {})
        frames = predict_frames(model, batch, [seen[1].get(p) for p in positions])
        seen[1].update(zip(positions, frames.graphs))
        merged = frames.merged(thresholds, sample.sample_id)
        yield Prediction(sample, merged if decoding is None else decode_edges(merged, decoding), frames)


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


def no_samples_error(data: str | Path, split: str | None, sequences: int, what: str,
                     limit: int | None = None) -> InputError:
    """The refusal of a dataset (split) that yields no sample — rather than metrics of nothing: one line
    naming the split, what it has and what the dataset holds. ``what`` is the missing thing, e.g.
    "labelled frame to evaluate"."""
    from lanegraph.data.sequence_format import read_dataset_index

    spec = str(data)
    where = f"split {split!r}" if split is not None else "the input"
    limited = f" (--limit {limit})" if limit is not None else ""
    has = f" in its {sequences} sequence(s){limited}" if sequences else f": it has no sequence{limited}"
    holds = ""
    if not spec.startswith("synthetic:") and (Path(spec) / "dataset.json").is_file():
        splits = read_dataset_index(spec).splits
        holds = "; the dataset holds " + (", ".join(f"{name}: {len(names)} sequence(s)" for name, names in splits.items())
                                          or "no split")
    return InputError(f"{spec}: {where} has no {what}{has}{holds}")


def reference_positions(seq, every: int | None = None) -> list[int]:
    """Frames to predict: every ``every``-th frame if given, else the keyframes (all frames if none is one)."""
    if every is not None:
        if every < 1:
            raise InputError(f"--every: expected >= 1, got {every}")
        return list(range(0, len(seq.frames), every))
    keys = [p for p, f in enumerate(seq.frames) if f.keyframe]
    return keys or list(range(len(seq.frames)))


# What ``lanegraph predict`` writes in its output folder (either kind of input): predictions.jsonl is
# moved into place last, so that it exists only where the run that wrote it completed.
PREDICTIONS, PICTURES, OVERLAY = "predictions.jsonl", "pictures", "overlay.mp4"
GEOJSON = "predictions.geojson"  # --format geojson: the graphs in world coordinates, written instead of predictions.jsonl
OUTPUTS = [PICTURES, OVERLAY, GEOJSON, PREDICTIONS]
FORMATS = ("jsonl", "geojson")


def start_clean(out: Path) -> None:
    """Remove an earlier ``predict`` run's outputs from ``out`` (its predictions.jsonl first: without it
    nothing there looks complete), so that the folder never mixes two runs. Only what predict writes
    goes: other files, and other files in ``pictures/``, stay."""
    from lanegraph.atomic_files import check_can_create

    check_can_create(out, folder=True)
    (out / PREDICTIONS).unlink(missing_ok=True)
    (out / GEOJSON).unlink(missing_ok=True)
    (out / OVERLAY).unlink(missing_ok=True)
    (out / ".overlay.partial.mp4").unlink(missing_ok=True)  # the overlay in the making of earlier versions
    if (out / PICTURES).is_dir():
        for f in (out / PICTURES).glob("*.png"):
            f.unlink()
        with contextlib.suppress(OSError):  # kept where it holds something else
            (out / PICTURES).rmdir()


def decide(graph: LaneGraph, decoding: EdgeDecoding = EdgeDecoding()) -> LaneGraph:
    """What ``predict`` writes by default: the lanes and edges a user acts on (existence and edge score above
    ``decoding``'s thresholds — by default the metrics', 0.3 and 0.4 —, no self-pairs), the thresholds
    recorded in the graph (extra key ``decided``): :func:`~lanegraph.graph.edge_decoding.decided_graph`."""
    return decided_graph(graph, decoding)


def write_predictions(folder: Path, graphs: list[LaneGraph], output_format: str = "jsonl") -> str:
    """Write ``graphs`` into ``folder`` as predictions.jsonl (§4.1, the reference frame's BEV) or, for
    "geojson", predictions.geojson (world coordinates); returns the file's name."""
    import json

    from lanegraph.atomic_files import atomic_write_text
    from lanegraph.graph.files import write_lane_graphs
    from lanegraph.graph.world_frame import world_geojson

    if output_format == "geojson":
        atomic_write_text(folder / GEOJSON, json.dumps(world_geojson(graphs), allow_nan=False) + "\n")
        return GEOJSON
    write_lane_graphs(folder / PREDICTIONS, graphs)
    return PREDICTIONS


def run_prediction(checkpoint: str | Path, input_path: str | Path, out_dir: str | Path, past: int | None = None,
                   future: int | None = None, spacing_s: float | None = None, method: str = "model",
                   every: int | None = None, max_pictures: int = 50, split: str | None = None,
                   progress: bool = True, all_queries: bool = False, output_format: str = "jsonl",
                   edges: str = "checkpoint", edge_threshold: float | None = None, snap_ends: bool | None = None) -> dict:
    """``lanegraph predict``: lane graphs (``predictions.jsonl``) and pictures (``pictures/``) in ``out_dir``.

    Each graph is the decided one (:func:`decide`) unless ``all_queries`` (every query and every scored
    pair, as the model gives them), with its reference frame's pose and time
    (:func:`~lanegraph.graph.world_frame.with_pose`). ``output_format`` "geojson" writes
    ``predictions.geojson`` (world coordinates) instead of ``predictions.jsonl``. Frame spacing
    defaults to the checkpoint's evaluation setting. Where the input has labels, the
    predictions are also scored (returned under ``metrics``). An earlier run's outputs in ``out_dir``
    are removed when this one starts writing (:func:`start_clean`). Edges are scored and decided by the
    checkpoint's edge decoding (``edges``, ``edge_threshold``, ``snap_ends``: as ``lanegraph eval``'s). This run's are written in
    ``out_dir/.predict.partial`` and moved into place at the end, predictions.jsonl last — a run that
    fails or is killed leaves no predictions.jsonl.
    """
    from lanegraph.atomic_files import move_into_place, staging_folder
    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
    from lanegraph.graph.world_frame import with_pose
    from lanegraph.metrics.score import score_graphs
    from lanegraph.models.checkpoint import load_model
    from lanegraph.viz.prediction_picture import prediction_picture, write_picture

    if method not in METHODS:
        raise InputError(f"--method: expected model or postmerge, got {method!r}")
    if output_format not in FORMATS:
        raise InputError(f"--format: expected one of {', '.join(FORMATS)}, got {output_format!r}")
    model, config, metadata = load_model(checkpoint)
    model.eval()
    decoding = resolve_decoding(metadata, method, edges, edge_threshold, snap_ends, str(checkpoint))
    d = config.data
    sampling = FrameSampling(*frame_window(d.past, d.future, past, future, method),
                             spacing_s=d.eval_spacing_s if spacing_s is None else spacing_s)
    seqs = open_prediction_input(input_path, split)
    for seq in seqs:
        if hasattr(seq, "check_images"):  # files on disk: refuse a bad image before anything is written
            seq.check_images()
    ds = LaneGraphDataset(seqs, sampling, positions=[reference_positions(s, every) for s in seqs])
    if not len(ds):
        raise no_samples_error(input_path, split, len(seqs), "frame to predict")
    out = Path(out_dir)
    start_clean(out)
    preds, truths = [], []
    step = max(1, int(np.ceil(len(ds) / max_pictures))) if max_pictures > 0 else 0
    written, short = 0, 0
    with staging_folder(out, "predict") as staging:
        if step:  # no pictures asked (--max-pictures 0): no pictures folder
            (staging / PICTURES).mkdir()
        for i, pred in enumerate(predict_dataset(model, ds, method, progress=progress, decoding=decoding)):
            sample, graph = pred.sample, pred.graph
            short += sample.missing > 0  # the model runs on the frames it has
            seq, ref_pos = seqs[ds.index[i][0]], ds.index[i][1]
            frame = seq.frames[ref_pos]
            preds.append(with_pose(graph if all_queries else decide(graph, decoding), frame.world_from_ego,
                                   seq.camera.ego_from_cam, frame.timestamp_s))
            truth = None
            if sample.labelled:
                truth = sample.truth()
                truths.append((truth, graph))
            if step and i % step == 0 and written < max_pictures:
                picture = prediction_picture(sample.reference_image(), seq.camera, graph, truth, sample.sample_id,
                                             edge_threshold=decoding.edge_threshold)
                write_picture(staging / PICTURES / f"{sample.sample_id.replace('/', '_')}.png", picture)
                written += 1
        written_to = write_predictions(staging, preds, output_format)
        move_into_place(staging, out, OUTPUTS)
    result = {"samples": len(preds), "pictures": written, "predictions": str(out / written_to),
              "frames": {"past": sampling.past, "future": sampling.future, "spacing_s": sampling.spacing_s},
              "method": method, "samples_with_missing_frames": short,
              "graphs": "all queries" if all_queries else "decided", "format": output_format,
              "edge_decoding": decoding.to_dict()}
    if truths:
        result["metrics"] = score_graphs([t for t, _ in truths], [p for _, p in truths], decoding.exist_threshold,
                                         decoding.edge_threshold)
    return result
