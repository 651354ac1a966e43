"""Table I evaluation speed: seconds per evaluated sample, by part, and the projected full protocol.

For a few evaluation objects (default: apple, bleach, hammer10 — a single hull, a bottle, a
many-hull hammer) and the task's protocol (default tasks/table1.toml: 300 perturbations):

* per sample, in one process: render (the view, as in training), predict (the shipped DCNN, one image
  per call), AVPP (depth points → exact polytope intervals), nominal (validity, closing, scoring under
  every protocol of the task) and robustness (the displaced copies, closed once and tested for force
  closure under every protocol);
* AVPP against its baseline, the paper's loop done literally — step back, re-test every depth point
  against every hand polytope, repeat — on the same predicted grasps (same answers checked);
* `graspbench.benchmark.evaluate` end to end on 1 and 2 processes (temporary data/results folders),
  samples per second from the first chunk to the last, and the projection to 19 objects × 256 samples.

Prints a table and writes results/benchmarks/table1.json.

    python benchmarks/bench_table1.py [--task table1] [--samples 6] [--objects apple bleach hammer10]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def avpp_stepping(T, points, radii, hand, step, max_distance):
    """The paper's loop, literally: test all points at the current pose; if any collides, step back."""
    R, t = T[:3, :3], T[:3, 3]
    P = (points - t) @ R
    k, K = 0, int(max_distance / step + 1e-9)
    while k <= K:
        Q = P + k * step * hand.approach
        hit = False
        for E in hand.planes:
            if np.any(np.max(Q @ E[:, :3].T + E[:, 3] - radii[:, None], axis=1) <= 0):
                hit = True
                break
        if not hit:
            return k * step
        k += 1
    return None


def parts(task, objects, samples, method):
    from graspbench.benchmark import EvaluationConfig, ObjectEvaluator
    from graspbench.evaluation import evaluate_grasp, evaluate_robustness_all
    from graspbench.execution import ExecutionConfig, HandPolytopes, avpp, depth_points, z_compensate
    from graspbench.hands import load_hand
    from graspbench.transforms import invert

    cfg = EvaluationConfig.from_section(task.config.get("evaluation"))
    ex = ExecutionConfig.from_section(task.config.get("execution"), task.config["dataset"]["distance"])
    hand = load_hand(task.config["hand"])
    poly = HandPolytopes.from_hand(hand, cfg.preshape)
    rows = []
    cam = task.config["camera"]
    method.predict(np.full((cam["height"], cam["width"]), 0.42, np.float32), None)  # compile once, outside the timings
    for name in objects:
        ev = ObjectEvaluator(task, name, hand, poly, cfg)
        t = {"render": 0.0, "predict": 0.0, "avpp": 0.0, "avpp_stepping": 0.0, "nominal": 0.0, "robustness": 0.0}
        agree = valid = 0
        for k in range(samples):
            t0 = time.perf_counter()
            T_obj, depth = ev.view(k)
            t1 = time.perf_counter()
            img, shift = z_compensate(depth, ex.distance)
            T = method.predict(img, ev.camera)
            T[2, 3] += shift
            t2 = time.perf_counter()
            P, r = depth_points(depth, ev.camera, ex.point_size)
            res = avpp(T, P, r, poly, step=ex.step, max_distance=ex.max_distance)
            t3 = time.perf_counter()
            d_step = avpp_stepping(T, P, r, poly, ex.step, ex.max_distance)
            t4 = time.perf_counter()
            agree += int(d_step is not None and abs(d_step - res.distance) < 1e-9)
            T_og = invert(T_obj) @ res.T_cam_gcp
            nom = evaluate_grasp(ev.scene, ev.scorer, T_og, cfg.preshape)
            t5 = time.perf_counter()
            if not nom.closing.initial_collision and nom.contacts:
                valid += 1
                evaluate_robustness_all(ev.scene, ev.scorer, T_og, cfg.preshape, n=cfg.perturbations, seed=k,
                                        nominal=nom)  # every protocol of the task, as the evaluation does
            t6 = time.perf_counter()
            for key, dt in zip(t, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5)):
                t[key] += dt
        ev.close()
        rows.append({"object": name, "samples": samples, "valid_with_contacts": valid, "avpp_agree": agree,
                     **{f"{k}_s": v / samples for k, v in t.items()}})
    return rows


