import json
import shutil

import cv2
import numpy as np
import pytest

from lanegraph.data.batch import collate_samples
from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
from lanegraph.data.sequence_format import DiskSequence, read_dataset_index
from lanegraph.errors import InputError
from lanegraph.graph.files import read_lane_graphs
from lanegraph.inference.predict import (
    PostMergeThresholds,
    open_prediction_input,
    predict_batch,
    predict_postmerge,
    run_prediction,
)
from lanegraph.models.checkpoint import load_model


def _sequence(root):
    index = read_dataset_index(root)
    return DiskSequence(root / index.splits["val"][0])


def test_postmerge_of_one_frame_is_the_thresholded_model_prediction(tiny_checkpoint, tiny_dataset):
    model, _, _ = load_model(tiny_checkpoint)
    model.eval()
    ds = LaneGraphDataset([_sequence(tiny_dataset)], FrameSampling(0, 0))
    s = collate_samples([ds[2]])
    single = predict_batch(model, s)[0]
    merged = predict_postmerge(model, s, PostMergeThresholds(prob=0.1))
    keep = single.scores >= 0.1
    np.testing.assert_allclose(merged.control_points, single.control_points[keep], atol=1e-5)
    assert merged.sample_id == single.sample_id


def test_postmerge_with_other_frames_keeps_the_reference_lanes_in_order(tiny_checkpoint, tiny_dataset):
    model, _, _ = load_model(tiny_checkpoint)
    model.eval()
    ds = LaneGraphDataset([_sequence(tiny_dataset)], FrameSampling(1, 1, spacing_s=1.0))
    sample = ds[3]
    s = collate_samples([sample])
    assert int(s.frame_mask.sum()) == 3
    merged = predict_postmerge(model, s, PostMergeThresholds(prob=0.0))
    single = predict_batch(model, collate_samples([sample.with_frames([sample.ref])]))[0]
    assert len(merged) == len(single)  # PostMerge extends the reference's lanes, it adds none
    # A merged lane keeps one of its ends from the reference lane.
    ends_kept = (np.abs(merged.control_points[:, 0] - single.control_points[:, 0]).max(-1) < 1e-4) | \
                (np.abs(merged.control_points[:, 2] - single.control_points[:, 2]).max(-1) < 1e-4)
    assert ends_kept.all()


def test_predict_on_an_image_folder_with_poses(tiny_checkpoint, tiny_dataset, tmp_path):
    seq = _sequence(tiny_dataset)
    folder = tmp_path / "drive"
    shutil.copytree(seq.folder / "images", folder / "images")
    shutil.copy(seq.folder / "camera.json", folder / "camera.json")
    with open(folder / "poses.jsonl", "w") as f:  # no index, no keyframe flags, no labels
        for frame, line in zip(seq.frames, (seq.folder / "frames.jsonl").read_text().splitlines()):
            obj = json.loads(line)
            f.write(json.dumps({"image": obj["image"], "timestamp_s": frame.timestamp_s,
                                "world_from_ego": frame.world_from_ego.tolist()}) + "\n")
    result = run_prediction(tiny_checkpoint, folder, tmp_path / "out", every=10, max_pictures=2, progress=False)
    graphs = read_lane_graphs(tmp_path / "out" / "predictions.jsonl")
    n = len(range(0, len(seq.frames), 10))
    assert result["samples"] == len(graphs) == n and "metrics" not in result
    assert [g.sample_id for g in graphs] == [f"drive/{i}" for i in range(0, len(seq.frames), 10)]
    pictures = sorted((tmp_path / "out" / "pictures").glob("*.png"))
    assert len(pictures) == 2
    img = cv2.imread(str(pictures[0]))
    assert img.shape[0] > 300 and img.shape[1] > img.shape[0]  # camera view beside the BEV plot


def test_predict_on_a_labelled_dataset_scores_it(tiny_checkpoint, tiny_dataset, tmp_path):
    result = run_prediction(tiny_checkpoint, tiny_dataset, tmp_path / "out", split="val", max_pictures=1, progress=False)
    assert result["samples"] == 7 and 0 <= result["metrics"]["M-F"] <= 1
    assert result["frames"] == {"past": 1, "future": 1, "spacing_s": 1.0}  # the checkpoint's evaluation setting


def test_bad_inputs_get_one_clear_error(tiny_checkpoint, tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="expected dataset.json"):
        open_prediction_input(tmp_path / "empty")
    with pytest.raises(InputError, match="input not found"):
        open_prediction_input(tmp_path / "nope")
    with pytest.raises(InputError, match="--method"):
        run_prediction(tiny_checkpoint, tmp_path / "empty", tmp_path / "out", method="magic")


