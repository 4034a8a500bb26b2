import numpy as np
import pytest
import torch
from ground_images import render_ground
from scipy.ndimage import map_coordinates

from lanegraph.geometry.bev_grid import BEVGrid
from lanegraph.geometry.bev_warp import (
    VisibilityLimits,
    bev_sampling_grid,
    cam_from_reference_ground,
    warp_to_bev,
)
from lanegraph.geometry.cam_ground import (
    cam_from_cam_ground,
    ego_from_cam_ground,
    project_ground_points,
)
from lanegraph.geometry.rigid_transform import (
    compose,
    invert_rigid,
    make_rigid,
    rotation_from_rpy,
    transform_points,
)
from lanegraph.viz.example_scene import nuscenes_like_camera

IDENTITY = np.eye(4)


def _warp(image, camera, cam_from_ground, grid, **kwargs):
    feats = torch.from_numpy(image)[None, None]
    K = torch.from_numpy(camera.K)[None]
    pose = torch.from_numpy(cam_from_ground)[None]
    bev, mask = warp_to_bev(feats, K, (camera.width, camera.height), pose, grid, **kwargs)
    return bev[0, 0].numpy(), mask[0, 0].numpy().astype(bool)


def _ego_pose(x, y, yaw_deg):
    return make_rigid(rotation_from_rpy(0, 0, np.radians(yaw_deg)), np.array([x, y, 0.0]))


def test_checkerboard_on_the_ground_is_recovered_within_one_cell():
    cam = nuscenes_like_camera(800, 448, pitch_deg=2.5, roll_deg=1.5)
    square = 2.0
    world_from_ground = ego_from_cam_ground(cam.ego_from_cam)  # ego = world here

    def checker(x, y):
        return ((np.floor(x / square) + np.floor(y / square)) % 2).astype(np.float64)

    image = render_ground(cam, IDENTITY, checker, sky=0.5)
    # Where the image resolves cells: a pixel's footprint along z is z²/(f·h) < 0.25 m up to ~15 m.
    grid = BEVGrid((-6.0, 6.0), (3.0, 15.0), 0.25)
    bev, mask = _warp(image, cam, cam_from_cam_ground(cam), grid)
    assert mask.mean() > 0.6  # the rest is outside the field of view
    centers = grid.cell_centers()
    world = transform_points(world_from_ground, np.stack([centers[..., 0], 0 * centers[..., 0], centers[..., 1]], -1))
    truth = checker(world[..., 0], world[..., 1])
    recovered = bev > 0.5
    wrong = (recovered != truth.astype(bool)) & mask
    # Every wrong cell lies within one cell of a checker edge: some point within one cell has that colour.
    offsets = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]
    r = grid.resolution_m
    near_match = np.zeros_like(wrong)
    for dx, dy in offsets:
        near_match |= checker(world[..., 0] + dx * r, world[..., 1] + dy * r).astype(bool) == recovered
    assert near_match[mask].all()
    assert wrong.sum() < 0.10 * mask.sum()  # and most cells are simply right


