"""The typed sample and batch every model, loop and benchmark reads (docs/design.md §2).

A :class:`Sample` is one labelled (or, for prediction, unlabelled) reference frame with the frames
around it, as :class:`~lanegraph.data.dataset.LaneGraphDataset` gives it. A :class:`Batch` is
samples collated for a model: frames padded to the longest window, with ``frame_mask`` marking the
real ones; per-sample ground truth of different sizes stays in lists.

Frames: poses are ``world_from_ego`` (the dataset's world frame); ``cam_from_ref_ground`` maps the
reference frame's cam-ground BEV frame into each frame's camera (OpenCV axes), float64 so that the
model's sampling points equal those a streaming predictor derives from the poses. Ground truth is
in the reference frame's cam-ground BEV, metres.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
import torch

from lanegraph.graph.lane_graph import LaneGraph

# Per-frame tensors (leading axis T): what a window subset or padding touches.
_FRAME_FIELDS = ("images", "K", "world_from_ego", "cam_from_ref_ground", "offsets_s")


@dataclass
class Sample:
    """One reference frame with its past and future frames (T frames in time order).

    Attributes:
        images: (T, 3, H, W) uint8 RGB.
        K: (T, 3, 3) float32 intrinsics of each frame (pixels of ``images``).
        ego_from_cam: (4, 4) float32, the camera's mounting.
        world_from_ego: (T, 4, 4) float64 ego poses.
        cam_from_ref_ground: (T, 4, 4) float64, reference cam-ground → each frame's camera.
        offsets_s: (T,) float32 frame times relative to the reference (0 at ``ref``).
        ref: the reference frame's place in T.
        control_points: (G, 3, 2) float32 ground-truth Bezier control points (x, z) in metres.
        adjacency: (G, G) bool, lane i's end connects to lane j's start.
        centerlines: (Y, X) uint8 raster of the ground truth on the target grid.
        sample_id: ``"<sequence>/<frame index>"``.
        missing: requested frames that the sequence does not have (the window is shorter).
        labelled: False when the reference frame has no label (prediction only; the truth is empty).
    """

    images: torch.Tensor
    K: torch.Tensor
    ego_from_cam: torch.Tensor
    world_from_ego: torch.Tensor
    cam_from_ref_ground: torch.Tensor
    offsets_s: torch.Tensor
    ref: int
    control_points: torch.Tensor
    adjacency: torch.Tensor
    centerlines: torch.Tensor
    sample_id: str
    missing: int = 0
    labelled: bool = True

    @property
    def n_frames(self) -> int:
        return int(self.images.shape[0])

    def truth(self) -> LaneGraph:
        """The ground truth as a LaneGraph (lanes, edges and sample_id; reference cam-ground BEV, metres)."""
        return LaneGraph(self.control_points.cpu().double().numpy(),
                         edges=torch.nonzero(self.adjacency.cpu()).numpy(), sample_id=self.sample_id)

    def reference_image(self) -> np.ndarray:
        """The reference frame's image, (H, W, 3) uint8 RGB."""
        return self.images[self.ref].permute(1, 2, 0).numpy()

    def with_frames(self, keep: list[int]) -> "Sample":
        """The same sample with only the frames at places ``keep`` (which must include the reference)."""
        if self.ref not in keep:
            raise ValueError(f"with_frames: the reference (place {self.ref}) must be kept, got {keep}")
        picked = {name: getattr(self, name)[keep] for name in _FRAME_FIELDS}
        return replace(self, **picked, ref=keep.index(self.ref))


@dataclass
class Batch:
    """B samples collated for a model; T is the longest window, shorter ones padded.

    Attributes:
        images: (B, T, 3, H, W) uint8 (padding frames are zeros).
        K: (B, T, 3, 3) float32.
        ego_from_cam: (B, 4, 4) float32.
        world_from_ego: (B, T, 4, 4) float64.
        cam_from_ref_ground: (B, T, 4, 4) float64.
        offsets_s: (B, T) float32.
        frame_mask: (B, T) bool, True for real frames; None means all are real.
        ref: (B,) int64, each sample's reference place in T.
        centerlines: (B, Y, X) uint8.
        control_points: B tensors (G_b, 3, 2); adjacency: B tensors (G_b, G_b) bool.
        sample_id, missing, labelled: one per sample, as in :class:`Sample`.
    """

    images: torch.Tensor
    K: torch.Tensor
    ego_from_cam: torch.Tensor
    world_from_ego: torch.Tensor
    cam_from_ref_ground: torch.Tensor
    offsets_s: torch.Tensor
    frame_mask: torch.Tensor | None
    ref: torch.Tensor
    centerlines: torch.Tensor
    control_points: list[torch.Tensor]
    adjacency: list[torch.Tensor]
    sample_id: list[str]
    missing: list[int]
    labelled: list[bool]

    def __len__(self) -> int:
        return int(self.images.shape[0])

    def to(self, device: torch.device | str) -> "Batch":
        """The batch with every tensor (and every tensor in a list) on ``device``."""
        moved = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, torch.Tensor):
                moved[f.name] = v.to(device, non_blocking=True)
            elif isinstance(v, list) and v and isinstance(v[0], torch.Tensor):
                moved[f.name] = [x.to(device, non_blocking=True) for x in v]
        return replace(self, **moved)


def collate_samples(samples: list[Sample]) -> Batch:
    """Samples with any numbers of frames → a Batch: T padded to the largest, ``frame_mask`` marks real frames.

    Padding repeats a sample's last frame's geometry (so every matrix stays invertible) with black images.
    """
    if not samples:
        raise ValueError("collate_samples: no samples")
    t_max = max(s.n_frames for s in samples)
    padded: dict[str, torch.Tensor] = {}
    for name in _FRAME_FIELDS:
        rows = []
        for s in samples:
            x = getattr(s, name)
            pad = t_max - x.shape[0]
            if pad:
                filler = x[-1:].repeat((pad,) + (1,) * (x.dim() - 1))
                x = torch.cat([x, torch.zeros_like(filler) if name == "images" else filler])
            rows.append(x)
        padded[name] = torch.stack(rows)
    return Batch(
        **padded,
        frame_mask=torch.tensor([[t < s.n_frames for t in range(t_max)] for s in samples]),
        ego_from_cam=torch.stack([s.ego_from_cam for s in samples]),
        ref=torch.tensor([s.ref for s in samples]),
        centerlines=torch.stack([s.centerlines for s in samples]),
        control_points=[s.control_points for s in samples],
        adjacency=[s.adjacency for s in samples],
        sample_id=[s.sample_id for s in samples],
        missing=[s.missing for s in samples],
        labelled=[s.labelled for s in samples],
    )
