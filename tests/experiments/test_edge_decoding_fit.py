import numpy as np
import pytest

from lanegraph.experiments.edge_decoding_fit import (
    FOUND_NONE,
    INSIDE,
    PairTable,
    choose_decoding,
    choose_threshold,
    edge_f,
    fit_fused,
    pair_table,
)
from lanegraph.graph.edge_decoding import FEATURES, decode_edges
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.metrics.edges import EdgeMetrics


def _straight(z0, z1, x=0.0):
    return [[x, z0], [x, (z0 + z1) / 2], [x, z1]]


def _truth(k):
    """Two straight lanes one after the other (edge 0 → 1, bent 90° so they are no continuation chain) and
    a third lane beside them."""
    cp = np.array([_straight(5, 20, 0.0 + k), [[k, 20], [k + 8, 24], [k + 10, 32]], _straight(5, 40, 10.0 + k)])
    return LaneGraph(cp, edges=np.array([[0, 1]]), sample_id=f"s/{k}")


def _prediction(truth, rng):
    """Every true lane predicted (with noise) plus a duplicate of lane 0 and a lane on no road; all pairs scored."""
    cp = truth.control_points + rng.normal(0, 0.2, truth.control_points.shape)
    cp = np.concatenate([cp, cp[:1] + 0.1, [_straight(5, 30, -20.0)]])
    n = len(cp)
    ii, jj = np.meshgrid(range(n), range(n), indexing="ij")
    pairs = np.stack([ii.ravel(), jj.ravel()], 1)
    return LaneGraph(cp, rng.uniform(0.35, 1.0, n), pairs, rng.uniform(0, 1, len(pairs)), truth.sample_id)


def test_table_agrees_with_cf_edges_at_every_threshold():
    rng = np.random.default_rng(0)
    truths = [_truth(k) for k in range(6)]
    preds = [_prediction(t, rng) for t in truths]
    table = pair_table(preds, truths)
    assert table.gt_edges == 6
    assert (table.outcome >= 0).any() and (table.outcome == FOUND_NONE).any() and (table.outcome == INSIDE).any()
    for t in (0.1, 0.4, 0.8):
        m = EdgeMetrics(assoc_thresh=t)
        for p, g in zip(preds, truths):
            m.update(p, g)
        want = m.compute()
        got = edge_f(table, table.head_probability, t)
        assert got["C-F"] == pytest.approx(want["C-F"]) and got["tp"] == want["tp"] and got["fp"] == want["fp"]


def test_table_scores_match_decoded_graphs():
    rng = np.random.default_rng(1)
    truths = [_truth(k) for k in range(3)]
    preds = [_prediction(t, rng) for t in truths]
    table = pair_table(preds, truths)
    dec, _ = choose_decoding(table, "test")
    decoded = [decode_edges(p, dec) for p in preds]
    m = EdgeMetrics(assoc_thresh=dec.edge_threshold)
    for p, g in zip(decoded, truths):
        m.update(p, g)
    from lanegraph.graph.edge_decoding import fused_scores
    assert edge_f(table, fused_scores(table.features, dec.weights), dec.edge_threshold)["C-F"] == \
        pytest.approx(m.compute()["C-F"])


def test_fit_learns_that_a_gap_means_no_edge():
    rng = np.random.default_rng(2)
    n = 4000
    gap = rng.uniform(0, 4, n)  # in units of the kernel scale
    y = rng.uniform(size=n) < 1 / (1 + np.exp(-(2 - 3 * gap)))
    feats = np.zeros((n, len(FEATURES)))
    feats[:, 4] = -gap
    table = PairTable(feats, np.where(y, np.arange(n), FOUND_NONE), int(y.sum()))
    w = fit_fused(table)
    assert w[0] == pytest.approx(2, abs=0.4) and w[5] == pytest.approx(3, abs=0.5)


def test_fit_refuses_one_outcome():
    table = PairTable(np.zeros((3, len(FEATURES))), np.full(3, FOUND_NONE), 0)
    with pytest.raises(ValueError, match="both outcomes"):
        fit_fused(table)


def test_threshold_choice_lowest_of_equals():
    table = PairTable(np.zeros((2, len(FEATURES))), np.array([0, FOUND_NONE]), 1)
    t, counts = choose_threshold(table, np.array([0.9, 0.2]), thresholds=(0.1, 0.3, 0.5))
    assert t == 0.3 and counts["tp"] == 1 and counts["fp"] == 0
