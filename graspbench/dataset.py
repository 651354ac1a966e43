"""Training samples (Schmidt et al. 2018, §III-C) and the on-disk dataset: shards, manifest, reader.

One sample of object o, sample index k (all arrays in the camera frame of `graspbench.render`: x right,
y down, z forward, m):

1. its random stream: `sample_rng(seed, o, k)` = `default_rng(SeedSequence(seed, spawn_key=(object_key(o), k)))`,
   the k-th grandchild of `SeedSequence(seed)` — nothing else is drawn from, so a sample does not depend
   on which process made it, or in what order;
2.–3. its view (`graspbench.views.draw_view`, the one function evaluation draws its views with too):
2. the object pose T_cam_obj: a rotation uniform on SO(3) (a normalised 4-D Gaussian quaternion) about
   the centre of the mesh's bounding box; that centre at depth z uniform in
   [distance − distance_spread, distance + distance_spread] (0.42 ± 0.05 m: the paper's "distance
   variance of 5 cm" read as a uniform range — a bounded, symmetric spread that keeps every sample near
   the distance Z-compensation normalises to); lateral offset ("in_view", the default) uniform over the
   offsets that keep the projection of the whole mesh (its convex hull vertices, an exact test) at least
   `margin_px` inside the image — a draw where no offset fits is redrawn ("no_fit");
3. the depth image (`graspbench.render.DepthRenderer`, then `[dataset.noise]` when enabled); a draw whose image has fewer
   than `min_pixels` object pixels ("empty") or whose object touches the image border ("border") is
   redrawn and counted, never stored;
4. every grasp of the object's database moved into the camera frame, T_cam_gcp_i = T_cam_obj · T_obj_gcp_i,
   and Θ_best = argmin_i ‖p_i − p_Φ‖/θ + axisAngle(R_i, R_Φ)/ω (θ = 0.04 m, ω = π/16; ties: lowest i);
5. the label: Θ_best as (x, y, z, roll, pitch, yaw) with R = Rz(yaw)·Ry(pitch)·Rx(roll) and as a 4×4.

On disk (`data_dir()/datasets/<task>-<dataset hash[:12]>/`, see docs/dataset.md):

    manifest.json                      format, task and dataset hashes, config, camera, grasp databases,
                                       per-object counts, one entry per shard (file, samples, sha256, redraws,
                                       object_depth sums), "object_depth": the images' mean object-pixel depth
                                       and its spread (graspbench.training_depth; Z-compensation's target)
    shards/<object>-<index:04d>.npz    samples [index·shard_size, (index+1)·shard_size) of one object

A shard is a deterministic function of (dataset config, object, shard index): byte-identical for any
number of workers (fixed zip timestamps, sorted entries). Shard arrays (n samples, H×W pixels):

    depth          (n, H, W) uint16   depth along the optical axis in units of 0.1 mm (DEPTH_UNIT); 0 = background
    label          (n, 6) float64     GCP (x, y, z) m and (roll, pitch, yaw) rad, camera frame
    label_pose     (n, 4, 4) float64  T_cam_gcp of the selected grasp
    object_pose    (n, 4, 4) float64  T_cam_obj (object frame → camera frame)
    grasp_index    (n,) int32         row of the selected grasp in the object's grasp database
    penalty        (n,) float64       its selection penalty
    distance       (n,) float64       depth of the object's bounding-box centre, m
    object_pixels  (n,) int32         pixels with depth > 0
    sample_index   (n,) int64         k
    spawn_key      (n, 2) int64       (object_key(o), k): the sample's stream is SeedSequence(seed, spawn_key)
    redraws        (n, 3) int32       draws rejected before this sample, per REDRAW_REASONS
    seed, shard_index, format_version  () int64;  object  () str
    dataset_hash, grasp_db_sha256      () str: the configuration and the grasp database it was made from
    payload_sha256                     () str: SHA-256 over all other entries
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, NamedTuple

import numpy as np

from graspbench import paths
from graspbench.errors import GraspbenchError
from graspbench.io import arrays_digest, atomic_write_bytes, atomic_write_json
from graspbench.transforms import approach_alignment, make_pose, matrix_to_rpy, rpy_to_matrix
from graspbench.views import (REDRAW_REASONS, ObjectGeometry, add_depth_sums, border_touched,  # noqa: F401
                              depth_sums, depth_summary, draw_view, lateral_interval, object_depth_mean,
                              random_rotation, sample_object_pose)

FORMAT_VERSION = 1
DEPTH_UNIT = 1e-4  # m per uint16 step: 0.1 mm; storage rounds, so the stored depth is within 0.05 mm
MANIFEST = "manifest.json"
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


class DatasetError(GraspbenchError):
    """A dataset cannot be built, read or trusted (missing grasp database, corrupt shard, ...)."""


# ---------------------------------------------------------------------- locations and seeds
def dataset_dir(task) -> Path:
    """`data_dir()/datasets/<task name>-<task.stage_hash("dataset")[:12]>/`."""
    return paths.data_dir() / "datasets" / f"{task.name}-{task.stage_hash('dataset')[:12]}"


def object_key(name: str) -> int:
    """A stable 32-bit key of an object name (first 8 hex digits of its SHA-256)."""
    return int(hashlib.sha256(name.encode()).hexdigest()[:8], 16)


def sample_rng(seed: int, name: str, k: int) -> np.random.Generator:
    """The random stream of sample `k` of object `name`: `SeedSequence(seed, spawn_key=(object_key(name), k))`."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(object_key(name), int(k))))


