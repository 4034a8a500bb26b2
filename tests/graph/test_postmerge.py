import numpy as np
import pytest

from lanegraph.geometry.bezier import evaluate_bezier, fit_bezier
from lanegraph.geometry.camera import EGO_FROM_OPENCV, Camera
from lanegraph.geometry.rigid_transform import invert_rigid, make_rigid
from lanegraph.graph.clipping import view_region
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.graph.postmerge import move_to_reference, postmerge

# A level camera with a narrow field of view: the view region is the target area within |x| ≤ 0.4·z.
NARROW = Camera(np.array([[2000.0, 0.0, 799.5], [0.0, 2000.0, 449.5], [0.0, 0.0, 1.0]]), 1600, 900,
                make_rigid(EGO_FROM_OPENCV, np.array([1.5, 0.0, 1.5])))


def _distance_to_curve(points: np.ndarray, cp: np.ndarray) -> np.ndarray:
    """Distance (N,) from points (N, 2) to a Bezier curve (3, 2), densely sampled."""
    curve = evaluate_bezier(cp, 4000)
    return np.linalg.norm(points[:, None] - curve[None], axis=-1).min(axis=1)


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
    assert pts[:, 1].max() <= 50.0 + 1e-9 and abs(pts[0, 1] - 3.0) < 1e-6
    np.testing.assert_allclose(merged.control_points[0, -1], [1.75, 50.0], atol=1e-9)  # cut exactly at the border
    np.testing.assert_allclose(pts[:, 0], 1.75, atol=1e-9)
    unclipped = postmerge([ref, ahead], [np.eye(4), ref_from_ahead], ref_index=0, area=None)
    np.testing.assert_allclose(unclipped.control_points[0, -1], [1.75, 65.0])


def _lane_beside_the_view():
    """A lane along x = 8 m: the reference sees it from z = 22 to 40 (inside the view: 8 ≤ 0.4·z), a frame
    10 m behind from z = 5 to 35 of the reference frame, where z < 20 is beside the field of view."""
    ref = LaneGraph(np.array([[[8.0, 22.0], [8.0, 31.0], [8.0, 40.0]]]), np.array([0.9]))
    behind = LaneGraph(np.array([[[8.0, 15.0], [8.0, 30.0], [8.0, 45.0]]]), np.array([0.9]))  # its own frame
    return [behind, ref], [make_rigid(np.eye(3), np.array([0.0, 0.0, -10.0])), np.eye(4)]


def test_an_extension_beside_the_field_of_view_is_clipped_to_the_view_region():
    # The labels are clipped to the view region: a lane merged into the part beside it can match nothing.
    region = view_region(NARROW)
    graphs, moves = _lane_beside_the_view()
    merged = postmerge(graphs, moves, ref_index=1, area=region)
    np.testing.assert_allclose(merged.control_points[0, 0], [8.0, 20.0], atol=1e-9)  # where x = 0.4·z
    np.testing.assert_allclose(merged.control_points[0, -1], [8.0, 40.0])
    assert region.contains(merged.sample_points(100)[0], tol=1e-6).all()
    # The rectangle alone keeps the part beside the view.
    boxed = postmerge(graphs, moves, ref_index=1)
    np.testing.assert_allclose(boxed.control_points[0, 0], [8.0, 5.0], atol=1e-9)


def test_frame_predictions_clip_merged_lanes_to_their_view():
    from lanegraph.graph.postmerge_settings import PostMergeThresholds
    from lanegraph.inference.predict import FramePredictions

    graphs, moves = _lane_beside_the_view()
    merged = FramePredictions(graphs, moves, 1, view_region(NARROW)).merged(PostMergeThresholds(), "s/1")
    np.testing.assert_allclose(merged.control_points[0, 0], [8.0, 20.0], atol=1e-9)
    assert merged.sample_id == "s/1"
    unknown_view = FramePredictions(graphs, moves, 1).merged(PostMergeThresholds(), "s/1")  # the target area
    np.testing.assert_allclose(unknown_view.control_points[0, 0], [8.0, 5.0], atol=1e-9)


def test_predicted_frames_carry_the_reference_camera_view(tiny_checkpoint, tiny_dataset):
    from lanegraph.data.batch import collate_samples
    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
    from lanegraph.data.sequence_format import DiskSequence, read_dataset_index
    from lanegraph.inference.predict import predict_frames
    from lanegraph.models.checkpoint import load_model

    seq = DiskSequence(tiny_dataset / read_dataset_index(tiny_dataset).splits["val"][0])
    model, _, _ = load_model(tiny_checkpoint)
    model.eval()
    frames = predict_frames(model, collate_samples([LaneGraphDataset([seq], FrameSampling(1, 1, spacing_s=1.0))[3]]))
    np.testing.assert_allclose(frames.view.polygon(), view_region(seq.camera).polygon(), atol=1e-4)