def test_other_frame_warped_into_reference_lands_where_its_own_warp_puts_the_ground():
    cam = nuscenes_like_camera(800, 448, pitch_deg=1.0, roll_deg=0.5)
    world_from_ref = _ego_pose(10.0, -3.0, 20.0)
    world_from_other = compose(world_from_ref, _ego_pose(4.0, 0.6, 6.0))  # 4 m ahead, turning left

    def texture(x, y):
        return np.sin(x * 0.9) * np.cos(y * 0.7) + 0.5 * np.sin(0.3 * x + 0.5 * y)

    other_image = render_ground(cam, world_from_other, texture)
    grid = BEVGrid((-8.0, 8.0), (2.0, 18.0), 0.25)
    cam_from_ref_ground = cam_from_reference_ground(cam.ego_from_cam, world_from_other, world_from_ref)
    into_ref, mask_ref = _warp(other_image, cam, cam_from_ref_ground, grid)
    own, mask_own = _warp(other_image, cam, cam_from_cam_ground(cam), BEVGrid((-12.0, 12.0), (0.0, 24.0), 0.25))

    # Where does each reference cell lie in the other frame's own cam-ground BEV?
    ego_from_ground = ego_from_cam_ground(cam.ego_from_cam)
    other_ground_from_ref_ground = compose(invert_rigid(compose(world_from_other, ego_from_ground)),
                                           world_from_ref, ego_from_ground)
    c = grid.cell_centers()
    pts = transform_points(other_ground_from_ref_ground, np.stack([c[..., 0], 0 * c[..., 0], c[..., 1]], -1))
    assert np.abs(pts[..., 1]).max() < 1e-9  # same ground plane
    own_grid = BEVGrid((-12.0, 12.0), (0.0, 24.0), 0.25)
    cells = own_grid.cell_from_metric(pts[..., [0, 2]])
    inside = (cells[..., 0] >= 0) & (cells[..., 0] <= own_grid.n_cols - 1) & (cells[..., 1] >= 0) & (cells[..., 1] <= own_grid.n_rows - 1)
    # Bilinear look-up of the other frame's own BEV at the continuous cell coordinate.
    own_at_ref = map_coordinates(own, [cells[..., 1], cells[..., 0]], order=1)
    own_uv, _ = project_ground_points(cam, own_grid.cell_centers())
    own_good = mask_own & (own_uv[..., 1] < cam.height - 2.5)  # zero padding blends in at the image border
    seen_own = map_coordinates(own_good.astype(float), [cells[..., 1], cells[..., 0]], order=1) > 0.999
    assert mask_ref.mean() > 0.3
    # Leave out cells within two pixels of the image border, where zero padding blends in.
    uv, _ = project_ground_points(cam, c, cam_from_ref_ground)
    off_border = (uv[..., 0] > 1.5) & (uv[..., 0] < cam.width - 2.5) & (uv[..., 1] > 1.5) & (uv[..., 1] < cam.height - 2.5)
    both = mask_ref & inside & seen_own & off_border
    assert both.sum() > 1000
    diff = np.abs(into_ref[both] - own_at_ref[both])
    assert diff.max() < 0.1 and diff.mean() < 0.01
    # And against the analytic ground: bilinear sampling is accurate on smooth texture.
    world = transform_points(compose(world_from_ref, ego_from_ground),
                             np.stack([c[..., 0], 0 * c[..., 0], c[..., 1]], -1))
    truth = texture(world[..., 0], world[..., 1])
    assert np.abs(into_ref[mask_ref] - truth[mask_ref]).mean() < 0.02


def test_a_bright_spot_lands_on_its_reference_cell():
    cam = nuscenes_like_camera(800, 448)
    world_from_ref = _ego_pose(0, 0, 0)
    world_from_other = _ego_pose(-5.0, 0.5, -4.0)  # the frame before, from behind
    spot_ref_ground = np.array([2.0, 0.0, 12.0])  # x, y, z in the reference cam-ground frame
    spot_world = transform_points(compose(world_from_ref, ego_from_cam_ground(cam.ego_from_cam)), spot_ref_ground[None])[0]

    def spot(x, y):
        return ((x - spot_world[0]) ** 2 + (y - spot_world[1]) ** 2 < 0.5**2).astype(float)

    image = render_ground(cam, world_from_other, spot)
    grid = BEVGrid((-5.0, 5.0), (5.0, 20.0), 0.25)
    bev, _ = _warp(image, cam, cam_from_reference_ground(cam.ego_from_cam, world_from_other, world_from_ref), grid)
    weights = bev.clip(0) / bev.clip(0).sum()
    centroid = (grid.cell_centers() * weights[..., None]).sum(axis=(0, 1))
    np.testing.assert_allclose(centroid, [2.0, 12.0], atol=grid.resolution_m)