def end_to_end(task, objects, samples, workers):
    from graspbench import benchmark

    tmp = Path(tempfile.mkdtemp(prefix="gb-bench-table1-"))
    old = {k: os.environ.get(k) for k in ("GRASPBENCH_DATA", "GRASPBENCH_RESULTS")}
    os.environ["GRASPBENCH_DATA"], os.environ["GRASPBENCH_RESULTS"] = str(tmp / "data"), str(tmp / "results")
    try:
        t = task.with_overrides(objects={"eval": list(objects)}, evaluation={"samples_per_object": samples, "chunk_size": 2})
        marks = []

        def progress(ev):  # every sample (1 process) or every 0.5 s (pool): the rate after the first sample
            if ev.done > 0:
                marks.append((time.perf_counter(), ev.done))

        t0 = time.perf_counter()
        benchmark.evaluate(t, "dcnn", workers=workers, progress=progress, write_results=False)
        wall = time.perf_counter() - t0
        (ta, na), (tb, nb) = marks[0], marks[-1]
        # too few samples for a steady rate (one progress mark): the whole run's rate instead
        rate = (nb - na) / (tb - ta) if nb > na and tb > ta else samples * len(objects) / wall
        return {"workers": workers, "samples": samples * len(objects), "wall_s": wall,
                "samples_per_s_steady": rate, "startup_s": marks[0][0] - t0}
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="table1")
    ap.add_argument("--samples", type=int, default=6, help="samples per object")
    ap.add_argument("--objects", nargs="+", default=["apple", "bleach", "hammer10"])
    args = ap.parse_args()
    from graspbench.methods.registry import load_method
    from graspbench.paths import results_dir
    from graspbench.tasks import load_task

    task = load_task(args.task)
    method = load_method("dcnn", task)
    rows = parts(task, args.objects, args.samples, method)
    per = {k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k.endswith("_s")}
    e2e = [end_to_end(task, args.objects, args.samples, w) for w in (1, 2)]
    n_full = len(task.config["objects"]["eval"]) * task.config["evaluation"]["samples_per_object"]
    projected = {f"{e['workers']}_workers_min": n_full / e["samples_per_s_steady"] / 60 for e in e2e}
    print(f"task {task.name}: {task.config['evaluation']['perturbations']} perturbations; objects {', '.join(args.objects)}; "
          f"{args.samples} samples each")
    print(f"{'object':<10} {'render':>8} {'predict':>8} {'avpp':>8} {'avpp loop':>10} {'nominal':>8} {'robust':>8}  (ms/sample)")
    for r in rows:
        print(f"{r['object']:<10} {r['render_s'] * 1e3:8.1f} {r['predict_s'] * 1e3:8.1f} {r['avpp_s'] * 1e3:8.2f} "
              f"{r['avpp_stepping_s'] * 1e3:10.2f} {r['nominal_s'] * 1e3:8.1f} {r['robustness_s'] * 1e3:8.0f}"
              f"   avpp agrees {r['avpp_agree']}/{r['samples']}")
    print(f"AVPP intervals vs the literal stepping loop: {per['avpp_stepping_s'] / per['avpp_s']:.1f}x")
    for e in e2e:
        print(f"evaluate, {e['workers']} process(es): {e['samples_per_s_steady']:.2f} samples/s steady "
              f"({e['wall_s']:.1f} s wall for {e['samples']} samples, start-up {e['startup_s']:.1f} s)")
    print(f"2 vs 1 processes: {e2e[1]['samples_per_s_steady'] / e2e[0]['samples_per_s_steady']:.2f}x")
    print(f"projected full protocol ({n_full} samples): " + ", ".join(f"{v:.0f} min on {k.split('_')[0]} process(es)"
                                                                   for k, v in projected.items()))
    out = {"benchmark": "table1", "task": task.name, "perturbations": task.config["evaluation"]["perturbations"],
           "objects": args.objects, "samples_per_object": args.samples, "parts": rows, "mean_parts_s": per,
           "avpp_speedup_vs_stepping": per["avpp_stepping_s"] / per["avpp_s"], "end_to_end": e2e,
           "projected_full_min": projected, "load_average": os.getloadavg(),
           "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
           "command": "python benchmarks/bench_table1.py " + " ".join(sys.argv[1:])}
    path = results_dir() / "benchmarks" / "table1.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(path)


if __name__ == "__main__":
    main()
