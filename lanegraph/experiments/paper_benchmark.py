"""``lanegraph bench paper``: the paper's comparison, reproduced on the synthetic benchmark with one command.

Run by run (:data:`RUNS`) it trains, evaluates and times; then it writes the document. Every stage is
resumable: a finished one is read back from the record (``results/paper``, committed, so a fresh clone
goes on where the last run stopped), an interrupted training resumes exactly from its run folder
(``runs/paper``) or, where that is gone, from the copy the record keeps of it at every checkpoint
(``results/paper/in-progress``: a run longer than one sitting goes on in a fresh clone).

1. train from scratch: STSU (one frame) and Ours (1 to 3 frames within ±3 s; one checkpoint serves
   every window) with seeds 0 and 1, STETR (three frames) with seed 0 — ``configs/paper-stsu.yaml``,
   ``configs/paper-ours.yaml`` and ``configs/paper-stetr.yaml``, 18,000 samples from 900 training scenes,
   validated on all 50 val sequences — and the four rows of Ours' training ablation on a smaller budget
   (:data:`ABLATION_ROWS`). The checkpoint with the best validation M-F goes into the record (weights
   only, half precision; STSU's and Ours' of seed 0, see ``Run.weights_kept``; the others' wait in
   ``in-progress/NAME-weights`` until the stages below that need them are recorded) with the training
   log and time; a record or run folder trained with another config is refused, not mixed in;
2. evaluate on ``synthetic:test`` (all 50 sequences) at 2 s spacing: STSU(1), PostMerge(3) on STSU's
   single-frame estimates, Ours with past ∈ {0, 1, 2} × future ∈ {0, 1, 2} frames (the one-checkpoint
   ablation, in one pass: :mod:`lanegraph.experiments.frame_ablation`; Ours(1) and Ours(3) are two of its
   cells), STETR(3); the seed-1 and ablation runs' evaluations carry their run's suffix (``STSU(1) seed 1``),
   and the ablation rows are evaluated on Ours(1) and Ours(3) only (the grid's corners);
3. time each model (ms per output for T = 1, 3, 5; streaming for Ours); score a main run's last two
   validations on every val frame (:mod:`lanegraph.experiments.plateau_check`); sort the predicted edges
   of STSU(1), PostMerge(3), STETR(3) and Ours(3) by outcome (:mod:`lanegraph.experiments.edge_outcomes`);
   on the same frames, score the lanes PostMerge(3) extends as STSU alone predicted them and once merged
   (:mod:`lanegraph.experiments.postmerge_extensions`); evaluate seed 0's Ours(p0,f1) and Ours(p0,f2) again
   with the frames 1.5 s apart, both future frames inside the offsets it trains with (:data:`FUTURE_FRAMES`);
4. write ``docs/results.md`` (the table of docs/design.md §1 beside the paper's numbers, the checks of the
   paper's claims, training times, speed), ``docs/img/ablation.png`` and ``docs/img/paper-training.png``.

``--smoke`` runs the same pipeline with tiny models, a few steps and one sequence: it checks that
everything fits together, not what it measures. Test frames are rendered once and kept in memory
for all evaluations.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lanegraph.atomic_files import atomic_write_text
from lanegraph.config import load_config
from lanegraph.data.dataset import cached_sequences
from lanegraph.experiments.plateau_check import PLATEAU_M_F, plateau_check
from lanegraph.errors import InputError

# Each model's training config, a file of the configs folder (the repository's configs/: --configs DIR).
CONFIGS = {"stsu": "paper-stsu.yaml", "stetr": "paper-stetr.yaml", "ours": "paper-ours.yaml"}
# The record's folder of trainings in progress (see keep_progress): what a fresh clone resumes from.
IN_PROGRESS = "in-progress"
# The methods of the document's tables, in the paper's order.
METHODS = ("STSU(1)", "PostMerge(3)", "STETR(3)", "Ours(1)", "Ours(3)")


@dataclass(frozen=True)
class Run:
    """One training of the benchmark and what is measured on its checkpoint.

    ``evaluations``: label → (past, future, method), or (P, F, "grid") for Ours' one-checkpoint ablation
    over past ∈ 0…P × future ∈ 0…F in one pass (labels ``Ours(pP,fF)``), or (P, F, "corners") for the
    grid's two corners only, one frame and the whole window (what the training ablation's table shows).
    ``suffix`` is appended to every label in the record (the seed-1 and ablation runs' evaluations stand
    beside the seed-0 ones).
    """

    name: str
    model: str  # a key of CONFIGS
    overrides: tuple[str, ...]
    evaluations: dict
    suffix: str = ""
    timed: bool = False  # speed measured on this run's checkpoint
    group: str = "main"  # main (the full budget) or ablation (a smaller one, the same for all four)
    # The evaluated checkpoint goes into the record: for the two models of the headline comparison (STSU
    # and Ours, seed 0) only. The other rows keep their log and evaluations: every committed weight file
    # stays in every clone (the record aims at a pack under 300 MiB), and they are measured once, not reused.
    weights_kept: bool = False


# The ablation's training budget (6,000 samples) and its rows: Ours' three training changes added one at a
# time on top of the base (each one config flag; configs/paper-ours.yaml has all three).
ABLATION_SCHEDULE = ("optim.steps=3000", "val_every=1000")
ABLATION_ROWS = (("base", ("data.random_frames=false", "model.mask_unseen=false", "data.window_s=2.0")),
                 ("+ frame dropout", ("model.mask_unseen=false", "data.window_s=2.0")),
                 ("+ masking", ("data.window_s=2.0",)),
                 ("+ offsets", ()))
# The training speed-ups of the paper configs turned off: attention dropout as the residual one, the stem trained.
SPEEDUPS_OFF = ("model.attention_dropout=null", "model.frozen_stem=false")
WITHOUT_SPEEDUPS = "+ offsets, without the speed-ups"
_STSU_EVALS = {"STSU(1)": (0, 0, "model"), "PostMerge(3)": (1, 1, "postmerge")}
# In the order they are trained: the headline comparison first (STSU and Ours, seeds 1 and 0: what the
# claims need decided, should the budget run out), then STETR, then the ablation and the speed check. Seed 1
# of STSU comes first: on the 6,000-step schedule it was still rising at its end (results/paper-6000-steps),
# and it is the cheapest run to show whether the 9,000-step one reaches the plateau.
RUNS = (Run("stsu-seed1", "stsu", ("seed=1",), _STSU_EVALS, suffix=" seed 1"),
        Run("stsu", "stsu", (), _STSU_EVALS, timed=True, weights_kept=True),
        Run("ours-seed1", "ours", ("seed=1",), {"Ours(grid)": (2, 2, "grid")}, suffix=" seed 1"),
        Run("ours", "ours", (), {"Ours(grid)": (2, 2, "grid")}, timed=True, weights_kept=True),
        Run("stetr", "stetr", (), {"STETR(3)": (1, 1, "model")}, timed=True),
        *(Run(f"ours-ablation{k}", "ours", ABLATION_SCHEDULE + flags, {"Ours(grid)": (1, 1, "corners")},
              suffix=f" [{label}]", group="ablation") for k, (label, flags) in enumerate(ABLATION_ROWS)),
        # What the training speed-ups cost in accuracy: the last ablation row without them.
        Run("ours-without-speedups", "ours", ABLATION_SCHEDULE + SPEEDUPS_OFF, {"Ours(grid)": (1, 1, "corners")},
            suffix=f" [{WITHOUT_SPEEDUPS}]", group="speed check"))
SEED_SUFFIXES = ("", " seed 1")  # the main rows' two training seeds, as evaluation labels carry them
# The kinds of road the document breaks each method's numbers down by: (label, which sequences, from road_kinds).
ROAD_GROUPS = (("all", lambda k: True), ("city grid", lambda k: k["layout"] == "grid"),
               ("corridor", lambda k: k["layout"] == "corridor"), ("roundabout", lambda k: k["layout"] == "roundabout"),
               ("flat ground", lambda k: not k["rolling"]), ("rolling terrain", lambda k: k["rolling"]),
               ("right-hand traffic", lambda k: not k["left_hand"]), ("left-hand traffic", lambda k: k["left_hand"]))
# nuScenes, M-F / Detect / C-F in % (docs/design.md §1).
PAPER = {"STSU(1)": (56.7, 59.9, 55.2), "PostMerge(3)": (57.3, 59.9, 56.0), "STETR(3)": (57.2, 60.0, 61.2),
         "Ours(1)": (58.3, 60.0, 61.0), "Ours(3)": (58.8, 60.3, 61.3)}
SMOKE_OVERRIDES = ["model.image_width=160", "model.image_height=96", "model.d_model=32", "model.n_heads=2",
                   "model.ffn_dim=32", "model.n_encoder=1", "model.n_decoder=1", "model.n_queries=8",
                   "model.feature_channels=8", "model.bev_resolution_m=2.0", "model.bev_downsample=2",
                   "model.weights=none", "model.backbone=resnet18", "optim.steps=2", "optim.warmup_steps=0",
                   "data.train_limit=2", "data.val_limit=1", "val_every=1000", "checkpoint_every=1"]


# What follows this line in docs/results.md is prose written from the measurements (why a claim fails);
# regenerating the document keeps it.
HAND_WRITTEN = "<!-- Written by hand below this line, from the measurements above; kept when the document is regenerated. -->"


@dataclass(frozen=True)
class PaperSettings:
    eval_split: str = "test"
    eval_limit: int = 50
    spacing_s: float = 2.0
    speed_repeats: int = 15
    smoke: bool = False


def paper_configs(configs_dir: str | Path = "configs") -> dict[str, Path]:
    """Each model's config file in ``configs_dir``; one missing is an InputError (before anything runs)."""
    paths = {name: Path(configs_dir) / file for name, file in CONFIGS.items()}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise InputError(f"{', '.join(missing)}: not found; run from the repository root (its configs/) or pass "
                         "--configs DIR")
    return paths


