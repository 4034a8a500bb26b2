"""A tiny nuScenes in the real on-disk format, read through the real devkit into known labels."""

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("nuscenes", reason="the nuscenes extra (nuscenes-devkit)")

from lanegraph.data.nuscenes import (  # noqa: E402
    NuScenesScene,
    NuScenesSource,
    check_nuscenes_root,
    prepare_nuscenes,
)
from lanegraph.data.sequence_format import open_split  # noqa: E402
from lanegraph.errors import InputError  # noqa: E402
from lanegraph.geometry.camera import EGO_FROM_OPENCV  # noqa: E402

VERSION = "v1.0-mini"


def _quat_wxyz(R):
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return [w, x, y, z]


def _write_tiny_nuscenes(root: Path, location="singapore-onenorth") -> None:
    """One scene of 3 keyframes 0.5 s apart (a sweep between each), driving +x at 10 m/s, and a map of 4 lanes:
    A (0→30 m) → connector C (30→40 m) → B (40→90 m) along y = 0, and D the other way along y = 3.5 m."""
    tables = {t: [] for t in ("category", "attribute", "visibility", "instance", "sample_annotation")}
    tables["sensor"] = [{"token": "s_cam", "channel": "CAM_FRONT", "modality": "camera"}]
    tables["calibrated_sensor"] = [{"token": "cs_cam", "sensor_token": "s_cam", "translation": [1.7, 0.0, 1.5],
                                    "rotation": _quat_wxyz(EGO_FROM_OPENCV[:3, :3]),
                                    "camera_intrinsic": [[1266.0, 0.0, 800.0], [0.0, 1266.0, 450.0], [0.0, 0.0, 1.0]]}]
    tables["log"] = [{"token": "log1", "logfile": "tiny", "vehicle": "n015", "date_captured": "2018-07-24",
                      "location": location}]
    tables["map"] = [{"token": "map1", "log_tokens": ["log1"], "category": "semantic_prior", "filename": "maps/map1.png"}]
    t0 = 1_532_402_927_000_000
    samples, sds, poses = [], [], []
    n_sd = 5  # key, sweep, key, sweep, key
    for k in range(n_sd):
        ts = t0 + k * 250_000
        key = k % 2 == 0
        poses.append({"token": f"ep{k}", "timestamp": ts, "translation": [10.0 * k * 0.25, 0.0, 0.0],
                      "rotation": [1.0, 0.0, 0.0, 0.0]})
        sds.append({"token": f"sd{k}", "sample_token": f"smp{(k + 1) // 2}", "ego_pose_token": f"ep{k}",
                    "calibrated_sensor_token": "cs_cam", "timestamp": ts, "fileformat": "jpg", "is_key_frame": key,
                    "height": 900, "width": 1600, "filename": f"{'samples' if key else 'sweeps'}/CAM_FRONT/f{k}.jpg",
                    "prev": f"sd{k - 1}" if k else "", "next": f"sd{k + 1}" if k < n_sd - 1 else ""})
    for j in range(3):
        samples.append({"token": f"smp{j}", "timestamp": t0 + j * 500_000, "scene_token": "sc1",
                        "prev": f"smp{j - 1}" if j else "", "next": f"smp{j + 1}" if j < 2 else ""})
    tables.update(sample=samples, sample_data=sds, ego_pose=poses)
    tables["scene"] = [{"token": "sc1", "log_token": "log1", "nbr_samples": 3, "first_sample_token": "smp0",
                        "last_sample_token": "smp2", "name": "scene-0001", "description": "tiny"}]
    (root / VERSION).mkdir(parents=True)
    for name, rows in tables.items():
        (root / VERSION / f"{name}.json").write_text(json.dumps(rows))
    (root / "maps" / "expansion").mkdir(parents=True)
    cv2.imwrite(str(root / "maps" / "map1.png"), np.zeros((10, 10), np.uint8))
    for k in range(n_sd):
        p = root / sds[k]["filename"]
        p.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(p), np.full((900, 1600, 3), 80, np.uint8))

    nodes, polygons, lanes, connectors, arcs, conn = [], [], [], [], {}, {}

    def add(token, start, end, outgoing, connector=False):
        (x0, y0), (x1, y1) = start, end
        yaw = math.atan2(y1 - y0, x1 - x0)
        nx, ny = -math.sin(yaw) * 1.7, math.cos(yaw) * 1.7
        corners = [(x0 + nx, y0 + ny), (x1 + nx, y1 + ny), (x1 - nx, y1 - ny), (x0 - nx, y0 - ny)]
        ids = []
        for c in corners:
            ids.append(f"n{len(nodes)}")
            nodes.append({"token": ids[-1], "x": c[0], "y": c[1]})
        polygons.append({"token": f"poly_{token}", "exterior_node_tokens": ids, "holes": []})
        rec = {"token": token, "polygon_token": f"poly_{token}"}
        if connector:
            connectors.append(rec)
        else:
            lanes.append({**rec, "lane_type": "CAR", "from_edge_line_token": "", "to_edge_line_token": "",
                          "left_lane_divider_segments": [], "right_lane_divider_segments": []})
        length = math.hypot(x1 - x0, y1 - y0)
        arcs[token] = [{"start_pose": [x0, y0, yaw], "end_pose": [x1, y1, yaw], "shape": "LSR", "radius": 1000.0,
                        "segment_length": [0.0, length, 0.0]}]
        conn[token] = {"incoming": [], "outgoing": outgoing}

    add("A", (0.0, 0.0), (30.0, 0.0), ["C"])
    add("C", (30.0, 0.0), (40.0, 0.0), ["B"], connector=True)
    add("B", (40.0, 0.0), (90.0, 0.0), [])
    add("D", (90.0, 3.5), (0.0, 3.5), [])
    empty = {k: [] for k in ("line", "drivable_area", "road_segment", "road_block", "ped_crossing", "walkway",
                             "stop_line", "carpark_area", "road_divider", "lane_divider", "traffic_light")}
    expansion = {"version": "1.3", "canvas_edge": [1000.0, 1000.0], "node": nodes, "polygon": polygons, "lane": lanes,
                 "lane_connector": connectors, "arcline_path_3": arcs, "connectivity": conn, **empty}
    (root / "maps" / "expansion" / f"{location}.json").write_text(json.dumps(expansion))


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("nuscenes")
    _write_tiny_nuscenes(root)
    return root


