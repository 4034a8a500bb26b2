"""nuScenes through the official devkit: CAM_FRONT scenes as lanegraph sequences with map-expansion labels.

Per scene, the CAM_FRONT sample_data chain gives the frames (keyframes at 2 Hz, sweeps between
them at 12 Hz), each with its own ego pose and the camera's calibration. Labels follow STSU: the
map expansion's lanes and lane connectors near the ego, discretised from their arcline paths, with
edges from ``get_outgoing_lane_ids``, moved into the camera's cam-ground BEV, clipped to the target
area ∩ field of view and fitted (:mod:`lanegraph.data.map_labels`). Scenes in Singapore drive on the
left: their labels carry ``"left_hand_traffic": true``.

The devkit is an optional extra. It pins numpy < 2 in its metadata but runs with numpy 2 for what
is used here, so install it without its pins: ``pip install --no-deps nuscenes-devkit`` and
``pip install pyquaternion descartes cachetools scikit-learn``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from lanegraph.data.map_labels import label_from_map
from lanegraph.data.sequence_format import FrameInfo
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
from lanegraph.input_files import check_regular_file, read_image_bgr, read_json_file

CHANNEL = "CAM_FRONT"
TABLES = ("category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor", "ego_pose", "log", "scene",
          "sample", "sample_data", "sample_annotation", "map")
LEFT_HAND_LOCATIONS = ("singapore-onenorth", "singapore-hollandvillage", "singapore-queenstown")


def _devkit():
    try:
        from nuscenes.map_expansion.map_api import NuScenesMap
        from nuscenes.nuscenes import NuScenes
    except ImportError:
        raise InputError("nuScenes needs the devkit: pip install --no-deps nuscenes-devkit && pip install pyquaternion "
                         "descartes cachetools scikit-learn") from None
    return NuScenes, NuScenesMap


def check_nuscenes_root(dataroot: str | Path, version: str) -> None:
    """Say exactly which files of a nuScenes download are missing, and where they go."""
    root = Path(dataroot)
    if not root.is_dir():
        raise InputError(f"{root}: nuScenes folder not found")
    missing = [f"{root / version / (t + '.json')}" for t in TABLES if not (root / version / f"{t}.json").exists()]
    if missing:
        raise InputError(f"{root / version}: {len(missing)} metadata table(s) missing, e.g. {missing[0]} (unpack "
                         f"the {version} metadata archive into {root})")
    for t in TABLES:  # the devkit opens them itself: a FIFO would hang it, a folder crash it
        check_regular_file(root / version / f"{t}.json", "nuScenes table")
    if not (root / "maps" / "expansion").is_dir() or not list((root / "maps" / "expansion").glob("*.json")):
        raise InputError(f"{root / 'maps' / 'expansion'}: the map expansion (v1.3) is missing (unpack "
                         f"nuScenes-map-expansion-v1.3.zip into {root / 'maps'})")


def _rigid(record: dict) -> np.ndarray:
    return make_rigid(rotation_from_quaternion(record["rotation"]), np.asarray(record["translation"], dtype=np.float64))


class NuScenesScene:
    """One nuScenes scene's CAM_FRONT frames as a lanegraph sequence (the Sequence protocol)."""

    def __init__(self, source: "NuScenesSource", scene_name: str, sweeps: bool = True) -> None:
        nusc = source.nusc
        scene = next((s for s in nusc.scene if s["name"] == scene_name), None)
        if scene is None:
            raise InputError(f"{source.dataroot}: no scene {scene_name!r} in {source.version}")
        self.source, self.name = source, scene_name
        log = nusc.get("log", scene["log_token"])
        self.location = log["location"]
        self.left_hand = self.location in LEFT_HAND_LOCATIONS
        first = nusc.get("sample", scene["first_sample_token"])
        sd = nusc.get("sample_data", first["data"][CHANNEL])
        while sd["prev"]:  # sweeps may come before the first keyframe
            sd = nusc.get("sample_data", sd["prev"])
        records = []
        while True:
            if sweeps or sd["is_key_frame"]:
                records.append(sd)
            if not sd["next"]:
                break
            sd = nusc.get("sample_data", sd["next"])
        from lanegraph.data.sequence_format import check_camera_bounds

        cal = nusc.get("calibrated_sensor", records[0]["calibrated_sensor_token"])
        where = f"{source.dataroot}: {source.version}: calibrated_sensor {cal.get('token', '?')}"
        try:
            camera = Camera(np.asarray(cal["camera_intrinsic"], dtype=np.float64), int(records[0]["width"]),
                            int(records[0]["height"]), _rigid(cal))
        except InputError as e:
            raise InputError(f"{where}: {e}") from None
        self.camera = check_camera_bounds(camera, where)
        t0 = records[0]["timestamp"]
        self._records = records
        self.frames = [FrameInfo(k, (r["timestamp"] - t0) * 1e-6, _rigid(nusc.get("ego_pose", r["ego_pose_token"])),
                                 bool(r["is_key_frame"])) for k, r in enumerate(records)]
        self._ground = ego_from_cam_ground(self.camera.ego_from_cam)

    def image_path(self, position: int) -> Path:
        return Path(self.source.dataroot) / self._records[position]["filename"]

    def image(self, position: int) -> np.ndarray:
        import cv2

        path = self.image_path(position)
        if not path.exists():
            raise InputError(f"{path}: image missing (samples/ and sweeps/ of the download go in {self.source.dataroot})")
        return cv2.cvtColor(read_image_bgr(path), cv2.COLOR_BGR2RGB)

    def label(self, position: int) -> LaneGraph | None:
        if not self.frames[position].keyframe:
            return None
        world_from_ground = compose(self.frames[position].world_from_ego, self._ground)
        centerlines, successors = self.source.lanes_near(self.location, world_from_ground[:2, 3])
        graph = label_from_map(centerlines, successors, world_from_ground, self.camera, self.source.grid,
                               sample_id=f"{self.name}/{self.frames[position].index}")
        graph.extras["left_hand_traffic"] = self.left_hand
        return graph


