"""The frame ablation: one checkpoint evaluated with every past × future combination in one pass.

``evaluate_frame_grid`` reads each reference frame once with the largest window (``max_past`` frames
before, ``max_future`` after) and predicts every smaller window from a subset of those frames: the
frames a window of ``p`` past and ``f`` future frames would read are exactly the ones of the largest
window at offsets −p·spacing … +f·spacing (each offset is looked up on its own). For Ours with
``alignment="resample"`` the per-frame work (image encoder, warp into the frame's own BEV, residual
block) is done once per frame and shared by all windows — and by the samples whose windows hold the same
frame (a frame's own map depends only on the image and the camera mounting) — so that each frame is
encoded once instead of once per window and sample; the outputs equal those of nine separate
``lanegraph eval`` runs (tested).
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

from lanegraph.atomic_files import atomic_write_text
from lanegraph.data.batch import Sample, collate_samples
from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.inference.predict import predict_batch
from lanegraph.metrics.score import score_graphs
from lanegraph.models.decoding import outputs_to_lane_graphs
from lanegraph.models.image_encoder import fit_images_to_model
from lanegraph.models.temporal_bev import TemporalBEVModel


def window_frames(sample: Sample, past: int, future: int, spacing_s: float) -> list[int]:
    """The places, among a sample's frames, of the frames of a window of ``past`` frames before and
    ``future`` after the reference."""
    offsets = sample.offsets_s.double() / spacing_s  # multiples of the spacing (within the lookup tolerance)
    return [t for t, k in enumerate(offsets.tolist()) if -past - 0.5 < k < future + 0.5]


def window_subset(sample: Sample, past: int, future: int, spacing_s: float) -> Sample:
    """A sample → the same sample with only the frames of a window (see :func:`window_frames`)."""
    return sample.with_frames(window_frames(sample, past, future, spacing_s))


class OwnFrameMaps:
    """A resample-alignment Ours' per-frame maps (each frame in its own BEV) of one sequence at a time,
    kept while its samples pass: at 2 s spacing a frame is the reference of one sample and a neighbour in
    up to four others, and its own map is the same in all of them (it depends on the image, K and the
    camera mounting, which is each sample's reference entry of ``cam_from_ref_ground``).

    A map is reused only where the mounting agrees to 1e-9 with the one it was made with (the mounting
    comes out of pose products, equal up to rounding); otherwise it is recomputed. Kept in memory for one
    sequence: (C, Y, X) floats per frame.
    """

    def __init__(self, model: TemporalBEVModel) -> None:
        self.model, self.sequence = model, None
        self.maps: dict[int, tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = {}  # position → (map, mask, mounting)
        self.encoded = 0  # frames encoded so far (for tests and the progress bar)

    def __call__(self, sample: Sample, sequence: int, positions: list[int]) -> tuple[torch.Tensor, torch.Tensor]:
        """The maps (T, C, Y, X) and masks (T, 1, Y, X) of ``sample``'s frames, at ``positions`` in ``sequence``."""
        if sequence != self.sequence:
            self.sequence, self.maps = sequence, {}
        mounting = self.model.camera_mounting(sample.cam_from_ref_ground[None], torch.tensor([sample.ref]))  # (1, 4, 4)
        todo = [t for t, pos in enumerate(positions) if pos not in self.maps
                or not torch.allclose(self.maps[pos][2], mounting[0], rtol=0.0, atol=1e-9)]
        if todo:
            images, K = fit_images_to_model(sample.images[todo], sample.K[todo], self.model.image_size)  # (n, 3, h, w)
            maps, masks = self.model.own_frame_maps(images, K, mounting.repeat(len(todo), 1, 1))
            for k, t in enumerate(todo):
                self.maps[positions[t]] = (maps[k:k + 1], masks[k:k + 1], mounting[0])
            self.encoded += len(todo)
        return (torch.cat([self.maps[pos][0] for pos in positions]), torch.cat([self.maps[pos][1] for pos in positions]))


# What a sample's prediction is kept as between runs (``partial``): only what the metrics read. Every
# counter (STSU's, the strict variant, C-F (edges), edge AP, stability) looks at lanes with existence > 0.3
# only; edge AP ranks every pair among them whatever its probability, so all their pairs are kept
# (self-pairs too, as STSU's C-F counts them).
KEPT_EXISTENCE = 0.3


def scored_part(graph: LaneGraph) -> LaneGraph:
    """The part of a predicted graph that the metrics read (see :data:`KEPT_EXISTENCE`)."""
    return graph.thresholded(KEPT_EXISTENCE)


@torch.no_grad()
def evaluate_frame_grid(model: torch.nn.Module, sequences: list, max_past: int = 2, max_future: int = 2,
                        spacing_s: float = 2.0, progress: bool = False, per_sequence: bool = False,
                        windows: list[tuple[int, int]] | None = None, partial: Path | None = None,
                        identity: dict | None = None
                        ) -> tuple[dict[tuple[int, int], dict], dict[tuple[int, int], list[LaneGraph]]]:
    """Every labelled frame of ``sequences`` predicted with each window (p, f), p ≤ max_past, f ≤ max_future
    (or only ``windows``, each within those) → ({(p, f): STSU's metrics (with the strict variant)},
    {(p, f): the predictions}), what :func:`~lanegraph.inference.evaluate.evaluate_model` gives for
    ``past=p, future=f`` (and ``per_sequence``).

    ``partial``: a folder where each finished sequence's predictions (:func:`scored_part`) and ground truth
    are kept, so that an interrupted evaluation goes on from the first unfinished sequence; ``identity``
    (e.g. the checkpoint's step) is kept with them, and a folder made for another identity, windows or
    spacing is emptied and started over. The metrics are the same either way (tested); each window's
    entry then also says ``"earlier_s"``, the seconds earlier runs spent predicting the sequences reused.
    """
    import time

    from tqdm import tqdm

    model.eval()
    shared = isinstance(model, TemporalBEVModel) and model.alignment == "resample"
    if windows is None:
        windows = [(p, f) for p in range(max_past + 1) for f in range(max_future + 1)]
    outside = [w for w in windows if not (0 <= w[0] <= max_past and 0 <= w[1] <= max_future)]
    if outside:
        raise ValueError(f"windows: {outside} lie outside past ≤ {max_past}, future ≤ {max_future}")
    ds = LaneGraphDataset(sequences, FrameSampling(max_past, max_future, spacing_s=spacing_s))
    own_maps = OwnFrameMaps(model) if shared else None
    kept = _PartialGrid(partial, {"windows": [list(w) for w in windows], "max_past": max_past, "max_future": max_future,
                                  "spacing_s": spacing_s, "identity": identity or {}}) if partial else None
    preds: dict[tuple[int, int], list[LaneGraph]] = {w: [] for w in windows}
    gts = []
    by_sequence: dict[int, list[int]] = {}
    for i, (si, _) in enumerate(ds.index):
        by_sequence.setdefault(si, []).append(i)
    bar = tqdm(total=len(ds), desc=f"eval p≤{max_past} f≤{max_future}", disable=not progress, file=sys.stderr)
    earlier_s = 0.0
    for si, items in by_sequence.items():
        name = ds.sequences[si].name
        done = kept.read(si, name, windows, len(items)) if kept else None
        if done is not None:  # finished by an earlier run
            gts += done[0]
            for w in windows:
                preds[w] += done[1][w]
            earlier_s += done[2]
            bar.update(len(items))
            continue
        t0 = time.time()
        seq_gts, seq_preds = [], {w: [] for w in windows}
        for i in items:
            raw = ds[i]
            own = own_maps(raw, si, ds.frame_positions(i)[0]) if shared else None
            for p, f in windows:
                seq_preds[(p, f)].append(_predict_window(model, raw, own, p, f, spacing_s))
            seq_gts.append(raw.truth())
            bar.update(1)
        if kept:
            kept.write(si, name, seq_gts, seq_preds, time.time() - t0)
        gts += seq_gts
        for w in windows:
            preds[w] += seq_preds[w]
    bar.close()
    from lanegraph.inference.evaluate import prediction_stability

    return {w: score_graphs(gts, preds[w], per_sequence=per_sequence) | {"stability": prediction_stability(ds, preds[w])}
            | ({"earlier_s": round(earlier_s, 1)} if kept else {}) for w in windows}, preds


def _predict_window(model: torch.nn.Module, raw: Sample, own, past: int, future: int, spacing_s: float) -> LaneGraph:
    """One sample's prediction with a window of ``past`` and ``future`` frames, from the per-frame maps of
    its frames (``own``) where the model shares them, else by predicting the window's subset afresh."""
    if own is None:
        return predict_batch(model, collate_samples([window_subset(raw, past, future, spacing_s)]))[0]
    keep = window_frames(raw, past, future, spacing_s)
    bev, mask = model.align_own_maps(own[0][keep], own[1][keep], raw.cam_from_ref_ground[keep][None],
                                     torch.tensor([keep.index(raw.ref)]))
    out = model.decode(bev[None], mask[None], torch.ones(1, len(keep), dtype=torch.bool))
    return outputs_to_lane_graphs(out, sample_ids=[raw.sample_id])[0]


class _PartialGrid:
    """The finished sequences of an interrupted :func:`evaluate_frame_grid`: ``meta.json`` (what they were
    made with) and one ``NNNN.json`` per sequence, each written atomically once the sequence is done."""

    def __init__(self, folder: Path, meta: dict) -> None:
        import json
        import shutil

        self.folder = Path(folder)
        was = self.folder / "meta.json"
        if was.exists() and json.loads(was.read_text(encoding="utf-8")) != meta:
            print(f"lanegraph: {self.folder}: an evaluation of another checkpoint or windows: starting over",
                  file=sys.stderr)
            shutil.rmtree(self.folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        if not was.exists():
            atomic_write_text(was, json.dumps(meta) + "\n")

    def read(self, si: int, name: str, windows: list, samples: int):
        """(ground truths, {window: predictions}, seconds it took) of sequence ``si`` if it was finished, else None."""
        import json

        path = self.folder / f"{si:04d}.json"
        if not path.exists():
            return None
        data = json.loads(path.read_text(encoding="utf-8"))
        if data["sequence"] != name or len(data["gt"]) != samples:
            return None  # another split or order of sequences: predicted again
        gts = [LaneGraph.from_dict(g, str(path)) for g in data["gt"]]
        return (gts, {w: [LaneGraph.from_dict(g, str(path)) for g in data["pred"][f"{w[0]},{w[1]}"]] for w in windows},
                float(data["seconds"]))

    def write(self, si: int, name: str, gts: list[LaneGraph], preds: dict, seconds: float) -> None:
        import json

        data = {"sequence": name, "seconds": round(seconds, 2), "gt": [g.to_dict() for g in gts],
                "pred": {f"{p},{f}": [scored_part(g).to_dict() for g in graphs] for (p, f), graphs in preds.items()}}
        atomic_write_text(self.folder / f"{si:04d}.json", json.dumps(data, separators=(",", ":")) + "\n")
