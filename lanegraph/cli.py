"""The ``lanegraph`` command line (DESIGN §5).

Each subcommand is one function ``_cmd_<name>(args) -> int``. A user's mistake raises
:class:`~lanegraph.errors.InputError` somewhere below; :func:`main` turns it into one line on
stderr and exit status 2 — never a traceback. Machine-readable output (``--json``) goes to stdout
alone; logs and progress go to stderr.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable, Sequence

from lanegraph import __version__
from lanegraph.errors import InputError

# Subcommands of DESIGN §5 that later releases fill in, with what each will do.
_PLANNED = {
    "synth": "generate procedural (or map-driven) driving sequences in the dataset format",
    "train": "train a model from a YAML config (resumable)",
    "eval": "evaluate a checkpoint on a dataset (M-F, Detect, C-F)",
    "predict": "run a checkpoint on a sequence, an image folder or a video with poses",
    "score": "score predicted lane graphs against ground truth (JSON Lines files)",
    "prepare": "prepare nuScenes or Argoverse 2 for training",
    "bench": "benchmarks (speed, metrics, the paper's comparison)",
    "export": "export a checkpoint to ONNX",
}


def _cmd_demo(args: argparse.Namespace) -> int:
    from lanegraph.example_scene import write_example

    paths = write_example(args.out)
    for name, path in paths.items():
        print(f"{name}: {path}", file=sys.stderr)
    print(
        "note: this release draws the built-in example scene through the geometry pipeline; the demo of a "
        "trained model arrives with the model.",
        file=sys.stderr,
    )
    return 0


def _planned(name: str) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        raise InputError(f"'{name}' is not available in lanegraph {__version__} yet ({_PLANNED[name]})")

    return run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lanegraph",
        description="Online lane-graph extraction from onboard video: Bezier centerlines and their "
        "connectivity in the bird's-eye view of a front camera.",
    )
    parser.add_argument("--version", action="version", version=f"lanegraph {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    demo = sub.add_parser("demo", help="the main job on the embedded default; writes pictures", description=(
        "Run the main job on the built-in default and write its pictures and files."))
    demo.add_argument("--out", default="lanegraph-demo", help="output folder (default: %(default)s)")
    demo.set_defaults(func=_cmd_demo)

    for name, text in _PLANNED.items():
        p = sub.add_parser(name, help=f"{text} (not yet available)", description=text)
        p.set_defaults(func=_planned(name), accepts_any_arguments=True)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown and not getattr(args, "accepts_any_arguments", False):
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except InputError as e:
        print(f"lanegraph {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lanegraph {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
