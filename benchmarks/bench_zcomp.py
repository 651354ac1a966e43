"""Z-compensation in and out of the training range: Table I means of the shipped DCNN with it on and off.

Configurations (the DCNN `table1-cpu`, trained with the bounding-box centre at 0.37–0.47 m; its
training images' mean object-pixel depth, the Z-compensation target, is in its training_depth.json):

    in range      tasks/table1-quick.toml       objects at 0.37–0.47 m
    out of range  tasks/table1-distance.toml    objects at 0.30–0.60 m

each with Z-compensation to the paper's 0.42 m (`[execution] z_target = "paper"`, the default), to the
training images' mean object-pixel depth (`z_target = "training"`), and off. Every configuration is a
real evaluation (`graspbench.benchmark.evaluate`) under its own task name (`<task>-z<paper|training|off>`,
so their chunks do not overwrite each other), resumable,
with the size of the task files unless `--samples/--perturbations` reduce it (recorded). The samples of
the out-of-range task are also split by where their bounding-box centre lies: inside [0.37, 0.47] m or
outside it.

Writes results/benchmarks/z-compensation/<config>/table1.{md,csv,json} + samples.csv and
results/benchmarks/z-compensation/summary.{md,json}; prints the summary.

    python benchmarks/bench_zcomp.py [--samples 64] [--perturbations 50] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from graspbench import paths
from graspbench.io import atomic_write_json, atomic_write_text

TASKS = {"in range": "table1-quick", "out of range": "table1-distance"}
MODES = {"paper": "on, to 0.42 m (the paper's target, the default)", "training": "on, to the training depth",
         "off": "Z-compensation off"}
COLUMNS = [("valid", "valid"), ("nominal_force_closure", "force closure"), ("force_closure", "avg. force closure"),
           ("quality", "quality"), ("avpp", "AVPP necessary"), ("avpp_distance_mm", "AVPP distance")]
CI_COLUMNS = ("force_closure", "avpp")  # shown with the 95 % bootstrap interval of the mean over objects
TRAIN_RANGE = (0.37, 0.47)


def configured(task, mode: str, samples: int | None, perturbations: int | None):
    from graspbench.tasks import Task

    ev = {k: v for k, v in (("samples_per_object", samples), ("perturbations", perturbations)) if v is not None}
    t = task.with_overrides(execution={"z_compensation": mode != "off",
                                       "z_target": "training" if mode == "training" else "paper"}, evaluation=ev)
    return Task(f"{task.name}-z{mode}", t.path, t.config)


def run(args) -> dict:
    from graspbench import report
    from graspbench.benchmark import (EvaluationConfig, chunk_path, code_version, evaluate, evaluation_key,
                                      method_fingerprint, work_dir, write_samples_csv, z_target)
    from graspbench.execution import ExecutionConfig
    from graspbench.methods.registry import load_method, method_slug
    from graspbench.tasks import load_task

    out = paths.results_dir() / "benchmarks" / "z-compensation"  # not a results/<task>/<method> folder: no leaderboard row
    rows, t0 = [], time.perf_counter()
    for where, name in TASKS.items():
        base = load_task(name)
        for mode in MODES:
            task = configured(base, mode, args.samples, args.perturbations)
            spec = "dcnn:table1-cpu"
            method = load_method(spec, task)  # what the worker processes load too
            t1 = time.perf_counter()
            res = evaluate(task, spec, workers=args.workers, write_results=False, progress=_progress(task.name))
            _drop_lock_only(paths.results_dir() / task.name)  # evaluate's results-folder lock, nothing else
            cfg = EvaluationConfig.from_section(task.config["evaluation"])
            key = evaluation_key(task, spec, method_fingerprint(method, task.config["objects"]["eval"]), code_version(method))
            work = work_dir(task.name, method_slug(spec))
            objects = list(task.config["objects"]["eval"])
            chunks = [json.loads(chunk_path(work, o, s).read_text()) for o in objects
                      for s in range(0, cfg.samples_per_object, cfg.chunk_size)]
            recs = [r for c in chunks for r in c["records"]]
            assert all(json.loads(chunk_path(work, o, 0).read_text())["key"] == key for o in objects)
            table = report.aggregate(recs, seed=cfg.seed, n_boot=cfg.bootstrap, objects=objects)
            meta = {"task": name, "configuration": task.name, "where": where, "z_compensation": MODES[mode],
                    "z_target_m": None if mode == "off" else z_target(method, ExecutionConfig.from_section(
                        task.config.get("execution"), task.config["dataset"]["distance"])),
                    "distance_m": [round(task.config["dataset"]["distance"] - task.config["dataset"]["distance_spread"], 4),
                                   round(task.config["dataset"]["distance"] + task.config["dataset"]["distance_spread"], 4)],
                    "samples_per_object": cfg.samples_per_object, "perturbations": cfg.perturbations,
                    "method": "dcnn (table1-cpu)", "evaluation_key": key, "protocol": cfg.protocol,
                    "new_samples": res.new_samples, "compute_seconds": round(sum(c["seconds"] for c in chunks), 1),
                    "wall_seconds_this_run": round(time.perf_counter() - t1, 1),
                    "command": "python benchmarks/bench_zcomp.py"
                               + (f" --samples {args.samples}" if args.samples else "")
                               + (f" --perturbations {args.perturbations}" if args.perturbations is not None else "")}
            folder = out / task.name
            report.write_table(folder, table, title=f"Table I — {where} ({meta['distance_m'][0]:.2f}–"
                                                    f"{meta['distance_m'][1]:.2f} m), {MODES[mode]}", meta=meta)
            write_samples_csv(folder / "samples.csv", recs)
            rows.append({**meta, "mean": {k: table["mean"][k] for k, _ in COLUMNS if k in table["mean"]},
                         "ci": {k: table["mean"].get(f"{k}_ci") for k, _ in COLUMNS},
                         "bands": _bands(recs, objects, cfg, task) if where == "out of range" else None})
    summary = {"rows": rows, "train_range_m": TRAIN_RANGE, "compute_seconds": round(sum(r["compute_seconds"] for r in rows), 1),
               "wall_seconds_this_run": round(time.perf_counter() - t0, 1)}
    atomic_write_json(out / "summary.json", summary)
    atomic_write_text(out / "summary.md", markdown(summary))
    return summary


def _drop_lock_only(folder) -> None:
    """Remove `folder` when it holds nothing but (empty) method folders with a .lock file."""
    import shutil

    if folder.is_dir() and all(p.is_dir() and {q.name for q in p.iterdir()} <= {".lock"} for p in folder.iterdir()):
        shutil.rmtree(folder)


def _bands(recs, objects, cfg, task) -> dict:
    """Means over objects of the records whose bounding-box centre lies inside / outside TRAIN_RANGE."""
    from graspbench import report
    from graspbench.views import ObjectGeometry

    centre = {o: ObjectGeometry.load(o).centre for o in objects}
    out = {}
    for band, inside in (("inside 0.37–0.47 m", True), ("outside 0.37–0.47 m", False)):
        sel = []
        for r in recs:
            z = float((np.asarray(r["T_cam_obj"]) @ np.r_[centre[r["object"]], 1.0])[2])
            if (TRAIN_RANGE[0] <= z <= TRAIN_RANGE[1]) == inside:
                sel.append(r)
        t = report.aggregate(sel, seed=cfg.seed, n_boot=50, objects=[o for o in objects if any(r["object"] == o for r in sel)])
        out[band] = {"samples": len(sel), **{k: t["mean"][k] for k, _ in COLUMNS if k in t["mean"]}}
    return out


def _cell(key: str, x) -> str:
    if x is None:
        return "–"
    if key == "quality":
        return f"{x:.3f}"
    if key.endswith("_mm"):
        return f"{x:.1f} mm"
    return f"{100 * x:.1f} %"


def markdown(summary: dict) -> str:
    rows = summary["rows"]
    r0 = rows[0]
    lines = ["# Z-compensation in and out of the training range", "",
             f"The shipped DCNN `table1-cpu` (trained with objects at {TRAIN_RANGE[0]:.2f}–{TRAIN_RANGE[1]:.2f} m; "
             "training depth in assets/models/table1-cpu/training_depth.json), "
             f"{r0['samples_per_object']} samples per object, {r0['perturbations']} perturbations, 19 objects, "
             f"protocol `{r0['protocol']}`; Table I means over objects. Made by `{r0['command']}`; per-configuration "
             "tables in the folders beside this file.", "",
             "| where | objects at | Z-compensation | target | " + " | ".join(h for _, h in COLUMNS) + " |",
             "|---|---|---|---|" + "---|" * len(COLUMNS)]
    for r in rows:
        m = r["mean"]
        target = "–" if r["z_target_m"] is None else f"{r['z_target_m'] * 1000:.1f} mm"
        ci = r.get("ci") or {}
        lines.append(f"| {r['where']} | {r['distance_m'][0]:.2f}–{r['distance_m'][1]:.2f} m | {r['z_compensation']} | "
                     f"{target} | " + " | ".join(_cell(k, m.get(k)) + (f" [{_cell(k, ci[k][0])}, {_cell(k, ci[k][1])}]"
                                                                       if ci.get(k) and k in CI_COLUMNS else "")
                                                  for k, _ in COLUMNS) + " |")
    lines += ["", "Brackets: 95 % bootstrap intervals of the mean over objects (per-configuration tables: all columns). "
              "All configurations of one task evaluate the same views (same seed), so differences are paired.",
              "", "Out-of-range samples split by where their bounding-box centre lies (same runs):", "",
              "| Z-compensation | band | samples | " + " | ".join(h for _, h in COLUMNS) + " |",
              "|---|---|---|" + "---|" * len(COLUMNS)]
    for r in rows:
        for band, b in (r["bands"] or {}).items():
            lines.append(f"| {r['z_compensation']} | {band} | {b['samples']} | "
                         + " | ".join(_cell(k, b.get(k)) for k, _ in COLUMNS) + " |")
    lines += ["", f"Compute time (the chunks' own seconds, all configurations): {summary['compute_seconds']:.0f} s; "
              "the first run took 957 s of wall time with 2 worker processes on a shared 2-core machine.", ""]
    return "\n".join(lines)


def _progress(name):
    last = [0.0]

    def f(ev) -> None:
        now = time.perf_counter()
        if now - last[0] > 30 or ev.kind == "start":
            last[0] = now
            print(f"  {name}: {ev.done}/{ev.total} samples ({ev.rate:.2f}/s)", flush=True)

    return f


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--samples", type=int, default=None, help="samples per object (default: the task files', 64)")
    p.add_argument("--perturbations", type=int, default=None, help="perturbations per grasp (default: the task files', 50)")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    s = run(args)
    print(markdown(s))


if __name__ == "__main__":
    main()
