"""Planner speed: attempts and accepted grasps per second per core, and the time to 250 grasps.

For three objects (the procedural box `box_tall`, the YCB bleach bottle `bleach`, the YCB hammer
`hammer10`), in one process (one core):

* `plan_objects(..., workers=1)` into a temporary data folder: wall time to 250 grasps (object load,
  scene and scorer included), attempts/s and accepted/s over the attempts' own time, CPU time;
* a cProfile of 300 attempts: where the time goes (retreat, closing, force closure, quality), and what
  deciding force closure first saves — the quality (a 6-D hull) is computed only for force-closure
  grasps; Simox computes it for every contact set with ≥ 2 contacts (the baseline, estimated from the
  measured cost per quality call times the calls that were skipped).

* before/after the evaluation engine: the same attempts with `closing_method = "naive"` (Simox's
  stepping, the planner's closing before the engine) and `"engine"`, in the same run: attempts/s of
  each and whether every attempt's outcome and grasp are identical.

Prints a table and writes results/benchmarks/planner.json.

    python benchmarks/bench_planner.py [--grasps 250] [--preset default] [--seed 0] [--objects ...]
"""

from __future__ import annotations

import argparse
import cProfile
import os
import platform
import pstats
import tempfile
import time

from graspbench import paths
from graspbench.io import atomic_write_json

OBJECTS = ["box_tall", "bleach", "hammer10"]
PROFILED = {  # (file suffix, function) -> label
    ("sim/approach.py", "retreat_until_free"): "retreat",
    ("sim/closing.py", "close_hand"): "closing",
    ("graspbench/evaluation.py", "force_closure"): "force_closure",
    ("graspbench/evaluation.py", "score"): "quality",
    ("graspbench/planner.py", "attempt"): "attempt",
}


def profile(planner, seed: int, n: int) -> dict:
    from collections import Counter

    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    results = planner.run(seed, 10_000, 10_000 + n)  # attempt indices the timed run does not use
    prof.disable()
    wall = time.perf_counter() - t0
    stats = pstats.Stats(prof).stats
    out = {"attempts": n, "seconds": wall, "outcomes": dict(Counter(r.outcome for r in results))}
    for (file, _line, func), (_cc, ncalls, _tt, ct, _callers) in stats.items():
        for (suffix, name), label in PROFILED.items():
            if func == name and file.endswith(suffix):
                out[label] = {"calls": ncalls, "seconds": ct, "ms_per_call": 1000 * ct / max(ncalls, 1)}
    q = out.get("quality", {"calls": 0, "ms_per_call": 0.0})
    fc_rejected = out["outcomes"].get("not_force_closure", 0)
    # Simox's order: quality for every set with >= 2 contacts, force closure read off the same hull
    out["baseline_quality_for_every_contact_set_s"] = wall + fc_rejected * q["ms_per_call"] / 1000
    out["saved_by_force_closure_first_s"] = fc_rejected * q["ms_per_call"] / 1000
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grasps", type=int, default=250)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--profile-attempts", type=int, default=300)
    ap.add_argument("--objects", nargs="+", default=OBJECTS)
    args = ap.parse_args()

    from graspbench.planner import GraspPlanner, get_config, plan_objects

    cfg = get_config(args.preset, grasps=args.grasps)
    out = {"preset": args.preset, "grasps": args.grasps, "seed": args.seed, "hand": "armar3_right",
           "machine": platform.processor() or platform.machine(), "cores": os.cpu_count(),
           "load_average_at_start": os.getloadavg(), "objects": {}}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["GRASPBENCH_DATA"] = tmp
        for name in args.objects:
            t0, c0 = time.perf_counter(), time.process_time()
            [r] = plan_objects([name], config=cfg, seed=args.seed, workers=1)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            planner = GraspPlanner.from_names("armar3_right", name, cfg)
            prof = profile(planner, args.seed, args.profile_attempts)
            rec = {
                "status": r.status, "accepted": r.accepted, "attempts": r.attempts,
                "acceptance_rate": r.acceptance_rate, "attempt_seconds": r.seconds,
                "wall_seconds_to_target": wall, "cpu_seconds_to_target": cpu,
                "attempts_per_second_per_core": r.attempts / r.seconds if r.seconds else 0.0,
                "accepted_per_second_per_core": r.accepted / r.seconds if r.seconds else 0.0,
                "coverage": r.coverage, "outcomes": r.outcomes, "profile": prof,
            }  # fmt: skip
            # before/after the engine: the same attempts closed both ways
            runs = {}
            for method in ("naive", "engine"):
                pl = GraspPlanner.from_names("armar3_right", name, cfg.with_(closing_method=method))
                t1 = time.process_time()
                res = pl.run(args.seed, 20_000, 20_000 + args.profile_attempts)
                runs[method] = (time.process_time() - t1, res)
            same = all(a.outcome == b.outcome and (a.grasp is None) == (b.grasp is None)
                       and (a.grasp is None or (a.grasp["joints"] == b.grasp["joints"]).all())
                       for a, b in zip(runs["naive"][1], runs["engine"][1]))
            rec["closing_methods"] = {
                "attempts": args.profile_attempts, "identical": bool(same),
                "naive_attempts_per_cpu_second": args.profile_attempts / runs["naive"][0],
                "engine_attempts_per_cpu_second": args.profile_attempts / runs["engine"][0],
                "speedup": runs["naive"][0] / runs["engine"][0]}
            out["objects"][name] = rec
            p = prof
            rows.append([name, f"{rec['attempts_per_second_per_core']:.0f}", f"{rec['accepted_per_second_per_core']:.1f}",
                         f"{100 * r.acceptance_rate:.0f}", f"{wall:.1f}", f"{r.accepted}/{r.attempts}",
                         f"{p.get('retreat', {}).get('ms_per_call', 0):.1f}", f"{p.get('closing', {}).get('ms_per_call', 0):.1f}",
                         f"{p.get('quality', {}).get('ms_per_call', 0):.1f}",
                         f"{100 * p['saved_by_force_closure_first_s'] / p['baseline_quality_for_every_contact_set_s']:.0f}",
                         f"{rec['closing_methods']['naive_attempts_per_cpu_second']:.0f}",
                         f"{rec['closing_methods']['engine_attempts_per_cpu_second']:.0f}",
                         f"{rec['closing_methods']['speedup']:.1f}x {'=' if rec['closing_methods']['identical'] else 'DIFFER'}"])
    header = ["object", "attempts/s", "accepted/s", "accept %", f"s to {args.grasps}", "grasps/attempts",
              "retreat ms", "closing ms", "quality ms", "FC-first saves %", "naive att/s", "engine att/s", "engine"]
    widths = [max(len(str(x[i])) for x in [header, *rows]) for i in range(len(header))]
    for k, row in enumerate([header, *rows]):
        print("  ".join(str(c).rjust(w) for c, w in zip(row, widths)))
        if k == 0:
            print("  ".join("-" * w for w in widths))
    rates = [o["accepted_per_second_per_core"] for o in out["objects"].values()]
    out["accepted_per_second_per_core_mean"] = sum(rates) / len(rates)
    est = 48 * args.grasps / out["accepted_per_second_per_core_mean"] / 2
    out["estimated_48_objects_2_cores_seconds"] = est
    print(f"\none core, per attempt's own time; 'FC-first saves': share of the time Simox's order (quality "
          f"for every contact set) would add.\n48 objects x {args.grasps} grasps on 2 cores at the mean rate: ~{est / 60:.1f} min")
    path = atomic_write_json(paths.results_dir() / "benchmarks" / "planner.json", out)
    print(path)


if __name__ == "__main__":
    main()
