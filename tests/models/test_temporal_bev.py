import pytest
import torch
from tiny_ours import CFG, batch, tiny_model

from lanegraph.data.batch import collate_samples
from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
from lanegraph.data.synthetic_splits import LazySyntheticSequence
from lanegraph.geometry.bev_grid import BEVGrid
from lanegraph.models.decoding import outputs_to_lane_graphs
from lanegraph.models.image_encoder import fit_images_to_model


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


# ------------------------------------------------- padded frames never reach the image encoder


def _mixed_batch():
    """Two samples: the first at t = 0 lacks its past frame (2 frames, padded to 3), the second has all 3."""
    ds = LaneGraphDataset([LazySyntheticSequence(21, CFG)], FrameSampling(1, 1, spacing_s=1.0))
    b = collate_samples([ds[0], ds[6]])
    assert b.frame_mask.tolist() == [[True, True, False], [True, True, True]]
    return b


def _count_encoder_frames(model):
    seen = {"frames": 0, "black": 0}

    def hook(_module, args):
        seen["frames"] += args[0].shape[0]
        seen["black"] += int((args[0].flatten(1).abs().amax(1) == 0).sum())

    return seen, model.encoder.register_forward_pre_hook(hook)


@pytest.mark.parametrize("alignment", ["warp", "resample"])
@pytest.mark.parametrize("training", [True, False])
def test_the_image_encoder_never_sees_a_padded_frame(alignment, training):
    model = tiny_model(alignment=alignment).train(training)
    b = _mixed_batch()
    seen, handle = _count_encoder_frames(model)
    with torch.set_grad_enabled(training):
        out = model(b.images, b.K, b.cam_from_ref_ground, b.frame_mask, ref=b.ref)
    handle.remove()
    assert seen == {"frames": 5, "black": 0}  # 5 real frames of B·T = 6, no black padding image
    assert out["bev_visibility"][0].max() <= 2 and out["bev_visibility"][1].max() == 3


@pytest.mark.parametrize("alignment", ["warp", "resample"])
def test_a_padded_frame_changes_nothing_in_training_even_with_batch_statistics(alignment):
    """Train mode, BatchNorm everywhere: a one-sample batch padded with a black frame gives the outputs,
    gradients and BatchNorm running statistics of the same sample without the padding (before the fix the
    black frame entered the encoder's and the residual block's batch statistics)."""
    import copy

    base = tiny_model(alignment=alignment, dropout=0.0, neck_dropout=0.0).train()
    b = batch(0, 1, n=1)  # 2 real frames
    pad = (torch.cat([b.images, torch.zeros_like(b.images[:, :1])], 1), torch.cat([b.K, b.K[:, -1:]], 1),
           torch.cat([b.cam_from_ref_ground, b.cam_from_ref_ground[:, -1:]], 1))
    results = []
    for args, mask in (((b.images, b.K, b.cam_from_ref_ground), None), (pad, torch.tensor([[True, True, False]]))):
        model = copy.deepcopy(base)
        out = model(*args, mask, ref=b.ref)
        (out["control_points"].square().sum() + out["existence_logits"].sum() + out["edge_logits"].mean()).backward()
        grads = {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}
        stats = {n: v.clone() for n, v in model.state_dict().items() if "running" in n}
        results.append((out, grads, stats))
    (one, g1, s1), (padded, g2, s2) = results
    for k in ("control_points", "existence_logits", "edge_logits"):
        torch.testing.assert_close(padded[k], one[k])
    assert g1.keys() == g2.keys() and len(g1) > 20
    for n in g1:
        torch.testing.assert_close(g2[n], g1[n], msg=n)
    for n in s1:
        torch.testing.assert_close(s2[n], s1[n], msg=n)