def shard_name(obj: str, index: int) -> str:
    return f"{obj}-{index:04d}.npz"


# ---------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class SampleConfig:
    """The `[dataset]` section of a task (see graspbench.tasks). Lengths m, angles rad.

    phi: `(4, 4) float64` Φ, GCP pose in the camera frame, for the hand's approach axis (the task's
    `[dataset.phi]` is written for a GCP whose +z is the approach, as ARMAR-III's; `from_section` with
    another hand's `approach_axis` turns it so that that axis points where Φ's z does).
    noise: `graspbench.render.DepthNoise`."""

    seed: int = 0
    samples_per_object: int = 5000
    shard_size: int = 500
    distance: float = 0.42
    distance_spread: float = 0.05
    lateral: str = "in_view"
    lateral_max: float = 0.1
    margin_px: int = 2
    min_pixels: int = 20
    max_redraws: int = 200
    theta: float = 0.04
    omega: float = math.pi / 16
    phi: np.ndarray = field(default_factory=lambda: phi_pose())
    noise: Any = None

    @classmethod
    def from_section(cls, ds: dict[str, Any], approach_axis=(0.0, 0.0, 1.0)) -> SampleConfig:
        """The section as a config; `approach_axis` `(3,)`: the hand's (GCP frame), which Φ's z stands for."""
        from graspbench.render import DepthNoise

        d = {k: v for k, v in ds.items() if k not in ("phi", "noise")}
        phi = phi_pose(ds["phi"]["xyz"], ds["phi"]["rpy"])
        phi[:3, :3] = phi[:3, :3] @ approach_alignment(approach_axis)
        return cls(**d, phi=phi, noise=DepthNoise(**ds["noise"]))


def phi_pose(xyz=None, rpy=None) -> np.ndarray:
    """Φ as `(4, 4) float64` (camera frame) from xyz (m) and rpy (rad); defaults: `graspbench.tasks.DEFAULT_PHI_*`."""
    from graspbench.tasks import DEFAULT_PHI_RPY, DEFAULT_PHI_XYZ

    return make_pose(rpy_to_matrix(DEFAULT_PHI_RPY if rpy is None else rpy), DEFAULT_PHI_XYZ if xyz is None else xyz)


