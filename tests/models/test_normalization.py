import pytest
import torch
from torch import nn

from lanegraph.config import ModelConfig
from lanegraph.errors import InputError
from lanegraph.models.build import build_model
from lanegraph.models.normalization import replace_batchnorm


def _net():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Conv2d(3, 12, 3), nn.BatchNorm2d(12), nn.ReLU(), nn.Sequential(nn.Conv2d(12, 6, 1), nn.BatchNorm2d(6)))
    net.train()
    for _ in range(3):  # give the running statistics values of their own
        net(torch.randn(4, 3, 8, 8) * 2 + 1)
    return net.eval()


def test_frozen_keeps_statistics_and_ignores_the_batch():
    net = _net()
    x = torch.randn(2, 3, 8, 8)
    before = net(x)
    frozen = replace_batchnorm(net, "frozen").train()
    assert not any(isinstance(m, nn.BatchNorm2d) for m in frozen.modules())
    torch.testing.assert_close(frozen(x), before)  # same as the eval-mode BatchNorm, even in train mode
    torch.testing.assert_close(frozen(x[:1]), before[:1])


def test_group_norm_makes_each_sample_independent_of_the_batch():
    net = replace_batchnorm(_net(), "group").train()
    norms = [m for m in net.modules() if isinstance(m, nn.GroupNorm)]
    assert [(m.num_groups, m.num_channels) for m in norms] == [(12, 12), (6, 6)]
    x = torch.randn(3, 3, 8, 8)
    torch.testing.assert_close(net(x)[1:2], net(x[1:2]))


def test_skip_and_bad_kind():
    net = _net()
    replace_batchnorm(net, "group", skip=(net[3],))
    assert isinstance(net[1], nn.GroupNorm) and isinstance(net[3][1], nn.BatchNorm2d)
    with pytest.raises(ValueError, match="norm"):
        replace_batchnorm(net, "layer")


def test_build_model_applies_both_choices():
    cfg = ModelConfig(image_width=160, image_height=96, d_model=32, n_heads=2, ffn_dim=32, n_encoder=1, n_decoder=1,
                      n_queries=4, feature_channels=8, norm="group", backbone_norm="frozen")
    model = build_model(cfg)
    from torchvision.ops import FrozenBatchNorm2d

    assert not any(isinstance(m, nn.BatchNorm2d) for m in model.modules())
    assert all(not isinstance(m, nn.GroupNorm) for m in model.encoder.backbone.modules())
    assert any(isinstance(m, FrozenBatchNorm2d) for m in model.encoder.backbone.modules())
    with pytest.raises(InputError, match="model.norm"):
        build_model(ModelConfig(norm="frozen"))
