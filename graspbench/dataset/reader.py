"""Reading a built dataset (see `graspbench.dataset`): the manifest, `Dataset` (random access and a
streaming, shuffled batch reader) and the checks of `dataset verify` / `dataset info`."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, NamedTuple

import numpy as np

from graspbench.dataset.base import DatasetError
from graspbench.dataset.shards import _SHARD_KEYS, FORMAT_VERSION, dequantize_depth, file_sha256, read_shard

MANIFEST = "manifest.json"


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The manifest of a dataset folder (or of a manifest.json path). Raises DatasetError."""
    path = Path(path)
    mpath = path if path.name == MANIFEST else path / MANIFEST
    try:
        m = json.loads(mpath.read_text())
    except FileNotFoundError as exc:
        raise DatasetError(f"{mpath}: no dataset manifest here (build one: python -m graspbench dataset build --task NAME)") from exc
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{mpath}: unreadable manifest ({exc})") from exc
    if m.get("format") != "graspbench depth dataset":
        raise DatasetError(f"{mpath}: not a graspbench dataset manifest")
    if m.get("format_version") != FORMAT_VERSION:
        raise DatasetError(f"{mpath}: dataset format version {m.get('format_version')}, this graspbench reads {FORMAT_VERSION}")
    return m


# ---------------------------------------------------------------------- reading
class Batch(NamedTuple):
    """depth: `(B, H, W, 1) float32, m` (0 = background); label: `(B, 6) float32` (x, y, z m; roll,
    pitch, yaw rad; camera frame); meta: per-sample arrays — object `(B,) str`, sample_index `(B,) int64`,
    grasp_index `(B,) int32`, object_pose and label_pose `(B, 4, 4) float64`, shard `(B,) int64` (index
    into `Dataset.shards`)."""

    depth: np.ndarray
    label: np.ndarray
    meta: dict[str, np.ndarray]


_META_KEYS = ("sample_index", "grasp_index", "object_pose", "label_pose")


