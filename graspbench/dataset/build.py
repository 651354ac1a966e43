"""Building a dataset (see `graspbench.dataset`): shard jobs made in any process (local pool or Ray),
the manifest, resuming, and the grasp databases a dataset is made from."""

from __future__ import annotations

import hashlib
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from graspbench import paths
from graspbench.dataset.base import DatasetError, dataset_dir, object_key
from graspbench.dataset.reader import MANIFEST, read_manifest
from graspbench.dataset.sampling import ObjectSampler, SampleConfig
from graspbench.dataset.shards import (DEPTH_UNIT, FORMAT_VERSION, file_sha256, npz_bytes, read_shard, shard_arrays,
                                       shard_name)
from graspbench.io import atomic_write_bytes, atomic_write_json
from graspbench.views import REDRAW_REASONS, ObjectGeometry, add_depth_sums, depth_sums, depth_summary


# ---------------------------------------------------------------------- shard generation (any process)
_WORKER: dict[str, Any] = {"samplers": {}, "notify": None}
_SAMPLER_CACHE = 4


def _sampler(job: dict[str, Any]) -> ObjectSampler:
    from graspbench.grasp_db import read_db
    from graspbench.render import PinholeCamera

    cache: dict = _WORKER["samplers"]
    key = (job["object"], job["config_sha"])
    if key in cache:
        cache[key] = cache.pop(key)  # most recently used last
        return cache[key]
    geom = ObjectGeometry.load(job["object"])
    if geom.mesh_sha256 != job["mesh_sha256"]:
        raise DatasetError(f"{job['object']}: its mesh changed while the dataset was being built")
    db_file = Path(job["db_path"])
    if not db_file.is_absolute():  # relative to the data folder (a Ray worker's is a copy of the driver's)
        db_file = paths.data_dir() / db_file
    db = read_db(db_file)
    if db.content_sha256 != job["db_sha256"]:
        raise DatasetError(f"{job['db_path']}: the grasp database changed while the dataset was being built")
    c = job["camera"]
    camera = PinholeCamera(c["width"], c["height"], math.radians(c["fovy_deg"]), c["near"], c["far"])
    s = ObjectSampler(geom, db.poses[: job["grasps"]], camera,
                      SampleConfig.from_section(job["dataset"], job.get("approach_axis", (0.0, 0.0, 1.0))))
    while len(cache) >= _SAMPLER_CACHE:
        old = cache.pop(next(iter(cache)))
        old.close()
    cache[key] = s
    return s


def generate_shard(job: dict[str, Any]) -> dict[str, Any]:
    """Make one shard from a job dict built by `build_dataset` (object, shard index, sample range,
    config, grasp database, output name). Returns the shard's manifest entry with its file's bytes
    under "data": the process that owns the dataset folder writes it (`write_shard`), so a worker on
    another machine needs no shared filesystem."""
    t0 = time.perf_counter()
    sampler = _sampler(job)
    samples = []
    notify = _WORKER.get("notify")
    last = 0
    for k in range(job["start"], job["stop"]):
        samples.append(sampler.sample(k))
        if notify is not None and (len(samples) - last >= 25):
            notify(len(samples) - last)
            last = len(samples)
    if notify is not None and len(samples) > last:
        notify(len(samples) - last)
    A = shard_arrays(samples, job["object"], job["shard_index"], job["dataset"]["seed"], job["config_sha"],
                     job["db_sha256"])
    data = npz_bytes(A)
    out = Path(job["path"])
    redraws = np.asarray(A["redraws"]).sum(axis=0)
    return {
        "file": f"shards/{out.name}",
        "object": job["object"],
        "index": job["shard_index"],
        "start": job["start"],
        "samples": len(samples),
        "sha256": hashlib.sha256(data).hexdigest(),
        "payload_sha256": str(A["payload_sha256"]),
        "bytes": len(data),
        "redraws": {r: int(v) for r, v in zip(REDRAW_REASONS, redraws)},
        "object_depth": depth_sums(A["depth"], DEPTH_UNIT),
        "seconds": round(time.perf_counter() - t0, 3),
        "data": data,
    }


def write_shard(folder: Path, entry: dict[str, Any]) -> dict[str, Any]:
    """Write the shard an entry of `generate_shard` carries (atomically) under `folder`; returns the
    entry without its bytes (what the manifest keeps)."""
    entry = dict(entry)
    data = entry.pop("data")
    atomic_write_bytes(folder / entry["file"], data)
    return entry


def _worker_init(env: dict[str, str], q) -> None:
    os.environ.update(env)
    _WORKER["notify"] = q.put


