"""``lanegraph bench edges``: the benchmark's kept checkpoints with the edge decoding chosen on validation.

No model is trained. For each method the record of ``lanegraph bench paper`` keeps weights for (seed 0's
STSU and Ours; PostMerge runs on that STSU) the stage

1. predicts every labelled frame of ``synthetic:val`` and ``synthetic:test`` once, every query and every
   scored pair, into a cache (:mod:`lanegraph.experiments.prediction_cache`; outside the clone);
2. fits the fused rule (:mod:`lanegraph.graph.edge_decoding`) on the **validation** pairs and chooses its
   edge threshold there by C-F (edges) (:mod:`lanegraph.experiments.edge_decoding_fit`), and end snapping
   on when it costs validation M-F at most :data:`SNAP_MF_TOLERANCE`;
3. scores the test predictions with release 0.2's rule (the head's probability above 0.4) and with the
   chosen decoding, with and without snapping: STSU's metrics, C-F (edges), edge AP, the ceiling and the
   table by distance (:func:`~lanegraph.metrics.score.score_graphs`);
4. writes the record (``edge-decoding.json`` in the record folder) and each checkpoint's decodings into its
   metadata (``metadata.edge_decoding``, by method), the shipped checkpoint's too where its weights are the
   record's Ours.

The test split is only scored, never used to choose anything.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from lanegraph.atomic_files import atomic_write_text
from lanegraph.errors import InputError
from lanegraph.graph.edge_decoding import EdgeDecoding, decode_edges

RECORD_FILE = "edge-decoding.json"
#: Snapping is switched on by default when it lowers validation M-F by at most this (a fraction).
SNAP_MF_TOLERANCE = 0.003
OLD_RULE = "head ≥ 0.4"  # the row label of release 0.2's rule


@dataclass(frozen=True)
class Contender:
    """A method of the record: its label, the record's checkpoint (run name), frame window and way of predicting;
    ``fit`` whether its decoding is chosen here (False: it uses its checkpoint's, e.g. Ours(1) Ours(3)'s)."""

    label: str
    run: str
    past: int
    future: int
    method: str = "model"
    fit: bool = True


CONTENDERS = (Contender("STSU(1)", "stsu", 0, 0), Contender("PostMerge(3)", "stsu", 1, 1, "postmerge"),
              Contender("Ours(3)", "ours", 1, 1), Contender("Ours(1)", "ours", 0, 0, fit=False))
SPACING_S = 2.0
PICTURED = "Ours(3)"  # the method whose junction frames the picture shows


def _cache_name(c: Contender, split: str) -> str:
    return f"{c.run}-p{c.past}f{c.future}-{c.method}-{split}.npz"


def _sequences(split: str, limit: int | None, store: dict) -> list:
    from lanegraph.data.dataset import cached_sequences, open_sequences

    if split not in store:
        store[split] = cached_sequences(open_sequences(f"synthetic:{split}", split, limit), max_frames=None)
    return store[split]


def _score(cached, decoding: EdgeDecoding) -> dict:
    from lanegraph.metrics.score import score_graphs

    preds = [decode_edges(p, decoding) for p in cached.predictions]
    return score_graphs(cached.truths, preds, decoding.exist_threshold, decoding.edge_threshold, per_sequence=True)


def _summary(m: dict) -> dict:
    """What the record keeps of one scoring: the headline numbers, edges (AP, ceiling), by distance, sequence
    means and each sequence's counters (for the paired bootstrap)."""
    keep = ("M-F", "Detect", "C-F", "C-P", "C-R", "samples", "edges", "sequence_mean", "per_sequence",
            "per_sequence_edges", "by_distance")
    return {k: m[k] for k in keep if k in m}