def test_a_gap_in_the_recording_runs_on_the_frames_it_has_and_says_so(tiny_checkpoint, tiny_dataset, tmp_path, capsys):
    seq = _sequence(tiny_dataset)
    folder = tmp_path / "drive"
    shutil.copytree(seq.folder / "images", folder / "images")
    shutil.copy(seq.folder / "camera.json", folder / "camera.json")
    gap = [p for p, f in enumerate(seq.frames) if abs(f.timestamp_s - 1.0) < 1e-6]  # the frame at t = 1 s
    with open(folder / "poses.jsonl", "w") as f:
        for pos, (frame, line) in enumerate(zip(seq.frames, (seq.folder / "frames.jsonl").read_text().splitlines())):
            if pos not in gap:
                f.write(json.dumps({"image": json.loads(line)["image"], "timestamp_s": frame.timestamp_s,
                                    "world_from_ego": frame.world_from_ego.tolist()}) + "\n")
    from lanegraph.cli import main

    # Every frame (12 Hz, 0..3 s, t = 1 s removed: 36) with 1 past and 1 future frame 1 s apart: the 12 before
    # t = 1 s have no past, the 12 after t = 2 s no future, and t = 2 s has its past in the gap: 25 run short.
    assert main(["predict", "--checkpoint", str(tiny_checkpoint), "--input", str(folder), "--out", str(tmp_path / "out"),
                 "--past", "1", "--future", "1", "--spacing", "1.0", "--max-pictures", "1", "--json", "--quiet"]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert result["samples"] == 36 and result["samples_with_missing_frames"] == 25
    assert "in a gap" in captured.err and "25 of 36 ran on fewer frames than asked" in captured.err
    assert len(read_lane_graphs(tmp_path / "out" / "predictions.jsonl")) == 36


def test_the_prediction_loop_gives_each_sample_what_predicting_it_alone_gives(tiny_checkpoint, tiny_dataset):
    """predict_dataset shares a frame between the consecutive samples that use it (PostMerge) — the graphs
    must be those of predicting every sample on its own, by either method."""
    from lanegraph.inference.predict import predict_dataset

    model, _, _ = load_model(tiny_checkpoint)
    ds = LaneGraphDataset([_sequence(tiny_dataset)], FrameSampling(1, 1, spacing_s=1.0))
    thresholds = PostMergeThresholds(prob=0.1)
    for method in ("model", "postmerge"):
        preds = list(predict_dataset(model, ds, method, thresholds))
        assert [p.sample.sample_id for p in preds] == [ds[i].sample_id for i in range(len(ds))]
        for i, p in enumerate(preds):
            batch = collate_samples([ds[i]])
            alone = predict_batch(model, batch)[0] if method == "model" else predict_postmerge(model, batch, thresholds)
            assert p.graph.sample_id == alone.sample_id
            np.testing.assert_allclose(p.graph.control_points, alone.control_points, atol=1e-5)
            np.testing.assert_allclose(p.graph.scores, alone.scores, atol=1e-6)
            assert (p.frames is None) == (method == "model")
    with pytest.raises(InputError, match="--method"):
        next(predict_dataset(model, ds, "average"))


def test_a_split_without_frames_is_refused_naming_what_the_dataset_holds(tiny_checkpoint, tiny_dataset, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(tiny_dataset, data)
    index = json.loads((data / "dataset.json").read_text())
    index["splits"]["val"] = []
    (data / "dataset.json").write_text(json.dumps(index))
    with pytest.raises(InputError) as e:
        run_prediction(tiny_checkpoint, data, tmp_path / "out", split="val", progress=False)
    assert str(e.value) == (f"{data}: split 'val' has no frame to predict: it has no sequence; the dataset holds "
                            "train: 1 sequence(s), val: 0 sequence(s)")
    assert not (tmp_path / "out").exists()  # refused before anything was written


def test_predictions_are_moved_into_place_last(tiny_checkpoint, tiny_dataset, tmp_path, monkeypatch):
    """predictions.jsonl marks a complete run: it arrives after the pictures, from the staging folder."""
    import os

    from lanegraph import atomic_files

    moved = []
    real = os.replace
    monkeypatch.setattr(atomic_files.os, "replace", lambda a, b: (moved.append((str(a), str(b))), real(a, b)))
    run_prediction(tiny_checkpoint, tiny_dataset, tmp_path / "out", split="val", max_pictures=2, progress=False)
    into_out = [(a, b) for a, b in moved if ".predict.partial" in a and ".predict.partial" not in b]
    assert [os.path.basename(b) for _, b in into_out][-1] == "predictions.jsonl"
    assert len(into_out) == 3 and all("/pictures/" in b for _, b in into_out[:-1])
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["pictures", "predictions.jsonl"]


def test_predict_writes_the_decided_graph_with_its_pose_unless_all_queries(tiny_checkpoint, tiny_dataset, tmp_path):
    from lanegraph.geometry.cam_ground import ego_from_cam_ground
    from lanegraph.graph.world_frame import graph_pose

    run_prediction(tiny_checkpoint, tiny_dataset, tmp_path / "all", split="val", max_pictures=0, progress=False,
                   all_queries=True)
    result = run_prediction(tiny_checkpoint, tiny_dataset, tmp_path / "dec", split="val", max_pictures=0, progress=False)
    assert result["graphs"] == "decided"
    full, decided = (read_lane_graphs(tmp_path / d / "predictions.jsonl") for d in ("all", "dec"))
    _, config, _ = load_model(tiny_checkpoint)
    seq = _sequence(tiny_dataset)
    by_index = {f.index: f for f in seq.frames}
    for f, d in zip(full, decided):
        assert len(f) == config.model.n_queries and f.sample_id == d.sample_id
        keep = f.scores > 0.3
        np.testing.assert_array_equal(d.control_points, f.control_points[keep])
        assert np.all(d.edge_scores > 0.4) and not np.any(d.edges[:, 0] == d.edges[:, 1])
        strong = int(np.sum((f.edge_scores > 0.4) & keep[f.edges[:, 0]] & keep[f.edges[:, 1]]
                            & (f.edges[:, 0] != f.edges[:, 1])))
        assert len(d.edges) == strong
        # The reference frame's pose travels with the graph: the sequence's own, and its BEV frame's.
        frame = by_index[int(d.sample_id.split("/")[1])]
        np.testing.assert_allclose(d.extras["world_from_ego"], frame.world_from_ego)
        assert d.extras["timestamp_s"] == pytest.approx(frame.timestamp_s)
        np.testing.assert_allclose(graph_pose(d), frame.world_from_ego @ ego_from_cam_ground(seq.camera.ego_from_cam),
                                   atol=1e-9)


def test_predict_geojson_puts_the_lanes_in_the_world(tiny_checkpoint, tiny_dataset, tmp_path):
    from lanegraph.graph.world_frame import graph_pose, lane_points_in_world

    run_prediction(tiny_checkpoint, tiny_dataset, tmp_path / "bev", split="val", max_pictures=0, progress=False,
                   all_queries=True)
    result = run_prediction(tiny_checkpoint, tiny_dataset, tmp_path / "geo", split="val", max_pictures=0,
                            progress=False, all_queries=True, output_format="geojson")
    assert result["predictions"].endswith("predictions.geojson")
    assert sorted(p.name for p in (tmp_path / "geo").iterdir()) == ["predictions.geojson"]
    collection = json.loads((tmp_path / "geo" / "predictions.geojson").read_text())
    graphs = read_lane_graphs(tmp_path / "bev" / "predictions.jsonl")
    assert collection["properties"]["frame"] == "world"
    assert len(collection["features"]) == sum(len(g) for g in graphs)
    features = {f["id"]: f for f in collection["features"]}
    g = graphs[0]
    world = lane_points_in_world(g, graph_pose(g))
    for i in range(len(g)):
        f = features[f"{g.sample_id}#{i}"]
        np.testing.assert_allclose(f["geometry"]["coordinates"], world[i], atol=1e-3)
        assert f["properties"]["score"] == pytest.approx(g.scores[i])
    i, j = g.edges[0]
    assert f"{g.sample_id}#{j}" in [s["id"] for s in features[f"{g.sample_id}#{i}"]["properties"]["successors"]]


def test_predict_refuses_an_unknown_format(tiny_checkpoint, tiny_dataset, tmp_path):
    with pytest.raises(InputError, match="--format"):
        run_prediction(tiny_checkpoint, tiny_dataset, tmp_path / "out", split="val", output_format="kml")
    assert not (tmp_path / "out").exists()


def test_postmerge_of_a_one_frame_checkpoint_merges_the_papers_three_frame_window(tiny_dataset, tmp_path):
    """PostMerge on a one-frame window would merge nothing: without --past/--future it takes 1 + 1 frames."""
    from conftest import TINY_MODEL

    from lanegraph.config import load_config
    from lanegraph.inference.evaluate import evaluate_checkpoint
    from lanegraph.inference.predict import POSTMERGE_WINDOW, frame_window
    from lanegraph.training.trainer import Trainer

    assert frame_window(0, 0, None, None, "postmerge") == POSTMERGE_WINDOW == (1, 1)
    assert frame_window(0, 0, None, None, "model") == (0, 0)  # the model keeps its own window
    assert frame_window(0, 0, 0, None, "postmerge") == (0, 0)  # asked for: kept
    assert frame_window(2, 1, None, None, "postmerge") == (2, 1)  # a multi-frame checkpoint's window: kept
    cfg = load_config(None, [f"data.train={tiny_dataset}", f"data.val={tiny_dataset}", "data.val_limit=1", *TINY_MODEL,
                             "data.past=0", "data.future=0", "optim.steps=1", "val_every=100", "data.eval_spacing_s=1.0"])
    Trainer(cfg, tmp_path / "one").run(progress=False)
    merged = evaluate_checkpoint(tmp_path / "one" / "last.json", str(tiny_dataset), method="postmerge", progress=False)
    alone = evaluate_checkpoint(tmp_path / "one" / "last.json", str(tiny_dataset), progress=False)
    assert (merged["frames"]["past"], merged["frames"]["future"]) == (1, 1)
    assert (alone["frames"]["past"], alone["frames"]["future"]) == (0, 0)
