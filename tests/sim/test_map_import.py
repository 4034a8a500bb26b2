from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from lanegraph.data.sequence_format import DiskSequence
from lanegraph.errors import InputError
from lanegraph.geometry.bezier import resample_polyline
from lanegraph.geometry.rigid_transform import transform_points
from lanegraph.sim.dataset_writer import generate_dataset
from lanegraph.sim.map_import import (
    given_world,
    left_of_travel,
    read_lanelet2_lanes,
    read_map,
)
from lanegraph.sim.world import SynthConfig

SHARED = Path(__file__).resolve().parents[3] / "shared" / "data"
LANELET2 = SHARED / "lanelet2" / "mapping_example.osm"
AV2_LOG = SHARED / "av2" / "7fab2350-7eaf-3b7e-a39d-6937a4c1bede"
AV2_MAP = AV2_LOG / "map" / "log_map_archive_7fab2350-7eaf-3b7e-a39d-6937a4c1bede____PIT_city_47896.json"


def test_lanelet2_lanes_are_oriented_and_connected():
    lanes = read_lanelet2_lanes(LANELET2)
    assert len(lanes) >= 345  # 337 road + 8 highway lanelets, two-way ones twice
    links = [(a, b) for a, lane in enumerate(lanes) for b in lane.successors]
    assert 280 < len(links) < 400  # the map has about 317 successor relations
    for a, b in links:
        assert np.linalg.norm(lanes[a].centerline[-1, :2] - lanes[b].centerline[0, :2]) < 0.3
    for lane in lanes:
        assert left_of_travel(lane.left, lane.right) > 0  # the left bound is on the left of travel
        l0, l1, r0, r1 = lane.left[0], lane.left[-1], lane.right[0], lane.right[-1]
        d = np.linalg.norm
        assert d(l0 - r0) + d(l1 - r1) <= d(l0 - r1) + d(l1 - r0)  # both bounds run the same way


def test_av2_map_lanes_agree_with_the_label_reader():
    pytest.importorskip("pyarrow")
    from lanegraph.data.av2_log import read_av2_map

    lanes = read_map(AV2_MAP)
    ref = read_av2_map(AV2_MAP)
    assert len(lanes) == len(ref.ids) == 163
    assert [l.successors for l in lanes] == ref.successors
    np.testing.assert_allclose(lanes[0].centerline[[0, -1]], ref.centerlines[0][[0, -1]], atol=1e-9)
    assert sum(l.left_paint is not None for l in lanes) > 20


def test_bad_map_files_get_one_clear_error(tmp_path):
    bad = tmp_path / "x.osm"
    bad.write_text('<?xml version="1.0"?><!DOCTYPE osm [<!ENTITY a "aaaa">]><osm>&a;</osm>')
    with pytest.raises(InputError, match="DTDs and entities"):
        read_map(bad)
    bad.write_text("<osm><way id='1'><nd ref='5'/></way></osm>")
    with pytest.raises(InputError, match="way 1: node 5 is not in the file"):
        read_map(bad)
    bad.write_text("<gpx/>")
    with pytest.raises(InputError, match="not an OSM file"):
        read_map(bad)
    with pytest.raises(InputError, match="unknown map format"):
        read_map(tmp_path / "map.txt")


def test_map_files_are_read_strictly(tmp_path):
    bad = tmp_path / "x.osm"
    bad.write_bytes(b"<osm><node id='1' lat='48.1' lon='11.5'><tag k='name' v='M\xfcnchen'/></node></osm>")  # Latin-1
    with pytest.raises(InputError, match=r"x\.osm: not UTF-8 text \(byte 0xfc at offset 58, line 1\)$"):
        read_map(bad)  # read with errors="replace" before: a mangled file passed as if whole
    bad.write_text("<?xml version='1.0'?><!-- " + "x" * 5000 + ' --><!DOCTYPE osm [<!ENTITY a "aaaa">]><osm>&a;</osm>')
    with pytest.raises(InputError, match="DTDs and entities"):  # a DTD after a long comment is still one
        read_map(bad)
    for lat in ("1e999", "91", "nan"):
        bad.write_text(f"<osm><node id='7' lat='{lat}' lon='11.5'/></osm>")
        with pytest.raises(InputError, match=r"x\.osm: node 7: coordinates .* are no place on Earth$"):
            read_map(bad)
    bad.write_text("<osm>" + "<a>" * 100_000 + "</a>" * 100_000 + "</osm>")
    with pytest.raises(InputError, match=r"x\.osm: "):
        read_map(bad)
    (tmp_path / "m.json").write_text('{"lane_segments": []}')
    with pytest.raises(InputError, match=r"m\.json: no lane_segments \(not an Argoverse 2 map\)$"):
        read_map(tmp_path / "m.json")


def _labels_lie_on_the_network(root, world):
    tree = cKDTree(np.concatenate([resample_polyline(l.centerline, 0.05) for l in world.network.lanes]))
    from lanegraph.geometry.cam_ground import ego_from_cam_ground

    n_lanes = 0
    for seq_dir in sorted(p for p in Path(root).iterdir() if p.is_dir()):
        seq = DiskSequence(seq_dir)
        for pos in seq.labelled_positions():
            g = seq.label(pos)
            pose = seq.frames[pos].world_from_ego @ ego_from_cam_ground(seq.camera.ego_from_cam)
            for pts in g.sample_points(30):
                w = transform_points(pose, np.stack([pts[:, 0], np.zeros(len(pts)), pts[:, 1]], axis=1))
                assert tree.query(w[:, :2])[0].max() < 0.35
            n_lanes += len(g)
        assert seq.image(0).shape == (seq.camera.height, seq.camera.width, 3)
    return n_lanes


def test_synth_on_the_lanelet2_map_writes_sequences_labelled_from_it(tmp_path):
    world = given_world(LANELET2)
    generate_dataset(tmp_path, 2, seed=3, config=SynthConfig(width=320, height=180, duration_s=4.0), progress=False,
                     world=world)
    assert _labels_lie_on_the_network(tmp_path, world) > 6


def test_synth_on_the_av2_map_follows_the_recorded_drive_with_the_real_camera(tmp_path):
    pytest.importorskip("pyarrow")
    world = given_world(AV2_MAP)
    assert world.recorded is not None and world.camera.width == 1550
    generate_dataset(tmp_path, 1, seed=0, config=SynthConfig(width=320, height=180, duration_s=5.0), val_fraction=0.0,
                     progress=False, world=world)
    seq = DiskSequence(next(p for p in tmp_path.iterdir() if p.is_dir()))
    assert (seq.camera.width, seq.camera.height) == (136, 180)  # the portrait camera, aspect kept
    t, poses = world.recorded
    xy0 = poses[0][:2, 3] - world.offset
    np.testing.assert_allclose(seq.frames[0].world_from_ego[:2, 3], xy0, atol=1e-6)  # starts where the log starts
    assert _labels_lie_on_the_network(tmp_path, world) > 10
