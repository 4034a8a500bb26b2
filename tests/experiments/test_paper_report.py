"""docs/results.md from a record: the claims' tables, the later stages' sections, the hand-written part kept."""

import re

from paper_evaluations import markdown_table, check_method_tables, fake_evaluations


def test_claims_are_checked_with_their_intervals_and_hand_written_prose_is_kept():
    from pathlib import Path

    from lanegraph.experiments.paper_claims import paper_checks
    from lanegraph.experiments.paper_report import HAND_WRITTEN, hand_written_part, results_markdown

    evals = fake_evaluations()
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
    check_method_tables(text, evals)
    assert "Smoke run" not in text
    full = paper_checks(evals)  # as the document computes them (2,000 resamples, fixed seed)
    findings = markdown_table(text, "| claim | holds |")
    assert findings == [[c["claim"], "yes" if c["holds"] else "**no**", f"seed 0: {'yes' if c['holds'] else 'no'}",
                         "yes" if c["settled"] else "no", c["numbers"]] for c in full]
    assert findings[3][:2] == ["STETR(3) > STSU(1) in C-F", "**no**"] and findings[0][1] == "yes"
    assert findings[0][4] == " / ".join(f"{100 * evals[k]['M-F']:.2f}" for k in ("Ours(3)", "Ours(1)", "STSU(1)"))
    # One row per comparison: the difference, its interval and whether it is settled, in points.
    rows = markdown_table(text, "| comparison | metric | margin |")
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


def test_the_future_frame_section_compares_each_spacing_on_the_same_sequences_for_each_seed():
    from lanegraph.experiments.paper_report import future_frame_lines

    evals = fake_evaluations()
    seed1 = fake_evaluations()
    # Seed 1 at 2 s: its f2 the noisier of the two (behind).
    evals["Ours(p0,f1) seed 1"], evals["Ours(p0,f2) seed 1"] = seed1["Ours(p0,f2)"], seed1["Ours(p2,f0)"]
    future = {"seed 0": {"spacing_s": 1.5, "Ours(p0,f1)": evals["Ours(p1,f1)"], "Ours(p0,f2)": evals["Ours(p0,f0)"],
                         "eval_s": 1.0},
              "seed 1": {"spacing_s": 1.5, "Ours(p0,f1)": seed1["Ours(p0,f0)"], "Ours(p0,f2)": seed1["Ours(p1,f2)"],
                         "eval_s": 1.0}}
    lines = future_frame_lines(future, evals, resamples=50)
    rows = [[c.strip() for c in l.strip("|").split("|")] for l in lines if l.startswith(("| seed 0 |", "| seed 1 |"))]
    assert [r[:2] for r in rows] == [["seed 0", "2 s (the test's)"], ["seed 0", "1.5 s"], ["seed 1", "2 s (the test's)"],
                                     ["seed 1", "1.5 s"]]
    # Seed 0: at 2 s the fake f2 has less noise than f1 (ahead); at 1.5 s it is the noisier (behind). Seed 1: the
    # other way round, each from its own seed's evaluations.
    assert [r[4][0] for r in rows] == ["+", "-", "-", "+"]
    assert rows[1][2] == f"{100 * evals['Ours(p1,f1)']['M-F']:.2f}"
    assert rows[2][3] == f"{100 * evals['Ours(p0,f2) seed 1']['M-F']:.2f}"
    assert future_frame_lines(None, evals) == [] and future_frame_lines({}, evals) == []
    assert "Not measured: seed 0 (gone)" in future_frame_lines({"seed 0": {"unavailable": "gone"}}, evals)[-1]
    one = future_frame_lines({"seed 0": future["seed 0"], "seed 1": {"unavailable": "gone"}}, evals, resamples=50)
    assert sum(l.startswith("| seed 0 |") for l in one) == 2 and one[-1] == "Not measured: seed 1 (gone)."


