import numpy as np
import pytest

from lanegraph.errors import InputError
from lanegraph.graph.edge_decoding import (
    FEATURES,
    GAP_SCALE_M,
    EdgeDecoding,
    decide_graph,
    decode_edges,
    decided_graph,
    fused_scores,
    pair_features,
    resolve_decoding,
    snap_ends,
)
from lanegraph.graph.lane_graph import LaneGraph


def _straight(z0, z1, x=0.0):
    return [[x, z0], [x, (z0 + z1) / 2], [x, z1]]


def _graph(edge_p=0.5):
    """Lane 0 ends at z=10, lane 1 starts at z=10 (touching), lane 2 starts 8 m to the side; all pairs scored."""
    cp = np.array([_straight(0, 10), _straight(10, 20), _straight(10, 20, x=8.0)])
    ii, jj = np.meshgrid(range(3), range(3), indexing="ij")
    pairs = np.stack([ii.ravel(), jj.ravel()], 1)
    return LaneGraph(cp, np.array([0.9, 0.8, 0.7]), pairs, np.full(len(pairs), edge_p), "s/0")


def test_features_gap_and_heading():
    g = _graph(0.5)
    g.edge_scores[1] = 0.9  # pair (0, 1) listed second (row-major): its reverse (1, 0) stays 0.5
    f = pair_features(g, np.array([[0, 1], [0, 2], [1, 0]]))
    assert f.shape == (3, len(FEATURES))
    assert f[0, 0] == pytest.approx(np.log(9)) and f[0, 1] == pytest.approx(0.0)  # p_ij, p_ji
    assert f[2, 1] == pytest.approx(np.log(9))  # (1, 0)'s reverse is (0, 1)
    assert f[0, 2] == pytest.approx(np.log(0.9 / 0.1)) and f[0, 3] == pytest.approx(np.log(0.8 / 0.2))
    assert f[0, 4:9] == pytest.approx([0.0] * 5)  # touching, in line
    s = GAP_SCALE_M
    # lane 2 starts 8 m to the side of lane 0's end: gap 8, ahead 0, aside 8; lane 0's end is 8 m from curve 2
    assert f[1, 4:9] == pytest.approx([-8 / s, 0.0, -8 / s, -8 / s, -8 / s])
    assert f[0, 9] == pytest.approx(1.0)  # same heading
    # end of 1 (z=20) to start of 0 (z=0): 20 m behind; but 1's end is on no part of 0, 0's start 10 m from 1
    assert f[2, 4:9] == pytest.approx([-20 / s, -20 / s, 0.0, -10 / s, -10 / s])


def test_probability_rule_changes_nothing():
    g = _graph(0.5)
    out = decode_edges(g, EdgeDecoding())
    np.testing.assert_array_equal(out.edge_scores, g.edge_scores)


def test_fused_rule_prefers_touching_pair_and_scores_self_pairs_alike():
    g = _graph(0.5)
    w = (0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # logit p and the gap kernel
    dec = EdgeDecoding("fused", w, edge_threshold=0.3)
    out = decode_edges(g, dec)
    table = dict(zip(map(tuple, out.edges.tolist()), out.edge_scores))
    assert table[(0, 1)] == pytest.approx(0.5)  # no gap: σ(logit 0.5) = 0.5
    assert table[(0, 2)] < table[(0, 1)]
    assert table[(0, 0)] < table[(0, 2)] < table[(0, 1)]  # a lane's end is 10 m from its own start, 8 m from 2's
    decided = decided_graph(out, dec)
    assert decided.edges.tolist() == [[0, 1]]
    assert decide_graph(g, dec).to_dict() == decided.to_dict()
    assert decided.extras["decided"]["edge_rule"] == "fused"


def test_fused_scores_is_logistic():
    x = np.zeros((1, len(FEATURES)))
    x[0, 0] = 1.0
    assert fused_scores(x, (0.5, 2) + (0,) * (len(FEATURES) - 1))[0] == pytest.approx(1 / (1 + np.exp(-2.5)))


def test_snap_ends_moves_both_ends_to_weighted_mean():
    cp = np.array([_straight(0, 10), _straight(12, 20)])
    g = LaneGraph(cp, np.array([0.75, 0.25]), np.array([[0, 1], [1, 0]]), np.array([0.9, 0.1]))
    out = snap_ends(g, 0.3 - 0.1, 0.4)
    assert out.control_points[0, 2].tolist() == pytest.approx([0.0, 10.5])  # 0.75·10 + 0.25·12
    assert out.control_points[1, 0].tolist() == pytest.approx([0.0, 10.5])
    assert out.control_points[0, 0].tolist() == [0.0, 0.0]  # other ends stay
    # a lane not kept is not moved, nor are its partners
    assert np.array_equal(snap_ends(g, 0.3, 0.4).control_points, cp)


def test_snap_several_successors_to_mean_of_targets():
    cp = np.array([_straight(0, 10), _straight(10, 20, x=-2.0), _straight(10, 20, x=2.0)])
    g = LaneGraph(cp, np.ones(3) * 0.9, np.array([[0, 1], [0, 2]]), np.array([0.9, 0.9]))
    out = snap_ends(g, 0.3, 0.4)
    assert out.control_points[0, 2].tolist() == pytest.approx([0.0, 10.0])  # mean of (−1, 10) and (1, 10)
    assert out.control_points[1, 0].tolist() == pytest.approx([-1.0, 10.0])


def test_round_trip_and_checkpoint_lookup():
    dec = EdgeDecoding("fused", tuple(float(k) for k in range(len(FEATURES) + 1)), 0.55, snap_ends=True, chosen_on="val")
    assert EdgeDecoding.from_dict(dec.to_dict()) == dec
    meta = {"edge_decoding": {"model": dec.to_dict()}}
    assert EdgeDecoding.of_checkpoint(meta, "model") == dec
    assert EdgeDecoding.of_checkpoint(meta, "postmerge") == EdgeDecoding()  # none for that method
    assert EdgeDecoding.of_checkpoint({}, "model") == EdgeDecoding()
    assert resolve_decoding(meta, "model", "head") == EdgeDecoding()
    assert resolve_decoding(meta, "model", edge_threshold=0.7, snap=False) == dec.but(edge_threshold=0.7, snap_ends=False)


@pytest.mark.parametrize("bad, field", [({"rule": "magic"}, "rule"), ({"rule": "fused", "weights": [1.0]}, "weights"),
                                        ({"edge_threshold": 1.5}, "edge_threshold"), ({"edge_treshold": 0.5}, "edge_treshold"),
                                        ({"weights": "abc"}, "weights"), ({"edge_threshold": True}, "edge_threshold")])
def test_bad_metadata_names_the_field(bad, field):
    with pytest.raises(InputError, match=field):
        EdgeDecoding.of_checkpoint({"edge_decoding": {"model": bad}}, "model", "ckpt.json")
    with pytest.raises(InputError, match="ckpt.json"):
        EdgeDecoding.of_checkpoint({"edge_decoding": {"model": bad}}, "model", "ckpt.json")


def test_empty_graph():
    g = LaneGraph.empty("e")
    dec = EdgeDecoding("fused", (0.0,) * (len(FEATURES) + 1))
    assert len(decode_edges(g, dec.but(snap_ends=True))) == 0
    assert pair_features(g, np.zeros((0, 2), np.int64)).shape == (0, len(FEATURES))
