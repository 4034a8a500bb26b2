"""Argoverse 2 sensor logs: ego poses, the front camera's calibration and the log's map → lane-graph labels.

A log folder (``<split>/<log_id>/`` of the AV2 sensor dataset) holds ``city_SE3_egovehicle.feather``
(timestamp_ns, qw, qx, qy, qz, tx_m, ty_m, tz_m), ``calibration/intrinsics.feather`` and
``calibration/egovehicle_SE3_sensor.feather`` (per sensor), ``map/log_map_archive_*.json`` (lane
segments with left/right boundaries and successors) and ``sensors/cameras/<camera>/<timestamp_ns>.jpg``.
AV2's ego frame is ours (x forward, y left, z up, on the ground) and its camera frame is OpenCV's;
the map and the poses share the city frame.

A lane's centerline is the mean of its two boundaries resampled at equal arc-length fractions (as
the AV2 API computes it); vehicle and bus lanes count as lanes, bike lanes do not. Images carry
radial distortion (k1..k3 in the calibration), which the ground warp does not model: undistort
them before use (``lanegraph prepare av2`` will).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lanegraph.data.map_labels import label_from_map
from lanegraph.data.pose_track import PoseTrack
from lanegraph.errors import InputError
from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.geometry.cam_ground import ego_from_cam_ground
from lanegraph.geometry.camera import Camera
from lanegraph.geometry.rigid_transform import (
    compose,
    make_rigid,
    rotation_from_quaternion,
)
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.input_files import BULK_LIMIT_BYTES, check_regular_file, read_json_file

FRONT_CAMERA = "ring_front_center"
LANE_TYPES = ("VEHICLE", "BUS")


def read_feather(path: str | Path) -> list[dict]:
    """Rows of a .feather table as dicts (needs pyarrow: ``pip install 'lanegraph[av2]'``)."""
    path = Path(path)
    check_regular_file(path)  # pyarrow would block on a FIFO and fail unclearly on a folder
    try:
        import pyarrow.feather as feather
    except ImportError:
        raise InputError(f"{path}: reading Argoverse 2 tables needs pyarrow (pip install 'lanegraph[av2]')") from None
    try:
        return feather.read_table(str(path)).to_pylist()
    except Exception as e:  # a truncated or foreign file
        raise InputError(f"{path}: not a readable feather table ({type(e).__name__})") from None


def _rigid(row: dict, where: str) -> np.ndarray:
    try:
        q = [row["qw"], row["qx"], row["qy"], row["qz"]]
        t = [row["tx_m"], row["ty_m"], row["tz_m"]]
    except KeyError as e:
        raise InputError(f"{where}: missing column {e.args[0]}") from None
    return make_rigid(rotation_from_quaternion(q), np.asarray(t, dtype=np.float64))


def read_av2_camera(log_dir: str | Path, sensor: str = FRONT_CAMERA) -> tuple[Camera, np.ndarray]:
    """The camera of ``sensor`` and its radial distortion (k1, k2, k3)."""
    log_dir = Path(log_dir)
    path_k, path_e = log_dir / "calibration" / "intrinsics.feather", log_dir / "calibration" / "egovehicle_SE3_sensor.feather"
    intr = [r for r in read_feather(path_k) if r.get("sensor_name") == sensor]
    extr = [r for r in read_feather(path_e) if r.get("sensor_name") == sensor]
    if not intr:
        raise InputError(f"{path_k}: no row for sensor {sensor!r}")
    if not extr:
        raise InputError(f"{path_e}: no row for sensor {sensor!r}")
    from lanegraph.data.sequence_format import check_camera_bounds

    r = intr[0]
    try:
        K = np.array([[r["fx_px"], 0.0, r["cx_px"]], [0.0, r["fy_px"], r["cy_px"]], [0.0, 0.0, 1.0]], dtype=np.float64)
        size = int(r["width_px"]), int(r["height_px"])
        distortion = np.array([r.get("k1", 0.0), r.get("k2", 0.0), r.get("k3", 0.0)], dtype=np.float64)
    except KeyError as e:
        raise InputError(f"{path_k}: missing column {e.args[0]}") from None
    except (TypeError, ValueError, OverflowError) as e:
        raise InputError(f"{path_k}: sensor {sensor!r}: not a number ({e})") from None
    try:
        cam = Camera(K, *size, _rigid(extr[0], str(path_e)))
    except InputError as e:
        raise InputError(f"{path_k}: sensor {sensor!r}: {e}") from None
    if not np.isfinite(distortion).all():
        raise InputError(f"{path_k}: sensor {sensor!r}: k1..k3: expected finite numbers, got {distortion.tolist()}")
    return check_camera_bounds(cam, f"{path_k}: sensor {sensor!r}"), distortion


def read_av2_poses(log_dir: str | Path) -> tuple[PoseTrack, int]:
    """city_SE3_egovehicle as a pose track, in seconds since the first pose, and that pose's timestamp_ns.

    Times are taken relative to the first pose in integer nanoseconds before becoming seconds:
    absolute nanosecond clocks (~3e17) lose sub-microsecond steps in float64, and AV2 logs have
    poses a few nanoseconds apart. Poses closer than 1 µs to the previous one are dropped.
    """
    path = Path(log_dir) / "city_SE3_egovehicle.feather"
    rows = read_feather(path)
    if not rows:
        raise InputError(f"{path}: no poses")
    t_ns = np.array([r["timestamp_ns"] for r in rows], dtype=np.int64)
    order = np.argsort(t_ns, kind="stable")
    t_ns = t_ns[order]
    keep = np.concatenate([[True], np.diff(t_ns) >= 1000])
    poses = np.stack([_rigid(rows[i], str(path)) for i in order[keep]])
    return PoseTrack((t_ns[keep] - t_ns[0]) * 1e-9, poses, str(path)), int(t_ns[0])


def _resample(polyline: np.ndarray, n: int) -> np.ndarray:
    """``n`` points at equal arc-length fractions along a polyline (N, D)."""
    seg = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(polyline[:1], n, axis=0)
    q = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(q, s, polyline[:, d]) for d in range(polyline.shape[1])], axis=1)


def lane_centerline(left: np.ndarray, right: np.ndarray, spacing_m: float = 1.0) -> np.ndarray:
    """The centerline (N, 3) between two lane boundaries (M, 3), (K, 3), about ``spacing_m`` apart."""
    length = max(np.linalg.norm(np.diff(left, axis=0), axis=1).sum(), np.linalg.norm(np.diff(right, axis=0), axis=1).sum())
    n = max(2, int(np.ceil(length / spacing_m)) + 1)
    return 0.5 * (_resample(left, n) + _resample(right, n))


@dataclass
class AV2Map:
    """The lanes of a log's map: ids, centerlines (N_i, 3) in the city frame, successor indices."""

    ids: list[int]
    centerlines: list[np.ndarray]
    successors: list[list[int]]
    is_intersection: list[bool]


