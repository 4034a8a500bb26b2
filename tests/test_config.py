import pytest

from lanegraph.config import TrainConfig, config_from_dict, config_to_dict, load_config
from lanegraph.errors import InputError
from lanegraph.models.build import build_model


def test_defaults_round_trip_and_overrides(tmp_path):
    cfg = load_config()
    assert isinstance(cfg, TrainConfig) and cfg.model.kind == "ours"
    assert config_from_dict(config_to_dict(cfg)) == cfg
    path = tmp_path / "c.yaml"
    path.write_text("model:\n  backbone: mobilenet_v2\noptim:\n  lr: 1.0e-3\nseed: 3\n")
    cfg = load_config(path, ["optim.batch_size=4", "data.train_limit=10", "model.dropout=0"])
    assert cfg.model.backbone == "mobilenet_v2" and cfg.optim.lr == 1e-3 and cfg.seed == 3
    assert cfg.optim.batch_size == 4 and cfg.data.train_limit == 10 and cfg.model.dropout == 0.0


@pytest.mark.parametrize(
    "text, message",
    [
        ("model:\n  backbon: resnet18\n", r"c.yaml.model: unknown key 'backbon'"),
        ("optim:\n  lr: fast\n", r"c.yaml.optim.lr: expected float"),
        ("seed: 1.5\n", r"c.yaml.seed: expected int"),
        ("model: [1, 2]\n", r"c.yaml.model: expected a mapping"),
        ("model: {kind: ours\n", r"c.yaml: malformed YAML"),
    ],
)
def test_bad_configs_give_one_line_naming_the_key(tmp_path, text, message):
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        load_config(path)


def test_bad_overrides_and_missing_file(tmp_path):
    with pytest.raises(InputError, match="expected key=value"):
        load_config(None, ["optim.lr"])
    with pytest.raises(InputError, match="unknown key 'nope'"):
        load_config(None, ["optim.nope=1"])
    with pytest.raises(InputError, match="config file not found"):
        load_config(tmp_path / "missing.yaml")


def test_build_model_kinds():
    for kind in ("ours", "stsu", "stetr"):
        cfg = load_config(None, [f"model.kind={kind}", "model.d_model=32", "model.n_heads=2", "model.ffn_dim=32",
                                 "model.n_encoder=1", "model.n_decoder=1", "model.n_queries=4", "model.feature_channels=8",
                                 "model.image_width=160", "model.image_height=96"])
        assert build_model(cfg.model).__class__.__name__ in ("TemporalBEVModel", "STSUModel", "STETRModel")
    with pytest.raises(InputError, match="model.kind"):
        build_model(load_config(None, ["model.kind=unet"]).model)


def test_shipped_configs_load():
    from pathlib import Path

    for path in sorted((Path(__file__).resolve().parents[1] / "configs").glob("*.yaml")):
        load_config(path)
