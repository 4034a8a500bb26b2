"""``lanegraph eval``: a checkpoint on a dataset split, at fixed frame spacing → predictions and metrics."""

from __future__ import annotations

from pathlib import Path

import torch

from lanegraph.atomic_files import check_can_create
from lanegraph.data.dataset import FrameSampling, LaneGraphDataset, cached_sequences, open_sequences
from lanegraph.errors import InputError
from lanegraph.graph.edge_decoding import EdgeDecoding, resolve_decoding
from lanegraph.graph.files import write_lane_graphs
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.inference.predict import PostMergeThresholds, frame_window, no_samples_error, predict_dataset
from lanegraph.metrics.score import score_graphs
from lanegraph.models.checkpoint import load_model


@torch.no_grad()
def evaluate_checkpoint(checkpoint: str | Path, data: str, split: str = "val", past: int | None = None,
                        future: int | None = None, spacing_s: float | None = None, limit: int | None = None, predictions_out: str | Path | None = None,
                        progress: bool = True, method: str = "model",
                        postmerge_thresholds: PostMergeThresholds = PostMergeThresholds(), edges: str = "checkpoint",
                        edge_threshold: float | None = None, snap_ends: bool | None = None) -> dict:
    """Predict every labelled frame of ``data`` (a §4.2 folder or ``synthetic:<split>``) and score it.

    Frames are taken ``spacing_s`` apart (``past`` before, ``future`` after the reference; each one not
    given from the checkpoint's config, as ``lanegraph predict`` does); requested frames outside a
    sequence are left out. ``method`` "model" gives them all to the model;
    "postmerge" predicts each frame alone and merges the graphs (the paper's PostMerge baseline, for
    single-frame models). Predictions (every query, every pair) go to ``predictions_out`` as JSON
    Lines when given. Edges are scored by the checkpoint's edge decoding for ``method`` (``edges``
    "checkpoint"; "head": the head's probability at 0.4), ``edge_threshold`` and ``snap_ends`` overriding
    its own (:func:`~lanegraph.graph.edge_decoding.resolve_decoding`); the metrics count edges above the
    decoding's threshold. A split without a labelled frame is refused (scores of nothing would read as 0).
    """
    if predictions_out is not None:  # found out now, not after the whole evaluation
        if Path(predictions_out).suffix != ".jsonl":
            raise InputError(f"--predictions {predictions_out}: expected a .jsonl file (JSON Lines, one graph a line)")
        check_can_create(predictions_out)
    model, config, metadata = load_model(checkpoint)
    decoding = resolve_decoding(metadata, method, edges, edge_threshold, snap_ends, str(checkpoint))
    d = config.data
    past, future = frame_window(d.past, d.future, past, future, method)
    spacing_s = d.eval_spacing_s if spacing_s is None else spacing_s
    seqs = cached_sequences(open_sequences(data, split, limit))  # each frame read or rendered once
    if not len(LaneGraphDataset(seqs, FrameSampling(past, future, spacing_s=spacing_s))):
        raise no_samples_error(data, split, len(seqs), "labelled frame to evaluate", limit)
    result, preds = evaluate_model(model, seqs, past, future, spacing_s, method, postmerge_thresholds, progress,
                                   decoding=decoding)
    if predictions_out is not None:
        write_lane_graphs(predictions_out, preds)
    result.update({"frames": {"past": past, "future": future, "spacing_s": spacing_s}, "data": data, "split": split,
                   "method": method, "edge_decoding": decoding.to_dict()})
    return result


@torch.no_grad()
def evaluate_model(model: torch.nn.Module, sequences: list, past: int = 1, future: int = 1, spacing_s: float = 2.0,
                   method: str = "model", postmerge_thresholds: PostMergeThresholds = PostMergeThresholds(),
                   progress: bool = False, per_sequence: bool = False, decoding: EdgeDecoding | None = None
                   ) -> tuple[dict, list[LaneGraph]]:
    """Every labelled frame of ``sequences`` predicted (by the model or by PostMerge) and scored:
    (STSU's metrics with the strict variant — and each sequence's counters with ``per_sequence``, see
    :func:`~lanegraph.metrics.score.score_graphs` —, the predictions). ``decoding`` (default: the head's
    probability at 0.4) rescores the edges and sets the thresholds the metrics count at."""
    decoding = EdgeDecoding() if decoding is None else decoding
    ds = LaneGraphDataset(sequences, FrameSampling(past, future, spacing_s=spacing_s))
    preds, gts = [], []
    for pred in predict_dataset(model, ds, method, postmerge_thresholds, progress=progress, desc="eval",
                                decoding=decoding):
        preds.append(pred.graph)
        gts.append(pred.sample.truth())
    result = score_graphs(gts, preds, decoding.exist_threshold, decoding.edge_threshold, per_sequence=per_sequence)
    result["stability"] = prediction_stability(ds, preds, decoding)
    return result, preds


def prediction_stability(ds: LaneGraphDataset, preds: list[LaneGraph], decoding: EdgeDecoding = EdgeDecoding()) -> dict:
    """How steady ``preds`` (one per sample of ``ds``, in its order) are from one evaluated frame to the
    next of its sequence, compared in the world (:mod:`lanegraph.metrics.stability`), summed over the split."""
    from lanegraph.graph.world_frame import with_pose
    from lanegraph.inference.predict import decide
    from lanegraph.metrics.stability import StabilityCounters, sequence_stability

    posed: dict[int, list[LaneGraph]] = {}  # each sequence's decided graphs with their poses, in order
    for (si, pos), graph in zip(ds.index, preds):
        seq = ds.sequences[si]
        frame = seq.frames[pos]
        posed.setdefault(si, []).append(with_pose(decide(graph, decoding), frame.world_from_ego, seq.camera.ego_from_cam,
                                                  frame.timestamp_s))
    total = StabilityCounters()
    for si, graphs in posed.items():
        total.add(sequence_stability(graphs, ds.sequences[si].camera))
    return total.summary()
