"""Every shipped hand: planner acceptance on the 19 evaluation objects, and evaluation time per grasp.

Per hand (`assets/hands/*`, the ones that load), in one run on one core:

- **planner acceptance**: read from the hand's grasp databases of the Table I evaluation objects
  (`data/grasps/<hand>/<object>.json`, written by `python -m graspbench plan --hand HAND --set eval`):
  accepted / attempts, the rejection outcomes, planning CPU seconds per accepted grasp. Nothing is
  planned here: a missing database is listed as missing.
- **evaluation time per grasp**: `--grasps` grasps per object from that database, each scored as the
  evaluation scores a sample — `evaluate_robustness_all` with the task's protocol set resolved for the
  hand (`[evaluation] protocols`, "hand" = the hand's own protocol) and the task's perturbation count
  — twice in the same run: by the engine's batch contract (what `run` uses) and by the naive reference
  loop (one closing at a time, `method="naive"`, the baseline). The two must give identical records;
  the ratio naive/engine is the engine's speed-up for that hand. Compared: final joints, contact links
  and points, force-closure decisions and robustness counts exactly; normals within NORMAL_TOL and
  qualities within QUALITY_RTOL (relative) + QUALITY_ATOL (absolute: a flat two-pad wrench space has
  simox qualities ~1e-10, at qhull's round-off) — the engine normalises the same vectors in another
  order.
- **AVPP time per image**: the same grasp placed in an evaluation view of the object (the task's
  camera and view sampling, `ObjectEvaluator.view`) and backed out of the depth points by AVPP, with
  the compiled interval kernel (`run`'s path) and the numpy reference; steps, freed and links must
  agree. Menagerie meshes give hulls of thousands of planes, which is where the reference was slow.

    python benchmarks/bench_hands.py [--task table1-quick] [--hands ...] [--objects ...] [--grasps 2]

Writes results/benchmarks/hands.json and hands.md.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from graspbench import paths
from graspbench.benchmark import EvaluationConfig, ObjectEvaluator
from graspbench.evaluation import evaluate_grasp, evaluate_robustness_all
from graspbench.execution import ExecutionConfig, HandPolytopes, avpp, depth_points
from graspbench.grasp_db import db_path, read_db
from graspbench.hands.registry import scan_hands
from graspbench.io import atomic_write_json, atomic_write_text
from graspbench.objects import eval_set
from graspbench.tasks import load_task


def acceptance(hand: str, names: list[str]) -> dict:
    """The planner's acceptance on `names` from the hand's grasp-database metadata (JSON sidecars)."""
    per, missing = {}, []
    for name in names:
        meta_path = db_path(hand, name).with_suffix(".json")
        if not meta_path.is_file():
            missing.append(name)
            continue
        meta = json.loads(meta_path.read_text())
        per[name] = {"accepted": int(meta["accepted"]), "attempts": int(meta["attempts"]),
                     "outcomes": meta.get("outcomes", {}), "cpu_seconds": float(meta.get("cpu_seconds", 0.0)),
                     "status": meta.get("status")}
    accepted = sum(v["accepted"] for v in per.values())
    attempts = sum(v["attempts"] for v in per.values())
    outcomes: dict[str, int] = {}
    for v in per.values():
        for k, c in v["outcomes"].items():
            outcomes[k] = outcomes.get(k, 0) + int(c)
    cpu = sum(v["cpu_seconds"] for v in per.values())
    return {"objects": per, "missing": missing, "accepted": accepted, "attempts": attempts,
            "rate": accepted / attempts if attempts else None, "outcomes": outcomes,
            "objects_with_grasps": sum(v["accepted"] > 0 for v in per.values()),
            "cpu_ms_per_accepted": 1e3 * cpu / accepted if accepted else None}


NORMAL_TOL = 1e-12  # contact normals: the engine normalises the same vector in another order (last bits)
QUALITY_RTOL = 1e-9  # qualities computed from those normals ...
QUALITY_ATOL = 1e-9  # ... and below the protocols' fc_tol (1e-9) a quality is qhull's round-off


def differences(nom_e, nom_n, rob_e, rob_n) -> list[str]:
    """How the engine's evaluation of one grasp differs from the naive loop's, in words (empty: the
    same). Exact: final joints, contact links and points, every protocol's force-closure decision and
    every robustness count; within NORMAL_TOL / QUALITY_RTOL + QUALITY_ATOL: normals and qualities."""
    out = []
    if not np.array_equal(nom_e.closing.q, nom_n.closing.q):
        out.append(f"joints differ by {float(np.abs(nom_e.closing.q - nom_n.closing.q).max()):.3g}")
    if [c.link for c in nom_e.contacts] != [c.link for c in nom_n.contacts]:
        out.append("contact links differ")
    else:
        for a, b in zip(nom_e.contacts, nom_n.contacts):
            if not np.array_equal(a.point, b.point):
                out.append(f"{a.link}: point differs")
            if float(np.abs(a.normal - b.normal).max()) > NORMAL_TOL:
                out.append(f"{a.link}: normal differs by {float(np.abs(a.normal - b.normal).max()):.3g}")
    for p, s in nom_e.scores.items():
        t = nom_n.scores[p]
        if s["force_closure"] != t["force_closure"]:
            out.append(f"{p}: nominal force-closure decision differs")
        if not np.isclose(s["quality"], t["quality"], rtol=QUALITY_RTOL, atol=QUALITY_ATOL):
            out.append(f"{p}: quality {s['quality']!r} vs {t['quality']!r}")
    for p in rob_e:
        if rob_e[p].to_dict() != rob_n[p].to_dict():
            out.append(f"{p}: robustness {rob_e[p].to_dict()} vs {rob_n[p].to_dict()}")
    return out


def timing(task, hand, names: list[str], cfg: EvaluationConfig, grasps: int, seed: int) -> dict:
    """Evaluation time per grasp under the engine and the naive loop, AVPP time per image under the
    compiled kernel and the numpy reference, and whether the answers agree."""
    exec_cfg = ExecutionConfig.from_section(task.config.get("execution"), task.config["dataset"]["distance"])
    poly = HandPolytopes.from_hand(hand, cfg.preshape)
    per = {}
    t_engine = t_naive = t_avpp_c = t_avpp_n = 0.0
    n_grasps = n_closings = 0
    differing = []
    for oi, name in enumerate(names):
        path = db_path(hand.name, name)
        if not path.is_file():
            continue
        poses = read_db(path).arrays["poses"]
        if not len(poses):
            per[name] = {"grasps": 0}
            continue
        ev = ObjectEvaluator(task, name, hand, poly, cfg)  # what `run` builds per object
        scene, scorer = ev.scene, ev.scorer
        rng = np.random.default_rng([seed, oi])
        rows = rng.choice(len(poses), size=min(grasps, len(poses)), replace=False)
        if not per:  # compile the kernels (numba) and warm the caches outside the timing
            for method in ("engine", "naive"):
                evaluate_robustness_all(scene, scorer, poses[rows[0]], n=2, method=method)
            poly.collision_intervals(np.zeros((1, 3)), np.zeros(1))
        te = tn = tac = tan = 0.0
        closings = 0
        for gi, row in enumerate(rows):
            T = poses[row]
            # AVPP of this grasp seen in evaluation view gi (the depth image `run` would give a method)
            T_cam_obj, depth = ev.view(gi)
            Pc, rc = depth_points(depth, task.camera(), exec_cfg.point_size)
            T_cam = T_cam_obj @ T
            t0 = time.perf_counter()
            a_c = avpp(T_cam, Pc, rc, poly, step=exec_cfg.step, max_distance=exec_cfg.max_distance)
            tac += time.perf_counter() - t0
            t0 = time.perf_counter()
            a_n = avpp(T_cam, Pc, rc, poly, step=exec_cfg.step, max_distance=exec_cfg.max_distance, method="numpy")
            tan += time.perf_counter() - t0
            if (a_c.steps, a_c.freed, a_c.links) != (a_n.steps, a_n.freed, a_n.links):
                differing.append({"object": name, "grasp": int(row), "differences": ["AVPP differs"]})
            rs = np.random.SeedSequence([seed, oi, int(row)])
            t0 = time.perf_counter()
            nominal = evaluate_grasp(scene, scorer, T)
            r_e = evaluate_robustness_all(scene, scorer, T, seed=rs, nominal=nominal)
            te += time.perf_counter() - t0
            t0 = time.perf_counter()
            nominal_n = evaluate_grasp(scene, scorer, T, method="naive")
            r_n = evaluate_robustness_all(scene, scorer, T, seed=rs, nominal=nominal_n, method="naive")
            tn += time.perf_counter() - t0
            diffs = differences(nominal, nominal_n, r_e, r_n)
            if diffs:
                differing.append({"object": name, "grasp": int(row), "differences": diffs})
            closings += 1 + (cfg.perturbations if nominal.contacts else 0)
        ev.close()
        per[name] = {"grasps": len(rows), "closings": closings, "engine_ms_per_grasp": 1e3 * te / len(rows),
                     "naive_ms_per_grasp": 1e3 * tn / len(rows), "speedup": tn / te if te else None,
                     "avpp_ms_compiled": 1e3 * tac / len(rows), "avpp_ms_numpy": 1e3 * tan / len(rows)}
        t_engine, t_naive = t_engine + te, t_naive + tn
        t_avpp_c, t_avpp_n = t_avpp_c + tac, t_avpp_n + tan
        n_grasps, n_closings = n_grasps + len(rows), n_closings + closings
    return {"objects": per, "grasps": n_grasps, "closings": n_closings,
            "protocols": list(cfg.resolved(hand).protocols), "perturbations": cfg.perturbations,
            "polytopes": len(poly.planes), "planes": int(sum(len(E) for E in poly.planes)),
            "avpp_ms_compiled": 1e3 * t_avpp_c / n_grasps if n_grasps else None,
            "avpp_ms_numpy": 1e3 * t_avpp_n / n_grasps if n_grasps else None,
            "avpp_speedup": t_avpp_n / t_avpp_c if t_avpp_c else None,
            "engine_ms_per_grasp": 1e3 * t_engine / n_grasps if n_grasps else None,
            "naive_ms_per_grasp": 1e3 * t_naive / n_grasps if n_grasps else None,
            "engine_ms_per_closing": 1e3 * t_engine / n_closings if n_closings else None,
            "naive_ms_per_closing": 1e3 * t_naive / n_closings if n_closings else None,
            "speedup": t_naive / t_engine if t_engine else None, "records_differing": differing}


def run_seconds(task_name: str, hand: str) -> dict:
    """Wall seconds per evaluation sample of the committed quick runs of this hand (results/<task>@<hand>/)."""
    out = {}
    base = task_name if hand == load_task(task_name).config["hand"] else f"{task_name}@{hand}"
    n_objects = len(load_task(task_name).config["objects"]["eval"])
    for prov in sorted((paths.results_dir() / base).glob("*/provenance.json")):
        p = json.loads(prov.read_text())
        samples = n_objects * int(p.get("samples_per_object", 0)) or None
        if samples and p.get("seconds"):
            # provenance "seconds": the chunks' own times summed over every worker (process seconds)
            out[p["method"]] = {"seconds": p["seconds"], "workers": p.get("workers"),
                                "cpu_ms_per_sample": 1e3 * p["seconds"] / samples}
    return out


def markdown(report: dict) -> str:
    f = lambda v, d=1: "—" if v is None else f"{v:.{d}f}"  # noqa: E731
    lines = [f"# Hands: planner acceptance and evaluation time per grasp (task `{report['task']}`)", "",
             f"`python benchmarks/bench_hands.py --task {report['task']} --grasps {report['grasps_per_object']}`"
             f" on {report['machine']}, one core, seed {report['seed']}. Acceptance is read from the grasp "
             "databases of the 19 evaluation objects; time per grasp is one grasp's nominal closing plus "
             f"{report['perturbations']} displaced closings, scored under every protocol of the task's set, "
             "by the engine (`run`'s path) and by the naive reference loop in the same run (baseline).", "",
             "| hand | protocols | objects with grasps | accepted / attempts | acceptance | planner CPU ms / accepted"
             " | grasps timed | engine ms / grasp | naive ms / grasp | speed-up | hull planes | AVPP ms / image"
             " (compiled) | AVPP ms / image (numpy) | speed-up | fast = reference |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, h in report["hands"].items():
        if "error" in h:
            lines.append(f"| {name} | load error: {h['error']} |" + "|" * 13)
            continue
        a, t = h["acceptance"], h["timing"]
        rate = "—" if a["rate"] is None else f"{100 * a['rate']:.1f}%"
        lines.append(f"| {name} | {', '.join(t['protocols'])} | {a['objects_with_grasps']}/{len(a['objects']) + len(a['missing'])}"
                     f" | {a['accepted']} / {a['attempts']} | {rate} | {f(a['cpu_ms_per_accepted'])} | {t['grasps']}"
                     f" | {f(t['engine_ms_per_grasp'])} | {f(t['naive_ms_per_grasp'])} | ×{f(t['speedup'])}"
                     f" | {t['planes']} | {f(t['avpp_ms_compiled'], 2)} | {f(t['avpp_ms_numpy'], 2)} | ×{f(t['avpp_speedup'])}"
                     f" | {'yes' if not t['records_differing'] else 'NO: ' + str(len(t['records_differing']))} |")
    lines += ["", "Rejections by outcome (planner, all 19 objects):", ""]
    for name, h in report["hands"].items():
        if "error" not in h:
            o = h["acceptance"]["outcomes"]
            lines.append(f"- **{name}**: " + ", ".join(f"{k} {v}" for k, v in sorted(o.items(), key=lambda kv: -kv[1]))
                         + (f"; missing databases: {', '.join(h['acceptance']['missing'])}" if h["acceptance"]["missing"] else ""))
    lines += ["", "Committed quick runs (`results/<task>@<hand>/<method>/provenance.json`): CPU ms per evaluation "
              "sample (the chunks' seconds summed over the workers / samples; includes the view, the method, Z-compensation and AVPP):", ""]
    for name, h in report["hands"].items():
        if "error" not in h and h["runs"]:
            lines.append(f"- **{name}**: " + ", ".join(f"{m} {f(r['cpu_ms_per_sample'], 0)}" for m, r in h["runs"].items()))
    lines += ["", "Per object (engine ms per grasp / naive ms per grasp):", "",
              "| object | " + " | ".join(report["hands"]) + " |", "|---|" + "---|" * len(report["hands"])]
    objs = report["objects"]
    for o in objs:
        cells = []
        for h in report["hands"].values():
            e = h.get("timing", {}).get("objects", {}).get(o) if "error" not in h else None
            cells.append("—" if not e or not e.get("grasps") else
                         f"{f(e['engine_ms_per_grasp'], 0)} / {f(e['naive_ms_per_grasp'], 0)}")
        lines.append(f"| {o} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="table1-quick", help="the task whose protocol set and perturbations are timed")
    ap.add_argument("--hands", nargs="*", default=None, help="default: every shipped hand that loads")
    ap.add_argument("--objects", nargs="*", default=None, help="default: the 19 Table I objects")
    ap.add_argument("--grasps", type=int, default=2, help="grasps timed per object")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    task = load_task(args.task)
    cfg = EvaluationConfig.from_section(task.config.get("evaluation"), f"{task.path}: [evaluation]")
    names = args.objects or [s.name for s in eval_set()]
    entries = [e for e in scan_hands() if args.hands is None or e.name in args.hands]
    report = {"task": args.task, "machine": platform.processor() or platform.machine(), "seed": args.seed,
              "grasps_per_object": args.grasps, "perturbations": cfg.perturbations, "objects": names, "hands": {}}
    t_all = time.perf_counter()
    for e in entries:
        if not e.ok:
            report["hands"][e.name] = {"error": str(e.error)}
            print(f"{e.name}: does not load: {e.error}")
            continue
        t0 = time.perf_counter()
        acc = acceptance(e.name, names)
        tim = timing(task.with_hand(e.name), e.spec, names, cfg, args.grasps, args.seed)
        report["hands"][e.name] = {"acceptance": acc, "timing": tim, "runs": run_seconds(args.task, e.name)}
        rate = "—" if acc["rate"] is None else f"{100 * acc['rate']:.1f}%"
        print(f"{e.name:<18} acceptance {acc['accepted']}/{acc['attempts']} ({rate}), "
              f"{tim['grasps']} grasps: engine {tim['engine_ms_per_grasp'] or 0:.1f} ms/grasp, naive "
              f"{tim['naive_ms_per_grasp'] or 0:.1f} ms/grasp, x{tim['speedup'] or 0:.1f}, "
              f"{len(tim['records_differing'])} differing  ({time.perf_counter() - t0:.0f} s)", flush=True)
    report["seconds"] = time.perf_counter() - t_all
    out = paths.results_dir() / "benchmarks"
    atomic_write_json(out / "hands.json", report)
    atomic_write_text(out / "hands.md", markdown(report))
    print(f"wrote {out / 'hands.json'} and {out / 'hands.md'}")


if __name__ == "__main__":
    main()