def run_config(run: Run, configs: dict[str, Path], smoke: bool = False):
    """The training config of ``run``: its model's file with the run's overrides (tiny ones on top with ``smoke``)."""
    return load_config(configs[run.model], list(run.overrides) + (SMOKE_OVERRIDES if smoke else []))


def _train(run: Run, configs: dict[str, Path], out: Path, record: Path, settings: PaperSettings, progress: bool) -> dict:
    """Train (or resume, or read back) one run; returns its checkpoint in the record and training time.

    Training runs in ``out/NAME`` (checkpoints with optimizer state, resumed exactly after an interruption);
    when it is done, the evaluated checkpoint (best validation M-F) goes into the record without its
    optimizer state, in half precision, with the training log, and ``out/NAME`` is no longer needed.
    """
    from lanegraph.config import config_to_dict
    from lanegraph.models.checkpoint import export_model_checkpoint, validated_checkpoints
    from lanegraph.training.trainer import Trainer

    name = run.name
    cfg = run_config(run, configs, settings.smoke)
    wanted = config_to_dict(cfg)
    trained_path = record / "training.json"
    trained = json.loads(trained_path.read_text()) if trained_path.exists() else {}
    run_dir, saved = out / name, record / IN_PROGRESS / name
    if name in trained:
        _same_config(trained[name], wanted, trained_path, name, "move the record aside or give --record an empty folder")
        return _recorded(trained[name], record, stage_folder(record, name))
    done = run_dir / "done.json"
    if done.exists():  # trained by an earlier invocation that stopped before recording it
        result = json.loads(done.read_text())
        _same_config(result, wanted, done, name, f"delete {run_dir} or give another --out")
    else:
        if restore_progress(saved, run_dir):
            print(f"bench paper: {name}: resuming from the record's training in progress ({saved})", file=sys.stderr)
        trainer = Trainer(cfg, run_dir)
        timing = run_dir / "timing.json"
        resumed = trainer.resume()
        spent = json.loads(timing.read_text()) if resumed and timing.exists() else {}
        wall, cpu = spent.get("train_s", 0.0), spent.get("cpu_s", 0.0)
        print(f"bench paper: training {name} from step {trainer.step} of {cfg.optim.steps}", file=sys.stderr)
        chunk = max(cfg.checkpoint_every, 1)
        while trainer.step < cfg.optim.steps:  # in chunks, so the time spent survives an interruption
            t0, c0 = time.time(), time.process_time()
            trainer.run(progress=progress, stop_after=chunk)
            wall, cpu = wall + time.time() - t0, cpu + time.process_time() - c0
            atomic_write_text(timing, json.dumps({"train_s": wall, "cpu_s": cpu, "step": trainer.step}) + "\n")
            if trainer.step < cfg.optim.steps:
                keep_progress(run_dir, saved)
        result = {"checkpoint": str(run_dir / ("best.json" if (run_dir / "best.json").exists() else "last.json")),
                  "train_s": round(wall, 1), "cpu_s": round(cpu, 1), "steps": cfg.optim.steps, "config": wanted}
        atomic_write_text(done, json.dumps(result) + "\n")
    record.mkdir(parents=True, exist_ok=True)
    # Evaluated in half precision either way. What the run's later stages need and the record does not keep
    # (the weights of a run whose weights are not kept, a main run's last two validations for the plateau
    # check) waits in the record's in-progress folder until those stages are recorded: a run folder does not
    # survive a move to a fresh machine, a committed record does.
    stage = stage_folder(record, name)
    evaluated = record / f"{name}.json" if run.weights_kept else stage / EVALUATED
    export_model_checkpoint(result["checkpoint"], evaluated, dtype="float16")
    if run.group == "main":
        for v in validated_checkpoints(run_dir)[-2:]:
            export_model_checkpoint(v, stage / v.name, dtype="float16")
    meta = json.loads(evaluated.read_text(encoding="utf-8")).get("metadata", {})
    atomic_write_text(record / f"{name}-log.jsonl", (run_dir / "log.jsonl").read_text(encoding="utf-8"))
    # The run's entry is written last: a record holds a run only once its files are all there.
    trained[name] = {"checkpoint": f"{name}.json" if run.weights_kept else None, "train_s": result["train_s"],
                     "cpu_s": result.get("cpu_s"), "steps": result["steps"], "evaluated_step": meta.get("step"),
                     "evaluated_val": meta.get("val"), "config": wanted}
    atomic_write_text(trained_path, json.dumps(trained, indent=1) + "\n")
    _drop_in_progress(saved)
    return _recorded(trained[name], record, stage)


def _drop_in_progress(saved: Path) -> None:
    """Delete a stage's copy in progress from the record once the stage is recorded (and the in-progress
    folder once it holds nothing)."""
    shutil.rmtree(saved, ignore_errors=True)
    if saved.parent.exists() and not any(saved.parent.iterdir()):
        saved.parent.rmdir()


# What a trained run's later stages need and the record does not keep, in ``in-progress/NAME-weights``: the
# evaluated checkpoint of a run whose weights are not kept (Run.weights_kept) and, for a main run, the
# validated-STEP checkpoints of its last two validations (the plateau check's pair); all half precision.
STAGE_WEIGHTS, EVALUATED = "-weights", "evaluated.json"
PLATEAU_PARTIAL = "plateau-check-partial.json"  # the plateau check's first score, kept beside its checkpoints


def stage_folder(record: Path, name: str) -> Path:
    """Where run ``name``'s later stages find what they need and the record does not keep (:data:`STAGE_WEIGHTS`)."""
    return record / IN_PROGRESS / (name + STAGE_WEIGHTS)


def _weights_gone(record: Path, run: Run, what: str) -> InputError:
    """The one-line error for a recorded run whose weights are neither in the record nor in its stage folder."""
    return InputError(f"{record / 'training.json'}: {run.name}: its weights are not kept in the record and "
                      f"{stage_folder(record, run.name)} is gone, so {what}: delete its entry "
                      "to train it again")


