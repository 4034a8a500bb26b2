"""Benchmarks behind ``lanegraph bench``: each returns a dict of numbers measured in one run."""

from __future__ import annotations

import os
import time


def cpu_model(cpuinfo: str = "/proc/cpuinfo") -> str | None:
    """The CPU's model name as the kernel reports it (``cpuinfo``), or the platform's; None if neither says.
    Timings of the same code differ between CPUs by more than between runs: each timing names it."""
    import platform

    try:
        with open(cpuinfo, encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip() or None
    except OSError:
        pass
    return platform.processor() or None


def machine_description() -> str:
    """The machine a timing ran on, as records and documents name it: architecture, CPU model, cores, torch."""
    import platform

    import torch

    model = cpu_model()
    return (f"{platform.machine() or 'unknown'} CPU{f' ({model})' if model else ''}, {os.cpu_count()} cores, "
            f"torch {torch.__version__.split('+')[0]}")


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
    from lanegraph.sim.world import SynthConfig, SyntheticSequence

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

    from lanegraph.graph.lane_graph import LaneGraph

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
    """Samples per second of :class:`~lanegraph.metrics.stsu.STSUMetrics` on one core (all pairs scored)."""
    _one_core()
    from lanegraph.metrics.stsu import STSUMetrics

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


def bench_model(checkpoint: str | None = None, frames: tuple[int, ...] = (1, 3, 5), repeats: int = 15,
                image_size: tuple[int, int] = (800, 448), device: str = "cpu", streaming_frames: tuple[int, ...] = (1, 3, 5, 8)) -> dict:
    """Milliseconds per output (one lane graph) of a checkpoint's model, measured in one run.

    ``recompute``: every output runs the model on all T frames (the paper's way). ``streaming`` (for
    models with ``alignment="resample"``): frames are pushed one at a time into a
    :class:`~lanegraph.inference.streaming.StreamingPredictor` with T − 1 past frames, so an output costs one
    backbone pass plus re-aligning T cached maps; ``max_abs_diff`` is the largest difference of
    control points between the two ways on the same frames (T = 3 and the longest streaming window). Frames of the synthetic
    benchmark's size, resized inside the model as in evaluation; medians of ``repeats`` runs after a
    warm-up. Without a checkpoint, the shipped one (``lanegraph/shipped/synthetic.json``, package data) is timed.
    """
    import numpy as np
    import torch

    from lanegraph.experiments.demo import SHIPPED_CHECKPOINT
    from lanegraph.geometry.camera import Camera
    from lanegraph.geometry.rigid_transform import make_rigid, rotation_from_rpy
    from lanegraph.models.checkpoint import load_model
    from lanegraph.viz.example_scene import nuscenes_like_camera

    model, config, _ = load_model(checkpoint or SHIPPED_CHECKPOINT, device)
    model.eval()
    width, height = image_size
    camera: Camera = nuscenes_like_camera(width, height)
    rate = 12.0
    n = max(max(frames), max(streaming_frames)) + repeats + 2
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (height, width, 3), dtype=np.uint8) for _ in range(n)]
    # A drive straight ahead at 10 m/s with a slight turn.
    poses = [make_rigid(rotation_from_rpy(0.0, 0.0, 0.01 * k), np.array([10.0 * k / rate, 0.02 * k, 0.0])) for k in range(n)]

    def sync():
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    def recompute(t: int, last: int):
        from lanegraph.data.batch import Sample, collate_samples
        from lanegraph.geometry.bev_warp import cam_from_reference_ground
        from lanegraph.inference.predict import predict_batch

        idx = list(range(last - t + 1, last + 1))
        world_from_ego = np.stack([poses[i] for i in idx])
        sample = Sample(images=torch.from_numpy(np.stack([images[i] for i in idx]).transpose(0, 3, 1, 2).copy()),
                        K=torch.from_numpy(np.repeat(camera.K[None], t, 0)).float(),
                        ego_from_cam=torch.from_numpy(camera.ego_from_cam).float(),
                        world_from_ego=torch.from_numpy(world_from_ego),
                        # float64 as datasets give it
                        cam_from_ref_ground=torch.from_numpy(cam_from_reference_ground(camera.ego_from_cam,
                                                                                       world_from_ego, poses[last])),
                        offsets_s=torch.arange(-t + 1, 1, dtype=torch.float32) / rate, ref=t - 1,
                        control_points=torch.zeros(0, 3, 2), adjacency=torch.zeros(0, 0, dtype=torch.bool),
                        centerlines=torch.zeros(1, 1, dtype=torch.uint8), sample_id="bench", labelled=False)
        return predict_batch(model, collate_samples([sample]).to(device))[0]

    ms: dict[str, dict[str, float]] = {"recompute": {}}
    with torch.no_grad():
        for t in frames:
            recompute(t, t - 1)  # warm-up
            times = []
            for r in range(repeats):
                sync()
                t0 = time.perf_counter()
                recompute(t, t - 1 + r)
                sync()
                times.append(time.perf_counter() - t0)
            ms["recompute"][str(t)] = round(1000 * float(np.median(times)), 1)
    result: dict = {"ms_per_output": ms}
    if getattr(model, "alignment", None) == "resample":
        from lanegraph.inference.streaming import StreamingPredictor

        max_diff = 0.0
        # All windows stream the same frames side by side, each frame pushed into every one in turn,
        # so that a slow moment of the machine falls on all of them alike (the ratios stay fair).
        streams = {t: StreamingPredictor(model, camera, past=t - 1, future=0, spacing_s=1.0 / rate) for t in streaming_frames}
        times: dict[int, list[float]] = {t: [] for t in streaming_frames}
        for k in range(n):
            for t, stream in streams.items():
                sync()
                t0 = time.perf_counter()
                graph = stream.push(images[k], k / rate, poses[k])
                sync()
                if k >= t:  # the window is full (one more frame as warm-up)
                    times[t].append(time.perf_counter() - t0)
                if t in (3, max(streaming_frames)) and k in (t, n - 1) and graph is not None:
                    max_diff = max(max_diff, float(np.abs(graph.control_points - recompute(t, k).control_points).max()))
        ms["streaming"] = {str(t): round(1000 * float(np.median(v)), 1) for t, v in times.items()}
        result["max_abs_diff"] = max_diff
        for t in (3, 8):  # the window a causal user runs, and the long one (issue 22's target: at most 1.3)
            key = f"streaming_{t}_over_1"
            result[key] = round(ms["streaming"][str(t)] / ms["streaming"]["1"], 3) if str(t) in ms["streaming"] else None
        onnx_ms = _onnxruntime_ms(checkpoint or SHIPPED_CHECKPOINT, frames, repeats)
        if onnx_ms is not None:
            ms["onnxruntime_streaming"] = onnx_ms
    m = config.model
    result.update({"device": device, "threads": torch.get_num_threads(), "machine": machine_description(),
                   "model": {"kind": m.kind, "backbone": m.backbone, "input": f"{m.image_width}x{m.image_height}",
                             "alignment": getattr(m, "alignment", "warp"), "frames_given": f"{width}x{height}"},
                   "repeats": repeats})
    return result


