import numpy as np
import pytest
from ground_images import random_camera

from lanegraph.errors import InputError
from lanegraph.geometry.cam_ground import (
    apply_homography,
    cam_from_cam_ground,
    cam_ground_from_cam,
    camera_height_m,
    ego_from_cam_ground,
    ground_from_image_homography,
    ground_to_cam,
    image_from_ground_homography,
    pixels_to_ground,
    project_ground_points,
)
from lanegraph.geometry.camera import EGO_FROM_OPENCV
from lanegraph.geometry.rigid_transform import (
    make_rigid,
    rigidity_error,
    rotation_from_rpy,
)
from lanegraph.viz.example_scene import nuscenes_like_camera


def test_cam_ground_frame_axes():
    cam = nuscenes_like_camera(pitch_deg=3.0, roll_deg=2.0, yaw_deg=10.0)
    ego_from_ground = ego_from_cam_ground(cam.ego_from_cam)
    assert rigidity_error(ego_from_ground) < 1e-12
    # Origin on the ground right below the camera centre.
    np.testing.assert_allclose(ego_from_ground[:3, 3], [cam.ego_from_cam[0, 3], cam.ego_from_cam[1, 3], 0.0])
    # y points down, z is the optical axis' heading on the ground, x is to its right.
    np.testing.assert_allclose(ego_from_ground[:3, 1], [0, 0, -1], atol=1e-12)
    yaw = np.radians(10.0)
    np.testing.assert_allclose(ego_from_ground[:3, 2], [np.cos(yaw), np.sin(yaw), 0], atol=1e-9)
    np.testing.assert_allclose(ego_from_ground[:3, 0], [np.sin(yaw), -np.cos(yaw), 0], atol=1e-9)
    # The camera centre is straight above the origin at the camera height.
    centre = cam_ground_from_cam(cam)[:3, 3]
    np.testing.assert_allclose(centre, [0.0, -camera_height_m(cam), 0.0], atol=1e-12)


def test_cam_ground_frame_ignores_pitch_and_roll():
    frames = [ego_from_cam_ground(nuscenes_like_camera(pitch_deg=p, roll_deg=r).ego_from_cam)
              for p, r in [(0, 0), (8, 0), (-5, 4), (20, -10)]]
    for f in frames[1:]:
        np.testing.assert_allclose(f, frames[0], atol=1e-12)


def test_camera_looking_straight_down_is_refused():
    down = make_rigid(rotation_from_rpy(0, np.pi / 2, 0) @ EGO_FROM_OPENCV, np.array([0, 0, 1.5]))
    with pytest.raises(InputError, match="straight"):
        ego_from_cam_ground(down)


def test_ground_point_to_image_and_back_within_a_micrometre():
    rng = np.random.default_rng(0)
    for _ in range(20):
        cam = random_camera(rng)
        xz = np.stack([rng.uniform(-20, 20, 200), rng.uniform(2, 60, 200)], axis=1)
        uv, front = project_ground_points(cam, xz)
        assert front.all()
        back, hit = pixels_to_ground(cam, uv)
        assert hit.all()
        assert np.abs(back - xz).max() < 1e-6


def test_homography_agrees_with_ray_plane_intersection():
    rng = np.random.default_rng(1)
    for _ in range(20):
        cam = random_camera(rng)
        H_ground_from_img = ground_from_image_homography(cam.K, cam_from_cam_ground(cam))
        uv = np.stack([rng.uniform(0, cam.width, 500), rng.uniform(0, cam.height, 500)], axis=1)
        expected, hit = pixels_to_ground(cam, uv)
        got = apply_homography(H_ground_from_img, uv[hit])
        far = np.linalg.norm(expected[hit], axis=1) < 1e4  # near-horizon rays: relative precision
        np.testing.assert_allclose(got[far], expected[hit][far], rtol=1e-9, atol=1e-7)
        # And forward: the image-from-ground homography equals the explicit projection.
        H_img_from_ground = image_from_ground_homography(cam.K, cam_from_cam_ground(cam))
        xz = np.stack([rng.uniform(-20, 20, 100), rng.uniform(2, 60, 100)], axis=1)
        np.testing.assert_allclose(apply_homography(H_img_from_ground, xz), project_ground_points(cam, xz)[0],
                                   atol=1e-8)


def test_rays_above_the_horizon_miss_the_ground():
    cam = nuscenes_like_camera()
    _, hit = pixels_to_ground(cam, np.array([[400.0, 5.0], [400.0, 440.0]]))
    assert hit.tolist() == [False, True]


def test_ground_to_cam_puts_points_on_the_ground():
    cam = nuscenes_like_camera(pitch_deg=4, roll_deg=-3)
    pts_cam = ground_to_cam(np.array([[3.0, 10.0]]), cam_from_cam_ground(cam))
    ego = cam.ego_from_cam[:3, :3] @ pts_cam[0] + cam.ego_from_cam[:3, 3]
    assert ego[2] == pytest.approx(0.0, abs=1e-12)
