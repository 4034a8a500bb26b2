"""A pinhole camera: intrinsics K, image size and where it sits on the car.

Convention: camera coordinates are OpenCV's (x right, y down, z forward, metres). Pixel
coordinates (u, v) have their origin at the top-left corner *pixel centre*, i.e. the centre of
pixel (col, row) is at (u, v) = (col, row), as in OpenCV and every dataset calibration. The car
("ego") frame has x forward, y left, z up. ``ego_from_cam`` maps camera coordinates to ego ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lanegraph.errors import InputError
from lanegraph.geometry.rigid_transform import check_rigid, invert_rigid

#: OpenCV camera axes (x right, y down, z forward) expressed in ego axes (x forward, y left, z up):
#: the rotation of a camera looking straight ahead, level.
EGO_FROM_OPENCV = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
#: Intrinsics of nuScenes CAM_FRONT at its native 1600×900 (about 64° horizontal field of view).
NUSCENES_FRONT_K = np.array([[1266.4, 0.0, 816.3], [0.0, 1266.4, 491.5], [0.0, 0.0, 1.0]])


def _check_intrinsics(K) -> np.ndarray:
    try:
        K = np.asarray(K, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("K: expected a 3x3 matrix of numbers") from None
    if K.shape != (3, 3):
        raise InputError(f"K: expected a 3x3 matrix, got shape {list(K.shape)}")
    if not np.all(np.isfinite(K)):
        raise InputError("K: contains NaN or infinite values")
    if not np.allclose(K[2], [0.0, 0.0, 1.0], atol=1e-9) or K[1, 0] != 0.0:
        raise InputError(f"K: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"K: focal lengths must be positive (non-invertible K), got fx={K[0, 0]}, fy={K[1, 1]}")
    if abs(np.linalg.det(K)) < 1e-9:
        raise InputError("K: not invertible")
    return K


@dataclass(frozen=True, eq=False)
class Camera:
    """Intrinsics ``K`` (3, 3) in pixels, image ``width``×``height`` in pixels, ``ego_from_cam`` (4, 4).

    Validated on construction; bad values raise :class:`InputError`. Immutable: ``resized`` and
    ``cropped`` return new cameras whose K describes the new image exactly.
    """

    K: np.ndarray
    width: int
    height: int
    ego_from_cam: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", _check_intrinsics(self.K))
        object.__setattr__(self, "ego_from_cam", check_rigid(self.ego_from_cam, "ego_from_cam"))
        if self.ego_from_cam.shape != (4, 4):
            raise InputError(f"ego_from_cam: expected one 4x4 matrix, got shape {list(self.ego_from_cam.shape)}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
                raise InputError(f"{name}: expected a positive integer number of pixels, got {value!r}")
            object.__setattr__(self, name, int(value))

    # ----------------------------------------------------------------- frames
    @property
    def cam_from_ego(self) -> np.ndarray:
        return invert_rigid(self.ego_from_cam)

    @property
    def horizontal_fov_rad(self) -> float:
        """Full horizontal field of view (radians) of the pixel area [−0.5, width − 0.5]."""
        fx, cx = self.K[0, 0], self.K[0, 2]
        return float(np.arctan((cx + 0.5) / fx) + np.arctan((self.width - 0.5 - cx) / fx))

    # -------------------------------------------------------------- projection
    def project(self, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project camera-frame points (..., 3) → pixels (..., 2) and depth z (...,).

        Points behind the camera get meaningless pixels; callers mask with ``depth > 0``.
        """
        p = np.asarray(points_cam, dtype=np.float64)
        depth = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uvw = p @ self.K.T
            uv = uvw[..., :2] / uvw[..., 2:3]
        return uv, depth

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Camera-frame ray directions (..., 3) with z = 1 for pixels (..., 2)."""
        uv = np.asarray(uv, dtype=np.float64)
        ones = np.ones(uv.shape[:-1] + (1,))
        return np.concatenate([uv, ones], axis=-1) @ np.linalg.inv(self.K).T

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Boolean (...,): pixel lies inside the image area [−0.5, W − 0.5] × [−0.5, H − 0.5]."""
        u, v = uv[..., 0], uv[..., 1]
        return (u >= -0.5) & (u <= self.width - 0.5) & (v >= -0.5) & (v <= self.height - 0.5)

    # ------------------------------------------------------------- image edits
    def resized(self, width: int, height: int) -> "Camera":
        """The camera of this image resized to ``width``×``height`` (as ``cv2.resize`` does).

        Pixel areas scale about the image corner (−0.5, −0.5): u' + 0.5 = (u + 0.5)·sx.
        """
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0, 0] *= sx
        K[0, 1] *= sx
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 1] *= sy
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return Camera(K, width, height, self.ego_from_cam)

    def cropped(self, left: int, top: int, width: int, height: int) -> "Camera":
        """The camera of the crop ``image[top:top+height, left:left+width]`` (may extend past the image)."""
        K = self.K.copy()
        K[0, 2] -= left
        K[1, 2] -= top
        return Camera(K, width, height, self.ego_from_cam)

    # ------------------------------------------------------------ file format
    def to_dict(self) -> dict:
        """The ``camera.json`` object of the sequence format (docs/design.md §4.2)."""
        return {
            "K": self.K.tolist(),
            "width": self.width,
            "height": self.height,
            "ego_from_cam": self.ego_from_cam.tolist(),
        }

    @classmethod
    def from_dict(cls, data: object, source: str = "camera") -> "Camera":
        """Read a ``camera.json`` object; errors name ``source`` and the field."""
        if not isinstance(data, dict):
            raise InputError(f"{source}: expected a JSON object with K, width, height, ego_from_cam")
        missing = [k for k in ("K", "width", "height", "ego_from_cam") if k not in data]
        if missing:
            raise InputError(f"{source}: missing field(s) {', '.join(missing)}")
        try:
            return cls(data["K"], data["width"], data["height"], data["ego_from_cam"])
        except InputError as e:
            raise InputError(f"{source}: {e}") from None
