"""`lanegraph bench paper --smoke`: the whole comparison pipeline on tiny settings."""

import json
import re
import shutil
import subprocess
import sys

from lanegraph.experiments.edge_outcomes import FRAMES_PER_SEQUENCE


def _table(text: str, header: str) -> list[list[str]]:
    """The rows (cells, stripped) of the Markdown table whose header line starts with ``header``."""
    lines = text.splitlines()
    starts = [k for k, line in enumerate(lines) if line.startswith(header)]
    assert len(starts) == 1, (header, len(starts))
    rows = []
    for line in lines[starts[0] + 2:]:  # past the header and its |---| line
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows


def _check_method_tables(text: str, evals: dict) -> None:
    """The document's two tables of methods show each evaluation's own numbers (%, 2 decimals)."""
    from lanegraph.experiments.paper_benchmark import METHODS, PAPER

    main = _table(text, "| Method | Frames | M-F |")
    assert [(r[0], r[1]) for r in main] == [(m.split("(")[0], m[m.index("(") + 1:-1]) for m in METHODS]
    for row, key in zip(main, METHODS):
        e = evals[key]
        assert row[2:5] == [f"{100 * e[k]:.2f}" for k in ("M-F", "Detect", "C-F")], key
        assert [float(v) for v in row[5:8]] == list(PAPER[key]), key
        assert row[8:] == [f"{100 * x:.2f}" for x in (e["edges"]["C-F"], e["edges"]["C-R"], e["sequence_mean"]["M-F"])]
    behind = _table(text, "| Method | Frames | precision |")
    for row, key in zip(behind, METHODS):
        e = evals[key]
        assert row[2:6] == [f"{100 * e[k]:.2f}" for k in ("mean_precision", "mean_recall", "C-P", "C-R")], key
        assert row[6:] == [f"{100 * e['strict'][k]:.2f}" for k in ("M-F", "Detect", "C-F")], key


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
    _check_method_tables(text, out["evaluations"])
    seed1 = _table(text, "| Method, seed 1 | Frames |")
    assert [r[0] for r in seed1] == ["STSU", "PostMerge", "Ours", "Ours"]  # STETR is trained with one seed
    for row, key in zip(seed1, ("STSU(1)", "PostMerge(3)", "Ours(1)", "Ours(3)")):
        e, e0 = every[key + " seed 1"], every[key]
        assert row[2] == f"{100 * e['M-F']:.2f}" and row[7] == f"{100 * (e['M-F'] - e0['M-F']):+.2f}", key
    ablation = _table(text, "| training | Ours(1) M-F |")
    assert [r[0] for r in ablation] == ["base", "+ frame dropout", "+ masking", "+ offsets", "+ offsets, without the speed-ups"]
    assert ablation[0][2] == f"{100 * every['Ours(3) [base]']['M-F']:.2f}"
    claims = {r[0]: r[1] for r in _table(text, "| claim | holds |")}
    assert claims == {c["claim"]: "yes" if c["holds"] else "**no**" for c in results_json_checks(every)}
    assert "**Smoke run:" in text  # the numbers are flagged as a pipeline check
    # The shipped checkpoint against the run's Ours on val: the real model beats a smoke run's tiny one.
    check = json.loads((record / "shipped-check.json").read_text())
    assert check["sequences"] == 1 and check["beats"] is False
    assert check["shipped"]["Ours(3)"]["M-F"] > check["benchmark"]["Ours(3)"]["M-F"]
    assert check["shipped"]["Ours(1)"]["samples"] == check["benchmark"]["Ours(3)"]["samples"] > 0
    assert check["shipped"]["Ours(1)"] != check["shipped"]["Ours(3)"]
    shipped_rows = _table(text, "| checkpoint | Ours(1) M-F |")
    assert [r[0] for r in shipped_rows] == ["this run's Ours", "shipped"]
    assert shipped_rows[1][1:3] == [f"{100 * check['shipped'][k]['M-F']:.2f}" for k in ("Ours(1)", "Ours(3)")]
    assert "does **not** beat the shipped checkpoint" in text
    # The main runs' plateau check: a smoke run validates at its end only, so there is no pair to score again.
    from lanegraph.experiments.paper_benchmark import RUNS

    plateau = json.loads((record / "plateau-check.json").read_text())
    assert list(plateau) == [r.name for r in RUNS if r.group == "main"] == ["stsu-seed1", "stsu", "ours-seed1", "ours", "stetr"]
    assert all("its only validation is at step 2" in c["unavailable"] for c in plateau.values())
    rows = {r[0]: r for r in _table(text, "| run | steps | samples |")}
    assert rows["stsu"][7].startswith("not measured: its only validation is at step 2") and rows["ours-ablation0"][7] == "–"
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
    row = _table(text, "| road | sequence |")[0]
    assert row[1] == cases[0]["sequence"] and row[3] == cases[0]["sample_id"]
    # What each method's predicted edges are: every method and the second seed's, on the frames tallied.
    # Each is tallied right after its run's evaluation (the record's order), the document in the methods' order.
    edges = json.loads((record / "results.json").read_text())["edge_outcomes"]
    assert list(edges) == ["STSU(1)", "STSU(1) seed 1", "PostMerge(3)", "PostMerge(3) seed 1", "STETR(3)", "Ours(3)",
                           "Ours(3) seed 1"]
    assert json.loads((record / "edge-outcomes.json").read_text()) == edges
    assert all(e["samples"] == min(FRAMES_PER_SEQUENCE, out["evaluations"]["STSU(1)"]["samples"]) for e in edges.values())
    rows = {r[0]: r for r in _table(text, "| method | samples | edges scored |")}
    assert list(rows) == list(edges) and rows["Ours(3)"][2] == str(edges["Ours(3)"]["predicted"] - edges["Ours(3)"]["inside"])
    # What PostMerge(3) does to the lanes it extends, measured on the same frames with STSU's weights.
    extensions = json.loads((record / "postmerge-extensions.json").read_text())
    assert json.loads((record / "results.json").read_text())["postmerge_extensions"] == extensions
    assert 0 < extensions["samples"] <= edges["PostMerge(3)"]["samples"] and extensions["lanes"] >= extensions["extended"] >= 0
    assert "## What PostMerge does to the lanes it extends" in text
    # The kinds of road of the validation that chose the checkpoints beside the test's (one sequence each here).
    split_rows = {r[0]: r[1] for r in _table(text, "| sequences | all |")}
    assert split_rows == {"validation": "1", "test": "1"}
    # Seed 0's Ours with two future frames inside the trained offsets: its two windows, every test frame.
    future = json.loads((record / "future-frames.json").read_text())
    assert future["spacing_s"] == 1.5 and future["Ours(p0,f2)"]["samples"] == every["Ours(p0,f2)"]["samples"]
    assert future["Ours(p0,f1)"] != every["Ours(p0,f1)"]  # other frames: 1.5 s from the reference, not 2 s
    rows = _table(text, "| frames apart | Ours(p0,f1) M-F |")
    assert [r[0] for r in rows] == ["2 s (the test's)", "1.5 s"] and rows[1][2] == f"{100 * future['Ours(p0,f2)']['M-F']:.2f}"
    # Every stage's time is in the total, the drawing, the edge tally and PostMerge's extensions included.
    assert sec["evaluate"] >= failures["eval_s"] + sum(e["eval_s"] for e in edges.values()) + extensions["eval_s"] \
        + future["eval_s"] > 0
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


