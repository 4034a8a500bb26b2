"""The synthetic benchmark: fixed seeds for train / val / test, so every result is reproducible.

``--data synthetic:<split>`` anywhere on the command line means these sequences, generated on the
fly with the default :class:`~lanegraph.sim.world.SynthConfig` (800×448, 20 s at 12 Hz,
keyframes at 2 Hz, 41 labelled frames a sequence):

| split | seeds | sequences |
|---|---|---|
| train | 100000 – 100999 | 1000 |
| val | 200000 – 200049 | 50 |
| test | 300000 – 300049 | 50 |

Never tune on ``test``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from lanegraph.data.sequence_format import FrameInfo
from lanegraph.errors import InputError
from lanegraph.sim.world import SynthConfig, SyntheticSequence

SPLITS: dict[str, tuple[int, int]] = {"train": (100_000, 1000), "val": (200_000, 50), "test": (300_000, 50)}


def split_seeds(split: str, limit: int | None = None) -> list[int]:
    if split not in SPLITS:
        raise InputError(f"synthetic:{split}: unknown split (expected one of {', '.join(SPLITS)})")
    first, count = SPLITS[split]
    return list(range(first, first + (count if limit is None else min(limit, count))))


# Training visits a few scenes at a time (SceneGroupedSampler): keep that many built (~150 MB each).
@lru_cache(maxsize=8)
def _built(seed: int, config: SynthConfig) -> SyntheticSequence:
    return SyntheticSequence(seed, config)


class LazySyntheticSequence:
    """A synthetic sequence that is only built when its frames are first needed.

    The labelled positions follow from the config alone, so a dataset can index thousands of
    sequences without building any.
    """

    def __init__(self, seed: int, config: SynthConfig = SynthConfig()) -> None:
        self.seed, self.config = seed, config
        self.name = f"synth{seed:06d}"

    @property
    def built(self) -> SyntheticSequence:
        return _built(self.seed, self.config)

    @property
    def camera(self):
        return self.built.camera

    @property
    def frames(self) -> list[FrameInfo]:
        return self.built.frames

    def image(self, position: int) -> np.ndarray:
        return self.built.image(position)

    def label(self, position: int):
        return self.built.label(position) if position % self.config.keyframe_every == 0 else None

    def true_map(self, near_m: float = 100.0):
        """The world's lanes near the drive (:meth:`SyntheticSequence.true_map`)."""
        return self.built.true_map(near_m)

    def labelled_positions(self) -> list[int]:
        return list(range(0, self.config.n_frames, self.config.keyframe_every))


def benchmark_sequences(split: str, limit: int | None = None, config: SynthConfig = SynthConfig()) -> list[LazySyntheticSequence]:
    return [LazySyntheticSequence(s, config) for s in split_seeds(split, limit)]


def road_kinds(split: str, limit: int | None = None, config: SynthConfig = SynthConfig()) -> dict[str, dict]:
    """The kind of road each sequence of a split drives, by sequence name: ``layout`` (one of
    :data:`~lanegraph.sim.road_layouts.LAYOUTS`), ``left_hand`` (traffic side) and ``rolling`` (terrain with
    slopes, where the flat-ground warp is off). Follows from the seeds alone: the sequences are built,
    not rendered (about a second each)."""
    out = {}
    for seed in split_seeds(split, limit):
        seq = SyntheticSequence(seed, config)
        out[seq.name] = {"layout": seq.layout, "left_hand": seq.left_hand, "rolling": not seq.terrain.flat}
    return out
