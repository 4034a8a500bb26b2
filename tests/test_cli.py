import json
import subprocess
import sys

import pytest

from lanegraph import __version__
from lanegraph.cli import main

SUBCOMMANDS = ["demo", "synth", "train", "eval", "predict", "score", "prepare", "bench", "export"]


def _run(*args):
    return subprocess.run([sys.executable, "-m", "lanegraph", *args], capture_output=True, text=True, timeout=120)


def test_help_lists_every_subcommand_and_version():
    res = _run("--help")
    assert res.returncode == 0
    for name in SUBCOMMANDS:
        assert f"    {name}" in res.stdout
    res = _run("--version")
    assert res.returncode == 0 and res.stdout.strip() == f"lanegraph {__version__}"


def test_demo_example_writes_pictures_and_a_valid_lane_graph(tmp_path):
    res = _run("demo", "--example", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    for name in ("example_bev.png", "example_camera.png", "example_lane_graph.json"):
        assert (tmp_path / name).stat().st_size > 0
    data = json.loads((tmp_path / "example_lane_graph.json").read_text())
    assert data["frame"] == "cam_ground" and len(data["lanes"]) > 5 and data["edges"]


def test_demo_runs_a_checkpoint_on_a_fresh_clip(tiny_checkpoint, tmp_path):
    res = _run("demo", "--checkpoint", str(tiny_checkpoint), "--out", str(tmp_path), "--duration", "3", "--quiet")
    assert res.returncode == 0, res.stderr
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["samples"] == 7 and 0 <= metrics["M-F"] <= 1 and metrics["frames"]["spacing_s"] == 1.0
    assert len(list((tmp_path / "pictures").glob("*.png"))) == 7 and (tmp_path / "demo.png").stat().st_size > 0
    from lanegraph.graph.files import read_lane_graphs

    assert len(read_lane_graphs(tmp_path / "predictions.jsonl")) == len(read_lane_graphs(tmp_path / "ground_truth.jsonl")) == 7
    res = _run("demo", "--checkpoint", str(tmp_path / "none.json"), "--out", str(tmp_path / "x"))
    assert res.returncode == 2 and "checkpoint not found" in res.stderr and "Traceback" not in res.stderr


def test_demo_video_streams_an_mp4_drive_and_writes_its_overlay(tiny_resample_checkpoint, tmp_path):
    import cv2

    res = _run("demo", "--video", "--checkpoint", str(tiny_resample_checkpoint), "--out", str(tmp_path), "--duration",
               "2", "--quiet")
    assert res.returncode == 0, res.stderr
    frames = 25  # 2 s at 12 Hz, both ends
    cap = cv2.VideoCapture(str(tmp_path / "input" / "drive.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == frames and cap.get(cv2.CAP_PROP_FPS) == 12.0
    cap = cv2.VideoCapture(str(tmp_path / "overlay.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == frames  # causal: a graph for every frame
    from lanegraph.graph.files import read_lane_graphs

    assert len(read_lane_graphs(tmp_path / "predictions.jsonl")) == frames
    still = cv2.imread(str(tmp_path / "overlay.png"))
    assert still.shape[1] > still.shape[0] > 100 and still.std() > 10  # camera view beside the BEV panel
    assert not list(tmp_path.rglob(".*partial*"))


def test_synth_argument_errors_are_one_line(capsys):
    assert main(["synth", "--out", "x", "--scenes", "0"]) == 2
    assert capsys.readouterr().err.strip() == "lanegraph synth: error: --scenes: expected at least 1, got 0"


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "usage" in capsys.readouterr().err


def test_bench_model_times_one_three_and_five_frames(tiny_checkpoint):
    res = subprocess.run([sys.executable, "-m", "lanegraph", "bench", "model", "--checkpoint", str(tiny_checkpoint),
                          "--repeats", "1", "--json"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert set(out["ms_per_output"]["recompute"]) == {"1", "3", "5"}
    assert all(v > 0 for v in out["ms_per_output"]["recompute"].values())
    assert "streaming" not in out["ms_per_output"]  # the tiny checkpoint uses alignment=warp


def test_bench_model_streams_a_resample_model(tiny_resample_checkpoint):
    res = subprocess.run([sys.executable, "-m", "lanegraph", "bench", "model", "--checkpoint",
                          str(tiny_resample_checkpoint), "--repeats", "2", "--json"], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert set(out["ms_per_output"]["streaming"]) == {"1", "3", "5", "8"} and out["max_abs_diff"] <= 1e-5


def test_export_writes_onnx_that_onnxruntime_reproduces(tiny_resample_checkpoint, tiny_checkpoint, tmp_path):
    pytest.importorskip("onnxruntime", reason="the onnx extra")
    res = subprocess.run([sys.executable, "-m", "lanegraph", "export", "--checkpoint", str(tiny_resample_checkpoint),
                          "--out", str(tmp_path / "ours.onnx"), "--json"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout)
    assert (tmp_path / "ours.onnx").stat().st_size > 0 and (tmp_path / "ours.encoder.onnx").stat().st_size > 0
    assert out["max_abs_diff_onnxruntime"] <= 1e-4
    import onnx

    assert max(o.version for o in onnx.load(str(tmp_path / "ours.onnx")).opset_import if o.domain in ("", "ai.onnx")) == 18
    res = subprocess.run([sys.executable, "-m", "lanegraph", "export", "--checkpoint", str(tiny_checkpoint), "--out",
                          str(tmp_path / "warp.onnx")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "alignment=resample" in res.stderr and not list(tmp_path.glob("warp*"))
