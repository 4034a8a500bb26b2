import numpy as np
import pytest

from lanegraph.geometry.rigid_transform import invert_rigid, make_rigid
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.graph.postmerge import move_to_reference, postmerge


def test_move_to_reference_is_exact_for_rigid_motion():
    t = make_rigid(np.array([[np.cos(0.3), 0, np.sin(0.3)], [0, 1, 0], [-np.sin(0.3), 0, np.cos(0.3)]]), np.array([2.0, 0, 8.0]))
    g = LaneGraph(np.array([[[0.0, 5.0], [1.0, 15.0], [3.0, 25.0]]]))
    moved = move_to_reference(g, t)
    pts = g.sample_points(20)[0]
    expected = (t[:3, :3] @ np.stack([pts[:, 0], np.zeros(20), pts[:, 1]]) + t[:3, 3:4])[[0, 2]].T
    np.testing.assert_allclose(moved.sample_points(20)[0], expected, atol=1e-12)


def test_a_lane_seen_in_pieces_by_two_frames_comes_out_as_one_lane():
    # The world lane runs along x = 1.75 from z = 3 to z = 70 in the reference frame. The reference
    # sees it up to z = 30; the next frame, 20 m ahead, sees it from z = 12 to 50 of its own frame.
    ref = LaneGraph(np.array([[[1.75, 3.0], [1.75, 16.5], [1.75, 30.0]]]), np.array([0.9]), sample_id="s/0")
    later_from_ref = make_rigid(np.eye(3), np.array([0.0, 0.0, -20.0]))  # reference → later frame
    piece = np.array([[[1.75, -8.0], [1.75, 11.0], [1.75, 30.0]]])  # the lane from z = 12 to 50 (reference) in the later frame
    later = LaneGraph(piece, np.array([0.8]))
    merged = postmerge([ref, later], [np.eye(4), invert_rigid(later_from_ref)], ref_index=0)
    assert len(merged) == 1
    np.testing.assert_allclose(merged.control_points[0, 0], [1.75, 3.0])
    np.testing.assert_allclose(merged.control_points[0, -1], [1.75, 50.0])
    # An unrelated lane (oncoming, other side) and a low-existence one change nothing.
    other = LaneGraph(np.array([[[-1.75, 30.0], [-1.75, 10.0], [-1.75, -10.0]], [[1.75, -8.0], [1.75, 11.0], [1.75, 30.0]]]),
                      np.array([0.9, 0.1]))
    merged = postmerge([ref, other], [np.eye(4), invert_rigid(later_from_ref)], ref_index=0)
    np.testing.assert_allclose(merged.control_points, ref.control_points)


def test_a_piece_behind_extends_the_start():
    ref = LaneGraph(np.array([[[0.0, 10.0], [0.0, 25.0], [0.0, 40.0]]]), np.array([0.9]))
    earlier = LaneGraph(np.array([[[0.0, 12.0], [0.0, 26.0], [0.0, 40.0]]]), np.array([0.9]))  # its frame is 10 m behind
    ref_from_earlier = make_rigid(np.eye(3), np.array([0.0, 0.0, -10.0]))
    merged = postmerge([earlier, ref], [ref_from_earlier, np.eye(4)], ref_index=1)
    np.testing.assert_allclose(merged.control_points[0, 0], [0.0, 2.0])
    np.testing.assert_allclose(merged.control_points[0, -1], [0.0, 40.0])


def test_an_extension_beyond_the_target_area_is_clipped_at_its_edge():
    ref = LaneGraph(np.array([[[1.75, 3.0], [1.75, 21.5], [1.75, 40.0]]]), np.array([0.9]))
    ahead = LaneGraph(np.array([[[1.75, -5.0], [1.75, 20.0], [1.75, 45.0]]]), np.array([0.9]))  # 20 m ahead: z = 15..65
    ref_from_ahead = make_rigid(np.eye(3), np.array([0.0, 0.0, 20.0]))
    merged = postmerge([ref, ahead], [np.eye(4), ref_from_ahead], ref_index=0)
    pts = merged.sample_points(50)[0]
    assert pts[:, 1].max() <= 50.0 and pts[:, 1].max() > 49.0 and abs(pts[0, 1] - 3.0) < 1e-6
    np.testing.assert_allclose(pts[:, 0], 1.75, atol=1e-9)
    unclipped = postmerge([ref, ahead], [np.eye(4), ref_from_ahead], ref_index=0, area=None)
    np.testing.assert_allclose(unclipped.control_points[0, -1], [1.75, 65.0])


def test_bad_arguments():
    with pytest.raises(ValueError):
        postmerge([LaneGraph.empty()], [], 0)
