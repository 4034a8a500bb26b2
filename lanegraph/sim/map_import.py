"""Real road maps as road networks for the synthetic world: Argoverse 2 map JSON and Lanelet2 OSM.

Both give lanes as a left and a right boundary with their paint, plus successors. The importers
turn them into :class:`~lanegraph.sim.road_network.RoadNetwork` (centerline = mean of the boundaries
at equal arc-length fractions, width = their mean distance, asphalt = the polygon between them,
markings = the painted boundaries), in a local metric frame, so that the renderer can paint the
real road and :mod:`lanegraph.data.map_labels` can label views of it exactly as for generated towns.

Lanelet2: the lanelets a car may drive (subtype road or highway, no ``participant:*`` tags that leave
vehicles out); coordinates from the nodes' ``local_x``/``local_y`` tags when present, else lat/lon in
metres east and north of ``origin`` in its UTM zone (what lanelet2's ``UtmProjector`` gives); bounds are
oriented so that the way with the role left lies on the left of travel; a lanelet that is not one-way
gives one lane per direction; B follows A when A's two bounds end where B's begin. With the
``lanelet2`` package installed it reads the map instead (the same lanes: see :func:`read_lanelet2_lanes`).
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

# The shortest drive on a map with random routes: a map too small for ``--duration`` gets shorter clips
# (lanegraph.sim.dataset_writer.map_sequence), down to this. lanegraph.sim.world asks a route to cover the
# drive at up to 15 m/s plus 60 m of road ahead, so a map needs a chain of successor lanes this long.
MIN_DRIVE_S = 2.0
MIN_ROUTE_M = MIN_DRIVE_S * 15.0 + 60.0


@dataclass
class MapLane:
    """One lane of an imported map: boundaries (N, 3) world metres in travel direction, their paint."""

    left: np.ndarray
    right: np.ndarray
    successors: list[int]
    left_paint: tuple[str, str] | None = None  # (style solid|dashed|double, colour white|yellow) or None
    right_paint: tuple[str, str] | None = None
    in_junction: bool = False
    lanelet_id: str | None = None  # Lanelet2: the lanelet's relation id
    inverted: bool = False  # Lanelet2: the lanelet driven against its bounds (a two-way lanelet's other direction)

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


def utm_zone(lat: float, lon: float) -> int:
    """The standard UTM zone of a place, with the Norway and Svalbard exceptions (GeographicLib's StandardZone)."""
    ilon = int(math.floor(lon))
    if ilon >= 180:
        ilon -= 360
    zone = (ilon + 186) // 6
    band = max(-10, min(9, int(math.floor(lat / 8.0))))
    if band == 7 and zone == 31 and ilon >= 3:
        return 32
    if band == 9 and 0 <= ilon < 42:
        return 2 * ((ilon + 183) // 12) + 1
    return zone


def utm_local(lat: np.ndarray, lon: np.ndarray, origin: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Metres east and north of ``origin`` (lat, lon) in the origin's UTM zone: WGS 84 transverse Mercator
    (Krüger's series to n⁴, well under a millimetre), the frame of lanelet2's ``UtmProjector(Origin(lat0, lon0))``."""
    a, f, k0 = 6_378_137.0, 1.0 / 298.257223563, 0.9996
    n = f / (2.0 - f)
    big_a = a / (1.0 + n) * (1.0 + n**2 / 4.0 + n**4 / 64.0)
    alpha = (n / 2 - 2 * n**2 / 3 + 5 * n**3 / 16 + 41 * n**4 / 180, 13 * n**2 / 48 - 3 * n**3 / 5 + 557 * n**4 / 1440,
             61 * n**3 / 240 - 103 * n**4 / 140, 49561 * n**4 / 161280)
    e = 2.0 * math.sqrt(n) / (1.0 + n)
    lon0 = math.radians(utm_zone(*origin) * 6 - 183)  # the zone's central meridian

    def forward(phi: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.sin(phi)
        t = np.sinh(np.arctanh(s) - e * np.arctanh(e * s))
        xi, eta = np.arctan2(t, np.cos(lam - lon0)), np.arctanh(np.sin(lam - lon0) / np.sqrt(1.0 + t**2))
        x, y = eta.copy(), xi.copy()
        for j, aj in enumerate(alpha, 1):
            x = x + aj * np.cos(2 * j * xi) * np.sinh(2 * j * eta)
            y = y + aj * np.sin(2 * j * xi) * np.cosh(2 * j * eta)
        return k0 * big_a * x, k0 * big_a * y

    x, y = forward(np.radians(np.asarray(lat, dtype=np.float64)), np.radians(np.asarray(lon, dtype=np.float64)))
    x0, y0 = forward(np.radians(np.array(origin[0])), np.radians(np.array(origin[1])))
    return x - x0, y - y0


def _vehicle_lanelet(tags: dict) -> bool:
    """A road or highway lanelet a car may drive: Lanelet2's vehicle rule — ``participant:*`` tags, where
    present, must name the vehicle (``participant:vehicle`` or one of its kinds) as ``yes``."""
    if tags.get("type") != "lanelet" or tags.get("subtype", "road") not in ("road", "highway"):
        return False
    named = {k: v for k, v in tags.items() if k.startswith("participant:")}
    return not named or any((k == "participant:vehicle" or k.startswith("participant:vehicle:")) and v == "yes"
                            for k, v in named.items())


def lanelet2_available() -> bool:
    """Whether the ``lanelet2`` package (the ``lanelet2`` extra) can be imported."""
    try:
        import lanelet2  # noqa: F401
    except ImportError:
        return False
    return True


def read_lanelet2_lanes(path: str | Path, origin: tuple[float, float] | None = None, reader: str = "auto") -> list[MapLane]:
    """The lanes a car may drive in a Lanelet2 OSM file (local metres, x east, y north), in the file's order.

    ``origin`` (lat, lon) of the local frame; default: the mean of the nodes' latitudes and longitudes.
    ``reader``: ``lanelet2`` reads the map with the lanelet2 package (``lanelet2.io.load`` with a
    ``UtmProjector`` about ``origin``, its traffic rules for Germany and vehicles deciding which lanelets
    a car may pass and which are one-way, its routing graph giving the successors); ``builtin`` reads it
    with the XML parser here (the same rules from the tags, successors where bounds end and begin, the
    same UTM frame); ``auto``: lanelet2 when installed. Both give the same lanes in the same order
    (tests/sim/test_map_import.py). The file is checked by the built-in parser either way (strict UTF-8,
    no DTDs or entities, coordinates on Earth), so a bad file gets the same one-line error.
    """
    import xml.etree.ElementTree as ET

    if reader not in ("auto", "lanelet2", "builtin"):
        raise ValueError(f"reader: expected auto, lanelet2 or builtin, got {reader!r}")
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
    if origin is None:
        origin = tuple(float(v) for v in np.mean(list(latlon.values()), axis=0)) if latlon else (0.0, 0.0)
    if latlon:
        ids = list(latlon)
        xs, ys = utm_local(*np.array([latlon[i] for i in ids]).T, origin)
        nodes.update({nid: (float(x), float(y), 0.0) for nid, x, y in zip(ids, xs, ys)})
    ways = {}
    for w in root.findall("way"):
        refs = [nd.get("ref") for nd in w.findall("nd")]
        missing = [r for r in refs if r not in nodes]
        if missing:
            raise InputError(f"{path}: way {w.get('id')}: node {missing[0]} is not in the file")
        ways[w.get("id")] = (np.array([nodes[r] for r in refs], dtype=np.float64), tags(w))

    pieces = []  # (lanelet id, left, right, left_tags, right_tags, one_way)
    for rel in root.findall("relation"):
        t = tags(rel)
        if not _vehicle_lanelet(t):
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
        pieces.append((rel.get("id"), *_oriented(left, right), lt, rt, t.get("one_way", "yes") != "no"))
    if reader == "lanelet2" or (reader == "auto" and lanelet2_available()):
        local = {nid: at for nid, at in nodes.items() if nid not in latlon}
        lanes = _lanes_through_lanelet2(path, origin, pieces, local)
    else:
        lanes = []
        for lanelet_id, left, right, lt, rt, one_way in pieces:
            junction = lt.get("type") == "virtual" and rt.get("type") == "virtual"
            lanes.append(MapLane(left, right, [], _lanelet_paint(lt), _lanelet_paint(rt), junction, lanelet_id))
            if not one_way:  # the other direction: bounds swapped and reversed
                lanes.append(MapLane(right[::-1], left[::-1], [], _lanelet_paint(rt), _lanelet_paint(lt), junction,
                                     lanelet_id, True))
        _connect_by_ends(lanes)
    if not lanes:
        raise InputError(f"{path}: no road lanelets")
    return lanes


def _oriented(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both bounds run the same way, and the left one lies on the left of travel."""
    if (np.linalg.norm(left[0] - right[0]) + np.linalg.norm(left[-1] - right[-1])
            > np.linalg.norm(left[0] - right[-1]) + np.linalg.norm(left[-1] - right[0])):
        right = right[::-1]
    if left_of_travel(left, right) < 0:  # the roles are right: the lanelet runs the other way
        left, right = left[::-1], right[::-1]
    return left, right


def _lanes_through_lanelet2(path: Path, origin: tuple[float, float], pieces: list, local: dict) -> list[MapLane]:
    """The lanes of the lanelets of ``pieces`` (their ids and file order) read by the lanelet2 package;
    ``local``: the nodes placed by their local_x/local_y tags (id → x, y, z)."""
    try:
        import lanelet2
        from lanelet2.projection import UtmProjector
    except ImportError:
        raise InputError(f"{path}: reading Lanelet2 maps with the lanelet2 package needs it installed "
                         "(pip install 'lanegraph[lanelet2]')") from None
    try:
        lanelet_map = lanelet2.io.load(str(path), UtmProjector(lanelet2.io.Origin(*origin)))
    except Exception as e:  # its parser's errors are plain RuntimeErrors
        raise InputError(f"{path}: lanelet2 could not read it ({str(e).splitlines()[0][:200]})") from None
    rules = lanelet2.traffic_rules.create(lanelet2.traffic_rules.Locations.Germany,
                                          lanelet2.traffic_rules.Participants.Vehicle)
    graph = lanelet2.routing.RoutingGraph(lanelet_map, rules)

    def bound(linestring) -> np.ndarray:
        # A node with local_x/local_y is placed by them, as the built-in reader does; lanelet2 projects lat/lon.
        return np.array([local.get(str(p.id), (p.x, p.y, 0.0)) for p in linestring], dtype=np.float64)

    directed, lanes = [], []
    for lanelet_id, *_ in pieces:
        lanelet = lanelet_map.laneletLayer[int(lanelet_id)]
        if not rules.canPass(lanelet):
            continue
        for ll in [lanelet] + ([] if rules.isOneWay(lanelet) else [lanelet.invert()]):
            lt, rt = dict(ll.leftBound.attributes), dict(ll.rightBound.attributes)
            left, right = _oriented(bound(ll.leftBound), bound(ll.rightBound))
            junction = lt.get("type") == "virtual" and rt.get("type") == "virtual"
            lanes.append(MapLane(left, right, [], _lanelet_paint(lt), _lanelet_paint(rt), junction, str(ll.id),
                                 ll.inverted()))
            directed.append(ll)
    index = {(lane.lanelet_id, lane.inverted): k for k, lane in enumerate(lanes)}
    for lane, ll in zip(lanes, directed):
        # In index order, as the built-in reader lists them: routes drawn from a seed do not depend on the reader.
        lane.successors = sorted(index[key] for nxt in graph.following(ll) if (key := (str(nxt.id), nxt.inverted())) in index)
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
    random routes with the usual random camera mounts, and is refused (one line naming the file) when
    no chain of its successor lanes is long enough for a :data:`MIN_DRIVE_S` drive.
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
    _check_drivable(path, network)
    name = re.sub(r"[^A-Za-z0-9_-]+", "_", path.stem)[:24] or "map"
    return GivenWorld(name, kind, network, offset)


def _check_drivable(path: Path, network: RoadNetwork) -> None:
    """Refuse a map without a chain of successor lanes long enough for the shortest drive (:data:`MIN_DRIVE_S`)."""
    from lanegraph.sim.driving import random_route, route_length_m

    # The same search the sequences make (random starts off junctions), with more tries and a fixed seed.
    try:
        longest = random_route(network, np.random.default_rng(0), MIN_ROUTE_M, tries=1000, longest_if_short=True)
    except ValueError:  # every lane inside a junction: nowhere to start
        longest = []
    length = route_length_m(network, longest) if longest else 0.0
    if length < MIN_ROUTE_M:
        raise InputError(f"{path}: no chain of successor lanes is long enough to drive: the longest found is "
                         f"{length:.0f} m; a {MIN_DRIVE_S:g} s drive needs {MIN_ROUTE_M:.0f} m (up to 15 m/s, and 60 m "
                         "of road ahead of the car)")
