"""Quality protocols: every setting that changes a grasp score, as data, with two named presets.

A result records ``protocol.to_dict()`` next to its numbers, so "quality 0.31" always says which
quality it is. Presets:

* ``simox`` — what the paper's numbers mean (Simox v2.3.74 as used by Schmidt et al.): Simox's
  wrench construction with its 45 degree cone (mu = 0.35 is recorded but has no effect), torques
  scaled by 2 / L (L = largest AABB side), quality = GWS distance from its vertex centroid divided
  by the OWS value (300 random faces, seed 0), Simox force closure (joggled hull, 1e-4 slack);
  robustness: 300 pose samples, +-10 mm, +-5 deg, truncated normal.
* ``classical`` — the textbook Ferrari-Canny epsilon: true Coulomb cone mu = 0.35 (half-angle
  19.3 deg), 8 edges with unit normal force, torques about the object centre scaled by 1 / rho
  (rho = the largest distance from that centre to a mesh vertex, so |torque| <= |force| and the
  score does not depend on object size), epsilon = distance from the wrench origin to the hull
  boundary, exact force closure (`is_force_closure`); same robustness sampling.
* ``soft`` — ``classical`` with soft-finger contacts: each contact can also resist a torque about its
  normal up to gamma times its normal force, gamma = (2/3) mu r for a flat patch of radius r = 5 mm under
  uniform pressure (Howe & Cutkosky 1996). This is the contact model Dex-Net and GraspNet use for
  parallel jaws: with hard point contacts two pads can never resist a torque about the line joining
  them, so no two-finger grasp is force closure; with soft contacts an antipodal pinch is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any, NamedTuple

import numpy as np

from .closure import DEFAULT_TOL, _hull_epsilon, is_force_closure
from .simox import ObjectWrenchSpace, object_wrench_space, simox_object_constants, simox_quality
from .wrenches import contact_wrenches, soft_torsion

__all__ = [
    "MEASURES",
    "CONTACT_MODELS",
    "TORQUE_SCALINGS",
    "QualityProtocol",
    "PRESETS",
    "get_protocol",
    "protocol_names",
    "parse_protocol_names",
    "check_shared_perturbations",
    "PERTURBATION_FIELDS",
    "torque_scale_for",
    "GraspScore",
    "GraspEvaluator",
]

MEASURES = ("simox", "epsilon")
TORQUE_SCALINGS = ("simox", "max_radius", "unit")
CONTACT_MODELS = ("hard", "soft")


@dataclass(frozen=True)
class QualityProtocol:
    """How grasps are scored. JSON-serialisable through `to_dict` / `from_dict`.

    name: preset name (or a user label). measure: "simox" (Simox wrenches and normalised quality)
    or "epsilon" (classical wrenches and Ferrari-Canny epsilon). mu: friction coefficient.
    simox_cone: True uses Simox's 45 degree cone (effective mu = 1; mu is then recorded only).
    cone_edges: edges per linearised cone. torque_scaling: "simox" = 2 / L, "max_radius" = 1 / rho,
    "unit" = 1 (1/m; see `torque_scale_for`); the simox measure always uses 2 / L.
    fc_tol: relative tolerance of the exact force-closure test (epsilon measure).
    ows_faces, ows_seed: Simox OWS face sample (simox measure).
    perturbation_pos_bound: m; perturbation_ori_bound: rad; n_perturbations; normal_sampling:
    truncated normal (True) or uniform; seed: root seed of the perturbation streams.
    contact_model: "hard" (point contact with Coulomb friction) or "soft" (plus torsional friction
    about the normal, `graspbench.quality.wrenches.soft_torsion`; epsilon measure only).
    patch_radius: m, the soft contact's patch radius (ignored for hard contacts).
    """

    name: str = "simox"
    measure: str = "simox"
    mu: float = 0.35
    simox_cone: bool = True
    cone_edges: int = 8
    torque_scaling: str = "simox"
    fc_tol: float = DEFAULT_TOL
    ows_faces: int = 300
    ows_seed: int = 0
    perturbation_pos_bound: float = 0.010
    perturbation_ori_bound: float = math.radians(5.0)
    n_perturbations: int = 300
    normal_sampling: bool = True
    seed: int = 0
    contact_model: str = "hard"
    patch_radius: float = 0.005

    def __post_init__(self) -> None:
        if self.measure not in MEASURES:
            raise ValueError(f"measure must be one of {MEASURES}, got {self.measure!r}")
        if self.torque_scaling not in TORQUE_SCALINGS:
            raise ValueError(f"torque_scaling must be one of {TORQUE_SCALINGS}, got {self.torque_scaling!r}")
        if self.measure == "simox" and self.torque_scaling != "simox":
            raise ValueError("the simox measure uses Simox's 2/L torque scaling; set torque_scaling='simox'")
        if not (math.isfinite(self.mu) and self.mu >= 0.0):
            raise ValueError(f"mu must be finite and >= 0, got {self.mu}")
        if int(self.cone_edges) != self.cone_edges or self.cone_edges < 3:
            raise ValueError(f"cone_edges must be an integer >= 3, got {self.cone_edges}")
        if not (self.fc_tol > 0.0 and self.perturbation_pos_bound >= 0.0 and self.perturbation_ori_bound >= 0.0):
            raise ValueError("fc_tol must be > 0 and the perturbation bounds >= 0")
        if self.n_perturbations < 0 or self.ows_faces < 1:
            raise ValueError("n_perturbations must be >= 0 and ows_faces >= 1")
        if self.contact_model not in CONTACT_MODELS:
            raise ValueError(f"contact_model must be one of {CONTACT_MODELS}, got {self.contact_model!r}")
        if self.contact_model == "soft" and self.measure == "simox":
            raise ValueError("the simox measure has hard point contacts only (as Simox); use measure='epsilon' "
                             "for contact_model='soft'")
        if not (math.isfinite(self.patch_radius) and self.patch_radius >= 0.0):
            raise ValueError(f"patch_radius must be finite and >= 0 (m), got {self.patch_radius}")
        if self.contact_model == "soft" and not (self.patch_radius > 0.0 and self.mu > 0.0):
            raise ValueError("a soft contact needs patch_radius > 0 and mu > 0 (else it is a hard contact)")

    @property
    def torsion(self) -> float:
        """gamma (m): the largest torque about a contact normal per unit normal force; 0 for hard contacts."""
        return soft_torsion(self.mu, self.patch_radius) if self.contact_model == "soft" else 0.0

    @property
    def effective_mu(self) -> float:
        """The friction coefficient the cones actually have (1.0 under Simox's cone bug)."""
        return 1.0 if self.simox_cone else float(self.mu)

    def to_dict(self) -> dict[str, Any]:
        """All fields as plain JSON types (every field is a scalar, so this equals `dataclasses.asdict`
        at a tenth of its cost: robustness records one per protocol per grasp)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "QualityProtocol":
        """Inverse of `to_dict`; unknown keys are an error (a typo must not silently fall back)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown quality protocol field(s): {', '.join(unknown)}")
        return cls(**d)

    def with_overrides(self, **overrides: Any) -> "QualityProtocol":
        """A copy with some fields changed (validated like any protocol)."""
        return replace(self, **overrides)


PRESETS: dict[str, QualityProtocol] = {
    "simox": QualityProtocol(name="simox"),
    "classical": QualityProtocol(
        name="classical", measure="epsilon", simox_cone=False, torque_scaling="max_radius"
    ),
    "soft": QualityProtocol(
        name="soft", measure="epsilon", simox_cone=False, torque_scaling="max_radius", contact_model="soft"
    ),
}


def protocol_names() -> tuple[str, ...]:
    return tuple(sorted(PRESETS))


def get_protocol(name: str, **overrides: Any) -> QualityProtocol:
    """The named preset, optionally with a few fields overridden."""
    try:
        p = PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown quality protocol {name!r}; known: {', '.join(protocol_names())}") from None
    return p.with_overrides(**overrides) if overrides else p


# What one set of displaced closings depends on: protocols scored on the same closings share these.
PERTURBATION_FIELDS = ("perturbation_pos_bound", "perturbation_ori_bound", "n_perturbations", "normal_sampling")


def check_shared_perturbations(protocols) -> None:
    """ValueError naming the field and the protocols when `protocols` (QualityProtocol) do not share
    the pose-uncertainty settings `PERTURBATION_FIELDS` (one set of displaced closings serves them all)."""
    protocols = list(protocols)
    first = protocols[0]
    for p in protocols[1:]:
        for f in PERTURBATION_FIELDS:
            if getattr(p, f) != getattr(first, f):
                raise ValueError(f"protocols {first.name!r} and {p.name!r} differ in {f} ({getattr(first, f)!r} vs "
                                 f"{getattr(p, f)!r}); protocols scored on the same displaced closings must share "
                                 f"{', '.join(PERTURBATION_FIELDS)}")


def parse_protocol_names(value: Any, where: str = "protocols") -> tuple[str, ...]:
    """A task's list of protocol names (`[evaluation] protocols`), checked: a non-empty list of distinct
    preset names whose pose-uncertainty settings agree. The first is the headline. "hand" stands for
    the hand's own protocol (its hand.toml `protocol`), resolved where the hand is known
    (`graspbench.benchmark.EvaluationConfig.for_task`). ValueError naming `where`, the entry and the
    known names."""
    known = ", ".join(("hand",) + protocol_names())
    if isinstance(value, str) or not isinstance(value, (list, tuple)):
        raise ValueError(f"{where}: must be a list of protocol names (known: {known}), got {value!r}")
    if not value:
        raise ValueError(f"{where}: is empty; name at least one protocol (known: {known})")
    seen: list[str] = []
    for i, name in enumerate(value):
        if not isinstance(name, str):
            raise ValueError(f"{where}: entry {i + 1} ({name!r}) is not a protocol name; known: {known}")
        if name not in PRESETS and name != "hand":
            raise ValueError(f"{where}: entry {i + 1}, {name!r}, is not a quality protocol; known: {known}")
        if name in seen:
            raise ValueError(f"{where}: entry {i + 1}, {name!r}, is listed twice")
        seen.append(name)
    try:
        check_shared_perturbations([PRESETS[n] for n in seen if n != "hand"])
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    return tuple(seen)


def torque_scale_for(protocol: QualityProtocol, vertices: np.ndarray, faces: np.ndarray, reference: np.ndarray) -> float:
    """The torque_scale (1/m) the protocol prescribes for an object.

    vertices: (V, 3) float64, m, object frame; faces: (F, 3) int; reference: (3,) float64, m,
    object frame — the torque reference point. "simox": 2 / L (L = largest AABB side);
    "max_radius": 1 / max |v - reference| over the face corners; "unit": 1.
    """
    if protocol.torque_scaling == "unit":
        return 1.0
    if protocol.torque_scaling == "simox":
        return 2.0 / simox_object_constants(vertices, faces)[1]
    corners = np.asarray(vertices, dtype=np.float64)[np.unique(np.asarray(faces))]
    rho = float(np.max(np.linalg.norm(corners - np.asarray(reference, dtype=np.float64).reshape(3), axis=1)))
    if not rho > 0.0:
        raise ValueError("mesh: all vertices coincide with the torque reference")
    return 1.0 / rho


class GraspScore(NamedTuple):
    force_closure: bool
    quality: float


class GraspEvaluator:
    """Scores grasps on one object under one protocol; the per-object constants are computed once.

    vertices: (V, 3) float64, m, object frame; faces: (F, 3) int, outward winding.
    torque_reference: (3,) float64, m, object frame, or None — for the epsilon measure, the point
        torques are taken about (e.g. the centre of mass from the simulator); None uses Simox's
        centre (mean of triangle corners). The simox measure always uses Simox's centre.
    ows: a precomputed `ObjectWrenchSpace` (e.g. from a cache), or None to compute it lazily.
    """

    def __init__(
        self,
        protocol: QualityProtocol,
        vertices: np.ndarray,
        faces: np.ndarray,
        torque_reference: np.ndarray | None = None,
        ows: ObjectWrenchSpace | None = None,
    ) -> None:
        self.protocol = protocol
        self._vertices = np.asarray(vertices, dtype=np.float64)
        self._faces = np.asarray(faces)
        center, _ = simox_object_constants(self._vertices, self._faces)
        self.torque_reference = center if torque_reference is None else np.asarray(torque_reference, dtype=np.float64).reshape(3)
        self.torque_scale = torque_scale_for(protocol, self._vertices, self._faces, self.torque_reference)
        if ows is not None and (ows.cone_edges, ows.cone_bug) != (protocol.cone_edges, protocol.simox_cone):
            raise ValueError("ows: computed with a different cone than the protocol's")
        self._ows = ows

    @property
    def ows(self) -> ObjectWrenchSpace:
        if self._ows is None:
            p = self.protocol
            self._ows = object_wrench_space(
                self._vertices, self._faces, seed=p.ows_seed, n_faces=p.ows_faces, cone_edges=p.cone_edges, mu=p.mu, cone_bug=p.simox_cone
            )
        return self._ows

    def wrenches(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Classical wrenches under this protocol: (n * r, 6) float64, r = cone_edges (+ 2 torsion rows for
        soft contacts) (points (n, 3) m, normals (n, 3) inward, object frame)."""
        p = self.protocol
        return contact_wrenches(points, normals, p.effective_mu, p.cone_edges, self.torque_reference, self.torque_scale,
                                p.torsion)

    def evaluate(self, points: np.ndarray, normals: np.ndarray, force_sign: np.ndarray | None = None) -> GraspScore:
        """Force closure and quality of one grasp.

        points: (n, 3) float64, m, object frame; normals: (n, 3) float64, unit, object frame, INTO
        the object; force_sign: (n,) float64 or None — Simox's s (simox measure only).
        """
        p = self.protocol
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if p.measure == "simox":
            if len(points) == 0:
                return GraspScore(False, 0.0)
            s = simox_quality(points, normals, self.ows, force_sign)
            return GraspScore(s.force_closure, s.quality)
        if len(points) == 0:
            return GraspScore(False, 0.0)
        W = self.wrenches(points, normals)
        fc = is_force_closure(W, p.fc_tol)
        return GraspScore(fc, _hull_epsilon(W[np.any(W != 0.0, axis=1)], None) if fc else 0.0)
