"""Grasp execution from one depth image (Schmidt et al. 2018, §III-F): Z-compensation and AVPP.

Both wrap *any* grasp method (`graspbench.methods.GraspMethod`), which is why they live here and not
in the DCNN:

* **Z-compensation** shifts the object's pixels by one subtraction so that their mean depth is
  "the desired average distance of 42cm" (§III-F: `[execution] z_target = "paper"`, the default, which
  is `[execution] distance`, default `[dataset] distance` = 0.42 m), or, with `z_target = "training"`,
  the mean object-pixel depth of the method's training images (a DCNN's model folder carries it,
  `graspbench.training_depth`; 394.9 mm for the shipped table1-cpu — the visible surface, nearer than
  the 0.42 m of the object's bounding-box centre), runs the method on the shifted image and adds the same
  shift back onto the predicted grasp's z (camera frame). Background pixels (0) stay 0. It is a depth shift, not a
  re-projection: the object keeps its size in pixels, as in the paper.
* **AVPP** (approach vector post-processing) places the open hand at the predicted GCP pose and tests
  it against the depth image alone — never the object's mesh. Every object pixel is back-projected to
  a camera-frame point that stands for a small cube of the pixel's footprint (half-size
  `point_size · z / f`, half a pixel by default, the paper's "small collision primitives"); while the
  hand collides with a point, it moves back along its approach axis (−z of the GCP) by `step`.

  The collision test is exact against the hand's collision geometry: each collision geom of the hand
  (MuJoCo mesh hulls; boxes exactly; spheres, capsules, cylinders and ellipsoids as the hull of 96
  surface points, slightly inscribed) is a convex polytope {x : n_j·x + d_j <= 0} fixed in the GCP
  frame for the preshape in use, and a point p of radius r collides iff max_j (n_j·p + d_j) <= r (the
  polytope grown by r along its face normals). Moving the hand back by δ moves p to p + δ·a in the
  GCP frame (a = approach axis), so the δ at which a point collides form one interval, solved in
  closed form per point and geom. The paper's loop "step back, test, repeat" then becomes: the
  smallest k ≥ 0 such that k·step lies in no interval — the same answer as stepping, without
  re-testing (k ≤ max_distance / step; beyond it AVPP gives up and says so).

  The intervals are computed by a compiled kernel (`_intervals_kernel`, numba) that walks each
  point's planes and stops as soon as the interval is empty or ends before δ = 0 (it only shrinks);
  `HandPolytopes.collision_intervals(..., method="numpy")` is the plain whole-array reference beside
  it, and `tests/test_avpp_kernel.py` holds the two together (INTERVAL_TOL) for every shipped hand.
  Menagerie meshes make hulls of thousands of faces (the 2F-85: 50 417 planes), where the reference
  spent ~0.5 s per image.

Conventions (DESIGN.md): depth `(H, W) float32, m, along the optical axis`, 0 = background; poses
`(4, 4) float64`, camera frame (x right, y down, z forward), m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numba import njit

from graspbench.errors import GraspbenchError
from graspbench.methods.base import is_rigid_transform
from graspbench.render import backproject

DEFAULT_DISTANCE = 0.42  # m: the training distance of tasks/table1.toml


Z_TARGETS = ("paper", "training")


class ExecutionError(GraspbenchError, ValueError):
    """A depth image that cannot be executed on (empty, NaN), or a bad execution setting."""


# ---------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class ExecutionConfig:
    """The `[execution]` section of a task. Lengths m.

    z_compensation: shift depth before the method (methods may opt out, see
    `GraspMethod.z_compensation`); z_target: what to shift the object pixels' mean depth to — "paper"
    (default): `distance`, the paper's "desired average distance of 42cm" (§III-F); "training": the
    method's training depth (`GraspMethod.training_depth`, a DCNN's model folder; `distance` for a
    method without one); avpp: run AVPP; step: AVPP's back-off step; max_distance: how far
    AVPP may move the hand before it gives up; point_size: half-size of a depth pixel's cube in pixel
    footprints (0.5 = the pixel's own footprint)."""

    z_compensation: bool = True
    z_target: str = "paper"
    distance: float = DEFAULT_DISTANCE
    avpp: bool = True
    step: float = 0.005
    max_distance: float = 0.30
    point_size: float = 0.5

    def __post_init__(self):
        for key in ("distance", "step", "max_distance"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ExecutionError(f"[execution] {key} must be a positive number of metres, got {v!r}")
        if self.z_target not in Z_TARGETS:
            raise ExecutionError(f"[execution] z_target must be one of {', '.join(map(repr, Z_TARGETS))} "
                                 f"(\"paper\": [execution] distance, 0.42 m by default; \"training\": the method's "
                                 f"training depth), got {self.z_target!r}")
        if not (self.point_size >= 0 and math.isfinite(self.point_size)):
            raise ExecutionError(f"[execution] point_size must be >= 0, got {self.point_size!r}")

    @classmethod
    def from_section(cls, section: dict[str, Any] | None, default_distance: float = DEFAULT_DISTANCE) -> ExecutionConfig:
        section = dict(section or {})
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(section) - known)
        if unknown:
            raise ExecutionError(f"[execution]: unknown key(s) {unknown}; known: {sorted(known)}")
        section.setdefault("distance", default_distance)
        return cls(**section)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


# ---------------------------------------------------------------------- Z-compensation
def check_depth(depth, where: str = "depth image") -> np.ndarray:
    """`depth` as `(H, W) float32`; raises ExecutionError for a wrong shape, NaN/inf, negative depth
    or an image without object pixels."""
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim != 2:
        raise ExecutionError(f"{where}: expected an (H, W) depth image, got shape {d.shape}")
    if not np.isfinite(d).all():
        raise ExecutionError(f"{where}: {int((~np.isfinite(d)).sum())} pixels are NaN or infinite")
    if (d < 0).any():
        raise ExecutionError(f"{where}: {int((d < 0).sum())} pixels have negative depth")
    if not (d > 0).any():
        raise ExecutionError(f"{where}: no object pixels (every pixel is background, 0)")
    return d


def z_compensate(depth, distance: float = DEFAULT_DISTANCE) -> tuple[np.ndarray, float]:
    """Shift the object pixels of `depth` so that their mean is `distance` m.

    Returns `(shifted (H, W) float32, shift m)` with `shifted = depth − shift` on object pixels
    (background stays 0); `restore_z` adds `shift` back onto a grasp."""
    d = check_depth(depth)
    mask = d > 0
    shift = float(np.mean(d[mask], dtype=np.float64)) - float(distance)
    out = d.copy()
    out[mask] = (d[mask].astype(np.float64) - shift).astype(np.float32)
    if (out[mask] <= 0).any():
        raise ExecutionError(f"depth image: Z-compensation to {distance} m would move object pixels behind the camera")
    return out, shift


def restore_z(T_cam_gcp, shift: float) -> np.ndarray:
    """The grasp predicted on a Z-compensated image, moved back by `shift` m along the optical axis."""
    T = np.array(T_cam_gcp, dtype=np.float64)
    T[2, 3] += shift
    return T


# ---------------------------------------------------------------------- the hand as polytopes
def _primitive_vertices(gtype: int, size: np.ndarray, n: int = 96) -> np.ndarray:
    """Vertices (geom frame) of a primitive geom: a box's corners, or surface points of round ones."""
    if gtype == mujoco.mjtGeom.mjGEOM_BOX:
        s = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
        return s * size[:3]
    # Fibonacci sphere directions, then each primitive's support-shaped surface
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = math.pi * (1 + 5 ** 0.5) * i
    u = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)
    if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
        return u * size[0]
    if gtype == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return u * size[:3]
    if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return u * size[0] + np.sign(u[:, 2:3]) * np.array([0.0, 0.0, size[1]])
    if gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
        ang = np.linspace(0, 2 * math.pi, 24, endpoint=False)
        ring = np.stack([np.cos(ang), np.sin(ang)], 1) * size[0]
        return np.concatenate([np.c_[ring, np.full(24, z)] for z in (-size[1], size[1])])
    raise ExecutionError(f"AVPP: hand geom type {mujoco.mjtGeom(gtype).name} is not supported")


