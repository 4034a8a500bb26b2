"""The one place that opens user files: hostile input gives one InputError line, never a hang or a traceback."""

import os
import re
import socket
import struct
import threading
import zlib

import cv2
import numpy as np
import pytest

from lanegraph.errors import InputError
from lanegraph.input_files import (
    MAX_JSON_DEPTH,
    check_regular_file,
    image_size,
    json_depth_exceeds,
    parse_json,
    read_image_bgr,
    read_json_file,
    read_jsonl_file,
    read_text_file,
)


def _one_line(call, *args, **kwargs) -> str:
    """The message of the InputError ``call`` raises, checked to be one line."""
    with pytest.raises(InputError) as info:
        call(*args, **kwargs)
    message = str(info.value)
    assert "\n" not in message, message
    return message


def _refused_without_blocking(call, path) -> str:
    """``call(path)``'s InputError message; fails (instead of hanging) if the call blocks, e.g. opening a FIFO."""
    result: dict = {}

    def run():
        try:
            call(path)
        except Exception as e:  # noqa: BLE001 - handed to the test thread
            result["error"] = e

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(10)
    if worker.is_alive():  # blocked in open(): release it by opening the other end, then fail
        os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
        worker.join(5)
        pytest.fail(f"{call.__name__} blocked on {path}")
    error = result.get("error")
    assert isinstance(error, InputError), repr(error)
    assert "\n" not in str(error)
    return str(error)


def _readers():
    from lanegraph.config import load_config
    from lanegraph.data.video_input import read_poses
    from lanegraph.graph.files import read_lane_graphs

    return [read_json_file, read_jsonl_file, read_text_file, image_size, read_image_bgr, load_config, read_poses,
            read_lane_graphs]


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this system")
@pytest.mark.parametrize("reader", _readers(), ids=lambda r: r.__name__)
def test_a_fifo_is_refused_before_it_is_opened(tmp_path, reader):
    path = tmp_path / "input.jsonl"
    os.mkfifo(path)
    message = _refused_without_blocking(reader, path)
    assert message.startswith(f"{path}: a named pipe (FIFO), not a"), message


@pytest.mark.parametrize("reader", _readers(), ids=lambda r: r.__name__)
def test_a_folder_is_named_as_a_folder(tmp_path, reader):
    (tmp_path / "d.json").mkdir()
    assert re.fullmatch(rf"{re.escape(str(tmp_path / 'd.json'))}: a folder, not an? [a-z -]+",
                        _one_line(reader, tmp_path / "d.json"))


@pytest.mark.skipif(not os.path.exists("/dev/null"), reason="no /dev/null")
def test_devices_and_sockets_are_refused():
    assert _one_line(read_json_file, "/dev/null") == "/dev/null: a character device, not a file"
    assert _one_line(read_text_file, "/dev/zero") == "/dev/zero: a character device, not a file"  # would never end


@pytest.mark.skipif(not hasattr(socket, "AF_UNIX"), reason="no Unix sockets")
def test_a_socket_is_refused(tmp_path):
    path = tmp_path / "s"
    with socket.socket(socket.AF_UNIX) as s:
        s.bind(str(path))
        assert _one_line(read_json_file, path) == f"{path}: a socket, not a file"


def test_symlink_loops_broken_links_and_missing_files(tmp_path):
    os.symlink(tmp_path / "b", tmp_path / "a")
    os.symlink(tmp_path / "a", tmp_path / "b")
    assert _one_line(read_json_file, tmp_path / "a") == f"{tmp_path / 'a'}: a symbolic link loop (too many levels of links), not a file"
    os.symlink(tmp_path / "nothing", tmp_path / "dangling")
    assert _one_line(read_json_file, tmp_path / "dangling") == f"{tmp_path / 'dangling'}: file not found (a symbolic link to nothing)"
    assert _one_line(read_json_file, tmp_path / "missing.json", "camera file") == f"{tmp_path / 'missing.json'}: camera file not found"
    (tmp_path / "f").write_text("{}")
    assert "a part of the path is not a folder" in _one_line(read_json_file, tmp_path / "f" / "x.json")
    os.symlink(tmp_path / "f", tmp_path / "link")  # a link to a regular file is read as the file
    assert read_json_file(tmp_path / "link") == {}
    assert check_regular_file(tmp_path / "f").st_size == 2


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root reads any file")
def test_permission_denied(tmp_path):
    path = tmp_path / "secret.json"
    path.write_text("{}")
    path.chmod(0)
    assert _one_line(read_json_file, path) == f"{path}: permission denied (cannot read the file)"


