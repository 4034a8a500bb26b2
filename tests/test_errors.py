"""The error contract of every command: bad input → exit status 2, one line naming the file and the
field, no traceback, nothing half-written in the output folder.

Each case starts from valid inputs (a drive as an image folder and as an MP4 with its poses, lane-graph
files, a config, checkpoints), breaks one thing and runs the command in-process through ``main``.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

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
    ("synth-missing-map", SYNTH + ["{in}/town.json"], lambda r: None, ["town.json"]),
    ("synth-malformed-map", SYNTH + ["{in}/town.json"], lambda r: (r / "town.json").write_text('{"lane_segments": {'),
     ["town.json"]),
    ("synth-truncated-osm", SYNTH + ["{in}/town.osm"], lambda r: (r / "town.osm").write_text("<osm><node id='1' lat="),
     ["town.osm"]),
    ("prepare-av2-missing-root", ["prepare", "av2", "--root", "{in}/no-av2", "--out", "{out}", "--quiet"], lambda r: None,
     ["no-av2"]),
    ("prepare-nuscenes-missing-root", ["prepare", "nuscenes", "--root", "{in}/no-nuscenes", "--out", "{out}", "--quiet"],
     lambda r: None, ["no-nuscenes"]),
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
    assert lines[0].startswith(f"lanegraph {argv[0]}: error: ") and "Traceback" not in err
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