def run_edge_benchmark(record_dir: str | Path = "results/paper", cache_dir: str | Path = "runs/edge-decoding",
                       limit: int | None = None, contenders: tuple[Contender, ...] = CONTENDERS,
                       shipped: str | Path | None = None, progress: bool = True,
                       picture: str | Path | None = None) -> dict:
    """Stages 1–4 of the module docstring; returns the record. ``limit``: the first N sequences of each split
    (tests); ``shipped``: the shipped checkpoint to update when its weights are the record's Ours (default:
    the package's); ``picture``: where to draw Ours(3)'s junction frames by both rules (:func:`decoding_picture`)."""
    from lanegraph.experiments.edge_decoding_fit import choose_decoding, pair_table
    from lanegraph.experiments.prediction_cache import cached_split, predict_split

    record, cache = Path(record_dir), Path(cache_dir)
    for c in contenders:
        if not (record / f"{c.run}.json").exists():
            raise InputError(f"{record / c.run}.json: the record keeps no checkpoint of {c.run!r} (bench paper's "
                             "record, --record DIR)")
    store: dict = {}
    t0 = time.time()
    out: dict = {"command": "lanegraph bench edges", "limit": limit, "spacing_s": SPACING_S, "methods": {}}
    chosen: dict[str, dict[str, EdgeDecoding]] = {}
    for c in contenders:
        ckpt = str(record / f"{c.run}.safetensors")

        def make(split: str, c=c, ckpt=ckpt):
            seqs = _sequences(split, limit, store)
            return lambda: predict_split(ckpt, seqs, c.past, c.future, SPACING_S, c.method, progress,
                                         desc=f"{c.label} {split}")

        entry: dict = {"run": c.run, "past": c.past, "future": c.future, "method": c.method}
        if c.fit:
            val = cached_split(cache / _cache_name(c, "val"), make("val"), progress)
            table = pair_table(val.predictions, val.truths)
            source = (f"lanegraph bench edges: {c.label} on synthetic:val ({len({t.sample_id.rsplit('/', 1)[0] for t in val.truths})} "
                      f"sequences, {len(val.truths)} frames)")
            decoding, tried = choose_decoding(table, source)
            plain, snapped = _score(val, decoding), _score(val, decoding.but(snap_ends=True))
            snap = plain["M-F"] - snapped["M-F"] <= SNAP_MF_TOLERANCE
            decoding = decoding.but(snap_ends=snap, metrics=decoding.metrics | {
                "validation M-F": round(plain["M-F"], 4), "validation M-F snapped": round(snapped["M-F"], 4)})
            chosen.setdefault(c.run, {})[c.method] = decoding
            entry["validation"] = {"rules": tried, "M-F": plain["M-F"], "M-F snapped": snapped["M-F"],
                                   "edge AP": plain["edges"].get("AP"), "pairs": len(table.outcome),
                                   "gt_edges": table.gt_edges, "eval_s": val.eval_s}
        else:
            decoding = chosen.get(c.run, {}).get(c.method)
            if decoding is None:
                raise InputError(f"{c.label}: no decoding fitted for {c.run} {c.method} before it")
        entry["decoding"] = decoding.to_dict()
        test = cached_split(cache / _cache_name(c, "test"), make("test"), progress)
        entry["test"] = {OLD_RULE: _summary(_score(test, EdgeDecoding())),
                         "fused": _summary(_score(test, decoding.but(snap_ends=False))),
                         "fused + snapped": _summary(_score(test, decoding.but(snap_ends=True)))}
        entry["test_eval_s"] = test.eval_s
        out["methods"][c.label] = entry
        if picture is not None and c.label == PICTURED:
            out["picture"] = {"file": Path(picture).name, "method": c.label,
                              "samples": decoding_picture(test, decoding, picture, c.label)}
        if progress:
            t = entry["test"]
            print(f"bench edges: {c.label}: C-F (edges) {100 * t[OLD_RULE]['edges']['C-F']:.2f} -> "
                  f"{100 * t['fused']['edges']['C-F']:.2f}", file=sys.stderr)
    out["seconds"] = round(time.time() - t0, 1)
    out["checkpoints"] = _write_decodings(record, chosen, shipped)
    atomic_write_text(record / RECORD_FILE, json.dumps(out, indent=1) + "\n")
    return out


def _write_decodings(record: Path, chosen: dict[str, dict[str, EdgeDecoding]], shipped: str | Path | None) -> list[str]:
    """Each record checkpoint's metadata gains its methods' decodings (others kept); the shipped checkpoint's
    too where its weights are the record's (the same SHA-256). Returns the files written."""
    from lanegraph.shipped import shipped_checkpoint

    written = []
    shipped_json = Path(shipped) if shipped is not None else shipped_checkpoint()
    shipped_sha = json.loads(shipped_json.read_text(encoding="utf-8"))["sha256"] if shipped_json.exists() else None
    for run, by_method in chosen.items():
        own = record / f"{run}.json"
        targets = [own]
        if shipped_sha is not None and json.loads(own.read_text(encoding="utf-8"))["sha256"] == shipped_sha:
            targets.append(shipped_json)
        for target in targets:
            meta = json.loads(target.read_text(encoding="utf-8"))
            table = dict(meta["metadata"].get("edge_decoding", {}))
            table.update({m: d.to_dict() for m, d in by_method.items()})
            meta["metadata"]["edge_decoding"] = table
            atomic_write_text(target, json.dumps(meta, indent=1) + "\n")
            # The record names the shipped checkpoint by its place in the package, not by a machine's path.
            written.append(f"lanegraph/shipped/{target.name}" if target == shipped_json else str(target))
    return written


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.2f}"


