import numpy as np
import pytest

from lanegraph.experiments.failure_cases import FailureCase, _side_by_side, worst_sequences

KINDS = {"g1": {"layout": "grid"}, "g2": {"layout": "grid"}, "c1": {"layout": "corridor"},
         "r1": {"layout": "roundabout"}, "r2": {"layout": "roundabout"}}


def test_each_kind_of_road_gives_the_sequence_where_the_first_method_trails_most():
    a = {"g1": 0.50, "g2": 0.40, "c1": 0.70, "r1": 0.60, "r2": 0.60}
    b = {"g1": 0.45, "g2": 0.48, "c1": 0.60, "r1": 0.65, "r2": 0.65}
    cases = worst_sequences(a, b, KINDS)
    assert [(c.layout, c.sequence) for c in cases] == [("grid", "g2"), ("corridor", "c1"), ("roundabout", "r1")]
    assert cases[0].sequence_m_f == (0.40, 0.48)  # a's and b's M-F of that sequence
    assert cases[1].sequence_m_f == (0.70, 0.60)  # a leads on every corridor: still the closest one is shown


def test_sequences_one_method_lacks_are_left_out_and_a_kind_without_any_gives_no_case():
    a = {"g1": 0.5, "r1": 0.1}
    b = {"g1": 0.4, "g2": 0.9, "c1": 0.3}
    assert worst_sequences(a, b, KINDS) == [FailureCase("grid", "g1", (0.5, 0.4))]
    assert worst_sequences({}, b, KINDS) == []


def test_pictures_of_unequal_height_stand_side_by_side_padded_white():
    tall, short = np.zeros((30, 10, 3), np.uint8), np.zeros((20, 5, 3), np.uint8)
    row = _side_by_side([tall, short])
    assert row.shape == (30, 10 + 12 + 5, 3)
    assert (row[:, 10:22] == 255).all() and (row[20:, 22:] == 255).all() and (row[:20, 22:] == 0).all()
    with pytest.raises(ValueError):
        _side_by_side([])
