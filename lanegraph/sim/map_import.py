"""Real road maps as road networks for the synthetic world: Argoverse 2 map JSON and Lanelet2 OSM.

Both give lanes as a left and a right boundary with their paint, plus successors. The importers
turn them into :class:`~lanegraph.sim.road_network.RoadNetwork` (centerline = mean of the boundaries
at equal arc-length fractions, width = their mean distance, asphalt = the polygon between them,
markings = the painted boundaries), in a local metric frame, so that the renderer can paint the
real road and :mod:`lanegraph.data.map_labels` can label views of it exactly as for generated towns.

Lanelet2: lanelets of subtype road or highway; coordinates from the nodes' ``local_x``/``local_y``
tags when present, else lat/lon projected onto a tangent plane at ``origin`` (good to centimetres
over a few kilometres); bounds are oriented so that the way with the role left lies on the left of travel; a
lanelet that is not one-way gives one lane per direction; B follows A when A's two bounds end
where B's begin.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lanegraph.errors import InputError
from lanegraph.input_files import BULK_LIMIT_BYTES, read_text_file
from lanegraph.sim.road_network import SPACING_M, Lane, Marking, RoadNetwork, Surface

if TYPE_CHECKING:
    from lanegraph.sim.world import GivenWorld

EARTH_RADIUS_M = 6_378_137.0


@dataclass
class MapLane:
    """One lane of an imported map: boundaries (N, 3) world metres in travel direction, their paint."""

    left: np.ndarray
    right: np.ndarray
    successors: list[int]
    left_paint: tuple[str, str] | None = None  # (style solid|dashed|double, colour white|yellow) or None
    right_paint: tuple[str, str] | None = None
    in_junction: bool = False

    @property
    def centerline(self) -> np.ndarray:
        from lanegraph.data.av2_log import lane_centerline

        return lane_centerline(self.left, self.right, SPACING_M)


def _av2_paint(mark: str | None) -> tuple[str, str] | None:
    """AV2 lane mark types (e.g. DASHED_WHITE, DOUBLE_SOLID_YELLOW, SOLID_DASH_WHITE, NONE) → paint."""
    if not mark or mark in ("NONE", "UNKNOWN"):
        return None
    color = "yellow" if "YELLOW" in mark else "white"
    if mark.startswith("DOUBLE") or mark.count("_") >= 2 and ("SOLID_DASH" in mark or "DASH_SOLID" in mark):
        return ("double", color)
    return ("dashed" if "DASH" in mark else "solid", color)


def read_av2_map_lanes(path: str | Path) -> list[MapLane]:
    """Vehicle and bus lanes of an Argoverse 2 map file, with boundaries, paint and successors."""
    from lanegraph.data.av2_log import read_av2_lane_segments, successor_indices

    segments = read_av2_lane_segments(path)
    return [MapLane(s.left, s.right, succ, _av2_paint(s.left_mark), _av2_paint(s.right_mark), s.is_intersection)
            for s, succ in zip(segments, successor_indices(segments))]


def _lanelet_paint(tags: dict) -> tuple[str, str] | None:
    kind, sub = tags.get("type"), tags.get("subtype")
    if kind not in ("line_thin", "line_thick"):
        return None  # curbs, virtual lines, walls, road borders: not paint
    color = tags.get("color", "white")
    return ("double" if sub in ("solid_solid", "dashed_solid", "solid_dashed") else "dashed" if sub == "dashed" else "solid",
            "yellow" if color == "yellow" else "white")


def read_lanelet2_lanes(path: str | Path, origin: tuple[float, float] | None = None) -> list[MapLane]:
    """Road and highway lanelets of a Lanelet2 OSM file as lanes (local metres, x east, y north).

    ``origin`` (lat, lon) of the tangent plane; default: the mean of the nodes used.
    """
    import xml.etree.ElementTree as ET

    path = Path(path)
    text = read_text_file(path, "map file", BULK_LIMIT_BYTES)  # strict UTF-8: a mangled name or number is refused, not replaced
    if re.search(r"<!DOCTYPE|<!ENTITY", text):  # anywhere: an entity declared late still expands
        raise InputError(f"{path}: DTDs and entities are not accepted in map files")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise InputError(f"{path}: not valid XML ({e})") from None
    except RecursionError:
        raise InputError(f"{path}: XML nested too deep") from None
    if root.tag != "osm":
        raise InputError(f"{path}: not an OSM file (root element <{root.tag}>)")

    def tags(e) -> dict:
        return {t.get("k"): t.get("v") for t in e.findall("tag")}

    nodes: dict[str, tuple[float, float, float]] = {}
    latlon: dict[str, tuple[float, float]] = {}
    for n in root.findall("node"):
        t = tags(n)
        local = "local_x" in t and "local_y" in t
        try:
            at = ((float(t["local_x"]), float(t["local_y"]), float(t.get("ele", 0.0))) if local
                  else (float(n.get("lat")), float(n.get("lon"))))
        except (TypeError, ValueError):
            raise InputError(f"{path}: node {n.get('id')}: no usable coordinates") from None
        # 1e999 reads as inf; metres beyond 1e7 are off the Earth, as are latitudes beyond ±90° and longitudes ±180°.
        if not all(math.isfinite(v) for v in at) or (max(map(abs, at)) > 1e7 if local else
                                                     abs(at[0]) > 90 or abs(at[1]) > 180):
            raise InputError(f"{path}: node {n.get('id')}: coordinates {at} are no place on Earth")
        (nodes if local else latlon)[n.get("id")] = at
    if latlon:
        lat0, lon0 = origin if origin is not None else tuple(np.mean(list(latlon.values()), axis=0))
        k = math.pi / 180.0 * EARTH_RADIUS_M
        for nid, (lat, lon) in latlon.items():
            nodes[nid] = ((lon - lon0) * k * math.cos(math.radians(lat0)), (lat - lat0) * k, 0.0)
    ways = {}
    for w in root.findall("way"):
        refs = [nd.get("ref") for nd in w.findall("nd")]
        missing = [r for r in refs if r not in nodes]
        if missing:
            raise InputError(f"{path}: way {w.get('id')}: node {missing[0]} is not in the file")
        ways[w.get("id")] = (np.array([nodes[r] for r in refs], dtype=np.float64), tags(w))

    pieces = []  # (left, right, left_tags, right_tags)
    for rel in root.findall("relation"):
        t = tags(rel)
        if t.get("type") != "lanelet" or t.get("subtype", "road") not in ("road", "highway"):
            continue
        members = {m.get("role"): m.get("ref") for m in rel.findall("member") if m.get("type") == "way"}
        if "left" not in members or "right" not in members:
            raise InputError(f"{path}: lanelet {rel.get('id')}: needs a left and a right way")
        for role in ("left", "right"):
            if members[role] not in ways:
                raise InputError(f"{path}: lanelet {rel.get('id')}: way {members[role]} is not in the file")
        (left, lt), (right, rt) = ways[members["left"]], ways[members["right"]]
        if len(left) < 2 or len(right) < 2:
            continue
        # Orient both bounds the same way, then so that the left bound is on the left of travel.
        if (np.linalg.norm(left[0] - right[0]) + np.linalg.norm(left[-1] - right[-1])
                > np.linalg.norm(left[0] - right[-1]) + np.linalg.norm(left[-1] - right[0])):
            right = right[::-1]
        if left_of_travel(left, right) < 0:  # the roles are right: the lanelet runs the other way
            left, right = left[::-1], right[::-1]
        pieces.append((left, right, lt, rt, t.get("one_way", "yes") != "no"))
    lanes: list[MapLane] = []
    for left, right, lt, rt, one_way in pieces:
        junction = lt.get("type") == "virtual" and rt.get("type") == "virtual"
        lanes.append(MapLane(left, right, [], _lanelet_paint(lt), _lanelet_paint(rt), junction))
        if not one_way:  # the other direction: bounds swapped and reversed
            lanes.append(MapLane(right[::-1], left[::-1], [], _lanelet_paint(rt), _lanelet_paint(lt), junction))
    if not lanes:
        raise InputError(f"{path}: no road lanelets")
    _connect_by_ends(lanes)
    return lanes


def left_of_travel(left: np.ndarray, right: np.ndarray, n: int = 20) -> float:
    """> 0 when ``left`` lies on the left of the direction both bounds run in (summed along the lane)."""
    from lanegraph.data.av2_log import _resample

    lp, rp = _resample(left[:, :2], n), _resample(right[:, :2], n)
    t = np.gradient(0.5 * (lp + rp), axis=0)
    side = lp - rp
    return float(np.sum(t[:, 0] * side[:, 1] - t[:, 1] * side[:, 0]))


def _connect_by_ends(lanes: list[MapLane], tol_m: float = 0.3) -> None:
    """B follows A when A's left and right bounds end where B's begin."""
    starts = np.array([np.concatenate([l.left[0, :2], l.right[0, :2]]) for l in lanes])
    for a, lane in enumerate(lanes):
        end = np.concatenate([lane.left[-1, :2], lane.right[-1, :2]])
        d = np.maximum(np.linalg.norm(starts[:, :2] - end[:2], axis=1), np.linalg.norm(starts[:, 2:] - end[2:], axis=1))
        lane.successors = [int(b) for b in np.nonzero(d < tol_m)[0] if b != a]


def network_from_map_lanes(lanes: list[MapLane], left_hand: bool = False) -> tuple[RoadNetwork, np.ndarray]:
    """A road network (2-D, centred: the returned offset (2,) was subtracted) and the lanes' mean height."""
    offset = np.mean(np.concatenate([l.left[:, :2] for l in lanes]), axis=0)
    out_lanes, surfaces, markings = [], [], []
    for lane in lanes:
        c = lane.centerline
        width = float(np.mean(np.linalg.norm(_pairs(lane.left, lane.right, len(c)), axis=1)))
        out_lanes.append(Lane(c[:, :2] - offset, max(width, 2.0), list(lane.successors), lane.in_junction))
        polygon = np.concatenate([lane.left[:, :2], lane.right[::-1, :2]]) - offset
        surfaces.append(Surface("asphalt", polygon=polygon))
        for bound, paint in ((lane.left, lane.left_paint), (lane.right, lane.right_paint)):
            if paint is not None:
                markings.append(Marking(bound[:, :2] - offset, paint[0], paint[1]))
    return RoadNetwork(out_lanes, surfaces, markings, left_hand=left_hand), offset


