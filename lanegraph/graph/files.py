"""Reading and writing lane-graph files: one JSON object (``.json``) or JSON Lines (``.jsonl``).

Readers validate everything (docs/design.md §4.1) and raise :class:`InputError` with the file, the line
and the field at fault (the file itself is opened and parsed by :mod:`lanegraph.input_files`, under its
bulk size limit: prediction files may be large); writers are atomic.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterable

from lanegraph.atomic_files import atomic_write_text
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.input_files import BULK_LIMIT_BYTES, read_json_file, read_jsonl_file


def read_lane_graphs(path: str | os.PathLike) -> list[LaneGraph]:
    """Lane graphs from a ``.jsonl`` file (one per line) or a ``.json`` file (one object or a list)."""
    path = Path(path)
    if path.suffix == ".jsonl":
        return [LaneGraph.from_dict(obj, f"{path}:{n}") for n, obj in read_jsonl_file(path)]
    data = read_json_file(path, limit=BULK_LIMIT_BYTES)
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
