"""The evaluation protocol of Table I (Schmidt et al. 2018, §IV) for any grasp method, resumable.

Per evaluation object o and sample k (k < `samples_per_object`):

1. the view: a random object pose drawn and rendered by the function that draws training views
   (`graspbench.views.draw_view`: the task's [camera] and [dataset] settings, the same redraw rules,
   the `[dataset.noise]` model) from the
   stream `default_rng(SeedSequence(seed, spawn_key=(object_key(o), k, EVAL_STREAM)))` — a stream no
   training sample uses, on objects no training set contains;
2. the method's grasp: Z-compensation (if the method wants it), `predict`, the shift added back,
   then AVPP against the depth image (`graspbench.execution`). A method that raises or returns NaN or
   a non-rotation is a failure with its reason; the run goes on;
3. the grasp at the object's true pose: **valid** iff the open hand does not penetrate the full
   object model; valid grasps are closed (`close_hand`) and scored under every protocol of
   `[evaluation] protocols` on the same closings (`graspbench.evaluation.ScorerSet`) — force closure
   and quality of the nominal grasp, and the force-closure rate over `perturbations` displaced copies
   under both denominators (`evaluate_robustness_all`, one set of closings, its own stream
   spawn_key=(object_key(o), k, ROBUST_STREAM)). The record's flat scores are the headline protocol's
   (the first), `record["protocols"]` holds every protocol's. Invalid grasps score 0 everywhere.

Samples are evaluated in chunks (`chunk_size` samples of one object, the unit of work of a process);
each finished chunk is written atomically under `data_dir()/evaluations/<task>/<method>/`, so an
interrupted run resumes where it stopped and gives the same numbers (every draw depends only on
(seed, object, k)). The results folder `results/<task>/<method>/` is locked while a run writes it.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from graspbench import paths
from graspbench.io import LockedError, atomic_write_json, atomic_write_text, folder_lock
from graspbench.evaluation_config import (DEFAULT_PREDICT_TIMEOUT, DEFAULT_PROTOCOLS, NOT_RESULT_KEYS,  # noqa: F401
                                          EvaluationConfig, EvaluationError)
from graspbench.physics.hold import HoldTester
from graspbench.run_identity import RunIdentity, named_task_config, run_identity  # noqa: F401


EVAL_STREAM = 1  # third spawn-key entry of the view streams (training samples use two-entry keys)
ROBUST_STREAM = 2  # ... of the perturbation streams
FORMAT_VERSION = 3  # 2: records carry "protocols" (every protocol's scores, both denominators); 3: the hold test
def view_rng(seed: int, obj: str, k: int) -> np.random.Generator:
    from graspbench.dataset import object_key

    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(object_key(obj), k, EVAL_STREAM)))


def robustness_seed(seed: int, obj: str, k: int) -> np.random.SeedSequence:
    from graspbench.dataset import object_key

    return np.random.SeedSequence(seed, spawn_key=(object_key(obj), k, ROBUST_STREAM))


# ---------------------------------------------------------------------- one object, one process
class ObjectEvaluator:
    """Everything one process needs to evaluate samples of one object: the renderer (visual mesh, as
    in training), the hand + object scene (collision hulls), the scorers (surface-mesh constants), the
    hand's AVPP polytopes."""

    def __init__(self, task, name: str, hand, polytopes, cfg: EvaluationConfig):
        from graspbench.dataset import ObjectGeometry, SampleConfig
        from graspbench.objects import load_object
        from graspbench.planner import scorer_set_for
        from graspbench.render import DepthRenderer
        from graspbench.sim.scene import HandScene

        self.name, self.cfg, self.hand, self.polytopes = name, cfg, hand, polytopes
        self.camera = task.camera()
        self.sample_cfg = SampleConfig.from_section(task.config["dataset"])
        self.geom = ObjectGeometry.load(name)
        self.renderer = DepthRenderer.for_mesh(self.geom.vertices, self.geom.faces, self.camera, name=name)
        asset = load_object(name)
        self.scene = HandScene(hand, asset.mjcf_model())
        # every protocol against the surface mesh's constants (graspbench.planner.scorer_for: the quality
        # of a grasp does not depend on the convex decomposition); the contacts come from the hulls
        cfg = cfg.resolved(hand)
        self.cfg = cfg
        self.scorer = scorer_set_for(asset, cfg.quality_protocols())
        # the dynamic hold test's scene (one per hand × object; each grasp resets its MjData)
        self.hold = HoldTester(hand, asset.mjcf_model(), cfg.hold, kinematic=self.scene) if cfg.hold.enabled else None

    def close(self) -> None:
        self.renderer.close()

    def view(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(T_cam_obj `(4, 4)`, depth `(H, W) float32`, m) of sample k, drawn by the function that draws
        training samples (`graspbench.views.draw_view`: the same redraw rules and `[dataset.noise]`)."""
        from graspbench.dataset import DatasetError
        from graspbench.views import draw_view

        c = self.sample_cfg
        view, redraws = draw_view(view_rng(self.cfg.seed, self.name, k), self.geom, self.camera, c, self.renderer)
        if view is None:
            raise DatasetError(f"{self.name}: evaluation sample {k}: no view in {c.max_redraws} draws ({redraws}); the "
                               "object may be too large for the camera's field of view")
        return view.T_cam_obj, view.depth

    def depth(self, T_cam_obj) -> np.ndarray:
        return self.renderer.render(np.asarray(T_cam_obj, dtype=np.float64))

    def execute_and_score(self, k: int, T_cam_obj, depth, execution) -> dict[str, Any]:
        """Score one executed grasp (an `graspbench.execution.Execution`) at the object's true pose."""
        from graspbench.evaluation import evaluate_grasp, evaluate_robustness_all
        from graspbench.transforms import invert

        rec: dict[str, Any] = {
            "object": self.name, "sample_index": int(k), "status": execution.status, "reason": execution.reason,
            "valid": False, "avpp_needed": False, "avpp_distance": 0.0, "avpp_freed": True,
            "z_shift": float(execution.z_shift), "force_closure": False, "quality": 0.0, "epsilon": 0.0,
            "robustness": 0.0, "robustness_valid": 0.0, "contacts": 0, "perturbation_collisions": 0, "colliding_links": [],
            "T_cam_obj": np.asarray(T_cam_obj).tolist(),
            "T_cam_pred": None if execution.T_cam_pred is None else np.asarray(execution.T_cam_pred).tolist(),
            "T_cam_gcp": None if execution.T_cam_gcp is None else np.asarray(execution.T_cam_gcp).tolist(),
            "object_pixels": int((depth > 0).sum()), "perturbations": 0,
            # the headline (whose scores the flat keys hold) and every protocol's (JSON keeps no order)
            "protocol": self.cfg.protocol, "protocols": {p: empty_protocol_scores() for p in self.cfg.protocols},
            **hold_fields(None),
        }
        if execution.avpp is not None:
            a = execution.avpp
            rec.update(avpp_needed=bool(a.needed), avpp_distance=float(a.distance), avpp_freed=bool(a.freed))
        if execution.status != "ok":
            return rec
        T_obj_gcp = invert(np.asarray(T_cam_obj)) @ np.asarray(execution.T_cam_gcp)
        ev = evaluate_grasp(self.scene, self.scorer, T_obj_gcp, self.cfg.preshape)
        if ev.closing.initial_collision:
            rec["reason"] = "the hand collides with the object after AVPP: " + ", ".join(ev.closing.colliding_links)
            rec["colliding_links"] = list(ev.closing.colliding_links)
            return rec
        per = rec["protocols"]
        for name, sc in ev.scores.items():
            fc = bool(sc["force_closure"])
            # the simox protocol's quality is Simox's; the epsilon measures' is their Ferrari–Canny epsilon
            per[name].update(force_closure=fc, quality=float(sc["quality"]) if fc else 0.0)
        rec.update(valid=True, force_closure=bool(ev.force_closure), contacts=len(ev.contacts),
                   q=[round(float(x), 6) for x in ev.closing.q],
                   quality=float(ev.simox_quality) if ev.force_closure else 0.0,
                   epsilon=float(ev.epsilon), reason=ev.reason)
        if self.hold is not None:
            rec.update(hold_fields(self.hold.test(T_obj_gcp, ev.closing.q)))
        if self.cfg.perturbations > 0 and ev.contacts:
            robs = evaluate_robustness_all(self.scene, self.scorer, T_obj_gcp, self.cfg.preshape,
                                           n=self.cfg.perturbations, seed=robustness_seed(self.cfg.seed, self.name, k),
                                           nominal=ev)
            for name, rob in robs.items():
                per[name].update(robustness=float(rob.force_closure_rate_all),
                                 robustness_valid=float(rob.force_closure_rate_valid),
                                 perturbation_force_closure=int(rob.n_force_closure))
            head = robs[self.cfg.protocol]
            rec.update(robustness=float(head.force_closure_rate_all),
                       robustness_valid=float(head.force_closure_rate_valid),
                       perturbation_collisions=int(head.n_collision), perturbations=int(head.n_tested))
        elif self.cfg.perturbations == 0:
            rec["robustness"] = rec["robustness_valid"] = float(ev.force_closure)
            for v in per.values():  # no displaced copies: the rate is the nominal decision, either denominator
                v.update(robustness=float(v["force_closure"]), robustness_valid=float(v["force_closure"]))
        return rec


def hold_fields(result) -> dict[str, Any]:
    """The record's hold-test fields of a `graspbench.physics.hold.HoldResult` (None: not tested —
    an invalid or failed sample, or the test off): `held`, `hold_tested`, `hold_position` m,
    `hold_angle` rad, `hold_direction` (the first direction that broke it, or None),
    `hold_penetration` m, `hold_failure` (why the simulation diverged; "" if it ran)."""
    if result is None:
        return {"held": False, "hold_tested": False, "hold_position": None, "hold_angle": None,
                "hold_direction": None, "hold_penetration": None, "hold_failure": ""}
    return {"held": bool(result.held), "hold_tested": True, "hold_position": round(float(result.position), 6),
            "hold_angle": round(float(result.angle), 6), "hold_direction": result.direction,
            "hold_penetration": round(float(result.penetration), 7), "hold_failure": result.failure}


def empty_protocol_scores() -> dict[str, Any]:
    """One protocol's scores of a sample that is not scored (failed, invalid): all 0."""
    return {"force_closure": False, "quality": 0.0, "robustness": 0.0, "robustness_valid": 0.0,
            "perturbation_force_closure": 0}


def wants_z_compensation(method, exec_cfg) -> bool:
    """Z-compensation applies when the task turns it on and the method asks for it."""
    return bool(exec_cfg.z_compensation and getattr(method, "z_compensation", True))


def z_target(method, exec_cfg) -> float:
    """The depth (m) Z-compensation shifts the object pixels' mean to: `[execution] distance` (default
    `[dataset] distance`, 0.42 m: the paper's "desired average distance of 42cm", §III-F) under
    `z_target = "paper"` (the default); under `z_target = "training"` the method's training depth (a
    DCNN's: the mean object-pixel depth of its training images, `graspbench.training_depth`), else
    `distance`."""
    t = getattr(method, "training_depth", None)
    if getattr(exec_cfg, "z_target", "paper") == "training" and t is not None:
        return float(t)
    return float(exec_cfg.distance)


class PredictTimeout(Exception):
    """A `predict` (or `predict_batch`) that did not return within the run's predict_timeout."""


def call_with_timeout(fn: Callable[[], Any], timeout: float | None) -> Any:
    """`fn()`, or PredictTimeout("timed out after N s") when it has not returned within `timeout`
    seconds (None: no limit). The call runs on a daemon thread: Python cannot stop a thread, so a hung
    call is left running and this process is marked hung (`_WORKER["hung"]`): the local pool then
    replaces the worker after its chunk, a Ray worker exits before its next unit (Ray retries that unit
    on a new worker). With one worker (the calling process) the thread ends with the process."""
    if timeout is None:
        return fn()
    import threading

    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the caller
            box["error"] = exc

    t = threading.Thread(target=target, name="graspbench-predict", daemon=True)
    t.start()
    t.join(timeout)
    if t.is_alive():
        _WORKER["hung"] = True
        raise PredictTimeout(timeout_reason(timeout))
    if "error" in box:
        raise box["error"]
    return box.get("value")


def timeout_reason(timeout: float) -> str:
    """The reason recorded for a sample whose predict timed out: "timed out after 120 s"."""
    return f"timed out after {timeout:g} s"


def run_method(method, depth, camera, exec_cfg, polytopes, truth: tuple[str, np.ndarray] | None = None,
               prediction=None, timeout: float | None = None):
    """Z-compensation → method → shift back → AVPP for one image. `prediction`: a pose already
    predicted on the (compensated) image by a batched call, or an Exception it raised. `timeout`:
    seconds the method's call may take (`call_with_timeout`); past it the sample is a failure with
    the reason "timed out after N s"."""
    from graspbench.execution import (Execution, avpp, depth_points, orthonormalize, restore_z, validate_pose,
                                      z_compensate)
    from graspbench.methods.base import GroundTruthMethod

    t0 = time.perf_counter()
    shift = 0.0
    try:
        use_z = wants_z_compensation(method, exec_cfg)
        image = depth
        if use_z:
            image, shift = z_compensate(depth, z_target(method, exec_cfg))
        if prediction is None:
            if isinstance(method, GroundTruthMethod):
                prediction = call_with_timeout(lambda: method.predict_with_truth(image, camera, truth[0], truth[1]),
                                               timeout)
            else:
                prediction = call_with_timeout(lambda: method.predict(image, camera), timeout)
        if isinstance(prediction, BaseException):
            raise prediction
        T = np.asarray(prediction, dtype=np.float64) if prediction is not None else None
    except PredictTimeout as exc:
        return Execution("failed", str(exc), z_shift=shift)
    except Exception as exc:  # the method's fault: recorded, the run goes on
        return Execution("failed", f"the method raised {type(exc).__name__}: {exc}"[:500], z_shift=shift)
    why = validate_pose(T)
    if why:
        return Execution("failed", why, z_shift=shift)
    T = restore_z(orthonormalize(T), shift) if use_z else orthonormalize(T)
    t1 = time.perf_counter()
    result = None
    T_exec = T
    if exec_cfg.avpp:
        P, r = depth_points(depth, camera, exec_cfg.point_size)
        result = avpp(T, P, r, polytopes, step=exec_cfg.step, max_distance=exec_cfg.max_distance)
        T_exec = result.T_cam_gcp
    return Execution("ok", "", T, T_exec, shift, result, t1 - t0, time.perf_counter() - t1)


# ---------------------------------------------------------------------- worker state
_WORKER: dict[str, Any] = {"context": None, "objects": {}, "notify": None, "hung": False}


class _Context:
    """Per-process: the task, the method, the hand and its polytopes (built once per run)."""

    def __init__(self, job: dict[str, Any]):
        from graspbench.execution import ExecutionConfig, HandPolytopes
        from graspbench.hands import load_hand
        from graspbench.methods.registry import load_method
        from graspbench.tasks import load_task

        self.key = job["run_key"]
        if job.get("task_config") is not None:
            # the run's task as given to evaluate (overrides included), not the file re-read
            from graspbench.tasks import Task

            self.task = Task(job.get("task_name") or Path(job["task_path"]).stem, Path(job["task_path"]),
                             job["task_config"])
        else:
            self.task = load_task(job["task_path"])
        self.cfg = EvaluationConfig.for_task(self.task)
        self.exec_cfg = ExecutionConfig.from_section(self.task.config.get("execution"),
                                                     self.task.config["dataset"]["distance"])
        self.method = job.get("method_object") or load_method(job["method"], self.task)
        self.hand = load_hand(self.task.config["hand"])
        self.polytopes = HandPolytopes.from_hand(self.hand, self.cfg.preshape)
        self.camera = self.task.camera()


def _context(job) -> _Context:
    ctx = _WORKER["context"]
    if ctx is None or ctx.key != job["run_key"]:
        _close_objects()
        ctx = _WORKER["context"] = _Context(job)
    return ctx


def _object(ctx: _Context, name: str) -> ObjectEvaluator:
    objs = _WORKER["objects"]
    if name not in objs:
        while len(objs) >= 2:
            objs.pop(next(iter(objs))).close()
        objs[name] = ObjectEvaluator(ctx.task, name, ctx.hand, ctx.polytopes, ctx.cfg)
    return objs[name]


def _close_objects() -> None:
    for o in _WORKER["objects"].values():
        o.close()
    _WORKER["objects"].clear()


def evaluate_chunk(job: dict[str, Any]) -> dict[str, Any]:
    """Evaluate samples [start, stop) of one object (any process). Returns the chunk dict
    `{"key", "object", "start", "stop", "records", "seconds", "predict_timeout", "timed_out",
    "worker_hung"}`: `timed_out` the sample indices whose predict exceeded `job["predict_timeout"]`
    (seconds; None: no limit), `worker_hung` whether a timed-out call is still running in this process.
    `job["exit_if_hung"]` (Ray): a process left hung by an earlier unit exits instead of running this one,
    so that Ray runs it on a fresh worker."""
    from graspbench.execution import z_compensate
    from graspbench.methods.base import GroundTruthMethod

    if job.get("exit_if_hung") and _WORKER.get("hung"):
        os._exit(75)  # a hung predict thread lives on in this process: let the backend replace it
    t0 = time.perf_counter()
    ctx = _context(job)
    ev = _object(ctx, job["object"])
    ks = list(range(job["start"], job["stop"]))
    views = [ev.view(k) for k in ks]
    method = ctx.method
    timeout = job.get("predict_timeout")
    predictions: list[Any] = [None] * len(ks)
    batch_error = None
    if not isinstance(method, GroundTruthMethod) and type(method).predict_batch is not _base_predict_batch():
        # one batched forward pass (the DCNN); a failure falls back to one call per image, and is
        # recorded in the chunk (the run says it once and counts it in provenance.json); a batch that
        # times out fails every sample of the chunk (calling predict per image would hang again)
        try:
            use_z = wants_z_compensation(method, ctx.exec_cfg)
            target = z_target(method, ctx.exec_cfg)
            images = np.stack([z_compensate(d, target)[0] if use_z else d for _, d in views])
            out = np.asarray(call_with_timeout(lambda: method.predict_batch(images, ctx.camera), timeout))
            if out.shape == (len(ks), 4, 4):
                predictions = list(out)
            else:
                batch_error = f"returned an array of shape {out.shape}, expected {(len(ks), 4, 4)}"
        except PredictTimeout as exc:
            predictions = [exc] * len(ks)
        except Exception as exc:  # noqa: BLE001 - the method's fault; per-image calls give each sample its own
            batch_error = f"raised {type(exc).__name__}: {exc}"[:500]
        if batch_error is not None:
            predictions = [None] * len(ks)
            batch_error = f"{type(method).__name__}.predict_batch {batch_error}"
    records = []
    timed_out = []
    notify = _WORKER.get("notify")
    for k, (T_cam_obj, depth), pred in zip(ks, views, predictions):
        ts = time.perf_counter()
        ex = run_method(method, depth, ctx.camera, ctx.exec_cfg, ctx.polytopes, (ev.name, T_cam_obj), pred, timeout)
        if isinstance(pred, PredictTimeout) or (ex.status == "failed" and timeout is not None
                                                and ex.reason == timeout_reason(timeout)):
            timed_out.append(k)
        rec = ev.execute_and_score(k, T_cam_obj, depth, ex)
        rec["seconds"] = round(time.perf_counter() - ts, 4)
        records.append(rec)
        if notify is not None:
            notify(1)
    return {"format_version": FORMAT_VERSION, "key": job["run_key"], "object": job["object"], "start": job["start"],
            "stop": job["stop"], "records": records, "seconds": round(time.perf_counter() - t0, 3),
            "predict_batch_error": batch_error, "predict_timeout": timeout, "timed_out": timed_out,
            "worker_hung": bool(_WORKER.get("hung"))}


def _base_predict_batch():
    from graspbench.methods.base import GraspMethod

    return GraspMethod.predict_batch


def _worker_init(env: dict[str, str], q) -> None:
    os.environ.update(env)
    _WORKER["notify"] = q.put


# ---------------------------------------------------------------------- a run
@dataclass
class EvalProgress:
    """What a progress callback gets: samples on disk (`done`: in finished chunk files, of `total`),
    samples computed by this run (`new`; `running`: those whose chunk is not written yet), and the rate
    of new samples per second since the start."""

    kind: str
    done: int
    total: int
    new: int
    seconds: float
    object: str | None = None
    running: int = 0  # samples computed but not yet on disk (their chunk is not finished)

    @property
    def rate(self) -> float:
        return self.new / self.seconds if self.seconds > 0 else 0.0

    @property
    def seconds_left(self) -> float:
        return (self.total - self.done) / self.rate if self.rate > 0 else float("nan")


@dataclass
class EvalResult:
    folder: Path
    table: dict[str, Any]
    files: dict[str, Path]
    new_samples: int
    kept_samples: int
    seconds: float
    provenance: dict[str, Any] = field(default_factory=dict)
    failures: dict[str, Any] = field(default_factory=dict)  # failure_summary of the run's records
    all_failed: bool = False  # every sample failed: no table1.* written, no leaderboard row


def method_fingerprint(method, objects=()) -> str:
    """What identifies a method's behaviour across machines: its description, a DCNN's parameter
    file digest, and the digests of what it reads per evaluation object (`method.input_digests(objects)`
    where it has one: the oracle's grasp databases)."""
    desc = dict(method.describe())
    if hasattr(method, "input_digests") and objects:
        desc["inputs"] = method.input_digests(list(objects))
    ckpt = getattr(method, "checkpoint_dir", None)
    if ckpt is not None:
        params = Path(ckpt) / "params.msgpack"
        desc.pop("checkpoint", None)
        if params.is_file():
            desc["params_sha256"] = hashlib.sha256(params.read_bytes()).hexdigest()
    return hashlib.sha256(json.dumps(desc, sort_keys=True, default=str).encode()).hexdigest()[:16]


#: The modules (paths relative to the package) whose code computes a chunk's records: drawing the
#: view (and its seeding: dataset/base.py's object_key), the hand and object models, closing, contacts,
#: scoring, Z-compensation (training_depth.py: the DCNN's target depth) and AVPP, the oracle's grasp
#: selection (dataset/labels.py, Φ from dataset/sampling.py). Their source text is part of every
#: evaluation key (`code_version`), with the scoring functions of this module (CHUNK_FUNCTIONS) and
#: the source of the method's classes. Every other module an evaluation imports is in CODE_EXCLUDED
#: with its reason (tests/test_code_version.py checks both lists against a real evaluation's imports).
CODE_MODULES = ("views.py", "render.py", "transforms.py", "evaluation.py", "execution.py", "planner.py",
                "training_depth.py", "dataset/__init__.py", "dataset/base.py", "dataset/labels.py",
                "dataset/sampling.py", "sim/*.py", "quality/*.py", "hands/*.py", "physics/hold.py", "objects/asset.py",
                "objects/decompose.py", "objects/mesh.py", "objects/mjcf.py", "objects/procedural.py",
                "objects/spec.py", "objects/ycb.py")
#: Modules outside the code version, each with why its code cannot change a record.
CODE_EXCLUDED = {
    "__init__.py": "the package's version string; nothing computed",
    "__main__.py": "the `python -m graspbench` entry point: calls the command line",
    "benchmark.py": "hashed by function: CHUNK_FUNCTIONS (view streams, ObjectEvaluator, run_method, "
                    "evaluate_chunk) are in the code version; the rest orchestrates chunks, folders and tables",
    "errors.py": "exception classes: their messages never enter a record's numbers",
    "io.py": "atomic writes, JSON encoding and array digests of the files the stages write",
    "paths.py": "where the folders are (GRASPBENCH_* variables); a record holds no path",
    "parallel.py": "the local process pool; records are identical for any number of workers (test_backends)",
    "workunits.py": "the backends that run chunks (local pool, Ray); records are identical on either (test_backends)",
    "tasks.py": "parses and checks task files; the task's values enter the evaluation key as data (its sections)",
    "evaluation_config.py": "the [evaluation] section's schema: its parsed values enter the evaluation key as data",
    "run_identity.py": "where a run writes (<task> or <task>~<hash12>): decides folders, computes no record",
    "grasp_db.py": "reads grasp databases; the oracle's inputs enter its fingerprint by content (input_digests)",
    "methods/__init__.py": "re-exports the method classes; a method's own source is hashed through its classes",
    "methods/registry.py": "builds a method from its spec; the method's classes and description are hashed "
                           "(code_version, method_fingerprint)",
    "objects/registry.py": "finds object folders and their content hashes, which enter the evaluation key as data",
    "objects/check.py": "checks a new object folder (objects add); evaluation loads checked assets only",
    "objects/__init__.py": "re-exports of the object modules",
    "dataset/shards.py": "the dataset's shard files: an evaluation renders its own views and reads no dataset",
    "dataset/build.py": "building datasets: an evaluation reads no dataset",
    "dataset/reader.py": "reading datasets (the DCNN's training depth comes from its checkpoint's record)",
    "dataset/draw.py": "a picture of a dataset sample",
    "model/__init__.py": "re-exports of the model package",
    "model/loss.py": "the training loss: the trained parameters are hashed (params_sha256), not how they were made",
    "model/sources.py": "training data sources: the trained parameters are hashed, not how they were made",
    "model/train.py": "training: the trained parameters are hashed (params_sha256), not how they were made",
    "model/state.py": "the training state: the trained parameters are hashed, not how they were made",
    "report.py": "tables from finished records (aggregation, Markdown, CSV): computes no record",
    "leaderboard.py": "the leaderboard from finished tables",
    "site.py": "the browsable report from finished tables",
    "site_check.py": "checks the built report",
    "viz.py": "figure helpers for pictures",
    "example_grasps.py": "examples.png from finished records",
    "robustness_curve.py": "re-executes finished records for a curve; writes no chunk",
    "pipeline.py": "the plan → dataset → train chain of commands",
    "verify.py": "re-evaluates recorded samples with evaluate_chunk; writes no chunk",
    "cli/*.py": "the command line: parses arguments and prints",
    "physics/__init__.py": "re-exports of the physics package",
    "physics/agreement.py": "ROC AUC of finished records' scores against their hold results: computes no record",
    "paired.py": "the paired comparison of two finished runs' samples",
    "candidates.py": "hashed with the method that uses it (ScorerMethod.code_modules)",
    "model/scorer.py": "hashed with the method that uses it (ScorerMethod.code_modules)",
    "model/targets.py": "the multi-hypothesis head's training labels: the trained parameters are hashed",
    "scorer_dataset.py": "the scorer's training data: the trained parameters are hashed",
}
CHUNK_FUNCTIONS = ("view_rng", "robustness_seed", "ObjectEvaluator", "hold_fields", "empty_protocol_scores",
                   "wants_z_compensation", "z_target", "call_with_timeout", "timeout_reason", "run_method",
                   "evaluate_chunk")
#: The DCNN's inference code (graspbench.methods.dcnn loads it), hashed with its method.
DCNN_MODULES = ("model/config.py", "model/dcnn.py", "model/infer.py", "model/checkpoint.py", "model/hypotheses.py")


def _read_source(path: Path) -> bytes:
    """The bytes of one source file hashed into the code version (tests monkeypatch it)."""
    return path.read_bytes()


def code_version(method=None) -> str:
    """SHA-256 (hex, 16 digits) over the source of everything that computes a chunk's records:
    CODE_MODULES, the CHUNK_FUNCTIONS of this module, and the method's code (the source files of the
    classes it is made of below `GraspMethod`, the DCNN's inference modules). Editing any of them
    changes every evaluation key, so chunks computed by other code are recomputed."""
    import inspect

    pkg = Path(__file__).resolve().parent
    files: list[Path] = []
    # a method may name further modules its predictions depend on (`code_modules`, package-relative)
    extra = tuple(getattr(method, "code_modules", ())) if method is not None else ()
    for pattern in CODE_MODULES + (DCNN_MODULES if method is not None and hasattr(method, "predictor") else ()) + extra:
        files += sorted(pkg.glob(pattern))
    for cls in type(method).__mro__ if method is not None else ():
        if cls.__module__ in ("builtins", "abc"):
            continue
        try:
            files.append(Path(inspect.getsourcefile(cls)).resolve())
        except (TypeError, OSError):  # defined interactively: its name and module stand for it
            pass
    h = hashlib.sha256()
    for f in dict.fromkeys(files):
        h.update(str(f.relative_to(pkg) if f.is_relative_to(pkg) else f.name).encode())
        h.update(_read_source(f))
    module = globals()
    for name in CHUNK_FUNCTIONS:
        h.update(inspect.getsource(module[name]).encode())
    if method is not None:
        h.update(f"{type(method).__module__}.{type(method).__qualname__}".encode())
    return h.hexdigest()[:16]


def evaluation_key(task, method_spec: str, fingerprint: str, code: str | None = None) -> str:
    """What a chunk's records depend on: the task sections the protocol reads, the hand's content hash
    (manifest, model, meshes: `graspbench.hands.registry.hand_hash`), every evaluation object's
    content hash (`object.toml` and mesh file: `graspbench.objects.registry.content_hash`), the
    method, its fingerprint,
    the values of every quality protocol scored (a preset's change invalidates), and the code that
    computes them (`code_version`). Chunks written under another key are recomputed."""
    from graspbench.hands.registry import hand_hash_of
    from graspbench.objects.registry import content_hashes
    from graspbench.tasks import canonical_json

    c = task.config
    ecfg = EvaluationConfig.for_task(task)
    protocols = [p.to_dict() for p in ecfg.quality_protocols()]
    part = {"hand": c["hand"], "hand_hash": hand_hash_of(c["hand"]), "eval": c["objects"]["eval"], "camera": c["camera"], "dataset": c["dataset"],
            "planner": c["planner"], "evaluation": {k: v for k, v in (c.get("evaluation") or {}).items()
                                                    if k not in ("bootstrap", "examples", *NOT_RESULT_KEYS)},
            "execution": c.get("execution") or {}, "method": method_spec, "fingerprint": fingerprint,
            "format": FORMAT_VERSION, "protocols": protocols, "hold": ecfg.hold.to_dict(), "code": code or code_version(),
            "objects": content_hashes(c["objects"]["eval"])}
    return hashlib.sha256(canonical_json(part).encode()).hexdigest()[:24]


def work_dir(task_name: str, slug: str) -> Path:
    return paths.data_dir() / "evaluations" / task_name / slug


def results_folder(task_name: str, slug: str) -> Path:
    return paths.results_dir() / task_name / slug


def chunk_path(folder: Path, obj: str, start: int) -> Path:
    return folder / "chunks" / f"{obj}-{start:04d}.json"


def read_chunk(path: Path, key: str, predict_timeout: float | None = None) -> dict[str, Any] | None:
    """A finished chunk of this run, or None (missing, corrupt, or from another configuration).

    The predict timeout is not part of the key (it changes no record of a method that answers in
    time): a chunk whose samples all answered is kept whatever the timeout; one with timed-out samples
    is kept only when this run's `predict_timeout` is no longer than the one it ran under (a longer
    limit might let them answer, so they are recomputed)."""
    try:
        c = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(c, dict) or c.get("key") != key or len(c.get("records", [])) != c.get("stop", 0) - c.get("start", 0):
        return None
    if c.get("timed_out"):
        was = c.get("predict_timeout")
        if predict_timeout is None or (was is not None and predict_timeout > float(was)):
            return None
    return c


def git_commit() -> str:
    try:
        root = Path(__file__).resolve().parent.parent
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10).stdout.strip()
        # "+dirty": tracked code or configuration differs from the commit (results/ does not count)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":!results"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return (sha or "unknown") + ("+dirty" if dirty else "")
    except Exception:
        return "unknown"


def versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for pkg in ("graspbench", "mujoco", "numpy", "scipy", "jax", "flax", "trimesh", "coacd"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            pass
    return out


def evaluate(task, method_spec: str = "dcnn", *, workers: int | None = None, method=None,
             progress: Callable[[EvalProgress], None] | None = None, max_chunks: int | None = None,
             command: str | None = None, write_results: bool = True, backend=None,
             predict_timeout: float | None = None) -> EvalResult:
    """Run (or resume) the evaluation of `method_spec` on `task`; write the results folder.

    Where: `results/<run>/<method>/` and `data/evaluations/<run>/<method>/` with <run> the task's
    name when `task` is its task file as written, else "<task>~<hash12>" (`run_identity`: a subset of
    objects, other samples or copies never write into the task's folders). `write_results=False`:
    nothing under the results folder changes (the chunks are still kept for resuming).

    `method`: an already built GraspMethod instead of loading `method_spec` (tests; used in-process
    only on the local backend: workers=1; on Ray it is pickled and sent to the workers). `max_chunks`:
    stop after that many new chunks (tests of resumption; the table is then not written and `table`
    is empty). `backend`: where chunks run — "local" (default: `workers` processes), "ray", or a
    `graspbench.workunits.Backend` (e.g. a RayBackend with an address); connected before anything is
    written, so an unreachable cluster leaves no output. `predict_timeout`: seconds (default: the
    task's [evaluation] predict_timeout, 120 s).

    When every sample failed, the table is computed (`table`) but table1.* is not written (an old one
    there is removed, so the leaderboard has no row for it) and `all_failed` is set; samples.csv and
    provenance.json say why."""
    from graspbench.methods.registry import load_method, method_slug
    from graspbench.workunits import make_backend

    t0 = time.perf_counter()
    cfg = EvaluationConfig.for_task(task)
    if predict_timeout is not None:
        if not (isinstance(predict_timeout, (int, float)) and 0 < predict_timeout < float("inf")):
            raise EvaluationError(f"--predict-timeout must be a number of seconds > 0, got {predict_timeout!r}")
        cfg = replace(cfg, predict_timeout=float(predict_timeout))
    slug = method_slug(method_spec)
    method = method or load_method(method_spec, task)
    fp = method_fingerprint(method, task.config["objects"]["eval"])
    code = code_version(method)
    key = evaluation_key(task, method_spec, fp, code)
    ident = run_identity(task)
    folder = results_folder(ident.name, slug)
    work = work_dir(ident.name, slug)
    workers = max(1, int(workers)) if workers is not None else max(1, min(os.cpu_count() or 1, 8))
    be = make_backend(backend, workers)
    if be.name != "local":
        be.start()  # an unreachable cluster fails here, before any folder is made
        workers = be.workers
    try:
        with folder_lock(work), (folder_lock(folder) if write_results else _no_lock()):
            return _evaluate_locked(task, method_spec, method, cfg, key, fp, folder, work, workers, progress,
                                    max_chunks, command, write_results, t0, be, ident)
    except LockedError as exc:
        raise EvaluationError(f"{exc}; wait for it to finish (two runs on one results folder would corrupt it)") from exc
    finally:
        if be is not backend:  # made here from a name: a Ray cluster started for this call stops with it
            be.close()


class _no_lock:
    """A context manager that does nothing (write_results=False: the results folder is not touched)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass


def failure_summary(records: list[dict[str, Any]], top: int = 3) -> dict[str, Any]:
    """`{"failed": n, "samples": N, "reasons": [[reason, count], ...]}`: the samples whose method
    failed (status "failed": raised, NaN, not a rotation, timed out) and the `top` commonest reasons."""
    from collections import Counter

    failed = [r for r in records if r.get("status") != "ok"]
    reasons = Counter(str(r.get("reason") or "?")[:200] for r in failed)
    return {"failed": len(failed), "samples": len(records),
            "reasons": [[why, n] for why, n in sorted(reasons.items(), key=lambda x: (-x[1], x[0]))[:top]]}


def _evaluate_locked(task, method_spec, method, cfg, key, fp, folder, work, workers, progress, max_chunks, command,
                     write_results, t0, be=None, ident=None) -> EvalResult:
    from graspbench.hands.registry import hand_hash_of

    ident = ident or run_identity(task)
    objects = list(task.config["objects"]["eval"])
    plan = [(o, s, min(s + cfg.chunk_size, cfg.samples_per_object))
            for o in objects for s in range(0, cfg.samples_per_object, cfg.chunk_size)]
    chunks: dict[tuple[str, int], dict[str, Any]] = {}
    todo = []
    for o, s, e in plan:
        c = read_chunk(chunk_path(work, o, s), key, cfg.predict_timeout)
        if c is not None and c["stop"] == e:
            chunks[(o, s)] = c
        else:
            todo.append((o, s, e))
    for stray in (work / "chunks").glob(".*.tmp") if (work / "chunks").is_dir() else []:
        stray.unlink(missing_ok=True)
    total = len(objects) * cfg.samples_per_object
    kept = sum(len(c["records"]) for c in chunks.values())
    # done: samples on disk (chunk files); new: samples computed by this run so far (workers report
    # them as they go, before their chunk is written); running: of those, not on disk yet
    state = {"done": kept, "new": 0, "running": 0}
    t_start = time.perf_counter()

    def emit(kind: str, obj: str | None = None) -> None:
        if progress:
            progress(EvalProgress(kind, state["done"], total, state["new"], time.perf_counter() - t_start, obj,
                                  max(0, state["running"])))

    if max_chunks is not None:
        todo = todo[: max(0, int(max_chunks))]
    run_key = key
    jobs = [{"run_key": run_key, "task_path": str(task.path), "task_name": task.name, "task_config": task.config,
             "method": method_spec, "object": o, "start": s, "stop": e, "predict_timeout": cfg.predict_timeout}
            for o, s, e in todo]

    said: list[str] = []

    def finished(c: dict[str, Any]) -> None:
        atomic_write_json(chunk_path(work, c["object"], c["start"]), c)
        chunks[(c["object"], c["start"])] = c
        n = len(c["records"])
        state["done"] += n
        state["running"] -= n
        if c.get("predict_batch_error") and not said:  # once per run: the count is in provenance.json
            said.append(c["predict_batch_error"])
            import warnings

            warnings.warn(f"method {method_spec!r}: {c['predict_batch_error']} (chunk {c['object']} {c['start']}…"
                          f"{c['stop'] - 1}); falling back to one predict call per image for every chunk where it "
                          "fails (counted in provenance.json: predict_batch_failures)", RuntimeWarning, stacklevel=2)
        emit("chunk", c["object"])

    def counted(n: int) -> None:
        state["new"] += n
        state["running"] += n

    emit("start")
    local = be is None or be.name == "local"
    in_process = local and (workers == 1 or len(jobs) <= 1)
    if jobs and in_process:
        from graspbench.render import select_backend

        select_backend()

        def notify(n: int) -> None:
            counted(n)
            emit("sample")

        _WORKER["notify"] = notify
        try:
            _WORKER["context"] = None
            for job in jobs:
                finished(evaluate_chunk({**job, "method_object": method}))
        finally:
            _WORKER["notify"] = None
            _close_objects()
            _WORKER["context"] = None
    elif jobs and local:
        _run_pool(jobs, workers, counted, finished, emit)
    elif jobs:
        _run_units(be, jobs, task, method, counted, finished, emit)
    complete = len(chunks) == len(plan)
    if not complete or not write_results:
        return EvalResult(folder, {}, {}, state["new"], kept, time.perf_counter() - t0)
    records = [r for o, s, _ in plan for r in chunks[(o, s)]["records"]]
    compute = sum(c.get("seconds", 0.0) for c in chunks.values())
    failures = failure_summary(records)
    timed_out = sum(len(c.get("timed_out") or []) for c in chunks.values())
    meta = {
        "task": ident.name, "task_name": task.name, "task_file": _rel(task.path), "task_hash": task.hash,
        "as_written": ident.as_written, "differs_from_task_file": list(ident.differences),
        "objects": list(objects), "n_objects": len(objects), "method": method_spec,
        "method_name": method_label(method, method_spec),
        "hand": task.config["hand"], "hand_hash": hand_hash_of(task.config["hand"]),
        "method_description": _portable(method.describe()), "method_fingerprint": fp, "evaluation_key": key,
        "code_version": code_version(method),
        "samples_per_object": cfg.samples_per_object, "perturbations": cfg.perturbations, "seed": cfg.seed,
        "protocol": cfg.protocol, "protocols": [p.to_dict() for p in cfg.quality_protocols()],
        "hold": cfg.hold.to_dict() | {"gains": _hold_gains(task) if cfg.hold.enabled else None},
        "execution": task.config.get("execution") or {},
        "z_compensation": {"on": wants_z_compensation(method, _exec_config(task)),
                           "target_m": z_target(method, _exec_config(task)),
                           "from": ("the method's training depth" if _exec_config(task).z_target == "training"
                                    and getattr(method, "training_depth", None) is not None
                                    else "[execution] distance (the paper's 42 cm)")},
        "commit": git_commit(), "versions": versions(),
        "command": command or run_command(task, method_spec, ident),
        "predict_batch_failures": sum(1 for c in chunks.values() if c.get("predict_batch_error")),
        "predict_batch_error": next((c["predict_batch_error"] for c in chunks.values() if c.get("predict_batch_error")),
                                    None),
        "predict_timeout": cfg.predict_timeout, "timed_out_samples": timed_out,
        "failed_samples": failures["failed"], "failure_reasons": failures["reasons"],
        "all_failed": bool(records) and failures["failed"] == len(records),
        "chunks": len(chunks),
        "seconds": round(compute, 1), "wall_seconds_this_run": round(time.perf_counter() - t0, 1),
        "workers": workers, "backend": be.name if be is not None else "local",
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "date": time.strftime("%Y-%m-%d"),
    }
    files = write_results_folder(folder, records, objects, cfg, meta, task)
    return EvalResult(folder, files.pop("_table"), files, state["new"], kept, time.perf_counter() - t0, meta,
                      failures, meta["all_failed"])


def _hold_gains(task) -> dict[str, Any]:
    import warnings

    from graspbench.hands import load_hand
    from graspbench.physics.hold import hand_hold_gains

    with warnings.catch_warnings():  # said by the workers already; the source is recorded here
        warnings.simplefilter("ignore")
        return hand_hold_gains(load_hand(task.config["hand"])).to_dict()


def method_label(method, method_spec: str) -> str:
    """The name a run is shown under (table titles, leaderboard; recorded as `method_name`): a plug-in's
    (`package.module:Class`) `name` attribute — its class's own, else the class name, as
    `load_method` sets it — and the spec of a built-in (`dcnn`, `dcnn:CHECKPOINT`, `oracle`, ...)."""
    from graspbench.methods.registry import BUILTIN

    name = getattr(method, "name", None)
    if ":" in method_spec and not method_spec.startswith("dcnn:") and method_spec not in BUILTIN \
            and isinstance(name, str) and name.strip():
        return name.strip()
    return method_spec


def run_command(task, method_spec: str, ident: RunIdentity | None = None) -> str | None:
    """The `python -m graspbench run` command line that reproduces a run of `method_spec` on `task`:
    `--objects` for a subset of the evaluation objects; None when the run differs from its task file
    in anything else (made through the Python API with overrides: no command reproduces it)."""
    ident = ident or run_identity(task)
    extra = ""
    if not ident.as_written:
        if set(ident.differences) != {"objects.eval"}:
            return None
        extra = " --objects " + " ".join(ident.objects)
    base, _, hand = task.name.partition("@")
    where = base
    if task.path.resolve() != (paths.tasks_dir() / f"{base}.toml").resolve():
        where = _rel(task.path)  # a task file elsewhere: its path
    return (f"python -m graspbench run --task {where}" + (f" --hand {hand}" if hand else "") + extra
            + f" --method {method_spec}")


def _exec_config(task):
    from graspbench.execution import ExecutionConfig

    return ExecutionConfig.from_section(task.config.get("execution"), task.config["dataset"]["distance"])


def _portable(desc: dict[str, Any]) -> dict[str, Any]:
    """A method description with paths inside the repository made relative to it."""
    return {k: (_rel(v) if isinstance(v, str) and os.path.isabs(v) else v) for k, v in desc.items()}


def _rel(p) -> str:
    try:
        return str(Path(p).resolve().relative_to(paths.REPO_ROOT))
    except Exception:
        return str(p)


def write_results_folder(folder: Path, records: list[dict], objects: list[str], cfg: EvaluationConfig, meta: dict,
                         task) -> dict[str, Any]:
    """table1.md/.csv/.json (with the paired comparison against the task folder's `centroid` run),
    samples.csv, agreement.json/.md (with the hold test), provenance.json and examples.png; then the
    leaderboard. With `meta["all_failed"]`: only samples.csv and provenance.json (table1.* and
    examples.png removed)."""
    from graspbench import report

    table = report.aggregate(records, seed=cfg.seed, n_boot=cfg.bootstrap, objects=objects, protocols=cfg.protocols)
    from graspbench.paired import against_baseline

    paired = against_baseline(records, folder.parent, folder.name, seed=cfg.seed, n_boot=cfg.bootstrap)
    if paired is not None:  # the same views scored by the baseline (centroid) run of this task folder
        table["paired"] = paired
    title = f"Table I — task `{meta['task']}`, method `{meta.get('method_name') or meta['method']}`"
    files: dict[str, Any] = {}
    if meta.get("all_failed"):
        # every sample failed: no table, and no stale one from an earlier run either (no leaderboard row)
        for name in ("table1.json", "table1.csv", "table1.md", "examples.png"):
            (folder / name).unlink(missing_ok=True)
        files["samples"] = write_samples_csv(folder / "samples.csv", records, cfg.protocols)
        atomic_write_json(folder / "provenance.json", meta)
        files["provenance"] = folder / "provenance.json"
        _rebuild_leaderboard()
        files["_table"] = table
        return files
    files.update(report.write_table(folder, table, title=title, meta=meta))
    files["samples"] = write_samples_csv(folder / "samples.csv", records, cfg.protocols)
    if cfg.hold.enabled:  # how well each analytic score predicts the hold test (graspbench.physics.agreement)
        from graspbench.physics.agreement import write_agreement

        files.update(write_agreement(folder, records, n_boot=cfg.bootstrap, seed=cfg.seed, hand=meta.get("hand"),
                                     headline=cfg.protocol))
    atomic_write_json(folder / "provenance.json", meta)
    files["provenance"] = folder / "provenance.json"
    try:
        files["examples"] = _examples(folder, records, task, cfg)
    except Exception as exc:  # a picture must never cost the table
        import warnings

        warnings.warn(f"{folder}: examples.png not drawn: {type(exc).__name__}: {exc}")
    _rebuild_leaderboard()
    files["_table"] = table
    return files


def _rebuild_leaderboard() -> None:
    from graspbench import leaderboard

    try:
        leaderboard.rebuild()
    except Exception as exc:
        import warnings

        warnings.warn(f"leaderboard not rebuilt: {type(exc).__name__}: {exc}")


SAMPLE_COLUMNS = ("object", "sample_index", "status", "valid", "avpp_needed", "avpp_distance", "z_shift",
                  "force_closure", "robustness", "robustness_valid", "quality", "epsilon", "contacts", "perturbations",
                  "perturbation_collisions", "object_pixels", "seconds", "reason", "held", "hold_tested",
                  "hold_position", "hold_angle", "hold_direction", "hold_penetration", "hold_failure")
# per protocol P, after SAMPLE_COLUMNS: P:force_closure, P:quality, P:robustness, P:robustness_valid, ...
PROTOCOL_SAMPLE_COLUMNS = ("force_closure", "quality", "robustness", "robustness_valid", "perturbation_force_closure")


def write_samples_csv(path: Path, records: list[dict], protocols: tuple[str, ...] | None = None) -> Path:
    """One row per evaluated sample (the grasp poses stay in the work folder's chunk files): the flat
    columns (the headline protocol's scores), then every protocol's as `<protocol>:<field>`."""
    import csv
    import io

    protocols = tuple(protocols if protocols is not None else (records[0].get("protocols") or {}) if records else ())
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(list(SAMPLE_COLUMNS) + [f"{p}:{c}" for p in protocols for c in PROTOCOL_SAMPLE_COLUMNS])

    def cell(v):
        return f"{v:.6g}" if isinstance(v, float) else v

    for r in records:
        per = r.get("protocols") or {}
        w.writerow([cell(r.get(c, "")) for c in SAMPLE_COLUMNS]
                   + [cell(per.get(p, {}).get(c, "")) for p in protocols for c in PROTOCOL_SAMPLE_COLUMNS])
    return atomic_write_text(path, buf.getvalue())


def _examples(folder: Path, records: list[dict], task, cfg: EvaluationConfig) -> Path:
    from graspbench import example_grasps

    cache: dict[str, Any] = {}

    def depth_of(rec: dict) -> np.ndarray:
        from graspbench.dataset import ObjectGeometry
        from graspbench.render import DepthRenderer

        if rec["object"] not in cache:
            g = ObjectGeometry.load(rec["object"])
            cache[rec["object"]] = DepthRenderer.for_mesh(g.vertices, g.faces, task.camera(), name=g.name)
        return cache[rec["object"]].render(np.asarray(rec["T_cam_obj"]))

    try:
        from graspbench.hands import load_hand

        return example_grasps.draw_examples(
            records, folder / "examples.png", camera=task.camera(), depth_of=depth_of, per_object=cfg.examples,
            hand_axis=load_hand(task.config["hand"]).approach_axis,  # the arrow is the hand's approach
            scene_image_of=example_grasps.scene_image_from_record(task.config["hand"]))
    finally:
        for r in cache.values():
            r.close()


def redraw_examples(folder: Path) -> Path:
    """Redraw the examples.png of the finished run in `folder` (results/<task>/<method>/) from its
    evaluation chunks, without evaluating anything: the picture's code (graspbench.example_grasps,
    graspbench.viz) is outside the evaluation key, so a change to it leaves the records valid and only
    the picture old. The run's own objects (its table1.json) and samples per object (its provenance)
    are read back, under the results folder's lock (a run writing it is an error naming it). Raises
    EvaluationError, naming the folder and what is wrong, when the task file changed since the run or
    any of the run's chunks (data/evaluations/<task>/<method>/, under its evaluation key) is not here;
    the picture is then left as it is."""
    from graspbench.tasks import load_task

    folder = Path(folder)
    try:
        meta = json.loads((folder / "provenance.json").read_text())
        key, task_name = meta["evaluation_key"], meta["task"]
        if meta.get("all_failed"):
            raise EvaluationError(f"{folder}: every sample of this run failed; it has no examples.png to draw")
        objects = [row["object"] for row in json.loads((folder / "table1.json").read_text())["table"]["objects"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise EvaluationError(f"{folder}: no finished run here (provenance.json, table1.json: "
                              f"{type(exc).__name__}: {exc})") from exc
    task = load_task(task_name)
    if meta.get("task_hash") not in (None, task.hash):
        raise EvaluationError(f"{folder}: recorded with task {task_name!r} of hash {meta['task_hash'][:12]}, its file "
                              f"({task.path}) now hashes {task.hash[:12]}: its views cannot be drawn from it")
    cfg = EvaluationConfig.for_task(task)
    per_object = int(meta.get("samples_per_object", cfg.samples_per_object))
    work = work_dir(folder.parent.name, folder.name)
    records: list[dict] = []
    missing = []
    for o in objects:
        for s in range(0, per_object, cfg.chunk_size):
            c = read_chunk(chunk_path(work, o, s), key, cfg.predict_timeout)
            if c is None:
                missing.append(chunk_path(work, o, s).name)
            else:
                records += c["records"]
    if missing or not records:
        raise EvaluationError(
            f"{folder}: {len(missing)} of its evaluation chunks under key {key} are not in {work / 'chunks'}"
            + (f" (first: {missing[0]})" if missing else "") + "; they are on the machine that ran it, or `"
            + str(meta.get("command") or f"python -m graspbench run --task {task_name}") + "` recomputes them")
    try:
        with folder_lock(folder):
            return _examples(folder, records, task, cfg)
    except LockedError as exc:
        raise EvaluationError(f"{exc}; a run is writing this folder: redraw its picture after it") from exc


def _run_pool(jobs, workers: int, counted, finished, emit) -> None:
    """The chunks on `workers` local processes; a worker left hung by a timed-out predict is replaced
    after its chunk (`worker_hung`)."""
    from graspbench.parallel import run_pool
    from graspbench.render import select_backend

    run_pool(evaluate_chunk, jobs, workers, select_backend(), _worker_init, finished, counted, lambda: emit("sample"),
             replace=lambda c: bool(c.get("worker_hung")))


def _run_units(be, jobs, task, method, counted, finished, emit) -> None:
    """The chunks on a remote backend (Ray): the hand, the evaluation objects (asset folders and
    convex decompositions) and the method (pickled once, what `evaluate` loaded) travel with the units;
    workers write nothing, `finished` writes each chunk here."""
    from graspbench.render import backend_env, select_backend
    from graspbench.workunits import Shipment, check_picklable, ship_hand, ship_objects

    objects = list(dict.fromkeys(j["object"] for j in jobs))
    _preload_method(method, objects)
    check_picklable(method, f"method {jobs[0]['method']!r} ({type(method).__name__})")
    ship = Shipment(shared={"method_object": method})
    ship_hand(ship, task.config["hand"])
    ship_objects(ship, objects)
    jobs = [{**j, "exit_if_hung": True} for j in jobs]  # a worker a timed-out predict left hung exits (Ray retries)
    be.map(evaluate_chunk, jobs, finished=finished, counted=counted, count=lambda c: len(c["records"]),
           tick=lambda: emit("sample"), env=backend_env(select_backend()), ship=ship)


def _preload_method(method, objects) -> None:
    """Data a method reads lazily from this machine's folders, read here so that it travels with it
    (the oracle's grasp databases; a missing one stays missing and fails on the worker)."""
    poses = getattr(method, "poses", None)
    if callable(poses) and hasattr(method, "_poses"):
        for o in objects:
            try:
                poses(o)
            except Exception:  # noqa: BLE001 - recorded per sample by the worker, as locally
                pass
