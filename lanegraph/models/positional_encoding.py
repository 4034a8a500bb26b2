"""Sine positional embeddings (DETR's frequencies): 2-D spatial, and 1-D temporal for frame offsets."""

from __future__ import annotations

import math

import torch


def sine_embedding_1d(positions: torch.Tensor, dim: int, temperature: float = 10000.0) -> torch.Tensor:
    """positions (...,) → (..., dim): interleaved sin/cos at DETR's frequencies (dim even)."""
    if dim % 2:
        raise ValueError(f"sine embedding needs an even dim, got {dim}")
    i = torch.arange(dim // 2, dtype=torch.float32, device=positions.device)
    freq = temperature ** (2 * i / dim)
    angles = positions.float()[..., None] / freq  # (..., dim/2)
    return torch.stack([angles.sin(), angles.cos()], dim=-1).flatten(-2)


def sine_embedding_2d(height: int, width: int, dim: int, device=None, normalize: bool = True) -> torch.Tensor:
    """(dim, height, width) DETR sine embedding: half the channels encode y, half x (positions in [0, 2π] if normalised)."""
    if dim % 4:
        raise ValueError(f"2-D sine embedding needs dim divisible by 4, got {dim}")
    y = torch.arange(1, height + 1, dtype=torch.float32, device=device)
    x = torch.arange(1, width + 1, dtype=torch.float32, device=device)
    if normalize:
        y = y / (height + 1e-6) * 2 * math.pi
        x = x / (width + 1e-6) * 2 * math.pi
    ey = sine_embedding_1d(y, dim // 2)  # (H, dim/2)
    ex = sine_embedding_1d(x, dim // 2)  # (W, dim/2)
    return torch.cat([ey[:, None, :].expand(height, width, -1), ex[None, :, :].expand(height, width, -1)], dim=-1).permute(2, 0, 1)
