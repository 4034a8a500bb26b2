"""How large a model a config may ask for, and whether a config fits the tensors meant for it.

Both keep memory bounded against hostile or mistyped sizes. A config's sizes alone decide what
building and running the model allocates, so :func:`check_model_size` refuses absurd ones (far
beyond any model of the paper) before anything is built. A checkpoint's config must moreover
describe the very tensors the checkpoint holds: :func:`check_config_fits_tensors` builds the model
on the ``meta`` device (shapes only, no memory) and compares every tensor's shape, so a config
asking for a 16k-wide model next to small weights, checksum valid or not, is refused in one line
before the real model would allocate gigabytes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch

from lanegraph.config import ModelConfig
from lanegraph.errors import InputError
from lanegraph.metrics.definitions import MAX_LANES_PER_SAMPLE

# Upper limits of the integer sizes (the defaults are 256, 512, 4, 4, 4, 100, 128, 800 × 448). A model
# predicts n_queries lanes per sample, so n_queries stays within what the metrics score.
LIMITS = {"d_model": 4096, "ffn_dim": 16384, "n_heads": 256, "n_encoder": 64, "n_decoder": 64,
          "n_queries": MAX_LANES_PER_SAMPLE, "feature_channels": 4096, "image_width": 16384, "image_height": 16384}
MAX_IMAGE_PIXELS = 4096 * 4096  # image_width × image_height: every frame is resized to it
MIN_BEV_RESOLUTION_M = 0.05  # the BEV grid (70 m × 60 m) then has 1.7 million cells per frame


def check_model_size(cfg: ModelConfig) -> None:
    """Refuse (InputError naming the field and the limit) sizes beyond the limits above."""
    for name, limit in LIMITS.items():
        value = getattr(cfg, name)
        if value > limit:
            raise InputError(f"model.{name}: {value} is above the limit of {limit}")
    pixels = cfg.image_width * cfg.image_height
    if pixels > MAX_IMAGE_PIXELS:
        raise InputError(f"model.image_width × model.image_height: {cfg.image_width} × {cfg.image_height} = {pixels} "
                         f"pixels is above the limit of {MAX_IMAGE_PIXELS}")
    if cfg.kind == "ours" and cfg.bev_resolution_m < MIN_BEV_RESOLUTION_M:
        raise InputError(f"model.bev_resolution_m: {cfg.bev_resolution_m} is below the limit of "
                         f"{MIN_BEV_RESOLUTION_M} m")


def check_config_fits_tensors(cfg: ModelConfig, shapes: Mapping[str, Sequence[int]]) -> None:
    """Refuse a model config whose model has other tensors, or tensors of other shapes, than ``shapes``
    ({state_dict name: shape}), without allocating the model (it is built on the meta device)."""
    from lanegraph.models.build import build_model

    check_model_size(cfg)  # the meta model costs no tensor memory, but its modules are still objects
    with torch.device("meta"):
        model = build_model(cfg)
    expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    missing = [k for k in expected if k not in shapes]
    unexpected = [k for k in shapes if k not in expected]
    if missing or unexpected:
        parts = ([f"{len(missing)} missing, e.g. model/{missing[0]}"] if missing else []) + (
            [f"{len(unexpected)} unexpected, e.g. model/{unexpected[0]}"] if unexpected else [])
        raise InputError(f"weights do not fit the configured model (tensors: {'; '.join(parts)})")
    for name, want in expected.items():
        got = tuple(shapes[name])
        if got != want:
            raise InputError(f"weights do not fit the configured model: model/{name} is {list(got)} in the file, "
                             f"{list(want)} for the config (model.kind {cfg.kind}, d_model {cfg.d_model}, n_queries "
                             f"{cfg.n_queries}, ffn_dim {cfg.ffn_dim}, feature_channels {cfg.feature_channels})")
