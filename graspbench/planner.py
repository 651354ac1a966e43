"""The analytic grasp planner (Simox's surface-normal `GenericGraspPlanner`) and the stage that fills
the grasp database.

One attempt (`GraspPlanner.attempt`), all in the object frame (the object sits at the world origin):

1. sample a surface point of the object's visual mesh and its outward face normal n — area-uniform
   (`sampling="area"`), or Simox's way (`"simox"`: a uniform face index, barycentric b0 = U,
   b1 = (1 − b0)·U, b2 = the rest, biased toward the face's first vertex);
2. put the GCP (or the preshape's TCP, see `pose_preshape_tcp`) at the point with the hand's approach
   axis along −n and a roll about it — uniform in [0, 2π) (`roll="uniform"`) or Simox's cube-based
   roll (`"simox"`: a vector with components U[−1, 1] projected onto the tangent plane);
3. retreat along +n until the open (or preshaped) hand is collision-free, on a 1 mm grid out to 1 m
   (`graspbench.sim.approach.retreat_until_free`); no free pose: rejected;
4. close the hand (`close_hand`, Simox's `closeActors`); with `palm_contacts` (the "simox" preset)
   add palm contacts: every static link within 3 mm of the object (`contacts_of_links`);
5. fewer than two contacts: up to 10 times, re-open, move the hand 5 mm further **away** from the
   object along +n, stop if it collides, re-close; the first pose that gives ≥ 2 finger contacts is
   kept and its palm contacts added (Simox's `moveEEFAway(approachDir = n, 5 mm, 10)`, "retreating hand
   (small object)"; see docs/planner.md for why "away" and not "closer");
6. accept if force closure holds (`GraspScorer.force_closure`, the fast exact test) and the quality
   (computed only then: the 6-D hull is the expensive part) is ≥ `min_quality` under the acceptance
   protocol. Both are the hand's unless the config names them: `protocol = "hand"` (the presets) is the
   hand's `protocol` in hand.toml — "simox" (the paper's) unless the hand says otherwise — and
   `min_quality = None` the hand's `min_quality`, else 0.01 (Simox's demo). Two-pad grippers say
   "soft" (soft-finger contacts: a point contact per pad is never force closure) and 0 (see
   docs/planner.md: the soft epsilon of a pinch is bounded by the torsion term).

Randomness: attempt k of object `name` with seed s draws from
`default_rng(SeedSequence(s, spawn_key=(object_key(name), k)))` — the k-th grandchild of
`SeedSequence(s)` — and nothing else, so an attempt's outcome does not depend on which process ran it,
in what order, or in how many batches. The database keeps the first N accepted grasps in attempt order.

`plan_objects` is the resumable, parallel stage: per object it continues from the database's next
attempt index, runs attempt batches in a process pool (workers rebuild hand, object and scene from
their names), commits batches in attempt order and checkpoints every few accepted grasps or seconds.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing
import os
import time
from collections import Counter, OrderedDict
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from graspbench.errors import GraspbenchError
from graspbench.grasp_db import (
    GraspDatabase,
    GraspDatabaseError,
    approach_coverage,
    db_path,
    grasps_dir,
    read_db,
    write_db,
)

# Attempt outcomes, in the order the attempt can fail.
OUTCOMES = ("no_free_pose", "low_contacts", "not_force_closure", "low_quality", "accepted")


class PlannerError(GraspbenchError, ValueError):
    """A planner configuration is invalid (unknown preset, field or value)."""


# ---------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class PlannerConfig:
    """Every knob of the planner. Lengths in m, times in s. JSON round-trip: `to_dict`/`from_dict`.

    Behaviour (changes which grasps are found; a database resumes only with the same values):
      sampling: "area" (area-uniform points) or "simox" (uniform face, Simox's biased barycentrics).
      roll: "uniform" (angle U[0, 2π)) or "simox" (Simox's cube-based random vector).
      preshape: hand preshape to open to and close from; None = the open hand (Simox's demo).
      pose_preshape_tcp: with a preshape that names a TCP site, put that site on the surface point
        instead of the GCP (Simox does; the GCP pose is stored either way).
      retreat_step, max_retreat: the retreat grid and its limit (Simox: 1 mm, 1000 steps).
      closing_method: `close_hand` method ("engine", the compiled evaluation engine, or "naive",
        Simox's stepping: the same grasps, so it is not part of what a resumed database must match).
      contact_distance: distance (m) within which a link whose last step hit counts as a contact.
      palm_contacts, palm_contact_distance: add static-link contacts within this distance (3 mm), as
        Simox's planner does ("simox" preset). Off by default: `evaluate_grasp` and the robustness
        evaluation count finger contacts only, and a database grasp should pass them.
      low_contact_retries, low_contact_step, low_contact_direction: the low-contact moves: count,
        step (m), "away" (+n, Simox's moveEEFAway) or "closer" (−n).
      min_contacts: fewer contacts than this reject the attempt (2).
      require_force_closure, protocol, min_quality: acceptance (quality under `protocol`; "hand" =
        the hand's `protocol` in hand.toml; min_quality None = the hand's `min_quality`, else
        DEFAULT_MIN_QUALITY; both resolved by `resolve_config` before planning, so a database records
        concrete values).
    Budget (how long to search; never changes which grasps are found, only how many):
      grasps: accepted grasps wanted per object.
      max_attempts: attempt indices per object, over all runs (the database resumes below it).
      timeout: compute seconds per object and run (attempt time, summed over workers).
      give_up_after: stop an object that has 0 accepted grasps after this many attempts.
      checkpoint_every, checkpoint_seconds: write the database every this many new accepted grasps or
        seconds of wall time.
    """

    name: str = "default"
    sampling: str = "area"
    roll: str = "uniform"
    preshape: str | None = None
    pose_preshape_tcp: bool = True
    retreat_step: float = 0.001
    max_retreat: float = 1.0
    closing_method: str = "engine"
    contact_distance: float = 0.01
    palm_contacts: bool = False
    palm_contact_distance: float = 0.003
    low_contact_retries: int = 10
    low_contact_step: float = 0.005
    low_contact_direction: str = "away"
    min_contacts: int = 2
    require_force_closure: bool = True
    protocol: str = "hand"
    min_quality: float | None = None
    grasps: int = 250
    max_attempts: int = 10000
    timeout: float = 600.0
    give_up_after: int = 1000
    checkpoint_every: int = 50
    checkpoint_seconds: float = 10.0

    _CHOICES = {"sampling": ("area", "simox"), "roll": ("uniform", "simox"), "closing_method": ("engine", "fast", "naive"),
                "low_contact_direction": ("away", "closer")}
    # Fields that do not decide which grasps an attempt yields (`closing_method`: the engine and the
    # reference loop close identically, tests/test_engine.py).
    BUDGET_FIELDS = ("name", "grasps", "max_attempts", "timeout", "give_up_after", "checkpoint_every",
                     "checkpoint_seconds", "closing_method")

    def __post_init__(self):
        for key, allowed in self._CHOICES.items():
            if getattr(self, key) not in allowed:
                raise PlannerError(f"planner config: {key}={getattr(self, key)!r} is not one of {', '.join(allowed)}")
        positive = ("retreat_step", "max_retreat", "contact_distance", "low_contact_step", "grasps",
                    "max_attempts", "timeout", "checkpoint_every", "checkpoint_seconds")
        for key in positive:
            if not getattr(self, key) > 0:
                raise PlannerError(f"planner config: {key} must be > 0, got {getattr(self, key)!r}")
        for key in ("palm_contact_distance", "low_contact_retries", "min_contacts", "min_quality", "give_up_after"):
            if getattr(self, key) is not None and getattr(self, key) < 0:
                raise PlannerError(f"planner config: {key} must be ≥ 0, got {getattr(self, key)!r}")
        from graspbench.quality import protocol_names

        if self.protocol != "hand" and self.protocol not in protocol_names():
            raise PlannerError(f"planner config: protocol={self.protocol!r} is not one of hand (the hand's own), "
                               f"{', '.join(protocol_names())}")

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PlannerConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise PlannerError(f"planner config: unknown field(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(known))}")
        return cls(**d)

    def behaviour(self) -> dict[str, Any]:
        """The fields that decide which grasps an attempt yields (what a resumed database must match)."""
        return {k: v for k, v in self.to_dict().items() if k not in self.BUDGET_FIELDS}

    def with_(self, **overrides) -> PlannerConfig:
        """A copy with some fields replaced (None values are ignored)."""
        return replace(self, **{k: v for k, v in overrides.items() if v is not None})


PRESETS: dict[str, PlannerConfig] = {
    # Simox v2.3.74's GenericGraspPlanner + ApproachMovementSurfaceNormal as the paper used them:
    # biased point and roll sampling, palm contacts within 3 mm count for force closure.
    "simox": PlannerConfig(name="simox", sampling="simox", roll="simox", palm_contacts=True),
    # The two sampling biases fixed (area-uniform points, uniform roll), and the contact policy of
    # `evaluate_grasp` / `evaluate_robustness` (fingers only, no palm contacts), so every grasp in the
    # database is force closure under the evaluation too (with palm contacts, 3-7 % would not be).
    "default": PlannerConfig(name="default"),
}


DEFAULT_MIN_QUALITY = 0.01  # Simox's demo, on its normalised quality


def resolve_config(config: PlannerConfig, hand) -> PlannerConfig:
    """`config` with the hand's acceptance rule filled in: `protocol = "hand"` → `hand.protocol`
    (hand.toml; "simox" by default), `min_quality = None` → `hand.min_quality`, else DEFAULT_MIN_QUALITY."""
    if config.protocol == "hand":
        config = replace(config, protocol=hand.protocol)
    if config.min_quality is None:
        mq = getattr(hand, "min_quality", None)
        config = replace(config, min_quality=DEFAULT_MIN_QUALITY if mq is None else float(mq))
    return config


def get_config(preset: str = "default", **overrides) -> PlannerConfig:
    """A preset (`PRESETS`) with fields overridden (None values are ignored)."""
    if preset not in PRESETS:
        raise PlannerError(f"unknown planner preset {preset!r}; known: {', '.join(PRESETS)}")
    return PRESETS[preset].with_(**overrides)


# ---------------------------------------------------------------------- randomness and hashes
def object_key(name: str) -> int:
    """A stable 32-bit key of an object name (first 8 hex digits of its SHA-256)."""
    return int(hashlib.sha256(name.encode()).hexdigest()[:8], 16)


def attempt_rng(seed: int, object_name: str, attempt: int) -> np.random.Generator:
    """The random stream of one attempt: `SeedSequence(seed).spawn(..)[object_key].spawn(..)[attempt]`."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(object_key(object_name), int(attempt))))


def mesh_hash(asset) -> str:
    """SHA-256 (hex, 16 digits) of an object's visual mesh and collision hulls (float64/int64 bytes)."""
    h = hashlib.sha256()
    for v, f in [(asset.mesh.vertices, asset.mesh.faces), *asset.hulls]:
        h.update(np.ascontiguousarray(v, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(f, dtype=np.int64).tobytes())
    return h.hexdigest()[:16]


def hand_hash(hand) -> str:
    """The hand's content hash (`graspbench.hands.registry.hand_hash`: manifest, model text and every
    file the model reads), 16 hex digits."""
    from graspbench.hands.registry import hand_hash as content_hash

    return content_hash(hand)


#: What grasp quality is computed on (recorded in every grasp database; a database scored on another
#: basis is not resumed): "surface" = the object's repaired surface mesh (docs/quality.md). Databases
#: without the field were scored on the convex hulls ("hulls").
QUALITY_MESH = "surface"


def scorer_for(asset, protocol: str = "simox"):
    """The `GraspScorer` of an object. The contacts come from MuJoCo on the collision hulls; the
    per-object constants they are scored against — Simox's object wrench space, centre and L, the
    classical epsilon's torque reference — come from the repaired surface mesh
    (`asset.surface_vertices/faces`, `asset.quality_reference`), so a grasp's quality does not depend
    on the convex decomposition (QUALITY_MESH)."""
    from graspbench.evaluation import GraspScorer

    return GraspScorer(protocol, asset.surface_vertices, asset.surface_faces, asset.quality_reference)


def scorer_set_for(asset, protocols):
    """`scorer_for` for several protocols on one closing (`graspbench.evaluation.ScorerSet`), on the
    same surface-mesh constants. protocols: names or `QualityProtocol`s, the headline first."""
    from graspbench.evaluation import ScorerSet

    return ScorerSet(protocols, asset.surface_vertices, asset.surface_faces, asset.quality_reference)


# ---------------------------------------------------------------------- one attempt
@dataclass
class AttemptResult:
    """What one attempt gave: `outcome` (one of OUTCOMES), `grasp` (a grasp-database row dict, see
    `graspbench.grasp_db`) when accepted, `seconds` of wall time and `cpu` seconds of CPU time in the
    process that ran it."""

    attempt: int
    outcome: str
    grasp: dict[str, Any] | None
    seconds: float
    cpu: float = 0.0


@dataclass(frozen=True)
class ObjectInfo:
    """What the planner knows about its object: hashes and size (m)."""

    name: str
    mesh_hash: str
    hand_hash: str
    extents: tuple[float, float, float]
    faces: int
    build_seconds: float


class GraspPlanner:
    """Plans grasps of one object with one hand. Holds the scene, the scorer and the sampling tables.

    `hand`: a HandSpec; `asset`: an ObjectAsset (`graspbench.objects.load_object`); `config`: a
    PlannerConfig. Build from names with `GraspPlanner.from_names` (what workers do)."""

    def __init__(self, hand, asset, config: PlannerConfig | None = None, *, scene=None, scorer=None):
        from graspbench.sim.scene import HandScene

        t0 = time.perf_counter()
        self.hand, self.asset = hand, asset
        self.config = resolve_config(config or PlannerConfig(), hand)
        c = self.config
        if c.preshape is not None:
            hand.preshape_vector(c.preshape)  # raises SpecError for an unknown preshape
        self.scene = scene or HandScene(hand, asset.mjcf_model())
        self.scorer = scorer or scorer_for(asset, c.protocol)
        mesh = asset.mesh
        self._tri = np.asarray(mesh.triangles, dtype=np.float64)  # (F, 3, 3)
        normals = np.asarray(mesh.face_normals, dtype=np.float64)
        areas = np.asarray(mesh.area_faces, dtype=np.float64)
        ok = (areas > 0) & np.isfinite(normals).all(axis=1) & (np.linalg.norm(normals, axis=1) > 0.5)
        self._tri, self._normals, areas = self._tri[ok], normals[ok], areas[ok]
        self._cdf = np.cumsum(areas) / areas.sum()
        self._q0 = hand.preshape_vector(c.preshape)
        self._links = list(hand.links)
        self._link_index = {link: i for i, link in enumerate(self._links)}
        # the frame put on the surface point, and the GCP relative to it
        site = hand.gcp_site
        if c.preshape is not None and c.pose_preshape_tcp and hand.preshapes[c.preshape].tcp_site:
            site = hand.preshapes[c.preshape].tcp_site
        from graspbench.transforms import invert

        self.posed_site = site
        self._site_to_gcp = invert(hand.site_pose_in_base(site)) @ hand.site_pose_in_base(hand.gcp_site)
        self.info = ObjectInfo(asset.name, mesh_hash(asset), hand_hash(hand), tuple(float(x) for x in asset.extents),
                               int(len(self._tri)), time.perf_counter() - t0)

    @classmethod
    def from_names(cls, hand_name: str, object_name: str, config: PlannerConfig | None = None) -> GraspPlanner:
        from graspbench.hands import load_hand
        from graspbench.objects import load_object

        return cls(load_hand(hand_name), load_object(object_name), config)

    @property
    def link_names(self) -> list[str]:
        """Names indexed by the database's `contact_link` (static links first, then actor links)."""
        return list(self._links)

    # -------------------------------------------------------------- sampling
    def sample_surface(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """A surface point `(3,)` m and its outward unit normal `(3,)`, object frame."""
        if self.config.sampling == "area":
            f = min(int(np.searchsorted(self._cdf, rng.random(), side="right")), len(self._cdf) - 1)
            r1, r2 = rng.random(2)
            s = math.sqrt(r1)
            b = (1.0 - s, s * (1.0 - r2), s * r2)
        else:  # Simox: uniform face index, biased barycentrics
            f = int(rng.integers(len(self._tri)))
            b0 = rng.random()
            b1 = (1.0 - b0) * rng.random()
            b = (b0, b1, 1.0 - b0 - b1)
        tri = self._tri[f]
        return b[0] * tri[0] + b[1] * tri[1] + b[2] * tri[2], self._normals[f].copy()

    def sample_roll(self, rng: np.random.Generator, normal: np.ndarray) -> float:
        """Roll (rad) about the approach axis, relative to `approach_rotation`'s roll-0 frame."""
        if self.config.roll == "uniform":
            return float(rng.uniform(0.0, 2.0 * math.pi))
        from graspbench.sim.approach import approach_rotation

        # Simox: y = random vector in the cube [-1, 1]^3, x = normalize(y × z), z = -n
        z = -normal
        for _ in range(100):
            y = rng.uniform(-1.0, 1.0, 3)
            x = np.cross(y, z)
            if np.linalg.norm(x) > 1e-9:
                break
        x /= np.linalg.norm(x)
        R0 = approach_rotation(normal, 0.0)  # columns x0, y0, z (GCP z = approach)
        return float(math.atan2(x @ R0[:, 1], x @ R0[:, 0]))

    # -------------------------------------------------------------- the attempt
    def attempt(self, seed: int, attempt: int) -> AttemptResult:
        """Run attempt `attempt` of planning seed `seed` (deterministic in both)."""
        from graspbench.sim.approach import approach_rotation, retreat_until_free
        from graspbench.transforms import make_pose

        t0, c0 = time.perf_counter(), time.process_time()
        c, scene = self.config, self.scene
        rng = attempt_rng(seed, self.asset.name, attempt)
        point, normal = self.sample_surface(rng)
        roll = self.sample_roll(rng, normal)
        R = approach_rotation(normal, roll, self.hand.approach_axis)
        T_gcp = make_pose(R, point) @ self._site_to_gcp
        done = lambda outcome, grasp=None: AttemptResult(  # noqa: E731
            attempt, outcome, grasp, time.perf_counter() - t0, time.process_time() - c0)

        T, _ = retreat_until_free(scene, T_gcp, normal, step=c.retreat_step, max_distance=c.max_retreat, q=self._q0)
        if T is None:
            return done("no_free_pose")
        closing, contacts = self._close(T)
        retries = 0
        if len(contacts) < c.min_contacts and c.low_contact_retries > 0:
            sign = 1.0 if c.low_contact_direction == "away" else -1.0
            T_try = T.copy()
            for k in range(c.low_contact_retries):
                T_try[:3, 3] += sign * c.low_contact_step * normal
                scene.set_joints(self._q0)
                scene.set_gcp_pose(T_try)
                if scene.hand_object_collisions(include_static=True):
                    break  # stop on collision
                trial = self._close_fingers()
                if len(trial.contacts) >= 2:
                    # Simox re-opens and re-closes here; closing is deterministic, so that is `trial`
                    T, closing, retries = T_try.copy(), trial, k + 1
                    contacts = list(trial.contacts) + self._palm_contacts()
                    break
        if len(contacts) < c.min_contacts:
            return done("low_contacts")
        if c.require_force_closure and not self.scorer.force_closure(contacts):
            return done("not_force_closure")
        s = self.scorer.score(contacts)
        if c.require_force_closure and not s["force_closure"]:
            return done("not_force_closure")
        if s["quality"] < c.min_quality:
            return done("low_quality")
        grasp = {
            "poses": T, "preshape": c.preshape or "", "joints": closing.q.copy(),
            "contact_link": np.array([self._link_index[k.link] for k in contacts], np.int16),
            "contact_points": np.array([k.point for k in contacts]).reshape(-1, 3),
            "contact_normals": np.array([k.normal for k in contacts]).reshape(-1, 3),
            "contact_distances": np.array([k.distance for k in contacts], np.float64),
            "force_closure": bool(s["force_closure"]), "quality": float(s["quality"]),
            "epsilon": float(s["epsilon"]), "simox_quality": float(s["simox_quality"]),
            "attempt": int(attempt), "surface_points": point, "surface_normals": normal,
            "retreat": float((T[:3, 3] - T_gcp[:3, 3]) @ normal), "retries": retries,
        }  # fmt: skip
        return done("accepted", grasp)

    def _close_fingers(self):
        from graspbench.sim.closing import close_hand

        return close_hand(self.scene, self.config.preshape, method=self.config.closing_method,
                          contact_distance=self.config.contact_distance, check_initial=False)

    def _palm_contacts(self) -> list:
        from graspbench.sim.closing import Contact

        if not self.config.palm_contacts:
            return []
        found = self.scene.contacts_of_links(self.hand.static_links, self.config.palm_contact_distance)
        return [Contact(link, p, n, max(float(d), 0.0), None) for link, (p, n, d) in sorted(found.items())]

    def _close(self, T_gcp: np.ndarray):
        """Close at `T_gcp` from the preshape; the closing and its contacts (fingers, then palm)."""
        self.scene.set_joints(self._q0)
        self.scene.set_gcp_pose(T_gcp)
        closing = self._close_fingers()
        return closing, list(closing.contacts) + self._palm_contacts()

    def replay(self, T_obj_gcp, preshape: str | None = None):
        """Re-close the hand at a stored grasp exactly as the planner did (palm contacts included) and
        score it: `(ClosingResult, contacts, score dict)`. `graspbench.evaluation.evaluate_grasp` does
        the same without palm contacts."""
        q0 = self.hand.preshape_vector(preshape)
        self.scene.set_joints(q0)
        self.scene.set_gcp_pose(np.asarray(T_obj_gcp, dtype=np.float64))
        from graspbench.sim.closing import close_hand

        closing = close_hand(self.scene, preshape, method=self.config.closing_method,
                             contact_distance=self.config.contact_distance, check_initial=True)
        contacts = list(closing.contacts) + (self._palm_contacts() if not closing.initial_collision else [])
        return closing, contacts, self.scorer.score(contacts)

    def run(self, seed: int, start: int, stop: int) -> list[AttemptResult]:
        """Attempts `start .. stop-1`, in order."""
        return [self.attempt(seed, k) for k in range(start, stop)]


# ---------------------------------------------------------------------- worker side
_PLANNERS: OrderedDict[tuple, GraspPlanner] = OrderedDict()
_MAX_PLANNERS = 3


def _planner(hand: str, obj: str, config_dict: dict[str, Any]) -> GraspPlanner:
    """A cached planner of this process (workers rebuild scenes from names: MuJoCo does not pickle)."""
    config = PlannerConfig.from_dict(config_dict)
    # the asset folder is part of the key: a Ray worker outlives a run, and each run's files are unpacked anew
    key = (hand, obj, json.dumps(config.behaviour(), sort_keys=True), config.closing_method,
           os.environ.get("GRASPBENCH_ASSETS", ""), os.environ.get("GRASPBENCH_CACHE", ""))
    if key in _PLANNERS:
        _PLANNERS.move_to_end(key)
        return _PLANNERS[key]
    planner = GraspPlanner.from_names(hand, obj, PlannerConfig.from_dict(config_dict))
    _PLANNERS[key] = planner
    while len(_PLANNERS) > _MAX_PLANNERS:
        _PLANNERS.popitem(last=False)
    return planner


def _batch(hand: str, obj: str, config_dict: dict[str, Any], seed: int, start: int, stop: int):
    """Worker task: `(ObjectInfo, [AttemptResult])` for attempts `start .. stop-1`."""
    planner = _planner(hand, obj, config_dict)
    return planner.info, planner.run(seed, start, stop)


def _worker_init() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and checkpoints
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


class _InlineExecutor:
    """`submit` runs the call at once in this process (workers = 1): same code path, no pool."""

    def submit(self, fn, *args) -> Future:
        fut: Future = Future()
        try:
            fut.set_result(fn(*args))
        except BaseException as exc:  # noqa: BLE001 - handed to the caller through the future
            if isinstance(exc, KeyboardInterrupt):
                raise
            fut.set_exception(exc)
        return fut

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        pass


def default_workers() -> int:
    """All cores this process may use."""
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


# ---------------------------------------------------------------------- the stage
@dataclass
class ObjectPlanResult:
    """How planning one object ended. `status`: complete | budget | timeout | gave_up | skipped | failed."""

    object: str
    hand: str
    path: Path
    accepted: int
    attempts: int
    seconds: float
    status: str
    message: str
    coverage: float = 0.0
    new_grasps: int = 0
    new_attempts: int = 0
    outcomes: dict[str, int] = field(default_factory=dict)

    @property
    def acceptance_rate(self) -> float:
        return self.accepted / self.attempts if self.attempts else 0.0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["path"] = str(self.path)
        d["acceptance_rate"] = self.acceptance_rate
        return d


@dataclass
class PlanProgress:
    """A progress event for the caller's display. `kind`: "start", "batch", "done"."""

    kind: str
    object: str
    accepted: int
    target: int
    attempts: int
    seconds: float
    objects_done: int
    objects_total: int
    wall_seconds: float
    result: ObjectPlanResult | None = None
    accepted_total: int = 0
    target_total: int = 0


class _ObjectState:
    """The scheduler's view of one object."""

    def __init__(self, name: str, hand: str, config: PlannerConfig, seed: int, force: bool, hand_hash: str | None = None):
        self.name, self.hand, self.config, self.seed = name, hand, config, seed
        self.hand_hash = hand_hash
        self.path = db_path(hand, name)
        self.grasps: list[dict[str, Any]] = []
        self.attempts_done = 0
        self.outcomes: Counter = Counter()
        self.seconds = 0.0  # compute seconds (wall time in the workers) over all runs
        self.cpu_seconds = 0.0
        self.run_seconds = 0.0  # compute seconds in this run
        self.new_grasps = self.new_attempts = 0
        self.existing: GraspDatabase | None = None
        self.replaced_note = ""
        self.result: ObjectPlanResult | None = None
        self.info: ObjectInfo | None = None
        self.pending: dict[int, tuple[int, list[AttemptResult]]] = {}  # start -> (stop, results)
        self.in_flight: dict[Future, tuple[int, int]] = {}
        self.next_submit = 0
        self.last_write = time.perf_counter()
        self.written_accepted = 0
        self.coverage: float | None = None
        self.skip_message = ""
        self.force = force
        self._open(force)

    # -------------------------------------------------------------- opening an existing database
    def restart(self, note: str) -> None:
        """Forget the existing database: plan from attempt 0 (it is replaced at the next write)."""
        self.existing, self.grasps, self.outcomes = None, [], Counter()
        self.attempts_done = self.next_submit = 0
        self.seconds = self.cpu_seconds = 0.0
        self.written_accepted = 0
        self.pending.clear()
        self.replaced_note = note

    def _open(self, force: bool) -> None:
        if not self.path.exists():
            return
        try:
            db = read_db(self.path)
        except GraspDatabaseError:
            if not force:
                raise
            self.replaced_note = " (replaced an unreadable database, --force)"
            return
        stored_hash = db.meta.get("hand_hash")  # None: a database written without one (by hand): not checked
        if self.hand_hash and stored_hash is not None and stored_hash != self.hand_hash:
            # the hand changed (manifest, model or a mesh): its grasps are not this hand's; plan again
            self.replaced_note = (f" (replaced: it was planned with another model of hand {self.hand!r}, hand hash "
                                  f"{stored_hash} there, {self.hand_hash} now)")
            return
        problem = self._incompatible(db)
        if problem:
            if not force:
                from graspbench.grasp_db import replan_advice

                raise GraspDatabaseError(f"{self.path}: {problem}; {replan_advice(self.path)} (its grasps are lost)")
            self.replaced_note = f" (replaced: {problem}, --force)"
            return
        if force:  # --force always plans again from attempt 0
            self.replaced_note = " (replaced, --force)"
            return
        self.existing = db  # compatible and the same hand: resume it
        self.grasps = db.grasp_dicts()
        self.attempts_done = self.next_submit = int(db.meta.get("attempts_done", 0))
        self.outcomes = Counter(db.meta.get("outcomes", {}))
        self.seconds = float(db.meta.get("seconds", 0.0))
        self.cpu_seconds = float(db.meta.get("cpu_seconds", 0.0))
        self.written_accepted = len(self.grasps)

    def _incompatible(self, db: GraspDatabase) -> str:
        m = db.meta
        if m.get("hand") != self.hand or m.get("object") != self.name:
            return f"it holds {m.get('object')!r} for hand {m.get('hand')!r}"
        if m.get("quality_mesh", "hulls") != QUALITY_MESH:
            return (f"its qualities were computed on the {m.get('quality_mesh', 'hulls')!r} mesh, this graspbench "
                    f"computes them on the {QUALITY_MESH!r} mesh")
        if int(m.get("seed", -1)) != self.seed:
            return f"it was planned with seed {m.get('seed')}, this run uses {self.seed}"
        try:
            stored = PlannerConfig.from_dict(m.get("config", {})).behaviour()
        except (PlannerError, TypeError) as exc:
            return f"its planner config is not readable ({exc})"
        mine = self.config.behaviour()
        diff = sorted(k for k in mine if stored.get(k) != mine[k])
        if diff:
            return "it was planned with another planner config (" + ", ".join(
                f"{k}: {stored.get(k)!r} there, {mine[k]!r} here" for k in diff) + ")"
        return ""

    # -------------------------------------------------------------- scheduling
    @property
    def accepted(self) -> int:
        return len(self.grasps)

    def finished_reason(self) -> str | None:
        """Why no more attempts are needed or allowed (None: keep going)."""
        c = self.config
        if self.accepted >= c.grasps:
            return "complete"
        if self.attempts_done >= c.max_attempts:
            return "budget"
        if self.accepted == 0 and c.give_up_after and self.attempts_done >= c.give_up_after:
            return "gave_up"
        if self.run_seconds >= c.timeout:
            return "timeout"
        return None

    def rate(self) -> float:
        """Acceptance-rate estimate (Laplace rule), for sizing batches."""
        return (self.accepted + 1.0) / (self.attempts_done + 2.0)

    def next_batch(self, workers: int, take: bool = True) -> tuple[int, int] | None:
        """The next attempt range to submit, or None (budget, or enough already in flight). With
        `take`, the range counts as submitted."""
        c = self.config
        if self.finished_reason() is not None:
            return None
        limit = c.max_attempts
        if self.accepted == 0 and c.give_up_after:
            limit = min(limit, max(c.give_up_after, self.attempts_done))
        if self.next_submit >= limit:
            return None
        outstanding = self.next_submit - self.attempts_done
        if self.info is None and outstanding > 0:
            return None  # first batch still out: it builds (maybe decomposes) the object once
        needed = c.grasps - self.accepted
        p = self.rate()
        if outstanding > 0 and outstanding * p >= 1.25 * needed + 1:
            return None
        size = int(np.clip(math.ceil(needed / p / max(workers, 1)), 4, 64))
        if self.info is None:
            size = 8
        start = self.next_submit
        stop = min(start + size, limit)
        if take:
            self.next_submit = stop
        return start, stop

    def add_batch(self, start: int, stop: int, info: ObjectInfo, results: list[AttemptResult]) -> None:
        self.pending[start] = (stop, results)
        self.info = self.info or info
        self.run_seconds += sum(r.seconds for r in results)

    def commit(self) -> None:
        """Take finished batches in attempt order; stop exactly at the target grasp."""
        while self.attempts_done in self.pending and self.accepted < self.config.grasps:
            stop, results = self.pending.pop(self.attempts_done)
            for r in results:
                self.outcomes[r.outcome] += 1
                self.seconds += r.seconds
                self.cpu_seconds += r.cpu
                self.attempts_done = r.attempt + 1
                self.new_attempts += 1
                if r.grasp is not None:
                    self.grasps.append(r.grasp)
                    self.new_grasps += 1
                    if self.accepted >= self.config.grasps:
                        break
            else:
                self.attempts_done = stop
        if self.accepted >= self.config.grasps:
            self.pending.clear()

    # -------------------------------------------------------------- writing
    def database(self, status: str, message: str, link_names, joint_names) -> GraspDatabase:
        meta = {
            "hand": self.hand, "object": self.name, "seed": self.seed, "config": self.config.to_dict(),
            "link_names": list(link_names), "joint_names": list(joint_names),
            "mesh_hash": self.info.mesh_hash if self.info else (self.existing.meta.get("mesh_hash") if self.existing else None),
            "hand_hash": self.info.hand_hash if self.info else (self.existing.meta.get("hand_hash") if self.existing else None),
            "quality_mesh": QUALITY_MESH,
            "extents": list(self.info.extents) if self.info else None,
            "attempts_done": self.attempts_done, "outcomes": dict(self.outcomes), "seconds": self.seconds,
            "cpu_seconds": self.cpu_seconds,
            "status": status, "message": message, "target": self.config.grasps,
            "random_stream": "default_rng(SeedSequence(seed, spawn_key=(object_key(object), attempt)))",
            "object_key": object_key(self.name),
        }  # fmt: skip
        return GraspDatabase.from_grasps(meta, self.grasps)

    def message(self, status: str) -> str:
        n, a, t, c = self.accepted, self.attempts_done, self.seconds, self.config
        rate = f"{n / a:.1%}" if a else "-"
        if status == "complete":
            return f"{n} grasps in {a} attempts ({rate} accepted), {t:.1f} s"
        why = {"budget": f"the attempt budget ({c.max_attempts})", "timeout": f"the timeout ({c.timeout:g} s)",
               "gave_up": f"{c.give_up_after} attempts without a grasp", "partial": "interruption"}.get(status, status)
        text = f"stopped after {a} attempts / {t:.0f} s ({why}): {n} accepted"
        if n < c.grasps:
            text += f" of {c.grasps}"
            hint = self.hint()
            if hint:
                text += f" — {hint}"
        return text

    def hint(self) -> str:
        """A guess why an object yields few grasps, from the attempt outcomes and its size."""
        a = max(self.attempts_done, 1)
        if self.accepted / a >= 0.01 and self.accepted > 0:
            return ""
        fails = {k: v for k, v in self.outcomes.items() if k != "accepted"}
        if not fails:
            return ""
        worst, count = max(fails.items(), key=lambda kv: kv[1])
        ext = np.array(self.info.extents) if self.info else None
        share = f"{count / a:.0%} of attempts: {worst.replace('_', ' ')}"
        if worst == "no_free_pose":
            return f"the open hand never got free of it within {self.config.max_retreat:g} m ({share})"
        if ext is not None and ext.max() >= 0.15:
            return f"likely too large for the hand (largest side {ext.max() * 1000:.0f} mm; {share})"
        if ext is not None and ext.min() <= 0.015:
            return f"likely too thin for the hand (thinnest side {ext.min() * 1000:.0f} mm; {share})"
        return f"hard for this hand ({share})"


def _replan_advice(path) -> str:
    from graspbench.grasp_db import replan_advice

    return replan_advice(path)


def plan_objects(
    objects: Sequence[str],
    *,
    hand: str = "armar3_right",
    config: PlannerConfig | None = None,
    seed: int = 0,
    workers: int | None = None,
    force: bool = False,
    progress: Callable[[PlanProgress], None] | None = None,
    backend=None,
) -> list[ObjectPlanResult]:
    """Plan `config.grasps` grasps for each object and write `data_dir()/grasps/<hand>/<object>.npz`.

    Resumes each database from its next attempt index only under the same hand content hash
    (`graspbench.hands.registry.hand_hash`: manifest, model, meshes), seed, planner behaviour and mesh.
    A database of another hand hash is planned again from attempt 0 (it was not this hand's; the
    message says "replaced"). A database that is unreadable (truncated, corrupt, another format) or
    was planned with another seed or config raises GraspDatabaseError naming it before any work
    starts; `force` plans every object again from attempt 0, replacing its database. The hand is
    loaded first: a broken hand folder raises its SpecError before anything. Results are identical for any `workers`
    (default: all cores) and either `backend` ("local", the default; "ray"; or a
    `graspbench.workunits.Backend`): a unit is one batch of attempts of one object, and only this
    process writes databases. `progress` is called in this process after every batch and object.
    Returns one ObjectPlanResult per object, in the order given.
    """
    from graspbench.workunits import make_backend

    from graspbench.hands import load_hand
    from graspbench.io import LockedError, folder_lock

    config = config or PlannerConfig()
    if int(seed) < 0:
        raise PlannerError(f"seed must be ≥ 0, got {seed}")
    from graspbench.objects import find_spec

    # unknown names fail here, with close matches; aliases (Table I names) resolve to object names
    objects = list(dict.fromkeys(find_spec(o).name for o in objects))
    workers = default_workers() if workers is None else max(1, int(workers))
    be = make_backend(backend, workers)
    if be.name != "local":
        be.start()  # an unreachable cluster fails here, before any database is touched
        workers = be.workers
    from graspbench.hands.registry import require_hand

    hand_spec = require_hand(hand)  # a broken hand folder fails here, with its error, before any work
    config = resolve_config(config, hand_spec)
    if config.preshape is not None:
        hand_spec.preshape_vector(config.preshape)
    current_hash = hand_hash(hand_spec)
    link_names, joint_names = list(hand_spec.links), list(hand_spec.joint_names)
    t_start = time.perf_counter()
    try:
        with folder_lock(grasps_dir(hand)):
            states = [_ObjectState(o, hand, config, int(seed), force, current_hash) for o in objects]
            return _schedule(states, hand, config, int(seed), workers, progress, link_names, joint_names, t_start, be)
    except LockedError as exc:
        raise GraspDatabaseError(str(exc)) from exc
    finally:
        if be is not backend:  # made here from a name: a Ray cluster started for this call stops with it
            be.close()


def _schedule(states: list[_ObjectState], hand: str, config: PlannerConfig, seed: int, workers: int,
              progress, link_names, joint_names, t_start: float, be=None) -> list[ObjectPlanResult]:
    cfg = config.to_dict()
    total = len(states)
    done_count = 0

    def emit(kind: str, st: _ObjectState) -> None:
        if progress:
            progress(PlanProgress(kind, st.name, st.accepted, config.grasps, st.attempts_done, st.seconds,
                                  done_count, total, time.perf_counter() - t_start, st.result,
                                  sum(min(s.accepted, config.grasps) for s in states), total * config.grasps))

    def write(st: _ObjectState, status: str, message: str) -> None:
        db = st.database(status, message, link_names, joint_names)
        cov = approach_coverage(db.approach_directions)
        write_db(db, st.path, {"run": {"workers": workers, "new_grasps": st.new_grasps,
                                       "new_attempts": st.new_attempts, "run_seconds": round(st.run_seconds, 3)}})
        st.last_write, st.written_accepted = time.perf_counter(), st.accepted
        st.coverage = cov["share"]

    def finish(st: _ObjectState, status: str, error: str = "") -> None:
        nonlocal done_count
        if status == "failed":
            msg = error
        elif status == "skipped":
            msg = st.skip_message
        else:
            msg = st.message(status) + st.replaced_note
            write(st, status, msg)
        cov = st.coverage
        if cov is None and st.existing is not None:
            cov = approach_coverage(st.existing.approach_directions)["share"]
        st.result = ObjectPlanResult(st.name, hand, st.path, st.accepted, st.attempts_done, st.seconds, status, msg,
                                     float(cov or 0.0), st.new_grasps, st.new_attempts, dict(st.outcomes))
        for fut in st.in_flight:
            fut.cancel()
        done_count += 1
        emit("done", st)

    # objects that need no work at all
    for st in states:
        why = st.finished_reason() if st.existing is not None else None
        if why is not None and why != "timeout":
            st.skip_message = (f"already {st.accepted} grasps (≥ {config.grasps} wanted)" if why == "complete" else
                               f"nothing to do: {st.existing.meta.get('message', why)}")
            finish(st, "skipped")
    active = [st for st in states if st.result is None]
    if not active:
        return [st.result for st in states]

    remote = be is not None and be.name != "local"
    inline = workers == 1 and not remote
    if inline:
        _PLANNERS.clear()  # the cache lives for one run: objects or hands may have changed since
    if remote:  # the hand and the objects (asset folders, convex decompositions made here) travel with the units
        from graspbench.workunits import Shipment, ship_hand, ship_objects

        ship = Shipment()
        ship_hand(ship, hand)
        ship_objects(ship, [st.name for st in active])
        pool = be.executor(ship=ship)
    else:
        pool = (_InlineExecutor() if inline else
                ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                    initializer=_worker_init))
    owner: dict[Future, _ObjectState] = {}
    interrupted = True
    try:
        for st in active:
            emit("start", st)
        while True:
            running = [st for st in active if st.result is None]
            if not running:
                break
            # keep about two tasks per worker in flight (inline: one), earlier objects first
            capacity = (1 if inline else 2 * workers) - len(owner)
            while capacity > 0:
                submitted = False
                for st in running:
                    if capacity <= 0:
                        break
                    rng = st.next_batch(workers)
                    if rng is None:
                        continue
                    fut = pool.submit(_batch, hand, st.name, cfg, seed, rng[0], rng[1])
                    owner[fut] = st
                    st.in_flight[fut] = rng
                    capacity -= 1
                    submitted = True
                if not submitted:
                    break
            # objects with nothing in flight and nothing more to submit are finished
            for st in running:
                if not st.in_flight and st.result is None and st.next_batch(workers, take=False) is None:
                    finish(st, st.finished_reason() or "budget")
            if not owner:
                continue
            finished, _ = wait(list(owner), return_when=FIRST_COMPLETED)
            for fut in finished:
                st = owner.pop(fut)
                start, stop = st.in_flight.pop(fut, (None, None))
                if st.result is not None or fut.cancelled():
                    continue
                try:
                    info, results = fut.result()
                except GraspbenchError as exc:
                    finish(st, "failed", f"{st.name}: {exc}")
                    continue
                except Exception as exc:  # a crashed worker: report this object, keep the others going
                    finish(st, "failed", f"{st.name}: worker failed: {type(exc).__name__}: {exc}")
                    continue
                if st.existing is not None and st.info is None:
                    problem = _info_mismatch(st.existing, info)
                    if problem and not st.force:
                        finish(st, "failed", f"{st.path}: {problem}; {_replan_advice(st.path)}")
                        continue
                    if problem:  # --force: start this object again from attempt 0 (the file is replaced)
                        st.restart(f" (replaced: {problem}, --force)")
                        st.info = info
                        continue
                st.add_batch(start, stop, info, results)
                st.commit()
                emit("batch", st)
                why = st.finished_reason()
                if why in ("complete", "budget", "gave_up"):
                    finish(st, why)
                elif (st.accepted - st.written_accepted >= config.checkpoint_every
                      or (time.perf_counter() - st.last_write >= config.checkpoint_seconds
                          and st.accepted > st.written_accepted)):
                    write(st, "partial", st.message("partial"))
        interrupted = False
    finally:
        if interrupted:  # Ctrl-C or an error: keep what was committed
            for st in active:
                if st.result is None and (st.new_attempts > 0):
                    try:
                        write(st, "partial", st.message("partial"))
                    except Exception:  # noqa: BLE001 - do not mask the original error
                        pass
        pool.shutdown(wait=True, cancel_futures=True)
    return [st.result for st in states]


def _info_mismatch(db: GraspDatabase, info: ObjectInfo) -> str:
    m = db.meta
    if m.get("mesh_hash") and m["mesh_hash"] != info.mesh_hash:
        return f"it was planned on another mesh of {info.name!r} (mesh hash {m['mesh_hash']} there, {info.mesh_hash} now)"
    if m.get("hand_hash") and m["hand_hash"] != info.hand_hash:
        return f"it was planned with another model of hand {m.get('hand')!r} (hand hash {m['hand_hash']} there, {info.hand_hash} now)"
    return ""


def object_names(set_name: str | None = None, names: Iterable[str] | None = None) -> list[str]:
    """Objects to plan: `names` as given, else every registered object of `set_name` ("eval",
    "train", "all"/None), in registry order (the evaluation set in Table I order first)."""
    from graspbench.objects import eval_set, list_specs, train_set

    if names:
        return list(names)
    if set_name == "eval":
        return [s.name for s in eval_set()]
    if set_name == "train":
        return [s.name for s in train_set()]
    return [s.name for s in eval_set()] + [s.name for s in train_set()] + [
        s.name for s in list_specs() if s.set not in ("eval", "train")]