# ---------------------------------------------------------------------- grasp selection
def rotation_angles(R, R_ref) -> np.ndarray:
    """`R: (N, 3, 3)`, `R_ref: (3, 3)` → `(N,) float64` angle (rad, in [0, π]) of each R_refᵀ·R_i
    (the axis-angle difference), computed stably with atan2(‖sin‖, cos)."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    D = np.einsum("ji,njk->nik", np.asarray(R_ref, dtype=np.float64), R)  # R_refᵀ R_i
    cos = 0.5 * (np.trace(D, axis1=1, axis2=2) - 1.0)
    sin = 0.5 * np.linalg.norm(np.stack([D[:, 2, 1] - D[:, 1, 2], D[:, 0, 2] - D[:, 2, 0], D[:, 1, 0] - D[:, 0, 1]], 1), axis=1)
    return np.arctan2(sin, cos)


def grasp_penalties(T_cam_gcp, phi, theta: float, omega: float) -> np.ndarray:
    """The paper's penalty of each grasp: ‖p_i − p_Φ‖/θ + axisAngle(R_i, R_Φ)/ω.

    `T_cam_gcp: (N, 4, 4) float64` grasps, camera frame; `phi: (4, 4) float64` Φ, camera frame;
    θ in m, ω in rad. Returns `(N,) float64` (dimensionless)."""
    T = np.asarray(T_cam_gcp, dtype=np.float64).reshape(-1, 4, 4)
    phi = np.asarray(phi, dtype=np.float64)
    dp = np.linalg.norm(T[:, :3, 3] - phi[:3, 3], axis=1)
    return dp / theta + rotation_angles(T[:, :3, :3], phi[:3, :3]) / omega


def select_grasp(T_cam_gcp, phi, theta: float, omega: float) -> tuple[int, float]:
    """Θ_best: (index of the lowest penalty — the first on ties, its penalty)."""
    p = grasp_penalties(T_cam_gcp, phi, theta, omega)
    i = int(np.argmin(p))
    return i, float(p[i])


def label_of(T) -> np.ndarray:
    """`(4, 4)` GCP pose (camera frame) → `(6,) float64` label (x, y, z) m, (roll, pitch, yaw) rad."""
    T = np.asarray(T, dtype=np.float64)
    return np.concatenate([T[:3, 3], matrix_to_rpy(T[:3, :3])])


# ---------------------------------------------------------------------- one sample
@dataclass
class Sample:
    """One training sample. depth: `(H, W) float32, m` (before storage rounding); poses `(4, 4) float64`,
    camera frame; label `(6,) float64`; redraws: rejected draws per REDRAW_REASONS."""

    object: str
    sample_index: int
    depth: np.ndarray
    object_pose: np.ndarray
    label_pose: np.ndarray
    label: np.ndarray
    grasp_index: int
    penalty: float
    distance: float
    object_pixels: int
    redraws: dict[str, int]


class ObjectSampler:
    """Makes the samples of one object: its geometry, its grasps (`grasps: (N, 4, 4) float64`, GCP poses
    in the object frame), a camera and a `DepthRenderer` (built here unless given; one per process)."""

    def __init__(self, geom: ObjectGeometry, grasps, camera, cfg: SampleConfig, renderer=None):
        from graspbench.render import DepthRenderer

        self.geom, self.camera, self.cfg = geom, camera, cfg
        self.grasps = np.ascontiguousarray(np.asarray(grasps, dtype=np.float64).reshape(-1, 4, 4))
        if len(self.grasps) == 0:
            raise DatasetError(f"{geom.name}: the grasp database has no grasps")
        self.renderer = renderer or DepthRenderer.for_mesh(geom.vertices, geom.faces, camera, name=geom.name)

    def close(self) -> None:
        self.renderer.close()

    def sample(self, k: int) -> Sample:
        """Sample `k` (deterministic in (cfg.seed, object, k)): its view (`graspbench.views.draw_view`,
        the same function evaluation draws with), then the label. Raises DatasetError after
        `max_redraws` rejected draws, RenderError on NaN depth."""
        cfg = self.cfg
        rng = sample_rng(cfg.seed, self.geom.name, k)
        view, redraws = draw_view(rng, self.geom, self.camera, cfg, self.renderer)
        if view is None:
            raise DatasetError(
                f"{self.geom.name}: sample {k}: no valid view in {cfg.max_redraws} draws ({redraws}); "
                f"the object (radius {self.geom.radius * 1000:.0f} mm about its centre) may be too large for the "
                f"camera's {math.degrees(self.camera.fovy):.0f}° field of view at {cfg.distance:.2f} m, or lateral/min_pixels "
                "settings reject every view")
        T = view.T_cam_obj
        T_cam_gcp = np.matmul(T, self.grasps)
        i, pen = select_grasp(T_cam_gcp, cfg.phi, cfg.theta, cfg.omega)
        return Sample(self.geom.name, int(k), view.depth, T, T_cam_gcp[i], label_of(T_cam_gcp[i]), i, pen, view.z,
                      view.object_pixels, view.redraws)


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


# ---------------------------------------------------------------------- shard generation (any process)
_WORKER: dict[str, Any] = {"samplers": {}, "notify": None}
_SAMPLER_CACHE = 4


def _sampler(job: dict[str, Any]) -> ObjectSampler:
    from graspbench.grasp_db import read_db
    from graspbench.render import PinholeCamera

    cache: dict = _WORKER["samplers"]
    key = (job["object"], job["config_sha"])
    if key in cache:
        cache[key] = cache.pop(key)  # most recently used last
        return cache[key]
    geom = ObjectGeometry.load(job["object"])
    if geom.mesh_sha256 != job["mesh_sha256"]:
        raise DatasetError(f"{job['object']}: its mesh changed while the dataset was being built")
    db_file = Path(job["db_path"])
    if not db_file.is_absolute():  # relative to the data folder (a Ray worker's is a copy of the driver's)
        db_file = paths.data_dir() / db_file
    db = read_db(db_file)
    if db.payload_sha256 != job["db_sha256"]:
        raise DatasetError(f"{job['db_path']}: the grasp database changed while the dataset was being built")
    c = job["camera"]
    camera = PinholeCamera(c["width"], c["height"], math.radians(c["fovy_deg"]), c["near"], c["far"])
    s = ObjectSampler(geom, db.poses[: job["grasps"]], camera,
                      SampleConfig.from_section(job["dataset"], job.get("approach_axis", (0.0, 0.0, 1.0))))
    while len(cache) >= _SAMPLER_CACHE:
        old = cache.pop(next(iter(cache)))
        old.close()
    cache[key] = s
    return s


def generate_shard(job: dict[str, Any]) -> dict[str, Any]:
    """Make one shard from a job dict built by `build_dataset` (object, shard index, sample range,
    config, grasp database, output name). Returns the shard's manifest entry with its file's bytes
    under "data": the process that owns the dataset folder writes it (`write_shard`), so a worker on
    another machine needs no shared filesystem."""
    t0 = time.perf_counter()
    sampler = _sampler(job)
    samples = []
    notify = _WORKER.get("notify")
    last = 0
    for k in range(job["start"], job["stop"]):
        samples.append(sampler.sample(k))
        if notify is not None and (len(samples) - last >= 25):
            notify(len(samples) - last)
            last = len(samples)
    if notify is not None and len(samples) > last:
        notify(len(samples) - last)
    A = shard_arrays(samples, job["object"], job["shard_index"], job["dataset"]["seed"], job["config_sha"],
                     job["db_sha256"])
    data = npz_bytes(A)
    out = Path(job["path"])
    redraws = np.asarray(A["redraws"]).sum(axis=0)
    return {
        "file": f"shards/{out.name}",
        "object": job["object"],
        "index": job["shard_index"],
        "start": job["start"],
        "samples": len(samples),
        "sha256": hashlib.sha256(data).hexdigest(),
        "payload_sha256": str(A["payload_sha256"]),
        "bytes": len(data),
        "redraws": {r: int(v) for r, v in zip(REDRAW_REASONS, redraws)},
        "object_depth": depth_sums(A["depth"], DEPTH_UNIT),
        "seconds": round(time.perf_counter() - t0, 3),
        "data": data,
    }


def write_shard(folder: Path, entry: dict[str, Any]) -> dict[str, Any]:
    """Write the shard an entry of `generate_shard` carries (atomically) under `folder`; returns the
    entry without its bytes (what the manifest keeps)."""
    entry = dict(entry)
    data = entry.pop("data")
    atomic_write_bytes(folder / entry["file"], data)
    return entry


def _worker_init(env: dict[str, str], q) -> None:
    os.environ.update(env)
    _WORKER["notify"] = q.put


# ---------------------------------------------------------------------- building
@dataclass
class BuildProgress:
    """Passed to the `progress` callback of `build_dataset` (in the calling process).

    kind: "start", "plan" (grasp databases being planned), "samples" (samples made), "shard" (a shard
    written; `shard` holds its manifest entry), "done". samples_done/samples_total count this dataset
    (shards already on disk included); new_samples counts this run; seconds: wall time since this run
    started making samples (after planning and checks)."""

    kind: str
    samples_done: int
    samples_total: int
    new_samples: int
    shards_done: int
    shards_total: int
    seconds: float
    shard: dict[str, Any] | None = None
    message: str = ""

    @property
    def rate(self) -> float:
        """New samples per second in this run."""
        return self.new_samples / self.seconds if self.seconds > 0 else 0.0

    @property
    def seconds_left(self) -> float:
        r = self.rate
        return (self.samples_total - self.samples_done) / r if r > 0 else float("nan")


@dataclass
class BuildResult:
    path: Path
    manifest: dict[str, Any]
    new_shards: int
    kept_shards: int
    rewritten: list[str]
    seconds: float
    backend: str
    planned: list[str]

    @property
    def samples(self) -> int:
        return int(self.manifest["counts"]["samples"])


def _grasp_databases(task, plan_missing: bool, progress, t0: float, be=None) -> tuple[dict[str, Any], list[str]]:
    """Per training object: its database path, checksum and grasp count; plans missing ones first."""
    from graspbench.grasp_db import db_path, read_db

    from graspbench.hands.registry import hand_hash_of

    hand = task.config["hand"]
    objects = task.config["objects"]["train"]
    planner = task.config["planner"]
    current = hand_hash_of(hand)
    # a database recording another hand hash (the hand was edited since) is not this hand's: plan it again
    missing = [o for o in objects if not db_path(hand, o).is_file()
               or read_db(db_path(hand, o)).meta.get("hand_hash") not in (None, current)]
    planned: list[str] = []
    if missing:
        cmd = (f"python -m graspbench plan --objects {' '.join(missing)} --hand {hand} --seed {planner['seed']} "
               f"--grasps {planner['grasps']}" + (f" --preset {planner['preset']}" if planner["preset"] != "default" else ""))
        if not plan_missing:
            raise DatasetError(f"no grasp database for {', '.join(missing)} (hand {hand}, hash {current}) under "
                               f"{db_path(hand, missing[0]).parent}; run: {cmd}")
        try:
            from graspbench.planner import plan_objects
        except ImportError as exc:  # pragma: no cover
            raise DatasetError(f"no grasp database for {', '.join(missing)}; the planner is unavailable ({exc}); run: {cmd}") from exc
        from graspbench.tasks import planner_config

        if progress:
            progress(BuildProgress("plan", 0, 0, 0, 0, 0, time.perf_counter() - t0,
                                   message=f"planning grasps for {', '.join(missing)} ({planner['grasps']} each)"))
        def relay(e) -> None:  # one line per planned object
            if progress and getattr(e, "kind", "") == "done" and getattr(e, "result", None) is not None:
                r = e.result
                progress(BuildProgress("plan", 0, 0, 0, 0, 0, time.perf_counter() - t0,
                                       message=f"  [{e.objects_done}/{e.objects_total}] {r.object}: {r.accepted} grasps, "
                                               f"{r.attempts} attempts, {r.seconds:.1f} s ({r.status})"))

        results = plan_objects(missing, hand=hand, config=planner_config(planner), seed=planner["seed"], progress=relay,
                               backend=be if be is not None and be.name != "local" else None)
        empty = [r.object for r in results if r.accepted == 0]
        if empty:
            raise DatasetError(f"the planner found no grasp for {', '.join(empty)} (hand {hand}); "
                               "see `python -m graspbench grasps` and drop these objects from the task")
        planned = missing
    dbs: dict[str, Any] = {}
    for o in objects:
        path = db_path(hand, o)
        db = read_db(path)
        seed = db.meta.get("seed")
        if seed is not None and int(seed) != int(planner["seed"]):
            raise DatasetError(f"{path}: planned with seed {seed}, the task's [planner] seed is {planner['seed']}; "
                               f"replan it (python -m graspbench plan --objects {o} --seed {planner['seed']} --force) "
                               "or change the task")
        if len(db) == 0:
            raise DatasetError(f"{path}: the grasp database of {o} has no grasps; drop {o} from the task or replan it")
        n = min(len(db), int(planner["grasps"]))
        dbs[o] = {"path": str(path), "sha256": db.payload_sha256, "grasps": n, "grasps_in_file": len(db),
                  "status": db.meta.get("status")}
    return dbs, planned


def _new_manifest(task, dbs: dict[str, Any], geoms: dict[str, ObjectGeometry], backend: str) -> dict[str, Any]:
    from graspbench import __version__
    from graspbench.hands import load_hand

    cfg = task.config
    camera = task.camera()
    hand = load_hand(cfg["hand"])
    return {
        "format": "graspbench depth dataset",
        "format_version": FORMAT_VERSION,
        "task": task.name,
        "task_file": str(task.path),
        "task_hash": task.hash,
        "dataset_hash": task.stage_hash("dataset"),
        "config": task.stage_config("dataset"),
        "camera": camera.to_dict(),
        "frame": "camera: x right, y down, z forward (optical axis); m, rad",
        "depth": {"dtype": "uint16", "unit_m": DEPTH_UNIT, "background": 0, "along": "optical axis (z)",
                  "shape": [camera.height, camera.width]},
        "label": {"order": ["x", "y", "z", "roll", "pitch", "yaw"], "rotation": "R = Rz(yaw)·Ry(pitch)·Rx(roll)",
                  "of": "GCP of the selected grasp, camera frame"},
        "hand": {"name": cfg["hand"], "approach_axis": list(hand.approach_axis)},
        "objects": {o: {"grasp_db": dbs[o], "mesh_sha256": geoms[o].mesh_sha256,
                        "radius_m": geoms[o].radius, "object_key": object_key(o)} for o in cfg["objects"]["train"]},
        "shards": [],
        "counts": {},
        "redraws": {},
        "complete": False,
        "render_backend": backend,
        "graspbench_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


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


def _finish_counts(m: dict[str, Any]) -> None:
    per_obj: dict[str, int] = {o: 0 for o in m["objects"]}
    red = dict.fromkeys(REDRAW_REASONS, 0)
    per_obj_red: dict[str, dict[str, int]] = {o: dict.fromkeys(REDRAW_REASONS, 0) for o in m["objects"]}
    for s in m["shards"]:
        per_obj[s["object"]] += s["samples"]
        for r in REDRAW_REASONS:
            red[r] += s["redraws"][r]
            per_obj_red[s["object"]][r] += s["redraws"][r]
    for o in m["objects"]:
        m["objects"][o]["samples"] = per_obj[o]
        m["objects"][o]["redraws"] = per_obj_red[o]
    m["counts"] = {"samples": sum(per_obj.values()), "shards": len(m["shards"]), "per_object": per_obj,
                   "bytes": sum(s["bytes"] for s in m["shards"])}
    m["redraws"] = red
    parts = [s.get("object_depth") for s in m["shards"]]
    m["object_depth"] = (depth_summary(add_depth_sums(parts), {
        "kind": "dataset manifest", "task": m.get("task"), "dataset_hash": m.get("dataset_hash"),
        "shards": len(parts), "note": "from the stored images (uint16, 0.1 mm), all shards (training and validation "
                                      "split)"}) if parts and all(parts) else None)


def _shard_plan(task) -> list[tuple[str, int, int, int]]:
    ds = task.config["dataset"]
    n, size = ds["samples_per_object"], ds["shard_size"]
    out = []
    for o in task.config["objects"]["train"]:
        for i in range(math.ceil(n / size)):
            out.append((o, i, i * size, min(n, (i + 1) * size)))
    return out


def build_dataset(task, *, workers: int | None = None, progress: Callable[[BuildProgress], None] | None = None,
                  plan_missing: bool = True, max_shards: int | None = None, backend=None) -> BuildResult:
    """Build (or resume) the dataset of `task` under `dataset_dir(task)`; returns a BuildResult.

    Grasp databases that are missing are planned first with the task's `[planner]` section
    (`plan_missing=False`: DatasetError naming them and the command to run). Shards already on disk and
    valid are kept; a corrupt or foreign one is rewritten. Each shard is written atomically and the
    manifest after it, so an interrupted build resumes where it stopped. `workers` processes (default:
    all cores; spawn) render in parallel; the output is byte-identical for any number. `max_shards`
    stops after writing that many new shards (for tests and incremental builds). `backend`: "local"
    (default), "ray" or a `graspbench.workunits.Backend`; shards are byte-identical on either, and
    missing grasp databases are planned on it too."""
    from graspbench.io import LockedError, folder_lock
    from graspbench.workunits import make_backend

    t0 = time.perf_counter()
    workers = max(1, int(workers)) if workers is not None else max(1, min(os.cpu_count() or 1, 8))
    be = make_backend(backend, workers)
    if be.name != "local":
        be.start()  # an unreachable cluster fails here, before any folder is made
    folder = dataset_dir(task)
    try:
        with folder_lock(folder):
            return _build_locked(task, folder, workers, progress, plan_missing, max_shards, t0, be)
    except LockedError as exc:
        raise DatasetError(str(exc)) from exc
    finally:
        if be is not backend:  # made here from a name: a Ray cluster started for this call stops with it
            be.close()


def _build_locked(task, folder: Path, workers: int, progress, plan_missing: bool, max_shards, t0: float,
                  be=None) -> BuildResult:
    from graspbench.render import select_backend

    dbs, planned = _grasp_databases(task, plan_missing, progress, t0, be)
    geoms = {o: ObjectGeometry.load(o) for o in task.config["objects"]["train"]}
    backend = select_backend()
    fresh = _new_manifest(task, dbs, geoms, backend)
    mpath = folder / MANIFEST
    kept_entries: dict[tuple[str, int], dict[str, Any]] = {}
    rewritten: list[str] = []
    if mpath.is_file():
        old = read_manifest(folder)
        if old.get("dataset_hash") != fresh["dataset_hash"]:
            raise DatasetError(f"{mpath}: belongs to another configuration (dataset hash {old.get('dataset_hash', '?')[:12]}, "
                               f"this task {fresh['dataset_hash'][:12]}); delete the folder")
        for o, info in old["objects"].items():
            new = fresh["objects"].get(o)
            if new and (info["grasp_db"]["sha256"] != new["grasp_db"]["sha256"] or
                        info["grasp_db"]["grasps"] != new["grasp_db"]["grasps"]):
                raise DatasetError(f"{folder}: the grasp database of {o} ({new['grasp_db']['path']}) changed since its "
                                   "shards were written; delete the dataset folder to rebuild it with the new grasps")
            if new and info.get("mesh_sha256") != new["mesh_sha256"]:
                raise DatasetError(f"{folder}: the mesh of {o} changed since its shards were written; delete the folder")
        fresh["created"] = old.get("created", fresh["created"])
        for s in old["shards"]:
            kept_entries[(s["object"], s["index"])] = s
    plan = _shard_plan(task)
    shards_dir = folder / "shards"
    shards_dir.mkdir(parents=True, exist_ok=True)
    entries: dict[tuple[str, int], dict[str, Any]] = {}
    todo = []
    for o, i, start, stop in plan:
        p = shards_dir / shard_name(o, i)
        e = kept_entries.get((o, i))
        if p.is_file():
            if e and e["samples"] == stop - start and e.get("sha256") == file_sha256(p):
                if "object_depth" not in e:  # a shard from before the manifest recorded its images' depth
                    e = {**e, "object_depth": depth_sums(read_shard(p, keys=("depth",), verify=False)["depth"],
                                                         DEPTH_UNIT)}
                entries[(o, i)] = e
                continue
            try:  # on disk, not (or differently) in the manifest: adopt it if it is whole and is this shard
                A = read_shard(p)
                if (str(A["object"]) == o and int(A["shard_index"]) == i and len(A["depth"]) == stop - start
                        and int(A["sample_index"][0]) == start and str(A["dataset_hash"]) == fresh["dataset_hash"]
                        and str(A["grasp_db_sha256"]) == dbs[o]["sha256"]):
                    data = p.read_bytes()
                    entries[(o, i)] = {
                        "file": f"shards/{p.name}", "object": o, "index": i, "start": start, "samples": stop - start,
                        "sha256": hashlib.sha256(data).hexdigest(), "payload_sha256": str(A["payload_sha256"]),
                        "bytes": len(data), "seconds": None, "object_depth": depth_sums(A["depth"], DEPTH_UNIT),
                        "redraws": {r: int(v) for r, v in zip(REDRAW_REASONS, A["redraws"].sum(axis=0))}}
                    continue
            except DatasetError:
                pass
            rewritten.append(p.name)
        todo.append((o, i, start, stop))
    for stray in shards_dir.glob(".*.tmp"):  # temporary files of a killed run
        stray.unlink(missing_ok=True)
    total = sum(stop - start for _, _, start, stop in plan)
    done = sum(e["samples"] for e in entries.values())
    kept = len(entries)
    m = fresh

    def write_manifest(complete: bool) -> None:
        m["shards"] = [entries[(o, i)] for o, i, _, _ in plan if (o, i) in entries]
        m["complete"] = complete
        m["updated"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        _finish_counts(m)
        atomic_write_json(mpath, m)

    write_manifest(complete=not todo)
    if max_shards is not None:
        todo = todo[: max(0, int(max_shards))]
    state = {"new": 0, "done": done}
    t_samples = time.perf_counter()

    def emit(kind: str, shard=None) -> None:
        if progress:
            progress(BuildProgress(kind, state["done"], total, state["new"], len(entries), len(plan),
                                   time.perf_counter() - t_samples, shard))

    emit("start")
    jobs = []
    cfg = task.config
    config_sha = task.stage_hash("dataset")
    from graspbench.hands import load_hand

    approach_axis = load_hand(cfg["hand"]).approach_axis  # Φ is turned to this hand's approach (SampleConfig)
    for o, i, start, stop in todo:
        jobs.append({"object": o, "shard_index": i, "start": start, "stop": stop, "config_sha": config_sha,
                     "dataset": cfg["dataset"], "camera": cfg["camera"], "db_path": _data_relative(dbs[o]["path"]),
                     "db_sha256": dbs[o]["sha256"], "grasps": dbs[o]["grasps"], "mesh_sha256": geoms[o].mesh_sha256,
                     "approach_axis": list(approach_axis), "path": shard_name(o, i)})

    def finished(entry: dict[str, Any]) -> None:
        entry = write_shard(folder, entry)
        key = (entry["object"], entry["index"])
        entries[key] = entry
        write_manifest(complete=len(entries) == len(plan))
        emit("shard", entry)

    local = be is None or be.name == "local"
    if jobs and local and workers == 1 and backend == _current_backend():
        last_emit = [0.0]

        def notify(n: int) -> None:
            state["new"] += n
            state["done"] += n
            now = time.perf_counter()
            if now - last_emit[0] > 0.5:
                emit("samples")
                last_emit[0] = now

        _WORKER["notify"] = notify
        try:
            for job in jobs:
                finished(generate_shard(job))
        finally:
            _WORKER["notify"] = None
            _close_samplers()
    elif jobs and local:
        _run_pool(jobs, workers, backend, state, finished, emit)
    elif jobs:
        _run_units(be, jobs, task, backend, state, finished, emit)
    state["done"] = sum(e["samples"] for e in entries.values())
    state["new"] = state["done"] - done
    write_manifest(complete=len(entries) == len(plan))
    emit("done")
    return BuildResult(folder, m, len(entries) - kept, kept, rewritten, time.perf_counter() - t0, backend, planned)


def _data_relative(path: str) -> str:
    """A path under the data folder as relative to it (workers resolve it against theirs)."""
    try:
        return str(Path(path).resolve().relative_to(paths.data_dir().resolve()))
    except ValueError:
        return str(path)


def _run_units(be, jobs, task, gl: str, state, finished, emit) -> None:
    """The shards on a remote backend (Ray): the objects' asset folders and grasp databases travel
    with the units; each shard's bytes come back and `finished` writes them here."""
    from graspbench.render import backend_env
    from graspbench.workunits import Shipment, ship_grasp_dbs, ship_objects

    objects = list(dict.fromkeys(j["object"] for j in jobs))
    ship = Shipment()
    ship_objects(ship, objects, hulls=False)  # the visual mesh only: rendering needs no decomposition
    ship_grasp_dbs(ship, task.config["hand"], objects)

    def counted(n: int) -> None:
        state["done"] += n
        state["new"] += n

    be.map(generate_shard, jobs, finished=finished, counted=counted, count=lambda e: e["samples"],
           tick=lambda: emit("samples"), env=backend_env(gl), ship=ship)