def test_the_split_composition_counts_each_kind_of_road_in_both_splits():
    from lanegraph.experiments.paper_plan import ROAD_GROUPS
    from lanegraph.experiments.paper_report import split_composition_lines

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
    from lanegraph.experiments.paper_claims import paper_checks
    from lanegraph.experiments.paper_report import seed_spread_lines

    evals = fake_evaluations()
    assert seed_spread_lines(paper_checks(evals, resamples=10)) == []  # one seed: nothing side by side
    seed1 = fake_evaluations()
    seed1["Ours(3)"] = seed1["Ours(p0,f0)"]  # on seed 1 Ours(3) is no better than Ours(1)
    for key in ("STSU(1)", "PostMerge(3)", "Ours(1)", "Ours(3)") + tuple(f"Ours(p{p},f{f})" for p in range(3) for f in range(3)):
        evals[key + " seed 1"] = seed1[key]
    lines = seed_spread_lines(paper_checks(evals, resamples=10))
    rows = {(r[0], r[1]): r for r in ([c.strip() for c in l.strip("|").split("|")] for l in lines if l.startswith("| "))}
    d0 = 100 * (evals["Ours(3)"]["M-F"] - evals["Ours(1)"]["M-F"])
    assert rows[("Ours(3) − Ours(1)", "M-F")][3:] == [f"{d0:+.2f}", "+0.00", f"{abs(d0):.2f}"]
    assert ("STETR(3) − STSU(1)", "C-F") in rows  # STETR's one model in both pairings


def test_the_steadiness_section_shows_each_seed_and_skips_records_without_it():
    from lanegraph.experiments.paper_report import stability_lines

    evals = fake_evaluations()
    assert stability_lines(evals) == []  # a record from before the stability measures
    for k, key in enumerate(("STSU(1)", "Ours(3)")):
        evals[key] = evals[key] | {"stability": {"chamfer_m": 0.7 + 0.01 * k, "flicker": 0.25 - 0.05 * k,
                                                 "edge_flips": 0.02, "frame_pairs": 2000, "matched_lanes": 10}}
    evals["STSU(1) seed 1"] = evals["STSU(1)"] | {"stability": evals["STSU(1)"]["stability"] | {"flicker": 0.125}}
    lines = stability_lines(evals)
    assert "2,000 pairs" in "\n".join(lines) and "seed 0 / seed 1" in "\n".join(lines)
    rows = markdown_table("\n".join(lines), "| Method | Frames | M-F (seed 0 / seed 1) | Chamfer (m) |")
    mf = lambda key: f"{100 * evals[key]['M-F']:.2f}"
    assert rows == [["STSU", "1", f"{mf('STSU(1)')} / {mf('STSU(1) seed 1')}", "0.70 / 0.70", "25.0 % / 12.5 %", "2.0 % / 2.0 %"],
                    ["Ours", "3", f"{mf('Ours(3)')} / –", "0.71 / –", "20.0 % / –", "2.0 % / –"]]


def test_timings_from_two_machines_name_each_row_s_machine():
    from lanegraph.experiments.paper_report import speed_lines

    settings = {"smoke": False, "speed_repeats": 15}
    one = {"stsu": {"ms_per_output": {"recompute": {"1": 80.0}}, "machine": "CPU A"}}
    lines = speed_lines(one, settings)
    assert "timed on CPU A)" in lines[1] and markdown_table("\n".join(lines), "| model | way |") == [
        ["stsu", "recompute", "80.0", "–", "–"]]
    two = one | {"ours": {"ms_per_output": {"recompute": {"1": 90.0, "3": 100.0}}}}  # recorded before machines were
    lines = speed_lines(two, settings)
    assert "timed on several machines: the speed table names each model's)" in lines[1]
    rows = markdown_table("\n".join(lines), "| model | way |")
    assert rows == [["stsu", "recompute", "80.0", "–", "–", "CPU A"], ["ours", "recompute", "90.0", "100.0", "–", "not recorded"]]
    assert speed_lines({}, settings)[1].endswith("timed on the machine that ran it)")


