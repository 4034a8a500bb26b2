"""The sequence dataset on disk (docs/design.md §4.2): writing it, reading it back, validating it.

```
DIR/dataset.json            {"format": "lanegraph-sequences/1", "bev": {...}, "splits": {"train": [...], "val": [...]}}
DIR/<seq>/camera.json       {"K": 3x3, "width": W, "height": H, "ego_from_cam": 4x4, "distortion": [k1, k2, p1, p2, ...] (optional)}
DIR/<seq>/frames.jsonl      {"index": i, "timestamp_s": t, "image": "images/000120.jpg", "world_from_ego": 4x4, "keyframe": bool}
DIR/<seq>/labels.jsonl      lane graph of each labelled frame, sample_id "<seq>/<index>"
DIR/<seq>/map.geojson       (optional) the drive's true lane map in the world frame (lanegraph.graph.map_files)
DIR/<seq>/images/...
```

``distortion`` (optional) is OpenCV's lens model, 4, 5, 8, 12 or 14 coefficients in OpenCV's order
(:class:`~lanegraph.geometry.camera.Camera`): a :class:`DiskSequence` of such a camera undistorts each
image as it reads it, keeping K, so its ``camera`` (and everything downstream) is a pinhole one.

A sequence folder appears only when complete (it is written under a temporary name and renamed),
so an interrupted ``lanegraph synth`` resumes by skipping the folders that exist. Readers check
every field and raise :class:`InputError` naming the file, line and field; files are opened through
:mod:`lanegraph.input_files` (regular files only, strict UTF-8 and JSON, images measured before decoding).
"""

from __future__ import annotations

import json
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Protocol

import cv2
import numpy as np

from lanegraph.atomic_files import atomic_write_text
from lanegraph.errors import InputError
from lanegraph.geometry.bev_grid import BEVGrid
from lanegraph.geometry.camera import Camera, Undistorter
from lanegraph.geometry.rigid_transform import check_rigid
from lanegraph.graph.files import write_lane_graphs
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.graph.lane_map import WorldLane
from lanegraph.graph.map_files import SEQUENCE_MAP_FILE, read_map_geojson, write_map_geojson
from lanegraph.input_files import (
    MAX_IMAGE_PIXELS,
    image_size,
    read_image_bgr,
    read_json_file,
    read_jsonl_file,
)

FORMAT = "lanegraph-sequences/1"
#: Largest |K entry| of a camera.json, in pixels: focal lengths and principal points of real cameras are far below.
MAX_INTRINSIC_PX = 1e6
#: Largest |distortion coefficient| of a camera.json: real lenses (rational model included) stay below ~1e3; beyond
#: this bound the polynomial overflows at the image corners.
MAX_DISTORTION = 1e6


@dataclass(frozen=True)
class FrameInfo:
    """One frame of a sequence: its index, time, pose (ego → world, 4×4) and whether it is labelled."""

    index: int
    timestamp_s: float
    world_from_ego: np.ndarray
    keyframe: bool


class Sequence(Protocol):
    """What every sequence offers, on disk or synthetic."""

    name: str
    camera: Camera
    frames: list[FrameInfo]

    def image(self, position: int) -> np.ndarray:
        """Frame at list position ``position`` as (H, W, 3) uint8 RGB."""

    def label(self, position: int) -> LaneGraph | None:
        """Ground truth of the frame at ``position`` (None if unlabelled)."""


def image_name(index: int) -> str:
    return f"images/{index:06d}.jpg"


