"""The picture of one prediction: the camera image with the decided graph projected, beside its BEV plot."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lanegraph.geometry.camera import Camera
from lanegraph.graph.lane_graph import LaneGraph

# Decision thresholds for pictures (the metrics' defaults): lanes above 0.3, edges from 0.4.
SHOW_EXIST, SHOW_EDGE = 0.3, 0.4


def prediction_picture(image: np.ndarray, camera: Camera, graph: LaneGraph, truth: LaneGraph | None = None,
                       title: str = "") -> np.ndarray:
    """The camera image with the decided graph projected (left) beside its BEV plot (right), RGB uint8.

    ``truth`` (when known) is drawn in grey under the BEV plot.
    """
    import matplotlib

    matplotlib.use("Agg")
    import cv2
    import matplotlib.pyplot as plt

    from lanegraph.viz.bev_plot import plot_bev
    from lanegraph.viz.image_overlay import draw_lane_graph

    shown = graph.decided(SHOW_EXIST, SHOW_EDGE)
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


def write_picture(path: str | Path, picture: np.ndarray) -> None:
    import cv2

    from lanegraph.atomic_files import atomic_write_bytes

    ok, data = cv2.imencode(".png", cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"{path}: could not encode the picture")
    atomic_write_bytes(path, data.tobytes())
