"""The paper's findings as comparisons between evaluations of ``lanegraph bench paper`` (:data:`CLAIMS`),
checked on every training seed with a paired bootstrap over the test sequences, and each method's numbers by
kind of road. An evaluation here is a record entry (``paper_benchmark._metrics``): STSU's metrics, C-F
(edges), the means over sequences and each sequence's counters."""

from __future__ import annotations

import numpy as np

from lanegraph.experiments.paper_plan import METHODS, ROAD_GROUPS, SEED_SUFFIXES

# Metrics a claim is checked on beyond STSU's own keys ("M-F", "C-F", ...): how to read each off an evaluation.
EDGES, SEQ_MEAN = "C-F (edges)", "M-F (sequence mean)"


def metric_value(e: dict, metric: str) -> float | None:
    """An evaluation's ``metric`` (a fraction), or None where the evaluation predates it."""
    if metric == EDGES:
        return e["edges"]["C-F"] if "edges" in e else None
    if metric == SEQ_MEAN:
        if "sequence_mean" in e:
            return e["sequence_mean"]["M-F"]
        own = sequence_m_f(e)  # older records: from each sequence's own counters
        return sum(own.values()) / len(own) if own else None
    return e[metric]


def sequence_m_f(e: dict) -> dict[str, float]:
    """Each sequence's own M-F, from an evaluation's per-sequence counters ({} without them)."""
    from lanegraph.metrics.stsu import summarize_counters

    return {s: summarize_counters(c)["M-F"] for s, c in e.get("per_sequence", {}).items()}


def bootstrap_input(e: dict, metric: str):
    """(per-sequence counters, summariser, key) for :func:`~lanegraph.metrics.bootstrap.paired_bootstrap`, or None."""
    from lanegraph.metrics.edges import summarize_edge_counters
    from lanegraph.metrics.stsu import summarize_counters

    if metric == EDGES:
        return (e["per_sequence_edges"], summarize_edge_counters, "C-F") if "per_sequence_edges" in e else None
    if "per_sequence" not in e:
        return None
    if metric == SEQ_MEAN:  # a mean over sequences is a ratio of sums too: (Σ M-F_s, Σ 1)
        per = {s: [m_f, 1.0] for s, m_f in sequence_m_f(e).items()}
        return per, lambda c: {"M-F": c[0] / c[1]}, "M-F"
    return e["per_sequence"], summarize_counters, metric
def difference_interval(ea: dict, eb: dict, metric: str, margin: float = 0.0, resamples: int = 2000) -> dict | None:
    """``metric`` of evaluation ``ea`` minus ``eb`` with its paired-bootstrap interval over the test sequences
    (:func:`~lanegraph.metrics.bootstrap.paired_bootstrap`), or None where either lacks per-sequence counters."""
    from lanegraph.metrics.bootstrap import paired_bootstrap

    ia, ib = bootstrap_input(ea, metric), bootstrap_input(eb, metric)
    if ia is None or ib is None:
        return None
    return paired_bootstrap(ia[0], ib[0], ia[2], margin, resamples, summarize=ia[1])


# Each claim: the comparisons (a, b, metric, margin, strict) that must all hold: a − b > margin (strict) or ≥ margin.
# The paper's five findings on STSU's metrics (its tables use them), then the connectivity findings on C-F
# (edges), which does not pay for linked duplicates, the M-F ordering on the mean over sequences (pooled M-F
# weighs the sequences with many lanes most), and the target a sound method should reach.
CLAIMS = [
    ("Ours(3) > Ours(1) > STSU(1) in M-F", [("Ours(3)", "Ours(1)", "M-F", 0.0, True),
                                            ("Ours(1)", "STSU(1)", "M-F", 0.0, True)]),
    ("Ours(3) ≥ STSU(1) + 2 points in C-F", [("Ours(3)", "STSU(1)", "C-F", 0.02, False)]),
    ("PostMerge(3) ≥ STSU(1) in M-F", [("PostMerge(3)", "STSU(1)", "M-F", 0.0, False)]),
    ("STETR(3) > STSU(1) in C-F", [("STETR(3)", "STSU(1)", "C-F", 0.0, True)]),
    ("in the ablation, adding future frames raises M-F",
     [(f"Ours(p{p},f{f + 1})", f"Ours(p{p},f{f})", "M-F", 0.0, True) for p in range(3) for f in range(2)]),
    (f"Ours(3) > Ours(1) > STSU(1) in {SEQ_MEAN}", [("Ours(3)", "Ours(1)", SEQ_MEAN, 0.0, True),
                                                    ("Ours(1)", "STSU(1)", SEQ_MEAN, 0.0, True)]),
    (f"Ours(3) ≥ STSU(1) + 2 points in {EDGES}", [("Ours(3)", "STSU(1)", EDGES, 0.02, False)]),
    (f"STETR(3) > STSU(1) in {EDGES}", [("STETR(3)", "STSU(1)", EDGES, 0.0, True)]),
    (f"target: Ours(3) ≥ STSU(1) + 1 point in M-F (pooled and sequence mean), > in {EDGES}",
     [("Ours(3)", "STSU(1)", "M-F", 0.01, False), ("Ours(3)", "STSU(1)", SEQ_MEAN, 0.01, False),
      ("Ours(3)", "STSU(1)", EDGES, 0.0, True)]),
]


