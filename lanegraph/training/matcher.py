"""Hungarian matching of predicted lanes (queries) to ground-truth lanes, as STSU does it.

Cost of query q for lane g: L1 distance of their control points (normalised BEV, summed over the
6 values) − 2 × existence probability of q. Computed batched, assigned per sample.
"""

from __future__ import annotations

import torch
from scipy.optimize import linear_sum_assignment


class LaneMatcher:
    """__call__(control_points (B, Q, 3, 2), existence_logits (B, Q, 3), targets: list of (G_b, 3, 2))
    → per sample (query indices (M,), target indices (M,)) with M = min(Q, G_b)."""

    def __init__(self, cost_control: float = 1.0, cost_existence: float = 2.0) -> None:
        self.cost_control, self.cost_existence = cost_control, cost_existence

    @torch.no_grad()
    def __call__(self, control_points: torch.Tensor, existence_logits: torch.Tensor,
                 targets: list[torch.Tensor]) -> list[tuple[torch.Tensor, torch.Tensor]]:
        # In float32: under mixed precision the heads may give bfloat16/float16, which cdist does not take.
        control_points = control_points.float()
        prob = existence_logits.float().softmax(-1)[..., 0]  # (B, Q)
        out = []
        for b, tgt in enumerate(targets):
            if len(tgt) == 0:
                empty = torch.zeros(0, dtype=torch.long)
                out.append((empty, empty))
                continue
            cost = torch.cdist(control_points[b].flatten(1), tgt.flatten(1).to(control_points.dtype), p=1)  # (Q, G)
            cost = self.cost_control * cost - self.cost_existence * prob[b][:, None]
            q, g = linear_sum_assignment(cost.cpu().numpy())
            out.append((torch.as_tensor(q, dtype=torch.long), torch.as_tensor(g, dtype=torch.long)))
        return out
