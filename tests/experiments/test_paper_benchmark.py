"""`lanegraph bench paper --smoke`: the whole comparison pipeline on tiny settings."""

import json
import re
import shutil
import subprocess
import sys

from lanegraph.experiments.edge_outcomes import FRAMES_PER_SEQUENCE
from paper_evaluations import check_method_tables, markdown_table


def test_smoke_run_trains_evaluates_and_writes_the_results_document(tmp_path):
    from safetensors import safe_open

    doc = tmp_path / "docs" / "results.md"
    record = tmp_path / "record"
    cmd = [sys.executable, "-m", "lanegraph", "bench", "paper", "--smoke", "--out", str(tmp_path / "run"), "--record",
           str(record), "--markdown", str(doc), "--json"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=1200)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout)
    assert set(out["evaluations"]) == {"STSU(1)", "PostMerge(3)", "STETR(3)", "Ours(1)", "Ours(3)"}
    from lanegraph.metrics.stsu import summarize_counters

    for key, e in out["evaluations"].items():  # each metric is what its per-sequence counters add up to
        summed = summarize_counters([sum(c) for c in zip(*e["per_sequence"].values())])
        assert all(abs(summed[k] - e[k]) < 1e-12 for k in ("M-F", "Detect", "C-F")), key
        assert e["samples"] == out["evaluations"]["STSU(1)"]["samples"] > 0, key
    every = json.loads((record / "results.json").read_text())["evaluations"]  # the ablation's nine cells too
    assert every["Ours(1)"] == every["Ours(p0,f0)"] == out["evaluations"]["Ours(1)"]
    assert every["Ours(3)"] == every["Ours(p1,f1)"] == out["evaluations"]["Ours(3)"]
    text = doc.read_text()
    check_method_tables(text, out["evaluations"])
    seed1 = markdown_table(text, "| Method, seed 1 | Frames |")
    assert [r[0] for r in seed1] == ["STSU", "PostMerge", "Ours", "Ours"]  # STETR is trained with one seed
    for row, key in zip(seed1, ("STSU(1)", "PostMerge(3)", "Ours(1)", "Ours(3)")):
        e, e0 = every[key + " seed 1"], every[key]
        assert row[2] == f"{100 * e['M-F']:.2f}" and row[7] == f"{100 * (e['M-F'] - e0['M-F']):+.2f}", key
    ablation = markdown_table(text, "| training | Ours(1) M-F |")
    assert [r[0] for r in ablation] == ["base", "+ frame dropout", "+ masking", "+ offsets", "+ offsets, without the speed-ups"]
    assert ablation[0][2] == f"{100 * every['Ours(3) [base]']['M-F']:.2f}"
    claims = {r[0]: r[1] for r in markdown_table(text, "| claim | holds |")}
    assert claims == {c["claim"]: "yes" if c["holds"] else "**no**" for c in results_json_checks(every)}
    assert "**Smoke run:" in text  # the numbers are flagged as a pipeline check
    # The shipped checkpoint against the run's Ours on val: the real model beats a smoke run's tiny one.
    check = json.loads((record / "shipped-check.json").read_text())
    assert check["sequences"] == 1 and check["beats"] is False
    assert check["shipped"]["Ours(3)"]["M-F"] > check["benchmark"]["Ours(3)"]["M-F"]
    assert check["shipped"]["Ours(1)"]["samples"] == check["benchmark"]["Ours(3)"]["samples"] > 0
    assert check["shipped"]["Ours(1)"] != check["shipped"]["Ours(3)"]
    shipped_rows = markdown_table(text, "| checkpoint | Ours(1) M-F |")
    assert [r[0] for r in shipped_rows] == ["this run's Ours", "shipped when checked"]
    assert shipped_rows[1][1:3] == [f"{100 * check['shipped'][k]['M-F']:.2f}" for k in ("Ours(1)", "Ours(3)")]
    assert "does **not** beat the shipped checkpoint" in text
    assert json.loads((record / "results.json").read_text())["shipped_now"] is False  # a smoke run's Ours is not shipped
    # The main runs' plateau check: a smoke run validates at its end only, so there is no pair to score again.
    from lanegraph.experiments.paper_plan import RUNS

    plateau = json.loads((record / "plateau-check.json").read_text())
    assert list(plateau) == [r.name for r in RUNS if r.group == "main"] == ["stsu-seed1", "stsu", "ours-seed1", "ours", "stetr"]
    assert all("its only validation is at step 2" in c["unavailable"] for c in plateau.values())
    rows = {r[0]: r for r in markdown_table(text, "| run | steps | samples | distinct scenes |")}
    assert rows["stsu"][8].startswith("not measured: its only validation is at step 2") and rows["ours-ablation0"][8] == "–"
    # Each run's samples and the scenes they come from (the smoke run's train split is its first 2 scenes).
    recorded = json.loads((record / "training.json").read_text())
    for name, t in recorded.items():
        assert t["samples"] == t["steps"] * t["config"]["optim"]["batch_size"] and 1 <= t["distinct_scenes"] <= 2, name
        assert rows[name][2:4] == [str(t["samples"]), str(t["distinct_scenes"])], name
        assert t["evaluated_val"]["M-F"] >= 0, name  # also where a last step's checkpoint carries no validation
    sec = out["seconds"]
    assert sec["total"] >= sec["train"] > 0
    whole = re.search(r"The whole run: ([\d.]+) h — training ([\d.]+) min .*CPU time ([\d.]+) h .*evaluation ([\d.]+) min "
                      r".*speed ([\d.]+) min", text)
    assert whole.groups() == (f"{sec['total'] / 3600:.2f}", f"{sec['train'] / 60:.1f}", f"{sec['train_cpu'] / 3600:.2f}",
                              f"{sec['evaluate'] / 60:.1f}", f"{sec['speed'] / 60:.1f}")
    trained = json.loads((record / "results.json").read_text())["trained"]
    assert sec["train_cpu"] == round(sum(t["cpu_s"] for t in trained.values()), 1) > 0
    assert out["seconds"]["evaluate"] > 0 and out["seconds"]["speed"] > 0
    assert (tmp_path / "docs" / "img" / "ablation.png").stat().st_size > 10_000
    assert (tmp_path / "docs" / "img" / "paper-training.png").stat().st_size > 10_000
    assert re.findall(r"!\[(\w+)\]\((\S+)\)", text) == [("failures", "img/paper-failures.png"), ("ablation", "img/ablation.png"),
                                                        ("training", "img/paper-training.png")]
    # Where Ours(3) trails STSU(1) most: one case per kind of road the test sequences have (one in a smoke run).
    failures = json.loads((record / "failure-cases.json").read_text())
    cases = failures["cases"]
    assert [c["sequence"] for c in cases] == list(out["evaluations"]["STSU(1)"]["per_sequence"])
    assert cases[0]["sample_id"].startswith(cases[0]["sequence"] + "/")
    assert (tmp_path / "docs" / "img" / "paper-failures.png").stat().st_size > 10_000
    row = markdown_table(text, "| road | sequence |")[0]
    assert row[1] == cases[0]["sequence"] and row[3] == cases[0]["sample_id"]
    # What each method's predicted edges are: every method and the second seed's, on the frames tallied.
    # Each is tallied right after its run's evaluation (the record's order), the document in the methods' order.
    edges = json.loads((record / "results.json").read_text())["edge_outcomes"]
    assert list(edges) == ["STSU(1)", "STSU(1) seed 1", "PostMerge(3)", "PostMerge(3) seed 1", "STETR(3)", "Ours(3)",
                           "Ours(3) seed 1"]
    assert json.loads((record / "edge-outcomes.json").read_text()) == edges
    assert all(e["samples"] == min(FRAMES_PER_SEQUENCE, out["evaluations"]["STSU(1)"]["samples"]) for e in edges.values())
    rows = {r[0]: r for r in markdown_table(text, "| method | samples | edges scored |")}
    assert list(rows) == list(edges) and rows["Ours(3)"][2] == str(edges["Ours(3)"]["predicted"] - edges["Ours(3)"]["inside"])
    # What PostMerge(3) does to the lanes it extends, measured on the same frames with STSU's weights.
    extensions = json.loads((record / "postmerge-extensions.json").read_text())
    assert json.loads((record / "results.json").read_text())["postmerge_extensions"] == extensions
    assert 0 < extensions["samples"] <= edges["PostMerge(3)"]["samples"] and extensions["lanes"] >= extensions["extended"] >= 0
    assert "## What PostMerge does to the lanes it extends" in text
    # The kinds of road of the validation that chose the checkpoints beside the test's (one sequence each here).
    split_rows = {r[0]: r[1] for r in markdown_table(text, "| sequences | all |")}
    assert split_rows == {"validation": "1", "test": "1"}
    # Each seed's Ours with two future frames inside the trained offsets: its two windows, every test frame.
    future = json.loads((record / "future-frames.json").read_text())
    future1 = json.loads((record / "future-frames-seed1.json").read_text())
    assert future["spacing_s"] == future1["spacing_s"] == 1.5
    assert future["Ours(p0,f2)"]["samples"] == future1["Ours(p0,f2)"]["samples"] == every["Ours(p0,f2)"]["samples"]
    assert future["Ours(p0,f1)"] != every["Ours(p0,f1)"]  # other frames: 1.5 s from the reference, not 2 s
    assert future1["Ours(p0,f1)"] != future["Ours(p0,f1)"]  # the other seed's weights
    rows = markdown_table(text, "| seed | frames apart | Ours(p0,f1) M-F |")
    assert [r[:2] for r in rows] == [["seed 0", "2 s (the test's)"], ["seed 0", "1.5 s"], ["seed 1", "2 s (the test's)"],
                                     ["seed 1", "1.5 s"]]
    assert rows[1][3] == f"{100 * future['Ours(p0,f2)']['M-F']:.2f}" and rows[3][3] == f"{100 * future1['Ours(p0,f2)']['M-F']:.2f}"
    # Every stage's time is in the total, the drawing, the edge tally and PostMerge's extensions included.
    assert sec["evaluate"] >= failures["eval_s"] + sum(e["eval_s"] for e in edges.values()) + extensions["eval_s"] \
        + future["eval_s"] + future1["eval_s"] > 0
    results = json.loads((record / "results.json").read_text())
    cells = [k for k in results["evaluations"] if k.startswith("Ours(p")]
    assert len([k for k in cells if k.endswith(")")]) == len([k for k in cells if k.endswith("seed 1")]) == 9
    assert len(cells) == 9 + 9 + 5 * 2  # seeds 0 and 1: past × future ≤ 2; each ablation row and the speed check: (0, 0) and (1, 1)
    assert not (record / "in-progress").exists()  # every training finished: no copy of one in progress is kept
    # The record holds each evaluated model without optimizer state, its log and its training time.
    trained = json.loads((record / "training.json").read_text())
    assert list(trained) == [r.name for r in RUNS] and all(t["train_s"] > 0 for t in trained.values())
    assert [r.name for r in RUNS if r.weights_kept] == ["stsu", "ours"]
    for run in RUNS:
        assert (record / f"{run.name}-log.jsonl").stat().st_size > 0
        assert trained[run.name]["evaluated_step"] == trained[run.name]["steps"]  # smoke: validated at the end only
        if not run.weights_kept:  # evaluated from a half-precision copy, deleted once its stages were recorded
            assert trained[run.name]["checkpoint"] is None and not list(record.glob(f"{run.name}.*"))
            assert results["trained"][run.name]["checkpoint"] is None
            continue
        meta = json.loads((record / f"{run.name}.json").read_text())
        with safe_open(record / f"{run.name}.safetensors", "pt") as f:
            assert all(k.startswith("model/") for k in f.keys())  # no optimizer state
        assert meta["config"]["model"]["kind"] == run.model and meta["metadata"]["weights_dtype"] == "float16"
    assert trained["stsu-seed1"]["config"]["seed"] == 1 and trained["stsu"]["config"]["seed"] == 0
    for run in [r for r in RUNS if r.suffix]:  # the second seed and the ablation rows: their own evaluations beside seed 0's
        assert all(f"{label}{run.suffix}" in every for label in ("Ours(1)", "Ours(3)") if run.model == "ours")
    assert every["STSU(1) seed 1"] != every["STSU(1)"]
    # A fresh clone has the record but no run folder: every stage is read back, the same document rewritten.
    shutil.rmtree(tmp_path / "run")
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and "training" not in res.stderr and "evaluating" not in res.stderr
    assert doc.read_text() == text
    check_report_only(tmp_path, record, text)

    # A record that lost STETR (a run stopped before it): STETR alone is trained, evaluated and timed; and
    # one whose STSU(1) predates the stability measures: STSU(1) alone is evaluated again.
    for name, drop in (("training.json", "stetr"), ("evaluations.json", "STETR(3)"), ("speed.json", "stetr")):
        kept = json.loads((record / name).read_text())
        del kept[drop]
        if name == "evaluations.json":
            del kept["STSU(1)"]["stability"]
        (record / name).write_text(json.dumps(kept))
    shutil.rmtree(tmp_path / "run")
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "training stetr" in res.stderr and "training stsu" not in res.stderr and "training ours" not in res.stderr
    assert [p.name for p in (tmp_path / "run").iterdir()] == ["stetr"]
    again = json.loads(res.stdout)["evaluations"]
    assert "evaluating STSU(1)" in res.stderr and "evaluating PostMerge(3)" not in res.stderr
    timeless = lambda e: {k: v for k, v in e.items() if not k.startswith("eval_s")}
    assert timeless(again["STSU(1)"]) == timeless(out["evaluations"]["STSU(1)"]) and again["Ours(3)"] == out["evaluations"]["Ours(3)"]
    assert again["STSU(1)"]["eval_s_replaced"] == out["evaluations"]["STSU(1)"]["eval_s"]  # still in the total
    speed = json.loads((record / "speed.json").read_text())
    assert "stetr" in speed and list(speed["stsu"]["ms_per_output"]) == ["recompute"]
    assert list(speed["stsu"]["ms_per_output"]["recompute"]) == ["1"]  # one frame whatever T: timed once
    assert list(speed["ours"]["ms_per_output"]["streaming"]) == ["1", "3", "5"]

    # A run whose weights the record does not keep waits for its later stages in in-progress/NAME-weights (the
    # part of the record a stopped session commits): a fresh clone evaluates and tallies it from there, then
    # drops it. A tally whose run's weights are nowhere says why, in the record and the document.
    from lanegraph.models.checkpoint import export_model_checkpoint

    export_model_checkpoint(record / "stsu.json", record / "in-progress" / "stsu-seed1-weights" / "evaluated.json",
                            dtype="float16")
    kept = json.loads((record / "evaluations.json").read_text())
    del kept["STSU(1) seed 1"]
    (record / "evaluations.json").write_text(json.dumps(kept))
    kept = json.loads((record / "edge-outcomes.json").read_text())
    del kept["STSU(1) seed 1"], kept["Ours(3) seed 1"]
    (record / "edge-outcomes.json").write_text(json.dumps(kept))
    shutil.rmtree(tmp_path / "run")
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "training" not in res.stderr and "evaluating STSU(1) seed 1" in res.stderr
    assert "evaluating PostMerge(3) seed 1" not in res.stderr and not (record / "in-progress").exists()
    assert json.loads((record / "evaluations.json").read_text())["STSU(1) seed 1"]["per_sequence"]
    tallies = json.loads((record / "edge-outcomes.json").read_text())
    assert tallies["STSU(1) seed 1"]["samples"] > 0
    assert "ours-seed1's weights are not kept in the record" in tallies["Ours(3) seed 1"]["unavailable"]
    assert "Not tallied: Ours(3) seed 1 (ours-seed1's weights" in doc.read_text()

    # An ablation row's evaluation lost, and with the run folder gone its weights are nowhere: one line, no traceback.
    kept = json.loads((record / "evaluations.json").read_text())
    del kept["Ours(grid) [base]"]
    (record / "evaluations.json").write_text(json.dumps(kept))
    shutil.rmtree(tmp_path / "run")
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode != 0 and "Traceback" not in res.stderr
    assert "ours-ablation0: its weights are not kept in the record" in res.stderr.strip().splitlines()[-1]


