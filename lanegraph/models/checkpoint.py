"""Checkpoints that load without executing anything: weights in safetensors, the rest in JSON.

``NAME.safetensors`` holds the tensors (model, and optionally optimizer state flattened to tensors);
``NAME.json`` holds the format tag, the full config, metadata (step, metrics, …) and the SHA-256 of
the safetensors file, so a truncated or tampered pair is refused.

Writing a checkpoint over an existing one stays consistent wherever the writer is killed: the new
weights go to a pending file ``NAME.<sha256[:16]>.safetensors`` first, then the JSON (the commit
point) is replaced, then the pending file is renamed over ``NAME.safetensors``. Killed before the
JSON, the old pair is intact; killed after it, the reader finds the new weights under the pending
name the JSON's checksum gives. Every step is an atomic write or rename.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
from pathlib import Path

import torch

from lanegraph.atomic_files import atomic_write_bytes, atomic_write_text
from lanegraph.config import TrainConfig, config_from_dict, config_to_dict
from lanegraph.errors import InputError
from lanegraph.graph.files import read_json_file
from lanegraph.models.build import build_model

FORMAT = "lanegraph-checkpoint/1"


def _paths(path: str | os.PathLike) -> tuple[Path, Path]:
    p = Path(path)
    if p.suffix.lower() in (".pt", ".pth", ".ckpt", ".pkl", ".pickle", ".bin", ".tar"):
        raise InputError(f"{p}: not a lanegraph checkpoint (NAME.json + NAME.safetensors); pickled files such as "
                         "torch.save output are never unpickled here")
    stem = p.with_suffix("") if p.suffix in (".json", ".safetensors") else p
    return stem.with_suffix(".safetensors"), stem.with_suffix(".json")


def save_checkpoint(path: str | os.PathLike, model: torch.nn.Module, config: TrainConfig, metadata: dict | None = None,
                    extra_tensors: dict[str, torch.Tensor] | None = None) -> Path:
    """Write NAME.safetensors + NAME.json; ``extra_tensors`` (e.g. optimizer moments) are stored under "extra/"."""
    from safetensors.torch import save

    weights_path, meta_path = _paths(path)
    tensors = {f"model/{k}": v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    for k, v in (extra_tensors or {}).items():
        tensors[f"extra/{k}"] = v.detach().cpu().contiguous()
    blob = save(tensors)
    meta = {"format": FORMAT, "config": config_to_dict(config), "metadata": metadata or {},
            "weights": weights_path.name, "sha256": hashlib.sha256(blob).hexdigest()}
    return _write_pair(weights_path, meta_path, blob, meta)


def _pending(weights_path: Path, sha256: str) -> Path:
    """Where the weights with this checksum wait until they are renamed to ``weights_path``."""
    return weights_path.with_name(f"{weights_path.stem}.{sha256[:16]}.safetensors")


def _write_pair(weights_path: Path, meta_path: Path, blob: bytes, meta: dict) -> Path:
    """The weights and their JSON, so that a kill at any moment leaves a readable checkpoint (module docstring)."""
    pending = _pending(weights_path, meta["sha256"])
    atomic_write_bytes(pending, blob)
    atomic_write_text(meta_path, json.dumps(meta, indent=1) + "\n")  # the commit point
    os.replace(pending, weights_path)
    pattern = re.compile(re.escape(weights_path.stem) + r"\.[0-9a-f]{16}\.safetensors")
    for stale in weights_path.parent.glob(f"{weights_path.stem}.*.safetensors"):  # left by an earlier kill
        if pattern.fullmatch(stale.name):
            stale.unlink(missing_ok=True)
    return meta_path


def read_checkpoint(path: str | os.PathLike) -> tuple[dict, dict[str, torch.Tensor]]:
    """(meta, tensors) of a checkpoint, verified; any problem is one InputError naming the file."""
    from safetensors.torch import load

    weights_path, meta_path = _paths(path)
    meta = read_json_file(meta_path)
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise InputError(f"{meta_path}: not a lanegraph checkpoint (format {FORMAT!r} expected)")
    want = meta.get("sha256")
    blob = _read_weights(weights_path, want)
    if blob is None and isinstance(want, str):  # a writer killed between the JSON and the rename (module docstring)
        blob = _read_weights(_pending(weights_path, want), want)
    if blob is None:
        if not weights_path.exists():
            raise InputError(f"{weights_path}: checkpoint weights not found")
        raise InputError(f"{weights_path}: checksum mismatch with {meta_path.name} (truncated or modified)")
    try:
        tensors = load(blob)
    except Exception as e:
        raise InputError(f"{weights_path}: unreadable safetensors ({e})") from None
    return meta, tensors


def _read_weights(path: Path, sha256: object) -> bytes | None:
    """The file's bytes if it exists and has this checksum, else None."""
    try:
        blob = path.read_bytes()
    except FileNotFoundError:
        return None
    return blob if hashlib.sha256(blob).hexdigest() == sha256 else None