def test_text_is_strict_utf8_without_nul_and_within_its_limit(tmp_path):
    path = tmp_path / "t.json"
    path.write_bytes(b'{"a": 1,\n "b": "caf\xe9"}')  # Latin-1, not UTF-8
    assert _one_line(read_json_file, path) == f"{path}: not UTF-8 text (byte 0xe9 at offset 19, line 2)"
    path.write_bytes(b'{"a": 1}\n\x00\x00')
    assert _one_line(read_json_file, path) == f"{path}: binary data, not text (a NUL byte at offset 9, line 2)"
    path.write_bytes("\ufeff{\"a\": \"é\"}".encode())  # a BOM is dropped, UTF-8 is read
    assert read_json_file(path) == {"a": "é"}
    path.write_bytes(b"x" * 11)
    assert read_text_file(path, limit=11) == "x" * 11
    assert _one_line(read_text_file, path, "config file", limit=10) == f"{path}: 11 bytes, more than the 10 bytes a config file may have"


@pytest.mark.parametrize(
    "text, message",
    [
        ('{"a": 1, "b": {"c": 2, "c": 3}}', "duplicate key 'c'"),
        ('{"K": [[1e999, 0], [0, 1]]}', r"K\[0\]\[0\]: 1e999 is beyond the range of a number \(it overflows to infinity\)"),
        ('{"x": {"y": -1E+400}}', r"x\.y: -1E\+400 is beyond the range of a number \(it overflows to infinity\)"),
        ('{"n": ' + "9" * 400 + "}", r"n: 9{20}… is beyond the range of a number"),
        ('{"lanes": [{"score": NaN}]}', r"lanes\[0\]\.score: NaN is not a number JSON allows"),
        ('[-Infinity]', r"\[0\]: -Infinity is not a number JSON allows"),
        ("[" * (MAX_JSON_DEPTH + 1) + "]" * (MAX_JSON_DEPTH + 1), f"JSON nested deeper than {MAX_JSON_DEPTH} levels"),
        ("[" * 100_000 + "]" * 100_000, f"JSON nested deeper than {MAX_JSON_DEPTH} levels"),  # past Python's recursion limit
        ('{"a": [1, 2,, 3]}', "malformed JSON at line 1, column 13: Expecting value"),
        ('{\n  "a": 1\n  "b": 2\n}', "malformed JSON at line 3, column 3: Expecting ',' delimiter"),
        ("", "malformed JSON at line 1, column 1: Expecting value"),
    ],
)
def test_json_that_the_json_module_lets_through_is_refused_naming_the_field(text, message):
    assert re.fullmatch(f"f\\.json: {message}", _one_line(parse_json, text, "f.json")), message


def test_json_within_the_limits_is_read():
    assert parse_json('{"a": 1e308, "b": -1.7e308, "c": 12345678901234567890, "s": "1e999 NaN"}', "f") == {
        "a": 1e308, "b": -1.7e308, "c": 12345678901234567890, "s": "1e999 NaN"}
    deepest = "[" * MAX_JSON_DEPTH + "]" * MAX_JSON_DEPTH
    assert parse_json(deepest, "f") is not None
    # Brackets inside strings are no nesting, escaped quotes included.
    assert parse_json('{"a": "' + "[" * 200 + '", "b": "\\"' + "{" * 200 + '"}', "f")["a"] == "[" * 200