def check_report_only(tmp_path, record, text: str) -> None:
    """``--report-only`` on a copy of a smoke record: the whole document again from a whole record, a partial one
    naming the runs it lacks, and a one-line refusal when an evaluation the tables need is missing — nothing
    trained, evaluated or timed, and nothing written to a run folder."""
    partial = tmp_path / "partial"
    shutil.copytree(record, partial / "record")
    cmd = [sys.executable, "-m", "lanegraph", "bench", "paper", "--report-only", "--out", str(partial / "run"),
           "--record", str(partial / "record"), "--markdown", str(partial / "results.md")]
    whole = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert whole.returncode == 0, whole.stderr[-3000:]
    assert "A partial record" not in (partial / "results.md").read_text() and "pending" not in whole.stdout
    trained = json.loads((partial / "record" / "training.json").read_text())
    del trained["ours-without-speedups"]
    (partial / "record" / "training.json").write_text(json.dumps(trained))
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "training" not in res.stderr and "evaluating" not in res.stderr and not (partial / "run").exists()
    assert "pending: ['ours-without-speedups']" in res.stdout
    written = (partial / "results.md").read_text()
    assert "**A partial record.**" in written and "1 of the plan's runs is not trained yet (ours-without-speedups), so its rows" in written
    main_table = "| Method | Frames | M-F | Detect | C-F | paper M-F |"
    assert markdown_table(written, main_table) == markdown_table(text, main_table)
    rows = [r[0] for r in markdown_table(written, "| training | Ours(1) M-F |")]
    assert rows == ["base", "+ frame dropout", "+ masking", "+ offsets"]  # the speed check's row is not there yet
    evals = json.loads((partial / "record" / "evaluations.json").read_text())
    del evals["STETR(3)"]
    (partial / "record" / "evaluations.json").write_text(json.dumps(evals))
    before = (partial / "results.md").read_text()
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines()[-1].endswith("evaluations.json: no evaluation of STETR(3) yet; --report-only "
                                                        "writes the document from the evaluations recorded: run "
                                                        "`lanegraph bench paper` to make them")
    assert (partial / "results.md").read_text() == before


