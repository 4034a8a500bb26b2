"""Choosing a method's edge decoding (:mod:`lanegraph.graph.edge_decoding`) on its validation predictions.

:func:`pair_table` sorts every distinct ordered pair (i ≠ j) of kept predictions of a split by what C-F
(edges) makes of it (:mod:`lanegraph.metrics.edges`: the same kept lanes, assignment and super-edges): it
finds a ground-truth super-edge, it is a false positive, or it lies inside one super-lane (ignored). From
that table C-F (edges) at any threshold and for any scores is a few array operations, so
:func:`fit_fused` fits the fused rule's logistic weights (pairs that find a super-edge against false
positives; ignored pairs left out) and :func:`choose_threshold` picks the edge threshold with the best
C-F (edges) — on validation only: the test split is never looked at here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lanegraph.graph.edge_decoding import FEATURES, EdgeDecoding, fused_scores, pair_features
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.metrics.edges import EdgeMetrics

FOUND_NONE, INSIDE = -1, -2  # outcome codes besides a found super-edge's id (≥ 0)
#: Edge thresholds tried on validation.
THRESHOLDS = tuple(np.round(np.arange(0.01, 0.96, 0.01), 2).tolist())


@dataclass
class PairTable:
    """Every distinct ordered pair (i ≠ j) of kept predictions of a split.

    Attributes:
        features: (P, len(FEATURES)) the fused rule's features.
        outcome: (P,) the dataset-wide id of the super-edge the pair finds, :data:`FOUND_NONE` (a false
            positive under C-F (edges)) or :data:`INSIDE` (both ends on one super-lane: ignored).
        gt_edges: the split's ground-truth super-edges (recall's denominator).
    """

    features: np.ndarray
    outcome: np.ndarray
    gt_edges: int

    @property
    def head_probability(self) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-self.features[:, 0]))


def pair_table(predictions: list[LaneGraph], truths: list[LaneGraph], exist_threshold: float = 0.3) -> PairTable:
    """The :class:`PairTable` of a split's predictions (every query, every scored pair) and ground truths."""
    metrics = EdgeMetrics(exist_threshold)
    feats, outcomes, total = [], [], 0
    for pred, gt in zip(predictions, truths):
        kept, where, _, super_edges = metrics.assign(pred, gt)
        ids = {e: total + k for k, e in enumerate(sorted(super_edges))}
        total += len(ids)
        if len(kept) < 2:
            continue
        a, b = np.meshgrid(kept, kept, indexing="ij")
        pairs = np.stack([a.ravel(), b.ravel()], 1)
        pairs = pairs[pairs[:, 0] != pairs[:, 1]]
        pos = np.full(len(pred), -1)
        pos[kept] = np.arange(len(kept))
        sa, sb = where[pos[pairs[:, 0]]], where[pos[pairs[:, 1]]]
        out = np.array([ids.get((int(s), int(t)), FOUND_NONE) for s, t in zip(sa, sb)], np.int64)
        out[(sa >= 0) & (sa == sb)] = INSIDE
        feats.append(pair_features(pred, pairs))
        outcomes.append(out)
    width = len(FEATURES)
    return PairTable(np.concatenate(feats) if feats else np.zeros((0, width)),
                     np.concatenate(outcomes) if outcomes else np.zeros(0, np.int64), total)


def edge_f(table: PairTable, scores: np.ndarray, threshold: float) -> dict:
    """C-F (edges) of ``table`` when its pairs score ``scores`` (P,) and edges are those above ``threshold``:
    ``C-F``, ``C-P``, ``C-R``, ``tp``, ``fp``, ``fn`` (the epsilons of C-F (edges))."""
    use = (scores > threshold) & (table.outcome != INSIDE)
    found = table.outcome[use]
    tp = len(np.unique(found[found >= 0]))
    fp = int((found == FOUND_NONE).sum())
    fn = table.gt_edges - tp
    p, r = tp / (tp + fp + 1e-4), tp / (tp + fn + 1e-4)
    return {"C-F": 2 * p * r / (p + r + 0.001), "C-P": p, "C-R": r, "tp": tp, "fp": fp, "fn": fn}


def choose_threshold(table: PairTable, scores: np.ndarray, thresholds=THRESHOLDS) -> tuple[float, dict]:
    """The threshold of ``thresholds`` with the best C-F (edges) (the lowest of equals) and its counts."""
    best = max(thresholds, key=lambda t: (edge_f(table, scores, t)["C-F"], -t))
    return float(best), edge_f(table, scores, best)


def fit_fused(table: PairTable, l2: float = 1e-3, iterations: int = 50) -> np.ndarray:
    """Logistic weights (1 + len(FEATURES),) over ``table``'s pairs that are not ignored: label 1 where a
    pair finds a super-edge. Newton's method on the mean log loss with a small L2 penalty (not on the
    intercept), which keeps the weights finite where the features separate the labels."""
    use = table.outcome != INSIDE
    x = np.concatenate([np.ones((int(use.sum()), 1)), table.features[use]], axis=1)
    y = (table.outcome[use] >= 0).astype(np.float64)
    if not len(y) or y.min() == y.max():
        raise ValueError("fit_fused: the validation pairs need both outcomes (an edge found and a false one)")
    w = np.zeros(x.shape[1])
    penalty = np.full(x.shape[1], l2)
    penalty[0] = 0.0
    for _ in range(iterations):
        p = fused_scores(x[:, 1:], w)
        grad = x.T @ (p - y) / len(y) + penalty * w
        hess = (x * (p * (1 - p))[:, None]).T @ x / len(y) + np.diag(penalty + 1e-9)
        step = np.linalg.solve(hess, grad)
        w -= step
        if np.abs(step).max() < 1e-8:
            break
    return w


def choose_decoding(table: PairTable, chosen_on: str) -> tuple[EdgeDecoding, dict]:
    """The fused decoding fitted on ``table`` (validation) with its best threshold, and what the rules
    tried measure there: ``{rule: {"threshold":…, "C-F":…, …}}`` for the head's probability at 0.4, at its
    best threshold, and the fused rule at its best."""
    head = table.head_probability
    tried = {"probability at 0.4": {"threshold": 0.4, **edge_f(table, head, 0.4)}}
    t_head, at_head = choose_threshold(table, head)
    tried["probability, best threshold"] = {"threshold": t_head, **at_head}
    weights = fit_fused(table)
    t_fused, at_fused = choose_threshold(table, fused_scores(table.features, weights))
    tried["fused"] = {"threshold": t_fused, **at_fused}
    decoding = EdgeDecoding("fused", tuple(float(w) for w in weights), t_fused, chosen_on=chosen_on,
                            metrics={"validation C-F (edges)": round(at_fused["C-F"], 4),
                                     "validation C-R": round(at_fused["C-R"], 4)})
    return decoding, tried
