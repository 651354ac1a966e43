"""Backends: the same evaluation chunk set on the local pool and on a local 2-CPU Ray cluster.

For a few evaluation objects (default: apple, bleach) of a task (default tasks/table1.toml: 300
perturbations, chunks of 16 samples) and a method (default: the shipped DCNN), in temporary data and
results folders:

* `evaluate` on the local pool (2 processes) — the baseline, measured in the same run;
* `evaluate` on a fresh local Ray cluster (`ray.init(num_cpus=2)`): "cold" (the cluster's workers
  start and import everything, as the pool's do) and again "warm" (a second run on the same cluster,
  new data folder: what a long-lived cluster gives every run after its first);
* the records of all three compared, bit for bit (compute times aside);
* Ray's overhead: (Ray wall − local wall) / Ray wall, at the chunk size used;
* what travels per unit (the job dict, the returned chunk) and once per run (the files, the
  pickled method), as Ray serialises them;
* a projection on paper of the full Table I protocol (19 objects × 256 samples × 300 displaced
  copies, ~1.5 M closings per method) for 4 methods on 100 machines of 16 cores.

Prints a table and writes results/benchmarks/backends.json.

    python benchmarks/bench_backends.py [--task table1] [--objects apple bleach] [--samples 48] [--method dcnn]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path


class ProcWatch:
    """While a run goes (sampled every 0.2 s from /proc): the largest resident set of any worker, and the
    CPU seconds used by workers (Ray's `ray::...`, or the local pool's children), by Ray's own processes
    (raylet, GCS, agents) and by this driver process."""

    TICK = os.sysconf("SC_CLK_TCK")

    def __init__(self):
        import threading

        self.peak_mb = 0.0
        self.first: dict[int, tuple[str, float]] = {}
        self.last: dict[int, tuple[str, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def __enter__(self):
        self._scan(initial=True)
        self.t0 = os.times()
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self._scan()
        t1 = os.times()
        self.driver_cpu = (t1.user - self.t0.user) + (t1.system - self.t0.system)

    def cpu(self, kind: str) -> float:
        return sum(c - self.first.get(pid, (k, 0.0))[1] for pid, (k, c) in self.last.items() if k == kind)

    def _loop(self):
        while not self._stop.wait(0.2):
            self._scan()

    def _scan(self, initial: bool = False):
        me = os.getpid()
        for d in Path("/proc").iterdir():
            if not d.name.isdigit() or int(d.name) == me:
                continue
            try:
                cmd = (d / "cmdline").read_bytes()
                stat = (d / "stat").read_text().rsplit(")", 1)[1].split()
                ppid, cpu = int(stat[1]), (int(stat[11]) + int(stat[12])) / self.TICK
                if cmd.startswith(b"ray::") or b"multiprocessing.spawn" in cmd and ppid == me:
                    kind = "worker"
                elif b"site-packages/ray/" in cmd:
                    kind = "ray"
                else:
                    continue
                pid = int(d.name)
                if initial:
                    self.first[pid] = (kind, cpu)
                self.last[pid] = (kind, cpu)
                if kind == "worker" and not initial:
                    for line in (d / "status").read_text().splitlines():
                        if line.startswith("VmRSS:"):
                            self.peak_mb = max(self.peak_mb, int(line.split()[1]) / 1024)
            except (OSError, ValueError, IndexError):
                pass


def run(task, method, backend, workers, tag, tmp):
    from graspbench import benchmark
    from graspbench.methods.registry import method_slug

    os.environ["GRASPBENCH_DATA"], os.environ["GRASPBENCH_RESULTS"] = str(tmp / tag / "data"), str(tmp / tag / "results")
    marks = []
    t0 = time.perf_counter()
    with ProcWatch() as rss:
        benchmark.evaluate(task, method, workers=workers, backend=backend, write_results=False,
                           progress=lambda ev: marks.append((time.perf_counter() - t0, ev.kind, ev.done)))
    wall = time.perf_counter() - t0
    chunks = [json.loads(p.read_text()) for p in
              sorted((benchmark.work_dir(task.name, method_slug(method)) / "chunks").glob("*.json"))]
    records = [{k: v for k, v in r.items() if k != "seconds"} for c in chunks for r in c["records"]]
    first = next((t for t, kind, _ in marks if kind == "chunk"), wall)
    return {"backend": tag, "wall_s": round(wall, 2), "first_chunk_s": round(first, 2),
            "chunk_compute_s": [c["seconds"] for c in chunks], "peak_worker_rss_mb": round(rss.peak_mb),
            "cpu_s": {"workers": round(rss.cpu("worker"), 1), "ray_daemons": round(rss.cpu("ray"), 1),
                      "driver": round(rss.driver_cpu, 1)}}, records, chunks


def unit_latency(ray, units: int = 200) -> dict:
    """What Ray adds per unit on a warm cluster: `units` empty units (`len` of a small dict) through
    RayBackend.map; and the time to put a run's shipment (files and a 4 MB method) into the object store."""
    from graspbench.workunits import RayBackend, Shipment

    be = RayBackend().start()
    be.map(len, [{"k": 1}] * 8, finished=lambda r: None)  # workers up
    t0 = time.perf_counter()
    be.map(len, [{"k": i} for i in range(units)], finished=lambda r: None)
    per = (time.perf_counter() - t0) / units
    ship = Shipment(files={"assets/x": os.urandom(60_000)}, shared={"method": os.urandom(4_350_000)})
    t0 = time.perf_counter()
    be._put(ship)
    return {"units": units, "ms_per_unit": round(per * 1e3, 2), "put_s": round(time.perf_counter() - t0, 3)}