def test_with_group_norm_a_sample_s_gradients_do_not_depend_on_the_padded_batch_it_is_in():
    """GroupNorm (no batch statistics): the gradient of sample 0's loss in a padded batch of two equals the
    gradient of that loss with sample 0 alone and unpadded."""
    import copy

    from lanegraph.models.normalization import replace_batchnorm

    base = tiny_model(dropout=0.0, neck_dropout=0.0)
    replace_batchnorm(base, "group")
    base.train()
    b = _mixed_batch()

    def grads(model, *args):
        out = model(*args)
        (out["control_points"][0].square().sum() + out["existence_logits"][0].sum()).backward()
        return {n: p.grad for n, p in model.named_parameters() if p.grad is not None}

    alone = grads(copy.deepcopy(base), b.images[:1, :2], b.K[:1, :2], b.cam_from_ref_ground[:1, :2])
    in_batch = grads(copy.deepcopy(base), b.images, b.K, b.cam_from_ref_ground, b.frame_mask)
    assert alone.keys() == in_batch.keys()
    for n in alone:  # up to float noise: the backbone's gradients sum over different batch sizes
        assert (in_batch[n] - alone[n]).abs().max() <= 1e-4 * alone[n].abs().max() + 1e-7, n


def test_without_padding_the_outputs_are_the_plain_per_frame_computation():
    """No padding (frame_mask None or all True, as batch-1 inference has): the same numbers either way."""
    model = tiny_model().eval()
    b = batch(1, 1, n=1)
    with torch.no_grad():
        plain = model(b.images, b.K, b.cam_from_ref_ground)
        masked = model(b.images, b.K, b.cam_from_ref_ground, b.frame_mask)
    for k in ("control_points", "existence_logits", "edge_logits"):
        assert torch.equal(plain[k], masked[k])


@pytest.mark.parametrize("aggregation", ["max", "mean"])
def test_aligning_and_aggregating_frame_by_frame_gives_the_stacked_numbers_bit_for_bit(aggregation):
    """What the streaming predictor uses at long windows: the same aggregated BEV and counts as
    align_own_maps + aggregate on the stacked window, including cells no frame saw and negative maxima."""
    model = tiny_model(alignment="resample", aggregation=aggregation).eval()
    b = batch(4, 2, n=1)  # 7 frames, the reference at place 4
    ref = int(b.ref[0])
    with torch.no_grad():
        cam_from_own = model.camera_mounting(b.cam_from_ref_ground, b.ref).repeat_interleave(7, dim=0)
        images, K = fit_images_to_model(b.images.flatten(0, 1), b.K.flatten(0, 1), model.image_size)
        own, own_mask = model.own_frame_maps(images, K, cam_from_own)
        own = own - 0.5 * own.abs().amax()  # seen cells with negative values only: the maximum must not pick an unseen 0
        stacked, masks = model.align_own_maps(own, own_mask, b.cam_from_ref_ground, b.ref)
        want, want_count = model.aggregate(stacked[None], masks[None], None)
        got, count = model.align_and_aggregate(list(own.split(1)), list(own_mask.split(1)), b.cam_from_ref_ground, ref)
    assert (want_count == 0).any() and (want_count > 1).any() and (want < 0).any()
    assert torch.equal(count, want_count)
    assert torch.equal(got, want)


# ------------------------------------------------------------------ mask_unseen


def _unseen_tokens(model, out):
    vis = out["bev_visibility"]
    for _ in range(model.token_pools):
        vis = torch.nn.functional.max_pool2d(vis, 2, ceil_mode=True)
    return vis.flatten(1) == 0  # (B, tokens)