class Dataset:
    """A built dataset folder: its manifest, shards and a streaming, shuffled batch reader.

        ds = Dataset(path)
        for depth, label, meta in ds.batches(128, seed=0, epoch=e):   # one pass over every sample
            ...
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.manifest = read_manifest(self.path)
        self.shards: list[dict[str, Any]] = list(self.manifest["shards"])
        self._offsets = np.cumsum([0] + [s["samples"] for s in self.shards])

    def __len__(self) -> int:
        return int(self._offsets[-1])

    @property
    def objects(self) -> list[str]:
        return list(self.manifest["objects"])

    @property
    def camera(self):
        from graspbench.render import PinholeCamera

        c = self.manifest["camera"]
        return PinholeCamera(c["width"], c["height"], c["fovy"], c["near"], c["far"])

    def shard_path(self, i: int) -> Path:
        return self.path / self.shards[i]["file"]

    def load_shard(self, i: int, keys=None, verify: bool = False) -> dict[str, np.ndarray]:
        return read_shard(self.shard_path(i), keys=keys, verify=verify)

    def locate(self, index: int) -> tuple[int, int]:
        """Global sample index (manifest shard order) → (shard, row)."""
        if not 0 <= index < len(self):
            raise DatasetError(f"{self.path}: sample index {index} out of range (0 … {len(self) - 1})")
        s = int(np.searchsorted(self._offsets, index, side="right") - 1)
        return s, int(index - self._offsets[s])

    def get(self, index: int) -> dict[str, Any]:
        """One sample as a dict: depth `(H, W) float32` m, label `(6,) float64`, label_pose, object_pose
        `(4, 4) float64`, grasp_index, penalty, distance, sample_index, object, seed, spawn_key, redraws."""
        s, row = self.locate(index)
        A = self.load_shard(s)
        out = {k: A[k][row] for k in _SHARD_KEYS if A[k].ndim > 0}
        out["depth"] = dequantize_depth(out["depth"])
        out["object"] = str(A["object"])
        out["seed"] = int(A["seed"])
        out["shard"] = self.shards[s]["file"]
        out["index"] = index
        return out

    def batches(self, batch_size: int = 128, *, seed: int = 0, epoch: int = 0, shuffle: bool = True,
                drop_last: bool = False, pool_shards: int = 4, objects=None) -> Iterator[Batch]:
        """One pass over the dataset (or the shards of `objects`) in batches, each sample exactly once.

        Shuffling (seeded by (seed, epoch)): the shard order is permuted, shards are loaded
        `pool_shards` at a time (memory ≈ pool_shards · shard_size · H · W · 2 bytes), and the samples
        of the loaded shards (plus the remainder of the previous group) are permuted and cut into
        batches. Shards are per object, so `pool_shards` ≥ 4 mixes at least 4 objects into each batch.
        `drop_last`: omit a final batch smaller than `batch_size`."""
        if batch_size < 1:
            raise DatasetError(f"batch_size must be ≥ 1, got {batch_size}")
        rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(epoch),)))
        order = [i for i, s in enumerate(self.shards) if objects is None or s["object"] in set(objects)]
        if shuffle:
            order = [order[i] for i in rng.permutation(len(order))]
        pool_shards = max(1, int(pool_shards))
        carry: dict[str, np.ndarray] | None = None
        for g in range(0, len(order), pool_shards):
            parts = [] if carry is None else [carry]
            for si in order[g:g + pool_shards]:
                A = self.load_shard(si, keys=("depth", "label", "object", *_META_KEYS))
                n = len(A["depth"])
                part = {k: A[k] for k in ("depth", "label", *_META_KEYS)}
                part["object"] = np.full(n, str(A["object"]), dtype=object)
                part["shard"] = np.full(n, si, dtype=np.int64)
                parts.append(part)
            pool = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
            n = len(pool["depth"])
            perm = rng.permutation(n) if shuffle else np.arange(n)
            last_group = g + pool_shards >= len(order)
            full = n // batch_size * batch_size
            for b in range(0, full, batch_size):
                yield _batch(pool, perm[b:b + batch_size])
            rest = perm[full:]
            if last_group:
                if len(rest) and not drop_last:
                    yield _batch(pool, rest)
                carry = None
            else:
                carry = {k: v[rest] for k, v in pool.items()} if len(rest) else None


def _batch(pool: dict[str, np.ndarray], idx: np.ndarray) -> Batch:
    depth = dequantize_depth(pool["depth"][idx])[..., None]
    label = pool["label"][idx].astype(np.float32)
    meta = {k: pool[k][idx] for k in ("object", "shard", *_META_KEYS)}
    meta["object"] = meta["object"].astype(str)
    return Batch(depth, label, meta)


# ---------------------------------------------------------------------- verify and info
@dataclass
class VerifyReport:
    path: Path
    checked: int
    problems: list[tuple[str, str]]  # (shard file or "manifest", what is wrong)
    complete: bool

    @property
    def ok(self) -> bool:
        return not self.problems


def verify_dataset(path: str | Path, deep: bool = True) -> VerifyReport:
    """Check every shard against the manifest: present, file SHA-256, and (`deep`) readable with a
    valid payload checksum and the sample count the manifest says. Never raises for a bad shard:
    returns every problem found (manifest problems raise DatasetError)."""
    path = Path(path)
    m = read_manifest(path)
    problems: list[tuple[str, str]] = []
    for s in m["shards"]:
        p = path / s["file"]
        if not p.is_file():
            problems.append((s["file"], "missing"))
            continue
        digest = file_sha256(p)
        if digest != s["sha256"]:
            problems.append((s["file"], f"SHA-256 mismatch (manifest {s['sha256'][:12]}…, file {digest[:12]}…)"))
            continue
        if deep:
            try:
                A = read_shard(p)
                if len(A["depth"]) != s["samples"]:
                    problems.append((s["file"], f"{len(A['depth'])} samples, manifest says {s['samples']}"))
            except DatasetError as exc:
                problems.append((s["file"], str(exc).split(": ", 1)[-1]))
    listed = {Path(s["file"]).name for s in m["shards"]}
    for p in sorted((path / "shards").glob("*.npz")) if (path / "shards").is_dir() else []:
        if p.name not in listed:
            problems.append((f"shards/{p.name}", "not listed in the manifest"))
    return VerifyReport(path, len(m["shards"]), problems, bool(m.get("complete")))


def dataset_info(path: str | Path) -> dict[str, Any]:
    """A summary of a dataset folder for people: counts, size, camera, configuration, redraws."""
    m = read_manifest(path)
    n = m["counts"].get("samples", 0)
    byts = m["counts"].get("bytes", 0)
    return {
        "path": str(path),
        "task": m["task"], "task_hash": m["task_hash"], "dataset_hash": m["dataset_hash"],
        "complete": m["complete"], "samples": n, "shards": len(m["shards"]), "bytes": byts,
        "bytes_per_sample": byts / n if n else 0.0,
        "per_object": m["counts"].get("per_object", {}), "redraws": m.get("redraws", {}),
        "camera": m["camera"], "hand": m["hand"], "render_backend": m.get("render_backend"),
        "dataset": m["config"]["dataset"], "created": m.get("created"), "updated": m.get("updated"),
    }

