import pytest
import torch

from lanegraph.data.batch import collate_samples
from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
from lanegraph.data.synthetic_splits import LazySyntheticSequence
from lanegraph.geometry.bev_grid import BEVGrid
from lanegraph.models.decoding import outputs_to_lane_graphs
from lanegraph.models.temporal_bev import TemporalBEVModel
from lanegraph.sim.world import SynthConfig

CFG = SynthConfig(width=160, height=96, duration_s=6.0)


def tiny_model(**kw):
    torch.manual_seed(0)
    args = dict(image_size=(160, 96), backbone="resnet18", feature_channels=16, output_stride=8,
                fov_grid=BEVGrid((-36.0, 36.0), (0.0, 60.0), 2.0), d_model=32, n_heads=2, ffn_dim=64, n_encoder=1,
                n_decoder=2, n_queries=10, bev_downsample=2)
    args.update(kw)
    return TemporalBEVModel(**args)


def batch(past, future, n=2):
    ds = LaneGraphDataset([LazySyntheticSequence(21, CFG)], FrameSampling(past, future, spacing_s=1.0))
    return collate_samples([ds[6 + k] for k in range(n)])


@pytest.mark.parametrize("alignment", ["warp", "resample"])
@pytest.mark.parametrize("past, future", [(0, 0), (0, 1), (2, 2)])
def test_any_number_of_frames_gives_the_documented_shapes(past, future, alignment):
    model = tiny_model(alignment=alignment).eval()
    b = batch(past, future)
    t = 1 + past + future
    assert b.images.shape[:2] == (2, t)
    with torch.no_grad():
        out = model(b.images, b.K, b.cam_from_ref_ground, b.frame_mask, ref=b.ref)
    assert out["existence_logits"].shape == (2, 10, 3)
    assert out["control_points"].shape == (2, 10, 3, 2)
    assert out["assoc_features"].shape == (2, 10, 128)
    assert out["edge_logits"].shape == (2, 10, 10)
    assert len(out["aux"]) == 1 and out["aux"][0]["control_points"].shape == (2, 10, 3, 2)
    assert out["bev_visibility"].shape == (2, 1, 30, 36) and out["bev_visibility"].max() <= t
    assert (out["control_points"] > 0).all() and (out["control_points"] < 1).all()


def test_gradients_reach_the_backbone():
    model = tiny_model().train()
    b = batch(1, 1, n=1)
    out = model(b.images, b.K, b.cam_from_ref_ground, b.frame_mask)
    (out["control_points"].sum() + out["edge_logits"].sum() + out["existence_logits"].sum()).backward()
    first = next(model.encoder.backbone.stem.parameters())
    assert first.grad is not None and first.grad.abs().sum() > 0


def test_resample_alignment_needs_the_reference_and_agrees_with_warp_on_one_frame():
    b = batch(1, 1, n=1)
    warp, resample = tiny_model(alignment="warp").eval(), tiny_model(alignment="resample").eval()
    with pytest.raises(ValueError, match="needs ref"):
        resample(b.images, b.K, b.cam_from_ref_ground)
    with torch.no_grad():  # one frame: its own BEV is the reference BEV, resampling at cell centres changes nothing
        one = (b.images[:, 1:2], b.K[:, 1:2], b.cam_from_ref_ground[:, 1:2])
        torch.testing.assert_close(resample(*one)["control_points"], warp(*one)["control_points"])
        three = resample(b.images, b.K, b.cam_from_ref_ground, ref=b.ref)
        # The reference frame is in the middle: with ref pointing elsewhere the answer changes.
        other = resample(b.images, b.K, b.cam_from_ref_ground, ref=torch.tensor([0]))
    assert not torch.allclose(three["control_points"], other["control_points"])


@pytest.mark.parametrize("aggregation", ["max", "mean"])
def test_a_padded_frame_changes_nothing(aggregation):
    model = tiny_model(aggregation=aggregation).eval()
    b = batch(0, 1, n=1)
    with torch.no_grad():
        one = model(b.images[:, :1], b.K[:, :1], b.cam_from_ref_ground[:, :1])
        padded = model(b.images, b.K, b.cam_from_ref_ground, torch.tensor([[True, False]]))
        both = model(b.images, b.K, b.cam_from_ref_ground)
    torch.testing.assert_close(one["control_points"], padded["control_points"])
    assert not torch.allclose(one["control_points"], both["control_points"])


