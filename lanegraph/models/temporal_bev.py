"""Ours: early temporal aggregation in BEV (docs/design.md §1–2), for any number of frames at any offsets.

Per frame: image encoder → ground warp into the reference frame's FOV grid (with its visibility
mask) → a residual block. Over frames: element-wise max (or mean) of the visible cells. Then a BEV
CNN (max-pool + residual stages), a DETR transformer with learnt queries and a 2-D sine positional
embedding, and the shared lane heads. The same weights serve one frame or many.

``alignment="resample"`` changes the order of the per-frame work: the features are warped into the
frame's *own* BEV and the residual block runs there; only then are the maps resampled into the
reference BEV. The per-frame part then depends on nothing but the frame itself, so a streaming
predictor computes it once per frame and re-aligns cached maps for every output (the paper's
order, ``"warp"``, recomputes every frame for every reference).

Padding frames of a batch (``frame_mask`` False) never reach the per-frame work: their maps and
masks are zeros, so black images do not enter the image encoder's (or the residual block's) batch
statistics in training. ``mask_unseen`` keeps the BEV tokens that no frame saw (visibility count 0
on the token grid) out of the transformer's attention as keys (a sample with no seen token masks none).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from lanegraph.geometry.bev_grid import BEVGrid
from lanegraph.geometry.bev_warp import VisibilityLimits, resample_bev, resample_sampling_grid, warp_to_bev
from lanegraph.models.heads import LaneHeads
from lanegraph.models.image_encoder import ImageEncoder, fit_images_to_model
from lanegraph.models.positional_encoding import sine_embedding_2d
from lanegraph.models.transformer import LaneTransformer


class ResidualBlock(nn.Module):
    def __init__(self, channels: int, stride: int = 1, out_channels: int | None = None) -> None:
        super().__init__()
        out = out_channels or channels
        self.body = nn.Sequential(
            nn.Conv2d(channels, out, 3, stride, 1, bias=False), nn.BatchNorm2d(out), nn.ReLU(),
            nn.Conv2d(out, out, 3, 1, 1, bias=False), nn.BatchNorm2d(out))
        self.skip = (nn.Identity() if stride == 1 and out == channels
                     else nn.Sequential(nn.Conv2d(channels, out, 1, stride, bias=False), nn.BatchNorm2d(out)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.body(x) + self.skip(x))


def default_model_fov_grid(resolution_m: float = 0.5) -> BEVGrid:
    """The model's warp grid: the target area plus 10 m to the sides and beyond, down to z = 0."""
    return BEVGrid((-35.0, 35.0), (0.0, 60.0), resolution_m)


