import dataclasses
import re
import typing

import pytest
import yaml

from lanegraph.config import DEFAULT_LOSS_WEIGHTS, TrainConfig, config_from_dict, config_to_dict, load_config
from lanegraph.errors import InputError


def _changed(value, tp):
    """A value of type ``tp`` that differs from ``value``."""
    if dataclasses.is_dataclass(tp):
        hints = typing.get_type_hints(tp)
        return tp(**{f.name: _changed(getattr(value, f.name), hints[f.name]) for f in dataclasses.fields(tp)})
    if tp is bool:
        return not value
    if tp is int or tp == int | None:
        return 7 if value is None else value + 3
    if tp is float:
        return value + 0.25
    if tp is str or tp == str | None:
        return f"{value}-x"
    if typing.get_origin(tp) is dict:
        return {k: v + 1.5 for k, v in value.items()}
    raise AssertionError(f"no changed value for {tp}")


def _every_field_changed() -> TrainConfig:
    return _changed(TrainConfig(), TrainConfig)


def _leaves(d: dict, prefix: str = ""):
    for k, v in d.items():
        if isinstance(v, dict) and k != "loss_weights":
            yield from _leaves(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def test_no_file_gives_the_dataclass_defaults():
    assert load_config() == TrainConfig()


def test_every_field_round_trips_through_dicts_and_yaml(tmp_path):
    cfg = _every_field_changed()
    changed, default = dict(_leaves(config_to_dict(cfg))), dict(_leaves(config_to_dict(TrainConfig())))
    assert changed.keys() == default.keys() and all(changed[k] != default[k] for k in changed)  # nothing left at its default
    assert config_from_dict(config_to_dict(cfg)) == cfg
    path = tmp_path / "all.yaml"
    path.write_text(yaml.safe_dump(config_to_dict(cfg)))
    assert load_config(path) == cfg
    # Every field as a key=value override gives the same config as the file.
    assert load_config(None, [f"{k}={yaml.safe_dump(v, default_flow_style=True).strip().removesuffix('...').strip()}"
                              for k, v in changed.items()]) == cfg


def test_a_file_may_omit_keys_and_overrides_win_over_it(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("model:\n  backbone: mobilenet_v2\n  n_queries: 12\noptim:\n  lr: 1.0e-3\n  amp: true\nseed: 3\n")
    cfg = load_config(path, ["optim.batch_size=4", "data.train_limit=10", "model.dropout=0", "seed=5", "optim.amp=false",
                             "data.val=synthetic:test"])
    want = TrainConfig()
    want.model = dataclasses.replace(want.model, backbone="mobilenet_v2", n_queries=12, dropout=0.0)
    want.optim = dataclasses.replace(want.optim, lr=1e-3, batch_size=4, amp=False)
    want.data = dataclasses.replace(want.data, train_limit=10, val="synthetic:test")
    want.seed = 5
    assert cfg == want
    assert type(cfg.model.dropout) is float  # an int where a float is expected becomes a float
    # null sets an optional value back to None; the later of two overrides of one key wins.
    cfg = load_config(None, ["data.train_limit=10", "data.train_limit=null", "seed=1", "seed=2"])
    assert cfg.data.train_limit is None and cfg.seed == 2


@pytest.mark.parametrize(
    "text, message",
    [
        ("model:\n  backbon: resnet18\n", r"^c\.yaml\.model: unknown key 'backbon' \(known: .*backbone.*\)$"),
        ("sed: 1\n", r"^c\.yaml: unknown key 'sed'"),
        ("optim:\n  lr: fast\n", r"^c\.yaml\.optim\.lr: expected float, got 'fast'$"),
        ("seed: 1.5\n", r"^c\.yaml\.seed: expected int, got 1\.5$"),
        ("seed: true\n", r"^c\.yaml\.seed: expected int, got True$"),  # a bool is not an int here
        ("optim:\n  amp: 1\n", r"^c\.yaml\.optim\.amp: expected bool, got 1$"),
        ("model:\n  kind: 3\n", r"^c\.yaml\.model\.kind: expected str, got 3$"),
        ("data:\n  train_limit: many\n", r"^c\.yaml\.data\.train_limit: expected .*got 'many'$"),
        ("optim:\n  loss_weights: {class: high}\n", r"^c\.yaml\.optim\.loss_weights\.class: expected float"),
        ("optim:\n  loss_weights: [1, 2]\n", r"^c\.yaml\.optim\.loss_weights: expected a mapping"),
        ("model: [1, 2]\n", r"^c\.yaml\.model: expected a mapping"),
        ("- 1\n- 2\n", r"c\.yaml: expected a mapping at the top level"),
        ("model: {kind: ours\n", r"c\.yaml: malformed YAML"),
    ],
)
def test_bad_configs_give_one_line_naming_the_file_and_the_key(tmp_path, text, message):
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(InputError) as e:
        load_config(path)
    line = str(e.value)
    assert "\n" not in line and line.startswith(str(tmp_path))
    assert re.search(message, line[len(str(tmp_path)) + 1:]), line


def test_bad_overrides_and_missing_file(tmp_path):
    with pytest.raises(InputError, match="override 'optim.lr': expected key=value"):
        load_config(None, ["optim.lr"])
    with pytest.raises(InputError, match=r"^defaults\.optim: unknown key 'nope'"):
        load_config(None, ["optim.nope=1"])
    with pytest.raises(InputError, match=r"defaults\.seed: expected int, got 'abc'"):
        load_config(None, ["seed=abc"])
    path = tmp_path / "c.yaml"
    path.write_text("seed: 3\n")
    with pytest.raises(InputError, match=r"override 'seed\.x=1': seed is not a section"):
        load_config(path, ["seed.x=1"])
    with pytest.raises(InputError, match=rf"^{tmp_path / 'missing.yaml'}: config file not found$"):
        load_config(tmp_path / "missing.yaml")


def test_shipped_configs_load_and_differ_from_the_defaults():
    from pathlib import Path

    paths = sorted((Path(__file__).resolve().parents[1] / "configs").glob("*.yaml"))
    assert len(paths) >= 5
    for path in paths:
        cfg = load_config(path)
        assert cfg != TrainConfig(), path  # each file sets something (a file read as empty would give the defaults)
        # Each file's keys all reach the config.
        data = yaml.safe_load(path.read_text())
        got = config_to_dict(cfg)
        for section, values in data.items():
            if isinstance(values, dict):
                for k, v in values.items():
                    assert got[section][k] == v, (path, section, k)
            else:
                assert got[section] == values, (path, section)


def test_floats_written_without_a_dot_are_read_as_floats(tmp_path):
    """YAML 1.1 reads 1e-4 as a string; the config takes it as the number the user meant."""
    path = tmp_path / "c.yaml"
    path.write_text("optim:\n  lr: 1e-4\n  weight_decay: 5E-3\n")
    cfg = load_config(path, ["optim.grad_clip=2e0"])
    assert (cfg.optim.lr, cfg.optim.weight_decay, cfg.optim.grad_clip) == (1e-4, 5e-3, 2.0)
    with pytest.raises(InputError, match=r"optim\.lr: expected float"):
        load_config(None, ["optim.lr=1e-4x"])


def test_naming_some_loss_weights_keeps_the_others():
    cfg = load_config(None, ["optim.loss_weights.assoc=4"])
    assert cfg.optim.loss_weights == {**DEFAULT_LOSS_WEIGHTS, "assoc": 4.0}
    assert load_config(None, ["optim.loss_weights.chamfer=0"]).optim.loss_weights["chamfer"] == 0.0
    with pytest.raises(InputError, match=r"optim\.loss_weights: unknown term 'asoc'"):
        load_config(None, ["optim.loss_weights.asoc=4"])


def test_checkpoints_of_earlier_releases_load_without_their_retired_keys():
    data = config_to_dict(TrainConfig())
    data["data"]["workers"] = 0  # written by 0.2's checkpoints
    assert config_from_dict(data) == TrainConfig()
    data["data"]["threads"] = 0  # never a key: still refused
    with pytest.raises(InputError, match="unknown key 'threads'"):
        config_from_dict(data)
