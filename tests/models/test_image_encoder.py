import pickle
from pathlib import Path

import pytest
import torch

from lanegraph.errors import InputError
from lanegraph.models.image_encoder import (
    BACKBONES,
    Backbone,
    ImageEncoder,
    load_state_dict_file,
)

SHARED_MOBILENET = Path(__file__).resolve().parents[2].parent / "shared" / "weights" / "mobilenet_v2-b0353104.pth"


@pytest.mark.parametrize("name", BACKBONES)
@pytest.mark.parametrize("stride", [8, 16])
def test_shapes_for_every_backbone_and_stride(name, stride):
    enc = ImageEncoder(name, out_channels=32, output_stride=stride).eval()
    with torch.no_grad():
        out = enc(torch.rand(2, 3, 64, 112))
    assert out.shape == (2, 32, 64 // stride, 112 // stride)


def test_one_image_trains_too():
    enc = ImageEncoder("mobilenet_v2", out_channels=16).train()
    assert enc(torch.rand(1, 3, 64, 64)).shape == (1, 16, 8, 8)


def test_gradients_reach_the_first_layer():
    enc = ImageEncoder("resnet18", out_channels=16)
    enc(torch.rand(1, 3, 64, 64)).square().mean().backward()
    first = next(enc.backbone.stem.parameters())
    assert first.grad is not None and first.grad.abs().sum() > 0


@pytest.mark.skipif(not SHARED_MOBILENET.exists(), reason="shared weights not present")
def test_local_imagenet_weights_load_into_mobilenet_v2():
    b = Backbone("mobilenet_v2", str(SHARED_MOBILENET))
    state = torch.load(SHARED_MOBILENET, weights_only=True)
    torch.testing.assert_close(b.stem[0][0].weight, state["features.0.0.weight"])


def test_bad_weight_files_are_refused(tmp_path):
    with pytest.raises(InputError, match="weights file not found"):
        Backbone("resnet18", str(tmp_path / "missing.pth"))
    (tmp_path / "garbage.pth").write_bytes(b"\x00garbage")
    with pytest.raises(InputError, match="not a readable weights file"):
        load_state_dict_file(tmp_path / "garbage.pth")

    class Boom:
        def __reduce__(self):
            return (exec, ("raise SystemExit('pickled code ran')",))

    (tmp_path / "evil.pth").write_bytes(pickle.dumps({"w": Boom()}))
    with pytest.raises(InputError, match="not a readable weights file"):
        load_state_dict_file(tmp_path / "evil.pth")
    torch.save({"fc.weight": torch.zeros(3)}, tmp_path / "other.pth")
    with pytest.raises(InputError, match="does not fit resnet18"):
        Backbone("resnet18", str(tmp_path / "other.pth"))
    with pytest.raises(InputError, match="unknown"):
        Backbone("vgg16")
