"""Closing speed: the evaluation engine vs the naive Simox loop (its reference), in the same run.

For every shipped hand (ARMAR-III first) on a sphere, a box, a non-convex two-part hammer and the
shipped YCB mug (its coacd hulls: many geoms): random surface-normal approach poses (area-uniform
point, random roll, retreat until free), each closed by the naive loop one pose at a time, by
`close_hand` with the engine (one pose per call, as the planner calls it) and by one call of the
engine's batch contract over all poses (as robustness calls it). Prints the time per closing, the
ratios, and the agreement with the reference (identical joints; same touching links; largest contact
point and normal difference). Writes results/benchmarks/closing.json: ARMAR-III's table at the top
level (`hand`, `objects`, as before) and every hand's under `hands`, with its evaluation time per
grasp: `evaluate_robustness` (the simox protocol, `--robustness` perturbations) of three approach
grasps on the box that touch it, engine (as a run calls it: the copies warm-started from the nominal
closing, `graspbench.sim.warm`) vs naive, same run, CPU time, least of `--rounds`; `--cold` adds the
engine without the warm start.

    python benchmarks/bench_closing.py [--poses 200] [--seed 0] [--no-mug] [--hands NAME ...] [--robustness 100]
                                       [--no-write] [--cold] [--rounds 1] [--no-closing]

`--no-write` prints the tables without writing closing.json (reduced runs while developing). Per
object it also prints the engine's counters per closing (`ClosingEngine.last_stats`): steps, checked
steps, pair visits, exact pair evaluations, mj_geomDistance calls and collider calls in checks.

`--warm` adds the engine with its cross-copy warm start (`ClosingEngine.close(..., warm=T)`, see
`graspbench.sim.warm`) to the evaluation timing: `evaluate_robustness` itself, its engine's `close`
given the grasp's nominal pose; the three methods alternate per round (`--rounds`), each time the
least CPU time of its rounds.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import trimesh

from graspbench import paths
from graspbench.hands import list_hands, load_hand
from graspbench.io import atomic_write_json
from graspbench.sim import HandScene, close_hand
from graspbench.sim.approach import surface_approach
from graspbench.sim.engine import ClosingEngine
from graspbench.sim.scene import convex_parts_object


def objects(mug: bool = True):
    """`{name: (object model, surface mesh to sample approaches on)}`."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.035)
    box = trimesh.creation.box(extents=[0.06, 0.05, 0.12])
    handle = trimesh.creation.box(extents=[0.025, 0.025, 0.25])
    head = trimesh.creation.box(extents=[0.12, 0.03, 0.03])
    head.apply_translation([0.02, 0, 0.125])
    out = {name: (convex_parts_object(name, parts), trimesh.util.concatenate(parts))
           for name, parts in {"sphere_70mm": [sphere], "box_60x50x120mm": [box],
                               "hammer_two_part": [handle, head]}.items()}
    if mug:
        from graspbench.objects import load_object

        asset = load_object("mug")
        out[f"ycb_mug_{len(asset.hulls)}_hulls"] = (asset.mjcf_model(), asset.mesh)
    return out


