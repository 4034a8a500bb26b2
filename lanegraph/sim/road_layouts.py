"""Procedural road layouts: city grids with 4-way and T junctions, winding corridors with merges
and splits, and roundabouts — each a :class:`~lanegraph.sim.road_network.RoadNetwork`.

Every layout is a pure function of a random generator, so a seed fixes the scene. Roads leaving
the layout run on for a few hundred metres so that a 20 s drive never reaches their ends.
"""

from __future__ import annotations

import numpy as np

from lanegraph.sim.road_network import RoadNetwork, RoadNetworkBuilder, arc_polyline

LAYOUTS = ("grid", "corridor", "roundabout")
_OUTER_M = 320.0  # how far roads leaving a layout run on


def _lane_counts(rng: np.random.Generator, allow_one_way: bool = True) -> tuple[int, int]:
    if allow_one_way and rng.random() < 0.15:
        return int(rng.integers(1, 4)), 0
    n = int(rng.choice([1, 1, 2, 2, 3, 4], p=[0.3, 0.1, 0.3, 0.1, 0.15, 0.05]))
    return n, n if rng.random() < 0.8 else max(1, n - 1)


def _builder(rng: np.random.Generator, left_hand: bool) -> RoadNetworkBuilder:
    return RoadNetworkBuilder(
        left_hand=left_hand, rng=rng, sidewalk_m=float(rng.uniform(2.0, 4.5)),
        marking_wear=(0.0, float(rng.uniform(0.1, 0.55))), missing_marking_p=float(rng.uniform(0.0, 0.15)),
        yellow_center=bool(rng.random() < 0.3),
    )


def grid_layout(rng: np.random.Generator, left_hand: bool = False) -> RoadNetwork:
    """A city grid of 4×4 nodes, jittered and rotated, some streets removed (T junctions), one-ways."""
    b = _builder(rng, left_hand)
    nx, ny = 4, 4
    spacing = rng.uniform(55.0, 95.0, size=2)
    angle = rng.uniform(0, np.pi)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    ids = {}
    for i in range(nx):
        for j in range(ny):
            p = np.array([i * spacing[0], j * spacing[1]]) + rng.normal(0, 4.0, 2)
            ids[i, j] = b.add_node(rot @ p)
    lane_w = float(rng.uniform(3.0, 3.75))
    streets = [((i, j), (i + 1, j)) for i in range(nx - 1) for j in range(ny)]
    streets += [((i, j), (i, j + 1)) for i in range(nx) for j in range(ny - 1)]
    removed = set()
    for s in rng.permutation(len(streets))[: int(rng.integers(0, 5))]:
        if streets[s][0] != (1, 1) and streets[s][1] != (1, 1):  # keep one 4-way junction for sure
            removed.add(s)
    for k, (p, q) in enumerate(streets):
        if k in removed:
            continue
        n_f, n_b = _lane_counts(rng)
        if rng.random() < 0.5:
            n_f, n_b = n_b, n_f
        if n_f == 0 and n_b == 0:
            n_f = 1
        bend = None
        if rng.random() < 0.3:  # a gently curved street
            mid = (b.nodes[ids[p]] + b.nodes[ids[q]]) / 2
            d = b.nodes[ids[q]] - b.nodes[ids[p]]
            bend = (mid + np.array([-d[1], d[0]]) / np.linalg.norm(d) * rng.uniform(-8, 8))[None]
        b.add_road(ids[p], ids[q], n_f, n_b, lane_w, via=bend, parking_m=2.2 if rng.random() < 0.35 else 0.0)
    # Streets leaving the grid on all sides.
    for (i, j), node in ids.items():
        outward = []
        if i == 0:
            outward.append(np.array([-1.0, 0.0]))
        if i == nx - 1:
            outward.append(np.array([1.0, 0.0]))
        if j == 0:
            outward.append(np.array([0.0, -1.0]))
        if j == ny - 1:
            outward.append(np.array([0.0, 1.0]))
        for d in outward:
            if (i, j) in ((0, 0), (nx - 1, 0), (0, ny - 1), (nx - 1, ny - 1)) and rng.random() < 0.5:
                continue  # corners are often L-shaped
            far = b.add_node(b.nodes[node] + rot @ d * _OUTER_M)
            n_f, n_b = _lane_counts(rng, allow_one_way=False)
            b.add_road(node, far, n_f, n_b, lane_w, parking_m=2.2 if rng.random() < 0.3 else 0.0)
    return b.build()