def results_json_checks(evals: dict) -> list[dict]:
    from lanegraph.experiments.paper_benchmark import paper_checks

    return paper_checks(evals, resamples=10)  # holds and numbers do not depend on the resamples


def _fake_evaluations():
    """Evaluations of known order: lower noise scores higher on every metric."""
    import dataclasses

    from lanegraph.experiments.paper_benchmark import _metrics
    from lanegraph.experiments.speed import random_lane_graphs
    from lanegraph.metrics.score import score_graphs

    def ev(noise_m, edge_scale=1.0):
        gts, _ = random_lane_graphs(16, lanes=6, seed=2)
        _, preds = random_lane_graphs(16, lanes=6, seed=2, noise_m=noise_m)
        preds = [dataclasses.replace(g, edge_scores=edge_scale * g.edge_scores) for g in preds]
        name = lambda graphs: [dataclasses.replace(g, sample_id=f"seq{k % 4}/{k}") for k, g in enumerate(graphs)]
        return _metrics(score_graphs(name(gts), name(preds), per_sequence=True))

    # STETR keeps fewer edges than STSU (all scores halved), so fewer connections are found: a failing claim.
    evals = {"STSU(1)": ev(1.0), "PostMerge(3)": ev(0.9), "STETR(3)": ev(1.0, edge_scale=0.5)}
    for p in range(3):
        for f in range(3):
            evals[f"Ours(p{p},f{f})"] = ev(0.6 - 0.1 * f - 0.02 * p)
    evals["Ours(1)"], evals["Ours(3)"] = evals["Ours(p0,f0)"], evals["Ours(p1,f1)"]
    return evals


