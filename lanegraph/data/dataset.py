"""The torch Dataset of lane-graph samples: a labelled reference frame with past and future frames.

One reader serves every source: sequences on disk (:class:`~lanegraph.data.sequence_format.DiskSequence`)
and synthetic ones generated on the fly (:mod:`lanegraph.data.synthetic_splits`). Frames around the
reference are chosen by a :class:`FrameSampling`: at fixed spacing for evaluation (the paper tests
with 2 s between frames), or at random offsets within a window for training (the paper trains with
frames sampled within 4 s). Requested frames that fall outside the sequence are left out — the
models accept any number of frames — and the sample says how many were missing.

The camera travels as explicit tensors (K, ``ego_from_cam``, poses and ``cam_from_ref_ground``,
the transform from the reference frame's cam-ground frame into each frame's camera).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from typing import Sequence as Seq

import numpy as np
import torch

from lanegraph.data.batch import Sample
from lanegraph.data.sequence_format import Sequence, open_split
from lanegraph.errors import InputError
from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.geometry.bev_warp import cam_from_reference_ground
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.graph.raster import rasterize_centerlines


@dataclass(frozen=True)
class FrameSampling:
    """Which frames accompany the reference frame.

    Fixed (``window_s`` None): ``past`` frames at −spacing, −2·spacing, … and ``future`` frames at
    +spacing, … seconds. Random (``window_s`` set): ``past`` offsets uniform in
    [−window, −min_gap] and ``future`` ones in [min_gap, window], drawn anew per sample and epoch.
    With ``random_frames`` (random offsets only) a sample then keeps a random number of them: the
    window has 1 … past+future+1 frames with equal chance, the reference always among them, the
    others a uniformly drawn subset of that size (the offsets drawn first, so those kept are the ones
    the full window would have had).
    """

    past: int = 1
    future: int = 1
    spacing_s: float = 2.0
    window_s: float | None = None
    min_gap_s: float = 0.25
    random_frames: bool = False

    def offsets(self, rng: np.random.Generator | None) -> np.ndarray:
        if self.window_s is None or rng is None:
            past = -self.spacing_s * np.arange(self.past, 0, -1)
            future = self.spacing_s * np.arange(1, self.future + 1)
        else:
            past = np.sort(rng.uniform(-self.window_s, -self.min_gap_s, self.past))
            future = np.sort(rng.uniform(self.min_gap_s, self.window_s, self.future))
            if self.random_frames:
                n_other = self.past + self.future
                keep = np.zeros(n_other, dtype=bool)
                keep[rng.choice(n_other, int(rng.integers(0, n_other + 1)), replace=False)] = True
                past, future = past[keep[:self.past]], future[keep[self.past:]]
        return np.concatenate([past, [0.0], future])


def open_sequences(spec: str, split: str | None = None, limit: int | None = None) -> list:
    """``synthetic:<split>`` or a §4.2 folder (with ``split``) → sequences."""
    if spec.startswith("synthetic:"):
        from lanegraph.data.synthetic_splits import benchmark_sequences

        return benchmark_sequences(spec.split(":", 1)[1], limit)
    if not os.path.isdir(spec):
        raise InputError(f"{spec}: not a dataset folder (nor synthetic:<split>)")
    seqs = open_split(spec, split or "val")
    return seqs[:limit] if limit is not None else seqs


class _FrameStore:
    """One LRU store of frames shared by the sequences of a :func:`cached_sequences` call."""

    def __init__(self, max_frames: int | None) -> None:
        from collections import OrderedDict

        self.max_frames, self.images = max_frames, OrderedDict()

    def get(self, key, load):
        if key in self.images:
            self.images.move_to_end(key)
            return self.images[key]
        img = load()
        self.images[key] = img
        if self.max_frames is not None and len(self.images) > self.max_frames:
            self.images.popitem(last=False)
        return img


class CachedFrames:
    """A sequence whose decoded or rendered frames are kept in a shared store (see :func:`cached_sequences`)."""

    def __init__(self, seq, store: _FrameStore) -> None:
        self.seq, self.name, self._store = seq, seq.name, store
        self._frames, self._camera, self._labels = None, None, {}

    # Camera, frame list and labels are small and kept for good: reading them again would rebuild a
    # synthetic scene (or re-read a label file) that the images no longer need.
    @property
    def camera(self):
        if self._camera is None:
            self._camera = self.seq.camera
        return self._camera

    @property
    def frames(self):
        if self._frames is None:
            self._frames = self.seq.frames
        return self._frames

    def image(self, position: int) -> np.ndarray:
        return self._store.get((id(self), position), lambda: self.seq.image(position))

    def label(self, position: int):
        if position not in self._labels:
            self._labels[position] = self.seq.label(position)
        return self._labels[position]

    def labelled_positions(self) -> list[int]:
        return _labelled_positions(self.seq)


def cached_sequences(sequences, max_frames: int | None = 128) -> list[CachedFrames]:
    """Sequences that keep their last ``max_frames`` frames (all: None) between reads.

    Evaluation at fixed spacing reads each keyframe up to three times (as a reference and as a
    neighbour) and a synthetic frame costs a render; several evaluations of the same frames (the
    paper benchmark) keep them all.
    """
    store = _FrameStore(max_frames)
    return [CachedFrames(s, store) for s in sequences]


def _labelled_positions(seq) -> list[int]:
    if hasattr(seq, "labelled_positions"):
        return list(seq.labelled_positions())
    return [p for p, f in enumerate(seq.frames) if f.keyframe and seq.label(p) is not None]


def evenly_spaced(items: list, k: int) -> list:
    """``k`` of ``items`` spread evenly from the first to the last (all of them when there are ≤ k)."""
    if len(items) <= k:
        return list(items)
    if k == 1:
        return [items[len(items) // 2]]
    return [items[round(i * (len(items) - 1) / (k - 1))] for i in range(k)]


class LaneGraphDataset(torch.utils.data.Dataset):
    """Samples (:class:`~lanegraph.data.batch.Sample`) of every labelled frame of ``sequences``.

    Args:
        sequences: objects with the :class:`~lanegraph.data.sequence_format.Sequence` interface.
        sampling: which frames accompany each reference frame.
        grid: the BEV target grid (for the centerline raster).
        seed: random offsets (and, with ``random_frames``, which frames are kept) are drawn from
            (seed, epoch, index), so runs are reproducible.
        positions: reference frames per sequence (positions in its frame list) instead of its labelled
            frames — for prediction, where frames need no label (their samples then carry an empty
            ground truth and ``labelled`` False).
        frames_per_sequence: keep only this many labelled frames of each sequence, evenly spaced over
            it (first and last included): a validation set over many sequences at a bounded cost.
    """

    def __init__(self, sequences: Seq[Sequence], sampling: FrameSampling = FrameSampling(), grid: BEVGrid = TARGET_GRID,
                 seed: int = 0, positions: Seq[Seq[int]] | None = None, frames_per_sequence: int | None = None) -> None:
        self.sequences = list(sequences)
        self.sampling = sampling
        self.grid = grid
        self.seed = seed
        self.epoch = 0
        self.require_labels = positions is None
        if frames_per_sequence is not None and frames_per_sequence < 1:
            raise InputError(f"frames_per_sequence: expected >= 1 (or none for all), got {frames_per_sequence}")
        if positions is None:
            positions = [_labelled_positions(seq) for seq in self.sequences]
            if frames_per_sequence is not None:
                positions = [evenly_spaced(ps, frames_per_sequence) for ps in positions]
        elif len(positions) != len(self.sequences):
            raise ValueError("positions: expected one list per sequence")
        self.index = [(si, int(pos)) for si, ps in enumerate(positions) for pos in ps]
        self._warned_missing = False

    def __len__(self) -> int:
        return len(self.index)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def frame_positions(self, item: int) -> tuple[list[int], int, int]:
        """Positions of the sample's frames in its sequence, the reference's place among them, and how many are missing."""
        si, ref_pos = self.index[item]
        seq = self.sequences[si]
        rng = None if self.sampling.window_s is None else np.random.default_rng([self.seed, self.epoch, item])
        offsets = self.sampling.offsets(rng)
        times = np.array([f.timestamp_s for f in seq.frames])
        t_ref = times[ref_pos]
        tol = 0.6 * float(np.median(np.diff(times))) if len(times) > 1 else 0.0
        positions, ref, missing = [], 0, 0
        for off in offsets:
            if off == 0.0:
                ref = len(positions)
                positions.append(ref_pos)
                continue
            k = int(np.argmin(np.abs(times - (t_ref + off))))
            if abs(times[k] - (t_ref + off)) > tol or k == ref_pos or k in positions:
                missing += 1
                continue
            positions.append(k)
        return positions, ref, missing

    def __getitem__(self, item: int) -> Sample:
        """One :class:`~lanegraph.data.batch.Sample`: the reference frame of ``index[item]`` with its window."""
        si, ref_pos = self.index[item]
        seq = self.sequences[si]
        positions, ref, missing = self.frame_positions(item)
        cam = seq.camera
        poses = np.stack([seq.frames[p].world_from_ego for p in positions])
        images = np.stack([seq.image(p) for p in positions])  # (T, H, W, 3)
        # Said once the frames have loaded (a bad image is then the only line a failing run prints).
        if missing and not self._warned_missing:
            print(f"lanegraph: {seq.name}: {missing} requested frame(s) around frame {seq.frames[ref_pos].index} are "
                  "not in the sequence (before its start, after its end or in a gap); using the frames available "
                  "(reported once)", file=sys.stderr)
            self._warned_missing = True
        graph = seq.label(ref_pos)
        labelled = graph is not None
        if graph is None:
            if self.require_labels:
                raise InputError(f"{seq.name}: frame {seq.frames[ref_pos].index} has no label")
            graph = LaneGraph.empty(f"{seq.name}/{seq.frames[ref_pos].index}")
        cam_from_ref = cam_from_reference_ground(cam.ego_from_cam, poses, seq.frames[ref_pos].world_from_ego)
        t_ref = seq.frames[ref_pos].timestamp_s
        return Sample(
            images=torch.from_numpy(np.ascontiguousarray(images.transpose(0, 3, 1, 2))),
            K=torch.from_numpy(np.repeat(cam.K[None], len(positions), axis=0)).float(),
            ego_from_cam=torch.from_numpy(cam.ego_from_cam).float(),
            world_from_ego=torch.from_numpy(poses),
            cam_from_ref_ground=torch.from_numpy(cam_from_ref),
            offsets_s=torch.tensor([seq.frames[p].timestamp_s - t_ref for p in positions], dtype=torch.float32),
            ref=ref,
            control_points=torch.from_numpy(graph.control_points).float(),
            adjacency=torch.from_numpy(graph.adjacency(0.5)),
            centerlines=torch.from_numpy(rasterize_centerlines(graph, self.grid)),
            sample_id=graph.sample_id,
            missing=missing,
            labelled=labelled,
        )


class SceneGroupedSampler(torch.utils.data.Sampler):
    """Shuffled order that visits a few scenes at a time, so on-the-fly synthetic scenes are built once per epoch.

    Scenes are shuffled and taken ``scenes_at_once`` at a time; the samples of those scenes are
    shuffled together. One scene at a time gives the cheapest order but batches of near-identical
    frames; a handful keeps batches varied while only that many built scenes are held in memory.
    ``samples_per_scene`` (None: all) takes only that many of each scene's samples per epoch, drawn
    anew each epoch: a schedule of N samples then visits about N / samples_per_scene scenes instead
    of N / (samples a scene has), at the cost of building a scene for fewer samples.
    """

    def __init__(self, dataset: LaneGraphDataset, seed: int = 0, scenes_at_once: int = 1,
                 samples_per_scene: int | None = None) -> None:
        if scenes_at_once < 1:
            raise ValueError(f"scenes_at_once: expected >= 1, got {scenes_at_once}")
        if samples_per_scene is not None and samples_per_scene < 1:
            raise InputError(f"data.samples_per_scene: expected >= 1 (or null for all), got {samples_per_scene}")
        self.dataset, self.seed, self.epoch, self.scenes_at_once = dataset, seed, 0, scenes_at_once
        self.samples_per_scene = samples_per_scene

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def _by_scene(self) -> dict[int, list[int]]:
        by_scene: dict[int, list[int]] = {}
        for item, (si, _) in enumerate(self.dataset.index):
            by_scene.setdefault(si, []).append(item)
        return by_scene

    def __len__(self) -> int:
        if self.samples_per_scene is None:
            return len(self.dataset)
        return sum(min(len(v), self.samples_per_scene) for v in self._by_scene().values())

    def scenes_visited(self, samples: int) -> int:
        """Distinct scenes among the first ``samples`` samples of the order, epochs in turn from epoch 0:
        the scenes a training of that many samples learns from."""
        seen: set[int] = set()
        n = len(self)
        for epoch in range(-(-samples // n) if n else 0):
            order = SceneGroupedSampler(self.dataset, self.seed, self.scenes_at_once, self.samples_per_scene)
            order.set_epoch(epoch)
            seen.update(self.dataset.index[i][0] for i in list(order)[:samples - epoch * n])
        return len(seen)

    def __iter__(self):
        rng = np.random.default_rng([self.seed, self.epoch])
        by_scene = self._by_scene()
        scenes = rng.permutation(list(by_scene)).tolist()
        k = self.samples_per_scene
        for start in range(0, len(scenes), self.scenes_at_once):
            group = scenes[start:start + self.scenes_at_once]
            if k is None:
                items = [item for si in group for item in by_scene[si]]
            else:
                items = [item for si in group for item in
                         rng.choice(by_scene[si], size=min(k, len(by_scene[si])), replace=False).tolist()]
            yield from rng.permutation(items).tolist()