def results_json_checks(evals: dict) -> list[dict]:
    from lanegraph.experiments.paper_claims import paper_checks

    return paper_checks(evals, resamples=10)  # holds and numbers do not depend on the resamples


def test_a_training_in_progress_kept_in_the_record_resumes_in_a_fresh_run_folder(tiny_dataset, tmp_path):
    import torch
    from safetensors import safe_open

    from lanegraph.config import load_config
    from lanegraph.experiments.paper_benchmark import keep_progress, restore_progress
    from lanegraph.models.checkpoint import validated_checkpoints
    from lanegraph.training.trainer import Trainer

    overrides = [f"data.train={tiny_dataset}", f"data.val={tiny_dataset}", "data.val_limit=1", "model.image_width=160",
                 "model.image_height=96", "model.d_model=32", "model.n_heads=2", "model.ffn_dim=32", "model.n_encoder=1",
                 "model.n_decoder=1", "model.n_queries=8", "model.feature_channels=8", "model.bev_resolution_m=2.0",
                 "model.bev_downsample=2", "optim.steps=4", "optim.batch_size=1", "checkpoint_every=2", "val_every=2"]
    run, saved = tmp_path / "run", tmp_path / "record" / "in-progress" / "ours"
    first = Trainer(load_config(None, overrides), run)
    first.run(progress=False, stop_after=2)
    (run / "timing.json").write_text(json.dumps({"train_s": 12.5, "step": 2}))
    keep_progress(run, saved)
    assert sorted(p.name for p in saved.iterdir()) == ["best.json", "best.safetensors", "last.json", "last.safetensors",
                                                        "log.jsonl", "timing.json", "validated-2.json",
                                                        "validated-2.safetensors"]
    for name in ("best", "validated-2"):  # kept without optimizer state, in half precision: they are only evaluated
        with safe_open(saved / f"{name}.safetensors", "pt") as f:
            assert all(k.startswith("model/") for k in f.keys())
            assert {f.get_tensor(k).dtype for k in f.keys() if f.get_tensor(k).is_floating_point()} == {torch.float16}
    with safe_open(saved / "last.safetensors", "pt") as f:  # moments in bfloat16, the model as it was
        dtypes = {k: f.get_tensor(k).dtype for k in f.keys()}
    assert {d for k, d in dtypes.items() if k.endswith(("/exp_avg", "/exp_avg_sq"))} == {torch.bfloat16}
    assert {d for k, d in dtypes.items() if k.startswith("model/") and d.is_floating_point} == {torch.float32}
    assert not restore_progress(saved, run)  # the run folder is as far: left alone
    fresh = tmp_path / "fresh-clone" / "ours"
    assert restore_progress(saved, fresh)
    again = Trainer(load_config(None, overrides), fresh)
    assert again.resume() and again.step == 2
    assert json.loads((fresh / "timing.json").read_text())["train_s"] == 12.5
    assert {v.dtype for st in again.opt.state.values() for k, v in st.items() if k != "step"} == {torch.float32}
    again.run(progress=False)
    # The validation before the interruption and the one after it: the pair the plateau check scores.
    assert [p.name for p in validated_checkpoints(fresh)] == ["validated-2.json", "validated-4.json"]
    # The uninterrupted run (a Trainer of its own: building one seeds torch's generator): the moments'
    # rounding changes the weights only a little.
    straight = Trainer(load_config(None, overrides), tmp_path / "straight")
    straight.run(progress=False)
    for (k, a), (_, b) in zip(straight.model.state_dict().items(), again.model.state_dict().items()):
        if a.is_floating_point():
            torch.testing.assert_close(b, a, msg=k, rtol=1e-2, atol=1e-3)
    assert not restore_progress(tmp_path / "nothing-kept", tmp_path / "other")


