"""build_model: the model a ModelConfig describes, with the normalisation layers it names."""

import pytest
import torch
from torch import nn

from lanegraph.config import ModelConfig, load_config
from lanegraph.errors import InputError
from lanegraph.models.build import build_model

TINY = dict(image_width=160, image_height=96, d_model=32, n_heads=2, ffn_dim=32, n_encoder=1, n_decoder=2, n_queries=4,
            feature_channels=8, bev_resolution_m=2.0, bev_downsample=2)


def _inputs(t: int = 1):
    K = torch.tensor([[128.0, 0.0, 80.0], [0.0, 128.0, 48.0], [0.0, 0.0, 1.0]]).expand(1, t, 3, 3)
    pose = torch.eye(4).repeat(1, t, 1, 1)
    pose[..., 1, 3] = 1.5  # camera 1.5 m above the ground
    torch.manual_seed(0)
    return torch.rand(1, t, 3, 96, 160), K, pose


@pytest.mark.parametrize("kind, cls", [("ours", "TemporalBEVModel"), ("stsu", "STSUModel"), ("stetr", "STETRModel")])
def test_build_model_kinds(kind, cls):
    cfg = load_config(None, [f"model.kind={kind}", *(f"model.{k}={v}" for k, v in TINY.items())])
    model = build_model(cfg.model).eval()
    assert type(model).__name__ == cls
    # The config's sizes reach the model: queries, decoder layers (aux = the earlier ones), d_model, input size.
    assert model.transformer.n_queries == 4 and model.transformer.d_model == 32
    assert len(model.transformer.decoder_layers) == 2 and len(model.transformer.encoder_layers) == 1
    assert model.image_size == (160, 96)
    with torch.no_grad():
        out = model(*_inputs(2 if kind == "stetr" else 1))
    assert out["control_points"].shape == (1, 4, 3, 2) and out["edge_logits"].shape == (1, 4, 4)
    assert len(out["aux"]) == 1


@pytest.mark.parametrize("key, value, message", [
    ("kind", "unet", r"model\.kind: expected ours, stsu or stetr, got 'unet'"),
    ("norm", "frozen", r"model\.norm: expected batch or group, got 'frozen'"),
    ("norm", "layer", r"model\.norm: .*'layer'"),
    ("backbone_norm", "instance", r"model\.backbone_norm: expected batch, group or frozen, got 'instance'"),
    ("attention_dropout", 1.5, r"model\.attention_dropout: expected 0 <= p < 1"),
])
def test_bad_choices_raise_an_input_error_naming_the_key(key, value, message):
    with pytest.raises(InputError, match=message):
        build_model(ModelConfig(**TINY, **{key: value}))


def _batchnorm_stats(module: nn.Module) -> list[torch.Tensor]:
    from torchvision.ops import FrozenBatchNorm2d

    return [t.clone() for m in module.modules() if isinstance(m, (nn.BatchNorm2d, FrozenBatchNorm2d))
            for t in (m.running_mean, m.running_var)]


def _changed(before, after) -> bool:
    return any(not torch.equal(a, b) for a, b in zip(before, after))


def test_frozen_backbone_keeps_its_statistics_in_training_while_the_rest_adapts():
    from torchvision.ops import FrozenBatchNorm2d

    frozen = build_model(ModelConfig(**TINY, backbone_norm="frozen")).train()
    batch = build_model(ModelConfig(**TINY, backbone_norm="batch")).train()
    assert not any(isinstance(m, nn.BatchNorm2d) for m in frozen.encoder.backbone.modules())
    assert sum(isinstance(m, FrozenBatchNorm2d) for m in frozen.encoder.backbone.modules()) == 20  # resnet18's BNs
    assert any(isinstance(m, nn.BatchNorm2d) for m in frozen.encoder.neck.modules())  # norm=batch outside the backbone
    # Frozen: the affine values are fixed too (buffers, not parameters the optimizer would update).
    conv_params = {id(p) for m in frozen.encoder.backbone.modules() if isinstance(m, nn.Conv2d) for p in m.parameters()}
    assert conv_params and {id(p) for p in frozen.encoder.backbone.parameters()} == conv_params
    backbones = {name: _batchnorm_stats(m.encoder.backbone) for name, m in (("frozen", frozen), ("batch", batch))}
    necks = {name: _batchnorm_stats(m.encoder.neck) for name, m in (("frozen", frozen), ("batch", batch))}
    images, K, pose = _inputs(1)
    images = torch.cat([images, torch.rand_like(images)])  # two samples: BatchNorm needs more than one value
    for model in (frozen, batch):
        model(images, K.expand(2, -1, -1, -1), pose.expand(2, -1, -1, -1))
    assert len(backbones["frozen"]) == 40
    assert not _changed(backbones["frozen"], _batchnorm_stats(frozen.encoder.backbone))
    assert _changed(backbones["batch"], _batchnorm_stats(batch.encoder.backbone))  # the check can fail
    assert _changed(necks["frozen"], _batchnorm_stats(frozen.encoder.neck))  # the neck's BatchNorm still updates
    # In training, a frozen backbone's output for one image does not depend on the others in the batch.
    x = torch.rand(3, 3, 96, 160)
    bb = frozen.encoder.backbone
    torch.testing.assert_close(bb(x)["high"][1:2], bb(x[1:2])["high"])
    assert (batch.encoder.backbone(x)["high"][1:2] - batch.encoder.backbone(x[1:2])["high"]).abs().max() > 1e-3


