"""LaneTransformer: learnt queries attend to a token sequence; every decoder layer's output is returned."""

import copy

import torch

from lanegraph.models.transformer import LaneTransformer


def _transformer(n_decoder: int = 3, seed: int = 0) -> LaneTransformer:
    torch.manual_seed(seed)
    return LaneTransformer(d_model=16, n_heads=2, ffn_dim=32, n_encoder=2, n_decoder=n_decoder, n_queries=5).eval()


def _inputs(b: int = 2, s: int = 12, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(b, s, 16, generator=g), torch.randn(b, s, 16, generator=g)


def test_shapes_one_normalised_output_per_decoder_layer():
    tr = _transformer()
    with torch.no_grad():  # a final LayerNorm of its own (at initialisation it would be the identity here)
        tr.decoder_norm.weight.fill_(2.0)
        tr.decoder_norm.bias.fill_(0.5)
    tokens, pos = _inputs()
    hs = tr(tokens, pos)
    assert hs.shape == (3, 2, 5, 16)
    # Every layer's output goes through the shared final LayerNorm (the heads read each of them).
    torch.testing.assert_close(hs.mean(-1), torch.full((3, 2, 5), 0.5), atol=1e-5, rtol=0)
    torch.testing.assert_close(hs.var(-1, unbiased=False), torch.full((3, 2, 5), 4.0), atol=1e-2, rtol=0)
    assert (hs[0] - hs[-1]).abs().max() > 1e-3  # the layers' outputs differ: not one output repeated


def test_positions_enter_every_encoder_and_decoder_layer_as_detr_does():
    """DETR's recipe: memory ← layer(memory + pos) per encoder layer; queries start at zero and each decoder
    layer takes (x + query embedding, memory + pos)."""
    tr = _transformer(n_decoder=2)
    tokens, pos = _inputs()
    with torch.no_grad():
        memory = tokens
        for layer in tr.encoder_layers:
            memory = layer(memory + pos)
        qpos = tr.query_embed.weight[None].expand(2, -1, -1)
        x, want = torch.zeros_like(qpos), []
        for layer in tr.decoder_layers:
            x = layer(x + qpos, memory + pos)
            want.append(tr.decoder_norm(x))
        torch.testing.assert_close(tr(tokens, pos), torch.stack(want))


def test_output_l_is_what_a_transformer_of_l_decoder_layers_gives():
    tr = _transformer(n_decoder=3)
    tokens, pos = _inputs()
    hs = tr(tokens, pos)
    for n in (1, 2):
        short = copy.deepcopy(tr)
        short.decoder_layers = short.decoder_layers[:n]
        torch.testing.assert_close(short(tokens, pos), hs[:n])


def test_queries_are_distinguished_by_their_embedding_only():
    tr = _transformer()
    tokens, pos = _inputs()
    hs = tr(tokens, pos)
    # No positional information per query but its learnt embedding: permuting the embeddings permutes the outputs.
    perm = torch.tensor([3, 0, 4, 2, 1])
    permuted = copy.deepcopy(tr)
    with torch.no_grad():
        permuted.query_embed.weight.copy_(tr.query_embed.weight[perm])
    torch.testing.assert_close(permuted(tokens, pos), hs[:, :, perm])
    # Two queries with the same embedding give the same output.
    with torch.no_grad():
        permuted.query_embed.weight[1] = permuted.query_embed.weight[0]
    same = permuted(tokens, pos)
    torch.testing.assert_close(same[:, :, 1], same[:, :, 0])


def test_token_order_does_not_matter_when_positions_move_with_their_tokens():
    tr = _transformer()
    tokens, pos = _inputs()
    perm = torch.randperm(tokens.shape[1], generator=torch.Generator().manual_seed(5))
    torch.testing.assert_close(tr(tokens[:, perm], pos[:, perm]), tr(tokens, pos), atol=1e-5, rtol=1e-5)
    # ...but positions are used: the same tokens at other positions give other outputs.
    assert (tr(tokens, pos[:, perm]) - tr(tokens, pos)).abs().max() > 1e-3


def test_masked_tokens_do_not_change_the_outputs():
    tr = _transformer()
    tokens, pos = _inputs(s=12)
    mask = torch.zeros(2, 12, dtype=torch.bool)
    mask[0, 8:] = True  # sample 0: its last 4 tokens are padding
    mask[1, [1, 5]] = True
    hs = tr(tokens, pos, mask)
    changed_t, changed_p = tokens.clone(), pos.clone()
    changed_t[mask] = 100 * torch.randn(int(mask.sum()), 16)
    changed_p[mask] = torch.randn(int(mask.sum()), 16)
    torch.testing.assert_close(tr(changed_t, changed_p, mask), hs, atol=1e-5, rtol=1e-5)
    # The same as the sequence without those tokens at all.
    torch.testing.assert_close(tr(tokens[:1, :8], pos[:1, :8]), hs[:, :1], atol=1e-5, rtol=1e-5)
    keep = torch.tensor([0, 2, 3, 4, 6, 7, 8, 9, 10, 11])
    torch.testing.assert_close(tr(tokens[1:, keep], pos[1:, keep]), hs[:, 1:], atol=1e-5, rtol=1e-5)
    # Without the mask the changed tokens do change the outputs (the check above can fail).
    assert (tr(changed_t, changed_p) - tr(tokens, pos)).abs().max() > 1e-3


def test_samples_of_a_batch_are_independent():
    tr = _transformer()
    tokens, pos = _inputs(b=3)
    torch.testing.assert_close(tr(tokens, pos)[:, 1:2], tr(tokens[1:2], pos[1:2]), atol=1e-5, rtol=1e-5)


def test_masked_tokens_change_nothing_and_get_no_gradient_in_training():
    torch.manual_seed(0)
    tr = LaneTransformer(d_model=16, n_heads=2, ffn_dim=32, n_encoder=2, n_decoder=2, n_queries=5, dropout=0.0).train()
    tokens, pos = _inputs(s=12)
    mask = torch.zeros(2, 12, dtype=torch.bool)
    mask[0, :5] = True
    mask[1, 11] = True
    tokens.requires_grad_(True)
    hs = tr(tokens, pos, mask)
    hs.square().sum().backward()
    assert tokens.grad[mask].abs().max() < 1e-6 and tokens.grad[~mask].abs().min(dim=-1).values.max() > 0
    changed = tokens.detach().clone()
    changed[mask] = 100 * torch.randn(int(mask.sum()), 16)
    torch.testing.assert_close(tr(changed, pos, mask), hs.detach(), atol=1e-5, rtol=1e-5)


def test_attention_dropout_alone_can_be_turned_off():
    """set_attention_dropout(0) stops dropping attention weights: with every other dropout off too, a model
    built with heavy dropout then gives in training what it gives in evaluation (before, it does not)."""
    torch.manual_seed(0)
    tr = LaneTransformer(d_model=16, n_heads=2, ffn_dim=32, n_encoder=2, n_decoder=2, n_queries=5, dropout=0.5)
    for m in tr.modules():
        if isinstance(m, torch.nn.Dropout):
            m.p = 0.0  # residual and feed-forward dropout off: only the attention's remains
    tokens, pos = _inputs()
    with torch.no_grad():
        expected = tr.eval()(tokens, pos)
        assert not torch.allclose(tr.train()(tokens, pos), expected, atol=1e-4)
        tr.set_attention_dropout(0.0)
        torch.testing.assert_close(tr.train()(tokens, pos), expected, atol=1e-5, rtol=1e-5)


def test_attention_dropout_outside_zero_to_one_is_refused():
    import pytest

    with pytest.raises(ValueError, match="attention dropout"):
        _transformer().set_attention_dropout(1.0)