def _interval(a: dict, b: dict, metric: str, edges: bool) -> str:
    """``metric`` of scoring ``a`` minus ``b`` in points with its paired sequence-bootstrap interval."""
    from lanegraph.metrics.bootstrap import paired_bootstrap
    from lanegraph.metrics.edges import summarize_edge_counters
    from lanegraph.metrics.stsu import summarize_counters

    key = "per_sequence_edges" if edges else "per_sequence"
    d = paired_bootstrap(a[key], b[key], metric, summarize=summarize_edge_counters if edges else summarize_counters)
    return f"{100 * d['difference']:+.2f} [{100 * d['low']:+.2f}, {100 * d['high']:+.2f}]"


def edge_decoding_lines(record: dict | None) -> list[str]:
    """docs/results.md's section on the edge decoding, from ``lanegraph bench edges``'s record ([] without one)."""
    if not record:
        return []
    methods = record["methods"]
    lines = ["", "## Connections found: the edge decoding chosen on validation (seed 0, no retraining)", "",
             "Each method's edges scored by the fused rule of `lanegraph.graph.edge_decoding` — a logistic model of the "
             "head's edge probability (of the pair and of its reverse), both lanes' existence, where lane j starts "
             "seen from the end of lane i (the gap, how far ahead and aside, each end's distance to the other curve: "
             "kernels in metres) and the two ends' heading — fitted on every **validation** "
             "frame's pairs (`synthetic:val`, 50 sequences) with its edge threshold chosen there by C-F (edges); end "
             "snapping is on where it costs validation M-F at most "
             f"{100 * SNAP_MF_TOLERANCE:.1f} points. Nothing is chosen on test. The decodings are written into the "
             "checkpoints' metadata, so `predict`, `eval`, `map`, `export` and the demo use them; `--edges head` gives "
             "release 0.2's rule (the head's probability above 0.4), the first row of each method. STSU's C-F counts a "
             "lane linked to itself as correct; the fused rule scores such self-pairs low (a lane's end is far from "
             "its own start), so that column falls where C-F (edges) rises. All 50 test "
             "sequences, every labelled frame, %:", "",
             "| method | edges decided by | threshold | M-F | C-F | C-F (edges) | edge precision | edge recall | edge AP "
             "| ceiling C-F (edges) | ceiling edge recall |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, entry in methods.items():
        dec = entry["decoding"]
        for rule, t in entry["test"].items():
            e = t["edges"]
            thr = 0.4 if rule == OLD_RULE else dec["edge_threshold"]
            name = {OLD_RULE: "head probability (release 0.2)", "fused": "fused",
                    "fused + snapped": "fused, ends snapped"}[rule] + (" ← default" if (
                        rule == "fused + snapped") == dec["snap_ends"] and rule != OLD_RULE else "")
            lines.append(f"| {label} | {name} | {thr:.2f} | {_pct(t['M-F'])} | {_pct(t['C-F'])} | {_pct(e['C-F'])} | "
                         f"{_pct(e['C-P'])} | {_pct(e['C-R'])} | {_pct(e.get('AP'))} | {_pct(e['ceiling']['C-F'])} | "
                         f"{_pct(e['ceiling']['C-R'])} |")
    lines += ["", "The ceiling is each method's own centerlines with a perfect edge decision (every true connection "
              "whose two lanes some kept prediction lies on; docs/metrics.md): what is left to the edges is the gap "
              "between C-F (edges) and it, the rest is the centerlines'. Differences on test, fused against the head's "
              "probability (the same predictions; paired bootstrap over the 50 test sequences, 2,000 resamples), points:",
              "", "| method | C-F (edges) | edge recall | M-F, ends snapped against not |", "|---|---|---|---|"]
    for label, entry in methods.items():
        t = entry["test"]
        lines.append(f"| {label} | {_interval(t['fused'], t[OLD_RULE], 'C-F', True)} | "
                     f"{_interval(t['fused'], t[OLD_RULE], 'C-R', True)} | "
                     f"{_interval(t['fused + snapped'], t['fused'], 'M-F', False)} |")
    if "PostMerge(3)" in methods and "STSU(1)" in methods:
        pm, st = methods["PostMerge(3)"]["test"]["fused"], methods["STSU(1)"]["test"]["fused"]
        lines += ["", f"PostMerge(3) against STSU(1) (one checkpoint, seed 0; PostMerge clips merged lanes to the "
                  f"camera's view and refits them, docs/postmerge.md): M-F {_interval(pm, st, 'M-F', False)}, "
                  f"C-F (edges) {_interval(pm, st, 'C-F', True)} points."]
    lines += ["", "By distance ahead (docs/metrics.md: points and edges by where they lie), the default decoding "
              "against the head's probability, %:", "",
              "| method | edges decided by | band | M-F | C-F (edges) | edge recall |", "|---|---|---|---|---|---|"]
    for label, entry in methods.items():
        chosen = "fused + snapped" if entry["decoding"]["snap_ends"] else "fused"
        for rule in (OLD_RULE, chosen):
            for band, b in entry["test"][rule].get("by_distance", {}).items():
                lines.append(f"| {label} | {'head' if rule == OLD_RULE else rule} | {band} | {_pct(b['M-F'])} | "
                             f"{_pct(b['C-F (edges)'])} | {_pct(b['edge recall'])} |")
    lines += ["", "How each decoding was chosen, on validation (every frame of `synthetic:val`), %:", "",
              "| method | rule | threshold | C-F (edges) | edge recall | edge precision |", "|---|---|---|---|---|---|"]
    for label, entry in methods.items():
        if "validation" not in entry:
            continue
        for rule, r in entry["validation"]["rules"].items():
            lines.append(f"| {label} | {rule} | {r['threshold']:.2f} | {_pct(r['C-F'])} | {_pct(r['C-R'])} | "
                         f"{_pct(r['C-P'])} |")
    lines += ["", "| method | weights (intercept, " + ", ".join(_feature_names()) + ") | validation M-F | "
              "… ends snapped | snapping |", "|---|---|---|---|---|"]
    for label, entry in methods.items():
        if "validation" not in entry:
            continue
        v, dec = entry["validation"], entry["decoding"]
        lines.append(f"| {label} | " + ", ".join(f"{w:.3f}" for w in dec["weights"]) + f" | {_pct(v['M-F'])} | "
                     f"{_pct(v['M-F snapped'])} | {'on' if dec['snap_ends'] else 'off'} |")
    if "picture" in record:
        pic = record["picture"]
        lines += ["", f"{pic['method']}'s decided graphs on the test frames with the most true edges "
                  f"({', '.join(pic['samples'])}), by the head's probability (top) and by the fused rule (bottom), over "
                  "the ground truth (grey); dashed arrows are the decided edges:", "",
                  f"![edge decoding](img/{pic['file']})"]
    predicting = sum(e.get("validation", {}).get("eval_s", 0.0) + e.get("test_eval_s", 0.0) for e in methods.values())
    lines += ["", f"Predicting the caches (every query of val and test, once per method) took {predicting / 3600:.1f} h "
              f"of this project's 2-core CPU, other work beside it; fitting and scoring from them "
              f"{record['seconds'] / 60:.0f} min:", "", "```bash",
              "lanegraph bench edges   # the caches in runs/edge-decoding (--cache DIR); a rerun reads them", "```"]
    return lines


def _feature_names() -> list[str]:
    from lanegraph.graph.edge_decoding import FEATURES

    return list(FEATURES)


def decoding_picture(test, decoding: EdgeDecoding, path: str | Path, label: str, frames: int = 3) -> list[str]:
    """Side by side, for the ``frames`` test frames (of different sequences) with the most ground-truth edges: the
    decided graph by the head's probability above 0.4 and by ``decoding``, over the ground truth (grey); written
    to ``path`` (PNG). Returns the sample ids drawn."""
    import dataclasses

    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lanegraph.graph.edge_decoding import decide_graph
    from lanegraph.viz.bev_plot import plot_bev

    order = sorted(range(len(test.truths)), key=lambda k: -len(test.truths[k].edges))
    picked, seen = [], set()
    for k in order:
        seq = test.truths[k].sample_id.rsplit("/", 1)[0]
        if seq not in seen:
            picked.append(k)
            seen.add(seq)
        if len(picked) == frames:
            break
    fig, axes = plt.subplots(2, len(picked), figsize=(4.6 * len(picked), 9.6), dpi=90, squeeze=False)
    for col, k in enumerate(picked):
        pred, truth = test.predictions[k], test.truths[k]
        for row, (name, dec) in enumerate((("head ≥ 0.4", EdgeDecoding()), ("fused", decoding))):
            graph = decide_graph(pred, dec)
            n = int((graph.edges[:, 0] != graph.edges[:, 1]).sum()) if len(graph.edges) else 0
            # Every decided edge drawn alike: the two rules' scores are on different scales (plot_bev fades by score).
            shown = dataclasses.replace(graph, edge_scores=np.ones(len(graph.edges)))
            plot_bev(shown, axes[row, col], reference=truth,
                     title=f"{label} {truth.sample_id}\n{name}: {len(graph)} lanes, {n} edges ({len(truth.edges)} true)")
    fig.tight_layout()
    fig.savefig(path, pil_kwargs={"compress_level": 3})
    plt.close(fig)
    return [test.truths[k].sample_id for k in picked]