@dataclass
class HandPolytopes:
    """The open hand's collision geometry as convex polytopes in the GCP frame.

    planes: list of `(P_i, 4) float64` rows (n_x, n_y, n_z, d), unit outward n, inside where
    n·x + d <= 0; centres/radii: a bounding sphere per polytope (m, GCP frame); approach: `(3,)` unit
    approach axis in the GCP frame; links: the link of each polytope."""

    planes: list[np.ndarray]
    centres: np.ndarray
    radii: np.ndarray
    links: list[str]
    approach: np.ndarray
    hand: str = ""
    preshape: str | None = None

    @classmethod
    def from_hand(cls, hand, preshape: str | None = None, scene=None) -> HandPolytopes:
        """Every collision geom of `hand` (a `HandSpec`) with the joints at `preshape` (None = open)."""
        from scipy.spatial import ConvexHull

        from graspbench.sim.scene import HandScene

        scene = scene or HandScene(hand, None)
        m, d = scene.model, scene.data
        scene.set_joints(hand.preshape_vector(preshape))
        scene.set_gcp_pose(np.eye(4))
        scene.forward()
        T_gcp = scene.site_pose()  # = identity up to round-off
        R0, t0 = T_gcp[:3, :3], T_gcp[:3, 3]
        planes, centres, radii, links = [], [], [], []
        for g in scene.hand_geoms:
            g = int(g)
            gtype = int(m.geom_type[g])
            if gtype == mujoco.mjtGeom.mjGEOM_MESH:
                mid = int(m.geom_dataid[g])
                a, n = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
                V = np.asarray(m.mesh_vert[a:a + n], dtype=np.float64)
            elif gtype == mujoco.mjtGeom.mjGEOM_PLANE:
                raise ExecutionError(f"AVPP: hand {hand.name} has a plane geom; hands must be bounded")
            else:
                V = _primitive_vertices(gtype, np.asarray(m.geom_size[g], dtype=np.float64))
            R = d.geom_xmat[g].reshape(3, 3)
            W = (V @ R.T + d.geom_xpos[g] - t0) @ R0  # vertices in the GCP frame
            eq = ConvexHull(W).equations  # (n, d) with n·x + d <= 0 inside, |n| = 1
            eq = np.unique(np.round(eq, 12), axis=0)
            c = 0.5 * (W.min(0) + W.max(0))
            planes.append(eq)
            centres.append(c)
            radii.append(float(np.linalg.norm(W - c, axis=1).max()))
            links.append(scene.link_of_geom[g])
        a = np.asarray(hand.approach_axis, dtype=np.float64)
        return cls(planes, np.array(centres), np.array(radii), links, a / np.linalg.norm(a), hand.name, preshape)

    def __post_init__(self):
        # the planes packed for the compiled kernel: rows of polytope i are flat[offsets[i]:offsets[i+1]]
        sizes = [len(E) for E in self.planes]
        self._flat = (np.ascontiguousarray(np.concatenate(self.planes), dtype=np.float64) if self.planes
                      else np.zeros((0, 4)))
        self._offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)

    def collision_intervals(self, points, radii, method: str = "compiled") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For points `(N, 3)` (GCP frame, m) of radius `radii (N,)` (m): the back-off distances δ
        (m) at which each collides with each polytope, as intervals `[lo, hi]`. Returns
        `(lo (K,), hi (K,), polytope (K,) int64)` of the non-empty intervals that reach δ >= 0, ordered
        by polytope, then point. method: "compiled" (the kernel) or "numpy" (the reference); they
        agree within INTERVAL_TOL on the same intervals."""
        P = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        r = np.ascontiguousarray(np.broadcast_to(np.asarray(radii, dtype=np.float64), (len(P),)))
        a = self.approach
        if method == "compiled":
            n = len(self.planes)
            if n == 0 or len(P) == 0:
                return np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64)
            return _intervals_kernel(P, r, np.ascontiguousarray(a, dtype=np.float64), self._flat, self._offsets,
                                     np.ascontiguousarray(self.centres, dtype=np.float64).reshape(n, 3),
                                     np.ascontiguousarray(self.radii, dtype=np.float64))
        if method != "numpy":
            raise ValueError(f"collision_intervals: method must be 'compiled' or 'numpy', got {method!r}")
        LO, HI, IDX = [], [], []
        for i, (E, c, rad) in enumerate(zip(self.planes, self.centres, self.radii)):
            # prefilter: distance from the point's path {p + δ a} to the polytope's bounding sphere
            q = P - c
            along = q @ a
            perp2 = np.einsum("ij,ij->i", q, q) - along ** 2
            near = perp2 <= (rad + r) ** 2
            if not near.any():
                continue
            Pn, rn = P[near], r[near]
            cj = rn[:, None] - (Pn @ E[:, :3].T + E[:, 3])  # need s_j δ <= c_j for every plane j
            s = E[:, :3] @ a
            pos, neg, zero = s > PARALLEL_TOL, s < -PARALLEL_TOL, np.abs(s) <= PARALLEL_TOL
            hi = np.min(np.where(pos, cj / np.where(pos, s, 1.0), np.inf), axis=1)
            lo = np.max(np.where(neg, cj / np.where(neg, s, 1.0), -np.inf), axis=1)
            ok = (lo <= hi) & (hi >= 0)
            if zero.any():
                ok &= np.all(np.where(zero, cj >= 0, True), axis=1)
            if ok.any():
                LO.append(lo[ok])
                HI.append(hi[ok])
                IDX.append(np.full(int(ok.sum()), i))
        if not LO:
            return np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64)
        return np.concatenate(LO), np.concatenate(HI), np.concatenate(IDX)

    def colliding_links(self, points, radii, method: str = "compiled") -> list[str]:
        """Links (sorted) whose polytopes contain a point at the current pose (δ = 0)."""
        lo, hi, idx = self.collision_intervals(points, radii, method)
        hit = (lo <= 0) & (hi >= 0)
        return sorted({self.links[i] for i in idx[hit]})


INTERVAL_TOL = 1e-12  # m: compiled vs numpy interval ends (the same formulas, other summation order)
PARALLEL_TOL = 1e-12  # |n·a| below this: the plane is parallel to the approach (as the reference)


@njit(cache=True)
def _intervals_kernel(P, r, a, flat, offsets, centres, radii):
    """`HandPolytopes.collision_intervals` compiled. P `(N, 3)`, r `(N,)`, a `(3,)`, flat `(ΣP_i, 4)`
    plane rows, offsets `(n + 1,)`, centres `(n, 3)`, radii `(n,)` (GCP frame, m). Per point and
    polytope: the line prefilter of the reference, then planes in order with an early exit once the
    interval is empty or ends before 0 (lo only grows and hi only shrinks, so the answer is the
    reference's)."""
    N = P.shape[0]
    n = offsets.shape[0] - 1
    LO = np.empty(N * n)
    HI = np.empty(N * n)
    IDX = np.empty(N * n, dtype=np.int64)
    k = 0
    for i in range(n):
        c0, c1, c2 = centres[i, 0], centres[i, 1], centres[i, 2]
        for p in range(N):
            q0, q1, q2 = P[p, 0] - c0, P[p, 1] - c1, P[p, 2] - c2
            along = q0 * a[0] + q1 * a[1] + q2 * a[2]
            perp2 = q0 * q0 + q1 * q1 + q2 * q2 - along * along
            if perp2 > (radii[i] + r[p]) ** 2:
                continue
            lo, hi = -np.inf, np.inf
            ok = True
            for j in range(offsets[i], offsets[i + 1]):
                nx, ny, nz, d = flat[j, 0], flat[j, 1], flat[j, 2], flat[j, 3]
                cj = r[p] - (P[p, 0] * nx + P[p, 1] * ny + P[p, 2] * nz + d)
                s = nx * a[0] + ny * a[1] + nz * a[2]
                if s > PARALLEL_TOL:
                    v = cj / s
                    if v < hi:
                        hi = v
                elif s < -PARALLEL_TOL:
                    v = cj / s
                    if v > lo:
                        lo = v
                elif cj < 0:
                    ok = False
                if not ok or lo > hi or hi < 0:
                    ok = False
                    break
            if ok:
                LO[k], HI[k], IDX[k] = lo, hi, i
                k += 1
    return LO[:k].copy(), HI[:k].copy(), IDX[:k].copy()


# ---------------------------------------------------------------------- AVPP
@dataclass
class AvppResult:
    """What AVPP did. T_cam_gcp: the grasp after AVPP `(4, 4)`; needed: the hand touched the depth
    points at the predicted pose; distance: m moved back (k·step); freed: False if `max_distance` was
    not enough (T_cam_gcp is then the last pose tried); links: links that touched at the start."""

    T_cam_gcp: np.ndarray
    needed: bool
    distance: float
    steps: int
    freed: bool
    links: list[str] = field(default_factory=list)
    points: int = 0


def depth_points(depth, camera, point_size: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points `(N, 3)` of the object pixels of `depth` and their cube half-sizes `(N,)`
    (m): `point_size` pixel footprints at each point's depth."""
    d = check_depth(depth)
    P = backproject(d, camera)
    return P, point_size * P[:, 2] / camera.focal


def avpp(T_cam_gcp, points, radii, hand: HandPolytopes, *, step: float = 0.005,
         max_distance: float = 0.30, method: str = "compiled") -> AvppResult:
    """Move the hand at `T_cam_gcp` back along −approach until it is clear of the depth points.

    points `(N, 3)` camera frame and radii `(N,)` from `depth_points`. Exact for the step grid: the
    result is the first k·step (k = 0, 1, …) at which no point is inside any hand polytope. method:
    `HandPolytopes.collision_intervals`'s ("numpy" = the reference)."""
    T = np.asarray(T_cam_gcp, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    P_gcp = (np.asarray(points, dtype=np.float64) - t) @ R
    lo, hi, idx = hand.collision_intervals(P_gcp, radii, method)
    at_start = (lo <= 0) & (hi >= 0)
    if not at_start.any():
        return AvppResult(T.copy(), False, 0.0, 0, True, [], len(P_gcp))
    links = sorted({hand.links[i] for i in idx[at_start]})
    K = int(math.floor(max_distance / step + 1e-9))
    k_lo = np.clip(np.ceil(lo / step - 1e-9), 0, K + 1).astype(np.int64)
    k_hi = np.clip(np.floor(hi / step + 1e-9), -1, K).astype(np.int64)
    keep = k_lo <= k_hi
    cover = np.zeros(K + 2, dtype=np.int64)
    np.add.at(cover, k_lo[keep], 1)
    np.add.at(cover, k_hi[keep] + 1, -1)
    blocked = np.cumsum(cover)[: K + 1] > 0
    free = np.flatnonzero(~blocked)
    freed = len(free) > 0
    k = int(free[0]) if freed else K
    a_cam = R @ hand.approach
    out = T.copy()
    out[:3, 3] = t - k * step * a_cam
    return AvppResult(out, True, k * step, k, freed, links, len(P_gcp))


# ---------------------------------------------------------------------- one execution
@dataclass
class Execution:
    """One method run on one image, post-processed. `status` "ok" or "failed" (then `reason` says why
    and the poses may be None); T_cam_pred: the method's grasp after Z-compensation (before AVPP);
    T_cam_gcp: the grasp to execute."""

    status: str
    reason: str = ""
    T_cam_pred: np.ndarray | None = None
    T_cam_gcp: np.ndarray | None = None
    z_shift: float = 0.0
    avpp: AvppResult | None = None
    seconds_predict: float = 0.0
    seconds_avpp: float = 0.0


def validate_pose(T, what: str = "grasp") -> str:
    """'' if `T` is a finite rigid transform, else the reason in words."""
    A = np.asarray(T, dtype=np.float64) if T is not None else None
    if A is None or A.shape != (4, 4):
        return f"the method returned {what} of shape {None if A is None else A.shape}, not (4, 4)"
    if not np.isfinite(A).all():
        return f"the method returned a {what} with NaN or infinite entries"
    if not is_rigid_transform(A, tol=1e-4):
        R = A[:3, :3]
        return (f"the method returned a {what} whose rotation is not a rotation matrix "
                f"(|RᵀR − I| = {np.abs(R.T @ R - np.eye(3)).max():.2g}, det = {np.linalg.det(R):.3g})")
    return ""


def orthonormalize(T) -> np.ndarray:
    """`T` with its rotation snapped to the nearest rotation (SVD); for poses within `validate_pose`'s tolerance."""
    T = np.array(T, dtype=np.float64)
    U, _, Vt = np.linalg.svd(T[:3, :3])
    T[:3, :3] = U @ Vt
    T[3] = [0, 0, 0, 1]
    return T
