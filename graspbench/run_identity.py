"""A run's identity (`run_identity`): where a run of a task writes, decided by its content, so that a
subset of objects or an override never writes into the task's own folders (results/<task>~<hash12>/)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any

from graspbench import paths
from graspbench.errors import GraspbenchError
from graspbench.evaluation_config import NOT_RESULT_KEYS, EvaluationConfig

@dataclass(frozen=True)
class RunIdentity:
    """Where a run of a task writes, decided by its content. `name`: the task's name when the run is
    the named task file as written (`as_written`), else "<task>~<hash12>" (hash12: the first 12 hex
    digits of the sha256 of its configuration, `NOT_RESULT_KEYS` left out), so that a subset or an
    override never writes into the task's folders; `differences`: the dotted keys in which it differs
    from the file; `objects`: the evaluation objects."""

    name: str
    as_written: bool
    differences: tuple[str, ...]
    objects: tuple[str, ...]
    hash12: str


def _identity_config(config: dict[str, Any]) -> dict[str, Any]:
    """What a run's identity is: the configuration with [evaluation] in its parsed form (defaults
    filled in, so writing a default out changes nothing) and NOT_RESULT_KEYS dropped."""
    out = json.loads(json.dumps(config))
    try:
        ev = EvaluationConfig.from_section(out.get("evaluation")).to_dict()
    except GraspbenchError:
        ev = dict(out.get("evaluation") or {})
    out["evaluation"] = {k: v for k, v in ev.items() if k not in NOT_RESULT_KEYS}
    out.pop("description", None)
    return out


def _differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            out += _differences(a.get(k), b.get(k), f"{prefix}.{k}" if prefix else str(k))
        return out
    return [] if a == b else [prefix]


def named_task_config(task) -> dict[str, Any] | None:
    """The configuration of the task file `task` is named after, with `task`'s hand: the file under
    tasks_dir() of that name when there is one (a file elsewhere with a shipped task's name is compared
    with the shipped one, so it cannot write into its folder), else `task.path`; None when unreadable."""
    from graspbench.tasks import TaskError, load_task

    named = paths.tasks_dir() / f"{task.base_name}.toml"
    try:
        return load_task(named if named.is_file() else task.path, task.config["hand"]).config
    except (TaskError, GraspbenchError, OSError):
        return None


def run_identity(task) -> RunIdentity:
    """The `RunIdentity` of a run of `task` (see there)."""
    from graspbench.tasks import canonical_json

    mine = _identity_config(task.config)
    named = named_task_config(task)
    diffs = tuple(_differences(_identity_config(named), mine)) if named is not None else ("the task file",)
    h = hashlib.sha256(canonical_json(mine).encode()).hexdigest()[:12]
    as_written = not diffs
    return RunIdentity(task.name if as_written else f"{task.name}~{h}", as_written, diffs,
                       tuple(task.config["objects"]["eval"]), h)
