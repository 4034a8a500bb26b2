import json
import pickle
from pathlib import Path

import pytest
import torch

from lanegraph.config import load_config
from lanegraph.errors import InputError
from lanegraph.models.build import build_model
from lanegraph.models.checkpoint import load_model, read_checkpoint, save_checkpoint

SMALL = ["model.d_model=32", "model.n_heads=2", "model.ffn_dim=32", "model.n_encoder=1", "model.n_decoder=1",
         "model.n_queries=4", "model.feature_channels=8", "model.image_width=160", "model.image_height=96"]


@pytest.fixture()
def saved(tmp_path):
    cfg = load_config(None, SMALL)
    torch.manual_seed(0)
    model = build_model(cfg.model)
    path = save_checkpoint(tmp_path / "best", model, cfg, {"step": 7, "M-F": 0.5}, {"opt/step": torch.tensor(7.0)})
    return tmp_path, model, cfg, path


def test_round_trip(saved):
    tmp_path, model, cfg, path = saved
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best.json", "best.safetensors"]
    loaded, cfg2, meta = load_model(tmp_path / "best")
    assert cfg2 == cfg and meta == {"step": 7, "M-F": 0.5}
    for (k, a), (_, b) in zip(model.state_dict().items(), loaded.state_dict().items()):
        torch.testing.assert_close(a, b, msg=k)
    _, tensors = read_checkpoint(path)
    assert tensors["extra/opt/step"].item() == 7.0


def test_truncated_or_tampered_checkpoints_are_refused(saved):
    tmp_path, _, _, path = saved
    weights = tmp_path / "best.safetensors"
    data = weights.read_bytes()
    weights.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="checksum mismatch"):
        load_model(path)
    # A pickle that would run code, put where the weights go (and its hash recorded): never unpickled.
    marker = tmp_path / "pickled-code-ran"

    class Boom:
        def __reduce__(self):
            return (exec, (f"open({str(marker)!r}, 'w').write('ran')",))

    evil = pickle.dumps(Boom())
    weights.write_bytes(evil)
    meta = json.loads(path.read_text())
    import hashlib

    meta["sha256"] = hashlib.sha256(evil).hexdigest()
    path.write_text(json.dumps(meta))
    with pytest.raises(InputError, match="unreadable safetensors"):
        load_model(path)
    assert not marker.exists()
    # The same pickle as a torch.save file handed over in place of a checkpoint: refused by its name.
    (tmp_path / "model.pt").write_bytes(evil)
    with pytest.raises(InputError, match="model.pt: not a lanegraph checkpoint.*never unpickled"):
        load_model(tmp_path / "model.pt")
    assert not marker.exists()
    path.write_text("{}")
    with pytest.raises(InputError, match="not a lanegraph checkpoint"):
        load_model(path)
    (tmp_path / "best.json").unlink()
    with pytest.raises(InputError, match="file not found"):
        load_model(tmp_path / "best")