def test_other_image_sizes_are_resized_with_their_intrinsics():
    """A frame at twice the model's size, with its own K, is brought to the model's input as Camera.resized would."""
    import torch.nn.functional as F

    from lanegraph.geometry.camera import Camera
    from lanegraph.models.image_encoder import fit_images_to_model

    model = tiny_model().eval()
    b = batch(0, 0, n=1)
    big = F.interpolate(b.images[0].float() / 255.0, size=(192, 320), mode="bilinear", align_corners=False)[None]
    cam = Camera(b.K[0, 0].double().numpy(), 160, 96, b.ego_from_cam[0].double().numpy())
    K_big = torch.from_numpy(cam.resized(320, 192).K).float()[None, None]
    resized, K_fit = fit_images_to_model(big, K_big, (160, 96))
    assert resized.shape == (1, 1, 3, 96, 160)
    assert torch.allclose(K_fit, b.K, atol=1e-4)  # back to the model-size camera
    with torch.no_grad():
        a = model(big, K_big, b.cam_from_ref_ground)
        ref = model(b.images, b.K, b.cam_from_ref_ground)
    # Up- then down-sampling is not lossless, so the outputs are close, not equal.
    assert (a["control_points"] - ref["control_points"]).abs().max() < 0.05
    with pytest.raises(ValueError, match="expected"):
        model(torch.zeros(1, 1, 4, 64, 64), torch.eye(3)[None, None], torch.eye(4)[None, None])


def test_overfits_four_synthetic_samples():
    """The whole chain — data, warp, aggregation, transformer, heads, matcher, losses, metrics — can learn."""
    from lanegraph.graph.lane_graph import LaneGraph
    from lanegraph.metrics.stsu import STSUMetrics
    from lanegraph.training.losses import LaneGraphLoss, weighted_total

    torch.manual_seed(0)
    ds = LaneGraphDataset([LazySyntheticSequence(21, CFG)], FrameSampling(0, 0))
    b = collate_samples([ds[k] for k in (2, 5, 8, 11)])
    model = tiny_model(feature_channels=32, fov_grid=BEVGrid((-36.0, 36.0), (0.0, 60.0), 1.0), d_model=64,
                       n_heads=4, ffn_dim=128, n_queries=16, bev_downsample=4, dropout=0.0)
    opt = torch.optim.AdamW(model.parameters(), lr=5e-4, weight_decay=1e-4)
    crit = LaneGraphLoss()
    for _ in range(80):
        model.train()
        out = model(b.images, b.K, b.cam_from_ref_ground, b.frame_mask)
        loss = sum(weighted_total(crit(o, b.control_points, b.adjacency)) for o in [out] + out["aux"])
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
    model.eval()
    with torch.no_grad():
        graphs = outputs_to_lane_graphs(model(b.images, b.K, b.cam_from_ref_ground))
    metrics = STSUMetrics()
    for g, cp, adj in zip(graphs, b.control_points, b.adjacency):
        metrics.update(g, LaneGraph(cp.double().numpy(), edges=torch.nonzero(adj).numpy()))
    result = metrics.compute()
    assert result["M-F"] >= 0.9 and result["Detect"] >= 0.9, result


def test_auxiliary_centerline_loss_supervises_the_bev():
    from lanegraph.training.losses import centerline_loss

    model = tiny_model().train()
    b = batch(1, 1)
    out = model(b.images, b.K, b.cam_from_ref_ground, b.frame_mask)
    assert out["centerline_logits"].shape == (2, 1, 30, 36)
    loss = centerline_loss(out["centerline_logits"], b.centerlines, model.fov_grid)
    loss.backward()
    assert torch.isfinite(loss) and model.centerline_head.weight.grad.abs().sum() > 0
    # Logits that equal the (resampled) raster score better than their opposite.
    from lanegraph.geometry.bev_grid import BEVGrid as G

    fov = G((-25.0, 25.0), (1.0, 50.0), 0.25)
    target = b.centerlines.float()
    good = (target * 20 - 10)[:, None]
    assert centerline_loss(good, b.centerlines, fov) < centerline_loss(-good, b.centerlines, fov)
