import numpy as np
import pytest

from lanegraph.geometry.cam_ground import project_ground_points
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.viz.example_scene import nuscenes_like_camera
from lanegraph.viz.image_overlay import draw_ground_grid, draw_lane_graph


def test_lanes_are_drawn_where_they_project():
    cam = nuscenes_like_camera(800, 448, pitch_deg=2, roll_deg=1)
    graph = LaneGraph(np.array([[[2.0, 4.0], [2.5, 15.0], [4.0, 30.0]]]))
    image = np.zeros((448, 800, 3), np.uint8)
    out = draw_lane_graph(image, graph, cam)
    assert image.max() == 0  # drew on a copy
    pts = graph.sample_points(100)[0]
    uv, ok = project_ground_points(cam, pts)
    inside = ok & cam.in_image(uv)
    drawn = out.max(axis=2) > 0
    px = np.round(uv[inside]).astype(int)
    assert drawn[px[:, 1], px[:, 0]].mean() > 0.95
    # Nothing far from the curve: the drawn pixels lie within a few pixels of the projection.
    ys, xs = np.nonzero(drawn)
    dist = np.min(np.hypot(xs[:, None] - uv[inside, 0], ys[:, None] - uv[inside, 1]), axis=1)
    assert dist.max() < 25  # line width, the start dot and the arrowhead's wings


def test_parts_behind_the_camera_are_cut_not_wrapped():
    cam = nuscenes_like_camera(800, 448)
    graph = LaneGraph(np.array([[[0.0, -20.0], [0.0, -5.0], [0.0, 10.0]]]))
    out = draw_lane_graph(np.zeros((448, 800, 3), np.uint8), graph, cam)
    ys, _ = np.nonzero(out.max(axis=2))
    assert len(ys) > 0
    horizon_v = cam.K[1, 2]
    assert ys.min() > horizon_v  # nothing from behind shows up above the horizon


def test_ground_grid_and_size_check():
    cam = nuscenes_like_camera(400, 224)
    out = draw_ground_grid(np.zeros((224, 400, 3), np.uint8), cam)
    rows = np.nonzero(out.max(axis=(1, 2)))[0]
    assert rows.min() > 224 * 0.45  # only below the horizon
    with pytest.raises(ValueError, match="camera is 400x224"):
        draw_lane_graph(np.zeros((10, 10, 3), np.uint8), LaneGraph.empty(), cam)