class NuScenesSource:
    """A nuScenes download (tables, map expansion, images) opened through the devkit."""

    def __init__(self, dataroot: str | Path, version: str = "v1.0-trainval", grid: BEVGrid = TARGET_GRID,
                 radius_m: float = 80.0, resolution_m: float = 0.5) -> None:
        check_nuscenes_root(dataroot, version)
        NuScenes, _ = _devkit()
        self.dataroot, self.version, self.grid = str(dataroot), version, grid
        self.radius_m, self.resolution_m = radius_m, resolution_m
        try:
            self.nusc = NuScenes(version=version, dataroot=str(dataroot), verbose=False)
        except (AssertionError, KeyError, json.JSONDecodeError) as e:
            raise InputError(f"{dataroot}: the devkit cannot load {version} ({type(e).__name__}: {e})") from None
        self._maps: dict = {}

    def map(self, location: str):
        if location not in self._maps:
            _, NuScenesMap = _devkit()
            path = Path(self.dataroot) / "maps" / "expansion" / f"{location}.json"
            if not path.exists():
                raise InputError(f"{path}: map expansion of {location} missing")
            self._maps[location] = NuScenesMap(dataroot=self.dataroot, map_name=location)
        return self._maps[location]

    def lanes_near(self, location: str, xy: np.ndarray) -> tuple[list[np.ndarray], list[list[int]]]:
        """Centerlines (N_i, 3) (z = 0: the maps are flat) of lanes and connectors near ``xy``, and successors."""
        m = self.map(location)
        recs = m.get_records_in_radius(float(xy[0]), float(xy[1]), self.radius_m, ["lane", "lane_connector"])
        tokens = list(recs["lane"]) + list(recs["lane_connector"])
        poses = m.discretize_lanes(tokens, self.resolution_m)
        index = {t: k for k, t in enumerate(tokens)}
        centerlines = []
        for t in tokens:
            p = np.asarray(poses[t], dtype=np.float64).reshape(-1, 3)
            centerlines.append(np.stack([p[:, 0], p[:, 1], np.zeros(len(p))], axis=1))
        successors = [[index[o] for o in m.get_outgoing_lane_ids(t) if o in index] if t in m.connectivity else []
                      for t in tokens]
        return centerlines, successors

    def scene_names(self) -> list[str]:
        return [s["name"] for s in self.nusc.scene]


def read_split(path: str | Path) -> dict[str, list[str]]:
    """A split file ({"train": [scene names], "val": [...]}), e.g. ../shared/data/splits/nuscenes_stsu.json."""
    data = read_json_file(path)
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a JSON object with train/val lists of scene names")
    splits = {k: v for k, v in data.items() if k in ("train", "val", "test")}
    if not splits or not all(isinstance(v, list) and all(isinstance(s, str) for s in v) for v in splits.values()):
        raise InputError(f"{path}: expected train/val lists of scene names")
    return splits


def prepare_nuscenes(dataroot: str | Path, out: str | Path, version: str = "v1.0-trainval",
                     split_file: str | Path | None = None, sweeps: bool = True, limit: int | None = None,
                     progress: bool = True) -> dict:
    """Write the scenes of a split file (default: every scene of ``version`` as val) as a §4.2 dataset."""
    from tqdm import tqdm

    from lanegraph.data.sequence_format import (
        completed_sequences,
        dataset_counts,
        open_split,
        write_dataset_index,
        write_sequence,
    )

    source = NuScenesSource(dataroot, version)
    available = set(source.scene_names())
    if split_file is not None:
        splits = {k: [s for s in v if s in available] for k, v in read_split(split_file).items()}
        dropped = sum(len(v) for v in read_split(split_file).values()) - sum(len(v) for v in splits.values())
        if dropped:
            print(f"lanegraph prepare nuscenes: {dropped} scene(s) of {split_file} are not in {version}; left out",
                  file=sys.stderr)
    else:
        splits = {"val": sorted(available)}
    if limit is not None:
        splits = {k: v[:limit] for k, v in splits.items()}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for split, names in splits.items():
        done = completed_sequences(out, names)
        for name in tqdm([n for n in names if n not in done], desc=f"prepare nuscenes {split}", disable=not progress,
                         file=sys.stderr):
            write_sequence(out, NuScenesScene(source, name, sweeps))
    write_dataset_index(out, source.grid, splits, {"source": {"dataset": "nuscenes", "version": version,
                                                             "camera": CHANNEL, "sweeps": sweeps}})
    counts = dataset_counts(out)
    first = next((s for split in splits for s in open_split(out, split) if s.labelled_positions()), None)
    if first is not None:
        write_label_check_picture(first, out / "check_labels.png")
    return counts


def write_label_check_picture(seq, path: str | Path) -> None:
    """A sequence's first labelled frame with its label projected into the image beside the BEV plot."""
    from lanegraph.viz.prediction_picture import prediction_picture, write_picture

    pos = seq.labelled_positions()[0]
    label = seq.label(pos)
    shown = LaneGraph(label.control_points, np.ones(len(label)), label.edges, np.ones(len(label.edges)),
                      label.sample_id)
    write_picture(path, prediction_picture(seq.image(pos), seq.camera, shown, title=f"label {label.sample_id}"))
