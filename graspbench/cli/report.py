"""`python -m graspbench report` (the static site) and `python -m graspbench robustness-curve`.

    python -m graspbench report                       # results/site/ from every results folder
    python -m graspbench report --check               # ... then open it in headless Chromium, save screenshots
    python -m graspbench report --examples            # first redraw every run's examples.png from its chunks
    python -m graspbench robustness-curve --task table1-quick --method dcnn --recompute
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="write the browsable report results/site/ (HTML, no server needed)")
    p.add_argument("--results", type=Path, default=None, metavar="DIR",
                   help="results folder (default: the repository's results/, or GRASPBENCH_RESULTS)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="site folder (default: RESULTS/site)")
    p.add_argument("--check", action="store_true",
                   help="open the index and one method page in headless Chromium; fail on console errors, broken "
                        "links or images; save screenshots into SITE/screenshots/")
    p.add_argument("--examples", action="store_true",
                   help="first redraw each run's examples.png from its evaluation chunks in data/ (after a change to "
                        "the picture code, which is outside the evaluation key; nothing is evaluated); a run whose "
                        "chunks are not here is named and left as it is")
    p.set_defaults(func=_report)

    c = sub.add_parser("robustness-curve",
                       help="force-closure rate of a run's grasps as the perturbation bounds are scaled")
    c.add_argument("--task", default="table1-quick", help="task name or path (default: table1-quick)")
    c.add_argument("--method", action="append", default=None,
                   help="method spec (repeatable; default: every method with a results folder for the task)")
    c.add_argument("--objects", nargs="+", default=None, metavar="NAME", help="objects (default: the task's eval set)")
    c.add_argument("--samples-per-object", type=int, default=4, help="valid grasps per object (default 4)")
    c.add_argument("--perturbations", type=int, default=20, help="displaced copies per grasp and scale (default 20)")
    c.add_argument("--scales", default="0.25,0.5,1,1.5,2",
                   help="comma-separated multipliers of the ±10 mm / ±5° bounds (default 0.25,0.5,1,1.5,2)")
    c.add_argument("--recompute", action="store_true",
                   help="without evaluation chunks under data/: re-execute the first samples of each object "
                        "(checked against samples.csv) instead of stopping")
    c.set_defaults(func=_curve)


def _report(args: argparse.Namespace) -> int:
    from graspbench.site import build_site

    failed = _redraw_examples(args.results) if args.examples else 0
    r = build_site(args.results, args.out)
    for b in r.broken:
        print(f"broken: results/{b.folder}: {b.reason}", file=sys.stderr)
    for b in r.incomplete:
        print(f"incomplete: results/{b.folder}: {b.reason}", file=sys.stderr)
    for run in r.runs:
        for prob in run.problems:
            print(f"note: {run.task}/{run.method}: {prob}", file=sys.stderr)
    print(f"{len(r.runs)} runs, {len(r.broken)} broken folders, {len(r.incomplete)} incomplete; pictures: "
          f"{len(r.drawn)} drawn, {len(r.reused)} unchanged -> {r.path}")
    if args.check:
        from graspbench.site_check import check_site

        reports = check_site(r)
        bad = False
        for rep in reports:
            print(f"{rep.path.name}: {rep.images} images, {rep.links} links, screenshot {rep.screenshot}")
            for prob in rep.problems:
                bad = True
                print(f"  {prob}", file=sys.stderr)
        return 1 if bad else 0
    return 2 if failed else 0


def _redraw_examples(results: Path | None) -> int:
    """Redraw examples.png of every finished run under `results` (`benchmark.redraw_examples`); prints
    one line per run (redrawn, unchanged, or why not) and returns how many could not be redrawn."""
    from graspbench import paths
    from graspbench.benchmark import redraw_examples
    from graspbench.errors import GraspbenchError

    root = Path(results) if results is not None else paths.results_dir()
    folders = sorted(p.parent for p in root.glob("*/*/provenance.json") if p.parent.parent.name not in ("site", "benchmarks"))
    failed = 0
    for i, folder in enumerate(folders, 1):
        old = (folder / "examples.png").read_bytes() if (folder / "examples.png").is_file() else None
        t0 = time.perf_counter()
        try:
            out = redraw_examples(folder)
        except GraspbenchError as exc:
            failed += 1
            print(f"[{i}/{len(folders)}] not redrawn: {exc}", file=sys.stderr, flush=True)
            continue
        said = "unchanged" if old == out.read_bytes() else "redrawn"
        print(f"[{i}/{len(folders)}] {folder.relative_to(root)}/examples.png: {said} ({time.perf_counter() - t0:.0f} s)",
              flush=True)
    return failed


def _curve(args: argparse.Namespace) -> int:
    from graspbench.benchmark import results_folder
    from graspbench.errors import GraspbenchError
    from graspbench.robustness_curve import CurveConfig, run_curve
    from graspbench.site import build_site
    from graspbench.tasks import load_task

    task = load_task(args.task)
    try:
        scales = tuple(float(s) for s in args.scales.split(",") if s.strip())
    except ValueError:
        raise GraspbenchError(f"--scales: expected comma-separated numbers, got {args.scales!r}") from None
    cfg = CurveConfig(objects=tuple(args.objects) if args.objects else None, samples_per_object=args.samples_per_object,
                      perturbations=args.perturbations, scales=scales)
    methods = args.method
    if not methods:
        folder = results_folder(task.name, "x").parent
        methods = sorted(p.name for p in folder.iterdir() if (p / "table1.json").is_file()) if folder.is_dir() else []
        if not methods:
            raise GraspbenchError(f"no results folders under {folder}: run `python -m graspbench run --task "
                                  f"{task.name}` first")
    failed = 0
    for m in methods:
        t0 = time.perf_counter()

        def progress(done: int, total: int) -> None:
            if done == total or done % 10 == 0:
                print(f"  {m}: grasps {done}/{total}", file=sys.stderr, flush=True)

        try:
            curve, files = run_curve(task, m, cfg, recompute=args.recompute, progress=progress)
        except GraspbenchError as exc:
            failed += 1
            print(f"error: {m}: {exc}", file=sys.stderr)
            continue
        pts = ", ".join(f"{p['scale']:g}x {100 * p['rate_all']:.0f}%" for p in curve["points"])
        print(f"{task.name}/{m}: {curve['size']['grasps']} grasps, {pts} ({time.perf_counter() - t0:.0f} s) "
              f"-> {files['json']}")
    site = build_site()
    print(f"site refreshed: {site.path}")
    return 2 if failed else 0
