"""``lanegraph predict --video``: a graph per frame, an overlay video, nothing half-written on failure.

The ``drive`` fixture (tests/conftest.py) is a 4 s synthetic MP4 at 6 fps with its poses and camera.json."""

import importlib.util
import json
import subprocess
import sys
from fractions import Fraction

import cv2
import numpy as np
import pytest

from lanegraph.errors import InputError
from lanegraph.graph.files import read_lane_graphs
from lanegraph.inference.video import run_video_prediction

HAS_PYAV = importlib.util.find_spec("av") is not None
needs_pyav = pytest.mark.skipif(not HAS_PYAV, reason="PyAV not installed (pip install av)")


def test_predict_video_writes_a_graph_per_frame_and_an_overlay(drive, tiny_resample_checkpoint, tmp_path):
    root, seq = drive
    res = subprocess.run([sys.executable, "-m", "lanegraph", "predict", "--checkpoint", str(tiny_resample_checkpoint),
                          "--video", str(root / "drive.mp4"), "--poses", str(root / "poses.csv"), "--camera",
                          str(root / "camera.json"), "--out", str(tmp_path / "out"), "--spacing", "1.0", "--json",
                          "--quiet"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["frames"] == out["graphs"] == len(seq.frames)  # causal: every frame gets its graph
    assert out["overlay_codec"] == ("h264" if HAS_PYAV else "mp4v") and out["decoder"] == ("pyav" if HAS_PYAV else "opencv")
    assert out["undistorted"] is False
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
                                  out, past=1, future=1, spacing_s=1.0, overlay=False, progress=False, all_queries=True)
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


def test_video_graphs_are_decided_and_posed_by_default_and_geojson_on_request(drive, tiny_resample_checkpoint, tmp_path):
    from lanegraph.graph.world_frame import graph_pose

    root, seq = drive
    run_video_prediction(tiny_resample_checkpoint, root / "drive.mp4", root / "poses.csv", root / "camera.json",
                         tmp_path / "dec", past=1, spacing_s=1.0, overlay=False, progress=False)
    graphs = read_lane_graphs(tmp_path / "dec" / "predictions.jsonl")
    assert graphs and all(g.extras["decided"] == {"exist_above": 0.3, "edge_above": 0.4, "edge_rule": "probability"}
                          for g in graphs)
    assert all(np.all(g.scores > 0.3) and not np.any(g.edges[:, 0] == g.edges[:, 1]) for g in graphs)
    by_time = {round(f.timestamp_s, 3): f for f in seq.frames}
    for g in graphs:  # the pose of the graph's own frame, interpolated from the pose file
        frame = by_time[round(g.extras["timestamp_s"], 3)]
        np.testing.assert_allclose(g.extras["world_from_ego"], frame.world_from_ego, atol=1e-4)
        graph_pose(g)
    result = run_video_prediction(tiny_resample_checkpoint, root / "drive.mp4", root / "poses.csv", root / "camera.json",
                                  tmp_path / "geo", past=1, spacing_s=1.0, overlay=False, progress=False,
                                  output_format="geojson")
    assert result["predictions"].endswith("predictions.geojson")
    assert json.loads((tmp_path / "geo" / "predictions.geojson").read_text())["properties"]["frame"] == "world"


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

    from lanegraph.viz import video_writer

    monkeypatch.setattr(video_writer, "_pyav", lambda: None)  # the OpenCV fallback, whether PyAV is here or not
    monkeypatch.setattr(cv2, "VideoWriter", Closed)
    with pytest.raises(OSError, match="overlay.mp4: cannot write an MP4 video"):
        run_video_prediction(tiny_resample_checkpoint, root / "drive.mp4", root / "poses.csv", root / "camera.json",
                             tmp_path / "out", spacing_s=1.0, progress=False)
    assert list((tmp_path / "out").iterdir()) == []


@needs_pyav
def test_a_variable_frame_rate_clip_is_predicted_at_its_frames_own_times(drive, tiny_resample_checkpoint, tmp_path):
    """A phone that dropped frames: the kept frames keep their times (pts), so each meets its own pose."""
    import av

    root, seq = drive
    kept = [0, 1, 2, 4, 5, 8, 9, 10, 11, 15, 16, 17, 20, 24]
    times = [round(seq.frames[p].timestamp_s, 3) for p in kept]  # written in milliseconds
    path = tmp_path / "phone.mp4"
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=6)
        stream.width, stream.height, stream.pix_fmt = seq.camera.width, seq.camera.height, "yuv420p"
        stream.codec_context.time_base = Fraction(1, 1000)
        for p, t in zip(kept, times):
            frame = av.VideoFrame.from_ndarray(seq.image(p), format="rgb24")
            frame.pts, frame.time_base = int(round(t * 1000)), Fraction(1, 1000)
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode(None):
            container.mux(packet)
    out = tmp_path / "out"
    result = run_video_prediction(tiny_resample_checkpoint, path, root / "poses.csv", root / "camera.json", out,
                                  spacing_s=1.0, progress=False)
    assert result["frame_times"] == "pts" and result["graphs"] == len(kept)
    graphs = read_lane_graphs(out / "predictions.jsonl")
    np.testing.assert_allclose([g.extras["timestamp_s"] for g in graphs], times, atol=1e-6)
    with av.open(str(path)) as container:  # timed at the average rate instead, most frames would be off
        rate = float(container.streams.video[0].average_rate)
    assert np.max(np.abs(np.arange(len(kept)) / rate - times)) > 0.1
    with av.open(str(out / "overlay.mp4")) as container:
        assert container.streams.video[0].frames == len(kept)
        assert container.streams.video[0].average_rate == Fraction(rate).limit_denominator(1001)  # the input's


