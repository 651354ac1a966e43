"""Method names on the command line → `GraspMethod` instances.

    dcnn                 the task's DCNN checkpoint ([evaluation] checkpoint, default "<task>-cpu",
                         looked up in data/models then assets/models)
    dcnn-mh              the multi-hypothesis DCNN ("<task>-mh", then "table1-mh": graspbench.model.hypotheses)
    dcnn-score           grasp candidates ranked by the learned scorer ("<task>-score", then "table1-score":
                         graspbench.methods.scorer)
    dcnn:NAME_OR_PATH    a given checkpoint folder (either head)
    oracle | centroid | random
    package.module:Class a user's method: `Class(task=task)` if it takes `task`, else `Class()`

`method_slug` is the results folder a method's results go to (results/<task>/<slug>/).
"""

from __future__ import annotations

import importlib
import inspect
import re

from graspbench.errors import GraspbenchError
from graspbench.methods.base import GraspMethod

BUILTIN = ("dcnn", "dcnn-mh", "dcnn-score", "oracle", "centroid", "random")


class MethodError(GraspbenchError, ValueError):
    """An unknown method name, or a plug-in that cannot be imported or is not a GraspMethod."""


class DcnnUnavailable(MethodError):
    """The task's hand has no trained DCNN: the configured or shipped checkpoint is another hand's."""


def checkpoint_folder(name: str):
    """The folder of checkpoint `name` (data/models/NAME, then assets/models/NAME, or a path), or None."""
    from pathlib import Path

    from graspbench import paths

    for root in (paths.data_dir() / "models", paths.assets_dir() / "models"):
        if (root / name / "config.json").is_file():
            return root / name
    p = Path(name)
    return p if (p / "config.json").is_file() else None


def checkpoint_hand(folder) -> str | None:
    """The hand a checkpoint was trained for: `hand` in its train_info.json, else the hand of the task
    it names ("NAME@HAND", else tasks/NAME.toml in tasks_dir() or the repository's tasks/); None when
    it does not say."""
    import json
    from pathlib import Path

    try:
        info = json.loads((Path(folder) / "train_info.json").read_text())
    except (OSError, ValueError):
        return None
    if info.get("hand"):
        return str(info["hand"])
    task = info.get("task")
    if not task:
        return None
    if "@" in str(task):
        return str(task).rpartition("@")[2]
    from graspbench import paths
    from graspbench.tasks import _file_hand

    # the task file where it was trained: this checkout's tasks (a shipped model's task is one of them)
    for root in dict.fromkeys((paths.tasks_dir(), paths.REPO_ROOT / "tasks")):
        path = root / f"{task}.toml"
        if path.is_file():
            return _file_hand(path)
    return None


def dcnn_checkpoint(task, preset: str = "cpu") -> str:
    """The checkpoint `dcnn` means for a task, trained for the task's hand: [evaluation] checkpoint, else
    a model trained for the task ("<task name>-cpu"), else the shipped "table1-cpu" (for its hand,
    armar3_right; "table1@<hand>-cpu" for another hand). A checkpoint whose train_info names another
    hand is skipped. Raises DcnnUnavailable when the task names a checkpoint (or one was found) that is
    another hand's and none is this hand's — before any work; MethodError when there is none at all
    (`run` then trains one)."""
    hand = task.config["hand"]
    ev = task.config.get("evaluation", {}) or {}
    explicit = str(ev["checkpoint"]) if ev.get("checkpoint") else None
    if preset != "cpu":
        explicit = None  # [evaluation] checkpoint names the dcnn method's model
    candidates = ([explicit] if explicit else []) + [f"{task.name}-{preset}", f"table1@{hand}-{preset}", f"table1-{preset}"]
    other: list[str] = []
    for name in dict.fromkeys(candidates):
        folder = checkpoint_folder(name)
        if folder is None:
            if name == explicit:
                return name  # a path or name the DCNN loader reports itself
            continue
        trained_for = checkpoint_hand(folder)
        if trained_for is None or trained_for == hand:
            return name
        other.append(f"{name!r} (trained for {trained_for})")
    train = (f"train one: python -m graspbench dataset build --task table1 --hand {hand} (plans the training "
             f"objects' grasp databases for {hand} and renders the samples), then python -m graspbench train --task "
             f"table1 --hand {hand} (hours on 2 cores; it writes data/models/table1@{hand}-cpu, which dcnn then "
             f"finds for every task with this hand)")
    if other or explicit:
        raise DcnnUnavailable(
            f"dcnn is unavailable for hand {hand!r} in task {task.name!r}: no DCNN trained for this hand (found "
            f"{', '.join(other)}; looked for {', '.join(repr(c) for c in dict.fromkeys(candidates))} in data/models "
            f"and assets/models); {train}; or run another method (oracle, centroid, random)")
    raise MethodError(f"no DCNN checkpoint for task {task.name!r} (hand {hand}): train one (python -m graspbench "
                      f"train --task {task.name}) or set [evaluation] checkpoint in {task.path}")


