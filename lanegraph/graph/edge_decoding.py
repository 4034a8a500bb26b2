"""Edge decoding: the score of an edge i → j from everything the model says about the pair, not only the
association head's probability.

Every method's graph (Ours, STSU, STETR, PostMerge) lists its lanes with an existence probability and
every scored ordered pair with the head's edge probability p_ij. The head sees the pair's features only,
never where the two curves lie, and ignores whether the lanes exist: most of its false edges have an end
on no lane. The ``fused`` rule scores a pair (i ≠ j) by a logistic model over

- ``logit p_ij``, ``logit p_ji`` — the head's evidence for the pair and for its reverse;
- ``logit e_i``, ``logit e_j`` — both lanes' existence;
- where j starts seen from i's end (metres, cam-ground BEV, in units of s = :data:`GAP_SCALE_M`): the
  gap g = |P0(j) − P2(i)|, its part along i's end tangent (``ahead``: positive when j starts beyond i's
  end) and across it (``aside``, unsigned), the distance from i's end to the nearest of 20 samples of
  curve j and from j's start to the nearest of curve i's (predicted lanes of a junction overlap or fall
  short of it more often than they touch);
- the cosine of the angle between i's end tangent (P2 − P1) and j's start tangent (P1 − P0).

score_ij = σ(w · [1, features]). A distance d enters as −d / s, so its weight w makes a soft kernel
exp(−w d / s) on the odds of an edge, of scale s / w metres. The weights and the decision threshold are chosen on validation
predictions (:mod:`lanegraph.experiments.edge_decoding_fit`) per method and travel in a checkpoint's
metadata (``edge_decoding``); ``probability`` is the head's probability as is (release 0.2's rule).
The fused rule scores self-pairs (i, i) by the same model: a lane's end is far from its own start, so
they score low. (They join no two lanes: C-F (edges) and a decided graph ignore them; STSU's C-F counts
one above the threshold as correct, so keeping the head's probability against a lower fused threshold
would pay that metric for nothing.)

**End snapping** (optional, after the decision): where a decided edge's end of i and start of j are
apart, both move to their mean weighted by the lanes' existence (a lane with several decided
neighbours at one end moves to the mean of those targets), so the decided graph touches where it
connects.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from lanegraph.errors import InputError
from lanegraph.graph.lane_graph import LaneGraph

RULES = ("probability", "fused")
#: The gap kernels' unit: the weights fitted on validation say how fast the score falls with the gap.
GAP_SCALE_M = 5.0
FEATURES = ("logit p_ij", "logit p_ji", "logit e_i", "logit e_j", "-gap/s", "ahead/s", "-aside/s",
            "-end_i to curve j/s", "-start_j to curve i/s", "cos heading")
CURVE_SAMPLES = 20  # samples of a curve for the distances to it
_EPS = 1e-6


@dataclass(frozen=True)
class EdgeDecoding:
    """How a graph's edges are scored and decided.

    Attributes:
        rule: "probability" (the head's p_ij) or "fused" (the logistic model of the module docstring).
        weights: fused only: intercept, then one weight per :data:`FEATURES`.
        edge_threshold: a pair is an edge when its score is above it (strictly).
        exist_threshold: a lane is kept when its existence is above it (strictly).
        snap_ends: move decided edges' ends together (module docstring).
        chosen_on: where the values come from (e.g. the validation run that chose them), for the record.
    """

    rule: str = "probability"
    weights: tuple[float, ...] = ()
    edge_threshold: float = 0.4
    exist_threshold: float = 0.3
    snap_ends: bool = False
    chosen_on: str = "release 0.2's rule (the head's probability above 0.4)"
    metrics: dict = field(default_factory=dict, compare=False)  # what the choice measured on validation

    def __post_init__(self) -> None:
        if self.rule not in RULES:
            raise InputError(f"edge_decoding.rule: expected one of {', '.join(RULES)}, got {self.rule!r}")
        if self.rule == "fused" and len(self.weights) != len(FEATURES) + 1:
            raise InputError(f"edge_decoding.weights: the fused rule needs {len(FEATURES) + 1} numbers "
                             f"(intercept and {', '.join(FEATURES)}), got {len(self.weights)}")
        if not all(np.isfinite(w) and abs(w) < 1e6 for w in self.weights):
            raise InputError("edge_decoding.weights: expected finite numbers of magnitude below 1e6")
        for name in ("edge_threshold", "exist_threshold"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v < 1.0:
                raise InputError(f"edge_decoding.{name}: expected a number in [0, 1), got {v!r}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["weights"] = list(self.weights)
        return d

    @classmethod
    def from_dict(cls, data: object, source: str = "edge_decoding") -> "EdgeDecoding":
        """Parse a checkpoint's ``metadata.edge_decoding`` (unknown keys refused, naming ``source``)."""
        if not isinstance(data, dict):
            raise InputError(f"{source}: expected an object")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"{source}.{unknown[0]}: unknown key (known: {', '.join(sorted(known))})")
        values = dict(data)
        if "weights" in values:
            w = values["weights"]
            if not isinstance(w, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in w):
                raise InputError(f"{source}.weights: expected a list of numbers")
            values["weights"] = tuple(float(x) for x in w)
        try:
            return cls(**values)
        except InputError as e:
            raise InputError(f"{source}: {e}") from None

    @classmethod
    def of_checkpoint(cls, metadata: dict, method: str = "model", source: str = "checkpoint") -> "EdgeDecoding":
        """The decoding a checkpoint's metadata names for ``method`` ("model" or "postmerge": a single-frame
        checkpoint's graphs merged by PostMerge are other graphs) under ``edge_decoding``, else the head's
        probability at 0.4 (release 0.2's rule)."""
        table = metadata.get("edge_decoding")
        if table is None:
            return cls()
        if not isinstance(table, dict):
            raise InputError(f"{source}: metadata.edge_decoding: expected an object keyed by method")
        if method not in table:
            return cls()
        return cls.from_dict(table[method], f"{source}: metadata.edge_decoding.{method}")

    def but(self, **changes) -> "EdgeDecoding":
        """This decoding with some fields changed (the command line's overrides)."""
        return dataclasses.replace(self, **changes)