# ---------------------------------------------------------------------------- writing
def write_sequence(
    root: str | os.PathLike, sequence: Sequence, jpeg_quality: int = 92,
    on_frame: Callable[[], None] | None = None,
) -> Path:
    """Write one sequence into ``root/<name>`` (atomically: all or nothing). Returns its folder."""
    root = Path(root)
    final = root / sequence.name
    tmp = root / f".{sequence.name}.partial"
    if tmp.exists():
        shutil.rmtree(tmp)
    (tmp / "images").mkdir(parents=True)
    try:
        atomic_write_text(tmp / "camera.json", json.dumps(sequence.camera.to_dict()) + "\n")
        lines, labels = [], []
        for pos, frame in enumerate(sequence.frames):
            name = image_name(frame.index)
            ok, buf = cv2.imencode(".jpg", cv2.cvtColor(sequence.image(pos), cv2.COLOR_RGB2BGR),
                                   [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
            if not ok:
                raise OSError(f"{tmp / name}: JPEG encoding failed")
            (tmp / name).write_bytes(buf.tobytes())
            lines.append(json.dumps({"index": frame.index, "timestamp_s": frame.timestamp_s, "image": name,
                                     "world_from_ego": frame.world_from_ego.tolist(), "keyframe": frame.keyframe}))
            if frame.keyframe:
                graph = sequence.label(pos)
                if graph is not None:
                    labels.append(graph)
            if on_frame is not None:
                on_frame()
        atomic_write_text(tmp / "frames.jsonl", "\n".join(lines) + "\n")
        write_lane_graphs(tmp / "labels.jsonl", labels)
        true_lanes = sequence.true_map() if hasattr(sequence, "true_map") else None  # synthetic worlds know theirs
        if true_lanes:
            write_map_geojson(tmp / SEQUENCE_MAP_FILE, true_lanes, sequence.name)
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def write_dataset_index(root: str | os.PathLike, grid: BEVGrid, splits: dict[str, list[str]], extra: dict | None = None) -> None:
    """Write ``root/dataset.json`` atomically."""
    data = {"format": FORMAT, "bev": grid.to_dict(), "splits": splits, **(extra or {})}
    atomic_write_text(Path(root) / "dataset.json", json.dumps(data, indent=1) + "\n")


# ---------------------------------------------------------------------------- reading
def check_camera_bounds(camera: Camera, source: str) -> Camera:
    """A camera whose K entries are within ±:data:`MAX_INTRINSIC_PX`, its distortion coefficients within
    ±:data:`MAX_DISTORTION` and its image within the pixel limit.

    A finite 1e308 passes :class:`Camera`'s own checks but is no camera: every projection through it overflows.
    """
    K = camera.K
    for (i, j), v in np.ndenumerate(K):
        if abs(v) > MAX_INTRINSIC_PX:
            raise InputError(f"{source}: K[{i}][{j}]: {v:g} px is not a camera's (|entries| <= {MAX_INTRINSIC_PX:g} px)")
    if camera.distortion is not None:
        for k, v in enumerate(camera.distortion):
            if abs(v) > MAX_DISTORTION:
                raise InputError(f"{source}: distortion[{k}]: {v:g} is not a lens's (|coefficients| <= {MAX_DISTORTION:g})")
    if camera.width * camera.height > MAX_IMAGE_PIXELS:
        raise InputError(f"{source}: width x height: {camera.width}x{camera.height} is more than the "
                         f"{MAX_IMAGE_PIXELS / 1e6:.0f} megapixels an image may have")
    return camera


def read_camera_file(path: str | os.PathLike) -> Camera:
    """A ``camera.json`` (K, width, height, ego_from_cam, optional distortion), its values bounded
    (:func:`check_camera_bounds`). The camera as recorded: distortion included."""
    data = read_json_file(path)
    with np.errstate(over="ignore", invalid="ignore"):  # K's determinant of an absurd K overflows: refused just below
        camera = Camera.from_dict(data, str(path))
    return check_camera_bounds(camera, str(path))


def _field(obj: dict, key: str, where: str, kind: type | tuple[type, ...]):
    if key not in obj:
        raise InputError(f"{where}: missing field '{key}'")
    value = obj[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
        raise InputError(f"{where}: {key}: expected {' or '.join(k.__name__ for k in kinds)}, got {value!r}")
    return value


class DiskSequence:
    """A sequence folder of the §4.2 layout, validated on opening; images are read on demand.

    ``frames_file`` names the frame list (``poses.jsonl`` for a plain image folder); a frame without
    ``index`` gets its line's place (0, 1, …). With a ``distortion`` in camera.json, :meth:`image`
    returns undistorted images and ``camera`` is their pinhole camera (the same K);
    ``recorded_camera`` is camera.json's, distortion included.
    """

    def __init__(self, folder: str | os.PathLike, frames_file: str = "frames.jsonl") -> None:
        self.folder = Path(folder)
        self.name = self.folder.name
        if not self.folder.is_dir():
            raise InputError(f"{self.folder}: sequence folder not found")
        self.recorded_camera = read_camera_file(self.folder / "camera.json")
        # The maps are made once per sequence; every image read is remapped (a pinhole camera: no maps, no copy).
        self._undistort = Undistorter(self.recorded_camera)
        self.camera = self._undistort.camera
        frames_path = self.folder / frames_file
        self.frames: list[FrameInfo] = []
        self._images: list[str] = []
        last_t = -math.inf
        seen: set[int] = set()
        for line_no, obj in read_jsonl_file(frames_path):
            where = f"{frames_path}:{line_no}"
            if not isinstance(obj, dict):
                raise InputError(f"{where}: expected a JSON object")
            index = _field(obj, "index", where, int) if "index" in obj else len(self.frames)
            t = _field(obj, "timestamp_s", where, (int, float))
            image = _field(obj, "image", where, str)
            keyframe = _field(obj, "keyframe", where, bool) if "keyframe" in obj else False
            pose = check_rigid(_field(obj, "world_from_ego", where, list), f"{where}: world_from_ego")
            if not math.isfinite(t):
                raise InputError(f"{where}: timestamp_s: not a finite number")
            if t <= last_t:
                raise InputError(f"{where}: timestamp_s: {t} is not after the previous frame's {last_t} (timestamps must increase)")
            if index in seen:
                raise InputError(f"{where}: index: {index} appears twice")
            if Path(image).is_absolute() or ".." in Path(image).parts:
                raise InputError(f"{where}: image: must be a path inside the sequence folder, got {image!r}")
            seen.add(index)
            last_t = t
            self.frames.append(FrameInfo(index, float(t), pose, keyframe))
            self._images.append(image)
        if not self.frames:
            raise InputError(f"{frames_path}: no frames")
        labels_path = self.folder / "labels.jsonl"
        self._labels: dict[int, LaneGraph] = {}
        if os.path.lexists(labels_path):  # a link loop or a FIFO there is refused, not taken for "no labels"
            by_index = {f.index: pos for pos, f in enumerate(self.frames)}
            label_lines: dict[int, int] = {}
            for line_no, obj in read_jsonl_file(labels_path):
                graph = LaneGraph.from_dict(obj, f"{labels_path}:{line_no}")
                seq_name, _, idx = graph.sample_id.rpartition("/")
                if seq_name != self.name or not idx.isascii() or not idx.isdigit() or int(idx) not in by_index:
                    raise InputError(
                        f"{labels_path}:{line_no}: sample_id: expected '{self.name}/<index of a frame>', got {graph.sample_id!r}")
                pos = by_index[int(idx)]
                if pos in label_lines:  # else the later label would silently replace the earlier
                    raise InputError(f"{labels_path}:{line_no}: sample_id: {graph.sample_id!r} is labelled twice "
                                     f"(also line {label_lines[pos]})")
                label_lines[pos] = line_no
                self._labels[pos] = graph

    def image(self, position: int) -> np.ndarray:
        path = self.folder / self._images[position]
        img = read_image_bgr(path)
        if img.shape[:2] != (self.camera.height, self.camera.width):
            raise InputError(f"{path}: image is {img.shape[1]}x{img.shape[0]} but camera.json says "
                             f"{self.camera.width}x{self.camera.height}")
        return self._undistort(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))

    def check_images(self) -> None:
        """Every image present, readable as an image and of the camera's size, from its header alone
        (fast): a run on user data can refuse a bad file before it writes anything."""
        for name in self._images:
            path = self.folder / name
            size = image_size(path)
            if size != (self.camera.width, self.camera.height):
                raise InputError(f"{path}: image is {size[0]}x{size[1]} but camera.json says "
                                 f"{self.camera.width}x{self.camera.height}")

    def label(self, position: int) -> LaneGraph | None:
        return self._labels.get(position)

    def labelled_positions(self) -> list[int]:
        return sorted(self._labels)

    def true_map(self) -> list[WorldLane] | None:
        """The drive's true lane map (world frame) where the folder has one (``map.geojson``, written by
        ``lanegraph synth``), else None."""
        path = self.folder / SEQUENCE_MAP_FILE
        return read_map_geojson(path) if path.exists() else None


@dataclass
class DatasetIndex:
    root: Path
    grid: BEVGrid
    splits: dict[str, list[str]]


def read_dataset_index(root: str | os.PathLike) -> DatasetIndex:
    root = Path(root)
    path = root / "dataset.json"
    if not root.is_dir():
        raise InputError(f"{root}: dataset folder not found")
    data = read_json_file(path)
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a JSON object")
    if data.get("format") != FORMAT:
        raise InputError(f"{path}: format: expected {FORMAT!r}, got {data.get('format')!r}")
    grid = BEVGrid.from_dict(data.get("bev"), f"{path}: bev")
    splits = data.get("splits")
    if not isinstance(splits, dict) or not all(
        isinstance(v, list) and all(isinstance(s, str) for s in v) for v in splits.values()
    ):
        raise InputError(f"{path}: splits: expected an object of lists of sequence names")
    for split, names in splits.items():
        seen: set[str] = set()
        for name in names:
            # A name is one folder inside the dataset: no separators, no "..", nothing hidden (temporary folders).
            if not name or name.startswith(".") or "/" in name or "\\" in name or "\0" in name:
                raise InputError(f"{path}: splits.{split}: {name!r} is not a sequence folder name")
            if name in seen:  # its samples would count twice in training or in the scores
                raise InputError(f"{path}: splits.{split}: sequence {name!r} is listed twice")
            seen.add(name)
    return DatasetIndex(root, grid, splits)


def open_split(root: str | os.PathLike, split: str) -> list[DiskSequence]:
    """The sequences of one split of a §4.2 dataset."""
    index = read_dataset_index(root)
    if split not in index.splits:
        raise InputError(f"{index.root / 'dataset.json'}: splits: no split {split!r} (has {sorted(index.splits)})")
    return [DiskSequence(index.root / name) for name in index.splits[split]]


def dataset_counts(root: str | os.PathLike) -> dict[str, dict[str, int]]:
    """Per split of a written dataset: sequences, frames, labelled frames, lanes and edges (read back from disk)."""
    counts = {}
    for split in read_dataset_index(root).splits:
        seqs = open_split(root, split)
        labels = [s.label(p) for s in seqs for p in s.labelled_positions()]
        counts[split] = {"sequences": len(seqs), "frames": sum(len(s.frames) for s in seqs), "labelled": len(labels),
                         "lanes": sum(len(g) for g in labels), "edges": sum(len(g.edges) for g in labels)}
    return counts


def completed_sequences(root: str | os.PathLike, names: Iterable[str]) -> set[str]:
    """The names whose folders are complete (written by :func:`write_sequence`)."""
    root = Path(root)
    return {n for n in names if (root / n / "frames.jsonl").exists() and (root / n / "labels.jsonl").exists()}
