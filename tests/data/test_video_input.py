import json

import numpy as np
import pytest

from lanegraph.data.video_input import read_poses, video_frames
from lanegraph.errors import InputError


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
