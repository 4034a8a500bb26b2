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
"""

from __future__ import annotations

from dataclasses import dataclass, fields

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
        kept, where, groups, codes = self._assign(pred, gt)
        n = max(len(groups), 1)
        return kept, where, groups, {(int(c // n), int(c % n)) for c in codes}

    def _assign(self, pred: LaneGraph, gt: LaneGraph, distances: tuple[np.ndarray, np.ndarray] | None = None
                ) -> tuple[np.ndarray, np.ndarray, list[list[int]], np.ndarray]:
        """:meth:`assign` with the super-edges as codes (:func:`_super_lanes`)."""
        check_lane_count(len(pred), pred.sample_id, "predictions")
        check_lane_count(len(gt), gt.sample_id, "ground truth")
        kept = np.nonzero(pred.scores > self.exist_thresh)[0]
        groups, rings, of, s_codes = _super_lanes(gt, self.joint_angle_deg, "ground truth")
        where = np.full(len(kept), -1)
        if not (len(kept) and len(gt)):
            return kept, where, groups, s_codes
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
        return kept, where, groups, s_codes

    def _predicted_edges(self, pred: LaneGraph, kept: np.ndarray, where: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The super-lanes (or −1) of both ends of every distinct predicted edge between kept predictions
        (step 1 of the definition): (from (E,), to (E,))."""
        pos = np.full(len(pred), -1)
        pos[kept] = np.arange(len(kept))
        a, b = pred.edges[:, 0], pred.edges[:, 1]
        use = (a != b) & (pred.edge_scores > self.assoc_thresh) & (pos[a] >= 0) & (pos[b] >= 0)
        n = max(len(kept), 1)
        pairs = np.unique(pos[a[use]] * n + pos[b[use]])  # distinct (i, j): an edge listed twice is one
        return where[pairs // n], where[pairs % n]

    def update(self, pred: LaneGraph, gt: LaneGraph,
               distances: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Add one sample: a predicted and a ground-truth graph in the same cam-ground frame (metres).
        ``distances``: this sample's :func:`~lanegraph.metrics.definitions.kept_pair_distances` where the
        caller formed them already (else formed here)."""
        o = self.outcomes(pred, gt, distances)
        self.samples += 1
        self.tp += o.found_distinct
        self.fp += o.false_positives
        self.fn += o.gt_edges - o.found_distinct

    def outcomes(self, pred: LaneGraph, gt: LaneGraph,
                 distances: tuple[np.ndarray, np.ndarray] | None = None) -> EdgeOutcomes:
        """What became of each predicted edge of one sample (and of each kept prediction): what
        :meth:`update` counts (TP ``found_distinct``, FP ``false_positives``), by outcome."""
        kept, where, groups, s_codes = self._assign(pred, gt, distances)
        n_s = max(len(groups), 1)
        sa, sb = self._predicted_edges(pred, kept, where)
        both = (sa >= 0) & (sb >= 0)
        inside = both & (sa == sb)  # a link inside one super-lane: duplicates or pieces of one lane, ignored
        code, back = sa * n_s + sb, sb * n_s + sa
        hit = both & ~inside & np.isin(code, s_codes)
        reversed_ = both & ~inside & ~hit & np.isin(back, s_codes)
        return EdgeOutcomes(samples=1, kept=len(kept), kept_assigned=int((where >= 0).sum()),
                            gt_edges=len(s_codes), predicted=len(sa), found=int(hit.sum()),
                            found_distinct=len(np.unique(code[hit])), reversed=int(reversed_.sum()),
                            unconnected=int((both & ~inside & ~hit & ~reversed_).sum()),
                            unassigned_end=int((~both).sum()), inside=int(inside.sum()))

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