def _agreement(a, b) -> tuple[bool, float, float]:
    same = (a.touching_links == b.touching_links and a.initial_collision == b.initial_collision
            and bool(np.array_equal(a.q, b.q)))
    dp = max([float(np.abs(x.point - y.point).max()) for x, y in zip(a.contacts, b.contacts)], default=0.0)
    dn = max([float(np.abs(x.normal - y.normal).max()) for x, y in zip(a.contacts, b.contacts)], default=0.0)
    return same, dp, dn


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-mug", action="store_true", help="skip the YCB mug (needs its convex decomposition)")
    ap.add_argument("--hands", nargs="*", default=None, help="hands to run (default: every shipped hand)")
    ap.add_argument("--robustness", type=int, default=100, help="perturbations per grasp of the evaluation timing")
    ap.add_argument("--no-write", action="store_true", help="do not write results/benchmarks/closing.json")
    ap.add_argument("--cold", action="store_true",
                    help="also time the evaluation with the engine but without its cross-copy warm start")
    ap.add_argument("--rounds", type=int, default=1, help="evaluation timing rounds (least CPU time of each method)")
    ap.add_argument("--no-closing", action="store_true", help="only the evaluation timing (reduced runs)")
    args = ap.parse_args()
    names = args.hands or list_hands()
    names = sorted(names, key=lambda n: (n != "armar3_right", n))
    out = {"poses_per_object": args.poses, "seed": args.seed,
           "machine": platform.processor() or platform.machine(), "hands": {}}
    for name in names:
        entry = {} if args.no_closing else bench_hand(load_hand(name), objects(not args.no_mug), args)
        entry["evaluation"] = bench_evaluation(load_hand(name), args)
        out["hands"][name] = entry
        if args.no_closing:
            continue
        if name == "armar3_right" or "objects" not in out:
            out["hand"], out["objects"] = name, entry["objects"]
    print("\nevaluation per grasp (ms, least CPU time of the rounds; engine = as a run: warm-started copies):")
    for name, e in out["hands"].items():
        ev = e["evaluation"]
        print(f"{name:<20} naive {ev['naive_ms_per_grasp']:8.1f}  engine {ev['engine_ms_per_grasp']:7.1f}"
              f"  engine/naive {ev['speedup']:5.1f}x  identical {ev['identical']}"
              + (f"  cold {ev['cold_ms_per_grasp']:7.1f}  cold/naive {ev['speedup_cold']:5.1f}x"
                 f"  warm/cold {ev['warm_vs_cold']:5.2f}x  identical {ev['identical_cold']}" if args.cold else ""))
    if args.no_closing:
        return
    print("\nper hand, mean over objects (ms per closing):")
    print(f"{'hand':<20}{'naive':>9}{'single':>9}{'batch':>9}{'x single':>9}{'x batch':>8}"
          f"{'eval/grasp naive ms':>21}{'engine ms':>10}")
    for name, e in out["hands"].items():
        ev = e["evaluation"]
        print(f"{name:<20}{e['naive_ms']:>9.2f}{e['engine_single_ms']:>9.3f}{e['engine_batch_ms']:>9.3f}"
              f"{e['naive_ms'] / e['engine_single_ms']:>8.1f}x{e['naive_ms'] / e['engine_batch_ms']:>7.1f}x"
              f"{ev['naive_ms_per_grasp']:>21.1f}{ev['engine_ms_per_grasp']:>10.1f}")
    if not args.no_write:
        path = atomic_write_json(paths.results_dir() / "benchmarks" / "closing.json", out)
        print(f"wrote {path}")


def bench_evaluation(hand, args) -> dict:
    """Evaluation time per grasp: `evaluate_robustness` of three box grasps that touch, both methods."""
    from graspbench.evaluation import GraspScorer, evaluate_robustness

    model, surface = objects(False)["box_60x50x120mm"]
    scene = HandScene(hand, model)
    scorer = GraspScorer("simox", surface.vertices, surface.faces)
    rng = np.random.default_rng([args.seed, 99])
    grasps, tries, q_open = [], 0, np.zeros(len(hand.joints))
    while len(grasps) < 3:
        tries += 1
        if tries > 1000:
            raise RuntimeError(f"{hand.name}: no approach on the box touches it in 1000 tries")
        pts, faces = trimesh.sample.sample_surface(surface, 1, seed=int(rng.integers(2**31)))
        T, _ = surface_approach(scene, pts[0], surface.face_normals[faces[0]], rng.uniform(0, 2 * np.pi), q=q_open)
        if T is not None:
            scene.set_gcp_pose(T)
            if close_hand(scene).contacts:
                grasps.append(T)
    evaluate_robustness(scene, scorer, grasps[0], n=4)  # compile outside the timing
    engine = ClosingEngine.of(scene)
    engine.close(grasps[0][None], warm=grasps[0])
    out = {"grasps": len(grasps), "perturbations": args.robustness}
    res = {}
    methods = ("naive", "cold", "engine") if args.cold else ("naive", "engine")
    best = {m: np.inf for m in methods}
    for _ in range(max(1, args.rounds)):
        for method in methods:
            got, t = [], 0.0
            for i, T in enumerate(grasps):
                t0 = time.process_time()
                if method == "cold":  # the engine without the cross-copy warm start (evaluation.py passes it)
                    plain = engine.close
                    engine.close = (lambda poses=None, q0=None, _c=plain, warm=None, **kw: _c(poses, q0, **kw))
                    try:
                        r = evaluate_robustness(scene, scorer, T, n=args.robustness, seed=i, method="engine")
                    finally:
                        del engine.close
                else:
                    r = evaluate_robustness(scene, scorer, T, n=args.robustness, seed=i, method=method)
                t += time.process_time() - t0
                got.append(r.to_dict())
            res[method] = got
            best[method] = min(best[method], t)
    for method in methods:
        out[f"{method}_ms_per_grasp"] = best[method] / len(grasps) * 1e3
    out["identical"] = res["naive"] == res["engine"]
    out["speedup"] = out["naive_ms_per_grasp"] / out["engine_ms_per_grasp"]
    if args.cold:
        out["identical_cold"] = res["naive"] == res["cold"]
        out["speedup_cold"] = out["naive_ms_per_grasp"] / out["cold_ms_per_grasp"]
        out["warm_vs_cold"] = out["cold_ms_per_grasp"] / out["engine_ms_per_grasp"]
    return out


