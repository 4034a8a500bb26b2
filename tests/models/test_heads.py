"""LaneHeads: per-query existence, control points and association features; per ordered pair an edge logit."""

import torch

from lanegraph.models.heads import LaneHeads, mlp


def _heads(seed: int = 0) -> LaneHeads:
    torch.manual_seed(seed)
    return LaneHeads(d_model=16, assoc_dim=8, hidden=24).eval()


def test_output_shapes_for_any_leading_dimensions():
    heads = _heads()
    for lead in ((2,), (3, 2)):  # (B, Q, D) and the decoder's (L, B, Q, D)
        out = heads(torch.randn(*lead, 5, 16))
        assert out["existence_logits"].shape == (*lead, 5, 3)
        assert out["control_points"].shape == (*lead, 5, 3, 2)
        assert out["assoc_features"].shape == (*lead, 5, 8)
        assert out["edge_logits"].shape == (*lead, 5, 5)


def test_control_points_are_in_the_unit_square_even_for_large_inputs():
    heads = _heads()
    cp = heads(100 * torch.randn(4, 30, 16))["control_points"]
    assert cp.min() >= 0 and cp.max() <= 1
    assert cp.min() < 0.05 and cp.max() > 0.95  # the whole range is reached, not a squashed part of it
    # The six values are the MLP's outputs in (x, y) pairs: point k of the lane is outputs 2k, 2k + 1.
    x = torch.randn(2, 3, 16)
    torch.testing.assert_close(heads(x)["control_points"], heads.control(x).sigmoid().reshape(2, 3, 3, 2))


def test_edge_logit_of_pair_i_j_is_the_edge_mlp_on_f_i_then_f_j():
    heads = _heads()
    x = torch.randn(2, 4, 16)
    out = heads(x)
    f = out["assoc_features"]
    torch.testing.assert_close(f, heads.assoc(x))
    for b, i, j in ((0, 0, 1), (0, 1, 0), (1, 3, 2), (1, 2, 2)):
        want = heads.edge(torch.cat([f[b, i], f[b, j]]))[0]  # end of i → start of j
        torch.testing.assert_close(out["edge_logits"][b, i, j], want)
    # Edges are directed: i → j is not j → i.
    e = out["edge_logits"]
    assert (e - e.transpose(-1, -2)).abs().max() > 1e-3


def test_swapping_queries_permutes_rows_and_columns_of_the_edge_logits():
    heads = _heads()
    x = torch.randn(2, 6, 16)
    perm = torch.tensor([4, 2, 0, 5, 1, 3])
    out, out_p = heads(x), heads(x[:, perm])
    for key in ("existence_logits", "control_points", "assoc_features"):
        torch.testing.assert_close(out_p[key], out[key][:, perm])
    torch.testing.assert_close(out_p["edge_logits"], out["edge_logits"][:, perm][:, :, perm])
    # Two identical queries have identical rows and columns: a pair's logit depends on the two queries only.
    x2 = x.clone()
    x2[:, 3] = x2[:, 1]
    e = heads(x2)["edge_logits"]
    torch.testing.assert_close(e[:, 3], e[:, 1])
    torch.testing.assert_close(e[:, :, 3], e[:, :, 1])


def test_samples_do_not_see_each_other():
    heads = _heads()
    x = torch.randn(3, 5, 16)
    alone = heads(x[1:2])
    together = heads(x)
    for key in alone:
        torch.testing.assert_close(together[key][1:2], alone[key])


def test_mlp_has_no_activation_after_its_last_layer():
    net = mlp([4, 8, 3])
    assert [type(m).__name__ for m in net] == ["Linear", "ReLU", "Linear"]
    torch.manual_seed(0)
    assert (net(torch.randn(200, 4)) < 0).any()  # logits may be negative (a trailing ReLU would clip them)