class TemporalBEVModel(nn.Module):
    """Frames → lane graph of the reference frame.

    forward(images (B, T, 3, H, W) float in [0, 1], K (B, T, 3, 3), cam_from_ref_ground (B, T, 4, 4),
    frame_mask (B, T) bool or None) → heads of the last decoder layer (see
    :class:`~lanegraph.models.heads.LaneHeads`) plus ``aux``: the heads of the earlier layers, and
    ``bev_visibility`` (B, 1, Y, X): how many frames saw each cell.

    ``mask_unseen``: the BEV tokens no frame saw are masked out of the transformer encoder's
    self-attention and the decoder's cross-attention (key padding mask); off, every token attends.
    """

    def __init__(
        self, image_size: tuple[int, int] = (800, 448), backbone: str = "resnet18", weights: str = "none",
        feature_channels: int = 128, output_stride: int = 8, fov_grid: BEVGrid | None = None,
        aggregation: str = "max", d_model: int = 256, n_heads: int = 4, ffn_dim: int = 512, n_encoder: int = 4,
        n_decoder: int = 4, n_queries: int = 100, dropout: float = 0.1, neck_dropout: float = 0.5, bev_downsample: int = 4,
        visibility: VisibilityLimits = VisibilityLimits(min_depth_m=0.5, min_depression_deg=1.0, max_range_m=70.0),
        alignment: str = "warp", mask_unseen: bool = False,
    ) -> None:
        super().__init__()
        if aggregation not in ("max", "mean"):
            raise ValueError(f"aggregation: expected 'max' or 'mean', got {aggregation!r}")
        if alignment not in ("warp", "resample"):
            raise ValueError(f"alignment: expected 'warp' or 'resample', got {alignment!r}")
        self.alignment = alignment
        self.mask_unseen = mask_unseen
        if bev_downsample not in (1, 2, 4, 8):
            raise ValueError(f"bev_downsample: expected 1, 2, 4 or 8, got {bev_downsample}")
        self.image_size = tuple(image_size)
        self.fov_grid = fov_grid or default_model_fov_grid()
        self.aggregation = aggregation
        self.visibility = visibility
        self.encoder = ImageEncoder(backbone, weights, feature_channels, output_stride, neck_dropout)
        self.frame_block = ResidualBlock(feature_channels)
        stages: list[nn.Module] = []
        c = feature_channels
        self.token_pools = {1: 0, 2: 1, 4: 2, 8: 3}[bev_downsample]  # the BEV CNN's 2× max-pools (ceil mode)
        for _ in range(self.token_pools):
            stages += [nn.MaxPool2d(2, ceil_mode=True), ResidualBlock(c, out_channels=min(2 * c, d_model))]
            c = min(2 * c, d_model)
        self.bev_cnn = nn.Sequential(*stages, nn.Conv2d(c, d_model, 1))
        self.transformer = LaneTransformer(d_model, n_heads, ffn_dim, n_encoder, n_decoder, n_queries, dropout)
        self.heads = LaneHeads(d_model)
        # Auxiliary output: centerline logits on the aggregated BEV (trained when the loss is enabled).
        self.centerline_head = nn.Conv2d(feature_channels, 1, 1)

    def aggregate(self, bev: torch.Tensor, mask: torch.Tensor, frame_mask: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """bev (B, T, C, Y, X), mask (B, T, 1, Y, X) → (B, C, Y, X) over the frames that saw each cell, and the count."""
        if frame_mask is not None:
            mask = mask * frame_mask[:, :, None, None, None].to(mask.dtype)
        count = mask.sum(dim=1)  # (B, 1, Y, X)
        if self.aggregation == "max":
            # masked_fill, not where with a filled copy: the same values and gradients, one pass less
            out = bev.masked_fill(mask <= 0, torch.finfo(bev.dtype).min).amax(dim=1)
            out = out.masked_fill(count <= 0, 0.0)
        else:
            out = (bev * mask).sum(dim=1) / count.clamp_min(1.0)
        return out, count

    def forward(self, images: torch.Tensor, K: torch.Tensor, cam_from_ref_ground: torch.Tensor,
                frame_mask: torch.Tensor | None = None, ref: torch.Tensor | None = None) -> dict:
        """``ref`` (B,) the reference's place among the frames; needed with ``alignment="resample"`` (the
        reference's own ``cam_from_ref_ground`` is its camera mounting), ignored with ``"warp"``."""
        b, t = images.shape[:2]
        images, K = fit_images_to_model(images, K, self.image_size)
        real = None
        if frame_mask is not None and not bool(frame_mask.all()):
            real = frame_mask.to(images.device).flatten()  # padding frames skip the per-frame work
        frames, masks = self.frame_maps(images.flatten(0, 1), K.flatten(0, 1), cam_from_ref_ground, ref, real)
        bev, mask = frames.unflatten(0, (b, t)), masks.unflatten(0, (b, t))
        return self.decode(bev, mask, frame_mask)

    def frame_maps(self, images: torch.Tensor, K: torch.Tensor, cam_from_ref_ground: torch.Tensor,
                   ref: torch.Tensor | None, real: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-frame work: images (B·T, 3, H, W) at the model's size → BEV maps (B·T, C, Y, X) and masks in the
        reference frame. ``alignment="warp"``: image features warped straight into the reference BEV, then the
        residual block; ``"resample"``: warped into the frame's own BEV and the residual block applied there
        (what a streaming predictor caches, :meth:`own_frame_maps`), then resampled into the reference BEV.

        ``real`` (B·T,) bool or None (all real): only those frames go through the image encoder and the
        residual block; the others' maps and masks are zeros."""
        b, t = cam_from_ref_ground.shape[:2]
        if self.alignment == "warp":
            cams = cam_from_ref_ground.flatten(0, 1)
            if real is None:
                return self._warped_maps(images, K, cams)
            return tuple(_scatter_frames(x, real) for x in self._warped_maps(images[real], K[real], cams[real]))
        if ref is None:
            if t > 1:
                raise ValueError("alignment='resample' needs ref (the reference frame's place) for more than one frame")
            ref = torch.zeros(b, dtype=torch.long, device=images.device)
        cam_from_own = self.camera_mounting(cam_from_ref_ground, ref).repeat_interleave(t, dim=0)
        if real is None:
            own, own_mask = self.own_frame_maps(images, K, cam_from_own)
        else:  # zero maps with zero masks resample to zeros
            own, own_mask = (_scatter_frames(x, real) for x in self.own_frame_maps(images[real], K[real], cam_from_own[real]))
        return self.align_own_maps(own, own_mask, cam_from_ref_ground, ref)

    def _warped_maps(self, images: torch.Tensor, K: torch.Tensor, cam_from_ref_ground: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor]:
        """``alignment="warp"``'s per-frame work on N frames: (N, C, Y, X) maps in the reference BEV and masks."""
        feats = self.encoder(images)  # (N, C, H/s, W/s)
        bev, mask = warp_to_bev(feats, K, self.image_size, cam_from_ref_ground, self.fov_grid, self.visibility)
        return self.frame_block(bev) * mask, mask  # zero where unseen

    @staticmethod
    def camera_mounting(cam_from_ref_ground: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
        """(B, T, 4, 4), ref (B,) → each sample's camera from its own cam-ground frame (B, 4, 4): the
        reference's entry (the reference sees its own ground; all frames share the mounting)."""
        rows = torch.arange(cam_from_ref_ground.shape[0], device=cam_from_ref_ground.device)
        return cam_from_ref_ground[rows, ref.to(cam_from_ref_ground.device)]

    def align_own_maps(self, own: torch.Tensor, own_mask: torch.Tensor, cam_from_ref_ground: torch.Tensor,
                       ref: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Frames' maps in their own BEV (B·T, C, Y, X) with masks → the same in the reference's BEV,
        ``cam_from_ref_ground`` (B, T, 4, 4), ``ref`` (B,) the reference's place among the frames."""
        cam_from_own = self.camera_mounting(cam_from_ref_ground, ref)
        # Reference ground → each frame's own ground: (cam_from_own)⁻¹ · cam_from_ref_ground.
        own_from_ref = torch.linalg.inv(cam_from_own.double())[:, None] @ cam_from_ref_ground.double()
        return resample_bev(own, own_mask, own_from_ref.flatten(0, 1), self.fov_grid)  # float64 geometry

    @torch.no_grad()
    def align_and_aggregate(self, own: Sequence[torch.Tensor], own_mask: Sequence[torch.Tensor],
                            cam_from_ref_ground: torch.Tensor, ref: int) -> tuple[torch.Tensor, torch.Tensor]:
        """One sample at inference: T frames' maps in their own BEV, each (1, C, Y, X) with its mask (1, 1, Y, X),
        ``cam_from_ref_ground`` (1, T, 4, 4), ``ref`` the reference's place → what :meth:`align_own_maps`
        then :meth:`aggregate` give, (1, C, Y, X) and the count (1, 1, Y, X), bit for bit.

        Frame by frame into one running maximum: no (T, C, Y, X) stack is built, whose memory traffic
        made a long window cost most of an output (the mean aggregation takes the stacked way).
        """
        if self.aggregation != "max":
            bev, mask = self.align_own_maps(torch.cat(list(own)), torch.cat(list(own_mask)), cam_from_ref_ground,
                                            torch.tensor([ref]))
            return self.aggregate(bev[None], mask[None], None)
        cam_from_own = cam_from_ref_ground[:, ref]  # the camera mounting (as camera_mounting)
        own_from_ref = torch.linalg.inv(cam_from_own.double())[:, None] @ cam_from_ref_ground.double()
        first = own[0]
        dtype = torch.promote_types(first.dtype, torch.float32)
        with torch.autocast(first.device.type, enabled=False):  # as resample_bev
            sample = resample_sampling_grid(own_from_ref.flatten(0, 1), self.fov_grid, dtype, first.device)
            seen = F.grid_sample(torch.cat(list(own_mask)).to(dtype), sample, mode="bilinear", padding_mode="zeros",
                                 align_corners=False) > 0.5  # (T, 1, Y, X)
            count = seen.sum(dim=0, keepdim=True, dtype=dtype)
            out = None
            for k, bev in enumerate(own):
                aligned = F.grid_sample(bev.to(dtype), sample[k:k + 1], mode="bilinear", padding_mode="zeros",
                                        align_corners=False).masked_fill_(~seen[k:k + 1], torch.finfo(dtype).min)
                out = aligned if out is None else torch.maximum(out, aligned, out=out)
            return out.masked_fill_(count <= 0, 0.0), count

    def own_frame_maps(self, images: torch.Tensor, K: torch.Tensor, cam_from_own_ground: torch.Tensor
                       ) -> tuple[torch.Tensor, torch.Tensor]:
        """images (N, 3, H, W) at the model's size, K (N, 3, 3), cam_from_own_ground (N, 4, 4) → each frame's
        residual-block BEV map in its own cam-ground frame (N, C, Y, X) and its mask (N, 1, Y, X)."""
        if not torch.is_grad_enabled() and len(images) > 1:
            # At inference one frame at a time: convolution kernels are chosen by batch size, and only
            # so is a recomputed output bit for bit the one a streaming predictor (batch 1) gives.
            maps = [self.own_frame_maps(images[i:i + 1], K[i:i + 1], cam_from_own_ground[i:i + 1]) for i in range(len(images))]
            return torch.cat([m[0] for m in maps]), torch.cat([m[1] for m in maps])
        feats = self.encoder(images)
        bev, mask = warp_to_bev(feats, K, self.image_size, cam_from_own_ground, self.fov_grid, self.visibility)
        return self.frame_block(bev) * mask, mask

    def decode(self, bev: torch.Tensor, mask: torch.Tensor, frame_mask: torch.Tensor | None = None) -> dict:
        """Frames' BEV maps in the reference frame (B, T, C, Y, X) with masks (B, T, 1, Y, X) → outputs."""
        return self.decode_aggregated(*self.aggregate(bev, mask, frame_mask))

    def decode_aggregated(self, bev: torch.Tensor, count: torch.Tensor) -> dict:
        """The aggregated BEV (B, C, Y, X) and how many frames saw each cell (B, 1, Y, X) → outputs."""
        b = bev.shape[0]
        x = self.bev_cnn(bev)  # (B, D, y, x)
        d, (y, xw) = self.bev_cnn[-1].out_channels, x.shape[2:]  # d a Python int: the embedding checks it
        pos = sine_embedding_2d(y, xw, d, device=x.device).flatten(1).T[None].expand(b, -1, -1)  # (B, y·x, D)
        unseen = self.unseen_tokens(count) if self.mask_unseen else None
        hs = self.transformer(x.flatten(2).transpose(1, 2), pos, unseen)  # (L, B, Q, D)
        outs = [self.heads(h) for h in hs.unbind(0)]  # unbind: traced as one op (no iteration over a tensor)
        return {**outs[-1], "aux": outs[:-1], "bev_visibility": count, "centerline_logits": self.centerline_head(bev)}

    def unseen_tokens(self, count: torch.Tensor) -> torch.Tensor:
        """Visibility counts (B, 1, Y, X) → (B, y·x) bool, True for the BEV tokens no frame saw (the count
        max-pooled as the BEV CNN pools); a sample with no seen token gets none masked (attention over
        no key at all has no value)."""
        vis = count
        for _ in range(self.token_pools):
            vis = F.max_pool2d(vis, 2, ceil_mode=True)
        unseen = vis.flatten(1) <= 0
        return unseen & ~unseen.all(dim=1, keepdim=True)


def _scatter_frames(x: torch.Tensor, real: torch.Tensor) -> torch.Tensor:
    """Maps of the real frames (N, ...) → (len(real), ...) with zeros where ``real`` is False."""
    out = x.new_zeros((real.shape[0],) + x.shape[1:])
    out[real] = x
    return out
