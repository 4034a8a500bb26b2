import json

import pytest
import torch

from lanegraph.config import load_config
from lanegraph.errors import InputError
from lanegraph.models.checkpoint import read_checkpoint, validated_checkpoints
from lanegraph.training.trainer import Trainer


@pytest.fixture(scope="module")
def data(tiny_dataset):
    return tiny_dataset


def _overrides(data, steps=6, checkpoint_every=3):
    return [
        f"data.train={data}", f"data.val={data}", "data.val_limit=1", "model.image_width=160", "model.image_height=96",
        "model.d_model=32", "model.n_heads=2", "model.ffn_dim=32", "model.n_encoder=1", "model.n_decoder=2",
        "model.n_queries=8", "model.feature_channels=8", "model.bev_resolution_m=2.0", "model.bev_downsample=2",
        "model.dropout=0.1", f"optim.steps={steps}", "optim.batch_size=2", "optim.centerline_loss_weight=1.0",
        f"checkpoint_every={checkpoint_every}", "val_every=100",
        "log_every=1"]


def _cfg(data, steps=6, checkpoint_every=3):
    return load_config(None, _overrides(data, steps, checkpoint_every))


def _losses(out):
    return [r["loss"] for r in map(json.loads, (out / "log.jsonl").read_text().splitlines()) if "loss" in r]


def test_a_stopped_and_resumed_run_continues_the_same_loss_curve(data, tmp_path):
    straight = Trainer(_cfg(data), tmp_path / "a")
    straight.run(progress=False)
    first = Trainer(_cfg(data), tmp_path / "b")
    first.run(progress=False, stop_after=3)  # as if killed after the checkpoint at step 3 ...
    with (tmp_path / "b" / "log.jsonl").open("a") as f:  # ... having logged a step it never saved, and half a line
        f.write(json.dumps({"step": 4, "loss": 123.0}) + "\n" + '{"step": 5, "lo')
    resumed = Trainer(_cfg(data), tmp_path / "b")
    assert resumed.resume() and resumed.step == 3
    resumed.run(progress=False)
    assert _losses(tmp_path / "a") == pytest.approx(_losses(tmp_path / "b"), rel=1e-5, abs=1e-6)
    for (k, a), (_, b) in zip(straight.model.state_dict().items(), resumed.model.state_dict().items()):
        torch.testing.assert_close(a, b, msg=k, rtol=1e-5, atol=1e-6)
    assert (tmp_path / "b" / "best.json").exists() and (tmp_path / "b" / "last.safetensors").exists()
    log = [json.loads(l) for l in (tmp_path / "b" / "log.jsonl").read_text().splitlines()]
    assert any("val" in r for r in log)


def _times(out):
    return [r["time_s"] for r in map(json.loads, (out / "log.jsonl").read_text().splitlines()) if "time_s" in r]


def test_the_logs_time_counts_on_across_chunks_and_resumed_runs(data, tmp_path):
    out = tmp_path / "run"
    chunked = Trainer(_cfg(data, steps=6, checkpoint_every=2), out)
    chunked.run(progress=False, stop_after=2)
    chunked.run(progress=False, stop_after=2)  # the same trainer again, as the paper benchmark runs its chunks
    assert read_checkpoint(out / "last.json")[0]["metadata"]["elapsed_s"] == pytest.approx(_times(out)[-1], abs=0.05)
    resumed = Trainer(_cfg(data, steps=6, checkpoint_every=2), out)  # a fresh process
    assert resumed.resume() and resumed.step == 4
    resumed.run(progress=False)
    times = _times(out)
    assert len(times) == 6 and times == sorted(times)
    # Each step takes time, so a restart at 0 would show as a step back; strictly rising rules it out.
    assert all(b > a for a, b in zip(times, times[1:]))


