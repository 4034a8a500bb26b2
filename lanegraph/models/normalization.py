"""Which normalisation layers a model uses: batch statistics, group statistics, or frozen ones.

BatchNorm's statistics depend on how a batch is split: with 1–2 samples per GPU they are noisy,
and under data-parallel training each process normalises its own share, so two processes do not
make the update one process makes on the combined batch. ``"group"`` (GroupNorm) normalises each
sample on its own; ``"frozen"`` (a pretrained backbone's ImageNet statistics, affine kept fixed as
DETR does) does not normalise by the batch at all. Both make training independent of the split.
"""

from __future__ import annotations

from torch import nn

NORMS = ("batch", "group", "frozen")


def _groups(channels: int, max_groups: int = 32) -> int:
    """The most groups ≤ max_groups that divide ``channels`` (GroupNorm needs an exact split)."""
    for g in range(min(max_groups, channels), 0, -1):
        if channels % g == 0:
            return g
    return 1


def replace_batchnorm(module: nn.Module, norm: str, skip: tuple[nn.Module, ...] = ()) -> nn.Module:
    """Replace every BatchNorm2d inside ``module`` (in place; also returned) by the ``norm`` kind,
    leaving the submodules in ``skip`` as they are.

    ``"batch"`` leaves them; ``"group"`` gives GroupNorm (fresh affine parameters); ``"frozen"``
    gives torchvision's FrozenBatchNorm2d with the layer's current statistics and affine values.
    """
    if norm not in NORMS:
        raise ValueError(f"norm: expected one of {', '.join(NORMS)}, got {norm!r}")
    if norm == "batch":
        return module
    from torchvision.ops import FrozenBatchNorm2d

    for name, child in module.named_children():
        if any(child is m for m in skip):
            continue
        if isinstance(child, nn.BatchNorm2d):
            c = child.num_features
            if norm == "group":
                new: nn.Module = nn.GroupNorm(_groups(c), c)
            else:
                new = FrozenBatchNorm2d(c, eps=child.eps)
                new.weight.copy_(child.weight.detach())
                new.bias.copy_(child.bias.detach())
                new.running_mean.copy_(child.running_mean)
                new.running_var.copy_(child.running_var)
            setattr(module, name, new)
        else:
            replace_batchnorm(child, norm, skip)
    return module