def test_claims_are_checked_with_their_intervals_and_hand_written_prose_is_kept():
    from pathlib import Path

    from lanegraph.experiments.paper_benchmark import (
        HAND_WRITTEN,
        hand_written_part,
        paper_checks,
        results_markdown,
    )

    evals = _fake_evaluations()
    checks = {c["claim"]: c for c in paper_checks(evals, resamples=200)}
    assert checks["Ours(3) > Ours(1) > STSU(1) in M-F"]["holds"]
    assert not checks["STETR(3) > STSU(1) in C-F"]["holds"]
    assert checks["in the ablation, adding future frames raises M-F"]["holds"]
    stetr = checks["STETR(3) > STSU(1) in C-F"]["comparisons"][0]
    assert stetr["difference"] < 0 and stetr["bootstrap"]["low"] <= stetr["difference"] <= stetr["bootstrap"]["high"]
    assert len(checks["in the ablation, adding future frames raises M-F"]["comparisons"]) == 6
    result = {"evaluations": evals, "speed": {}, "trained": {"stsu": {"steps": 1, "train_s": 60.0}},
              "settings": {"smoke": False, "eval_split": "test", "eval_limit": 4, "spacing_s": 2.0, "speed_repeats": 15}, "out_dir": "run",
              "seconds": {"total": 100.0, "train": 60.0, "evaluate": 30.0, "speed": 10.0}}
    text = results_markdown(result, "lanegraph bench paper", Path("docs/img/ablation.png"))
    _check_method_tables(text, evals)
    assert "Smoke run" not in text
    full = paper_checks(evals)  # as the document computes them (2,000 resamples, fixed seed)
    findings = _table(text, "| claim | holds |")
    assert findings == [[c["claim"], "yes" if c["holds"] else "**no**", f"seed 0: {'yes' if c['holds'] else 'no'}",
                         "yes" if c["settled"] else "no", c["numbers"]] for c in full]
    assert findings[3][:2] == ["STETR(3) > STSU(1) in C-F", "**no**"] and findings[0][1] == "yes"
    assert findings[0][4] == " / ".join(f"{100 * evals[k]['M-F']:.2f}" for k in ("Ours(3)", "Ours(1)", "STSU(1)"))
    # One row per comparison: the difference, its interval and whether it is settled, in points.
    rows = _table(text, "| comparison | metric | margin |")
    comparisons = [r for c in full for r in c["comparisons"]]
    assert len(rows) == len(comparisons) == 18  # the paper's 11, then sequence means, C-F (edges) and the target
    for row, r in zip(rows, comparisons):
        b = r["bootstrap"]
        assert row[:3] == [f"{r['a']} − {r['b']}", r["metric"], f"{100 * r['margin']:g}"]
        assert row[3] == f"{100 * r['difference']:+.2f}" and row[4] == f"[{100 * b['low']:+.2f}, {100 * b['high']:+.2f}]"
        assert row[5] == f"{100 * b['above_margin']:.0f} %"
        lo, hi, m = 100 * b["low"], 100 * b["high"], 100 * r["margin"]
        assert row[6] == ("yes, holds" if lo > m else "yes, fails" if hi < m else "no")
    stetr_row = rows[[k for k, r in enumerate(comparisons) if r["a"] == "STETR(3)"][0]]
    assert stetr_row[:3] == ["STETR(3) − STSU(1)", "C-F", "0"] and float(stetr_row[3]) < 0
    assert re.search(r"paired bootstrap over the (\d+) test sequences", text).group(1) == "4"
    edges = checks["STETR(3) > STSU(1) in C-F (edges)"]["comparisons"][0]
    assert edges["difference"] == evals["STETR(3)"]["edges"]["C-F"] - evals["STSU(1)"]["edges"]["C-F"]
    assert edges["bootstrap"]["low"] <= edges["difference"] <= edges["bootstrap"]["high"]
    assert hand_written_part(text) == "" and HAND_WRITTEN not in text
    prose = f"{HAND_WRITTEN}\n\n## Why STETR trails\n\nMeasured: ...\n"
    assert hand_written_part(text + "\n" + prose) == "\n" + prose


