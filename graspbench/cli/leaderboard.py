"""`python -m graspbench leaderboard`: rebuild results/leaderboard.md and .csv from the table1.json files,
and the browsable report results/site/."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("leaderboard",
                       help="rebuild results/leaderboard.md/.csv (and results/site/) from results/<task>/<method>/table1.json")
    p.add_argument("--results", type=Path, default=None, metavar="DIR",
                   help="results folder (default: the repository's results/, or GRASPBENCH_RESULTS)")
    p.set_defaults(func=_rebuild)


def _rebuild(args: argparse.Namespace) -> int:
    from graspbench.leaderboard import rebuild

    from graspbench.site import build_site

    md, csv_path = rebuild(args.results)
    site = build_site(args.results)
    print(md.read_text(), end="")
    print(f"\n{md}\n{csv_path}\n{site.path}")
    return 0
