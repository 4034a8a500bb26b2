"""``docs/results.md`` and its pictures, written from the record of ``lanegraph bench paper``: the paper's
table, the claims (:mod:`lanegraph.experiments.paper_claims`), the sections of the later stages, training
and speed. Everything below :data:`HAND_WRITTEN` in an existing document is kept."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from lanegraph.experiments.edge_benchmark import edge_decoding_lines
from lanegraph.experiments.paper_claims import (
    EDGES,
    SEQ_MEAN,
    difference_interval,
    metric_value,
    paper_checks,
    road_breakdown,
)
from lanegraph.experiments.paper_plan import (
    ABLATION_ROWS,
    METHODS,
    PAPER,
    ROAD_GROUPS,
    SEED_SUFFIXES,
    WITHOUT_SPEEDUPS,
)
from lanegraph.experiments.plateau_check import PLATEAU_M_F

# What follows this line in docs/results.md is prose written from the measurements (why a claim fails);
# regenerating the document keeps it.
HAND_WRITTEN = "<!-- Written by hand below this line, from the measurements above; kept when the document is regenerated. -->"
# The pictures the document shows besides the ablation's (whose path the caller gives), beside it in docs/img.
TRAINING_PICTURE, FAILURE_PICTURE = "paper-training.png", "paper-failures.png"


def hand_written_part(text: str) -> str:
    """The hand-written tail of an existing results document (from :data:`HAND_WRITTEN` on), or ""."""
    i = text.find(HAND_WRITTEN)
    return "" if i < 0 else "\n" + text[i:]


def seed_spread_lines(checks: list[dict]) -> list[str]:
    """The table of each comparison the claims make (:func:`paper_checks`) on seed 0 and seed 1 side by side with
    the spread between the two ([] where no comparison has both seeds)."""
    by_pair: dict[tuple, dict[str, float]] = {}
    for c in checks:
        for r in c["comparisons"]:
            if r["difference"] is None:
                continue
            base = tuple(k.removesuffix(SEED_SUFFIXES[1]) for k in (r["a"], r["b"])) + (r["metric"], r["margin"])
            by_pair.setdefault(base, {})[r["seed"]] = r["difference"]
    both = {k: v for k, v in by_pair.items() if len(v) == 2}
    if not both:
        return []
    lines = ["", "The same comparisons on each training seed (points; STETR's one model stands in both) and the "
             "spread between the seeds, beside the margin each claim asks for:", "",
             "| comparison | metric | margin | seed 0 | seed 1 | spread between seeds |", "|---|---|---|---|---|---|"]
    for (a, b, metric, margin), d in both.items():
        d0, d1 = (100 * d[k] for k in sorted(d))
        lines.append(f"| {a} − {b} | {metric} | {100 * margin:g} | {d0:+.2f} | {d1:+.2f} | {abs(d0 - d1):.2f} |")
    return lines


def split_composition_lines(val: dict[str, dict] | None, test: dict[str, dict]) -> list[str]:
    """The table of how many validation and test sequences each group of :data:`ROAD_GROUPS` has, then an
    empty line ([] without the validation's kinds: a record from before they were kept)."""
    if not val:
        return []
    lines = ["Validation, which chooses each run's checkpoint, and test hold the kinds of road in these numbers of "
             "sequences:", "", "| sequences | " + " | ".join(label for label, _ in ROAD_GROUPS) + " |",
             "|---|" + "---|" * len(ROAD_GROUPS)]
    for name, kinds in (("validation", val), ("test", test)):
        lines.append(f"| {name} | " + " | ".join(str(sum(map(member, kinds.values()))) for _, member in ROAD_GROUPS) + " |")
    return lines + [""]


def ablation_plot(evals: dict, path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4), dpi=110)
    for ax, metric in zip(axes, ("M-F", "Detect", "C-F")):
        grid = np.array([[100 * evals[f"Ours(p{p},f{f})"][metric] for f in range(3)] for p in range(3)])
        im = ax.imshow(grid, cmap="viridis", origin="upper")
        for p in range(3):
            for f in range(3):
                ax.text(f, p, f"{grid[p, f]:.1f}", ha="center", va="center",
                        color="w" if grid[p, f] < grid.mean() else "k", fontsize=9)
        ax.set_xticks(range(3), [str(f) for f in range(3)])
        ax.set_yticks(range(3), [str(p) for p in range(3)])
        ax.set_xlabel("future frames")
        ax.set_ylabel("past frames")
        ax.set_title(f"Ours, one checkpoint: {metric} (%)", fontsize=9)
        fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def training_log(path: Path) -> tuple[dict[int, float], dict[int, dict]]:
    """A run's log.jsonl → ({step: training loss}, {step: validation metrics}); a step logged twice (a chunk
    redone after an interruption) keeps its last entry."""
    loss, val = {}, {}
    if path.exists():
        for line in path.read_text(encoding="utf-8").splitlines():
            row = json.loads(line)
            if "val" in row:
                val[row["step"]] = row["val"]
            elif "loss" in row:
                loss[row["step"]] = row["loss"]
    return dict(sorted(loss.items())), dict(sorted(val.items()))


