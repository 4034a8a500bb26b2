"""Warping image-plane feature maps onto the ground, into the BEV grid of any reference frame.

This is the first half of the proposed method's temporal aggregation (docs/design.md §1–2): every
frame's features are sampled at the pixels where that frame's camera sees the ground cells of
the *reference* frame's BEV grid, assuming a flat ground (the reference cam-ground plane y = 0).

Convention: ``K`` is the intrinsics of the full image (``image_size`` = (W, H) pixels, pixel
centres at integer (u, v)). A feature map of any size (Hf, Wf) is taken to cover that image
exactly, cell k spanning pixels [k·W/Wf − 0.5, (k+1)·W/Wf − 0.5): the sampling coordinate is
``2(u + 0.5)/W − 1`` for ``grid_sample(align_corners=False)``, whatever the stride. Sampling is
bilinear with zero padding and differentiable in the features, K and the poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from lanegraph.geometry.bev_grid import BEVGrid
from lanegraph.geometry.cam_ground import ego_from_cam_ground
from lanegraph.geometry.rigid_transform import compose, invert_rigid


def cam_from_reference_ground(
    ego_from_cam: np.ndarray, world_from_ego: np.ndarray, world_from_ego_ref: np.ndarray
) -> np.ndarray:
    """(…, 4, 4) from the reference frame's cam-ground frame into each frame's camera.

    ``ego_from_cam`` (4, 4) is the (fixed) mounting, ``world_from_ego`` (…, 4, 4) the poses of the
    frames to warp and ``world_from_ego_ref`` (4, 4) the pose of the reference frame.
    """
    ego_from_cam = np.asarray(ego_from_cam, dtype=np.float64)
    ref_ego_from_ground = ego_from_cam_ground(ego_from_cam)
    return compose(
        invert_rigid(ego_from_cam),
        invert_rigid(np.asarray(world_from_ego, dtype=np.float64)),
        np.asarray(world_from_ego_ref, dtype=np.float64),
        ref_ego_from_ground,
    )


@dataclass(frozen=True)
class VisibilityLimits:
    """Which ground cells count as seen by a frame (besides lying inside its image).

    Attributes:
        min_depth_m: cells closer than this in front of the camera are invisible.
        min_depression_deg: "below the horizon" with a margin: the ray from the camera to the
            cell must point at least this far below the ground plane's horizon. Grazing rays
            turn a tiny pitch error into metres on the ground, so they are masked.
        max_range_m: cells farther than this (on the ground, from the point below the camera)
            are invisible; None for no limit.
    """

    min_depth_m: float = 0.5
    min_depression_deg: float = 1.0
    max_range_m: float | None = None


def bev_sampling_grid(
    K: torch.Tensor,
    image_size: tuple[int, int],
    cam_from_ref_ground: torch.Tensor,
    grid: BEVGrid,
    limits: VisibilityLimits = VisibilityLimits(),
) -> tuple[torch.Tensor, torch.Tensor]:
    """Where each frame sees each BEV cell, and whether it really does.

    Args:
        K: (N, 3, 3) image intrinsics of each frame.
        image_size: (W, H) of the images K belongs to.
        cam_from_ref_ground: (N, 4, 4) reference cam-ground → frame camera.
        grid: BEV grid in the reference cam-ground frame (Y rows × X cols).
        limits: depth, horizon and range limits of visibility.

    Returns:
        sample: (N, Y, X, 2) coordinates for ``grid_sample(align_corners=False)``.
        visible: (N, 1, Y, X) bool — in front of the camera, inside the image, below the horizon,
        within range.
    """
    dtype, device = cam_from_ref_ground.dtype, cam_from_ref_ground.device
    centers = torch.as_tensor(grid.cell_centers(), dtype=dtype, device=device)  # (Y, X, 2)
    x, z = centers[..., 0], centers[..., 1]
    rot = cam_from_ref_ground[:, :3, :3]  # (N, 3, 3)
    trans = cam_from_ref_ground[:, :3, 3]  # (N, 3)
    # Ground points (x, 0, z) in each camera: x·r1 + z·r3 + t.
    pts = (
        x[None, ..., None] * rot[:, None, None, :, 0]
        + z[None, ..., None] * rot[:, None, None, :, 2]
        + trans[:, None, None, :]
    )  # (N, Y, X, 3)
    pix = torch.einsum("nij,nyxj->nyxi", K.to(dtype), pts)  # (N, Y, X, 3)
    depth = pts[..., 2]
    safe_depth = torch.where(depth > 1e-6, pix[..., 2], torch.ones_like(depth))
    u = pix[..., 0] / safe_depth
    v = pix[..., 1] / safe_depth
    width, height = image_size
    sample = torch.stack([2.0 * (u + 0.5) / width - 1.0, 2.0 * (v + 0.5) / height - 1.0], dim=-1)

    # Height of each camera centre above the reference ground plane (whose y axis points down).
    centre_in_ground = -torch.einsum("nji,nj->ni", rot, trans)  # Rᵀ(−t), (N, 3)
    cam_height = -centre_in_ground[:, 1]  # (N,)
    dist = pts.norm(dim=-1)  # camera centre → cell
    sin_depression = cam_height[:, None, None] / dist.clamp_min(1e-6)
    visible = (
        (depth > limits.min_depth_m)
        & (u >= -0.5)
        & (u <= width - 0.5)
        & (v >= -0.5)
        & (v <= height - 0.5)
        & (sin_depression >= math.sin(math.radians(limits.min_depression_deg)))
    )
    if limits.max_range_m is not None:
        ground_range = torch.sqrt((dist**2 - cam_height[:, None, None] ** 2).clamp_min(0.0))
        visible = visible & (ground_range <= limits.max_range_m)  # not in place: exportable to ONNX
    # Invisible cells sample far outside the image, so they read zeros even without the mask.
    sample = torch.where(visible[..., None], sample, torch.full_like(sample, -2.0))
    return sample, visible[:, None]


def warp_to_bev(
    features: torch.Tensor,
    K: torch.Tensor,
    image_size: tuple[int, int],
    cam_from_ref_ground: torch.Tensor,
    grid: BEVGrid,
    limits: VisibilityLimits = VisibilityLimits(),
) -> tuple[torch.Tensor, torch.Tensor]:
    """Warp feature maps (N, C, Hf, Wf) of N frames into a reference BEV grid.

    Args as :func:`bev_sampling_grid`; N is typically B·T (batch × frames).

    Returns:
        bev: (N, C, Y, X) features, zero where the frame does not see the ground.
        mask: (N, 1, Y, X) float visibility mask (1 = seen).
    """
    if features.dim() != 4:
        raise ValueError(f"features: expected (N, C, Hf, Wf), got shape {tuple(features.shape)}")
    n = features.shape[0]
    # Not while tracing (ONNX export): shapes are traced values there, and the export's are fixed.
    if not torch.jit.is_tracing() and (K.shape != (n, 3, 3) or cam_from_ref_ground.shape != (n, 4, 4)):
        raise ValueError(
            f"expected K (N, 3, 3) and cam_from_ref_ground (N, 4, 4) with N = {n}, got "
            f"{tuple(K.shape)} and {tuple(cam_from_ref_ground.shape)}"
        )
    # Geometry and sampling in float32 (at least) whatever the features' precision: in bfloat16 a pixel
    # coordinate of 400 is only known to ±2 pixels. The result is float32; later layers cast as they need.
    # Autocast would run the einsums in bfloat16 even on float32 inputs: off for this part.
    geo = torch.promote_types(cam_from_ref_ground.dtype, torch.float32)
    with torch.autocast(features.device.type, enabled=False):
        sample, visible = bev_sampling_grid(K.to(geo), image_size, cam_from_ref_ground.to(geo), grid, limits)
        feats = features.to(torch.promote_types(features.dtype, torch.float32))
        mask = visible.to(feats.dtype)
        bev = F.grid_sample(feats, sample.to(feats.dtype), mode="bilinear", padding_mode="zeros", align_corners=False)
        return bev * mask, mask


def resample_sampling_grid(src_from_dst_ground: torch.Tensor, grid: BEVGrid, dtype: torch.dtype,
                           device: torch.device | str | None = None) -> torch.Tensor:
    """Where each cell of ``grid`` in the destination frame lies on the source frame's ``grid``:
    (N, 4, 4) destination cam-ground → source cam-ground → ``grid_sample``'s (N, Y, X, 2) in [-1, 1], as
    ``dtype`` on ``device`` (the transform's when None).

    The points are computed in the transform's precision (float64 where the caller keeps it so): then
    two ways of deriving the same transform in float64 sample the same points, and masks thresholded at
    0.5 do not flip at their edges (what makes streaming outputs equal recomputed ones).
    """
    geo = torch.promote_types(src_from_dst_ground.dtype, dtype)
    device = src_from_dst_ground.device if device is None else device
    centers = torch.as_tensor(grid.cell_centers(), dtype=geo, device=device)  # (Y, X, 2)
    rot = src_from_dst_ground[:, :3, :3].to(device, geo)
    trans = src_from_dst_ground[:, :3, 3].to(device, geo)
    x, z = centers[..., 0], centers[..., 1]
    pts = (x[None, ..., None] * rot[:, None, None, :, 0] + z[None, ..., None] * rot[:, None, None, :, 2]
           + trans[:, None, None, :])  # (N, Y, X, 3) ground points (x, 0, z) in the source frame
    return (2.0 * grid.normalized_from_metric(pts[..., [0, 2]]) - 1.0).to(dtype)


def resample_bev(
    bev: torch.Tensor, mask: torch.Tensor, src_from_dst_ground: torch.Tensor, grid: BEVGrid
) -> tuple[torch.Tensor, torch.Tensor]:
    """BEV maps on ``grid`` in each frame's own cam-ground frame → the same grid in another frame's.

    Args:
        bev: (N, C, Y, X) maps, each on ``grid`` laid in its source cam-ground frame.
        mask: (N, 1, Y, X) their visibility (1 = seen).
        src_from_dst_ground: (N, 4, 4) destination cam-ground → source cam-ground (rigid; the
            out-of-plane part only tilts the sampled points a little: both frames are ground planes).
        grid: the BEV grid (same extent and resolution in both frames).

    Returns:
        bev (N, C, Y, X) in the destination frame, zero where no source cell was seen, and the
        mask (N, 1, Y, X), 1 where the bilinearly resampled source mask exceeds 0.5.
    """
    n = bev.shape[0]
    # Not while tracing (ONNX export): shapes are traced values there, and the export's are fixed.
    if not torch.jit.is_tracing() and (mask.shape[0] != n or src_from_dst_ground.shape != (n, 4, 4)):
        raise ValueError(f"expected mask (N, 1, Y, X) and src_from_dst_ground (N, 4, 4) with N = {n}, got "
                         f"{tuple(mask.shape)} and {tuple(src_from_dst_ground.shape)}")
    # In float32 at least and outside autocast, as the warp (see warp_to_bev).
    with torch.autocast(bev.device.type, enabled=False):
        dtype = torch.promote_types(bev.dtype, torch.float32)
        sample = resample_sampling_grid(src_from_dst_ground, grid, dtype, bev.device)
        out = F.grid_sample(bev.to(dtype), sample, mode="bilinear", padding_mode="zeros", align_corners=False)
        seen = F.grid_sample(mask.to(dtype), sample, mode="bilinear", padding_mode="zeros", align_corners=False)
        m = (seen > 0.5).to(dtype)
        return out * m, m
