"""Checkpoints that load without executing anything: weights in safetensors, the rest in JSON.

``NAME.safetensors`` holds the tensors (model, and optionally optimizer state flattened to tensors);
``NAME.json`` holds the format tag, the full config, metadata (step, metrics, …) and the SHA-256 of
the safetensors file, so a truncated or tampered pair is refused. A path names the pair by ``NAME``,
``NAME.json`` or ``NAME.safetensors``; any other dot belongs to the name (``m.v2`` is ``m.v2.json``).

A save is committed as one unit, wherever the writer is killed: the new weights go to a pending
file ``NAME.safetensors.<sha256[:16]>.pending`` first, then the JSON (the commit point) is
replaced, then the pending file is renamed over ``NAME.safetensors``. Killed before the JSON, the
old pair is intact; killed after it, the reader finds the new weights under the pending name the
JSON's checksum gives. Every step is an atomic write or rename. The next save of that name removes
what a killed one left (pending files and the atomic writes' temporary files of this name only: no
name of another checkpoint's files has that form). Loads never write: a checkpoint may lie in a
read-only place. One writer per name at a time (training's run lock, :mod:`lanegraph.training.run_lock`).

Before a model is built from a checkpoint, its config is checked against the sizes of its tensors
(:mod:`lanegraph.models.model_size`), so a config asking for a far larger model than the file holds
is refused before anything is allocated.
"""

from __future__ import annotations

import contextlib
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
from lanegraph.input_files import read_json_file
from lanegraph.models.build import build_model
from lanegraph.models.model_size import check_config_fits_tensors

FORMAT = "lanegraph-checkpoint/1"
_PICKLE_SUFFIXES = (".pt", ".pth", ".ckpt", ".pkl", ".pickle", ".bin", ".tar")
_SHA256 = re.compile(r"[0-9a-f]{64}")
# What the JSON must hold, and of which type (the weights' file name is recorded, but the pair is
# found by the checkpoint's own name, so that a renamed pair still loads).
_REQUIRED = (("config", dict, "an object"), ("metadata", dict, "an object"), ("weights", str, "a file name"),
             ("sha256", str, "a string"))


def _paths(path: str | os.PathLike) -> tuple[Path, Path]:
    """(NAME.safetensors, NAME.json) of a checkpoint given as NAME, NAME.json or NAME.safetensors."""
    p = Path(path)
    if not p.name:
        raise InputError(f"{str(path)!r}: expected a checkpoint NAME, NAME.json or NAME.safetensors")
    if p.suffix.lower() in _PICKLE_SUFFIXES:
        raise InputError(f"{p}: not a lanegraph checkpoint (NAME.json + NAME.safetensors); pickled files such as "
                         "torch.save output are never unpickled here")
    # Only the pair's own suffixes are stripped: Path.with_suffix would take "m.v2" for "m" (another checkpoint).
    name = p.name
    for suffix in (".json", ".safetensors"):
        if name.endswith(suffix) and len(name) > len(suffix):
            name = name[: -len(suffix)]
            break
    return p.with_name(name + ".safetensors"), p.with_name(name + ".json")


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
    """Where the weights with this checksum wait until they are renamed to ``weights_path``. The name ends
    in ".pending", never ".safetensors" or ".json", so it is no file of any checkpoint, nor another's pending."""
    return weights_path.with_name(f"{weights_path.name}.{sha256[:16]}.pending")


def _write_pair(weights_path: Path, meta_path: Path, blob: bytes, meta: dict) -> Path:
    """The weights and their JSON, so that a kill at any moment leaves a readable checkpoint (module docstring)."""
    pending = _pending(weights_path, meta["sha256"])
    atomic_write_bytes(pending, blob)
    atomic_write_text(meta_path, json.dumps(meta, indent=1) + "\n")  # the commit point
    os.replace(pending, weights_path)
    _remove_leftovers(weights_path, meta_path)
    return meta_path


def _leftover(weights_path: Path, meta_path: Path) -> re.Pattern:
    """Names of what a killed save of this checkpoint can leave: pending weights, and the temporary files
    of atomic_write_bytes (".<destination name>.<random>.tmp") of the pending weights and of the JSON."""
    pending = re.escape(weights_path.name) + r"\.[0-9a-f]{16}\.pending"
    return re.compile(rf"{pending}|\.(?:{pending}|{re.escape(meta_path.name)})\.[a-z0-9_]+\.tmp")


def _remove_leftovers(weights_path: Path, meta_path: Path) -> None:
    """After a commit: the files of :func:`_leftover`'s form (the committed JSON points at neither)."""
    pattern = _leftover(weights_path, meta_path)
    for stale in weights_path.parent.iterdir():
        if pattern.fullmatch(stale.name):
            with contextlib.suppress(OSError):  # the save is committed: a file that will not go is no failure
                stale.unlink()


# A training run keeps the weights of its last two validations as VALIDATED + step ("validated-4500"): what
# shows whether the run has reached its plateau (lanegraph.experiments.plateau_check), whichever was best.
VALIDATED = "validated-"


def validated_checkpoints(folder: str | os.PathLike) -> list[Path]:
    """The ``validated-STEP.json`` checkpoints of a run folder, in the order of their steps."""
    found = [(int(m.group(1)), p) for p in Path(folder).glob(f"{VALIDATED}*.json")
             if (m := re.fullmatch(rf"{VALIDATED}(\d+)\.json", p.name))]
    return [p for _, p in sorted(found)]