def _recorded(entry: dict, record: Path, stage: Path) -> dict:
    """A recorded run's entry with ``checkpoint`` as a path to evaluate: the record's file, or for a run whose
    weights the record does not keep, the half-precision copy in its stage folder (None once that is gone)."""
    if entry["checkpoint"] is not None:
        return entry | {"checkpoint": str(record / entry["checkpoint"])}
    return entry | {"checkpoint": str(stage / EVALUATED) if (stage / EVALUATED).exists() else None}


def _same_config(entry: dict, wanted: dict, source: Path, name: str, remedy: str) -> None:
    """Refuse a run trained with another config than this one's: its numbers would not be comparable."""
    if "config" not in entry:  # written before configs were recorded: the schedule is all there is to compare
        if int(entry["steps"]) != wanted["optim"]["steps"]:
            raise InputError(f"{source}: {name} was trained {entry['steps']} steps, this run trains "
                             f"{wanted['optim']['steps']}: {remedy}")
        raise InputError(f"{source}: {name} was recorded without its config, so it cannot be checked against this "
                         f"run's: {remedy}")
    from lanegraph.config import config_from_dict, config_to_dict

    # With the defaults filled in, so that a key added to the config since then is no difference.
    recorded = config_to_dict(config_from_dict(entry["config"], str(source)))
    for section, values in wanted.items():
        for key, value in (values.items() if isinstance(values, dict) else [(None, values)]):
            had = recorded.get(section, {}) if key is not None else recorded.get(section)
            had = had.get(key) if key is not None and isinstance(had, dict) else had
            if had != value:
                where = section if key is None else f"{section}.{key}"
                raise InputError(f"{source}: {name} was trained with {where}={had!r}, this run uses {value!r}: {remedy}")