def test_a_run_recorded_before_its_scene_count_gets_it_read_off_its_training_order(tmp_path):
    """A record entry without ``samples``/``distinct_scenes`` gets both on read-back, written to the record."""
    from pathlib import Path

    from lanegraph.config import config_to_dict
    from lanegraph.data.dataset import SceneGroupedSampler
    from lanegraph.experiments.paper_benchmark import _train
    from lanegraph.experiments.paper_plan import RUNS, PaperSettings, paper_configs, run_config
    from lanegraph.training.trainer import build_train_set

    configs = paper_configs(Path(__file__).resolve().parents[2] / "configs")
    run = next(r for r in RUNS if r.name == "stsu-seed1")
    cfg = run_config(run, configs, smoke=True)
    record = tmp_path / "record"
    record.mkdir()
    older = {"checkpoint": None, "train_s": 9.0, "steps": cfg.optim.steps, "config": config_to_dict(cfg)}
    (record / "training.json").write_text(json.dumps({run.name: older}))
    entry = _train(run, configs, tmp_path / "run", record, PaperSettings(smoke=True), progress=False)
    samples = cfg.optim.steps * cfg.optim.batch_size
    train = build_train_set(cfg)
    order = list(SceneGroupedSampler(train, 1, cfg.data.scenes_at_once, cfg.data.samples_per_scene))
    assert len(order) >= samples  # one epoch holds the schedule: its scenes are those of the order's first samples
    assert entry["samples"] == samples and entry["distinct_scenes"] == len({train.index[i][0] for i in order[:samples]})
    assert json.loads((record / "training.json").read_text())[run.name] == older | {
        "samples": samples, "distinct_scenes": entry["distinct_scenes"]}
    assert not (tmp_path / "run" / run.name).exists()  # nothing trained