def seed_pairings(evals: dict, keys) -> list[tuple[str, dict[str, str]]]:
    """The trained seeds a claim over ``keys`` is checked on: (label, {key: the evaluation used}) per seed
    of :data:`SEED_SUFFIXES` that some key was evaluated with; a method trained with one seed only (STETR)
    takes its seed-0 evaluation in every pairing."""
    out = []
    for k, suffix in enumerate(SEED_SUFFIXES):
        if suffix and not any(key + suffix in evals for key in keys):
            continue
        out.append((f"seed {k}", {key: key + suffix if key + suffix in evals else key for key in keys}))
    return out


def paper_checks(evals: dict, resamples: int = 2000) -> list[dict]:
    """The paper's findings checked on every training seed: per claim ``claim``, ``holds`` (on every seed;
    None where an evaluation predates a metric it needs), ``by_seed`` ({seed label: holds}), ``settled``
    (every comparison's bootstrap interval on every seed clear of the margin on the side of the verdict),
    ``numbers`` (text, %, per seed) and ``comparisons`` — each a − b on one seed with its paired-bootstrap
    interval over the test sequences (:func:`~lanegraph.metrics.bootstrap.paired_bootstrap`; None where an
    evaluation lacks per-sequence counters)."""
    out = []
    for claim, comparisons in CLAIMS:
        keys = list(dict.fromkeys(k for a, b, *_ in comparisons for k in (a, b)))
        pairings = seed_pairings(evals, keys)
        by_seed, rows, texts = {}, [], []
        for seed, use in pairings:
            def v(key, metric):
                x = metric_value(evals[use[key]], metric)
                return "–" if x is None else f"{100 * x:.2f}"

            if claim.startswith("in the ablation"):
                numbers = "M-F by past (rows) × future (columns): " + "; ".join(
                    " ".join(v(f"Ours(p{p},f{f})", "M-F") for f in range(3)) for p in range(3))
            else:  # each comparison's two values, once per method: "a / b / c" for a chain, "a vs b" for a pair
                metrics = list(dict.fromkeys(m for _, _, m, *_ in comparisons))
                numbers = "; ".join((f"{m}: " if len(metrics) > 1 else "") + (" / " if len(keys) > 2 else " vs ").join(
                    v(k, m) for k in keys) for m in metrics)
            texts.append(f"{seed}: {numbers}" if len(pairings) > 1 else numbers)
            holds = True
            for i, (a, b, metric, margin, strict) in enumerate(comparisons):
                ea, eb = evals[use[a]], evals[use[b]]
                va, vb = metric_value(ea, metric), metric_value(eb, metric)
                if va is None or vb is None:
                    holds, d = None, None
                else:
                    d = va - vb
                    if holds is not None:
                        holds &= bool(d > margin if strict else d >= margin)
                boot = difference_interval(ea, eb, metric, margin, resamples) if d is not None else None
                rows.append({"a": use[a], "b": use[b], "seed": seed, "index": i, "metric": metric, "margin": margin,
                             "difference": d, "bootstrap": boot})
            by_seed[seed] = holds
        verdicts = list(by_seed.values())
        holds = None if None in verdicts else all(verdicts)
        settled = None
        if holds is not None and all(r["bootstrap"] is not None for r in rows):
            # Holding: every comparison's interval above its margin; failing: some comparison's below it on every seed.
            if holds:
                settled = all(r["bootstrap"]["low"] > r["margin"] for r in rows)
            else:  # failing: one comparison's interval below its margin on every seed
                settled = any(all(r["bootstrap"]["high"] < r["margin"] for r in rows if r["index"] == i)
                              for i in range(len(comparisons)))
        out.append({"claim": claim, "holds": holds, "by_seed": by_seed, "settled": settled,
                    "numbers": " — ".join(texts), "comparisons": rows})  # no "|": a cell of a Markdown table
    return out


def road_breakdown(evals: dict, kinds: dict[str, dict], metric: str, suffix: str = "") -> list[dict]:
    """``metric`` (STSU's keys or :data:`EDGES`) of every method of :data:`METHODS` trained with the seed of
    ``suffix`` (one of :data:`SEED_SUFFIXES`) on each group of :data:`ROAD_GROUPS` that has test sequences, from
    the evaluations' per-sequence counters: per group ``group``, ``sequences``, ``samples`` and ``values``
    ({method: fraction}; a method not evaluated with that seed, or without per-sequence counters, is left out)."""
    rows = []
    for label, member in ROAD_GROUPS:
        names = sorted(n for n, k in kinds.items() if member(k))
        values, samples = {}, None
        for key in METHODS:
            # The same counters and summariser as the bootstrap's (None without per-sequence counters).
            counters = bootstrap_input(evals[key + suffix], metric) if key + suffix in evals else None
            if counters and names and all(n in counters[0] for n in names):
                per, summarize, key_of = counters
                m = summarize(np.sum([per[n] for n in names], axis=0))
                values[key], samples = m[key_of], m["samples"]
        if values:
            rows.append({"group": label, "sequences": len(names), "samples": samples, "values": values})
    return rows
