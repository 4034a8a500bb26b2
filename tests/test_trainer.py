import json

import pytest
import torch

from lanegraph.config import load_config
from lanegraph.synth_dataset import generate_dataset
from lanegraph.synthetic_world import SynthConfig
from lanegraph.trainer import Trainer


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    generate_dataset(root, 2, seed=40, config=SynthConfig(width=160, height=96, duration_s=3.0), val_fraction=0.5,
                     progress=False)
    return root


def _cfg(data, steps=6):
    return load_config(None, [
        f"data.train={data}", f"data.val={data}", "data.val_limit=1", "model.image_width=160", "model.image_height=96",
        "model.d_model=32", "model.n_heads=2", "model.ffn_dim=32", "model.n_encoder=1", "model.n_decoder=2",
        "model.n_queries=8", "model.feature_channels=8", "model.bev_resolution_m=2.0", "model.bev_downsample=2",
        "model.dropout=0.1", f"optim.steps={steps}", "optim.batch_size=2", "optim.centerline_loss_weight=1.0",
        "checkpoint_every=3", "val_every=100",
        "log_every=1"])


def _losses(out):
    return [r["loss"] for r in map(json.loads, (out / "log.jsonl").read_text().splitlines()) if "loss" in r]


def test_a_stopped_and_resumed_run_continues_the_same_loss_curve(data, tmp_path):
    straight = Trainer(_cfg(data), tmp_path / "a")
    straight.run(progress=False)
    first = Trainer(_cfg(data), tmp_path / "b")
    first.run(progress=False, stop_after=3)  # as if killed after the checkpoint at step 3
    resumed = Trainer(_cfg(data), tmp_path / "b")
    assert resumed.resume() and resumed.step == 3
    resumed.run(progress=False)
    assert _losses(tmp_path / "a") == pytest.approx(_losses(tmp_path / "b"), rel=1e-5, abs=1e-6)
    for (k, a), (_, b) in zip(straight.model.state_dict().items(), resumed.model.state_dict().items()):
        torch.testing.assert_close(a, b, msg=k, rtol=1e-5, atol=1e-6)
    assert (tmp_path / "b" / "best.json").exists() and (tmp_path / "b" / "last.safetensors").exists()
    log = [json.loads(l) for l in (tmp_path / "b" / "log.jsonl").read_text().splitlines()]
    assert any("val" in r for r in log)


def test_resume_with_a_different_config_is_refused(data, tmp_path):
    Trainer(_cfg(data, steps=3), tmp_path / "c").run(progress=False)
    from lanegraph.errors import InputError

    with pytest.raises(InputError, match="different config"):
        Trainer(_cfg(data, steps=4), tmp_path / "c").resume()


def test_eval_command_scores_a_checkpoint(data, tmp_path):
    import subprocess
    import sys

    Trainer(_cfg(data, steps=2), tmp_path / "run").run(progress=False)
    res = subprocess.run([sys.executable, "-m", "lanegraph", "eval", "--checkpoint", str(tmp_path / "run" / "last.json"),
                          "--data", str(data), "--split", "val", "--past", "1", "--future", "1", "--spacing", "1.0",
                          "--predictions", str(tmp_path / "pred.jsonl"), "--json", "--quiet"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert 0 <= out["M-F"] <= 1 and out["samples"] == 7 and "strict" in out
    from lanegraph.lane_graph_files import read_lane_graphs

    preds = read_lane_graphs(tmp_path / "pred.jsonl")
    assert len(preds) == 7 and len(preds[0]) == 8 and len(preds[0].edges) == 64
    res = subprocess.run([sys.executable, "-m", "lanegraph", "eval", "--checkpoint", str(tmp_path / "nope.json"),
                          "--data", str(data)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "nope.json: file not found" in res.stderr and "Traceback" not in res.stderr
