"""`python -m graspbench run`: every stage a task and method need, in order, each resuming.

The stages are hand check → object preparation → planning → dataset → training → evaluation. A DCNN
with a checkpoint (the task's [evaluation] checkpoint, one trained here, or the shipped one) needs no
planning, dataset or training; the oracle needs the evaluation objects' grasp databases.

Before any stage: the task's hand is loaded (a broken hand folder stops the run here with its error;
other hands' folders are never read) and the method is checked (a `dcnn` with no model for the
task's hand stops here, saying which model is missing and how to train one).
"""

from __future__ import annotations

import sys
import time


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def stage_hands(task) -> str:
    """Load the task's hand (only it: a broken folder of another hand cannot stop this run) and close
    it around a 70 mm ball: the closing machinery works here."""
    import numpy as np

    from graspbench.hands.registry import hand_hash, require_hand
    from graspbench.sim import HandScene, close_hand, primitive_object
    from graspbench.transforms import make_pose

    lines = []
    for name in [task.config["hand"]]:
        hand = require_hand(name)
        centre = hand.power_grasp_center or tuple(hand.site_pose_in_base(hand.gcp_site)[:3, 3])
        scene = HandScene(hand, primitive_object("sphere", [0.035], name="ball"))
        scene.set_base_pose(make_pose(t=-np.asarray(centre)))
        r = close_hand(scene)
        lines.append(f"{name} (hash {hand_hash(hand)}): {len(hand.joints)} joints, 70 mm ball -> "
                     f"{len(r.contacts)} contacts ({', '.join(sorted(r.touching_actors))})")
    return "; ".join(lines)


def stage_objects(workers: int | None, names: list[str] | None = None) -> str:
    """Check and decompose the objects a run needs (default: every shipped object; cached: seconds
    when nothing changed)."""
    from graspbench.errors import GraspbenchError
    from graspbench.objects import check_many, list_specs

    names = names or [s.name for s in list_specs()]
    t0 = time.perf_counter()

    def progress(done: int, total: int, result) -> None:
        rate = done / max(time.perf_counter() - t0, 1e-9)
        _log(f"  objects {done}/{total} ({rate:.1f}/s, ~{(total - done) / rate:.0f} s left): "
             f"{result.name} {'ok' if result.ok else 'FAILED'}")

    results = check_many(names, workers=workers, progress=progress)
    failed = [r for r in results if not r.ok]
    if failed:
        raise GraspbenchError("objects failed their checks: " + "; ".join(f"{r.name}: {r.error}" for r in failed))
    hulls = sum(int((r.report or {}).get("hulls", 0) or 0) for r in results)
    return f"{len(results)} objects checked and decomposed ({hulls} convex hulls)"


def stage_plan(task, workers: int | None, objects: list[str] | None = None, backend=None) -> str:
    """Fill the grasp databases of `objects` (default: every object the task uses, training and
    evaluation; resumes, seconds when already complete): the dataset's labels and the oracle read them."""
    from graspbench.planner import plan_objects
    from graspbench.tasks import planner_config

    cfg = task.config
    objects = objects or list(dict.fromkeys(list(cfg["objects"]["train"]) + list(cfg["objects"]["eval"])))
    planner = planner_config(cfg["planner"])
    last = [0.0]

    def progress(ev) -> None:
        now = time.perf_counter()
        if ev.kind == "done" or now - last[0] > 5:
            last[0] = now
            rate = ev.accepted_total / max(ev.wall_seconds, 1e-9)
            left = (ev.target_total - ev.accepted_total) / rate if rate > 0 else float("nan")
            _log(f"  plan: objects {ev.objects_done}/{ev.objects_total}, grasps {ev.accepted_total}/{ev.target_total} "
                 f"({rate:.0f}/s, ~{left:.0f} s left); {ev.object}: {ev.accepted}/{ev.target}")

    results = plan_objects(objects, hand=cfg["hand"], config=planner, seed=int(cfg["planner"].get("seed", 0)),
                           workers=workers, progress=progress, backend=backend)
    short = [r for r in results if r.accepted < planner.grasps]
    total = sum(r.accepted for r in results)
    note = "; ".join(f"{r.object}: {r.accepted} ({r.message})" for r in short)
    return f"{total} grasps for {len(results)} objects" + (f"; short: {note}" if short else "")


def stage_dataset(task, workers: int | None, backend=None) -> str:
    """Render the task's training samples (resumes; seconds when already complete)."""
    from graspbench.dataset import build_dataset

    last = [0.0]

    def progress(ev) -> None:
        now = time.perf_counter()
        if ev.kind in ("samples", "shard") and now - last[0] > 5:
            last[0] = now
            rate = ev.new_samples / max(ev.seconds, 1e-9)
            left = (ev.samples_total - ev.samples_done) / rate if rate > 0 else float("nan")
            _log(f"  dataset: samples {ev.samples_done}/{ev.samples_total} ({rate:.0f}/s, ~{left:.0f} s left)")

    r = build_dataset(task, workers=workers, progress=progress, backend=backend)
    return f"{r.samples} samples in {r.path} ({r.new_shards} new shards, {r.kept_shards} kept, {r.backend})"