def test_each_ablation_row_shows_its_change_from_the_row_above_with_an_interval():
    from lanegraph.experiments.paper_claims import difference_interval
    from lanegraph.experiments.paper_plan import ABLATION_ROWS, WITHOUT_SPEEDUPS
    from lanegraph.experiments.paper_report import training_ablation_lines

    evals = fake_evaluations()
    trained = {"ours-ablation0": {"steps": 3000}, "ours-ablation1": {"steps": 3000}}
    assert training_ablation_lines(evals, trained) == []  # no ablation row evaluated yet
    labels = [r[0] for r in ABLATION_ROWS] + [WITHOUT_SPEEDUPS]
    # base, + frame dropout and + offsets evaluated; + masking (between them) not yet.
    for label, (one, three) in zip((labels[0], labels[1], labels[3]),
                                   (("Ours(p0,f0)", "Ours(p0,f0)"), ("Ours(p0,f1)", "Ours(p1,f1)"), ("Ours(p0,f0)", "Ours(p2,f2)"))):
        evals[f"Ours(1) [{label}]"], evals[f"Ours(3) [{label}]"] = evals[one], evals[three]
    text = "\n".join(training_ablation_lines(evals, trained))
    assert "6000 samples" in text and "Every row is one training" not in text  # one seed of the main runs
    rows = markdown_table(text, "| training |")
    assert [r[0] for r in rows] == [labels[0], labels[1], labels[3]]
    assert rows[0][-3:] == ["", "", ""]  # the base has no row above it
    boot = difference_interval(evals["Ours(p1,f1)"], evals["Ours(p0,f0)"], "M-F")
    d = evals["Ours(p1,f1)"]["M-F"] - evals["Ours(p0,f0)"]["M-F"]
    assert d > 0 and rows[1][7] == f"{100 * d:+.2f} [{100 * boot['low']:+.2f}, {100 * boot['high']:+.2f}]"
    one = evals["Ours(p0,f1)"]["M-F"] - evals["Ours(p0,f0)"]["M-F"]
    assert rows[1][6].startswith(f"{100 * one:+.2f} [")
    assert rows[1][8].startswith(f"{100 * (evals['Ours(p1,f1)']['edges']['C-F'] - evals['Ours(p0,f0)']['edges']['C-F']):+.2f} [")
    assert rows[2][-3:] == ["–", "–", "–"]  # + offsets' row above (+ masking) is not evaluated: no comparison across two changes
    evals["Ours(3) seed 1"] = evals["Ours(p0,f1)"]
    text = "\n".join(training_ablation_lines(evals, trained))
    spread = abs(evals["Ours(p1,f1)"]["M-F"] - evals["Ours(p0,f1)"]["M-F"])
    assert f"differ by {100 * spread:.2f} points of M-F" in text


def test_a_last_step_checkpoint_without_its_validation_takes_it_from_the_log(tmp_path):
    import json

    from lanegraph.experiments.paper_report import evaluated_validation, training_log, validation_summary

    log = tmp_path / "log.jsonl"
    rows = [{"step": 10, "loss": 3.0}, {"step": 10, "val": {"M-F": 0.4, "Detect": 0.5, "C-F": 0.3}},
            {"step": 20, "val": {"M-F": 0.45, "Detect": 0.55, "C-F": 0.35}}]
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    summary = validation_summary(log, {"evaluated_step": 20, "evaluated_val": None})
    assert summary["evaluated_val"] == rows[2]["val"] and summary["last"]["step"] == 20
    assert abs(summary["last_change"] - 0.05) < 1e-12
    kept = {"M-F": 0.9, "Detect": 0.9, "C-F": 0.9}  # what the checkpoint recorded wins over the log
    assert validation_summary(log, {"evaluated_step": 10, "evaluated_val": kept})["evaluated_val"] == kept
    assert validation_summary(log, {"evaluated_step": 30, "evaluated_val": None})["evaluated_val"] is None
    assert evaluated_validation(None, 20, training_log(tmp_path / "no-log.jsonl")[1]) is None  # a run whose log is gone
    assert evaluated_validation(None, 20, training_log(log)[1]) == rows[2]["val"]


def test_the_shipped_section_says_whether_this_run_s_ours_is_shipped_now():
    from lanegraph.experiments.paper_report import shipped_check_lines

    scores = {"M-F": 0.6, "Detect": 0.7, "C-F": 0.5}
    check = {"split": "val", "sequences": 50, "beats": True,
             "benchmark": {"Ours(1)": scores, "Ours(3)": scores},
             "shipped": {"Ours(1)": {**scores, "M-F": 0.5}, "Ours(3)": {**scores, "M-F": 0.55}}}
    replaced = "\n".join(shipped_check_lines(check, shipped_now=True))
    assert "is the shipped checkpoint now" in replaced and "| shipped when checked | 50.00 | 55.00 |" in replaced
    waiting = "\n".join(shipped_check_lines(check, shipped_now=False))
    assert "beats the shipped checkpoint with both windows." in waiting and "shipped checkpoint now" not in waiting
    lost = "\n".join(shipped_check_lines({**check, "beats": False}, shipped_now=False))
    assert "does **not** beat" in lost
    assert shipped_check_lines(None) == []
