"""The lane map of a whole drive: every frame's decided lane graph fused in the world frame.

Each frame's graph (in its reference frame's BEV, with its pose: :mod:`lanegraph.graph.world_frame`)
is sampled every ``spacing_m`` along its lanes and placed in the world. :class:`LaneMapFusion` then,
frame by frame:

1. **matches** each lane to the fused lane most of its points lie near (within ``match_m``, along a
   direction within 60° either way: a lane seen reversed still matches, and votes against the
   fused lane's direction);
2. **merges** it there: each point of the fused lane that a new point falls on moves to the weighted
   mean (across the lane; sliding along it would only fold the polyline), the weight of a point being the lane's existence score times a fall-off with its distance
   ahead of the camera (the per-frame prediction is best near the camera: ``1 / (1 + (z / near_m)²)``);
   new points beyond the fused lane's ends extend it; a lane that matches nothing starts a fused lane;
3. **votes** for successor edges: a frame's edge i → j is a vote for fused(i) → fused(j), in the
   fused lanes' own directions;
4. **retires** fused lanes the drive has left behind (not seen for ``retire_after`` frames and farther
   than ``retire_m`` from the camera): they are finished and handed to a sink, so a long drive keeps
   only the lanes around the car in memory.

When the drive ends (:meth:`LaneMapFusion.finish`) each lane's direction is settled by the vote of the
frames that saw it, lanes seen by fewer than ``min_support`` frames are dropped (short-lived false
detections), and an edge is kept where at least ``min_edge_votes`` frames voted for it and the two
lanes meet (the end of one within ``join_m`` of the start of the other).

Given the frames' view region, each fused lane also counts the frames that had it in view; with
``min_detection_rate`` > 0 a lane found by fewer than that share of them is dropped too. It is off by
default: on validation drives it moved the map's scores by about a point (precision up, recall down).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np

from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.graph.world_frame import graph_pose, lane_points_in_world


@dataclass
class WorldLane:
    """One lane of a drive's map: a world polyline (M, 3), metres, in its direction of travel."""

    id: int
    points: np.ndarray
    support: int  # frames that saw it
    score: float  # mean existence score of the frames' lanes merged into it
    successors: list[int] = field(default_factory=list)

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum()) if len(self.points) > 1 else 0.0


@dataclass
class _Fused:
    """A lane being fused: points (M, 3) along its own direction, the weight each has gathered."""

    id: int
    points: np.ndarray
    weights: np.ndarray
    support: int = 1
    score_sum: float = 0.0
    direction_vote: float = 0.0  # > 0: frames saw it along ``points``' order; < 0: against it
    last_frame: int = 0
    successors: dict[int, float] = field(default_factory=dict)  # fused id → summed edge probability
    in_view: int = 0  # frames whose view region held most of it (or that detected it)


@dataclass(frozen=True)
class FusionSettings:
    """How :class:`LaneMapFusion` fuses (metres unless said)."""

    spacing_m: float = 1.0  # sample spacing along lanes
    match_m: float = 1.5  # a point within this of a fused lane lies on it
    match_share: float = 0.3  # a lane matches a fused lane when this share of its points lie on it
    near_m: float = 20.0  # distance ahead at which a point's weight halves
    min_support: int = 3  # frames that must see a lane for it to stay in the map
    # ... and the share of the frames whose view held it that must have detected it (with a view region
    # given): a lane in view of 30 frames and found by 3 is a flicker, not a lane
    min_detection_rate: float = 0.0
    min_edge_votes: float = 1.5  # summed edge probability an edge needs (about two frames' confident votes)
    join_m: float = 3.0  # an edge's lanes must meet within this
    retire_after: int = 20  # frames without a sighting before a lane may retire
    retire_m: float = 80.0  # ... and it must be this far from the camera


