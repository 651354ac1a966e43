"""The grasp database: every accepted grasp of one object and one hand, in one `.npz` file.

Location: `data_dir()/grasps/<hand>/<object>.npz`, with a JSON summary beside it (`<object>.json`).

Why `.npz`: any NumPy can read it (`np.load(path)`, no pickle, no extra dependency), arrays keep their
dtype and shape exactly, it is zip-compressed, and a database of 250 grasps is about 100 kB. The file
is self-describing: a `meta` entry (a JSON string) holds the hand, object, seed, planner config, link
and joint names and the planning progress, and `payload_sha256` is a SHA-256 over every other entry
(name, dtype, shape and bytes, in name order), so corruption is detected without the summary. The
summary repeats that checksum; a summary whose checksum differs from its database is stale (it is
rewritten with the next write) — the database itself is only trusted if its own checksum holds.

Two digests: `payload_sha256` (the file's integrity checksum, over every entry, the run's timing
included) and `content_sha256` (what the database *is*: every array, the seed, the format and the meta
without `TIMING_META` — compute seconds and the message that quotes them). Whatever is made from a
database refers to it by `content_sha256` (datasets, the oracle's fingerprint), so planning the same
grasps again, on any backend, changes nothing downstream.

Arrays (N grasps, J joints, C = most contacts of any grasp; rows are in attempt order):

    poses              (N, 4, 4) float64  GCP pose in the object frame, m
    preshape           (N,) str           preshape the hand closed from ("" = the open hand)
    joints             (N, J) float64     joint values after closing, rad, `meta.joint_names` order
    contact_count      (N,) int32         contacts of each grasp (fingers, then palm)
    contact_link       (N, C) int16       index into `meta.link_names`; -1 = padding
    contact_points     (N, C, 3) float64  on the object surface, m, object frame; 0 = padding
    contact_normals    (N, C, 3) float64  unit, pointing into the object (push direction)
    contact_distances  (N, C) float64     finger-to-object gap when the contact was taken, m
    force_closure      (N,) bool          under the planner's protocol
    quality            (N,) float64       the protocol's quality (Simox's for protocol "simox")
    epsilon            (N,) float64       classical Ferrari–Canny epsilon
    simox_quality      (N,) float64       Simox's normalised quality
    attempt            (N,) int64         attempt index (its random stream: `graspbench.planner.attempt_rng`)
    seed               () int64           planning seed
    surface_points     (N, 3) float64     the sampled surface point, m, object frame
    surface_normals    (N, 3) float64     its outward unit normal (the approach direction is −n)
    retreat            (N,) float64       how far the GCP ended up from the surface point along n, m
    retries            (N,) int32         low-contact moves that were needed (0 = none)
    format_version     () int64           `FORMAT_VERSION`
    meta               () str             JSON, see above
    payload_sha256     () str             hex digest over all entries but itself

Writing is atomic (temporary file + rename), the database first, then the summary.
"""

from __future__ import annotations

import io
import json
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graspbench import paths
from graspbench.errors import GraspbenchError
from graspbench.io import arrays_digest, atomic_write_bytes, atomic_write_json, json_default

FORMAT_VERSION = 1
#: meta fields that say how long planning took, not what it produced: outside `content_sha256`.
TIMING_META = ("seconds", "cpu_seconds", "message")

# Per-grasp arrays and their dtypes (the padded contact arrays are built from per-grasp lists).
_GRASP_ARRAYS = {
    "poses": np.float64, "preshape": np.str_, "joints": np.float64, "contact_count": np.int32,
    "contact_link": np.int16, "contact_points": np.float64, "contact_normals": np.float64,
    "contact_distances": np.float64, "force_closure": np.bool_, "quality": np.float64,
    "epsilon": np.float64, "simox_quality": np.float64, "attempt": np.int64,
    "surface_points": np.float64, "surface_normals": np.float64, "retreat": np.float64,
    "retries": np.int32,
}  # fmt: skip


