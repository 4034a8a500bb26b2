"""A drive's lane map as a GeoJSON file in the world frame: written by ``lanegraph map``, read back as a true map.

One ``LineString`` feature per lane, coordinates ``[x, y, z]`` in metres in the poses' world frame,
in the lane's direction of travel; ``properties.successors`` lists the ids of the features it leads
into, ``support`` how many frames saw it and ``score`` their mean existence score (a true map has
support 1 and score 1). The collection's ``properties.frame`` names the frame. The same file a
``lanegraph map`` run writes can be given back as ``--truth-map`` (any two maps of one drive can be
scored against each other), and ``lanegraph synth`` writes each sequence's true map in this format
(``<seq>/map.geojson``) so that a drive on disk can be scored like a synthetic one.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lanegraph.errors import InputError
from lanegraph.graph.lane_map import WorldLane
from lanegraph.graph.world_frame import WORLD_FRAME

#: The true map of a sequence folder (``lanegraph synth`` writes it where the world is known).
SEQUENCE_MAP_FILE = "map.geojson"


def map_geojson(lanes: list[WorldLane], name: str) -> dict:
    """The map as a GeoJSON FeatureCollection in the world frame: one LineString per lane ([x, y, z] metres),
    with its successors (feature ids), how many frames supported it, its mean score and length."""
    features = [{"type": "Feature", "id": lane.id,
                 "geometry": {"type": "LineString", "coordinates": np.round(lane.points, 3).tolist()},
                 "properties": {"lane": lane.id, "successors": list(lane.successors), "support": lane.support,
                                "score": round(float(lane.score), 4), "length_m": round(lane.length_m, 2)}}
                for lane in lanes]
    return {"type": "FeatureCollection", "properties": {
        "drive": name, "frame": WORLD_FRAME, "units": "m", "axes": ["x", "y", "z"],
        "note": "coordinates in the poses' world frame (metres), not WGS84 longitude/latitude"}, "features": features}


def read_map_geojson(path: str | os.PathLike) -> list[WorldLane]:
    """A map written by :func:`map_geojson` (or by hand in its format) → its lanes; successors that name no
    feature of the file, coordinates that are not finite [x, y, z] and features without an integer id are
    refused with the file and the feature named."""
    from lanegraph.input_files import read_json_file

    where = str(path)
    data = read_json_file(path)
    if not isinstance(data, dict) or data.get("type") != "FeatureCollection" or not isinstance(data.get("features"), list):
        raise InputError(f"{where}: expected a GeoJSON FeatureCollection with a features list")
    frame = (data.get("properties") or {}).get("frame", WORLD_FRAME)
    if frame != WORLD_FRAME:
        raise InputError(f"{where}: properties.frame is {frame!r}; a lane map is in the poses' {WORLD_FRAME!r} frame")
    lanes: list[WorldLane] = []
    for k, feature in enumerate(data["features"]):
        at = f"{where}: features[{k}]"
        if not isinstance(feature, dict):
            raise InputError(f"{at}: expected an object")
        geometry, props = feature.get("geometry") or {}, feature.get("properties") or {}
        lane_id = feature.get("id", props.get("lane"))
        if isinstance(lane_id, bool) or not isinstance(lane_id, int):
            raise InputError(f"{at}.id: expected an integer lane id, got {lane_id!r}")
        if geometry.get("type") != "LineString":
            raise InputError(f"{at}.geometry.type: expected LineString, got {geometry.get('type')!r}")
        try:
            points = np.asarray(geometry.get("coordinates"), dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"{at}.geometry.coordinates: expected a list of [x, y, z] numbers") from None
        if points.ndim != 2 or points.shape[1] not in (2, 3) or len(points) < 2 or not np.isfinite(points).all():
            raise InputError(f"{at}.geometry.coordinates: expected at least 2 finite [x, y, z] points, "
                             f"got shape {points.shape}")
        if points.shape[1] == 2:  # a flat map: on the ground plane z = 0
            points = np.concatenate([points, np.zeros((len(points), 1))], axis=1)
        successors = props.get("successors", [])
        if not isinstance(successors, list) or not all(isinstance(s, int) and not isinstance(s, bool) for s in successors):
            raise InputError(f"{at}.properties.successors: expected a list of lane ids")
        support, score = props.get("support", 1), props.get("score", 1.0)
        if isinstance(support, bool) or not isinstance(support, int) or support < 0:
            raise InputError(f"{at}.properties.support: expected a count >= 0, got {support!r}")
        if isinstance(score, bool) or not isinstance(score, (int, float)) or not np.isfinite(score):
            raise InputError(f"{at}.properties.score: expected a number, got {score!r}")
        lanes.append(WorldLane(lane_id, points, support, float(score), list(successors)))
    ids = [lane.id for lane in lanes]
    if len(set(ids)) != len(ids):
        raise InputError(f"{where}: lane ids repeat ({sorted(i for i in set(ids) if ids.count(i) > 1)[:5]})")
    known = set(ids)
    for k, lane in enumerate(lanes):
        missing = [s for s in lane.successors if s not in known]
        if missing:
            raise InputError(f"{where}: features[{k}].properties.successors: no lane {missing[0]} in the file")
    return lanes


def write_map_geojson(path: str | os.PathLike, lanes: list[WorldLane], name: str) -> Path:
    """Write :func:`map_geojson` atomically."""
    import json

    from lanegraph.atomic_files import atomic_write_text

    atomic_write_text(path, json.dumps(map_geojson(lanes, name)) + "\n")
    return Path(path)
