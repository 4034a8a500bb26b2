"""Labels from a map: world-frame centerlines → the view's cam-ground BEV, clipped to target area ∩ field of view,
connected through successors."""

import numpy as np
import pytest

from lanegraph.data.map_labels import label_from_map, view_region
from lanegraph.geometry.bev_grid import BEVGrid
from lanegraph.geometry.rigid_transform import make_rigid, transform_points
from lanegraph.viz.example_scene import nuscenes_like_camera

CAM = nuscenes_like_camera()  # about 64.6° horizontal field of view
TAN_RIGHT = (CAM.width - 0.5 - CAM.K[0, 2]) / CAM.K[0, 0]  # the right edge of the view: x = TAN_RIGHT · z
TAN_LEFT = (CAM.K[0, 2] + 0.5) / CAM.K[0, 0]


def world_from_cam_ground(position_xy, heading_rad):
    """A cam-ground frame on the world's ground (z up) at ``position_xy``, looking along ``heading_rad``."""
    forward = np.array([np.cos(heading_rad), np.sin(heading_rad), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    right = np.cross(down, forward)
    return make_rigid(np.stack([right, down, forward], axis=1), np.array([*position_xy, 0.0]))


NORTH = world_from_cam_ground((100.0, 50.0), np.pi / 2)  # facing +y: right is +x


def world_line(pose, x, z0, z1, n=30, height=0.0):
    """A straight lane at lateral offset ``x`` from ``z0`` to ``z1`` (cam-ground metres), in world coordinates."""
    z = np.linspace(z0, z1, n)
    ground = np.stack([np.full(n, float(x)), np.full(n, -float(height)), z], axis=1)  # y is down
    return transform_points(pose, ground)


def test_a_straight_lane_ahead_is_one_lane_at_its_lateral_offset():
    lane = np.stack([100.0 + np.full(40, 3.0), np.linspace(45.0, 140.0, 40), np.zeros(40)], axis=1)  # 3 m east of us
    g = label_from_map([lane], [[]], NORTH, CAM, sample_id="road/000012")
    assert len(g) == 1 and len(g.edges) == 0 and g.sample_id == "road/000012"
    cp = g.control_points[0]
    np.testing.assert_allclose(cp[:, 0], 3.0, atol=1e-9)  # right of the camera, at 3 m (not left: x = −3)
    # From where it enters the right edge of the view to the far edge of the target area, forward.
    assert cp[0, 1] == pytest.approx(3.0 / TAN_RIGHT, abs=1e-6) and cp[2, 1] == pytest.approx(50.0, abs=1e-9)
    assert cp[0, 1] != pytest.approx(3.0 / TAN_LEFT, abs=1e-3)
    np.testing.assert_allclose(cp[1], (cp[0] + cp[2]) / 2, atol=1e-6)  # a straight Bezier


def test_any_heading_and_position_give_the_same_view_and_height_is_dropped():
    rng = np.random.default_rng(3)
    for _ in range(5):
        pose = world_from_cam_ground(rng.uniform(-500, 500, 2), rng.uniform(-np.pi, np.pi))
        g = label_from_map([world_line(pose, -1.75, 8.0, 40.0, height=rng.uniform(-1, 1))], [[]], pose, CAM)
        assert len(g) == 1
        np.testing.assert_allclose(g.control_points[0], [[-1.75, 8.0], [-1.75, 24.0], [-1.75, 40.0]], atol=1e-6)


def test_successors_become_edges_where_a_clipped_end_meets_a_clipped_start():
    lanes = [world_line(NORTH, -1.75, 8.0, 30.0), world_line(NORTH, -1.75, 30.0, 45.0),
             world_line(NORTH, -1.75, 45.0, 90.0)]  # the last leaves the target area at z = 50
    g = label_from_map(lanes, [[1], [2], []], NORTH, CAM)
    assert len(g) == 3
    assert sorted(map(tuple, g.edges.tolist())) == [(0, 1), (1, 2)]
    np.testing.assert_allclose(g.control_points[g.edges[:, 0], 2], g.control_points[g.edges[:, 1], 0], atol=1e-9)
    assert g.control_points[2, 2, 1] == pytest.approx(50.0)
    # A lane that comes back into view after leaving it is two lanes, not connected to each other.
    out_and_back = np.concatenate([world_line(NORTH, 2.0, 10.0, 60.0), world_line(NORTH, 6.0, 60.0, 10.0)])
    g = label_from_map([out_and_back], [[]], NORTH, CAM)
    assert len(g) == 2 and len(g.edges) == 0


def test_far_lanes_are_ignored_and_successor_indices_follow_the_lanes_kept():
    far = world_line(NORTH, 0.0, 2000.0, 2050.0)
    lanes = [far, world_line(NORTH, 1.75, 8.0, 30.0), world_line(NORTH, 1.75, 30.0, 45.0)]
    g = label_from_map(lanes, [[1], [2], []], NORTH, CAM)
    assert len(g) == 2 and g.edges.tolist() == [[0, 1]]
    assert g.control_points[:, :, 1].max() <= 50.0


def test_lanes_outside_the_view_and_short_pieces_are_dropped():
    behind = world_line(NORTH, 1.75, -40.0, -2.0)
    outside_fov = world_line(NORTH, 20.0, 2.0, 12.0)  # 20 m right at z ≤ 12: beyond the right edge of the view
    short = world_line(NORTH, 0.0, 20.0, 22.0)  # 2 m long, under min_length_m = 2.5
    assert len(label_from_map([behind, outside_fov, short], [[], [], []], NORTH, CAM)) == 0
    assert len(label_from_map([short], [[]], NORTH, CAM, min_length_m=1.0)) == 1
    assert len(label_from_map([], [], NORTH, CAM)) == 0


def test_the_view_region_is_the_target_area_within_the_field_of_view():
    region = view_region(CAM)
    inside = np.array([[0.0, 2.0], [3.0, 3.0 / TAN_RIGHT + 0.01], [-3.0, 3.0 / TAN_LEFT + 0.01], [24.9, 49.9]])
    outside = np.array([[3.0, 3.0 / TAN_RIGHT - 0.01], [-3.0, 3.0 / TAN_LEFT - 0.01], [0.0, 50.5], [0.0, 0.5],
                        [-25.5, 45.0]])
    assert region.contains(inside).all() and not region.contains(outside).any()
    small = view_region(CAM, BEVGrid((-5.0, 5.0), (1.0, 20.0), 0.5))
    assert not small.contains(np.array([[6.0, 15.0], [0.0, 21.0]])).any() and small.contains(np.array([[4.0, 15.0]])).all()
