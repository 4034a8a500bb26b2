"""The cam-ground frame of a camera and the flat-ground homography between image and ground.

Convention (docs/design.md §3): the cam-ground frame lies on the ground plane (ego z = 0) below the
camera. Origin: the ground point under the camera centre. Axes: z = the camera's optical axis
projected on the ground (forward), x = right, y = down (so the frame is right-handed and equals
the camera frame with its pitch and roll removed). Ground points have y = 0, and BEV coordinates
are (x, z) in metres. Everything lane-graph related is expressed in this frame.
"""

from __future__ import annotations

import numpy as np

from lanegraph.errors import InputError
from lanegraph.geometry.camera import Camera
from lanegraph.geometry.rigid_transform import compose, invert_rigid, make_rigid


def ego_from_cam_ground(ego_from_cam: np.ndarray) -> np.ndarray:
    """(4, 4) transform from the cam-ground frame of a camera mounted at ``ego_from_cam`` to ego.

    Only the heading of the optical axis matters, so any pitch and roll of the camera (short of
    looking straight up or down) give the same frame.
    """
    ego_from_cam = np.asarray(ego_from_cam, dtype=np.float64)
    optical_axis = ego_from_cam[:3, 2]
    forward = np.array([optical_axis[0], optical_axis[1], 0.0])
    norm = np.linalg.norm(forward)
    if norm < 1e-6:
        raise InputError("ego_from_cam: the camera looks straight up or down; its cam-ground frame is undefined")
    z_axis = forward / norm
    y_axis = np.array([0.0, 0.0, -1.0])  # down
    x_axis = np.cross(y_axis, z_axis)  # right-handed: x = y × z
    rotation = np.stack([x_axis, y_axis, z_axis], axis=1)
    origin = np.array([ego_from_cam[0, 3], ego_from_cam[1, 3], 0.0])
    return make_rigid(rotation, origin)


def cam_ground_from_cam(camera: Camera) -> np.ndarray:
    """(4, 4) camera → cam-ground frame of the same camera."""
    return compose(invert_rigid(ego_from_cam_ground(camera.ego_from_cam)), camera.ego_from_cam)


def cam_from_cam_ground(camera: Camera) -> np.ndarray:
    """(4, 4) cam-ground → camera frame of the same camera."""
    return invert_rigid(cam_ground_from_cam(camera))


def camera_height_m(camera: Camera) -> float:
    """Height of the camera centre above the ground plane (ego z = 0)."""
    return float(camera.ego_from_cam[2, 3])


def image_from_ground_homography(K: np.ndarray, cam_from_ground: np.ndarray) -> np.ndarray:
    """(3, 3) H with (u, v, 1)ᵀ ~ H (x, z, 1)ᵀ for ground points (x, 0, z) of a cam-ground frame.

    ``cam_from_ground`` may map *any* cam-ground frame (e.g. another frame's) into this camera.
    Since ground points have y = 0, H = K [r₁ r₃ t] with rₖ the columns of the rotation.
    """
    rt = np.asarray(cam_from_ground, dtype=np.float64)
    return np.asarray(K, dtype=np.float64) @ np.stack([rt[:3, 0], rt[:3, 2], rt[:3, 3]], axis=1)


def ground_from_image_homography(K: np.ndarray, cam_from_ground: np.ndarray) -> np.ndarray:
    """(3, 3) inverse of :func:`image_from_ground_homography`: pixels → ground (x, z).

    Only meaningful for pixels below the horizon; others map to points behind the camera.
    """
    return np.linalg.inv(image_from_ground_homography(K, cam_from_ground))


def apply_homography(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map points (..., 2) through a (3, 3) homography → (..., 2)."""
    p = np.asarray(points, dtype=np.float64)
    q = p @ H[:, :2].T + H[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return q[..., :2] / q[..., 2:3]


def ground_to_cam(points_xz: np.ndarray, cam_from_ground: np.ndarray) -> np.ndarray:
    """Ground points (..., 2) as (x, z) of a cam-ground frame → camera-frame points (..., 3)."""
    p = np.asarray(points_xz, dtype=np.float64)
    rt = np.asarray(cam_from_ground, dtype=np.float64)
    return p[..., :1] * rt[:3, 0] + p[..., 1:2] * rt[:3, 2] + rt[:3, 3]


def project_ground_points(
    camera: Camera, points_xz: np.ndarray, cam_from_ground: np.ndarray | None = None, min_depth_m: float = 0.1
) -> tuple[np.ndarray, np.ndarray]:
    """Ground points (..., 2) → pixels (..., 2) and a mask (...,) of points in front of the camera.

    ``cam_from_ground`` defaults to the camera's own cam-ground frame.
    """
    if cam_from_ground is None:
        cam_from_ground = cam_from_cam_ground(camera)
    uv, depth = camera.project(ground_to_cam(points_xz, cam_from_ground))
    return uv, depth > min_depth_m


def pixels_to_ground(
    camera: Camera, uv: np.ndarray, cam_from_ground: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Intersect the rays of pixels (..., 2) with the ground plane → (x, z) (..., 2) and a hit mask.

    Explicit ray–plane intersection (not the homography), so it doubles as the reference that
    the homography is tested against. The mask is False for rays that miss the ground ahead.
    """
    if cam_from_ground is None:
        cam_from_ground = cam_from_cam_ground(camera)
    ground_from_cam = invert_rigid(np.asarray(cam_from_ground, dtype=np.float64))
    rays = camera.rays(uv) @ ground_from_cam[:3, :3].T  # directions in the ground frame
    origin = ground_from_cam[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -origin[1] / rays[..., 1]  # plane y = 0
    hit = np.isfinite(s) & (s > 0)
    points = origin + s[..., None] * rays
    return points[..., [0, 2]], hit
