"""C-F (edges): a connectivity score that counts only real edges, to read beside STSU's C-F.

Why: STSU's C-F (:mod:`lanegraph.metrics.stsu`) counts a predicted pair (i, j) as correct when i and j
are assigned to the *same* ground-truth lane, so predicting duplicates and linking them scores high —
a sample with no ground-truth edge at all can reach C-F ≈ 1. The strict variant
(:mod:`lanegraph.metrics.strict`) matches one-to-one, so every duplicate and every lane the label
fitter split in two costs it, and it gives nearly every model a few per cent. This score sits between:
duplicates are allowed and cost nothing, but only edges between different lanes earn anything.

Definition (docs/metrics.md, "C-F (edges)"):

1. **Kept predictions**: existence score > ``exist_thresh`` (0.3). **Predicted edges**: distinct ordered
   pairs (i, j), i ≠ j, of kept predictions with edge probability > ``assoc_thresh`` (0.4); self-pairs
   never count, an edge listed twice counts once.
2. **Continuation chains**: a ground-truth edge g → h (g ≠ h) where g has exactly one successor, h has
   exactly one predecessor (self-loops not counted) and the curves join smoothly — the angle between
   g's end tangent and h's start tangent, in metres, is < ``joint_angle_deg`` (30°) — joins g and h
   into one **super-lane** (how the label fitter splits one bent map lane into pieces). Super-lanes are
   the connected components of that relation (each a path or a ring of pieces, in chain order).
   **Super-edges**: the distinct pairs (S(g), S(h)) of a ground-truth edge g → h with S(g) ≠ S(h).
   Tangents of a quadratic Bezier: end P2 − P1, start P1 − P0 (P2 − P0 where that is zero; a curve of
   one point joins nothing).
3. **Assignment**: the distance between a kept prediction and a ground-truth lane is the symmetric
   mean nearest-point distance of their 100 curve samples in STSU's normalised BEV,
   (mean_a min_b |a − b| + mean_b min_a |a − b|) / 2. Candidates are every ground-truth lane and, for
   a super-lane of several pieces, every run of consecutive pieces (its samples are the union of the
   pieces' samples), so that one prediction spanning a split lane is not left unassigned. Each
   prediction goes to the nearest candidate if that distance is ≤ ``gate`` (0.05 ≈ 2.5 m), else it is
   unassigned; its super-lane is the candidate's. Many predictions may share one (duplicates).
4. **Counting**, per predicted edge (i, j): both assigned to the same super-lane → ignored (earns
   nothing, costs nothing); both assigned and S(i) → S(j) a super-edge → that super-edge is found;
   otherwise (an unassigned end, or no such super-edge) → a false positive. TP = distinct super-edges
   found (one found by several predicted edges counts once; the others are ignored), FN = super-edges
   not found, FP as said. A sample without ground-truth lanes makes every predicted edge an FP.
5. Summed over the dataset: C-P = TP/(TP + FP + 1e-4), C-R = TP/(TP + FN + 1e-4),
   C-F = 2·C-P·C-R/(C-P + C-R + 0.001) — the epsilons of :func:`~lanegraph.metrics.definitions.summarize`.

A ground truth whose super-lane has more than :data:`MAX_CHAIN_LANES` pieces is refused (step 3 makes
every run of a chain a candidate), like a sample above the lane limit (docs/metrics.md, "Limits").

Read beside it, on the same kept predictions, assignment and super-edges (:class:`EdgeMatch`):

- **Edge AP** (:class:`EdgeAP`): no edge threshold. Every distinct listed pair (i, j), i ≠ j, of kept
  predictions (its highest listed probability, 0 included) is ranked by probability, pooled over the
  dataset. A pair is a TP when it finds a super-edge that no higher-ranked pair of its sample found,
  ignored when that super-edge was found already or both ends lie on one super-lane, else an FP.
  Recall is over every ground-truth super-edge; AP = Σ_k P_k · (R_k − R_{k−1}) at the ranks where
  recall grows (non-interpolated, as sklearn's ``average_precision_score``), pairs of one probability
  (as float32) forming one group whose precision and recall are taken at its end.
- **The ceiling** (:class:`EdgeCeiling`): a perfect edge decision on the model's own lanes — a
  super-edge (s, t) is found when some kept prediction is assigned to s and some to t; no FP.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import cached_property

import numpy as np

from lanegraph.errors import InputError
from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.metrics.definitions import (
    SHARED_BLOCKS,
    check_lane_count,
    check_shared_distances,
    curve_samples,
    kept_pair_distances,
    pair_distances,
    row_blocks,
)

# Lanes continuing one another in one chain (a super-lane) that C-F (edges) scores: every run of consecutive
# pieces is a candidate, so the work grows with the cube of a chain's length; a real chain has a few pieces.
MAX_CHAIN_LANES = 64


def _tangents(cp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end tangent directions (N, 2) of quadratic Beziers (N, 3, 2), with the chord P2 − P0 where
    the control-polygon leg is zero."""
    chord = cp[:, 2] - cp[:, 0]
    start, end = cp[:, 1] - cp[:, 0], cp[:, 2] - cp[:, 1]
    start = np.where((np.linalg.norm(start, axis=1) > 1e-9)[:, None], start, chord)
    end = np.where((np.linalg.norm(end, axis=1) > 1e-9)[:, None], end, chord)
    return start, end


