"""PostMerge's thresholds on their own: the command line shows their defaults in ``--help``, which
must not import :mod:`lanegraph.graph.postmerge` (numpy) or the predictor (torch) to do so."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PostMergeThresholds:
    """PostMerge's thresholds; the defaults were chosen on synthetic validation data (docs/postmerge.md)."""

    prob: float = 0.3
    direction: float = 0.95
    distance_m: float = 1.5
