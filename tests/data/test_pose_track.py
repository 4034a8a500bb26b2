import numpy as np
import pytest

from lanegraph.data.pose_track import PoseTrack
from lanegraph.errors import InputError
from lanegraph.geometry.rigid_transform import make_rigid, rotation_from_rpy


def _pose(yaw, x):
    return make_rigid(rotation_from_rpy(0.0, 0.0, yaw), np.array([x, 2 * x, 0.5]))


def test_halfway_between_two_poses():
    track = PoseTrack(np.array([0.0, 1.0]), np.stack([_pose(0.0, 0.0), _pose(0.8, 10.0)]))
    mid = track.at(0.5)
    np.testing.assert_allclose(mid, _pose(0.4, 5.0), atol=1e-12)  # slerp of a yaw is half the yaw
    np.testing.assert_allclose(track.at(np.array([0.0, 1.0])), track.world_from_ego, atol=1e-12)
    assert track.at(np.array([0.25, 0.75])).shape == (2, 4, 4)


def test_outside_the_track_within_tolerance_or_an_error():
    track = PoseTrack(np.array([0.0, 1.0]), np.stack([_pose(0.0, 0.0), _pose(0.2, 1.0)]))
    np.testing.assert_allclose(track.at(1.04, tolerance_s=0.05), track.world_from_ego[1])
    with pytest.raises(InputError, match=r"no pose near t = 1.200"):
        track.at(1.2, tolerance_s=0.05)


def test_one_pose_and_bad_tracks():
    one = PoseTrack(np.array([3.0]), _pose(0.1, 1.0)[None])
    np.testing.assert_allclose(one.at(3.0), _pose(0.1, 1.0))
    with pytest.raises(InputError, match="must increase"):
        PoseTrack(np.array([0.0, 0.0]), np.stack([_pose(0, 0)] * 2))
    bad = _pose(0, 0)
    bad[0, 0] = 2.0
    with pytest.raises(InputError, match="pose 1"):
        PoseTrack(np.array([0.0, 1.0]), np.stack([_pose(0, 0), bad]))
    with pytest.raises(InputError, match="expected N timestamps"):
        PoseTrack(np.array([0.0, 1.0]), _pose(0, 0)[None])
