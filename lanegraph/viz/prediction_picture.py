"""The picture of one prediction: the camera image with the decided graph projected, beside its BEV plot.

- :func:`prediction_picture` draws the BEV plot with matplotlib (:func:`~lanegraph.viz.bev_plot.plot_bev`):
  the stills of ``predict --input`` and the demo.
- :class:`OverlayFrameDrawer` draws the same content with OpenCV on a background drawn once: the frames
  of ``predict --video``'s overlay, where a matplotlib figure per frame cost as much as the model.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.geometry.camera import Camera
from lanegraph.graph.lane_graph import LaneGraph

# Decision thresholds for pictures (the metrics' defaults): lanes above 0.3, edges from 0.4.
SHOW_EXIST, SHOW_EDGE = 0.3, 0.4


def prediction_picture(image: np.ndarray, camera: Camera, graph: LaneGraph, truth: LaneGraph | None = None,
                       title: str = "", renderer: str = "matplotlib", edge_threshold: float = SHOW_EDGE) -> np.ndarray:
    """The camera image with the decided graph projected (left) beside its BEV plot (right), RGB uint8:
    lanes above 0.3, edges above ``edge_threshold`` (the graph's edge decoding's, where its scores are
    that decoding's: :mod:`lanegraph.graph.edge_decoding`).

    ``truth`` (when known) is drawn in grey under the BEV plot. ``renderer`` "matplotlib" (stills:
    :func:`~lanegraph.viz.bev_plot.plot_bev`, a few hundred ms) or "opencv" (video frames: the same
    content drawn by :class:`OverlayFrameDrawer`, a few ms; its background is made once per camera).
    """
    if renderer == "opencv":
        return _overlay_drawer(camera)(image, graph, truth, title, edge_threshold)
    if renderer != "matplotlib":
        raise ValueError(f"renderer: expected matplotlib or opencv, got {renderer!r}")
    import matplotlib

    matplotlib.use("Agg")
    import cv2
    import matplotlib.pyplot as plt

    from lanegraph.viz.bev_plot import plot_bev
    from lanegraph.viz.image_overlay import draw_lane_graph

    shown = graph.decided(SHOW_EXIST, edge_threshold)
    overlay = draw_lane_graph(image, shown, camera, thickness=max(2, camera.width // 300))
    fig, ax = plt.subplots(figsize=(4.6, 4.9), dpi=100)
    n_edges = len(shown.edges)
    plot_bev(shown, ax=ax, reference=truth, half_fov_rad=camera.horizontal_fov_rad / 2,
             title=f"{title}  {len(shown)} lanes, {n_edges} edges".strip())
    fig.tight_layout()
    fig.canvas.draw()
    bev = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    h = bev.shape[0]
    scale = h / overlay.shape[0]
    left = cv2.resize(overlay, (int(round(overlay.shape[1] * scale)), h), interpolation=cv2.INTER_AREA)
    return np.concatenate([left, bev], axis=1)


@functools.lru_cache(maxsize=8)
def _overlay_drawer(camera: Camera) -> "OverlayFrameDrawer":
    """One drawer (and background) per camera object: a video passes the same camera for every frame."""
    return OverlayFrameDrawer(camera)


class OverlayFrameDrawer:
    """Frames of the overlay video (RGB uint8): the camera image with the decided graph projected (left)
    beside a BEV panel (right) that shows what :func:`~lanegraph.viz.bev_plot.plot_bev` shows — target
    area (dotted), field of view, camera, lanes (colour by index, faded by score, dot at the start,
    arrowhead at the end), edges i → j as curved dashed arrows (darker = more probable) and the title.

    Drawn with OpenCV: the panel's static parts once, per frame only the graph, so a frame costs a few
    milliseconds. Frame height: the camera image's, brought into [``min_height``, ``max_height``] px
    (the camera side resized, so text stays legible and the video small); width: camera side + panel.
    """

    _TEXT = (40, 40, 40)

    def __init__(self, camera: Camera, grid: BEVGrid = TARGET_GRID, min_height: int = 360, max_height: int = 720) -> None:
        import cv2

        self.camera, self.grid = camera, grid
        self.height = int(np.clip(camera.height, min_height, max_height)) // 2 * 2
        self._scale_image = self.height != camera.height
        self._left_w = int(round(camera.width * self.height / camera.height)) if self._scale_image else camera.width
        k = self.height / 448  # sizes below are for a 448-pixel frame, the synthetic camera's
        self._k = k
        self._font = 0.42 * k
        self._margin = (int(58 * k), int(30 * k), int(10 * k), int(42 * k))  # left, top, right, bottom
        (x0, x1), (z0, z1) = grid.x_range_m, grid.z_range_m
        self._x_lim, self._z_lim = (x0 - 1, x1 + 1), (min(z0, 0) - 1, z1 + 1)  # plot_bev's limits
        left, top, right, bottom = self._margin
        self._px_per_m = (self.height - top - bottom) / (self._z_lim[1] - self._z_lim[0])
        self.panel_width = int(round(left + right + (self._x_lim[1] - self._x_lim[0]) * self._px_per_m))
        self.width = self._left_w + self.panel_width
        self._background = self._draw_background(cv2)

    # ------------------------------------------------------------- geometry
    def _px(self, xz: np.ndarray) -> np.ndarray:
        """BEV metres (..., 2) → panel pixels (..., 2), forward up."""
        left, top = self._margin[0], self._margin[1]
        xz = np.asarray(xz, dtype=np.float64)
        return np.stack([left + (xz[..., 0] - self._x_lim[0]) * self._px_per_m,
                         top + (self._z_lim[1] - xz[..., 1]) * self._px_per_m], axis=-1)

    @staticmethod
    def _fixed(uv: np.ndarray) -> np.ndarray:
        """Pixels → cv2's fixed-point int32 (sub-pixel positions with ``shift``)."""
        from lanegraph.viz.image_overlay import _SCALE

        return np.round(np.asarray(uv) * _SCALE).astype(np.int32)

    def _dashed(self, cv2, canvas, uv: np.ndarray, color, thickness: int, on_px: float, off_px: float) -> None:
        """A polyline (N, 2) in pixels drawn dashed: ``on_px`` drawn, ``off_px`` skipped, along its length."""
        from lanegraph.viz.image_overlay import _SHIFT

        seg = np.linalg.norm(np.diff(uv, axis=0), axis=1)
        if seg.sum() <= 0:
            return
        along = np.concatenate([[0.0], np.cumsum(seg)])
        fine = np.arange(0.0, along[-1], max(1.0, min(on_px, off_px) / 2))
        pts = np.stack([np.interp(fine, along, uv[:, 0]), np.interp(fine, along, uv[:, 1])], axis=1)
        on = (fine % (on_px + off_px)) < on_px
        runs, start = [], None
        for i, flag in enumerate(list(on) + [False]):
            if flag and start is None:
                start = i
            elif not flag and start is not None:
                if i - start >= 2:
                    runs.append(self._fixed(pts[start:i]))
                start = None
        if runs:
            cv2.polylines(canvas, runs, False, color, thickness, cv2.LINE_AA, _SHIFT)

    def _arrowhead(self, cv2, canvas, tail: np.ndarray, head: np.ndarray, color, length: float, half_width: float) -> None:
        from lanegraph.viz.image_overlay import _SHIFT

        d = head - tail
        n = float(np.linalg.norm(d))
        if n < 1e-6:
            return
        d /= n
        perp = np.array([-d[1], d[0]])
        base = head - d * length
        tri = np.stack([head, base + perp * half_width, base - perp * half_width])
        cv2.fillPoly(canvas, [self._fixed(tri)], color, cv2.LINE_AA, _SHIFT)

    def _text(self, cv2, canvas, text: str, org, scale: float, center: bool = False) -> None:
        (w, h), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        x, y = int(org[0] - (w / 2 if center else 0)), int(org[1])
        cv2.putText(canvas, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, self._TEXT, 1, cv2.LINE_AA)

    # ------------------------------------------------------------- drawing
    def _draw_background(self, cv2) -> np.ndarray:
        from lanegraph.viz.image_overlay import _SHIFT

        canvas = np.full((self.height, self.panel_width, 3), 255, np.uint8)
        (x0, x1), (z0, z1) = self.grid.x_range_m, self.grid.z_range_m
        lo, hi = self._px([self._x_lim[0], self._z_lim[0]]), self._px([self._x_lim[1], self._z_lim[1]])
        xt = np.arange(np.ceil(self._x_lim[0] / 10) * 10, self._x_lim[1] + 1e-9, 10)
        zt = np.arange(np.ceil(self._z_lim[0] / 10) * 10, self._z_lim[1] + 1e-9, 10)
        grey = (235, 235, 235)
        for x in xt:  # grid lines at the ticks, as ax.grid draws them
            cv2.line(canvas, tuple(self._fixed(self._px([x, self._z_lim[0]]))), tuple(self._fixed(self._px([x, self._z_lim[1]]))),
                     grey, 1, cv2.LINE_AA, _SHIFT)
        for z in zt:
            cv2.line(canvas, tuple(self._fixed(self._px([self._x_lim[0], z]))), tuple(self._fixed(self._px([self._x_lim[1], z]))),
                     grey, 1, cv2.LINE_AA, _SHIFT)
        box = self._px(np.array([[x0, z0], [x1, z0], [x1, z1], [x0, z1], [x0, z0]]))
        self._dashed(cv2, canvas, box, (153, 153, 153), 1, 2 * self._k, 2.5 * self._k)  # the target area
        half_fov = self.camera.horizontal_fov_rad / 2
        reach = z1 / np.cos(half_fov)
        for sign in (-1, 1):
            ray = self._px(np.array([[0.0, 0.0], [sign * reach * np.sin(half_fov), reach * np.cos(half_fov)]]))
            cv2.polylines(canvas, [self._fixed(ray)], False, (191, 191, 191), 1, cv2.LINE_AA, _SHIFT)
        # What lies beyond the axes (the field-of-view rays run past the top) is cleared, as matplotlib clips.
        top, bottom, left, right = int(np.floor(hi[1])), int(np.ceil(lo[1])), int(np.floor(lo[0])), int(np.ceil(hi[0]))
        canvas[:top] = 255
        canvas[bottom + 1:] = 255
        canvas[:, :left] = 255
        canvas[:, right + 1:] = 255
        cv2.rectangle(canvas, (left, top), (right, bottom), (0, 0, 0), 1)
        cam = self._px([0.0, 0.0])
        s = 6 * self._k
        tri = np.array([[cam[0], cam[1] - s], [cam[0] - s * 0.87, cam[1] + s * 0.5], [cam[0] + s * 0.87, cam[1] + s * 0.5]])
        cv2.fillPoly(canvas, [self._fixed(tri)], (0, 0, 0), cv2.LINE_AA, _SHIFT)
        small = 0.9 * self._font
        for x in xt:
            u = self._px([x, 0.0])[0]
            cv2.line(canvas, (int(round(u)), bottom), (int(round(u)), bottom + int(4 * self._k)), (0, 0, 0), 1)
            self._text(cv2, canvas, f"{x:g}", (u, bottom + 16 * self._k), small, center=True)
        for z in zt:
            v = self._px([0.0, z])[1]
            cv2.line(canvas, (left - int(4 * self._k), int(round(v))), (left, int(round(v))), (0, 0, 0), 1)
            (w, _), _ = cv2.getTextSize(f"{z:g}", cv2.FONT_HERSHEY_SIMPLEX, small, 1)
            self._text(cv2, canvas, f"{z:g}", (left - 7 * self._k - w, v + 4 * self._k), small)
        self._text(cv2, canvas, "x (m, right)", ((left + right) / 2, self.height - 8 * self._k), small, center=True)
        label = np.full((int(18 * self._k), bottom - top, 3), 255, np.uint8)  # the z label, written then turned upright
        self._text(cv2, label, "z (m, forward)", (label.shape[1] / 2, label.shape[0] - 5 * self._k), small, center=True)
        turned = cv2.rotate(label, cv2.ROTATE_90_COUNTERCLOCKWISE)
        x_at = max(0, int(4 * self._k))
        canvas[top:top + turned.shape[0], x_at:x_at + turned.shape[1]] = np.minimum(
            canvas[top:top + turned.shape[0], x_at:x_at + turned.shape[1]], turned)
        return canvas

    def __call__(self, image: np.ndarray, graph: LaneGraph, truth: LaneGraph | None = None, title: str = "",
                 edge_threshold: float = SHOW_EDGE) -> np.ndarray:
        """The frame (height, width, 3) uint8 RGB of ``graph`` on ``image`` (the camera's size, RGB), edges above
        ``edge_threshold``; ``truth`` drawn thick and light grey under the BEV lanes."""
        import cv2

        from lanegraph.viz.bev_plot import lane_colors
        from lanegraph.viz.image_overlay import _SHIFT, draw_lane_graph

        shown = graph.decided(SHOW_EXIST, edge_threshold)
        left = draw_lane_graph(image, shown, self.camera, thickness=max(2, self.camera.width // 300))
        if self._scale_image:
            left = cv2.resize(left, (self._left_w, self.height), interpolation=cv2.INTER_AREA)
        panel = self._background.copy()
        k = self._k
        if truth is not None and len(truth):
            cv2.polylines(panel, [self._fixed(uv) for uv in self._px(truth.sample_points(60))], False, (209, 209, 209),
                          max(4, int(round(8 * k))), cv2.LINE_AA, _SHIFT)
        pts_all = shown.sample_points(60) if len(shown) else np.zeros((0, 60, 2))
        uv_all = self._px(pts_all)
        colors = lane_colors(len(shown)) * 255
        for i, uv in enumerate(uv_all):
            alpha = float(np.clip(0.35 + 0.65 * shown.scores[i], 0, 1))
            color = tuple(float(c) for c in 255 - alpha * (255 - colors[i]))  # faded over the white panel
            cv2.polylines(panel, [self._fixed(uv)], False, color, max(2, int(round(2.4 * k))), cv2.LINE_AA, _SHIFT)
            cv2.circle(panel, tuple(self._fixed(uv[0])), int(round(3 * k * (1 << _SHIFT))), color, -1, cv2.LINE_AA, _SHIFT)
            self._arrowhead(cv2, panel, uv[-8], uv[-1], color, 11 * k, 4.5 * k)
        for (i, j), p in zip(shown.edges, shown.edge_scores):
            if i == j:
                continue
            a, b = uv_all[i][40], uv_all[j][20]
            mid, d = (a + b) / 2, b - a
            ctrl = mid + 0.35 * np.array([-d[1], d[0]])  # matplotlib's arc3, rad 0.35, in pixels with y down
            t = np.linspace(0.0, 1.0, 24)[:, None]
            curve = (1 - t) ** 2 * a + 2 * (1 - t) * t * ctrl + t**2 * b
            shade = int(round(255 * (1 - float(np.clip(p, 0.2, 1.0)))))
            self._dashed(cv2, panel, curve, (shade,) * 3, 1, 5 * k, 3 * k)
            self._arrowhead(cv2, panel, curve[-3], curve[-1], (shade,) * 3, 8 * k, 3 * k)
        text = f"{title}  {len(shown)} lanes, {len(shown.edges)} edges".strip()
        self._text(cv2, panel, text, (self.panel_width / 2, 20 * k), self._font * 1.1, center=True)
        return np.concatenate([left, panel], axis=1)


def write_picture(path: str | Path, picture: np.ndarray) -> None:
    import cv2

    from lanegraph.atomic_files import atomic_write_bytes

    # zlib level 3: about 40 % smaller than OpenCV's default on the benchmark's pictures of rendered frames, for
    # about 0.1 s more on one of 2,700 × 1,500 pixels (the documents' pictures are committed, and every
    # version stays in every clone).
    ok, data = cv2.imencode(".png", cv2.cvtColor(picture, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise OSError(f"{path}: could not encode the picture")
    atomic_write_bytes(path, data.tobytes())
