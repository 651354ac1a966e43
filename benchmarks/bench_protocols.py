"""Scoring several quality protocols on the same executed grasps: the cost per grasp of 1 protocol vs 3.

For a few evaluation objects (default: apple, bleach, hammer10) and the task's protocol (default
tasks/table1.toml: 300 displaced copies per valid grasp), every sample is drawn, predicted by the
method (default: the shipped DCNN) and AVPP'd once; then the same executed grasp is scored twice in
the same process, in alternating order: by an `ObjectEvaluator` with `protocols = ["simox"]`, by
one with `["simox", "classical", "soft"]` (`ObjectEvaluator.execute_and_score`: the nominal closing,
the displaced closings — one engine call — and each protocol's force-closure decisions), and by one
each for classical and soft alone (so "separate runs" = simox + classical + soft alone: closing three
times). Checked per sample: the simox scores of the first two are identical, and so are classical's and
soft's alone and in the set (the protocol set changes nothing any protocol sees).

Prints a table and writes results/benchmarks/protocols.json.

    python benchmarks/bench_protocols.py [--task table1] [--samples 4] [--objects apple bleach hammer10]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

SETS = {"1 protocol": ("simox",), "3 protocols": ("simox", "classical", "soft"),
        # what the three would cost as separate runs (each closing again): simox + these two
        "classical alone": ("classical",), "soft alone": ("soft",)}


def run(task, objects, samples, method_spec):
    from graspbench.benchmark import EvaluationConfig, ObjectEvaluator, run_method
    from graspbench.execution import ExecutionConfig, HandPolytopes
    from graspbench.hands import load_hand
    from graspbench.methods.registry import load_method

    base = dict(task.config.get("evaluation") or {})
    cfgs = {k: EvaluationConfig.from_section({**base, "protocols": list(v)}) for k, v in SETS.items()}
    c0 = next(iter(cfgs.values()))
    ex = ExecutionConfig.from_section(task.config.get("execution"), task.config["dataset"]["distance"])
    hand = load_hand(task.config["hand"])
    poly = HandPolytopes.from_hand(hand, c0.preshape)
    method = load_method(method_spec, task)
    rows, mismatches = [], []
    for name in objects:
        evs = {k: ObjectEvaluator(task, name, hand, poly, c) for k, c in cfgs.items()}
        first = evs["1 protocol"]
        times = {k: [] for k in evs}
        cpu = {k: [] for k in evs}
        scored = 0
        T_w, d_w = first.view(samples)  # warm-up (first calls: caches, compiled kernels), not timed
        ex_w = run_method(method, d_w, first.camera, ex, poly, (name, T_w))
        for ev in evs.values():
            ev.execute_and_score(samples, T_w, d_w, ex_w)
        for k in range(samples):
            T_cam_obj, depth = first.view(k)
            execution = run_method(method, depth, first.camera, ex, poly, (name, T_cam_obj))
            order = list(evs) if k % 2 == 0 else list(evs)[::-1]  # alternate: no warm-cache advantage
            recs = {}
            for key in order:
                t0, c0 = time.perf_counter(), time.process_time()
                recs[key] = evs[key].execute_and_score(k, T_cam_obj, depth, execution)
                times[key].append(time.perf_counter() - t0)
                cpu[key].append(time.process_time() - c0)
            one, three = recs["1 protocol"], recs["3 protocols"]
            scored += int(bool(one["valid"] and one["perturbations"]))
            if one["protocols"]["simox"] != three["protocols"]["simox"] or one["robustness"] != three["robustness"]:
                mismatches.append(f"{name} #{k}: simox {one['protocols']['simox']} vs {three['protocols']['simox']}")
            for p in ("classical", "soft"):
                if recs[f"{p} alone"]["protocols"][p] != three["protocols"][p]:
                    mismatches.append(f"{name} #{k}: {p} alone {recs[f'{p} alone']['protocols'][p]} vs in the set "
                                      f"{three['protocols'][p]}")
        for ev in evs.values():
            ev.close()
        rows.append({"object": name, "samples": samples, "scored_with_perturbations": scored,
                     **{f"{key}_s_per_grasp": float(np.mean(v)) for key, v in times.items()},
                     **{f"{key}_cpu_s_per_grasp": float(np.mean(v)) for key, v in cpu.items()}})
    return rows, mismatches


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="table1")
    ap.add_argument("--samples", type=int, default=4, help="samples per object")
    ap.add_argument("--objects", nargs="+", default=["apple", "bleach", "hammer10"])
    ap.add_argument("--method", default="dcnn")
    args = ap.parse_args()
    from graspbench.io import atomic_write_json
    from graspbench.paths import results_dir
    from graspbench.render import select_backend
    from graspbench.tasks import load_task

    select_backend()
    task = load_task(args.task)
    t0 = time.perf_counter()
    rows, mismatches = run(task, args.objects, args.samples, args.method)
    one = float(np.mean([r["1 protocol_s_per_grasp"] for r in rows]))
    three = float(np.mean([r["3 protocols_s_per_grasp"] for r in rows]))
    one_c = float(np.mean([r["1 protocol_cpu_s_per_grasp"] for r in rows]))
    three_c = float(np.mean([r["3 protocols_cpu_s_per_grasp"] for r in rows]))
    sep_c = one_c + sum(float(np.mean([r[f"{p} alone_cpu_s_per_grasp"] for r in rows])) for p in ("classical", "soft"))
    print(f"{'object':<12}{'samples':>8}{'scored':>8}{'1 protocol wall / cpu':>26}{'3 protocols wall / cpu':>26}")
    for r in rows:
        print(f"{r['object']:<12}{r['samples']:>8}{r['scored_with_perturbations']:>8}"
              f"{r['1 protocol_s_per_grasp']:>14.3f} / {r['1 protocol_cpu_s_per_grasp']:.3f} s"
              f"{r['3 protocols_s_per_grasp']:>14.3f} / {r['3 protocols_cpu_s_per_grasp']:.3f} s")
    print(f"mean per grasp, wall: 1 protocol {one:.3f} s, 3 protocols {three:.3f} s ({100 * (three / one - 1):+.0f}%); "
          f"cpu: {one_c:.3f} s vs {three_c:.3f} s ({100 * (three_c / one_c - 1):+.0f}%); three separate runs "
          f"(closing 3 times): {sep_c:.3f} s cpu; "
          f"mismatches: {len(mismatches)}")
    for m in mismatches:
        print("  " + m)
    out = {"task": task.name, "method": args.method, "perturbations": (task.config.get("evaluation") or {}).get(
        "perturbations"), "objects": rows, "mean_s_per_grasp": {"1 protocol": one, "3 protocols": three},
        "mean_cpu_s_per_grasp": {"1 protocol": one_c, "3 protocols": three_c},
        "overhead_wall": three / one - 1, "overhead_cpu": three_c / one_c - 1,
        "separate_runs_cpu_s_per_grasp": sep_c, "simox_mismatches": mismatches, "sets": {k: list(v) for k, v in SETS.items()},
        "wall_s": time.perf_counter() - t0,
        "note": "per executed grasp: ObjectEvaluator.execute_and_score (nominal closing + displaced closings + "
                "scoring), same grasps, same process, alternating order, one untimed warm-up sample per object; "
                "one core; cpu = process_time (less sensitive to other load on the machine than wall)",
        "machine": {"platform": platform.platform(), "python": platform.python_version()}}
    path = atomic_write_json(results_dir() / "benchmarks" / "protocols.json", out)
    print(json.dumps(out["mean_s_per_grasp"]), "->", path)


if __name__ == "__main__":
    main()