def _current_backend() -> str:
    from graspbench.render import gl_backend

    return gl_backend()


def _close_samplers() -> None:
    for s in _WORKER["samplers"].values():
        s.close()
    _WORKER["samplers"].clear()


def _run_pool(jobs, workers: int, backend: str, state, finished, emit) -> None:
    from graspbench.parallel import run_pool

    def counted(n: int) -> None:
        state["done"] += n
        state["new"] += n

    run_pool(generate_shard, jobs, workers, backend, _worker_init, finished, counted, lambda: emit("samples"))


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


# ---------------------------------------------------------------------- pictures
def draw_sample(path: str | Path, index: int, out: str | Path, axis_length: float = 0.06) -> Path:
    """A PNG of sample `index`: the depth image (grey, near = light) and the same image with the selected
    grasp drawn in — the GCP position (dot), its approach axis (arrow, `axis_length` m from the GCP) and
    the GCP's x/y axes, projected with the dataset's camera — like Figs. 3 and 6 of Schmidt et al.
    Written atomically; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ds = Dataset(path)
    s = ds.get(index)
    cam = ds.camera
    depth = s["depth"]
    T = s["label_pose"]
    a = T[:3, :3] @ np.asarray(ds.manifest["hand"]["approach_axis"], dtype=np.float64)
    p0 = T[:3, 3]
    img = np.ma.masked_where(depth <= 0, depth)
    lo, hi = (float(depth[depth > 0].min()), float(depth[depth > 0].max())) if (depth > 0).any() else (0.0, 1.0)
    cmap = matplotlib.colormaps["gray_r"].with_extremes(bad="black")
    fig, axes = plt.subplots(1, 2, figsize=(9.6, 5.4))
    for ax in axes:
        ax.imshow(img, cmap=cmap, vmin=lo - 0.02, vmax=hi + 0.01, extent=(0, cam.width, cam.height, 0),
                  interpolation="nearest")
        ax.set_xlim(0, cam.width)
        ax.set_ylim(cam.height, 0)
        ax.set_xticks([])
        ax.set_yticks([])
    ax = axes[1]
    uv0 = cam.project(p0[None])[0]
    # The hand's approach: an arrow from `axis_length` behind the GCP (where the hand comes from) to it.
    back = cam.project((p0 - axis_length * a)[None])[0]
    ax.annotate("", xy=uv0, xytext=back, arrowprops=dict(arrowstyle="-|>", color="deepskyblue", lw=2.5))
    for col, vec in (("tab:red", T[:3, 0]), ("tab:green", T[:3, 1])):
        uv1 = cam.project((p0 + 0.5 * axis_length * vec)[None])[0]
        ax.annotate("", xy=uv1, xytext=uv0, arrowprops=dict(arrowstyle="-|>", color=col, lw=1.2))
    ax.plot(*uv0, "o", color="orange", markersize=7, markeredgecolor="black")
    lab = s["label"]
    axes[0].set_title(f"{s['object']} #{s['sample_index']} — depth {lo:.3f}–{hi:.3f} m", fontsize=10)
    ax.set_title(f"grasp {s['grasp_index']} (penalty {s['penalty']:.2f}): GCP ({lab[0] * 1000:.0f}, "
                 f"{lab[1] * 1000:.0f}, {lab[2] * 1000:.0f}) mm\nrpy ({math.degrees(lab[3]):.0f}°, "
                 f"{math.degrees(lab[4]):.0f}°, {math.degrees(lab[5]):.0f}°); blue: approach (6 cm), red/green: GCP x/y",
                 fontsize=9)
    fig.tight_layout()
    from graspbench.viz import save_figure

    return save_figure(fig, out)
