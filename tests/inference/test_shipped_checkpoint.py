"""The checkpoint the repository ships (lanegraph/shipped/synthetic.*, package data) and the README's main command on it."""

import json
import subprocess
import sys
from pathlib import Path

from lanegraph.experiments.demo import SHIPPED_CHECKPOINT
from lanegraph.models.checkpoint import load_model, read_checkpoint


def test_the_shipped_checkpoint_is_small_verified_and_streamable():
    weights = SHIPPED_CHECKPOINT.with_suffix(".safetensors")
    assert SHIPPED_CHECKPOINT.exists() and weights.exists()
    assert weights.stat().st_size <= 25 * 2**20  # small enough to commit
    meta, tensors = read_checkpoint(SHIPPED_CHECKPOINT)  # checksum verified; safetensors: no code runs
    assert all(k.startswith("model/") for k in tensors)  # no optimizer state
    model, config, metadata = load_model(SHIPPED_CHECKPOINT)
    assert config.model.kind == "ours" and model.alignment == "resample"
    # The training the files beside it describe: its config is synthetic.yaml, and its log's validation rows
    # say it is the best one (the trainer's rule), here the run's last step.
    from lanegraph.config import load_config

    assert load_config(SHIPPED_CHECKPOINT.parent / "synthetic.yaml") == config
    log = [json.loads(line) for line in (SHIPPED_CHECKPOINT.parent / "synthetic-log.jsonl").read_text().splitlines()]
    val = {row["step"]: row["val"] for row in log if "val" in row}
    assert metadata["step"] == config.optim.steps == max(val)
    assert metadata["val"] == val[metadata["step"]]
    assert metadata["best_M-F"] == metadata["val"]["M-F"] == max(v["M-F"] for v in val.values())


def test_demo_runs_the_shipped_checkpoint(tmp_path):
    res = subprocess.run([sys.executable, "-m", "lanegraph", "demo", "--out", str(tmp_path), "--quiet"],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["samples"] == 25 and Path(metrics["checkpoint"]) == SHIPPED_CHECKPOINT
    assert metrics["M-F"] > 0.3  # a trained model, not noise (its measured level is in the README)
    assert (tmp_path / "demo.png").stat().st_size > 50_000 and len(list((tmp_path / "pictures").glob("*.png"))) == 25
