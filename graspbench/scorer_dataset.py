"""The learned grasp scorer's training data: candidates on views of the *training* objects, each executed
exactly as the evaluation executes a method's grasp and labelled with what happened.

For each training object and view k (drawn by `graspbench.views.draw_view` from the evaluation's
view stream under the seed `SEED`, not the evaluation's seed, so no evaluation view is ever a training
view, and the evaluation objects are never used): the candidates of `graspbench.candidates`, each
executed by `graspbench.benchmark.run_method` (AVPP against the depth pixels) and scored by
`ObjectEvaluator.execute_and_score` at the object's true pose under the task's headline protocol with
`perturbations` displaced copies (the dynamic hold test off). Label: the copies' force-closure rate,
colliding copies counted as failures (the headline measure; 0 when the grasp is invalid), and the
nominal force closure.

    python -m graspbench train --task table1 --config scorer     # builds this (cached), then trains

Cached as `data_dir()/scorer/<task>-<key[:12]>.npz`, the key the sha256 of the task's objects, camera,
dataset, hand (content hash), execution and the settings here plus this module's and the candidates'
source: maps `(N, n, n, 2) float32`, robustness `(N,)`, force_closure `(N,)`, object `(N,)` str, view
`(N,)`, candidate `(N,)`.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

SEED = 7919  # the views' stream (the evaluation's is [evaluation] seed = 0)


@dataclass(frozen=True)
class ScorerDataConfig:
    views_per_object: int = 20
    perturbations: int = 8
    rolls: int = 12
    tilt_deg: float = 25.0
    grid: int = 24
    half: float = 0.10        # m
    depth_range: float = 0.15  # m


def data_key(task, cfg: ScorerDataConfig) -> str:
    from graspbench import candidates
    from graspbench.hands.registry import hand_hash_of

    src = b"".join(Path(m.__file__).read_bytes() for m in (candidates, sys.modules[__name__]))
    parts = {k: task.config.get(k) for k in ("objects", "camera", "dataset", "execution")}
    parts.update(hand=task.config["hand"], hand_hash=hand_hash_of(task.config["hand"]), cfg=asdict(cfg), seed=SEED,
                 code=hashlib.sha256(src).hexdigest())
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


def _label_object(job: dict[str, Any]) -> dict[str, np.ndarray]:
    from graspbench import candidates
    from graspbench.benchmark import EvaluationConfig, ObjectEvaluator, run_method
    from graspbench.execution import ExecutionConfig, HandPolytopes
    from graspbench.hands import load_hand
    from graspbench.methods.baselines import CentroidMethod
    from graspbench.tasks import Task

    task = Task(job["task_name"], Path(job["task_path"]), job["task_config"])
    cfg: ScorerDataConfig = ScorerDataConfig(**job["cfg"])
    ev_cfg = EvaluationConfig.for_task(task)
    exec_cfg = ExecutionConfig.from_section(task.config.get("execution"), task.config["dataset"]["distance"])
    hand = load_hand(task.config["hand"])
    polytopes = HandPolytopes.from_hand(hand, ev_cfg.preshape)
    ev = ObjectEvaluator(task, job["object"], hand, polytopes, ev_cfg)
    fixed = CentroidMethod(hand.approach_axis)  # a method that skips Z-compensation; its pose is replaced
    maps, rob, fc, view, cand = [], [], [], [], []
    try:
        for k in range(cfg.views_per_object):
            T_cam_obj, depth = ev.view(k)
            C = candidates.candidates(depth, ev.camera, hand.approach_axis, cfg.rolls, np.radians(cfg.tilt_deg))
            maps.append(candidates.height_maps(depth, ev.camera, C, cfg.grid, cfg.half, cfg.depth_range, hand.approach_axis))
            for j, T in enumerate(C):
                ex = run_method(fixed, depth, ev.camera, exec_cfg, polytopes, prediction=T)
                rec = ev.execute_and_score(k, T_cam_obj, depth, ex)
                ok = rec["status"] == "ok" and rec["valid"]
                rob.append(float(rec["robustness"]) if ok else 0.0)
                fc.append(bool(rec["force_closure"]) if ok else False)
                view.append(k)
                cand.append(j)
    finally:
        ev.close()
    return {"maps": np.concatenate(maps), "robustness": np.asarray(rob, np.float32), "force_closure": np.asarray(fc),
            "view": np.asarray(view, np.int32), "candidate": np.asarray(cand, np.int32),
            "object": np.asarray([job["object"]] * len(rob))}


def build(task, cfg: ScorerDataConfig = ScorerDataConfig(), workers: int = 2, progress=None) -> Path:
    """The cached labelled candidates of `task`'s training objects (see the module docstring)."""
    from multiprocessing import get_context

    from graspbench import paths
    from graspbench.io import atomic_write_bytes

    key = data_key(task, cfg)
    out = paths.data_dir() / "scorer" / f"{task.name}-{key[:12]}.npz"
    if out.is_file():
        return out
    ev = dict(task.config.get("evaluation", {}) or {})
    # the labels are the headline measure; the dynamic hold test is not part of them
    ev.update(seed=SEED, perturbations=cfg.perturbations, hold={**dict(ev.get("hold", {}) or {}), "enabled": False})
    t = task.with_overrides(evaluation=ev)
    jobs = [{"task_name": t.name, "task_path": str(t.path), "task_config": t.config, "cfg": asdict(cfg), "object": o}
            for o in t.config["objects"]["train"]]
    t0, parts = time.perf_counter(), []
    with get_context("spawn").Pool(max(1, int(workers))) as pool:
        for i, part in enumerate(pool.imap_unordered(_label_object, jobs)):
            parts.append(part)
            if progress is not None:
                done = i + 1
                rate = done / (time.perf_counter() - t0)
                progress(f"scorer data: {done}/{len(jobs)} objects ({part['object'][0]}: {len(part['robustness'])} "
                         f"candidates, mean robustness {part['robustness'].mean():.2f}), ~{(len(jobs) - done) / rate:.0f} s left")
    parts.sort(key=lambda p: str(p["object"][0]))
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    import io

    buf = io.BytesIO()
    np.savez_compressed(buf, key=np.array(key), config=np.array(json.dumps(asdict(cfg), sort_keys=True)), **arrays)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, buf.getvalue())
    return out
