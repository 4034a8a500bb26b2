"""From centerline polylines with successors to the lane graph of one view.

A map gives lanes as polylines with successor relations. A view sees only part of them: each
polyline is clipped to a convex region of the BEV (the target area, optionally intersected with
the camera's horizontal field of view); a lane that leaves and re-enters the region becomes
several pieces; each piece is fitted with a quadratic Bezier curve. Edges survive only where
both ends of the connection are inside: piece a → piece b when a ends at its lane's true end, b
starts at its lane's true start and the map says the lanes connect. So a successor clipped away
takes its edge with it, and the pieces of one cut lane are never connected to each other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from lanegraph.bev_grid import BEVGrid
from lanegraph.bezier import fit_bezier, polyline_length, resample_polyline
from lanegraph.lane_graph import LaneGraph

_EPS = 1e-9


@dataclass(frozen=True)
class ConvexRegion:
    """The convex set {p : normals @ p ≤ offsets} of the BEV plane; ``normals`` (H, 2), ``offsets`` (H,)."""

    normals: np.ndarray
    offsets: np.ndarray

    @classmethod
    def from_grid(cls, grid: BEVGrid) -> "ConvexRegion":
        """The rectangle of a BEV grid (x_min ≤ x ≤ x_max, z_min ≤ z ≤ z_max)."""
        (x0, x1), (z0, z1) = grid.x_range_m, grid.z_range_m
        return cls(np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]]), np.array([-x0, x1, -z0, z1]))

    @classmethod
    def field_of_view(cls, left_rad: float, right_rad: float | None = None) -> "ConvexRegion":
        """The wedge −z·tan(left) ≤ x ≤ z·tan(right) in front of the camera (apex at the cam-ground origin).

        ``right_rad`` defaults to ``left_rad`` (a symmetric field of view of twice that angle).
        """
        tan_l = np.tan(left_rad)
        tan_r = np.tan(left_rad if right_rad is None else right_rad)
        return cls(np.array([[1.0, -tan_r], [-1.0, -tan_l]]), np.zeros(2))

    def intersect(self, other: "ConvexRegion") -> "ConvexRegion":
        return ConvexRegion(np.concatenate([self.normals, other.normals]), np.concatenate([self.offsets, other.offsets]))

    def contains(self, points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Boolean (...,) for points (..., 2)."""
        return np.all(np.asarray(points) @ self.normals.T <= self.offsets + tol, axis=-1)

    def clip_segments(self, starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cyrus–Beck: the parameter interval [s_in, s_out] ⊂ [0, 1] of each segment (S, 2) inside.

        Empty where s_in > s_out.
        """
        d = ends - starts  # (S, 2)
        nd = d @ self.normals.T  # (S, H)
        slack = self.offsets - starts @ self.normals.T  # (S, H), ≥ 0 where the start is inside
        with np.errstate(divide="ignore", invalid="ignore"):
            s = slack / nd
        entering = nd < -_EPS  # moving towards the inside of this half-plane
        leaving = nd > _EPS
        s_in = np.max(np.where(entering, s, 0.0), axis=1, initial=0.0)
        s_out = np.min(np.where(leaving, s, 1.0), axis=1, initial=1.0)
        parallel_outside = np.any(~entering & ~leaving & (slack < -_EPS), axis=1)
        s_out = np.where(parallel_outside, -1.0, s_out)
        return np.clip(s_in, 0.0, 1.0), np.clip(s_out, -1.0, 1.0)


@dataclass(frozen=True)
class PolylinePiece:
    """A part of a polyline inside a region; ``at_start``/``at_end``: it keeps the original end point."""

    points: np.ndarray
    at_start: bool
    at_end: bool


def clip_polyline(polyline: np.ndarray, region: ConvexRegion, min_length_m: float = 0.0) -> list[PolylinePiece]:
    """The pieces (in travel order) of a polyline (M, 2) inside ``region``; pieces shorter than ``min_length_m`` dropped."""
    p = np.asarray(polyline, dtype=np.float64)
    if len(p) < 2:
        return []
    starts, ends = p[:-1], p[1:]
    s_in, s_out = region.clip_segments(starts, ends)
    inside = s_out - s_in > _EPS
    # Segment k flows into k + 1 inside the region when it leaves at its end and k + 1 enters at its start.
    flows = inside[:-1] & inside[1:] & (s_out[:-1] >= 1.0 - _EPS) & (s_in[1:] <= _EPS)
    first = np.nonzero(inside & ~np.concatenate([[False], flows]))[0]
    last = np.nonzero(inside & ~np.concatenate([flows, [False]]))[0]
    pieces: list[PolylinePiece] = []
    n_seg = len(starts)
    for ka, kb in zip(first, last):
        a = starts[ka] + s_in[ka] * (ends[ka] - starts[ka])
        b = starts[kb] + s_out[kb] * (ends[kb] - starts[kb])
        pts = np.concatenate([a[None], starts[ka + 1: kb + 1], b[None]])
        at_start = ka == 0 and s_in[ka] <= _EPS
        at_end = kb == n_seg - 1 and s_out[kb] >= 1.0 - _EPS
        pieces.append(PolylinePiece(pts, bool(at_start), bool(at_end)))
    pieces = [_drop_repeats(pc) for pc in pieces]
    return [pc for pc in pieces if len(pc.points) >= 2 and polyline_length(pc.points) >= max(min_length_m, _EPS)]


def _drop_repeats(piece: PolylinePiece) -> PolylinePiece:
    pts = piece.points
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9])
    return PolylinePiece(pts[keep], piece.at_start, piece.at_end)


def _fitting_samples(points: np.ndarray, max_points: int = 40) -> np.ndarray:
    """At most ``max_points`` evenly spaced samples of a piece (the fit's cost grows with their number)."""
    if len(points) <= max_points:
        return points
    return resample_polyline(points, polyline_length(points) / (max_points - 1) * 1.0001)


def lanes_from_polylines(
    polylines: Sequence[np.ndarray],
    successors: Sequence[Sequence[int]],
    region: ConvexRegion,
    min_length_m: float = 0.0,
    pin_endpoints: bool = True,
    sample_id: str = "",
) -> tuple[LaneGraph, np.ndarray]:
    """Clip, split and fit map lanes into the lane graph of one view.

    Args:
        polylines: per map lane, its centerline (M_i, 2) in the view's cam-ground BEV (metres),
            in the direction of travel.
        successors: per map lane, the indices of the lanes its end connects to.
        region: where the view's lanes may lie (e.g. ``ConvexRegion.from_grid(TARGET_GRID)``).
        min_length_m: pieces shorter than this are dropped (STSU: 10 cells).
        pin_endpoints: fit Beziers through the pieces' exact end points (keeps connected lanes
            touching); otherwise a free least-squares fit.

    Returns:
        The graph (with the clipped pieces as ``polylines``) and, per output lane, the index of the
        map lane it came from.
    """
    if len(successors) != len(polylines):
        raise ValueError(f"successors: expected one list per polyline ({len(polylines)}), got {len(successors)}")
    pieces: list[PolylinePiece] = []
    source: list[int] = []
    first_piece: dict[int, int] = {}  # map lane → output lane starting at its true start
    last_piece: dict[int, int] = {}  # map lane → output lane ending at its true end
    for lane, poly in enumerate(polylines):
        for piece in clip_polyline(poly, region, min_length_m):
            if piece.at_start:
                first_piece[lane] = len(pieces)
            if piece.at_end:
                last_piece[lane] = len(pieces)
            pieces.append(piece)
            source.append(lane)
    edges = [
        (last_piece[i], first_piece[j])
        for i in range(len(polylines))
        if i in last_piece
        for j in successors[i]
        if j in first_piece
    ]
    control_points = np.array([fit_bezier(_fitting_samples(pc.points), 3, pin_endpoints) for pc in pieces])
    control_points = control_points.reshape(-1, 3, 2)
    graph = LaneGraph(
        control_points,
        edges=np.array(edges, dtype=np.int64).reshape(-1, 2),
        sample_id=sample_id,
        polylines=[pc.points for pc in pieces],
    )
    return graph, np.array(source, dtype=np.int64)
