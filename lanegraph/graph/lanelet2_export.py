"""A drive's lane map as a Lanelet2 OSM file.

lanegraph's map has centerlines; a lanelet has a left and a right bound. Each lane becomes one lanelet
(``type=lanelet``, ``subtype=road``, ``one_way=yes``) whose bounds are its centerline offset by half a
lane width to either side (``type=virtual``: nothing is known of the paint). Lanelet2 derives
succession from shared bound points, so lanes joined by an edge share the nodes where one ends and
the next starts (all lanes meeting at one place — a split, a merge — share one pair of nodes).
So Lanelet2 sees every lane ending at such a place followed by every lane starting there: where the map
has A → C and B → C and B → D, a routing graph also has A → D (the AV2 replay's map in docs/results.md:
14 edges, 16 Lanelet2 successor links). ``map.geojson`` keeps the edges exactly.

Coordinates: every node has ``local_x`` / ``local_y`` / ``ele`` tags with the world frame's exact
metres (Autoware's convention, which lanegraph's reader takes first), and ``lat`` / ``lon`` from a
spherical tangent plane at ``origin`` (x east, y north), so that tools that read only latitude and
longitude place it too — within that plane's distortion (a few tenths of a percent of distance
against their UTM projection, at the scale of a drive).
Written by hand, not through the ``lanelet2`` package: it is an optional extra; with it installed,
the tests read the file back with it.
"""

from __future__ import annotations

import math
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from lanegraph.atomic_files import atomic_write_text
from lanegraph.graph.lane_map import WorldLane

EARTH_RADIUS_M = 6_378_137.0  # the tangent plane's radius (WGS84's equatorial)
LANE_WIDTH_M = 3.5


def _left_normals(xy: np.ndarray) -> np.ndarray:
    d = np.gradient(xy, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    return np.stack([-d[:, 1], d[:, 0]], axis=1)


def lanelet2_osm(lanes: list[WorldLane], origin: tuple[float, float] = (0.0, 0.0), width_m: float = LANE_WIDTH_M) -> str:
    """The OSM XML text of ``lanes`` (see the module's text); ``origin`` (lat, lon) of the tangent plane."""
    lat0, lon0 = origin
    k = math.pi / 180.0 * EARTH_RADIUS_M
    cos0 = math.cos(math.radians(lat0))
    lanes = [lane for lane in lanes if len(lane.points) >= 2]
    by_id = {lane.id: n for n, lane in enumerate(lanes)}
    # Lane ends joined by edges share nodes: union-find over (lane, 0 = start / 1 = end).
    parent: dict[tuple[int, int], tuple[int, int]] = {}

    def find(a):
        parent.setdefault(a, a)
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for n, lane in enumerate(lanes):
        for j in lane.successors:
            if j in by_id:
                parent[find((n, 1))] = find((by_id[j], 0))
    ends: dict[tuple[int, int], list[tuple[np.ndarray, np.ndarray]]] = {}
    for n, lane in enumerate(lanes):
        p = np.asarray(lane.points, np.float64)
        normals = _left_normals(p[:, :2])
        for side, idx in ((0, 0), (1, -1)):
            ends.setdefault(find((n, side)), []).append((p[idx], normals[idx]))

    nodes: list[str] = []

    def node(xyz) -> int:
        nid = len(nodes) + 1
        x, y, z = (float(v) for v in xyz)
        lat, lon = lat0 + y / k, lon0 + x / (k * cos0)
        nodes.append(f' <node id="{nid}" lat="{lat:.10f}" lon="{lon:.10f}" version="1" visible="true">'
                     f'<tag k="local_x" v="{x:.4f}"/><tag k="local_y" v="{y:.4f}"/><tag k="ele" v="{z:.4f}"/></node>')
        return nid

    shared: dict[tuple[int, int], tuple[int, int]] = {}  # end group → (left node, right node)
    for group, members in ends.items():
        at = np.mean([m[0] for m in members], axis=0)
        normal = np.mean([m[1] for m in members], axis=0)
        normal /= max(float(np.linalg.norm(normal)), 1e-9)
        offset = np.array([normal[0], normal[1], 0.0]) * width_m / 2
        shared[group] = (node(at + offset), node(at - offset))
    ways, relations = [], []
    next_id = 1
    for n, lane in enumerate(lanes):
        p = np.asarray(lane.points, np.float64)
        offset = np.concatenate([_left_normals(p[:, :2]), np.zeros((len(p), 1))], axis=1) * width_m / 2
        (sl, sr), (el, er) = shared[find((n, 0))], shared[find((n, 1))]
        bounds = []
        for first, last, pts in ((sl, el, p + offset), (sr, er, p - offset)):
            refs = [first] + [node(q) for q in pts[1:-1]] + [last]
            wid = next_id
            next_id += 1
            ways.append(f' <way id="{wid}" version="1" visible="true">' + "".join(f'<nd ref="{r}"/>' for r in refs)
                        + '<tag k="type" v="virtual"/></way>')
            bounds.append(wid)
        rid = next_id
        next_id += 1
        relations.append(f' <relation id="{rid}" version="1" visible="true">'
                         f'<member type="way" ref="{bounds[0]}" role="left"/><member type="way" ref="{bounds[1]}" role="right"/>'
                         f'<tag k="type" v="lanelet"/><tag k="subtype" v="road"/><tag k="location" v="urban"/>'
                         f'<tag k="one_way" v="yes"/><tag k="participant:vehicle" v="yes"/>'
                         f'<tag k="lanegraph:lane" v={quoteattr(str(lane.id))}/>'
                         f'<tag k="lanegraph:support" v="{int(lane.support)}"/></relation>')
    # Way and relation ids follow the nodes' (OSM ids are per element type, but some readers want them distinct).
    offset_ids = len(nodes)
    text = "\n".join(['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="lanegraph">', *nodes,
                      *(_shift_ids(w, offset_ids) for w in ways), *(_shift_ids(r, offset_ids) for r in relations), "</osm>"])
    return text + "\n"


def _shift_ids(element: str, by: int) -> str:
    """Add ``by`` to a way's or relation's own id and to the way ids it refers to (not to node refs)."""
    import re

    element = re.sub(r'^( <(?:way|relation) id=")(\d+)', lambda m: m.group(1) + str(int(m.group(2)) + by), element)
    return re.sub(r'(<member type="way" ref=")(\d+)', lambda m: m.group(1) + str(int(m.group(2)) + by), element)


def write_lanelet2_osm(path: str | Path, lanes: list[WorldLane], origin: tuple[float, float] = (0.0, 0.0)) -> None:
    """Write :func:`lanelet2_osm` of ``lanes`` atomically."""
    atomic_write_text(path, lanelet2_osm(lanes, origin))
