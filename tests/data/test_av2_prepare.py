import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("pyarrow", reason="the av2 extra (pyarrow) reads the logs' .feather tables")

from lanegraph.data.av2_log import AV2Log  # noqa: E402
from lanegraph.data.av2_prepare import prepare_av2  # noqa: E402
from lanegraph.data.sequence_format import open_split  # noqa: E402
from lanegraph.errors import InputError  # noqa: E402

LOG = Path(__file__).resolve().parents[3] / "shared" / "data" / "av2" / "7fab2350-7eaf-3b7e-a39d-6937a4c1bede"


def _root_with_images(tmp_path, n_images=24):
    """The shared log (real calibration, poses and map) under <root>/val/, with stand-in camera images at 20 Hz."""
    log_dir = tmp_path / "av2" / "val" / LOG.name
    shutil.copytree(LOG, log_dir)
    log = AV2Log(log_dir)
    cams = log_dir / "sensors" / "cameras" / "ring_front_center"
    cams.mkdir(parents=True)
    img = np.zeros((2048, 1550, 3), np.uint8)
    img[1100:] = 90  # a grey "road" below the horizon
    cv2.line(img, (775, 1100), (775, 2047), (255, 255, 255), 9)  # a straight line through the principal point
    for k in range(n_images):
        ns = log.t0_ns + int(2e9) + k * 50_000_000  # from 2 s into the log, 20 Hz
        cv2.imwrite(str(cams / f"{ns}.jpg"), img)
    return tmp_path / "av2", log


def test_prepare_writes_a_dataset_with_undistorted_frames_and_map_labels(tmp_path):
    root, log = _root_with_images(tmp_path)
    counts = prepare_av2(root, tmp_path / "out", height=448, progress=False)
    assert counts["val"]["sequences"] == 1 and counts["val"]["frames"] == 12  # every 2nd of 24 images
    assert counts["val"]["labelled"] == 3 and counts["val"]["lanes"] >= 9  # every 5th written frame
    seq = open_split(tmp_path / "out", "val")[0]
    assert (seq.camera.width, seq.camera.height) == (339, 448)
    np.testing.assert_allclose(seq.camera.K, log.camera.resized(339, 448).K, rtol=1e-9)
    first = seq.frames[0]
    assert abs(first.timestamp_s - log.time_s(log.t0_ns + int(2e9))) < 1e-6
    np.testing.assert_allclose(first.world_from_ego, log.poses.at(first.timestamp_s), atol=1e-9)
    label = seq.label(0)
    np.testing.assert_allclose(label.control_points, log.label(first.timestamp_s).control_points)
    image = seq.image(0)
    assert image.shape == (448, 339, 3)
    # Undistortion keeps K: the vertical line through the principal point stays at its column.
    col = int(round(seq.camera.K[0, 2]))
    assert image[400, col - 2:col + 3].max() > 200
    assert (tmp_path / "out" / "check_labels.png").stat().st_size > 10_000
    # Rerunning skips the finished log.
    mtime = (tmp_path / "out" / LOG.name / "frames.jsonl").stat().st_mtime_ns
    prepare_av2(root, tmp_path / "out", height=448, progress=False)
    assert (tmp_path / "out" / LOG.name / "frames.jsonl").stat().st_mtime_ns == mtime


def test_a_log_without_images_says_what_is_missing(tmp_path):
    root = tmp_path / "av2"
    shutil.copytree(LOG, root / "train" / LOG.name)
    res = subprocess.run([sys.executable, "-m", "lanegraph", "prepare", "av2", "--root", str(root), "--out",
                          str(tmp_path / "out"), "--quiet"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "ring_front_center: no <timestamp_ns>.jpg images" in res.stderr
    with pytest.raises(InputError, match="expected an Argoverse 2 sensor dataset root"):
        prepare_av2(tmp_path, tmp_path / "out2", progress=False)
