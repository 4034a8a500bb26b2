"""Things standing on the ground of a synthetic scene: buildings, trees, parked and moving vehicles.

Every object is a vertical box (a convex footprint extruded between two heights), which is all
the renderer needs for exact occlusion: boxes standing on a plane are drawn in a visibility
order of their footprints. Placement keeps buildings and trees off the roads and sidewalks.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from shapely import STRtree
from shapely.geometry import LineString, Polygon
from shapely.ops import unary_union

from lanegraph.sim.driving import move_along, random_route, route_polyline
from lanegraph.sim.road_network import RoadNetwork

VEHICLE_COLORS = np.array([
    [235, 235, 235], [30, 30, 32], [140, 142, 148], [180, 30, 30], [25, 50, 120], [200, 200, 205],
    [90, 95, 100], [20, 90, 60], [210, 170, 40], [120, 60, 30], [60, 60, 70], [245, 245, 240],
], dtype=np.float64)
BUILDING_COLORS = np.array([
    [200, 190, 170], [170, 160, 150], [150, 110, 90], [190, 190, 195], [120, 120, 125], [210, 200, 185],
    [160, 130, 110], [100, 105, 115],
], dtype=np.float64)


@dataclass
class Box:
    """A vertical box: ``footprint`` (4, 2) world xy corners (counter-clockwise), from ``z0_m`` to ``z1_m``.

    ``kind`` is 'building' | 'trunk' | 'crown' | 'vehicle'; ``color`` RGB (3,) in 0–255;
    ``group`` ties parts of one object (a tree's trunk and crown) together for draw ordering.
    """

    footprint: np.ndarray
    z0_m: float
    z1_m: float
    color: np.ndarray
    kind: str
    group: int = -1
    windows: int = 0  # building floors / vehicle window band (0 = none)
    ground_z_m: float = 0.0  # height of the ground it stands on (shadows fall there)

    def lifted(self, dz: float) -> "Box":
        """The same box standing on ground ``dz`` metres higher."""
        return Box(self.footprint, self.z0_m + dz, self.z1_m + dz, self.color, self.kind, self.group, self.windows,
                   self.ground_z_m + dz)


def box_footprint(center, length: float, width: float, heading: float) -> np.ndarray:
    """Counter-clockwise corners (4, 2) of a rectangle ``length`` along ``heading``, ``width`` across."""
    c, s = np.cos(heading), np.sin(heading)
    ax, ay = np.array([c, s]) * length / 2, np.array([-s, c]) * width / 2
    center = np.asarray(center, dtype=np.float64)
    return np.stack([center - ax - ay, center + ax - ay, center + ax + ay, center - ax + ay])


@dataclass
class MovingVehicle:
    """A vehicle following ``line`` from ``start_m`` at ``speed`` m/s; its box at time t by :meth:`box_at`."""

    line: np.ndarray
    start_m: float
    speed: float
    length: float
    width: float
    height: float
    color: np.ndarray
    group: int
    times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    headings: np.ndarray = field(default_factory=lambda: np.zeros(0))
    present: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))

    def precompute(self, times_s: np.ndarray) -> None:
        self.times_s = times_s
        self.positions, self.headings, self.present = move_along(self.line, self.start_m, self.speed, times_s)

    def box_at(self, frame: int) -> Box | None:
        if not self.present[frame]:
            return None
        fp = box_footprint(self.positions[frame], self.length, self.width, self.headings[frame])
        return Box(fp, 0.0, self.height, self.color, "vehicle", self.group, windows=1)


def road_area(network: RoadNetwork, margin_m: float) -> Polygon:
    """Union of every lane's band (its width plus ``margin_m`` on each side)."""
    # Simplified centerlines buffer far faster and differ by centimetres.
    bands = [LineString(l.centerline).simplify(0.05).buffer(l.width_m / 2 + margin_m, cap_style="flat", quad_segs=2)
             for l in network.lanes]
    return unary_union(bands)


def _vehicle_size(rng: np.random.Generator) -> tuple[float, float, float]:
    r = rng.random()
    if r < 0.08:  # bus or truck
        return float(rng.uniform(8.0, 12.0)), float(rng.uniform(2.4, 2.6)), float(rng.uniform(2.8, 3.4))
    if r < 0.25:  # van / SUV
        return float(rng.uniform(4.6, 5.4)), float(rng.uniform(1.9, 2.1)), float(rng.uniform(1.8, 2.2))
    return float(rng.uniform(3.8, 4.9)), float(rng.uniform(1.7, 1.9)), float(rng.uniform(1.4, 1.6))


def place_static_objects(
    network: RoadNetwork, rng: np.random.Generator, region_center: np.ndarray, region_radius_m: float,
    building_density: float = 0.7, tree_density: float = 0.6, parked_share: float = 0.6,
) -> list[Box]:
    """Buildings along the roads beyond the sidewalks, trees on the sidewalks, cars in parking strips.

    Only objects within ``region_radius_m`` of ``region_center`` are placed (the part of the world
    the drive can see).
    """
    boxes: list[Box] = []
    group = 0
    road = road_area(network, margin_m=0.3)
    blocked = road_area(network, margin_m=4.5).buffer(0.0)  # roads + sidewalks + setback
    taken: list[Polygon] = []
    center = np.asarray(region_center, float)

    def free(poly: Polygon, forbid) -> bool:
        if poly.intersects(forbid):
            return False
        return not any(poly.intersects(t) for t in taken)

    # Candidate frontage lines: the road lanes' outer offsets.
    for lane in network.lanes:
        if lane.in_junction:
            continue
        line = lane.centerline
        if np.min(np.linalg.norm(line - center, axis=1)) > region_radius_m:
            continue
        t = np.gradient(line, axis=0)
        t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
        right = np.stack([t[:, 1], -t[:, 0]], axis=1)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
        pos = rng.uniform(0, 10)
        while pos < s[-1]:
            k = int(np.searchsorted(s, pos, side="right") - 1)
            p, r, heading = line[k], right[k], float(np.arctan2(t[k, 1], t[k, 0]))
            if np.linalg.norm(p - center) > region_radius_m:
                pos += 20.0
                continue
            if rng.random() < building_density:
                frontage = rng.uniform(10.0, 35.0)
                depth = rng.uniform(10.0, 25.0)
                setback = rng.uniform(6.5, 12.0)
                c = p + r * (setback + depth / 2)
                fp = box_footprint(c + t[k] * frontage / 2, frontage, depth, heading)
                poly = Polygon(fp)
                if free(poly, blocked):
                    color = BUILDING_COLORS[rng.integers(len(BUILDING_COLORS))] * rng.uniform(0.85, 1.1)
                    height = float(rng.choice([rng.uniform(4, 9), rng.uniform(9, 20), rng.uniform(20, 40)], p=[0.4, 0.4, 0.2]))
                    boxes.append(Box(fp, 0.0, height, color, "building", group, windows=max(int(height / 3.2), 1)))
                    group += 1
                    taken.append(poly)
                pos += frontage + rng.uniform(2.0, 15.0)
            else:
                pos += rng.uniform(8.0, 25.0)
        # Trees on the sidewalk, just beyond the curb.
        pos = rng.uniform(0, 10)
        while pos < s[-1] and rng.random() < tree_density + 0.3:
            k = int(np.searchsorted(s, pos, side="right") - 1)
            p, r = line[k], right[k]
            trunk_c = p + r * (lane.width_m / 2 + rng.uniform(1.2, 2.5))
            if np.linalg.norm(trunk_c - center) < region_radius_m and rng.random() < tree_density:
                crown_r = rng.uniform(1.2, 2.6)
                crown = Polygon(box_footprint(trunk_c, 2 * crown_r, 2 * crown_r, rng.uniform(0, np.pi)))
                trunk_poly = Polygon(box_footprint(trunk_c, 0.35, 0.35, 0.0))
                if not trunk_poly.intersects(road) and free(crown, road.buffer(-0.2)):
                    trunk_h = rng.uniform(1.8, 3.0)
                    green = np.array([50, 95, 40]) * rng.uniform(0.7, 1.3)
                    boxes.append(Box(box_footprint(trunk_c, 0.35, 0.35, 0.0), 0.0, trunk_h, np.array([90, 70, 50.0]),
                                     "trunk", group))
                    boxes.append(Box(np.asarray(crown.exterior.coords)[:4], trunk_h, trunk_h + rng.uniform(2.5, 6.0),
                                     green, "crown", group))
                    group += 1
                    taken.append(crown)
            pos += rng.uniform(7.0, 16.0)

    for xy, heading in network.parking_spots:
        if np.linalg.norm(xy - center) > region_radius_m or rng.random() > parked_share:
            continue
        length, width, height = _vehicle_size(rng)
        length = min(length, 5.2)
        fp = box_footprint(xy, length, width, heading + rng.normal(0, 0.03))
        poly = Polygon(fp)
        if any(poly.intersects(t) for t in taken):
            continue
        boxes.append(Box(fp, 0.0, height, VEHICLE_COLORS[rng.integers(len(VEHICLE_COLORS))], "vehicle", group, 1))
        group += 1
        taken.append(poly)
    return boxes


def place_traffic(
    network: RoadNetwork, rng: np.random.Generator, times_s: np.ndarray, ego_route: list[int],
    ego_arc_m: np.ndarray, ego_line: np.ndarray, region_center: np.ndarray, region_radius_m: float,
    n_vehicles: int = 12, leader_p: float = 0.6, first_group: int = 100000,
) -> list[MovingVehicle]:
    """Moving vehicles on routes of their own (not the ego's lanes), plus maybe one leading the ego."""
    vehicles: list[MovingVehicle] = []
    ego_lanes = set(ego_route)
    candidates = [i for i, l in enumerate(network.lanes)
                  if i not in ego_lanes and np.min(np.linalg.norm(l.centerline - region_center, axis=1)) < region_radius_m]
    group = first_group
    duration = float(times_s[-1] - times_s[0]) if len(times_s) else 0.0
    for _ in range(n_vehicles if candidates else 0):
        start = int(rng.choice(candidates))
        speed = float(rng.uniform(4.0, 13.0))
        try:
            route = random_route(network, rng, speed * duration + 80.0, start_lane=start, tries=5,
                                 avoid_junction_start=False)
        except ValueError:
            continue
        if any(i in ego_lanes for i in route):
            # Crossing the ego's route is fine, following it is not (the ego would drive into it).
            route = route[: next(k for k, i in enumerate(route) if i in ego_lanes)]
            if not route:
                continue
        line = route_polyline(network, route)
        length, width, height = _vehicle_size(rng)
        v = MovingVehicle(line, float(rng.uniform(-40.0, 40.0)), speed, length, width, height,
                          VEHICLE_COLORS[rng.integers(len(VEHICLE_COLORS))], group)
        v.precompute(times_s)
        vehicles.append(v)
        group += 1
    if rng.random() < leader_p:
        # A car ahead in the ego's lane, keeping a slowly varying gap: it hides the lane ahead.
        gap = rng.uniform(12.0, 35.0) + 6.0 * np.sin(2 * np.pi * times_s / rng.uniform(10, 25) + rng.uniform(0, 6))
        length, width, height = _vehicle_size(rng)
        leader = MovingVehicle(ego_line, 0.0, 0.0, length, width, height,
                               VEHICLE_COLORS[rng.integers(len(VEHICLE_COLORS))], group)
        seg = np.linalg.norm(np.diff(ego_line, axis=0), axis=1)
        s_line = np.concatenate([[0.0], np.cumsum(seg)])
        s = np.clip(ego_arc_m + gap, 0, s_line[-1] - 0.6)
        pos = np.stack([np.interp(s, s_line, ego_line[:, 0]), np.interp(s, s_line, ego_line[:, 1])], axis=1)
        ahead = np.stack([np.interp(s + 0.5, s_line, ego_line[:, 0]), np.interp(s + 0.5, s_line, ego_line[:, 1])], axis=1)
        leader.times_s, leader.positions = times_s, pos
        leader.headings = np.arctan2(ahead[:, 1] - pos[:, 1], ahead[:, 0] - pos[:, 0])
        leader.present = ego_arc_m + gap < s_line[-1] - 0.6
        vehicles.append(leader)
    return vehicles


def spatial_index(boxes: list[Box]) -> STRtree:
    return STRtree([Polygon(b.footprint) for b in boxes])
