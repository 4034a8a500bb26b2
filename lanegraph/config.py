"""Configuration: dataclasses read from YAML with strict keys, overridable by ``key=value`` pairs.

Only ``build_*`` functions read a config; every constructor takes plain values. A config file may
omit keys (defaults apply) but never contain unknown or repeated ones, values of the wrong type or
values out of range (:data:`RANGES`: checked here, the front door, before any work) — those give one
error line naming the file (or the override) and the key, e.g.
``configs/x.yaml: optim.lr: expected a finite number > 0, got nan``.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

from lanegraph.errors import InputError
from lanegraph.input_files import read_text_file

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
    prefetch: bool = True  # training: make the next batch in a background thread while the step runs (same batches)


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
    """Validate (and lightly convert) ``value`` against the annotation ``tp``; ``where`` prefixes errors."""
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
        try:
            return float(value)
        except OverflowError:  # an int beyond a float's range
            raise InputError(f"{where}: expected a finite number, got {value!r}") from None
    if tp is float and isinstance(value, str) and _FLOAT_TEXT.fullmatch(value.strip()):
        return float(value)  # YAML 1.1 reads 1e-4 (no dot) as a string
    if tp is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if tp is bool and isinstance(value, bool):
        return value
    if tp is str and isinstance(value, str):
        return value
    raise InputError(f"{where}: expected {getattr(tp, '__name__', tp)}, got {value!r}")


def _from_dict(cls, data: dict, source: str, prefix: str = ""):
    """``cls`` from a mapping; errors read ``{source}: {prefix}{key}: …``."""
    if not isinstance(data, dict):
        raise InputError(f"{source}: {prefix.rstrip('.')}: expected a mapping of keys" if prefix
                         else f"{source}: expected a mapping of keys")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted((k for k in data if k not in names), key=str)
    if unknown:
        raise InputError(f"{source}: {prefix}{unknown[0]}: unknown key (known: {', '.join(sorted(names))})")
    kwargs = {}
    for name, value in data.items():
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = _from_dict(tp, value, source, f"{prefix}{name}.")
        else:
            kwargs[name] = _check(value, tp, f"{source}: {prefix}{name}")
    return cls(**kwargs)


# ---------------------------------------------------------------------------- ranges
@dataclass(frozen=True)
class Range:
    """The values a numeric key accepts: ``low`` ≤ (or <, ``low_open``) v ≤ (or <, ``high_open``) ``high``, finite."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def admits(self, v: float) -> bool:
        if isinstance(v, float) and not math.isfinite(v):
            return False
        if self.low is not None and (v <= self.low if self.low_open else v < self.low):
            return False
        return self.high is None or (v < self.high if self.high_open else v <= self.high)

    def describe(self, integer: bool) -> str:
        kind = "an integer" if integer else "a finite number"
        low, high = (None if x is None else str(int(x)) if float(x).is_integer() else f"{x:g}" for x in (self.low, self.high))
        if low is not None and high is not None:
            return f"{kind} in {'(' if self.low_open else '['}{low}, {high}{')' if self.high_open else ']'}"
        if low is not None:
            return f"{kind} {'>' if self.low_open else '>='} {low}"
        return kind