def keep_progress(run: Path, saved: Path) -> None:
    """Copy a training in progress into the record (``saved``), to resume elsewhere: the last checkpoint
    with its optimizer state (the moments in bfloat16: :func:`compact_training_checkpoint`), the log and
    the time spent, and the best checkpoint and the latest validation's without optimizer state, in float16
    (they are only evaluated). Replaces an earlier copy as a whole. The record is committed, and every committed
    file stays in every clone's history: these keep a resumable state at about 44 MB instead of 70 MB for Ours."""
    from lanegraph.models.checkpoint import compact_training_checkpoint, export_model_checkpoint, validated_checkpoints

    tmp = saved.with_name(saved.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    compact_training_checkpoint(run / "last.json", tmp / "last.json")
    for f in ("log.jsonl", "timing.json"):
        shutil.copy2(run / f, tmp / f)
    # The latest validation's weights: the next validation, after the resume, pairs with it (plateau_check).
    for v in validated_checkpoints(run)[-1:]:
        export_model_checkpoint(v, tmp / v.name, dtype="float16")
    if (run / "best.json").exists():
        export_model_checkpoint(run / "best.json", tmp / "best.json", dtype="float16")
    shutil.rmtree(saved, ignore_errors=True)
    tmp.rename(saved)


def restore_progress(saved: Path, run: Path) -> bool:
    """Put a training in progress kept in the record back into its run folder, unless the run folder
    is as far or further; returns whether it did."""
    if not (saved / "last.json").exists():
        return False

    def step(folder: Path) -> int:
        f = folder / "last.json"
        return int(json.loads(f.read_text(encoding="utf-8"))["metadata"]["step"]) if f.exists() else -1

    if step(run) >= step(saved):
        return False
    run.mkdir(parents=True, exist_ok=True)
    for f in run.iterdir():  # the run folder's own files are of an earlier step: all replaced
        f.unlink()
    for f in saved.iterdir():
        shutil.copy2(f, run / f.name)
    return True


def _evaluate(checkpoint: str, seqs: list, past: int, future: int, spacing_s: float, method: str = "model") -> dict:
    from lanegraph.inference.evaluate import evaluate_model
    from lanegraph.models.checkpoint import load_model

    model, _, _ = load_model(checkpoint)
    m, _ = evaluate_model(model, seqs, past, future, spacing_s, method, per_sequence=True)
    return _metrics(m)


def _metrics(m: dict) -> dict:
    """What the document shows of an evaluation: the three metrics, their parts, the strict variant, C-F
    (edges), the means over sequences, and each sequence's counters (for the paired bootstrap)."""
    return {k: m[k] for k in ("M-F", "Detect", "C-F", "mean_precision", "mean_recall", "C-P", "C-R")} | {
        "samples": m["samples"], "strict": {k: m["strict"][k] for k in ("M-F", "Detect", "C-F")},
        "edges": {k: m["edges"][k] for k in ("C-F", "C-P", "C-R", "tp", "fp", "fn")},
        "sequence_mean": m["sequence_mean"], "per_sequence": m["per_sequence"],
        "per_sequence_edges": m["per_sequence_edges"]} | ({"stability": m["stability"]} if "stability" in m else {})


# Metrics a claim is checked on beyond STSU's own keys ("M-F", "C-F", ...): how to read each off an evaluation.
EDGES, SEQ_MEAN = "C-F (edges)", "M-F (sequence mean)"


def metric_value(e: dict, metric: str) -> float | None:
    """An evaluation's ``metric`` (a fraction), or None where the evaluation predates it."""
    if metric == EDGES:
        return e["edges"]["C-F"] if "edges" in e else None
    if metric == SEQ_MEAN:
        if "sequence_mean" in e:
            return e["sequence_mean"]["M-F"]
        own = _sequence_m_f(e)  # older records: from each sequence's own counters
        return sum(own.values()) / len(own) if own else None
    return e[metric]


def _sequence_m_f(e: dict) -> dict[str, float]:
    """Each sequence's own M-F, from an evaluation's per-sequence counters ({} without them)."""
    from lanegraph.metrics.stsu import summarize_counters

    return {s: summarize_counters(c)["M-F"] for s, c in e.get("per_sequence", {}).items()}


def _bootstrap_input(e: dict, metric: str):
    """(per-sequence counters, summariser, key) for :func:`~lanegraph.metrics.bootstrap.paired_bootstrap`, or None."""
    from lanegraph.metrics.edges import summarize_edge_counters
    from lanegraph.metrics.stsu import summarize_counters

    if metric == EDGES:
        return (e["per_sequence_edges"], summarize_edge_counters, "C-F") if "per_sequence_edges" in e else None
    if "per_sequence" not in e:
        return None
    if metric == SEQ_MEAN:  # a mean over sequences is a ratio of sums too: (Σ M-F_s, Σ 1)
        per = {s: [m_f, 1.0] for s, m_f in _sequence_m_f(e).items()}
        return per, lambda c: {"M-F": c[0] / c[1]}, "M-F"
    return e["per_sequence"], summarize_counters, metric


def _evaluate_grid(checkpoint: str, seqs: list, past: int, future: int, spacing_s: float, progress: bool,
                   corners: bool = False, partial: Path | None = None,
                   windows: list[tuple[int, int]] | None = None) -> dict:
    """Ours' grid of windows (or its corners, or only ``windows``) in one pass; ``partial`` keeps each finished
    test sequence's predictions, so that an evaluation stopped with the session goes on (``evaluate_frame_grid``)."""
    from lanegraph.experiments.frame_ablation import evaluate_frame_grid
    from lanegraph.models.checkpoint import load_model

    model, _, meta = load_model(checkpoint)
    windows = [(0, 0), (past, future)] if corners else windows
    identity = {"checkpoint": Path(checkpoint).name, "step": meta.get("step"), "val": meta.get("val")}
    grid, _ = evaluate_frame_grid(model, seqs, past, future, spacing_s, progress, per_sequence=True, windows=windows,
                                  partial=partial, identity=identity)
    return {w: _metrics(m) | {"earlier_s": m.get("earlier_s", 0.0)} for w, m in grid.items()}


# The checkpoint `lanegraph demo` ships is replaced by the benchmark's Ours (seed 0) only if that has the
# higher M-F on all of synthetic:val with one frame and with three; both are evaluated here on the same frames.
SHIPPED_RIVAL, SHIPPED_CHECK = "ours", "shipped-check.json"
PLATEAU_CHECK = "plateau-check.json"  # the main runs' last two validations on every val frame (plateau_check)
FAILURE_CASES, FAILURE_PICTURE = "failure-cases.json", "paper-failures.png"  # where Ours(3) trails STSU(1) most
EDGE_OUTCOMES = "edge-outcomes.json"  # what each method's predicted edges are (edge_outcomes)
# What PostMerge's merging does to the lanes it extends (postmerge_extensions), of the run named here.
POSTMERGE_RUN, POSTMERGE_EXTENSIONS = "stsu", "postmerge-extensions.json"
# Whether a second future frame costs M-F because at 2 s spacing it lies at +4 s, beyond the ±3 s Ours trains
# with, or because training never shows two future frames: seed 0's Ours(p0,f1) and Ours(p0,f2) once more
# with the frames this far apart, both future frames then inside the trained offsets.
FUTURE_FRAMES, FUTURE_SPACING_S = "future-frames.json", 1.5
_SHIPPED_WINDOWS = {"Ours(1)": (0, 0), "Ours(3)": (1, 1)}


def _shipped_check(checkpoint: str, record: Path, val_sequences, settings: PaperSettings, progress: bool) -> dict:
    """The benchmark's Ours and the shipped checkpoint on ``synthetic:val`` (all 50 sequences; one in a smoke
    run) with one frame and three → {"benchmark"/"shipped": {"Ours(1)"/"Ours(3)": metrics}, "beats": bool,
    "eval_s"}, kept in the record's :data:`SHIPPED_CHECK` and read back from there. ``val_sequences()`` gives
    the val frames (rendered once for every check of the run)."""
    from lanegraph.shipped import shipped_checkpoint

    path = record / SHIPPED_CHECK
    if path.exists():
        return json.loads(path.read_text(encoding="utf-8"))
    print("bench paper: the benchmark's Ours against the shipped checkpoint on synthetic:val", file=sys.stderr)
    seqs = val_sequences()
    t0, spent, out = time.time(), 0.0, {"split": "val", "sequences": len(seqs)}
    for who, ckpt in (("benchmark", checkpoint), ("shipped", str(shipped_checkpoint()))):
        grid = _evaluate_grid(ckpt, seqs, 1, 1, settings.spacing_s, progress, corners=True,
                              partial=record / IN_PROGRESS / f"shipped-check-{who}")
        spent += max(e.pop("earlier_s") for e in grid.values())
        out[who] = {label: {k: v for k, v in grid[w].items() if not k.startswith("per_sequence")}
                    for label, w in _SHIPPED_WINDOWS.items()}
    out["beats"] = all(out["benchmark"][k]["M-F"] > out["shipped"][k]["M-F"] for k in _SHIPPED_WINDOWS)
    out["eval_s"] = round(time.time() - t0 + spent, 1)
    atomic_write_text(path, json.dumps(out, indent=1) + "\n")
    for who in ("benchmark", "shipped"):
        _drop_in_progress(record / IN_PROGRESS / f"shipped-check-{who}")
    return out


def run_paper_benchmark(out_dir: str | Path = "runs/paper", doc: str | Path = "docs/results.md",
                        plot: str | Path = "docs/img/ablation.png", settings: PaperSettings = PaperSettings(),
                        progress: bool = True, command: str = "lanegraph bench paper",
                        record_dir: str | Path = "results/paper", configs_dir: str | Path = "configs") -> dict:
    """Every stage, model by model (train, evaluate, time), then the document.

    ``record_dir`` keeps what each finished stage measured — the evaluated checkpoints (weights only), the
    training logs and times, the evaluations and timings — and every stage found there is read back, so a
    run goes on from wherever it stopped, in a fresh clone too once the record is committed. ``out_dir``
    holds the training runs in progress (optimizer state; not committed). ``configs_dir`` holds the models'
    configs (:data:`CONFIGS`).
    """
    from lanegraph.data.synthetic_splits import benchmark_sequences, road_kinds

    configs = paper_configs(configs_dir)
    out, record = Path(out_dir), Path(record_dir)
    out.mkdir(parents=True, exist_ok=True)
    record.mkdir(parents=True, exist_ok=True)
    t_start = time.time()
    limit = 1 if settings.smoke else settings.eval_limit
    seqs = None  # test frames, rendered once on first need and kept in memory for every evaluation
    evals_path, speed_path = record / "evaluations.json", record / "speed.json"
    evals = json.loads(evals_path.read_text()) if evals_path.exists() else {}
    speed = json.loads(speed_path.read_text()) if speed_path.exists() else {}
    plateau_path = record / PLATEAU_CHECK
    plateau = json.loads(plateau_path.read_text()) if plateau_path.exists() else {}
    edges_path = record / EDGE_OUTCOMES
    edges = json.loads(edges_path.read_text()) if edges_path.exists() else {}
    extensions_path = record / POSTMERGE_EXTENSIONS
    extensions = json.loads(extensions_path.read_text()) if extensions_path.exists() else None
    future_path = record / FUTURE_FRAMES
    future = json.loads(future_path.read_text()) if future_path.exists() else None
    val_seqs = []  # every val frame, for the plateau and shipped checks, rendered on first need

    def val_sequences() -> list:
        if not val_seqs:
            val_seqs.extend(cached_sequences(benchmark_sequences("val", 1 if settings.smoke else 50), max_frames=None))
        return val_seqs

    def test_sequences() -> list:
        nonlocal seqs
        seqs = seqs or cached_sequences(benchmark_sequences(settings.eval_split, limit), max_frames=None)
        return seqs
    trained, shipped = {}, None
    for run in RUNS:
        trained[run.name] = _train(run, configs, out, record, settings, progress)
        checkpoint = trained[run.name]["checkpoint"]
        for label, (p, f, method) in run.evaluations.items():
            key = label + run.suffix
            earlier = evals.get(key)
            if earlier is not None and (method in ("grid", "corners") or "stability" in earlier):
                continue
            # An evaluation from before the stability measures is made again (the same predictions and
            # scores, the stability added); the time it took first stays counted in the run's total.
            replaced_s = earlier.get("eval_s", 0.0) + earlier.get("eval_s_replaced", 0.0) if earlier else 0.0
            if checkpoint is None:
                raise _weights_gone(record, run, f"{key} cannot be evaluated")
            print(f"bench paper: evaluating {key}", file=sys.stderr)
            t0 = time.time()
            if method in ("grid", "corners"):  # the ablation in one pass: each frame's BEV map computed once
                grid = _evaluate_grid(checkpoint, test_sequences(), p, f, settings.spacing_s, progress,
                                      corners=method == "corners", partial=record / IN_PROGRESS / f"{run.name}-evaluation")
                # Its time includes what earlier runs spent on the sequences they finished (a resumed evaluation).
                spent = time.time() - t0 + max(e.pop("earlier_s") for e in grid.values())
                for (gp, gf), e in grid.items():
                    evals[f"Ours(p{gp},f{gf}){run.suffix}"] = e | {"eval_s_grid": round(spent, 1)}
                evals[key] = {"eval_s": round(spent, 1)}
            else:
                evals[key] = _evaluate(checkpoint, test_sequences(), p, f, settings.spacing_s, method)
                evals[key]["eval_s"] = round(time.time() - t0, 1)
                if replaced_s:
                    evals[key]["eval_s_replaced"] = round(replaced_s, 1)
            atomic_write_text(evals_path, json.dumps(evals, indent=1) + "\n")
            _drop_in_progress(record / IN_PROGRESS / f"{run.name}-evaluation")
        if run.timed and run.model not in speed:
            if checkpoint is None:
                raise _weights_gone(record, run, "it cannot be timed")
            speed[run.model] = _speed(checkpoint, settings)
            atomic_write_text(speed_path, json.dumps(speed, indent=1) + "\n")
        stage = stage_folder(record, run.name)
        if run.group == "main" and run.name not in plateau:
            print(f"bench paper: {run.name}: its last two validations on every synthetic:val frame", file=sys.stderr)
            # A run trained before the stage folder existed has its pair in its run folder, if anywhere.
            pair, partial = (stage, stage / PLATEAU_PARTIAL) if stage.exists() else (out / run.name, None)
            plateau[run.name] = plateau_check(pair, val_sequences(), progress, log=record / f"{run.name}-log.jsonl",
                                              partial=partial)
            atomic_write_text(plateau_path, json.dumps(plateau, indent=1) + "\n")
        for key, contender in _edge_outcome_contenders(run, checkpoint).items():
            if key not in edges:
                edges[key] = _edge_outcome(key, contender, run, test_sequences, settings, progress)
                atomic_write_text(edges_path, json.dumps(edges, indent=1) + "\n")
        if run.name == POSTMERGE_RUN and extensions is None:
            extensions = _postmerge_extensions(checkpoint, run, test_sequences, settings, progress)
            atomic_write_text(extensions_path, json.dumps(extensions, indent=1) + "\n")
        if run.name == SHIPPED_RIVAL and future is None:
            future = _future_frames(checkpoint, run, test_sequences, record, progress)
            atomic_write_text(future_path, json.dumps(future, indent=1) + "\n")
            _drop_in_progress(record / IN_PROGRESS / f"{run.name}-future-frames")
        if run.name == SHIPPED_RIVAL:
            shipped = _shipped_check(checkpoint, record, val_sequences, settings, progress)
        # Every stage that needs the run's weights is recorded: what waited for them is no longer needed.
        _drop_in_progress(stage)
        if not run.weights_kept:
            trained[run.name]["checkpoint"] = None
    every_eval = evals  # with the grids' own entries, whose times stage_seconds counts
    evals = {k: v for k, v in evals.items() if not k.startswith("Ours(grid)")}
    for suffix in {r.suffix for r in RUNS if r.model == "ours"}:
        evals["Ours(1)" + suffix], evals["Ours(3)" + suffix] = evals["Ours(p0,f0)" + suffix], evals["Ours(p1,f1)" + suffix]
    kinds = road_kinds(settings.eval_split, limit)
    val_kinds = road_kinds("val", 1 if settings.smoke else 50)  # the validation the main configs use
    _ablation_plot(evals, plot)
    _training_plot(record, tuple(trained), Path(plot).with_name("paper-training.png"), plateau)
    failures = _failure_cases(trained, evals, kinds, settings, limit, seqs, record / FAILURE_CASES,
                              Path(plot).with_name(FAILURE_PICTURE))
    edges = {k: edges[k] for k, _, _ in _edge_outcome_tallies() if k in edges}
    seconds = stage_seconds(trained, every_eval, speed, shipped, plateau,
                            later=[failures, extensions, future, *edges.values()])
    result = {"trained": trained, "evaluations": evals, "speed": speed, "settings": settings.__dict__,
              "validation": {name: _validation_summary(record / f"{name}-log.jsonl", t) for name, t in trained.items()},
              "runs": {r.name: {"model": r.model, "overrides": list(r.overrides), "suffix": r.suffix, "group": r.group}
                       for r in RUNS},
              "wall_s_this_run": round(time.time() - t_start, 1), "seconds": seconds, "shipped_check": shipped,
              "plateau_check": plateau, "road_kinds": kinds, "val_road_kinds": val_kinds, "failure_cases": failures, "edge_outcomes": edges,
              "postmerge_extensions": extensions, "future_frames": future}
    result["out_dir"] = str(record)
    old = Path(doc).read_text(encoding="utf-8") if Path(doc).exists() else ""
    atomic_write_text(doc, results_markdown(result, command, Path(plot)) + hand_written_part(old))
    atomic_write_text(record / "results.json", json.dumps(result, indent=1) + "\n")
    return result


def _failure_cases(trained: dict, evals: dict, kinds: dict, settings: PaperSettings, limit: int, seqs: list | None,
                   record_path: Path, picture: Path) -> dict | None:
    """Seed 0's Ours(3) against STSU(1): for each kind of road, the test sequence and frame where Ours trails
    most (:mod:`lanegraph.experiments.failure_cases`), drawn into ``picture`` and kept in ``record_path``
    (``cases``, and ``eval_s`` the seconds it took); read back while both exist. None before both models are
    trained and evaluated."""
    from lanegraph.data.synthetic_splits import benchmark_sequences
    from lanegraph.experiments.failure_cases import Contender, case_record, failure_picture, worst_sequences

    if record_path.exists() and picture.exists():
        return json.loads(record_path.read_text(encoding="utf-8"))
    ours, stsu = evals.get("Ours(3)"), evals.get("STSU(1)")
    ours_ckpt, stsu_ckpt = (trained.get(n, {}).get("checkpoint") for n in ("ours", "stsu"))
    if not (ours and stsu and ours_ckpt and stsu_ckpt):
        return None
    cases = worst_sequences(_sequence_m_f(ours), _sequence_m_f(stsu), kinds)
    wanted = {c.sequence for c in cases}
    if seqs is None:  # nothing evaluated in this invocation: render only the sequences drawn
        seqs = cached_sequences([q for q in benchmark_sequences(settings.eval_split, limit) if q.name in wanted],
                                max_frames=None)
    print("bench paper: drawing where Ours(3) trails STSU(1) most", file=sys.stderr)
    t0 = time.time()
    past, future, _ = _STSU_EVALS["STSU(1)"]
    # Ours(3) is the grid's cell (p1,f1): one past and one future frame.
    done = failure_picture(cases, {q.name: q for q in seqs if q.name in wanted}, Contender("Ours(3)", ours_ckpt, 1, 1),
                           Contender("STSU(1)", stsu_ckpt, past, future), settings.spacing_s, picture)
    out = {"cases": [case_record(c) for c in done], "eval_s": round(time.time() - t0, 1)}
    atomic_write_text(record_path, json.dumps(out, indent=1) + "\n")
    return out


# The methods whose predicted edges the document sorts by outcome (lanegraph.experiments.edge_outcomes): the
# label, the run it comes from and its window; each with the second seed too where it has one.
EDGE_OUTCOME_METHODS = {"STSU(1)": ("stsu", 0, 0, "model"), "PostMerge(3)": ("stsu", 1, 1, "postmerge"),
                        "STETR(3)": ("stetr", 1, 1, "model"), "Ours(3)": ("ours", 1, 1, "model")}


def _edge_outcome_tallies() -> list[tuple[str, str, tuple]]:
    """The edge-outcome tallies the record holds, in the document's order: (record key, the run it is of,
    (label, past, future, method) of its Contender)."""
    return [(label + suffix, base + (f"-seed{k}" if k else ""), (label, past, future, method))
            for label, (base, past, future, method) in EDGE_OUTCOME_METHODS.items()
            for k, suffix in enumerate(SEED_SUFFIXES)]


def _edge_outcome_contenders(run: Run, checkpoint: str | None) -> dict:
    """The edge-outcome tallies :data:`EDGE_OUTCOME_METHODS` asks of ``run``: record key → Contender, or None
    where the run's weights are gone."""
    from lanegraph.experiments.failure_cases import Contender

    return {key: None if checkpoint is None else Contender(label, checkpoint, past, future, method)
            for key, name, (label, past, future, method) in _edge_outcome_tallies() if name == run.name}


def _edge_outcome(key: str, contender, run: Run, seqs: Callable[[], list], settings: PaperSettings,
                  progress: bool) -> dict:
    """One method's predicted edges sorted by outcome on evenly spaced frames of every test sequence (``seqs()``,
    rendered only if needed), or ``{"unavailable": why}`` for a run recorded before this stage existed whose
    weights are gone (None)."""
    from lanegraph.experiments.edge_outcomes import FRAMES_PER_SEQUENCE, edge_outcomes

    if contender is None:
        return _unavailable(run)
    print(f"bench paper: the predicted edges of {key}, by outcome", file=sys.stderr)
    return edge_outcomes(contender, seqs(), settings.spacing_s, FRAMES_PER_SEQUENCE, progress)


def _unavailable(run: Run) -> dict:
    """What a later stage records for a run whose weights were gone when it first ran."""
    return {"unavailable": f"{run.name}'s weights are not kept in the record and were gone when this stage first ran"}


def _postmerge_extensions(checkpoint: str | None, run: Run, seqs: Callable[[], list], settings: PaperSettings,
                          progress: bool) -> dict:
    """What PostMerge(3) of ``run``'s single-frame model does to the lanes it extends, on the edge outcomes'
    frames of every test sequence (``seqs()``, rendered only if needed), or ``{"unavailable": why}`` where the
    run's weights are gone."""
    from lanegraph.experiments.edge_outcomes import FRAMES_PER_SEQUENCE
    from lanegraph.experiments.postmerge_extensions import extension_effects

    if checkpoint is None:
        return _unavailable(run)
    print("bench paper: what PostMerge(3) does to the lanes it extends", file=sys.stderr)
    return extension_effects(checkpoint, seqs(), settings.spacing_s, FRAMES_PER_SEQUENCE, progress)


def _future_frames(checkpoint: str | None, run: Run, seqs: Callable[[], list], record: Path, progress: bool) -> dict:
    """``run``'s Ours(p0,f1) and Ours(p0,f2) on every test frame (``seqs()``) with the frames
    :data:`FUTURE_SPACING_S` apart (resumable from ``in-progress/NAME-future-frames``), or ``{"unavailable": why}``
    where the run's weights are gone."""
    if checkpoint is None:
        return _unavailable(run)
    print(f"bench paper: {run.name}: Ours(p0,f1) and Ours(p0,f2) with frames {FUTURE_SPACING_S:g} s apart",
          file=sys.stderr)
    t0 = time.time()
    grid = _evaluate_grid(checkpoint, seqs(), 0, 2, FUTURE_SPACING_S, progress, windows=[(0, 1), (0, 2)],
                          partial=record / IN_PROGRESS / f"{run.name}-future-frames")
    spent = time.time() - t0 + max(e.pop("earlier_s") for e in grid.values())
    return {"spacing_s": FUTURE_SPACING_S, **{f"Ours(p{p},f{f})": e for (p, f), e in grid.items()},
            "eval_s": round(spent, 1)}


def _speed(checkpoint: str, settings: PaperSettings) -> dict:
    from lanegraph.experiments.speed import bench_model

    # STSU sees the reference frame alone, whatever T is: timing it at T = 3 or 5 times the same pass again.
    kind = json.loads(Path(checkpoint).read_text(encoding="utf-8"))["config"]["model"]["kind"]
    t0 = time.time()
    ms = bench_model(checkpoint, frames=(1,) if kind == "stsu" else (1, 3, 5),
                     repeats=1 if settings.smoke else settings.speed_repeats, streaming_frames=(1, 3, 5))["ms_per_output"]
    return {"ms_per_output": ms, "bench_s": round(time.time() - t0, 1), "machine": machine_description()}


def machine_description() -> str:
    """The machine a stage ran on, as the document names it (recorded with each timing)."""
    import os
    import platform

    return f"{platform.machine() or 'unknown'} CPU, {os.cpu_count()} cores, torch {_torch_version()}"


def _torch_version() -> str:
    import torch

    return torch.__version__.split("+")[0]


def hand_written_part(text: str) -> str:
    """The hand-written tail of an existing results document (from :data:`HAND_WRITTEN` on), or ""."""
    i = text.find(HAND_WRITTEN)
    return "" if i < 0 else "\n" + text[i:]


def stage_seconds(trained: dict, evals: dict, speed: dict, shipped: dict | None = None,
                  plateau: dict | None = None, later: list[dict | None] = ()) -> dict:
    """Time spent per stage, summed over every invocation (work lost to an interruption and redone is
    counted once; an evaluation made again for a measure added later, twice): training (validation
    included), evaluation (rendering the test frames included; the shipped and plateau checks' on val too,
    and the ``eval_s`` of each stage in ``later``: the failure picture, the edge outcomes), speed."""
    train = sum(t["train_s"] for t in trained.values())
    # A grid's cells share its one pass: its time is on the "Ours(grid)…" entry (older records: on each cell).
    grids = {e["eval_s_all_nine"] for k, e in evals.items() if k.startswith("Ours(p") and "eval_s_all_nine" in e}
    evaluate = sum(e.get("eval_s", 0.0) + e.get("eval_s_replaced", 0.0) for k, e in evals.items()
                   if not k.startswith("Ours(p")) + sum(grids) + (shipped or {}).get("eval_s", 0.0)
    evaluate += sum(c.get("eval_s", 0.0) for c in (plateau or {}).values())
    evaluate += sum(x.get("eval_s", 0.0) for x in later if x)
    bench = sum(v["bench_s"] for v in speed.values())
    # The trainings' process CPU time (all cores; a paused run adds wall time, not CPU time): records from
    # before it was kept count as 0.
    cpu = sum(t.get("cpu_s") or 0.0 for t in trained.values())
    return {"train": round(train, 1), "evaluate": round(evaluate, 1), "speed": round(bench, 1),
            "total": round(train + evaluate + bench, 1), "train_cpu": round(cpu, 1)}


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
    from lanegraph.metrics.bootstrap import paired_bootstrap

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
                ia, ib = _bootstrap_input(ea, metric), _bootstrap_input(eb, metric)
                boot = (paired_bootstrap(ia[0], ib[0], ia[2], margin, resamples, summarize=ia[1])
                        if d is not None and ia is not None and ib is not None else None)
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
                    "numbers": "; ".join(texts) if len(texts) == 1 else " | ".join(texts), "comparisons": rows})
    return out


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
            counters = _bootstrap_input(evals[key + suffix], metric) if key + suffix in evals else None
            if counters and names and all(n in counters[0] for n in names):
                per, summarize, key_of = counters
                m = summarize(np.sum([per[n] for n in names], axis=0))
                values[key], samples = m[key_of], m["samples"]
        if values:
            rows.append({"group": label, "sequences": len(names), "samples": samples, "values": values})
    return rows


