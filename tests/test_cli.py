import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from lanegraph import __version__
from lanegraph.cli import build_parser, main

SUBCOMMANDS = ["demo", "synth", "train", "eval", "predict", "score", "prepare", "bench", "export"]
BENCH_MODES = ["synth", "synth-stats", "score", "model", "postmerge", "paper"]
REPO = Path(__file__).resolve().parents[1]


def _run(*args):
    return subprocess.run([sys.executable, "-m", "lanegraph", *args], capture_output=True, text=True, timeout=120)


def test_help_lists_every_subcommand_and_version():
    res = _run("--help")
    assert res.returncode == 0
    for name in SUBCOMMANDS:
        assert f"    {name}" in res.stdout
    res = _run("--version")
    assert res.returncode == 0 and res.stdout.strip() == f"lanegraph {__version__}"


def test_demo_example_writes_pictures_and_a_valid_lane_graph(tmp_path):
    res = _run("demo", "--example", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    for name in ("example_bev.png", "example_camera.png", "example_lane_graph.json"):
        assert (tmp_path / name).stat().st_size > 0
    data = json.loads((tmp_path / "example_lane_graph.json").read_text())
    assert data["frame"] == "cam_ground" and len(data["lanes"]) > 5 and data["edges"]


def test_demo_runs_a_checkpoint_on_a_fresh_clip(tiny_checkpoint, tmp_path):
    res = _run("demo", "--checkpoint", str(tiny_checkpoint), "--out", str(tmp_path), "--duration", "3", "--quiet")
    assert res.returncode == 0, res.stderr
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["samples"] == 7 and 0 <= metrics["M-F"] <= 1 and metrics["frames"]["spacing_s"] == 1.0
    assert len(list((tmp_path / "pictures").glob("*.png"))) == 7 and (tmp_path / "demo.png").stat().st_size > 0
    from lanegraph.graph.files import read_lane_graphs

    assert len(read_lane_graphs(tmp_path / "predictions.jsonl")) == len(read_lane_graphs(tmp_path / "ground_truth.jsonl")) == 7
    res = _run("demo", "--checkpoint", str(tmp_path / "none.json"), "--out", str(tmp_path / "x"))
    assert res.returncode == 2 and "checkpoint not found" in res.stderr and "Traceback" not in res.stderr


def test_demo_video_streams_an_mp4_drive_and_writes_its_overlay(tiny_resample_checkpoint, tmp_path):
    import cv2

    res = _run("demo", "--video", "--checkpoint", str(tiny_resample_checkpoint), "--out", str(tmp_path), "--duration",
               "2", "--quiet")
    assert res.returncode == 0, res.stderr
    frames = 25  # 2 s at 12 Hz, both ends
    cap = cv2.VideoCapture(str(tmp_path / "input" / "drive.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == frames and cap.get(cv2.CAP_PROP_FPS) == 12.0
    cap = cv2.VideoCapture(str(tmp_path / "overlay.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == frames  # causal: a graph for every frame
    from lanegraph.graph.files import read_lane_graphs

    assert len(read_lane_graphs(tmp_path / "predictions.jsonl")) == frames
    still = cv2.imread(str(tmp_path / "overlay.png"))
    assert still.shape[1] > still.shape[0] > 100 and still.std() > 10  # camera view beside the BEV panel
    assert not list(tmp_path.rglob(".*partial*"))


def test_synth_argument_errors_are_one_line(capsys):
    assert main(["synth", "--out", "x", "--scenes", "0"]) == 2
    assert capsys.readouterr().err.strip() == "lanegraph synth: error: --scenes: expected at least 1, got 0"


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "usage" in capsys.readouterr().err


def test_bench_model_times_one_three_and_five_frames(tiny_checkpoint):
    res = subprocess.run([sys.executable, "-m", "lanegraph", "bench", "model", "--checkpoint", str(tiny_checkpoint),
                          "--repeats", "1", "--json"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert set(out["ms_per_output"]["recompute"]) == {"1", "3", "5"}
    assert all(v > 0 for v in out["ms_per_output"]["recompute"].values())
    assert "streaming" not in out["ms_per_output"]  # the tiny checkpoint uses alignment=warp
    from lanegraph.experiments.speed import machine_description

    assert out["machine"] == machine_description()  # the CPU the numbers belong to


def test_bench_model_streams_a_resample_model(tiny_resample_checkpoint):
    res = subprocess.run([sys.executable, "-m", "lanegraph", "bench", "model", "--checkpoint",
                          str(tiny_resample_checkpoint), "--repeats", "2", "--json"], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert set(out["ms_per_output"]["streaming"]) == {"1", "3", "5", "8"} and out["max_abs_diff"] <= 1e-5
    assert out["streaming_8_over_1"] == round(out["ms_per_output"]["streaming"]["8"] / out["ms_per_output"]["streaming"]["1"], 3)


def test_export_writes_onnx_that_onnxruntime_reproduces(tiny_resample_checkpoint, tiny_checkpoint, tmp_path):
    pytest.importorskip("onnxruntime", reason="the onnx extra")
    res = subprocess.run([sys.executable, "-m", "lanegraph", "export", "--checkpoint", str(tiny_resample_checkpoint),
                          "--out", str(tmp_path / "ours.onnx"), "--json"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout)
    assert (tmp_path / "ours.onnx").stat().st_size > 0 and (tmp_path / "ours.encoder.onnx").stat().st_size > 0
    assert out["max_abs_diff_onnxruntime"] <= 1e-4
    import onnx

    assert max(o.version for o in onnx.load(str(tmp_path / "ours.onnx")).opset_import if o.domain in ("", "ai.onnx")) == 18
    res = subprocess.run([sys.executable, "-m", "lanegraph", "export", "--checkpoint", str(tiny_checkpoint), "--out",
                          str(tmp_path / "warp.onnx")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "alignment=resample" in res.stderr and not list(tmp_path.glob("warp*"))


def test_building_the_parser_imports_no_torch():
    """--help and --version must answer at once: nothing heavy is imported to build the parser."""
    res = subprocess.run([sys.executable, "-X", "importtime", "-c", "import lanegraph.cli; lanegraph.cli.build_parser()"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    lines = res.stderr.splitlines()
    assert any(line.endswith("| lanegraph.cli") for line in lines)  # importtime did report the imports
    heavy = [line for line in lines if re.search(r"\b(torch|torchvision|numpy|cv2|matplotlib|scipy)\b", line)]
    assert heavy == []


def test_version_is_the_readme_release():
    release = re.search(r"^Release (\d+\.\d+)", (REPO / "README.md").read_text(), re.MULTILINE)
    assert release and (__version__ == release[1] or __version__.startswith(release[1] + "."))


def test_bench_modes_keep_their_options_and_defaults():
    parse = build_parser().parse_args
    for name in BENCH_MODES:  # every mode prints JSON on request
        extra = ["--checkpoint", "x.json"] if name == "postmerge" else []
        assert parse(["bench", name, "--json", *extra]).json
    a = parse(["bench", "synth"])
    assert (a.sequences, a.frames, a.width, a.height) == (2, 241, 800, 448)
    a = parse(["bench", "synth-stats"])
    assert (a.split, a.limit, a.markdown, a.sheet) == ("val", None, None, None)
    a = parse(["bench", "model"])
    assert (a.checkpoint, a.repeats) == (None, 15)
    a = parse(["bench", "postmerge", "--checkpoint", "x.json"])
    assert (a.data, a.limit, a.markdown) == ("synthetic:val", None, None)
    a = parse(["bench", "paper", "--smoke"])
    assert a.smoke and (a.out, a.record, a.markdown, a.configs) == (None, None, None, None)


@pytest.mark.parametrize("args", [["score", "--repeats", "3"], ["synth", "--split", "val"], ["model", "--smoke"],
                                  ["paper", "--checkpoint", "x.json"], ["postmerge", "--checkpoint", "x.json", "--frames", "3"],
                                  ["synth-stats", "--data", "synthetic:val"], ["postmerge"], []])
def test_a_bench_option_of_another_mode_is_refused(args, capsys):
    assert main(["bench", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("lanegraph bench")  # one line, no usage block
    assert "unrecognized arguments" in err or "required" in err


def test_main_returns_the_status_of_help_and_version_instead_of_exiting(capsys):
    assert main(["--version"]) == 0 and capsys.readouterr().out.strip() == f"lanegraph {__version__}"
    assert main(["eval", "--help"]) == 0 and "--pm-prob" in capsys.readouterr().out


@pytest.mark.parametrize("argv, line", [
    (["eval", "--checkpoint", "c.json", "--data", "d", "--pm-prob", "nan"],
     "lanegraph eval: error: --pm-prob: expected a finite number, got nan"),
    (["score", "--gt", "g", "--pred", "p", "--assoc-thresh", "1.01"],
     "lanegraph score: error: --assoc-thresh: expected a number from 0 to 1, got 1.01"),
    (["predict", "--checkpoint", "c.json", "--out", "o", "--spacing", "0"],
     "lanegraph predict: error: --spacing: expected a number above 0, got 0"),
    (["bench", "synth", "--height", "100000"], "lanegraph bench synth: error: --height: expected 1 to 8192, got 100000"),
    (["synth", "--out", "o", "--scenes", "2.5"], "lanegraph synth: error: --scenes: expected an integer, got '2.5'"),
    (["synth", "--out", "o", "--scenes", "2", "--val-fraction", "1"],
     "lanegraph synth: error: --val-fraction: expected a number from 0 to below 1, got 1"),
])
def test_a_number_out_of_range_is_refused_as_it_is_parsed(argv, line, capsys):
    assert main(argv) == 2
    assert capsys.readouterr().err == line + "\n"


@pytest.mark.parametrize("argv", [
    ["eval", "--checkpoint", "c.json", "--data", "d", "--past", "0", "--future", "100000", "--spacing", "1e-6",
     "--pm-prob", "0", "--pm-direction", "-1", "--pm-distance", "1e9", "--limit", "1"],
    ["predict", "--checkpoint", "c.json", "--out", "o", "--time-offset=-1e6", "--fps", "1000", "--max-pictures", "0"],
    ["synth", "--out", "o", "--scenes", "1", "--width", "1", "--height", "8192", "--val-fraction", "0.99", "--seed", "0"],
    ["score", "--gt", "g", "--pred", "p", "--exist-thresh", "1", "--assoc-thresh", "0"],
])
def test_valid_but_extreme_numbers_are_accepted(argv):
    build_parser().parse_args(argv)  # raises SystemExit where refused


def test_an_os_error_names_its_paths():
    import errno

    from lanegraph.cli import os_error_line

    assert os_error_line(PermissionError(errno.EACCES, "Permission denied", "/out/x")) == "/out/x: Permission denied"
    assert os_error_line(OSError(errno.EXDEV, "Invalid cross-device link", "/a", None, "/b")) == \
        "/a -> /b: Invalid cross-device link"
    assert os_error_line(OSError("/out/p.png: could not encode the picture")) == "/out/p.png: could not encode the picture"


@pytest.mark.parametrize("failure, status, line", [
    (PermissionError(13, "Permission denied", "/data/out/p.jsonl"), 2, "/data/out/p.jsonl: Permission denied"),
    (OSError(28, "No space left on device", "/data/out/.p.jsonl.tmp"), 2, "/data/out/.p.jsonl.tmp: No space left on device"),
    (FileExistsError(17, "File exists", __file__), 2, f"{__file__}: a file is in the way of a folder"),
    (BrokenPipeError(32, "Broken pipe"), 2, "stdout: the reader has gone (broken pipe)"),
    (MemoryError(), 1, "out of memory"),
])
def test_an_expected_failure_is_one_line_with_its_status(failure, status, line, monkeypatch, capsys):
    import lanegraph.cli as cli

    def fails(args):
        raise failure

    monkeypatch.setattr(cli, "_cmd_score", fails)
    assert main(["score", "--gt", "g", "--pred", "p"]) == status
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"lanegraph score: error: {line}"), err


@pytest.mark.parametrize("bug", [TypeError("a bug"), ValueError("a plain ValueError"), RuntimeError("a bug"),
                                 KeyError("a bug")])
def test_an_internal_error_keeps_its_traceback(bug, monkeypatch):
    """Only the expected failures become one line: a bug in a command is not hidden."""
    import lanegraph.cli as cli

    def broken(args):
        raise bug

    monkeypatch.setattr(cli, "_cmd_score", broken)  # the parser is built in main, with the patched command
    with pytest.raises(type(bug)):
        main(["score", "--gt", "g", "--pred", "p"])


def test_bench_paper_without_its_configs_is_one_line_and_runs_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["bench", "paper", "--smoke", "--configs", str(tmp_path / "nowhere"), "--out", str(out), "--record",
                 str(tmp_path / "record"), "--markdown", str(tmp_path / "results.md"), "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "nowhere/paper-stsu.yaml" in err and "--configs DIR" in err
    assert not out.exists() and not (tmp_path / "record").exists()


def test_eval_takes_its_frames_from_the_checkpoint_unless_given(tiny_checkpoint, tiny_dataset, tmp_path, capsys):
    import shutil

    ck = tmp_path / "ck.json"
    shutil.copy(tiny_checkpoint.with_suffix(".safetensors"), tmp_path / "ck.safetensors")
    meta = json.loads(tiny_checkpoint.read_text())
    meta["config"]["data"].update(past=0, future=2, eval_spacing_s=1.0)  # the JSON is not checksummed; the weights are
    ck.write_text(json.dumps(meta))
    base = ["eval", "--checkpoint", str(ck), "--data", str(tiny_dataset), "--json", "--quiet"]
    assert main(base) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == {"past": 0, "future": 2, "spacing_s": 1.0}
    assert main([*base, "--past", "1", "--spacing", "0.5"]) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == {"past": 1, "future": 2, "spacing_s": 0.5}
    assert main(["eval", "--checkpoint", str(tmp_path / "model.pt"), "--data", str(tiny_dataset)]) == 2
    assert "model.pt: not a lanegraph checkpoint" in capsys.readouterr().err


def test_the_shipped_checkpoint_is_package_data():
    import fnmatch
    from importlib.resources import files

    import tomllib

    from lanegraph.experiments.demo import SHIPPED_CHECKPOINT

    shipped = files("lanegraph.shipped")
    assert (shipped / "synthetic.json").is_file() and (shipped / "synthetic.safetensors").is_file()
    assert SHIPPED_CHECKPOINT == shipped / "synthetic.json"
    # A non-editable install carries only what pyproject.toml declares as package data.
    declared = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["lanegraph.shipped"]
    for name in ("synthetic.json", "synthetic.safetensors"):
        assert any(fnmatch.fnmatch(name, pattern) for pattern in declared), name
    # Nothing in the package finds files through its own location in the repository.
    uses = [str(p) for p in (REPO / "lanegraph").rglob("*.py") if "__file__" in p.read_text(encoding="utf-8")]
    assert uses == []


def test_bench_paper_out_holds_everything_it_writes():
    """A trial run with --out (or --smoke) must never write into the committed record or docs/results.md."""
    from lanegraph.cli import paper_paths

    assert paper_paths("trial", None, None, smoke=False) == ("trial", "trial/record", "trial/results.md")
    assert paper_paths(None, None, None, smoke=True) == ("runs/paper-smoke", "runs/paper-smoke/record",
                                                         "runs/paper-smoke/results.md")
    assert paper_paths("t", None, None, smoke=True) == ("t", "t/record", "t/results.md")
    assert paper_paths(None, None, None, smoke=False) == ("runs/paper", "results/paper", "docs/results.md")
    assert paper_paths("t", "r", "d.md", smoke=False) == ("t", "r", "d.md")