def _pairs(left: np.ndarray, right: np.ndarray, n: int) -> np.ndarray:
    from lanegraph.data.av2_log import _resample

    return (_resample(left, n) - _resample(right, n))[:, :2]


def read_map(path: str | Path, map_format: str | None = None) -> list[MapLane]:
    """Lanes of a map file: ``av2`` (JSON) or ``lanelet2`` (OSM); the format follows the extension if not given."""
    path = Path(path)
    fmt = map_format or ("lanelet2" if path.suffix.lower() == ".osm" else "av2" if path.suffix.lower() == ".json" else None)
    if fmt == "av2":
        return read_av2_map_lanes(path)
    if fmt == "lanelet2":
        return read_lanelet2_lanes(path)
    raise InputError(f"{path}: unknown map format (pass --map-format av2 or lanelet2)")


def given_world(path: str | Path, map_format: str | None = None) -> "GivenWorld":
    """A map file as a world for the synthetic sequences.

    An Argoverse 2 map inside its log folder (``<log>/map/log_map_archive_*.json``) brings the log's
    recorded ego trajectory and real front-camera calibration along; any other map is driven on
    random routes with the usual random camera mounts.
    """
    from lanegraph.sim.world import GivenWorld

    path = Path(path)
    lanes = read_map(path, map_format)
    kind = map_format or ("lanelet2" if path.suffix.lower() == ".osm" else "av2")
    network, offset = network_from_map_lanes(lanes)
    log_dir = path.parent.parent
    if kind == "av2" and path.parent.name == "map" and (log_dir / "city_SE3_egovehicle.feather").exists():
        from lanegraph.data.av2_log import read_av2_camera, read_av2_poses

        camera, _ = read_av2_camera(log_dir)
        track, _ = read_av2_poses(log_dir)
        return GivenWorld(log_dir.name[:8], kind, network, offset, camera, (track.timestamps_s, track.world_from_ego))
    name = re.sub(r"[^A-Za-z0-9_-]+", "_", path.stem)[:24] or "map"
    return GivenWorld(name, kind, network, offset)
