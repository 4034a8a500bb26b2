import torch

from lanegraph.training.losses import (
    DEFAULT_LOSS_WEIGHTS,
    LaneGraphLoss,
    normalize_targets,
    weighted_total,
)
from lanegraph.training.matcher import LaneMatcher


def _targets():
    cp = torch.tensor([[[1.75, 3.0], [1.75, 15.0], [1.75, 27.0]], [[1.75, 27.0], [1.75, 38.0], [1.75, 49.0]],
                       [[-1.75, 49.0], [-1.75, 26.0], [-1.75, 3.0]]])
    adj = torch.zeros(3, 3, dtype=torch.bool)
    adj[0, 1] = True
    return cp, adj


def _outputs(cp_norm, order, q=5, confident=True):
    b = 1
    out_cp = torch.full((b, q, 3, 2), 0.5)
    out_cp[0, order] = cp_norm
    logits = torch.full((b, q, 3), -5.0)
    logits[..., 1] = 5.0  # no-object
    if confident:
        logits[0, order, 0], logits[0, order, 1] = 5.0, -5.0
    edge = torch.full((b, q, q), -8.0)
    return {"control_points": out_cp.requires_grad_(True), "existence_logits": logits.requires_grad_(True),
            "edge_logits": edge.requires_grad_(True)}


def test_matcher_finds_the_permutation():
    cp, _ = _targets()
    order = torch.tensor([4, 0, 2])
    out = _outputs(normalize_targets(cp), order)
    (qi, gi), = LaneMatcher()(out["control_points"], out["existence_logits"], [normalize_targets(cp)])
    assert dict(zip(gi.tolist(), qi.tolist())) == {0: 4, 1: 0, 2: 2}


def test_a_perfect_prediction_has_small_losses_and_a_wrong_one_large():
    cp, adj = _targets()
    order = torch.tensor([4, 0, 2])
    good = _outputs(normalize_targets(cp), order)
    good["edge_logits"].data[0, 4, 0] = 8.0  # the GT edge 0 → 1 is between queries 4 and 0
    losses = LaneGraphLoss()(good, [cp], [adj])
    assert losses["control_l1"] < 1e-6 and losses["chamfer"] < 1e-6 and losses["endpoints"] < 1e-6
    assert losses["class"] < 0.01 and losses["assoc"] < 0.01 and losses["end_to_start"] < 1e-6
    bad = _outputs(normalize_targets(cp) + 0.1, order, confident=False)
    bad_losses = LaneGraphLoss()(bad, [cp], [adj])
    for key in ("control_l1", "chamfer", "class", "assoc"):
        assert bad_losses[key] > losses[key] + 0.05, key
    total = weighted_total(bad_losses)
    total.backward()
    assert bad["control_points"].grad.abs().sum() > 0 and bad["edge_logits"].grad.abs().sum() > 0
    assert set(bad_losses) == set(DEFAULT_LOSS_WEIGHTS)


def test_sample_without_lanes():
    out = _outputs(torch.zeros(0, 3, 2), torch.zeros(0, dtype=torch.long))
    losses = LaneGraphLoss()(out, [torch.zeros(0, 3, 2)], [torch.zeros(0, 0, dtype=torch.bool)])
    assert losses["control_l1"] == 0 and losses["class"] < 0.01
    weighted_total(losses).backward()