_COUNT = Range(1)  # 0 would break the run (an empty batch, a step of 0, a model without a layer)
_NON_NEGATIVE = Range(0)
_POSITIVE = Range(0, low_open=True)
_DROPOUT = Range(0, 1, high_open=True)
#: The range of every numeric key (``section.key``; a ``dict`` key's values each); None is allowed where the type is optional.
RANGES: dict[str, Range | tuple] = {
    "model.image_width": _COUNT, "model.image_height": _COUNT, "model.feature_channels": _COUNT,
    "model.output_stride": (8, 16), "model.bev_resolution_m": _POSITIVE, "model.bev_downsample": (1, 2, 4, 8),
    "model.d_model": _COUNT, "model.n_heads": _COUNT, "model.ffn_dim": _COUNT, "model.n_encoder": _NON_NEGATIVE,
    "model.n_decoder": _COUNT, "model.n_queries": _COUNT, "model.dropout": _DROPOUT, "model.attention_dropout": _DROPOUT,
    "model.neck_dropout": _DROPOUT,
    "data.train_limit": _COUNT, "data.val_limit": _COUNT, "data.val_frames_per_sequence": _COUNT,
    "data.past": _NON_NEGATIVE, "data.future": _NON_NEGATIVE, "data.window_s": _POSITIVE,
    "data.eval_spacing_s": _POSITIVE, "data.scenes_at_once": _COUNT, "data.samples_per_scene": _COUNT,
    "optim.lr": _POSITIVE, "optim.weight_decay": _NON_NEGATIVE, "optim.grad_clip": _POSITIVE,  # 0 would zero every step
    "optim.batch_size": _COUNT, "optim.steps": _COUNT, "optim.warmup_steps": _NON_NEGATIVE,
    "optim.backbone_lr_scale": _NON_NEGATIVE, "optim.centerline_loss_weight": _NON_NEGATIVE,
    "optim.loss_weights": _NON_NEGATIVE, "optim.no_object_weight": _NON_NEGATIVE,
    "optim.assoc_pos_weight": _NON_NEGATIVE, "optim.end_push_margin": _NON_NEGATIVE,
    "seed": Range(0, 2**32 - 1),  # every generator seeded from it takes this range
    "val_every": _COUNT, "checkpoint_every": _COUNT, "log_every": _COUNT,
}
# Words the model constructors would refuse only with a traceback (the other words — kind, norm, backbone,
# schedule — are refused with one line where they are used).
CHOICES: dict[str, tuple[str, ...]] = {"model.aggregation": ("max", "mean"), "model.alignment": ("warp", "resample")}