def frame_lanes_in_world(graph: LaneGraph, spacing_m: float = 1.0) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """A posed graph's lanes as world polylines sampled about every ``spacing_m`` (each (M, 3)), with the
    BEV forward distance z of each point (each (M,)); used for the points' weights."""
    if not len(graph):
        return [], []
    pose = graph_pose(graph)
    dense = graph.sample_points(50)  # (N, 50, 2) BEV
    lengths = np.linalg.norm(np.diff(dense, axis=1), axis=-1).sum(1)
    world, ahead = [], []
    for i, length in enumerate(lengths):
        n = max(2, int(np.ceil(length / spacing_m)) + 1)
        one = LaneGraph(graph.control_points[i:i + 1])
        world.append(lane_points_in_world(one, pose, n)[0])
        ahead.append(one.sample_points(n)[0, :, 1])
    return world, ahead


def resample_polyline(points: np.ndarray, spacing_m: float) -> np.ndarray:
    """A polyline (M, D) resampled at even arc-length steps of about ``spacing_m`` (ends kept)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])  # repeated points have no direction
    points, arc = points[keep], np.concatenate([[0.0], np.cumsum(seg[seg > 1e-9])])
    if len(points) < 2:
        return points
    n = max(2, int(np.ceil(arc[-1] / spacing_m)) + 1)
    at = np.linspace(0.0, arc[-1], n)
    return np.stack([np.interp(at, arc, points[:, c]) for c in range(points.shape[1])], axis=1)


def _resample_weighted(points: np.ndarray, weights: np.ndarray, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`resample_polyline` with a per-point weight carried along (interpolated by arc length)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    points, weights = points[keep], weights[keep]
    if len(points) < 2:
        return points, weights
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    n = max(2, int(np.ceil(arc[-1] / spacing_m)) + 1)
    at = np.linspace(0.0, arc[-1], n)
    out = np.stack([np.interp(at, arc, points[:, c]) for c in range(points.shape[1])], axis=1)
    return out, np.interp(at, arc, weights)


def _tangents(points: np.ndarray) -> np.ndarray:
    """Unit tangents (M, 3) of a polyline (M ≥ 2) by central differences."""
    d = np.gradient(points, axis=0)
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)


class LaneMapFusion:
    """Fuses posed lane graphs, frame by frame, into one lane map of the drive (see the module's text).

    ``sink`` receives every lane as it retires (finished: direction settled, support checked) —
    by default they are kept in :attr:`retired` — so memory holds only the lanes around the car.
    """

    def __init__(self, settings: FusionSettings = FusionSettings(), sink: Callable[[WorldLane], None] | None = None,
                 view_polygon: np.ndarray | None = None) -> None:
        self.settings = settings
        # The area each frame's prediction covers, (K, 2) x, z in its cam-ground BEV (view_region(...).polygon()):
        # with it, a lane's detection rate (frames that found it / frames that had it in view) is known.
        self._view = None
        if view_polygon is not None:
            import shapely
            from shapely.geometry import Polygon

            self._view = Polygon(np.asarray(view_polygon, dtype=np.float64))
            shapely.prepare(self._view)
        self.active: dict[int, _Fused] = {}
        self.retired: list[WorldLane] = []
        self._sink = sink or self.retired.append
        self._next_id, self.frames = 0, 0
        self._kept: set[int] = set()  # ids handed to the sink (edges to others are dropped at the end)
        self._reversed: set[int] = set()  # ids whose direction the vote turned

    # ------------------------------------------------------------------ fusion
    def add(self, graph: LaneGraph) -> None:
        """Fuse one frame's decided graph (with its pose) into the map."""
        s = self.settings
        frame = self.frames
        self.frames += 1
        lanes, ahead = frame_lanes_in_world(graph, s.spacing_m)
        matches = self._match(lanes)  # against the map as it was before this frame
        assigned: list[tuple[int, bool]] = []
        seen_now: set[int] = set()
        for k, (pts, z, match) in enumerate(zip(lanes, ahead, matches)):
            w = float(graph.scores[k]) / (1.0 + (np.maximum(z, 0.0) / s.near_m) ** 2)
            if match is None:
                f = self._new(pts, w, frame)
                flipped = False
            else:
                fid, flipped = match
                f = self.active[fid]
                self._merge(f, pts[::-1] if flipped else pts, w[::-1] if flipped else w)
                f.direction_vote += (-1.0 if flipped else 1.0) * float(np.sum(w))
                f.last_frame = frame
            if f.id not in seen_now:  # support and score count frames, not the duplicates of one frame
                f.support += match is not None
                f.score_sum += float(graph.scores[k])
                seen_now.add(f.id)
            assigned.append((f.id, flipped))
        for (i, j), p in zip(graph.edges, graph.edge_scores):
            (a, flip_a), (b, flip_b) = assigned[int(i)], assigned[int(j)]
            if a == b or flip_a != flip_b:
                continue  # an edge within one fused lane, or between lanes seen in opposite senses: no vote
            src, dst = (b, a) if flip_a else (a, b)  # both seen reversed: the edge runs the other way
            self.active[src].successors[dst] = self.active[src].successors.get(dst, 0.0) + float(p)
        self._count_views(graph_pose(graph), seen_now)
        self._retire(graph_pose(graph)[:3, 3], frame)

    def _count_views(self, world_from_ground: np.ndarray, detected: set[int]) -> None:
        """Each active lane this frame detected, or whose points lie mostly in its view region, had a chance."""
        if self._view is None or not self.active:
            return
        import shapely

        fused = list(self.active.values())
        pts = np.concatenate([f.points for f in fused])
        local = (pts - world_from_ground[:3, 3]) @ world_from_ground[:3, :3]  # world → cam-ground (x, y, z)
        inside = shapely.contains_xy(self._view, local[:, 0], local[:, 2]).astype(np.float64)
        starts = np.cumsum([0] + [len(f.points) for f in fused[:-1]])
        share = np.add.reduceat(inside, starts) / np.array([len(f.points) for f in fused])
        for f, sh in zip(fused, share):
            f.in_view += f.id in detected or sh > 0.5

    def _new(self, pts: np.ndarray, w: np.ndarray, frame: int) -> _Fused:
        fused = _Fused(self._next_id, pts.copy(), w.copy(), support=1, last_frame=frame,
                       direction_vote=float(np.sum(w)))
        self.active[fused.id] = fused
        self._next_id += 1
        return fused

    def _match(self, lanes: list[np.ndarray]) -> list[tuple[int, bool] | None]:
        """For each lane (M, 3), the fused lane most of its points lie on and whether it runs against
        them, or None. One KD-tree over the active map's points serves the whole frame."""
        from scipy.spatial import cKDTree

        s = self.settings
        if not self.active or not lanes:
            return [None] * len(lanes)
        fused = list(self.active.values())
        points = np.concatenate([f.points for f in fused])
        owner = np.concatenate([np.full(len(f.points), k) for k, f in enumerate(fused)])
        tangents = np.concatenate([_tangents(f.points) for f in fused])
        tree = cKDTree(points)
        out: list[tuple[int, bool] | None] = []
        for pts in lanes:
            d, idx = tree.query(pts, k=min(4, len(points)), distance_upper_bound=s.match_m)
            d, idx = d.reshape(len(pts), -1), idx.reshape(len(pts), -1)
            hit = np.isfinite(d)
            if not hit.any():
                out.append(None)
                continue
            t = _tangents(pts)
            best, best_n = None, 0
            for k in np.unique(owner[idx[hit]]):
                # Each point's nearest point on fused lane k (if within reach).
                on_k = hit & (owner[np.where(hit, idx, 0)] == k)
                rows = np.nonzero(on_k.any(1))[0]
                if len(rows) < max(2, s.match_share * len(pts)) or len(rows) <= best_n:
                    continue
                first = on_k[rows].argmax(1)  # query results are sorted by distance: the first hit is the nearest
                near = idx[rows, first]
                cos = float(np.mean(np.sum(t[rows] * tangents[near], axis=1)))
                if abs(cos) < 0.5:  # crossing, not the same lane
                    continue
                # The points off the fused lane must lie beyond its ends (the new lane extends it), not beside
                # it: a lane that leaves it sideways is a branch (or a merge) sharing only its first metres.
                off = np.setdiff1d(np.arange(len(pts)), rows)
                if len(off):
                    fp = fused[k].points
                    j = np.linalg.norm(pts[off][:, None] - fp[None], axis=-1).argmin(1)
                    beside = int(np.sum((j > 0) & (j < len(fp) - 1)))
                    if beside > s.match_share * len(pts):
                        continue
                best, best_n = (fused[k].id, cos < 0), len(rows)
            out.append(best)
        return out

    def _merge(self, fused: _Fused, pts: np.ndarray, w: np.ndarray) -> None:
        """Average ``pts`` (running along ``fused``) into it, and extend it where they go beyond its ends.

        Every fused point alongside the new lane moves towards the new lane's nearest point, across the
        lane only (sliding along it would fold the polyline), by that point's share of the weight; new
        points beyond an end (along the lane's direction there) extend the fused lane; the result is
        resampled at even spacing, so that the points stay ordered and the next merge sees every one.
        """
        s = self.settings
        fine = max(s.spacing_m / 4, 0.05)
        dense, dense_w = _resample_weighted(pts, w, fine)
        d_all = np.linalg.norm(fused.points[:, None] - dense[None], axis=-1)  # (F, D)
        nearest = d_all.argmin(1)
        d = d_all[np.arange(len(fused.points)), nearest]
        # Alongside: within reach, and not just nearest to one of the new lane's ends (then it lies beyond it).
        alongside = (d < s.match_m) & (((nearest > 0) & (nearest < len(dense) - 1)) | (d < fine))
        tangent = _tangents(fused.points)
        for j in np.nonzero(alongside)[0]:
            q, wq = dense[nearest[j]], dense_w[nearest[j]]
            total = fused.weights[j] + wq
            if total > 0:
                off = q - fused.points[j]
                off -= (off @ tangent[j]) * tangent[j]
                fused.points[j] = fused.points[j] + off * (wq / total)
            fused.weights[j] = total
        # Extension: new points before the fused start / past its end, in the lane's direction there.
        before = (fused.points[0] - pts) @ tangent[0] > 0.5 * s.spacing_m
        after = (pts - fused.points[-1]) @ tangent[-1] > 0.5 * s.spacing_m
        near_start = np.linalg.norm(pts - fused.points[0], axis=1).min() < s.match_m + s.spacing_m
        near_end = np.linalg.norm(pts - fused.points[-1], axis=1).min() < s.match_m + s.spacing_m
        head = pts[before] if near_start and before.any() else pts[:0]
        tail = pts[after] if near_end and after.any() else pts[:0]
        points = np.concatenate([head, fused.points, tail])
        weights = np.concatenate([w[before] if len(head) else w[:0], fused.weights, w[after] if len(tail) else w[:0]])
        fused.points, fused.weights = _resample_weighted(points, weights, s.spacing_m)

    # ------------------------------------------------------------- retirement
    def _retire(self, camera_xyz: np.ndarray, frame: int) -> None:
        s = self.settings
        for fid in [f.id for f in self.active.values() if frame - f.last_frame >= s.retire_after]:
            f = self.active[fid]
            if np.linalg.norm(f.points - camera_xyz, axis=1).min() > s.retire_m:
                self._finish_one(self.active.pop(fid))

    def _finish_one(self, f: _Fused) -> None:
        if f.support < self.settings.min_support or len(f.points) < 2:
            return  # seen too briefly: a false detection more likely than a lane
        if self._view is not None and f.support < self.settings.min_detection_rate * f.in_view:
            return  # in view often, found rarely: a flicker
        points = resample_polyline(f.points, self.settings.spacing_m)
        if f.direction_vote < 0:
            points = points[::-1].copy()
            self._reversed.add(f.id)
        succ = [int(j) for j, v in f.successors.items() if v >= self.settings.min_edge_votes]
        self._kept.add(f.id)
        self._sink(WorldLane(f.id, points, f.support, f.score_sum / max(f.support, 1), succ))

    def finish(self) -> None:
        """Retire every lane still active (the drive has ended)."""
        for fid in list(self.active):
            self._finish_one(self.active.pop(fid))

    def final_edges(self, lanes: Iterable[WorldLane]) -> list[WorldLane]:
        """``lanes`` (all retired ones, e.g. read back from the sink) with their edges settled.

        An edge voted for stays where both lanes are in the map and their settled directions still agree
        with it (both turned round: it now runs the other way; one turned: it joins no end to a start
        and goes), and where the lanes meet: the end of the one within ``join_m`` of the start of the
        other. Fusion makes a lane run on through the junction where another branches off it (or joins
        it), so where the other's start (end) lies alongside the middle of the lane instead, the lane is
        split there into two joined pieces and the edge leaves (enters) at the split. Votes are settled
        strongest first; an edge whose lanes do not meet anywhere goes.
        """
        s = self.settings
        lanes = [lane for lane in lanes if len(lane.points) >= 2]
        points = {lane.id: lane.points for lane in lanes}
        meta = {lane.id: lane for lane in lanes}
        pieces = {lane.id: [lane.id] for lane in lanes}  # original id → its pieces in travel order
        edges: set[tuple[int, int]] = set()
        next_id = max(points, default=-1) + 1
        votes = []
        for lane in lanes:
            for j in lane.successors:
                if j in points and (lane.id in self._reversed) == (j in self._reversed):
                    src, dst = (j, lane.id) if lane.id in self._reversed else (lane.id, j)
                    votes.append((src, dst))

        def split(pid: int, k: int) -> int:
            """Split piece ``pid`` at its point k: it keeps [0, k], a new piece takes [k, end]; returns the new id."""
            nonlocal next_id
            new = next_id
            next_id += 1
            pts = points[pid]
            points[pid], points[new] = pts[:k + 1], pts[k:]
            for e in [e for e in edges if e[0] == pid]:
                edges.discard(e)
                edges.add((new, e[1]))
            edges.add((pid, new))
            owner = next(o for o, ps in pieces.items() if pid in ps)
            pieces[owner].insert(pieces[owner].index(pid) + 1, new)
            return new

        def interior(pid: int, at: np.ndarray) -> int | None:
            """The point of piece ``pid`` within join_m of ``at``, at least join_m from both its ends, if any."""
            pts = points[pid]
            d = np.linalg.norm(pts - at, axis=1)
            k = int(d.argmin())
            arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
            return k if d[k] <= s.join_m and s.join_m <= arc[k] <= arc[-1] - s.join_m else None

        for src, dst in votes:
            done = False
            for a in pieces[src]:
                for b in pieces[dst]:
                    if a != b and np.linalg.norm(points[a][-1] - points[b][0]) <= s.join_m:
                        edges.add((a, b))
                        done = True
            if done:
                continue
            first_dst = pieces[dst][0]
            for a in list(pieces[src]):  # the other lane starts alongside this one: a branch leaves here
                k = interior(a, points[first_dst][0])
                if k is not None:
                    split(a, k)
                    edges.add((a, first_dst))
                    done = True
                    break
            if done:
                continue
            last_src = pieces[src][-1]
            for b in list(pieces[dst]):  # this lane ends alongside the other one: it joins there
                k = interior(b, points[last_src][-1])
                if k is not None:
                    edges.add((last_src, split(b, k)))
                    break
        out = []
        for owner, ps in pieces.items():
            m = meta[owner]
            for pid in ps:
                out.append(WorldLane(pid, points[pid], m.support, m.score, sorted(d for a, d in edges if a == pid)))
        return out


def fuse_drive(graphs: Iterable[LaneGraph], settings: FusionSettings = FusionSettings(),
               view_polygon: np.ndarray | None = None) -> list[WorldLane]:
    """Every posed graph of a drive, in time order, fused into one map (lanes kept in memory);
    ``view_polygon`` as :class:`LaneMapFusion`'s."""
    fusion = LaneMapFusion(settings, view_polygon=view_polygon)
    for graph in graphs:
        fusion.add(graph)
    fusion.finish()
    return fusion.final_edges(fusion.retired)


def union_of_frames(graphs: Iterable[LaneGraph], spacing_m: float = 1.0) -> list[WorldLane]:
    """The raw union the fused map is compared with: every frame's lanes in the world, none merged,
    each frame's own edges kept (between that frame's lanes)."""
    lanes: list[WorldLane] = []
    for graph in graphs:
        pts, _ = frame_lanes_in_world(graph, spacing_m)
        base = len(lanes)
        succ: list[list[int]] = [[] for _ in pts]
        for (i, j) in graph.edges:
            succ[int(i)].append(base + int(j))
        lanes += [WorldLane(base + k, p, 1, float(graph.scores[k]), succ[k]) for k, p in enumerate(pts)]
    return lanes
