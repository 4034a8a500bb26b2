"""Reading and writing lane-graph files: one JSON object (``.json``) or JSON Lines (``.jsonl``).

Readers validate everything (docs/design.md §4.1) and raise :class:`InputError` with the file, the line
and the field at fault; writers are atomic.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterable

from lanegraph.atomic_files import atomic_write_text
from lanegraph.errors import InputError
from lanegraph.graph.lane_graph import LaneGraph


class _NonFinite:
    """Stands in for a NaN/Infinity while parsing, so that the error can name where it was."""

    def __init__(self, word: str) -> None:
        self.word = word


def _find_non_finite(obj: object, where: str = "") -> tuple[str, str] | None:
    """(field path such as ``K[0][0]``, the word) of the first NaN/Infinity in a parsed document."""
    if isinstance(obj, _NonFinite):
        return where or "value", obj.word
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for key, value in items:
        found = _find_non_finite(value, f"{where}.{key}" if isinstance(key, str) and where else
                                 key if isinstance(key, str) else f"{where}[{key}]")
        if found:
            return found
    return None


def parse_json(text: str, source: str) -> object:
    """``json.loads`` that rejects NaN/Infinity (naming the field) and reports errors as one line naming ``source``."""
    seen: list[_NonFinite] = []

    def constant(word: str) -> _NonFinite:
        seen.append(_NonFinite(word))
        return seen[-1]

    try:
        obj = json.loads(text, parse_constant=constant)
    except ValueError as e:
        raise InputError(f"{source}: malformed JSON ({e})") from None
    if seen:  # only then is the document walked: no cost for ordinary files
        field, word = _find_non_finite(obj) or ("value", seen[0].word)
        raise InputError(f"{source}: {field}: {word} is not a number JSON allows")
    return obj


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