def stage_train(task) -> str:
    """The task's DCNN: [evaluation] checkpoint, a model trained here, or the shipped one; when there
    is none, train the task's [model] preset (default cpu: about 16 min on 2 cores) on its dataset,
    resuming an interrupted training."""
    import argparse

    from graspbench.methods.registry import DcnnUnavailable, MethodError, dcnn_checkpoint

    try:
        name = dcnn_checkpoint(task)
        return f"using the DCNN checkpoint {name!r} (train your own: python -m graspbench train --task {task.name})"
    except DcnnUnavailable:
        raise
    except MethodError:
        pass
    from graspbench.cli.train import _train

    spec = str(task.path) if "@" not in task.name else f"{task.path}@{task.config['hand']}"
    _train(argparse.Namespace(task=spec, config=None, steps=None, bf16=False, set=[], workdir=None,
                              resume=True, synthetic=None))
    return f"trained {dcnn_checkpoint(task)!r}"


def stage_evaluate(task, method: str, workers: int | None, command: str | None, backend=None,
                   predict_timeout: float | None = None, outcome: dict | None = None) -> str:
    """The Table I protocol (graspbench.benchmark.evaluate), with a progress line; resumes. The
    `EvalResult` is put in `outcome["result"]` (the run's exit status depends on it)."""
    from graspbench.benchmark import evaluate

    last = [0.0]

    def progress(ev) -> None:
        now = time.perf_counter()
        if ev.kind in ("chunk", "sample") and now - last[0] > 10 or ev.kind == "start":
            last[0] = now
            left = ev.seconds_left
            _log(f"  evaluate {method}: samples {ev.done}/{ev.total} on disk"
                 + (f" (+{ev.running} in progress)" if ev.running else "") + f" ({ev.rate:.2f}/s"
                 + (f", ~{left / 60:.1f} min left" if left == left else "") + ")")

    r = evaluate(task, method, workers=workers, progress=progress, command=command, backend=backend,
                 predict_timeout=predict_timeout)
    if outcome is not None:
        outcome["result"] = r
    _log(f"  {failures_line(r.failures)}")
    if r.all_failed:
        return (f"every sample failed: no table and no leaderboard row written; the reasons are in "
                f"{r.files['samples']} and {r.files['provenance']}")
    m = r.table["mean"]
    return (f"{r.new_samples} samples evaluated, {r.kept_samples} kept from an earlier run; mean over objects: valid "
            f"{m['valid']:.0%}, average force closure {m['force_closure']:.0%}, quality {m['quality']:.2f}, AVPP "
            f"{m['avpp']:.0%} -> {r.files['md']}")


def failures_line(failures: dict) -> str:
    """"failed samples: 3 of 12 (2× timed out after 1 s; 1× the method raised ...)" or "failed samples: 0 of 12"."""
    n, total = failures.get("failed", 0), failures.get("samples", 0)
    reasons = "; ".join(f"{c}× {why}" for why, c in failures.get("reasons", []))
    return f"failed samples: {n} of {total}" + (f" (commonest reasons: {reasons})" if n else "")


def needed_stages(task, method: str) -> list[str]:
    """The stages a run of `method` needs: a method with a checkpoint skips plan/dataset/train's
    training; the oracle needs the evaluation objects' grasp databases."""
    from graspbench.methods.registry import DcnnUnavailable, MethodError, dcnn_checkpoint

    stages = ["hands", "objects"]
    if method == "oracle":
        stages.append("plan")
    if method == "dcnn":
        try:
            dcnn_checkpoint(task)
            stages.append("train")
        except DcnnUnavailable:
            raise
        except MethodError:
            stages += ["plan", "dataset", "train"]
    return stages + ["evaluate"]


ALL_FAILED_EXIT = 3  # `run`'s exit status when every evaluated sample failed


def run_available_stages(task: str = "table1", method: str = "dcnn", workers: int | None = None,
                         command: str | None = None, backend=None, address: str | None = None,
                         hand: str | None = None, objects: list[str] | None = None,
                         predict_timeout: float | None = None) -> int:
    """`python -m graspbench run`: every stage the task and method need, in order, each resuming.
    `hand`: run the task with another hand (`Task.with_hand`; results under results/<task>@<hand>/).
    `objects`: evaluate only these of the task's objects (any object names; the run is then not the
    task as written and writes under results/<task>~<hash12>/, `graspbench.benchmark.run_identity`).
    `predict_timeout`: seconds per predict (default: the task's [evaluation] predict_timeout, 120).
    `backend`/`address`: where the plan, dataset and evaluation units run (graspbench.workunits).
    Returns 0, or ALL_FAILED_EXIT (3) when every evaluated sample failed."""
    from graspbench.hands.registry import require_hand
    from graspbench.tasks import load_task
    from graspbench.workunits import make_backend

    t0 = time.perf_counter()
    spec = load_task(task, hand)
    if objects:
        spec = with_eval_objects(spec, objects)
    be = make_backend(backend, workers, address)  # an unknown backend or a missing Ray: one line, first
    require_hand(spec.config["hand"])  # a broken hand folder: its error, before anything runs
    needed_stages(spec, method)  # a dcnn with no model for this hand: its message, before anything runs
    _log(f"checks: {preflight(spec, method)}")
    both = overlap(spec)
    if both:
        _log(f"warning: {len(both)} object(s) in both the training and the evaluation set of task {spec.name!r}: "
             f"{', '.join(both)}; a model trained on them is not tested on unseen objects there")
    if be.name != "local":
        be.start()  # Ray: connect (or start a local cluster) once, before any stage writes
    with be:
        return _run_stages(spec, method, workers, command, be, t0, predict_timeout)


