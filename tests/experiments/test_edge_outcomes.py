import pytest

from lanegraph.data.dataset import FrameSampling, LaneGraphDataset, open_sequences
from lanegraph.experiments.edge_outcomes import edge_outcomes, outcome_shares
from lanegraph.experiments.failure_cases import Contender
from lanegraph.inference.predict import predict_dataset
from lanegraph.metrics.edges import EdgeMetrics
from lanegraph.models.checkpoint import load_model


def test_the_tally_of_a_checkpoint_is_what_c_f_edges_counts_on_the_same_frames(tiny_checkpoint, tiny_dataset):
    seqs = open_sequences(str(tiny_dataset), "val")
    tally = edge_outcomes(Contender("Ours(3)", str(tiny_checkpoint), 1, 1), seqs, spacing_s=1.0, frames_per_sequence=3)
    ds = LaneGraphDataset(seqs, FrameSampling(1, 1, spacing_s=1.0), frames_per_sequence=3)
    model, _, _ = load_model(str(tiny_checkpoint))
    metrics = EdgeMetrics()
    for pred in predict_dataset(model, ds):
        metrics.update(pred.graph, pred.sample.truth())
    r = metrics.compute()
    assert tally["samples"] == len(ds) == 3 * len(seqs)
    assert (tally["found_distinct"], tally["unassigned_end"] + tally["unconnected"] + tally["reversed"], tally["gt_edges"]) \
        == (r["tp"], r["fp"], r["tp"] + r["fn"])
    assert tally["predicted"] > 0 and tally["eval_s"] > 0  # the tiny model links its (unplaced) lanes


def test_shares_are_of_the_scored_edges_and_of_the_kept_predictions():
    counts = {"predicted": 30, "inside": 10, "found": 2, "reversed": 1, "unconnected": 7, "unassigned_end": 10,
              "kept": 40, "kept_assigned": 24}
    share = outcome_shares(counts)
    assert share == pytest.approx({"found": 0.1, "reversed": 0.05, "unconnected": 0.35, "unassigned_end": 0.5,
                                   "on a lane": 0.6})
    assert sum(share[k] for k in ("found", "reversed", "unconnected", "unassigned_end")) == pytest.approx(1.0)
    nothing = outcome_shares(dict.fromkeys(counts, 0))
    assert set(nothing.values()) == {0.0}
