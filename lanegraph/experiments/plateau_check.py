"""Has a training run reached its plateau? Its last two validations scored again on every validation frame.

The trainer validates on a few frames per validation sequence (cheap enough to do every ``val_every`` steps),
and on so few frames two validations of the same weights can differ by about a point of M-F: too noisy to
show "the last two validations are within 1 point" (the benchmark's plateau test). A run folder keeps the
weights of its last two validations (``validated-STEP``; folders trained before that: ``best`` and ``last``,
which are the last two validations when the best is the one before the last). Scoring both on all frames
of the validation sequences (never the test's) decides the plateau test without that noise.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from lanegraph.atomic_files import atomic_write_text
from lanegraph.models.checkpoint import validated_checkpoints

# The plateau test: the last two validations within this much M-F (1 point).
PLATEAU_M_F = 0.01


def _validation_steps(log: Path) -> list[int]:
    """The steps at which the run's log.jsonl records a validation, in order (a step logged twice: once)."""
    steps = {json.loads(line)["step"] for line in log.read_text(encoding="utf-8").splitlines()
             if line.strip() and '"val"' in line}
    return sorted(steps)


def plateau_check(run_dir: str | Path, seqs: list, progress: bool = False, log: str | Path | None = None,
                  partial: str | Path | None = None) -> dict:
    """Score a finished run's last two validation checkpoints on ``seqs`` (every frame), with the frames its
    validation used (its config's ``data.past`` / ``data.future``, ``data.eval_spacing_s`` apart).

    Returns ``{"previous": {"step", "M-F", "Detect", "C-F", "samples"}, "last": {...}, "change": last − previous
    M-F, "plateau": |change| ≤ PLATEAU_M_F, "eval_s"}``, or ``{"unavailable": why}`` when the run folder does
    not hold the checkpoints of its last two validations. ``log`` is the run's training log (default: the
    run folder's ``log.jsonl``), for a folder that holds the checkpoints only. With ``partial``, each
    checkpoint's score is kept in that file as soon as it is made and read back by the next call (the two
    take a while each: a check stopped halfway goes on with the second); ``eval_s`` counts both calls.
    """
    from lanegraph.inference.evaluate import evaluate_model
    from lanegraph.models.checkpoint import load_model

    run_dir = Path(run_dir)
    log = run_dir / "log.jsonl" if log is None else Path(log)
    if not run_dir.exists() or not log.exists():
        return {"unavailable": f"{run_dir} no longer holds the run's checkpoints"}
    validated = _validation_steps(log)
    kept = validated_checkpoints(run_dir)
    if len(kept) >= 2:
        paths = {"previous": kept[-2], "last": kept[-1]}
    elif len(validated) < 2:
        once = f"its only validation is at step {validated[0]}" if validated else "it never validated"
        return {"unavailable": f"{once}: there is no pair of validations to score"}
    else:  # a run folder from before validated-STEP checkpoints
        paths = {"previous": run_dir / "best.json", "last": run_dir / "last.json"}
        if not all(p.exists() for p in paths.values()):
            return {"unavailable": f"{run_dir} no longer holds the run's checkpoints"}
    meta = {which: json.loads(p.read_text(encoding="utf-8")) for which, p in paths.items()}
    steps = {which: int(m["metadata"]["step"]) for which, m in meta.items()}
    if steps["previous"] == steps["last"]:
        return {"unavailable": f"its best validation is its last (step {steps['last']}) and the checkpoint of the "
                               "validation before is not kept"}
    if validated[-2:] != [steps["previous"], steps["last"]]:
        return {"unavailable": f"the checkpoints kept (steps {steps['previous']} and {steps['last']}) are not its last "
                               f"two validations (steps {', '.join(map(str, validated))})"}
    data = meta["last"]["config"]["data"]
    out: dict = {"sequences": len(seqs), "past": data["past"], "future": data["future"]}
    t0 = time.time()
    kept_scores = json.loads(Path(partial).read_text(encoding="utf-8")) if partial and Path(partial).exists() else {}
    earlier_s = kept_scores.pop("eval_s", 0.0)
    for which, path in paths.items():
        if kept_scores.get(which, {}).get("step") == steps[which] and kept_scores[which]["sequences"] == len(seqs):
            out[which] = {k: v for k, v in kept_scores[which].items() if k != "sequences"}
            continue
        model, _, _ = load_model(path)
        m, _ = evaluate_model(model, seqs, data["past"], data["future"], data["eval_spacing_s"], "model",
                              progress=progress)
        out[which] = {"step": steps[which], **{k: m[k] for k in ("M-F", "Detect", "C-F", "samples")}}
        if partial:
            kept_scores[which] = out[which] | {"sequences": len(seqs)}
            atomic_write_text(partial, json.dumps(kept_scores | {"eval_s": earlier_s + time.time() - t0}) + "\n")
    out["change"] = out["last"]["M-F"] - out["previous"]["M-F"]
    out["plateau"] = abs(out["change"]) <= PLATEAU_M_F
    out["eval_s"] = round(earlier_s + time.time() - t0, 1)
    return out
