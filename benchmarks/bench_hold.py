"""Hold-test speed per shipped hand, against the kinematic closing and the full per-grasp evaluation
of the same grasps, in the same run.

For every shipped hand (ARMAR-III first) on shipped evaluation objects (real meshes, their coacd
hulls and `object.toml` masses): random surface-normal approaches (`graspbench.sim.approach`), closed
by `close_hand` (the engine, one pose per call); the first `--grasps` per object whose closing touches
the object are kept. For those, timed one after another on one core:

- closing: `close_hand` (what a nominal grasp's closing costs);
- evaluation: `evaluate_grasp` + `evaluate_robustness_all` with the hand's Table I protocols and
  `--perturbations` displaced copies (300: the full table1 protocol's work per executed grasp);
- hold: `HoldTester.test` with the default `HoldConfig` (the task default), and the tester's build
  (once per hand × object, as a run's worker does).

Reduced by default (`--grasps 10` per object, 2 objects: ~20 grasps per hand) — enough for ms per
grasp, not for a hold rate. Writes results/benchmarks/hold.json and hold.md.

    python benchmarks/bench_hold.py [--grasps 10] [--objects bleach apple] [--perturbations 300] [--hands NAME ...]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
import warnings

import numpy as np
import trimesh

from graspbench import paths
from graspbench.hands import list_hands, load_hand
from graspbench.io import atomic_write_json, atomic_write_text
from graspbench.physics.hold import HoldConfig, HoldTester
from graspbench.sim import HandScene, close_hand
from graspbench.sim.approach import surface_approach


def grasps_on(scene: HandScene, surface: trimesh.Trimesh, n: int, seed: int, max_tries: int = 2000):
    """`n` GCP poses `(4, 4)` (object frame) whose closing touches the object."""
    rng = np.random.default_rng(seed)
    out, q_open = [], np.zeros(len(scene.hand.joints))
    for _ in range(max_tries):
        if len(out) == n:
            break
        pts, faces = trimesh.sample.sample_surface(surface, 1, seed=int(rng.integers(2**31)))
        T, _ = surface_approach(scene, pts[0], surface.face_normals[faces[0]], rng.uniform(0, 2 * np.pi), q=q_open)
        if T is None:
            continue
        scene.set_gcp_pose(T)
        r = close_hand(scene)
        if r.contacts and not r.initial_collision:
            out.append(T)
    return out


def bench_hand(hand_name: str, objects: list[str], args) -> dict:
    from graspbench.benchmark import EvaluationConfig
    from graspbench.evaluation import evaluate_grasp, evaluate_robustness_all
    from graspbench.objects import load_object
    from graspbench.planner import scorer_set_for

    hand = load_hand(hand_name)
    cfg = HoldConfig()
    protocols = EvaluationConfig(perturbations=args.perturbations).resolved(hand).quality_protocols()
    rows = {}
    for oi, name in enumerate(objects):
        asset = load_object(name)
        scene = HandScene(hand, asset.mjcf_model())
        grasps = grasps_on(scene, asset.mesh, args.grasps, seed=1000 * args.seed + oi)
        if not grasps:
            rows[name] = {"grasps": 0}
            continue
        scorer = scorer_set_for(asset, protocols)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the default-gains warning: said in the table instead
            tester = HoldTester(hand, asset.mjcf_model(), cfg, kinematic=scene)
        build = time.perf_counter() - t0
        evaluate_robustness_all(scene, scorer, grasps[0], n=4)  # compile / warm outside the timing
        closings, t_close, t_eval, t_hold, results = [], 0.0, 0.0, 0.0, []
        for i, T in enumerate(grasps):
            scene.set_gcp_pose(T)
            t0 = time.perf_counter()
            r = close_hand(scene)
            t_close += time.perf_counter() - t0
            closings.append(r)
            t0 = time.perf_counter()
            ev = evaluate_grasp(scene, scorer, T)
            evaluate_robustness_all(scene, scorer, T, n=args.perturbations, seed=i, nominal=ev)
            t_eval += time.perf_counter() - t0
            t0 = time.perf_counter()
            results.append(tester.test(T, r.q))
            t_hold += time.perf_counter() - t0
        n = len(grasps)
        steps = sum(h.steps for h in results)
        rows[name] = {
            "grasps": n, "hulls": len(asset.hulls), "mass_kg": asset.mass,
            "closing_ms": 1e3 * t_close / n, "evaluation_ms": 1e3 * t_eval / n, "hold_ms": 1e3 * t_hold / n,
            "hold_build_ms": 1e3 * build, "steps_per_grasp": steps / n, "steps_per_s": steps / t_hold,
            "held": sum(h.held for h in results), "failures": sum(bool(h.failure) for h in results),
            "max_penetration_m": max(h.penetration for h in results),
        }
    done = [r for r in rows.values() if r.get("grasps")]
    total = sum(r["grasps"] for r in done)
    mean = {k: sum(r[k] * r["grasps"] for r in done) / total for k in
            ("closing_ms", "evaluation_ms", "hold_ms", "steps_per_grasp")} if total else {}
    if total:
        mean["steps_per_s"] = sum(r["steps_per_grasp"] * r["grasps"] for r in done) / sum(
            r["hold_ms"] * r["grasps"] / 1e3 for r in done)
        mean["hold_over_evaluation"] = mean["hold_ms"] / mean["evaluation_ms"]
        # a held grasp simulates every step (a failure stops early): its cost at the measured step rate
        mean["held_grasp_ms"] = 1e3 * (cfg.settle_steps + 6 * cfg.steps) / mean["steps_per_s"]
        mean["held"] = sum(r["held"] for r in done)
        mean["grasps"] = total
    from graspbench.physics.hold import hand_hold_gains

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gains = hand_hold_gains(hand)
    return {"objects": rows, "mean": mean, "condim": cfg.resolved_condim(hand), "gains": gains.source,
            "protocols": [p.name for p in protocols]}


def markdown(out: dict) -> str:
    cfg = out["hold_config"]
    lines = [
        "# Hold test speed (benchmarks/bench_hold.py)", "",
        f"Reduced run: {out['grasps_per_object']} grasps per object on {', '.join(out['objects'])} "
        f"(surface-normal approaches whose closing touches), one core, {out['machine']}, load average "
        f"{out['load_average_at_start'][0]} at the start (a shared machine: absolute times vary, the ratios are "
        "from the same run); all timings from the same run. `evaluation` is what the full table1 protocol does per executed grasp today (nominal closing "
        f"+ scores + {out['perturbations']} displaced closings under the hand's protocols); `hold` is the hold "
        f"test with the task defaults ({cfg['settle_steps']} settling + 6 × {cfg['steps']} steps of "
        f"{cfg['timestep'] * 1e3:g} ms, stopping at the first direction that breaks).", "",
        "| hand | grasps | closing ms | evaluation ms | hold ms | hold / evaluation | ms if held (all steps) | steps/grasp | steps/s | held | condim | gains |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for name, e in out["hands"].items():
        m = e["mean"]
        if not m:
            lines.append(f"| {name} | 0 | | | | | | | | | | |")
            continue
        lines.append(f"| {name} | {m['grasps']} | {m['closing_ms']:.2f} | {m['evaluation_ms']:.1f} | {m['hold_ms']:.1f} | "
                     f"{100 * m['hold_over_evaluation']:.0f} % | {m['held_grasp_ms']:.1f} | {m['steps_per_grasp']:.0f} | {m['steps_per_s']:.0f} | "
                     f"{m['held']}/{m['grasps']} | {e['condim']} | {e['gains']} |")
    lines += ["", "Per object: results/benchmarks/hold.json. The hold rate of ~20 random approaches says nothing "
              "about a method; the table runs record it per executed grasp.", ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grasps", type=int, default=10, help="grasps per object")
    ap.add_argument("--objects", nargs="*", default=["bleach", "apple"])
    ap.add_argument("--perturbations", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hands", nargs="*", default=None)
    args = ap.parse_args()
    names = sorted(args.hands or list_hands(), key=lambda n: (n != "armar3_right", n))
    out = {"grasps_per_object": args.grasps, "objects": args.objects, "perturbations": args.perturbations,
           "seed": args.seed, "machine": platform.processor() or platform.machine(),
           "hold_config": HoldConfig().to_dict(), "load_average_at_start": [round(x, 2) for x in os.getloadavg()],
           "hands": {}}
    for name in names:
        out["hands"][name] = e = bench_hand(name, args.objects, args)
        m = e["mean"]
        if m:
            print(f"{name:<20} closing {m['closing_ms']:6.2f} ms  evaluation {m['evaluation_ms']:7.1f} ms  "
                  f"hold {m['hold_ms']:6.1f} ms ({100 * m['hold_over_evaluation']:.0f} %)  "
                  f"{m['steps_per_s']:.0f} steps/s  held {m['held']}/{m['grasps']}", flush=True)
    folder = paths.results_dir() / "benchmarks"
    atomic_write_json(folder / "hold.json", out)
    atomic_write_text(folder / "hold.md", markdown(out))
    print(f"wrote {folder / 'hold.json'} and hold.md")


if __name__ == "__main__":
    main()
