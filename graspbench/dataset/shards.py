"""Shard encoding (see `graspbench.dataset`): depth quantisation, the deterministic `.npz`, the
shard's arrays and its checksummed reader."""

from __future__ import annotations

import hashlib
import io
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from graspbench.dataset.base import DatasetError, object_key
from graspbench.io import arrays_digest
from graspbench.views import REDRAW_REASONS

FORMAT_VERSION = 1
DEPTH_UNIT = 1e-4  # m per uint16 step: 0.1 mm; storage rounds, so the stored depth is within 0.05 mm
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)

if TYPE_CHECKING:
    from graspbench.dataset.sampling import Sample


def shard_name(obj: str, index: int) -> str:
    return f"{obj}-{index:04d}.npz"



# ---------------------------------------------------------------------- shard encoding
def quantize_depth(depth) -> np.ndarray:
    """`(…, H, W) float32, m` → `uint16` in units of DEPTH_UNIT (rounded; 0 stays 0, the background)."""
    d = np.asarray(depth)
    if np.isnan(d).any():
        raise DatasetError("depth has NaN pixels")
    mask = d > 0  # only the object's pixels (a few % of the image) need arithmetic
    v = np.rint(d[mask].astype(np.float64) / DEPTH_UNIT)
    if v.size and v.max() > 65535:
        raise DatasetError(f"depth {d.max():.3f} m exceeds the uint16 range ({65535 * DEPTH_UNIT:.4f} m)")
    q = np.zeros(d.shape, np.uint16)
    q[mask] = v.astype(np.uint16)
    return q


def dequantize_depth(q) -> np.ndarray:
    """`uint16` depth (units of DEPTH_UNIT) → `float32`, m (0 stays 0)."""
    return (np.asarray(q, dtype=np.float32) * np.float32(DEPTH_UNIT)).astype(np.float32)


def payload_digest(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 (hex) of the entries, `payload_sha256` excluded (`graspbench.io.arrays_digest`)."""
    return arrays_digest(arrays)


def npz_bytes(arrays: dict[str, np.ndarray], level: int = 6) -> bytes:
    """A deterministic `.npz` (readable by `np.load`): entries sorted by name, fixed timestamps, deflate."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", allowZip64=True) as zf:
        for name in sorted(arrays):
            a = io.BytesIO()
            np.lib.format.write_array(a, np.asanyarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
            info.external_attr = 0o644 << 16
            zf.writestr(info, a.getvalue(), compress_type=zipfile.ZIP_DEFLATED, compresslevel=level)
    return buf.getvalue()


def shard_arrays(samples: list[Sample], obj: str, shard_index: int, seed: int, dataset_hash: str = "",
                 grasp_db_sha256: str = "") -> dict[str, np.ndarray]:
    """The arrays of a shard (see the module docstring), `payload_sha256` included."""
    A = {
        "depth": quantize_depth(np.stack([s.depth for s in samples])),
        "label": np.stack([s.label for s in samples]).astype(np.float64),
        "label_pose": np.stack([s.label_pose for s in samples]).astype(np.float64),
        "object_pose": np.stack([s.object_pose for s in samples]).astype(np.float64),
        "grasp_index": np.array([s.grasp_index for s in samples], np.int32),
        "penalty": np.array([s.penalty for s in samples], np.float64),
        "distance": np.array([s.distance for s in samples], np.float64),
        "object_pixels": np.array([s.object_pixels for s in samples], np.int32),
        "sample_index": np.array([s.sample_index for s in samples], np.int64),
        "spawn_key": np.array([[object_key(obj), s.sample_index] for s in samples], np.int64),
        "redraws": np.array([[s.redraws[r] for r in REDRAW_REASONS] for s in samples], np.int32),
        "object": np.array(obj),
        "seed": np.array(int(seed), np.int64),
        "shard_index": np.array(int(shard_index), np.int64),
        "format_version": np.array(FORMAT_VERSION, np.int64),
        "dataset_hash": np.array(dataset_hash),
        "grasp_db_sha256": np.array(grasp_db_sha256),
    }
    A["payload_sha256"] = np.array(payload_digest(A))
    return A


_SHARD_KEYS = ("depth", "label", "label_pose", "object_pose", "grasp_index", "penalty", "distance", "object_pixels",
               "sample_index", "spawn_key", "redraws", "object", "seed", "shard_index", "format_version", "dataset_hash",
               "grasp_db_sha256", "payload_sha256")


def read_shard(path: str | Path, keys=None, verify: bool = True) -> dict[str, np.ndarray]:
    """Load a shard's arrays (all, or `keys`). With `verify` (needs all keys) the payload checksum is
    checked. Raises DatasetError naming the file when it is unreadable, incomplete or corrupt."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            files = set(z.files)
            missing = [k for k in _SHARD_KEYS if k not in files]
            if missing:
                raise DatasetError(f"{path}: not a dataset shard (missing {', '.join(missing)})")
            want = _SHARD_KEYS if (verify or keys is None) else keys
            A = {k: z[k] for k in want}
    except DatasetError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError, zlib_error()) as exc:
        raise DatasetError(f"{path}: unreadable shard ({type(exc).__name__}: {exc})") from exc
    if "format_version" in A and int(A["format_version"]) != FORMAT_VERSION:
        raise DatasetError(f"{path}: shard format version {int(A['format_version'])}, this graspbench reads {FORMAT_VERSION}")
    if verify:
        stored = str(A["payload_sha256"])
        digest = payload_digest(A)
        if digest != stored:
            raise DatasetError(f"{path}: checksum mismatch (stored {stored[:12]}…, content {digest[:12]}…): corrupt shard")
        n = len(A["depth"])
        bad = [k for k in _SHARD_KEYS if A[k].ndim > 0 and len(A[k]) != n]
        if bad:
            raise DatasetError(f"{path}: arrays of different lengths ({', '.join(bad)})")
    if keys is not None:
        A = {k: A[k] for k in keys}
    return A


def zlib_error():
    import zlib

    return zlib.error


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()

