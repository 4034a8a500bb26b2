import numpy as np
import pytest
import torch

from lanegraph.data.batch import collate_samples
from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
from lanegraph.data.synthetic_splits import LazySyntheticSequence
from lanegraph.geometry.cam_ground import cam_from_cam_ground, pixels_to_ground
from lanegraph.models.image_plane import STETRModel, STSUModel, ground_positions
from lanegraph.sim.world import SynthConfig
from lanegraph.viz.example_scene import nuscenes_like_camera

CFG = SynthConfig(width=160, height=96, duration_s=6.0)
SMALL = dict(image_size=(160, 96), backbone="resnet18", output_stride=16, d_model=32, n_heads=2, ffn_dim=64,
             n_encoder=1, n_decoder=2, n_queries=10)


def batch(past, future):
    ds = LaneGraphDataset([LazySyntheticSequence(21, CFG)], FrameSampling(past, future, spacing_s=1.0))
    return collate_samples([ds[6], ds[7]])


def test_ground_positions_match_ray_casting():
    cam = nuscenes_like_camera(160, 96, pitch_deg=3.0, roll_deg=1.0)
    K = torch.from_numpy(cam.K)[None]
    pose = torch.from_numpy(cam_from_cam_ground(cam))[None]
    xy, hit = ground_positions(K, pose, (160, 96), 6, 10)
    u = (np.arange(10) + 0.5) * 16 - 0.5
    v = (np.arange(6) + 0.5) * 16 - 0.5
    uv = np.stack(np.meshgrid(u, v), axis=-1)
    xz, ok = pixels_to_ground(cam, uv)
    sel = ok & hit[0].numpy()
    assert sel.sum() >= 10
    expected = np.stack([(xz[..., 0] + 25) / 50, (50 - xz[..., 1]) / 49], -1)
    np.testing.assert_allclose(xy[0].numpy()[sel], expected[sel], atol=1e-9)
    assert not hit[0, 0].any()  # the top row looks above the horizon


@pytest.mark.parametrize("model_cls", [STSUModel, STETRModel])
@pytest.mark.parametrize("past, future", [(0, 0), (1, 0), (2, 2)])
def test_shapes_for_any_number_of_frames(model_cls, past, future):
    torch.manual_seed(0)
    model = model_cls(**SMALL).eval()
    b = batch(past, future)
    with torch.no_grad():
        out = model(b.images, b.K, b.cam_from_ref_ground, b.frame_mask, b.ref)
    assert out["control_points"].shape == (2, 10, 3, 2) and out["edge_logits"].shape == (2, 10, 10)
    assert out["existence_logits"].shape == (2, 10, 3) and len(out["aux"]) == 1


def test_stetr_uses_other_frames_and_stsu_does_not():
    torch.manual_seed(0)
    b = batch(1, 1)
    for cls, changes in ((STSUModel, False), (STETRModel, True)):
        model = cls(**SMALL).eval()
        with torch.no_grad():
            a = model(b.images, b.K, b.cam_from_ref_ground, b.frame_mask, b.ref)["control_points"]
            imgs = b.images.clone()
            imgs[:, 0] = 0  # blank the past frame
            c = model(imgs, b.K, b.cam_from_ref_ground, b.frame_mask, b.ref)["control_points"]
        assert (not torch.allclose(a, c)) == changes


def test_gradients_reach_the_backbone():
    for cls in (STSUModel, STETRModel):
        model = cls(**SMALL).train()
        b = batch(1, 0)
        out = model(b.images, b.K, b.cam_from_ref_ground, b.frame_mask, b.ref)
        out["control_points"].sum().backward()
        assert next(model.encoder.backbone.stem.parameters()).grad.abs().sum() > 0


def test_stetr_encodes_only_real_frames_and_padding_changes_nothing():
    """A sample padded with a black frame: the encoder sees the real frames only, and the outputs are those
    of the unpadded sample (train mode with batch statistics, no dropout: the padding is not in the batch)."""
    torch.manual_seed(0)
    model = STETRModel(**{**SMALL, "dropout": 0.0, "neck_dropout": 0.0}).train()
    b = batch(0, 1)
    sizes = []
    handle = model.encoder.register_forward_pre_hook(lambda _m, args: sizes.append(args[0].shape[0]))
    one = model(b.images[:1], b.K[:1], b.cam_from_ref_ground[:1], None, b.ref[:1])
    padded = model(torch.cat([b.images[:1], torch.zeros_like(b.images[:1, :1])], 1), torch.cat([b.K[:1], b.K[:1, -1:]], 1),
                   torch.cat([b.cam_from_ref_ground[:1], b.cam_from_ref_ground[:1, -1:]], 1),
                   torch.tensor([[True, True, False]]), b.ref[:1])
    handle.remove()
    assert sizes == [2, 2]
    torch.testing.assert_close(padded["control_points"], one["control_points"])
