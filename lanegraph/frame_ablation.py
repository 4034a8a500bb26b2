"""The frame ablation: one checkpoint evaluated with every past × future combination in one pass.

``evaluate_frame_grid`` reads each reference frame once with the largest window (``max_past`` frames
before, ``max_future`` after) and predicts every smaller window from a subset of those frames: the
frames a window of ``p`` past and ``f`` future frames would read are exactly the ones of the largest
window at offsets −p·spacing … +f·spacing (each offset is looked up on its own). For Ours with
``alignment="resample"`` the per-frame work (image encoder, warp into the frame's own BEV, residual
block) is done once per frame and shared by all windows; the outputs equal those of nine separate
``lanegraph eval`` runs (tested) at about half the cost.
"""

from __future__ import annotations

import sys

import torch

from lanegraph.bev_warp import resample_bev
from lanegraph.image_encoder import fit_images_to_model
from lanegraph.lane_graph import LaneGraph
from lanegraph.lane_graph_dataset import FrameSampling, LaneGraphDataset, collate_samples, sample_truth
from lanegraph.stsu_metrics import score_graphs
from lanegraph.temporal_bev_model import TemporalBEVModel, outputs_to_lane_graphs

FRAME_KEYS = ("images", "K", "world_from_ego", "cam_from_ref_ground", "offsets_s")


def window_subset(sample: dict, past: int, future: int, spacing_s: float) -> dict:
    """An uncollated sample (see :class:`~lanegraph.lane_graph_dataset.LaneGraphDataset`) → the same sample
    with only the frames of a window of ``past`` frames before and ``future`` after the reference."""
    offsets = sample["offsets_s"].double() / spacing_s  # multiples of the spacing (within the lookup tolerance)
    keep = [t for t, k in enumerate(offsets.tolist()) if -past - 0.5 < k < future + 0.5]
    out = dict(sample)
    for key in FRAME_KEYS:
        out[key] = sample[key][keep]
    out["ref"] = keep.index(int(sample["ref"]))
    return out


class _SharedFrameMaps:
    """The per-frame BEV maps of one sample's frames for a resample-alignment Ours, computed once."""

    def __init__(self, model: TemporalBEVModel, sample: dict) -> None:
        images, K = fit_images_to_model(sample["images"], sample["K"], model.image_size)  # (T, 3, h, w)
        cam_from_ref = sample["cam_from_ref_ground"]  # (T, 4, 4) float64
        cam_from_own = cam_from_ref[int(sample["ref"])]  # the reference's camera mounting
        t = len(images)
        self.maps, self.masks = model.own_frame_maps(images, K, cam_from_own[None].repeat(t, 1, 1))
        # Reference ground → each frame's own ground, as TemporalBEVModel.frame_maps derives it.
        self.own_from_ref = torch.linalg.inv(cam_from_own.double())[None] @ cam_from_ref.double()
        self.offsets = sample["offsets_s"]
        self.model = model

    def predict(self, sub: dict, sample_id: str) -> LaneGraph:
        idx = [int(torch.nonzero(self.offsets == o)[0]) for o in sub["offsets_s"]]
        bev, mask = resample_bev(self.maps[idx], self.masks[idx], self.own_from_ref[idx], self.model.fov_grid)
        out = self.model.decode(bev[None], mask[None], torch.ones(1, len(idx), dtype=torch.bool))
        return outputs_to_lane_graphs(out, sample_ids=[sample_id])[0]


@torch.no_grad()
def evaluate_frame_grid(model: torch.nn.Module, sequences: list, max_past: int = 2, max_future: int = 2,
                        spacing_s: float = 2.0, progress: bool = False
                        ) -> tuple[dict[tuple[int, int], dict], dict[tuple[int, int], list[LaneGraph]]]:
    """Every labelled frame of ``sequences`` predicted with each window (p, f), p ≤ max_past, f ≤ max_future
    → ({(p, f): STSU's metrics (with the strict variant)}, {(p, f): the predictions}), what
    :func:`~lanegraph.evaluation.evaluate_model` gives for ``past=p, future=f``."""
    from tqdm import tqdm

    model.eval()
    shared = isinstance(model, TemporalBEVModel) and model.alignment == "resample"
    windows = [(p, f) for p in range(max_past + 1) for f in range(max_future + 1)]
    ds = LaneGraphDataset(sequences, FrameSampling(max_past, max_future, spacing_s=spacing_s))
    preds: dict[tuple[int, int], list[LaneGraph]] = {w: [] for w in windows}
    gts = []
    for i in tqdm(range(len(ds)), desc=f"eval p≤{max_past} f≤{max_future}", disable=not progress, file=sys.stderr):
        raw = ds[i]
        frames = _SharedFrameMaps(model, raw) if shared else None
        for p, f in windows:
            sub = window_subset(raw, p, f, spacing_s)
            if frames is not None:
                preds[(p, f)].append(frames.predict(sub, raw["sample_id"]))
            else:
                s = collate_samples([sub])
                out = model(s["images"], s["K"], s["cam_from_ref_ground"], s["frame_mask"], ref=s["ref"])
                preds[(p, f)].append(outputs_to_lane_graphs(out, sample_ids=s["sample_id"])[0])
        gts.append(sample_truth(raw))
    return {w: score_graphs(gts, preds[w]) for w in windows}, preds
