import numpy as np
import pytest

from lanegraph.data.dataset import FrameSampling, LaneGraphDataset, open_sequences
from lanegraph.experiments.postmerge_extensions import extension_effects, lane_precision_recall, tally_extensions
from lanegraph.geometry.bev_grid import TARGET_GRID
from lanegraph.graph.clipping import ConvexRegion
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.inference.predict import predict_dataset
from lanegraph.metrics.stsu import STSUMetrics
from lanegraph.models.checkpoint import load_model

VIEW = ConvexRegion.from_grid(TARGET_GRID).intersect(ConvexRegion.field_of_view(np.radians(35)))


def _line(x0, z0, x1, z1):
    return np.array([[x0, z0], [(x0 + x1) / 2, (z0 + z1) / 2], [x1, z1]], dtype=np.float64)


def test_one_lane_scores_what_stsus_metrics_give_it_alone():
    truth = np.stack([_line(0.0, 5.0, 0.0, 45.0), _line(3.5, 5.0, 3.5, 45.0)])
    rng = np.random.default_rng(0)
    for _ in range(5):
        lane = _line(*rng.uniform([-1.0, 4.0, -1.0, 20.0], [1.0, 10.0, 1.0, 48.0]))
        precision, recall, assigned = lane_precision_recall(lane[None], truth)
        m = STSUMetrics()
        m.update(LaneGraph(lane[None], np.ones(1)), LaneGraph(truth[assigned]))
        r = m.compute()
        assert assigned[0] == 0
        assert precision[0] == pytest.approx(r["mean_precision"], abs=1e-4)
        assert recall[0] == pytest.approx(r["mean_recall"], abs=1e-4)


def test_an_extension_along_the_lane_keeps_precision_and_raises_recall():
    truth = _line(0.0, 5.0, 0.0, 45.0)[None]
    before, after = _line(0.0, 5.0, 0.0, 25.0)[None], _line(0.0, 5.0, 0.0, 45.0)[None]
    t = tally_extensions(before, after, truth, VIEW)
    assert (t.samples, t.lanes, t.extended, t.reassigned) == (1, 1, 1, 0)
    assert t.precision_before == pytest.approx(1.0) and t.precision_after == pytest.approx(1.0)
    assert t.recall_after == pytest.approx(1.0) and t.recall_before < 0.7
    assert t.points_outside_before == t.points_outside_after == 0
    assert t.length_after_m - t.length_before_m == pytest.approx(20.0)


def test_an_extension_out_of_view_and_onto_the_neighbour_is_counted_as_such():
    truth = np.stack([_line(0.0, 5.0, 0.0, 45.0), _line(-8.0, 5.0, -8.0, 45.0)])
    before = np.stack([_line(0.0, 5.0, 0.0, 25.0), _line(0.0, 5.0, 0.0, 45.0)])
    # The first lane bent towards its neighbour, ending left of the 35° view: out of view and on the other lane.
    after = np.stack([_line(-8.0, 4.0, -1.0, 25.0), before[1]])
    t = tally_extensions(before, after, truth, VIEW)
    assert (t.lanes, t.extended, t.reassigned) == (2, 1, 1)  # the untouched second lane is not counted
    assert t.points_outside_before == 0 < t.points_outside_after < 100
    assert t.precision_after < t.precision_before == pytest.approx(1.0)


def test_a_frame_without_ground_truth_or_without_extensions_adds_nothing_to_the_scores():
    lane = _line(0.0, 5.0, 0.0, 25.0)[None]
    assert tally_extensions(lane, lane, np.zeros((0, 3, 2)), VIEW).samples == 0
    t = tally_extensions(lane, lane.copy(), lane, VIEW)
    assert (t.samples, t.lanes, t.extended, t.precision_before, t.points_outside_after) == (1, 1, 0, 0.0, 0)
    empty = tally_extensions(np.zeros((0, 3, 2)), np.zeros((0, 3, 2)), lane, VIEW)
    assert (empty.samples, empty.lanes, empty.extended) == (1, 0, 0)


def test_a_checkpoints_tally_counts_the_kept_lanes_of_the_merged_frames(tiny_checkpoint, tiny_dataset):
    seqs = open_sequences(str(tiny_dataset), "val")
    tally = extension_effects(str(tiny_checkpoint), seqs, spacing_s=1.0, frames_per_sequence=3)
    ds = LaneGraphDataset(seqs, FrameSampling(1, 1, spacing_s=1.0), frames_per_sequence=3)
    model, _, _ = load_model(str(tiny_checkpoint))
    preds = [p for p in predict_dataset(model, ds, "postmerge") if len(p.sample.truth())]
    assert tally["samples"] == len(preds) > 0
    assert tally["lanes"] == sum(int((p.graph.scores > 0.3).sum()) for p in preds)
    assert 0 <= tally["extended"] <= tally["lanes"] and tally["eval_s"] > 0
    assert 0.0 <= tally["precision_after"] <= tally["extended"]


def test_the_documents_section_gives_each_measure_per_extended_lane():
    from lanegraph.experiments.paper_report import postmerge_extension_lines

    tally = {"samples": 10, "lanes": 40, "extended": 20, "precision_before": 12.0, "precision_after": 11.0,
             "recall_before": 10.0, "recall_after": 11.5, "reassigned": 3, "points_outside_before": 20,
             "points_outside_after": 140, "length_before_m": 500.0, "length_after_m": 600.0, "eval_s": 1.0}
    row = [c.strip() for c in postmerge_extension_lines(tally)[-1].strip("|").split("|")]
    assert row == ["10", "40", "20 (50.0 %)", "60.0 → 55.0", "50.0 → 57.5", "15.0", "1.0 → 7.0", "25.0 → 30.0"]
    assert postmerge_extension_lines(None) == []
    assert "none of the 5 kept lanes" in postmerge_extension_lines(tally | {"lanes": 5, "extended": 0})[-1]
    assert "Not measured: gone" in postmerge_extension_lines({"unavailable": "gone"})[-1]
