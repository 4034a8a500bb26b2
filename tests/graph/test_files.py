import json
import os

import numpy as np
import pytest

from lanegraph.errors import InputError
from lanegraph.graph.files import read_lane_graphs, write_lane_graphs
from lanegraph.graph.lane_graph import LaneGraph


def _graphs(n=3):
    rng = np.random.default_rng(0)
    return [LaneGraph(rng.uniform(-25, 25, (k, 3, 2)), rng.uniform(0, 1, k), np.array([[0, k - 1]]) if k else None,
                      np.array([0.5]) if k else None, sample_id=f"seq/{i:06d}") for i, k in enumerate([2, 0, 4][:n])]


def test_jsonl_and_json_round_trip(tmp_path):
    graphs = _graphs()
    write_lane_graphs(tmp_path / "g.jsonl", graphs)
    back = read_lane_graphs(tmp_path / "g.jsonl")
    assert [g.sample_id for g in back] == [g.sample_id for g in graphs]
    for a, b in zip(graphs, back):
        np.testing.assert_array_equal(a.control_points, b.control_points)
        np.testing.assert_array_equal(a.edges, b.edges)
    write_lane_graphs(tmp_path / "one.json", graphs[:1])
    assert read_lane_graphs(tmp_path / "one.json")[0].to_dict() == graphs[0].to_dict()
    (tmp_path / "list.json").write_text(json.dumps([g.to_dict() for g in graphs]))
    assert len(read_lane_graphs(tmp_path / "list.json")) == 3


def test_writes_leave_no_temporary_files(tmp_path):
    write_lane_graphs(tmp_path / "g.jsonl", _graphs())
    assert os.listdir(tmp_path) == ["g.jsonl"]


@pytest.mark.parametrize(
    "content, message",
    [
        ('{"lanes": []}\n{"lanes": [', r"g.jsonl:2: malformed JSON"),
        ('{"lanes": [{"control_points": [[NaN, 1], [0, 2], [0, 3]]}]}', r"g.jsonl:1: lanes\[0\].control_points\[0\]\[0\]: NaN is not a number JSON allows"),
        ('{"lanes": [{"control_points": [[0, 1], [0, 2], [0, 3]]}], "edges": [[0, 5]]}', r"g.jsonl:1: edges\[0\]"),
        ("[1, 2]", r"g.jsonl:1: expected a JSON object"),
    ],
)
def test_malformed_files_give_one_clear_line(tmp_path, content, message):
    path = tmp_path / "g.jsonl"
    path.write_text(content)
    with pytest.raises(InputError, match=message) as info:
        read_lane_graphs(path)
    assert "\n" not in str(info.value)


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        read_lane_graphs(tmp_path / "nope.jsonl")
    (tmp_path / "bin.json").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(InputError, match=r"bin\.json: not UTF-8 text \(byte 0xff at offset 0, line 1\)$"):
        read_lane_graphs(tmp_path / "bin.json")


def test_hostile_files_give_one_clear_line(tmp_path):
    g = '{"sample_id": "s/1", "lanes": [{"control_points": [[0, 1], [0, 2], [0, 3]]}]}'
    path = tmp_path / "g.jsonl"
    path.write_text(g + "\n" + g.replace('"lanes"', '"lanes": [], "lanes"') + "\n")
    with pytest.raises(InputError, match=r"g\.jsonl:2: duplicate key 'lanes'$"):
        read_lane_graphs(path)
    path.write_text(g.replace("[0, 3]", "[1e999, 3]") + "\n")
    with pytest.raises(InputError, match=r"g\.jsonl:1: lanes\[0\]\.control_points\[2\]\[0\]: 1e999 is beyond the range"):
        read_lane_graphs(path)
    os.mkfifo(tmp_path / "fifo.jsonl")
    with pytest.raises(InputError, match=r"fifo\.jsonl: a named pipe \(FIFO\), not a file$"):
        read_lane_graphs(tmp_path / "fifo.jsonl")
    with pytest.raises(InputError, match=r": a folder, not a file$"):
        read_lane_graphs(tmp_path)


def test_a_sample_id_with_a_line_separator_is_read(tmp_path):
    """JSON Lines end at "\\n" only: U+2028 inside a string is part of it (str.splitlines would cut the line)."""
    graph = _graphs(1)[0]
    graph.sample_id = "seq\u2028odd/000001"
    path = tmp_path / "g.jsonl"
    path.write_text(json.dumps(graph.to_dict(), ensure_ascii=False) + "\r\n", encoding="utf-8")  # another tool's CRLF
    assert [g.sample_id for g in read_lane_graphs(path)] == ["seq\u2028odd/000001"]


def test_written_files_get_ordinary_permissions(tmp_path):
    write_lane_graphs(tmp_path / "g.jsonl", _graphs())
    mask = os.umask(0)
    os.umask(mask)
    assert (tmp_path / "g.jsonl").stat().st_mode & 0o777 == 0o666 & ~mask


# ----------------------------------------------------------------- property-based
from hypothesis import given, settings
from hypothesis import strategies as st

_json = st.recursive(
    st.none() | st.booleans() | st.integers(-5, 5) | st.floats(allow_nan=False, width=32) | st.text(max_size=4),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(
        st.sampled_from(["lanes", "edges", "control_points", "score", "sample_id", "frame", "x"]), children, max_size=4),
    max_leaves=20)


@settings(max_examples=300, deadline=None)
@given(_json)
def test_reader_never_fails_other_than_with_a_clear_error(obj):
    try:
        g = LaneGraph.from_dict(obj, "f.json")
    except InputError as e:
        assert str(e).startswith("f.json") and "\n" not in str(e)
        return
    assert g.control_points.shape[1:] == (3, 2)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 6), st.data())
def test_random_valid_graphs_round_trip(n, data):
    cp = np.array(data.draw(st.lists(st.lists(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)), min_size=3, max_size=3),
                                     min_size=n, max_size=n))).reshape(n, 3, 2)
    scores = np.array(data.draw(st.lists(st.floats(0, 1), min_size=n, max_size=n)))
    edges = np.array(data.draw(st.lists(st.tuples(st.integers(0, max(n - 1, 0)), st.integers(0, max(n - 1, 0))),
                                        max_size=8 if n else 0))).reshape(-1, 2)
    g = LaneGraph(cp, scores, edges, np.full(len(edges), 0.5), sample_id="s/1")
    back = LaneGraph.from_dict(json.loads(json.dumps(g.to_dict())))
    assert back.to_dict() == g.to_dict()
