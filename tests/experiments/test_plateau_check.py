import json
import shutil

import pytest

from lanegraph.config import load_config
from lanegraph.data.dataset import FrameSampling, LaneGraphDataset, open_sequences
from lanegraph.experiments.plateau_check import plateau_check
from lanegraph.models.checkpoint import remove_checkpoint, validated_checkpoints
from lanegraph.training.trainer import Trainer


def _train(dataset, out, steps, val_every, lr="2e-4"):
    # Group norm: no running statistics, so with a vanishing learning rate the weights of two steps score alike.
    overrides = [f"data.train={dataset}", f"data.val={dataset}", "data.val_limit=1", "model.image_width=160",
                 "model.image_height=96", "model.d_model=32", "model.n_heads=2", "model.ffn_dim=32", "model.n_encoder=1",
                 "model.n_decoder=1", "model.n_queries=8", "model.feature_channels=8", "model.bev_resolution_m=2.0",
                 "model.bev_downsample=2", "model.norm=group", "model.backbone_norm=group", f"optim.steps={steps}",
                 "optim.batch_size=1", f"optim.lr={lr}", f"val_every={val_every}", "checkpoint_every=1"]
    Trainer(load_config(None, overrides), out).run(progress=False)
    return out


@pytest.fixture(scope="module")
def val_sequences(tiny_dataset):
    return open_sequences(str(tiny_dataset), "val")


def test_the_last_two_validations_are_scored_again_on_every_frame_with_the_validation_window(tiny_dataset, tmp_path,
                                                                                             val_sequences):
    run = _train(tiny_dataset, tmp_path / "run", steps=2, val_every=1, lr="1e-12")
    check = plateau_check(run, val_sequences)
    assert (check["previous"]["step"], check["last"]["step"]) == (1, 2)
    assert (check["past"], check["future"], check["sequences"]) == (1, 1, 1)
    labelled = len(LaneGraphDataset(val_sequences, FrameSampling(1, 1, spacing_s=2.0)))  # every labelled frame
    assert check["previous"]["samples"] == check["last"]["samples"] == labelled > 1
    assert check["change"] == check["last"]["M-F"] - check["previous"]["M-F"] == 0.0 and check["plateau"] is True
    assert check["eval_s"] > 0
    # A run folder from before validated-STEP checkpoints: its best and last, where the best is the one before.
    assert json.loads((run / "best.json").read_text())["metadata"]["step"] == 1  # step 2 scores the same: not better
    for path in validated_checkpoints(run):
        remove_checkpoint(path)
    older = plateau_check(run, val_sequences)
    assert (older["previous"]["step"], older["last"]["step"]) == (1, 2) and older["change"] == check["change"]


def test_a_run_without_the_checkpoints_of_its_last_two_validations_says_why_it_is_not_measured(tiny_dataset, tmp_path,
                                                                                              val_sequences):
    once = _train(tiny_dataset, tmp_path / "once", steps=2, val_every=100)  # validated at its end only
    assert [p.name for p in validated_checkpoints(once)] == ["validated-2.json"]
    assert "its only validation is at step 2: there is no pair" in plateau_check(once, val_sequences)["unavailable"]
    assert "no longer holds" in plateau_check(tmp_path / "gone", val_sequences)["unavailable"]
    # Validated twice, but only the last kept: an older folder's best and last are the same step, or gone.
    twice = _train(tiny_dataset, tmp_path / "twice", steps=2, val_every=1)
    for path in validated_checkpoints(twice):
        remove_checkpoint(path)
    for suffix in (".json", ".safetensors"):
        shutil.copy2(twice / f"last{suffix}", twice / f"best{suffix}")
    assert "its best validation is its last (step 2)" in plateau_check(twice, val_sequences)["unavailable"]
    (twice / "best.json").unlink()
    assert "no longer holds the run's checkpoints" in plateau_check(twice, val_sequences)["unavailable"]


def test_the_pair_is_scored_from_a_folder_of_checkpoints_with_the_log_kept_elsewhere(tiny_dataset, tmp_path,
                                                                                    val_sequences):
    """The benchmark keeps a trained run's validated checkpoints in its record, its log beside them."""
    run = _train(tiny_dataset, tmp_path / "run", steps=2, val_every=1, lr="1e-12")
    kept = tmp_path / "record" / "in-progress" / "run-weights"
    kept.mkdir(parents=True)
    for path in validated_checkpoints(run):
        for suffix in (".json", ".safetensors"):
            shutil.copy2(path.with_suffix(suffix), kept / path.with_suffix(suffix).name)
    assert "no longer holds" in plateau_check(kept, val_sequences)["unavailable"]  # no log there, none given
    check = plateau_check(kept, val_sequences, log=run / "log.jsonl")
    assert (check["previous"]["step"], check["last"]["step"]) == (1, 2)
    assert check == plateau_check(run, val_sequences) | {"eval_s": check["eval_s"]}


def test_a_check_stopped_after_its_first_checkpoint_goes_on_with_the_second(tiny_dataset, tmp_path, val_sequences,
                                                                           monkeypatch):
    import lanegraph.inference.evaluate as evaluate

    run = _train(tiny_dataset, tmp_path / "run", steps=2, val_every=1, lr="1e-12")
    partial = tmp_path / "partial.json"
    straight = plateau_check(run, val_sequences)
    scored = []
    real = evaluate.evaluate_model

    def stop_on_the_second(*args, **kwargs):
        if scored:
            raise KeyboardInterrupt  # the sitting ends during the second checkpoint
        scored.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(evaluate, "evaluate_model", stop_on_the_second)
    with pytest.raises(KeyboardInterrupt):
        plateau_check(run, val_sequences, partial=partial)
    kept = json.loads(partial.read_text())
    assert kept["previous"]["step"] == 1 and "last" not in kept and kept["eval_s"] > 0
    calls = []
    monkeypatch.setattr(evaluate, "evaluate_model", lambda *a, **k: calls.append(1) or real(*a, **k))
    again = plateau_check(run, val_sequences, partial=partial)
    assert len(calls) == 1  # only the second checkpoint is scored again
    assert {k: v for k, v in again.items() if k != "eval_s"} == {k: v for k, v in straight.items() if k != "eval_s"}
    assert again["eval_s"] >= kept["eval_s"]
    # A partial score of other frames (another val set) is not reused.
    kept["previous"]["sequences"] += 1
    partial.write_text(json.dumps(kept))
    calls.clear()
    plateau_check(run, val_sequences, partial=partial)
    assert len(calls) == 2