def with_eval_objects(task, names: list[str]):
    """`task` evaluated on `names` (`run --objects`): each must be a known object (GraspbenchError
    naming `--objects` and the name otherwise)."""
    from graspbench.errors import GraspbenchError
    from graspbench.objects.registry import find_spec

    resolved = []
    for n in names:
        try:
            resolved.append(find_spec(n).name)
        except GraspbenchError as exc:
            raise GraspbenchError(f"--objects {n}: {exc}") from None
    return task.with_overrides(objects={"eval": list(dict.fromkeys(resolved))})


def overlap(task) -> list[str]:
    """The objects in both the task's training and evaluation sets (sorted)."""
    return sorted(set(task.config["objects"]["train"]) & set(task.config["objects"]["eval"]))


def preflight(task, method: str) -> str:
    """What `run` checks before any stage starts, each failure a named error in seconds: the task's
    [evaluation] and [execution] sections, the hand, every object the run needs (its object.toml;
    loading the task already resolved the names), the method spec (a plug-in imported and built) and
    the DCNN checkpoint (config, parameters, training depth). Returns one line of what was checked."""
    from graspbench.benchmark import EvaluationConfig
    from graspbench.execution import ExecutionConfig
    from graspbench.hands import load_hand
    from graspbench.methods.registry import check_method
    from graspbench.objects.registry import find_spec

    cfg = task.config
    EvaluationConfig.from_section(cfg.get("evaluation"), f"{task.path}: [evaluation]")
    ExecutionConfig.from_section(cfg.get("execution"), cfg["dataset"]["distance"])
    hand = load_hand(cfg["hand"])
    objects = list(dict.fromkeys(list(cfg["objects"]["eval"]) + list(cfg["objects"]["train"])))
    for name in objects:
        find_spec(name)
    return (f"task {task.name} ok; hand {hand.name} ({len(hand.joints)} joints); {len(objects)} objects; "
            f"method {check_method(method, task)}")


def _run_stages(spec, method: str, workers: int | None, command: str | None, be, t0: float,
                predict_timeout: float | None = None) -> int:
    from graspbench.benchmark import run_identity

    remote = be if be.name != "local" else None
    ident = run_identity(spec)
    _log(f"graspbench run: task {spec.name!r} ({spec.path}, hash {spec.hash[:12]}), method {method!r}"
         + (f", backend {be.describe()}" if remote else ""))
    if not ident.as_written:
        _log(f"  not the task file as written ({', '.join(ident.differences)} differ): results go to "
             f"results/{ident.name}/, the task's own folder is not touched")
    stages = needed_stages(spec, method)
    training = "dataset" in stages
    objects = list(dict.fromkeys(list(spec.config["objects"]["eval"])
                                 + (list(spec.config["objects"]["train"]) if training else [])))
    outcome: dict = {}
    runners = {"hands": lambda: stage_hands(spec), "objects": lambda: stage_objects(workers, objects),
               "plan": lambda: stage_plan(spec, workers, objects, remote),
               "dataset": lambda: stage_dataset(spec, workers, remote),
               "train": lambda: stage_train(spec),
               "evaluate": lambda: stage_evaluate(spec, method, workers, command, remote, predict_timeout, outcome)}
    for i, stage in enumerate(stages, 1):
        t = time.perf_counter()
        _log(f"[{i}/{len(stages)}] {stage} ...")
        summary = runners[stage]()
        _log(f"[{i}/{len(stages)}] {stage}: done in {time.perf_counter() - t:.1f} s — {summary}")
    _log(f"site: {refresh_site()}")
    _log(f"finished {len(stages)} stage(s) in {time.perf_counter() - t0:.1f} s")
    r = outcome.get("result")
    if r is not None and r.all_failed:
        _log(f"error: every sample of {method!r} failed ({failures_line(r.failures)}); exit status {ALL_FAILED_EXIT}")
        return ALL_FAILED_EXIT
    return 0


def refresh_site() -> str:
    """Rebuild results/site/ (the browsable report) after a run; a failure is reported, never fatal:
    the run's tables are already written."""
    try:
        from graspbench.site import build_site

        r = build_site()
    except Exception as exc:
        return f"not rebuilt ({type(exc).__name__}: {exc}); run `python -m graspbench report`"
    broken = f", {len(r.broken)} broken result folder(s) listed" if r.broken else ""
    return f"{r.path} ({len(r.runs)} runs{broken})"
