"""Time-stamped ego poses, interpolated to any time between them.

Datasets record poses at their own rate (Argoverse 2 near the lidar's, a phone at its IMU's), not
at the camera's frame times. A :class:`PoseTrack` gives the pose at any time within its span:
translation linearly, rotation by spherical linear interpolation (slerp) of the two neighbours.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from lanegraph.errors import InputError
from lanegraph.geometry.rigid_transform import check_rigid


class PoseTrack:
    """timestamps_s (N,) strictly increasing, world_from_ego (N, 4, 4) rigid."""

    def __init__(self, timestamps_s: np.ndarray, world_from_ego: np.ndarray, source: str = "poses") -> None:
        t = np.asarray(timestamps_s, dtype=np.float64)
        poses = np.asarray(world_from_ego, dtype=np.float64)
        if t.ndim != 1 or len(t) == 0 or poses.shape != (len(t), 4, 4):
            raise InputError(f"{source}: expected N timestamps and N 4x4 poses, got {t.shape} and {poses.shape}")
        if not np.all(np.isfinite(t)):
            raise InputError(f"{source}: timestamps must be finite numbers")
        if np.any(np.diff(t) <= 0):
            k = int(np.argmax(np.diff(t) <= 0))
            raise InputError(f"{source}: timestamps must increase (entry {k + 1}: {t[k + 1]} after {t[k]})")
        for k, pose in enumerate(poses):
            check_rigid(pose, f"{source}: pose {k}")
        self.timestamps_s, self.world_from_ego, self.source = t, poses, source
        self._slerp = Slerp(t, Rotation.from_matrix(poses[:, :3, :3])) if len(t) > 1 else None

    @property
    def span_s(self) -> tuple[float, float]:
        return float(self.timestamps_s[0]), float(self.timestamps_s[-1])

    def at(self, times_s: np.ndarray | float, tolerance_s: float = 0.0) -> np.ndarray:
        """world_from_ego at ``times_s`` ((4, 4) for a scalar, else (M, 4, 4)).

        Times up to ``tolerance_s`` outside the track take its first or last pose; further out is an error.
        """
        scalar = np.ndim(times_s) == 0
        q = np.atleast_1d(np.asarray(times_s, dtype=np.float64))
        t0, t1 = self.span_s
        outside = (q < t0 - tolerance_s) | (q > t1 + tolerance_s)
        if np.any(outside):
            bad = float(q[np.argmax(outside)])
            raise InputError(f"{self.source}: no pose near t = {bad:.3f} s (poses cover {t0:.3f} … {t1:.3f} s)")
        q = np.clip(q, t0, t1)
        out = np.repeat(np.eye(4)[None], len(q), axis=0)
        if self._slerp is None:
            out[:] = self.world_from_ego[0]
        else:
            out[:, :3, :3] = self._slerp(q).as_matrix()
            for axis in range(3):
                out[:, axis, 3] = np.interp(q, self.timestamps_s, self.world_from_ego[:, axis, 3])
        return out[0] if scalar else out