#: ``--edges`` on the command line: the checkpoint's decoding, or the head's probability (release 0.2's rule).
EDGE_CHOICES = ("checkpoint", "head")


def resolve_decoding(metadata: dict, method: str = "model", edges: str = "checkpoint",
                     edge_threshold: float | None = None, snap: bool | None = None,
                     source: str = "checkpoint") -> EdgeDecoding:
    """The decoding a command uses: the checkpoint's for ``method`` (``edges`` "checkpoint") or the head's
    probability ("head"), with the command line's ``edge_threshold`` and ``snap`` where given."""
    if edges not in EDGE_CHOICES:
        raise InputError(f"--edges: expected one of {', '.join(EDGE_CHOICES)}, got {edges!r}")
    decoding = EdgeDecoding.of_checkpoint(metadata, method, source) if edges == "checkpoint" else EdgeDecoding()
    changes: dict = {}
    if edge_threshold is not None:
        changes["edge_threshold"] = edge_threshold
    if snap is not None:
        changes["snap_ends"] = snap
    return decoding.but(**changes) if changes else decoding


def _logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, _EPS, 1 - _EPS)
    return np.log(p) - np.log1p(-p)


def _end_tangents(cp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit start and end tangents (N, 2) of quadratic Beziers (N, 3, 2) (the chord where a leg is zero)."""
    chord = cp[:, 2] - cp[:, 0]
    start, end = cp[:, 1] - cp[:, 0], cp[:, 2] - cp[:, 1]
    start = np.where((np.linalg.norm(start, axis=1) > 1e-9)[:, None], start, chord)
    end = np.where((np.linalg.norm(end, axis=1) > 1e-9)[:, None], end, chord)
    unit = lambda v: v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-9)
    return unit(start), unit(end)


def pair_features(graph: LaneGraph, pairs: np.ndarray | None = None) -> np.ndarray:
    """The fused rule's features (E, len(FEATURES)) of ``pairs`` (E, 2) (default: the graph's scored edges),
    in :data:`FEATURES`'s order."""
    from lanegraph.geometry.bezier import evaluate_bezier

    pairs = graph.edges if pairs is None else np.asarray(pairs, np.int64).reshape(-1, 2)
    if not len(pairs):
        return np.zeros((0, len(FEATURES)))
    i, j = pairs[:, 0], pairs[:, 1]
    cp, e = graph.control_points, graph.scores
    start, end = _end_tangents(cp)
    d = cp[j, 0] - cp[i, 2]  # (E, 2): i's end → j's start
    ahead = (d * end[i]).sum(1)
    aside = np.abs(d[:, 0] * end[i, 1] - d[:, 1] * end[i, 0])
    pts = evaluate_bezier(cp, CURVE_SAMPLES)  # (N, 20, 2)
    end_to_j = np.linalg.norm(pts[j] - cp[i, 2][:, None], axis=2).min(1)
    start_to_i = np.linalg.norm(pts[i] - cp[j, 0][:, None], axis=2).min(1)
    s = GAP_SCALE_M
    table = _probability_table(graph)  # once: the pair's probability and its reverse's both read it
    return np.stack([_logit(table[i, j]), _logit(table[j, i]),
                     _logit(e[i]), _logit(e[j]), -np.linalg.norm(d, axis=1) / s, ahead / s, -aside / s,
                     -end_to_j / s, -start_to_i / s, (end[i] * start[j]).sum(1)], axis=1)


