import json
import re

import cv2
import numpy as np
import pytest

from lanegraph.data.sequence_format import DiskSequence, open_split, read_dataset_index
from lanegraph.errors import InputError
from lanegraph.sim.dataset_writer import generate_dataset
from lanegraph.sim.world import SynthConfig


@pytest.fixture()
def seq_dir(tmp_path):
    generate_dataset(tmp_path, 1, seed=2, config=SynthConfig(width=160, height=96, duration_s=1.0), val_fraction=0.0,
                     progress=False)
    return tmp_path / "synth000002"


def _rewrite_frames(seq_dir, change):
    lines = [json.loads(l) for l in (seq_dir / "frames.jsonl").read_text().splitlines()]
    change(lines)
    (seq_dir / "frames.jsonl").write_text("\n".join(json.dumps(l) for l in lines) + "\n")


def test_round_trip(seq_dir):
    seq = DiskSequence(seq_dir)
    assert len(seq.frames) == 13 and seq.labelled_positions() == [0, 6, 12]
    assert seq.image(3).shape == (96, 160, 3)


def test_a_written_synthetic_drive_carries_its_true_map(seq_dir):
    from lanegraph.sim.world import SyntheticSequence

    want = SyntheticSequence(2, SynthConfig(width=160, height=96, duration_s=1.0)).true_map()
    got = DiskSequence(seq_dir).true_map()
    assert len(got) == len(want) > 0
    for a, b in zip(got, want):
        assert a.id == b.id and a.successors == b.successors
        np.testing.assert_allclose(a.points, b.points, atol=1e-3)  # written to the millimetre
    (seq_dir / "map.geojson").unlink()
    assert DiskSequence(seq_dir).true_map() is None  # a folder without one: no map, no error


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda l: l[3].update(timestamp_s=l[1]["timestamp_s"]), r"frames.jsonl:4: timestamp_s: .* not after"),
        (lambda l: l[2].update(world_from_ego=(np.eye(4) * 2).tolist()), r"frames.jsonl:3: world_from_ego: not a rigid"),
        (lambda l: l[0].pop("image"), r"frames.jsonl:1: missing field 'image'"),
        (lambda l: l[0].update(index="zero"), r"frames.jsonl:1: index: expected int"),
        (lambda l: l[0].update(image="../../etc/passwd"), r"image: must be a path inside"),
    ],
)
def test_bad_frames_are_refused_naming_line_and_field(seq_dir, change, message):
    _rewrite_frames(seq_dir, change)
    with pytest.raises(InputError, match=message):
        DiskSequence(seq_dir)


def test_bad_camera_and_missing_files(seq_dir, tmp_path):
    cam = json.loads((seq_dir / "camera.json").read_text())
    cam["K"][0][0] = 0
    (seq_dir / "camera.json").write_text(json.dumps(cam))
    with pytest.raises(InputError, match="camera.json: K: focal lengths"):
        DiskSequence(seq_dir)
    with pytest.raises(InputError, match="sequence folder not found"):
        DiskSequence(tmp_path / "nope")
    (seq_dir / "camera.json").unlink()
    with pytest.raises(InputError, match="camera.json: file not found"):
        DiskSequence(seq_dir)


