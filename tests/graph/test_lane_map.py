"""Fusing per-frame lane graphs into a drive's map: merging, direction votes, support, edges, bounded memory."""

import numpy as np

from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.graph.lane_map import FusionSettings, LaneMapFusion, fuse_drive, resample_polyline, union_of_frames
from lanegraph.graph.world_frame import with_pose

# A level camera looking along world +x, 1.5 m up: cam-ground x (right) = world −y, z (forward) = world +x.
EGO_FROM_CAM = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 1.5], [0, 0, 0, 1.0]])


def _pose(x: float) -> np.ndarray:
    m = np.eye(4)
    m[0, 3] = x
    return m


def _frame(x: float, lanes_xz: list, edges=(), scores=None) -> LaneGraph:
    """A posed graph of a camera at world (x, 0): lanes given as BEV (x, z) control points."""
    cp = np.array(lanes_xz, float).reshape(-1, 3, 2)
    g = LaneGraph(cp, scores if scores is not None else np.full(len(cp), 0.9),
                  np.array(list(edges), int).reshape(-1, 2), np.full(len(edges), 0.9), f"d/{x:g}")
    return with_pose(g, _pose(x), EGO_FROM_CAM, x)


def _straight(z0: float, z1: float, x: float = 0.0) -> list:
    return [[x, z0], [x, (z0 + z1) / 2], [x, z1]]


def test_a_lane_seen_from_moving_frames_becomes_one_long_lane():
    frames = [_frame(x, [_straight(2, 40)]) for x in range(0, 60, 5)]
    lanes = fuse_drive(frames)
    assert len(lanes) == 1
    lane = lanes[0]
    assert lane.support == len(frames)
    assert lane.points[0, 0] < 3 and lane.points[-1, 0] > 94.9  # from the first frame's 2 m to the last one's 40 m
    assert np.abs(lane.points[:, 1]).max() < 1e-6  # on the road's line
    assert np.all(np.diff(lane.points[:, 0]) > 0)  # in the direction of travel
    # the union keeps every frame's copy
    assert len(union_of_frames(frames)) == len(frames)


def test_noisy_sightings_average_out():
    rng = np.random.default_rng(0)
    frames = [_frame(0.0, [_straight(2, 40, x=float(rng.normal(0, 0.3)))]) for _ in range(30)]
    lane = fuse_drive(frames)[0]
    assert abs(float(np.median(lane.points[:, 1]))) < 0.15  # the mean of the sightings, not one of them


def test_direction_is_settled_by_the_vote_and_brief_lanes_go():
    along = _straight(5, 30)
    against = along[::-1]
    frames = [_frame(0.0, [along, _straight(5, 30, x=10.0)])] + [_frame(0.0, [along]) for _ in range(3)] + \
             [_frame(0.0, [against])]
    lanes = fuse_drive(frames)
    assert len(lanes) == 1  # the lane 10 m to the right was seen once: dropped (min_support 3)
    assert lanes[0].points[-1, 0] > lanes[0].points[0, 0]  # four frames against one: along +x


def test_a_lane_in_view_of_many_frames_but_found_by_few_is_a_flicker():
    """Support alone keeps a lane 3 frames found; the detection rate (found / in view) tells it from a lane."""
    view = np.array([[-20.0, 1.0], [20.0, 1.0], [20.0, 50.0], [-20.0, 50.0]])  # the frames' BEV view (x, z)
    frames = []
    for k, x in enumerate(range(0, 60, 4)):  # 15 frames; a 6 m lane across the road at world x = 50
        lanes = [_straight(2, 40)]
        if k in (3, 4, 5):  # found by 3 of the frames that had it in view (frames 3 .. 12)
            lanes.append([[-3.0, 50.0 - x], [0.0, 50.0 - x], [3.0, 50.0 - x]])
        frames.append(_frame(float(x), lanes))
    by_support = fuse_drive(frames, FusionSettings(min_detection_rate=0.0), view)
    by_rate = fuse_drive(frames, FusionSettings(min_detection_rate=0.5), view)
    assert len(by_support) == 2 and len(by_rate) == 1  # the road's lane stays: found by every frame
    assert np.abs(by_rate[0].points[:, 1]).max() < 1e-6
    assert len(fuse_drive(frames, FusionSettings(min_detection_rate=0.5))) == 2  # no view given: no rate


def test_edges_are_kept_where_the_lanes_meet():
    # A lane ending at 20 m ahead and a turn starting there, seen from three frames.
    turn = [[0, 20], [0, 30], [10, 32]]
    frames = [_frame(0.0, [_straight(2, 20), turn], edges=[(0, 1)]) for _ in range(3)]
    lanes = fuse_drive(frames)
    assert len(lanes) == 2
    by_start = sorted(lanes, key=lambda l: l.points[0, 0])
    assert by_start[0].successors == [by_start[1].id] and by_start[1].successors == []
    # one vote is not enough
    assert all(not l.successors for l in fuse_drive(frames[:1], FusionSettings(min_support=1)))


def test_a_long_drive_keeps_only_the_lanes_around_the_car():
    """1 km of road with a new short piece every 5 m: lanes behind the car retire to the sink as it goes."""
    retired = []
    fusion = LaneMapFusion(FusionSettings(retire_after=5, retire_m=60.0), sink=retired.append)
    most = 0
    for k, x in enumerate(range(0, 1000, 5)):
        # a lane along the road and, every 40 m, a side road seen for a few frames
        # side roads leaving to the left every 80 m of the world, seen while 2–45 m ahead
        sides = [z for z in (x0 - x for x0 in range(20, 1000, 80)) if 2 < z < 45]
        lanes = [_straight(2, 40)] + [[[-3, z], [-12, z + 2], [-25, z + 4]] for z in sides]
        fusion.add(_frame(float(x), lanes))
        most = max(most, len(fusion.active))
    fusion.finish()
    assert most <= 6 and len(retired) >= 1
    long_lane = max(retired, key=lambda l: l.length_m)
    assert long_lane.length_m > 900


def test_resampling_keeps_the_ends_and_spacing():
    p = resample_polyline(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [10.0, 5.0]]), 1.0)
    np.testing.assert_allclose(p[0], [0, 0])
    np.testing.assert_allclose(p[-1], [10, 5])
    assert np.allclose(np.linalg.norm(np.diff(p, axis=0), axis=1), 1.0)


def test_a_lane_fused_through_a_junction_is_split_where_a_branch_leaves():
    """Frames see the road as one lane or as pieces; the map's straight lane runs through the junction,
    and the turn the frames link to its approach leaves from a split at the junction."""
    turn = [[0, 20], [0, 28], [9, 30]]
    whole = [_frame(0.0, [_straight(2, 45)]) for _ in range(3)]
    pieces = [_frame(0.0, [_straight(2, 20), _straight(20, 45), turn], edges=[(0, 1), (0, 2)]) for _ in range(3)]
    lanes = fuse_drive(whole + pieces)
    assert len(lanes) == 3
    turn_lane = next(l for l in lanes if abs(l.points[-1, 1]) > 5)  # ends 9 m to the right (world −y)
    approach = next(l for l in lanes if turn_lane.id in l.successors)
    on = next(l for l in lanes if l is not approach and l is not turn_lane)
    assert approach.points[-1, 0] == approach.points[-1, 0] and abs(approach.points[-1, 0] - 20) < 1.5
    assert sorted(approach.successors) == sorted([turn_lane.id, on.id])
    assert on.points[-1, 0] > 44
