import json

import numpy as np
import pytest

from lanegraph.errors import InputError
from lanegraph.graph.lane_graph import LaneGraph


def _graph():
    cp = np.array([[[1.75, 3.0], [1.75, 14.5], [1.75, 26.0]],
                   [[1.75, 26.0], [1.9, 32.0], [7.75, 32.0]],
                   [[-1.75, 45.0], [-1.8, 30.0], [-1.75, 20.0]]])
    return LaneGraph(cp, np.array([0.9, 0.6, 0.31]), np.array([[0, 1], [1, 1], [2, 0]]), np.array([0.8, 0.1, 0.45]),
                     sample_id="seq0007/000120")


def test_json_round_trip_is_lossless():
    g = _graph()
    g.control_points[0, 1, 0] = 1.0 / 3.0  # a float that needs all 17 digits
    text = json.dumps(g.to_dict())
    back = LaneGraph.from_dict(json.loads(text))
    np.testing.assert_array_equal(back.control_points, g.control_points)
    np.testing.assert_array_equal(back.scores, g.scores)
    np.testing.assert_array_equal(back.edges, g.edges)
    np.testing.assert_array_equal(back.edge_scores, g.edge_scores)
    assert back.sample_id == g.sample_id
    assert json.dumps(back.to_dict()) == text


def test_extra_keys_and_polylines_survive():
    d = _graph().to_dict()
    d["timestamp_s"] = 12.5
    d["lanes"] = [{**lane, "polyline": [[0.0, 1.0], [2.0, 3.0]]} for lane in d["lanes"]]
    back = LaneGraph.from_dict(d)
    assert back.extras == {"timestamp_s": 12.5}
    assert back.to_dict() == d
    d["left_hand_traffic"], d["lane_count"], d["edges_scored"] = True, 3, "all"  # unlike any format key: kept
    assert LaneGraph.from_dict(d).extras == {"timestamp_s": 12.5, "left_hand_traffic": True, "lane_count": 3,
                                             "edges_scored": "all"}
    d["lanes"][0]["control_points"][0] = [-1e6, 1e6]  # the bound itself is a coordinate
    assert LaneGraph.from_dict(d).control_points[0, 0].tolist() == [-1e6, 1e6]


def test_ground_truth_defaults():
    g = LaneGraph.from_dict({"lanes": [{"control_points": [[0, 1], [0, 2], [0, 3]]}], "edges": [[0, 0]]})
    assert g.scores.tolist() == [1.0] and g.edge_scores.tolist() == [1.0]
    assert len(LaneGraph.empty()) == 0 and LaneGraph.empty().to_dict()["lanes"] == []


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d["lanes"][1].update(control_points=[[0, 1], [2, 3]]), r"lanes\[1\].control_points: expected 3 points"),
        (lambda d: d["lanes"][0]["control_points"][2].__setitem__(0, float("nan")), r"lanes\[0\].control_points: expected finite"),
        (lambda d: d["lanes"][0].update(score=1.5), r"lanes\[0\].score"),
        (lambda d: d["edges"].append([0, 3, 0.5]), r"edges\[3\]: lane index j=3 out of range"),
        (lambda d: d["edges"].append([0, -1]), r"edges\[3\]: lane index j=-1"),
        (lambda d: d["edges"].append([0, 1, "high"]), r"edges\[3\]: probability"),
        (lambda d: d["edges"].append([0]), r"edges\[3\]: expected \[i, j\]"),
        (lambda d: d.pop("lanes"), "missing field 'lanes'"),
        (lambda d: d.update(frame="ego"), "frame: expected 'cam_ground'"),
        (lambda d: d.update(lanes={}), "lanes: expected a list"),
        (lambda d: d["lanes"][0].pop("control_points"), r"lanes\[0\]: expected an object"),
        # A lane has no extra keys: a misspelt score must not silently become 1.0.
        (lambda d: d["lanes"][2].update(scor=0.2), r"lanes\[2\]\.scor: unknown key \(did you mean 'score'\?\)$"),
        (lambda d: d["lanes"][0].update(colour="red"), r"lanes\[0\]\.colour: unknown key \(a lane has control_points, score, polyline\)$"),
        # A top-level key that looks like a misspelt format key would leave that field at its default.
        (lambda d: d.update(edge=d.pop("edges")), r": edge: unknown key \(did you mean 'edges'\?\)$"),
        (lambda d: d.update(sampleid="x"), r": sampleid: unknown key \(did you mean 'sample_id'\?\)$"),
        (lambda d: d["lanes"][1]["control_points"][0].__setitem__(1, 2e6),
         r"lanes\[1\]\.control_points: 2000000\.0 is no road coordinate \(\|x\|, \|z\| <= 1e\+06 m\)$"),
        (lambda d: d["lanes"][0]["control_points"][2].__setitem__(0, -1e308), r"lanes\[0\]\.control_points: -1e\+308 is no road"),
        (lambda d: d["lanes"][0].update(polyline=[[0.0, 1.0], [5e6, 3.0]]), r"lanes\[0\]\.polyline: 5000000\.0 is no road"),
        (lambda d: d["lanes"][0].update(score=10**400), r"lanes\[0\]\.score: expected a probability"),  # no OverflowError
    ],
)
def test_malformed_objects_give_one_clear_error(mutate, message):
    d = _graph().to_dict()
    mutate(d)
    with pytest.raises(InputError, match=message) as info:
        LaneGraph.from_dict(d, "pred.jsonl:7")
    text = str(info.value)
    assert text.startswith("pred.jsonl:7") and "\n" not in text


def test_constructor_validates_arrays():
    with pytest.raises(InputError, match="shape"):
        LaneGraph(np.zeros((2, 4, 2)))
    with pytest.raises(InputError, match="out of range"):
        LaneGraph(np.zeros((1, 3, 2)), edges=np.array([[0, 1]]))
    with pytest.raises(InputError, match="NaN"):
        LaneGraph(np.full((1, 3, 2), np.inf))


def test_subgraph_and_threshold_renumber_edges():
    g = _graph().thresholded(0.5)  # drops lane 2 and its edge
    assert len(g) == 2
    assert g.edges.tolist() == [[0, 1], [1, 1]]
    adj = _graph().adjacency(0.4)
    assert adj[0, 1] and adj[2, 0] and not adj[1, 1]


def test_networkx_and_geojson():
    g = _graph()
    nxg = g.to_networkx()
    assert sorted(nxg.edges) == [(0, 1), (1, 1), (2, 0)]
    assert nxg.edges[2, 0]["probability"] == 0.45
    np.testing.assert_array_equal(nxg.nodes[1]["control_points"], g.control_points[1])
    gj = g.to_geojson(n_points=5)
    assert gj["type"] == "FeatureCollection" and len(gj["features"]) == 3
    f0 = gj["features"][0]
    assert f0["geometry"]["type"] == "LineString" and len(f0["geometry"]["coordinates"]) == 5
    assert f0["geometry"]["coordinates"][0] == [1.75, 3.0]
    assert f0["properties"]["successors"] == [{"lane": 1, "probability": 0.8}]
    json.dumps(gj)  # serialisable
