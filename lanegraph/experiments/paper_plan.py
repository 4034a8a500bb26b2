"""What ``lanegraph bench paper`` trains and compares: the runs (:data:`RUNS`) with their configs and
evaluations, the methods of the document's tables beside the paper's numbers, and the groups of roads the
numbers are broken down by. :mod:`lanegraph.experiments.paper_benchmark` carries the plan out."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lanegraph.config import load_config
from lanegraph.errors import InputError

# Each model's training config, a file of the configs folder (the repository's configs/: --configs DIR).
CONFIGS = {"stsu": "paper-stsu.yaml", "stetr": "paper-stetr.yaml", "ours": "paper-ours.yaml"}
# The methods of the document's tables, in the paper's order.
METHODS = ("STSU(1)", "PostMerge(3)", "STETR(3)", "Ours(1)", "Ours(3)")


@dataclass(frozen=True)
class Run:
    """One training of the benchmark and what is measured on its checkpoint.

    ``evaluations``: label → (past, future, method), or (P, F, "grid") for Ours' one-checkpoint ablation
    over past ∈ 0…P × future ∈ 0…F in one pass (labels ``Ours(pP,fF)``), or (P, F, "corners") for the
    grid's two corners only, one frame and the whole window (what the training ablation's table shows).
    ``suffix`` is appended to every label in the record (the seed-1 and ablation runs' evaluations stand
    beside the seed-0 ones).
    """

    name: str
    model: str  # a key of CONFIGS
    overrides: tuple[str, ...]
    evaluations: dict
    suffix: str = ""
    timed: bool = False  # speed measured on this run's checkpoint
    group: str = "main"  # main (the full budget) or ablation (a smaller one, the same for all four)
    # The evaluated checkpoint goes into the record: for the two models of the headline comparison (STSU
    # and Ours, seed 0) only. The other rows keep their log and evaluations: every committed weight file
    # stays in every clone (the record aims at a pack under 300 MiB), and they are measured once, not reused.
    weights_kept: bool = False
    # Which checkpoint is evaluated: "best" (the trainer's rule, the best validation M-F: the main runs) or
    # "last" (the end of the schedule: the ablation rows and the speed check, one training each on a budget
    # that does not reach a plateau, where picking the peak of 3 validations on 300 frames would compare
    # trainings of different lengths chosen by noise, not the one change a row adds).
    evaluated: str = "best"


# The ablation's training budget (6,000 samples) and its rows: Ours' three training changes added one at a
# time on top of the base (each one config flag; configs/paper-ours.yaml has all three).
ABLATION_SCHEDULE = ("optim.steps=3000", "val_every=1000")
ABLATION_ROWS = (("base", ("data.random_frames=false", "model.mask_unseen=false", "data.window_s=2.0")),
                 ("+ frame dropout", ("model.mask_unseen=false", "data.window_s=2.0")),
                 ("+ masking", ("data.window_s=2.0",)),
                 ("+ offsets", ()))
# The training speed-ups of the paper configs turned off: attention dropout as the residual one, the stem trained.
SPEEDUPS_OFF = ("model.attention_dropout=null", "model.frozen_stem=false")
WITHOUT_SPEEDUPS = "+ offsets, without the speed-ups"
STSU_EVALS = {"STSU(1)": (0, 0, "model"), "PostMerge(3)": (1, 1, "postmerge")}

# In the order they are trained: the headline comparison first (STSU and Ours, seeds 1 and 0: what the
# claims need decided, should the budget run out), then STETR, then the ablation and the speed check. Seed 1
# of STSU comes first: on the 6,000-step schedule it was still rising at its end (results/paper-6000-steps),
# and it is the cheapest run to show whether the 9,000-step one reaches the plateau.
RUNS = (Run("stsu-seed1", "stsu", ("seed=1",), STSU_EVALS, suffix=" seed 1"),
        Run("stsu", "stsu", (), STSU_EVALS, timed=True, weights_kept=True),
        Run("ours-seed1", "ours", ("seed=1",), {"Ours(grid)": (2, 2, "grid")}, suffix=" seed 1"),
        Run("ours", "ours", (), {"Ours(grid)": (2, 2, "grid")}, timed=True, weights_kept=True),
        Run("stetr", "stetr", (), {"STETR(3)": (1, 1, "model")}, timed=True),
        *(Run(f"ours-ablation{k}", "ours", ABLATION_SCHEDULE + flags, {"Ours(grid)": (1, 1, "corners")},
              suffix=f" [{label}]", group="ablation", evaluated="last") for k, (label, flags) in enumerate(ABLATION_ROWS)),
        # What the training speed-ups cost in accuracy: the last ablation row without them.
        Run("ours-without-speedups", "ours", ABLATION_SCHEDULE + SPEEDUPS_OFF, {"Ours(grid)": (1, 1, "corners")},
            suffix=f" [{WITHOUT_SPEEDUPS}]", group="speed check", evaluated="last"))

SEED_SUFFIXES = ("", " seed 1")  # the main rows' two training seeds, as evaluation labels carry them
# The kinds of road the document breaks each method's numbers down by: (label, which sequences, from road_kinds).
ROAD_GROUPS = (("all", lambda k: True), ("city grid", lambda k: k["layout"] == "grid"),
               ("corridor", lambda k: k["layout"] == "corridor"), ("roundabout", lambda k: k["layout"] == "roundabout"),
               ("flat ground", lambda k: not k["rolling"]), ("rolling terrain", lambda k: k["rolling"]),
               ("right-hand traffic", lambda k: not k["left_hand"]), ("left-hand traffic", lambda k: k["left_hand"]))

# nuScenes, M-F / Detect / C-F in % (docs/design.md §1).
PAPER = {"STSU(1)": (56.7, 59.9, 55.2), "PostMerge(3)": (57.3, 59.9, 56.0), "STETR(3)": (57.2, 60.0, 61.2),
         "Ours(1)": (58.3, 60.0, 61.0), "Ours(3)": (58.8, 60.3, 61.3)}
# --smoke: tiny models and a few steps, to check that the pipeline fits together.
SMOKE_OVERRIDES = ["model.image_width=160", "model.image_height=96", "model.d_model=32", "model.n_heads=2",
                   "model.ffn_dim=32", "model.n_encoder=1", "model.n_decoder=1", "model.n_queries=8",
                   "model.feature_channels=8", "model.bev_resolution_m=2.0", "model.bev_downsample=2",
                   "model.weights=none", "model.backbone=resnet18", "optim.steps=2", "optim.warmup_steps=0",
                   "data.train_limit=2", "data.val_limit=1", "val_every=1000", "checkpoint_every=1"]


@dataclass(frozen=True)
class PaperSettings:
    """Where and how the run's models are evaluated and timed; ``smoke``: tiny models, a few steps, one sequence."""

    eval_split: str = "test"
    eval_limit: int = 50
    spacing_s: float = 2.0
    speed_repeats: int = 15
    smoke: bool = False


def paper_configs(configs_dir: str | Path = "configs") -> dict[str, Path]:
    """Each model's config file in ``configs_dir``; one missing is an InputError (before anything runs)."""
    paths = {name: Path(configs_dir) / file for name, file in CONFIGS.items()}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise InputError(f"{', '.join(missing)}: not found; run from the repository root (its configs/) or pass "
                         "--configs DIR")
    return paths


def run_config(run: Run, configs: dict[str, Path], smoke: bool = False):
    """The training config of ``run``: its model's file with the run's overrides (tiny ones on top with ``smoke``)."""
    return load_config(configs[run.model], list(run.overrides) + (SMOKE_OVERRIDES if smoke else []))
