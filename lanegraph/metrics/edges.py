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
"""

from __future__ import annotations

import numpy as np

from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.metrics.definitions import CURVE_BASIS


def _nearest_distances(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For point sets a (P, n, 2) and b (G, m, 2): distances from each point of a to the nearest point of
    each curve of b, (P, G, n), and from each point of b to the nearest point of each curve of a, (P, G, m)."""
    a, b = a[:, None], b[None]
    d2 = (a**2).sum(-1)[..., :, None] + (b**2).sum(-1)[..., None, :] - 2.0 * a @ np.swapaxes(b, -1, -2)
    d = np.sqrt(np.maximum(d2, 0.0))  # (P, G, n, m)
    return d.min(axis=-1), d.min(axis=-2)


def _tangents(cp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end tangent directions (N, 2) of quadratic Beziers (N, 3, 2), with the chord P2 − P0 where
    the control-polygon leg is zero."""
    chord = cp[:, 2] - cp[:, 0]
    start, end = cp[:, 1] - cp[:, 0], cp[:, 2] - cp[:, 1]
    start = np.where((np.linalg.norm(start, axis=1) > 1e-9)[:, None], start, chord)
    end = np.where((np.linalg.norm(end, axis=1) > 1e-9)[:, None], end, chord)
    return start, end


def super_lanes(gt: LaneGraph, joint_angle_deg: float = 30.0) -> tuple[list[list[int]], list[bool], np.ndarray, set]:
    """Ground truth → (super-lanes as lists of lane indices in chain order, whether each is a ring (its
    last piece continues into its first), the super-lane of every lane (G,), super-edges as a set of
    (s, t) super-lane pairs), as step 2 of the module docstring says."""
    n = len(gt)
    edges = {(int(a), int(b)) for a, b in gt.edges if a != b}
    succ: dict[int, set] = {}
    pred: dict[int, set] = {}
    for a, b in edges:
        succ.setdefault(a, set()).add(b)
        pred.setdefault(b, set()).add(a)
    start, end = _tangents(gt.control_points)
    cos_limit = np.cos(np.radians(joint_angle_deg))
    nxt = {}  # chain successor: at most one per lane, and each lane has at most one chain predecessor
    for a, b in sorted(edges):
        if len(succ[a]) != 1 or len(pred[b]) != 1:
            continue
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
        groups.append(run)
    rings = [len(g) > 1 and nxt.get(g[-1]) == g[0] for g in groups]
    s_edges = {(int(of[a]), int(of[b])) for a, b in edges if of[a] != of[b]}
    return groups, rings, of, s_edges


def _runs(group: list[int], ring: bool) -> list[list[int]]:
    """Runs of consecutive pieces of one super-lane of several pieces (single pieces excluded: they are
    candidates on their own); a ring's runs wrap around, the whole ring once."""
    n = len(group)
    if n < 2:
        return []
    if not ring:
        return [group[i:j] for i in range(n) for j in range(i + 2, n + 1)]
    return [[group[(i + k) % n] for k in range(length)] for length in range(2, n) for i in range(n)] + [group]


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
        kept = np.nonzero(pred.scores > self.exist_thresh)[0]
        groups, rings, of, s_edges = super_lanes(gt, self.joint_angle_deg)
        where = np.full(len(kept), -1)
        if len(kept) and len(gt):
            pp = CURVE_BASIS @ self.grid.normalized_from_metric(pred.control_points[kept])  # (P, 100, 2)
            gp = CURVE_BASIS @ self.grid.normalized_from_metric(gt.control_points)  # (G, 100, 2)
            a2b, b2a = _nearest_distances(pp, gp)  # (P, G, 100) each
            cost = [(a2b.mean(-1) + b2a.mean(-1)) / 2]  # (P, G): every lane on its own
            owner = [of]
            for s, (group, ring) in enumerate(zip(groups, rings)):
                for run in _runs(group, ring):
                    d = (a2b[:, run].min(axis=1).mean(-1) + b2a[:, run].mean(axis=(1, 2))) / 2  # (P,)
                    cost.append(d[:, None])
                    owner.append(np.array([s]))
            cost_all, owner_all = np.concatenate(cost, axis=1), np.concatenate(owner)
            best = cost_all.argmin(axis=1)
            ok = cost_all[np.arange(len(kept)), best] <= self.gate
            where[ok] = owner_all[best[ok]]
        return kept, where, groups, s_edges

    def update(self, pred: LaneGraph, gt: LaneGraph) -> None:
        """Add one sample: a predicted and a ground-truth graph in the same cam-ground frame (metres)."""
        self.samples += 1
        kept, where, _, s_edges = self.assign(pred, gt)
        pos = np.full(len(pred), -1)
        pos[kept] = np.arange(len(kept))
        pairs = set()
        for (a, b), p in zip(pred.edges, pred.edge_scores):
            if a != b and p > self.assoc_thresh and pos[a] >= 0 and pos[b] >= 0:
                pairs.add((int(pos[a]), int(pos[b])))
        found = set()
        for a, b in pairs:
            sa, sb = int(where[a]), int(where[b])
            if sa >= 0 and sb >= 0 and sa == sb:
                continue  # a link inside one super-lane: duplicates or pieces of one lane
            if sa >= 0 and sb >= 0 and (sa, sb) in s_edges:
                found.add((sa, sb))
            else:
                self.fp += 1
        self.tp += len(found)
        self.fn += len(s_edges) - len(found)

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
