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


def random_lane_graphs(n: int, lanes: int = 10, seed: int = 0, noise_m: float = 0.8) -> tuple[list, list]:
    """n ground-truth graphs of ``lanes`` random lanes with chained edges, and noisy predictions of them."""
    import numpy as np

    from lanegraph.lane_graph import LaneGraph

    rng = np.random.default_rng(seed)
    gts, preds = [], []
    for k in range(n):
        start = np.stack([rng.uniform(-20, 20, lanes), rng.uniform(2, 20, lanes)], axis=1)
        end = start + np.stack([rng.uniform(-10, 10, lanes), rng.uniform(15, 30, lanes)], axis=1)
        mid = (start + end) / 2 + rng.normal(0, 2, (lanes, 2))
        cp = np.stack([start, mid, end], axis=1)
        edges = np.stack([np.arange(lanes - 1), np.arange(1, lanes)], axis=1)
        gts.append(LaneGraph(cp, edges=edges, sample_id=f"bench/{k:06d}"))
        q = lanes + int(rng.integers(-2, 3))
        idx = rng.integers(0, lanes, q)
        pcp = cp[idx] + rng.normal(0, noise_m, (q, 3, 2))
        pairs = np.stack(np.meshgrid(np.arange(q), np.arange(q), indexing="ij"), -1).reshape(-1, 2)
        preds.append(LaneGraph(pcp, rng.uniform(0, 1, q), pairs, rng.uniform(0, 1, len(pairs)), sample_id=f"bench/{k:06d}"))
    return gts, preds


def bench_score(samples: int = 1000, lanes: int = 10) -> dict:
    """Samples per second of :class:`~lanegraph.stsu_metrics.STSUMetrics` on one core (all pairs scored)."""
    _one_core()
    from lanegraph.stsu_metrics import STSUMetrics

    gts, preds = random_lane_graphs(samples, lanes)
    metrics = STSUMetrics()
    for g, p in zip(gts[:20], preds[:20]):  # warm-up
        metrics.update(p, g)
    metrics = STSUMetrics()
    t0 = time.perf_counter()
    for g, p in zip(gts, preds):
        metrics.update(p, g)
    result = metrics.compute()
    elapsed = time.perf_counter() - t0
    return {"samples_per_s": samples / elapsed, "samples": samples, "lanes_per_sample": lanes, "M-F": result["M-F"]}


def bench_model(checkpoint: str | None = None, frames: tuple[int, ...] = (1, 3, 5), repeats: int = 5,
                image_size: tuple[int, int] = (800, 448), device: str = "cpu") -> dict:
    """Milliseconds per output (one lane graph) of a checkpoint's model, recomputing every frame, for T frames.

    Inputs are frames of the synthetic benchmark's size (resized inside the model, as in evaluation);
    the median of ``repeats`` timed runs after one warm-up. Without a checkpoint, the shipped one
    (``checkpoints/synthetic.json``) is timed.
    """
    import numpy as np
    import torch

    from lanegraph.checkpoint import load_model
    from lanegraph.demo import SHIPPED_CHECKPOINT

    model, config, _ = load_model(checkpoint or SHIPPED_CHECKPOINT, device)
    model.eval()
    width, height = image_size
    K = torch.tensor([[0.8 * width, 0.0, width / 2], [0.0, 0.8 * width, height / 2], [0.0, 0.0, 1.0]], device=device)
    # Camera 1.5 m above the ground looking forward (y down): the ground lies at y = +1.5 in the camera frame.
    pose = torch.eye(4, device=device)
    pose[1, 3] = 1.5
    ms: dict[str, float] = {}
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for t in frames:
            images = (torch.rand(1, t, 3, height, width, generator=gen) * 255).to(torch.uint8).to(device)
            args = (images, K.expand(1, t, 3, 3), pose.expand(1, t, 4, 4), None, torch.tensor([t // 2], device=device))
            model(*args)  # warm-up
            times = []
            for _ in range(repeats):
                if device.startswith("cuda"):
                    torch.cuda.synchronize()
                t0 = time.perf_counter()
                model(*args)
                if device.startswith("cuda"):
                    torch.cuda.synchronize()
                times.append(time.perf_counter() - t0)
            ms[str(t)] = round(1000 * float(np.median(times)), 1)
    m = config.model
    return {"ms_per_output": {"recompute": ms}, "device": device, "threads": torch.get_num_threads(),
            "model": {"kind": m.kind, "backbone": m.backbone, "input": f"{m.image_width}x{m.image_height}",
                      "frames_given": f"{width}x{height}"}, "repeats": repeats}
