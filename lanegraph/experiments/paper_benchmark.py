"""``lanegraph bench paper``: the paper's comparison, reproduced on the synthetic benchmark with one command.

Run by run (:data:`~lanegraph.experiments.paper_plan.RUNS`) it trains, evaluates and times; then it writes the document. Every stage is
resumable: a finished one is read back from the record (``results/paper``, committed, so a fresh clone
goes on where the last run stopped), an interrupted training resumes exactly from its run folder
(``runs/paper``) or, where that is gone, from the copy the record keeps of it at every checkpoint
(``results/paper/in-progress``: a run longer than one sitting goes on in a fresh clone).

1. train from scratch: STSU (one frame) and Ours (1 to 3 frames within ±3 s; one checkpoint serves
   every window) with seeds 0 and 1, STETR (three frames) with seed 0 — ``configs/paper-stsu.yaml``,
   ``configs/paper-ours.yaml`` and ``configs/paper-stetr.yaml``, 18,000 samples from 900 training scenes,
   validated on all 50 val sequences — and the four rows of Ours' training ablation on a smaller budget
   (:data:`~lanegraph.experiments.paper_plan.ABLATION_ROWS`). The evaluated checkpoint (``Run.evaluated``:
   a main run's best validation M-F, an ablation row's last step) goes into the record (weights only, half
   precision; STSU's and Ours' of seed 0, see ``Run.weights_kept``; the others' wait in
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
   with the frames 1.5 s apart, both future frames inside the offsets it trains with, for each seed
   (:data:`FUTURE_FRAMES`);
4. write ``docs/results.md`` (the table of docs/design.md §1 beside the paper's numbers, the checks of the
   paper's claims, training times, speed), ``docs/img/ablation.png`` and ``docs/img/paper-training.png``
   (:mod:`lanegraph.experiments.paper_report`; the claims: :mod:`lanegraph.experiments.paper_claims`).

``--smoke`` runs the same pipeline with tiny models, a few steps and one sequence: it checks that
everything fits together, not what it measures. Test frames are rendered once and kept in memory
for all evaluations.
"""

from __future__ import annotations

import filecmp
import json
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

from lanegraph.atomic_files import atomic_write_text
from lanegraph.data.dataset import cached_sequences
from lanegraph.errors import InputError
from lanegraph.experiments.edge_benchmark import RECORD_FILE as EDGE_DECODING_RECORD
from lanegraph.experiments.paper_claims import sequence_m_f
from lanegraph.experiments.paper_plan import (
    METHODS,
    RUNS,
    SEED_SUFFIXES,
    STSU_EVALS,
    PaperSettings,
    Run,
    paper_configs,
    run_config,
)
from lanegraph.experiments.paper_report import (
    FAILURE_PICTURE,
    TRAINING_PICTURE,
    ablation_plot,
    evaluated_validation,
    hand_written_part,
    results_markdown,
    training_log,
    training_plot,
    validation_summary,
)
from lanegraph.experiments.plateau_check import plateau_check

# The record's files of the trained runs, the test evaluations and the timings (the later stages' below).
TRAINING, EVALUATIONS, SPEED = "training.json", "evaluations.json", "speed.json"
# The record's folder of trainings in progress (see keep_progress): what a fresh clone resumes from.
IN_PROGRESS = "in-progress"


def _read_stage(record: Path, name: str, empty):
    """What the record's file ``name`` holds (JSON), or ``empty`` before the stage has written it."""
    path = record / name
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else empty


def _write_stage(record: Path, name: str, value) -> None:
    """Write a stage's record file whole and atomically: an interrupted run leaves the previous version."""
    atomic_write_text(record / name, json.dumps(value, indent=1) + "\n")