def test_a_model_trained_on_another_schedule_is_refused_not_mixed_in(tmp_path):
    """A record (or a finished run folder) from another number of steps: one line naming the file, nothing run."""
    record, out = tmp_path / "record", tmp_path / "run"
    record.mkdir()
    (record / "training.json").write_text(json.dumps({"stsu-seed1": {"checkpoint": None, "train_s": 9.0, "steps": 5}}))
    cmd = [sys.executable, "-m", "lanegraph", "bench", "paper", "--smoke", "--out", str(out), "--record", str(record),
           "--markdown", str(tmp_path / "results.md"), "--json"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode != 0 and res.stdout == ""
    assert res.stderr.strip().count("\n") == 0 and "training.json: stsu-seed1 was trained 5 steps, this run trains 2" in res.stderr
    assert not (out / "stsu-seed1").exists() and not (tmp_path / "results.md").exists()

    (record / "training.json").unlink()
    (out / "stsu-seed1").mkdir(parents=True)
    (out / "stsu-seed1" / "done.json").write_text(json.dumps({"checkpoint": "x.json", "train_s": 9.0, "steps": 5}))
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode != 0 and res.stderr.strip().count("\n") == 0
    assert "done.json: stsu-seed1 was trained 5 steps, this run trains 2" in res.stderr
    assert not (record / "training.json").exists()


def test_a_recorded_run_is_checked_against_the_whole_config_with_later_keys_at_their_defaults(tmp_path):
    import pytest

    from lanegraph.config import config_to_dict, load_config
    from lanegraph.errors import InputError
    from lanegraph.experiments.paper_benchmark import _same_config

    wanted = config_to_dict(load_config(None, ["optim.steps=10"]))
    older = config_to_dict(load_config(None, ["optim.steps=10"]))
    del older["model"]["frozen_stem"]  # recorded before the key existed: its default is what that run had
    _same_config({"steps": 10, "config": older}, wanted, tmp_path / "training.json", "ours", "remedy")
    older["optim"]["lr"] = 1.0
    with pytest.raises(InputError, match=r"training.json: ours was trained with optim.lr=1.0, this run uses"):
        _same_config({"steps": 10, "config": older}, wanted, tmp_path / "training.json", "ours", "remedy")
    with pytest.raises(InputError, match="recorded without its config"):
        _same_config({"steps": 10}, wanted, tmp_path / "training.json", "ours", "remedy")


def test_the_ablation_rows_are_evaluated_at_their_last_step_and_the_main_runs_at_their_best(tmp_path):
    """Run.evaluated picks the checkpoint; a record evaluated by the other rule is refused, not mixed in."""
    from pathlib import Path

    import pytest

    from lanegraph.config import config_to_dict
    from lanegraph.errors import InputError
    from lanegraph.experiments.paper_benchmark import _evaluated_checkpoint, _train
    from lanegraph.experiments.paper_plan import RUNS, PaperSettings, paper_configs, run_config

    assert {r.name for r in RUNS if r.evaluated == "last"} == {r.name for r in RUNS if r.group != "main"}
    main, ablation = RUNS[0], next(r for r in RUNS if r.group == "ablation")
    (tmp_path / "last.json").write_text("{}")
    assert _evaluated_checkpoint(main, tmp_path) == _evaluated_checkpoint(ablation, tmp_path) == tmp_path / "last.json"
    (tmp_path / "best.json").write_text("{}")
    assert _evaluated_checkpoint(main, tmp_path) == tmp_path / "best.json"
    assert _evaluated_checkpoint(ablation, tmp_path) == tmp_path / "last.json"

    configs = paper_configs(Path(__file__).resolve().parents[2] / "configs")
    cfg = run_config(ablation, configs, smoke=True)
    record = tmp_path / "record"
    record.mkdir()
    entry = {"checkpoint": None, "train_s": 9.0, "steps": cfg.optim.steps, "config": config_to_dict(cfg), "samples": 4,
             "distinct_scenes": 2, "evaluated_step": cfg.optim.steps}
    (record / "training.json").write_text(json.dumps({ablation.name: entry}))
    val = {"M-F": 0.5, "Detect": 0.6, "C-F": 0.4}  # recorded without its validation: it is read off the record's log
    (record / f"{ablation.name}-log.jsonl").write_text(json.dumps({"step": 1, "val": {}}) + "\n" +
                                                       json.dumps({"step": 2, "val": val}) + "\n")
    assert _train(ablation, configs, tmp_path / "run", record, PaperSettings(smoke=True), progress=False)["evaluated_step"] == 2
    assert json.loads((record / "training.json").read_text())[ablation.name] == entry | {"evaluated_val": val}
    (record / "training.json").write_text(json.dumps({ablation.name: entry | {"evaluated_step": 1}}))
    with pytest.raises(InputError, match=rf"training.json: {ablation.name} was evaluated at step 1, but its evaluations "
                                         r"are of its last step \(2\)"):
        _train(ablation, configs, tmp_path / "run", record, PaperSettings(smoke=True), progress=False)


def test_the_shipped_checkpoint_is_recognised_by_its_weights(tmp_path):
    import shutil

    from lanegraph.experiments.paper_benchmark import _shipped_now
    from lanegraph.shipped import shipped_checkpoint

    shipped = shipped_checkpoint().with_suffix(".safetensors")
    ours = {"ours": {"checkpoint": str(tmp_path / "ours.json")}}  # the path to evaluate, as _recorded gives it
    assert not _shipped_now({})  # no Ours recorded
    assert not _shipped_now({"ours": {"checkpoint": None}})  # recorded without its weights
    assert not _shipped_now(ours)  # its weights file is gone
    shutil.copyfile(shipped, tmp_path / "ours.safetensors")
    assert _shipped_now(ours)
    with open(tmp_path / "ours.safetensors", "r+b") as f:  # one byte changed: other weights
        f.seek(-1, 2)
        last = f.read(1)
        f.seek(-1, 2)
        f.write(bytes([last[0] ^ 1]))
    assert not _shipped_now(ours)
