"""Reading and writing lane-graph files: one JSON object (``.json``) or JSON Lines (``.jsonl``).

Readers validate everything (DESIGN §4.1) and raise :class:`InputError` with the file, the line
and the field at fault; writers are atomic.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterable

from lanegraph.atomic_files import atomic_write_text
from lanegraph.errors import InputError
from lanegraph.lane_graph import LaneGraph


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number JSON allows")


def parse_json(text: str, source: str) -> object:
    """``json.loads`` that rejects NaN/Infinity and reports errors as one line naming ``source``."""
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except ValueError as e:
        raise InputError(f"{source}: malformed JSON ({e})") from None


def read_json_file(path: str | os.PathLike) -> object:
    """Read one JSON document; missing/unreadable/malformed files raise :class:`InputError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read ({e})") from None
    return parse_json(text, str(path))


def read_jsonl_file(path: str | os.PathLike) -> list[tuple[int, object]]:
    """Read JSON Lines → [(line number, object)], blank lines skipped."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read ({e})") from None
    return [(n, parse_json(line, f"{path}:{n}")) for n, line in enumerate(lines, start=1) if line.strip()]


def read_lane_graphs(path: str | os.PathLike) -> list[LaneGraph]:
    """Lane graphs from a ``.jsonl`` file (one per line) or a ``.json`` file (one object or a list)."""
    path = Path(path)
    if path.suffix == ".jsonl":
        return [LaneGraph.from_dict(obj, f"{path}:{n}") for n, obj in read_jsonl_file(path)]
    data = read_json_file(path)
    if isinstance(data, list):
        return [LaneGraph.from_dict(obj, f"{path}[{k}]") for k, obj in enumerate(data)]
    return [LaneGraph.from_dict(data, str(path))]


def write_lane_graphs(path: str | os.PathLike, graphs: Iterable[LaneGraph]) -> None:
    """Write lane graphs atomically: JSON Lines for ``.jsonl``, else one object (exactly one graph)."""
    path = Path(path)
    graphs = list(graphs)
    if path.suffix == ".jsonl":
        text = "".join(json.dumps(g.to_dict(), allow_nan=False) + "\n" for g in graphs)
    else:
        if len(graphs) != 1:
            raise ValueError(f"{path}: a .json file holds one lane graph; use .jsonl for {len(graphs)}")
        text = json.dumps(graphs[0].to_dict(), allow_nan=False, indent=1) + "\n"
    atomic_write_text(path, text)