def test_the_weights_of_the_last_two_validations_are_kept_and_older_ones_removed(data, tmp_path):
    overrides = _overrides(data, steps=3, checkpoint_every=1)
    trainer = Trainer(load_config(None, [o for o in overrides if not o.startswith("val_every=")] + ["val_every=1"]),
                      tmp_path / "run")
    trainer.run(progress=False)
    kept = validated_checkpoints(tmp_path / "run")
    assert [p.name for p in kept] == ["validated-2.json", "validated-3.json"]
    assert not list((tmp_path / "run").glob("validated-1.*"))  # both files of the oldest gone
    log = [json.loads(l) for l in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    scores = {r["step"]: r["val"] for r in log if "val" in r}
    for path in kept:
        meta, tensors = read_checkpoint(path)
        assert meta["metadata"]["val"] == scores[meta["metadata"]["step"]]  # each the weights of its validation
        assert all(k.startswith("model/") for k in tensors)
    _, last = read_checkpoint(tmp_path / "run" / "last.json")
    _, at_3 = read_checkpoint(kept[-1])
    assert all(torch.equal(at_3[k], last[k]) for k in at_3)


def test_only_the_last_checkpoint_carries_what_resuming_needs(data, tmp_path):
    """"last" keeps the optimizer moments and the RNG state; "best" (evaluation, init_from) keeps the weights
    alone, so it is the smaller file, and its weights are the model's."""
    trainer = Trainer(_cfg(data, steps=2), tmp_path / "run")
    trainer.run(progress=False)
    _, last = read_checkpoint(tmp_path / "run" / "last.json")
    _, best = read_checkpoint(tmp_path / "run" / "best.json")
    assert any(k.startswith("extra/opt/") for k in last) and "extra/rng/torch" in last
    assert not [k for k in best if not k.startswith("model/")]
    assert sorted(best) == sorted(k for k in last if k.startswith("model/"))
    size = lambda name: (tmp_path / "run" / f"{name}.safetensors").stat().st_size
    assert size("best") < size("last") / 2


def _logged_steps(out) -> list[int]:
    if not (out / "log.jsonl").exists():
        return []
    steps = []
    for line in (out / "log.jsonl").read_text().splitlines():
        try:
            steps.append(json.loads(line)["step"])
        except (ValueError, KeyError):
            pass  # the half line a kill leaves
    return steps


def test_training_killed_with_sigkill_at_random_moments_resumes_to_the_uninterrupted_run(data, tmp_path):
    """3 trials: the run is killed (SIGKILL) at a random moment after a random step, every checkpoint
    left behind is read back whole, at most the steps since it are lost, and the run resumed after
    the last kill ends with the weights of a run never interrupted."""
    import os
    import random
    import signal
    import subprocess
    import sys
    import time

    from lanegraph.models.checkpoint import read_checkpoint, validated_checkpoints

    steps, every = 12, 2
    env = {**os.environ, "OMP_NUM_THREADS": "1"}  # both runs with the same threads: the same float sums
    argv = [sys.executable, "-m", "lanegraph", "train", "--quiet", *_overrides(data, steps, every), "--out"]
    res = subprocess.run(argv + [str(tmp_path / "straight")], env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    out = tmp_path / "killed"
    argv.append(str(out))
    rng = random.Random(2026)
    kills = []
    for trial in range(3):
        proc = subprocess.Popen(argv + (["--resume"] if trial else []), env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE)
        start = max(_logged_steps(out), default=0)
        target = start + rng.randint(1, 3)  # kill after a random step of this leg ...
        deadline = time.time() + 240
        while max(_logged_steps(out), default=0) < target and proc.poll() is None and time.time() < deadline:
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.4))  # ... at a random moment of what follows it (checkpoint writes included)
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        logged = max(_logged_steps(out))
        saved = 0  # killed before the first checkpoint: the run starts again
        if (out / "last.json").exists():
            meta, tensors = read_checkpoint(out / "last.json")  # whole: its checksum verifies
            saved = meta["metadata"]["step"]
            assert tensors
        kills.append((logged, saved))
        assert logged - saved <= every
    print(f"SIGKILL trials (last logged step, checkpoint step): {kills}")
    assert len({k for k, _ in kills}) == 3  # three different moments
    res = subprocess.run(argv + ["--resume"], env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    resumed_meta, resumed = read_checkpoint(out / "last.json")
    _, uninterrupted = read_checkpoint(tmp_path / "straight" / "last.json")
    assert resumed_meta["metadata"]["step"] == steps and resumed.keys() == uninterrupted.keys()
    for k, v in uninterrupted.items():
        torch.testing.assert_close(resumed[k], v, msg=k, rtol=1e-5, atol=1e-6)
    assert _losses(out) == pytest.approx(_losses(tmp_path / "straight"), rel=1e-5, abs=1e-6)


def test_a_second_stage_starts_from_the_first_stages_weights_with_a_fresh_optimizer(data, tmp_path):
    first = Trainer(_cfg(data, steps=2), tmp_path / "stage1")
    first.run(progress=False)
    second = Trainer(load_config(None, _overrides(data, steps=2) + [f"optim.init_from={tmp_path / 'stage1' / 'last.json'}"]),
                     tmp_path / "stage2")
    assert second.step == 0 and not second.opt.state  # a fresh optimizer and schedule
    for k, v in first.model.state_dict().items():
        torch.testing.assert_close(second.model.state_dict()[k], v, msg=k)
    wider = _overrides(data, steps=2) + ["model.d_model=64", f"optim.init_from={tmp_path / 'stage1' / 'last.json'}"]
    with pytest.raises(InputError, match="optim.init_from: .*weights do not fit"):
        Trainer(load_config(None, wider), tmp_path / "stage2b")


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
    from lanegraph.graph.files import read_lane_graphs

    preds = read_lane_graphs(tmp_path / "pred.jsonl")
    assert len(preds) == 7 and len(preds[0]) == 8 and len(preds[0].edges) == 64
    pm = subprocess.run([sys.executable, "-m", "lanegraph", "eval", "--checkpoint", str(tmp_path / "run" / "last.json"),
                         "--data", str(data), "--split", "val", "--past", "1", "--future", "1", "--spacing", "1.0",
                         "--method", "postmerge", "--pm-prob", "0.2", "--json", "--quiet"],
                        capture_output=True, text=True, timeout=300)
    assert pm.returncode == 0, pm.stderr
    out_pm = json.loads(pm.stdout)
    assert out_pm["method"] == "postmerge" and out_pm["samples"] == 7 and 0 <= out_pm["M-F"] <= 1
    res = subprocess.run([sys.executable, "-m", "lanegraph", "eval", "--checkpoint", str(tmp_path / "nope.json"),
                          "--data", str(data)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "nope.json: file not found" in res.stderr and "Traceback" not in res.stderr


def _weights(run_dir):
    from lanegraph.models.checkpoint import read_checkpoint, validated_checkpoints

    _, tensors = read_checkpoint(run_dir / "last.json")
    return {k: v for k, v in tensors.items() if k.startswith("model/")}


def test_ddp_with_two_processes_makes_the_update_of_one_process_on_the_combined_batch(data, tmp_path):
    """torchrun with 2 CPU processes (gloo), batch 1 each == 1 process, batch 2.

    Normalisation without batch statistics (GroupNorm), no dropout, deterministic kernels, and both
    start from a model trained 30 steps: an untrained model's queries are near-identical, so the float
    noise between a batch of 1 and of 2 (~1e-7) flips Hungarian matches between them (seen: two
    queries trading targets in the first step), and the comparison would test that noise, not DDP.
    """
    import os
    import subprocess
    import sys

    common = [f"data.train={data}", f"data.val={data}", "data.val_limit=1", "model.image_width=160", "model.image_height=96",
              "model.d_model=32", "model.n_heads=2", "model.ffn_dim=32", "model.n_encoder=1", "model.n_decoder=2",
              "model.n_queries=8", "model.feature_channels=8", "model.bev_resolution_m=2.0", "model.bev_downsample=2",
              "model.dropout=0.0", "model.neck_dropout=0.0", "model.norm=group", "model.backbone_norm=group", "optim.steps=2",
              "optim.centerline_loss_weight=1.0", "val_every=100", "log_every=1", "deterministic=true", "optim.amp=false"]
    warm = Trainer(load_config(None, [*common, "optim.batch_size=2", "optim.steps=30"]), tmp_path / "warm")
    warm.run(progress=False)
    common += [f"optim.init_from={tmp_path / 'warm' / 'last.json'}"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    two = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", "-m",
                          "lanegraph", "train", "--out", str(tmp_path / "two"), "--quiet", *common, "optim.batch_size=1"],
                         capture_output=True, text=True, timeout=600, env=env)
    assert two.returncode == 0, two.stderr[-3000:]
    one = subprocess.run([sys.executable, "-m", "lanegraph", "train", "--out", str(tmp_path / "one"), "--quiet", *common,
                          "optim.batch_size=2"], capture_output=True, text=True, timeout=600, env=env)
    assert one.returncode == 0, one.stderr[-3000:]
    a, b = _weights(tmp_path / "two"), _weights(tmp_path / "one")
    assert a.keys() == b.keys()
    init = _weights(tmp_path / "warm")  # where both started
    off, total, diff2, step2 = 0, 0, 0.0, 0.0
    for k in a:
        x, y, x0 = a[k].double(), b[k].double(), init[k].double()
        if k.endswith("in_proj_bias"):
            # The key bias cancels in the softmax: its gradient is zero up to rounding, which Adam's
            # first steps (update ≈ lr·sign(g)) blow up to ±lr. Compare the query and value parts.
            d = x.shape[0] // 3
            x, y, x0 = (torch.cat([t[:d], t[2 * d:]]) for t in (x, y, x0))
        off += int((~torch.isclose(x, y, rtol=1e-4, atol=2e-6)).sum())
        total += x.numel()
        diff2 += float(((x - y) ** 2).sum())
        step2 += float(((y - x0) ** 2).sum())
    # Equal up to rounding: a gradient summed in another order differs by ~1e-7, which Adam turns into
    # a visible difference only where a gradient is as small as its eps (a handful of elements); a
    # wrong reduction (no all-reduce, one process's counts) would move most weights by ~lr.
    assert off <= max(5, total // 1000), f"{off} of {total} weights differ"
    assert diff2 ** 0.5 <= 1e-2 * step2 ** 0.5, (diff2 ** 0.5, step2 ** 0.5)
    # The two steps changed the weights (the comparison is not between two untouched models).
    moved = sum(not torch.allclose(init[k], b[k]) for k in b)
    assert moved > 10
    losses_two = _losses(tmp_path / "two")
    assert losses_two == pytest.approx(_losses(tmp_path / "one"), rel=1e-4)


def test_the_training_flags_reach_the_data_and_the_model(data, tmp_path):
    from lanegraph.data.dataset import FrameSampling

    default = Trainer(_cfg(data, steps=1), tmp_path / "default")
    assert default.train_set.sampling == FrameSampling(1, 1, window_s=2.0) and not default.model.mask_unseen
    cfg = load_config(None, _overrides(data, steps=1) + ["data.random_frames=true", "data.window_s=3.0",
                                                         "model.mask_unseen=true"])
    tr = Trainer(cfg, tmp_path / "flags")
    assert tr.train_set.sampling == FrameSampling(1, 1, window_s=3.0, random_frames=True)
    assert tr.val_set.sampling == FrameSampling(1, 1, spacing_s=2.0)  # evaluation: fixed spacing, every frame
    assert tr.model.mask_unseen
    # Windows of different sizes in one batch (padded): a training step on it.
    padded = next(b for b in map(tr._batch, range(40)) if not b.frame_mask.all())
    stats = tr.train_step(padded)
    assert torch.isfinite(torch.tensor(stats["loss"]))
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in tr.model.encoder.parameters())


def test_the_speed_and_validation_flags_reach_the_model_the_optimizer_and_the_validation_set(data, tmp_path):
    from lanegraph.data.dataset import CachedFrames

    cfg = load_config(None, _overrides(data, steps=1) + ["model.frozen_stem=true", "model.attention_dropout=0.0",
                                                         "data.val_frames_per_sequence=2", "data.val_in_memory=true"])
    tr = Trainer(cfg, tmp_path)
    stem = {id(p) for p in tr.model.encoder.backbone.stem.parameters()}
    optimized = {id(p) for g in tr.opt.param_groups for p in g["params"]}
    assert stem and not stem & optimized and len(optimized) == sum(1 for p in tr.model.parameters() if p.requires_grad)
    assert {layer.self_attn.dropout for layer in tr.model.transformer.encoder_layers} == {0.0}
    assert len(tr.val_set) == 2 and all(isinstance(s, CachedFrames) for s in tr.val_set.sequences)
    before = tr.evaluate()
    assert tr.evaluate() == before  # read from memory the second time: the same validation


def test_samples_per_scene_shortens_the_epoch_the_trainer_walks(data, tmp_path):
    """With data.samples_per_scene the trainer's epoch is the capped order: batches wrap into the next
    epoch after that many samples, and each epoch draws its samples anew."""
    trainer = Trainer(load_config(None, _overrides(data) + ["data.samples_per_scene=2", "optim.batch_size=1"]), tmp_path)
    assert len(trainer.train_set) > 2 and trainer.epoch_length() == 2  # one training sequence, capped at 2
    ids = [trainer._batch(step).sample_id[0] for step in range(6)]
    epochs = [set(ids[k:k + 2]) for k in (0, 2, 4)]
    assert all(len(e) == 2 for e in epochs)  # no sample twice within an epoch
    assert len(set().union(*epochs)) > 2  # other samples in other epochs


def test_a_second_training_into_a_run_folder_in_use_is_refused_at_once(data, tmp_path, monkeypatch):
    """The folder stays locked from the trainer's creation to the end of run(); a second trainer into it is
    refused before it reads any data; one that fails to start lets go; under torchrun only process 0 locks."""
    import os

    import lanegraph.training.trainer as trainer_module
    from lanegraph.training.run_lock import RunLock

    run = tmp_path / "run"
    first = Trainer(_cfg(data, steps=1), run)
    opened = []
    real_open = trainer_module.open_sequences
    monkeypatch.setattr(trainer_module, "open_sequences", lambda *a, **k: opened.append(a) or real_open(*a, **k))
    with pytest.raises(InputError, match=rf"^{run}: another training \(pid {os.getpid()}\) is writing into this run folder"):
        Trainer(_cfg(data, steps=1), run)
    assert not opened
    first.run(progress=False)
    second = Trainer(_cfg(data, steps=1), run)
    assert second.resume()  # holding the folder itself: resumes the first one's checkpoint
    with pytest.raises(InputError, match="another training"):
        Trainer(_cfg(data, steps=1), run)
    second.release_lock()
    bad = _overrides(data, steps=1) + [f"optim.init_from={tmp_path / 'missing.json'}"]
    with pytest.raises(InputError, match="missing.json") as failed:  # (kept: the failed trainer stays referenced)
        Trainer(load_config(None, bad), run)
    Trainer(_cfg(data, steps=1), run).release_lock()
    del failed
    monkeypatch.setattr(trainer_module, "_init_distributed", lambda: (1, 1, 0))  # as process 1 of torchrun
    with RunLock(run):
        assert Trainer(_cfg(data, steps=1), run)._lock is None


def test_train_into_a_run_folder_in_use_exits_2_with_one_line(data, tmp_path):
    import os
    import subprocess
    import sys

    from lanegraph.training.run_lock import RunLock

    run = tmp_path / "run"
    with RunLock(run):
        res = subprocess.run([sys.executable, "-m", "lanegraph", "train", "--quiet", *_overrides(data, steps=1),
                              "--out", str(run)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr[-2000:]
    assert res.stderr.strip() == (f"lanegraph train: error: {run}: another training (pid {os.getpid()}) is writing "
                                  "into this run folder; wait for it to end or give another --out")
    assert not (run / "log.jsonl").exists()


def test_an_empty_validation_split_is_refused_before_training(data, tmp_path):
    """A dataset without val sequences would validate to M-F 0 at every step: refused, naming data.val."""
    from lanegraph.sim.dataset_writer import generate_dataset
    from lanegraph.sim.world import SynthConfig

    train_only = tmp_path / "train-only"
    generate_dataset(train_only, 1, seed=41, config=SynthConfig(width=160, height=96, duration_s=2.0), val_fraction=0.0,
                     progress=False)
    overrides = [o for o in _overrides(data, steps=1) if not o.startswith("data.val=")] + [f"data.val={train_only}"]
    with pytest.raises(InputError, match=r"^data\.val: .*train-only has no labelled frames in its val split \(0 sequence"):
        Trainer(load_config(None, overrides), tmp_path / "run")
    assert not (tmp_path / "run" / "log.jsonl").exists()


def test_no_best_score_is_shown_or_saved_before_the_first_validation(data, tmp_path, capsys):
    """Before a validation there is no best M-F: no -1.0 (or other placeholder) in the progress bar, the
    checkpoint or train's last line; after one, the bar and the line show the real score."""
    from lanegraph.cli import main
    from lanegraph.models.checkpoint import read_checkpoint, validated_checkpoints

    run = tmp_path / "run"
    trainer = Trainer(_cfg(data, steps=4, checkpoint_every=1), run)
    result = trainer.run(progress=True, stop_after=2)  # val_every=100: the validation comes at the last step, 4
    bar = capsys.readouterr().err.replace(str(tmp_path), "TMP")
    assert result == {"step": 2, "best_M-F": None}
    assert "loss=" in bar and "M-F" not in bar and "best" not in bar and "-1.0" not in bar, bar
    assert read_checkpoint(run / "last.json")[0]["metadata"]["best_M-F"] is None

    assert main(["train", "--out", str(run), "--resume", *_overrides(data, steps=4, checkpoint_every=1),
                 "--stop-after", "1"]) == 0
    err = capsys.readouterr().err.replace(str(tmp_path), "TMP")  # the folder's name has "best" and "-1" in it
    assert "lanegraph train: step 3, not validated yet; checkpoints in" in err, err
    assert "M-F" not in err and "best" not in err and "-1.0" not in err, err
    assert main(["train", "--out", str(run), "--resume", *_overrides(data, steps=4, checkpoint_every=1)]) == 0
    err = capsys.readouterr().err
    best = read_checkpoint(run / "best.json")[0]["metadata"]["best_M-F"]
    assert isinstance(best, float) and best >= 0.0
    assert f"best M-F={best:.4f}" in err and f"step 4, best val M-F {best:.4f}; checkpoints in" in err, err


def test_a_checkpoint_saved_before_validation_by_an_earlier_release_resumes_without_a_score(data, tmp_path):
    """Earlier releases saved best_M-F -1.0 before the first validation: read back as no score."""
    run = tmp_path / "run"
    Trainer(_cfg(data, steps=4, checkpoint_every=1), run).run(progress=False, stop_after=1)
    meta = json.loads((run / "last.json").read_text())
    meta["metadata"]["best_M-F"] = -1.0
    (run / "last.json").write_text(json.dumps(meta))
    resumed = Trainer(_cfg(data, steps=4, checkpoint_every=1), run)
    assert resumed.resume() and resumed.best is None
    assert resumed.progress_postfix(1.25) == {"loss": "1.250"}


def test_prefetching_the_next_batch_trains_on_the_same_batches(data, tmp_path):
    """data.prefetch makes batches in a background thread: the run is the one made without it."""
    runs = {}
    for prefetch in (False, True):
        trainer = Trainer(load_config(None, _overrides(data, steps=4) + [f"data.prefetch={str(prefetch).lower()}"]),
                          tmp_path / str(prefetch))
        trainer.run(progress=False)
        runs[prefetch] = trainer
    assert _losses(tmp_path / "True") == pytest.approx(_losses(tmp_path / "False"), rel=1e-5, abs=1e-6)
    for (k, a), (_, b) in zip(runs[True].model.state_dict().items(), runs[False].model.state_dict().items()):
        torch.testing.assert_close(a, b, msg=k, rtol=1e-5, atol=1e-6)
    ids = [b.sample_id for b in runs[True].batches(0, 4)]
    assert ids == [runs[True]._batch(step).sample_id for step in range(4)]


def test_a_failing_batch_surfaces_in_the_training_loop_with_its_own_error(data, tmp_path, monkeypatch):
    trainer = Trainer(_cfg(data, steps=4), tmp_path / "run")

    def broken(step):
        if step == 2:
            raise InputError("frame 7: unreadable")
        return Trainer._batch(trainer, step)

    monkeypatch.setattr(trainer, "_batch", broken)
    with pytest.raises(InputError, match="frame 7: unreadable"):
        trainer.run(progress=False)
    assert trainer.step == 2