def evaluated_validation(carried: dict | None, step: int | None, validations: dict[int, dict]) -> dict | None:
    """The validation metrics of the evaluated checkpoint: what it carries (``carried``: its metadata's or its
    record entry's), else its run's at its step (``validations``: ``training_log``'s second part); a last step's
    checkpoint carries none, since the step's validation runs after it is saved. None where neither has one."""
    return carried or validations.get(step)


def validation_summary(log: Path, entry: dict) -> dict:
    """A run's validation (from its log.jsonl) at its last step and the step of the checkpoint that is
    evaluated (``Run.evaluated``: the best by validation M-F, or the last step), from its record entry
    (``_recorded``; older entries: from the checkpoint's metadata), with that step's validation (from the
    log where the checkpoint does not carry it: a last step's checkpoint)."""
    val = training_log(log)[1]
    if "evaluated_step" in entry:
        meta = {"step": entry["evaluated_step"], "val": entry["evaluated_val"]}
    else:
        meta = json.loads(Path(entry["checkpoint"]).read_text(encoding="utf-8")).get("metadata", {})
    last = {"step": list(val)[-1], **list(val.values())[-1]} if val else None
    values = [v["M-F"] for v in val.values()]
    change = values[-1] - values[-2] if len(values) >= 2 else None  # the plateau test: within 1 point
    return {"last": last, "last_change": change, "evaluated_step": meta.get("step"),
            "evaluated_val": evaluated_validation(meta.get("val"), meta.get("step"), val)}


def training_plot(record: Path, names: tuple[str, ...], path: Path, plateau: dict | None = None,
                  smaller_budget: tuple[str, ...] = ()) -> None:
    """Each run's training loss (running mean of 20 logged steps) and its validation M-F, from the training
    logs in the record (``NAME-log.jsonl``); the runs of ``smaller_budget`` (the ablation's) dotted; where the
    plateau check scored a run's last two validations on every val frame, those two as stars joined by a
    dashed line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(14, 4.2), dpi=110)
    for k, name in enumerate(names):
        loss, val = training_log(record / f"{name}-log.jsonl")
        color = f"C{k}"
        if loss:
            steps, values = np.array(list(loss)), np.array(list(loss.values()))
            w = min(20, len(values))
            left.plot(steps[w - 1:], np.convolve(values, np.ones(w) / w, mode="valid"), color=color, label=name)
        if val:
            steps = list(val)
            right.plot(steps, [100 * v["M-F"] for v in val.values()], "^:" if name in smaller_budget else "o-",
                       color=color, label=name)
        check = (plateau or {}).get(name, {})
        if "last" in check:
            pair = [check["previous"], check["last"]]
            right.plot([c["step"] for c in pair], [100 * c["M-F"] for c in pair], "*--", color=color, markersize=11,
                       label=f"{name}, every val frame")
    left.set_xlabel("step")
    left.set_ylabel("training loss (running mean)")
    left.set_title("training loss", fontsize=9)
    right.set_xlabel("step")
    right.set_ylabel("validation M-F (%)")
    right.set_title("validation on synthetic:val", fontsize=9)
    for ax in (left, right):
        ax.grid(alpha=0.3)
    if left.has_data():
        left.legend(fontsize=7)
    if right.has_data():  # beside the axes: the validations end where a legend inside them would sit
        right.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def failure_case_lines(failures: dict | None) -> list[str]:
    """The document's section with the picture of where Ours(3) trails STSU(1) most ([] before it is drawn)."""
    cases = (failures or {}).get("cases")
    if not cases:
        return []
    lines = ["", "## Where Ours(3) trails STSU(1) most (seed 0)", "",
             "For each kind of road, the test sequence where Ours(3)'s M-F falls furthest below STSU(1)'s, and in it "
             "the frame where it falls furthest (`lanegraph.experiments.failure_cases`): Ours(3) on the left, STSU(1) "
             "on the right, each the camera image with the decided graph and its BEV plot with the ground truth in "
             "grey. In %:", "",
             "| road | sequence | sequence M-F: Ours(3) / STSU(1) | frame | frame M-F: Ours(3) / STSU(1) |",
             "|---|---|---|---|---|"]
    for c in cases:
        (sa, sb), (fa, fb) = c["sequence_m_f"], c["frame_m_f"]
        lines.append(f"| {c['layout']} | {c['sequence']} | {100 * sa:.1f} / {100 * sb:.1f} | {c['sample_id']} | "
                     f"{100 * fa:.1f} / {100 * fb:.1f} |")
    return lines + ["", f"![failures]({Path('img') / FAILURE_PICTURE})"]


