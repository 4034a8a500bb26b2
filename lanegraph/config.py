"""Configuration: dataclasses read from YAML with strict keys, overridable by ``key=value`` pairs.

Only ``build_*`` functions read a config; every constructor takes plain values. A config file may
omit keys (defaults apply) but never contain unknown ones or values of the wrong type — those give
one error line naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

from lanegraph.errors import InputError

# The weight of each named loss term (lanegraph.training.losses); the one place of these defaults.
DEFAULT_LOSS_WEIGHTS = {"class": 3.0, "control_l1": 3.0, "chamfer": 3.0, "endpoints": 1.0, "assoc": 2.0,
                        "end_to_start": 1.0}
_FLOAT_TEXT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")
# Keys that earlier releases wrote into checkpoints and no longer mean anything: dropped when read.
RETIRED_KEYS = {("data", "workers")}


@dataclass
class ModelConfig:
    kind: str = "ours"  # ours | stsu | stetr
    backbone: str = "resnet18"
    weights: str = "none"  # none | torchvision | path to a state_dict file
    image_width: int = 800
    image_height: int = 448
    feature_channels: int = 128  # ours: image features warped to BEV
    output_stride: int = 8
    aggregation: str = "max"  # ours: max | mean over frames
    alignment: str = "warp"  # ours: warp (paper: features warped into the reference BEV) | resample (own BEV, cacheable)
    bev_resolution_m: float = 0.5  # ours: warp grid resolution
    bev_downsample: int = 4
    d_model: int = 256
    n_heads: int = 4
    ffn_dim: int = 512
    n_encoder: int = 4
    n_decoder: int = 4
    n_queries: int = 100
    dropout: float = 0.1  # transformer
    attention_dropout: float | None = None  # transformer's attention weights (None: dropout); 0 runs the fused kernel
    frozen_stem: bool = False  # the backbone's stride-8 stem kept as loaded, never trained (cheaper steps)
    neck_dropout: float = 0.5  # after the ASPP projection (DeepLab's)
    norm: str = "batch"  # neck, BEV and heads: batch | group (see lanegraph.models.normalization)
    backbone_norm: str = "batch"  # batch | group | frozen (keeps a pretrained backbone's statistics)
    mask_unseen: bool = False  # ours: BEV tokens no frame saw are kept out of the transformer's attention (as keys)


@dataclass
class DataConfig:
    train: str = "synthetic:train"
    val: str = "synthetic:val"
    train_limit: int | None = None  # use only the first N sequences
    val_limit: int | None = None
    val_frames_per_sequence: int | None = None  # validation: this many labelled frames of each sequence, evenly spaced (None: all)
    val_in_memory: bool = False  # validation frames and labels read (or rendered) once and kept in memory for every validation
    past: int = 1
    future: int = 1
    window_s: float = 2.0  # training: offsets uniform in [0.25 s, window] before/after; keep the test spacing inside the range (2 s: 3.0)
    random_frames: bool = False  # training: a sample keeps a random 1 … past+future+1 of its frames, the reference always
    eval_spacing_s: float = 2.0  # evaluation: fixed spacing
    scenes_at_once: int = 8  # training order: samples of this many scenes shuffled together
    samples_per_scene: int | None = None  # training order: at most this many samples of a scene per epoch (None: all)


@dataclass
class OptimConfig:
    lr: float = 2e-4
    weight_decay: float = 1e-4
    grad_clip: float = 1.0
    batch_size: int = 2
    steps: int = 20000
    schedule: str = "constant"  # constant | cosine (decay to 1 % of lr at the last step)
    warmup_steps: int = 0  # linear warm-up from 1 % of lr
    backbone_lr_scale: float = 1.0  # the image backbone learns at lr × this (pretrained weights: < 1)
    aux_loss: bool = True  # supervise every decoder layer
    centerline_loss_weight: float = 0.0  # > 0: auxiliary BEV centerline loss (Ours only)
    init_from: str | None = None  # start from this checkpoint's model weights (a second stage); optimizer and schedule start afresh
    amp: bool = True  # mixed precision where native: bfloat16 on GPUs and AVX512-BF16/AMX CPUs (trainer.mixed_precision_dtype)
    loss_weights: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_LOSS_WEIGHTS))
    no_object_weight: float = 0.3  # class loss: weight of the no-object class (STSU's)
    assoc_pos_weight: float = 3.0  # assoc loss: BCE weight of the connected pairs
    end_push_margin: float = 0.05  # end_to_start loss: unconnected ends pushed at least this far apart (normalised BEV)


@dataclass
class TrainConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    seed: int = 0
    deterministic: bool = False  # reproducible kernels (slower): no oneDNN convolutions on CPU, deterministic CUDA ops, no mixed precision
    val_every: int = 1000
    checkpoint_every: int = 500
    log_every: int = 20


def _check(value, tp, where: str):
    """Validate (and lightly convert) ``value`` against the annotation ``tp``."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _check(value, arg, where)
            except InputError:
                continue
        raise InputError(f"{where}: expected {tp}, got {value!r}")
    if origin is dict:
        key_t, val_t = typing.get_args(tp)
        if not isinstance(value, dict):
            raise InputError(f"{where}: expected a mapping, got {value!r}")
        return {_check(k, key_t, where): _check(v, val_t, f"{where}.{k}") for k, v in value.items()}
    if tp is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if tp is float and isinstance(value, str) and _FLOAT_TEXT.fullmatch(value.strip()):
        return float(value)  # YAML 1.1 reads 1e-4 (no dot) as a string
    if tp is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if tp is bool and isinstance(value, bool):
        return value
    if tp is str and isinstance(value, str):
        return value
    raise InputError(f"{where}: expected {getattr(tp, '__name__', tp)}, got {value!r}")