def _leaf_values(cfg, prefix: str = ""):
    """(``section.key``, value, annotation) of every non-section field."""
    hints = typing.get_type_hints(type(cfg))
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            yield from _leaf_values(value, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", value, hints[f.name]


def check_ranges(cfg: TrainConfig, where) -> None:
    """Every value of :data:`RANGES` and :data:`CHOICES` in range; ``where(key)`` gives the error's prefix."""
    for key, value, tp in _leaf_values(cfg):
        if key in CHOICES and value not in CHOICES[key]:
            raise InputError(f"{where(key)}: expected {' or '.join(CHOICES[key])}, got {value!r}")
        spec = RANGES.get(key)
        if spec is None or value is None:
            continue
        items = value.items() if isinstance(value, dict) else [(None, value)]
        for sub, v in items:
            name = key if sub is None else f"{key}.{sub}"
            if isinstance(spec, tuple):
                if v not in spec:
                    raise InputError(f"{where(name)}: expected one of {', '.join(map(str, spec))}, got {v!r}")
            elif not spec.admits(v):
                raise InputError(f"{where(name)}: expected {spec.describe(isinstance(v, int))}, got {v!r}")
    m = cfg.model
    if m.d_model % m.n_heads:  # torch's attention asserts this
        raise InputError(f"{where('model.d_model')}: expected a multiple of model.n_heads ({m.n_heads}), got {m.d_model}")
    step = 8 if m.kind == "stsu" else 4  # the sine position embeddings split d_model in halves (STSU: quarters)
    if m.d_model % step:
        raise InputError(f"{where('model.d_model')}: expected a multiple of {step}, got {m.d_model}")


def config_to_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


def _drop_retired(data):
    if not isinstance(data, dict):
        return data
    return {k: ({kk: vv for kk, vv in v.items() if (k, kk) not in RETIRED_KEYS} if isinstance(v, dict) else v)
            for k, v in data.items()}


def config_from_dict(data: dict, source: str = "config", origins: dict[str, str] | None = None) -> TrainConfig:
    """A TrainConfig from its dict form (strict keys, ranges checked; :data:`RETIRED_KEYS` of older checkpoints dropped).

    ``origins``: ``section.key`` → the prefix of an error about that key where it did not come from
    ``source`` (an override); a key under a section named there counts as that section's.
    """
    cfg = _from_dict(TrainConfig, _drop_retired(data), source)
    weights = cfg.optim.loss_weights
    unknown = sorted(set(weights) - set(DEFAULT_LOSS_WEIGHTS))
    if unknown:
        raise InputError(f"{source}: optim.loss_weights: unknown term {unknown[0]!r} "
                         f"(terms: {', '.join(DEFAULT_LOSS_WEIGHTS)})")
    # A file or override naming some terms changes those; the others keep their defaults (0 switches one off).
    cfg.optim.loss_weights = {**DEFAULT_LOSS_WEIGHTS, **weights}

    def where(key: str) -> str:
        parts = key.split(".")
        for n in range(len(parts), 0, -1):
            if origins and ".".join(parts[:n]) in origins:
                rest = ".".join(parts[n:])  # a key inside an overridden section: named after it, as _from_dict does
                return origins[".".join(parts[:n])] + (f": {rest}" if rest else "")
        return f"{source}: {key}"

    check_ranges(cfg, where)
    return cfg


class _DuplicateKey(Exception):
    pass


def _strict_loader():
    """A YAML SafeLoader that refuses a key given twice in one mapping (PyYAML would keep the last silently)."""
    import yaml

    class StrictLoader(yaml.SafeLoader):
        def construct_mapping(self, node, deep=False):
            if isinstance(node, yaml.MappingNode):
                seen: dict = {}
                for key_node, _ in node.value:
                    if key_node.tag == "tag:yaml.org,2002:merge":
                        continue
                    key = self.construct_object(key_node, deep=deep)
                    line = key_node.start_mark.line + 1
                    try:
                        if key in seen:
                            raise _DuplicateKey(key, seen[key], line)
                        seen[key] = line
                    except TypeError:  # an unhashable key: the base class says so
                        continue
            return super().construct_mapping(node, deep)

    return StrictLoader


def _load_yaml(text: str, source: str):
    import yaml

    try:
        return yaml.load(text, Loader=_strict_loader())  # a SafeLoader
    except _DuplicateKey as e:
        key, first, again = e.args
        raise InputError(f"{source}: {key}: given twice (lines {first} and {again})") from None
    except RecursionError:
        raise InputError(f"{source}: malformed YAML (nested too deep)") from None
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise InputError(f"{source}: malformed YAML{at} ({e.problem or e.context})") from None
    except yaml.YAMLError as e:
        raise InputError(f"{source}: malformed YAML ({str(e).splitlines()[0]})") from None


def _parse_value(text: str):
    import yaml

    try:
        return yaml.load(text, Loader=_strict_loader())  # a SafeLoader
    except (yaml.YAMLError, _DuplicateKey, RecursionError):
        return text


def _override_type(parts: list[str], key: str):
    """The annotation the override ``key`` (split into ``parts``) sets; unknown keys name the override."""
    tp = TrainConfig
    for n, part in enumerate(parts):
        above = ".".join(parts[:n])
        if dataclasses.is_dataclass(tp):
            hints = typing.get_type_hints(tp)
            if part not in hints:
                if (above, part) in RETIRED_KEYS:
                    return None
                raise InputError(f"override {key}: unknown key {part!r}{f' in {above}' if above else ''} "
                                 f"(known: {', '.join(sorted(hints))})")
            tp = hints[part]
        elif typing.get_origin(tp) is dict and above == "optim.loss_weights":
            if part not in DEFAULT_LOSS_WEIGHTS:
                raise InputError(f"override {key}: unknown term {part!r} (terms: {', '.join(DEFAULT_LOSS_WEIGHTS)})")
            tp = typing.get_args(tp)[1]
        else:
            raise InputError(f"override {key}: {above} is not a section")
    return tp


def load_config(path: str | Path | None = None, overrides: list[str] = ()) -> TrainConfig:
    """A TrainConfig from a YAML file (or the defaults) with ``section.key=value`` overrides applied.

    Errors name the file and the key, or the override (``override optim.lrr: unknown key …``).
    """
    data: dict = {}
    source = "defaults"
    if path is not None:
        source = str(path)
        data = _load_yaml(read_text_file(path, "config file"), source)
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise InputError(f"{path}: expected a mapping at the top level")
        _from_dict(TrainConfig, _drop_retired(data), source)  # the file's own mistakes are blamed on the file
    origins: dict[str, str] = {}
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise InputError(f"override {item!r}: expected key=value (e.g. optim.lr=1e-4)")
        parts = key.split(".")
        tp = _override_type(parts, key)
        if tp is None:  # a retired key: meaningless now, dropped as a checkpoint's would be
            continue
        value = _parse_value(text)
        if dataclasses.is_dataclass(tp):
            _from_dict(tp, value, f"override {key}")
        else:
            value = _check(value, tp, f"override {key}")
            unknown = sorted(set(value) - set(DEFAULT_LOSS_WEIGHTS)) if key == "optim.loss_weights" else []
            if unknown:
                raise InputError(f"override {key}: unknown term {unknown[0]!r} (terms: {', '.join(DEFAULT_LOSS_WEIGHTS)})")
        node = data
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
        origins[key] = f"override {key}"
    return config_from_dict(data, source, origins)