def test_wrong_size_and_corrupt_images(seq_dir):
    seq = DiskSequence(seq_dir)
    cv2.imwrite(str(seq_dir / "images/000001.jpg"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(InputError, match="000001.jpg: image is 10x10 but camera.json says 160x96"):
        seq.image(1)
    (seq_dir / "images/000002.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(InputError, match="000002.jpg: not a readable image"):
        seq.image(2)
    (seq_dir / "images/000003.jpg").unlink()
    with pytest.raises(InputError, match="000003.jpg: image file not found"):
        seq.image(3)


def test_dataset_index_errors(seq_dir):
    root = seq_dir.parent
    assert read_dataset_index(root).splits["train"] == ["synth000002"]
    with pytest.raises(InputError, match="no split 'test'"):
        open_split(root, "test")
    (root / "dataset.json").write_text('{"format": "something/2"}')
    with pytest.raises(InputError, match="format: expected 'lanegraph-sequences/1'"):
        read_dataset_index(root)


def test_label_with_a_foreign_sample_id_is_refused(seq_dir):
    lines = (seq_dir / "labels.jsonl").read_text().splitlines()
    d = json.loads(lines[0])
    d["sample_id"] = "other/000000"
    lines[0] = json.dumps(d)
    (seq_dir / "labels.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match="labels.jsonl:1: sample_id"):
        DiskSequence(seq_dir)


def _edit_json(path, change):
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def test_a_split_listing_a_sequence_twice_or_a_path_is_refused(seq_dir):
    root = seq_dir.parent
    _edit_json(root / "dataset.json", lambda d: d["splits"].update(train=["synth000002", "synth000002"]))
    with pytest.raises(InputError, match=r"dataset\.json: splits\.train: sequence 'synth000002' is listed twice$"):
        read_dataset_index(root)
    for name in ("../synth000002", "/etc", ".synth000002.partial", ""):
        _edit_json(root / "dataset.json", lambda d, name=name: d["splits"].update(train=["synth000002"], val=[name]))
        with pytest.raises(InputError, match=rf"dataset\.json: splits\.val: {re.escape(repr(name))} is not a sequence folder name$"):
            read_dataset_index(root)


def test_a_camera_that_is_no_camera_is_refused(seq_dir):
    cam_path = seq_dir / "camera.json"
    good = cam_path.read_text()
    _edit_json(cam_path, lambda c: c["K"][0].__setitem__(0, 1e308))  # finite, positive, invertible: and absurd
    with pytest.raises(InputError, match=r"camera\.json: K\[0\]\[0\]: 1e\+308 px is not a camera's \(\|entries\| <= 1e\+06 px\)$"):
        DiskSequence(seq_dir)
    cam_path.write_text(good)
    _edit_json(cam_path, lambda c: c["K"][1].__setitem__(2, -2e6))
    with pytest.raises(InputError, match=r"camera\.json: K\[1\]\[2\]: -2e\+06 px"):
        DiskSequence(seq_dir)
    cam_path.write_text(good)
    _edit_json(cam_path, lambda c: c.update(width=20_000, height=10_000))
    with pytest.raises(InputError, match=r"camera\.json: width x height: 20000x10000 is more than the 100 megapixels"):
        DiskSequence(seq_dir)
    cam_path.write_text(good.replace('"K"', '"K": [], "K"', 1))
    with pytest.raises(InputError, match=r"camera\.json: duplicate key 'K'$"):
        DiskSequence(seq_dir)


def test_a_frame_labelled_twice_is_refused(seq_dir):
    lines = (seq_dir / "labels.jsonl").read_text().splitlines()
    (seq_dir / "labels.jsonl").write_text("\n".join(lines + lines[:1]) + "\n")
    with pytest.raises(InputError, match=rf"labels\.jsonl:{len(lines) + 1}: sample_id: 'synth000002/0+' is labelled twice \(also line 1\)$"):
        DiskSequence(seq_dir)


def test_images_too_large_to_decode_are_refused_from_their_header(seq_dir):
    import struct
    import zlib

    _, buf = cv2.imencode(".png", np.zeros((4, 4, 3), np.uint8))
    bomb = bytearray(buf.tobytes())
    bomb[16:24] = struct.pack(">II", 30_000, 30_000)  # 900 megapixels claimed by a file of a few bytes
    bomb[29:33] = struct.pack(">I", zlib.crc32(bytes(bomb[12:29])) & 0xFFFFFFFF)
    (seq_dir / "images/000004.jpg").write_bytes(bytes(bomb))
    seq = DiskSequence(seq_dir)
    too_large = r"000004\.jpg: image (is 30000x30000|of 900000000 pixels) \(900 megapixels\), more than the 100 megapixels accepted$"
    with pytest.raises(InputError, match=too_large):
        seq.check_images()
    with pytest.raises(InputError, match=too_large):
        seq.image(4)
    (seq_dir / "images/000004.jpg").unlink()
    (seq_dir / "images/000004.jpg").mkdir()
    with pytest.raises(InputError, match=r"000004\.jpg: a folder, not an image file$"):
        seq.check_images()


def test_a_camera_with_lens_distortion_gives_undistorted_images_with_the_same_K(seq_dir):
    from lanegraph.geometry.camera import Undistorter

    raw = DiskSequence(seq_dir)
    assert raw.recorded_camera is raw.camera and not raw.camera.is_distorted
    dist = [-0.3, 0.1, 0.001, -0.002, 0.0]
    _edit_json(seq_dir / "camera.json", lambda c: c.update(distortion=dist))
    seq = DiskSequence(seq_dir)
    np.testing.assert_array_equal(seq.recorded_camera.distortion, dist)
    assert not seq.camera.is_distorted and np.array_equal(seq.camera.K, raw.camera.K)  # what the model is given
    image = seq.image(3)
    expected = Undistorter(seq.recorded_camera)(raw.image(3))
    assert np.array_equal(image, expected) and image.shape == raw.image(3).shape
    assert np.abs(image.astype(int) - raw.image(3)).mean() > 5  # the images did change
    seq.check_images()  # the size check is the recorded image's
    # Zero coefficients are a pinhole camera: the images come back untouched.
    _edit_json(seq_dir / "camera.json", lambda c: c.update(distortion=[0.0] * 8))
    assert np.array_equal(DiskSequence(seq_dir).image(3), raw.image(3))


@pytest.mark.parametrize("value, message", [
    ([-0.3, 0.1, 0.0], r"camera\.json: distortion: expected a list of 4, 5, 8, 12 or 14 numbers .*, got 3 values$"),
    ([-0.3, 0.1, 0.0, None], r"camera\.json: distortion\[3\]: expected a number, got None$"),
    ([-0.3, 1e300, 0.0, 0.0], r"camera\.json: distortion\[1\]: 1e\+300 is not a lens's \(\|coefficients\| <= 1e\+06\)$"),
])
def test_bad_distortion_in_camera_json_is_one_line_naming_file_and_field(seq_dir, value, message):
    _edit_json(seq_dir / "camera.json", lambda c: c.update(distortion=value))
    with pytest.raises(InputError, match=message) as info:
        DiskSequence(seq_dir)
    assert str(info.value).startswith(str(seq_dir / "camera.json")) and "\n" not in str(info.value)