def test_depth_counts_objects_and_arrays_alike():
    assert not json_depth_exceeds(b'{"a": [{"b": [1]}]}', 4)
    assert json_depth_exceeds(b'{"a": [{"b": [1]}]}', 3)
    assert not json_depth_exceeds(b'[[1], [[2]], [[[3]]]]', 4) and json_depth_exceeds(b'[[1], [[2]], [[[3]]]]', 3)


def test_json_lines_split_on_newlines_only(tmp_path):
    path = tmp_path / "g.jsonl"
    # U+2028, U+2029 and U+0085 inside strings: str.splitlines() would cut these lines in two.
    path.write_bytes('{"id": "a\u2028b"}\r\n\n  \n{"id": "c\x85d\u2029e"}\n{"id": 3}'.encode())
    assert read_jsonl_file(path) == [(1, {"id": "a\u2028b"}), (4, {"id": "c\x85d\u2029e"}), (5, {"id": 3})]
    path.write_text('{"a": 1}\n{"a": 2, "a": 3}\n')
    assert _one_line(read_jsonl_file, path) == f"{path}:2: duplicate key 'a'"
    path.write_text('{"a": 1}\n{"a": [1,]}\n')
    assert _one_line(read_jsonl_file, path) == f"{path}:2: malformed JSON at column 10: Expecting value"
    path.write_text('{"a": 1}\n\u2028\n')  # not JSON whitespace: not a blank line either
    assert _one_line(read_jsonl_file, path).startswith(f"{path}:2: malformed JSON at column 1")


def _png_claiming(width: int, height: int) -> bytes:
    """A small PNG whose header claims ``width``×``height`` pixels (a decompression bomb's shape)."""
    _, buf = cv2.imencode(".png", np.zeros((4, 4, 3), np.uint8))
    data = bytearray(buf.tobytes())
    data[16:24] = struct.pack(">II", width, height)
    data[29:33] = struct.pack(">I", zlib.crc32(bytes(data[12:29])) & 0xFFFFFFFF)
    return bytes(data)


@pytest.mark.parametrize("reader", [image_size, read_image_bgr], ids=lambda r: r.__name__)
def test_images_are_measured_before_they_are_decoded(tmp_path, reader):
    path = tmp_path / "i.png"
    path.write_bytes(_png_claiming(12_000, 10_000))  # 120 MP: above our limit, below twice Pillow's
    assert _one_line(reader, path) == f"{path}: image is 12000x10000 (120 megapixels), more than the 100 megapixels accepted"
    path.write_bytes(_png_claiming(50_000, 50_000))  # 2.5 GP: Pillow itself refuses before we measure, unless its limit was lifted
    assert re.fullmatch(rf"{re.escape(str(path))}: image (is 50000x50000|of 2500000000 pixels) \(2500 megapixels\), "
                        "more than the 100 megapixels accepted", _one_line(reader, path))
    path.write_bytes(b"GIF89a but nothing else")
    assert _one_line(reader, path) == f"{path}: not a readable image (corrupt or unsupported format)"
    path.write_text('{"not": "an image"}')
    assert _one_line(reader, path) == f"{path}: not a readable image (corrupt or unsupported format)"
    assert _one_line(reader, tmp_path / "none.jpg") == f"{tmp_path / 'none.jpg'}: image file not found"
    image = np.random.default_rng(0).integers(0, 255, (30, 40, 3), dtype=np.uint8)
    cv2.imwrite(str(path), image)
    if reader is image_size:
        assert reader(path) == (40, 30)
    else:
        assert np.array_equal(reader(path), image)  # BGR, as cv2.imread gives


def test_the_pixel_limit_holds_when_pillows_own_is_lifted(tmp_path, monkeypatch):
    from PIL import Image

    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 400000 * 400000)  # what importing the nuScenes devkit does
    path = tmp_path / "i.png"
    path.write_bytes(_png_claiming(50_000, 50_000))
    assert _one_line(read_image_bgr, path) == f"{path}: image is 50000x50000 (2500 megapixels), more than the 100 megapixels accepted"
