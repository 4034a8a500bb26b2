"""Video with poses as input: frames from an MP4 or an image folder, poses from CSV or JSON Lines.

- Frames: a video file (read with OpenCV; frame k at k / fps seconds, or the container's
  timestamps when it has them) or a folder of images (sorted by name, at ``--fps``).
- Poses: time-stamped ego poses, interpolated to the frame times (:class:`~lanegraph.data.pose_track.PoseTrack`):
  CSV with a header — ``timestamp_s`` and either the 16 entries ``m00 … m33`` of world_from_ego or
  ``tx, ty, tz, qw, qx, qy, qz`` — or JSON Lines with ``timestamp_s`` and either ``world_from_ego``
  (4×4) or ``translation`` + ``rotation`` (quaternion w, x, y, z). Pose times are on the video's
  clock (seconds since its first frame) plus ``time_offset_s``.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Iterator

import numpy as np

from lanegraph.data.pose_track import PoseTrack
from lanegraph.errors import InputError
from lanegraph.geometry.rigid_transform import (
    check_rigid,
    make_rigid,
    rotation_from_quaternion,
)
from lanegraph.input_files import (
    BULK_LIMIT_BYTES,
    check_regular_file,
    check_video_frame_size,
    read_image_bgr,
    read_jsonl_file,
    read_text_file,
)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")


def _number(value, where: str) -> float:
    if isinstance(value, bool):
        raise InputError(f"{where}: expected a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{where}: expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise InputError(f"{where}: expected a finite number, got {value!r}")
    return x


def _numbers(value, n: int, where: str) -> list[float]:
    """A JSON list of ``n`` finite numbers."""
    if not isinstance(value, list) or len(value) != n:
        raise InputError(f"{where}: expected a list of {n} numbers, got {value!r}"[:240])
    return [_number(x, where) for x in value]


def read_poses(path: str | Path) -> PoseTrack:
    """A pose file (.csv or .jsonl) as a pose track; one clear error naming the line at fault."""
    path = Path(path)
    check_regular_file(path, "pose file")
    times, poses, lines = [], [], []  # lines: each row's line number, for errors
    if path.suffix.lower() == ".csv":
        text = read_text_file(path, "pose file", BULK_LIMIT_BYTES)
        rows = csv.DictReader(io.StringIO(text, newline=""))
        try:
            fields = rows.fieldnames or []
            matrix = [f"m{i}{j}" for i in range(4) for j in range(4)]
            quat = ["tx", "ty", "tz", "qw", "qx", "qy", "qz"]
            if "timestamp_s" not in fields or not (set(matrix) <= set(fields) or set(quat) <= set(fields)):
                raise InputError(f"{path}: header must have timestamp_s and either m00..m33 or tx,ty,tz,qw,qx,qy,qz "
                                 f"(got {', '.join(fields)})"[:400])
            for line_no, row in enumerate(rows, start=2):
                where = f"{path}:{line_no}"
                times.append(_number(row["timestamp_s"], f"{where}: timestamp_s"))
                lines.append(line_no)
                if set(matrix) <= set(fields):
                    poses.append(np.array([_number(row[k], f"{where}: {k}") for k in matrix]).reshape(4, 4))
                    _check_pose_row(times, poses, lines, where, "m00..m33")
                else:
                    v = [_number(row[k], f"{where}: {k}") for k in quat]
                    poses.append(make_rigid(_rotation(v[3:], where), np.array(v[:3])))
                    _check_pose_row(times, poses, lines, where, "qw,qx,qy,qz")
        except csv.Error as e:  # e.g. a field longer than the csv module takes
            raise InputError(f"{path}:{rows.line_num}: malformed CSV ({e})") from None
    else:
        for line_no, obj in read_jsonl_file(path, "pose file"):
            where = f"{path}:{line_no}"
            if not isinstance(obj, dict) or "timestamp_s" not in obj:
                raise InputError(f"{where}: expected an object with timestamp_s")
            times.append(_number(obj["timestamp_s"], f"{where}: timestamp_s"))
            lines.append(line_no)
            if "world_from_ego" in obj:
                m = obj["world_from_ego"]
                if not isinstance(m, list) or len(m) != 4:
                    raise InputError(f"{where}: world_from_ego: expected 4x4")
                poses.append(np.array([_numbers(r, 4, f"{where}: world_from_ego") for r in m]))
            elif "translation" in obj and "rotation" in obj:
                t = _numbers(obj["translation"], 3, f"{where}: translation")
                q = _numbers(obj["rotation"], 4, f"{where}: rotation (w, x, y, z)")
                poses.append(make_rigid(_rotation(q, where), np.array(t)))
            else:
                raise InputError(f"{where}: expected world_from_ego, or translation and rotation")
            _check_pose_row(times, poses, lines, where, "world_from_ego" if "world_from_ego" in obj else "rotation")
    if not times:
        raise InputError(f"{path}: no poses")
    return PoseTrack(np.asarray(times), np.stack(poses), str(path))


def _rotation(wxyz: list[float], where: str) -> np.ndarray:
    try:
        return rotation_from_quaternion(wxyz)
    except InputError as e:
        raise InputError(f"{where}: {e}") from None


def _check_pose_row(times: list[float], poses: list[np.ndarray], lines: list[int], where: str, field: str) -> None:
    """The newest row read: its timestamp after the previous one's, its pose rigid (errors name the line)."""
    if len(times) > 1 and times[-1] <= times[-2]:
        raise InputError(f"{where}: timestamp_s: {times[-1]} is not after line {lines[-2]}'s {times[-2]} "
                         "(timestamps must increase)")
    check_rigid(poses[-1], f"{where}: {field}")


def video_frames(path: str | Path, fps: float | None = None) -> Iterator[tuple[float, np.ndarray]]:
    """(time_s, image (H, W, 3) uint8 RGB) of a video file or an image folder, in order."""
    import cv2

    path = Path(path)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise InputError(f"{path}: no images ({', '.join(IMAGE_SUFFIXES)})")
        if fps is None or fps <= 0:
            raise InputError(f"{path}: an image folder needs --fps (frames per second)")
        for k, f in enumerate(files):
            yield k / fps, cv2.cvtColor(read_image_bgr(f), cv2.COLOR_BGR2RGB)
        return
    check_regular_file(path, "video")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(f"{path}: not a video OpenCV can read")
    try:  # the container's frame size, before a frame is decoded
        check_video_frame_size(path, cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    except InputError:
        cap.release()
        raise
    rate = fps or cap.get(cv2.CAP_PROP_FPS)
    if not rate or rate <= 0:
        raise InputError(f"{path}: the video has no frame rate; pass --fps")
    k = 0
    try:
        while True:
            ok, img = cap.read()
            if not ok:
                break
            yield k / rate, cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
            k += 1
    finally:
        cap.release()
    if k == 0:
        raise InputError(f"{path}: no frames could be decoded")


def read_camera(path: str | Path):
    """camera.json (docs/design.md §4.2: K, width, height, ego_from_cam) → Camera, its values bounded."""
    from lanegraph.data.sequence_format import read_camera_file

    return read_camera_file(path)
