"""M-F and C-F (edges) by distance ahead: the worked cases of docs/metrics.md ("By distance") and the bands
adding up to the whole-area counters."""

import numpy as np
import pytest

from lanegraph.experiments.speed import random_lane_graphs
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.metrics.definitions import THRESHOLDS
from lanegraph.metrics.distance_bands import (
    BANDS_M,
    DistanceBandMetrics,
    band_label,
    band_of,
    summarize_band_counters,
)
from lanegraph.metrics.edges import EdgeMetrics
from lanegraph.metrics.stsu import STSUMetrics

K = len(THRESHOLDS)


def lane(x0, z0, x1, z1):
    return [[x0, z0], [(x0 + x1) / 2, (z0 + z1) / 2], [x1, z1]]


def pred(cp, edges=(), scores=None):
    cp = np.asarray(cp, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    return LaneGraph(cp, np.full(len(cp), 0.9) if scores is None else scores, edges, np.full(len(edges), 0.9))


def bands_of(*pairs, **kw):
    m = DistanceBandMetrics(**kw)
    for p, g in pairs:
        m.update(p, g)
    return m


def per_band(m: DistanceBandMetrics) -> np.ndarray:
    """(bands, 3K + 3) counters: tp, fp, fn per threshold, edge tp, fp, fn."""
    return np.array(m.counters()[:-1]).reshape(len(BANDS_M), 3 * K + 3)


# A straight lane from z = 0.25 to 49.75 m: its samples every 0.5 m, 30 / 30 / 40 in the three bands (none on a
# band's edge).
LONG = lane(0, 0.25, 0, 49.75)


def test_bands_and_labels():
    assert BANDS_M == ((0.0, 15.0), (15.0, 30.0), (30.0, 50.0))
    assert [band_label(b) for b in BANDS_M] == ["0-15 m", "15-30 m", "30-50 m"]
    z = np.array([-0.1, 0.0, 14.999, 15.0, 29.999, 30.0, 50.0, 50.01])
    assert band_of(z).tolist() == [-1, 0, 0, 1, 1, 2, 2, -1]  # [lo, hi), the last [lo, hi]
    assert band_of(z.reshape(2, 4)).shape == (2, 4)


def test_m_f_worked_case_a_far_lane_off_by_1_75_m():
    # (a) LONG predicted exactly; a far lane B (z 30.1 → 49.9, x = 5) predicted 1.75 m aside (0.035 normalised):
    # its 100 points are TPs at t ≥ 0.04 (7 thresholds), FPs and FNs at t ≤ 0.03.
    gt = LaneGraph(np.array([LONG, lane(5, 30.1, 5, 49.9)]))
    p = pred([LONG, lane(6.75, 30.1, 6.75, 49.9)])
    m = bands_of((p, gt))
    c = per_band(m)
    assert c[:, :K].tolist() == [[30] * K, [30] * K, [40] * 3 + [140] * 7]  # TP_t
    assert c[:, K:2 * K].tolist() == [[0] * K, [0] * K, [100] * 3 + [0] * 7]  # FP_t
    assert c[:, 2 * K:3 * K].tolist() == [[0] * K, [0] * K, [100] * 3 + [0] * 7]  # FN_t
    r = m.compute()
    assert list(r) == ["0-15 m", "15-30 m", "30-50 m"]
    p30 = 30 / 30.0001
    assert r["0-15 m"]["M-F"] == pytest.approx(2 * p30 * p30 / (2 * p30 + 0.001), abs=1e-12)
    assert r["15-30 m"]["M-F"] == pytest.approx(0.99950, abs=1e-5)
    far = (7 * 140 / 140.0001 + 3 * 40 / 140.0001) / 10  # mean precision = mean recall
    assert r["30-50 m"]["mean_precision"] == pytest.approx(far, abs=1e-12) == r["30-50 m"]["mean_recall"]
    assert r["30-50 m"]["M-F"] == pytest.approx(0.78521, abs=1e-5)
    whole = STSUMetrics()
    whole.update(p, gt)
    assert whole.compute()["M-F"] == pytest.approx(0.84950, abs=1e-5)


def test_edges_worked_case_b_junctions_near_and_far():
    # (b) A (z 2 → 10) forks into B (straight on to z 35) and C (left, to z 20); B forks at z 35 into D and E.
    # All predicted exactly; edges A → B, A → C, B → D, and C → D (no such edge: an FP at (20 + 35)/2 = 27.5 m).
    gt = LaneGraph(np.array([lane(0, 2, 0, 10), lane(0, 10, 0, 35), lane(0, 10, -8, 20), lane(0, 35, 0, 49),
                             lane(0, 35, 8, 45)]), edges=np.array([[0, 1], [0, 2], [1, 3], [1, 4]]))
    p = pred(gt.control_points, [[0, 1], [0, 2], [1, 3], [2, 3]])
    m = bands_of((p, gt))
    r = m.compute()
    assert [(b["edge_tp"], b["edge_fp"], b["edge_fn"]) for b in r.values()] == [(2, 0, 0), (0, 1, 0), (1, 0, 1)]
    assert r["0-15 m"]["C-F (edges)"] == pytest.approx(0.99945, abs=1e-5)
    assert r["15-30 m"]["C-F (edges)"] == 0.0 and r["15-30 m"]["edge recall"] == 0.0
    assert r["30-50 m"]["edge recall"] == pytest.approx(1 / 2.0001) and r["30-50 m"]["edge precision"] == pytest.approx(
        1 / 1.0001)
    assert r["30-50 m"]["C-F (edges)"] == pytest.approx(0.66618, abs=1e-5)
    e = EdgeMetrics()
    e.update(p, gt)
    assert (e.compute()["tp"], e.compute()["fp"], e.compute()["fn"]) == (3, 1, 1)
    assert e.compute()["C-F"] == pytest.approx(0.74948, abs=1e-5)
    assert per_band(m)[:, 3 * K:].sum(axis=0).tolist() == e.counters()[:3]


def test_the_bands_add_up_to_the_whole_area_counters():
    gts, preds = random_lane_graphs(10, lanes=7, seed=5)  # every lane within z ∈ [2, 50] m
    gts.append(LaneGraph(np.array([LONG]), sample_id="x/1"))
    preds.append(LaneGraph.empty("x/1"))  # no prediction: every FN_t
    gts.append(LaneGraph.empty("x/2"))
    preds.append(pred([LONG, lane(3, 5, 3, 40)], [[0, 1]]))  # no ground truth: every FP_t, one edge FP
    m, stsu, edges = DistanceBandMetrics(assoc_thresh=0.2), STSUMetrics(), EdgeMetrics(assoc_thresh=0.2)
    for g, p in zip(gts, preds):
        m.update(p, g)
        stsu.update(p, g)
        edges.update(p, g)
    total = per_band(m).sum(axis=0)
    assert total[:K].tolist() == stsu.tp.tolist() and total[K:2 * K].tolist() == stsu.fp.tolist()
    assert total[2 * K:3 * K].tolist() == stsu.fn.tolist()
    assert total[3 * K:].tolist() == edges.counters()[:3] and m.counters()[-1] == 12
    assert (per_band(m)[:, 3 * K:] > 0).sum() >= 6  # edges counted in several bands
    # Counters of sample sets add up; the sum is summarised as the whole.
    a, b = DistanceBandMetrics(assoc_thresh=0.2), DistanceBandMetrics(assoc_thresh=0.2)
    for k, (g, p) in enumerate(zip(gts, preds)):
        (a if k % 2 else b).update(p, g)
    assert np.add(a.counters(), b.counters()).tolist() == m.counters()
    assert summarize_band_counters(np.add(a.counters(), b.counters())) == m.compute()
    with pytest.raises(ValueError, match="counters"):
        summarize_band_counters([1.0, 2.0])


def test_a_lane_crossing_two_bands_counts_in_both():
    # z 10.25 → 19.75: 50 samples below 15 m, 50 above.
    cross = LaneGraph(np.array([lane(0, 10.25, 0, 19.75)]))
    c = per_band(bands_of((pred(cross.control_points), cross)))
    assert c[:, :K].tolist() == [[50] * K, [50] * K, [0] * K] and c[:, K:3 * K].sum() == 0
    # Not predicted (the prediction is below the existence threshold): all FN, split the same way.
    c = per_band(bands_of((pred(cross.control_points, scores=np.array([0.2])), cross)))
    assert c[:, 2 * K:3 * K].tolist() == [[50] * K, [50] * K, [0] * K] and c[:, :2 * K].sum() == 0


def test_a_prediction_with_no_lane_in_a_band():
    # LONG predicted only to z = 14.75: the far band has no predicted point (TP = FP = 0) and its 40 ground-truth
    # points are FNs at every threshold (over 15 m from the prediction's end): M-F 0 there.
    gt = LaneGraph(np.array([LONG]))
    m = bands_of((pred([lane(0, 0.25, 0, 14.75)]), gt))
    c = per_band(m)
    assert c[2, :2 * K].tolist() == [0] * 2 * K and c[2, 2 * K:3 * K].tolist() == [40] * K
    assert c[0, :K].tolist() == [100] * K and c[0, K:2 * K].tolist() == [0] * K  # every predicted point near
    r = m.compute()
    assert (r["30-50 m"]["M-F"], r["30-50 m"]["mean_precision"], r["30-50 m"]["mean_recall"]) == (0.0, 0.0, 0.0)
    assert r["0-15 m"]["M-F"] == pytest.approx(0.9995, abs=1e-4)


def test_samples_without_predictions_or_ground_truth():
    junction = LaneGraph(np.array([lane(0, 5, 0, 25), lane(0, 25, 0, 45), [[0, 25], [0, 35], [-10, 40]]]),
                         edges=np.array([[0, 1], [0, 2]]))
    r = bands_of((LaneGraph.empty(), junction)).compute()  # both super-edges missed at their junction, z = 25 m
    assert [(b["edge_tp"], b["edge_fp"], b["edge_fn"]) for b in r.values()] == [(0, 0, 0), (0, 0, 2), (0, 0, 0)]
    r = bands_of((pred(junction.control_points, [[0, 1], [1, 2]]), LaneGraph.empty())).compute()
    # No ground truth: each edge is an FP at its midpoint, A → B at (25 + 25)/2 = 25 m, B → C from B's end (45)
    # to C's start (25) at 35 m.
    assert [(b["edge_tp"], b["edge_fp"], b["edge_fn"]) for b in r.values()] == [(0, 0, 0), (0, 1, 0), (0, 1, 0)]
    assert all(b["M-F"] == 0.0 for b in r.values())
    m = bands_of((LaneGraph.empty(), LaneGraph.empty()))
    assert m.counters() == [0.0] * (len(m.counters()) - 1) + [1.0]