def _ablation_plot(evals: dict, path: str | Path) -> None:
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


def _training_log(path: Path) -> tuple[dict[int, float], dict[int, dict]]:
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


def _validation_summary(log: Path, entry: dict) -> dict:
    """A run's validation (from its log.jsonl) at its last step and the step of the checkpoint that is
    evaluated (the best by validation M-F, the trainer's rule for every model), from its record entry
    (``_recorded``; older entries: from the checkpoint's metadata)."""
    val = _training_log(log)[1]
    if "evaluated_step" in entry:
        meta = {"step": entry["evaluated_step"], "val": entry["evaluated_val"]}
    else:
        meta = json.loads(Path(entry["checkpoint"]).read_text(encoding="utf-8")).get("metadata", {})
    last = {"step": list(val)[-1], **list(val.values())[-1]} if val else None
    values = [v["M-F"] for v in val.values()]
    change = values[-1] - values[-2] if len(values) >= 2 else None  # the plateau test: within 1 point
    return {"last": last, "last_change": change, "evaluated_step": meta.get("step"), "evaluated_val": meta.get("val")}


def _training_plot(record: Path, names: tuple[str, ...], path: Path, plateau: dict | None = None) -> None:
    """Each run's training loss (running mean of 20 logged steps) and its validation M-F, from the training
    logs in the record (``NAME-log.jsonl``); where the plateau check scored a run's last two validations on
    every val frame, those two as stars joined by a dashed line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.2), dpi=110)
    for k, name in enumerate(names):
        loss, val = _training_log(record / f"{name}-log.jsonl")
        color = f"C{k}"
        if loss:
            steps, values = np.array(list(loss)), np.array(list(loss.values()))
            w = min(20, len(values))
            left.plot(steps[w - 1:], np.convolve(values, np.ones(w) / w, mode="valid"), color=color, label=name)
        if val:
            steps = list(val)
            right.plot(steps, [100 * v["M-F"] for v in val.values()], "o-" if "ablation" not in name else "^:",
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
        if ax.has_data():
            ax.legend(fontsize=7)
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


def future_frame_lines(future: dict | None, evals: dict, resamples: int = 2000) -> list[str]:
    """The document's section on a second future frame at the test's spacing and inside the trained offsets
    ([] before it is measured)."""
    from lanegraph.metrics.bootstrap import paired_bootstrap

    if not future:
        return []
    head = ["", "## A second future frame, inside the offsets Ours trains with (seed 0)", ""]
    if "unavailable" in future:
        return head + [f"Not measured: {future['unavailable']}."]
    spacing = future["spacing_s"]
    lines = head + [
        f"Ours trains on windows of at most one past and one future frame, within ±3 s "
        f"(`configs/paper-ours.yaml`). At the test's 2 s spacing the second future frame of Ours(p0,f2) is at "
        f"+4 s, beyond that range; at {spacing:g} s both future frames ({spacing:g} and {2 * spacing:g} s) lie "
        "inside it. The same checkpoint, every test frame; the difference f2 − f1 with its sequence-bootstrap "
        "interval. In %:", "",
        "| frames apart | Ours(p0,f1) M-F | Ours(p0,f2) M-F | f2 − f1 [95 % interval] | f2 − f1, mean over sequences "
        "[95 % interval] |", "|---|---|---|---|---|"]
    for label, f1, f2 in (("2 s (the test's)", evals.get("Ours(p0,f1)"), evals.get("Ours(p0,f2)")),
                          (f"{spacing:g} s", future["Ours(p0,f1)"], future["Ours(p0,f2)"])):
        if f1 is None or f2 is None:
            continue
        cells = [f"{100 * f1['M-F']:.2f}", f"{100 * f2['M-F']:.2f}"]
        for metric in ("M-F", SEQ_MEAN):
            (a, summarize, key), (b, _, _) = _bootstrap_input(f2, metric), _bootstrap_input(f1, metric)
            boot = paired_bootstrap(a, b, key, 0.0, resamples, summarize=summarize)
            cells.append(f"{100 * boot['difference']:+.2f} [{100 * boot['low']:+.2f}, {100 * boot['high']:+.2f}]")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def shipped_check_lines(check: dict | None) -> list[str]:
    """The document's section on the shipped checkpoint against the benchmark's Ours ([] before it is measured)."""
    if not check:
        return []
    lines = ["", "## The shipped checkpoint", "",
             f"`lanegraph demo` runs the shipped checkpoint (`MODEL_CARD.md`); this run's Ours (seed 0) replaces it only "
             f"if it has the higher M-F on all {check['sequences']} `synthetic:{check['split']}` sequences with one frame "
             "and with three (frames 2 s apart). In %:", "",
             "| checkpoint | Ours(1) M-F | Ours(3) M-F | Ours(3) Detect | Ours(3) C-F | Ours(3) C-F (edges) | "
             "Ours(3) M-F, mean over sequences |", "|---|---|---|---|---|---|---|"]
    for who, label in (("benchmark", "this run's Ours"), ("shipped", "shipped")):
        e = check[who]
        cells = [e["Ours(1)"]["M-F"], e["Ours(3)"]["M-F"], e["Ours(3)"]["Detect"], e["Ours(3)"]["C-F"],
                 metric_value(e["Ours(3)"], EDGES), metric_value(e["Ours(3)"], SEQ_MEAN)]
        lines.append(f"| {label} | " + " | ".join("–" if x is None else f"{100 * x:.2f}" for x in cells) + " |")
    lines += ["", "This run's Ours " + ("beats the shipped checkpoint with both windows." if check["beats"] else
                                        "does **not** beat the shipped checkpoint with both windows: it is not shipped.")]
    return lines


def results_markdown(result: dict, command: str, plot: Path) -> str:
    evals, speed, trained, s = result["evaluations"], result["speed"], result["trained"], result["settings"]
    # The machine the timings were taken on, as each speed record names it (older records did not).
    machine = ", ".join(sorted({v["machine"] for v in speed.values() if isinstance(v, dict) and v.get("machine")})) \
        or "the machine that ran it"
    lines = ["# The paper's comparison on the synthetic benchmark", "",
             f"Command: `{command}`. The evaluated models (weights only), their training logs and every "
             f"measurement are in `{result['out_dir']}/` (all numbers in `results.json`); a run reads back every "
             "stage found there, so the command goes on where it stopped, and "
             f"`lanegraph eval --checkpoint {result['out_dir']}/ours.json --data synthetic:test` evaluates a model again." + (
                 " **Smoke run: tiny models and a few steps — these numbers check the pipeline, not the methods.**"
                 if s["smoke"] else ""), "",
             f"Trained from scratch with fixed seeds on `synthetic:train`; evaluated on `synthetic:{s['eval_split']}` "
             f"(first {1 if s['smoke'] else s['eval_limit']} sequences, "
             f"{evals['STSU(1)']['samples']} samples) with frames {s['spacing_s']} s apart, STSU's metrics (docs/design.md §6.3). "
             "The paper's numbers are on nuScenes, for orientation only: the domains differ. C-F (edges) counts only "
             "real connections (docs/metrics.md): STSU's C-F also pays for pairs of duplicates on one lane.", "",
             "| Method | Frames | M-F | Detect | C-F | paper M-F | paper Detect | paper C-F | C-F (edges) | edge recall "
             "| M-F, mean over sequences |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key in METHODS:
        e, p = evals[key], PAPER[key]
        frames = key[key.index("(") + 1:-1]
        extra = [metric_value(e, EDGES), e["edges"]["C-R"] if "edges" in e else None, metric_value(e, SEQ_MEAN)]
        lines.append(f"| {key.split('(')[0]} | {frames} | {100 * e['M-F']:.2f} | {100 * e['Detect']:.2f} | "
                     f"{100 * e['C-F']:.2f} | {p[0]} | {p[1]} | {p[2]} | "
                     + " | ".join("–" if x is None else f"{100 * x:.2f}" for x in extra) + " |")
    seed1 = [k for k in METHODS if k + SEED_SUFFIXES[1] in evals]
    if seed1:
        lines += ["", "The second training seed (STETR has one) and the spread between the seeds (seed 1 − seed 0, "
                  "points):", "",
                  "| Method, seed 1 | Frames | M-F | Detect | C-F | C-F (edges) | M-F, mean over sequences | spread M-F | "
                  "spread C-F (edges) | spread M-F mean over sequences |", "|---|---|---|---|---|---|---|---|---|---|"]
        for key in seed1:
            e, e0 = evals[key + SEED_SUFFIXES[1]], evals[key]
            values = [e["M-F"], e["Detect"], e["C-F"], metric_value(e, EDGES), metric_value(e, SEQ_MEAN)]
            spread = [metric_value(e, m) - metric_value(e0, m) for m in ("M-F", EDGES, SEQ_MEAN)]
            lines.append(f"| {key.split('(')[0]} | {key[key.index('(') + 1:-1]} | "
                         + " | ".join(f"{100 * x:.2f}" for x in values) + " | "
                         + " | ".join(f"{100 * x:+.2f}" for x in spread) + " |")
    checks = paper_checks(evals)
    lines += ["", "## The paper's findings, checked", "",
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
    lines += seed_spread_lines(checks)
    lines += ["", "## Behind the numbers", "",
              "M-F's precision and recall (means over the thresholds), C-F's precision and recall, and the strict "
              "one-to-one variant (docs/metrics.md), in %:", "",
              "| Method | Frames | precision | recall | C-P | C-R | strict M-F | strict Detect | strict C-F |",
              "|---|---|---|---|---|---|---|---|---|"]
    for key in METHODS:
        e = evals[key]
        parts = " | ".join(f"{100 * e[k]:.2f}" if k in e else "–" for k in ("mean_precision", "mean_recall", "C-P", "C-R"))
        strict = " | ".join(f"{100 * e['strict'][k]:.2f}" for k in ("M-F", "Detect", "C-F"))
        lines.append(f"| {key.split('(')[0]} | {key[key.index('(') + 1:-1]} | {parts} | {strict} |")
    if result.get("road_kinds"):
        lines += ["", "## By kind of road", "",
                  "Each method's numbers on the test sequences of each kind (sums of their per-sequence counters; "
                  "`lanegraph.data.synthetic_splits.road_kinds`), seed 0 first, then seed 1 (STETR has one seed). Rolling "
                  "terrain is where the flat-ground warp is off; a group of a few sequences is noisy.", ""]
        lines += split_composition_lines(result.get("val_road_kinds"), result["road_kinds"])
        # STSU's C-F for the first seed only: the claims rest on C-F (edges), which both seeds show.
        for metric, suffix in (("M-F", ""), ("C-F", ""), (EDGES, ""), ("M-F", SEED_SUFFIXES[1]), (EDGES, SEED_SUFFIXES[1])):
            rows = road_breakdown(evals, result["road_kinds"], metric, suffix)
            if not rows:
                continue
            lines += [f"| {metric} (%){suffix.replace(' seed', ', seed')} | sequences | samples | " + " | ".join(METHODS) + " |",
                      "|---|---|---|" + "---|" * len(METHODS)]
            for r in rows:
                lines.append(f"| {r['group']} | {r['sequences']} | {r['samples']} | " + " | ".join(
                    f"{100 * r['values'][k]:.2f}" if k in r["values"] else "–" for k in METHODS) + " |")
            lines.append("")
        lines.pop()
    lines += failure_case_lines(result.get("failure_cases"))
    lines += edge_outcome_lines(result.get("edge_outcomes"))
    lines += postmerge_extension_lines(result.get("postmerge_extensions"))
    lines += future_frame_lines(result.get("future_frames"), evals)
    ablation = [(label, f" [{label}]") for label in [r[0] for r in ABLATION_ROWS] + [WITHOUT_SPEEDUPS]
                if f"Ours(3) [{label}]" in evals]
    if ablation:
        steps = {t["steps"] for n, t in trained.items() if n.startswith("ours-ablation") or n == "ours-without-speedups"}
        lines += ["", "## Training Ours as the paper does: one change at a time", "",
                  f"Four trainings of Ours on one smaller budget ({', '.join(str(2 * x) for x in sorted(steps))} "
                  "samples, seed 0; `paper_benchmark.ABLATION_ROWS`): the base trains on fixed windows of three frames "
                  "within ±2 s; `+ frame dropout` keeps a random 1 to 3 of them (`data.random_frames`); `+ masking` keeps "
                  "BEV tokens no frame saw out of attention (`model.mask_unseen`); `+ offsets` draws them within ±3 s, "
                  "so that the test's 2 s lies inside the range (`data.window_s: 3.0`). `+ offsets` is "
                  "`configs/paper-ours.yaml` at the smaller budget; the row after it trains the same without the "
                  "training speed-ups (attention dropout on, the stem trained: `paper_benchmark.SPEEDUPS_OFF`), "
                  "which is what they cost in accuracy. In %:", "",
                  "| training | Ours(1) M-F | Ours(3) M-F | Ours(1) C-F (edges) | Ours(3) C-F (edges) | "
                  "Ours(3) M-F, mean over sequences |", "|---|---|---|---|---|---|"]
        for label, sfx in ablation:
            cells = [metric_value(evals[k + sfx], m) for k, m in (("Ours(1)", "M-F"), ("Ours(3)", "M-F"),
                                                                  ("Ours(1)", EDGES), ("Ours(3)", EDGES),
                                                                  ("Ours(3)", SEQ_MEAN))]
            lines.append(f"| {label} | " + " | ".join("–" if x is None else f"{100 * x:.2f}" for x in cells) + " |")
    lines += shipped_check_lines(result.get("shipped_check"))
    lines += ["", "## Frames: one checkpoint of Ours, past × future", "", f"![ablation]({Path('img') / plot.name})", "",
              f"## Training (timed on {machine})", "", f"![training]({Path('img') / 'paper-training.png'})", "",
              "Validation: every `val_every` steps on `synthetic:val` (its configs say which sequences and frames); "
              "the checkpoint evaluated above is each run's best by validation M-F (the trainer's rule, the same for "
              "every model). A run has reached its plateau when its last two validations are within "
              f"{100 * PLATEAU_M_F:g} point of M-F. The validation's few frames per sequence make two scores of the "
              "same weights differ by about that much, so for the main runs the checkpoints of the last two "
              "validations (`validated-STEP`; in run folders from before them, the best and the last where the best "
              "is the one before the last) are scored again on every frame of the val sequences (`lanegraph.experiments.plateau_check`; stars in the picture), and "
              "that decides their plateau.", "",
              "| run | steps | samples | time | validation at the last step: M-F / Detect / C-F (%) | last two "
              "validations' M-F: change (points) | plateau | the same two on every val frame: M-F (%), change | "
              "plateau, every frame | checkpoint evaluated: step, its validation M-F / Detect / C-F (%) |",
              "|---|---|---|---|---|---|---|---|---|---|"]

    def mdc(v):
        return f"{100 * v['M-F']:.1f} / {100 * v['Detect']:.1f} / {100 * v['C-F']:.1f}" if v else "–"

    for name, t in trained.items():
        v = result.get("validation", {}).get(name, {})
        last = f"{mdc(v['last'])} (step {v['last']['step']})" if v.get("last") else "–"
        best = f"step {v['evaluated_step']}: {mdc(v.get('evaluated_val'))}" if v.get("evaluated_step") else "–"
        change = v.get("last_change")
        samples = t["steps"] * t.get("config", {}).get("optim", {}).get("batch_size", 0) or "–"
        check = result.get("plateau_check", {}).get(name)
        if check is None:
            full, full_plateau = "–", "–"
        elif "last" in check:
            full = (f"step {check['previous']['step']}: {100 * check['previous']['M-F']:.2f} → step {check['last']['step']}: "
                    f"{100 * check['last']['M-F']:.2f} ({100 * check['change']:+.2f})")
            full_plateau = "yes" if check["plateau"] else "**no**"
        else:
            full, full_plateau = f"not measured: {check['unavailable']}", "–"
        lines.append(f"| {name} | {t['steps']} | {samples} | {t['train_s'] / 60:.1f} min | {last} | "
                     f"{'–' if change is None else f'{100 * change:+.2f}'} | "
                     f"{'–' if change is None else ('yes' if abs(change) <= PLATEAU_M_F else '**no**')} | {full} | "
                     f"{full_plateau} | {best} |")
    sec = result["seconds"]
    lines += ["", f"The whole run: {sec['total'] / 3600:.2f} h — training {sec['train'] / 60:.1f} min (validation "
              f"included; its processes' CPU time {sec.get('train_cpu', 0.0) / 3600:.2f} h over the machine's cores), "
              f"evaluation {sec['evaluate'] / 60:.1f} min (rendering the test frames included), speed "
              f"{sec['speed'] / 60:.1f} min; summed over its invocations, work redone after an interruption counted once "
              f"({'within' if sec['total'] <= 12 * 3600 else '**over**'} the 12-hour budget)."]
    lines += ["", f"## Speed (ms per output, frames of 800×448, timed on {machine})", "",
              f"Medians of {1 if s['smoke'] else s['speed_repeats']} outputs after a warm-up (`lanegraph.experiments.speed.bench_model`). "
              "`recompute` runs the model on all T frames for every output (the paper's way); `streaming` caches each "
              "frame's work (Ours: one backbone pass and ground warp per new frame). STSU sees one frame and is timed "
              "at T = 1 only.", "",
              "| model | way | T = 1 | T = 3 | T = 5 |", "|---|---|---|---|---|"]
    for name, entry in speed.items():
        ms = entry["ms_per_output"]
        for way, row in ms.items():
            lines.append(f"| {name} | {way} | " + " | ".join(str(row.get(k, "–")) for k in ("1", "3", "5")) + " |")
    return "\n".join(lines) + "\n"
