"""Lane-level road networks: roads with lanes, junctions with connectors, and what to paint.

A network is built from *roads* between *nodes*. A road has a reference polyline (world x, y in
metres, z up) and a number of lanes in each direction. Where roads meet, the node becomes a
junction: every road end is pulled back from the node, the space between is junction asphalt,
and every legal movement gets a *connector* lane (no paint) from an incoming lane's end to an
outgoing lane's start. A node joining exactly two roads is a plain continuation, where the lane
count may change (merge or split). Roundabouts are added as a ring of lanes with entry and exit
connectors.

Convention: in right-hand traffic the lanes of a road's forward direction lie to the right of its
reference line; in left-hand traffic everything is mirrored (forward lanes on the left, the
"near" turn is the left turn, roundabouts run clockwise). Every lane's centerline runs in its
direction of travel; ``successors`` say which lanes its end connects to.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lanegraph.geometry.bezier import evaluate_bezier, resample_polyline

SPACING_M = 0.5  # centerline sample spacing


@dataclass
class Lane:
    """One lane: centerline (M, 2) world metres in travel direction, width, successors (lane ids)."""

    centerline: np.ndarray
    width_m: float
    successors: list[int] = field(default_factory=list)
    in_junction: bool = False  # connectors: unpainted, inside junction asphalt
    road: int = -1  # the road it belongs to (−1 for connectors and roundabout rings)


@dataclass
class Marking:
    """A painted line: polyline (M, 2), style 'solid' | 'dashed' | 'double', colour 'white' | 'yellow'."""

    polyline: np.ndarray
    style: str
    color: str
    width_m: float = 0.15
    wear: float = 0.0  # 0 = fresh paint, 1 = gone


@dataclass
class Surface:
    """A ground area to paint: 'asphalt' | 'sidewalk' | 'grass', as a polygon (M, 2) or a thick polyline."""

    kind: str
    polygon: np.ndarray | None = None
    polyline: np.ndarray | None = None
    width_m: float = 0.0


@dataclass
class Road:
    reference: np.ndarray  # (M, 2) polyline
    n_forward: int
    n_backward: int
    lane_width_m: float
    start_node: int
    end_node: int
    parking_m: float = 0.0  # width of a parking strip beyond the outermost lane on each side


@dataclass
class RoadNetwork:
    """Lanes with successors, plus the surfaces and markings a renderer paints."""

    lanes: list[Lane]
    surfaces: list[Surface]
    markings: list[Marking]
    left_hand: bool = False
    parking_spots: list[tuple[np.ndarray, float]] = field(default_factory=list)  # (xy, heading)
    junction_centers: list[np.ndarray] = field(default_factory=list)

    def successors(self) -> list[list[int]]:
        return [lane.successors for lane in self.lanes]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        pts = np.concatenate([lane.centerline for lane in self.lanes])
        return pts.min(axis=0), pts.max(axis=0)


# ------------------------------------------------------------------ polyline helpers
def tangents(polyline: np.ndarray) -> np.ndarray:
    """Unit tangents (M, 2) of a polyline (central differences)."""
    d = np.gradient(polyline, axis=0)
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)


def left_normals(polyline: np.ndarray) -> np.ndarray:
    t = tangents(polyline)
    return np.stack([-t[:, 1], t[:, 0]], axis=1)


def offset_polyline(polyline: np.ndarray, left_m: float) -> np.ndarray:
    """The polyline shifted ``left_m`` metres to its left (negative: right)."""
    return polyline + left_m * left_normals(polyline)


def trim_polyline(polyline: np.ndarray, start_m: float, end_m: float) -> np.ndarray:
    """The part of a polyline from arc length ``start_m`` to (length − ``end_m``)."""
    seg = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    a, b = start_m, s[-1] - end_m
    if b - a < 1.0:
        raise ValueError("trim_polyline: nothing left of the polyline")
    keep = (s > a) & (s < b)
    pa = np.array([np.interp(a, s, polyline[:, k]) for k in range(2)])
    pb = np.array([np.interp(b, s, polyline[:, k]) for k in range(2)])
    return np.concatenate([pa[None], polyline[keep], pb[None]])


def hermite_curve(p0, heading0, p1, heading1, n_points: int | None = None) -> np.ndarray:
    """A smooth connector (cubic Bezier) from p0 leaving along heading0 to p1 arriving along heading1."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d0, d1 = np.asarray(heading0, float), np.asarray(heading1, float)
    dist = np.linalg.norm(p1 - p0)
    # Control distance: a circle-like turn for 90°, straighter for straight movements.
    cos = float(np.clip(np.dot(d0, d1), -1, 1))
    k = dist * (0.55 if cos < 0.5 else 0.38)
    cp = np.stack([p0, p0 + k * d0, p1 - k * d1, p1])
    n = n_points or max(int(dist / SPACING_M * 1.3) + 2, 4)
    return resample_polyline(evaluate_bezier(cp, n), SPACING_M)