def test_visibility_mask():
    cam = nuscenes_like_camera(800, 448)
    grid = BEVGrid((-60.0, 60.0), (-20.0, 100.0), 1.0)
    K = torch.from_numpy(cam.K)[None]
    pose = torch.from_numpy(cam_from_cam_ground(cam))[None]
    _, visible = bev_sampling_grid(K, (cam.width, cam.height), pose, grid, VisibilityLimits(max_range_m=70.0))
    v = visible[0, 0].numpy()
    c = grid.cell_centers()
    behind = c[..., 1] < 0
    outside_fov = np.abs(c[..., 0]) > c[..., 1] * np.tan(cam.horizontal_fov_rad / 2) + 1.0
    too_far = np.hypot(c[..., 0], c[..., 1]) > 71.0
    assert not v[behind].any() and not v[outside_fov].any() and not v[too_far].any()
    ahead = (np.abs(c[..., 0]) < 3) & (c[..., 1] > 8) & (c[..., 1] < 60)
    assert v[ahead].all()
    # Near the horizon ground is masked even without a range limit: a 1.5 m camera, 1° margin → ≈ 86 m.
    _, visible = bev_sampling_grid(K, (cam.width, cam.height), pose, BEVGrid((-1, 1), (60, 100), 1.0))
    row_visible = visible[0, 0].numpy().any(axis=1)[::-1]  # near → far
    assert row_visible[:20].all() and not row_visible[-10:].any()


@pytest.mark.parametrize("stride", [1, 8, 16])
def test_batched_over_frames_and_any_stride(stride):
    """Feature maps holding their own pixel coordinates: the warp must read back the projection.

    Average pooling of a linear function is exact at the pooled cell's centre and bilinear
    sampling is exact on it, so any shift between image and feature coordinates would show.
    """
    cam = nuscenes_like_camera(800, 448, pitch_deg=2.0, roll_deg=1.0)
    grid = BEVGrid((-10.0, 10.0), (3.0, 30.0), 0.5)
    v, u = torch.meshgrid(torch.arange(448.0), torch.arange(800.0), indexing="ij")
    feats = torch.nn.functional.avg_pool2d(torch.stack([u, v])[None].double(), stride)
    feats = feats.expand(3, -1, -1, -1)  # three frames
    poses = torch.from_numpy(np.stack([cam_from_cam_ground(cam)] * 3))
    K = torch.from_numpy(np.stack([cam.K] * 3))
    bev, mask = warp_to_bev(feats, K, (800, 448), poses, grid)
    assert bev.shape == (3, 2, 54, 40) and mask.shape == (3, 1, 54, 40)
    torch.testing.assert_close(bev[0], bev[2])
    uv, _ = project_ground_points(cam, grid.cell_centers())
    inner = mask[0, 0].numpy().astype(bool)
    inner &= (uv[..., 0] > stride) & (uv[..., 0] < 800 - stride) & (uv[..., 1] < 448 - stride)  # zero padding at borders
    assert inner.sum() > 300
    got = bev[0].permute(1, 2, 0).numpy()
    np.testing.assert_allclose(got[inner], uv[inner], atol=1e-6)


def test_gradcheck_of_the_warp():
    cam = nuscenes_like_camera(80, 45)
    grid = BEVGrid((-3.0, 3.0), (3.0, 9.0), 1.0)
    feats = torch.randn(2, 3, 6, 10, dtype=torch.float64, requires_grad=True)
    K = torch.from_numpy(np.stack([cam.K] * 2))
    poses = torch.from_numpy(np.stack([cam_from_cam_ground(cam)] * 2))

    def f(x):
        return warp_to_bev(x, K, (80, 45), poses, grid)[0]

    assert torch.autograd.gradcheck(f, (feats,), eps=1e-6, atol=1e-6)
    # Gradients also flow into the pose (needed to learn or refine alignment).
    pose = poses.clone().requires_grad_(True)
    warp_to_bev(feats.detach(), K, (80, 45), pose, grid)[0].sum().backward()
    assert torch.isfinite(pose.grad).all() and pose.grad.abs().sum() > 0


def test_shape_errors():
    cam = nuscenes_like_camera(80, 45)
    with pytest.raises(ValueError, match="N = 2"):
        warp_to_bev(torch.zeros(2, 1, 4, 4), torch.from_numpy(cam.K)[None], (80, 45), torch.eye(4)[None].double(),
                    BEVGrid((-1, 1), (1, 3), 1.0))