# ---------------------------------------------------------------------- building
@dataclass
class BuildProgress:
    """Passed to the `progress` callback of `build_dataset` (in the calling process).

    kind: "start", "plan" (grasp databases being planned), "samples" (samples made), "shard" (a shard
    written; `shard` holds its manifest entry), "done". samples_done/samples_total count this dataset
    (shards already on disk included); new_samples counts this run; seconds: wall time since this run
    started making samples (after planning and checks)."""

    kind: str
    samples_done: int
    samples_total: int
    new_samples: int
    shards_done: int
    shards_total: int
    seconds: float
    shard: dict[str, Any] | None = None
    message: str = ""

    @property
    def rate(self) -> float:
        """New samples per second in this run."""
        return self.new_samples / self.seconds if self.seconds > 0 else 0.0

    @property
    def seconds_left(self) -> float:
        r = self.rate
        return (self.samples_total - self.samples_done) / r if r > 0 else float("nan")


@dataclass
class BuildResult:
    path: Path
    manifest: dict[str, Any]
    new_shards: int
    kept_shards: int
    rewritten: list[str]
    seconds: float
    backend: str
    planned: list[str]

    @property
    def samples(self) -> int:
        return int(self.manifest["counts"]["samples"])


def _grasp_databases(task, plan_missing: bool, progress, t0: float, be=None) -> tuple[dict[str, Any], list[str]]:
    """Per training object: its database path, checksum and grasp count; plans missing ones first."""
    from graspbench.grasp_db import db_path, read_db

    from graspbench.hands.registry import hand_hash_of

    hand = task.config["hand"]
    objects = task.config["objects"]["train"]
    planner = task.config["planner"]
    current = hand_hash_of(hand)
    # a database recording another hand hash (the hand was edited since) is not this hand's: plan it again
    missing = [o for o in objects if not db_path(hand, o).is_file()
               or read_db(db_path(hand, o)).meta.get("hand_hash") not in (None, current)]
    planned: list[str] = []
    if missing:
        cmd = (f"python -m graspbench plan --objects {' '.join(missing)} --hand {hand} --seed {planner['seed']} "
               f"--grasps {planner['grasps']}" + (f" --preset {planner['preset']}" if planner["preset"] != "default" else ""))
        if not plan_missing:
            raise DatasetError(f"no grasp database for {', '.join(missing)} (hand {hand}, hash {current}) under "
                               f"{db_path(hand, missing[0]).parent}; run: {cmd}")
        try:
            from graspbench.planner import plan_objects
        except ImportError as exc:  # pragma: no cover
            raise DatasetError(f"no grasp database for {', '.join(missing)}; the planner is unavailable ({exc}); run: {cmd}") from exc
        from graspbench.tasks import planner_config

        if progress:
            progress(BuildProgress("plan", 0, 0, 0, 0, 0, time.perf_counter() - t0,
                                   message=f"planning grasps for {', '.join(missing)} ({planner['grasps']} each)"))
        def relay(e) -> None:  # one line per planned object
            if progress and getattr(e, "kind", "") == "done" and getattr(e, "result", None) is not None:
                r = e.result
                progress(BuildProgress("plan", 0, 0, 0, 0, 0, time.perf_counter() - t0,
                                       message=f"  [{e.objects_done}/{e.objects_total}] {r.object}: {r.accepted} grasps, "
                                               f"{r.attempts} attempts, {r.seconds:.1f} s ({r.status})"))

        results = plan_objects(missing, hand=hand, config=planner_config(planner), seed=planner["seed"], progress=relay,
                               backend=be if be is not None and be.name != "local" else None)
        empty = [r.object for r in results if r.accepted == 0]
        if empty:
            raise DatasetError(f"the planner found no grasp for {', '.join(empty)} (hand {hand}); "
                               "see `python -m graspbench grasps` and drop these objects from the task")
        planned = missing
    dbs: dict[str, Any] = {}
    for o in objects:
        path = db_path(hand, o)
        db = read_db(path)
        seed = db.meta.get("seed")
        if seed is not None and int(seed) != int(planner["seed"]):
            raise DatasetError(f"{path}: planned with seed {seed}, the task's [planner] seed is {planner['seed']}; "
                               f"replan it (python -m graspbench plan --objects {o} --seed {planner['seed']} --force) "
                               "or change the task")
        if len(db) == 0:
            raise DatasetError(f"{path}: the grasp database of {o} has no grasps; drop {o} from the task or replan it")
        n = min(len(db), int(planner["grasps"]))
        dbs[o] = {"path": str(path), "content_sha256": db.content_sha256, "grasps": n, "grasps_in_file": len(db),
                  "status": db.meta.get("status")}
    return dbs, planned