def arc_polyline(center, radius: float, a0: float, a1: float) -> np.ndarray:
    """Circular arc from angle a0 to a1 (radians; a1 < a0 runs clockwise), sampled at ~SPACING_M."""
    n = max(int(abs(a1 - a0) * radius / SPACING_M) + 2, 3)
    a = np.linspace(a0, a1, n)
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)], axis=1)


def _heading(polyline: np.ndarray, at_end: bool) -> np.ndarray:
    d = polyline[-1] - polyline[-3] if at_end else polyline[2] - polyline[0]
    return d / np.linalg.norm(d)


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _convex_hull(points: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.convexHull(points.astype(np.float32)).reshape(-1, 2).astype(np.float64)


# ---------------------------------------------------------------------- builder
@dataclass
class _RoadEnd:
    """A road seen from one of its nodes: lanes arriving at and leaving the node there."""

    road: int
    at_end: bool  # the node is the road's end node
    point: np.ndarray  # trimmed end point of the reference line
    heading_out: np.ndarray  # direction leaving the node along the road
    incoming: list[int]  # lane ids arriving, ordered from the centre line outwards
    outgoing: list[int]  # lane ids leaving, ordered from the centre line outwards
    edge_points: np.ndarray  # (2, 2) the two road edges at the trimmed end


class RoadNetworkBuilder:
    """Add nodes and roads, then :meth:`build` creates lanes, junctions, surfaces and markings.

    Args:
        left_hand: left-hand traffic.
        rng: random generator for paint style and wear.
        sidewalk_m: sidewalk width beyond each road edge.
        marking_wear: (min, max) wear of painted lines; a share ``missing_marking_p`` of lines is not painted.
    """

    def __init__(
        self, left_hand: bool = False, rng: np.random.Generator | None = None, sidewalk_m: float = 3.0,
        marking_wear: tuple[float, float] = (0.0, 0.6), missing_marking_p: float = 0.08, yellow_center: bool = False,
    ) -> None:
        self.left_hand = left_hand
        self.rng = rng or np.random.default_rng(0)
        self.sidewalk_m = sidewalk_m
        self.marking_wear = marking_wear
        self.missing_marking_p = missing_marking_p
        self.yellow_center = yellow_center
        self.nodes: list[np.ndarray] = []
        self.node_radius: list[float] = []
        self.roads: list[Road] = []
        self.roundabouts: list[tuple[int, float, int]] = []  # (node, radius, lanes)

    # ---------------------------------------------------------------- input
    def add_node(self, xy, junction_radius_m: float | None = None) -> int:
        self.nodes.append(np.asarray(xy, dtype=np.float64))
        self.node_radius.append(junction_radius_m if junction_radius_m is not None else -1.0)
        return len(self.nodes) - 1

    def add_road(
        self, start: int, end: int, n_forward: int, n_backward: int, lane_width_m: float = 3.5,
        via: np.ndarray | None = None, parking_m: float = 0.0,
    ) -> int:
        """A road from node ``start`` to node ``end``, through the optional inner points ``via`` (K, 2)."""
        pts = [self.nodes[start]] + ([] if via is None else list(np.asarray(via, float))) + [self.nodes[end]]
        reference = resample_polyline(np.array(pts), SPACING_M)
        self.roads.append(Road(reference, n_forward, n_backward, lane_width_m, start, end, parking_m))
        return len(self.roads) - 1

    def add_road_polyline(
        self, start: int, end: int, reference: np.ndarray, n_forward: int, n_backward: int,
        lane_width_m: float = 3.5, parking_m: float = 0.0,
    ) -> int:
        """A road along a given (dense) reference polyline from node ``start`` to node ``end``."""
        self.roads.append(Road(resample_polyline(np.asarray(reference, float), SPACING_M), n_forward, n_backward,
                               lane_width_m, start, end, parking_m))
        return len(self.roads) - 1

    def make_roundabout(self, node: int, radius_m: float = 14.0, ring_lanes: int = 1) -> None:
        """Turn ``node`` into a roundabout of centre-line radius ``radius_m``."""
        self.roundabouts.append((node, radius_m, ring_lanes))

    # ---------------------------------------------------------------- build
    def _side(self) -> float:
        """+1 where forward lanes lie on the right of the reference line (right-hand traffic)."""
        return -1.0 if self.left_hand else 1.0

    def _road_half_widths(self, road: Road) -> tuple[float, float]:
        """Distances from the reference line to the right and left road edges (parking included)."""
        fwd = road.n_forward * road.lane_width_m + (road.parking_m if road.n_forward else 0.0)
        bwd = road.n_backward * road.lane_width_m + (road.parking_m if road.n_backward else 0.0)
        return (fwd, bwd) if not self.left_hand else (bwd, fwd)

    def _node_degree(self) -> list[int]:
        deg = [0] * len(self.nodes)
        for r in self.roads:
            deg[r.start_node] += 1
            deg[r.end_node] += 1
        return deg

    def build(self) -> RoadNetwork:
        degree = self._node_degree()
        roundabout_nodes = {node: (radius, n) for node, radius, n in self.roundabouts}
        lanes: list[Lane] = []
        surfaces: list[Surface] = []
        markings: list[Marking] = []
        parking: list[tuple[np.ndarray, float]] = []
        ends_at_node: dict[int, list[_RoadEnd]] = {i: [] for i in range(len(self.nodes))}

        for road_id, road in enumerate(self.roads):
            trims = []
            for node in (road.start_node, road.end_node):
                if node in roundabout_nodes:
                    radius, n_ring = roundabout_nodes[node]
                    trims.append(radius + n_ring * road.lane_width_m / 2 + 8.0)
                elif degree[node] >= 3:
                    r = self.node_radius[node]
                    trims.append(r if r > 0 else self._auto_junction_radius(node))
                elif degree[node] == 2:
                    trims.append(6.0)  # room for a lane-count transition
                else:
                    trims.append(0.0)
            ref = trim_polyline(road.reference, trims[0], trims[1])
            side = self._side()
            fwd_ids, bwd_ids = [], []
            for k in range(road.n_forward):
                line = offset_polyline(ref, -side * (k + 0.5) * road.lane_width_m)
                lanes.append(Lane(line, road.lane_width_m, road=road_id))
                fwd_ids.append(len(lanes) - 1)
            for k in range(road.n_backward):
                line = offset_polyline(ref, side * (k + 0.5) * road.lane_width_m)[::-1].copy()
                lanes.append(Lane(line, road.lane_width_m, road=road_id))
                bwd_ids.append(len(lanes) - 1)
            right_w, left_w = self._road_half_widths(road)
            edges_start = np.stack([offset_polyline(ref, left_w)[0], offset_polyline(ref, -right_w)[0]])
            edges_end = np.stack([offset_polyline(ref, left_w)[-1], offset_polyline(ref, -right_w)[-1]])
            ends_at_node[road.start_node].append(
                _RoadEnd(road_id, False, ref[0], _heading(ref, False), bwd_ids, fwd_ids, edges_start))
            ends_at_node[road.end_node].append(
                _RoadEnd(road_id, True, ref[-1], -_heading(ref, True), fwd_ids, bwd_ids, edges_end))
            self._road_surfaces(ref, right_w, left_w, surfaces)
            self._road_markings(road, ref, markings, start_trimmed=trims[0] > 0, end_trimmed=trims[1] > 0)
            if road.parking_m > 0:
                self._parking_spots(road, ref, parking)

        junction_centers = []
        for node, ends in ends_at_node.items():
            if not ends:
                continue
            if node in roundabout_nodes:
                radius, n_ring = roundabout_nodes[node]
                self._roundabout(node, radius, n_ring, ends, lanes, surfaces, markings)
                junction_centers.append(self.nodes[node])
            elif len(ends) >= 3:
                self._junction(node, ends, lanes, surfaces, markings)
                junction_centers.append(self.nodes[node])
            elif len(ends) == 2:
                self._continuation(ends, lanes, surfaces)
        return RoadNetwork(lanes, surfaces, markings, self.left_hand, parking, junction_centers)

    def _auto_junction_radius(self, node: int) -> float:
        widest = 0.0
        for r in self.roads:
            if node in (r.start_node, r.end_node):
                widest = max(widest, sum(self._road_half_widths(r)))
        return widest / 2 + 5.0

    # -------------------------------------------------------------- surfaces
    def _road_surfaces(self, ref: np.ndarray, right_w: float, left_w: float, surfaces: list[Surface]) -> None:
        centre = offset_polyline(ref, (left_w - right_w) / 2)
        width = right_w + left_w
        surfaces.append(Surface("sidewalk", polyline=centre, width_m=width + 2 * self.sidewalk_m))
        surfaces.append(Surface("curb", polyline=centre, width_m=width + 0.5))
        surfaces.append(Surface("asphalt", polyline=centre, width_m=width))

    def _paint(self, polyline: np.ndarray, style: str, color: str, markings: list[Marking], width_m: float = 0.15):
        if self.rng.random() < self.missing_marking_p:
            return
        wear = float(self.rng.uniform(*self.marking_wear))
        markings.append(Marking(polyline, style, color, width_m, wear))

    def _road_markings(self, road: Road, ref: np.ndarray, markings: list[Marking], start_trimmed: bool,
                       end_trimmed: bool) -> None:
        side = self._side()
        w = road.lane_width_m
        if road.n_forward and road.n_backward:
            style = "double" if self.yellow_center or self.rng.random() < 0.4 else "dashed"
            if max(road.n_forward, road.n_backward) > 1:
                style = "double"
            self._paint(ref, style, "yellow" if self.yellow_center else "white", markings)
        for n, direction in ((road.n_forward, -side), (road.n_backward, side)):
            for k in range(1, n):
                self._paint(offset_polyline(ref, direction * k * w), "dashed", "white", markings)
            if n:
                edge = offset_polyline(ref, direction * (n * w - 0.25))
                if self.rng.random() < 0.6:
                    self._paint(edge, "solid", "white", markings, 0.12)
        if not (road.n_forward and road.n_backward):
            # One-way road: its reference line is an edge too.
            other = side if road.n_forward else -side
            self._paint(offset_polyline(ref, other * 0.25), "solid", "white", markings, 0.12)
        # Stop lines where lanes arrive at a junction.
        for at_end, trimmed in ((True, end_trimmed), (False, start_trimmed)):
            if not trimmed:
                continue
            n_in = road.n_forward if at_end else road.n_backward
            if not n_in:
                continue
            p = ref[-1] if at_end else ref[0]
            heading = _heading(ref, at_end) * (1 if at_end else -1)
            normal_right = np.array([heading[1], -heading[0]]) * side
            p = p - heading * 1.0
            a = p + normal_right * 0.2
            b = p + normal_right * (n_in * w - 0.2)
            if self.rng.random() < 0.7:
                self._paint(np.stack([a, b]), "solid", "white", markings, 0.4)

    def _parking_spots(self, road: Road, ref: np.ndarray, parking: list[tuple[np.ndarray, float]]) -> None:
        side = self._side()
        for n, direction, flip in ((road.n_forward, -side, False), (road.n_backward, side, True)):
            if not n:
                continue
            line = offset_polyline(ref, direction * (n * road.lane_width_m + road.parking_m / 2))
            s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
            for pos in np.arange(8.0, s[-1] - 8.0, 6.5):
                k = int(np.searchsorted(s, pos))
                t = tangents(line)[min(k, len(line) - 1)]
                heading = np.arctan2(t[1], t[0]) + (np.pi if flip else 0.0)
                parking.append((line[min(k, len(line) - 1)].copy(), float(heading)))

    # ------------------------------------------------------------- junctions
    def _turn(self, heading_in: np.ndarray, heading_out: np.ndarray) -> str:
        """'straight', 'near' (right in RHT), 'far' (left in RHT) or 'uturn'."""
        cos = float(np.dot(heading_in, heading_out))
        cross = _cross(heading_in, heading_out)
        if cos > np.cos(np.radians(35)):
            return "straight"
        if cos < -np.cos(np.radians(25)):
            return "uturn"
        right = cross < 0
        return "near" if right != self.left_hand else "far"

    def _junction(self, node, ends: list[_RoadEnd], lanes, surfaces, markings) -> None:
        pts = np.concatenate([e.edge_points for e in ends] + [e.point[None] for e in ends])
        hull = _convex_hull(pts)
        centroid = hull.mean(axis=0)
        grown = centroid + (hull - centroid) * (1 + self.sidewalk_m / max(np.linalg.norm(hull - centroid, axis=1).min(), 1))
        surfaces.append(Surface("sidewalk", polygon=grown))
        surfaces.append(Surface("asphalt", polygon=hull))
        for a in ends:
            heading_in = -a.heading_out
            for b in ends:
                if b is a or not a.incoming or not b.outgoing:
                    continue
                turn = self._turn(heading_in, b.heading_out)
                if turn == "uturn":
                    continue
                if turn == "straight":
                    n = min(len(a.incoming), len(b.outgoing))
                    pairs = [(a.incoming[k], b.outgoing[k]) for k in range(n)]
                    # Extra outgoing lanes are fed by the outermost incoming lane (a split).
                    pairs += [(a.incoming[n - 1], b.outgoing[k]) for k in range(n, len(b.outgoing))]
                elif turn == "near":
                    pairs = [(a.incoming[-1], b.outgoing[-1])]
                else:
                    pairs = [(a.incoming[0], b.outgoing[0])]
                for i, j in pairs:
                    self._connect(i, j, lanes)

    def _connect(self, i: int, j: int, lanes: list[Lane], in_junction: bool = True) -> int:
        src, dst = lanes[i].centerline, lanes[j].centerline
        curve = hermite_curve(src[-1], _heading(src, True), dst[0], _heading(dst, False))
        lanes.append(Lane(curve, (lanes[i].width_m + lanes[j].width_m) / 2, [j], in_junction))
        lanes[i].successors.append(len(lanes) - 1)
        return len(lanes) - 1

    def _continuation(self, ends: list[_RoadEnd], lanes, surfaces) -> None:
        a, b = ends
        pts = np.concatenate([a.edge_points, b.edge_points])
        surfaces.append(Surface("sidewalk", polyline=np.stack([a.point, b.point]),
                                width_m=float(np.linalg.norm(a.edge_points[0] - a.edge_points[1])) + 2 * self.sidewalk_m))
        surfaces.append(Surface("asphalt", polygon=_convex_hull(pts)))
        for x, y in ((a, b), (b, a)):
            if not x.incoming or not y.outgoing:
                continue
            n_in, n_out = len(x.incoming), len(y.outgoing)
            for k in range(max(n_in, n_out)):
                i = x.incoming[min(k, n_in - 1)]
                j = y.outgoing[min(k, n_out - 1)]
                self._connect(i, j, lanes, in_junction=False)

    def _roundabout(self, node, radius, n_ring, ends: list[_RoadEnd], lanes, surfaces, markings) -> None:
        center = self.nodes[node]
        ccw = not self.left_hand  # right-hand traffic circulates counter-clockwise
        lane_w = float(np.mean([lanes[i].width_m for e in ends for i in (e.incoming + e.outgoing)] or [3.5]))
        outer = radius + n_ring * lane_w / 2 + 0.5
        inner = radius - n_ring * lane_w / 2 - 0.5
        circle = arc_polyline(center, outer + self.sidewalk_m, 0, 2 * np.pi)
        surfaces.append(Surface("sidewalk", polygon=circle))
        surfaces.append(Surface("asphalt", polygon=arc_polyline(center, outer, 0, 2 * np.pi)))
        for e in ends:  # each arm's throat, from its trimmed end to the ring
            throat = center + (e.edge_points - center) * (outer / np.linalg.norm(e.point - center))
            surfaces.append(Surface("asphalt", polygon=_convex_hull(np.concatenate([e.edge_points, throat]))))
        surfaces.append(Surface("curb", polygon=arc_polyline(center, inner + 0.3, 0, 2 * np.pi)))
        surfaces.append(Surface("grass", polygon=arc_polyline(center, inner, 0, 2 * np.pi)))
        # Break points on the ring: entries just downstream of each arm, exits just upstream.
        sign = 1.0 if ccw else -1.0
        delta = np.radians(22.0) * 14.0 / max(radius, 6.0)
        events = []  # (angle, kind, road end)
        for e in ends:
            phi = float(np.arctan2(e.point[1] - center[1], e.point[0] - center[0]))
            if e.incoming:
                events.append(((phi + sign * delta) % (2 * np.pi), "entry", e))
            if e.outgoing:
                events.append(((phi - sign * delta) % (2 * np.pi), "exit", e))
        # Order along the direction of circulation.
        events.sort(key=lambda ev: ev[0] * sign % (2 * np.pi) if ccw else (-ev[0]) % (2 * np.pi))
        angles = [ev[0] for ev in events]
        ring_ids = []
        for k in range(len(events)):
            a0 = angles[k]
            a1 = angles[(k + 1) % len(events)]
            if ccw:
                a1 = a1 if a1 > a0 else a1 + 2 * np.pi
            else:
                a1 = a1 if a1 < a0 else a1 - 2 * np.pi
            lanes.append(Lane(arc_polyline(center, radius, a0, a1), lane_w, [], True))
            ring_ids.append(len(lanes) - 1)
        for k, rid in enumerate(ring_ids):
            lanes[rid].successors.append(ring_ids[(k + 1) % len(ring_ids)])
        for k, (_, kind, e) in enumerate(events):
            if kind == "entry":  # into the ring segment starting at this break point
                self._connect(e.incoming[-1], ring_ids[k], lanes)
            else:  # out of the ring segment ending at it
                self._connect(ring_ids[k - 1], e.outgoing[-1], lanes)
        # The island's edge line.
        self._paint(arc_polyline(center, inner + 0.4, 0, 2 * np.pi), "solid", "white", markings, 0.15)