def _train(run: Run, configs: dict[str, Path], out: Path, record: Path, settings: PaperSettings, progress: bool) -> dict:
    """Train (or resume, or read back) one run; returns its checkpoint in the record and training time.

    Training runs in ``out/NAME`` (checkpoints with optimizer state, resumed exactly after an interruption);
    when it is done, the evaluated checkpoint (``Run.evaluated``: the best validation M-F, or the last step)
    goes into the record without its optimizer state, in half precision, with the training log, and
    ``out/NAME`` is no longer needed.
    """
    from lanegraph.config import config_to_dict
    from lanegraph.models.checkpoint import export_model_checkpoint, validated_checkpoints
    from lanegraph.training.trainer import Trainer

    name = run.name
    cfg = run_config(run, configs, settings.smoke)
    wanted = config_to_dict(cfg)
    trained_path = record / TRAINING
    trained = _read_stage(record, TRAINING, {})
    run_dir, saved = out / name, record / IN_PROGRESS / name
    if name in trained:
        _same_config(trained[name], wanted, trained_path, name, "move the record aside or give --record an empty folder")
        step = trained[name].get("evaluated_step")
        if run.evaluated == "last" and step is not None and step != trained[name]["steps"]:
            raise InputError(f"{trained_path}: {name} was evaluated at step {step}, but its evaluations are of its last "
                             f"step ({trained[name]['steps']}): move the record aside or give --record an empty folder")
        if "distinct_scenes" not in trained[name]:  # recorded before the count was: read off the same order
            trained[name] |= _schedule(cfg)
            _write_stage(record, TRAINING, trained)
        if step is not None and trained[name].get("evaluated_val") is None:  # recorded before it was read off the log
            val = evaluated_validation(None, step, training_log(record / f"{name}-log.jsonl")[1])
            if val is not None:
                trained[name]["evaluated_val"] = val
                _write_stage(record, TRAINING, trained)
        return _recorded(trained[name], record, stage_folder(record, name))
    done = run_dir / "done.json"
    if done.exists():  # trained by an earlier invocation that stopped before recording it
        result = json.loads(done.read_text())
        _same_config(result, wanted, done, name, f"delete {run_dir} or give another --out")
        result["checkpoint"] = str(_evaluated_checkpoint(run, run_dir))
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
        result = {"checkpoint": str(_evaluated_checkpoint(run, run_dir)),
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
    validated = evaluated_validation(meta.get("val"), meta.get("step"), training_log(run_dir / "log.jsonl")[1])
    # The run's entry is written last: a record holds a run only once its files are all there.
    trained[name] = {"checkpoint": f"{name}.json" if run.weights_kept else None, "train_s": result["train_s"],
                     "cpu_s": result.get("cpu_s"), "steps": result["steps"], "evaluated_step": meta.get("step"),
                     "evaluated_val": validated, "config": wanted} | _schedule(cfg)
    _write_stage(record, TRAINING, trained)
    _drop_in_progress(saved)
    return _recorded(trained[name], record, stage)


def _evaluated_checkpoint(run: Run, run_dir: Path) -> Path:
    """The checkpoint of a finished run that its evaluations use (``Run.evaluated``): the best validation's, or
    the last step's (also where a run never validated)."""
    best = run_dir / "best.json"
    return best if run.evaluated == "best" and best.exists() else run_dir / "last.json"


def _schedule(cfg) -> dict:
    """What a run's schedule trains on: ``samples`` (steps × batch) and ``distinct_scenes``, the training scenes
    those samples of its order come from (read off the order, nothing rendered)."""
    from lanegraph.training.trainer import build_train_sampler, build_train_set

    samples = cfg.optim.steps * cfg.optim.batch_size
    return {"samples": samples, "distinct_scenes": build_train_sampler(cfg, build_train_set(cfg)).scenes_visited(samples)}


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
    return InputError(f"{record / TRAINING}: {run.name}: its weights are not kept in the record and "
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
FAILURE_CASES = "failure-cases.json"  # where Ours(3) trails STSU(1) most (its picture: FAILURE_PICTURE)
EDGE_OUTCOMES = "edge-outcomes.json"  # what each method's predicted edges are (edge_outcomes)
# What PostMerge's merging does to the lanes it extends (postmerge_extensions), of the run named here.
POSTMERGE_RUN, POSTMERGE_EXTENSIONS = "stsu", "postmerge-extensions.json"
# Whether a second future frame costs M-F because at 2 s spacing it lies at +4 s, beyond the ±3 s Ours trains
# with, or because training never shows two future frames: each seed's Ours(p0,f1) and Ours(p0,f2) once more
# with the frames this far apart, both future frames then inside the trained offsets. Run → (seed, record file).
FUTURE_FRAMES = {"ours-seed1": ("seed 1", "future-frames-seed1.json"), "ours": ("seed 0", "future-frames.json")}
FUTURE_SPACING_S = 1.5
_SHIPPED_WINDOWS = {"Ours(1)": (0, 0), "Ours(3)": (1, 1)}


def _shipped_check(checkpoint: str, record: Path, val_sequences, settings: PaperSettings, progress: bool) -> dict:
    """The benchmark's Ours and the shipped checkpoint on ``synthetic:val`` (all 50 sequences; one in a smoke
    run) with one frame and three → {"benchmark"/"shipped": {"Ours(1)"/"Ours(3)": metrics}, "beats": bool,
    "eval_s"}, kept in the record's :data:`SHIPPED_CHECK` and read back from there. ``val_sequences()`` gives
    the val frames (rendered once for every check of the run)."""
    from lanegraph.shipped import shipped_checkpoint

    earlier = _read_stage(record, SHIPPED_CHECK, None)
    if earlier is not None:
        return earlier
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
    _write_stage(record, SHIPPED_CHECK, out)
    for who in ("benchmark", "shipped"):
        _drop_in_progress(record / IN_PROGRESS / f"shipped-check-{who}")
    return out


def _shipped_now(trained: dict) -> bool:
    """Whether the checkpoint lanegraph ships now is this run's Ours (:data:`SHIPPED_RIVAL`; ``trained``'s entries
    as ``_recorded`` gives them, with the path to evaluate): the same weights file, byte for byte. The shipped
    check compares with the checkpoint shipped when it ran; once this run's Ours has replaced it, the check's
    "shipped" row is the one it replaced."""
    from lanegraph.shipped import shipped_checkpoint

    evaluated = (trained.get(SHIPPED_RIVAL) or {}).get("checkpoint")
    if not evaluated:
        return False
    ours, shipped = Path(evaluated).with_suffix(".safetensors"), shipped_checkpoint().with_suffix(".safetensors")
    return ours.exists() and shipped.exists() and filecmp.cmp(ours, shipped, shallow=False)


class _RenderedSplits:
    """The test and val frames of one invocation: each split rendered on its first need (test: the evaluations
    and later stages; val: the plateau and shipped checks) and kept in memory for every stage after it."""

    def __init__(self, test_split: str, test_limit: int, val_limit: int):
        self._test_split, self._test_limit, self._val_limit = test_split, test_limit, val_limit
        self.rendered_test: list | None = None  # None until some stage needed the test frames
        self._val: list | None = None

    def test(self) -> list:
        from lanegraph.data.synthetic_splits import benchmark_sequences

        if self.rendered_test is None:
            self.rendered_test = cached_sequences(benchmark_sequences(self._test_split, self._test_limit), max_frames=None)
        return self.rendered_test

    def val(self) -> list:
        from lanegraph.data.synthetic_splits import benchmark_sequences

        if self._val is None:
            self._val = cached_sequences(benchmark_sequences("val", self._val_limit), max_frames=None)
        return self._val


def run_paper_benchmark(out_dir: str | Path = "runs/paper", doc: str | Path = "docs/results.md",
                        plot: str | Path = "docs/img/ablation.png", settings: PaperSettings = PaperSettings(),
                        progress: bool = True, command: str = "lanegraph bench paper",
                        record_dir: str | Path = "results/paper", configs_dir: str | Path = "configs",
                        report_only: bool = False) -> dict:
    """Every stage, model by model (train, evaluate, time), then the document.

    ``record_dir`` keeps what each finished stage measured — the evaluated checkpoints (weights only), the
    training logs and times, the evaluations and timings — and every stage found there is read back, so a
    run goes on from wherever it stopped, in a fresh clone too once the record is committed. ``out_dir``
    holds the training runs in progress (optimizer state; not committed). ``configs_dir`` holds the models'
    configs (:data:`~lanegraph.experiments.paper_plan.CONFIGS`). ``report_only``: nothing is trained,
    evaluated or timed; the document is written from the record as it stands, naming the runs it does not
    hold yet (``pending``); an InputError if the record lacks an evaluation the tables need.
    """
    from lanegraph.data.synthetic_splits import road_kinds

    configs = {} if report_only else paper_configs(configs_dir)
    out, record = Path(out_dir), Path(record_dir)
    if report_only and not (record / TRAINING).exists():
        raise InputError(f"{record / TRAINING}: not found; --report-only writes the document from a record that "
                         "`lanegraph bench paper` made (--record DIR)")
    if not report_only:
        out.mkdir(parents=True, exist_ok=True)
        record.mkdir(parents=True, exist_ok=True)
    t_start = time.time()
    limit = 1 if settings.smoke else settings.eval_limit
    frames = _RenderedSplits(settings.eval_split, limit, 1 if settings.smoke else 50)
    test_sequences, val_sequences = frames.test, frames.val
    evals, speed = _read_stage(record, EVALUATIONS, {}), _read_stage(record, SPEED, {})
    plateau, edges = _read_stage(record, PLATEAU_CHECK, {}), _read_stage(record, EDGE_OUTCOMES, {})
    extensions = _read_stage(record, POSTMERGE_EXTENSIONS, None)
    future = {name: _read_stage(record, file, None) for name, (_, file) in FUTURE_FRAMES.items()}
    trained, shipped, pending = {}, None, []
    recorded = _read_stage(record, TRAINING, {}) if report_only else {}
    for run in RUNS:
        if report_only:
            entry = recorded.get(run.name)
            if entry is None:
                pending.append(run.name)
            else:
                trained[run.name] = _recorded(entry, record, stage_folder(record, run.name))
            if run.name == SHIPPED_RIVAL:
                shipped = _read_stage(record, SHIPPED_CHECK, None)
            continue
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
            _write_stage(record, EVALUATIONS, evals)
            _drop_in_progress(record / IN_PROGRESS / f"{run.name}-evaluation")
        if run.timed and run.model not in speed:
            if checkpoint is None:
                raise _weights_gone(record, run, "it cannot be timed")
            speed[run.model] = _speed(checkpoint, settings)
            _write_stage(record, SPEED, speed)
        stage = stage_folder(record, run.name)
        if run.group == "main" and run.name not in plateau:
            print(f"bench paper: {run.name}: its last two validations on every synthetic:val frame", file=sys.stderr)
            # A run trained before the stage folder existed has its pair in its run folder, if anywhere.
            pair, partial = (stage, stage / PLATEAU_PARTIAL) if stage.exists() else (out / run.name, None)
            plateau[run.name] = plateau_check(pair, val_sequences(), progress, log=record / f"{run.name}-log.jsonl",
                                              partial=partial)
            _write_stage(record, PLATEAU_CHECK, plateau)
        for key, contender in _edge_outcome_contenders(run, checkpoint).items():
            if key not in edges:
                edges[key] = _edge_outcome(key, contender, run, test_sequences, settings, progress)
                _write_stage(record, EDGE_OUTCOMES, edges)
        if run.name == POSTMERGE_RUN and extensions is None:
            extensions = _postmerge_extensions(checkpoint, run, test_sequences, settings, progress)
            _write_stage(record, POSTMERGE_EXTENSIONS, extensions)
        if run.name in FUTURE_FRAMES and future[run.name] is None:
            future[run.name] = _future_frames(checkpoint, run, test_sequences, record, progress)
            _write_stage(record, FUTURE_FRAMES[run.name][1], future[run.name])
            _drop_in_progress(record / IN_PROGRESS / f"{run.name}-future-frames")
        if run.name == SHIPPED_RIVAL:
            shipped = _shipped_check(checkpoint, record, val_sequences, settings, progress)
        # Every stage that needs the run's weights is recorded: what waited for them is no longer needed.
        _drop_in_progress(stage)
        if not run.weights_kept:
            trained[run.name]["checkpoint"] = None
    every_eval = evals  # with the grids' own entries, whose times stage_seconds counts
    evals = {k: v for k, v in evals.items() if not k.startswith("Ours(grid)")}
    for suffix in dict.fromkeys(r.suffix for r in RUNS if r.model == "ours" and r.name in trained):  # the plan's order
        evals["Ours(1)" + suffix], evals["Ours(3)" + suffix] = evals["Ours(p0,f0)" + suffix], evals["Ours(p1,f1)" + suffix]
    if report_only:
        _check_reportable(record, evals)
    kinds = road_kinds(settings.eval_split, limit)
    val_kinds = road_kinds("val", 1 if settings.smoke else 50)  # the validation the main configs use
    ablation_plot(evals, plot)
    training_plot(record, tuple(trained), Path(plot).with_name(TRAINING_PICTURE), plateau,
                  smaller_budget=tuple(r.name for r in RUNS if r.group != "main"))
    failures = _failure_cases(trained, evals, kinds, settings, limit, frames.rendered_test, record / FAILURE_CASES,
                              Path(plot).with_name(FAILURE_PICTURE), draw=not report_only)
    edges = {k: edges[k] for k, _, _ in _edge_outcome_tallies() if k in edges}
    seconds = stage_seconds(trained, every_eval, speed, shipped, plateau,
                            later=[failures, extensions, *future.values(), *edges.values()])
    result = {"trained": trained, "evaluations": evals, "speed": speed, "settings": settings.__dict__,
              "validation": {name: validation_summary(record / f"{name}-log.jsonl", t) for name, t in trained.items()},
              "runs": {r.name: {"model": r.model, "overrides": list(r.overrides), "suffix": r.suffix, "group": r.group}
                       for r in RUNS},
              "wall_s_this_run": round(time.time() - t_start, 1), "seconds": seconds, "shipped_check": shipped,
              "shipped_now": _shipped_now(trained),
              "plateau_check": plateau, "road_kinds": kinds, "val_road_kinds": val_kinds, "failure_cases": failures, "edge_outcomes": edges,
              "postmerge_extensions": extensions,
              # lanegraph bench edges' record (the edge decoding of the kept checkpoints), where it has run
              "edge_decoding": _read_stage(record, EDGE_DECODING_RECORD, None),
              "future_frames": {FUTURE_FRAMES[name][0]: f for name, f in future.items() if f is not None},
              "pending": pending}
    result["out_dir"] = str(record)
    old = Path(doc).read_text(encoding="utf-8") if Path(doc).exists() else ""
    atomic_write_text(doc, results_markdown(result, command, Path(plot)) + hand_written_part(old))
    _write_stage(record, "results.json", result)
    return result


def _failure_cases(trained: dict, evals: dict, kinds: dict, settings: PaperSettings, limit: int, seqs: list | None,
                   record_path: Path, picture: Path, draw: bool = True) -> dict | None:
    """Seed 0's Ours(3) against STSU(1): for each kind of road, the test sequence and frame where Ours trails
    most (:mod:`lanegraph.experiments.failure_cases`), drawn into ``picture`` and kept in ``record_path``
    (``cases``, and ``eval_s`` the seconds it took); read back while both exist. None before both models are
    trained and evaluated, or when it is not there and ``draw`` is off."""
    from lanegraph.data.synthetic_splits import benchmark_sequences
    from lanegraph.experiments.failure_cases import Contender, case_record, failure_picture, worst_sequences

    if record_path.exists() and picture.exists():
        return json.loads(record_path.read_text(encoding="utf-8"))
    if not draw:
        return None
    ours, stsu = evals.get("Ours(3)"), evals.get("STSU(1)")
    ours_ckpt, stsu_ckpt = (trained.get(n, {}).get("checkpoint") for n in ("ours", "stsu"))
    if not (ours and stsu and ours_ckpt and stsu_ckpt):
        return None
    cases = worst_sequences(sequence_m_f(ours), sequence_m_f(stsu), kinds)
    wanted = {c.sequence for c in cases}
    if seqs is None:  # nothing evaluated in this invocation: render only the sequences drawn
        seqs = cached_sequences([q for q in benchmark_sequences(settings.eval_split, limit) if q.name in wanted],
                                max_frames=None)
    print("bench paper: drawing where Ours(3) trails STSU(1) most", file=sys.stderr)
    t0 = time.time()
    past, future, _ = STSU_EVALS["STSU(1)"]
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


def _check_reportable(record: Path, evals: dict) -> None:
    """The evaluations every table of the document needs (each method of the paper's table on seed 0 and
    seed 0's past × future grid); a record without one cannot be reported yet."""
    grid = [f"Ours(p{p},f{f})" for p in range(3) for f in range(3)]
    missing = [k for k in (*METHODS, *grid) if k not in evals]
    if missing:
        raise InputError(f"{record / EVALUATIONS}: no evaluation of {', '.join(missing)} yet; --report-only writes "
                         "the document from the evaluations recorded: run `lanegraph bench paper` to make them")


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
    from lanegraph.experiments.speed import bench_model, machine_description

    # STSU sees the reference frame alone, whatever T is: timing it at T = 3 or 5 times the same pass again.
    kind = json.loads(Path(checkpoint).read_text(encoding="utf-8"))["config"]["model"]["kind"]
    t0 = time.time()
    ms = bench_model(checkpoint, frames=(1,) if kind == "stsu" else (1, 3, 5),
                     repeats=1 if settings.smoke else settings.speed_repeats, streaming_frames=(1, 3, 5))["ms_per_output"]
    return {"ms_per_output": ms, "bench_s": round(time.time() - t0, 1), "machine": machine_description()}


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
