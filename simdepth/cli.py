"""The ``simdepth`` command line: one sub-command per job, each defined next to its code.

Each entry below names a module that provides ``add_arguments(parser)`` and ``run(args) -> int``.
Modules are imported lazily, so ``simdepth generate`` does not pay for importing torch.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from simdepth.errors import SimdepthError, UserError

__all__ = ["COMMANDS", "UserError", "main"]

# name -> (module, one-line help). Order is the order of ``simdepth --help``.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("agents.demo", "the main job on built-in defaults, written as demo_out/report.md"),
    "generate": ("envs.generate", "render a sequence dataset (RGB, stereo, exact depth and poses)"),
    "record": (
        "agents.record",
        "record depth-training video from the robot's own driving (stereo, exact depth, poses)",
    ),
    "show": ("envs.show", "write a contact sheet (RGB | colourised depth) of a dataset"),
    "train-depth": (
        "depth.train",
        "train BDEdepth (or the Monodepth2 baseline) self-supervised, M, MS or S",
    ),
    "eval-depth": (
        "depth.eval_depth",
        "evaluate a depth checkpoint against exact (or real) ground truth",
    ),
    "compare": ("depth.compare", "put several eval-depth reports side by side"),
    "predict": ("depth.predict", "predict depth for images, folders or videos with a checkpoint"),
    "export-model": (
        "depth.pretrained",
        "write a depth model to ship with simdepth (DepthNet only, half precision), or --list",
    ),
    "export-kitti-gt": (
        "depth.export_kitti_gt",
        "export KITTI ground-truth depth of a split to .npz",
    ),
    "train-agent": (
        "agents.train_agent",
        "train a PPO navigation agent on true, noisy or predicted depth, or RGB",
    ),
    "eval-agent": (
        "agents.eval_agent",
        "score a trained agent on fixed episodes (JSON, Markdown, video)",
    ),
    "baseline": (
        "agents.baseline",
        "score the non-learned gap-following controller on fixed episodes",
    ),
}


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Show defaults and keep the descriptions' line breaks."""


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="simdepth",
        description="Simulated cameras, BDEdepth self-supervised depth, and agents that use it.",
        formatter_class=_Formatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text, formatter_class=_Formatter)
        p.set_defaults(_module=module)
        if only is None or only == name:
            importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # Import only the chosen command's module (the first word naming a command).
    only = next((a for a in argv if a in COMMANDS), None)
    parser = build_parser(only)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        out = getattr(args, "out", None)
        if isinstance(out, (str, Path)) and str(out):
            from simdepth.io import check_writable

            try:  # before any work: a command must not fail only when it writes its results
                target = Path(out)
                check_writable(target.parent if target.suffix else target)  # file or folder
            except OSError as err:
                raise UserError(str(err)) from None
        return int(importlib.import_module(args._module).run(args) or 0)
    except KeyboardInterrupt as err:
        message = str(err) or "interrupted; run again with --resume to continue"
        print(f"simdepth {args.command}: {message}", file=sys.stderr)
        return 128 + int(getattr(err, "signum", 2))
    except (SimdepthError, OSError) as err:  # the one place an error becomes a message
        # OSError: a file or folder the command could not read or write (names its path)
        print(f"simdepth {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
