"""Scoring lane-graph files or lists: STSU's metrics and the strict variant over samples matched by id."""

from __future__ import annotations

from lanegraph.errors import InputError
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.metrics.strict import StrictMetrics
from lanegraph.metrics.stsu import STSUMetrics


def sequence_of(sample_id: str) -> str:
    """The sequence a sample belongs to: its id up to the last "/" (ids are ``<sequence>/<frame>``)."""
    return sample_id.rsplit("/", 1)[0]


def score_graphs(gt: list[LaneGraph], pred: list[LaneGraph], exist_thresh: float = 0.3, assoc_thresh: float = 0.4,
                 gt_source: str = "GT", pred_source: str = "PRED", per_sequence: bool = False) -> dict:
    """STSU's metrics (and the strict variant under ``"strict"``) over samples matched by id.

    A GT sample missing from ``pred`` counts as predicting nothing; a predicted sample absent from
    ``gt`` (or any duplicate sample id) is an error. ``per_sequence`` adds ``"per_sequence"``:
    {sequence: :meth:`STSUMetrics.counters`} (for resampling sequences, :mod:`lanegraph.metrics.bootstrap`)."""
    by_id: dict[str, LaneGraph] = {}
    for g in pred:
        if g.sample_id in by_id:
            raise InputError(f"{pred_source}: sample_id {g.sample_id!r} appears twice")
        by_id[g.sample_id] = g
    gt_ids = set()
    for g in gt:
        if g.sample_id in gt_ids:
            raise InputError(f"{gt_source}: sample_id {g.sample_id!r} appears twice")
        gt_ids.add(g.sample_id)
    extra = [k for k in by_id if k not in gt_ids]
    if extra:
        raise InputError(f"{pred_source}: sample_id {extra[0]!r} is not in {gt_source}" +
                         (f" (and {len(extra) - 1} more)" if len(extra) > 1 else ""))
    metrics = STSUMetrics(exist_thresh, assoc_thresh)
    strict = StrictMetrics(exist_thresh, assoc_thresh)
    groups: dict[str, STSUMetrics] = {}
    missing = 0
    for g in gt:
        p = by_id.get(g.sample_id)
        if p is None:
            missing += 1
            p = LaneGraph.empty(g.sample_id)
        metrics.update(p, g)
        strict.update(p, g)
        if per_sequence:
            groups.setdefault(sequence_of(g.sample_id), STSUMetrics(exist_thresh, assoc_thresh)).update(p, g)
    out = metrics.compute()
    out["missing_predictions"] = missing
    out["strict"] = strict.compute()
    if per_sequence:
        out["per_sequence"] = {name: m.counters() for name, m in groups.items()}
    return out
