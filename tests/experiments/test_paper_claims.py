"""The paper's findings checked on every seed with the sequence bootstrap, and the numbers by kind of road."""

from paper_evaluations import markdown_table, fake_evaluations


def test_a_claim_holds_only_if_it_holds_on_both_seeds_and_stetr_stands_in_both_pairings():
    from lanegraph.experiments.paper_claims import paper_checks

    evals = fake_evaluations()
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


def test_evaluations_from_before_a_metric_leave_its_claims_unmeasured():
    """An older record (no C-F (edges), no sequence means) still makes a document: those claims say so."""
    from lanegraph.experiments.paper_claims import paper_checks

    old = {k: {kk: vv for kk, vv in e.items() if kk not in ("edges", "sequence_mean", "per_sequence_edges")}
           for k, e in fake_evaluations().items()}
    checks = {c["claim"]: c for c in paper_checks(old, resamples=20)}
    assert checks["STETR(3) > STSU(1) in C-F (edges)"]["holds"] is None
    assert checks["STETR(3) > STSU(1) in C-F (edges)"]["comparisons"][0]["bootstrap"] is None
    assert checks["STETR(3) > STSU(1) in C-F (edges)"]["numbers"] == "– vs –"
    # Mean over sequences needs only the per-sequence STSU counters, which older records have.
    assert checks["Ours(3) > Ours(1) > STSU(1) in M-F (sequence mean)"]["holds"] is not None
    assert checks["Ours(3) > Ours(1) > STSU(1) in M-F"]["holds"] is True


def test_the_sequence_mean_bootstrap_is_a_mean_of_the_sequences_own_m_f():
    from lanegraph.experiments.paper_claims import SEQ_MEAN, bootstrap_input
    from lanegraph.metrics.stsu import summarize_counters

    e = fake_evaluations()["STSU(1)"]
    per, summarize, key = bootstrap_input(e, SEQ_MEAN)
    total = [sum(c) for c in zip(*per.values())]
    own = [summarize_counters(c)["M-F"] for c in e["per_sequence"].values()]
    assert summarize(total)[key] == __import__("pytest").approx(sum(own) / len(own))
    assert summarize(total)[key] == __import__("pytest").approx(e["sequence_mean"]["M-F"])


def test_road_breakdown_sums_the_sequences_of_each_kind():
    from pathlib import Path

    from lanegraph.experiments.paper_claims import road_breakdown
    from lanegraph.experiments.paper_report import results_markdown
    from lanegraph.metrics.edges import summarize_edge_counters
    from lanegraph.metrics.stsu import summarize_counters

    evals = fake_evaluations()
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
    from lanegraph.experiments.paper_plan import METHODS

    for metric in ("M-F", "C-F", "C-F (edges)"):
        table = markdown_table(text, f"| {metric} (%) | sequences | samples | " + " | ".join(METHODS) + " |")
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

    from lanegraph.experiments.paper_claims import road_breakdown
    from lanegraph.experiments.paper_plan import METHODS
    from lanegraph.experiments.paper_report import results_markdown
    from lanegraph.metrics.edges import summarize_edge_counters

    evals = fake_evaluations()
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
        table = markdown_table(text, f"| {metric} (%), seed 1 | sequences | samples | " + " | ".join(METHODS) + " |")
        want = road_breakdown(evals, kinds, metric, " seed 1")
        assert [r[0] for r in table] == [r["group"] for r in want] == ["all", "city grid", "corridor", "flat ground",
                                                                      "right-hand traffic"]
        for row, r in zip(table, want):
            assert row[3:] == [f"{100 * r['values'][k]:.2f}" if k in r["values"] else "–" for k in METHODS]
            assert row[3 + METHODS.index("PostMerge(3)")] == "–"
    assert "| C-F (%), seed 1 |" not in text  # STSU's C-F: the first seed only
