"""The image-plane baselines: STSU (one frame) and STETR (all frames as one token sequence).

Both put image features, not BEV features, into the shared transformer:

- **STSU**: the reference frame's features (N = h·w tokens). Positional embedding: a 2-D sine
  embedding of the image position (half the channels) concatenated with a sine embedding of where
  that pixel's ray meets the ground in the cam-ground BEV (the other half; zero above the horizon).
- **STETR**: the features of all T frames (T·h·w tokens). Positional embedding: the 2-D spatial
  embedding plus a temporal sine embedding of t = frame position − reference position (negative
  for the past), with DETR's frequencies.
"""

from __future__ import annotations

import torch
from torch import nn

from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.models.heads import LaneHeads
from lanegraph.models.image_encoder import ImageEncoder, fit_images_to_model
from lanegraph.models.positional_encoding import sine_embedding_1d, sine_embedding_2d
from lanegraph.models.transformer import LaneTransformer


def ground_positions(K: torch.Tensor, cam_from_ground: torch.Tensor, image_size: tuple[int, int], h: int, w: int,
                     grid: BEVGrid = TARGET_GRID) -> tuple[torch.Tensor, torch.Tensor]:
    """Where the rays of an (h, w) feature map's cell centres meet the ground.

    K (B, 3, 3) image intrinsics, cam_from_ground (B, 4, 4). Returns normalised BEV (x_n, y_n)
    (B, h, w, 2) and a hit mask (B, h, w) (ray pointing below the horizon, within 3× the target range).
    """
    width, height = image_size
    u = (torch.arange(w, dtype=K.dtype, device=K.device) + 0.5) * width / w - 0.5
    v = (torch.arange(h, dtype=K.dtype, device=K.device) + 0.5) * height / h - 0.5
    vv, uu = torch.meshgrid(v, u, indexing="ij")
    pix = torch.stack([uu, vv, torch.ones_like(uu)], dim=-1)  # (h, w, 3)
    rays = torch.einsum("bij,hwj->bhwi", torch.linalg.inv(K), pix)  # camera frame
    ground_from_cam = torch.linalg.inv(cam_from_ground)
    rays_g = torch.einsum("bij,bhwj->bhwi", ground_from_cam[:, :3, :3], rays)
    origin = ground_from_cam[:, :3, 3]  # (B, 3), y = −height (y points down)
    s = -origin[:, None, None, 1] / rays_g[..., 1].where(rays_g[..., 1].abs() > 1e-9, torch.full_like(rays_g[..., 1], 1e-9))
    pts = origin[:, None, None, :] + s[..., None] * rays_g
    xn, yn = grid.normalized_from_metric(pts[..., [0, 2]]).unbind(-1)
    hit = (s > 0) & (xn.abs() < 3) & (yn.abs() < 3)
    return torch.stack([xn, yn], dim=-1), hit