def transfer_sizes(task, method_spec, chunks):
    """Bytes Ray serialises: per unit (job in, chunk out) and once per run (files, method)."""
    import ray.cloudpickle as cp

    from graspbench.benchmark import _preload_method
    from graspbench.methods.registry import load_method
    from graspbench.workunits import Shipment, ship_hand, ship_objects

    objects = list(task.config["objects"]["eval"])
    method = load_method(method_spec, task)
    _preload_method(method, objects)
    ship = Shipment()
    ship_hand(ship, task.config["hand"])
    ship_objects(ship, objects)
    job = {"run_key": "x" * 24, "task_path": str(task.path), "task_name": task.name, "task_config": task.config,
           "method": method_spec, "object": objects[0], "start": 0, "stop": 16}
    per_file = {}
    for name, data in ship.files.items():
        per_file.setdefault(name.split("/")[0] + "/" + name.split("/")[1], 0)
        per_file[name.split("/")[0] + "/" + name.split("/")[1]] += len(data)
    return {"unit_in_bytes": len(cp.dumps(job)), "unit_out_bytes": max(len(cp.dumps(c)) for c in chunks),
            "unit_out_bytes_per_sample": max(len(cp.dumps(c)) / max(1, len(c["records"])) for c in chunks),
            "run_files_bytes": len(ship.archive()), "run_files": per_file, "run_method_bytes": len(cp.dumps(method)),
            "files_per_object_bytes": round((len(ship.archive()) - sum(v for k, v in per_file.items()
                                                                       if k.startswith("assets/hands"))) / len(objects))}