def test_a_distorted_camera_s_frames_are_undistorted_before_the_model_sees_them(drive, tiny_resample_checkpoint,
                                                                               tmp_path, monkeypatch):
    from lanegraph.data.video_input import open_video
    from lanegraph.geometry.camera import Camera, Undistorter
    from lanegraph.inference.streaming import StreamingPredictor

    root, seq = drive
    cam_json = tmp_path / "camera.json"
    cam_json.write_text(json.dumps({**seq.camera.to_dict(), "distortion": [-0.25, 0.08, 0.001, 0.0, 0.0]}))
    seen, cameras = [], []
    real_push, real_init = StreamingPredictor.push, StreamingPredictor.__init__

    def push(self, image, *args):
        seen.append(image)
        return real_push(self, image, *args)

    def init(self, model, camera, *args):
        cameras.append(camera)
        real_init(self, model, camera, *args)

    monkeypatch.setattr(StreamingPredictor, "push", push)
    monkeypatch.setattr(StreamingPredictor, "__init__", init)
    result = run_video_prediction(tiny_resample_checkpoint, root / "drive.mp4", root / "poses.csv", cam_json,
                                  tmp_path / "out", spacing_s=1.0, overlay=False, progress=False)
    assert result["undistorted"] is True and len(seen) == len(seq.frames)
    assert not cameras[0].is_distorted and np.array_equal(cameras[0].K, seq.camera.K)  # the model keeps K
    undistort = Undistorter(Camera.from_dict(json.loads(cam_json.read_text())))
    with open_video(root / "drive.mp4") as source:
        decoded = [image for _, image in source]
    assert all(np.array_equal(s, undistort(d)) for s, d in zip(seen, decoded))
    assert np.abs(seen[5].astype(int) - decoded[5]).mean() > 1  # and they did change (black corners, moved edges)


def test_the_progress_bar_knows_the_number_of_frames(drive, tiny_resample_checkpoint, tmp_path, capsys):
    root, seq = drive
    run_video_prediction(tiny_resample_checkpoint, root / "drive.mp4", root / "poses.csv", root / "camera.json",
                         tmp_path / "out", spacing_s=1.0, overlay=False, progress=True)
    err = capsys.readouterr().err
    n = len(seq.frames)
    assert f"{n}/{n} [" in err and "100%" in err, err[-300:]  # a total, so a percentage and an ETA


def test_the_overlay_shows_the_camera_beside_the_bev_panel(drive, tiny_resample_checkpoint, tmp_path):
    root, _ = drive
    result = run_video_prediction(tiny_resample_checkpoint, root / "drive.mp4", root / "poses.csv",
                                  root / "camera.json", tmp_path / "out", spacing_s=1.0, progress=False)
    cap = cv2.VideoCapture(result["overlay"])
    ok, frame = cap.read()
    assert ok and frame.shape[0] == 360  # a 96-pixel camera image is shown at the smallest legible height
    camera_side = frame[:, : round(160 * 360 / 96)]
    panel = frame[:, round(160 * 360 / 96) + 4:]
    assert camera_side.std() > 10 and panel.shape[1] > 300
    assert np.median(panel) > 240 and (panel < 100).mean() > 0.002  # a white panel with axes, text and the camera mark
