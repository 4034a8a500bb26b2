"""The error contract of every command: bad input → exit status 2, one line naming the file and the
field, no traceback, nothing half-written in the output folder.

Each case starts from valid inputs (a drive as an image folder and as an MP4 with its poses, lane-graph
files, a config, checkpoints), breaks one thing and runs the command in-process through ``main``.

The case lists, each run by one parametrized test: ``CASES`` (broken input files), ``_checkpoint_cases()``
(broken checkpoints), ``NUMBER_CASES`` (numeric options out of range, refused as they are parsed) and
``OUTPUT_CASES`` (output places that cannot be written: a file in the way, a path under a file, a place
no one may write, a read-only folder, a full disk). The tests at the end cover what ``predict`` leaves
in its folder: an earlier run's outputs and a run killed half-way.
"""

from __future__ import annotations

import csv
import errno
import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import TINY_MODEL

from lanegraph.cli import main
from lanegraph.data.sequence_format import DiskSequence, read_dataset_index
from lanegraph.graph.files import write_lane_graphs
from lanegraph.graph.lane_graph import LaneGraph


@pytest.fixture(scope="module")
def inputs(tiny_dataset, tmp_path_factory):
    """Valid inputs of every kind, copied fresh into each case's folder by :func:`_case`."""
    root = tmp_path_factory.mktemp("valid")
    seq = DiskSequence(tiny_dataset / read_dataset_index(tiny_dataset).splits["val"][0])
    drive = root / "drive"
    shutil.copytree(seq.folder / "images", drive / "images")
    shutil.copy(seq.folder / "camera.json", drive / "camera.json")
    lines = (seq.folder / "frames.jsonl").read_text().splitlines()
    with open(drive / "poses.jsonl", "w") as f:
        for frame, line in zip(seq.frames, lines):
            f.write(json.dumps({"image": json.loads(line)["image"], "timestamp_s": frame.timestamp_s,
                                "world_from_ego": frame.world_from_ego.tolist()}) + "\n")
    video = root / "video"
    video.mkdir()
    fps = 1.0 / (seq.frames[1].timestamp_s - seq.frames[0].timestamp_s)
    writer = cv2.VideoWriter(str(video / "drive.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), fps,
                             (seq.camera.width, seq.camera.height))
    for pos in range(len(seq.frames)):
        writer.write(cv2.cvtColor(seq.image(pos), cv2.COLOR_RGB2BGR))
    writer.release()
    with open(video / "poses.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["timestamp_s"] + [f"m{i}{j}" for i in range(4) for j in range(4)])
        for k, frame in enumerate(seq.frames):
            w.writerow([k / fps, *frame.world_from_ego.flatten().tolist()])
    shutil.copy(seq.folder / "camera.json", video / "camera.json")
    graphs = root / "graphs"
    graphs.mkdir()
    cp = np.array([[[0.0, 5.0], [0.0, 15.0], [0.0, 25.0]], [[3.5, 5.0], [3.5, 15.0], [3.5, 25.0]]])
    truth = [LaneGraph(cp, edges=np.zeros((0, 2), int), sample_id=f"s/{k}") for k in range(3)]
    write_lane_graphs(graphs / "gt.jsonl", truth)
    write_lane_graphs(graphs / "pred.jsonl", truth)
    (root / "config.yaml").write_text(f"data:\n  train: {tiny_dataset}\n  val: {tiny_dataset}\noptim:\n  steps: 1\n")
    (root / "dataset").symlink_to(tiny_dataset, target_is_directory=True)
    return root


@pytest.fixture(scope="module")
def checkpoints(tiny_checkpoint, tiny_resample_checkpoint, tmp_path_factory):
    root = tmp_path_factory.mktemp("ckpt")
    for name, src in (("warp", tiny_checkpoint), ("resample", tiny_resample_checkpoint)):
        meta = json.loads(src.read_text())
        shutil.copy(src.parent / meta["weights"], root / f"{name}.safetensors")
        meta["weights"] = f"{name}.safetensors"
        (root / f"{name}.json").write_text(json.dumps(meta))
    return root


def _edit_json_lines(path: Path, line: int, change) -> None:
    lines = path.read_text().splitlines()
    obj = json.loads(lines[line])
    change(obj)
    lines[line] = json.dumps(obj)  # NaN and Infinity are written as the bare words json allows
    path.write_text("\n".join(lines) + "\n")


def _edit_json(path: Path, change) -> None:
    obj = json.loads(path.read_text())
    change(obj)
    path.write_text(json.dumps(obj))


def _edit_csv_row(path: Path, row: int, column: str, value: str) -> None:
    rows = list(csv.DictReader(path.open()))
    rows[row][column] = value
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _scale(obj):
    obj["world_from_ego"] = (1.5 * np.array(obj["world_from_ego"])).tolist()


def _set(key, value):
    def change(obj):
        obj[key] = value
    return change


def _pose_entry(i, j, value):
    def change(obj):
        m = np.array(obj["world_from_ego"], dtype=float)
        m[i, j] = value
        obj["world_from_ego"] = m.tolist()
    return change


def _truncate(path: Path) -> None:
    text = path.read_bytes()
    path.write_bytes(text[: len(text) // 2])


def _image(root: Path, k: int = 2) -> Path:
    return sorted((root / "drive" / "images").iterdir())[k]


def _own_dataset(root: Path) -> Path:
    """The case's own copy of the dataset (the valid inputs hold a link to the shared one)."""
    link = root / "dataset"
    if link.is_symlink():
        target = link.resolve()
        link.unlink()
        shutil.copytree(target, link)
    return link


def _val(root: Path) -> str:
    return read_dataset_index(root / "dataset").splits["val"][0]


def _empty_split(root: Path, split: str) -> None:
    _edit_json(_own_dataset(root) / "dataset.json", lambda obj: obj["splits"].__setitem__(split, []))


SYNTH = ["synth", "--out", "{out}", "--scenes", "1", "--duration", "1", "--width", "160", "--height", "96", "--quiet",
         "--map"]
PREDICT = ["predict", "--checkpoint", "{ck}/warp.json", "--input", "{in}/drive", "--out", "{out}", "--quiet"]
VIDEO = ["predict", "--checkpoint", "{ck}/resample.json", "--video", "{in}/video/drive.mp4", "--poses",
         "{in}/video/poses.csv", "--camera", "{in}/video/camera.json", "--out", "{out}", "--spacing", "1.0", "--quiet"]
EVAL = ["eval", "--checkpoint", "{ck}/warp.json", "--data", "{in}/dataset", "--spacing", "1.0", "--predictions",
        "{out}/pred.jsonl", "--quiet"]
SCORE = ["score", "--gt", "{in}/graphs/gt.jsonl", "--pred", "{in}/graphs/pred.jsonl"]
TRAIN = ["train", "--config", "{in}/config.yaml", "--out", "{out}", "--quiet"]

# (case id, command, how to break the valid inputs, what the one line must name)
CASES = [
    ("predict-missing-camera", PREDICT, lambda r: (r / "drive/camera.json").unlink(), ["camera.json"]),
    ("predict-truncated-camera", PREDICT, lambda r: _truncate(r / "drive/camera.json"), ["camera.json"]),
    ("predict-singular-K", PREDICT, lambda r: _edit_json(r / "drive/camera.json", _set("K", [[0, 0, 0], [0, 100, 50], [0, 0, 1]])),
     ["camera.json", "K"]),
    ("predict-nan-K", PREDICT, lambda r: _edit_json(r / "drive/camera.json", _set("K", [[float("nan"), 0, 80], [0, 100, 50], [0, 0, 1]])),
     ["camera.json", "K"]),
    ("predict-non-rigid-pose", PREDICT, lambda r: _edit_json_lines(r / "drive/poses.jsonl", 3, _scale),
     ["poses.jsonl:4", "world_from_ego"]),
    ("predict-inf-pose", PREDICT, lambda r: _edit_json_lines(r / "drive/poses.jsonl", 3, _pose_entry(0, 3, float("inf"))),
     ["poses.jsonl:4", "world_from_ego"]),
    ("predict-timestamps-go-back", PREDICT, lambda r: _edit_json_lines(r / "drive/poses.jsonl", 3, _set("timestamp_s", 0.0)),
     ["poses.jsonl:4", "timestamp_s"]),
    ("predict-truncated-poses", PREDICT, lambda r: _truncate(r / "drive/poses.jsonl"), ["poses.jsonl:"]),
    ("predict-wrong-image-size", PREDICT,
     lambda r: cv2.imwrite(str(_image(r)), cv2.resize(cv2.imread(str(_image(r))), (64, 48))), ["images/", "64x48"]),
    ("predict-corrupt-image", PREDICT, lambda r: _image(r).write_bytes(b"\x89PNG\r\n\x1a\n garbage"), ["images/"]),
    ("video-does-not-decode", VIDEO, lambda r: (r / "video/drive.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42 not a video"),
     ["drive.mp4"]),
    ("video-missing", VIDEO, lambda r: (r / "video/drive.mp4").unlink(), ["drive.mp4"]),
    ("video-timestamps-go-back", VIDEO, lambda r: _edit_csv_row(r / "video/poses.csv", 3, "timestamp_s", "0.0"),
     ["poses.csv:5", "timestamp_s"]),
    ("video-nan-pose", VIDEO, lambda r: _edit_csv_row(r / "video/poses.csv", 3, "m03", "nan"), ["poses.csv:5", "m03"]),
    ("video-non-rigid-pose", VIDEO, lambda r: _edit_csv_row(r / "video/poses.csv", 3, "m00", "2.0"), ["poses.csv:5", "m00..m33", "rigid"]),
    ("video-singular-K", VIDEO, lambda r: _edit_json(r / "video/camera.json", _set("K", [[1, 0, 0], [1, 0, 0], [0, 0, 1]])),
     ["camera.json", "K"]),
    ("video-wrong-frame-size", VIDEO, lambda r: _edit_json(r / "video/camera.json", _set("width", 320)), ["drive.mp4", "320"]),
    ("score-truncated-gt", SCORE, lambda r: _truncate(r / "graphs/gt.jsonl"), ["gt.jsonl:"]),
    ("score-nan-pred", SCORE, lambda r: _edit_json_lines(r / "graphs/pred.jsonl", 1, lambda o: o["lanes"][0]["control_points"][1].__setitem__(0, float("nan"))),
     ["pred.jsonl:2", "control_points"]),
    ("score-missing-pred", SCORE, lambda r: (r / "graphs/pred.jsonl").unlink(), ["pred.jsonl"]),
    ("train-unknown-key", TRAIN, lambda r: (r / "config.yaml").write_text((r / "config.yaml").read_text() + "optim_typo: 1\n"),
     ["config.yaml", "optim_typo"]),
    ("train-malformed-yaml", TRAIN, lambda r: (r / "config.yaml").write_text("data: [unclosed\n"), ["config.yaml"]),
    ("train-missing-config", TRAIN, lambda r: (r / "config.yaml").unlink(), ["config.yaml"]),
    ("score-pred-not-in-gt", SCORE, lambda r: _edit_json_lines(r / "graphs/pred.jsonl", 2, _set("sample_id", "other/9")),
     ["pred.jsonl", "other/9"]),
    ("eval-non-rigid-pose-in-dataset", EVAL, lambda r: _edit_json_lines(_own_dataset(r) / _val(r) / "frames.jsonl", 3, _scale),
     ["frames.jsonl:4", "world_from_ego"]),
    ("eval-non-monotonic-dataset", EVAL,
     lambda r: _edit_json_lines(_own_dataset(r) / _val(r) / "frames.jsonl", 3, _set("timestamp_s", 0.0)),
     ["frames.jsonl:4", "timestamp_s"]),
    ("synth-one-frame-clip", ["synth", "--out", "{out}", "--scenes", "1", "--val-fraction", "0", "--duration", "0.01",
                              "--width", "160", "--height", "96", "--quiet"], lambda r: None, ["duration", "1 frame"]),
    ("demo-one-frame-clip", ["demo", "--checkpoint", "{ck}/warp.json", "--out", "{out}", "--duration", "0.01", "--quiet"],
     lambda r: None, ["duration", "1 frame"]),
    ("synth-missing-map", SYNTH + ["{in}/town.json"], lambda r: None, ["town.json"]),
    ("synth-malformed-map", SYNTH + ["{in}/town.json"], lambda r: (r / "town.json").write_text('{"lane_segments": {'),
     ["town.json"]),
    ("synth-truncated-osm", SYNTH + ["{in}/town.osm"], lambda r: (r / "town.osm").write_text("<osm><node id='1' lat="),
     ["town.osm"]),
    ("prepare-av2-missing-root", ["prepare", "av2", "--root", "{in}/no-av2", "--out", "{out}", "--quiet"], lambda r: None,
     ["no-av2"]),
    ("prepare-nuscenes-missing-root", ["prepare", "nuscenes", "--root", "{in}/no-nuscenes", "--out", "{out}", "--quiet"],
     lambda r: None, ["no-nuscenes"]),
    # Data that yields no sample: refused, naming the split and what the dataset holds (not M-F 0.0, exit 0).
    ("eval-empty-val-split", EVAL, lambda r: _empty_split(r, "val"),
     ["dataset", "split 'val'", "no labelled frame", "train: 1 sequence(s), val: 0 sequence(s)"]),
    ("eval-val-split-without-labels", EVAL, lambda r: (_own_dataset(r) / _val(r) / "labels.jsonl").write_text(""),
     ["split 'val'", "no labelled frame to evaluate in its 1 sequence(s)"]),
    ("predict-empty-split", PREDICT[:4] + ["{in}/dataset", "--split", "val"] + PREDICT[5:], lambda r: _empty_split(r, "val"),
     ["split 'val'", "no frame to predict", "train: 1 sequence(s)"]),
    ("bench-postmerge-empty-val-split", ["bench", "postmerge", "--checkpoint", "{ck}/warp.json", "--data", "{in}/dataset",
                                         "--markdown", "{out}/pm.md", "--json"], lambda r: _empty_split(r, "val"),
     ["split 'val'", "no labelled frame to tune PostMerge on", "train: 1 sequence(s)"]),
    ("eval-predictions-not-jsonl", EVAL[:-2] + ["{out}/pred.json", "--quiet"], lambda r: None, ["--predictions", "pred.json", ".jsonl"]),
]


def _checkpoint_cases():
    def truncate_weights(ck: Path):
        _truncate(ck / json.loads((ck / "warp.json").read_text())["weights"])

    def flip_byte(ck: Path):
        w = ck / json.loads((ck / "warp.json").read_text())["weights"]
        data = bytearray(w.read_bytes())
        data[-100] ^= 0xFF
        w.write_bytes(bytes(data))

    def pickle_as_weights(ck: Path):
        import hashlib
        import pickle

        class Payload:  # what a hostile "checkpoint" carries: code that runs when unpickled
            def __reduce__(self):
                return (exec, (f"open({str(ck / 'pickled-code-ran')!r}, 'w').write('ran')",))

        evil = pickle.dumps(Payload())
        (ck / "warp.safetensors").write_bytes(evil)
        _edit_json(ck / "warp.json", _set("sha256", hashlib.sha256(evil).hexdigest()))

    commands = {"eval": EVAL, "predict": PREDICT, "export": ["export", "--checkpoint", "{ck}/warp.json", "--out", "{out}/m.onnx"],
                "demo": ["demo", "--checkpoint", "{ck}/warp.json", "--out", "{out}", "--duration", "1", "--quiet"],
                "bench-model": ["bench", "model", "--checkpoint", "{ck}/warp.json"]}
    breaks = {"truncated-json": (lambda ck: _truncate(ck / "warp.json"), ["warp.json"]),
              "truncated-weights": (truncate_weights, ["warp.safetensors", "checksum"]),
              "tampered-weights": (flip_byte, ["warp.safetensors", "checksum"]),
              "pickle-as-weights": (pickle_as_weights, ["warp.safetensors", "unreadable safetensors"])}
    return [(f"{c}-{b}", cmd, fn, names) for c, cmd in commands.items() for b, (fn, names) in breaks.items()]


def _run_case(tmp_path, inputs, checkpoints, command, breaker, names, capsys, on_checkpoints=False):
    work, ck = tmp_path / "in", tmp_path / "ck"
    shutil.copytree(inputs, work, symlinks=True)
    shutil.copytree(checkpoints, ck)
    breaker(ck if on_checkpoints else work)
    out = tmp_path / "out"
    argv = [a.format(ck=ck, out=out, **{"in": work}) for a in command]
    capsys.readouterr()
    code = main(argv)
    import torch

    assert torch.is_grad_enabled()  # no command leaves global state behind in the process that called it
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith(f"lanegraph {argv[0]}") and ": error: " in lines[0] and "Traceback" not in err
    for name in names:
        assert name in lines[0], lines[0]
    left = [p for p in out.rglob("*") if p.is_file()] if out.exists() else []
    assert not left, f"left behind: {left}"
    assert not (ck / "pickled-code-ran").exists()


@pytest.mark.parametrize("case, command, breaker, names", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_clear_line_and_leaves_nothing(case, command, breaker, names, inputs, checkpoints, tmp_path, capsys):
    _run_case(tmp_path, inputs, checkpoints, command, breaker, names, capsys)


@pytest.mark.parametrize("case, command, breaker, names", _checkpoint_cases(), ids=[c[0] for c in _checkpoint_cases()])
def test_broken_checkpoints_are_one_clear_line_and_leave_nothing(case, command, breaker, names, inputs, checkpoints,
                                                                 tmp_path, capsys):
    _run_case(tmp_path, inputs, checkpoints, command, breaker, names, capsys, on_checkpoints=True)


# (command line, the option the one line must name): every numeric option of the nine commands, out of range.
_CK, _DATA = ["--checkpoint", "c.json"], ["--data", "d"]
NUMBER_CASES = [
    (["demo", "--duration", "0"], "--duration"), (["demo", "--duration", "nan"], "--duration"),
    (["demo", "--seed", "-1"], "--seed"),
    (["synth", "--out", "o", "--scenes", "0"], "--scenes"), (["synth", "--out", "o", "--scenes", "-3"], "--scenes"),
    (["synth", "--out", "o", "--scenes", "1", "--width", "0"], "--width"),
    (["synth", "--out", "o", "--scenes", "1", "--height", "1000000"], "--height"),
    (["synth", "--out", "o", "--scenes", "1", "--duration", "inf"], "--duration"),
    (["synth", "--out", "o", "--scenes", "1", "--duration", "-1"], "--duration"),
    (["synth", "--out", "o", "--scenes", "2", "--val-fraction", "nan"], "--val-fraction"),
    (["synth", "--out", "o", "--scenes", "2", "--val-fraction", "1.5"], "--val-fraction"),
    (["synth", "--out", "o", "--scenes", "1", "--seed", "-1"], "--seed"),
    (["train", "--stop-after", "0"], "--stop-after"),
    (["eval", *_CK, *_DATA, "--past", "-1"], "--past"), (["eval", *_CK, *_DATA, "--future", "-2"], "--future"),
    (["eval", *_CK, *_DATA, "--spacing", "0"], "--spacing"), (["eval", *_CK, *_DATA, "--spacing", "nan"], "--spacing"),
    (["eval", *_CK, *_DATA, "--limit", "0"], "--limit"),
    (["eval", *_CK, *_DATA, "--pm-prob", "nan"], "--pm-prob"), (["eval", *_CK, *_DATA, "--pm-prob", "1.5"], "--pm-prob"),
    (["eval", *_CK, *_DATA, "--pm-direction", "2"], "--pm-direction"),
    (["eval", *_CK, *_DATA, "--pm-distance", "0"], "--pm-distance"),
    (["eval", *_CK, *_DATA, "--pm-distance", "-inf"], "--pm-distance"),
    (["predict", *_CK, "--out", "o", "--past", "-1"], "--past"), (["predict", *_CK, "--out", "o", "--spacing", "-1"], "--spacing"),
    (["predict", *_CK, "--out", "o", "--fps", "0"], "--fps"), (["predict", *_CK, "--out", "o", "--time-offset", "nan"], "--time-offset"),
    (["predict", *_CK, "--out", "o", "--every", "0"], "--every"),
    (["predict", *_CK, "--out", "o", "--max-pictures", "-1"], "--max-pictures"),
    (["score", "--gt", "g", "--pred", "p", "--exist-thresh", "nan"], "--exist-thresh"),
    (["score", "--gt", "g", "--pred", "p", "--assoc-thresh", "-0.1"], "--assoc-thresh"),
    (["prepare", "av2", "--root", "r", "--out", "o", "--limit", "0"], "--limit"),
    (["export", *_CK, "--out", "m.onnx", "--frames", "0"], "--frames"),
    (["bench", "synth", "--sequences", "0"], "--sequences"), (["bench", "synth", "--frames", "0"], "--frames"),
    (["bench", "synth", "--width", "-5"], "--width"),
    (["bench", "synth-stats", "--limit", "0"], "--limit"),
    (["bench", "model", "--repeats", "0"], "--repeats"),
    (["bench", "train", "--steps", "0"], "--steps"), (["bench", "train", "--rounds", "0"], "--rounds"),
    (["bench", "train", "--schedule-samples", "-1"], "--schedule-samples"),
    (["bench", "postmerge", *_CK, "--limit", "0"], "--limit"),
]


@pytest.mark.parametrize("argv, option", NUMBER_CASES, ids=[" ".join(a[:2] if a[0] == "bench" else a[:1]) + " " + " ".join(a[-2:])
                                                          for a, _ in NUMBER_CASES])
def test_a_number_out_of_range_is_one_line_naming_the_option(argv, option, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the relative output paths above: nothing may appear
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"lanegraph {argv[0]}") and f"error: {option}: expected " in err, err
    assert list(tmp_path.iterdir()) == []


REPO = Path(__file__).resolve().parents[1]

# Every command that writes, with "{out}" its output place (a folder, or a file's folder). Cheap settings:
# the output is checked before the work where the command can, and otherwise the work is tiny.
WRITERS = {
    "demo": ["demo", "--example", "--out", "{out}"],
    "synth": SYNTH[:-1] + ["--val-fraction", "0"],
    "train": TRAIN + [*TINY_MODEL, "val_every=100"],
    "eval": EVAL,
    "predict": PREDICT,
    "predict-video": VIDEO,
    "prepare": ["prepare", "av2", "--root", "{in}/no-av2", "--out", "{out}", "--quiet"],
    "export": ["export", "--checkpoint", "{ck}/resample.json", "--out", "{out}/m.onnx"],
    "bench-postmerge": ["bench", "postmerge", "--checkpoint", "{ck}/warp.json", "--data", "{in}/dataset", "--limit", "1",
                        "--markdown", "{out}/pm.md", "--json"],
    "bench-synth-stats": ["bench", "synth-stats", "--limit", "1", "--markdown", "{out}/stats.md", "--json"],
    "bench-paper": ["bench", "paper", "--smoke", "--out", "{out}", "--configs", str(REPO / "configs"), "--json"],
}
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
PROC = Path("/proc/lanegraph-no-such-place")  # a place no one may create anything in, root included

# How the output place is broken: the place, from the case's folder, and what the one line must name.
PLACES = [
    pytest.param(lambda t: (t / "taken").write_text("") or t / "taken", ["taken", "Not a directory"], id="file-in-the-way"),
    pytest.param(lambda t: (t / "taken").write_text("") or t / "taken" / "sub", ["taken", "Not a directory"],
                 id="path-under-a-file"),
    pytest.param(lambda t: PROC / "out", [str(PROC)], id="proc",
                 marks=pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="no /proc")),
    pytest.param(lambda t: (t / "ro").mkdir(mode=0o555) or t / "ro" / "out", ["ro", "Permission denied"],
                 id="read-only-folder", marks=pytest.mark.skipif(IS_ROOT, reason="root writes into read-only folders")),
]
# A full disk mid-run (every atomic write fails as a full disk fails it): the commands whose outputs go
# through lanegraph.atomic_files, run until their first write.
DISK_FULL = ["synth", "eval", "predict", "predict-video", "bench-postmerge"]
# (prepare has no dataset to read here: its --root is refused first where the output check cannot tell, in /proc.)
OUTPUT_CASES = [pytest.param(name, *p.values, id=f"{name}-{p.id}", marks=p.marks) for name in WRITERS for p in PLACES
                if (name, p.id) != ("prepare", "proc")] + \
               [pytest.param(name, None, ["No space left on device"], id=f"{name}-disk-full") for name in DISK_FULL]


@pytest.mark.parametrize("writer, place, names", OUTPUT_CASES)
def test_an_output_place_that_cannot_be_written_is_one_line(writer, place, names, inputs, checkpoints, tmp_path,
                                                            capsys, monkeypatch):
    out = tmp_path / "out"
    if place is not None:
        out = place(tmp_path)
    else:
        from lanegraph import atomic_files

        def full(fd):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        monkeypatch.setattr(atomic_files.os, "fsync", full)
    argv = [a.format(ck=checkpoints, out=out, **{"in": inputs}) for a in WRITERS[writer]]
    capsys.readouterr()
    code = main(argv)
    monkeypatch.undo()
    err = capsys.readouterr().err
    # Found late, after the work began: its log lines and progress may come first; the error is the last line.
    lines = [line for line in err.splitlines() if "error" in line]
    assert code == 2 and len(lines) == 1 and err.endswith(lines[0] + "\n") and "Traceback" not in err, err
    command = " ".join(argv[:2]) if argv[0] == "bench" else argv[0]
    assert lines[0].startswith(f"lanegraph {command}: error: "), lines[0]
    for name in names:
        assert name in lines[0], lines[0]
    left = [p for p in tmp_path.rglob("*") if p.is_file() and p.name != "taken"]
    assert not left, f"left behind: {left}"
    assert not PROC.exists()


# ``predict`` and its output folder: an earlier run's outputs are replaced, a killed run leaves nothing complete.

def _outputs(out: Path) -> list[str]:
    return sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())


@pytest.mark.parametrize("command", ["predict", "predict-video"])
def test_predict_into_an_earlier_runs_folder_starts_clean(command, inputs, checkpoints, tmp_path, capsys):
    out = tmp_path / "out"
    (out / "pictures").mkdir(parents=True)
    for name in ("predictions.jsonl", "overlay.mp4", "pictures/drive_999.png"):  # an earlier run's, of either kind
        (out / name).write_text("an earlier run's")
    (out / "notes.txt").write_text("mine")  # not predict's: kept
    (out / ".predict.partial").mkdir()
    (out / ".predict.partial" / "predictions.jsonl").write_text("a killed run's")
    extra = ["--every", "10", "--max-pictures", "2"] if command == "predict" else ["--no-overlay"]
    argv = [a.format(ck=checkpoints, out=out, **{"in": inputs}) for a in WRITERS[command]] + extra
    assert main(argv) == 0, capsys.readouterr().err
    left = _outputs(out)
    assert "notes.txt" in left and "predictions.jsonl" in left
    assert "overlay.mp4" not in left and "pictures/drive_999.png" not in left and not (out / ".predict.partial").exists()
    assert (out / "predictions.jsonl").read_text().startswith("{")
    if command == "predict":
        assert sorted(left) == sorted(["notes.txt", "predictions.jsonl", "pictures/drive_0.png", "pictures/drive_20.png"])


@pytest.mark.parametrize("command, where", [("predict", "lanegraph.viz.prediction_picture.write_picture"),
                                            ("predict-video", "lanegraph.viz.prediction_picture.prediction_picture"),
                                            ("predict", "lanegraph.graph.files.write_lane_graphs")])
def test_a_killed_predict_leaves_nothing_that_looks_complete(command, where, inputs, checkpoints, tmp_path, capsys,
                                                             monkeypatch):
    """Ctrl-C (here: raised by a monkeypatched step half-way, after some outputs were written) → status 130 and
    no output at all, not even the earlier run's (a kill -9 leaves the hidden staging folder alone, which the
    next run clears: test_predict_into_an_earlier_runs_folder_starts_clean)."""
    import importlib

    module, name = where.rsplit(".", 1)
    real = getattr(importlib.import_module(module), name)
    calls = []

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2 or name == "write_lane_graphs":
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(importlib.import_module(module), name, interrupted)
    out = tmp_path / "out"
    out.mkdir()
    (out / "predictions.jsonl").write_text("an earlier run's\n")
    argv = [a.format(ck=checkpoints, out=out, **{"in": inputs}) for a in WRITERS[command]]
    code = main(argv + (["--every", "12"] if command == "predict" else []))
    err = capsys.readouterr().err
    assert code == 130 and err.strip().endswith("interrupted") and "Traceback" not in err
    assert len(calls) >= 1
    assert _outputs(out) == [] and list(out.iterdir()) == []