def test_export_keeps_the_model_and_drops_the_optimizer(tiny_checkpoint, tmp_path):
    from lanegraph.models.checkpoint import (
        export_model_checkpoint,
        load_model,
        read_checkpoint,
    )

    out = export_model_checkpoint(tiny_checkpoint, tmp_path / "shipped.json", {"note": "test"})
    meta, tensors = read_checkpoint(out)
    assert tensors and all(k.startswith("model/") for k in tensors)
    assert meta["metadata"]["note"] == "test" and meta["metadata"]["step"] == 2
    a, _, _ = load_model(tiny_checkpoint)
    b, _, _ = load_model(out)
    for (k, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.equal(x, y), k
    assert (tmp_path / "shipped.safetensors").stat().st_size < Path(str(tiny_checkpoint).replace(".json", ".safetensors")).stat().st_size


def test_a_half_precision_export_loads_into_the_same_model_and_keeps_what_float16_cannot_hold(tiny_checkpoint, tmp_path):
    from lanegraph.models.checkpoint import (
        export_model_checkpoint,
        load_model,
        read_checkpoint,
    )

    full = export_model_checkpoint(tiny_checkpoint, tmp_path / "full.json")
    half = export_model_checkpoint(tiny_checkpoint, tmp_path / "half.json", dtype="float16")
    meta, tensors = read_checkpoint(half)
    assert meta["metadata"]["weights_dtype"] == "float16"
    assert {t.dtype for t in tensors.values() if t.is_floating_point()} == {torch.float16}
    assert any(not t.is_floating_point() for t in tensors.values())  # BatchNorm's counters stay integers
    assert (tmp_path / "half.safetensors").stat().st_size < 0.6 * (tmp_path / "full.safetensors").stat().st_size
    a, _, _ = load_model(full)
    b, _, _ = load_model(half)
    for (k, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items()):
        assert y.dtype == x.dtype, k  # the model's own dtype: float16 is only how the file stores it
        torch.testing.assert_close(y, x, atol=1e-3, rtol=1e-3)

    from lanegraph.models.checkpoint import _to_half

    big = torch.tensor([1.0, 1e6])  # beyond float16's 65504: kept in float32, not turned into inf
    assert _to_half(big).dtype == torch.float32 and _to_half(torch.tensor([1.0, 2.0])).dtype == torch.float16
    with pytest.raises(ValueError, match="dtype"):
        export_model_checkpoint(tiny_checkpoint, tmp_path / "x.json", dtype="bfloat16")


def test_averaging_two_checkpoints_gives_the_mean_of_their_weights(tmp_path):
    from lanegraph.models.checkpoint import average_checkpoints

    cfg = load_config(None, SMALL)
    torch.manual_seed(0)
    a = build_model(cfg.model)
    for m in a.modules():  # BatchNorm statistics that differ between the two, as a trained model's do
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.normal_()
            m.num_batches_tracked.fill_(3)
    torch.manual_seed(1)
    b = build_model(cfg.model)
    save_checkpoint(tmp_path / "a.json", a, cfg, {"step": 1})
    save_checkpoint(tmp_path / "b.json", b, cfg, {"step": 2}, {"opt/step": torch.tensor(2.0)})
    out = average_checkpoints([tmp_path / "a.json", tmp_path / "b.json"], tmp_path / "mean.json", {"note": "x"},
                              weights=[0.25, 0.75])
    mean, _, meta = load_model(out)
    assert meta["step"] == 2 and meta["note"] == "x" and meta["average_weights"] == [0.25, 0.75]
    _, tensors = read_checkpoint(out)
    assert not any(k.startswith("extra/") for k in tensors)  # no optimizer state
    sa, sb, sm = a.state_dict(), b.state_dict(), mean.state_dict()
    differing = 0
    for name, t in sm.items():
        if t.is_floating_point():
            torch.testing.assert_close(t, 0.25 * sa[name] + 0.75 * sb[name], rtol=1e-6, atol=1e-6)
            differing += not torch.equal(sa[name], sb[name])
        else:
            assert torch.equal(t, sb[name])
    assert differing > 10
    # Another model, bad weights, one source: one clear error each, nothing written.
    other = load_config(None, SMALL + ["model.d_model=16"])
    save_checkpoint(tmp_path / "c.json", build_model(other.model), other)
    for sources, w, msg in [([tmp_path / "a.json", tmp_path / "c.json"], None, "another model config"),
                            ([tmp_path / "a.json", tmp_path / "b.json"], [0.5, 0.6], "summing to 1"),
                            ([tmp_path / "a.json"], None, "at least two")]:
        with pytest.raises(InputError, match=msg):
            average_checkpoints(sources, tmp_path / "bad.json", weights=w)
    assert not (tmp_path / "bad.json").exists() and not (tmp_path / "bad.safetensors").exists()


@pytest.mark.parametrize("killed_at", ["weights", "json", "rename"])
def test_overwriting_a_checkpoint_killed_at_any_step_leaves_a_readable_one(saved, monkeypatch, killed_at):
    """The writer dies before the JSON (the old checkpoint stays whole), or after it but before the pending
    weights are renamed (the new one is read from the pending file); the next save tidies up."""
    import lanegraph.models.checkpoint as ckpt

    tmp_path, model, cfg, path = saved
    old_meta, _ = read_checkpoint(path)

    class Killed(Exception):
        pass

    def die(*args, **kwargs):
        raise Killed

    if killed_at == "rename":  # the rename of the pending weights only (atomic writes rename too)
        real = ckpt.os.replace

        def die_on_pending(src, dst):
            if Path(dst).name == "best.safetensors" and Path(src).name.startswith("best."):
                raise Killed
            real(src, dst)

        monkeypatch.setattr(ckpt.os, "replace", die_on_pending)
    else:
        monkeypatch.setattr(ckpt, {"weights": "atomic_write_bytes", "json": "atomic_write_text"}[killed_at], die)
    with pytest.raises(Killed):
        save_checkpoint(tmp_path / "best", model, cfg, {"step": 8})
    monkeypatch.undo()
    meta, tensors = read_checkpoint(path)  # whole: its checksum verifies
    assert meta["metadata"]["step"] == (8 if killed_at == "rename" else 7) and tensors
    if killed_at != "rename":
        assert meta == old_meta
    save_checkpoint(tmp_path / "best", model, cfg, {"step": 9})
    assert read_checkpoint(path)[0]["metadata"]["step"] == 9
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best.json", "best.safetensors"]  # no pending file left