def _arc(theta0: float, theta1: float, n: int = 200) -> np.ndarray:
    """Points (n, 2) of a circle of radius 40 m through (1.75, 5) heading +z, turning right, at angles θ0..θ1."""
    theta = np.linspace(theta0, theta1, n)
    return np.array([41.75, 5.0]) + 40.0 * np.stack([-np.cos(theta), np.sin(theta)], axis=1)


def test_a_merged_lane_is_refitted_to_both_lanes_points():
    # Two overlapping pieces of one curved road (each fitted within 1 cm): the merged lane follows both.
    # Keeping j's middle control point with i's start ([i₀, j₁, j₂], the old rule) strays 85 cm from them.
    piece_i, piece_j = fit_bezier(_arc(0.0, 0.45), 3, True), fit_bezier(_arc(0.2, 0.75), 3, True)
    merged = postmerge([LaneGraph(piece_i[None], np.array([0.9])), LaneGraph(piece_j[None], np.array([0.8]))],
                       [np.eye(4), np.eye(4)], ref_index=0).control_points[0]
    np.testing.assert_allclose(merged[0], piece_i[0])  # the reference's start, and the other piece's end
    np.testing.assert_allclose(merged[-1], piece_j[-1])
    assert _distance_to_curve(evaluate_bezier(piece_i, 100), merged).max() < 0.03
    assert _distance_to_curve(evaluate_bezier(piece_j, 100), merged).max() < 0.03
    # Backwards (the other frame saw the start of the bend): the same curve, ends swapped in role.
    merged = postmerge([LaneGraph(piece_i[None], np.array([0.9])), LaneGraph(piece_j[None], np.array([0.8]))],
                       [np.eye(4), np.eye(4)], ref_index=1).control_points[0]
    np.testing.assert_allclose(merged[[0, -1]], [piece_i[0], piece_j[-1]])
    assert _distance_to_curve(_arc(0.0, 0.75), merged).max() < 0.03


def test_a_lane_that_adds_nothing_leaves_the_reference_lane_as_it_is():
    ref = LaneGraph(np.array([[[1.75, 3.0], [2.0, 20.0], [1.75, 40.0]]]), np.array([0.9]))
    inside = LaneGraph(np.array([[[1.75, 10.0], [1.75, 20.0], [1.75, 30.0]]]), np.array([0.9]))  # within i's span
    merged = postmerge([ref, inside], [np.eye(4), np.eye(4)], ref_index=0)
    np.testing.assert_allclose(merged.control_points, ref.control_points)


def _graph_with_successor(extension_end_z: float) -> tuple[LaneGraph, LaneGraph]:
    """Reference: h (from the left) → i (x = 1.75, z 3..20) → k (z 20..40); another frame's j along i,
    from z = 4 to ``extension_end_z``."""
    h = [[-8.0, 3.0], [-3.0, 3.0], [1.75, 3.0]]
    i = [[1.75, 3.0], [1.75, 11.5], [1.75, 20.0]]
    k = [[1.75, 20.0], [1.75, 30.0], [1.75, 40.0]]
    edges = np.array([[0, 1], [1, 2], [1, 1], [0, 2]])  # h→i, i→k, the self-pair i→i, and a loose h→k
    ref = LaneGraph(np.array([h, i, k]), np.array([0.9, 0.9, 0.9]), edges, np.array([0.7, 0.8, 0.3, 0.2]))
    other = LaneGraph(np.array([[[1.75, 4.0], [1.75, (4.0 + extension_end_z) / 2], [1.75, extension_end_z]]]),
                      np.array([0.9]))
    return ref, other


def test_an_edge_is_dropped_when_the_merge_pulls_its_ends_apart():
    # j carries i 7 m past the start of its successor k (k overlaps j too little to merge): i's end no
    # longer touches k's start, so the edge i → k is dropped; the others keep their probabilities.
    ref, other = _graph_with_successor(27.0)
    merged = postmerge([ref, other], [np.eye(4), np.eye(4)], ref_index=0)
    np.testing.assert_allclose(merged.control_points[1, -1], [1.75, 27.0])
    np.testing.assert_allclose(merged.control_points[[0, 2]], ref.control_points[[0, 2]])
    assert merged.edges.tolist() == [[0, 1], [1, 1], [0, 2]]
    np.testing.assert_allclose(merged.edge_scores, [0.7, 0.3, 0.2])


def test_an_edge_survives_an_end_moved_within_the_merge_distance():
    ref, other = _graph_with_successor(21.0)  # i's end moves 1 m, less than the merge distance (1.5 m)
    merged = postmerge([ref, other], [np.eye(4), np.eye(4)], ref_index=0)
    np.testing.assert_allclose(merged.control_points[1, -1], [1.75, 21.0])
    assert merged.edges.tolist() == ref.edges.tolist()
    np.testing.assert_allclose(merged.edge_scores, ref.edge_scores)


def test_bad_arguments():
    with pytest.raises(ValueError):
        postmerge([LaneGraph.empty()], [], 0)
