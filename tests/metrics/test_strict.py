import numpy as np
import pytest

from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.metrics.strict import StrictMetrics
from lanegraph.metrics.stsu import STSUMetrics


def lane(x0, z0, x1, z1):
    return [[x0, z0], [(x0 + x1) / 2, (z0 + z1) / 2], [x1, z1]]


GT = LaneGraph(np.array([lane(0, 5, 0, 25), lane(0, 25, 0, 45), lane(-4.25, 45, -4.25, 5)]), edges=np.array([[0, 1]]))


def both(pred, gt=GT):
    a, b = STSUMetrics(), StrictMetrics()
    a.update(pred, gt)
    b.update(pred, gt)
    return a.compute(), b.compute()


def test_perfect_prediction_scores_the_same():
    pred = LaneGraph(GT.control_points, np.full(3, 0.9), np.array([[0, 1]]), np.array([0.9]))
    stsu, strict = both(pred)
    for key in ("M-F", "Detect", "C-F"):
        assert strict[key] == pytest.approx(stsu[key], abs=1e-9)


def test_missed_lane_is_a_miss():
    pred = LaneGraph(GT.control_points[:2], np.full(2, 0.9), np.array([[0, 1]]), np.array([0.9]))
    stsu, strict = both(pred)
    assert stsu["mean_recall"] > 0.99
    assert strict["mean_recall"] == pytest.approx(200 / (300 + 1e-4))
    assert strict["Detect"] == pytest.approx(2 / 3.001)


def test_duplicates_are_false_positives():
    pred = LaneGraph(GT.control_points[[0, 0, 1, 2]], np.full(4, 0.9))
    stsu, strict = both(pred)
    assert stsu["mean_precision"] > 0.99
    assert strict["mean_precision"] == pytest.approx(300 / (400 + 1e-4))


def test_no_credit_for_self_pairs_and_the_gate():
    pred = LaneGraph(GT.control_points, np.full(3, 0.9), np.array([[0, 0], [1, 1], [2, 2]]), np.full(3, 0.9))
    stsu, strict = both(pred)
    assert stsu["C-P"] > 0.99  # STSU credits self-pairs
    assert strict["C-P"] == 0 and strict["C-R"] == 0
    far = LaneGraph(GT.control_points[:1] + [10.0, 0.0], np.array([0.9]))  # 10 m off: beyond the gate
    _, strict = both(far)
    assert strict["Detect"] == 0 and strict["mean_precision"] == 0
