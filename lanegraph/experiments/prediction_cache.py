"""Every query a method predicted on a split, kept on disk with the split's ground truth, so that ways of
deciding the graph (edge decoding, end snapping, thresholds) are compared on the same predictions without
running the model again.

One cache is one ``.npz`` file (written atomically): for N samples with at most L lanes each,
``control_points`` (N, L, 3, 2) metres in the reference cam-ground BEV, ``scores`` (N, L), ``edges``
(N, L, L) (edge i → j, 0 where a pair was not scored), ``lanes`` (N,) the lanes each sample has, and the
ground truth the same way (``gt_*``, edges as 0/1), with ``sample_ids`` (N,). :func:`read_cache` gives
back :class:`~lanegraph.graph.lane_graph.LaneGraph` pairs.
"""

from __future__ import annotations

import io
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lanegraph.atomic_files import atomic_write_bytes
from lanegraph.errors import InputError
from lanegraph.graph.lane_graph import LaneGraph

FORMAT = "lanegraph-prediction-cache/1"


@dataclass
class CachedSplit:
    """A method's predictions (every query, every scored pair) of a split beside the split's ground truth,
    sample by sample in the dataset's order; ``eval_s`` the seconds predicting took."""

    predictions: list[LaneGraph]
    truths: list[LaneGraph]
    eval_s: float = 0.0


def _pack(graphs: list[LaneGraph], binary_edges: bool) -> dict[str, np.ndarray]:
    n, width = len(graphs), max([len(g) for g in graphs] + [1])
    cp = np.zeros((n, width, 3, 2), np.float32)
    scores = np.zeros((n, width), np.float32)
    edges = np.zeros((n, width, width), np.uint8 if binary_edges else np.float32)
    for k, g in enumerate(graphs):
        cp[k, :len(g)], scores[k, :len(g)] = g.control_points, g.scores
        if len(g.edges):
            edges[k, g.edges[:, 0], g.edges[:, 1]] = g.edge_scores
    return {"control_points": cp, "scores": scores, "edges": edges, "lanes": np.array([len(g) for g in graphs])}


def _unpack(arrays, prefix: str, ids: list[str]) -> list[LaneGraph]:
    out = []
    for k, sid in enumerate(ids):
        n = int(arrays[prefix + "lanes"][k])
        e = arrays[prefix + "edges"][k, :n, :n].astype(np.float64)
        ii, jj = np.nonzero(e > 0) if prefix else np.nonzero(np.ones_like(e, bool))
        out.append(LaneGraph(arrays[prefix + "control_points"][k, :n].astype(np.float64),
                             np.clip(arrays[prefix + "scores"][k, :n].astype(np.float64), 0, 1),
                             np.stack([ii, jj], 1), np.clip(e[ii, jj], 0, 1), sample_id=sid))
    return out


def write_cache(path: str | Path, cached: CachedSplit) -> None:
    """Write ``cached`` to ``path`` (``.npz``) atomically."""
    if len(cached.predictions) != len(cached.truths):
        raise ValueError("write_cache: one prediction per ground truth")
    arrays = {k: v for k, v in _pack(cached.predictions, False).items()}
    arrays |= {"gt_" + k: v for k, v in _pack(cached.truths, True).items()}
    arrays["sample_ids"] = np.array([g.sample_id for g in cached.truths])
    arrays["format"], arrays["eval_s"] = np.array(FORMAT), np.array(cached.eval_s)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def read_cache(path: str | Path) -> CachedSplit:
    """A cache written by :func:`write_cache` (float32 on disk: scores and coordinates to ~1e-7)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: not a prediction cache ({e})") from None
    if str(arrays.get("format", "")) != FORMAT:
        raise InputError(f"{path}: format: expected {FORMAT!r}")
    ids = [str(s) for s in arrays["sample_ids"]]
    return CachedSplit(_unpack(arrays, "", ids), _unpack(arrays, "gt_", ids), float(arrays["eval_s"]))


def predict_split(checkpoint: str | Path, sequences: list, past: int, future: int, spacing_s: float,
                  method: str = "model", progress: bool = False, desc: str = "cache") -> CachedSplit:
    """Every labelled frame of ``sequences`` predicted by ``checkpoint`` (``method`` "model" or
    "postmerge") with its ground truth: every query and every scored pair, undecided."""
    import torch

    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
    from lanegraph.inference.predict import predict_dataset
    from lanegraph.models.checkpoint import load_model

    t0 = time.time()
    model, _, _ = load_model(checkpoint)
    ds = LaneGraphDataset(sequences, FrameSampling(past, future, spacing_s=spacing_s))
    preds, truths = [], []
    with torch.no_grad():
        for pred in predict_dataset(model, ds, method, progress=progress, desc=desc):
            preds.append(pred.graph)
            truths.append(pred.sample.truth())
    return CachedSplit(preds, truths, round(time.time() - t0, 1))


def cached_split(path: Path, make, progress: bool = False) -> CachedSplit:
    """The cache at ``path``, made with ``make()`` (a :class:`CachedSplit`) and written there first if absent."""
    if path.exists():
        return read_cache(path)
    if progress:
        print(f"caching {path.name}", file=sys.stderr)
    cached = make()
    path.parent.mkdir(parents=True, exist_ok=True)
    write_cache(path, cached)
    return cached