def test_a_claim_holds_only_if_it_holds_on_both_seeds_and_stetr_stands_in_both_pairings():
    from lanegraph.experiments.paper_benchmark import paper_checks

    evals = _fake_evaluations()
    one_seed = {c["claim"]: c for c in paper_checks(evals, resamples=50)}
    for key in ("STSU(1)", "PostMerge(3)", "Ours(1)", "Ours(3)") + tuple(f"Ours(p{p},f{f})" for p in range(3) for f in range(3)):
        evals[key + " seed 1"] = evals[key]
    # Seed 1 of Ours(3) falls behind its Ours(1): the M-F ordering then fails on that seed, hence overall.
    evals["Ours(3) seed 1"] = evals["Ours(p1,f1) seed 1"] = evals["STSU(1)"]
    checks = {c["claim"]: c for c in paper_checks(evals, resamples=50)}
    order = checks["Ours(3) > Ours(1) > STSU(1) in M-F"]
    assert one_seed["Ours(3) > Ours(1) > STSU(1) in M-F"]["holds"]
    assert order["by_seed"] == {"seed 0": True, "seed 1": False} and order["holds"] is False
    assert {r["seed"] for r in order["comparisons"]} == {"seed 0", "seed 1"}
    assert order["comparisons"][2]["a"] == "Ours(3) seed 1" and "seed 1: " in order["numbers"]
    stetr = checks["STETR(3) > STSU(1) in C-F"]  # one STETR model, compared with both STSU seeds
    assert [(r["a"], r["b"]) for r in stetr["comparisons"]] == [("STETR(3)", "STSU(1)"), ("STETR(3)", "STSU(1) seed 1")]
    # A verdict that holds on both seeds is settled only if every interval of both clears the margin.
    pm = checks["PostMerge(3) ≥ STSU(1) in M-F"]
    assert pm["settled"] == all(r["bootstrap"]["low"] > r["margin"] for r in pm["comparisons"]) or not pm["holds"]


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


def test_the_full_run_gives_every_main_model_12000_samples_from_600_scenes_and_the_ablation_one_budget():
    from pathlib import Path

    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset, SceneGroupedSampler
    from lanegraph.data.synthetic_splits import benchmark_sequences
    from lanegraph.config import config_to_dict
    from lanegraph.experiments.paper_benchmark import ABLATION_ROWS, RUNS, paper_configs, run_config

    configs = paper_configs(Path(__file__).resolve().parents[2] / "configs")  # the repository's configs/
    cfgs = {run.name: run_config(run, configs) for run in RUNS}
    main = [r.name for r in RUNS if r.group == "main"]
    assert sorted(main) == ["ours", "ours-seed1", "stetr", "stsu", "stsu-seed1"]
    for name in main:
        c = cfgs[name]
        assert c.optim.steps * c.optim.batch_size >= 12_000 and c.val_every == c.optim.steps // 4, name
        # The scenes the first 12,000 samples of the order visit (read off the order, nothing built).
        train = LaneGraphDataset(benchmark_sequences("train"), FrameSampling(0, 0))
        order = list(SceneGroupedSampler(train, c.seed, c.data.scenes_at_once, c.data.samples_per_scene))
        assert len({train.index[i][0] for i in order[:12_000]}) >= 600, name
        assert c.data.val_limit is None and c.data.val_frames_per_sequence, name  # all 50 val sequences
    assert len({(c.optim.lr, c.optim.batch_size, c.optim.warmup_steps, c.optim.steps) for n, c in cfgs.items()
                if n in main}) == 1
    assert {cfgs[n].seed for n in main} == {0, 1}
    ablation = [cfgs[r.name] for r in RUNS if r.group == "ablation"]
    assert len(ablation) == len(ABLATION_ROWS) == 4
    assert {c.optim.steps * c.optim.batch_size for c in ablation} == {6000}
    flags = [(c.data.random_frames, c.model.mask_unseen, c.data.window_s) for c in ablation]
    assert flags == [(False, False, 2.0), (True, False, 2.0), (True, True, 2.0), (True, True, 3.0)]
    assert flags[-1] == (cfgs["ours"].data.random_frames, cfgs["ours"].model.mask_unseen, cfgs["ours"].data.window_s)
    # The speed check: the last ablation row with the speed-ups off, nothing else changed.
    check = [r for r in RUNS if r.group == "speed check"]
    assert len(check) == 1
    slow, fast = config_to_dict(cfgs[check[0].name]), config_to_dict(ablation[-1])
    assert (slow["model"]["frozen_stem"], slow["model"]["attention_dropout"]) == (False, None)
    assert (fast["model"]["frozen_stem"], fast["model"]["attention_dropout"]) == (True, 0.0)
    slow["model"].update(frozen_stem=True, attention_dropout=0.0)
    assert slow == fast


