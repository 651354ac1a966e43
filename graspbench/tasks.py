"""Tasks: `tasks/<name>.toml` holds the whole configuration of a run; this module loads and validates it.

    task = load_task("table1")          # a name under tasks_dir(), or a path to a .toml file
    task = load_task("table1@parallel_gripper")  # the same task with another hand (`--hand` on the CLI)
    task.config                         # the parsed configuration, defaults filled in, objects resolved
    task.hash                           # sha256 of its canonical JSON (what results carry)
    task.stage_hash("dataset")          # sha256 of only the sections the dataset stage reads

Schema (every key optional unless marked; SI units — m, rad — except keys whose name says otherwise):

    name = "table1"                     # must equal the file name's stem (default: the stem)
    description = "..."
    hand = "armar3_right"               # a folder under assets/hands/

    [objects]
    train = "train" | ["ball", ...]     # training objects: a set name ("train", "eval", "all") or names
    eval = "eval" | [...]               # evaluation objects (read by the evaluation stage)

    [camera]                            # graspbench.render.PinholeCamera
    width = 200                         # px
    height = 200                        # px
    fovy_deg = 55.0                     # vertical field of view, degrees (or focal_px, not both)
    focal_px = 192.1                    # focal length, px
    near = 0.05                         # m
    far = 3.0                           # m (≤ 6.5: depth is stored as uint16 in 0.1 mm)

    [dataset]                           # graspbench.dataset (see docs/dataset.md)
    seed = 0
    samples_per_object = 5000
    shard_size = 500                    # samples per shard file
    distance = 0.42                     # m, object centre along the optical axis ...
    distance_spread = 0.05              # ... uniform in [distance − spread, distance + spread]
    lateral = "in_view"                 # "in_view": uniform over the offsets that keep the whole object
                                        # in view; "box": uniform in [−lateral_max, lateral_max]² (may leave
                                        # the view: such draws are redrawn); "centred": no offset
    lateral_max = 0.1                   # m, only for lateral = "box"
    margin_px = 2                       # px kept free at the image border ("in_view")
    min_pixels = 20                     # fewer object pixels than this: the draw is redrawn
    max_redraws = 200                   # draws per sample before the build gives up on the object
    theta = 0.04                        # m, position normaliser of the selection penalty
    omega = 0.19634954084936207         # rad (π/16), rotation normaliser
    [dataset.phi]                       # Φ, the most comfortable GCP pose, camera frame
    xyz = [0.0, 0.0, 0.42]              # m
    rpy = [r, p, y]                     # rad, R = Rz(y)·Ry(p)·Rx(r)
    [dataset.noise]                     # graspbench.render.DepthNoise (all 0 = off)
    sigma = 0.0
    sigma_quadratic = 0.0
    dropout = 0.0

    [planner]                           # the planner stage (graspbench.planner.plan_objects)
    preset = "default"
    seed = 0
    grasps = 250                        # and any other PlannerConfig field

Open sections — tables this module passes through unchecked, validated by the stage that reads them:
`OPEN_SECTIONS` = model, evaluation, execution. Any other unknown section or key is an error naming
the file. One key of an open section is checked here, because a mistake in it should stop a run before
any stage: `[evaluation] protocols` (a list of quality-protocol preset names, `graspbench.quality.
parse_protocol_names`; "hand" names the hand's own protocol), and `[evaluation.hold]` (the dynamic
hold test's constants, `graspbench.physics.hold.HoldConfig`: unknown keys and bad values are named).

Another hand: `load_task("NAME@HAND")` (or `task.with_hand(HAND)`, what `--hand HAND` does) is task
NAME with `hand = HAND`; its name is "NAME@HAND" — unless HAND is the file's own hand, then it is
plain NAME — and that name keys every output (results/NAME@HAND/<method>/, data/evaluations/...,
datasets, trained models), so runs of different hands never overwrite each other. The stages that
read the hand (planner, dataset) are keyed by the hand's content hash too (`stage_config`).
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from graspbench import paths
from graspbench.errors import GraspbenchError

OPEN_SECTIONS = ("model", "evaluation", "execution")
OBJECT_SETS = ("train", "eval", "all")

# Phi default: "right hand, comfortable approach from the camera side". The GCP sits on the optical
# axis at the centre of the sampling range; its approach axis (GCP z) points away from the camera,
# tilted 20° so that the hand comes in from the right of the image (approach (−sin 20°, 0, cos 20°));
# the finger row (GCP y, index → little finger) points down the image. R = [x y z] with
# x = y × z = (cos 20°, 0, sin 20°): roll 0, pitch −20°, yaw 0 (R = Ry(−20°)).
_PHI_TILT = math.radians(20.0)
DEFAULT_PHI_XYZ = (0.0, 0.0, 0.42)
DEFAULT_PHI_RPY = (0.0, -_PHI_TILT, 0.0)


class TaskError(GraspbenchError, ValueError):
    """A task file is missing, not TOML, or breaks the schema (the message names the file and key)."""


# ---------------------------------------------------------------------- schema helpers
class _Field:
    def __init__(self, kind: type | tuple, default: Any, check: Callable[[Any], str] | None = None):
        self.kind, self.default, self.check = kind, default, check


def _positive(x) -> str:
    return "" if x > 0 else "must be > 0"


def _nonneg(x) -> str:
    return "" if x >= 0 else "must be ≥ 0"


def _vec3(x) -> str:
    return "" if len(x) == 3 and all(isinstance(v, (int, float)) and math.isfinite(v) for v in x) else "must be 3 finite numbers"


_CAMERA = {
    "width": _Field(int, 200, _positive),
    "height": _Field(int, 200, _positive),
    "fovy_deg": _Field(float, None, lambda x: "" if 0 < x < 180 else "must be in (0, 180) degrees"),
    "focal_px": _Field(float, None, _positive),
    "near": _Field(float, 0.05, _positive),
    "far": _Field(float, 3.0, lambda x: "" if 0 < x <= 6.5 else "must be in (0, 6.5] m (uint16 depth in 0.1 mm)"),
}
_DATASET = {
    "seed": _Field(int, 0, _nonneg),
    "samples_per_object": _Field(int, 5000, _positive),
    "shard_size": _Field(int, 500, _positive),
    "distance": _Field(float, 0.42, _positive),
    "distance_spread": _Field(float, 0.05, _nonneg),
    "lateral": _Field(str, "in_view", lambda x: "" if x in ("in_view", "box", "centred") else
                      "must be one of in_view, box, centred"),
    "lateral_max": _Field(float, 0.1, _nonneg),
    "margin_px": _Field(int, 2, _nonneg),
    "min_pixels": _Field(int, 20, _positive),
    "max_redraws": _Field(int, 200, _positive),
    "theta": _Field(float, 0.04, _positive),
    "omega": _Field(float, math.pi / 16, _positive),
}
_PHI = {"xyz": _Field(list, list(DEFAULT_PHI_XYZ), _vec3), "rpy": _Field(list, list(DEFAULT_PHI_RPY), _vec3)}
_NOISE = {
    "sigma": _Field(float, 0.0, _nonneg),
    "sigma_quadratic": _Field(float, 0.0, _nonneg),
    "dropout": _Field(float, 0.0, lambda x: "" if 0 <= x < 1 else "must be in [0, 1)"),
}
_TOP = {"name", "description", "hand", "objects", "camera", "dataset", "planner", *OPEN_SECTIONS}


def _close(key: str, known) -> str:
    close = difflib.get_close_matches(key, list(known), n=3, cutoff=0.6)
    return f" (did you mean {', '.join(close)}?)" if close else ""


def _coerce(value: Any, kind, where: str) -> Any:
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TaskError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise TaskError(f"{where}: must be finite, got {value!r}")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise TaskError(f"{where}: expected an integer, got {value!r}")
        return int(value)
    if kind is list:
        if not isinstance(value, list):
            raise TaskError(f"{where}: expected an array, got {value!r}")
        return [float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v for v in value]
    if not isinstance(value, kind):
        raise TaskError(f"{where}: expected {getattr(kind, '__name__', kind)}, got {value!r}")
    return value


def _table(raw: Any, schema: dict[str, _Field], where: str, subtables: tuple[str, ...] = ()) -> dict[str, Any]:
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise TaskError(f"{where}: must be a table, got {raw!r}")
    unknown = [k for k in raw if k not in schema and k not in subtables]
    if unknown:
        k = unknown[0]
        raise TaskError(f"{where}: unknown key {k!r}{_close(k, [*schema, *subtables])}; known: "
                        f"{', '.join([*schema, *subtables])}")
    out: dict[str, Any] = {}
    for key, f in schema.items():
        if key not in raw:
            out[key] = f.default
            continue
        value = _coerce(raw[key], f.kind, f"{where}.{key}")
        if f.check:
            problem = f.check(value)
            if problem:
                raise TaskError(f"{where}.{key} = {value!r}: {problem}")
        out[key] = value
    return out


# ---------------------------------------------------------------------- sections
def _objects(raw: Any, where: str) -> dict[str, list[str]]:
    from graspbench.objects import eval_set, find_spec, list_specs, train_set

    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise TaskError(f"{where}: must be a table, got {raw!r}")
    unknown = [k for k in raw if k not in ("train", "eval")]
    if unknown:
        raise TaskError(f"{where}: unknown key {unknown[0]!r}{_close(unknown[0], ['train', 'eval'])}; known: train, eval")
    out: dict[str, list[str]] = {}
    for key in ("train", "eval"):
        value = raw.get(key, key)
        if isinstance(value, str):
            if value not in OBJECT_SETS:
                raise TaskError(f"{where}.{key} = {value!r}: a set name must be one of {', '.join(OBJECT_SETS)} "
                                "(or give a list of object names)")
            specs = {"train": train_set, "eval": eval_set}.get(value, list_specs)()
            names = [s.name for s in specs]
        elif isinstance(value, list) and all(isinstance(v, str) for v in value):
            names = []
            for v in value:
                try:
                    names.append(find_spec(v).name)
                except GraspbenchError as exc:
                    raise TaskError(f"{where}.{key}: {exc}") from exc
            dupes = sorted({n for n in names if names.count(n) > 1})
            if dupes:
                raise TaskError(f"{where}.{key}: object(s) listed twice: {', '.join(dupes)}")
        else:
            raise TaskError(f"{where}.{key}: expected a set name or a list of object names, got {value!r}")
        if not names and (key in raw or key == "train"):  # an empty default evaluation set is fine
            raise TaskError(f"{where}.{key}: no objects")
        out[key] = names
    return out


def _camera(raw: Any, where: str) -> dict[str, Any]:
    cam = _table(raw, _CAMERA, where)
    if cam["fovy_deg"] is not None and cam["focal_px"] is not None:
        raise TaskError(f"{where}: give fovy_deg or focal_px, not both")
    if cam["focal_px"] is not None:
        cam["fovy_deg"] = math.degrees(2.0 * math.atan(0.5 * cam["height"] / cam["focal_px"]))
    elif cam["fovy_deg"] is None:
        from graspbench.render import DEFAULT_FOVY_DEG

        cam["fovy_deg"] = DEFAULT_FOVY_DEG
    del cam["focal_px"]  # canonical form: the field of view only
    if not cam["near"] < cam["far"]:
        raise TaskError(f"{where}: need near < far, got near = {cam['near']}, far = {cam['far']}")
    return cam


def _dataset(raw: Any, where: str) -> dict[str, Any]:
    ds = _table(raw, _DATASET, where, subtables=("phi", "noise"))
    raw = raw or {}
    ds["phi"] = _table(raw.get("phi"), _PHI, f"{where}.phi")
    ds["noise"] = _table(raw.get("noise"), _NOISE, f"{where}.noise")
    if ds["distance_spread"] >= ds["distance"]:
        raise TaskError(f"{where}: distance_spread ({ds['distance_spread']}) must be smaller than distance ({ds['distance']})")
    return ds


def _planner(raw: Any, where: str) -> dict[str, Any]:
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise TaskError(f"{where}: must be a table, got {raw!r}")
    try:
        from dataclasses import fields

        from graspbench.planner import PRESETS, PlannerConfig
    except ImportError as exc:  # pragma: no cover - the planner module is part of the package
        raise TaskError(f"{where}: the planner is not available ({exc})") from exc
    known = {f.name: f for f in fields(PlannerConfig) if f.name != "name" and not f.name.startswith("_")}
    out: dict[str, Any] = {"preset": "default", "seed": 0, "grasps": 250}
    for key, value in raw.items():
        if key == "preset":
            if value not in PRESETS:
                raise TaskError(f"{where}.preset = {value!r}: not one of {', '.join(PRESETS)}")
            out[key] = value
        elif key == "seed":
            out[key] = _coerce(value, int, f"{where}.seed")
            if out[key] < 0:
                raise TaskError(f"{where}.seed = {value!r}: must be ≥ 0")
        elif key in known:
            default = getattr(PRESETS["default"], key)
            kind = type(default) if default is not None else type(value)
            out[key] = _coerce(value, float if kind is float else kind, f"{where}.{key}")
        else:
            raise TaskError(f"{where}: unknown key {key!r}{_close(key, [*known, 'preset', 'seed'])}")
    try:
        planner_config(out)
    except GraspbenchError as exc:
        raise TaskError(f"{where}: {exc}") from exc
    return out


def planner_config(section: dict[str, Any]):
    """The `graspbench.planner.PlannerConfig` of a parsed `[planner]` section."""
    from graspbench.planner import get_config

    overrides = {k: v for k, v in section.items() if k not in ("preset", "seed")}
    return get_config(section.get("preset", "default"), **overrides)


# ---------------------------------------------------------------------- the task
def canonical_json(obj: Any) -> str:
    """Sorted keys, no whitespace, floats in Python's shortest round-trip form."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def task_hash(config: dict[str, Any]) -> str:
    """sha256 (hex) of the canonical JSON of a parsed task configuration."""
    return hashlib.sha256(canonical_json(config).encode()).hexdigest()


