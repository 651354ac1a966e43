"""`python -m graspbench <command>`: the only place that prints and exits.

Each command group lives in its own module under `graspbench.cli` and exposes
`register(subparsers)`, which adds its sub-commands; every sub-command sets `func(args) -> int`.
Library errors (`graspbench.errors.GraspbenchError`) become one clear line on stderr and exit 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from graspbench import __version__
from graspbench.errors import GraspbenchError

# Command groups, in the order `--help` lists them.
COMMAND_MODULES = ["run", "verify", "hands", "objects", "plan", "grasps", "dataset", "train", "predict", "leaderboard",
                   "report"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m graspbench",
        description="Grasping unknown objects from depth images: hands, objects, planner, dataset, DCNN, Table I.",
    )
    parser.add_argument("--version", action="version", version=f"graspbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"graspbench.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0 if args.command is None else 2
    try:
        return int(args.func(args) or 0)
    except GraspbenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: finished work is kept; run the same command again to resume", file=sys.stderr)
        return 130
