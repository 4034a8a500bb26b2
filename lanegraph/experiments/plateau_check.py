"""Has a training run reached its plateau? Its last two validations scored again on every validation frame.

The trainer validates on a few frames per validation sequence (cheap enough to do every ``val_every`` steps),
and on so few frames two validations of the same weights can differ by about a point of M-F: too noisy to
show "the last two validations are within 1 point" (the benchmark's plateau test). Once a run has finished,
its run folder still holds two checkpoints — ``best`` (the highest validation M-F) and ``last`` — and when the
best is the validation before the last, they are exactly the last two validations. Scoring both on all frames
of the validation sequences (never the test's) decides the plateau test without that noise.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

# The plateau test: the last two validations within this much M-F (1 point).
PLATEAU_M_F = 0.01


def _validation_steps(log: Path) -> list[int]:
    """The steps at which the run's log.jsonl records a validation, in order (a step logged twice: once)."""
    steps = {json.loads(line)["step"] for line in log.read_text(encoding="utf-8").splitlines()
             if line.strip() and '"val"' in line}
    return sorted(steps)


def plateau_check(run_dir: str | Path, seqs: list, progress: bool = False) -> dict:
    """Score a finished run's last two validation checkpoints on ``seqs`` (every frame), with the frames its
    validation used (its config's ``data.past`` / ``data.future``, ``data.eval_spacing_s`` apart).

    Returns ``{"best": {"step", "M-F", "Detect", "C-F", "samples"}, "last": {...}, "change": last − best M-F,
    "plateau": |change| ≤ PLATEAU_M_F, "eval_s"}``, or ``{"unavailable": why}`` when the run folder does not hold
    the two checkpoints of its last two validations (gone, or the best is the last validation or an earlier one).
    """
    from lanegraph.inference.evaluate import evaluate_model
    from lanegraph.models.checkpoint import load_model

    run_dir = Path(run_dir)
    paths = {which: run_dir / f"{which}.json" for which in ("best", "last")}
    if not all(p.exists() for p in paths.values()) or not (run_dir / "log.jsonl").exists():
        return {"unavailable": f"{run_dir} no longer holds the run's best and last checkpoints"}
    meta = {which: json.loads(p.read_text(encoding="utf-8")) for which, p in paths.items()}
    steps = {which: int(m["metadata"]["step"]) for which, m in meta.items()}
    validated = _validation_steps(run_dir / "log.jsonl")
    if steps["best"] == steps["last"]:
        return {"unavailable": f"its best validation is its last (step {steps['last']}), still rising at the end; "
                               "the checkpoint of the validation before is not kept"}
    if validated[-2:] != [steps["best"], steps["last"]]:
        return {"unavailable": f"its best validation (step {steps['best']}) is not the one before its last "
                               f"(validations at steps {', '.join(map(str, validated))}), whose checkpoint is not kept"}
    data = meta["last"]["config"]["data"]
    out: dict = {"sequences": len(seqs), "past": data["past"], "future": data["future"]}
    t0 = time.time()
    for which, path in paths.items():
        model, _, _ = load_model(path)
        m, _ = evaluate_model(model, seqs, data["past"], data["future"], data["eval_spacing_s"], "model",
                              progress=progress)
        out[which] = {"step": steps[which], **{k: m[k] for k in ("M-F", "Detect", "C-F", "samples")}}
    out["change"] = out["last"]["M-F"] - out["best"]["M-F"]
    out["plateau"] = abs(out["change"]) <= PLATEAU_M_F
    out["eval_s"] = round(time.time() - t0, 1)
    return out
