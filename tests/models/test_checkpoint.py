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


class Killed(BaseException):
    """The process dying: a BaseException, so no ``except Exception`` of the writer catches it."""


def _kill_at(monkeypatch, k: int) -> list[str]:
    """From the k-th call on (0-based) of os.fsync / replace / rename / unlink, every such call dies (a dead
    process does nothing more, not even the clean-up of an ``except BaseException``); returns the calls made."""
    import os

    calls: list[str] = []
    for name in ("fsync", "replace", "rename", "unlink"):
        real = getattr(os, name)

        def call(*args, _real=real, _name=name, **kwargs):
            calls.append(f"{_name}({', '.join(Path(str(a)).name for a in args if not isinstance(a, int))})")
            if len(calls) > k:
                raise Killed
            return _real(*args, **kwargs)

        monkeypatch.setattr(os, name, call)
    return calls


def _leftovers_of_a_killed_save(folder: Path) -> None:
    """What earlier saves of "best" killed at various moments leave: pending weights and temporary files."""
    (folder / "best.safetensors.0123456789abcdef.pending").write_bytes(b"old pending")
    (folder / ".best.json.abcd_123.tmp").write_text("{")
    (folder / ".best.safetensors.0123456789abcdef.pending.x9y8z7w6.tmp").write_bytes(b"half")


# Checkpoints beside "best" whose files' names begin like those of best's pending or temporary files.
OTHERS = ("best.0123456789abcdef", "best.v2", "best.safetensors.0123456789abcdef", ".best.json.abcd_123")


def test_overwriting_a_checkpoint_killed_at_any_step_leaves_a_readable_one(tmp_path, monkeypatch):
    """The writer dies at each fsync, rename/replace and unlink of a save in turn (k = 0, 1, …): before the
    JSON is replaced the old checkpoint is read, whole, after it the new one (from the pending weights if
    they were not renamed yet); the next save of that name removes what the killed one left, and nothing
    of the other checkpoints beside it."""
    cfg = load_config(None, SMALL)
    torch.manual_seed(0)
    old_model, new_model = build_model(cfg.model), build_model(cfg.model)
    probe = next(k for k, v in old_model.state_dict().items() if v.is_floating_point() and v.numel() > 1)
    assert not torch.equal(old_model.state_dict()[probe], new_model.state_dict()[probe])

    def fresh(k: int) -> Path:
        folder = tmp_path / f"k{k}"
        folder.mkdir()
        save_checkpoint(folder / "best", old_model, cfg, {"step": 7})
        for other in OTHERS:
            save_checkpoint(folder / other, old_model, cfg, {"step": other})
        _leftovers_of_a_killed_save(folder)
        return folder

    dry = fresh(-1)
    calls = _kill_at(monkeypatch, 10**6)
    save_checkpoint(dry / "best", new_model, cfg, {"step": 8})
    monkeypatch.undo()
    assert len(calls) >= 7 and sum(c.startswith("unlink") for c in calls) >= 3, calls  # leftovers removed
    outcomes = []
    for k in range(len(calls) + 1):  # k = len(calls): not killed at all
        folder = fresh(k)
        others = {p.name: p.read_bytes() for o in OTHERS for p in (folder / f"{o}.json", folder / f"{o}.safetensors")}
        killed_calls = _kill_at(monkeypatch, k)
        try:
            save_checkpoint(folder / "best", new_model, cfg, {"step": 8})
            died = None
        except Killed:
            died = killed_calls[k]
        monkeypatch.undo()
        meta, tensors = read_checkpoint(folder / "best")  # whole: its checksum verifies
        step = meta["metadata"]["step"]
        assert step in (7, 8), (k, died)
        expected = (old_model if step == 7 else new_model).state_dict()[probe]
        assert torch.equal(tensors[f"model/{probe}"], expected), (k, died)  # the JSON and its own weights
        outcomes.append(step)
        for other in OTHERS:
            assert read_checkpoint(folder / f"{other}.json")[0]["metadata"]["step"] == other
        save_checkpoint(folder / "best", new_model, cfg, {"step": 9})  # the next save tidies up
        assert read_checkpoint(folder / "best")[0]["metadata"]["step"] == 9
        left = sorted(p.name for p in folder.iterdir() if p.name not in others)
        assert left == ["best.json", "best.safetensors"], (k, died, left)
        assert all((folder / name).read_bytes() == data for name, data in others.items())
    # Killed before the JSON's replace: the old one; at or after the first call past it: the new one.
    commit = next(i for i, c in enumerate(calls) if c.startswith("replace") and c.endswith(", best.json)"))
    assert outcomes == [7] * (commit + 1) + [8] * (len(calls) - commit), (calls, outcomes)


