"""`python -m graspbench verify results/<task>/<method>`: re-evaluate a seeded random subset of a run's
recorded samples and report whether they agree within the named tolerances (graspbench.verify)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("verify", help="re-evaluate a random subset of a run's samples and compare them with its records "
                                      "(exit 0: within the tolerances, 1: not)")
    p.add_argument("folder", type=Path, metavar="RESULTS_FOLDER", help="a run's results folder, results/<task>/<method>/")
    p.add_argument("--samples", type=int, default=20, metavar="N", help="samples to re-evaluate (default 20)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the subset's choice (default 0)")
    p.set_defaults(func=_verify)


def _verify(args: argparse.Namespace) -> int:
    from graspbench.verify import verify_run

    report = verify_run(args.folder, samples=args.samples, seed=args.seed)
    print(report.summary())
    return 0 if report.ok else 1
