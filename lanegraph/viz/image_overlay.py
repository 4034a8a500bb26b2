"""Drawing BEV things into a camera image (OpenCV): the ground grid and a lane graph.

Everything is projected through the flat-ground model of :mod:`lanegraph.geometry.cam_ground`; parts of
a curve behind (or almost at) the camera are cut off rather than wrapped around. Images are
(H, W, 3) uint8 in RGB order; the functions draw on a copy.
"""

from __future__ import annotations

import cv2
import numpy as np

from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.geometry.cam_ground import project_ground_points
from lanegraph.geometry.camera import Camera
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.viz.bev_plot import lane_colors

_SHIFT = 4  # sub-pixel bits for cv2 drawing
_SCALE = 1 << _SHIFT


def _visible_runs(uv: np.ndarray, ok: np.ndarray) -> list[np.ndarray]:
    """Split a projected polyline into runs of consecutive points in front of the camera."""
    runs, start = [], None
    for k, good in enumerate(list(ok) + [False]):
        if good and start is None:
            start = k
        elif not good and start is not None:
            if k - start >= 2:
                runs.append(uv[start:k])
            start = None
    return runs


def _draw_ground_polyline(
    image: np.ndarray, camera: Camera, points_xz: np.ndarray, color, thickness: int, cam_from_ground=None,
    arrow: bool = False,
) -> None:
    uv, ok = project_ground_points(camera, points_xz, cam_from_ground)
    ok &= np.all(np.abs(uv) < 1e5, axis=-1)  # cv2 coordinates must fit in int32 after the shift
    for run in _visible_runs(uv, ok):
        pts = np.round(run * _SCALE).astype(np.int32)
        cv2.polylines(image, [pts], False, color, thickness, cv2.LINE_AA, _SHIFT)
    if arrow and ok[-1] and ok[-6]:
        tail, head = np.round(uv[-6] * _SCALE).astype(int), np.round(uv[-1] * _SCALE).astype(int)
        cv2.arrowedLine(image, tuple(map(int, tail)), tuple(map(int, head)), color, thickness, cv2.LINE_AA, _SHIFT, 0.6)


def draw_ground_grid(
    image: np.ndarray, camera: Camera, grid: BEVGrid = TARGET_GRID, step_m: float = 5.0, cam_from_ground=None,
    color=(255, 255, 255),
) -> np.ndarray:
    """The lines x = const and z = const every ``step_m`` over ``grid``'s area, projected into the image."""
    out = image.copy()
    (x0, x1), (z0, z1) = grid.x_range_m, grid.z_range_m
    t = np.linspace(0.0, 1.0, 200)
    overlay = out.copy()
    for x in np.arange(np.ceil(x0 / step_m) * step_m, x1 + 1e-9, step_m):
        line = np.stack([np.full_like(t, x), z0 + t * (z1 - z0)], axis=1)
        _draw_ground_polyline(overlay, camera, line, color, 1, cam_from_ground)
    for z in np.arange(np.ceil(z0 / step_m) * step_m, z1 + 1e-9, step_m):
        line = np.stack([x0 + t * (x1 - x0), np.full_like(t, z)], axis=1)
        _draw_ground_polyline(overlay, camera, line, color, 1, cam_from_ground)
    return cv2.addWeighted(overlay, 0.55, out, 0.45, 0.0)


def draw_lane_graph(
    image: np.ndarray, graph: LaneGraph, camera: Camera, cam_from_ground=None, min_score: float = 0.0,
    thickness: int = 3,
) -> np.ndarray:
    """Lanes of ``graph`` (score > ``min_score``) projected into ``image``, arrows at their ends, dots at starts."""
    if image.shape[:2] != (camera.height, camera.width):
        raise ValueError(f"image is {image.shape[1]}x{image.shape[0]} but the camera is {camera.width}x{camera.height}")
    out = image.copy()
    shown = graph.thresholded(min_score) if min_score > 0 else graph
    colors = (lane_colors(len(shown)) * 255).astype(int)
    for i, pts in enumerate(shown.sample_points(100)):
        color = tuple(int(c) for c in colors[i])
        _draw_ground_polyline(out, camera, pts, color, thickness, cam_from_ground, arrow=True)
        uv, ok = project_ground_points(camera, pts[:1], cam_from_ground)
        if ok[0] and np.all(np.abs(uv[0]) < 1e5):
            cv2.circle(out, tuple(int(v) for v in np.round(uv[0] * _SCALE)), 4 * _SCALE, color, -1, cv2.LINE_AA, _SHIFT)
    return out
