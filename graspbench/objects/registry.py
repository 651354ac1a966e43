"""Find objects: every folder under `objects_dir()` with an `object.toml` is one object.

Names and Table I aliases (`paper_name`) must be unique across the registry; a duplicate is an error.
"""

from __future__ import annotations

import difflib
import hashlib
from pathlib import Path

from graspbench.errors import SpecError
from graspbench.objects.spec import ObjectSpec, load_spec
from graspbench.paths import objects_dir

# The evaluation objects of Table I of the paper, in its order.
TABLE1_NAMES = (
    "bottle3", "salt", "oil", "hammer10", "cup", "appletea", "apple", "cheerios", "bottle4", "bottle5",
    "banana", "bleach", "hammer11", "spraybottle", "softcake", "hammer8", "softball", "spam12_oz", "hammer7",
)  # fmt: skip


def object_folders(root: str | Path | None = None) -> list[Path]:
    """Sub-folders of the objects directory (sorted), whether or not they hold a valid object.toml."""
    root = Path(root) if root is not None else objects_dir()
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith((".", "_")))


def scan(root: str | Path | None = None) -> tuple[list[ObjectSpec], list[SpecError]]:
    """Parse every object folder; returns (valid specs, errors of the broken ones), so one broken
    folder does not hide the others. Duplicate names/aliases are reported as errors too."""
    specs: list[ObjectSpec] = []
    errors: list[SpecError] = []
    for folder in object_folders(root):
        try:
            specs.append(load_spec(folder / "object.toml"))
        except SpecError as exc:
            errors.append(exc)
    seen: dict[str, Path] = {}
    unique: list[ObjectSpec] = []
    for spec in specs:
        keys = {spec.name} | ({spec.paper_name} if spec.paper_name else set())
        clash = next((k for k in keys if k in seen and seen[k] != spec.path), None)
        if clash:
            errors.append(SpecError(f"{spec.path}: name or paper_name {clash!r} is already used by {seen[clash]}"))
            continue
        for k in keys:
            seen[k] = spec.path
        unique.append(spec)
    return unique, errors


def list_specs(set: str | None = None, root: str | Path | None = None) -> list[ObjectSpec]:
    """All object specs (optionally of one set, "eval" or "train"), sorted by name.

    Raises the first SpecError if any folder is broken (use `scan` to get past broken folders).
    """
    specs, errors = scan(root)
    if errors:
        raise errors[0]
    if set is not None:
        specs = [s for s in specs if s.set == set]
    return sorted(specs, key=lambda s: s.name)


def eval_set(root: str | Path | None = None) -> list[ObjectSpec]:
    """The Table I evaluation objects, in the paper's order where they are Table I names."""
    specs = list_specs("eval", root)
    order = {n: i for i, n in enumerate(TABLE1_NAMES)}
    return sorted(specs, key=lambda s: (order.get(s.name, len(order)), s.name))


def train_set(root: str | Path | None = None) -> list[ObjectSpec]:
    return list_specs("train", root)


def find_spec(name: str, root: str | Path | None = None) -> ObjectSpec:
    """The spec registered under `name` or with `paper_name == name`.

    Raises SpecError listing close matches when there is none.
    """
    specs, errors = scan(root)
    for spec in specs:
        if spec.name == name or spec.paper_name == name:
            return spec
    root_path = Path(root) if root is not None else objects_dir()
    for err in errors:  # the folder exists but is broken: say why
        if f"{root_path / name}" in str(err):
            raise err
    names = sorted({s.name for s in specs} | {s.paper_name for s in specs if s.paper_name})
    close = difflib.get_close_matches(name, names, n=4, cutoff=0.5)
    hint = f"; close matches: {', '.join(close)}" if close else ""
    raise SpecError(f"{root_path}: no object named {name!r} ({len(specs)} objects registered){hint}")


def resolve_spec(obj: str | Path) -> ObjectSpec:
    """A spec from a registered name/alias, an object folder or an object.toml path."""
    p = Path(obj)
    if p.suffix == ".toml" or (p.is_dir() and (p / "object.toml").is_file()):
        return load_spec(p)
    if isinstance(obj, str) and "/" not in obj:
        return find_spec(obj)
    return load_spec(p)


def content_hash(spec: ObjectSpec) -> str:
    """SHA-256 (hex, 16 digits) of what an object is built from: its `object.toml` and its mesh file
    (a procedural object has none). The code that checks, repairs and decomposes the mesh is hashed
    separately (`graspbench.benchmark.code_version`)."""
    h = hashlib.sha256(spec.path.read_bytes())
    mesh = spec.mesh_path
    if mesh is not None:
        h.update(mesh.read_bytes())
    return h.hexdigest()[:16]


def content_hashes(names, root: str | Path | None = None) -> dict[str, str]:
    """`{name: content_hash}` for registered object names (one registry scan). Raises SpecError for
    a name that is not registered."""
    specs, _ = scan(root)
    by_name = {s.name: s for s in specs} | {s.paper_name: s for s in specs if s.paper_name}
    out = {}
    for n in names:
        if n not in by_name:
            find_spec(n, root)  # raises, naming close matches (or the broken folder's error)
        out[n] = content_hash(by_name[n])
    return out
