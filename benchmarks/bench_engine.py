"""The evaluation engine at scale: exactness on recorded Table I cases, and robustness speed.

For every Table I evaluation object, `--grasps` grasps from its grasp database (planned with the
task's planner; run `python -m graspbench plan --set eval` first) are displaced `--perturbations`
times each exactly as `evaluate_robustness` displaces them (Simox's pose-uncertainty protocol,
seeded), and every displaced closing is computed twice in the same run: by the naive reference loop
one pose at a time, and by one call of the engine's batch contract. Compared per closing: initial
collision, final joints (bit for bit), touching links, contact points and normals, and the force-
closure decision under the simox protocol. Every difference is listed. Then, per object, one
grasp's full robustness (`evaluate_robustness`, 300 perturbations by default) is timed with both
methods on one core.

    python benchmarks/bench_engine.py [--grasps 3] [--perturbations 200] [--robustness 300] [--objects ...]

Writes results/benchmarks/engine.json.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from graspbench import paths
from graspbench.evaluation import evaluate_grasp, evaluate_robustness
from graspbench.grasp_db import db_path, read_db
from graspbench.hands import load_hand
from graspbench.io import atomic_write_json
from graspbench.objects import eval_set, load_object
from graspbench.planner import scorer_for
from graspbench.quality import perturbation_matrices, sample_pose_perturbations
from graspbench.sim import HandScene, close_hand
from graspbench.sim.engine import ClosingEngine
from graspbench.transforms import invert


def displaced(scene, scorer, T, n: int, seed: int):
    """The GCP poses `evaluate_robustness` closes for grasp `T` (None if the nominal has no contact)."""
    nominal = evaluate_grasp(scene, scorer, T, method="naive")
    if not nominal.contacts:
        return None
    p = scorer.protocol
    C = np.mean([c.point for c in nominal.contacts], axis=0)
    deltas = sample_pose_perturbations(n, np.random.default_rng(seed), p.perturbation_pos_bound,
                                       p.perturbation_ori_bound, p.normal_sampling)
    P = perturbation_matrices(deltas, C)
    return np.array([invert(P[i]) @ T for i in range(n)])


def compare(scorer, eng_result, naive) -> list[str]:
    """Differences between one engine closing and its reference, in words (empty: identical)."""
    out = []
    if eng_result.initial_collision != naive.initial_collision or eng_result.colliding_links != naive.colliding_links:
        out.append(f"initial collision {eng_result.colliding_links} vs {naive.colliding_links}")
    if not np.array_equal(eng_result.q, naive.q):
        out.append(f"joints differ by {float(np.abs(eng_result.q - naive.q).max()):.3g}")
    if eng_result.touching_links != naive.touching_links:
        out.append(f"touching links {sorted(eng_result.touching_links ^ naive.touching_links)}")
    else:
        for a, b in zip(eng_result.contacts, naive.contacts):
            if not np.array_equal(a.point, b.point) or a.distance != b.distance:
                out.append(f"{a.link}: point differs by {float(np.abs(a.point - b.point).max()):.3g} m")
            if float(np.abs(a.normal - b.normal).max()) > 1e-14:
                out.append(f"{a.link}: normal differs by {float(np.abs(a.normal - b.normal).max()):.3g}")
    if not naive.initial_collision and scorer.force_closure(eng_result.contacts) != scorer.force_closure(naive.contacts):
        out.append("force-closure decision differs")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", nargs="*", default=None, help="default: the 19 Table I objects")
    ap.add_argument("--grasps", type=int, default=3, help="grasps per object for the exactness test")
    ap.add_argument("--perturbations", type=int, default=200, help="displaced closings per grasp")
    ap.add_argument("--robustness", type=int, default=300, help="perturbations of the timed robustness")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    hand = load_hand("armar3_right")
    names = args.objects or [s.name for s in eval_set()]
    report = {"hand": hand.name, "machine": platform.processor() or platform.machine(), "seed": args.seed,
              "grasps_per_object": args.grasps, "perturbations_per_grasp": args.perturbations,
              "robustness_perturbations": args.robustness, "objects": {}}
    total, differing, fc_diff = 0, [], 0
    t_all = time.perf_counter()
    for oi, name in enumerate(names):
        path = db_path(hand.name, name)
        if not path.is_file():
            print(f"{name}: no grasp database at {path} (run `python -m graspbench plan --set eval`): skipped")
            continue
        db = read_db(path)
        asset = load_object(name)
        scene = HandScene(hand, asset.mjcf_model())
        scorer = scorer_for(asset, "simox")
        engine = ClosingEngine.of(scene)
        rng = np.random.default_rng([args.seed, oi])
        rows = rng.choice(len(db.arrays["poses"]), size=min(args.grasps, len(db.arrays["poses"])), replace=False)
        t_naive = t_engine = 0.0
        n_obj = 0
        for gi, row in enumerate(rows):
            poses = displaced(scene, scorer, db.arrays["poses"][row], args.perturbations, seed=int(rng.integers(2**31)))
            if poses is None:
                continue
            t0 = time.perf_counter()
            batch = engine.close(poses)
            t_engine += time.perf_counter() - t0
            t0 = time.perf_counter()
            refs = []
            for T in poses:
                scene.set_gcp_pose(T)
                refs.append(close_hand(scene, method="naive"))
            t_naive += time.perf_counter() - t0
            for i, ref in enumerate(refs):
                diffs = compare(scorer, engine.result(batch, i), ref)
                if diffs:
                    differing.append({"object": name, "grasp": int(row), "perturbation": i, "differences": diffs})
                    fc_diff += any("force-closure" in d for d in diffs)
            n_obj += len(poses)
        total += n_obj
        # one grasp's robustness, both ways, on one core
        T = db.arrays["poses"][rows[0]]
        nominal = evaluate_grasp(scene, scorer, T)
        t0 = time.perf_counter()
        r_engine = evaluate_robustness(scene, scorer, T, n=args.robustness, seed=args.seed, nominal=nominal)
        rob_engine = time.perf_counter() - t0
        t0 = time.perf_counter()
        r_naive = evaluate_robustness(scene, scorer, T, n=args.robustness, seed=args.seed, nominal=nominal,
                                      method="naive")
        rob_naive = time.perf_counter() - t0
        entry = {"object_geoms": int(len(scene.object_geoms)), "closings_compared": n_obj,
                 "naive_ms_per_closing": 1e3 * t_naive / max(n_obj, 1),
                 "engine_ms_per_closing": 1e3 * t_engine / max(n_obj, 1),
                 "speedup": t_naive / t_engine if t_engine else None,
                 "robustness_ms_engine": 1e3 * rob_engine, "robustness_ms_naive": 1e3 * rob_naive,
                 "robustness_speedup": rob_naive / rob_engine,
                 "robustness_identical": r_engine.to_dict() == r_naive.to_dict()}
        report["objects"][name] = entry
        print(f"{name:<16} hulls {entry['object_geoms']:>3}  closings {n_obj:>5}  naive {entry['naive_ms_per_closing']:6.2f} ms"
              f"  engine {entry['engine_ms_per_closing']:6.3f} ms  x{entry['speedup']:5.1f}  |  robustness({args.robustness})"
              f" {entry['robustness_ms_engine']:6.1f} ms vs {entry['robustness_ms_naive']:7.1f} ms"
              f"  x{entry['robustness_speedup']:5.1f}  identical {entry['robustness_identical']}", flush=True)
    report.update(closings_compared=total, closings_differing=len(differing), force_closure_decisions_differing=fc_diff,
                  differences=differing[:200], seconds=time.perf_counter() - t_all)
    objs = report["objects"].values()
    if objs:
        report["mean_speedup"] = float(np.mean([o["speedup"] for o in objs]))
        report["robustness_ms_engine_mean"] = float(np.mean([o["robustness_ms_engine"] for o in objs]))
        report["robustness_ms_naive_mean"] = float(np.mean([o["robustness_ms_naive"] for o in objs]))
    print(f"\n{total} displaced closings compared: {len(differing)} differ ({fc_diff} in the force-closure decision)")
    for d in differing[:20]:
        print(f"  {d['object']} grasp {d['grasp']} #{d['perturbation']}: {'; '.join(d['differences'])}")
    if objs:
        print(f"mean speed-up per closing x{report['mean_speedup']:.1f}; one grasp's robustness "
              f"{report['robustness_ms_engine_mean']:.1f} ms (engine) vs {report['robustness_ms_naive_mean']:.1f} ms (naive)")
    path = atomic_write_json(paths.results_dir() / "benchmarks" / "engine.json", report)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