# The sections (and object lists) each stage's output depends on.
_STAGE_KEYS = {
    "planner": ("hand", "objects", "planner"),
    "dataset": ("hand", "objects.train", "camera", "dataset", "planner"),
}


@dataclass(frozen=True)
class Task:
    """A loaded task: `name`, the file `path`, and `config` (the parsed, canonical configuration)."""

    name: str
    path: Path
    config: dict[str, Any] = field(repr=False)

    @property
    def hash(self) -> str:
        """`task_hash(config)`."""
        return task_hash(self.config)

    def stage_config(self, stage: str) -> dict[str, Any]:
        """The part of `config` that stage `stage` ("planner", "dataset") depends on, with the content
        hash of the task's hand (`graspbench.hands.registry.hand_hash`) as `hand_hash`."""
        if stage not in _STAGE_KEYS:
            raise TaskError(f"unknown stage {stage!r}; known: {', '.join(_STAGE_KEYS)}")
        out: dict[str, Any] = {}
        for key in _STAGE_KEYS[stage]:
            if "." in key:
                a, b = key.split(".")
                out.setdefault(a, {})[b] = self.config[a][b]
            else:
                out[key] = self.config[key]
        if "hand" in out:
            from graspbench.hands.registry import hand_hash_of, require_hand

            out["hand_hash"] = hand_hash_of(self.config["hand"])
            if stage == "dataset":
                # labels select the grasp nearest Φ turned to the hand's approach axis (SampleConfig):
                # for a hand whose approach is not GCP +z that rule is part of what the labels depend on
                a = [float(x) for x in require_hand(self.config["hand"]).approach_axis]
                if a != [0.0, 0.0, 1.0]:
                    out["phi_for_approach"] = a
        return out

    def stage_hash(self, stage: str) -> str:
        """sha256 of `stage_config(stage)`: a stage's outputs are keyed by it, so editing a section the
        stage does not read (model, evaluation) does not invalidate them."""
        return task_hash(self.stage_config(stage))

    def camera(self):
        """The task's `graspbench.render.PinholeCamera`."""
        from graspbench.render import PinholeCamera

        c = self.config["camera"]
        return PinholeCamera(c["width"], c["height"], math.radians(c["fovy_deg"]), c["near"], c["far"])

    @property
    def base_name(self) -> str:
        """The task file's name (`name` without an "@HAND" suffix)."""
        return self.name.split("@", 1)[0]

    def with_hand(self, hand: str | None) -> Task:
        """This task with `hand = hand` (None: unchanged), validated; named "BASE@HAND" unless `hand` is
        the task file's own hand (then plain BASE, so the file's own results keep their paths)."""
        if hand is None or hand == self.config["hand"]:
            return self
        if not isinstance(hand, str) or not hand or not (paths.hands_dir() / hand / "hand.toml").is_file():
            known = sorted(p.name for p in paths.hands_dir().glob("*") if (p / "hand.toml").is_file())
            close = difflib.get_close_matches(str(hand), known, n=3)
            raise TaskError(f"--hand {hand!r}: no such hand in the hand registry {paths.hands_dir()} (a folder with a "
                            f"hand.toml; known: {', '.join(known)})" + (f"; did you mean {', '.join(close)}?" if close else "")
                            + "; see `python -m graspbench hands list`")
        raw = json.loads(json.dumps(self.config))
        raw["hand"] = hand
        raw["name"] = self.path.stem
        config = parse_config(raw, self.path)
        own = _file_hand(self.path)
        name = self.base_name if hand == own else f"{self.base_name}@{hand}"
        return Task(name, self.path, config)

    def with_overrides(self, **sections: dict[str, Any]) -> Task:
        """A copy with keys of sections replaced, e.g. `with_overrides(dataset={"samples_per_object": 10})`
        (validated again; the hash changes)."""
        raw = json.loads(json.dumps(self.config))
        for sec, values in sections.items():
            if values:
                raw.setdefault(sec, {}).update(values)
        return Task(self.name, self.path, parse_config(raw, self.path))


