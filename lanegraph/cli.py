"""The ``lanegraph`` command line (docs/design.md §5).

Each subcommand is one function ``_cmd_<name>(args) -> int``. A user's mistake raises
:class:`~lanegraph.errors.InputError` somewhere below; :func:`main` turns it into one line on
stderr and exit status 2 — never a traceback. Machine-readable output (``--json``) goes to stdout
alone; logs and progress go to stderr. Building the parser imports nothing heavy (no torch, numpy,
OpenCV or matplotlib), so ``--help`` and ``--version`` answer at once; each subcommand imports what it
needs when it runs. ``bench`` has one sub-subcommand per MODE, each with only its own options.

Expected failures, each one line ``lanegraph COMMAND: error: ...`` on stderr and no traceback:

- :class:`~lanegraph.errors.InputError` (a bad file or value) — status 2;
- :class:`OSError` (an output or input place that cannot be written or read: missing, read-only,
  full, a file where a folder belongs) — ``PATH: reason``, status 2;
- :class:`MemoryError` (sizes beyond this machine) — status 1;
- a bad argument — argparse's message on one line, status 2; every numeric option is range-checked
  as it is parsed (the ``type=`` functions below), so no command starts on a NaN or a zero count;
- Ctrl-C — status 130.

Anything else (a TypeError, a plain ValueError of our own code) is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from lanegraph import __version__
from lanegraph.atomic_files import check_can_create  # standard library only: --help stays fast
from lanegraph.errors import InputError

# What --method postmerge does with the frame window (lanegraph.inference.predict.frame_window).
POSTMERGE_HELP = ("postmerge predicts each frame alone and merges the graphs; on a one-frame checkpoint it merges 1 past "
                  "and 1 future frame (PostMerge(3)) unless --past/--future say otherwise")
MAX_IMAGE_SIDE = 8192  # pixels: a larger --width/--height is a typo (a frame alone would be gigabytes)


def _integer(low: int, high: int | None = None) -> Callable[[str], int]:
    """An argparse ``type``: an integer from ``low`` (to ``high``)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"expected {low} to {high}, got {value}" if high is not None else
                                             f"expected at least {low}, got {value}")
        return value
    return parse