def test_road_breakdown_sums_the_sequences_of_each_kind():
    from pathlib import Path

    from lanegraph.experiments.paper_benchmark import results_markdown, road_breakdown
    from lanegraph.metrics.edges import summarize_edge_counters
    from lanegraph.metrics.stsu import summarize_counters

    evals = _fake_evaluations()
    kinds = {"seq0": {"layout": "grid", "left_hand": False, "rolling": True},
             "seq1": {"layout": "grid", "left_hand": True, "rolling": False},
             "seq2": {"layout": "roundabout", "left_hand": False, "rolling": False},
             "seq3": {"layout": "roundabout", "left_hand": False, "rolling": False}}
    rows = {r["group"]: r for r in road_breakdown(evals, kinds, "M-F")}
    assert "corridor" not in rows  # no sequence of that kind: no row
    assert rows["all"]["sequences"] == 4 and rows["all"]["samples"] == evals["STSU(1)"]["samples"]
    for key in ("STSU(1)", "Ours(3)"):
        assert abs(rows["all"]["values"][key] - evals[key]["M-F"]) < 1e-12
        alone = summarize_counters(evals[key]["per_sequence"]["seq0"])["M-F"]
        assert rows["rolling terrain"]["values"][key] == alone and rows["rolling terrain"]["sequences"] == 1
    assert rows["city grid"]["sequences"] == 2 and rows["left-hand traffic"]["sequences"] == 1
    # An evaluation without per-sequence counters is left out of the breakdown, not guessed.
    del evals["STETR(3)"]["per_sequence"], evals["STETR(3)"]["per_sequence_edges"]
    assert "STETR(3)" not in road_breakdown(evals, kinds, "C-F")[0]["values"]
    assert "STETR(3)" not in road_breakdown(evals, kinds, "C-F (edges)")[0]["values"]
    result = {"evaluations": evals, "speed": {}, "trained": {}, "road_kinds": kinds,
              "settings": {"smoke": False, "eval_split": "test", "eval_limit": 4, "spacing_s": 2.0, "speed_repeats": 15}, "out_dir": "run",
              "seconds": {"total": 1.0, "train": 0.0, "evaluate": 1.0, "speed": 0.0}}
    text = results_markdown(result, "lanegraph bench paper", Path("docs/img/ablation.png"))
    from lanegraph.experiments.paper_benchmark import METHODS

    for metric in ("M-F", "C-F", "C-F (edges)"):
        table = _table(text, f"| {metric} (%) | sequences | samples | " + " | ".join(METHODS) + " |")
        want = road_breakdown(evals, kinds, metric)
        assert [r[0] for r in table] == [r["group"] for r in want]
        assert [r[0] for r in table] == ["all", "city grid", "roundabout", "flat ground", "rolling terrain",
                                         "right-hand traffic", "left-hand traffic"]
        for row, r in zip(table, want):
            assert row[1:3] == [str(r["sequences"]), str(r["samples"])]
            assert row[3:] == [f"{100 * r['values'][k]:.2f}" if k in r["values"] else "–" for k in METHODS]
            assert row[3 + METHODS.index("STETR(3)")] == "–"  # no per-sequence counters: not guessed
        rolling = table[4]
        alone = (summarize_edge_counters(evals["STSU(1)"]["per_sequence_edges"]["seq0"])["C-F"] if metric == "C-F (edges)"
                 else summarize_counters(evals["STSU(1)"]["per_sequence"]["seq0"])[metric])
        assert rolling[1] == "1" and rolling[3] == f"{100 * alone:.2f}"
    # No method was trained with a second seed: no seed-1 table.
    assert ", seed 1 | sequences" not in text