def test_frozen_keeps_the_statistics_of_pretrained_weights(tmp_path):
    import torchvision

    torch.manual_seed(0)
    net = torchvision.models.resnet18()
    with torch.no_grad():
        net.bn1.running_mean.uniform_(-1, 1)
        net.bn1.running_var.uniform_(0.5, 2)
        net.layer2[0].bn2.weight.uniform_(0.5, 2)
    path = tmp_path / "resnet18.pth"
    torch.save(net.state_dict(), path)
    model = build_model(ModelConfig(**TINY, weights=str(path), backbone_norm="frozen"))
    bn1 = model.encoder.backbone.stem[1]
    assert type(bn1).__name__ == "FrozenBatchNorm2d"
    torch.testing.assert_close(bn1.running_mean, net.bn1.running_mean)
    torch.testing.assert_close(bn1.running_var, net.bn1.running_var)
    torch.testing.assert_close(model.encoder.backbone.stem[5][0].bn2.weight, net.layer2[0].bn2.weight)


def test_group_norms_where_asked():
    model = build_model(ModelConfig(**TINY, norm="group", backbone_norm="group"))
    assert not any(isinstance(m, nn.BatchNorm2d) for m in model.modules())
    assert any(isinstance(m, nn.GroupNorm) for m in model.encoder.backbone.modules())
    for part in (model.encoder.neck, model.frame_block, model.bev_cnn):  # norm=group: the neck, BEV blocks
        assert any(isinstance(m, nn.GroupNorm) for m in part.modules())
    # norm alone: the backbone keeps its BatchNorm (a pretrained backbone's statistics stay usable).
    model = build_model(ModelConfig(**TINY, norm="group"))
    assert sum(isinstance(m, nn.BatchNorm2d) for m in model.encoder.backbone.modules()) == 20
    assert not any(isinstance(m, nn.BatchNorm2d) for m in model.modules() if m not in set(model.encoder.backbone.modules()))
    # backbone_norm alone: the backbone changes, the rest keeps BatchNorm.
    model = build_model(ModelConfig(**TINY, backbone_norm="group"))
    assert not any(isinstance(m, nn.BatchNorm2d) for m in model.encoder.backbone.modules())
    assert any(isinstance(m, nn.BatchNorm2d) for m in model.encoder.neck.modules())


def test_a_frozen_stem_stays_as_loaded_while_the_rest_trains():
    """model.frozen_stem: the stem's weights and statistics survive training steps unchanged, it stays in eval
    mode through model.train(), gets no gradient, and the layers after it still learn."""
    torch.manual_seed(0)
    model = build_model(ModelConfig(**TINY, kind="stsu", frozen_stem=True)).train()
    stem, deep = model.encoder.backbone.stem, model.encoder.backbone.deep
    assert not stem.training and deep.training
    before = [t.clone() for t in stem.state_dict().values()]
    deep_before = [p.clone() for p in deep.parameters()]
    opt = torch.optim.SGD([p for p in model.parameters() if p.requires_grad], lr=0.1)
    images, K, cam = _inputs()
    for _ in range(2):
        out = model(images, K, cam)
        opt.zero_grad()
        (out["control_points"].square().mean() + out["existence_logits"].square().mean()).backward()
        opt.step()
    assert all(p.grad is None for p in stem.parameters())
    assert all(torch.equal(a, b) for a, b in zip(before, stem.state_dict().values()))
    assert _changed(deep_before, list(deep.parameters()))