@dataclass
class AV2LaneSegment:
    """One lane segment of an AV2 map as stored: boundaries (N, 3) city metres, paint, successor ids."""

    id: int
    left: np.ndarray
    right: np.ndarray
    successor_ids: list[int]
    left_mark: str | None
    right_mark: str | None
    is_intersection: bool


def read_av2_lane_segments(path: str | Path, lane_types: tuple[str, ...] = LANE_TYPES) -> list[AV2LaneSegment]:
    """The lane segments of an AV2 map file of the given types, sorted by id; one clear error per problem."""
    path = Path(path)
    data = read_json_file(path, "map file", BULK_LIMIT_BYTES)
    segments = data.get("lane_segments") if isinstance(data, dict) else None
    if not isinstance(segments, dict):
        raise InputError(f"{path}: no lane_segments (not an Argoverse 2 map)")
    out = []
    for key, seg in segments.items():
        where = f"{path}: lane_segments[{key}]"
        try:
            if seg["lane_type"] not in lane_types:
                continue
            left = np.array([[p["x"], p["y"], p["z"]] for p in seg["left_lane_boundary"]], dtype=np.float64)
            right = np.array([[p["x"], p["y"], p["z"]] for p in seg["right_lane_boundary"]], dtype=np.float64)
            succ = [int(s) for s in seg["successors"]]
            seg_id = int(seg.get("id", key))
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"{where}: malformed ({type(e).__name__}: {e})") from None
        if len(left) < 2 or len(right) < 2 or not (np.isfinite(left).all() and np.isfinite(right).all()):
            raise InputError(f"{where}: boundaries need at least 2 finite points each")
        out.append(AV2LaneSegment(seg_id, left, right, succ, seg.get("left_lane_mark_type"),
                                  seg.get("right_lane_mark_type"), bool(seg.get("is_intersection", False))))
    return sorted(out, key=lambda s: s.id)