def test_road_breakdown_counts_real_edges_and_keeps_the_seeds_apart():
    from pathlib import Path

    import numpy as np

    from lanegraph.experiments.paper_benchmark import METHODS, results_markdown, road_breakdown
    from lanegraph.metrics.edges import summarize_edge_counters

    evals = _fake_evaluations()
    # Seed 1 of two methods only; its STSU keeps half the edge scores (fewer edges), so it differs from seed 0.
    evals["STSU(1) seed 1"], evals["Ours(3) seed 1"] = evals["STETR(3)"], evals["Ours(p0,f0)"]
    kinds = {f"seq{k}": {"layout": "grid" if k < 2 else "corridor", "left_hand": False, "rolling": False} for k in range(4)}
    rows = {r["group"]: r for r in road_breakdown(evals, kinds, "C-F (edges)", " seed 1")}
    assert set(rows["all"]["values"]) == {"STSU(1)", "Ours(3)"}  # the other methods have no seed 1
    assert abs(rows["all"]["values"]["STSU(1)"] - evals["STETR(3)"]["edges"]["C-F"]) < 1e-3
    grid = summarize_edge_counters(np.sum([evals["Ours(p0,f0)"]["per_sequence_edges"][f"seq{k}"] for k in (0, 1)], axis=0))
    assert rows["city grid"]["values"]["Ours(3)"] == grid["C-F"] and rows["city grid"]["sequences"] == 2
    seed0 = {r["group"]: r for r in road_breakdown(evals, kinds, "C-F (edges)")}
    assert seed0["all"]["values"]["STSU(1)"] != rows["all"]["values"]["STSU(1)"]
    result = {"evaluations": evals, "speed": {}, "trained": {}, "road_kinds": kinds,
              "settings": {"smoke": False, "eval_split": "test", "eval_limit": 4, "spacing_s": 2.0, "speed_repeats": 15}, "out_dir": "run",
              "seconds": {"total": 1.0, "train": 0.0, "evaluate": 1.0, "speed": 0.0}}
    text = results_markdown(result, "lanegraph bench paper", Path("docs/img/ablation.png"))
    for metric in ("M-F", "C-F (edges)"):
        table = _table(text, f"| {metric} (%), seed 1 | sequences | samples | " + " | ".join(METHODS) + " |")
        want = road_breakdown(evals, kinds, metric, " seed 1")
        assert [r[0] for r in table] == [r["group"] for r in want] == ["all", "city grid", "corridor", "flat ground",
                                                                      "right-hand traffic"]
        for row, r in zip(table, want):
            assert row[3:] == [f"{100 * r['values'][k]:.2f}" if k in r["values"] else "–" for k in METHODS]
            assert row[3 + METHODS.index("PostMerge(3)")] == "–"
    assert "| C-F (%), seed 1 |" not in text  # STSU's C-F: the first seed only


def test_evaluations_from_before_a_metric_leave_its_claims_unmeasured():
    """An older record (no C-F (edges), no sequence means) still makes a document: those claims say so."""
    from lanegraph.experiments.paper_benchmark import paper_checks

    old = {k: {kk: vv for kk, vv in e.items() if kk not in ("edges", "sequence_mean", "per_sequence_edges")}
           for k, e in _fake_evaluations().items()}
    checks = {c["claim"]: c for c in paper_checks(old, resamples=20)}
    assert checks["STETR(3) > STSU(1) in C-F (edges)"]["holds"] is None
    assert checks["STETR(3) > STSU(1) in C-F (edges)"]["comparisons"][0]["bootstrap"] is None
    assert checks["STETR(3) > STSU(1) in C-F (edges)"]["numbers"] == "– vs –"
    # Mean over sequences needs only the per-sequence STSU counters, which older records have.
    assert checks["Ours(3) > Ours(1) > STSU(1) in M-F (sequence mean)"]["holds"] is not None
    assert checks["Ours(3) > Ours(1) > STSU(1) in M-F"]["holds"] is True


