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


# The shipped model's outputs on synthetic:val sample 1, recorded before model.mask_unseen,
# data.random_frames and encoder-skips-padding existed: the defaults keep them.
SHIPPED_CONTROL_POINTS_Q0_3 = [
    0.3782840073108673, 0.5827944874763489, 0.39091649651527405, 0.6923301219940186, 0.41842976212501526,
    0.8480661511421204, 0.4898986518383026, 0.2226335108280182, 0.486205130815506, 0.2610670030117035,
    0.5048078298568726, 0.2990628182888031, 0.10525034368038177, 0.04556189477443695, 0.10199347883462906,
    0.08498881012201309, 0.13206373155117035, 0.06923159211874008, 0.4700500965118408, 0.3394358158111572,
    0.45547544956207275, 0.2191457450389862, 0.4870784878730774, 0.05677635222673416]
SHIPPED_EXISTENCE_Q0_3 = [
    -0.2780747413635254, 3.8932509422302246, -10.199939727783203, -1.0824717283248901, 4.95252799987793,
    -8.54008960723877, 0.4361432194709778, 2.79801344871521, -8.505099296569824, -0.5613703727722168,
    3.8677785396575928, -10.302475929260254]
SHIPPED_SUMS = {"control_points": 85.60008985528839, "existence_logits": -209.6430451311171,
                "edge_logits": -4697.081222649664}


def test_the_new_options_default_to_the_shipped_checkpoints_outputs():
    import torch

    from lanegraph.data.batch import collate_samples
    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset, open_sequences

    meta, _ = read_checkpoint(SHIPPED_CHECKPOINT)
    assert "mask_unseen" not in meta["config"]["model"] and "random_frames" not in meta["config"]["data"]
    model, config, _ = load_model(SHIPPED_CHECKPOINT)
    assert not config.model.mask_unseen and not model.mask_unseen and not config.data.random_frames
    model.eval()
    ds = LaneGraphDataset(open_sequences("synthetic:val", "val", 1), FrameSampling(1, 1, spacing_s=2.0))
    b = collate_samples([ds[1]])
    with torch.no_grad():
        out = model(b.images, b.K, b.cam_from_ref_ground, b.frame_mask, ref=b.ref)
        model.mask_unseen = True  # the option changes them (the comparison below can fail)
        masked = model(b.images, b.K, b.cam_from_ref_ground, b.frame_mask, ref=b.ref)
    cp = torch.tensor(SHIPPED_CONTROL_POINTS_Q0_3)
    torch.testing.assert_close(out["control_points"][0, :4].flatten(), cp, rtol=0, atol=1e-5)
    torch.testing.assert_close(out["existence_logits"][0, :4].flatten(), torch.tensor(SHIPPED_EXISTENCE_Q0_3),
                               rtol=0, atol=1e-4)
    for k, want in SHIPPED_SUMS.items():
        assert abs(float(out[k].double().sum()) - want) <= 1e-5 * abs(want), k
    assert (masked["control_points"][0, :4].flatten() - cp).abs().max() > 1e-3
