"""Test helper: exact images of a textured flat ground, rendered by ray casting (no homography)."""

from __future__ import annotations

from typing import Callable

import numpy as np

from lanegraph.geometry.cam_ground import ego_from_cam_ground, pixels_to_ground
from lanegraph.geometry.camera import Camera
from lanegraph.geometry.rigid_transform import compose, transform_points


def render_ground(
    camera: Camera, world_from_ego: np.ndarray, texture: Callable[[np.ndarray, np.ndarray], np.ndarray],
    sky: float = 0.0,
) -> np.ndarray:
    """(H, W) float image: ``texture(world_x, world_y)`` where a pixel's ray meets the ground z = 0."""
    u, v = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
    xz, hit = pixels_to_ground(camera, np.stack([u, v], axis=-1).astype(np.float64))
    ground_pts = np.stack([xz[..., 0], np.zeros_like(xz[..., 0]), xz[..., 1]], axis=-1)
    world_from_ground = compose(world_from_ego, ego_from_cam_ground(camera.ego_from_cam))
    world = transform_points(world_from_ground, ground_pts.reshape(-1, 3)).reshape(ground_pts.shape)
    image = np.full(hit.shape, sky, dtype=np.float64)
    image[hit] = texture(world[hit][:, 0], world[hit][:, 1])
    return image


def random_camera(rng: np.random.Generator, width: int = 320, height: int = 180) -> Camera:
    """A front camera with random height, pitch, roll, small yaw and mounting offset."""
    from lanegraph.geometry.camera import EGO_FROM_OPENCV
    from lanegraph.geometry.rigid_transform import make_rigid, rotation_from_rpy

    f = rng.uniform(0.7, 1.2) * width
    K = np.array([[f, 0.0, width / 2 + rng.uniform(-10, 10)], [0.0, f * rng.uniform(0.98, 1.02), height / 2 + rng.uniform(-8, 8)], [0, 0, 1]])
    rot = rotation_from_rpy(rng.uniform(-0.08, 0.08), rng.uniform(-0.05, 0.15), rng.uniform(-0.1, 0.1)) @ EGO_FROM_OPENCV
    trans = np.array([rng.uniform(0.5, 2.0), rng.uniform(-0.3, 0.3), rng.uniform(1.2, 2.0)])
    return Camera(K, width, height, make_rigid(rot, trans))