def projection(per_sample_s, setup_s, sizes, chunk_size, machines=100, cores=16, methods=4, objects=19,
               samples=256):
    """The full protocol for `methods` methods on `machines` × `cores`, on paper."""
    units = methods * objects * math.ceil(samples / chunk_size)
    slots = machines * cores
    chunk_s = chunk_size * per_sample_s
    waves = math.ceil(units / slots)
    compute_h = methods * objects * samples * per_sample_s / 3600
    # every busy slot builds each object it meets once (renderer, scene, scorer): with one unit per slot, once per unit
    wall = waves * (chunk_s + setup_s)
    out = {"methods": methods, "machines": machines, "cores_per_machine": cores, "slots": slots,
           "chunk_size": chunk_size, "units": units, "waves": waves, "compute_core_hours": round(compute_h, 1),
           "wall_s": round(wall, 1), "ideal_wall_s": round(compute_h * 3600 / slots, 1),
           "efficiency": round(compute_h * 3600 / slots / wall, 3),
           "driver_in_MB": round(units * sizes["unit_out_bytes"] / 1e6, 1),
           "shipped_per_node_MB": round((sizes["files_per_object_bytes"] * objects + methods * sizes["run_method_bytes"])
                                        / 1e6, 1)}
    # smaller chunks: as many units as slots (or one sample per unit)
    best = max(1, min(chunk_size, math.ceil(methods * objects * samples / slots)))
    u2 = methods * objects * math.ceil(samples / best)
    w2 = math.ceil(u2 / slots) * (best * per_sample_s + setup_s)
    out["chunk_size_for_all_slots"] = best
    out["wall_s_at_that_chunk_size"] = round(w2, 1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="table1")
    ap.add_argument("--objects", nargs="+", default=["apple", "bleach"])
    ap.add_argument("--samples", type=int, default=32, help="samples per object (chunks of the task's chunk_size)")
    ap.add_argument("--rounds", type=int, default=3, help="alternating local / Ray runs (the fastest of each counts)")
    ap.add_argument("--method", default="dcnn")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    import ray

    from graspbench.benchmark import ObjectEvaluator, _Context
    from graspbench.objects import load_object
    from graspbench.paths import results_dir
    from graspbench.render import select_backend
    from graspbench.tasks import load_task

    select_backend()
    out_path = results_dir() / "benchmarks" / "backends.json"
    task = load_task(args.task)
    t = task.with_overrides(objects={"eval": list(args.objects)}, evaluation={"samples_per_object": args.samples})
    chunk_size = t.config["evaluation"].get("chunk_size", 16)
    for o in args.objects:  # decompositions cached before anything is timed (both backends read the cache)
        load_object(o)
    load0 = os.getloadavg()
    tmp = Path(tempfile.mkdtemp(prefix="gb-bench-backends-"))
    old = {k: os.environ.get(k) for k in ("GRASPBENCH_DATA", "GRASPBENCH_RESULTS")}
    try:
        # Ray cold (its first run: workers start and import, as the pool's do every run), then local and Ray
        # warm alternating, `rounds` times: other work on the machine slows some runs; the fastest of each counts
        t0 = time.perf_counter()
        ray.init(address="local", num_cpus=args.workers, include_dashboard=False, logging_level="warning")
        ray_start = time.perf_counter() - t0
        cold, rec_cold, chunks = run(t, args.method, "ray", None, "ray_cold", tmp)
        locals_, warms, recs = [], [], [rec_cold]
        for i in range(args.rounds):
            r, rec, _ = run(t, args.method, "local", args.workers, f"local{i}", tmp)
            locals_.append(r)
            recs.append(rec)
            r, rec, _ = run(t, args.method, "ray", None, f"ray{i}", tmp)
            warms.append(r)
            recs.append(rec)
        latency = unit_latency(ray)
        ray.shutdown()
        # one worker's set-up of an object (renderer, scene, scorer), as on a fresh Ray node: a cache holding
        # only the shipped decompositions (the object wrench space is computed)
        from graspbench.objects.decompose import hulls_dir

        hulls = [hulls_dir() / f"{load_object(o).decomposition.key}.npz" for o in args.objects]
        old["GRASPBENCH_CACHE"] = os.environ.get("GRASPBENCH_CACHE")
        os.environ["GRASPBENCH_DATA"], os.environ["GRASPBENCH_CACHE"] = str(tmp / "setup"), str(tmp / "cache")
        (tmp / "cache" / "hulls").mkdir(parents=True)
        for h in hulls:
            if h.is_file():
                shutil.copy(h, tmp / "cache" / "hulls" / h.name)
        job = {"run_key": "bench", "task_path": str(t.path), "task_name": t.name, "task_config": t.config,
               "method": args.method}
        ctx = _Context(job)
        setup = {}
        for o in args.objects:
            s0 = time.perf_counter()
            ObjectEvaluator(ctx.task, o, ctx.hand, ctx.polytopes, ctx.cfg).close()
            setup[o] = round(time.perf_counter() - s0, 3)
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        shutil.rmtree(tmp, ignore_errors=True)
    load1 = os.getloadavg()
    sizes = transfer_sizes(t, args.method, chunks)
    rec_local = recs[1]
    n = len(rec_local)
    local, warm = min(locals_, key=lambda r: r["wall_s"]), min(warms, key=lambda r: r["wall_s"])
    # the least contended run's compute per sample (other work on the machine slows every run)
    per_sample = min(sum(r["chunk_compute_s"]) for r in (cold, *locals_, *warms)) / n
    base = local["wall_s"]
    overhead = {k: round((r["wall_s"] - base) / r["wall_s"], 3) for k, r in (("cold", cold), ("warm", warm))}
    proj = projection(per_sample, max(setup.values()), sizes, chunk_size)
    identical = all(r == rec_local for r in recs)

    print(f"task {t.name}: {t.config['evaluation']['perturbations']} perturbations, method {args.method}, objects "
          f"{', '.join(args.objects)} x {args.samples} samples = {n} samples in {len(chunks)} chunks of {chunk_size}; "
          f"{args.workers} workers; load average {load0[0]:.2f} before, {load1[0]:.2f} after")
    print(f"{'backend':<10} {'wall s':>8} {'first chunk s':>14} {'overhead':>9} {'worker RSS MB':>14} "
          f"{'CPU s: workers':>15} {'Ray daemons':>12} {'driver':>7}")
    for k, r in (("local", local), ("ray cold", cold), ("ray warm", warm)):
        ov = f"{overhead[k.split()[1]]:9.1%}" if k.startswith("ray") else f"{'(base)':>9}"
        c = r["cpu_s"]
        print(f"{k:<10} {r['wall_s']:8.1f} {r['first_chunk_s']:14.1f} {ov} {r['peak_worker_rss_mb']:14.0f} "
              f"{c['workers']:15.1f} {c['ray_daemons']:12.1f} {c['driver']:7.1f}")
    cpu_over = {k: round((r["cpu_s"]["ray_daemons"] + r["cpu_s"]["driver"] - local["cpu_s"]["driver"])
                         / max(1e-9, sum(r["cpu_s"].values())), 3) for k, r in (("cold", cold), ("warm", warm))}
    print(f"CPU Ray adds (its daemons, and the driver beyond the pool's driver), share of all CPU of the run: "
          f"cold {cpu_over['cold']:.1%}, warm {cpu_over['warm']:.1%}")
    print(f"local: fastest of {[r['wall_s'] for r in locals_]} s; ray warm: fastest of {[r['wall_s'] for r in warms]} s")
    print(f"overhead = (Ray wall - local wall) / Ray wall; the local pool starts its processes every run, as Ray's "
          f"cold run does; a long-lived cluster's runs are warm")
    print(f"per unit on a warm cluster (an empty unit, {latency['units']} of them on {args.workers} CPUs): "
          f"{latency['ms_per_unit']:.1f} ms; ray.put of the run's files and method: {latency['put_s']:.2f} s")
    print(f"ray.init (local 2-CPU cluster): {ray_start:.1f} s, not counted in the walls")
    print(f"records identical on all three: {identical}")
    print(f"per unit: {sizes['unit_in_bytes'] / 1e3:.1f} kB in (job), {sizes['unit_out_bytes'] / 1e3:.1f} kB out "
          f"(chunk of {chunk_size}); once per run: {sizes['run_files_bytes'] / 1e6:.2f} MB of files "
          f"({', '.join(f'{k} {v / 1e3:.0f} kB' for k, v in sizes['run_files'].items())}), method "
          f"{sizes['run_method_bytes'] / 1e6:.2f} MB")
    print(f"object set-up per worker (cold): " + ", ".join(f"{o} {s:.1f} s" for o, s in setup.items())
          + f"; compute {per_sample:.2f} s/sample")
    print(f"projection, full Table I x {proj['methods']} methods on {proj['machines']} x {proj['cores_per_machine']} "
          f"cores: {proj['units']} units of {chunk_size} for {proj['slots']} slots -> {proj['waves']} wave(s), "
          f"~{proj['wall_s']:.0f} s wall ({proj['compute_core_hours']} core-hours; ideal {proj['ideal_wall_s']:.0f} s, "
          f"efficiency {proj['efficiency']:.0%}); chunk_size {proj['chunk_size_for_all_slots']}: "
          f"~{proj['wall_s_at_that_chunk_size']:.0f} s")
    out = {"benchmark": "backends", "task": t.name, "method": args.method, "objects": args.objects,
           "samples_per_object": args.samples, "chunk_size": chunk_size,
           "perturbations": t.config["evaluation"]["perturbations"], "workers": args.workers,
           "local": local, "ray_cold": cold, "ray_warm": warm, "local_runs": locals_, "ray_warm_runs": warms,
           "empty_unit": latency, "ray_init_s": round(ray_start, 2),
           "overhead_fraction_of_ray_wall": overhead, "ray_cpu_fraction": cpu_over, "records_identical": identical, "transfer": sizes,
           "object_setup_s": setup, "compute_s_per_sample": round(per_sample, 3), "projection": proj,
           "load_average_before": load0, "load_average_after": load1,
           "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
           "ray": ray.__version__, "command": "python benchmarks/bench_backends.py " + " ".join(sys.argv[1:])}
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(out, indent=2) + "\n")
    print(out_path)


if __name__ == "__main__":
    main()