def corridor_layout(rng: np.random.Generator, left_hand: bool = False) -> RoadNetwork:
    """A long winding road of straights and arcs whose lane count changes (merges and splits)."""
    b = _builder(rng, left_hand)
    pts = [np.zeros(2)]
    heading = rng.uniform(-np.pi, np.pi)
    total = 0.0
    while total < 700.0:
        if rng.random() < 0.5:
            length = rng.uniform(40.0, 120.0)
            d = np.array([np.cos(heading), np.sin(heading)])
            n = int(length / 2.0)
            pts += [pts[-1] + d * (k + 1) * 2.0 for k in range(n)]
            total += length
        else:
            radius = rng.uniform(40.0, 180.0)
            turn = rng.uniform(0.3, 1.2) * rng.choice([-1, 1])
            center = pts[-1] + radius * np.array([np.cos(heading + np.sign(turn) * np.pi / 2),
                                                  np.sin(heading + np.sign(turn) * np.pi / 2)])
            a0 = np.arctan2(pts[-1][1] - center[1], pts[-1][0] - center[0])
            arc = arc_polyline(center, radius, a0, a0 + turn)
            pts += list(arc[1:])
            heading += turn
            total += abs(turn) * radius
    line = np.array(pts)
    # Sections with their own lane counts; nodes between them are merges/splits.
    cuts = np.sort(rng.uniform(0.15, 0.85, size=int(rng.integers(1, 4))))
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
    # Nodes along the corridor: lane-count changes ("cut") and T junctions with side roads ("tee").
    marks = [(c * s[-1], "cut") for c in cuts]
    pos = rng.uniform(60.0, 160.0)
    while pos < s[-1] - 60.0:
        if rng.random() < 0.75:
            marks.append((pos, "tee"))
        pos += rng.uniform(120.0, 220.0)
    idx, kinds = [0], ["end"]
    for arc, kind in sorted(marks):
        k = int(np.searchsorted(s, arc))
        if s[k] - s[idx[-1]] >= 40.0 and s[-1] - s[k] >= 40.0:  # sections at least 40 m long
            idx.append(k)
            kinds.append(kind)
    idx.append(len(line) - 1)
    kinds.append("end")
    one_way = rng.random() < 0.2
    lane_w = float(rng.uniform(3.0, 3.75))
    nodes = [b.add_node(line[k]) for k in idx]
    n_f = int(rng.integers(1, 4))
    n_b = 0 if one_way else int(rng.integers(1, 3))
    for k in range(len(idx) - 1):
        if k > 0 and kinds[k] == "cut":  # change the lane count by one in one direction
            if rng.random() < 0.5 or one_way:
                n_f = int(np.clip(n_f + rng.choice([-1, 1]), 1, 4))
            else:
                n_b = int(np.clip(n_b + rng.choice([-1, 1]), 1, 3))
        b.add_road_polyline(nodes[k], nodes[k + 1], line[idx[k]: idx[k + 1] + 1], n_f, n_b, lane_w,
                            parking_m=2.2 if rng.random() < 0.25 else 0.0)
    for k, kind in enumerate(kinds):
        if kind != "tee":
            continue
        t = line[min(idx[k] + 2, len(line) - 1)] - line[max(idx[k] - 2, 0)]
        heading = np.arctan2(t[1], t[0]) + rng.choice([-1, 1]) * rng.uniform(np.radians(65), np.radians(115))
        far = b.add_node(line[idx[k]] + _OUTER_M * np.array([np.cos(heading), np.sin(heading)]))
        n_side = int(rng.choice([1, 1, 2]))
        b.add_road(nodes[k], far, n_side, n_side, lane_w)
    return b.build()


def roundabout_layout(rng: np.random.Generator, left_hand: bool = False) -> RoadNetwork:
    """A roundabout with 3–5 arms, each running on for a few hundred metres (some with a junction)."""
    b = _builder(rng, left_hand)
    center = b.add_node(np.zeros(2))
    radius = float(rng.uniform(12.0, 22.0))
    n_arms = int(rng.integers(3, 6))
    # Evenly spread arms, jittered.
    angles = np.linspace(0, 2 * np.pi, n_arms, endpoint=False) + rng.uniform(0, 2 * np.pi) + rng.normal(0, 0.15, n_arms)
    lane_w = float(rng.uniform(3.2, 3.75))
    for a in angles:
        d = np.array([np.cos(a), np.sin(a)])
        far = b.add_node(d * _OUTER_M)
        n = int(rng.choice([1, 1, 2]))
        bend = (d * _OUTER_M / 2 + np.array([-d[1], d[0]]) * rng.uniform(-15, 15))[None]
        b.add_road(far, center, n, n, lane_w, via=bend)
    b.make_roundabout(center, radius, ring_lanes=1)
    return b.build()


def make_layout(kind: str, rng: np.random.Generator, left_hand: bool = False) -> RoadNetwork:
    if kind == "grid":
        return grid_layout(rng, left_hand)
    if kind == "corridor":
        return corridor_layout(rng, left_hand)
    if kind == "roundabout":
        return roundabout_layout(rng, left_hand)
    raise ValueError(f"unknown layout {kind!r}; expected one of {LAYOUTS}")