def parse_config(raw: dict[str, Any], path: Path | str) -> dict[str, Any]:
    """Validate a raw task table (as read from TOML) and return the canonical configuration."""
    where = str(path)
    stem = Path(path).stem
    unknown = [k for k in raw if k not in _TOP]
    if unknown:
        k = unknown[0]
        raise TaskError(f"{where}: unknown key or section {k!r}{_close(k, _TOP)}; top-level keys: name, description, "
                        f"hand; sections: objects, camera, dataset, planner; open sections: {', '.join(OPEN_SECTIONS)}")
    name = raw.get("name", stem)
    if not isinstance(name, str) or not name:
        raise TaskError(f"{where}: name must be a non-empty string, got {name!r}")
    if name != stem:
        raise TaskError(f"{where}: name = {name!r} must equal the file name's stem {stem!r}")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise TaskError(f"{where}: description must be a string")
    hand = raw.get("hand", "armar3_right")
    if not isinstance(hand, str) or not (paths.hands_dir() / hand / "hand.toml").is_file():
        known = sorted(p.name for p in paths.hands_dir().glob("*") if (p / "hand.toml").is_file())
        raise TaskError(f"{where}: hand = {hand!r} is not a hand folder under {paths.hands_dir()} (known: {', '.join(known)})")
    config: dict[str, Any] = {
        "name": name,
        "description": description,
        "hand": hand,
        "objects": _objects(raw.get("objects"), f"{where} [objects]"),
        "camera": _camera(raw.get("camera"), f"{where} [camera]"),
        "dataset": _dataset(raw.get("dataset"), f"{where} [dataset]"),
        "planner": _planner(raw.get("planner"), f"{where} [planner]"),
    }
    for sec in OPEN_SECTIONS:
        value = raw.get(sec, {})
        if not isinstance(value, dict):
            raise TaskError(f"{where}: [{sec}] must be a table, got {value!r}")
        config[sec] = value
    _check_execution(config["execution"], config["dataset"]["distance"], where)
    if "protocols" in config["evaluation"]:
        from graspbench.quality import parse_protocol_names

        try:
            parse_protocol_names(config["evaluation"]["protocols"], f"{where} [evaluation] protocols")
        except ValueError as exc:
            raise TaskError(str(exc)) from None
    if "hold" in config["evaluation"]:
        from graspbench.physics.hold import HoldConfig, HoldError

        try:
            HoldConfig.from_section(config["evaluation"]["hold"], f"{where} [evaluation.hold]")
        except HoldError as exc:
            raise TaskError(str(exc)) from None
    try:
        canonical_json(config)
    except ValueError as exc:
        raise TaskError(f"{where}: not representable as JSON ({exc})") from exc
    return config