def edge_outcome_lines(outcomes: dict[str, dict] | None) -> list[str]:
    """The document's section sorting each method's predicted edges by what C-F (edges) makes of them ([]
    before any is tallied)."""
    from lanegraph.experiments.edge_outcomes import FRAMES_PER_SEQUENCE, outcome_shares

    if not outcomes:
        return []
    lines = ["", "## What the predicted edges are", "",
             "Every distinct predicted edge (probability > 0.4) between kept predictions, by what C-F (edges) makes of "
             f"it (docs/metrics.md), on {FRAMES_PER_SEQUENCE} evenly spaced frames of each test sequence "
             "(`lanegraph.experiments.edge_outcomes`): it **finds** a ground-truth edge, runs along one the wrong way "
             "(**reversed**), joins two lanes with **no edge** between them, or has **an end on no lane** (further "
             "than the 2.5 m gate from every lane); the last three are its false positives. Edges inside one lane "
             "(duplicates, or pieces of one lane) are ignored. The last column is the share of kept predictions "
             "within the gate of some lane: a prediction outside it makes every edge it has a false positive. "
             "The shares say why edges fail; so few frames cannot rank the methods by the edges they find (the main "
             "table's edge recall, on every test frame, does). "
             "Outcomes in % of the edges scored:", "",
             "| method | samples | edges scored | found | reversed | no edge | an end on no lane | inside one lane "
             "(ignored; a count) | kept predictions on a lane (% of kept) |", "|---|---|---|---|---|---|---|---|---|"]
    missing = [f"{label} ({c['unavailable']})" for label, c in outcomes.items() if "unavailable" in c]
    for label, c in outcomes.items():
        if "unavailable" in c:
            continue
        share = outcome_shares(c)
        lines.append(f"| {label} | {c['samples']} | {c['predicted'] - c['inside']} | " + " | ".join(
            f"{100 * share[k]:.1f}" for k in ("found", "reversed", "unconnected", "unassigned_end"))
            + f" | {c['inside']} | {100 * share['on a lane']:.1f} |")
    if missing:
        lines += ["", "Not tallied: " + "; ".join(missing) + "."]
    return lines


def postmerge_extension_lines(tally: dict | None) -> list[str]:
    """The document's section on what PostMerge(3) does to the lanes it extends ([] before it is measured)."""
    if not tally:
        return []
    if "unavailable" in tally:
        return ["", "## What PostMerge does to the lanes it extends", "", f"Not measured: {tally['unavailable']}."]
    e = tally["extended"]
    if not e:
        return ["", "## What PostMerge does to the lanes it extends", "",
                f"PostMerge(3) extended none of the {tally['lanes']} kept lanes of {tally['samples']} frames."]

    def pct(key):
        return f"{100 * tally[key] / e:.1f}"

    outside = "points_outside_before", "points_outside_after"
    return ["", "## What PostMerge does to the lanes it extends (seed 0)", "",
            "PostMerge(3) keeps the reference frame's lanes and extends some of them with a piece another frame "
            "predicted. On the edge outcomes' frames (`lanegraph.experiments.postmerge_extensions`), each extended "
            "lane is scored by STSU's rules with that lane alone — as the reference frame predicted it and once "
            "merged; the lanes PostMerge leaves alone are STSU(1)'s own, so these carry the whole difference. "
            "Outside the view means outside the reference camera's view region (the target area within its field "
            "of view), where the ground truth, clipped to it, has no lane. In %:", "",
            "| frames | kept lanes | extended | precision: alone → merged | recall: alone → merged | "
            "assigned to another lane once merged | points outside the view: alone → merged | mean length (m): "
            "alone → merged |", "|---|---|---|---|---|---|---|---|",
            f"| {tally['samples']} | {tally['lanes']} | {e} ({100 * e / tally['lanes']:.1f} %) | "
            f"{pct('precision_before')} → {pct('precision_after')} | {pct('recall_before')} → {pct('recall_after')} | "
            f"{pct('reassigned')} | {tally[outside[0]] / e:.1f} → {tally[outside[1]] / e:.1f} | "
            f"{tally['length_before_m'] / e:.1f} → {tally['length_after_m'] / e:.1f} |"]


