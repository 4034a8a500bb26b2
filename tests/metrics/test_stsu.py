"""STSU's metrics: hand-built cases with their numbers worked out here, and a plain re-implementation
of docs/design.md §6.3 (loops, no vectorisation) that the fast one must match on random cases."""

import numpy as np
import pytest

from lanegraph.experiments.speed import random_lane_graphs
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.metrics.stsu import STSUMetrics


def lane(x0, z0, x1, z1):
    return [[x0, z0], [(x0 + x1) / 2, (z0 + z1) / 2], [x1, z1]]


GT = LaneGraph(np.array([lane(0, 5, 0, 25), lane(0, 25, 0, 45), lane(-4.25, 45, -4.25, 5)]), edges=np.array([[0, 1]]))


def f(p, r):
    return 2 * p * r / (p + r + 0.001)


def run(pred, gt=GT):
    m = STSUMetrics()
    m.update(pred, gt)
    return m.compute()


def test_perfect_prediction():
    pred = LaneGraph(GT.control_points, np.full(3, 0.9), np.array([[0, 1]]), np.array([0.9]))
    out = run(pred)
    p = 300 / (300 + 1e-4)
    assert out["mean_precision"] == pytest.approx(p, abs=1e-12) and out["mean_recall"] == pytest.approx(p, abs=1e-12)
    assert out["M-F"] == pytest.approx(f(p, p), abs=1e-12)
    assert out["Detect"] == pytest.approx(3 / 3.001, abs=1e-12)
    cp = 1 / (1 + 1e-4)
    assert out["C-P"] == pytest.approx(cp) and out["C-R"] == pytest.approx(cp) and out["C-F"] == pytest.approx(f(cp, cp))


def test_missed_lane_costs_detect_but_not_recall():
    pred = LaneGraph(GT.control_points[:2], np.full(2, 0.9), np.array([[0, 1]]), np.array([0.9]))
    out = run(pred)
    assert out["mean_recall"] == pytest.approx(200 / (200 + 1e-4))  # the quirk: unassigned GT adds no FN
    assert out["Detect"] == pytest.approx(2 / 3.001)


def test_duplicated_lane_counts_twice_but_is_detected_once():
    pred = LaneGraph(GT.control_points[[0, 0, 1, 2]], np.full(4, 0.9))
    out = run(pred)
    assert out["mean_precision"] == pytest.approx(400 / (400 + 1e-4))
    assert out["Detect"] == pytest.approx(3 / 3.001)
    # No predicted edges: the GT edge is missed, nothing is predicted.
    assert out["C-P"] == 0 and out["C-R"] == 0 and out["C-F"] == 0


def test_reversed_lane_is_assigned_by_direction():
    # Lane 0 reversed runs from z = 25 down to 5: its control points are nearest to lane 2 (x = −4.25, downwards).
    rev = GT.control_points[0][::-1]
    pred = LaneGraph(rev[None], np.array([0.9]))
    out = run(pred, LaneGraph(GT.control_points[[0, 2]]))
    # Every point is 4.25/50 = 0.085 from lane 2: a TP only at thresholds 0.09 and 0.10.
    tp = np.array([0] * 8 + [100, 100])
    np.testing.assert_allclose(out["precision_at"], tp / (100 + 1e-4), atol=1e-12)
    # Lane 2's 100 points (z = 45 … 5) against the prediction's (x = 0, z = 25 … 5), normalised:
    gz = 45 - 40 * np.arange(100) / 99
    pz = 25 - 20 * np.arange(100) / 99
    d = np.sqrt(0.085**2 + ((gz[:, None] - pz[None]) / 49) ** 2).min(axis=1)
    within = (d <= 0.10).sum()  # the points within z ≤ 25, plus a few just above
    assert 50 < within < 60
    assert out["recall_at"][-1] == pytest.approx(100 / (100 + (100 - within) + 1e-4), abs=1e-12)
    assert out["Detect"] == pytest.approx(1 / 2.001)


def test_false_and_missed_edges():
    pred = LaneGraph(GT.control_points, np.full(3, 0.9), np.array([[0, 1], [1, 2], [0, 0]]), np.array([0.9, 0.8, 0.95]))
    out = run(pred)
    # (0,1) matches the GT edge, (0,0) is a self-pair on one lane (credited), (1,2) is false.
    assert out["C-P"] == pytest.approx(2 / (3 + 1e-4))
    assert out["C-R"] == pytest.approx(2 / (2 + 1e-4))
    missed = LaneGraph(GT.control_points, np.full(3, 0.9), np.array([[0, 1]]), np.array([0.3]))  # below 0.4
    out = run(missed)
    assert out["C-R"] == 0 and out["C-P"] == 0