def _check_execution(section: dict[str, Any], distance: float, where: str) -> None:
    """The [execution] section (graspbench.execution.ExecutionConfig), checked when the task is read:
    a TaskError naming the file, the key and the problem (with "did you mean" for a misspelt key)."""
    from graspbench.execution import ExecutionConfig

    known = list(ExecutionConfig.__dataclass_fields__)
    unknown = [k for k in section if k not in known]
    if unknown:
        k = unknown[0]
        raise TaskError(f"{where} [execution]: unknown key {k!r}{_close(k, known)}; known: {', '.join(known)}")
    try:
        ExecutionConfig.from_section(section, distance)
    except (GraspbenchError, TypeError, ValueError) as exc:
        raise TaskError(f"{where}: {exc}") from None


def task_path(name_or_path: str | Path) -> Path:
    """`tasks_dir()/<name>.toml` for a name, or the path itself for a `.toml` path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.is_file():
        return p
    return paths.tasks_dir() / f"{name_or_path}.toml"


def load_task(name_or_path: str | Path, hand: str | None = None) -> Task:
    """Load and validate a task by name (`tasks_dir()/<name>.toml`) or path; "NAME@HAND" (or `hand`)
    gives the task with another hand (`Task.with_hand`). Raises TaskError."""
    text = str(name_or_path)
    if "@" in text and not Path(text).is_file():
        text, _, at_hand = text.rpartition("@")
        if hand is not None and hand != at_hand:
            raise TaskError(f"task {name_or_path!r} names hand {at_hand!r}, and --hand {hand!r} another")
        hand = at_hand
        name_or_path = text
    return _load_task_file(name_or_path).with_hand(hand)


def _file_hand(path: Path) -> str:
    try:
        raw = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        return "armar3_right"
    return raw.get("hand", "armar3_right")


def _load_task_file(name_or_path: str | Path) -> Task:
    path = task_path(name_or_path)
    if not path.is_file():
        known = list_tasks()
        close = difflib.get_close_matches(str(name_or_path), known, n=3)
        hint = f"; close matches: {', '.join(close)}" if close else ""
        raise TaskError(f"{path}: no task file (tasks in {paths.tasks_dir()}: {', '.join(known) or 'none'}){hint}")
    try:
        raw = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise TaskError(f"{path}: not valid TOML ({exc})") from exc
    return Task(path.stem, path, parse_config(raw, path))


def list_tasks() -> list[str]:
    """Names of the task files under `tasks_dir()` (sorted)."""
    d = paths.tasks_dir()
    return sorted(p.stem for p in d.glob("*.toml")) if d.is_dir() else []
