"""``lanegraph synth``: synthetic sequences written in the dataset format, and contact sheets of them."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from lanegraph.data.sequence_format import (
    completed_sequences,
    write_dataset_index,
    write_sequence,
)
from lanegraph.errors import InputError
from lanegraph.sim.world import GivenWorld, SynthConfig, SyntheticSequence


def split_names(names: list[str], val_fraction: float) -> dict[str, list[str]]:
    """The last ``val_fraction`` of the sequences (at least one when there are two or more) are val."""
    n_val = int(round(len(names) * val_fraction))
    if len(names) >= 2 and val_fraction > 0:
        n_val = max(n_val, 1)
    n_val = min(n_val, len(names) - 1) if len(names) > 1 else 0
    return {"train": names[: len(names) - n_val], "val": names[len(names) - n_val:]}


def generate_dataset(
    out: str | os.PathLike, scenes: int, seed: int = 0, config: SynthConfig = SynthConfig(), val_fraction: float = 0.25,
    progress: bool = True, world: GivenWorld | None = None,
) -> dict[str, list[str]]:
    """Write ``scenes`` sequences (seeds ``seed`` … ``seed + scenes − 1``) to ``out`` in the §4.2 layout.

    With ``world`` (a real map, :func:`lanegraph.sim.map_import.given_world`) the sequences drive in it
    instead of generated towns. Sequences already complete in ``out`` are kept, so an interrupted
    run resumes where it stopped.
    """
    from tqdm import tqdm

    if scenes < 1:
        raise InputError(f"--scenes: expected at least 1, got {scenes}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(seed, seed + scenes))
    names = [f"synth{s:06d}" if world is None else f"{world.name}_{s:06d}" for s in seeds]
    done = completed_sequences(out, names)
    todo = [(s, n) for s, n in zip(seeds, names) if n not in done]
    if done:
        print(f"lanegraph synth: {len(done)} of {scenes} sequences already written in {out}; resuming", file=sys.stderr)
    with tqdm(total=len(todo) * config.n_frames, unit="frame", disable=not progress, file=sys.stderr,
              desc="synth") as bar:
        for s, name in todo:
            seq = SyntheticSequence(s, config, world)
            bar.set_postfix_str(f"{name} ({seq.layout})")
            write_sequence(out, seq, on_frame=lambda: bar.update(1))
    splits = split_names(names, val_fraction)
    generator = {"seeds": [seed, seed + scenes - 1], "width": config.width, "height": config.height}
    if world is not None:
        generator["map"] = {"name": world.name, "format": world.kind, "recorded": world.recorded is not None}
    write_dataset_index(out, config.grid, splits, {"generator": generator})
    return splits


def evenly_spaced_picks(sequences: list, frames_per_sequence: int = 1) -> list[tuple]:
    """(sequence, keyframe position) pairs spread over each sequence."""
    picks = []
    for seq in sequences:
        keys = [p for p, f in enumerate(seq.frames) if f.keyframe]
        for k in np.linspace(0, len(keys) - 1, frames_per_sequence + 2)[1:-1]:
            picks.append((seq, keys[int(round(k))]))
    return picks


def diverse_picks(sequences: list, n: int = 6) -> list[tuple]:
    """Frames of synthetic sequences covering every layout, left-hand traffic and junctions ahead."""
    from lanegraph.geometry.rigid_transform import invert_rigid, transform_points

    def junction_ahead(seq, pos) -> float:
        centers = np.array(seq.network.junction_centers).reshape(-1, 2)
        if not len(centers):
            return np.inf
        local = transform_points(invert_rigid(seq.world_from_cam_ground(pos)),
                                 np.concatenate([centers, np.zeros((len(centers), 1))], axis=1))
        ahead = (local[:, 2] > 12) & (local[:, 2] < 40) & (np.abs(local[:, 0]) < 15)
        return float(local[ahead, 2].min()) if ahead.any() else np.inf

    picks, wanted = [], ["grid", "roundabout", "corridor", "left", "grid", "roundabout"]
    used = set()
    for want in wanted[:n]:
        for seq in sequences:
            if seq.name in used or (want == "left" and not seq.left_hand) or (want != "left" and seq.layout != want):
                continue
            keys = [p for p, f in enumerate(seq.frames) if f.keyframe]
            scored = sorted(keys, key=lambda p: junction_ahead(seq, p))
            pos = scored[0] if want in ("grid", "roundabout") and np.isfinite(junction_ahead(seq, scored[0])) else keys[len(keys) // 2]
            picks.append((seq, pos))
            used.add(seq.name)
            break
    return picks


def contact_sheet(picks: list[tuple], path: str | os.PathLike, title: str | None = None) -> None:
    """Rows of (camera image with the ground truth projected, the same image bare, BEV labels)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lanegraph.viz.bev_plot import plot_bev
    from lanegraph.viz.image_overlay import draw_lane_graph

    fig, axes = plt.subplots(len(picks), 3, figsize=(17, 3.3 * len(picks)), dpi=80,
                             gridspec_kw={"width_ratios": [1.78, 1.78, 1.0]}, squeeze=False)
    for row, (seq, pos) in enumerate(picks):
        image = seq.image(pos)
        graph = seq.label(pos)
        axes[row, 0].imshow(draw_lane_graph(image, graph, seq.camera, thickness=2))
        axes[row, 1].imshow(image)
        kind = getattr(seq, "layout", "")
        if getattr(seq, "left_hand", False):
            kind += ", left-hand traffic"
        axes[row, 0].set_title(f"{seq.name} frame {seq.frames[pos].index} ({kind}): ground truth projected" if kind
                               else f"{seq.name} frame {seq.frames[pos].index}: ground truth projected", fontsize=9)
        axes[row, 1].set_title("camera image", fontsize=9)
        for ax in axes[row, :2]:
            ax.axis("off")
        plot_bev(graph, ax=axes[row, 2], title=f"BEV labels: {len(graph)} lanes")
        axes[row, 2].tick_params(labelsize=7)
        axes[row, 2].xaxis.label.set_size(8)
        axes[row, 2].yaxis.label.set_size(8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
