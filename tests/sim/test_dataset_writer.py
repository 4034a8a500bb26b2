"""`lanegraph synth` end to end: the §4.2 dataset it writes is valid and its labels are consistent."""

import dataclasses
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from lanegraph.data.sequence_format import DiskSequence, open_split, read_dataset_index
from lanegraph.errors import InputError
from lanegraph.geometry.bev_grid import TARGET_GRID
from lanegraph.sim.dataset_writer import generate_dataset, split_names
from lanegraph.sim.world import SynthConfig


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "D"
    res = subprocess.run([sys.executable, "-m", "lanegraph", "synth", "--out", str(out), "--scenes", "4", "--seed", "0",
                          "--quiet"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    return out


def test_synth_writes_a_valid_dataset(dataset):
    index = read_dataset_index(dataset)
    assert index.grid == TARGET_GRID
    names = index.splits["train"] + index.splits["val"]
    assert sorted(names) == [f"synth{s:06d}" for s in range(4)]
    for name in names:
        seq = DiskSequence(dataset / name)
        assert len(seq.frames) == 241
        assert sum(f.keyframe for f in seq.frames) == 41 == len(seq.labelled_positions())
        times = np.array([f.timestamp_s for f in seq.frames])
        np.testing.assert_allclose(np.diff(times), 1 / 12, atol=1e-9)
        img = seq.image(0)
        assert img.shape == (448, 800, 3) and img.dtype == np.uint8
    assert len(open_split(dataset, "val")) == 1


def test_every_label_lies_in_the_target_area_and_edges_join_ends_to_starts(dataset):
    grid = TARGET_GRID
    n_lanes = n_edges = 0
    for name in sorted(p.name for p in dataset.iterdir() if p.is_dir()):
        seq = DiskSequence(dataset / name)
        for pos in seq.labelled_positions():
            graph = seq.label(pos)
            assert graph.sample_id == f"{name}/{seq.frames[pos].index:06d}"
            for poly in graph.polylines:
                assert grid.contains(poly).all() if len(poly) else True  # the clipped centerline itself
            pts = graph.sample_points(100)
            (x0, x1), (z0, z1) = grid.x_range_m, grid.z_range_m
            # The fitted curves hug their clipped polylines, so they stay inside (a few cm of fit error).
            assert (pts[..., 0] >= x0 - 0.1).all() and (pts[..., 0] <= x1 + 0.1).all()
            assert (pts[..., 1] >= z0 - 0.1).all() and (pts[..., 1] <= z1 + 0.1).all()
            for i, j in graph.edges:
                gap = np.linalg.norm(graph.control_points[i, -1] - graph.control_points[j, 0])
                assert gap < 0.5, (graph.sample_id, i, j, gap)
            n_lanes += len(graph)
            n_edges += len(graph.edges)
    assert n_lanes > 100 and n_edges > 0


def test_rerun_resumes_without_redoing_finished_sequences(dataset, capsys):
    before = {p.name: p.stat().st_mtime_ns for p in (dataset / "synth000000" / "images").iterdir()}
    generate_dataset(dataset, 4, seed=0, progress=False)
    assert "4 of 4 sequences already written" in capsys.readouterr().err
    after = {p.name: p.stat().st_mtime_ns for p in (dataset / "synth000000" / "images").iterdir()}
    assert before == after


def test_synth_killed_midway_and_rerun_finishes_without_redoing_finished_sequences(tmp_path):
    import signal
    import time

    out = tmp_path / "D"
    argv = [sys.executable, "-m", "lanegraph", "synth", "--out", str(out), "--scenes", "3", "--duration", "8",
            "--width", "160", "--height", "96", "--quiet"]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while not (out / "synth000000").exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)  # while the second sequence is being written
    proc.wait()
    assert (out / "synth000000").exists() and not (out / "dataset.json").exists()
    done = sorted(p.name for p in out.iterdir() if p.name.startswith("synth"))
    before = {p: p.stat().st_mtime_ns for name in done for p in (out / name).rglob("*") if p.is_file()}
    res = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert f"{len(done)} of 3 sequences already written" in res.stderr
    assert {p: p.stat().st_mtime_ns for name in done for p in (out / name).rglob("*") if p.is_file()} == before
    assert sum(len(open_split(out, s)) for s in read_dataset_index(out).splits) == 3
    assert not [p for p in out.iterdir() if p.name.endswith(".partial")]


def test_split_names():
    assert split_names(list("abcd"), 0.25) == {"train": list("abc"), "val": ["d"]}
    assert split_names(list("ab"), 0.25) == {"train": ["a"], "val": ["b"]}
    assert split_names(list("abc"), 0.9) == {"train": ["a"], "val": ["b", "c"]}  # train keeps one
    assert split_names(["a"], 0.0) == {"train": ["a"], "val": []}  # 0 asks for train only


@pytest.mark.parametrize("names, fraction, message", [
    (["a"], 0.25, r"^--val-fraction 0\.25: 1 scene\(s\) cannot fill both a train and a val split"),
    (list("abc"), 1.0, r"^--val-fraction: expected a number in \[0, 1\) \(0: no val split\), got 1\.0$"),
    (list("abc"), -0.1, r"^--val-fraction: expected a number in \[0, 1\)"),
    (list("abc"), float("nan"), r"^--val-fraction: expected a number in \[0, 1\)"),
])
def test_a_val_fraction_that_leaves_a_split_empty_is_refused(names, fraction, message):
    with pytest.raises(InputError, match=message):
        split_names(names, fraction)


def test_an_empty_split_is_refused_before_anything_is_written(tmp_path):
    with pytest.raises(InputError, match="cannot fill both a train and a val split"):
        generate_dataset(tmp_path / "D", 1, config=SynthConfig(width=160, height=96, duration_s=1.0), progress=False)
    assert not (tmp_path / "D").exists()


def test_short_custom_sequences_and_a_resume_with_other_settings(tmp_path):
    config = SynthConfig(width=320, height=180, duration_s=1.0)
    generate_dataset(tmp_path, 1, seed=3, config=config, val_fraction=0.0, progress=False)
    seq = DiskSequence(tmp_path / "synth000003")
    assert seq.camera.width == 320 and len(seq.frames) == 13
    assert json.loads((tmp_path / "dataset.json").read_text())["format"] == "lanegraph-sequences/1"
    assert json.loads((tmp_path / "generator.json").read_text())["width"] == 320
    before = sorted(p.name for p in tmp_path.iterdir())
    # Resuming with other settings would mix sequences of two kinds in one dataset: refused, naming the setting.
    for other, message in [(dataclasses.replace(config, width=160), r"--width was 320, now 160"),
                           (dataclasses.replace(config, duration_s=2.0), r"--duration was 1\.0, now 2\.0"),
                           (dataclasses.replace(config, rate_hz=10.0), r"rate_hz was 12\.0, now 10\.0")]:
        with pytest.raises(InputError, match=rf"^{re.escape(str(tmp_path))}: written with other settings: {message} "):
            generate_dataset(tmp_path, 2, seed=3, config=other, val_fraction=0.5, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written
    # A folder of a release before generator.json: dataset.json's generator record decides.
    (tmp_path / "generator.json").unlink()
    with pytest.raises(InputError, match=r"written with other settings: --height was 180, now 96"):
        generate_dataset(tmp_path, 1, seed=3, config=dataclasses.replace(config, height=96), val_fraction=0.0,
                         progress=False)
    index = json.loads((tmp_path / "dataset.json").read_text())
    del index["generator"]  # e.g. a prepared nuScenes dataset
    (tmp_path / "dataset.json").write_text(json.dumps(index))
    with pytest.raises(InputError, match=r"dataset\.json: this folder holds a dataset synth did not write"):
        generate_dataset(tmp_path, 1, seed=3, config=config, val_fraction=0.0, progress=False)
