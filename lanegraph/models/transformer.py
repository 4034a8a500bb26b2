"""The DETR-style transformer shared by every model: learnt lane queries attend to a token sequence.

Tokens are whatever the model provides — BEV cells (Ours), image cells (STSU) or image cells of all
frames (STETR) — each with its positional embedding. The decoder output of every layer is returned
so that auxiliary losses can supervise the intermediate layers.
"""

from __future__ import annotations

import torch
from torch import nn


class LaneTransformer(nn.Module):
    """Encoder–decoder transformer (post-norm, as DETR) with ``n_queries`` learnt queries.

    forward(tokens (B, S, D), pos (B, S, D), key_padding_mask (B, S) bool or None) → (L, B, Q, D)
    decoder outputs of the L decoder layers.
    """

    def __init__(self, d_model: int = 256, n_heads: int = 4, ffn_dim: int = 512, n_encoder: int = 4, n_decoder: int = 4,
                 n_queries: int = 100, dropout: float = 0.1) -> None:
        super().__init__()
        self.encoder_layers = nn.ModuleList(
            nn.TransformerEncoderLayer(d_model, n_heads, ffn_dim, dropout, batch_first=True) for _ in range(n_encoder))
        self.decoder_layers = nn.ModuleList(
            nn.TransformerDecoderLayer(d_model, n_heads, ffn_dim, dropout, batch_first=True) for _ in range(n_decoder))
        self.decoder_norm = nn.LayerNorm(d_model)
        self.query_embed = nn.Embedding(n_queries, d_model)
        self.d_model, self.n_queries = d_model, n_queries

    def set_attention_dropout(self, p: float) -> None:
        """Dropout on the attention weights only (the residual and feed-forward dropout stay as built).

        With p = 0 the attention runs PyTorch's fused scaled-dot-product kernel instead of forming and
        dropping the (S × S) weights: on a CPU, the weights' random mask costs more than the whole
        attention (docs/training.md, the training speed).
        """
        if not 0.0 <= p < 1.0:
            raise ValueError(f"attention dropout: expected 0 <= p < 1, got {p}")
        for layer in list(self.encoder_layers) + list(self.decoder_layers):
            for attention in (getattr(layer, "self_attn", None), getattr(layer, "multihead_attn", None)):
                if attention is not None:
                    attention.dropout = p  # nn.MultiheadAttention reads this float at every call

    def forward(self, tokens: torch.Tensor, pos: torch.Tensor, key_padding_mask: torch.Tensor | None = None) -> torch.Tensor:
        b = tokens.shape[0]
        memory = tokens
        for layer in self.encoder_layers:
            # DETR adds the positional embedding at every layer's input.
            memory = layer(memory + pos, src_key_padding_mask=key_padding_mask)
        query_pos = self.query_embed.weight[None].expand(b, -1, -1)  # (B, Q, D)
        x = torch.zeros_like(query_pos)
        outputs = []
        for layer in self.decoder_layers:
            x = layer(x + query_pos, memory + pos, memory_key_padding_mask=key_padding_mask)
            outputs.append(self.decoder_norm(x))
        return torch.stack(outputs)  # (L, B, Q, D)
