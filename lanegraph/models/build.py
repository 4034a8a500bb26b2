"""``build_model``: the model a :class:`~lanegraph.config.ModelConfig` describes (Ours, STSU or STETR).

The one place that reads a model config; every model's constructor takes plain values.
"""

from __future__ import annotations

from torch import nn

from lanegraph.config import ModelConfig
from lanegraph.errors import InputError


def build_model(cfg: ModelConfig) -> nn.Module:
    """The model a ModelConfig describes (normalisation layers as ``norm`` / ``backbone_norm`` say); sizes
    beyond :mod:`lanegraph.models.model_size`'s limits are refused before anything is allocated."""
    from lanegraph.models.model_size import check_model_size
    from lanegraph.models.normalization import replace_batchnorm

    check_model_size(cfg)

    if cfg.norm not in ("batch", "group"):
        raise InputError(f"model.norm: expected batch or group, got {cfg.norm!r}")
    if cfg.backbone_norm not in ("batch", "group", "frozen"):
        raise InputError(f"model.backbone_norm: expected batch, group or frozen, got {cfg.backbone_norm!r}")
    if cfg.attention_dropout is not None and not 0.0 <= cfg.attention_dropout < 1.0:
        raise InputError(f"model.attention_dropout: expected 0 <= p < 1 (or null: dropout), got {cfg.attention_dropout}")
    model = _build_model(cfg)
    replace_batchnorm(model.encoder.backbone, cfg.backbone_norm)
    model = replace_batchnorm(model, cfg.norm, skip=(model.encoder.backbone,))
    if cfg.attention_dropout is not None:
        model.transformer.set_attention_dropout(cfg.attention_dropout)
    if cfg.frozen_stem:
        model.encoder.backbone.freeze_stem()
    return model


def _build_model(cfg: ModelConfig) -> nn.Module:
    size = (cfg.image_width, cfg.image_height)
    common = dict(image_size=size, backbone=cfg.backbone, weights=cfg.weights, d_model=cfg.d_model, n_heads=cfg.n_heads,
                  ffn_dim=cfg.ffn_dim, n_encoder=cfg.n_encoder, n_decoder=cfg.n_decoder, n_queries=cfg.n_queries,
                  dropout=cfg.dropout, neck_dropout=cfg.neck_dropout)
    if cfg.kind == "ours":
        from lanegraph.models.temporal_bev import (
            TemporalBEVModel,
            default_model_fov_grid,
        )

        return TemporalBEVModel(feature_channels=cfg.feature_channels, output_stride=cfg.output_stride,
                                fov_grid=default_model_fov_grid(cfg.bev_resolution_m), aggregation=cfg.aggregation,
                                alignment=cfg.alignment, mask_unseen=cfg.mask_unseen,
                                bev_downsample=cfg.bev_downsample, **common)
    if cfg.kind in ("stsu", "stetr"):
        from lanegraph.models.image_plane import STETRModel, STSUModel

        return (STSUModel if cfg.kind == "stsu" else STETRModel)(output_stride=cfg.output_stride, **common)
    raise InputError(f"model.kind: expected ours, stsu or stetr, got {cfg.kind!r}")