def remove_checkpoint(path: str | os.PathLike) -> None:
    """Delete a checkpoint pair: its JSON first (the pair's commit point: without it the weights are no
    checkpoint), then its weights."""
    weights_path, meta_path = _paths(path)
    meta_path.unlink(missing_ok=True)
    weights_path.unlink(missing_ok=True)


def read_checkpoint(path: str | os.PathLike) -> tuple[dict, dict[str, torch.Tensor]]:
    """(meta, tensors) of a checkpoint, verified; any problem is one InputError naming the file."""
    from safetensors.torch import load

    weights_path, meta_path = _paths(path)
    for _ in range(2):  # a save may commit between reading the JSON and the weights: then read both again
        meta = _read_meta(meta_path)
        want = meta["sha256"]
        blob = _read_weights(weights_path, want)
        if blob is None:  # a writer killed between the JSON and the rename (module docstring)
            blob = _read_weights(_pending(weights_path, want), want)
        if blob is not None:
            break
    else:
        if not weights_path.exists():
            raise InputError(f"{weights_path}: checkpoint weights not found")
        raise InputError(f"{weights_path}: checksum mismatch with {meta_path.name} (truncated or modified)")
    try:
        tensors = load(blob)
    except Exception as e:
        raise InputError(f"{weights_path}: unreadable safetensors ({e})") from None
    return meta, tensors


def _read_meta(meta_path: Path) -> dict:
    """A checkpoint's JSON with every key it needs, of the right type; else one InputError naming the key."""
    meta = read_json_file(meta_path)
    if not isinstance(meta, dict):
        raise InputError(f"{meta_path}: not a lanegraph checkpoint (a JSON object with format {FORMAT!r} expected)")
    if "format" not in meta:
        raise InputError(f"{meta_path}: format: missing (not a lanegraph checkpoint: format {FORMAT!r} expected)")
    if meta["format"] != FORMAT:
        raise InputError(f"{meta_path}: format: {meta['format']!r} (not a lanegraph checkpoint: {FORMAT!r} expected)")
    for key, kind, what in _REQUIRED:
        if key not in meta:
            raise InputError(f"{meta_path}: {key}: missing")
        if not isinstance(meta[key], kind):
            raise InputError(f"{meta_path}: {key}: expected {what}, got {type(meta[key]).__name__}")
    if not _SHA256.fullmatch(meta["sha256"]):
        raise InputError(f"{meta_path}: sha256: expected 64 lowercase hex digits, got {meta['sha256'][:80]!r}")
    return meta


def _read_weights(path: Path, sha256: str) -> bytes | None:
    """The file's bytes if it exists and has this checksum, else None."""
    try:
        blob = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e})") from None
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


def compact_training_checkpoint(src: str | os.PathLike, dst: str | os.PathLike) -> Path:
    """A training checkpoint with its optimizer moments (Adam's ``exp_avg``, ``exp_avg_sq``) in bfloat16 and
    everything else as it is, written atomically to ``dst`` — what a record keeps of a training that must
    go on elsewhere: a third smaller, and it resumes (the optimizer casts the moments back to its
    parameters' float32). The resumed run then differs from an uninterrupted one by that rounding of the
    moments (bfloat16 keeps float32's range and 8 bits of mantissa). The metadata says ``optimizer_dtype``."""
    meta, tensors = read_checkpoint(src)
    moments = ("/exp_avg", "/exp_avg_sq")
    out = {k: (v.to(torch.bfloat16) if k.startswith("extra/opt/") and k.endswith(moments) and v.dtype == torch.float32
               else v) for k, v in tensors.items()}
    return _write_model_checkpoint(dst, out, meta["config"], {**meta.get("metadata", {}), "optimizer_dtype": "bfloat16"})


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
        if m["config"].get("model") != meta["config"].get("model"):
            raise InputError(f"{src}: another model config than {sources[-1]}; only checkpoints of one model average")
        if {k for k in tensors if k.startswith("model/")} != set(names):
            raise InputError(f"{src}: other tensors than {sources[-1]}")
    mean = {name: sum(w * t[name].double() for w, (_, t) in zip(weights, read)).to(last[name].dtype)
            if last[name].is_floating_point() else last[name] for name in names}
    averaged = {"averaged_from": [str(s) for s in sources], "average_weights": weights}
    return _write_model_checkpoint(dst, mean, meta["config"], {**meta.get("metadata", {}), **averaged, **(metadata or {})})


def load_model(path: str | os.PathLike, device: str = "cpu") -> tuple[torch.nn.Module, TrainConfig, dict]:
    """Rebuild the model from a checkpoint's config and load its weights (strictly). The config is first
    checked against the tensors' shapes, so a config that does not describe them is refused before the
    model is built (:mod:`lanegraph.models.model_size`)."""
    meta, tensors = read_checkpoint(path)
    _, meta_path = _paths(path)
    config = config_from_dict(meta["config"], f"{meta_path}: config")
    # The checkpoint carries every weight: do not read (or download) the backbone's initial weights again.
    model_config = dataclasses.replace(config.model, weights="none")
    state = {k[len("model/"):]: v for k, v in tensors.items() if k.startswith("model/")}
    try:
        check_config_fits_tensors(model_config, {k: v.shape for k, v in state.items()})
        model = build_model(model_config)
    except ValueError as e:  # InputError, or a model's own check of a value (e.g. aggregation)
        raise InputError(f"{meta_path}: config: {str(e).splitlines()[0]}") from None
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise InputError(f"{meta_path}: weights do not fit the configured model ({str(e).splitlines()[0][:160]})") from None
    return model.to(device), config, meta["metadata"]
