"""What the tests of the paper benchmark's claims and document share: evaluations of a known order and a reader
of the document's Markdown tables."""


def markdown_table(text: str, header: str) -> list[list[str]]:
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


def check_method_tables(text: str, evals: dict) -> None:
    """The document's two tables of methods show each evaluation's own numbers (%, 2 decimals)."""
    from lanegraph.experiments.paper_plan import METHODS, PAPER

    main = markdown_table(text, "| Method | Frames | M-F |")
    assert [(r[0], r[1]) for r in main] == [(m.split("(")[0], m[m.index("(") + 1:-1]) for m in METHODS]
    for row, key in zip(main, METHODS):
        e = evals[key]
        assert row[2:5] == [f"{100 * e[k]:.2f}" for k in ("M-F", "Detect", "C-F")], key
        assert [float(v) for v in row[5:8]] == list(PAPER[key]), key
        assert row[8:] == [f"{100 * x:.2f}" for x in (e["edges"]["C-F"], e["edges"]["C-R"], e["sequence_mean"]["M-F"])]
    behind = markdown_table(text, "| Method | Frames | precision |")
    for row, key in zip(behind, METHODS):
        e = evals[key]
        assert row[2:6] == [f"{100 * e[k]:.2f}" for k in ("mean_precision", "mean_recall", "C-P", "C-R")], key
        assert row[6:] == [f"{100 * e['strict'][k]:.2f}" for k in ("M-F", "Detect", "C-F")], key


def fake_evaluations() -> dict:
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