def _probability_table(graph: LaneGraph) -> np.ndarray:
    """The head's probability of every ordered pair (N, N) (0 where the graph does not score it)."""
    n = len(graph)
    table = np.zeros((n, n))
    if len(graph.edges):
        table[graph.edges[:, 0], graph.edges[:, 1]] = graph.edge_scores
    return table


def fused_scores(features: np.ndarray, weights: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """σ(w0 + features · w[1:]) (E,) for ``features`` (E, len(FEATURES))."""
    w = np.asarray(weights, np.float64)
    z = w[0] + features @ w[1:]
    return 1.0 / (1.0 + np.exp(-np.clip(z, -50, 50)))


def decode_edges(graph: LaneGraph, decoding: EdgeDecoding) -> LaneGraph:
    """``graph`` with every scored pair rescored by ``decoding``'s rule, and, with ``snap_ends``, the decided
    edges' ends moved together. Lanes and pairs stay as they are,
    so the graph still lists every pair; decide it with :func:`decided_graph`."""
    out = graph
    if decoding.rule == "fused" and len(graph.edges):
        scores = fused_scores(pair_features(graph, graph.edges), decoding.weights)
        out = dataclasses.replace(graph, edge_scores=scores, extras=dict(graph.extras))
    if decoding.snap_ends:
        out = snap_ends(out, decoding.exist_threshold, decoding.edge_threshold)
    return out


def decided_graph(graph: LaneGraph, decoding: EdgeDecoding) -> LaneGraph:
    """The decision a user acts on: lanes above the existence threshold and, among them, the edges
    (no self-pairs) above the edge threshold, both recorded in the graph's extra key ``decided``."""
    kept = graph.decided(decoding.exist_threshold, decoding.edge_threshold)
    kept.extras["decided"] = {"exist_above": decoding.exist_threshold, "edge_above": decoding.edge_threshold,
                              "edge_rule": decoding.rule}
    return kept


def decide_graph(graph: LaneGraph, decoding: EdgeDecoding) -> LaneGraph:
    """A model's raw graph (every query, every pair with the head's probability) rescored by ``decoding``
    and decided: :func:`decode_edges` then :func:`decided_graph`, what ``lanegraph predict`` writes."""
    return decided_graph(decode_edges(graph, decoding), decoding)


def snap_ends(graph: LaneGraph, exist_threshold: float, edge_threshold: float) -> LaneGraph:
    """Move the ends of every decided edge i → j (i ≠ j, both lanes kept, score above the threshold)
    together: the end of i and the start of j to their existence-weighted mean; an end with several
    decided edges to the mean of its targets. Other lanes and all scores are unchanged."""
    keep = graph.scores > exist_threshold
    if not len(graph.edges):
        return graph
    i, j = graph.edges[:, 0], graph.edges[:, 1]
    use = (i != j) & (graph.edge_scores > edge_threshold) & keep[i] & keep[j]
    if not use.any():
        return graph
    i, j = i[use], j[use]
    cp = graph.control_points.copy()
    wi, wj = graph.scores[i][:, None], graph.scores[j][:, None]
    target = (wi * cp[i, 2] + wj * cp[j, 0]) / np.maximum(wi + wj, 1e-12)  # (E, 2)
    n = len(graph)
    ends, starts = np.zeros((n, 2)), np.zeros((n, 2))
    n_end, n_start = np.bincount(i, minlength=n), np.bincount(j, minlength=n)
    np.add.at(ends, i, target)
    np.add.at(starts, j, target)
    moved_end, moved_start = n_end > 0, n_start > 0
    cp[moved_end, 2] = ends[moved_end] / n_end[moved_end, None]
    cp[moved_start, 0] = starts[moved_start] / n_start[moved_start, None]
    return dataclasses.replace(graph, control_points=cp, extras=dict(graph.extras))
