"""Which hands exist, which of them load, and what each one's content is.

    scan_hands()        # every folder under assets/hands/, each loaded on its own: HandEntry(name, spec, error)
    hand_hash(spec)     # 16 hex digits over the hand's manifest, its model text and every file the model uses

Isolation: one broken folder (bad TOML, a name the model lacks, a model that does not compile) is an
entry with its error (the message names the file, the entry and the problem), never an exception that
stops work on the other hands. Commands that need one hand load only that hand (`load_hand`), so a
broken neighbour cannot stop them either.

Content hash: everything a grasp database, a dataset or an evaluation of a hand depends on —
`hand.toml`, the model text (for a URDF: the URDF and its conversion, with the manifest's extra sites)
and every file the compiled model reads (meshes, textures, height fields, as `dm_control.mjcf` collects
them, and `<include>`d MJCF files), by content and by names relative to the hand folder — never an
absolute path, so the hash is the same wherever the checkout lies (a URDF's meshes keep their relative
paths in the converted text, `graspbench.hands.urdf`). Files are read afresh (no in-process cache), so an edit in this
process changes the hash. A hand whose model reads no files hashes exactly as before this module
existed (MJCF text, then manifest), so databases planned earlier for such a hand stay valid.
"""

from __future__ import annotations

import hashlib
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from graspbench import paths
from graspbench.errors import GraspbenchError, SpecError
from graspbench.hands.spec import load_hand, read_model_text


@dataclass(frozen=True)
class HandEntry:
    """One folder under `hands_dir()`: `spec` (a HandSpec) when it loads, else `error` (one line)."""

    name: str
    folder: Path
    spec: object | None = None
    error: str = ""

    @property
    def ok(self) -> bool:
        return self.spec is not None


def hand_folders() -> list[Path]:
    """Every folder under `hands_dir()` (hidden ones excepted), sorted by name."""
    root = paths.hands_dir()
    if not root.is_dir():
        return []
    return sorted((p for p in root.iterdir() if p.is_dir() and not p.name.startswith((".", "_"))),
                  key=lambda p: p.name)


def load_entry(folder: Path) -> HandEntry:
    """Load one hand folder; any failure becomes the entry's `error` (never raised)."""
    manifest = folder / "hand.toml"
    if not manifest.is_file():
        return HandEntry(folder.name, folder, None, f"{manifest}: missing hand manifest (a hand folder holds "
                                                    "hand.toml and its MJCF or URDF; see docs/hands.md)")
    try:
        return HandEntry(folder.name, folder, load_hand(folder))
    except GraspbenchError as exc:
        return HandEntry(folder.name, folder, None, str(exc))
    except Exception as exc:  # noqa: BLE001 - a model that crashes a parser must not stop the others
        return HandEntry(folder.name, folder, None, f"{manifest}: cannot load the hand ({type(exc).__name__}: {exc})")


def scan_hands() -> list[HandEntry]:
    """Every hand folder, each loaded separately (broken ones carry their error)."""
    return [load_entry(f) for f in hand_folders()]


def require_hand(name: str):
    """`load_hand(name)`, with any failure turned into a SpecError naming the folder (fail fast)."""
    try:
        return load_hand(name)
    except GraspbenchError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise SpecError(f"{paths.hands_dir() / name}/hand.toml: cannot load hand {name!r} "
                        f"({type(exc).__name__}: {exc})") from exc


# ---------------------------------------------------------------------- content hash
def model_files(hand) -> dict[str, bytes]:
    """Every file the hand's compiled model reads, `{name: bytes}`: the assets `dm_control.mjcf`
    collects (meshes, textures, height fields; named by file name and content digest) and the MJCF
    files pulled in by `<include file=...>` (named by their path relative to the hand folder). No name
    holds an absolute path, so the hash is the same wherever the checkout lies."""
    from dm_control import mjcf

    text = model_text(hand)
    out: dict[str, bytes] = {}
    for path in _includes(text, hand.source_file.parent):
        # named relative to the hand folder ("../shared/x.xml" for one beside it), never absolute
        out["include:" + Path(os.path.relpath(path, hand.folder)).as_posix()] = path.read_bytes()
    try:
        root = mjcf.from_xml_string(text, model_dir=str(hand.source_file.parent))
        assets = root.get_assets()
    except Exception as exc:  # noqa: BLE001 - a model that loaded once but whose files changed since
        raise SpecError(f"{hand.source_file}: cannot read the files the model uses ({type(exc).__name__}: {exc})") from exc
    for name, data in assets.items():
        out["asset:" + name] = data if isinstance(data, bytes) else str(data).encode()
    return out


def model_text(hand) -> str:
    """The hand's MJCF text as the scenes attach it, read afresh from disk (URDF converted, the
    manifest's `[sites.*]` added)."""
    return read_model_text(hand.source_file, hand.source_kind, tuple(sorted(hand.extra_sites.items())))


def hand_hash(hand) -> str:
    """SHA-256 (hex, 16 digits) of the hand's content: model text, manifest, then every file the model
    reads (`model_files`, in name order). What grasp databases, datasets and evaluations are keyed by."""
    h = hashlib.sha256(model_text(hand).encode())
    h.update(Path(hand.manifest).read_bytes())
    if hand.source_kind == "urdf":
        h.update(b"urdf:" + Path(hand.source_file).read_bytes())
    for name, data in sorted(model_files(hand).items()):
        h.update(name.encode() + b"\0" + hashlib.sha256(data).digest())
    return h.hexdigest()[:16]


def hand_hash_of(name: str) -> str:
    """`hand_hash` of the hand folder `name` (loaded with `require_hand`)."""
    return hand_hash(require_hand(name))


def _includes(text: str, base: Path, seen: set | None = None) -> list[Path]:
    seen = set() if seen is None else seen
    try:
        root = ET.fromstring(text)
    except ET.ParseError:
        return []
    out = []
    for el in root.iter("include"):
        f = el.get("file")
        if not f:
            continue
        p = (base / f).resolve()
        if p in seen or not p.is_file():
            continue
        seen.add(p)
        out.append(p)
        out += _includes(p.read_text(), p.parent, seen)
    return out