def test_empty_prediction_and_low_scores():
    out = run(LaneGraph.empty())
    assert out["M-F"] == 0 and out["Detect"] == 0 and out["mean_recall"] == 0
    out2 = run(LaneGraph(GT.control_points, np.full(3, 0.3)))  # not above 0.3: nothing kept
    assert out2["M-F"] == 0 and out2["Detect"] == 0


def test_sample_without_ground_truth_lanes():
    m = STSUMetrics()
    m.update(LaneGraph(GT.control_points[:1], np.array([0.9]), np.array([[0, 0]]), np.array([0.9])), LaneGraph.empty())
    out = m.compute()
    assert out["mean_precision"] == 0 and out["gt_lanes"] == 0
    assert m.fp.tolist() == [100.0] * 10 and m.c_fp == 1 and m.detected == 0


def _reference(samples, exist=0.3, assoc=0.4):
    """docs/design.md §6.3 written out with loops."""
    def norm(cp):
        return np.stack([(cp[..., 0] + 25) / 50, (50 - cp[..., 1]) / 49], -1)

    def sample(cp):
        t = np.linspace(0, 1, 100)[:, None]
        return (1 - t) ** 2 * cp[0] + 2 * t * (1 - t) * cp[1] + t**2 * cp[2]

    ths = [0.01 * k for k in range(1, 11)]
    TP, FP, FN = [0] * 10, [0] * 10, [0] * 10
    det = ngt = ctp = cfp = cfn = 0
    for pred, gt in samples:
        kept = [i for i in range(len(pred)) if pred.scores[i] > exist]
        g_cp = [norm(c) for c in gt.control_points]
        ngt += len(gt)
        gt_edges = {(int(a), int(b)) for a, b in gt.edges}
        if not kept:
            for k in range(10):
                FN[k] += 100 * len(gt)
            cfn += len(gt_edges)
            continue
        prob = {}
        for (a, b), p in zip(pred.edges, pred.edge_scores):
            prob[(int(a), int(b))] = p
        assign = {}
        for i in kept:
            pc = norm(pred.control_points[i])
            costs = [np.mean(np.sum((pc - g) ** 2, axis=1)) for g in g_cp]
            assign[i] = int(np.argmin(costs))
            pp, gp = sample(pc), sample(g_cp[assign[i]])
            for k, t in enumerate(ths):
                for q in pp:
                    d = np.min(np.linalg.norm(gp - q, axis=1))
                    TP[k] += d < t
                    FP[k] += d >= t
                for q in gp:
                    FN[k] += np.min(np.linalg.norm(pp - q, axis=1)) > t
        det += len(set(assign.values()))
        for i in kept:
            for j in kept:
                if prob.get((i, j), 0) > assoc:
                    if assign[i] == assign[j] or (assign[i], assign[j]) in gt_edges:
                        ctp += 1
                    else:
                        cfp += 1
        for g, h in gt_edges:
            if not any(prob.get((i, j), 0) > assoc for i in kept for j in kept if assign[i] == g and assign[j] == h):
                cfn += 1
    P = [a / (a + b + 1e-4) for a, b in zip(TP, FP)]
    R = [a / (a + b + 1e-4) for a, b in zip(TP, FN)]
    mp, mr = np.mean(P), np.mean(R)
    cp, cr = ctp / (ctp + cfp + 1e-4), ctp / (ctp + cfn + 1e-4)
    return {"M-F": f(mp, mr), "Detect": det / (ngt + 0.001), "C-F": f(cp, cr), "mean_precision": mp,
            "mean_recall": mr, "C-P": cp, "C-R": cr}


def test_matches_a_plain_implementation_of_the_definitions():
    gts, preds = random_lane_graphs(25, lanes=6, seed=4, noise_m=1.5)
    preds[3] = LaneGraph.empty(preds[3].sample_id)  # an empty prediction among them
    m = STSUMetrics()
    for g, p in zip(gts, preds):
        m.update(p, g)
    fast = m.compute()
    slow = _reference(list(zip(preds, gts)))
    for key, value in slow.items():
        assert fast[key] == pytest.approx(value, abs=1e-9), key
