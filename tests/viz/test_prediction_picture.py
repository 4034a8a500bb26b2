"""The picture of one prediction: lanes in both panels, only the decided ones, written as a PNG atomically."""

import os

import cv2
import numpy as np
import pytest

from lanegraph import atomic_files
from lanegraph.viz.prediction_picture import prediction_picture, write_picture


def test_prediction_picture_shows_lanes_in_both_panels():
    from lanegraph.viz.example_scene import example_lane_graph, nuscenes_like_camera

    cam = nuscenes_like_camera()
    graph = example_lane_graph(cam)
    graph.scores[:] = 0.9
    gray = np.full((cam.height, cam.width, 3), 128, np.uint8)
    pic = prediction_picture(gray, cam, graph)
    left = pic[:, : int(cam.width * pic.shape[0] / cam.height)]
    assert (np.abs(left.astype(int) - 128).sum(-1) > 60).mean() > 0.005  # coloured lanes drawn on the camera view
    empty = prediction_picture(gray, cam, graph.subgraph(np.zeros(len(graph), bool)))
    assert np.abs(empty[:, : left.shape[1]].astype(int) - 128).max() <= 2  # nothing drawn when nothing is predicted


def test_lanes_at_or_below_the_existence_threshold_are_not_drawn():
    from lanegraph.viz.example_scene import example_lane_graph, nuscenes_like_camera

    cam = nuscenes_like_camera(width=400, height=224)
    graph = example_lane_graph(cam)
    gray = np.full((cam.height, cam.width, 3), 128, np.uint8)
    graph.scores[:] = 0.3  # the metrics' threshold is "above 0.3"
    doubtful = prediction_picture(gray, cam, graph)
    nothing = prediction_picture(gray, cam, graph.subgraph(np.zeros(len(graph), bool)))
    np.testing.assert_array_equal(doubtful, nothing)
    graph.scores[:] = 0.31
    assert not np.array_equal(prediction_picture(gray, cam, graph), nothing)


def test_write_picture_round_trips_through_cv2_imread(tmp_path):
    rng = np.random.default_rng(0)
    picture = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    picture[0, 0] = (255, 0, 0)  # pure red in RGB
    path = tmp_path / "pictures" / "drive_000010.png"  # the folder does not exist yet
    write_picture(path, picture)
    back = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert back is not None and back.shape == picture.shape and back.dtype == np.uint8
    np.testing.assert_array_equal(cv2.cvtColor(back, cv2.COLOR_BGR2RGB), picture)  # PNG: lossless, RGB kept
    assert tuple(back[0, 0]) == (0, 0, 255)  # cv2 reads BGR: red is last
    assert os.listdir(path.parent) == ["drive_000010.png"]


def test_a_failed_write_leaves_no_file_and_keeps_an_old_one(tmp_path, monkeypatch):
    picture = np.zeros((8, 8, 3), np.uint8)

    def fail(*args):
        raise OSError("disk full")

    monkeypatch.setattr(atomic_files.os, "fsync", fail)
    with pytest.raises(OSError, match="disk full"):
        write_picture(tmp_path / "new.png", picture)
    assert os.listdir(tmp_path) == []  # neither the picture nor a temporary file
    monkeypatch.undo()
    write_picture(tmp_path / "old.png", picture)
    before = (tmp_path / "old.png").read_bytes()
    monkeypatch.setattr(atomic_files.os, "fsync", fail)
    with pytest.raises(OSError):
        write_picture(tmp_path / "old.png", np.full((8, 8, 3), 255, np.uint8))
    monkeypatch.undo()
    assert (tmp_path / "old.png").read_bytes() == before and os.listdir(tmp_path) == ["old.png"]


def test_a_picture_that_cannot_be_encoded_writes_nothing(tmp_path):
    with pytest.raises((OSError, cv2.error)):
        write_picture(tmp_path / "bad.png", np.zeros((8, 8, 5), np.uint8))  # not an RGB image
    assert os.listdir(tmp_path) == []