def scorer_folder(task):
    """The scorer model folder for a task: "<task>-score", "table1@<hand>-score", then "table1-score" (the
    shipped ARMAR-III one) under data/models, then assets/models, trained for the task's hand; a
    MethodError naming what was looked for and the command that trains one."""
    import json

    from graspbench import paths

    hand = task.config["hand"]
    names = [f"{task.name}-score", f"table1@{hand}-score"] + (["table1-score"] if hand == "armar3_right" else [])
    for name in dict.fromkeys(names):
        for root in (paths.data_dir() / "models", paths.assets_dir() / "models"):
            f = root / name / "scorer.json"
            if f.is_file():
                trained_for = json.loads(f.read_text()).get("hand")
                if trained_for in (None, hand):
                    return f.parent
    raise MethodError(f"dcnn-score: no scorer trained for hand {hand!r} (looked for {', '.join(names)} in data/models "
                      f"and assets/models); train one: python -m graspbench train --task table1 --config scorer"
                      + ("" if hand == "armar3_right" else f" --hand {hand}"))


def load_method(spec: str, task) -> GraspMethod:
    """The method named by `spec` (see the module docstring), configured for `task`."""
    from graspbench.methods import baselines

    if spec in ("dcnn", "dcnn-mh") or spec.startswith("dcnn:"):
        from graspbench.methods.dcnn import DcnnMethod

        ckpt = spec[5:] if spec.startswith("dcnn:") else dcnn_checkpoint(task, "mh" if spec == "dcnn-mh" else "cpu")
        folder = checkpoint_folder(ckpt)
        trained_for = checkpoint_hand(folder) if folder is not None else None
        if trained_for is not None and trained_for != task.config["hand"]:
            raise DcnnUnavailable(f"{spec}: checkpoint {ckpt!r} was trained for hand {trained_for!r}, the task "
                                  f"{task.name!r} uses {task.config['hand']!r}: its grasps are another hand's")
        m = DcnnMethod(ckpt)
        m.name = spec if spec in ("dcnn", "dcnn-mh") else m.name
        if spec == "dcnn-mh" and not m.predictor.multi:
            raise MethodError(f"dcnn-mh: checkpoint {ckpt!r} has the single-pose head "
                              f"({m.predictor.cfg.model.head!r}); train one with --config mh")
        return m
    if spec == "dcnn-score":
        from graspbench.methods.scorer import ScorerMethod

        return ScorerMethod.for_task(task, scorer_folder(task))
    if spec == "oracle":
        return baselines.OracleMethod.for_task(task)
    if spec == "centroid":
        return baselines.CentroidMethod.for_task(task)
    if spec == "random":
        seed = int((task.config.get("evaluation", {}) or {}).get("seed", 0))
        return baselines.RandomMethod(seed=seed)
    if ":" not in spec:
        raise MethodError(f"unknown method {spec!r}: use one of {', '.join(BUILTIN)}, dcnn:CHECKPOINT, or "
                          "package.module:Class for your own GraspMethod")
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:
        raise MethodError(f"method {spec!r}: cannot import module {module_name!r}: {exc}") from exc
    cls = getattr(module, attr, None)
    if cls is None:
        raise MethodError(f"method {spec!r}: module {module_name!r} has no {attr!r}")
    try:
        takes_task = "task" in inspect.signature(cls).parameters
        method = cls(task=task) if takes_task else cls()
    except Exception as exc:
        raise MethodError(f"method {spec!r}: constructing {attr} failed: {exc}") from exc
    if not isinstance(method, GraspMethod):
        raise MethodError(f"method {spec!r}: {attr} is not a graspbench.methods.GraspMethod "
                          "(subclass it and implement predict(depth, camera) -> 4x4 pose)")
    if getattr(method, "name", "method") == "method":
        method.name = attr
    return method


