import csv
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lanegraph.data.synthetic_splits import LazySyntheticSequence
from lanegraph.data.video_input import read_poses, video_frames
from lanegraph.errors import InputError
from lanegraph.graph.files import read_lane_graphs
from lanegraph.sim.world import SynthConfig


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """A 4 s synthetic drive as an MP4 at 6 fps, its poses (CSV with quaternions, 4x the frame rate) and camera.json."""
    root = tmp_path_factory.mktemp("video")
    seq = LazySyntheticSequence(33, SynthConfig(width=160, height=96, duration_s=4.0, rate_hz=6.0, keyframe_every=3))
    writer = cv2.VideoWriter(str(root / "drive.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 6.0, (160, 96))
    for pos in range(len(seq.frames)):
        writer.write(cv2.cvtColor(seq.image(pos), cv2.COLOR_RGB2BGR))
    writer.release()
    times = np.array([f.timestamp_s for f in seq.frames])
    fine = np.arange(0, times[-1] + 1e-9, 1 / 24)  # poses at 24 Hz, interpolated back to the frames
    from lanegraph.data.pose_track import PoseTrack

    track = PoseTrack(times, np.stack([f.world_from_ego for f in seq.frames]))
    with open(root / "poses.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["timestamp_s", "tx", "ty", "tz", "qw", "qx", "qy", "qz"])
        for t, m in zip(fine, track.at(fine)):
            x, y, z, qw = Rotation.from_matrix(m[:3, :3]).as_quat()
            w.writerow([t, *m[:3, 3], qw, x, y, z])
    (root / "camera.json").write_text(json.dumps(seq.camera.to_dict()))
    return root, seq


def test_poses_are_read_and_interpolated_to_the_frames(drive):
    root, seq = drive
    track = read_poses(root / "poses.csv")
    for pos in (0, 5, len(seq.frames) - 1):
        np.testing.assert_allclose(track.at(seq.frames[pos].timestamp_s), seq.frames[pos].world_from_ego, atol=1e-6)
    jsonl = root / "poses.jsonl"
    jsonl.write_text("\n".join(json.dumps({"timestamp_s": f.timestamp_s, "world_from_ego": f.world_from_ego.tolist()})
                               for f in seq.frames) + "\n")
    np.testing.assert_allclose(read_poses(jsonl).at(1.0), track.at(1.0), atol=1e-3)
    frames = list(video_frames(root / "drive.mp4"))
    assert len(frames) == len(seq.frames) and frames[6][0] == pytest.approx(1.0) and frames[0][1].shape == (96, 160, 3)


def test_bad_pose_files_name_the_line(tmp_path):
    bad = tmp_path / "p.csv"
    bad.write_text("time,x\n0,1\n")
    with pytest.raises(InputError, match="header must have timestamp_s"):
        read_poses(bad)
    bad.write_text("timestamp_s,tx,ty,tz,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n1,nan,0,0,1,0,0,0\n")
    with pytest.raises(InputError, match=r"p.csv:3: tx: expected a finite number"):
        read_poses(bad)
    bad = tmp_path / "p.jsonl"
    bad.write_text('{"timestamp_s": 0, "translation": [0, 0], "rotation": [1, 0, 0, 0]}\n')
    with pytest.raises(InputError, match="p.jsonl:1: translation needs 3 numbers"):
        read_poses(bad)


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


# ----------------------------------------------------------------- property-based
from hypothesis import given, settings
from hypothesis import strategies as st

_entry = st.floats(-2, 2) | st.sampled_from([0.0, 1.0, float("nan"), float("inf")]) | st.text(max_size=2) | st.none()
_line = st.fixed_dictionaries({}, optional={
    "timestamp_s": _entry,
    "world_from_ego": st.lists(st.lists(_entry, min_size=4, max_size=4), min_size=3, max_size=4),
    "translation": st.lists(_entry, max_size=4), "rotation": st.lists(_entry, max_size=5)})


@settings(max_examples=200, deadline=None)
@given(st.lists(_line | st.just("garbage{"), min_size=1, max_size=4))
def test_pose_reader_never_fails_other_than_with_a_clear_error(tmp_path_factory, lines):
    path = tmp_path_factory.mktemp("poses") / "poses.jsonl"
    path.write_text("\n".join(l if isinstance(l, str) else json.dumps(l) for l in lines) + "\n")
    try:
        track = read_poses(path)
    except InputError as e:
        assert str(e).startswith(str(path)) and "\n" not in str(e)
        return
    assert np.all(np.diff(track.timestamps_s) > 0)
