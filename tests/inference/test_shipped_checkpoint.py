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
    # say it is the best one (the trainer's rule).
    from lanegraph.config import load_config

    assert load_config(SHIPPED_CHECKPOINT.parent / "synthetic.yaml") == config
    log = [json.loads(line) for line in (SHIPPED_CHECKPOINT.parent / "synthetic-log.jsonl").read_text().splitlines()]
    val = {row["step"]: row["val"] for row in log if "val" in row}
    assert max(val) == config.optim.steps and metadata["val"] == val[metadata["step"]]
    assert metadata["best_M-F"] == metadata["val"]["M-F"] == max(v["M-F"] for v in val.values())
    # It is the benchmark's Ours, and it beats the checkpoint it replaced on every val frame (its model card).
    check = json.loads((Path(__file__).resolve().parents[2] / "results" / "paper" / "shipped-check.json").read_text())
    assert check["beats"] and check["sequences"] == 50
    for frames, key in (("3_frames", "Ours(3)"), ("1_frame", "Ours(1)")):
        assert metadata[f"val_all_{frames}"]["M-F"] == check["benchmark"][key]["M-F"] > check["shipped"][key]["M-F"]
        assert metadata[f"val_all_{frames}"]["samples"] == 2050


def test_demo_runs_the_shipped_checkpoint(tmp_path):
    res = subprocess.run([sys.executable, "-m", "lanegraph", "demo", "--out", str(tmp_path), "--quiet"],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["samples"] == 25 and Path(metrics["checkpoint"]) == SHIPPED_CHECKPOINT
    assert metrics["M-F"] > 0.3  # a trained model, not noise (its measured level is in the README)
    assert (tmp_path / "demo.png").stat().st_size > 50_000 and len(list((tmp_path / "pictures").glob("*.png"))) == 25


# The shipped model's outputs on synthetic:val sample 1 (3 frames 2 s apart), recorded when it was shipped:
# a change to the model's code that moves them fails here.
SHIPPED_CONTROL_POINTS_Q0_3 = [
    0.34520071744918823, 0.5040990710258484, 0.37266209721565247, 0.6777522563934326, 0.3929767608642578,
    0.8452139496803284, 0.5828516483306885, 0.26336348056793213, 0.6426620483398438, 0.20879344642162323,
    0.6877877116203308, 0.18259376287460327, 0.36150190234184265, 0.3359716236591339, 0.28052785992622375,
    0.16573379933834076, 0.1881115883588791, 0.05736062675714493, 0.456459641456604, 0.34482017159461975,
    0.4261736273765564, 0.15314063429832458, 0.40986567735671997, 0.013607618398964405]
SHIPPED_EXISTENCE_Q0_3 = [
    -0.9471204280853271, 3.370394706726074, -7.277858257293701, -1.0870299339294434, 4.652308464050293,
    -6.79911994934082, -0.9752912521362305, 3.3105673789978027, -6.269096851348877, -1.1595996618270874,
    4.15822696685791, -6.969018936157227]
SHIPPED_SUMS = {"control_points": 85.81613467667921, "existence_logits": -153.41712129116058,
                "edge_logits": -5255.2955913469195}


def test_the_shipped_checkpoints_outputs_stay_and_a_config_from_before_the_options_loads_them_off():
    import torch

    from lanegraph.config import config_from_dict
    from lanegraph.data.batch import collate_samples
    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset, open_sequences

    meta, _ = read_checkpoint(SHIPPED_CHECKPOINT)
    model, config, _ = load_model(SHIPPED_CHECKPOINT)
    assert config.model.mask_unseen and model.mask_unseen and config.data.random_frames  # trained as the paper
    model.eval()
    ds = LaneGraphDataset(open_sequences("synthetic:val", "val", 1), FrameSampling(1, 1, spacing_s=2.0))
    b = collate_samples([ds[1]])
    with torch.no_grad():
        out = model(b.images, b.K, b.cam_from_ref_ground, b.frame_mask, ref=b.ref)
        model.mask_unseen = False  # the option changes them (the comparison below can fail)
        unmasked = model(b.images, b.K, b.cam_from_ref_ground, b.frame_mask, ref=b.ref)
    cp = torch.tensor(SHIPPED_CONTROL_POINTS_Q0_3)
    torch.testing.assert_close(out["control_points"][0, :4].flatten(), cp, rtol=0, atol=1e-5)
    torch.testing.assert_close(out["existence_logits"][0, :4].flatten(), torch.tensor(SHIPPED_EXISTENCE_Q0_3),
                               rtol=0, atol=1e-4)
    for k, want in SHIPPED_SUMS.items():
        assert abs(float(out[k].double().sum()) - want) <= 1e-5 * abs(want), k
    assert (unmasked["control_points"][0, :4].flatten() - cp).abs().max() > 1e-3
    # A checkpoint written before the options existed (release 0.2's) has neither key: it loads with both off,
    # the behaviour it was trained with.
    older = json.loads(json.dumps(meta["config"]))
    del older["model"]["mask_unseen"], older["data"]["random_frames"]
    before = config_from_dict(older)
    assert not before.model.mask_unseen and not before.data.random_frames
