"""Benchmarks behind ``lanegraph bench``: each returns a dict of numbers measured in one run."""

from __future__ import annotations

import os
import time


def _one_core() -> None:
    """Pin the process to one core and one thread, as the targets are stated per core."""
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    except (AttributeError, OSError):
        pass
    import cv2

    cv2.setNumThreads(1)


def bench_synth(sequences: int = 2, frames: int = 241, width: int = 800, height: int = 448, first_seed: int = 900_000) -> dict:
    """Frames per second of the synthetic world on one core: building each scene plus rendering its frames.

    ``frames_per_s`` counts everything a consumer waits for (scene construction amortised over the
    sequence); ``render_frames_per_s`` the per-frame rendering alone; labels are per keyframe.
    """
    _one_core()
    from lanegraph.synthetic_world import SynthConfig, SyntheticSequence

    config = SynthConfig(width=width, height=height, duration_s=(frames - 1) / 12.0)
    SyntheticSequence(first_seed - 1, SynthConfig(width=width, height=height, duration_s=1.0)).render(0)  # warm-up
    build_s = render_s = label_s = 0.0
    n_frames = n_labels = 0
    for k in range(sequences):
        t0 = time.perf_counter()
        seq = SyntheticSequence(first_seed + k, config)
        t1 = time.perf_counter()
        for i in range(len(seq)):
            seq.render(i)
        t2 = time.perf_counter()
        for i in range(0, len(seq), config.keyframe_every):
            seq.label(i)
            n_labels += 1
        t3 = time.perf_counter()
        build_s += t1 - t0
        render_s += t2 - t1
        label_s += t3 - t2
        n_frames += len(seq)
    return {
        "frames_per_s": n_frames / (build_s + render_s + label_s),
        "render_frames_per_s": n_frames / render_s,
        "scene_build_s": build_s / sequences,
        "label_ms": 1000 * label_s / max(n_labels, 1),
        "frames": n_frames,
        "size": [width, height],
    }