class STSUModel(nn.Module):
    """One frame (B, 1, 3, H, W) → heads; same call signature as the BEV model (extra frames are ignored:
    only the reference frame, position ``ref``, is used)."""

    def __init__(self, image_size: tuple[int, int] = (800, 448), backbone: str = "resnet18", weights: str = "none",
                 output_stride: int = 16, d_model: int = 256, n_heads: int = 4, ffn_dim: int = 512, n_encoder: int = 4,
                 n_decoder: int = 4, n_queries: int = 100, dropout: float = 0.1, neck_dropout: float = 0.5) -> None:
        super().__init__()
        if d_model % 8:
            raise ValueError("d_model must be divisible by 8 (two 2-D sine embeddings of d/2)")
        self.image_size = tuple(image_size)
        self.encoder = ImageEncoder(backbone, weights, d_model, output_stride, neck_dropout)
        self.transformer = LaneTransformer(d_model, n_heads, ffn_dim, n_encoder, n_decoder, n_queries, dropout)
        self.heads = LaneHeads(d_model)
        self.d_model = d_model

    def forward(self, images, K, cam_from_ref_ground, frame_mask=None, ref: torch.Tensor | None = None) -> dict:
        b = images.shape[0]
        idx = torch.zeros(b, dtype=torch.long, device=images.device) if ref is None else ref.to(images.device)
        rows = torch.arange(b, device=images.device)
        image, k_ref = fit_images_to_model(images[rows, idx], K[rows, idx], self.image_size)
        pose = cam_from_ref_ground[rows, idx]
        feats = self.encoder(image)  # (B, D, h, w)
        d, h, w = feats.shape[1:]
        pos_img = sine_embedding_2d(h, w, d // 2, device=feats.device)  # (D/2, h, w)
        xy, hit = ground_positions(k_ref.double(), pose.double(), self.image_size, h, w)
        # BEV part: sine embedding of the ground point (scaled like the 2-D embedding's 0…2π), zero where no ground.
        ex = sine_embedding_1d(xy[..., 0].float() * 2 * torch.pi, d // 4)
        ey = sine_embedding_1d(xy[..., 1].float() * 2 * torch.pi, d // 4)
        pos_bev = torch.cat([ey, ex], dim=-1) * hit[..., None].float()  # (B, h, w, D/2)
        pos = torch.cat([pos_img.permute(1, 2, 0)[None].expand(b, -1, -1, -1), pos_bev], dim=-1).flatten(1, 2)
        hs = self.transformer(feats.flatten(2).transpose(1, 2), pos)
        outs = [self.heads(x) for x in hs]
        return {**outs[-1], "aux": outs[:-1]}


class STETRModel(nn.Module):
    """All frames' image features as one sequence with spatial + temporal embeddings → heads."""

    def __init__(self, image_size: tuple[int, int] = (800, 448), backbone: str = "resnet18", weights: str = "none",
                 output_stride: int = 16, d_model: int = 256, n_heads: int = 4, ffn_dim: int = 512, n_encoder: int = 4,
                 n_decoder: int = 4, n_queries: int = 100, dropout: float = 0.1, neck_dropout: float = 0.5) -> None:
        super().__init__()
        self.image_size = tuple(image_size)
        self.encoder = ImageEncoder(backbone, weights, d_model, output_stride, neck_dropout)
        self.transformer = LaneTransformer(d_model, n_heads, ffn_dim, n_encoder, n_decoder, n_queries, dropout)
        self.heads = LaneHeads(d_model)

    def forward(self, images, K, cam_from_ref_ground, frame_mask=None, ref: torch.Tensor | None = None) -> dict:
        b, t = images.shape[:2]
        images, K = fit_images_to_model(images, K, self.image_size)
        if frame_mask is None or bool(frame_mask.all()):
            feats = self.encoder(images.flatten(0, 1))  # (B·T, D, h, w)
        else:  # padding frames skip the encoder (their tokens are masked below): zeros
            real = frame_mask.to(images.device).flatten()
            sub = self.encoder(images.flatten(0, 1)[real])
            feats = sub.new_zeros((b * t,) + sub.shape[1:])
            feats[real] = sub
        d, h, w = feats.shape[1:]
        ref = torch.zeros(b, dtype=torch.long, device=images.device) if ref is None else ref.to(images.device)
        offsets = torch.arange(t, device=images.device)[None] - ref[:, None]  # (B, T), negative for the past
        spatial = sine_embedding_2d(h, w, d, device=feats.device).flatten(1).T  # (h·w, D)
        temporal = sine_embedding_1d(offsets.float(), d)  # (B, T, D)
        pos = (spatial[None, None] + temporal[:, :, None]).flatten(1, 2)  # (B, T·h·w, D)
        tokens = feats.unflatten(0, (b, t)).flatten(3).transpose(2, 3).flatten(1, 2)  # (B, T·h·w, D)
        padding = None
        if frame_mask is not None:
            padding = (~frame_mask.to(images.device))[:, :, None].expand(b, t, h * w).flatten(1)
        hs = self.transformer(tokens, pos, padding)
        outs = [self.heads(x) for x in hs]
        return {**outs[-1], "aux": outs[:-1]}