def test_the_devkit_reads_the_tiny_dataset_into_the_expected_labels(tiny_root):
    scene = NuScenesScene(NuScenesSource(tiny_root, VERSION), "scene-0001")
    assert len(scene.frames) == 5 and [f.keyframe for f in scene.frames] == [True, False, True, False, True]
    assert scene.left_hand and (scene.camera.width, scene.camera.height) == (1600, 900)
    np.testing.assert_allclose([f.timestamp_s for f in scene.frames], [0.0, 0.25, 0.5, 0.75, 1.0])
    g = scene.label(0)
    assert scene.label(1) is None and g.extras["left_hand_traffic"] is True
    # Cam-ground frame of keyframe 0: origin below the camera at world (1.7, 0); x = −y_world, z = x_world − 1.7.
    assert len(g) == 4
    starts, ends = g.control_points[:, 0], g.control_points[:, 2]
    by_start = {round(float(s[1])): i for i, s in enumerate(starts)}
    a, c, b = by_start[1], by_start[28], by_start[38]  # A clipped at z = 1, C from 28.3, B from 38.3
    d = next(i for i in range(4) if i not in (a, c, b))
    np.testing.assert_allclose(starts[[a, c, b], 0], 0.0, atol=1e-6)
    assert ends[b][1] == pytest.approx(50.0, abs=0.05)  # clipped at the far edge of the target area
    assert starts[d][0] == pytest.approx(-3.5, abs=1e-6) and starts[d][1] > ends[d][1]  # D: on the left, oncoming
    assert sorted(map(tuple, g.edges.tolist())) == sorted([(a, c), (c, b)])
    # Half a second later the ego has moved 5 m: the same lanes, 5 m nearer.
    g2 = scene.label(2)
    assert len(g2) == 4 and len(g2.edges) == 2
    assert min(float(s[1]) for s in g2.control_points[:, 0] if abs(s[0]) < 1e-6 and s[1] > 20) == pytest.approx(23.3, abs=0.01)


def test_prepare_writes_a_dataset_and_a_missing_table_is_named(tiny_root, tmp_path):
    split = tmp_path / "split.json"
    split.write_text(json.dumps({"train": [], "val": ["scene-0001", "scene-9999"]}))
    counts = prepare_nuscenes(tiny_root, tmp_path / "out", VERSION, split, progress=False)
    assert counts["val"] == {"sequences": 1, "frames": 5, "labelled": 3, "lanes": 12, "edges": 6}
    seq = open_split(tmp_path / "out", "val")[0]
    assert seq.image(0).shape == (900, 1600, 3)
    picture = cv2.imread(str(tmp_path / "out" / "check_labels.png"))
    assert picture is not None and picture.shape[1] > picture.shape[0]
    (tiny_root / VERSION / "ego_pose.json").rename(tiny_root / "ego_pose.bak")
    try:
        with pytest.raises(InputError, match=r"metadata table\(s\) missing, e.g. .*ego_pose.json"):
            check_nuscenes_root(tiny_root, VERSION)
    finally:
        (tiny_root / "ego_pose.bak").rename(tiny_root / VERSION / "ego_pose.json")
    with pytest.raises(InputError, match="nuScenes folder not found"):
        check_nuscenes_root(tmp_path / "nope", VERSION)


def test_prepare_interrupted_and_rerun_keeps_the_finished_scenes(tiny_root, tmp_path):
    split = tmp_path / "split.json"
    split.write_text(json.dumps({"train": [], "val": ["scene-0001"]}))
    out = tmp_path / "out"
    prepare_nuscenes(tiny_root, out, VERSION, split, progress=False)
    finished = {p: p.stat().st_mtime_ns for p in (out / "scene-0001").rglob("*") if p.is_file()}
    # What a kill leaves: the index not yet written and a half-written scene in its temporary folder.
    (out / "dataset.json").unlink()
    (out / ".scene-0002.partial" / "images").mkdir(parents=True)
    (out / ".scene-0002.partial" / "images" / "000000.jpg").write_bytes(b"half")
    counts = prepare_nuscenes(tiny_root, out, VERSION, split, progress=False)
    assert counts["val"]["sequences"] == 1 and (out / "dataset.json").exists()
    assert {p: p.stat().st_mtime_ns for p in (out / "scene-0001").rglob("*") if p.is_file()} == finished
    assert open_split(out, "val")[0].image(0).shape == (900, 1600, 3)
