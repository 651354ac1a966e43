"""`python -m graspbench plan ...`: fill the grasp databases with the analytic planner."""

from __future__ import annotations

import argparse
import sys
import time

from graspbench.cli.progress import ProgressLine, table
from graspbench.cli.progress import duration as _duration


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="plan grasps (Simox surface-normal planner) into data/grasps/<hand>/<object>.npz",
                       description="Plan force-closure grasps per object with the analytic planner and write the "
                                   "grasp databases. Resumes interrupted runs; the same seed gives the same grasps "
                                   "for any --workers.")
    p.add_argument("--objects", nargs="+", metavar="NAME", help="objects to plan (default: every object of --set)")
    p.add_argument("--set", choices=["eval", "train", "all"], default="all", help="object set (default: all)")
    p.add_argument("--hand", default="armar3_right", metavar="HAND",
                   help="hand folder under assets/hands/ (default armar3_right; see `hands list`); databases go "
                        "to data/grasps/<hand>/ and resume only under the same hand content hash (hand.toml, "
                        "model, meshes): after an edit the hand is planned again")
    p.add_argument("--grasps", type=int, default=None, metavar="N", help="accepted grasps per object (default 250)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    p.add_argument("--preset", choices=["default", "simox"], default="default",
                   help="planner preset (docs/planner.md): default = area-uniform sampling, finger contacts only; "
                        "simox = Simox's sampling and palm contacts")
    p.add_argument("--max-attempts", type=int, default=None, metavar="A",
                   help="attempts per object over all runs (default 10000)")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="compute seconds per object in this run (default 600)")
    p.add_argument("--give-up-after", type=int, default=None, metavar="A",
                   help="stop an object with no grasp after A attempts (default 1000; 0 = never)")
    p.add_argument("--force", action="store_true",
                   help="plan every object again from attempt 0, replacing its database (also one that is "
                        "unreadable or was planned with another seed/config)")
    from graspbench.workunits import add_arguments

    add_arguments(p)
    p.set_defaults(func=_plan)


class _Progress:
    """One line per finished object, and a rewritten status line while an object plans."""

    def __init__(self, stream=None):
        self.out = ProgressLine(stream)
        self.start_total: int | None = None

    def __call__(self, e) -> None:
        if self.start_total is None:
            self.start_total = e.accepted_total
        made = e.accepted_total - self.start_total
        rate = made / e.wall_seconds if e.wall_seconds > 0 else 0.0
        left = (e.target_total - e.accepted_total) / rate if rate > 0 else float("nan")
        tail = (f"all: {e.accepted_total}/{e.target_total} grasps, {rate:.1f}/s, "
                f"~{_duration(left)} left" if rate > 0 else f"all: {e.accepted_total}/{e.target_total} grasps")
        head = f"[{e.objects_done}/{e.objects_total} objects]"
        if e.kind == "done":
            r = e.result
            self.out.final(f"{head} {r.object:<16} {r.status:<9} {r.accepted:>4} grasps / {r.attempts} attempts, "
                           f"{r.seconds:.1f} s | {tail}")
            if r.status not in ("complete", "skipped"):
                self.out.final(f"    {r.object}: {r.message}")
        elif e.kind == "batch":
            pct = f"{e.accepted / e.attempts:.0%}" if e.attempts else "-"
            self.out.update(f"{head} {e.object:<16} {e.accepted:>4}/{e.target} grasps, {e.attempts} attempts ({pct}), "
                            f"{e.seconds:.0f} s | {tail}")


def _plan(args: argparse.Namespace) -> int:
    from graspbench.planner import get_config, object_names, plan_objects

    config = get_config(args.preset, grasps=args.grasps, max_attempts=args.max_attempts, timeout=args.timeout,
                        give_up_after=args.give_up_after)
    names = object_names(None if args.set == "all" else args.set, args.objects)
    if not names:
        print("no objects to plan", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    from graspbench.workunits import from_args

    with from_args(args) as backend:
        results = plan_objects(names, hand=args.hand, config=config, seed=args.seed, workers=args.workers,
                               force=args.force, progress=_Progress(), backend=backend)
    wall = time.perf_counter() - t0
    rows = [[r.object, str(r.accepted), str(r.attempts), f"{100 * r.acceptance_rate:.1f}", f"{r.seconds:.1f}",
             f"{100 * r.coverage:.0f}", r.status] for r in results]
    print(table(rows, ["object", "accepted", "attempts", "accept %", "time s", "coverage %", "status"]))
    accepted = sum(r.new_grasps for r in results)
    print(f"\n{len(results)} objects, {accepted} new grasps in {wall:.1f} s wall "
          f"(preset {config.name}, seed {args.seed}); coverage = share of 42 approach-direction cells used")
    notes = [r for r in results if r.status not in ("complete", "skipped")]
    for r in notes:
        print(f"  {r.object}: {r.message}")
    if results:
        print(f"databases: {results[0].path.parent}")
    return 1 if any(r.status == "failed" for r in results) else 0