def _onnxruntime_ms(checkpoint, frames: tuple[int, ...], repeats: int) -> dict[str, float] | None:
    """ONNX Runtime (CPU) ms per streaming output: the exported encoder on one new frame + the T-frame aggregator."""
    try:
        import onnxruntime as ort
    except ImportError:
        return None
    import tempfile

    import numpy as np

    from lanegraph.inference.onnx_export import _example_inputs, export_onnx
    from lanegraph.models.checkpoint import load_model

    model, _, _ = load_model(checkpoint)
    model.eval()
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for t in frames:
            files = export_onnx(checkpoint, f"{tmp}/m{t}.onnx", t)
            enc = ort.InferenceSession(str(files["encoder"]), providers=["CPUExecutionProvider"])
            agg = ort.InferenceSession(str(files["aggregator"]), providers=["CPUExecutionProvider"])
            (image, K, pose), (bev, mask, rel) = _example_inputs(model, t)
            enc_feed = dict(zip([i.name for i in enc.get_inputs()], [image.numpy(), K.numpy(), pose.numpy()]))
            agg_feed = dict(zip([i.name for i in agg.get_inputs()], [bev.numpy(), mask.numpy(), rel.numpy()]))
            times = []
            for r in range(repeats + 1):
                t0 = time.perf_counter()
                enc.run(None, enc_feed)
                agg.run(None, agg_feed)
                if r:  # the first run warms up
                    times.append(time.perf_counter() - t0)
            out[str(t)] = round(1000 * float(np.median(times)), 1)
    return out


