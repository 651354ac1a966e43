"""What the hold test adds to a run: the same task, method and objects evaluated twice, end to end
through `graspbench.benchmark.evaluate` (the run's own code path: chunks, workers, every protocol),
once with `[evaluation.hold] enabled = false` and once with it on, each in a fresh data folder (so
nothing is served from an earlier run's chunks) and without touching any results folder
(`write_results=False`). Prints and writes the wall time of each, the ratio, and the hold rate.

The issue's target is for the full `table1` protocol (256 samples x 300 displaced copies) on 2 cores:
`--objects` takes a subset of its objects (the per-sample work is the full protocol's; the ratio is
what a full run would show up to the objects' mix) — the default is 4 of the 19, chosen to span the
object kinds (a bottle, a box, a round fruit, a tool).

    python benchmarks/bench_hold_run.py [--task table1] [--method centroid] [--hand NAME]
                                        [--objects bottle3 cheerios apple hammer10] [--workers 2] [--rounds 1]

Writes results/benchmarks/hold_run.json and hold_run.md (`--out` another folder).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

from graspbench import paths
from graspbench.io import atomic_write_json, atomic_write_text


def one_run(task, method: str, workers: int, hold: bool) -> dict:
    """Evaluate `task` with the hold test on or off in a fresh data folder; wall seconds and the
    mean hold rate (None when off)."""
    from graspbench.benchmark import evaluate

    t = task.with_overrides(evaluation={"hold": {"enabled": hold}})
    data = Path(tempfile.mkdtemp(prefix="gb-holdrun-"))
    old = os.environ.get("GRASPBENCH_DATA")
    os.environ["GRASPBENCH_DATA"] = str(data)  # the workers inherit it: their chunks go there too
    try:
        t0 = time.perf_counter()
        r = evaluate(t, method, workers=workers, write_results=False)
        wall = time.perf_counter() - t0
        records = [rec for f in sorted(data.glob("evaluations/*/*/chunks/*.json"))
                   for rec in json.loads(f.read_text())["records"]]
    finally:
        if old is None:
            os.environ.pop("GRASPBENCH_DATA", None)
        else:
            os.environ["GRASPBENCH_DATA"] = old
        shutil.rmtree(data, ignore_errors=True)
    tested = [rec for rec in records if rec.get("hold_tested")]
    return {"hold": hold, "wall_s": wall, "samples": len(records), "kept": r.kept_samples,
            "hold_tested": len(tested), "held": sum(bool(rec["held"]) for rec in tested)}


def markdown(out: dict) -> str:
    lines = [
        "# Hold test overhead in a run (benchmarks/bench_hold_run.py)", "",
        f"Task `{out['task']}` (hand `{out['hand']}`), method `{out['method']}`, objects "
        f"{', '.join(out['objects'])} ({out['samples_per_object']} samples x {out['perturbations']} displaced copies "
        f"each: the task's own protocol), {out['workers']} worker processes on {out['cpus']} CPUs ({out['machine']}); "
        f"load average at the start {out['load_start']}. Each run in a fresh data folder; every figure from "
        "the same invocation.", "",
        "| round | hold off, s | hold on, s | on / off | samples | grasps hold-tested | held |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for i, r in enumerate(out["rounds"]):
        lines.append(f"| {i + 1} | {r['off']['wall_s']:.1f} | {r['on']['wall_s']:.1f} | {r['ratio']:.3f} | "
                     f"{r['on']['samples']} | {r['on']['hold_tested']} | {r['on']['held']} |")
    lines += ["", f"Added by the hold test: **{100 * (out['ratio'] - 1):+.1f} %** of the run's wall time "
              f"(median over rounds of on / off; the issue's bound: +50 %).", ""]
    return "\n".join(lines)


def main() -> None:
    from graspbench.tasks import load_task

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="table1")
    ap.add_argument("--method", default="centroid")
    ap.add_argument("--hand", default=None)
    ap.add_argument("--objects", nargs="+", default=["bottle3", "cheerios", "apple", "hammer10"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=1, help="off/on pairs, alternating (the order flips each round)")
    ap.add_argument("--out", default=None, help="folder for hold_run.json/.md (default results/benchmarks)")
    args = ap.parse_args()
    task = load_task(args.task, hand=args.hand).with_overrides(objects={"eval": list(args.objects)})
    ev = task.config["evaluation"]
    out = {"task": args.task, "hand": task.config["hand"], "method": args.method, "objects": list(args.objects),
           "samples_per_object": ev["samples_per_object"], "perturbations": ev["perturbations"],
           "workers": args.workers, "cpus": os.cpu_count(), "machine": platform.processor() or platform.machine(),
           "load_start": round(os.getloadavg()[0], 2), "rounds": []}
    for i in range(args.rounds):
        order = (False, True) if i % 2 == 0 else (True, False)
        runs = {}
        for hold in order:
            runs["on" if hold else "off"] = one_run(task, args.method, args.workers, hold)
            r = runs["on" if hold else "off"]
            print(f"round {i + 1}: hold {'on ' if hold else 'off'} {r['wall_s']:.1f} s, {r['samples']} samples "
                  f"({r['kept']} kept), {r['held']}/{r['hold_tested']} held", flush=True)
        runs["ratio"] = runs["on"]["wall_s"] / runs["off"]["wall_s"]
        out["rounds"].append(runs)
    ratios = sorted(r["ratio"] for r in out["rounds"])
    out["ratio"] = ratios[len(ratios) // 2]
    folder = Path(args.out) if args.out else paths.results_dir() / "benchmarks"
    atomic_write_json(folder / "hold_run.json", out)
    atomic_write_text(folder / "hold_run.md", markdown(out))
    print(markdown(out))


if __name__ == "__main__":
    main()