def bench_hand(hand, objs, args) -> dict:
    """The table of one hand: per object, times and agreement; plus the means over objects."""
    rows, out = [], {"objects": {}}
    for oi, (name, (model, surface)) in enumerate(objs.items()):
        scene = HandScene(hand, model)
        rng = np.random.default_rng([args.seed, oi])
        poses = []
        while len(poses) < args.poses:
            pts, faces = trimesh.sample.sample_surface(surface, 1, seed=int(rng.integers(2**31)))
            T, _ = surface_approach(scene, pts[0], surface.face_normals[faces[0]], rng.uniform(0, 2 * np.pi))
            if T is not None:
                poses.append(T)
        poses = np.array(poses)
        engine = ClosingEngine.of(scene)
        engine.close(poses[:2])  # compile (or load the cached kernel) outside the timing
        res = {}
        for method in ("naive", "engine"):
            results, t0 = [], time.perf_counter()
            for T in poses:
                scene.set_gcp_pose(T)
                results.append(close_hand(scene, method=method))
            res[method] = (time.perf_counter() - t0) / len(poses), results
        t0 = time.perf_counter()
        batch = engine.close(poses)
        t_batch = (time.perf_counter() - t0) / len(poses)
        st = engine.last_stats.mean(axis=0)
        batch_results = [engine.result(batch, i) for i in range(len(poses))]
        agree = [_agreement(a, b) for a, b in zip(res["engine"][1], res["naive"][1])]
        agree_b = [_agreement(a, b) for a, b in zip(batch_results, res["naive"][1])]
        checks_naive = float(np.mean([r.collision_checks for r in res["naive"][1]]))
        entry = {"naive_ms": res["naive"][0] * 1e3, "engine_single_ms": res["engine"][0] * 1e3,
                 "engine_batch_ms": t_batch * 1e3,
                 "speedup_single": res["naive"][0] / res["engine"][0], "speedup_batch": res["naive"][0] / t_batch,
                 "identical_single": float(np.mean([a[0] for a in agree])),
                 "identical_batch": float(np.mean([a[0] for a in agree_b])),
                 "max_point_diff_m": max(max(a[1] for a in agree), max(a[1] for a in agree_b)),
                 "max_normal_diff": max(max(a[2] for a in agree), max(a[2] for a in agree_b)),
                 "naive_collision_checks": checks_naive,
                 "engine_mujoco_queries": float(batch.queries.mean()),
                 "object_geoms": int(len(scene.object_geoms)),
                 "mean_contacts": float(np.mean([len(r.contacts) for r in res["naive"][1]])),
                 "engine_counters_per_closing": {"steps": float(st[6]), "checked_steps": float(st[7]),
                                                 "pair_visits": float(st[8]), "pair_evaluations": float(st[5]),
                                                 "distance_calls": float(st[3]), "collider_calls": float(st[4])}}
        out["objects"][name] = entry
        rows.append((name, entry))
    for key in ("naive_ms", "engine_single_ms", "engine_batch_ms"):
        out[key] = float(np.mean([e[key] for e in out["objects"].values()]))
    out["joints"], out["actors"], out["couplings"] = len(hand.joints), len(hand.actors), len(hand.couplings)
    out["hand_collision_geoms"] = int(len(scene.hand_geoms))
    print(f"closing benchmark: {hand.name}, {args.poses} random approach poses per object, seed {args.seed}")
    print(f"{'object':<24}{'naive ms':>9}{'single ms':>10}{'batch ms':>9}{'x single':>9}{'x batch':>8}"
          f"{'identical':>10}{'max dp':>8}{'max dn':>9}{'checks/queries':>16}")
    for name, e in rows:
        c = e["engine_counters_per_closing"]
        print(f"{name:<24}{e['naive_ms']:>9.2f}{e['engine_single_ms']:>10.3f}{e['engine_batch_ms']:>9.3f}"
              f"{e['speedup_single']:>8.1f}x{e['speedup_batch']:>7.1f}x"
              f"{min(e['identical_single'], e['identical_batch']) * 100:>9.1f}%{e['max_point_diff_m']:>8.0e}"
              f"{e['max_normal_diff']:>9.0e}{e['naive_collision_checks']:>9.0f}/{e['engine_mujoco_queries']:<6.0f}")
        print(f"{'':<24}per closing: {c['steps']:.0f} steps, {c['checked_steps']:.0f} checked, {c['pair_visits']:.0f} "
              f"pair visits, {c['pair_evaluations']:.0f} evaluations, {c['distance_calls']:.0f} distances, "
              f"{c['collider_calls']:.0f} colliders")
    return out


if __name__ == "__main__":
    main()
