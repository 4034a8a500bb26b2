"""What each method's predicted edges are, under C-F (edges)'s rules: the measurement behind its precision.

C-F (edges) counts a predicted edge as a false positive for three different reasons — an end on no lane,
two lanes that are not connected, a real edge the wrong way round — and the cures differ: the first is
lane geometry (the curves), the others the association head. :func:`edge_outcomes` predicts evenly spaced
frames of every sequence with a method and tallies :class:`~lanegraph.metrics.edges.EdgeOutcomes`.
"""

from __future__ import annotations

import time
from dataclasses import asdict

from lanegraph.experiments.failure_cases import Contender
from lanegraph.metrics.edges import EdgeMetrics, EdgeOutcomes

# Labelled frames per test sequence the tally predicts (evenly spaced): the whole split's mix of roads at a
# fraction of an evaluation's work.
FRAMES_PER_SEQUENCE = 4


def edge_outcomes(contender: Contender, seqs: list, spacing_s: float, frames_per_sequence: int = FRAMES_PER_SEQUENCE,
                  progress: bool = False) -> dict:
    """``contender``'s predictions of ``frames_per_sequence`` labelled frames of each of ``seqs``, every
    predicted edge and kept prediction sorted by outcome: the :class:`EdgeOutcomes` fields, summed, with
    ``eval_s`` (seconds taken)."""
    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
    from lanegraph.inference.predict import predict_dataset
    from lanegraph.models.checkpoint import load_model

    t0 = time.time()
    model, _, _ = load_model(contender.checkpoint)
    ds = LaneGraphDataset(seqs, FrameSampling(contender.past, contender.future, spacing_s=spacing_s),
                          frames_per_sequence=frames_per_sequence)
    metrics, total = EdgeMetrics(), EdgeOutcomes()
    for pred in predict_dataset(model, ds, contender.method, progress=progress, desc=f"edges {contender.label}"):
        total = total + metrics.outcomes(pred.graph, pred.sample.truth())
    return asdict(total) | {"eval_s": round(time.time() - t0, 1)}


def outcome_shares(counts: dict) -> dict[str, float]:
    """Of a tally's predicted edges (not counting those inside one lane, which C-F (edges) ignores), the
    fraction of each outcome, and the fraction of kept predictions within the gate of a lane (``on a lane``)."""
    scored = counts["predicted"] - counts["inside"]
    share = {k: counts[k] / scored if scored else 0.0 for k in ("found", "reversed", "unconnected", "unassigned_end")}
    return share | {"on a lane": counts["kept_assigned"] / counts["kept"] if counts["kept"] else 0.0}
