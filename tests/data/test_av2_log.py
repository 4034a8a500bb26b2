import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

pytest.importorskip("pyarrow", reason="the av2 extra (pyarrow) reads the logs' .feather tables")

from lanegraph.data.av2_log import AV2Log, lane_centerline, read_av2_map  # noqa: E402
from lanegraph.errors import InputError  # noqa: E402
from lanegraph.geometry.rigid_transform import transform_points  # noqa: E402

LOG = Path(__file__).resolve().parents[3] / "shared" / "data" / "av2" / "7fab2350-7eaf-3b7e-a39d-6937a4c1bede"


@pytest.fixture(scope="module")
def log():
    if not LOG.is_dir():
        pytest.fail(f"{LOG}: the shared Argoverse 2 log is missing (../shared must sit beside the repository)")
    return AV2Log(LOG)


def test_real_calibration_is_the_portrait_front_camera_looking_forward(log):
    cam = log.camera
    assert (cam.width, cam.height) == (1550, 2048)
    optical_axis = cam.ego_from_cam[:3, 2]
    assert np.degrees(np.arccos(optical_axis @ [1.0, 0.0, 0.0])) < 2.0  # OpenCV z = ego forward
    assert cam.ego_from_cam[:3, 1] @ [0.0, 0.0, -1.0] > 0.99  # image y = down
    assert 1.0 < cam.ego_from_cam[2, 3] < 2.0 and log.distortion[0] < 0  # 1.4 m up, barrel distortion
    assert log.poses.span_s[1] > 10.0


def test_labels_of_several_frames_lie_on_the_map_lanes(log):
    from lanegraph.geometry.bezier import resample_polyline

    # Map centerlines densified to 5 cm, so nearest-point distances are distances to the lines.
    trees = cKDTree(np.concatenate([resample_polyline(c[:, :2], 0.05) for c in log.map.centerlines]))
    counts = []
    for t in log.keyframe_times(0.5):  # every 2 s
        g = log.label(t, f"{log.name}/{t:.1f}")
        counts.append(len(g))
        pose = log.world_from_cam_ground(t)
        for pts in g.sample_points(30):
            world = transform_points(pose, np.stack([pts[:, 0], np.zeros(len(pts)), pts[:, 1]], axis=1))
            dist, _ = trees.query(world[:, :2])
            assert dist.max() < 0.35, (t, dist.max())  # a Bezier fit stays within 0.2 m of its piece (+ sampling)
        ends = g.control_points[:, 2]
        starts = g.control_points[:, 0]
        for i, j in g.edges:
            assert np.linalg.norm(ends[i] - starts[j]) < 0.5
    assert min(counts) >= 3 and sum(counts) > 40


def test_centerline_is_between_the_boundaries():
    left = np.array([[0.0, 1.75, 0.0], [10.0, 1.75, 0.0], [20.0, 1.75, 0.0]])
    right = np.array([[0.0, -1.75, 0.0], [20.0, -1.75, 0.0]])  # fewer points than the left one
    c = lane_centerline(left, right)
    np.testing.assert_allclose(c[:, 1], 0.0, atol=1e-12)
    assert c[0, 0] == 0.0 and c[-1, 0] == 20.0 and len(c) >= 20


def test_bad_logs_and_maps_get_one_clear_error(tmp_path):
    with pytest.raises(InputError, match="log folder not found"):
        AV2Log(tmp_path / "nope")
    broken = tmp_path / "log"
    shutil.copytree(LOG / "calibration", broken / "calibration")
    with pytest.raises(InputError, match="city_SE3_egovehicle.feather: file not found"):
        AV2Log(broken)
    shutil.copy(LOG / "city_SE3_egovehicle.feather", broken)
    with pytest.raises(InputError, match="log_map_archive"):
        AV2Log(broken)
    (broken / "map").mkdir()
    bad_map = broken / "map" / "log_map_archive_x.json"
    bad_map.write_text(json.dumps({"lane_segments": {"1": {"id": 1, "lane_type": "VEHICLE", "left_lane_boundary": [],
                                                          "right_lane_boundary": [], "successors": []}}}))
    with pytest.raises(InputError, match=r"lane_segments\[1\]: boundaries need at least 2"):
        read_av2_map(bad_map)
    bad_map.write_text("{")
    with pytest.raises(InputError, match="malformed JSON at line 1"):
        AV2Log(broken)
    (broken / "calibration" / "intrinsics.feather").write_bytes(b"garbage")
    with pytest.raises(InputError, match="not a readable feather table"):
        AV2Log(broken)