def test_a_checkpoint_name_with_dots_is_that_checkpoint_never_a_sibling(tmp_path):
    cfg = load_config(None, SMALL)
    model = build_model(cfg.model)
    save_checkpoint(tmp_path / "m", model, cfg, {"step": 1})
    save_checkpoint(tmp_path / "m.v2", model, cfg, {"step": 2})
    save_checkpoint(tmp_path / "m.v2.json", model, cfg, {"step": 3})  # the same checkpoint as m.v2
    save_checkpoint(tmp_path / "m.safetensors", model, cfg, {"step": 4})  # the same as m
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json", "m.safetensors", "m.v2.json", "m.v2.safetensors"]
    for name, step in [("m", 4), ("m.json", 4), ("m.safetensors", 4), ("m.v2", 3), ("m.v2.json", 3),
                       ("m.v2.safetensors", 3)]:
        assert read_checkpoint(tmp_path / name)[0]["metadata"]["step"] == step, name
    assert json.loads((tmp_path / "m.v2.json").read_text())["weights"] == "m.v2.safetensors"
    (tmp_path / "m.v2.safetensors").unlink()  # never falls back on m.safetensors
    with pytest.raises(InputError, match=r"m\.v2\.safetensors: checkpoint weights not found"):
        read_checkpoint(tmp_path / "m.v2.json")


@pytest.mark.parametrize("key", ["format", "config", "metadata", "weights", "sha256"])
def test_a_checkpoint_json_without_a_key_it_needs_or_with_a_wrong_type_is_one_line_naming_it(saved, key):
    tmp_path, _, _, path = saved
    good = json.loads(path.read_text())
    wrong = {"format": 1, "config": [], "metadata": "step 7", "weights": 3, "sha256": 5}[key]
    for meta, message in [({k: v for k, v in good.items() if k != key}, f"{key}: missing"),
                          ({**good, key: wrong}, f"{key}: " + ("1 " if key == "format" else "expected "))]:
        path.write_text(json.dumps(meta))
        for read in (read_checkpoint, load_model):
            with pytest.raises(InputError) as e:
                read(path)
            assert str(e.value).startswith(f"{path}: {message}") and "\n" not in str(e.value), str(e.value)
    path.write_text(json.dumps({**good, "sha256": "0" * 63}))
    with pytest.raises(InputError, match="sha256: expected 64 lowercase hex digits"):
        read_checkpoint(path)
    path.write_text(json.dumps([good]))
    with pytest.raises(InputError, match="not a lanegraph checkpoint"):
        read_checkpoint(path)


@pytest.mark.parametrize("change, message", [
    ({"d_model": 2048, "ffn_dim": 4096}, r"weights do not fit the configured model: model/\S+ is \[[\d, ]+\] in the file"),
    ({"n_queries": 400}, r"weights do not fit the configured model: model/transformer\.\S+ is \[4, 32\]"),
    ({"feature_channels": 1024}, "weights do not fit the configured model"),
    ({"n_encoder": 40}, r"weights do not fit the configured model \(tensors: \d+ missing"),
    ({"d_model": 16384}, "model.d_model: 16384 is above the limit of 4096"),
    ({"n_queries": 100_000}, "model.n_queries: 100000 is above the limit of 500"),
    ({"image_width": 16384, "image_height": 16384}, "model.image_width × model.image_height: 16384 × 16384"),
])
def test_a_config_that_asks_for_more_than_the_weights_hold_is_refused_before_the_model_is_built(saved, monkeypatch,
                                                                                               change, message):
    """A hostile or mistaken config beside valid weights (the checksum still verifies): one line naming the
    file, and no model of that size is ever built."""
    import lanegraph.models.checkpoint as ckpt

    tmp_path, _, _, path = saved
    meta = json.loads(path.read_text())
    meta["config"]["model"].update(change)
    path.write_text(json.dumps(meta))

    def never(cfg):
        raise AssertionError(f"a model was built for {cfg}")

    monkeypatch.setattr(ckpt, "build_model", never)
    with pytest.raises(InputError, match=message) as e:
        load_model(path)
    assert str(e.value).startswith(f"{path}: config: ") and "\n" not in str(e.value)
