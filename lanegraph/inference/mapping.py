"""``lanegraph map``: a drive → its lane map in the world frame, and the map's score where the true map is known.

The model predicts every ``every``-th frame of one sequence as ``predict`` does (the same loop, the
same decided graphs with their poses); :class:`~lanegraph.graph.lane_map.LaneMapFusion` fuses them
frame by frame, writing out the lanes the drive has left behind (memory stays bounded on a long
drive). Outputs in ``--out``: ``map.geojson`` (world frame, metres), ``map.osm`` (Lanelet2),
``map.png`` (the map over the driven path) and ``map.json`` (what was run, counts, and the scores
when the sequence's true map is known: synthetic sequences and map replays).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Iterator

import numpy as np

from lanegraph.errors import InputError
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.graph.lane_map import FusionSettings, LaneMapFusion, WorldLane

MAP_GEOJSON, MAP_OSM, MAP_PICTURE, MAP_SUMMARY = "map.geojson", "map.osm", "map.png", "map.json"
OUTPUTS = [MAP_PICTURE, MAP_OSM, MAP_GEOJSON, MAP_SUMMARY]  # the summary last: it marks a complete run


def drive_graphs(model, seq, past: int, future: int, spacing_s: float, every: int = 1, method: str = "model",
                 progress: bool = False, decoding=None) -> Iterator[LaneGraph]:
    """The decided graph of every ``every``-th frame of ``seq``, with its pose, in time order; edges scored
    and decided by ``decoding`` (:class:`~lanegraph.graph.edge_decoding.EdgeDecoding`, default: the head's
    probability at 0.4)."""
    from lanegraph.graph.edge_decoding import EdgeDecoding
    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
    from lanegraph.graph.world_frame import with_pose
    from lanegraph.inference.predict import decide, predict_dataset

    positions = list(range(0, len(seq.frames), every))
    ds = LaneGraphDataset([seq], FrameSampling(past, future, spacing_s=spacing_s), positions=[positions])
    decoding = EdgeDecoding() if decoding is None else decoding
    for i, pred in enumerate(predict_dataset(model, ds, method, progress=progress, desc=f"map {seq.name}",
                                             decoding=decoding)):
        frame = seq.frames[positions[i]]
        yield with_pose(decide(pred.graph, decoding), frame.world_from_ego, seq.camera.ego_from_cam, frame.timestamp_s)


def true_map(seq, area, truth: list[WorldLane] | None = None) -> list[WorldLane] | None:
    """The true lanes inside ``area``: ``truth`` (a map file's lanes) if given, else the sequence's own where
    it knows its map (synthetic drives; sequence folders with a ``map.geojson``), else None."""
    from lanegraph.graph.seen_area import clip_map

    if truth is None:
        seq = getattr(seq, "seq", seq)  # a CachedFrames wrapper
        truth = seq.true_map() if hasattr(seq, "true_map") else None
        if truth is None:
            return None
    index = {lane.id: k for k, lane in enumerate(truth)}
    return clip_map([lane.points for lane in truth], [[index[j] for j in lane.successors if j in index] for lane in truth],
                    area)


def clip_lanes(lanes: list[WorldLane], area) -> list[WorldLane]:
    """A predicted map clipped to ``area`` like the true one (so both are scored on the same ground)."""
    from lanegraph.graph.seen_area import clip_map

    index = {lane.id: k for k, lane in enumerate(lanes)}
    return clip_map([lane.points for lane in lanes], [[index[j] for j in lane.successors if j in index] for lane in lanes],
                    area, min_length_m=0.0)


def run_mapping(checkpoint: str | Path, input_path: str | Path | None, out_dir: str | Path, sequence: str | None = None,
                every: int = 1, past: int | None = None, future: int | None = None, spacing_s: float | None = None,
                method: str = "model", split: str | None = None, settings: FusionSettings = FusionSettings(),
                progress: bool = True, video: str | Path | None = None, poses: str | Path | None = None,
                camera: str | Path | None = None, fps: float | None = None, time_offset_s: float = 0.0,
                truth_map: str | Path | None = None, edges: str = "checkpoint", edge_threshold: float | None = None,
                snap_ends: bool | None = None) -> dict:
    """``lanegraph map``: one drive's fused lane map in ``out_dir`` (see the module's text); returns the summary.

    The drive is ``input_path`` (a dataset, sequence or image folder, or ``synthetic:<split>``; one
    sequence of it) or a ``video`` with its ``poses`` and ``camera`` (streamed and causal, as
    ``predict --video``: every ``every``-th frame pushed). ``out_dir`` must not hold a map already (one
    writer, no mix of two runs): everything is written in a staging folder and moved into place at the
    end, the summary last. ``truth_map``: a map GeoJSON in the poses' world frame
    (:mod:`lanegraph.graph.map_files`, the format ``map.geojson`` has) to score against instead of the
    sequence's own true map; read before anything runs. Each frame's edges are decided by the checkpoint's
    edge decoding (``edges``, ``edge_threshold``, ``snap_ends``: as ``lanegraph eval``'s).
    """
    from lanegraph.atomic_files import atomic_write_text, check_can_create, move_into_place, staging_folder
    from lanegraph.geometry.bev_grid import TARGET_GRID
    from lanegraph.graph.clipping import view_region
    from lanegraph.graph.edge_decoding import resolve_decoding
    from lanegraph.graph.seen_area import seen_area
    from lanegraph.graph.lanelet2_export import write_lanelet2_osm
    from lanegraph.graph.map_files import read_map_geojson, write_map_geojson
    from lanegraph.graph.world_frame import graph_pose
    from lanegraph.inference.predict import METHODS, frame_window
    from lanegraph.metrics.drive_map import score_drive_map
    from lanegraph.models.checkpoint import load_model
    from lanegraph.viz.map_picture import map_picture

    if method not in METHODS:
        raise InputError(f"--method: expected model or postmerge, got {method!r}")
    if every < 1:
        raise InputError(f"--every: expected >= 1, got {every}")
    out = Path(out_dir)
    if (out / MAP_SUMMARY).exists() or (out / MAP_GEOJSON).exists():
        raise InputError(f"{out}: holds a map already (map.json / map.geojson); give an empty or new --out")
    check_can_create(out, folder=True)
    given_truth = read_map_geojson(truth_map) if truth_map is not None else None
    model, config, metadata = load_model(checkpoint)
    decoding = resolve_decoding(metadata, method, edges, edge_threshold, snap_ends, str(checkpoint))
    d = config.data
    past, future = frame_window(d.past, d.future, past, future, method)
    spacing = d.eval_spacing_s if spacing_s is None else spacing_s
    if video is not None:
        name, camera_used, graphs_of_drive, seq = _video_drive(model, checkpoint, video, poses, camera, fps, time_offset_s,
                                                               past, spacing, every, progress, decoding)
        future = 0  # streamed causally
    else:
        if input_path is None:
            raise InputError("give --input (a dataset, sequence or image folder) or --video with --poses and --camera")
        seq = _one_sequence(input_path, split, sequence)
        name, camera_used = seq.name, seq.camera
        graphs_of_drive = drive_graphs(model, seq, past, future, spacing, every, method, progress, decoding)

    t0 = time.perf_counter()
    fuse_s = 0.0
    with staging_folder(out, "map") as staging:
        retired = staging / "lanes.jsonl"  # lanes the drive has left behind, written as they retire
        with open(retired, "w", encoding="utf-8") as sink:
            fusion = LaneMapFusion(settings, sink=lambda lane: sink.write(json.dumps(_lane_record(lane)) + "\n"),
                                   view_polygon=view_region(camera_used, TARGET_GRID).polygon())
            poses_seen, frames, detections = [], 0, 0
            for graph in graphs_of_drive:
                t1 = time.perf_counter()
                fusion.add(graph)
                fuse_s += time.perf_counter() - t1
                poses_seen.append(graph_pose(graph))
                frames += 1
                detections += len(graph)
            t1 = time.perf_counter()
            fusion.finish()
        lanes = fusion.final_edges(_read_lanes(retired))
        retired.unlink()
        fuse_s += time.perf_counter() - t1
        if not frames:
            raise InputError(f"{video if video is not None else input_path}: the drive {name} gave no frame to map")
        area = seen_area(camera_used, poses_seen)
        truth = true_map(seq, area, given_truth) if seq is not None or given_truth is not None else None
        summary = {"drive": name, "checkpoint": str(checkpoint), "frames": frames, "every": every,
                   "window": {"past": past, "future": future, "spacing_s": spacing}, "method": method,
                   "detections": detections, "lanes": len(lanes), "edges": sum(len(l.successors) for l in lanes),
                   "length_m": round(sum(l.length_m for l in lanes), 1), "seen_area_m2": round(float(area.area), 1),
                   "frame": "world", "settings": settings.__dict__,
                   "truth": None if truth is None else (str(truth_map) if truth_map is not None else "sequence")}
        if truth is not None:
            summary["scores"] = score_drive_map(clip_lanes(lanes, area), truth)
        write_map_geojson(staging / MAP_GEOJSON, lanes, name)
        write_lanelet2_osm(staging / MAP_OSM, lanes)
        map_picture(staging / MAP_PICTURE, lanes, np.array([p[:3, 3] for p in poses_seen]), truth, title=name)
        summary["seconds"] = {"total": round(time.perf_counter() - t0, 2), "fusion": round(fuse_s, 3)}
        atomic_write_text(staging / MAP_SUMMARY, json.dumps(summary, indent=1) + "\n")
        move_into_place(staging, out, OUTPUTS)
    if not summary["lanes"]:  # an answer, not an error: but one the user must not miss
        print(f"lanegraph map: {name}: no lane was found in {frames} frames ({detections} detections): the map in "
              f"{out} is empty", file=sys.stderr)
    elif progress:
        print(f"lanegraph map: {name}: {summary['lanes']} lanes, {summary['edges']} edges from {frames} frames "
              f"in {out}", file=sys.stderr)
    return summary


def _one_sequence(input_path, split: str | None, sequence: str | None):
    """The one drive of ``input_path``: the sequence named ``sequence``, or its only one."""
    from lanegraph.inference.predict import open_prediction_input

    seqs = open_prediction_input(input_path, split)
    names = ", ".join(s.name for s in seqs[:8]) + (", …" if len(seqs) > 8 else "")
    if sequence is not None:
        chosen = [s for s in seqs if s.name == sequence]
        if not chosen:
            raise InputError(f"{input_path}: no sequence {sequence!r} (it has {len(seqs)}: {names})")
        seq = chosen[0]
    elif len(seqs) == 1:
        seq = seqs[0]
    else:
        raise InputError(f"{input_path}: holds {len(seqs)} sequences ({names}); choose the drive with --sequence NAME")
    if hasattr(seq, "check_images"):
        seq.check_images()
    if len(seq.frames) < 1:
        raise InputError(f"{input_path}: sequence {seq.name} has no frames")
    return seq


def _video_drive(model, checkpoint, video, poses, camera, fps, time_offset_s: float, past: int, spacing: float,
                 every: int, progress: bool, decoding=None):
    """(name, camera, posed decided graphs, None) of a video with poses, streamed causally like ``predict --video``."""
    from tqdm import tqdm

    from lanegraph.data.video_input import open_video, read_camera, read_poses
    from lanegraph.geometry.camera import Undistorter
    from lanegraph.inference.streaming import StreamingPredictor
    from lanegraph.inference.video import stream_video_graphs

    if poses is None or camera is None:
        raise InputError("--video needs --poses and --camera (and no --input)")
    if getattr(model, "alignment", None) != "resample":
        raise InputError(f"{checkpoint}: mapping a video streams frames and needs a model trained with "
                         "model.alignment=resample")
    undistort = Undistorter(read_camera(camera))
    track = read_poses(poses)
    stream = StreamingPredictor(model, undistort.camera, past, 0, spacing)
    source = open_video(video, fps)  # opened (and refused if unreadable) before anything is written

    def graphs():
        with source:
            frames = ((t, img) for k, (t, img) in enumerate(tqdm(source, desc=f"map {Path(video).stem}", unit="frame",
                                                                  total=source.frame_count, disable=not progress))
                      if k % every == 0)
            for graph, _ in stream_video_graphs(stream, frames, undistort, track, time_offset_s, Path(video).stem,
                                                video_label=str(video), camera_label=str(camera),
                                                decoding=decoding):
                yield graph

    return Path(video).stem, undistort.camera, graphs(), None


def _lane_record(lane: WorldLane) -> dict:
    return {"id": lane.id, "points": lane.points.tolist(), "support": lane.support, "score": lane.score,
            "successors": lane.successors}


def _read_lanes(path: Path) -> list[WorldLane]:
    with open(path, encoding="utf-8") as f:
        return [WorldLane(r["id"], np.asarray(r["points"]), r["support"], r["score"], r["successors"])
                for r in map(json.loads, f)]