def future_frame_lines(future: dict[str, dict] | None, evals: dict, resamples: int = 2000) -> list[str]:
    """The document's section on a second future frame at the test's spacing and inside the trained offsets, from
    ``future``: {"seed K": that seed's Ours(p0,f1) and Ours(p0,f2) at ``spacing_s``, or {"unavailable": why}}
    ([] before any is measured)."""
    if not future:
        return []
    head = ["", "## A second future frame, inside the offsets Ours trains with", ""]
    measured = {seed: f for seed, f in future.items() if "unavailable" not in f}
    missing = [f"{seed} ({f['unavailable']})" for seed, f in future.items() if "unavailable" in f]
    if not measured:
        return head + ["Not measured: " + "; ".join(missing) + "."]
    spacing = next(iter(measured.values()))["spacing_s"]
    lines = head + [
        f"Ours trains on windows of at most one past and one future frame, within ±3 s "
        f"(`configs/paper-ours.yaml`). At the test's 2 s spacing the second future frame of Ours(p0,f2) is at "
        f"+4 s, beyond that range; at {spacing:g} s both future frames ({spacing:g} and {2 * spacing:g} s) lie "
        "inside it. The same checkpoint of each seed, every test frame; the difference f2 − f1 with its "
        "sequence-bootstrap interval. In %:", "",
        "| seed | frames apart | Ours(p0,f1) M-F | Ours(p0,f2) M-F | f2 − f1 [95 % interval] | f2 − f1, mean over "
        "sequences [95 % interval] |", "|---|---|---|---|---|---|"]
    for seed in sorted(measured):
        f, suffix = measured[seed], SEED_SUFFIXES[int(seed.split()[-1])]
        for label, f1, f2 in (("2 s (the test's)", evals.get("Ours(p0,f1)" + suffix), evals.get("Ours(p0,f2)" + suffix)),
                              (f"{f['spacing_s']:g} s", f["Ours(p0,f1)"], f["Ours(p0,f2)"])):
            if f1 is None or f2 is None:
                continue
            cells = [f"{100 * f1['M-F']:.2f}", f"{100 * f2['M-F']:.2f}"]
            for metric in ("M-F", SEQ_MEAN):
                boot = difference_interval(f2, f1, metric, 0.0, resamples)
                cells.append(f"{100 * boot['difference']:+.2f} [{100 * boot['low']:+.2f}, {100 * boot['high']:+.2f}]")
            lines.append(f"| {seed} | {label} | " + " | ".join(cells) + " |")
    if missing:
        lines += ["", "Not measured: " + "; ".join(missing) + "."]
    return lines


def shipped_check_lines(check: dict | None, shipped_now: bool = False) -> list[str]:
    """The document's section on the shipped checkpoint against the benchmark's Ours ([] before it is measured);
    ``shipped_now``: the checkpoint shipped today is this run's Ours (so the check's other row is the one it
    replaced)."""
    if not check:
        return []
    lines = ["", "## The shipped checkpoint", "",
             f"`lanegraph demo` runs the shipped checkpoint (`MODEL_CARD.md`); this run's Ours (seed 0) replaces it only "
             f"if it has the higher M-F on all {check['sequences']} `synthetic:{check['split']}` sequences with one frame "
             "and with three (frames 2 s apart). In %:", "",
             "| checkpoint | Ours(1) M-F | Ours(3) M-F | Ours(3) Detect | Ours(3) C-F | Ours(3) C-F (edges) | "
             "Ours(3) M-F, mean over sequences |", "|---|---|---|---|---|---|---|"]
    for who, label in (("benchmark", "this run's Ours"), ("shipped", "shipped when checked")):
        e = check[who]
        cells = [e["Ours(1)"]["M-F"], e["Ours(3)"]["M-F"], e["Ours(3)"]["Detect"], e["Ours(3)"]["C-F"],
                 metric_value(e["Ours(3)"], EDGES), metric_value(e["Ours(3)"], SEQ_MEAN)]
        lines.append(f"| {label} | " + " | ".join("–" if x is None else f"{100 * x:.2f}" for x in cells) + " |")
    if not check["beats"]:
        verdict = "does **not** beat the shipped checkpoint with both windows: it is not shipped."
    elif shipped_now:
        verdict = ("beats, with both windows, the checkpoint shipped when the check ran, and is the shipped "
                   "checkpoint now: `lanegraph/shipped/synthetic.safetensors` holds the same weights as the record's Ours.")
    else:
        verdict = "beats the shipped checkpoint with both windows."
    lines += ["", "This run's Ours " + verdict]
    return lines


def _percent(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.2f}"


def _frames(key: str) -> str:
    """The frames of a method's label: "3" of "Ours(3)"."""
    return key[key.index("(") + 1:-1]


def _pending_lines(pending: list[str]) -> list[str]:
    """The paragraph of a document written from a record that lacks some runs (``bench paper --report-only``)."""
    if not pending:
        return []
    one = len(pending) == 1
    return [f"**A partial record.** This document was written with `--report-only` from the record as it stood: "
            f"{len(pending)} of the plan's runs {'is' if one else 'are'} not trained yet ({', '.join(pending)}), so "
            f"{'its' if one else 'their'} rows, and every total that would include {'it' if one else 'them'}, are "
            "missing. The next `lanegraph bench paper` goes on from there and writes the whole document.", ""]


