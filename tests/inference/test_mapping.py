"""``lanegraph map``: a drive's fused map, its outputs, its refusals, and fusion of the true labels scoring near 1."""

import json

import pytest

from lanegraph.errors import InputError
from lanegraph.inference.mapping import OUTPUTS, clip_lanes, run_mapping, true_map


def test_fusing_the_true_labels_of_a_drive_gives_its_true_map():
    """The pipeline's geometry end to end: labels in each frame's BEV → world → fused → scored against the world's lanes."""
    from lanegraph.graph.seen_area import seen_area
    from lanegraph.data.synthetic_splits import benchmark_sequences
    from lanegraph.graph.lane_map import fuse_drive, union_of_frames
    from lanegraph.graph.world_frame import graph_pose, with_pose
    from lanegraph.metrics.drive_map import score_drive_map

    seq = benchmark_sequences("val", 1)[0]
    graphs = []
    for p in seq.labelled_positions():
        f = seq.frames[p]
        graphs.append(with_pose(seq.label(p), f.world_from_ego, seq.camera.ego_from_cam, f.timestamp_s))
    area = seen_area(seq.camera, [graph_pose(g) for g in graphs])
    truth = true_map(seq, area)
    fused = score_drive_map(clip_lanes(fuse_drive(graphs), area), truth)
    union = score_drive_map(clip_lanes(union_of_frames(graphs), area), truth)
    assert fused["GEO"]["1m"]["F"] > 0.9 and fused["GEO"]["2m"]["F"] > 0.95
    assert fused["TOPO"]["F"] > 0.8 and fused["APLS"]["APLS"] > 0.6
    assert union["GEO"]["1m"]["precision"] < 0.5  # every frame's copy of a lane
    assert fused["GEO"]["1m"]["F"] > union["GEO"]["1m"]["F"] and fused["APLS"]["APLS"] > union["APLS"]["APLS"]


def test_map_writes_its_outputs_and_refuses_to_mix_two_runs(tiny_checkpoint, tiny_dataset, tmp_path):
    from lanegraph.inference.predict import open_prediction_input

    out = tmp_path / "map"
    summary = run_mapping(tiny_checkpoint, tiny_dataset, out, split="val", every=3, progress=False)
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUTS)  # no staging folder, no lanes.jsonl left
    n_frames = len(open_prediction_input(tiny_dataset, "val")[0].frames)
    assert summary["frames"] == len(range(0, n_frames, 3))
    assert summary["truth"] == "sequence" and "GEO" in summary["scores"]  # synth wrote the drive's map.geojson
    collection = json.loads((out / "map.geojson").read_text())
    assert collection["properties"]["frame"] == "world" and len(collection["features"]) == summary["lanes"]
    assert json.loads((out / "map.json").read_text())["drive"] == summary["drive"]
    with pytest.raises(InputError, match="holds a map already"):
        run_mapping(tiny_checkpoint, tiny_dataset, out, split="val", progress=False)


def test_map_scores_against_a_given_true_map_read_before_anything_runs(tiny_checkpoint, tiny_dataset, tmp_path):
    first = run_mapping(tiny_checkpoint, tiny_dataset, tmp_path / "a", split="val", every=3, progress=False)
    truth = tiny_dataset / first["drive"] / "map.geojson"
    given = run_mapping(tiny_checkpoint, tiny_dataset, tmp_path / "b", split="val", every=3, progress=False,
                        truth_map=truth)
    assert given["truth"] == str(truth) and given["scores"] == first["scores"]  # the same map, given as a file
    bad = tmp_path / "bad.geojson"
    collection = json.loads(truth.read_text())
    collection["features"][0]["properties"]["successors"] = [10 ** 6]
    bad.write_text(json.dumps(collection))
    with pytest.raises(InputError, match=r"bad.geojson: features\[0\].properties.successors: no lane 1000000"):
        run_mapping(tiny_checkpoint, tiny_dataset, tmp_path / "c", split="val", progress=False, truth_map=bad)
    assert not (tmp_path / "c").exists()


def test_map_asks_which_drive_and_names_the_choices(tiny_checkpoint, tiny_dataset, tmp_path):
    with pytest.raises(InputError, match="holds 2 sequences.*--sequence"):
        run_mapping(tiny_checkpoint, tiny_dataset, tmp_path / "m", progress=False)
    with pytest.raises(InputError, match="no sequence 'nope'"):
        run_mapping(tiny_checkpoint, tiny_dataset, tmp_path / "m", sequence="nope", progress=False)
    with pytest.raises(InputError, match="--every"):
        run_mapping(tiny_checkpoint, tiny_dataset, tmp_path / "m", split="val", every=0, progress=False)
    assert not (tmp_path / "m").exists()


def test_map_of_a_video_with_poses(drive, tiny_resample_checkpoint, tmp_path):
    import subprocess
    import sys

    root, seq = drive
    res = subprocess.run([sys.executable, "-m", "lanegraph", "map", "--checkpoint", str(tiny_resample_checkpoint),
                          "--video", str(root / "drive.mp4"), "--poses", str(root / "poses.csv"), "--camera",
                          str(root / "camera.json"), "--out", str(tmp_path / "m"), "--every", "2", "--spacing", "1.0",
                          "--min-support", "1", "--json", "--quiet"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["drive"] == "drive" and summary["frames"] == len(range(0, len(seq.frames), 2))
    assert "scores" not in summary and (tmp_path / "m" / "map.osm").exists()
    # Poses that do not cover the video: one line, nothing written.
    short = root / "short_map.jsonl"
    short.write_text("\n".join(json.dumps({"timestamp_s": f.timestamp_s, "world_from_ego": f.world_from_ego.tolist()})
                               for f in seq.frames[:4]) + "\n")
    res = subprocess.run([sys.executable, "-m", "lanegraph", "map", "--checkpoint", str(tiny_resample_checkpoint),
                          "--video", str(root / "drive.mp4"), "--poses", str(short), "--camera", str(root / "camera.json"),
                          "--out", str(tmp_path / "m2"), "--quiet"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 2 and "no pose near t =" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "m2").exists() or not any((tmp_path / "m2").iterdir())


def test_a_drive_where_no_lane_is_found_gives_an_empty_map_and_says_so(tiny_checkpoint, tiny_dataset, tmp_path,
                                                                        monkeypatch, capsys):
    """No lane in any frame is an answer, not a crash: an empty map in every format, scored, with one line."""
    import numpy as np

    import lanegraph.inference.mapping as mapping
    from lanegraph.graph.lane_graph import LaneGraph
    from lanegraph.graph.map_files import read_map_geojson

    real = mapping.drive_graphs

    def no_lanes(*args, **kwargs):
        for g in real(*args, **kwargs):
            yield LaneGraph(np.zeros((0, 3, 2)), sample_id=g.sample_id, extras=g.extras)

    monkeypatch.setattr(mapping, "drive_graphs", no_lanes)
    out = tmp_path / "empty"
    summary = run_mapping(tiny_checkpoint, tiny_dataset, out, split="val", every=3)
    assert summary["lanes"] == 0 and summary["detections"] == 0 and summary["frames"] > 0
    assert summary["scores"]["GEO"]["1m"]["recall"] == 0.0 and summary["scores"]["APLS"]["APLS"] == 0.0
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUTS)
    assert read_map_geojson(out / "map.geojson") == []
    assert "no lane was found" in capsys.readouterr().err