def super_lanes(gt: LaneGraph, joint_angle_deg: float = 30.0,
                source: str = "ground truth") -> tuple[list[list[int]], list[bool], np.ndarray, set]:
    """Ground truth → (super-lanes as lists of lane indices in chain order, whether each is a ring (its
    last piece continues into its first), the super-lane of every lane (G,), super-edges as a set of
    (s, t) super-lane pairs), as step 2 of the module docstring says. A super-lane of more than
    :data:`MAX_CHAIN_LANES` pieces is refused (InputError naming ``source`` and the sample)."""
    groups, rings, of, codes = _super_lanes(gt, joint_angle_deg, source)
    n = max(len(groups), 1)
    return groups, rings, of, {(int(c // n), int(c % n)) for c in codes}


def check_chains(gt: LaneGraph, joint_angle_deg: float = 30.0, source: str = "ground truth") -> None:
    """Refuse a ground truth with a super-lane of more than :data:`MAX_CHAIN_LANES` pieces: one InputError
    naming ``source`` and the sample."""
    _super_lanes(gt, joint_angle_deg, source)


def _super_lanes(gt: LaneGraph, joint_angle_deg: float, source: str) -> tuple[list[list[int]], list[bool], np.ndarray,
                                                                                np.ndarray]:
    """:func:`super_lanes` with the super-edges as sorted distinct codes s · S + t (S super-lanes): arrays,
    not sets of tuples, as a sample may list up to G² edges."""
    n = len(gt)
    e = gt.edges[gt.edges[:, 0] != gt.edges[:, 1]]
    codes = np.unique(e[:, 0] * max(n, 1) + e[:, 1])  # distinct edges in (a, b) order
    ea, eb = codes // max(n, 1), codes % max(n, 1)
    n_succ, n_pred = np.bincount(ea, minlength=n), np.bincount(eb, minlength=n)
    start, end = _tangents(gt.control_points)
    cos_limit = np.cos(np.radians(joint_angle_deg))
    nxt = {}  # chain successor: at most one per lane, and each lane has at most one chain predecessor
    single = (n_succ[ea] == 1) & (n_pred[eb] == 1)  # at most one such edge per lane
    for a, b in zip(ea[single].tolist(), eb[single].tolist()):
        u, v = end[a], start[b]
        nu, nv = np.linalg.norm(u), np.linalg.norm(v)
        if nu > 1e-9 and nv > 1e-9 and float(u @ v) / (nu * nv) > cos_limit:  # angle < joint_angle_deg
            nxt[a] = b
    prv = {b: a for a, b in nxt.items()}
    of = np.full(n, -1)
    groups: list[list[int]] = []
    for first in [k for k in range(n) if k not in prv] + list(range(n)):  # paths from their head, then rings
        if of[first] >= 0:
            continue
        run, k = [], first
        while k is not None and of[k] < 0:
            of[k] = len(groups)
            run.append(k)
            k = nxt.get(k)
        if len(run) > MAX_CHAIN_LANES:
            raise InputError(f"{source}: sample {gt.sample_id!r}: {len(run)} lanes continue one another in one chain, "
                             f"above the limit of {MAX_CHAIN_LANES} that C-F (edges) scores (docs/metrics.md)")
        groups.append(run)
    rings = [len(g) > 1 and nxt.get(g[-1]) == g[0] for g in groups]
    sa, sb = of[ea], of[eb]
    apart = sa != sb
    return groups, rings, of, np.unique(sa[apart] * max(len(groups), 1) + sb[apart])


def _runs(group: list[int], ring: bool) -> list[list[int]]:
    """Runs of consecutive pieces of one super-lane of several pieces (single pieces excluded: they are
    candidates on their own); a ring's runs wrap around, the whole ring once."""
    n = len(group)
    if n < 2:
        return []
    if not ring:
        return [group[i:j] for i in range(n) for j in range(i + 2, n + 1)]
    return [[group[(i + k) % n] for k in range(length)] for length in range(2, n) for i in range(n)] + [group]


@dataclass
class EdgeOutcomes:
    """Counts of what became of predicted edges under C-F (edges)'s rules (:meth:`EdgeMetrics.outcomes`);
    ``+`` adds two sample sets' counts. Every distinct predicted edge between kept predictions is one of:
    ``found`` (it joins two lanes along a ground-truth super-edge), ``reversed`` (the super-edge runs the
    other way), ``unconnected`` (both ends on lanes, no edge between them), ``unassigned_end`` (an end on
    no lane: further than the gate from all) or ``inside`` (both ends on one super-lane: ignored)."""

    samples: int = 0
    kept: int = 0  # kept predictions
    kept_assigned: int = 0  # … within the gate of some lane
    gt_edges: int = 0  # ground-truth super-edges
    predicted: int = 0  # distinct predicted edges between kept predictions
    found: int = 0
    found_distinct: int = 0  # super-edges found (TP): several predicted edges may find one
    reversed: int = 0
    unconnected: int = 0
    unassigned_end: int = 0
    inside: int = 0

    def __add__(self, other: EdgeOutcomes) -> EdgeOutcomes:
        return EdgeOutcomes(**{f.name: getattr(self, f.name) + getattr(other, f.name) for f in fields(self)})

    @property
    def false_positives(self) -> int:
        return self.unassigned_end + self.unconnected + self.reversed


# What a ranked pair is to Edge AP (:attr:`RankedEdges.outcomes`).
PAIR_FP, PAIR_TP, PAIR_IGNORED = 0, 1, -1


@dataclass(frozen=True, eq=False)  # arrays: no field-wise ==
class RankedEdges:
    """One sample's distinct listed pairs of kept predictions as Edge AP ranks them
    (:meth:`EdgeMatch.ranked`): int8 and float32 to keep a dataset's millions of pairs small."""

    scores: np.ndarray  # (E,) float32 edge probability of each pair
    outcomes: np.ndarray  # (E,) int8: PAIR_TP, PAIR_FP or PAIR_IGNORED
    gt_edges: int  # the sample's ground-truth super-edges (recall's denominator, reachable or not)


@dataclass(frozen=True, eq=False)
class EdgeMatch:
    """One sample under steps 1–3 of the definition (:meth:`EdgeMetrics.match`), every listed pair kept
    whatever its probability; the edge metrics count from it without looking at the graphs again."""

    kept: np.ndarray  # (P,) indices of the kept predictions among the predicted lanes
    where: np.ndarray  # (P,) super-lane of each kept prediction, −1 where unassigned (beyond the gate)
    groups: list[list[int]]  # super-lanes: ground-truth lane indices in chain order
    lane_super: np.ndarray  # (G,) super-lane of each ground-truth lane
    super_edges: np.ndarray  # (K,) sorted distinct codes s · n_super + t of the super-edges (s, t)
    pairs: np.ndarray  # (E, 2) distinct (i, j), i ≠ j, as positions in ``kept``, sorted
    pair_scores: np.ndarray  # (E,) each pair's edge probability (the highest of its listings)

    @property
    def n_super(self) -> int:
        """The base of the super-edge codes (the super-lanes, at least 1)."""
        return max(len(self.groups), 1)

    @cached_property  # the edge metrics of one sample each ask for it
    def classified(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step 4 for every pair (E,): (its code S(i) · n_super + S(j), meaningful where ``found``; inside one
        super-lane; found (S(i) → S(j) a super-edge); reversed (S(j) → S(i) one, not found))."""
        sa, sb = self.where[self.pairs[:, 0]], self.where[self.pairs[:, 1]]
        both = (sa >= 0) & (sb >= 0)
        inside = both & (sa == sb)  # duplicates or pieces of one lane linked: ignored
        code, back = sa * self.n_super + sb, sb * self.n_super + sa
        found = both & ~inside & np.isin(code, self.super_edges)
        reversed_ = both & ~inside & ~found & np.isin(back, self.super_edges)
        return code, inside, found, reversed_

    def outcomes(self, assoc_thresh: float) -> EdgeOutcomes:
        """C-F (edges)'s count of the pairs above ``assoc_thresh`` (the predicted edges)."""
        code, inside, found, reversed_ = self.classified
        use = self.pair_scores > assoc_thresh
        both = use & (self.where[self.pairs[:, 0]] >= 0) & (self.where[self.pairs[:, 1]] >= 0)
        hit = use & found
        return EdgeOutcomes(samples=1, kept=len(self.kept), kept_assigned=int((self.where >= 0).sum()),
                            gt_edges=len(self.super_edges), predicted=int(use.sum()), found=int(hit.sum()),
                            found_distinct=len(np.unique(code[hit])), reversed=int((use & reversed_).sum()),
                            unconnected=int((both & ~inside & ~found & ~reversed_).sum()),
                            unassigned_end=int((use & ~both).sum()), inside=int((use & inside).sum()))

    def ranked(self) -> RankedEdges:
        """Every pair with its outcome for Edge AP: of the pairs finding one super-edge, the most probable
        is the TP and the others are ignored (whichever of equals: they fall in one group of the ranking)."""
        code, inside, found, _ = self.classified
        scores = self.pair_scores.astype(np.float32)
        outcomes = np.where(inside, PAIR_IGNORED, PAIR_FP).astype(np.int8)
        hits = np.nonzero(found)[0]
        hits = hits[np.argsort(-scores[hits], kind="stable")]
        outcomes[hits] = PAIR_IGNORED
        outcomes[hits[np.unique(code[hits], return_index=True)[1]]] = PAIR_TP  # the first of each super-edge
        return RankedEdges(scores, outcomes, len(self.super_edges))

    def ceiling(self) -> tuple[int, int]:
        """(tp, fn) of a perfect edge decision on these lanes: a super-edge (s, t) is found when some kept
        prediction is assigned to s and some to t."""
        on = np.zeros(self.n_super, bool)
        on[self.where[self.where >= 0]] = True
        found = int((on[self.super_edges // self.n_super] & on[self.super_edges % self.n_super]).sum())
        return found, len(self.super_edges) - found


class EdgeMetrics:
    """Accumulate :meth:`update` over samples, then :meth:`compute` (or sum :meth:`counters`)."""

    def __init__(self, exist_thresh: float = 0.3, assoc_thresh: float = 0.4, gate: float = 0.05,
                 joint_angle_deg: float = 30.0, grid: BEVGrid = TARGET_GRID) -> None:
        self.exist_thresh, self.assoc_thresh, self.gate = exist_thresh, assoc_thresh, gate
        self.joint_angle_deg, self.grid = joint_angle_deg, grid
        self.tp = self.fp = self.fn = self.samples = 0

    def assign(self, pred: LaneGraph, gt: LaneGraph) -> tuple[np.ndarray, np.ndarray, list[list[int]], set]:
        """(kept prediction indices (P,), the super-lane of each kept prediction or −1 (P,), super-lanes,
        super-edges) for one sample."""
        kept, where, groups, _, codes = self._assign(pred, gt)
        n = max(len(groups), 1)
        return kept, where, groups, {(int(c // n), int(c % n)) for c in codes}

    def _assign(self, pred: LaneGraph, gt: LaneGraph, distances: tuple[np.ndarray, np.ndarray] | None = None
                ) -> tuple[np.ndarray, np.ndarray, list[list[int]], np.ndarray, np.ndarray]:
        """:meth:`assign` with the super-lane of every ground-truth lane (G,) before the super-edges, and
        these as codes (:func:`_super_lanes`)."""
        check_lane_count(len(pred), pred.sample_id, "predictions")
        check_lane_count(len(gt), gt.sample_id, "ground truth")
        kept = np.nonzero(pred.scores > self.exist_thresh)[0]
        groups, rings, of, s_codes = _super_lanes(gt, self.joint_angle_deg, "ground truth")
        where = np.full(len(kept), -1)
        if not (len(kept) and len(gt)):
            return kept, where, groups, of, s_codes
        n_g = len(gt)
        if distances is None:
            distances = kept_pair_distances(pred, gt, self.exist_thresh, self.grid)
        if distances is not None:
            check_shared_distances(distances, len(kept), n_g)
        else:
            pp, gp = curve_samples(pred.control_points[kept], self.grid), curve_samples(gt.control_points, self.grid)
        # Predictions in blocks whose distances to every lane fit in memory (a run needs all of its lanes):
        # one block up to SHARED_BLOCKS pair blocks, so shared distances are the block's. Each prediction's nearest
        # candidate is kept as the candidates come (the first of equals, as argmin).
        blocks = [slice(0, len(kept))] if distances is not None else \
            row_blocks(len(kept), n_g, scale=SHARED_BLOCKS)
        for rows in blocks:  # (p, G, 100) twice
            a2b, b2a = distances if distances is not None else pair_distances(pp[rows], gp)
            cost = (a2b.mean(-1) + b2a.mean(-1)) / 2  # (p, G): every lane on its own
            best = cost.argmin(axis=1)
            best_cost, owner = cost[np.arange(len(cost)), best], of[best]
            for s, (group, ring) in enumerate(zip(groups, rings)):
                for run in _runs(group, ring):
                    d = (a2b[:, run].min(axis=1).mean(-1) + b2a[:, run].mean(axis=(1, 2))) / 2  # (p,)
                    nearer = d < best_cost
                    best_cost[nearer], owner[nearer] = d[nearer], s
            ok = best_cost <= self.gate
            where[rows][ok] = owner[ok]
        return kept, where, groups, of, s_codes

    def match(self, pred: LaneGraph, gt: LaneGraph,
              distances: tuple[np.ndarray, np.ndarray] | None = None) -> EdgeMatch:
        """Steps 1–3 of the definition for one sample (every listed pair, whatever its probability): what
        C-F (edges), :class:`EdgeAP`, :class:`EdgeCeiling` and the distance bands count from. ``distances``:
        this sample's :func:`~lanegraph.metrics.definitions.kept_pair_distances` where the caller formed
        them already (else formed here)."""
        kept, where, groups, of, s_codes = self._assign(pred, gt, distances)
        pos = np.full(len(pred), -1)
        pos[kept] = np.arange(len(kept))
        a, b = pos[pred.edges[:, 0]], pos[pred.edges[:, 1]]
        use = (a != b) & (a >= 0) & (b >= 0)
        n = max(len(kept), 1)
        code, score = a[use] * n + b[use], pred.edge_scores[use]
        # One row per distinct pair (an edge listed twice is one), with its highest probability: the pair is
        # predicted at a threshold when any of its listings is, as C-F (edges) counts it.
        order = np.lexsort((-score, code))
        first = np.unique(code[order], return_index=True)[1]
        pick = order[first]
        pairs = np.stack([code[pick] // n, code[pick] % n], axis=1).reshape(-1, 2)
        return EdgeMatch(kept, where, groups, of, s_codes, pairs, score[pick])

    def update(self, pred: LaneGraph, gt: LaneGraph, distances: tuple[np.ndarray, np.ndarray] | None = None,
               match: EdgeMatch | None = None) -> None:
        """Add one sample: a predicted and a ground-truth graph in the same cam-ground frame (metres).
        ``distances``: this sample's :func:`~lanegraph.metrics.definitions.kept_pair_distances` where the
        caller formed them already (else formed here); ``match``: its :meth:`match` where the caller has it
        (then neither graph is looked at again)."""
        o = (self.match(pred, gt, distances) if match is None else match).outcomes(self.assoc_thresh)
        self.samples += 1
        self.tp += o.found_distinct
        self.fp += o.false_positives
        self.fn += o.gt_edges - o.found_distinct

    def outcomes(self, pred: LaneGraph, gt: LaneGraph,
                 distances: tuple[np.ndarray, np.ndarray] | None = None) -> EdgeOutcomes:
        """What became of each predicted edge of one sample (and of each kept prediction): what
        :meth:`update` counts (TP ``found_distinct``, FP ``false_positives``), by outcome."""
        return self.match(pred, gt, distances).outcomes(self.assoc_thresh)

    def ranked(self, pred: LaneGraph, gt: LaneGraph,
               distances: tuple[np.ndarray, np.ndarray] | None = None) -> RankedEdges:
        """One sample's pairs as :class:`EdgeAP` ranks them (:meth:`EdgeMatch.ranked`)."""
        return self.match(pred, gt, distances).ranked()

    def counters(self) -> list[float]:
        """(tp, fp, fn, samples): the counters of several sample sets add up to those of their union, and
        :func:`summarize_edge_counters` turns any such sum into the metrics."""
        return [float(self.tp), float(self.fp), float(self.fn), float(self.samples)]

    def compute(self) -> dict:
        return summarize_edge_counters(self.counters())


def summarize_edge_counters(counters) -> dict:
    """:meth:`EdgeMetrics.counters` (or a sum of them) → "C-F", "C-P", "C-R", "tp", "fp", "fn",
    "gt_edges" (super-edges, tp + fn) and "samples"."""
    c = np.asarray(counters, dtype=np.float64)
    if c.shape != (4,):
        raise ValueError(f"expected 4 counters, got shape {c.shape}")
    tp, fp, fn, samples = (int(x) for x in c)
    cp = tp / (tp + fp + 1e-4)
    cr = tp / (tp + fn + 1e-4)
    return {"C-F": 2 * cp * cr / (cp + cr + 0.001), "C-P": cp, "C-R": cr, "tp": tp, "fp": fp, "fn": fn,
            "gt_edges": tp + fn, "samples": samples}


def edge_average_precision(scores: np.ndarray, is_tp: np.ndarray, gt_edges: int) -> float:
    """Edge AP of ranked pairs: scores (E,) and whether each is a TP (E,) bool, ignored pairs left out,
    recall over ``gt_edges``. AP = Σ_k P_k · (R_k − R_{k−1}) over groups of equal score, most probable
    first, P and R taken after each whole group (so the order inside a tie changes nothing); 0 where
    there is no super-edge or no pair."""
    if gt_edges <= 0 or not len(scores):
        return 0.0
    order = np.argsort(-scores, kind="stable")  # one sort of the dataset's pairs
    s, tp = scores[order], np.cumsum(is_tp[order])
    ends = np.append(np.nonzero(s[1:] != s[:-1])[0], len(s) - 1)  # each group's last rank
    tp_at = tp[ends]
    gain = np.diff(tp_at, prepend=0) / gt_edges  # R_k − R_{k−1}: nonzero only where a group holds a TP
    return float((tp_at / (ends + 1) * gain).sum())


class EdgeAP:
    """Edge AP (module docstring) over samples: :meth:`update` (or :meth:`add` a sample's
    :class:`RankedEdges`), then :meth:`compute`. ``a + b`` pools two sample sets' pairs (their union's AP:
    AP itself does not add up, the records do)."""

    def __init__(self, exist_thresh: float = 0.3, gate: float = 0.05, joint_angle_deg: float = 30.0,
                 grid: BEVGrid = TARGET_GRID) -> None:
        self.rules = EdgeMetrics(exist_thresh, gate=gate, joint_angle_deg=joint_angle_deg, grid=grid)
        self.records: list[RankedEdges] = []  # one a sample; concatenated (and sorted) once, in compute

    def update(self, pred: LaneGraph, gt: LaneGraph, distances: tuple[np.ndarray, np.ndarray] | None = None,
               match: EdgeMatch | None = None) -> None:
        """Add one sample (graphs in the cam-ground frame, metres; ``distances`` and ``match`` as
        :meth:`EdgeMetrics.update` takes them)."""
        self.add((self.rules.match(pred, gt, distances) if match is None else match).ranked())

    def add(self, ranked: RankedEdges) -> None:
        self.records.append(ranked)

    def __add__(self, other: EdgeAP) -> EdgeAP:
        out = EdgeAP()
        out.rules, out.records = self.rules, self.records + other.records
        return out

    def compute(self) -> dict:
        """"AP", "gt_edges" (recall's denominator), "pairs" (ranked), "tp", "fp", "ignored" (pairs by
        outcome; tp is the super-edges some pair finds) and "samples"."""
        scores = np.concatenate([r.scores for r in self.records]) if self.records else np.zeros(0, np.float32)
        outcomes = np.concatenate([r.outcomes for r in self.records]) if self.records else np.zeros(0, np.int8)
        gt_edges = sum(r.gt_edges for r in self.records)
        ranked = outcomes != PAIR_IGNORED
        return {"AP": edge_average_precision(scores[ranked], outcomes[ranked] == PAIR_TP, gt_edges),
                "gt_edges": gt_edges, "pairs": len(scores), "tp": int((outcomes == PAIR_TP).sum()),
                "fp": int((outcomes == PAIR_FP).sum()), "ignored": int((~ranked).sum()), "samples": len(self.records)}


class EdgeCeiling:
    """The ceiling of C-F (edges) (module docstring): :meth:`update` over samples, then :meth:`compute`
    (or sum :meth:`counters`)."""

    def __init__(self, exist_thresh: float = 0.3, gate: float = 0.05, joint_angle_deg: float = 30.0,
                 grid: BEVGrid = TARGET_GRID) -> None:
        self.rules = EdgeMetrics(exist_thresh, gate=gate, joint_angle_deg=joint_angle_deg, grid=grid)
        self.tp = self.fn = self.samples = 0

    def update(self, pred: LaneGraph, gt: LaneGraph, distances: tuple[np.ndarray, np.ndarray] | None = None,
               match: EdgeMatch | None = None) -> None:
        """Add one sample (as :meth:`EdgeMetrics.update`)."""
        tp, fn = (self.rules.match(pred, gt, distances) if match is None else match).ceiling()
        self.tp, self.fn, self.samples = self.tp + tp, self.fn + fn, self.samples + 1

    def counters(self) -> list[float]:
        """(tp, fn, samples): they add up over sample sets."""
        return [float(self.tp), float(self.fn), float(self.samples)]

    def compute(self) -> dict:
        """"C-F", "C-R" (C-F (edges)'s formulas with no false positive), "tp", "fn"."""
        r = summarize_edge_counters([self.tp, 0, self.fn, self.samples])
        return {k: r[k] for k in ("C-F", "C-R", "tp", "fn")}