class GraspDatabaseError(GraspbenchError):
    """A grasp database is unreadable, corrupt, of another format, or does not match this run."""


def grasps_dir(hand: str) -> Path:
    """`data_dir()/grasps/<hand>/`."""
    return paths.data_dir() / "grasps" / hand


def db_path(hand: str, obj: str) -> Path:
    """The database file of `obj` for `hand`: `data_dir()/grasps/<hand>/<obj>.npz`."""
    return grasps_dir(hand) / f"{obj}.npz"


def summary_path(path: str | Path) -> Path:
    """The JSON summary beside a database file."""
    return Path(path).with_suffix(".json")


@dataclass
class GraspDatabase:
    """All accepted grasps of one object for one hand, plus how far planning got.

    `arrays`: the per-grasp arrays listed in the module docstring (rows in attempt order).
    `meta`: hand, object, seed, config (the planner config dict), link_names, joint_names, mesh_hash,
    hand_hash, attempts_done (the next attempt index to try), outcomes (counts per attempt outcome),
    seconds (compute seconds spent so far), status, message.
    """

    arrays: dict[str, np.ndarray]
    meta: dict[str, Any]
    path: Path | None = None
    payload_sha256: str = ""

    # ------------------------------------------------------------------ construction
    @classmethod
    def empty(cls, meta: dict[str, Any]) -> GraspDatabase:
        """A database with no grasps; `meta` must hold `joint_names` (its length sizes `joints`)."""
        J = len(meta["joint_names"])
        arrays = {
            "poses": np.zeros((0, 4, 4)), "preshape": np.zeros(0, dtype="<U1"), "joints": np.zeros((0, J)),
            "contact_count": np.zeros(0, np.int32), "contact_link": np.zeros((0, 0), np.int16),
            "contact_points": np.zeros((0, 0, 3)), "contact_normals": np.zeros((0, 0, 3)),
            "contact_distances": np.zeros((0, 0)), "force_closure": np.zeros(0, bool),
            "quality": np.zeros(0), "epsilon": np.zeros(0), "simox_quality": np.zeros(0),
            "attempt": np.zeros(0, np.int64), "surface_points": np.zeros((0, 3)),
            "surface_normals": np.zeros((0, 3)), "retreat": np.zeros(0), "retries": np.zeros(0, np.int32),
        }  # fmt: skip
        meta = dict(meta)
        meta.setdefault("attempts_done", 0)
        meta.setdefault("outcomes", {})
        meta.setdefault("seconds", 0.0)
        meta.setdefault("status", "partial")
        meta.setdefault("message", "")
        return cls(arrays, meta)

    @classmethod
    def from_grasps(cls, meta: dict[str, Any], grasps: list[dict[str, Any]]) -> GraspDatabase:
        """Build from per-grasp dicts (the keys of `_GRASP_ARRAYS`, with `contact_link`,
        `contact_points`, `contact_normals`, `contact_distances` as unpadded `(c, ...)` arrays)."""
        db = cls.empty(meta)
        if grasps:
            db.arrays = _stack(grasps, len(meta["joint_names"]))
        return db

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return int(self.arrays["poses"].shape[0])

    @property
    def hand(self) -> str:
        return self.meta["hand"]

    @property
    def object(self) -> str:
        return self.meta["object"]

    @property
    def poses(self) -> np.ndarray:
        """`(N, 4, 4) float64`: GCP poses in the object frame, m."""
        return self.arrays["poses"]

    @property
    def approach_directions(self) -> np.ndarray:
        """`(N, 3) float64`: unit approach directions in the object frame (−surface normal)."""
        return -self.arrays["surface_normals"]

    def grasp_dicts(self) -> list[dict[str, Any]]:
        """Per-grasp dicts (unpadded contacts), the inverse of `from_grasps`."""
        out = []
        A = self.arrays
        for i in range(len(self)):
            c = int(A["contact_count"][i])
            g = {k: A[k][i] for k in _GRASP_ARRAYS if not k.startswith("contact_")}
            g["contact_count"] = c
            for k in ("contact_link", "contact_points", "contact_normals", "contact_distances"):
                g[k] = A[k][i, :c]
            out.append(g)
        return out

    def contacts(self, i: int):
        """The contacts of grasp `i` as `graspbench.sim.closing.Contact` (object frame)."""
        from graspbench.sim.closing import Contact

        A, c = self.arrays, int(self.arrays["contact_count"][i])
        links = self.meta["link_names"]
        return [Contact(links[int(A["contact_link"][i, k])], A["contact_points"][i, k].copy(),
                        A["contact_normals"][i, k].copy(), float(A["contact_distances"][i, k]))
                for k in range(c)]

    def preshape_of(self, i: int) -> str | None:
        """Preshape name of grasp `i` (None for the open hand)."""
        return str(self.arrays["preshape"][i]) or None

    def take(self, n: int) -> GraspDatabase:
        """The first `n` grasps (attempt order), same meta."""
        arrays = {k: v[:n] for k, v in self.arrays.items()}
        return GraspDatabase(arrays, dict(self.meta), self.path)

    def equals(self, other: GraspDatabase) -> bool:
        """Same grasps (every array equal, dtype and shape included)."""
        a, b = self.arrays, other.arrays
        return a.keys() == b.keys() and all(a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k]) for k in a)

    # ------------------------------------------------------------------ serialisation
    def payload(self) -> dict[str, np.ndarray]:
        """Every entry of the `.npz` but the checksum."""
        A = dict(self.arrays)
        A["seed"] = np.array(int(self.meta["seed"]), dtype=np.int64)
        A["format_version"] = np.array(FORMAT_VERSION, dtype=np.int64)
        A["meta"] = np.array(json.dumps(self.meta, sort_keys=True, default=json_default))
        return A

    @property
    def content_sha256(self) -> str:
        """SHA-256 (hex) of the database's content: `payload()` with the meta's `TIMING_META` fields left
        out (the file's `payload_sha256` covers those too). Equal for the same grasps, planned with the
        same configuration, however long it took and wherever it ran."""
        A = self.payload()
        A["meta"] = np.array(json.dumps({k: v for k, v in self.meta.items() if k not in TIMING_META},
                                        sort_keys=True, default=json_default))
        return payload_digest(A)

    def to_bytes(self) -> tuple[bytes, str]:
        """The compressed `.npz` bytes and the payload checksum."""
        payload = self.payload()
        digest = payload_digest(payload)
        buf = io.BytesIO()
        np.savez_compressed(buf, **payload, payload_sha256=np.array(digest))
        return buf.getvalue(), digest