def test_the_sequence_mean_bootstrap_is_a_mean_of_the_sequences_own_m_f():
    from lanegraph.experiments.paper_benchmark import SEQ_MEAN, _bootstrap_input
    from lanegraph.metrics.stsu import summarize_counters

    e = _fake_evaluations()["STSU(1)"]
    per, summarize, key = _bootstrap_input(e, SEQ_MEAN)
    total = [sum(c) for c in zip(*per.values())]
    own = [summarize_counters(c)["M-F"] for c in e["per_sequence"].values()]
    assert summarize(total)[key] == __import__("pytest").approx(sum(own) / len(own))
    assert summarize(total)[key] == __import__("pytest").approx(e["sequence_mean"]["M-F"])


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


def test_the_future_frame_section_compares_each_spacing_on_the_same_sequences():
    from lanegraph.experiments.paper_benchmark import future_frame_lines

    evals = _fake_evaluations()
    future = {"spacing_s": 1.5, "Ours(p0,f1)": evals["Ours(p1,f1)"], "Ours(p0,f2)": evals["Ours(p0,f0)"], "eval_s": 1.0}
    lines = future_frame_lines(future, evals, resamples=50)
    rows = [[c.strip() for c in l.strip("|").split("|")] for l in lines if l.startswith("| 2 s") or l.startswith("| 1.5 s")]
    # At 2 s the fake f2 has less noise than f1 (ahead); in the 1.5 s row f2 is the noisier (behind).
    assert [r[0] for r in rows] == ["2 s (the test's)", "1.5 s"]
    assert rows[0][3].startswith("+") and rows[1][3].startswith("-")
    assert rows[1][1] == f"{100 * evals['Ours(p1,f1)']['M-F']:.2f}"
    assert future_frame_lines(None, evals) == []
    assert "Not measured: gone" in future_frame_lines({"unavailable": "gone"}, evals)[-1]


def test_the_split_composition_counts_each_kind_of_road_in_both_splits():
    from lanegraph.experiments.paper_benchmark import ROAD_GROUPS, split_composition_lines

    kind = lambda layout, rolling=False, left=False: {"layout": layout, "rolling": rolling, "left_hand": left}
    val = {"a": kind("grid"), "b": kind("corridor", rolling=True), "c": kind("roundabout", left=True)}
    test = {"d": kind("grid"), "e": kind("grid", rolling=True)}
    lines = split_composition_lines(val, test)
    header = [c.strip() for c in lines[2].strip("|").split("|")]
    rows = {r[0]: dict(zip(header[1:], map(int, r[1:]))) for r in
            ([c.strip() for c in l.strip("|").split("|")] for l in lines[4:6])}
    assert header[1:] == [label for label, _ in ROAD_GROUPS]
    assert rows["validation"] == {"all": 3, "city grid": 1, "corridor": 1, "roundabout": 1, "flat ground": 2,
                                  "rolling terrain": 1, "right-hand traffic": 2, "left-hand traffic": 1}
    assert rows["test"]["city grid"] == 2 and rows["test"]["roundabout"] == 0 and rows["test"]["rolling terrain"] == 1
    assert lines[-1] == "" and split_composition_lines(None, test) == []


def test_each_comparison_is_shown_on_both_seeds_with_their_spread():
    from lanegraph.experiments.paper_benchmark import paper_checks, seed_spread_lines

    evals = _fake_evaluations()
    assert seed_spread_lines(paper_checks(evals, resamples=10)) == []  # one seed: nothing side by side
    seed1 = _fake_evaluations()
    seed1["Ours(3)"] = seed1["Ours(p0,f0)"]  # on seed 1 Ours(3) is no better than Ours(1)
    for key in ("STSU(1)", "PostMerge(3)", "Ours(1)", "Ours(3)") + tuple(f"Ours(p{p},f{f})" for p in range(3) for f in range(3)):
        evals[key + " seed 1"] = seed1[key]
    lines = seed_spread_lines(paper_checks(evals, resamples=10))
    rows = {(r[0], r[1]): r for r in ([c.strip() for c in l.strip("|").split("|")] for l in lines if l.startswith("| "))}
    d0 = 100 * (evals["Ours(3)"]["M-F"] - evals["Ours(1)"]["M-F"])
    assert rows[("Ours(3) − Ours(1)", "M-F")][3:] == [f"{d0:+.2f}", "+0.00", f"{abs(d0):.2f}"]
    assert ("STETR(3) − STSU(1)", "C-F") in rows  # STETR's one model in both pairings
