"""Scoring lane-graph files or lists: STSU's metrics, the strict variant, C-F (edges) (with Edge AP and its
ceiling) and the scores by distance, over samples matched by id."""

from __future__ import annotations

import numpy as np

from lanegraph.errors import InputError
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.metrics.definitions import check_lane_count, kept_pair_distances
from lanegraph.metrics.distance_bands import DistanceBandMetrics
from lanegraph.metrics.edges import EdgeAP, EdgeCeiling, EdgeMetrics, check_chains, summarize_edge_counters
from lanegraph.metrics.strict import StrictMetrics
from lanegraph.metrics.stsu import STSUMetrics, summarize_counters


def sequence_of(sample_id: str) -> str:
    """The sequence a sample belongs to: its id up to the last "/" (ids are ``<sequence>/<frame>``)."""
    return sample_id.rsplit("/", 1)[0]


def score_graphs(gt: list[LaneGraph], pred: list[LaneGraph], exist_thresh: float = 0.3, assoc_thresh: float = 0.4,
                 gt_source: str = "GT", pred_source: str = "PRED", per_sequence: bool = False) -> dict:
    """STSU's metrics (the strict variant under ``"strict"``, C-F (edges) of :mod:`lanegraph.metrics.edges`
    under ``"edges"``, with its Edge AP as ``"AP"``, the ranking's counts as ``"ranking"`` and the ceiling
    as ``"ceiling"``, and :mod:`lanegraph.metrics.distance_bands` under ``"by_distance"``) over samples
    matched by id.

    A GT sample missing from ``pred`` counts as predicting nothing; a predicted sample absent from
    ``gt`` (or any duplicate sample id) is an error, and so is a sample beyond the metrics' limits
    (:data:`~lanegraph.metrics.definitions.MAX_LANES_PER_SAMPLE` lanes,
    :data:`~lanegraph.metrics.edges.MAX_CHAIN_LANES` in a chain; docs/metrics.md), before any sample is
    scored. ``"sequence_mean"`` holds the mean over sequences of each sequence's own M-F, Detect, C-F,
    C-F (edges) and edge AP (0 for no sequences). ``per_sequence`` adds
    ``"per_sequence"``: {sequence: :meth:`STSUMetrics.counters`} (for resampling sequences,
    :mod:`lanegraph.metrics.bootstrap`) and ``"per_sequence_edges"``: {sequence: :meth:`EdgeMetrics.counters`}."""
    metrics = STSUMetrics(exist_thresh, assoc_thresh)
    strict = StrictMetrics(exist_thresh, assoc_thresh)
    edges = EdgeMetrics(exist_thresh, assoc_thresh)
    ap, ceiling = EdgeAP(exist_thresh), EdgeCeiling(exist_thresh)
    bands = DistanceBandMetrics(exist_thresh, assoc_thresh)
    # Every sample is checked before any is scored: one too large is refused at once, by file and id.
    by_id: dict[str, LaneGraph] = {}
    for g in pred:
        if g.sample_id in by_id:
            raise InputError(f"{pred_source}: sample_id {g.sample_id!r} appears twice")
        check_lane_count(len(g), g.sample_id, pred_source)
        by_id[g.sample_id] = g
    gt_ids = set()
    for g in gt:
        if g.sample_id in gt_ids:
            raise InputError(f"{gt_source}: sample_id {g.sample_id!r} appears twice")
        check_lane_count(len(g), g.sample_id, gt_source)
        check_chains(g, edges.joint_angle_deg, gt_source)
        gt_ids.add(g.sample_id)
    extra = [k for k in by_id if k not in gt_ids]
    if extra:
        raise InputError(f"{pred_source}: sample_id {extra[0]!r} is not in {gt_source}" +
                         (f" (and {len(extra) - 1} more)" if len(extra) > 1 else ""))
    # Each sequence's counters are what its samples added to the dataset-wide ones (integer counts held as
    # floats, so the differences are exact): no sample is scored twice.
    groups: dict[str, np.ndarray] = {}
    edge_groups: dict[str, np.ndarray] = {}
    sequence_ap: dict[str, EdgeAP] = {}  # each sequence's own ranking (the same records as ``ap``'s, not copies)
    missing = 0
    for g in gt:
        p = by_id.get(g.sample_id)
        if p is None:
            missing += 1
            p = LaneGraph.empty(g.sample_id)
        before, edges_before = np.array(metrics.counters()), np.array(edges.counters())
        metrics.update(p, g)
        shared = kept_pair_distances(p, g, exist_thresh, strict.grid)  # both variants' matching distances, formed once
        strict.update(p, g, shared)
        match = edges.match(p, g, shared)  # C-F (edges)'s assignment, counted by all the edge metrics
        edges.update(p, g, match=match)
        ceiling.update(p, g, match=match)
        bands.update(p, g, match=match)
        ranked = match.ranked()
        ap.add(ranked)
        name = sequence_of(g.sample_id)
        sequence_ap.setdefault(name, EdgeAP(exist_thresh)).add(ranked)
        groups[name] = groups.get(name, 0.0) + (np.array(metrics.counters()) - before)
        edge_groups[name] = edge_groups.get(name, 0.0) + (np.array(edges.counters()) - edges_before)
    out = metrics.compute()
    out["missing_predictions"] = missing
    out["strict"] = strict.compute()
    ranking = ap.compute()
    out["edges"] = edges.compute() | {"AP": ranking["AP"], "ceiling": ceiling.compute(),
                                      "ranking": {k: ranking[k] for k in ("pairs", "tp", "fp", "ignored")}}
    out["by_distance"] = bands.compute()
    own = [summarize_counters(c) for c in groups.values()]
    own_edges = [summarize_edge_counters(c) for c in edge_groups.values()]
    mean = lambda values: float(np.mean(values)) if values else 0.0
    out["sequence_mean"] = {"M-F": mean([m["M-F"] for m in own]), "Detect": mean([m["Detect"] for m in own]),
                            "C-F": mean([m["C-F"] for m in own]), "C-F (edges)": mean([m["C-F"] for m in own_edges]),
                            "edge AP": mean([a.compute()["AP"] for a in sequence_ap.values()])}
    if per_sequence:
        out["per_sequence"] = {name: c.tolist() for name, c in groups.items()}
        out["per_sequence_edges"] = {name: c.tolist() for name, c in edge_groups.items()}
    return out