def successor_indices(segments: list[AV2LaneSegment]) -> list[list[int]]:
    """Successor ids → indices into ``segments`` (successors of other types or outside the map dropped)."""
    index = {s.id: k for k, s in enumerate(segments)}
    return [[index[i] for i in s.successor_ids if i in index] for s in segments]


def read_av2_map(path: str | Path, lane_types: tuple[str, ...] = LANE_TYPES) -> AV2Map:
    """Lanes of an AV2 map file (``log_map_archive_*.json``) with centerlines; successors outside the kept lanes dropped."""
    segments = read_av2_lane_segments(path, lane_types)
    return AV2Map([s.id for s in segments], [lane_centerline(s.left, s.right) for s in segments],
                  successor_indices(segments), [s.is_intersection for s in segments])


class AV2Log:
    """One AV2 sensor log: its front camera, poses and map, and the label of any time within the log."""

    def __init__(self, log_dir: str | Path, sensor: str = FRONT_CAMERA, grid: BEVGrid = TARGET_GRID) -> None:
        self.folder = Path(log_dir)
        if not self.folder.is_dir():
            raise InputError(f"{self.folder}: log folder not found")
        self.name = self.folder.name
        self.camera, self.distortion = read_av2_camera(self.folder, sensor)
        self.poses, self.t0_ns = read_av2_poses(self.folder)
        maps = sorted((self.folder / "map").glob("log_map_archive_*.json"))
        if not maps:
            raise InputError(f"{self.folder / 'map'}: no log_map_archive_*.json (the log's map)")
        self.map = read_av2_map(maps[0])
        self.grid = grid
        self._ground = ego_from_cam_ground(self.camera.ego_from_cam)

    def time_s(self, timestamp_ns: int) -> float:
        """A sensor timestamp (ns, as in the image file names) on the log's clock (s since the first pose)."""
        return (int(timestamp_ns) - self.t0_ns) * 1e-9

    def world_from_cam_ground(self, time_s: float) -> np.ndarray:
        return compose(self.poses.at(time_s, tolerance_s=0.05), self._ground)

    def label(self, time_s: float, sample_id: str = "") -> LaneGraph:
        """The lane graph of the front camera's view at ``time_s`` (seconds since the log's first pose)."""
        return label_from_map(self.map.centerlines, self.map.successors, self.world_from_cam_ground(time_s),
                              self.camera, self.grid, sample_id=sample_id)

    def keyframe_times(self, rate_hz: float = 2.0) -> np.ndarray:
        """Times at ``rate_hz`` through the span of the poses (the labelled frames of a prepared log)."""
        t0, t1 = self.poses.span_s
        return t0 + np.arange(0.0, t1 - t0 + 1e-9, 1.0 / rate_hz)


def write_labels_picture(log: AV2Log, path: str | Path, every_s: float = 2.0) -> None:
    """The log's labels every ``every_s`` seconds drawn back on its map (see bev_plot.plot_labels_on_map)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lanegraph.viz.bev_plot import plot_labels_on_map
    from lanegraph.viz.prediction_picture import write_picture

    times = log.keyframe_times(1.0 / every_s)
    graphs = [log.label(t) for t in times]
    poses = [log.world_from_cam_ground(t) for t in times]
    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
    plot_labels_on_map(log.map.centerlines, graphs, poses, ax=ax, grid=log.grid,
                       half_fov_rad=log.camera.horizontal_fov_rad / 2,
                       title=f"AV2 log {log.name[:8]}: labels every {every_s:g} s (colour per frame) on the map (grey)")
    track = log.poses.world_from_ego[:, :2, 3]
    ax.plot(track[:, 0], track[:, 1], "k-", lw=0.8, label="ego path")
    eyes = np.array([p[:2, 3] for p in poses])
    centre, half = eyes.mean(axis=0), np.ptp(eyes, axis=0).max() / 2 + 60.0
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.canvas.draw()
    picture = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    write_picture(path, picture)
