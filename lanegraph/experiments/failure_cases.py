"""Where one method trails another most, as pictures: the cases to look at before explaining a number.

For each kind of road (city grid, corridor, roundabout) the test sequence where method A's M-F falls
furthest below method B's (from the evaluations' per-sequence counters), and in it the frame where A's own
M-F falls furthest below B's. Both methods' predictions of that frame are drawn side by side, each as the
camera image with the decided graph projected beside its BEV plot with the ground truth in grey.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

LAYOUTS = ("grid", "corridor", "roundabout")


@dataclass(frozen=True)
class Contender:
    """One method as the picture runs it: its label, checkpoint, frame window and way of predicting."""

    label: str
    checkpoint: str
    past: int
    future: int
    method: str = "model"


@dataclass(frozen=True)
class FailureCase:
    """A sequence where A trails B most for its kind of road, and the frame of it where A trails most."""

    layout: str
    sequence: str
    sequence_m_f: tuple[float, float]  # (A, B) over the whole sequence, from the evaluations
    sample_id: str = ""
    frame_m_f: tuple[float, float] = (0.0, 0.0)  # (A, B) on that frame alone


def worst_sequences(a: dict[str, float], b: dict[str, float], kinds: dict[str, dict]) -> list[FailureCase]:
    """Per layout of :data:`LAYOUTS` that has sequences in both ``a`` and ``b`` ({sequence: M-F}), the one
    with the lowest a − b (ties: the first name), with its two M-F."""
    cases = []
    for layout in LAYOUTS:
        names = sorted(n for n, k in kinds.items() if k["layout"] == layout and n in a and n in b)
        if names:
            worst = min(names, key=lambda n: a[n] - b[n])
            cases.append(FailureCase(layout, worst, (a[worst], b[worst])))
    return cases


def _frame_scores(contender: Contender, seq, spacing_s: float) -> tuple[list, list[float]]:
    """Every labelled frame of ``seq`` predicted by ``contender``: ([(sample, graph)], [its M-F])."""
    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
    from lanegraph.inference.predict import predict_dataset
    from lanegraph.metrics.stsu import STSUMetrics
    from lanegraph.models.checkpoint import load_model

    model, _, _ = load_model(contender.checkpoint)
    ds = LaneGraphDataset([seq], FrameSampling(contender.past, contender.future, spacing_s=spacing_s))
    preds, scores = [], []
    for pred in predict_dataset(model, ds, contender.method):
        metrics = STSUMetrics()
        metrics.update(pred.graph, pred.sample.truth())
        preds.append((pred.sample, pred.graph))
        scores.append(metrics.compute()["M-F"])
    return preds, scores


def failure_picture(cases: list[FailureCase], seqs: dict, a: Contender, b: Contender, spacing_s: float,
                    path: str | Path) -> list[FailureCase]:
    """Draw each case's worst frame (A beside B, one row per case) into ``path`` (PNG); returns the cases with
    that frame and its two M-F filled in. ``seqs`` maps a sequence name to the sequence."""
    from lanegraph.viz.prediction_picture import prediction_picture, write_picture

    rows, done = [], []
    for case in cases:
        seq = seqs[case.sequence]
        (preds_a, m_a), (preds_b, m_b) = _frame_scores(a, seq, spacing_s), _frame_scores(b, seq, spacing_s)
        i = int(np.argmin(np.subtract(m_a, m_b)))  # the first of equal deficits
        pictures = []
        for (sample, graph), m, who in ((preds_a[i], m_a[i], a), (preds_b[i], m_b[i], b)):
            title = f"{who.label}: M-F {100 * m:.1f} %"  # the road and the frame are in the document's table
            pictures.append(prediction_picture(sample.reference_image(), seq.camera, graph, sample.truth(), title))
        rows.append(_side_by_side(pictures))
        done.append(FailureCase(case.layout, case.sequence, case.sequence_m_f, preds_a[i][0].sample_id, (m_a[i], m_b[i])))
    if rows:
        width = max(r.shape[1] for r in rows)
        write_picture(path, np.vstack([np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0)), constant_values=255)
                                       for r in rows]))
    return done


def _side_by_side(pictures: list[np.ndarray]) -> np.ndarray:
    """RGB pictures in a row, the shorter padded white at the bottom, a white gap of 12 px between them."""
    height = max(p.shape[0] for p in pictures)
    padded = [np.pad(p, ((0, height - p.shape[0]), (0, 0), (0, 0)), constant_values=255) for p in pictures]
    gap = np.full((height, 12, 3), 255, np.uint8)
    parts = []
    for k, picture in enumerate(padded):
        parts += [gap, picture] if k else [picture]
    return np.hstack(parts)


def case_record(case: FailureCase) -> dict:
    """A case as JSON-ready values (for the benchmark's record)."""
    return asdict(case)
