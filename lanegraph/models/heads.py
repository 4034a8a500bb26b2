"""Heads shared by every model: per query, a lane's existence, its control points and association
features; per ordered pair of queries, the logit of an edge (end of i → start of j)."""

from __future__ import annotations

import torch
from torch import nn


def mlp(dims: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(dims[:-1], dims[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers[:-1])


class LaneHeads(nn.Module):
    """Decoder outputs (..., Q, D) → dict of

    - ``existence_logits`` (..., Q, 3): lane / no-object / unused (STSU's 3-way softmax)
    - ``control_points`` (..., Q, 3, 2): normalised BEV (x_n, y_n) ∈ (0, 1), via a sigmoid
    - ``assoc_features`` (..., Q, F)
    - ``edge_logits`` (..., Q, Q): MLP on [f_i ; f_j]
    """

    def __init__(self, d_model: int = 256, assoc_dim: int = 128, hidden: int = 256) -> None:
        super().__init__()
        self.existence = nn.Linear(d_model, 3)
        self.control = mlp([d_model, hidden, hidden, 6])
        self.assoc = mlp([d_model, hidden, assoc_dim])
        self.edge = mlp([2 * assoc_dim, hidden, hidden, 1])

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        f = self.assoc(x)  # (..., Q, F)
        q = f.shape[-2]
        pairs = torch.cat([f[..., :, None, :].expand(*f.shape[:-2], q, q, f.shape[-1]),
                           f[..., None, :, :].expand(*f.shape[:-2], q, q, f.shape[-1])], dim=-1)  # (..., Q, Q, 2F)
        return {
            "existence_logits": self.existence(x),
            "control_points": self.control(x).sigmoid().unflatten(-1, (3, 2)),
            "assoc_features": f,
            "edge_logits": self.edge(pairs)[..., 0],
        }