def _from_dict(cls, data: dict, where: str):
    if not isinstance(data, dict):
        raise InputError(f"{where}: expected a mapping of keys")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(names))})")
    kwargs = {}
    for name, value in data.items():
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = _from_dict(tp, value, f"{where}.{name}")
        else:
            kwargs[name] = _check(value, tp, f"{where}.{name}")
    return cls(**kwargs)


def config_to_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


def config_from_dict(data: dict, source: str = "config") -> TrainConfig:
    """A TrainConfig from its dict form (strict keys; :data:`RETIRED_KEYS` of older checkpoints are dropped)."""
    if isinstance(data, dict):
        data = {k: ({kk: vv for kk, vv in v.items() if (k, kk) not in RETIRED_KEYS} if isinstance(v, dict) else v)
                for k, v in data.items()}
    cfg = _from_dict(TrainConfig, data, source)
    weights = cfg.optim.loss_weights
    unknown = sorted(set(weights) - set(DEFAULT_LOSS_WEIGHTS))
    if unknown:
        raise InputError(f"{source}: optim.loss_weights: unknown term {unknown[0]!r} "
                         f"(terms: {', '.join(DEFAULT_LOSS_WEIGHTS)})")
    # A file or override naming some terms changes those; the others keep their defaults (0 switches one off).
    cfg.optim.loss_weights = {**DEFAULT_LOSS_WEIGHTS, **weights}
    return cfg


def _parse_value(text: str):
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def load_config(path: str | Path | None = None, overrides: list[str] = ()) -> TrainConfig:
    """A TrainConfig from a YAML file (or the defaults) with ``section.key=value`` overrides applied."""
    import yaml

    data: dict = {}
    source = "defaults"
    if path is not None:
        path = Path(path)
        source = str(path)
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        except FileNotFoundError:
            raise InputError(f"{path}: config file not found") from None
        except yaml.YAMLError as e:
            raise InputError(f"{path}: malformed YAML ({str(e).splitlines()[0]})") from None
        if not isinstance(data, dict):
            raise InputError(f"{path}: expected a mapping at the top level")
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise InputError(f"override {item!r}: expected key=value (e.g. optim.lr=1e-4)")
        node = data
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise InputError(f"override {item!r}: {part} is not a section")
        node[parts[-1]] = _parse_value(value)
    return config_from_dict(data, source)