def _recorded_db_changed(old: dict[str, Any], new: dict[str, Any]) -> bool:
    """Whether the grasp database a manifest recorded (`old`) is not the one there now (`new`): by
    content hash; a manifest from before content hashes recorded the file's payload checksum ("sha256")."""
    if "content_sha256" in old:
        return old["content_sha256"] != new["content_sha256"]
    from graspbench.grasp_db import read_db

    return old.get("sha256") != read_db(new["path"]).payload_sha256


def _new_manifest(task, dbs: dict[str, Any], geoms: dict[str, ObjectGeometry], backend: str) -> dict[str, Any]:
    from graspbench import __version__
    from graspbench.hands import load_hand

    cfg = task.config
    camera = task.camera()
    hand = load_hand(cfg["hand"])
    return {
        "format": "graspbench depth dataset",
        "format_version": FORMAT_VERSION,
        "task": task.name,
        "task_file": str(task.path),
        "task_hash": task.hash,
        "dataset_hash": task.stage_hash("dataset"),
        "config": task.stage_config("dataset"),
        "camera": camera.to_dict(),
        "frame": "camera: x right, y down, z forward (optical axis); m, rad",
        "depth": {"dtype": "uint16", "unit_m": DEPTH_UNIT, "background": 0, "along": "optical axis (z)",
                  "shape": [camera.height, camera.width]},
        "label": {"order": ["x", "y", "z", "roll", "pitch", "yaw"], "rotation": "R = Rz(yaw)·Ry(pitch)·Rx(roll)",
                  "of": "GCP of the selected grasp, camera frame"},
        "hand": {"name": cfg["hand"], "approach_axis": list(hand.approach_axis)},
        "objects": {o: {"grasp_db": dbs[o], "mesh_sha256": geoms[o].mesh_sha256,
                        "radius_m": geoms[o].radius, "object_key": object_key(o)} for o in cfg["objects"]["train"]},
        "shards": [],
        "counts": {},
        "redraws": {},
        "complete": False,
        "render_backend": backend,
        "graspbench_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }



def _finish_counts(m: dict[str, Any]) -> None:
    per_obj: dict[str, int] = {o: 0 for o in m["objects"]}
    red = dict.fromkeys(REDRAW_REASONS, 0)
    per_obj_red: dict[str, dict[str, int]] = {o: dict.fromkeys(REDRAW_REASONS, 0) for o in m["objects"]}
    for s in m["shards"]:
        per_obj[s["object"]] += s["samples"]
        for r in REDRAW_REASONS:
            red[r] += s["redraws"][r]
            per_obj_red[s["object"]][r] += s["redraws"][r]
    for o in m["objects"]:
        m["objects"][o]["samples"] = per_obj[o]
        m["objects"][o]["redraws"] = per_obj_red[o]
    m["counts"] = {"samples": sum(per_obj.values()), "shards": len(m["shards"]), "per_object": per_obj,
                   "bytes": sum(s["bytes"] for s in m["shards"])}
    m["redraws"] = red
    parts = [s.get("object_depth") for s in m["shards"]]
    m["object_depth"] = (depth_summary(add_depth_sums(parts), {
        "kind": "dataset manifest", "task": m.get("task"), "dataset_hash": m.get("dataset_hash"),
        "shards": len(parts), "note": "from the stored images (uint16, 0.1 mm), all shards (training and validation "
                                      "split)"}) if parts and all(parts) else None)


def _shard_plan(task) -> list[tuple[str, int, int, int]]:
    ds = task.config["dataset"]
    n, size = ds["samples_per_object"], ds["shard_size"]
    out = []
    for o in task.config["objects"]["train"]:
        for i in range(math.ceil(n / size)):
            out.append((o, i, i * size, min(n, (i + 1) * size)))
    return out


def build_dataset(task, *, workers: int | None = None, progress: Callable[[BuildProgress], None] | None = None,
                  plan_missing: bool = True, max_shards: int | None = None, backend=None) -> BuildResult:
    """Build (or resume) the dataset of `task` under `dataset_dir(task)`; returns a BuildResult.

    Grasp databases that are missing are planned first with the task's `[planner]` section
    (`plan_missing=False`: DatasetError naming them and the command to run). Shards already on disk and
    valid are kept; a corrupt or foreign one is rewritten. Each shard is written atomically and the
    manifest after it, so an interrupted build resumes where it stopped. `workers` processes (default:
    all cores; spawn) render in parallel; the output is byte-identical for any number. `max_shards`
    stops after writing that many new shards (for tests and incremental builds). `backend`: "local"
    (default), "ray" or a `graspbench.workunits.Backend`; shards are byte-identical on either, and
    missing grasp databases are planned on it too."""
    from graspbench.io import LockedError, folder_lock
    from graspbench.workunits import make_backend

    t0 = time.perf_counter()
    workers = max(1, int(workers)) if workers is not None else max(1, min(os.cpu_count() or 1, 8))
    be = make_backend(backend, workers)
    if be.name != "local":
        be.start()  # an unreachable cluster fails here, before any folder is made
    folder = dataset_dir(task)
    try:
        with folder_lock(folder):
            return _build_locked(task, folder, workers, progress, plan_missing, max_shards, t0, be)
    except LockedError as exc:
        raise DatasetError(str(exc)) from exc
    finally:
        if be is not backend:  # made here from a name: a Ray cluster started for this call stops with it
            be.close()


def _build_locked(task, folder: Path, workers: int, progress, plan_missing: bool, max_shards, t0: float,
                  be=None) -> BuildResult:
    from graspbench.render import select_backend

    dbs, planned = _grasp_databases(task, plan_missing, progress, t0, be)
    geoms = {o: ObjectGeometry.load(o) for o in task.config["objects"]["train"]}
    backend = select_backend()
    fresh = _new_manifest(task, dbs, geoms, backend)
    mpath = folder / MANIFEST
    kept_entries: dict[tuple[str, int], dict[str, Any]] = {}
    rewritten: list[str] = []
    if mpath.is_file():
        old = read_manifest(folder)
        if old.get("dataset_hash") != fresh["dataset_hash"]:
            raise DatasetError(f"{mpath}: belongs to another configuration (dataset hash {old.get('dataset_hash', '?')[:12]}, "
                               f"this task {fresh['dataset_hash'][:12]}); delete the folder")
        for o, info in old["objects"].items():
            new = fresh["objects"].get(o)
            if new and (_recorded_db_changed(info["grasp_db"], new["grasp_db"]) or
                        info["grasp_db"]["grasps"] != new["grasp_db"]["grasps"]):
                raise DatasetError(f"{folder}: the grasp database of {o} ({new['grasp_db']['path']}) changed since its "
                                   "shards were written; delete the dataset folder to rebuild it with the new grasps")
            if new and info.get("mesh_sha256") != new["mesh_sha256"]:
                raise DatasetError(f"{folder}: the mesh of {o} changed since its shards were written; delete the folder")
        fresh["created"] = old.get("created", fresh["created"])
        for s in old["shards"]:
            kept_entries[(s["object"], s["index"])] = s
    plan = _shard_plan(task)
    shards_dir = folder / "shards"
    shards_dir.mkdir(parents=True, exist_ok=True)
    entries: dict[tuple[str, int], dict[str, Any]] = {}
    todo = []
    for o, i, start, stop in plan:
        p = shards_dir / shard_name(o, i)
        e = kept_entries.get((o, i))
        if p.is_file():
            if e and e["samples"] == stop - start and e.get("sha256") == file_sha256(p):
                if "object_depth" not in e:  # a shard from before the manifest recorded its images' depth
                    e = {**e, "object_depth": depth_sums(read_shard(p, keys=("depth",), verify=False)["depth"],
                                                         DEPTH_UNIT)}
                entries[(o, i)] = e
                continue
            try:  # on disk, not (or differently) in the manifest: adopt it if it is whole and is this shard
                A = read_shard(p)
                if (str(A["object"]) == o and int(A["shard_index"]) == i and len(A["depth"]) == stop - start
                        and int(A["sample_index"][0]) == start and str(A["dataset_hash"]) == fresh["dataset_hash"]
                        and str(A["grasp_db_sha256"]) == dbs[o]["content_sha256"]):
                    data = p.read_bytes()
                    entries[(o, i)] = {
                        "file": f"shards/{p.name}", "object": o, "index": i, "start": start, "samples": stop - start,
                        "sha256": hashlib.sha256(data).hexdigest(), "payload_sha256": str(A["payload_sha256"]),
                        "bytes": len(data), "seconds": None, "object_depth": depth_sums(A["depth"], DEPTH_UNIT),
                        "redraws": {r: int(v) for r, v in zip(REDRAW_REASONS, A["redraws"].sum(axis=0))}}
                    continue
            except DatasetError:
                pass
            rewritten.append(p.name)
        todo.append((o, i, start, stop))
    for stray in shards_dir.glob(".*.tmp"):  # temporary files of a killed run
        stray.unlink(missing_ok=True)
    total = sum(stop - start for _, _, start, stop in plan)
    done = sum(e["samples"] for e in entries.values())
    kept = len(entries)
    m = fresh

    def write_manifest(complete: bool) -> None:
        m["shards"] = [entries[(o, i)] for o, i, _, _ in plan if (o, i) in entries]
        m["complete"] = complete
        m["updated"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        _finish_counts(m)
        atomic_write_json(mpath, m)

    write_manifest(complete=not todo)
    if max_shards is not None:
        todo = todo[: max(0, int(max_shards))]
    state = {"new": 0, "done": done}
    t_samples = time.perf_counter()

    def emit(kind: str, shard=None) -> None:
        if progress:
            progress(BuildProgress(kind, state["done"], total, state["new"], len(entries), len(plan),
                                   time.perf_counter() - t_samples, shard))

    emit("start")
    jobs = []
    cfg = task.config
    config_sha = task.stage_hash("dataset")
    from graspbench.hands import load_hand

    approach_axis = load_hand(cfg["hand"]).approach_axis  # Φ is turned to this hand's approach (SampleConfig)
    for o, i, start, stop in todo:
        jobs.append({"object": o, "shard_index": i, "start": start, "stop": stop, "config_sha": config_sha,
                     "dataset": cfg["dataset"], "camera": cfg["camera"], "db_path": _data_relative(dbs[o]["path"]),
                     "db_sha256": dbs[o]["content_sha256"], "grasps": dbs[o]["grasps"], "mesh_sha256": geoms[o].mesh_sha256,
                     "approach_axis": list(approach_axis), "path": shard_name(o, i)})

    def finished(entry: dict[str, Any]) -> None:
        entry = write_shard(folder, entry)
        key = (entry["object"], entry["index"])
        entries[key] = entry
        write_manifest(complete=len(entries) == len(plan))
        emit("shard", entry)

    local = be is None or be.name == "local"
    if jobs and local and workers == 1 and backend == _current_backend():
        last_emit = [0.0]

        def notify(n: int) -> None:
            state["new"] += n
            state["done"] += n
            now = time.perf_counter()
            if now - last_emit[0] > 0.5:
                emit("samples")
                last_emit[0] = now

        _WORKER["notify"] = notify
        try:
            for job in jobs:
                finished(generate_shard(job))
        finally:
            _WORKER["notify"] = None
            _close_samplers()
    elif jobs and local:
        _run_pool(jobs, workers, backend, state, finished, emit)
    elif jobs:
        _run_units(be, jobs, task, backend, state, finished, emit)
    state["done"] = sum(e["samples"] for e in entries.values())
    state["new"] = state["done"] - done
    write_manifest(complete=len(entries) == len(plan))
    emit("done")
    return BuildResult(folder, m, len(entries) - kept, kept, rewritten, time.perf_counter() - t0, backend, planned)


def _data_relative(path: str) -> str:
    """A path under the data folder as relative to it (workers resolve it against theirs)."""
    try:
        return str(Path(path).resolve().relative_to(paths.data_dir().resolve()))
    except ValueError:
        return str(path)


def _run_units(be, jobs, task, gl: str, state, finished, emit) -> None:
    """The shards on a remote backend (Ray): the objects' asset folders and grasp databases travel
    with the units; each shard's bytes come back and `finished` writes them here."""
    from graspbench.render import backend_env
    from graspbench.workunits import Shipment, ship_grasp_dbs, ship_objects

    objects = list(dict.fromkeys(j["object"] for j in jobs))
    ship = Shipment()
    ship_objects(ship, objects, hulls=False)  # the visual mesh only: rendering needs no decomposition
    ship_grasp_dbs(ship, task.config["hand"], objects)

    def counted(n: int) -> None:
        state["done"] += n
        state["new"] += n

    be.map(generate_shard, jobs, finished=finished, counted=counted, count=lambda e: e["samples"],
           tick=lambda: emit("samples"), env=backend_env(gl), ship=ship)


def _current_backend() -> str:
    from graspbench.render import gl_backend

    return gl_backend()


def _close_samplers() -> None:
    for s in _WORKER["samplers"].values():
        s.close()
    _WORKER["samplers"].clear()


def _run_pool(jobs, workers: int, backend: str, state, finished, emit) -> None:
    from graspbench.parallel import run_pool

    def counted(n: int) -> None:
        state["done"] += n
        state["new"] += n

    run_pool(generate_shard, jobs, workers, backend, _worker_init, finished, counted, lambda: emit("samples"))


