"""What both metric variants share: thresholds, curve sampling, and the formulas from counters to M-F, Detect, C-F
(docs/design.md §6.3), checked against numbers worked out by hand."""

import numpy as np
import pytest

from lanegraph.geometry.bezier import evaluate_bezier
from lanegraph.metrics.definitions import CURVE_BASIS, N_POINTS, THRESHOLDS, summarize


def f(p, r):
    return 2 * p * r / (p + r + 0.001)


def test_thresholds_and_sampling_are_stsus():
    np.testing.assert_allclose(THRESHOLDS, [0.01 * k for k in range(1, 11)], atol=1e-15)
    assert N_POINTS == 100 and CURVE_BASIS.shape == (100, 3)


def test_curve_basis_samples_the_quadratic_bezier_at_k_over_99():
    rng = np.random.default_rng(0)
    cp = rng.uniform(-1, 1, (7, 3, 2))
    np.testing.assert_allclose(CURVE_BASIS @ cp, evaluate_bezier(cp, np.arange(100) / 99), atol=1e-12)
    np.testing.assert_allclose(CURVE_BASIS @ cp, evaluate_bezier(cp, N_POINTS), atol=1e-12)
    # The ends are the end control points; a straight, evenly spaced chord is sampled evenly.
    np.testing.assert_allclose((CURVE_BASIS @ cp)[:, 0], cp[:, 0], atol=1e-15)
    np.testing.assert_allclose((CURVE_BASIS @ cp)[:, -1], cp[:, 2], atol=1e-15)
    line = np.array([[0.0, 0.0], [0.5, 1.0], [1.0, 2.0]])
    np.testing.assert_allclose(CURVE_BASIS @ line, np.stack([np.arange(100) / 99, 2 * np.arange(100) / 99], 1),
                               atol=1e-12)
    # t = 1/3 on a curve with a bend: (1 − t)² P0 + 2t(1 − t) P1 + t² P2, written out.
    bend = np.array([[0.0, 0.0], [1.0, 3.0], [4.0, 0.0]])
    t = 33 / 99
    expected = (1 - t) ** 2 * bend[0] + 2 * t * (1 - t) * bend[1] + t**2 * bend[2]
    np.testing.assert_allclose((CURVE_BASIS @ bend)[33], expected, atol=1e-12)


def test_summarize_gives_the_documented_formulas():
    tp = np.arange(10, 110, 10, dtype=float)  # precision and recall that differ per threshold
    fp = np.full(10, 20.0)
    fn = np.arange(50, 0, -5, dtype=float)
    out = summarize(tp, fp, fn, detected=7, gt_lanes=9, c_tp=6, c_fp=2, c_fn=3, samples=4)
    p = tp / (tp + fp + 1e-4)
    r = tp / (tp + fn + 1e-4)
    np.testing.assert_allclose(out["precision_at"], p, atol=1e-15)
    np.testing.assert_allclose(out["recall_at"], r, atol=1e-15)
    assert out["mean_precision"] == pytest.approx(p.mean(), abs=1e-15)
    assert out["mean_recall"] == pytest.approx(r.mean(), abs=1e-15)
    # M-F is the F of the means, not the mean of the per-threshold F's.
    assert out["M-F"] == pytest.approx(f(p.mean(), r.mean()), abs=1e-15)
    assert abs(out["M-F"] - np.mean(f(p, r))) > 1e-3
    assert out["Detect"] == pytest.approx(7 / 9.001, abs=1e-15)
    cp, cr = 6 / (8 + 1e-4), 6 / (9 + 1e-4)
    assert out["C-P"] == pytest.approx(cp, abs=1e-15) and out["C-R"] == pytest.approx(cr, abs=1e-15)
    assert out["C-F"] == pytest.approx(f(cp, cr), abs=1e-15)
    assert out["thresholds"] == pytest.approx([0.01 * k for k in range(1, 11)])
    assert out["samples"] == 4 and out["gt_lanes"] == 9


def test_summarize_worked_numbers():
    # 90 TP, 10 FP, 30 FN at every threshold: P ≈ 0.9, R ≈ 0.75.
    out = summarize(np.full(10, 90.0), np.full(10, 10.0), np.full(10, 30.0), 3, 4, 1, 1, 0, 2)
    assert out["mean_precision"] == pytest.approx(0.9, abs=1e-5) and out["mean_recall"] == pytest.approx(0.75, abs=1e-5)
    assert out["M-F"] == pytest.approx(2 * 0.9 * 0.75 / 1.651, abs=1e-5)
    assert out["Detect"] == pytest.approx(0.75, abs=1e-3)
    assert out["C-P"] == pytest.approx(0.5, abs=1e-4) and out["C-R"] == pytest.approx(1.0, abs=1e-4)
    assert out["C-F"] == pytest.approx(1.0 / 1.501, abs=1e-4)


def test_summarize_of_nothing_is_zero_not_a_division_error():
    z = np.zeros(10)
    with np.errstate(all="raise"):
        out = summarize(z, z, z, 0, 0, 0, 0, 0, 0)
    for key in ("M-F", "Detect", "C-F", "mean_precision", "mean_recall", "C-P", "C-R"):
        assert out[key] == 0, key