def test_mask_unseen_changes_the_outputs_only_when_some_tokens_are_unseen():
    plain, masked = tiny_model().eval(), tiny_model(mask_unseen=True).eval()
    assert not plain.mask_unseen and masked.mask_unseen
    masked.load_state_dict(plain.state_dict())
    b = batch(1, 1, n=1)
    with torch.no_grad():
        a = plain(b.images, b.K, b.cam_from_ref_ground, b.frame_mask)
        m = masked(b.images, b.K, b.cam_from_ref_ground, b.frame_mask)
    unseen = _unseen_tokens(plain, a)
    assert 0 < int(unseen.sum()) < unseen.numel()  # the FOV grid is wider than the camera sees
    assert (a["control_points"] - m["control_points"]).abs().max() > 1e-4
    # Every cell seen: nothing is masked and the outputs are the unmasked ones (up to the rounding of
    # another attention kernel: an all-False mask is still a mask).
    g = torch.Generator().manual_seed(0)
    bev = torch.rand(1, 2, 16, 30, 36, generator=g)  # tiny_model's FOV grid: 30 × 36 cells
    seen = torch.ones(1, 2, 1, 30, 36)
    with torch.no_grad():
        da, dm = plain.decode(bev, seen), masked.decode(bev, seen)
    assert not masked.unseen_tokens(dm["bev_visibility"]).any()
    for k in ("control_points", "existence_logits", "edge_logits"):
        torch.testing.assert_close(dm[k], da[k], rtol=0, atol=1e-5)


@pytest.mark.parametrize("training", [False, True])
def test_masked_unseen_tokens_can_hold_anything(training):
    """With mask_unseen, overwriting the BEV tokens no frame saw with arbitrary features (a hook on the BEV
    CNN's output) leaves the outputs as they were; without it, they change (the check can fail)."""
    b = batch(1, 1, n=1)
    for mask_unseen in (True, False):
        model = tiny_model(mask_unseen=mask_unseen, dropout=0.0, neck_dropout=0.0).train(training)
        if training:  # batch statistics would mix the overwritten tokens into the seen ones: use the running ones
            for mod in model.modules():
                if isinstance(mod, torch.nn.BatchNorm2d):
                    mod.eval()
        with torch.no_grad():
            want = model(b.images, b.K, b.cam_from_ref_ground, b.frame_mask)
        unseen = _unseen_tokens(model, want)
        assert unseen.any()

        def scramble(_module, _args, x, unseen=unseen):
            noise = 50 * torch.randn(x.shape, generator=torch.Generator().manual_seed(1))
            return torch.where(unseen.view(x.shape[0], 1, *x.shape[2:]), noise, x)

        handle = model.bev_cnn.register_forward_hook(scramble)
        with torch.no_grad():
            got = model(b.images, b.K, b.cam_from_ref_ground, b.frame_mask)
        handle.remove()
        diff = max((got[k] - want[k]).abs().max().item() for k in ("control_points", "existence_logits", "edge_logits"))
        if mask_unseen:
            assert diff < 1e-5
        else:
            assert diff > 1e-3


@pytest.mark.parametrize("training", [False, True])
def test_a_sample_no_frame_saw_gives_finite_outputs_with_nothing_masked(training):
    plain, masked = tiny_model(dropout=0.0), tiny_model(mask_unseen=True, dropout=0.0)
    masked.load_state_dict(plain.state_dict())
    bev = torch.rand(2, 2, 16, 30, 36, generator=torch.Generator().manual_seed(0))
    mask = torch.ones(2, 2, 1, 30, 36)
    mask[0] = 0  # sample 0: no frame saw any cell
    mask[1, :, :, :, :10] = 0  # sample 1: its left part unseen
    outs = []
    for model in (plain, masked):
        model.train(training)
        for mod in model.modules():
            if isinstance(mod, torch.nn.BatchNorm2d):
                mod.eval()
        bev_in = bev.clone().requires_grad_(training)
        with torch.set_grad_enabled(training):
            out = model.decode(bev_in, mask)
            if training:
                out["control_points"].sum().backward()
                assert torch.isfinite(bev_in.grad).all()
        for k in ("control_points", "existence_logits", "edge_logits"):
            assert torch.isfinite(out[k]).all(), k
        outs.append(out)
    # The all-unseen sample is decoded as without the mask; the other one is masked.
    torch.testing.assert_close(outs[1]["control_points"][0], outs[0]["control_points"][0])
    assert (outs[1]["control_points"][1] - outs[0]["control_points"][1]).abs().max() > 1e-4