def payload_digest(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 (hex) of the entries, `payload_sha256` excluded (`graspbench.io.arrays_digest`)."""
    return arrays_digest(arrays)


def _stack(grasps: list[dict[str, Any]], n_joints: int) -> dict[str, np.ndarray]:
    n = len(grasps)
    C = max(1, max(int(len(g["contact_link"])) for g in grasps))
    A: dict[str, np.ndarray] = {
        "contact_link": np.full((n, C), -1, np.int16), "contact_points": np.zeros((n, C, 3)),
        "contact_normals": np.zeros((n, C, 3)), "contact_distances": np.zeros((n, C)),
    }  # fmt: skip
    for i, g in enumerate(grasps):
        c = len(g["contact_link"])
        A["contact_link"][i, :c] = g["contact_link"]
        A["contact_points"][i, :c] = g["contact_points"]
        A["contact_normals"][i, :c] = g["contact_normals"]
        A["contact_distances"][i, :c] = g["contact_distances"]
    A["contact_count"] = np.array([len(g["contact_link"]) for g in grasps], np.int32)
    for k, dt in _GRASP_ARRAYS.items():
        if k.startswith("contact_"):
            continue
        if dt is np.str_:
            A[k] = np.array([str(g[k] or "") for g in grasps])
        else:
            A[k] = np.array([g[k] for g in grasps], dtype=dt)
    A["joints"] = A["joints"].reshape(n, n_joints)
    return A


def replan_advice(path: str | Path) -> str:
    """What to do about a database that cannot be used, in commands that exist wherever the error is
    seen (`run` has no --force): delete it (the next `run` or `plan` plans it again), or replace it with
    `python -m graspbench plan --objects OBJ --hand HAND --force` (OBJ, HAND from its path
    data/grasps/HAND/OBJ.npz)."""
    path = Path(path)
    return (f"delete it (the next `run` or `plan` plans it again), or replace it now: python -m graspbench plan "
            f"--objects {path.stem} --hand {path.parent.name} --force (with the task's --seed, --grasps, --preset)")


def read_db(path: str | Path) -> GraspDatabase:
    """Load and verify a database file. Raises GraspDatabaseError naming `path` if it is missing,
    unreadable (truncated, not a zip), of an unknown format version, or fails its checksum."""
    path = Path(path)
    advice = replan_advice(path)
    if not path.is_file():
        raise GraspDatabaseError(f"{path}: no grasp database here")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError, zipfile.LargeZipFile) as exc:
        raise GraspDatabaseError(f"{path}: unreadable grasp database ({type(exc).__name__}: {exc}); {advice}") from exc
    missing = [k for k in ("format_version", "meta", "payload_sha256", *_GRASP_ARRAYS) if k not in arrays]
    if missing:
        raise GraspDatabaseError(f"{path}: not a grasp database (missing {', '.join(missing)}); {advice}")
    version = int(arrays["format_version"])
    if version != FORMAT_VERSION:
        raise GraspDatabaseError(f"{path}: grasp database format version {version}, this graspbench reads "
                                 f"{FORMAT_VERSION}; {advice}")
    stored = str(arrays.pop("payload_sha256"))
    digest = payload_digest(arrays)
    if digest != stored:
        raise GraspDatabaseError(f"{path}: checksum mismatch (stored {stored[:12]}…, content {digest[:12]}…): "
                                 f"the file is corrupt; {advice}")
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except json.JSONDecodeError as exc:
        raise GraspDatabaseError(f"{path}: its meta entry is not JSON ({exc}); {advice}") from exc
    arrays.pop("format_version")
    arrays.pop("seed")
    return GraspDatabase(arrays, meta, path, digest)


def write_db(db: GraspDatabase, path: str | Path | None = None, summary: dict[str, Any] | None = None) -> Path:
    """Write `db` atomically to `path` (default: `db.path`), then its JSON summary beside it.

    `summary`: extra fields for the summary (coverage, timings, ...); see `summarize`."""
    path = Path(path or db.path)
    data, digest = db.to_bytes()
    atomic_write_bytes(path, data)
    db.path, db.payload_sha256 = path, digest
    atomic_write_json(summary_path(path), summarize(db, **(summary or {})))
    return path


def read_summary(path: str | Path) -> dict[str, Any] | None:
    """The JSON summary beside database `path`, or None if it is missing or unreadable."""
    p = summary_path(path)
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def summarize(db: GraspDatabase, **extra: Any) -> dict[str, Any]:
    """The JSON summary of a database: counts, acceptance, time, approach coverage, provenance."""
    from graspbench import __version__

    m = db.meta
    attempts = int(m.get("attempts_done", 0))
    n = len(db)
    cov = approach_coverage(db.approach_directions)
    out = {
        "format": "graspbench grasp database",
        "format_version": FORMAT_VERSION,
        "file": db.path.name if db.path else None,
        "payload_sha256": db.payload_sha256,
        "content_sha256": db.content_sha256,
        "hand": m.get("hand"), "object": m.get("object"), "seed": m.get("seed"),
        "mesh_hash": m.get("mesh_hash"), "hand_hash": m.get("hand_hash"), "quality_mesh": m.get("quality_mesh", "hulls"),
        "accepted": n, "attempts": attempts,
        "acceptance_rate": (n / attempts) if attempts else 0.0,
        "seconds": round(float(m.get("seconds", 0.0)), 3),
        "cpu_seconds": round(float(m.get("cpu_seconds", 0.0)), 3),
        "grasps_per_second": (n / m["seconds"]) if m.get("seconds") else 0.0,
        "outcomes": m.get("outcomes", {}),
        "status": m.get("status"), "message": m.get("message", ""),
        "target": m.get("target"),
        "coverage": cov,
        "force_closure": int(db.arrays["force_closure"].sum()),
        "quality": _stats(db.arrays["quality"]), "epsilon": _stats(db.arrays["epsilon"]),
        "simox_quality": _stats(db.arrays["simox_quality"]),
        "contacts_per_grasp": _stats(db.arrays["contact_count"].astype(float)),
        "config": m.get("config"),
        "graspbench_version": __version__,
        "updated": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }  # fmt: skip
    out.update(extra)
    return out


def _stats(x: np.ndarray) -> dict[str, float] | None:
    if len(x) == 0:
        return None
    return {"mean": float(np.mean(x)), "min": float(np.min(x)), "median": float(np.median(x)), "max": float(np.max(x))}


# ---------------------------------------------------------------------- approach coverage
_CELLS: dict[int, np.ndarray] = {}


def coverage_cells(subdivisions: int = 1) -> np.ndarray:
    """`(K, 3)` unit cell centres on the sphere: the vertices of an icosphere (42 for 1 subdivision)."""
    if subdivisions not in _CELLS:
        import trimesh

        _CELLS[subdivisions] = np.asarray(trimesh.creation.icosphere(subdivisions=subdivisions).vertices)
    return _CELLS[subdivisions]


def approach_coverage(directions, subdivisions: int = 1) -> dict[str, Any]:
    """How much of the sphere of approach directions the grasps use.

    `directions: (N, 3) float64` unit vectors, object frame. Each is binned to its nearest icosphere
    vertex (42 roughly equal cells for 1 subdivision); `share` is the fraction of occupied cells.
    `hemispheres` counts the directions with a positive (+x ...) or negative (−x ...) component."""
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    cells = coverage_cells(subdivisions)
    occupied = np.unique(np.argmax(d @ cells.T, axis=1)) if len(d) else np.zeros(0, int)
    hemis = {}
    for i, axis in enumerate("xyz"):
        hemis[f"+{axis}"] = int((d[:, i] > 0).sum())
        hemis[f"-{axis}"] = int((d[:, i] < 0).sum())
    return {"binning": f"nearest vertex of an icosphere with {subdivisions} subdivision(s)",
            "cells": int(len(cells)), "occupied": int(len(occupied)),
            "share": float(len(occupied) / len(cells)), "hemispheres": hemis}


# ---------------------------------------------------------------------- listing
def list_databases(hand: str | None = None) -> list[tuple[str, str, Path]]:
    """`(hand, object, path)` of every database file under `data_dir()/grasps/` (sorted)."""
    root = paths.data_dir() / "grasps"
    if not root.is_dir():
        return []
    hands = [root / hand] if hand else sorted(p for p in root.iterdir() if p.is_dir())
    out = []
    for h in hands:
        if h.is_dir():
            out += [(h.name, p.stem, p) for p in sorted(h.glob("*.npz"))]
    return out


# ---------------------------------------------------------------------- pictures
def example_indices(db: GraspDatabase, k: int = 2) -> list[int]:
    """Up to `k` grasps worth showing: the best by quality, then the median one."""
    if len(db) == 0 or k <= 0:
        return []
    order = np.argsort(-db.arrays["quality"], kind="stable")
    picks = [int(order[0]), int(order[len(order) // 2])]
    return list(dict.fromkeys(picks))[:k]


def render_grasp(hand, asset, db: GraspDatabase, i: int, size: int = 420) -> np.ndarray:
    """`(size, size, 3) uint8`: grasp `i` with the closed hand, seen from the side of its approach where
    the hand leaves the object in sight (`graspbench.viz.grasp_view`)."""
    from graspbench.sim.scene import HandScene
    from graspbench.viz import grasp_view, snapshot

    scene = HandScene(hand, asset.mjcf_model(), visual=True)
    scene.set_gcp_pose(db.poses[i])
    scene.set_joints(db.arrays["joints"][i])
    scene.forward()
    view = grasp_view(scene.model, scene.data, scene.model.geom_bodyid[scene.object_geoms], db.poses[i],
                      hand.approach_axis, asset.bounds)
    return snapshot(scene.model, scene.data, **view, width=size, height=size, show_groups=(1, 2))


def draw_database(db: GraspDatabase, asset, hand, out: str | Path, examples: int = 2) -> Path:
    """The object (matplotlib 3-D mesh) with one marker per grasp — GCP position and a short line along
    the approach direction, coloured by quality — like Fig. 2 of Schmidt et al., plus offscreen MuJoCo
    renders of `examples` grasps with the closed hand. Written atomically as PNG; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    picks = example_indices(db, examples)
    renders = [render_grasp(hand, asset, db, i) for i in picks]
    n = 1 + len(renders)
    fig = plt.figure(figsize=(6.0 + 4.2 * len(renders), 5.6))
    grid = fig.add_gridspec(1, n, width_ratios=[1.45] + [1.0] * len(renders))
    ax = fig.add_subplot(grid[0, 0], projection="3d")
    mesh = asset.mesh
    tri = np.asarray(mesh.triangles)
    light = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    shade = 0.45 + 0.5 * np.clip(np.asarray(mesh.face_normals) @ light, 0, 1)
    colours = np.column_stack([0.85 * shade, 0.75 * shade, 0.62 * shade, np.full(len(shade), 0.55)])
    ax.add_collection3d(Poly3DCollection(tri, facecolors=colours, edgecolors="none"))
    P = db.poses[:, :3, 3]
    A = np.einsum("nij,j->ni", db.poses[:, :3, :3], np.asarray(hand.approach_axis, dtype=np.float64))
    lo, hi = asset.bounds
    length = 0.2 * float(np.max(hi - lo))
    q = db.arrays["quality"]
    cmap = plt.get_cmap("viridis")
    norm = plt.Normalize(vmin=float(q.min()) if len(q) else 0.0, vmax=float(q.max()) if len(q) else 1.0)
    for p, a, qi in zip(P, A, q):
        ax.plot(*np.stack([p, p + length * a]).T, color=cmap(norm(qi)), linewidth=0.8)
    if len(P):
        sc = ax.scatter(*P.T, c=q, cmap=cmap, norm=norm, s=7, depthshade=False)
        fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.08, label="quality (" + str(db.meta["config"]["protocol"]) + ")")
    for k, i in enumerate(picks):
        ax.scatter(*P[i], s=60, facecolors="none", edgecolors="red", linewidths=1.5)
        ax.text(*P[i], f" {k + 1}", color="red", fontsize=9)
    pts = np.vstack([tri.reshape(-1, 3), P]) if len(P) else tri.reshape(-1, 3)
    mid, half = (pts.max(0) + pts.min(0)) / 2, float((pts.max(0) - pts.min(0)).max()) / 2
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid):
        setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    m = db.meta
    attempts = int(m.get("attempts_done", 0))
    ax.set_title(f"{db.object}: {len(db)} grasps ({hand.name})\n{attempts} attempts, "
                 f"{len(db) / attempts if attempts else 0:.0%} accepted; GCP + approach direction", fontsize=10)
    for k, (i, img) in enumerate(zip(picks, renders)):
        axi = fig.add_subplot(grid[0, 1 + k])
        axi.imshow(img)
        axi.axis("off")
        axi.set_title(f"{k + 1}: attempt {int(db.arrays['attempt'][i])}, quality {q[i]:.3f}\n"
                      f"{int(db.arrays['contact_count'][i])} contacts, epsilon {db.arrays['epsilon'][i]:.4f}", fontsize=9)
    fig.tight_layout()
    from graspbench.viz import save_figure

    return save_figure(fig, out)