def check_method(spec: str, task) -> str:
    """Check a method spec before any work (`python -m graspbench run`'s first step): a plug-in is
    imported and built (`load_method`); a DCNN checkpoint folder must hold config.json, its parameters
    and training_depth.json (read, not loaded into JAX). `dcnn` without any checkpoint is fine (the run
    trains one). Returns a line saying what was checked; raises MethodError, CheckpointError or
    TrainingDepthError naming the spec or the folder."""
    if spec == "oracle":
        return f"oracle: {_check_oracle_databases(task)}"
    if spec in ("centroid", "random"):
        return f"{spec}: a built-in baseline"
    if spec == "dcnn" or spec.startswith("dcnn:"):
        if spec == "dcnn":
            try:
                name = dcnn_checkpoint(task)
            except MethodError:
                return "dcnn: no checkpoint yet, the run trains one"
        else:
            name = spec[5:]
            if not name:
                raise MethodError(f"method {spec!r}: give a checkpoint folder or name after 'dcnn:'")
        from graspbench.methods.dcnn import read_training_depth, resolve_checkpoint
        from graspbench.model.checkpoint import PARAMS_FILE, latest_step, read_config

        folder = resolve_checkpoint(name)
        if not folder.is_dir():
            raise MethodError(f"method {spec!r}: no checkpoint folder {folder} (nor under data/models or assets/models)")
        read_config(folder)
        if not (folder / PARAMS_FILE).is_file() and latest_step(folder) is None:
            raise MethodError(f"method {spec!r}: {folder} holds neither {PARAMS_FILE} nor an orbax checkpoint")
        depth = read_training_depth(folder)
        return f"dcnn: checkpoint {folder} (training depth {depth * 1000:.1f} mm)"
    method = load_method(spec, task)
    return f"{spec}: {type(method).__name__} ({type(method).__module__})"


def _check_oracle_databases(task) -> str:
    """The oracle's grasp databases that exist must be resumable by the plan stage: scored on the mesh
    this graspbench scores on (graspbench.planner.QUALITY_MESH). Missing ones are planned by the run."""
    from graspbench.grasp_db import db_path, read_db
    from graspbench.planner import QUALITY_MESH

    hand, objects = task.config["hand"], list(task.config["objects"]["eval"])
    stale, present = [], 0
    for o in objects:
        path = db_path(hand, o)
        if path.is_file():
            present += 1
            if read_db(path).meta.get("quality_mesh", "hulls") != QUALITY_MESH:
                stale.append(o)
    if stale:
        raise MethodError(f"oracle: the grasp databases of {', '.join(stale)} (under {db_path(hand, stale[0]).parent}) "
                          f"were scored on the convex hulls, this graspbench scores on the {QUALITY_MESH!r} mesh; plan "
                          f"them again: python -m graspbench plan --objects {' '.join(stale)} --hand {hand} "
                          f"--seed {task.config['planner']['seed']} --grasps {task.config['planner']['grasps']}"
                          + (f" --preset {task.config['planner']['preset']}"
                             if task.config["planner"].get("preset", "default") != "default" else "") + " --force")
    return f"{present} of {len(objects)} grasp databases here (the rest are planned)"


def method_slug(spec: str) -> str:
    """Folder name for a method spec: builtins as they are, others with unsafe characters replaced."""
    if spec in BUILTIN:
        return spec
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", spec).strip("-") or "method"
