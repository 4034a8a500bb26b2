"""``lanegraph prepare av2``: Argoverse 2 sensor logs → a §4.2 dataset (undistorted front-camera frames + labels).

Input: the AV2 sensor dataset root, laid out as downloaded (``<root>/{train,val}/<log_id>/…``), or a
single log folder. Per log: every ``frame_stride``-th ring_front_center image (10 Hz by default, of
the camera's 20 Hz) is undistorted (k1..k3 of the calibration, same K) and resized to ``height``
pixels; every ``keyframe_stride``-th written frame (2 Hz) is labelled from the log's map at the
image's timestamp with the pose interpolated to it. Sequences are written atomically and skipped
when already complete, so an interrupted run resumes. Afterwards the output is read back and
counted, and a picture of the first log's labels on its map is written beside it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from lanegraph.data.av2_log import FRONT_CAMERA, AV2Log
from lanegraph.data.sequence_format import (
    FrameInfo,
    completed_sequences,
    dataset_counts,
    write_dataset_index,
    write_sequence,
)
from lanegraph.errors import InputError
from lanegraph.geometry.bev_grid import TARGET_GRID
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.input_files import read_image_bgr

SPLITS = ("train", "val")


def camera_images(log_dir: Path, sensor: str = FRONT_CAMERA) -> list[tuple[int, Path]]:
    """(timestamp_ns, path) of a log's camera images, in time order."""
    folder = log_dir / "sensors" / "cameras" / sensor
    images = []
    for p in folder.glob("*.jpg"):
        if p.stem.isdigit():
            images.append((int(p.stem), p))
    return sorted(images)


class AV2Sequence:
    """One AV2 log as a lanegraph sequence (the Sequence protocol): undistorted, resized frames."""

    def __init__(self, log: AV2Log, images: list[tuple[int, Path]], frame_stride: int = 2, keyframe_stride: int = 5,
                 height: int = 896) -> None:
        self.log, self.name = log, log.name
        chosen = images[::frame_stride]
        t0, t1 = log.poses.span_s
        times = [log.time_s(ns) for ns, _ in chosen]
        inside = [k for k, t in enumerate(times) if t0 - 0.05 <= t <= t1 + 0.05]  # images the poses cover
        self._paths = [chosen[k][1] for k in inside]
        width = int(round(log.camera.width * height / log.camera.height))
        self.camera = log.camera.resized(width, height)
        self.frames = [FrameInfo(j, times[k], log.poses.at(times[k], 0.05), j % keyframe_stride == 0)
                       for j, k in enumerate(inside)]
        K = log.camera.K
        dist = np.array([log.distortion[0], log.distortion[1], 0.0, 0.0, log.distortion[2]])
        self._maps = cv2.initUndistortRectifyMap(K, dist, None, K, (log.camera.width, log.camera.height), cv2.CV_16SC2)

    def image(self, position: int) -> np.ndarray:
        path = self._paths[position]
        img = read_image_bgr(path)
        if img.shape[:2] != (self.log.camera.height, self.log.camera.width):
            raise InputError(f"{path}: image is {img.shape[1]}x{img.shape[0]}, the calibration says "
                             f"{self.log.camera.width}x{self.log.camera.height}")
        img = cv2.remap(img, *self._maps, cv2.INTER_LINEAR)
        img = cv2.resize(img, (self.camera.width, self.camera.height), interpolation=cv2.INTER_AREA)
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    def label(self, position: int) -> LaneGraph | None:
        f = self.frames[position]
        return self.log.label(f.timestamp_s, f"{self.name}/{f.index}") if f.keyframe else None


def find_logs(root: str | Path) -> dict[str, list[Path]]:
    """The logs per split under an AV2 sensor root, or {"train": [root]} for a single log folder."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: folder not found")
    if (root / "city_SE3_egovehicle.feather").exists():
        return {"train": [root]}
    logs = {s: sorted(p for p in (root / s).iterdir() if p.is_dir()) for s in SPLITS if (root / s).is_dir()}
    if not logs:
        raise InputError(f"{root}: expected an Argoverse 2 sensor dataset root with train/ and val/ folders of logs "
                         "(<root>/train/<log_id>/city_SE3_egovehicle.feather, calibration/, map/, sensors/cameras/), "
                         "or one log folder")
    return logs


def prepare_av2(root: str | Path, out: str | Path, limit: int | None = None, frame_stride: int = 2,
                keyframe_stride: int = 5, height: int = 896, progress: bool = True) -> dict:
    """Write the dataset; returns counts per split (sequences, frames, labelled frames, lanes, edges)."""
    from tqdm import tqdm

    from lanegraph.data.av2_log import write_labels_picture

    logs = find_logs(root)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    splits: dict[str, list[str]] = {}
    first: AV2Log | None = None
    for split, folders in logs.items():
        folders = folders[:limit] if limit is not None else folders
        done = completed_sequences(out, [f.name for f in folders])
        names = []
        for folder in tqdm(folders, desc=f"prepare av2 {split}", disable=not progress, file=sys.stderr):
            log = AV2Log(folder)
            first = first or log
            names.append(log.name)
            if log.name in done:
                continue
            images = camera_images(folder)
            if not images:
                raise InputError(f"{folder / 'sensors' / 'cameras' / FRONT_CAMERA}: no <timestamp_ns>.jpg images — the "
                                 "sensor data of this log is missing (maps and poses alone are not enough)")
            seq = AV2Sequence(log, images, frame_stride, keyframe_stride, height)
            if not seq.frames:
                raise InputError(f"{folder}: no camera image lies within the span of the poses")
            write_sequence(out, seq)
        splits[split] = names
    write_dataset_index(out, TARGET_GRID, splits, {"source": {"dataset": "argoverse2-sensor", "camera": FRONT_CAMERA,
                                                             "frame_stride": frame_stride,
                                                             "keyframe_stride": keyframe_stride, "height": height}})
    counts = dataset_counts(out)
    if first is not None:
        write_labels_picture(first, out / "check_labels.png")
    return counts