def test_resampling_another_frames_own_bev_matches_the_direct_warp():
    """Warp into the frame's own BEV, then resample into the reference BEV ≈ warp straight into the reference BEV."""
    import torch

    from lanegraph.geometry.bev_warp import resample_bev

    cam = nuscenes_like_camera(800, 448, pitch_deg=1.0, roll_deg=0.5)
    world_from_ref = _ego_pose(10.0, -3.0, 20.0)
    world_from_other = compose(world_from_ref, _ego_pose(4.0, 0.6, 6.0))

    def texture(x, y):
        return np.sin(x * 0.9) * np.cos(y * 0.7) + 0.5 * np.sin(0.3 * x + 0.5 * y)

    image = render_ground(cam, world_from_other, texture)
    grid = BEVGrid((-12.0, 12.0), (0.0, 24.0), 0.25)
    direct, mask_direct = _warp(image, cam, cam_from_reference_ground(cam.ego_from_cam, world_from_other, world_from_ref), grid)
    own, mask_own = _warp(image, cam, cam_from_cam_ground(cam), grid)
    ego_from_ground = ego_from_cam_ground(cam.ego_from_cam)
    other_from_ref = compose(invert_rigid(compose(world_from_other, ego_from_ground)), world_from_ref, ego_from_ground)
    bev, mask = resample_bev(torch.from_numpy(own)[None, None].float(), torch.from_numpy(mask_own)[None, None].float(),
                             torch.from_numpy(other_from_ref)[None].float(), grid)
    bev, mask = bev[0, 0].numpy(), mask[0, 0].numpy() > 0
    both = mask & mask_direct
    assert both.sum() > 0.8 * mask_direct.sum()  # the own grid covers most of what the reference sees
    # Two bilinear resamplings instead of one: close, not identical.
    inner = both & (np.abs(bev) > 0) & (np.abs(direct) > 0)
    diff = np.abs(bev[inner] - direct[inner])
    assert diff.mean() < 0.03 and np.percentile(diff, 99) < 0.2
    # The identity moves nothing, and a 1 m shift forward moves the map 4 cells down.
    x = torch.rand(1, 2, grid.n_rows, grid.n_cols)
    m = torch.ones(1, 1, grid.n_rows, grid.n_cols)
    same, _ = resample_bev(x, m, torch.eye(4)[None], grid)
    torch.testing.assert_close(same, x)
    shift = torch.eye(4)[None]
    shift[0, 2, 3] = 1.0  # source z = reference z + 1 m
    moved, mm = resample_bev(x, m, shift, grid)
    torch.testing.assert_close(moved[..., 4:, :], x[..., :-4, :])
    assert mm[..., :4, :].sum() == 0


def test_mixed_precision_keeps_the_geometry_in_float32():
    """Under bfloat16 autocast, pixel coordinates of 400 would be off by up to 2 px: the warp opts out."""
    import torch

    from lanegraph.geometry.bev_warp import resample_bev, warp_to_bev

    cam = nuscenes_like_camera(400, 224, pitch_deg=1.0)
    feats = torch.rand(1, 4, 28, 50)
    K = torch.from_numpy(cam.K).float()[None]
    pose = torch.from_numpy(cam_from_cam_ground(cam)).float()[None]
    grid = BEVGrid((-20.0, 20.0), (0.0, 40.0), 0.5)
    ref, ref_mask = warp_to_bev(feats, K, (400, 224), pose, grid)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        bev, mask = warp_to_bev(feats.bfloat16(), K, (400, 224), pose, grid)
        moved, _ = resample_bev(ref.bfloat16(), ref_mask, torch.eye(4)[None], grid)
    assert bev.dtype == torch.float32 and torch.equal(mask, ref_mask)
    assert (bev - ref).abs().max() < 0.01  # only the features' own rounding to bfloat16
    assert (moved - ref).abs().max() < 0.01
