"""The real-camera path: ``lanegraph predict`` on a real nuScenes CAM_FRONT keyframe (no accuracy claim)."""

import io
import json
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

SAMPLE = Path(__file__).resolve().parents[3] / "shared" / "data" / "nuscenes-sample"


class _DataOnly(pickle.Unpickler):
    """The sample's info file is a plain pickle of dicts and numbers: allow nothing that could run code."""

    ALLOWED = {("numpy", "dtype"), ("numpy.core.multiarray", "scalar"), ("_codecs", "encode")}

    def find_class(self, module, name):
        if (module, name) in self.ALLOWED:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"{module}.{name} is not allowed in a data file")


def _image_folder(dst: Path) -> Path:
    """The keyframe as a lanegraph image folder: camera.json, poses.jsonl, the image."""
    if not SAMPLE.is_dir():
        pytest.fail(f"{SAMPLE}: the shared nuScenes sample is missing (../shared must sit beside the repository)")
    info = _DataOnly(io.BytesIO((SAMPLE / "n015-2018-07-24-11-22-45+0800.pkl").read_bytes())).load()["data_list"][0]
    cam = info["images"]["CAM_FRONT"]
    image = SAMPLE / cam["img_path"]
    h, w = cv2.imread(str(image)).shape[:2]
    dst.mkdir(parents=True)
    shutil.copy(image, dst / "front.jpg")
    (dst / "camera.json").write_text(json.dumps({"K": np.asarray(cam["cam2img"], float)[:3, :3].tolist(), "width": w,
                                                 "height": h, "ego_from_cam": np.asarray(cam["cam2ego"], float).tolist()}))
    (dst / "poses.jsonl").write_text(json.dumps({"image": "front.jpg", "timestamp_s": cam["timestamp"],
                                                 "world_from_ego": np.asarray(info["ego2global"], float).tolist()}) + "\n")
    return dst


def test_predict_runs_on_a_real_nuscenes_keyframe(tiny_checkpoint, tmp_path):
    folder = _image_folder(tmp_path / "nuscenes_front")
    res = subprocess.run([sys.executable, "-m", "lanegraph", "predict", "--checkpoint", str(tiny_checkpoint), "--input",
                          str(folder), "--out", str(tmp_path / "out"), "--json", "--quiet"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["samples"] == 1 and out["pictures"] == 1 and "metrics" not in out
    assert "not in the sequence" in res.stderr  # one frame only: the past/future frames are reported missing
    picture = cv2.imread(str(next((tmp_path / "out" / "pictures").glob("*.png"))))
    assert picture.shape[1] > picture.shape[0] > 300