def bench_train(config: str | None = None, overrides: tuple[str, ...] = (), steps: int = 10, warmup_steps: int = 2,
                schedule_samples: int = 12_000) -> dict:
    """Training throughput of a config: samples per hour over ``steps`` steps after ``warmup_steps``, split
    into the time spent waiting for the batches (reading or rendering frames, labels; with ``data.prefetch``
    what the background thread did not finish during the last step) and in the training step
    (forward, backward, update); and the distinct training scenes the first ``schedule_samples`` samples of
    its order visit (how varied a schedule of that length is — read off the order, nothing rendered).

    Nothing is written: the trainer's run folder is a temporary one. Timings on a shared machine move
    between runs; compare configs in one run (:func:`bench_train_pair`).
    """
    import tempfile

    from lanegraph.config import load_config
    from lanegraph.training.trainer import Trainer, build_train_sampler

    cfg = load_config(config, list(overrides))
    with tempfile.TemporaryDirectory(prefix="lanegraph-bench-train-") as tmp:
        trainer = Trainer(cfg, out_dir=tmp)
        data_s = step_s = 0.0
        batches = trainer.batches(0, warmup_steps + steps)
        for step in range(warmup_steps + steps):
            t0 = time.perf_counter()
            batch = next(batches)  # with data.prefetch, only the wait for a batch made during the last step
            t1 = time.perf_counter()
            trainer.train_step(batch)
            t2 = time.perf_counter()
            if step >= warmup_steps:
                data_s, step_s = data_s + t1 - t0, step_s + t2 - t1
        batches.close()
        samples = steps * cfg.optim.batch_size
        scenes = build_train_sampler(trainer.cfg, trainer.train_set).scenes_visited(schedule_samples)
    total = data_s + step_s
    return {"config": config or "defaults", "overrides": list(overrides), "steps": steps,
            "batch_size": cfg.optim.batch_size, "samples_per_hour": round(3600 * samples / total, 1),
            "data_s_per_sample": round(data_s / samples, 3), "step_s_per_sample": round(step_s / samples, 3),
            "schedule_samples": schedule_samples, "distinct_scenes": scenes,
            "training_scenes": len(trainer.train_set.sequences), "machine": machine_description()}


def bench_train_pair(config: str | None, overrides: tuple[str, ...], other: tuple[str, ...], steps: int = 10,
                     rounds: int = 2) -> dict:
    """Two variants of one config (``overrides`` vs ``overrides + other``) timed in alternation, ``rounds``
    each, in one run: the ratio of their throughputs is what to compare (the machine's load moves both)."""
    runs: dict[str, list[dict]] = {"base": [], "other": []}
    for _ in range(rounds):
        runs["base"].append(bench_train(config, overrides, steps))
        runs["other"].append(bench_train(config, tuple(overrides) + tuple(other), steps))
    best = {k: max(r["samples_per_hour"] for r in v) for k, v in runs.items()}
    return {"base": runs["base"][-1] | {"samples_per_hour": best["base"]},
            "other": runs["other"][-1] | {"samples_per_hour": best["other"]},
            "speed_ratio": round(best["other"] / best["base"], 3), "rounds": rounds}