def _number(low: float | None = None, high: float | None = None, above: float | None = None,
            below: float | None = None) -> Callable[[str], float]:
    """An argparse ``type``: a finite number, at least ``low`` / at most ``high`` / greater than ``above`` /
    less than ``below``."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text}")
        if low is not None and high is not None and not low <= value <= high:
            raise argparse.ArgumentTypeError(f"expected a number from {low:g} to {high:g}, got {text}")
        if below is not None and (value >= below or (low is not None and value < low)):
            raise argparse.ArgumentTypeError(f"expected a number from {low:g} to below {below:g}, got {text}"
                                             if low is not None else f"expected a number below {below:g}, got {text}")
        if low is not None and value < low:
            raise argparse.ArgumentTypeError(f"expected at least {low:g}, got {text}")
        if above is not None and value <= above:
            raise argparse.ArgumentTypeError(f"expected a number above {above:g}, got {text}")
        return value
    return parse


COUNT = _integer(1)                      # sequences, steps, repeats, rounds, --limit, --every
NON_NEGATIVE = _integer(0)               # --past/--future (0: the reference alone), --max-pictures, --schedule-samples
SEED = _integer(0)                       # numpy refuses negative seeds
SIDE = _integer(1, MAX_IMAGE_SIDE)       # --width / --height
FRACTION = _number(0.0, 1.0)             # thresholds on probabilities
SHARE = _number(low=0.0, below=1.0)      # --val-fraction (1 would leave no train split)
COSINE = _number(-1.0, 1.0)              # --pm-direction
POSITIVE = _number(above=0.0)            # seconds, metres, frames per second
FINITE = _number()                       # --time-offset (either sign)


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (the §5 contract), ``lanegraph CMD: error: --opt: why``."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message.removeprefix('argument ')}\n")


def _cmd_demo(args: argparse.Namespace) -> int:
    check_can_create(args.out, folder=True)
    if args.example:
        from lanegraph.viz.example_scene import write_example

        for name, path in write_example(out_dir=args.out).items():
            print(f"{name}: {path}", file=sys.stderr)
        return 0
    if args.video:
        from lanegraph.experiments.demo import run_video_demo

        result = run_video_demo(out_dir=args.out, checkpoint=args.checkpoint, seed=args.seed, duration_s=args.duration,
                                progress=not args.quiet)
        print(f"lanegraph demo --video: {result['frames']} frames streamed, {result['graphs']} lane graphs "
              f"(past {result['window']['past']} frame(s) {result['window']['spacing_s']} s apart, causal) in "
              f"{result['seconds']} s", file=sys.stderr)
        for name in ("overlay", "still", "predictions"):
            print(f"  {name}: {result[name]}", file=sys.stderr)
        print(f"  input: {result['input']['video']} (+ poses.jsonl, camera.json)", file=sys.stderr)
        return 0
    from lanegraph.experiments.demo import run_demo

    result = run_demo(out_dir=args.out, checkpoint=args.checkpoint, seed=args.seed, duration_s=args.duration,
                      progress=not args.quiet)
    print(f"lanegraph demo: {result['samples']} keyframes of a fresh synthetic clip (seed {result['clip_seed']}) "
          f"in {result['seconds']} s: M-F {100 * result['M-F']:.1f} %, Detect {100 * result['Detect']:.1f} %, "
          f"C-F {100 * result['C-F']:.1f} %", file=sys.stderr)
    for name, path in result["written"].items():
        print(f"  {name}: {path}", file=sys.stderr)
    return 0


def _cmd_synth(args: argparse.Namespace) -> int:
    from lanegraph.sim.dataset_writer import contact_sheet, generate_dataset
    from lanegraph.sim.world import SynthConfig

    scenes_needed = ("--scenes N: the number of sequences to write (only an Argoverse 2 log's map, with its recorded "
                     "drive, has a default)")
    if args.scenes is None and not args.map:
        raise InputError(scenes_needed)
    check_can_create(args.out, folder=True)
    if args.preview:
        check_can_create(args.preview)  # before the rendering, not after it
    config = SynthConfig(width=args.width, height=args.height, duration_s=args.duration)
    world = None
    if args.map:
        from lanegraph.sim.map_import import given_world

        world = given_world(path=args.map, map_format=args.map_format)
        print(f"lanegraph synth: map {args.map}: {len(world.network.lanes)} lanes"
              + (", the log's recorded drive and front camera" if world.recorded is not None else ", random routes"),
              file=sys.stderr)
    elif args.map_format:
        raise InputError("--map-format: only with --map FILE")
    scenes = args.scenes
    if scenes is None:  # a recorded log is one drive: one sequence of it unless asked for more
        if world is None or world.recorded is None:
            raise InputError(scenes_needed)
        scenes = 1
    val_fraction = args.val_fraction if args.val_fraction is not None else 0.0 if scenes == 1 else 0.25
    splits = generate_dataset(out=args.out, scenes=scenes, seed=args.seed, config=config,
                              val_fraction=val_fraction, progress=not args.quiet, world=world)
    print(f"lanegraph synth: {_synth_summary(args, config, world, splits)}", file=sys.stderr)
    if args.preview:
        from lanegraph.data.sequence_format import DiskSequence
        from lanegraph.sim.dataset_writer import evenly_spaced_picks

        seqs = [DiskSequence(f"{args.out}/{n}") for v in splits.values() for n in v][:6]
        contact_sheet(evenly_spaced_picks(seqs), args.preview)
        print(f"lanegraph synth: contact sheet {args.preview}", file=sys.stderr)
    return 0


def _synth_summary(args: argparse.Namespace, config, world, splits: dict[str, list[str]]) -> str:
    """What synth wrote, sized to the sequences on disk: a recorded log's drive or a small map's routes may be
    shorter than --duration."""
    from lanegraph.sim.dataset_writer import sequence_frames

    frames = sequence_frames(args.out, [n for v in splits.values() for n in v])
    seconds = sorted((n - 1) / config.rate_hz for n in frames.values())
    span = f"{seconds[0]:.4g} s" if seconds[0] == seconds[-1] else f"{seconds[0]:.4g}–{seconds[-1]:.4g} s"
    text = (f"wrote {len(frames)} sequence{'s' if len(frames) != 1 else ''} to {args.out} ({len(splits['train'])} "
            f"train, {len(splits['val'])} val): {sum(frames.values())} frames, {span} each")
    short = sum(s < config.duration_s - 1e-9 for s in seconds)
    if short and world is not None and world.recorded is not None:
        text += f" (the recorded log is shorter than --duration {config.duration_s:g} s)"
    elif short:
        text += f" ({short} shortened from --duration {config.duration_s:g} s to fit the map's routes)"
    return text


def _cmd_train(args: argparse.Namespace) -> int:
    from lanegraph.config import load_config
    from lanegraph.training.trainer import Trainer

    cfg = load_config(path=args.config, overrides=args.overrides)
    check_can_create(args.out, folder=True)
    trainer = Trainer(cfg, out_dir=args.out)
    if args.resume:
        if trainer.resume():
            print(f"lanegraph train: resumed {args.out} at step {trainer.step}", file=sys.stderr)
        else:
            print(f"lanegraph train: nothing to resume in {args.out}; starting", file=sys.stderr)
    result = trainer.run(progress=not args.quiet, stop_after=args.stop_after)
    best = result["best_M-F"]  # None until a validation has run: said so, not shown as a score
    scored = "not validated yet" if best is None else f"best val M-F {best:.4f}"
    print(f"lanegraph train: step {result['step']}, {scored}; checkpoints in {args.out}", file=sys.stderr)
    return 0


def _print_metrics(result: dict) -> None:
    """STSU's metrics beside the strict variant's, as a small table on stdout."""
    print(f"{'':>15}  {'STSU':>8}  {'strict':>8}")
    for key in ("M-F", "Detect", "C-F", "mean_precision", "mean_recall", "C-P", "C-R"):
        print(f"{key:>15}: {100 * result[key]:6.2f} %  {100 * result['strict'][key]:6.2f} %")
    print(f"{'samples':>15}: {result['samples']}")
    if "edges" in result:  # connectivity counting real edges only (docs/metrics.md, "C-F (edges)")
        e = result["edges"]
        print(f"{'C-F (edges)':>15}: {100 * e['C-F']:6.2f} %  (edge precision {100 * e['C-P']:.2f} %, edge recall "
              f"{100 * e['C-R']:.2f} %: {int(e['tp'])} of {int(e['tp'] + e['fn'])} ground-truth edges found)")
        if "AP" in e:  # over every scored pair, no threshold; the ceiling: these centerlines, a perfect edge decision
            print(f"{'edge AP':>15}: {100 * e['AP']:6.2f} %  (ceiling of these centerlines: C-F (edges) "
                  f"{100 * e['ceiling']['C-F']:.2f} %, edge recall {100 * e['ceiling']['C-R']:.2f} %)")
    if "by_distance" in result:
        print(f"{'by distance':>15}: " + ", ".join(
            f"{band}: M-F {100 * b['M-F']:.1f} %, C-F (edges) {100 * b['C-F (edges)']:.1f} %, edge recall "
            f"{100 * b['edge recall']:.1f} %" for band, b in result["by_distance"].items()))
    if "sequence_mean" in result:
        m = result["sequence_mean"]
        print(f"{'per sequence':>15}: M-F {100 * m['M-F']:.2f} %, Detect {100 * m['Detect']:.2f} %, C-F "
              f"{100 * m['C-F']:.2f} %, C-F (edges) {100 * m['C-F (edges)']:.2f} % (means over sequences)")
    if "stability" in result:  # consecutive evaluated frames compared in the world (lanegraph.metrics.stability)
        st = result["stability"]
        print(f"{'stability':>15}: Chamfer {st['chamfer_m']:.2f} m between matched lanes, flicker "
              f"{100 * st['flicker']:.1f} % of lanes, edge flips {100 * st['edge_flips']:.1f} % "
              f"({st['frame_pairs']} frame pairs)")


def _cmd_eval(args: argparse.Namespace) -> int:
    import json

    from lanegraph.graph.postmerge_settings import PostMergeThresholds
    from lanegraph.inference.evaluate import evaluate_checkpoint

    thresholds = PostMergeThresholds(prob=args.pm_prob, direction=args.pm_direction, distance_m=args.pm_distance)
    result = evaluate_checkpoint(checkpoint=args.checkpoint, data=args.data, split=args.split, past=args.past,
                                 future=args.future, spacing_s=args.spacing, limit=args.limit,
                                 predictions_out=args.predictions, progress=not args.quiet, method=args.method,
                                 postmerge_thresholds=thresholds, edges=args.edges,
                                 edge_threshold=args.edge_threshold, snap_ends=args.snap_ends)
    if args.json:
        print(json.dumps(result))
    else:
        f = result["frames"]
        print(f"frames: past {f['past']}, future {f['future']}, {f['spacing_s']} s apart")
        _print_metrics(result)
    return 0


def _cmd_predict(args: argparse.Namespace) -> int:
    import json

    if args.video:
        from lanegraph.inference.video import run_video_prediction

        if args.input or not (args.poses and args.camera):
            raise InputError("--video needs --poses and --camera (and no --input)")
        result = run_video_prediction(checkpoint=args.checkpoint, video=args.video, poses=args.poses,
                                      camera=args.camera, out_dir=args.out, past=args.past, future=args.future or 0,
                                      spacing_s=args.spacing, fps=args.fps, time_offset_s=args.time_offset,
                                      overlay=not args.no_overlay, progress=not args.quiet,
                                      all_queries=args.all_queries, output_format=args.format, edges=args.edges,
                                      edge_threshold=args.edge_threshold, snap_ends=args.snap_ends)
        print(f"lanegraph predict: {result['graphs']} lane graphs from {result['frames']} frames in "
              f"{result['predictions']}" + (f", overlay {result['overlay']}" if result["overlay"] else ""),
              file=sys.stderr)
        if args.json:
            print(json.dumps(result))
        return 0
    if not args.input:
        raise InputError("give --input (a dataset, sequence or image folder) or --video with --poses and --camera")
    from lanegraph.inference.predict import run_prediction

    result = run_prediction(checkpoint=args.checkpoint, input_path=args.input, out_dir=args.out, past=args.past,
                            future=args.future, spacing_s=args.spacing, method=args.method, every=args.every,
                            max_pictures=args.max_pictures, split=args.split, progress=not args.quiet,
                            all_queries=args.all_queries, output_format=args.format, edges=args.edges,
                            edge_threshold=args.edge_threshold, snap_ends=args.snap_ends)
    print(f"lanegraph predict: {result['samples']} {result['graphs']} lane graphs in {result['predictions']}, {result['pictures']} "
          f"pictures in {args.out}/pictures", file=sys.stderr)
    if result["samples_with_missing_frames"]:
        print(f"lanegraph predict: {result['samples_with_missing_frames']} of {result['samples']} ran on fewer frames "
              f"than asked (past {result['frames']['past']}, future {result['frames']['future']}, "
              f"{result['frames']['spacing_s']} s apart): those frames are not in the recording", file=sys.stderr)
    if args.json:
        print(json.dumps(result))
    elif "metrics" in result:
        print("the input has labels; scores of the predicted frames:")
        _print_metrics(result["metrics"])
    return 0


def _cmd_map(args: argparse.Namespace) -> int:
    import json

    from lanegraph.graph.lane_map import FusionSettings
    from lanegraph.inference.mapping import run_mapping

    settings = FusionSettings(min_support=args.min_support)
    if args.video and args.input:
        raise InputError("give --input or --video (with --poses and --camera), not both")
    result = run_mapping(checkpoint=args.checkpoint, input_path=args.input, out_dir=args.out, sequence=args.sequence,
                         every=args.every, past=args.past, future=args.future, spacing_s=args.spacing,
                         method=args.method, split=args.split, settings=settings, progress=not args.quiet,
                         video=args.video, poses=args.poses, camera=args.camera, fps=args.fps,
                         time_offset_s=args.time_offset, truth_map=args.truth_map, edges=args.edges,
                         edge_threshold=args.edge_threshold, snap_ends=args.snap_ends)
    if args.json:
        print(json.dumps(result))
    elif "scores" in result:
        sc = result["scores"]
        geo = "  ".join(f"GEO-F@{r} {100 * v['F']:.1f}" for r, v in sc["GEO"].items())
        print(f"{result['drive']}: {geo}  TOPO-F {100 * sc['TOPO']['F']:.1f}  APLS {100 * sc['APLS']['APLS']:.1f} "
              f"(against the true map within the area the camera saw)")
    return 0


def _cmd_prepare(args: argparse.Namespace) -> int:
    check_can_create(args.out, folder=True)
    if args.dataset == "nuscenes":
        from lanegraph.data.nuscenes import prepare_nuscenes

        counts = prepare_nuscenes(dataroot=args.root, out=args.out, version=args.version, split_file=args.split_file,
                                  sweeps=not args.keyframes_only, limit=args.limit, progress=not args.quiet)
    else:
        from lanegraph.data.av2_prepare import prepare_av2

        counts = prepare_av2(root=args.root, out=args.out, limit=args.limit, progress=not args.quiet)
    for split, c in counts.items():
        print(f"lanegraph prepare {args.dataset}: {split}: {c['sequences']} sequences, {c['frames']} frames, "
              f"{c['labelled']} labelled ({c['lanes']} lanes, {c['edges']} edges)", file=sys.stderr)
    print(f"lanegraph prepare {args.dataset}: wrote {args.out}", file=sys.stderr)
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    import json

    from lanegraph.inference.onnx_export import export_onnx, onnx_parity

    check_can_create(args.out)
    files = export_onnx(checkpoint=args.checkpoint, out=args.out, frames=args.frames)
    result = {"encoder": str(files["encoder"]), "aggregator": str(files["aggregator"]), "frames": args.frames}
    try:
        result["max_abs_diff_onnxruntime"] = onnx_parity(checkpoint=args.checkpoint, files=files, frames=args.frames)
    except ImportError:
        print("lanegraph export: onnxruntime not installed; parity not checked", file=sys.stderr)
    print(f"lanegraph export: wrote {files['encoder']} (per frame) and {files['aggregator']} ({args.frames} frames)"
          + (f"; ONNX Runtime vs PyTorch: max |diff| {result['max_abs_diff_onnxruntime']:.2e}"
             if "max_abs_diff_onnxruntime" in result else ""), file=sys.stderr)
    if args.json:
        print(json.dumps(result))
    return 0


def _cmd_score(args: argparse.Namespace) -> int:
    import json

    from lanegraph.graph.files import read_lane_graphs
    from lanegraph.metrics.score import score_graphs

    result = score_graphs(gt=read_lane_graphs(args.gt), pred=read_lane_graphs(args.pred), exist_thresh=args.exist_thresh,
                          assoc_thresh=args.assoc_thresh, gt_source=args.gt, pred_source=args.pred)
    if result["missing_predictions"]:
        print(f"lanegraph score: {result['missing_predictions']} ground-truth sample(s) have no prediction in "
              f"{args.pred}; scored as predicting nothing", file=sys.stderr)
    if args.json:
        print(json.dumps(result))
    else:
        _print_metrics(result)
    return 0


# ``lanegraph bench MODE``: each mode is one function ``_bench_<mode>(args) -> dict``; _cmd_bench prints the dict.

def _bench_synth(args: argparse.Namespace) -> dict:
    from lanegraph.experiments.speed import bench_synth

    return bench_synth(sequences=args.sequences, frames=args.frames, width=args.width, height=args.height)


def _bench_synth_stats(args: argparse.Namespace) -> dict:
    from lanegraph.atomic_files import atomic_write_text
    from lanegraph.experiments.synthetic_stats import (
        benchmark_stats,
        stats_markdown,
    )

    for path in (args.markdown, args.sheet):
        if path:
            check_can_create(path)  # before the statistics, not after them
    result = benchmark_stats(split=args.split, limit=args.limit)
    if args.markdown:
        command = f"lanegraph bench synth-stats --split {args.split}" + (f" --limit {args.limit}" if args.limit else "")
        command += f" --markdown {args.markdown}" + (f" --sheet {args.sheet}" if args.sheet else "")
        atomic_write_text(args.markdown, stats_markdown(result, command))
    if args.sheet:
        from lanegraph.data.synthetic_splits import benchmark_sequences
        from lanegraph.sim.dataset_writer import contact_sheet, diverse_picks

        seqs = [s.built for s in benchmark_sequences(args.split, 20)]
        contact_sheet(diverse_picks(seqs), args.sheet, title=f"synthetic:{args.split}")
    return result


def _bench_score(args: argparse.Namespace) -> dict:
    from lanegraph.experiments.speed import bench_score

    return bench_score()


def _bench_model(args: argparse.Namespace) -> dict:
    from lanegraph.experiments.speed import bench_model

    return bench_model(checkpoint=args.checkpoint, repeats=args.repeats)


def _bench_train(args: argparse.Namespace) -> dict:
    from lanegraph.experiments.speed import bench_train, bench_train_pair

    if args.vs:
        return bench_train_pair(config=args.config, overrides=tuple(args.overrides), other=tuple(args.vs),
                                steps=args.steps, rounds=args.rounds)
    return bench_train(config=args.config, overrides=tuple(args.overrides), steps=args.steps,
                       schedule_samples=args.schedule_samples)


def _bench_map(args: argparse.Namespace) -> dict:
    from lanegraph.atomic_files import atomic_write_text
    from lanegraph.experiments.drive_maps import bench_drive_maps, drive_maps_markdown

    if args.markdown:
        check_can_create(args.markdown)  # before the drives are mapped, not after
    from lanegraph.graph.lane_map import FusionSettings

    result = bench_drive_maps(args.checkpoint, args.split, args.limit, args.every, args.method, past=args.past,
                              future=args.future, progress=not args.json, cache=args.cache,
                              settings=FusionSettings(min_support=args.min_support), edges=args.edges)
    if args.markdown:
        command = (f"lanegraph bench map --checkpoint {args.checkpoint} --split {args.split} --every {args.every} "
                   f"--method {args.method}" + (f" --limit {args.limit}" if args.limit else "")
                   + (f" --edges {args.edges}" if args.edges != "checkpoint" else "")
                   + (f" --past {args.past}" if args.past is not None else "")
                   + (f" --future {args.future}" if args.future is not None else "")
                   + (f" --min-support {args.min_support}" if args.min_support != 3 else "")
                   + f" --markdown {Path(args.markdown).name}")  # the name only: a document must not hold a machine's path
        atomic_write_text(args.markdown, drive_maps_markdown(result, command))
    if not args.json:  # the table, not every sequence's scores
        return {k: v for k, v in result.items() if k != "per_sequence"}
    return result


def _bench_postmerge(args: argparse.Namespace) -> dict:
    from lanegraph.atomic_files import atomic_write_text
    from lanegraph.experiments.postmerge_tuning import (
        tune_postmerge,
        tuning_markdown,
    )

    if args.data.endswith(":test"):
        raise InputError("bench postmerge: thresholds are chosen on validation data, never on test")
    if args.markdown:
        check_can_create(args.markdown)  # before the predictions, not after them
    limit = args.limit if args.limit is not None else 10
    result = tune_postmerge(checkpoint=args.checkpoint, data=args.data, limit=limit, progress=not args.json)
    if not result["samples"]:  # thresholds chosen on nothing would look like a result
        from lanegraph.data.dataset import open_sequences
        from lanegraph.inference.predict import no_samples_error

        raise no_samples_error(args.data, "val", len(open_sequences(args.data, "val", limit)),
                               "labelled frame to tune PostMerge on", limit)
    if args.markdown:
        command = f"lanegraph bench postmerge --checkpoint {args.checkpoint} --data {args.data}"
        command += (f" --limit {args.limit}" if args.limit is not None else "") + f" --markdown {args.markdown}"
        atomic_write_text(args.markdown, tuning_markdown(result, command))
    return result


def paper_paths(out: str | None, record: str | None, markdown: str | None, smoke: bool) -> tuple[str, str, str]:
    """``bench paper``'s (runs folder, record folder, document).

    ``--out`` (or ``--smoke``) puts everything under one folder — the runs, ``OUT/record`` and
    ``OUT/results.md`` — so a smoke or trial run never writes over the committed record or
    docs/results.md; without either, the repository's own places: runs/paper, results/paper and
    docs/results.md. ``--record`` and ``--markdown`` override their part.
    """
    here = out or ("runs/paper-smoke" if smoke else None)
    return (here or "runs/paper", record or (str(Path(here) / "record") if here else "results/paper"),
            markdown or (str(Path(here) / "results.md") if here else "docs/results.md"))


def _bench_edges(args: argparse.Namespace) -> dict:
    from lanegraph.experiments.edge_benchmark import OLD_RULE, run_edge_benchmark

    check_can_create(args.record, folder=True)
    if args.picture:
        check_can_create(args.picture)
    result = run_edge_benchmark(args.record, args.cache, args.limit, progress=not args.json, picture=args.picture)
    if args.json:
        return result
    # the headline numbers: each method's test C-F (edges), edge recall and AP under the old rule and the chosen one
    pct = lambda x: None if x is None else round(100 * x, 2)
    return {"record": str(Path(args.record) / "edge-decoding.json"), "seconds": result["seconds"],
            "checkpoints": result["checkpoints"], "test": {
                label: {rule: {"M-F": pct(t["M-F"]), "C-F (edges)": pct(t["edges"]["C-F"]),
                               "edge recall": pct(t["edges"]["C-R"]), "edge AP": pct(t["edges"].get("AP"))}
                        for rule, t in entry["test"].items() if rule in (OLD_RULE, "fused", "fused + snapped")}
                for label, entry in result["methods"].items()}}


def _bench_paper(args: argparse.Namespace) -> dict:
    from lanegraph.experiments.paper_benchmark import run_paper_benchmark
    from lanegraph.experiments.paper_plan import METHODS, PaperSettings

    command = "lanegraph bench paper" + (" --smoke" if args.smoke else "") + (
        f" --out {args.out}" if args.out else "") + (f" --record {args.record}" if args.record else "") + (
        f" --markdown {args.markdown}" if args.markdown else "") + (f" --configs {args.configs}" if args.configs else "")
    out, record, doc = paper_paths(args.out, args.record, args.markdown, args.smoke)
    if not args.report_only:
        check_can_create(out, folder=True)
        check_can_create(record, folder=True)
    check_can_create(doc)
    plot = str(Path(doc).parent / "img" / "ablation.png")
    full = run_paper_benchmark(out_dir=out, doc=doc, plot=plot, settings=PaperSettings(smoke=args.smoke),
                               progress=not args.json, command=command, record_dir=record,
                               configs_dir=args.configs or "configs", report_only=args.report_only)
    evaluations = {k: full["evaluations"][k] for k in METHODS}
    if not args.json:  # the headline numbers; --json has every counter
        evaluations = {k: {m: round(100 * e[m], 2) for m in ("M-F", "Detect", "C-F")} for k, e in evaluations.items()}
    return {"results": doc, "plot": plot, "evaluations": evaluations, "seconds": full["seconds"]} | (
        {"pending": full["pending"]} if full["pending"] else {})


def _cmd_bench(args: argparse.Namespace) -> int:
    import json

    result = args.bench(args)
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")
    return 0


def _edge_decoding_arguments(p: argparse.ArgumentParser) -> None:
    """--edges, --edge-threshold, --snap-ends: how a command scores and decides edges (lanegraph.graph.edge_decoding)."""
    p.add_argument("--edges", choices=["checkpoint", "head"], default="checkpoint",
                   help="checkpoint: the edge decoding the checkpoint's metadata names (chosen on validation; without "
                   "one, the head's probability above 0.4); head: the association head's probability above 0.4, "
                   "release 0.2's rule (default: %(default)s)")
    p.add_argument("--edge-threshold", type=FRACTION, help="decide edges above this score instead of the decoding's")
    p.add_argument("--snap-ends", action=argparse.BooleanOptionalAction, default=None,
                   help="move the two ends of every decided edge together (default: the decoding's setting)")


def _video_input_arguments(p: argparse.ArgumentParser) -> None:
    """What a --video input needs besides the video (predict and map read it the same way)."""
    p.add_argument("--poses", help="--video: poses as CSV (timestamp_s + m00..m33, or tx,ty,tz,qw,qx,qy,qz) or JSONL "
                    "(timestamp_s + world_from_ego, or translation + rotation), interpolated to the frame times")
    p.add_argument("--camera", help="--video: camera.json (K, width, height, ego_from_cam)")
    p.add_argument("--fps", type=POSITIVE, help="--video: frame rate (required for a folder of frames)")
    p.add_argument("--time-offset", type=FINITE, default=0.0, help="--video: pose time of the first frame (s)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="lanegraph",
        description="Online lane-graph extraction from onboard video: Bezier centerlines and their "
        "connectivity in the bird's-eye view of a front camera.",
    )
    parser.add_argument("--version", action="version", version=f"lanegraph {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    demo = sub.add_parser("demo", help="the shipped model on a fresh synthetic clip; writes pictures and metrics",
                          description="Generate a synthetic clip no model has seen, predict its keyframes with the "
                          "shipped checkpoint, score them against the clip's exact labels and draw them.")
    demo.add_argument("--out", default="lanegraph-demo", help="output folder (default: %(default)s)")
    demo.add_argument("--checkpoint", help="another checkpoint than the shipped one (package data: lanegraph/shipped/)")
    demo.add_argument("--seed", type=SEED, default=7_000_000, help="seed of the synthetic clip (default: %(default)s)")
    demo.add_argument("--duration", type=POSITIVE, default=12.0, help="seconds of clip (default: %(default)s)")
    demo.add_argument("--example", action="store_true",
                      help="instead, draw the built-in example scene through the geometry alone (no model)")
    demo.add_argument("--video", action="store_true",
                      help="instead, write the clip as MP4 + poses + camera.json and run predict --video on it "
                           "(streaming; overlay.mp4 and a still, overlay.png)")
    demo.add_argument("--quiet", action="store_true", help="no progress bar")
    demo.set_defaults(func=_cmd_demo)

    synth = sub.add_parser("synth", help="generate synthetic driving sequences in the dataset format",
                           description="Render procedural driving sequences (road networks, traffic, a front camera) "
                           "with exact lane-graph labels into a dataset folder (docs/design.md §4.2). Re-running resumes.")
    synth.add_argument("--out", required=True, help="output dataset folder")
    synth.add_argument("--scenes", type=COUNT, help="number of sequences (required, except with --map of an Argoverse 2 "
                       "log: default 1, its recorded drive)")
    synth.add_argument("--seed", type=SEED, default=0, help="seed of the first sequence (default: %(default)s)")
    synth.add_argument("--width", type=SIDE, default=800)
    synth.add_argument("--height", type=SIDE, default=448)
    synth.add_argument("--duration", type=POSITIVE, default=20.0, help="seconds per sequence (default: %(default)s; "
                       "with --map at most the recorded log's length, or what the map's routes allow)")
    synth.add_argument("--val-fraction", type=SHARE, help="share of sequences in the val split (default: 0.25; "
                       "0, train only, for one sequence)")
    synth.add_argument("--preview", metavar="PNG", help="also write a contact sheet of a few labelled frames")
    synth.add_argument("--map", metavar="FILE", help="drive in a real map instead of generated towns: an Argoverse 2 "
                       "map JSON (inside its log folder: along the recorded drive, with the real front camera) or a "
                       "Lanelet2 OSM file (read with the lanelet2 package when it is installed)")
    synth.add_argument("--map-format", choices=["av2", "lanelet2"], help="the map's format (default: from its extension)")
    synth.add_argument("--quiet", action="store_true", help="no progress bar")
    synth.set_defaults(func=_cmd_synth)

    train = sub.add_parser("train", help="train a model from a YAML config (resumable)",
                           description="Train Ours, STSU or STETR. Writes OUT/log.jsonl, OUT/last.* every "
                           "checkpoint_every steps and OUT/best.* by validation M-F.")
    train.add_argument("--config", help="YAML config (configs/*.yaml); defaults if omitted")
    train.add_argument("--out", default="runs/train", help="output folder (default: %(default)s)")
    train.add_argument("--resume", action="store_true", help="continue from OUT/last exactly")
    train.add_argument("--stop-after", type=COUNT, metavar="STEPS", help="stop (and save) after this many steps")
    train.add_argument("--quiet", action="store_true", help="no progress bar")
    train.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides, e.g. optim.lr=1e-4")
    train.set_defaults(func=_cmd_train)

    ev = sub.add_parser("eval", help="evaluate a checkpoint on a dataset (M-F, Detect, C-F)",
                        description="Predict every labelled frame of a dataset split with frames at fixed spacing "
                        "and score the predictions (STSU's metrics and the strict variant).")
    ev.add_argument("--checkpoint", required=True, help="checkpoint (NAME.json / NAME.safetensors)")
    ev.add_argument("--data", required=True, help="a dataset folder or synthetic:<split>")
    ev.add_argument("--split", default="val", help="split of a dataset folder (default: %(default)s)")
    ev.add_argument("--past", type=NON_NEGATIVE, help="frames before the reference (default: the checkpoint's)")
    ev.add_argument("--future", type=NON_NEGATIVE, help="frames after the reference (default: the checkpoint's)")
    ev.add_argument("--spacing", type=POSITIVE, help="seconds between frames (default: the checkpoint's)")
    ev.add_argument("--limit", type=COUNT, help="only the first N sequences")
    ev.add_argument("--predictions", metavar="JSONL", help="also write the predictions")
    ev.add_argument("--method", choices=["model", "postmerge"], default="model",
                    help="model: all frames into the model (the default); " + POSTMERGE_HELP)
    from lanegraph.graph.postmerge_settings import PostMergeThresholds  # torch-free: --help stays fast

    pm = PostMergeThresholds()
    ev.add_argument("--pm-prob", type=FRACTION, default=pm.prob, help="postmerge: existence threshold (default: %(default)s)")
    ev.add_argument("--pm-direction", type=COSINE, default=pm.direction,
                    help="postmerge: minimum cosine between lane directions (default: %(default)s)")
    ev.add_argument("--pm-distance", type=POSITIVE, default=pm.distance_m,
                    help="postmerge: metres within which points count as shared (default: %(default)s)")
    _edge_decoding_arguments(ev)
    ev.add_argument("--json", action="store_true")
    ev.add_argument("--quiet", action="store_true")
    ev.set_defaults(func=_cmd_eval)

    pr = sub.add_parser("predict", help="run a checkpoint on a sequence, an image folder or a video with poses",
                        description="Predict the lane graph of frames of INPUT: a dataset folder (docs/design.md §4.2), one "
                        "sequence folder, an image folder with camera.json and poses.jsonl (lines {\"image\", "
                        "\"timestamp_s\", \"world_from_ego\"}), or synthetic:<split>. Writes OUT/predictions.jsonl (the decided "
                        "graph of each frame: lanes with existence > 0.3, edges above the checkpoint's edge decoding threshold, with the frame's pose "
                        "world_from_cam_ground) and OUT/pictures/*.png (the graph in the camera image beside its BEV plot).")
    pr.add_argument("--checkpoint", required=True, help="checkpoint (NAME.json / NAME.safetensors)")
    pr.add_argument("--input", help="dataset, sequence or image folder, or synthetic:<split>")
    pr.add_argument("--video", help="an MP4 (or other video PyAV, or else OpenCV, reads) or a folder of frames; needs "
                    "--poses, --camera")
    _video_input_arguments(pr)
    pr.add_argument("--no-overlay", action="store_true", help="--video: no overlay video")
    pr.add_argument("--out", required=True, help="output folder")
    pr.add_argument("--split", help="dataset folder: only this split")
    pr.add_argument("--past", type=NON_NEGATIVE, help="frames before the reference (default: the checkpoint's)")
    pr.add_argument("--future", type=NON_NEGATIVE, help="frames after the reference (default: the checkpoint's)")
    pr.add_argument("--spacing", type=POSITIVE, help="seconds between frames (default: the checkpoint's)")
    pr.add_argument("--method", choices=["model", "postmerge"], default="model", help=POSTMERGE_HELP)
    pr.add_argument("--every", type=COUNT, help="predict every N-th frame (default: the keyframes, else every frame)")
    pr.add_argument("--all-queries", action="store_true",
                    help="write every query and every scored pair with its probability, not only the decided graph")
    pr.add_argument("--format", choices=["jsonl", "geojson"], default="jsonl",
                    help="jsonl: lane graphs in each frame's BEV (docs/design.md §4.1); geojson: OUT/predictions.geojson, "
                    "every lane in the poses' world frame (metres) with its score and successors (default: %(default)s)")
    pr.add_argument("--max-pictures", type=NON_NEGATIVE, default=50, help="pictures at most, spread over the frames (default: %(default)s)")
    _edge_decoding_arguments(pr)
    pr.add_argument("--json", action="store_true")
    pr.add_argument("--quiet", action="store_true")
    pr.set_defaults(func=_cmd_predict)

    mp = sub.add_parser("map", help="the lane map of a whole drive: every frame's graph fused in the world frame",
                        description="Predict every N-th frame of one drive (a sequence of a dataset, a sequence folder, an "
                        "image folder with camera.json and poses.jsonl, or synthetic:<split> with --sequence; or --video with "
                        "--poses and --camera) and fuse "
                        "the decided graphs in the poses' world frame into one lane graph. Writes OUT/map.geojson "
                        "(world metres), OUT/map.osm (Lanelet2), OUT/map.png and OUT/map.json (counts, and GEO / TOPO / "
                        "APLS scores where the drive's true map is known).")
    mp.add_argument("--checkpoint", required=True, help="checkpoint (NAME.json / NAME.safetensors)")
    mp.add_argument("--input", help="dataset, sequence or image folder, or synthetic:<split>")
    mp.add_argument("--video", help="instead: a video of the drive (streamed, causal, as predict --video); needs "
                    "--poses and --camera")
    _video_input_arguments(mp)
    mp.add_argument("--sequence", help="the drive to map, where the input holds several")
    mp.add_argument("--split", help="dataset folder: only this split")
    mp.add_argument("--out", required=True, help="output folder (must not hold a map already)")
    mp.add_argument("--every", type=COUNT, default=1, help="predict every N-th frame (default: %(default)s)")
    mp.add_argument("--past", type=NON_NEGATIVE, help="frames before the reference (default: the checkpoint's)")
    mp.add_argument("--future", type=NON_NEGATIVE, help="frames after the reference (default: the checkpoint's)")
    mp.add_argument("--spacing", type=POSITIVE, help="seconds between frames (default: the checkpoint's)")
    mp.add_argument("--method", choices=["model", "postmerge"], default="model", help=POSTMERGE_HELP)
    mp.add_argument("--min-support", type=COUNT, default=3,
                    help="frames that must see a lane for it to stay in the map (default: %(default)s)")
    mp.add_argument("--truth-map", metavar="GEOJSON",
                    help="score against this true map (world frame, map.geojson's format) instead of the drive's own "
                         "(synthetic drives and sequences written by synth carry theirs)")
    _edge_decoding_arguments(mp)
    mp.add_argument("--json", action="store_true")
    mp.add_argument("--quiet", action="store_true")
    mp.set_defaults(func=_cmd_map)

    prep = sub.add_parser("prepare", help="turn a downloaded dataset into lanegraph's format (nuScenes, Argoverse 2)",
                          description="Write a docs/design.md §4.2 dataset (frames, poses, labels from the maps) from a downloaded "
                          "dataset; re-running resumes. Says which files are missing when the download is incomplete.")
    prep.add_argument("dataset", choices=["av2", "nuscenes"])
    prep.add_argument("--root", required=True, help="av2: the sensor dataset root (train/, val/) or one log folder; "
                      "nuscenes: the dataroot (v1.0-*/ tables, maps/expansion/, samples/, sweeps/)")
    prep.add_argument("--version", default="v1.0-trainval", help="nuscenes: table version (default: %(default)s)")
    prep.add_argument("--split-file", help="nuscenes: JSON {train: [scene names], val: [...]} (e.g. "
                      "../shared/data/splits/nuscenes_stsu.json, STSU's split); default: every scene as val")
    prep.add_argument("--keyframes-only", action="store_true", help="nuscenes: no sweeps (2 Hz instead of 12 Hz)")
    prep.add_argument("--out", required=True, help="output dataset folder")
    prep.add_argument("--limit", type=COUNT, help="only the first N logs per split")
    prep.add_argument("--quiet", action="store_true")
    prep.set_defaults(func=_cmd_prepare)

    score = sub.add_parser("score", help="score predicted lane graphs against ground truth (M-F, Detect, C-F)",
                           description="STSU's metrics (docs/design.md §6) over two lane-graph files (JSON or JSON Lines), "
                           "matched by sample_id. A GT sample missing from PRED counts as an empty prediction.")
    score.add_argument("--gt", required=True, help="ground-truth lane graphs (.jsonl or .json)")
    score.add_argument("--pred", required=True, help="predicted lane graphs (.jsonl or .json)")
    score.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    score.add_argument("--exist-thresh", type=FRACTION, default=0.3, help="keep lanes with existence above this")
    score.add_argument("--assoc-thresh", type=FRACTION, default=0.4, help="edges with probability above this count")
    score.set_defaults(func=_cmd_score)

    bench = sub.add_parser("bench", help="benchmarks (speed, dataset statistics, PostMerge thresholds, the paper's comparison)",
                           description="Measure speed, the synthetic benchmark, PostMerge's thresholds or the paper's "
                           "whole comparison; each MODE has its own options (lanegraph bench MODE --help). --json "
                           "prints one JSON object on stdout.")
    modes = bench.add_subparsers(dest="what", metavar="MODE", required=True)

    def mode(name: str, run: Callable[[argparse.Namespace], dict], summary: str) -> argparse.ArgumentParser:
        """A bench MODE with only its own options (and --json); _cmd_bench runs ``run`` and prints its dict."""
        p = modes.add_parser(name, help=summary, description=summary[0].upper() + summary[1:] + ".")
        p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
        p.set_defaults(func=_cmd_bench, bench=run)
        return p

    b = mode("synth", _bench_synth, "frames per second of the synthetic world on one core (scene building + rendering)")
    b.add_argument("--sequences", type=COUNT, default=2, help="sequences to render (default: %(default)s)")
    b.add_argument("--frames", type=COUNT, default=241, help="frames per sequence (default: %(default)s)")
    b.add_argument("--width", type=SIDE, default=800, help="image width (default: %(default)s)")
    b.add_argument("--height", type=SIDE, default=448, help="image height (default: %(default)s)")

    b = mode("synth-stats", _bench_synth_stats, "statistics of a split of the synthetic benchmark")
    b.add_argument("--split", default="val", help="benchmark split (default: %(default)s)")
    b.add_argument("--limit", type=COUNT, help="only the first N sequences")
    b.add_argument("--markdown", metavar="FILE", help="also write the statistics as Markdown")
    b.add_argument("--sheet", metavar="PNG", help="also write a contact sheet of varied frames")

    mode("score", _bench_score, "samples per second of the metrics on one core")

    b = mode("model", _bench_model, "milliseconds per lane graph of a checkpoint's model for T = 1, 3, 5 frames "
             "(recomputing, and streaming where the model allows it)")
    b.add_argument("--checkpoint", help="the checkpoint to time (default: the shipped one)")
    b.add_argument("--repeats", type=COUNT, default=15, help="timed runs per T (default: %(default)s)")

    b = mode("train", _bench_train, "training throughput of a config (samples per hour, batch making vs training "
             "step) and how many distinct scenes a schedule visits; --vs times a variant beside it in one run")
    b.add_argument("--config", help="YAML config (default: the defaults)")
    b.add_argument("--steps", type=COUNT, default=10, help="timed steps after 2 warm-up steps (default: %(default)s)")
    b.add_argument("--schedule-samples", type=NON_NEGATIVE, default=12_000,
                   help="count the distinct scenes among this many samples of the training order (default: %(default)s)")
    b.add_argument("--vs", nargs="+", metavar="key=value", help="overrides of a variant timed in alternation with the "
                   "base config; prints both and speed_ratio")
    b.add_argument("--rounds", type=COUNT, default=2, help="--vs: runs of each variant (default: %(default)s)")
    b.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides of the base")

    b = mode("map", _bench_map, "drive-level maps of a synthetic split: the fused map and the raw union of "
             "per-frame graphs scored against the true map (GEO, TOPO, APLS), and fusion's share of the time")
    b.add_argument("--checkpoint", required=True, help="the model whose per-frame graphs are fused")
    b.add_argument("--split", default="test", help="synthetic benchmark split (default: %(default)s)")
    b.add_argument("--limit", type=COUNT, help="only the first N sequences")
    b.add_argument("--every", type=COUNT, default=5, help="predict every N-th frame (default: %(default)s)")
    b.add_argument("--method", choices=["model", "postmerge"], default="model", help=POSTMERGE_HELP)
    b.add_argument("--past", type=NON_NEGATIVE, help="frames before the reference (default: the checkpoint's)")
    b.add_argument("--future", type=NON_NEGATIVE, help="frames after the reference (default: the checkpoint's)")
    b.add_argument("--min-support", type=COUNT, default=3,
                   help="frames that must see a lane for the fused map to keep it (default: %(default)s)")
    b.add_argument("--cache", metavar="DIR", help="keep each drive's predicted graphs here; a rerun with the same "
                   "settings reads them instead of predicting (resumes; compares fusion settings on the same graphs)")
    b.add_argument("--markdown", metavar="FILE", help="also write the table as Markdown")
    b.add_argument("--edges", choices=["checkpoint", "head"], default="checkpoint",
                   help="checkpoint: each frame's edges by the checkpoint's edge decoding; head: the association "
                   "head's probability above 0.4, release 0.2's rule (default: %(default)s)")

    b = mode("edges", _bench_edges, "the edge decoding of the paper benchmark's kept checkpoints: chosen on "
             "synthetic:val per method, scored on synthetic:test against the head's probability (no training; "
             "writes the decodings into the checkpoints' metadata)")
    b.add_argument("--record", default="results/paper", help="bench paper's record (default: %(default)s)")
    b.add_argument("--cache", default="runs/edge-decoding", metavar="DIR",
                   help="every query's predictions of val and test, one file a method and split, made once "
                   "(default: %(default)s)")
    b.add_argument("--limit", type=COUNT, help="only the first N sequences of each split")
    b.add_argument("--picture", default="docs/img/edge-decoding.png", metavar="PNG",
                   help="Ours(3)'s junction frames decided by both rules (default: %(default)s)")

    b = mode("postmerge", _bench_postmerge, "choose PostMerge's thresholds on validation predictions of a "
             "single-frame model")
    b.add_argument("--checkpoint", required=True, help="the single-frame model whose predictions are merged")
    b.add_argument("--data", default="synthetic:val", help="validation data: a dataset folder (its val split) or "
                   "synthetic:val (default: %(default)s)")
    b.add_argument("--limit", type=COUNT, help="only the first N sequences (default: 10)")
    b.add_argument("--markdown", metavar="FILE", help="also write the table as Markdown")

    b = mode("paper", _bench_paper, "the paper's comparison on the synthetic benchmark: train STSU, Ours and STETR, "
             "evaluate, time, write the document (resumable)")
    b.add_argument("--smoke", action="store_true", help="the whole pipeline on tiny settings (minutes)")
    b.add_argument("--out", help="write everything here: the trainings in progress, the record (OUT/record) and "
                   "the document (OUT/results.md) (default: runs/paper-smoke with --smoke; otherwise the repository's "
                   "runs/paper, results/paper and docs/results.md)")
    b.add_argument("--record", help="folder of the finished stages, read back on every run: the trained models, "
                   "evaluations and timings (default: OUT/record, or results/paper, committed, without --out)")
    b.add_argument("--markdown", metavar="FILE", help="the results document (default: OUT/results.md, or "
                   "docs/results.md without --out); its pictures go to img/ beside it")
    b.add_argument("--configs", metavar="DIR", help="folder of the models' training configs (paper-stsu.yaml, "
                   "synthetic.yaml, paper-stetr.yaml; default: configs, the repository's, from its root)")
    b.add_argument("--report-only", action="store_true", help="train, evaluate and time nothing: write the document "
                   "from the record as it stands, naming the runs not trained yet (seconds)")

    ex = sub.add_parser("export", help="export a checkpoint to ONNX (per-frame encoder + aggregation for T frames)",
                        description="Write FILE.onnx (aggregation and heads for --frames frames) and FILE.encoder.onnx "
                        "(the per-frame work), opset 18, and check them against PyTorch with ONNX Runtime.")
    ex.add_argument("--checkpoint", required=True)
    ex.add_argument("--out", required=True, help="FILE.onnx")
    ex.add_argument("--frames", type=COUNT, default=3, help="frames the aggregation graph takes (default: %(default)s)")
    ex.add_argument("--json", action="store_true")
    ex.set_defaults(func=_cmd_export)

    for p in [*sub.choices.values(), *modes.choices.values()]:  # whose arguments main found unrecognized
        p.set_defaults(parser_prog=p.prog)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; returns the exit status (it raises no SystemExit, not even for --help)."""
    parser = build_parser()
    try:
        args, unknown = parser.parse_known_args(argv)
    except SystemExit as e:  # a bad argument (one line, status 2), --help or --version (0)
        return e.code if isinstance(e.code, int) else 0 if e.code is None else 2
    if unknown:  # said by the (sub)command they were given to, not by the top parser
        print(f"{getattr(args, 'parser_prog', parser.prog)}: error: unrecognized arguments: {' '.join(unknown)}",
              file=sys.stderr)
        return 2
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    name = getattr(args, "parser_prog", f"lanegraph {args.command}")  # "lanegraph bench MODE" for a bench mode
    try:
        return int(args.func(args) or 0)
    except InputError as e:
        print(f"{name}: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # stdout's reader went away (``lanegraph ... --json | head``)
        _quiet_stdout()
        print(f"{name}: error: stdout: the reader has gone (broken pipe)", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"{name}: error: {os_error_line(e)}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"{name}: error: out of memory (smaller sizes, fewer frames or --limit may fit)", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130


def os_error_line(e: OSError) -> str:
    """``PATH: reason`` of a failed file operation (both paths of a rename); the message alone without one."""
    paths = [str(p) for p in (e.filename, e.filename2) if p is not None]
    if not paths or not e.strerror:
        return str(e)
    reason = e.strerror
    if isinstance(e, FileExistsError) and os.path.exists(paths[-1]) and not os.path.isdir(paths[-1]):
        reason = "a file is in the way of a folder"  # mkdir(exist_ok=True) on a file
    return f"{' -> '.join(paths)}: {reason}"


def _quiet_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush does not fail a second time."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # no real stdout (captured, or already closed)
        pass


if __name__ == "__main__":
    raise SystemExit(main())
