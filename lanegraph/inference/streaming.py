"""Online use: frames pushed one at a time, one backbone pass per frame whatever the window.

:class:`StreamingPredictor` keeps, per frame, the model's own-BEV map (image encoder → ground warp
into the frame's own cam-ground BEV → residual block, :meth:`TemporalBEVModel.own_frame_maps`) and
its pose. An output for a reference frame re-aligns the cached maps of the frames it uses into the
reference's BEV and takes their maximum frame by frame (:meth:`TemporalBEVModel.align_and_aggregate`: the
numbers of the model's forward, without stacking the window), then decodes — the same computation as the
model's forward with ``alignment="resample"``, so the outputs are the recomputed ones. Causal use (``future=0``) gives
the graph of the newest frame; with ``future = L`` the graph of the frame L spacings back.
Memory: only the frames the window can still use are kept.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import torch

from lanegraph.errors import InputError
from lanegraph.geometry.bev_warp import cam_from_reference_ground
from lanegraph.geometry.cam_ground import cam_from_cam_ground
from lanegraph.geometry.camera import Camera
from lanegraph.geometry.rigid_transform import check_rigid
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.models.decoding import outputs_to_lane_graphs
from lanegraph.models.image_encoder import fit_images_to_model
from lanegraph.models.temporal_bev import TemporalBEVModel


@dataclass
class _Frame:
    timestamp_s: float
    world_from_ego: np.ndarray
    bev: torch.Tensor  # (1, C, Y, X) in the frame's own cam-ground BEV
    mask: torch.Tensor  # (1, 1, Y, X)


class StreamingPredictor:
    """Lane graphs of a video, one frame at a time.

    Args:
        model: an Ours model built with ``alignment="resample"`` (the per-frame work must not depend
            on the reference frame to be cached).
        camera: the video's camera (K for its image size, ``ego_from_cam``).
        past, future: frames before and after the reference, ``spacing_s`` apart (the nearest frame
            within 0.6 × the frame interval; missing ones are left out, as in evaluation).
    """

    def __init__(self, model: TemporalBEVModel, camera: Camera, past: int = 1, future: int = 0,
                 spacing_s: float = 2.0) -> None:
        if getattr(model, "alignment", None) != "resample":
            raise InputError("streaming needs an Ours model with alignment=resample (its per-frame maps can be "
                             "cached); this checkpoint recomputes every frame for every output")
        if past < 0 or future < 0 or spacing_s <= 0:
            raise InputError("past and future must be >= 0 and spacing_s > 0")
        self.model, self.camera = model.eval(), camera
        self.past, self.future, self.spacing_s = past, future, spacing_s
        # Geometry stays float64 (as a recompute given float64 poses keeps it): the same sampling points.
        self._cam_from_ground = torch.from_numpy(cam_from_cam_ground(camera))
        self._frames: deque[_Frame] = deque()
        self._dt: float | None = None
        self.backbone_passes = 0

    @property
    def cached_frames(self) -> int:
        return len(self._frames)

    @torch.no_grad()
    def push(self, image: np.ndarray, timestamp_s: float, world_from_ego: np.ndarray) -> LaneGraph | None:
        """Add a frame (H, W, 3) uint8 RGB; return the graph of the reference it completes (None until one is)."""
        if image.shape[:2] != (self.camera.height, self.camera.width) or image.ndim != 3:
            raise InputError(f"frame at t = {timestamp_s}: image is {image.shape[1]}x{image.shape[0]}, the camera "
                             f"says {self.camera.width}x{self.camera.height}")
        pose = check_rigid(np.asarray(world_from_ego, dtype=np.float64), f"frame at t = {timestamp_s}: world_from_ego")
        if self._frames and timestamp_s <= self._frames[-1].timestamp_s:
            raise InputError(f"frame at t = {timestamp_s}: timestamps must increase (last {self._frames[-1].timestamp_s})")
        if self._frames:
            gap = timestamp_s - self._frames[-1].timestamp_s
            self._dt = gap if self._dt is None else min(self._dt, gap)
        img = torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))[None]
        K = torch.from_numpy(self.camera.K).float()[None]
        img, K = fit_images_to_model(img, K, self.model.image_size)
        bev, mask = self.model.own_frame_maps(img, K, self._cam_from_ground[None])
        self.backbone_passes += 1
        self._frames.append(_Frame(float(timestamp_s), pose, bev, mask))
        # Keep only what a later output can use: the reference's past frames reach back past·spacing from it.
        horizon = timestamp_s - (self.past + self.future) * self.spacing_s - 0.6 * (self._dt or 0.0) - 1e-6
        while self._frames and self._frames[0].timestamp_s < horizon:
            self._frames.popleft()
        ref_time = timestamp_s - self.future * self.spacing_s
        return self.output_at(ref_time)

    def _nearest(self, t: float) -> _Frame | None:
        tol = 0.6 * self._dt if self._dt else 1e-6
        best = min(self._frames, key=lambda f: abs(f.timestamp_s - t), default=None)
        return best if best is not None and abs(best.timestamp_s - t) <= tol else None

    @torch.no_grad()
    def output_at(self, ref_time_s: float) -> LaneGraph | None:
        """The graph of the cached frame nearest ``ref_time_s`` from the frames around it (None if not cached)."""
        ref = self._nearest(ref_time_s)
        if ref is None:
            return None
        chosen: list[_Frame] = []
        for k in list(range(-self.past, 0)) + [0] + list(range(1, self.future + 1)):
            f = ref if k == 0 else self._nearest(ref.timestamp_s + k * self.spacing_s)
            if f is not None and all(f is not c for c in chosen):  # a frame counts once (as recompute does)
                chosen.append(f)
        # The geometry a dataset sample of these frames carries, re-aligned by the model's own method:
        # the same numbers as the model's forward on those frames.
        cam_from_ref = cam_from_reference_ground(self.camera.ego_from_cam, np.stack([f.world_from_ego for f in chosen]),
                                                 ref.world_from_ego)
        ref_place = next(k for k, f in enumerate(chosen) if f is ref)
        bev, count = self.model.align_and_aggregate([f.bev for f in chosen], [f.mask for f in chosen],
                                                    torch.from_numpy(cam_from_ref)[None], ref_place)
        out = self.model.decode_aggregated(bev, count)
        graph = outputs_to_lane_graphs(out)[0]
        graph.extras["timestamp_s"] = ref.timestamp_s
        return graph
