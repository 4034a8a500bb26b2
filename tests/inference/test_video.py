"""``lanegraph predict --video``: a graph per frame, an overlay video, nothing half-written on failure.

The ``drive`` fixture (tests/conftest.py) is a 4 s synthetic MP4 at 6 fps with its poses and camera.json."""

import json
import subprocess
import sys

import cv2
import pytest

from lanegraph.errors import InputError
from lanegraph.graph.files import read_lane_graphs
from lanegraph.inference.video import run_video_prediction


def test_predict_video_writes_a_graph_per_frame_and_an_overlay(drive, tiny_resample_checkpoint, tmp_path):
    root, seq = drive
    res = subprocess.run([sys.executable, "-m", "lanegraph", "predict", "--checkpoint", str(tiny_resample_checkpoint),
                          "--video", str(root / "drive.mp4"), "--poses", str(root / "poses.csv"), "--camera",
                          str(root / "camera.json"), "--out", str(tmp_path / "out"), "--spacing", "1.0", "--json",
                          "--quiet"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["frames"] == out["graphs"] == len(seq.frames)  # causal: every frame gets its graph
    graphs = read_lane_graphs(tmp_path / "out" / "predictions.jsonl")
    assert len(graphs) == len(seq.frames) and graphs[0].sample_id == "drive/000000000"
    cap = cv2.VideoCapture(str(tmp_path / "out" / "overlay.mp4"))
    assert cap.get(cv2.CAP_PROP_FRAME_COUNT) == len(seq.frames)
    ok, frame = cap.read()
    assert ok and frame.shape[1] > frame.shape[0]  # camera view beside the BEV panel
    # Poses that do not cover the video: one clear line, no half-written overlay.
    short = root / "short.jsonl"
    short.write_text("\n".join(json.dumps({"timestamp_s": f.timestamp_s, "world_from_ego": f.world_from_ego.tolist()})
                               for f in seq.frames[:6]) + "\n")
    res = subprocess.run([sys.executable, "-m", "lanegraph", "predict", "--checkpoint", str(tiny_resample_checkpoint),
                          "--video", str(root / "drive.mp4"), "--poses", str(short), "--camera", str(root / "camera.json"),
                          "--out", str(tmp_path / "out2"), "--quiet"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 2 and "no pose near t =" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "out2" / "overlay.mp4").exists() and not list((tmp_path / "out2").glob(".*partial*"))


def test_graphs_with_a_future_frame_come_out_one_spacing_late_and_are_named_by_their_time(drive, tiny_resample_checkpoint,
                                                                                        tmp_path):
    root, seq = drive
    out = tmp_path / "out"
    result = run_video_prediction(tiny_resample_checkpoint, root / "drive.mp4", root / "poses.csv", root / "camera.json",
                                  out, past=1, future=1, spacing_s=1.0, overlay=False, progress=False)
    times = [f.timestamp_s for f in seq.frames]
    graphs = read_lane_graphs(out / "predictions.jsonl")
    assert result["frames"] == len(times)  # one backbone pass per frame
    assert result["window"] == {"past": 1, "future": 1, "spacing_s": 1.0}
    assert result["overlay"] is None and not (out / "overlay.mp4").exists() and not list(out.glob(".*partial*"))
    # A reference frame's graph needs the frame 1 s later: the last second of the video has none.
    refs = [g.extras["timestamp_s"] for g in graphs]
    assert result["graphs"] == len(graphs) == sum(t <= times[-1] - 1.0 + 1e-6 for t in times)
    assert refs == [t for t in times if t <= times[-1] - 1.0 + 1e-6]
    assert [g.sample_id for g in graphs] == [f"drive/{int(round(t * 1e3)):09d}" for t in refs]
    assert all(len(g) > 0 and len(g.edges) == len(g) ** 2 for g in graphs)  # every query, every ordered pair


def test_a_warp_checkpoint_is_refused_before_anything_is_written(drive, tiny_checkpoint, tmp_path):
    root, _ = drive
    with pytest.raises(InputError, match="alignment=resample"):
        run_video_prediction(tiny_checkpoint, root / "drive.mp4", root / "poses.csv", root / "camera.json",
                             tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()


def test_a_time_offset_shifts_the_poses_looked_up(drive, tiny_resample_checkpoint, tmp_path):
    """Poses are looked up at frame time + time_offset_s: an offset past the recorded poses is a clear error and
    leaves no overlay."""
    root, _ = drive
    with pytest.raises(InputError, match="no pose near t ="):
        run_video_prediction(tiny_resample_checkpoint, root / "drive.mp4", root / "poses.csv", root / "camera.json",
                             tmp_path / "out", time_offset_s=10.0, progress=False)
    assert not (tmp_path / "out" / "overlay.mp4").exists() and not list((tmp_path / "out").glob(".*partial*"))


def test_a_video_writer_that_cannot_open_is_an_error_not_a_missing_overlay(drive, tiny_resample_checkpoint, tmp_path,
                                                                         monkeypatch):
    """OpenCV without an mp4v encoder writes nothing and says nothing: the run must not report an overlay."""
    root, _ = drive

    class Closed:
        def __init__(self, *args):
            pass

        def isOpened(self):
            return False

    monkeypatch.setattr(cv2, "VideoWriter", Closed)
    with pytest.raises(OSError, match="overlay.mp4: cannot write an MP4 video"):
        run_video_prediction(tiny_resample_checkpoint, root / "drive.mp4", root / "poses.csv", root / "camera.json",
                             tmp_path / "out", spacing_s=1.0, progress=False)
    assert list((tmp_path / "out").iterdir()) == []
