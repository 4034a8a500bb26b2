"""LaneMatcher: Hungarian matching of queries to ground-truth lanes (L1 on control points − 2 × existence)."""

import torch

from lanegraph.training.matcher import LaneMatcher


def _logits(probs_first: list[float]) -> torch.Tensor:
    """Existence logits (1, Q, 3) whose softmax gives ``probs_first`` on the lane channel (index 0)."""
    rows = []
    for p in probs_first:
        rest = (1 - p) / 2
        rows.append(torch.tensor([p, rest, rest]).log())
    return torch.stack(rows)[None]


def test_a_permuted_set_of_targets_is_recovered_exactly():
    torch.manual_seed(0)
    targets = torch.rand(6, 3, 2)
    perm = torch.tensor([3, 0, 5, 1, 4, 2])
    preds = targets[perm] + 0.01 * torch.randn(6, 3, 2)  # query q predicts target perm[q], a little off
    (q, g), = LaneMatcher()(preds[None], torch.zeros(1, 6, 3), [targets])
    assert q.dtype == g.dtype == torch.long
    assert dict(zip(q.tolist(), g.tolist())) == {k: int(perm[k]) for k in range(6)}


def test_more_queries_than_targets_matches_each_target_once_to_its_nearest_query():
    torch.manual_seed(1)
    targets = torch.rand(2, 3, 2)
    preds = torch.rand(1, 7, 3, 2) + 5.0  # far from every target...
    preds[0, 4] = targets[1]  # ...but these two
    preds[0, 2] = targets[0]
    (q, g), = LaneMatcher()(preds, torch.zeros(1, 7, 3), [targets])
    assert len(q) == len(g) == 2  # M = min(Q, G)
    assert dict(zip(q.tolist(), g.tolist())) == {2: 0, 4: 1}


def test_more_targets_than_queries_and_zero_targets_and_a_batch():
    torch.manual_seed(2)
    targets = torch.rand(4, 3, 2)
    preds = torch.stack([targets[3], targets[1]])[None].repeat(3, 1, 1, 1)  # (3, 2, 3, 2)
    out = LaneMatcher()(preds, torch.zeros(3, 2, 3), [targets, torch.zeros(0, 3, 2), targets[[1, 3]]])
    assert dict(zip(*(t.tolist() for t in out[0]))) == {0: 3, 1: 1}
    assert out[1][0].shape == out[1][1].shape == (0,) and out[1][0].dtype == torch.long
    # Each sample is matched on its own targets: the third sample's order is [1, 3].
    assert dict(zip(*(t.tolist() for t in out[2]))) == {0: 1, 1: 0}


def test_the_cost_uses_the_lane_probability_of_the_existence_softmax():
    target = torch.full((1, 3, 2), 0.5)
    preds = torch.full((1, 2, 3, 2), 0.5)
    preds[0, 0, 0, 0] += 0.3  # query 0: L1 distance 0.3, query 1: 0.5 — query 0 is nearer
    preds[0, 1, 1, 1] += 0.5
    # Query 1 is confident it is a lane, query 0 is confident it is not (channel 1 = no-object).
    logits = _logits([0.02, 0.98])
    (q, g), = LaneMatcher()(preds, logits, [target])
    assert q.tolist() == [1] and g.tolist() == [0]  # 0.5 − 2·0.98 < 0.3 − 2·0.02
    (q, _), = LaneMatcher(cost_existence=0.0)(preds, logits, [target])
    assert q.tolist() == [0]  # control points alone: the nearer one
    # The "no-object" channel is not the existence: swapping channels 0 and 1 swaps the choice.
    (q, _), = LaneMatcher()(preds, logits[..., [1, 0, 2]], [target])
    assert q.tolist() == [0]


def test_the_control_point_cost_is_l1_summed_over_the_six_values():
    target = torch.zeros(1, 3, 2)
    preds = torch.zeros(1, 2, 3, 2)
    preds[0, 0, 0, 0] = 0.3  # L1 0.3, L2 0.3
    preds[0, 1] = 0.1  # L1 0.6, L2 0.245: an L2 (or mean) cost would pick this one
    (q, _), = LaneMatcher()(preds, torch.zeros(1, 2, 3), [target])
    assert q.tolist() == [0]
    # The trade-off between the two terms is the weights': with existence 0.9 vs 0.1 for the farther query,
    # 0.6 − 2·0.9 < 0.3 − 2·0.1, but with cost_control = 10 the distance wins (6 − 1.8 > 3 − 0.2).
    logits = _logits([0.1, 0.9])
    assert LaneMatcher()(preds, logits, [target])[0][0].tolist() == [1]
    assert LaneMatcher(cost_control=10.0)(preds, logits, [target])[0][0].tolist() == [0]


def test_half_precision_outputs_are_matched_like_float32():
    torch.manual_seed(3)
    targets = torch.rand(5, 3, 2)
    perm = torch.tensor([2, 4, 0, 1, 3])
    preds = targets[perm][None]
    for dtype in (torch.bfloat16, torch.float16):
        (q, g), = LaneMatcher()(preds.to(dtype), torch.zeros(1, 5, 3, dtype=dtype), [targets])
        assert dict(zip(q.tolist(), g.tolist())) == {k: int(perm[k]) for k in range(5)}