def method_table_lines(result: dict, command: str) -> list[str]:
    """The document's opening: where everything is, what was evaluated, and the methods beside the paper's numbers."""
    evals, s = result["evaluations"], result["settings"]
    lines = ["# The paper's comparison on the synthetic benchmark", "",
             f"Command: `{command}`. The evaluated models (weights only), their training logs and every "
             f"measurement are in `{result['out_dir']}/` (all numbers in `results.json`); a run reads back every "
             "stage found there, so the command goes on where it stopped, and "
             f"`lanegraph eval --checkpoint {result['out_dir']}/ours.json --data synthetic:test` evaluates a model again." + (
                 " **Smoke run: tiny models and a few steps — these numbers check the pipeline, not the methods.**"
                 if s["smoke"] else ""), "", *_pending_lines(result.get("pending", [])),
             f"Trained from scratch with fixed seeds on `synthetic:train`; evaluated on `synthetic:{s['eval_split']}` "
             f"(first {1 if s['smoke'] else s['eval_limit']} sequences, "
             f"{evals['STSU(1)']['samples']} samples) with frames {s['spacing_s']} s apart, STSU's metrics (docs/design.md §6.3). "
             "The paper's numbers are on nuScenes, for orientation only: the domains differ. C-F (edges) counts only "
             "real connections (docs/metrics.md): STSU's C-F also pays for pairs of duplicates on one lane.", "",
             "| Method | Frames | M-F | Detect | C-F | paper M-F | paper Detect | paper C-F | C-F (edges) | edge recall "
             "| M-F, mean over sequences |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key in METHODS:
        e, p = evals[key], PAPER[key]
        extra = [metric_value(e, EDGES), e["edges"]["C-R"] if "edges" in e else None, metric_value(e, SEQ_MEAN)]
        lines.append(f"| {key.split('(')[0]} | {_frames(key)} | {100 * e['M-F']:.2f} | {100 * e['Detect']:.2f} | "
                     f"{100 * e['C-F']:.2f} | {p[0]} | {p[1]} | {p[2]} | " + " | ".join(map(_percent, extra)) + " |")
    return lines


def second_seed_lines(evals: dict) -> list[str]:
    """The table of the methods trained with a second seed, with the spread between the seeds ([] with one seed)."""
    seed1 = [k for k in METHODS if k + SEED_SUFFIXES[1] in evals]
    if not seed1:
        return []
    lines = ["", "The second training seed (STETR has one) and the spread between the seeds (seed 1 − seed 0, "
             "points):", "",
             "| Method, seed 1 | Frames | M-F | Detect | C-F | C-F (edges) | M-F, mean over sequences | spread M-F | "
             "spread C-F (edges) | spread M-F mean over sequences |", "|---|---|---|---|---|---|---|---|---|---|"]
    for key in seed1:
        e, e0 = evals[key + SEED_SUFFIXES[1]], evals[key]
        values = [e["M-F"], e["Detect"], e["C-F"], metric_value(e, EDGES), metric_value(e, SEQ_MEAN)]
        spread = [metric_value(e, m) - metric_value(e0, m) for m in ("M-F", EDGES, SEQ_MEAN)]
        lines.append(f"| {key.split('(')[0]} | {_frames(key)} | " + " | ".join(f"{100 * x:.2f}" for x in values) + " | "
                     + " | ".join(f"{100 * x:+.2f}" for x in spread) + " |")
    return lines


def claim_lines(evals: dict) -> list[str]:
    """The section of the paper's findings: each claim's verdict by seed, each comparison's bootstrap interval,
    and the comparisons on both seeds side by side (:func:`~lanegraph.experiments.paper_claims.paper_checks`)."""
    checks = paper_checks(evals)
    lines = ["", "## The paper's findings, checked", "",
             "A claim holds when it holds on every training seed (STETR has one: its seed-0 model stands in both "
             "pairings); it is settled when the paired bootstrap over the test sequences puts every comparison of "
             "every seed clear of its margin (holding), or one comparison below it on every seed (failing).", "",
             "| claim | holds | by seed | settled | numbers (%) |", "|---|---|---|---|---|"]

    def yes_no(x):
        return "not measured" if x is None else ("yes" if x else "**no**")

    for c in checks:
        seeds = ", ".join(f"{k}: {'–' if v is None else ('yes' if v else 'no')}" for k, v in c.get("by_seed", {}).items())
        lines.append(f"| {c['claim']} | {yes_no(c['holds'])} | {seeds} | "
                     f"{'–' if c.get('settled') is None else ('yes' if c['settled'] else 'no')} | {c['numbers']} |")
    rows = [r for c in checks for r in c["comparisons"] if r["bootstrap"] is not None]
    if rows:
        n = rows[0]["bootstrap"]["sequences"]
        lines += ["", f"How sure each comparison is: the difference (points) with its 95 % interval from a paired "
                  f"bootstrap over the {n} test sequences (2,000 resamples; `lanegraph/metrics/bootstrap.py`), and the "
                  "share of resamples where the first method is ahead of the second by more than the margin. An "
                  "interval that contains the margin means this test set does not settle the comparison.", "",
                  "| comparison | metric | margin | difference | 95 % interval | ahead by the margin | settled |",
                  "|---|---|---|---|---|---|---|"]
        for r in dict((json.dumps([r["a"], r["b"], r["metric"], r["margin"]]), r) for r in rows).values():
            b = r["bootstrap"]
            lo, hi, m = 100 * b["low"], 100 * b["high"], 100 * r["margin"]
            settled = "yes, holds" if lo > m else ("yes, fails" if hi < m else "no")
            lines.append(f"| {r['a']} − {r['b']} | {r['metric']} | {m:g} | {100 * r['difference']:+.2f} | "
                         f"[{lo:+.2f}, {hi:+.2f}] | {100 * b['above_margin']:.0f} % | {settled} |")
    return lines + seed_spread_lines(checks)


def behind_lines(evals: dict) -> list[str]:
    """The section with M-F's and C-F's precision and recall and the strict variant, per method."""
    lines = ["", "## Behind the numbers", "",
             "M-F's precision and recall (means over the thresholds), C-F's precision and recall, and the strict "
             "one-to-one variant (docs/metrics.md), in %:", "",
             "| Method | Frames | precision | recall | C-P | C-R | strict M-F | strict Detect | strict C-F |",
             "|---|---|---|---|---|---|---|---|---|"]
    for key in METHODS:
        e = evals[key]
        parts = " | ".join(f"{100 * e[k]:.2f}" if k in e else "–" for k in ("mean_precision", "mean_recall", "C-P", "C-R"))
        strict = " | ".join(f"{100 * e['strict'][k]:.2f}" for k in ("M-F", "Detect", "C-F"))
        lines.append(f"| {key.split('(')[0]} | {_frames(key)} | {parts} | {strict} |")
    return lines


def stability_lines(evals: dict) -> list[str]:
    """The section on how steady each method's graphs are from one test frame to the next (each seed), beside
    its M-F; [] when no evaluation measured it (records from before :mod:`lanegraph.metrics.stability`)."""
    steady = [k for k in METHODS if any("stability" in evals.get(k + s, {}) for s in SEED_SUFFIXES)]
    if not steady:
        return []
    seeds = [s for s in SEED_SUFFIXES if any(k + s in evals for k in steady)]
    names = " / ".join("seed 0" if not s else s.strip() for s in seeds)
    pairs = next(evals[k + s]["stability"]["frame_pairs"] for k in steady for s in seeds
                 if "stability" in evals.get(k + s, {}))

    def cells(key: str, value) -> str:
        return " / ".join("–" if "stability" not in evals.get(key + s, {}) else value(evals[key + s]) for s in seeds)

    lines = ["", "## Steadiness of the benchmark's models", "",
             f"How much each frame's decided graph disagrees with the next frame's in the world, over the area both "
             f"see (`lanegraph.metrics.stability`, docs/metrics.md), pooled over the {pairs:,} pairs of consecutive "
             f"test frames; each cell {names}. Chamfer: how far a lane matched in both frames moves; flicker: the share of the "
             "lanes in that area that one frame of the pair has and the other does not; edge flips: the share of "
             "ordered pairs of matched lanes whose edge one frame has and the other does not. Lower is steadier. The record keeps these "
             "pooled only, so they have no sequence bootstrap.", "",
             f"| Method | Frames | M-F ({names}) | Chamfer (m) | flicker | edge flips |", "|---|---|---|---|---|---|"]
    shown = (lambda e: f"{100 * e['M-F']:.2f}", lambda e: f"{e['stability']['chamfer_m']:.2f}",
             lambda e: f"{100 * e['stability']['flicker']:.1f} %", lambda e: f"{100 * e['stability']['edge_flips']:.1f} %")
    for key in steady:
        lines.append(f"| {key.split('(')[0]} | {_frames(key)} | " + " | ".join(cells(key, v) for v in shown) + " |")
    return lines


def road_kind_lines(result: dict) -> list[str]:
    """The section of each method's numbers by kind of road (:func:`~lanegraph.experiments.paper_claims.road_breakdown`;
    [] for a record without the test sequences' kinds)."""
    evals, kinds = result["evaluations"], result.get("road_kinds")
    if not kinds:
        return []
    lines = ["", "## By kind of road", "",
             "Each method's numbers on the test sequences of each kind (sums of their per-sequence counters; "
             "`lanegraph.data.synthetic_splits.road_kinds`), seed 0 first, then seed 1 (STETR has one seed). Rolling "
             "terrain is where the flat-ground warp is off; a group of a few sequences is noisy.", ""]
    lines += split_composition_lines(result.get("val_road_kinds"), kinds)
    # STSU's C-F for the first seed only: the claims rest on C-F (edges), which both seeds show.
    for metric, suffix in (("M-F", ""), ("C-F", ""), (EDGES, ""), ("M-F", SEED_SUFFIXES[1]), (EDGES, SEED_SUFFIXES[1])):
        rows = road_breakdown(evals, kinds, metric, suffix)
        if not rows:
            continue
        lines += [f"| {metric} (%){suffix.replace(' seed', ', seed')} | sequences | samples | " + " | ".join(METHODS) + " |",
                  "|---|---|---|" + "---|" * len(METHODS)]
        for r in rows:
            lines.append(f"| {r['group']} | {r['sequences']} | {r['samples']} | " + " | ".join(
                f"{100 * r['values'][k]:.2f}" if k in r["values"] else "–" for k in METHODS) + " |")
        lines.append("")
    lines.pop()
    return lines


def training_ablation_lines(evals: dict, trained: dict) -> list[str]:
    """The section of Ours' training ablation and the run without the speed-ups ([] before any is evaluated):
    each row's scores and the change from the row above it (the one change the row adds) with
    its paired-bootstrap interval over the test sequences."""
    labels = [r[0] for r in ABLATION_ROWS] + [WITHOUT_SPEEDUPS]
    if not any(f"Ours(3) [{label}]" in evals for label in labels):
        return []
    steps = {t["steps"] for n, t in trained.items() if n.startswith("ours-ablation") or n == "ours-without-speedups"}
    lines = ["", "## Training Ours as the paper does: one change at a time", "",
             f"Four trainings of Ours on one smaller budget ({', '.join(str(2 * x) for x in sorted(steps))} "
             "samples, seed 0; `paper_plan.ABLATION_ROWS`): the base trains on fixed windows of three frames "
             "within ±2 s; `+ frame dropout` keeps a random 1 to 3 of them (`data.random_frames`); `+ masking` keeps "
             "BEV tokens no frame saw out of attention (`model.mask_unseen`); `+ offsets` draws them within ±3 s, "
             "so that the test's 2 s lies inside the range (`data.window_s: 3.0`). `+ offsets` is "
             "`configs/paper-ours.yaml` at the smaller budget; the row after it trains the same without the "
             "training speed-ups (attention dropout on, the stem trained: `paper_plan.SPEEDUPS_OFF`), "
             "which is what they cost in accuracy. Each row adds one change to the row above it; the last three "
             "columns are the change from that row, with its paired-bootstrap interval over the test "
             "sequences (\"–\" where the row above is not evaluated yet). In %:", "",
             "| training | Ours(1) M-F | Ours(3) M-F | Ours(1) C-F (edges) | Ours(3) C-F (edges) | "
             "Ours(3) M-F, mean over sequences | change from the row above: Ours(1) M-F | Ours(3) M-F | "
             "Ours(3) C-F (edges) |", "|---|---|---|---|---|---|---|---|---|"]

    def change(key: str, above: str, metric: str) -> str:
        if above not in evals:
            return "–"
        boot = difference_interval(evals[key], evals[above], metric)
        d = metric_value(evals[key], metric) - metric_value(evals[above], metric)
        return f"{100 * d:+.2f}" + ("" if boot is None else f" [{100 * boot['low']:+.2f}, {100 * boot['high']:+.2f}]")

    for k, label in enumerate(labels):
        sfx = f" [{label}]"
        if f"Ours(3){sfx}" not in evals:
            continue
        cells = [_percent(metric_value(evals[m + sfx], metric))
                 for m, metric in (("Ours(1)", "M-F"), ("Ours(3)", "M-F"), ("Ours(1)", EDGES), ("Ours(3)", EDGES),
                                   ("Ours(3)", SEQ_MEAN))]
        above = f" [{labels[k - 1]}]" if k else None
        cells += ([change(m + sfx, m + above, metric) for m, metric in (("Ours(1)", "M-F"), ("Ours(3)", "M-F"),
                                                                       ("Ours(3)", EDGES))]
                  if above else ["", "", ""])
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    seeds = [f"Ours(3){s}" for s in SEED_SUFFIXES if f"Ours(3){s}" in evals]
    if len(seeds) > 1:
        spread = {metric: abs(metric_value(evals[seeds[0]], metric) - metric_value(evals[seeds[1]], metric))
                  for metric in ("M-F", EDGES)}
        lines += ["", "Every row is one training, on one seed: the intervals resample the test sequences, not the "
                  f"training. The main runs' two seeds of Ours(3) differ by {100 * spread['M-F']:.2f} points of M-F and "
                  f"{100 * spread[EDGES]:.2f} of C-F (edges) on the full budget, so a change between rows smaller than "
                  "that is not shown to come from the change itself."]
    return lines


def training_lines(result: dict, plot: Path, machine: str) -> list[str]:
    """The sections of the frame ablation's picture, the training picture, each run's validations and plateau
    checks, and the whole run's time."""
    trained = result["trained"]
    lines = ["", "## Frames: one checkpoint of Ours, past × future", "", f"![ablation]({Path('img') / plot.name})", "",
             f"## Training (timed on {machine})", "", f"![training]({Path('img') / TRAINING_PICTURE})", "",
             "Validation: every `val_every` steps on `synthetic:val` (its configs say which sequences and frames); "
             "the checkpoint evaluated above is each main run's best by validation M-F (the trainer's rule, the same "
             "for every model), and each ablation row's last step (`Run.evaluated`: one training each, on a budget "
             "short of a plateau, so that the rows compare trainings of one length). A run has reached its plateau when its last two validations are within "
             f"{100 * PLATEAU_M_F:g} point of M-F. The validation's few frames per sequence make two scores of the "
             "same weights differ by about that much, so for the main runs the checkpoints of the last two "
             "validations (`validated-STEP`; in run folders from before them, the best and the last where the best "
             "is the one before the last) are scored again on every frame of the val sequences (`lanegraph.experiments.plateau_check`; stars in the picture), and "
             "that decides their plateau.", "",
             "| run | steps | samples | distinct scenes | time | validation at the last step: M-F / Detect / C-F (%) | last two "
             "validations' M-F: change (points) | plateau | the same two on every val frame: M-F (%), change | "
             "plateau, every frame | checkpoint evaluated: step, its validation M-F / Detect / C-F (%) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]

    def mdc(v):
        return f"{100 * v['M-F']:.1f} / {100 * v['Detect']:.1f} / {100 * v['C-F']:.1f}" if v else "–"

    for name, t in trained.items():
        v = result.get("validation", {}).get(name, {})
        last = f"{mdc(v['last'])} (step {v['last']['step']})" if v.get("last") else "–"
        best = f"step {v['evaluated_step']}: {mdc(v.get('evaluated_val'))}" if v.get("evaluated_step") else "–"
        change = v.get("last_change")
        samples = t.get("samples") or t["steps"] * t.get("config", {}).get("optim", {}).get("batch_size", 0) or "–"
        check = result.get("plateau_check", {}).get(name)
        if check is None:
            full, full_plateau = "–", "–"
        elif "last" in check:
            full = (f"step {check['previous']['step']}: {100 * check['previous']['M-F']:.2f} → step {check['last']['step']}: "
                    f"{100 * check['last']['M-F']:.2f} ({100 * check['change']:+.2f})")
            full_plateau = "yes" if check["plateau"] else "**no**"
        else:
            full, full_plateau = f"not measured: {check['unavailable']}", "–"
        lines.append(f"| {name} | {t['steps']} | {samples} | {t.get('distinct_scenes', '–')} | {t['train_s'] / 60:.1f} min | {last} | "
                     f"{'–' if change is None else f'{100 * change:+.2f}'} | "
                     f"{'–' if change is None else ('yes' if abs(change) <= PLATEAU_M_F else '**no**')} | {full} | "
                     f"{full_plateau} | {best} |")
    sec = result["seconds"]
    lines += ["", f"The whole run: {sec['total'] / 3600:.2f} h — training {sec['train'] / 60:.1f} min (validation "
              f"included; its processes' CPU time {sec.get('train_cpu', 0.0) / 3600:.2f} h over the machine's cores), "
              f"evaluation {sec['evaluate'] / 60:.1f} min (rendering the test frames included), speed "
              f"{sec['speed'] / 60:.1f} min; summed over its invocations, work redone after an interruption counted once "
              f"({'within' if sec['total'] <= 12 * 3600 else '**over**'} the 12-hour budget)."]
    return lines


def speed_machines(speed: dict) -> tuple[str, bool]:
    """The machine the timings were taken on, as each speed record names it (older records did not), and whether
    the rows differ in it (a record resumed on another VM): then the speed table names each row's."""
    several = len({e.get("machine") for e in speed.values()}) > 1
    named = sorted({e["machine"] for e in speed.values() if e.get("machine")})
    if several:
        return "several machines: the speed table names each model's", True
    return (named[0] if named else "the machine that ran it"), False


def speed_lines(speed: dict, settings: dict) -> list[str]:
    """The section of each model's time per output (with a column of machines when the records name several)."""
    machine, several = speed_machines(speed)
    lines = ["", f"## Speed (ms per output, frames of 800×448, timed on {machine})", "",
             f"Medians of {1 if settings['smoke'] else settings['speed_repeats']} outputs after a warm-up "
             "(`lanegraph.experiments.speed.bench_model`). "
             "`recompute` runs the model on all T frames for every output (the paper's way); `streaming` caches each "
             "frame's work (Ours: one backbone pass and ground warp per new frame). STSU sees one frame and is timed "
             "at T = 1 only.", "",
             "| model | way | T = 1 | T = 3 | T = 5 |" + (" machine |" if several else ""),
             "|---|---|---|---|---|" + ("---|" if several else "")]
    for name, entry in speed.items():
        for way, row in entry["ms_per_output"].items():
            lines.append(f"| {name} | {way} | " + " | ".join(str(row.get(k, "–")) for k in ("1", "3", "5")) + " |"
                         + (f" {entry.get('machine') or 'not recorded'} |" if several else ""))
    return lines


def results_markdown(result: dict, command: str, plot: Path) -> str:
    """The generated part of docs/results.md from a run's result (``run_paper_benchmark``); ``plot``: the
    ablation's picture, beside which the other pictures lie."""
    evals, speed = result["evaluations"], result["speed"]
    machine, several = speed_machines(speed)
    lines = method_table_lines(result, command) + second_seed_lines(evals) + claim_lines(evals) + behind_lines(evals)
    lines += road_kind_lines(result)
    lines += stability_lines(evals)
    lines += failure_case_lines(result.get("failure_cases"))
    lines += edge_outcome_lines(result.get("edge_outcomes"))
    lines += edge_decoding_lines(result.get("edge_decoding"))
    lines += postmerge_extension_lines(result.get("postmerge_extensions"))
    lines += future_frame_lines(result.get("future_frames"), evals)
    lines += training_ablation_lines(evals, result["trained"])
    lines += shipped_check_lines(result.get("shipped_check"), result.get("shipped_now", False))
    lines += training_lines(result, plot, "more than one machine" if several else machine)
    lines += speed_lines(speed, result["settings"])
    return "\n".join(lines) + "\n"
