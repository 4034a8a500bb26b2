"""The training losses of every model: named, unweighted terms; the weights are applied outside.

Terms (docs/design.md §6.2, STSU's): ``class`` (3-way cross-entropy, no-object weight 0.3), ``control_l1``
(control points), ``chamfer`` (50 sampled points of both curves), ``endpoints`` (L1 on the curves'
end points), ``assoc`` (edge BCE among matched queries, positive weight 3) and ``end_to_start``
(connected ends pulled together, unconnected ones pushed beyond 0.05). Everything is in the
normalised BEV of the target grid. :func:`centerline_loss` is Ours' optional auxiliary term: BCE of
its BEV centerline logits against the label's raster.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from lanegraph.config import DEFAULT_LOSS_WEIGHTS, OptimConfig
from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.geometry.bezier import evaluate_bezier
from lanegraph.training.matcher import LaneMatcher


def normalize_targets(control_points_m: torch.Tensor, grid: BEVGrid = TARGET_GRID) -> torch.Tensor:
    """Metric (x, z) control points (..., 2) → STSU's normalised (x_n, y_n) (:meth:`BEVGrid.normalized_from_metric`)."""
    return grid.normalized_from_metric(control_points_m)


class LaneGraphLoss:
    """__call__(outputs of one decoder layer, targets: list of dicts with ``control_points`` (G, 3, 2)
    metres and ``adjacency`` (G, G) bool) → dict of named scalar losses (unweighted)."""

    def __init__(self, no_object_weight: float = 0.3, assoc_pos_weight: float = 3.0, push_margin: float = 0.05,
                 grid: BEVGrid = TARGET_GRID, matcher: LaneMatcher | None = None) -> None:
        self.no_object_weight, self.assoc_pos_weight, self.push_margin = no_object_weight, assoc_pos_weight, push_margin
        self.grid = grid
        self.matcher = matcher or LaneMatcher()

    def __call__(self, outputs: dict, control_points: list[torch.Tensor], adjacency: list[torch.Tensor]) -> dict:
        return {k: total / count.clamp_min(1e-12) if count > 0 else total
                for k, (total, count) in self.sums_and_counts(outputs, control_points, adjacency).items()}

    def sums_and_counts(self, outputs: dict, control_points: list[torch.Tensor], adjacency: list[torch.Tensor]) -> dict:
        """Each term as (sum, count) with term = sum / count: what data-parallel training needs to
        normalise by the counts of the whole global batch (all-reduced) instead of each process's."""
        # Losses in float32 whatever precision the model ran in (mixed precision gives bfloat16/float16 heads).
        cp = outputs["control_points"].float()  # (B, Q, 3, 2)
        logits = outputs["existence_logits"].float()  # (B, Q, 3)
        b, q = cp.shape[:2]
        targets = [normalize_targets(t.to(cp.dtype), self.grid) for t in control_points]
        matches = self.matcher(cp, logits, targets)
        classes = torch.ones(b, q, dtype=torch.long, device=cp.device)  # no-object
        for k, (qi, _) in enumerate(matches):
            classes[k, qi] = 0
        weight = torch.tensor([1.0, self.no_object_weight, 1.0], device=cp.device, dtype=cp.dtype)
        # Weighted cross-entropy is Σ w_y·nll / Σ w_y (as F.cross_entropy's mean).
        out = {"class": (F.cross_entropy(logits.flatten(0, 1).float(), classes.flatten(), weight=weight.float(),
                                         reduction="sum"), weight[classes].sum().detach().float())}
        pred = torch.cat([cp[k, qi] for k, (qi, _) in enumerate(matches)]).float()  # (M, 3, 2)
        tgt = torch.cat([targets[k][gi] for k, (_, gi) in enumerate(matches)]).float()
        zero = cp.sum().float() * 0.0
        m = torch.tensor(float(len(pred)), device=cp.device)
        if len(pred):
            ps, ts = evaluate_bezier(pred, 50), evaluate_bezier(tgt, 50)  # (M, 50, 2)
            d = torch.cdist(ps, ts, compute_mode="donot_use_mm_for_euclid_dist")
            out["control_l1"] = ((pred - tgt).abs().sum((-1, -2)).sum(), m)
            out["chamfer"] = ((d.min(2).values.mean(1) + d.min(1).values.mean(1)).sum() / 2, m)
            out["endpoints"] = ((pred[:, [0, 2]] - tgt[:, [0, 2]]).abs().sum((-1, -2)).sum(), m)
        else:
            out["control_l1"] = out["chamfer"] = out["endpoints"] = (zero, m)
        assoc_terms, pull_terms = [], []
        for k, (qi, gi) in enumerate(matches):
            if len(qi) == 0:
                continue
            adj = adjacency[k].to(cp.device)[gi][:, gi].float()  # (M, M) GT edges among matched queries
            edge = outputs["edge_logits"][k][qi][:, qi].float()
            assoc_terms.append(F.binary_cross_entropy_with_logits(
                edge, adj, pos_weight=torch.tensor(self.assoc_pos_weight, device=cp.device)))
            ends, starts = cp[k, qi, 2].float(), cp[k, qi, 0].float()
            dist = torch.cdist(ends, starts)  # (M, M): end of i to start of j
            off_diag = 1.0 - torch.eye(len(qi), device=cp.device)
            pull = (dist * adj).sum() / adj.sum().clamp_min(1.0)
            push = (F.relu(self.push_margin - dist) * (1 - adj) * off_diag).sum() / ((1 - adj) * off_diag).sum().clamp_min(1.0)
            pull_terms.append(pull + push)
        n = torch.tensor(float(len(assoc_terms)), device=cp.device)  # samples with matched lanes
        out["assoc"] = (torch.stack(assoc_terms).sum() if assoc_terms else zero, n)
        out["end_to_start"] = (torch.stack(pull_terms).sum() if pull_terms else zero, n)
        return out