def export_model_checkpoint(src: str | os.PathLike, dst: str | os.PathLike, metadata: dict | None = None,
                            dtype: str | None = None) -> Path:
    """A training checkpoint without its optimizer state (what a release ships): the model's weights,
    the config and the metadata (updated with ``metadata``), written atomically to ``dst``.

    ``dtype="float16"`` stores the floating-point weights in half precision (half the file; a model
    loads them into its float32 parameters), except a tensor whose values do not fit float16's range,
    which stays as it is; the metadata says ``weights_dtype``."""
    meta, tensors = read_checkpoint(src)
    model = {k: v for k, v in tensors.items() if k.startswith("model/")}
    extra = dict(metadata or {})
    if dtype is not None:
        if dtype != "float16":
            raise ValueError(f"dtype: expected float16 or None, got {dtype!r}")
        model = {k: _to_half(v) for k, v in model.items()}
        extra["weights_dtype"] = dtype
    return _write_model_checkpoint(dst, model, meta["config"], {**meta.get("metadata", {}), **extra})


def _to_half(t: torch.Tensor) -> torch.Tensor:
    """A float32 tensor in float16 where every value fits (finite and within its range); others as they are."""
    if t.dtype != torch.float32:
        return t
    half = t.half()
    return half if bool(torch.isfinite(half).all()) or not bool(torch.isfinite(t).all()) else t


def _write_model_checkpoint(dst: str | os.PathLike, tensors: dict[str, torch.Tensor], config: dict, metadata: dict) -> Path:
    """Weights ("model/…" tensors) and the config as read from a checkpoint → NAME.safetensors + NAME.json, atomically."""
    from safetensors.torch import save

    weights_path, meta_path = _paths(dst)
    blob = save({k: v.contiguous() for k, v in tensors.items()})
    out = {"format": FORMAT, "config": config, "metadata": metadata, "weights": weights_path.name,
           "sha256": hashlib.sha256(blob).hexdigest()}
    return _write_pair(weights_path, meta_path, blob, out)


def average_checkpoints(sources: list[str | os.PathLike], dst: str | os.PathLike, metadata: dict | None = None,
                        weights: list[float] | None = None) -> Path:
    """The (weighted) mean of the model weights of checkpoints of one model, written like
    :func:`export_model_checkpoint` (config and metadata of the last source, updated with ``metadata``).

    Meant for checkpoints of one training lineage (e.g. a run and its continuation), whose weights lie
    in one basin, where the mean of the weights is a model of its own ("model soup" / weight
    averaging). BatchNorm running statistics are averaged like weights; integer counters are taken
    from the last source. Sources with other model configs or other tensor names are refused.
    """
    if len(sources) < 2:
        raise InputError("average_checkpoints: expected at least two checkpoints")
    weights = [1.0 / len(sources)] * len(sources) if weights is None else [float(w) for w in weights]
    if len(weights) != len(sources) or abs(sum(weights) - 1.0) > 1e-6 or min(weights) < 0:
        raise InputError(f"average_checkpoints: expected {len(sources)} non-negative weights summing to 1, got {weights}")
    read = [read_checkpoint(src) for src in sources]
    meta, last = read[-1]
    names = [k for k in last if k.startswith("model/")]
    for src, (m, tensors) in zip(sources, read):
        if m["config"]["model"] != meta["config"]["model"]:
            raise InputError(f"{src}: another model config than {sources[-1]}; only checkpoints of one model average")
        if {k for k in tensors if k.startswith("model/")} != set(names):
            raise InputError(f"{src}: other tensors than {sources[-1]}")
    mean = {name: sum(w * t[name].double() for w, (_, t) in zip(weights, read)).to(last[name].dtype)
            if last[name].is_floating_point() else last[name] for name in names}
    averaged = {"averaged_from": [str(s) for s in sources], "average_weights": weights}
    return _write_model_checkpoint(dst, mean, meta["config"], {**meta.get("metadata", {}), **averaged, **(metadata or {})})


def load_model(path: str | os.PathLike, device: str = "cpu") -> tuple[torch.nn.Module, TrainConfig, dict]:
    """Rebuild the model from a checkpoint's config and load its weights (strictly)."""
    meta, tensors = read_checkpoint(path)
    _, meta_path = _paths(path)
    config = config_from_dict(meta["config"], f"{meta_path}: config")
    # The checkpoint carries every weight: do not read (or download) the backbone's initial weights again.
    model = build_model(dataclasses.replace(config.model, weights="none"))
    state = {k[len("model/"):]: v for k, v in tensors.items() if k.startswith("model/")}
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise InputError(f"{meta_path}: weights do not fit the configured model ({str(e).splitlines()[0][:160]})") from None
    return model.to(device), config, meta.get("metadata", {})