def build_loss(cfg: OptimConfig, grid: BEVGrid = TARGET_GRID) -> LaneGraphLoss:
    """The loss an optimisation config describes (its weights are applied by :func:`weighted_total`)."""
    return LaneGraphLoss(no_object_weight=cfg.no_object_weight, assoc_pos_weight=cfg.assoc_pos_weight,
                         push_margin=cfg.end_push_margin, grid=grid)


def weighted_total(losses: dict, weights: dict = DEFAULT_LOSS_WEIGHTS) -> torch.Tensor:
    """Σ weight × loss over the named terms (unknown names are an error, missing ones count 0)."""
    unknown = set(weights) - set(losses)
    if unknown:
        raise KeyError(f"loss weights for unknown terms: {sorted(unknown)}")
    return sum(weights[k] * losses[k] for k in weights)


def centerline_loss(logits: torch.Tensor, target: torch.Tensor, fov_grid: BEVGrid, target_grid: BEVGrid = TARGET_GRID,
                    pos_weight: float = 5.0) -> torch.Tensor:
    """BCE between BEV centerline logits (B, 1, Y, X) on ``fov_grid`` and rasters (B, Y_t, X_t) on ``target_grid``.

    The raster is resampled onto the FOV grid's cells (max-pooled when the FOV grid is coarser); only
    cells inside the target area are supervised.
    """
    b = logits.shape[0]
    centers = torch.as_tensor(fov_grid.cell_centers(), dtype=logits.dtype, device=logits.device)  # (Y, X, 2)
    gx, gy = (2 * target_grid.normalized_from_metric(centers) - 1).unbind(-1)  # grid_sample's [-1, 1]
    inside = (gx.abs() <= 1) & (gy.abs() <= 1)
    ratio = max(int(round(fov_grid.resolution_m / target_grid.resolution_m)), 1)
    tgt = target[:, None].to(logits.dtype)
    if ratio > 1:  # a line thinner than a coarse cell still marks it
        tgt = F.max_pool2d(tgt, ratio, stride=1, padding=ratio // 2)[..., : target.shape[-2], : target.shape[-1]]
    grid = torch.stack([gx, gy], dim=-1)[None].expand(b, -1, -1, -1)
    resampled = F.grid_sample(tgt, grid, mode="nearest", align_corners=False)  # (B, 1, Y, X)
    loss = F.binary_cross_entropy_with_logits(logits, (resampled > 0.5).to(logits.dtype), reduction="none",
                                              pos_weight=torch.tensor(pos_weight, device=logits.device, dtype=logits.dtype))
    mask = inside[None, None].expand_as(loss)
    return loss[mask].mean()
