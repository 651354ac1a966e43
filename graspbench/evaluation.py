"""Grasp evaluation in MuJoCo: close the hand, turn contacts into wrenches, score them.

`evaluate_grasp` is one grasp (a GCP pose in the object frame, an optional preshape): closing, force
closure under a quality protocol, the classical Ferrari–Canny epsilon and Simox's normalised quality.
`evaluate_robustness` is Simox's `GraspEvaluationPoseUncertainty`: the object displaced N times about
the nominal contacts' centroid, the hand re-opened and re-closed for each. A `ScorerSet` holds several
protocols (Table I's simox, classical, soft side by side); `evaluate_grasp` and
`evaluate_robustness_all` close the hand once per pose and score the closing under each of them.

The numerics live in `graspbench.quality` (no MuJoCo there); this module is the bridge.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from graspbench.quality.minnorm import hull_distance_decide, hull_distance_decide_many
from graspbench.quality import (
    GraspEvaluator,
    ObjectWrenchSpace,
    PERTURBATION_FIELDS,
    SIMOX_FC_SLACK,
    QualityProtocol,
    check_shared_perturbations,
    contact_wrenches_batch,
    get_protocol,
    is_force_closure,
    is_force_closure_batch,
    object_wrench_space,
    pad_contacts,
    perturbation_matrices,
    sample_pose_perturbations,
    simox_contact_wrenches,
    simox_object_constants,
    summarize_robustness,
)
from graspbench.sim.closing import ClosingResult, Contact, close_hand
from graspbench.sim.scene import HandScene
from graspbench.transforms import invert


class GraspScorer:
    """Scores contact sets on one object: the protocol's force closure and quality, plus the
    classical epsilon and Simox's quality, whatever the protocol (so results can be set side by side).

    vertices: (V, 3) float64, m, object frame; faces: (F, 3) int, outward; center_of_mass: (3,)
    float64, m, object frame — the torque reference of the classical epsilon (Simox always uses the
    mean of its triangle corners). Per-object constants (Simox's object wrench space) are computed once.
    """

    def __init__(self, protocol: QualityProtocol | str, vertices, faces, center_of_mass=None):
        self.protocol = get_protocol(protocol) if isinstance(protocol, str) else protocol
        v, f = np.asarray(vertices, dtype=np.float64), np.asarray(faces)
        com = None if center_of_mass is None else np.asarray(center_of_mass, dtype=np.float64)
        simox = self.protocol if self.protocol.measure == "simox" else get_protocol("simox")
        ows = cached_object_wrench_space(v, f, simox)
        self._main = GraspEvaluator(self.protocol, v, f, torque_reference=com,
                                    ows=ows if self.protocol.measure == "simox" else None)
        self._classical = (self._main if self.protocol.measure == "epsilon"
                           else GraspEvaluator(get_protocol("classical"), v, f, torque_reference=com))
        self._simox = self._main if self.protocol.measure == "simox" else GraspEvaluator(simox, v, f, ows=ows)
        self._simox_centre, self._simox_extent = simox_object_constants(v, f)

    @property
    def scorers(self) -> dict[str, "GraspScorer"]:
        """`{protocol name: scorer}`: this scorer alone (the interface `ScorerSet` shares)."""
        return {self.protocol.name: self}

    def score(self, contacts: list[Contact]) -> dict[str, Any]:
        """`{"force_closure", "quality", "epsilon", "simox_quality", "protocols"}` for a list of contacts;
        "protocols" is `{name: {"force_closure", "quality"}}` for this scorer's protocol."""
        if not contacts:
            return {"force_closure": False, "quality": 0.0, "epsilon": 0.0, "simox_quality": 0.0,
                    "protocols": {self.protocol.name: {"force_closure": False, "quality": 0.0}}}
        P = np.array([c.point for c in contacts])
        N = np.array([c.normal for c in contacts])
        main = self._main.evaluate(P, N)
        eps = main if self._classical is self._main else self._classical.evaluate(P, N)
        sim = main if self._simox is self._main else self._simox.evaluate(P, N)
        return {"force_closure": bool(main.force_closure), "quality": float(main.quality),
                "epsilon": float(eps.quality), "simox_quality": float(sim.quality),
                "protocols": {self.protocol.name: {"force_closure": bool(main.force_closure),
                                                   "quality": float(main.quality)}}}

    def score_protocol(self, P: np.ndarray, N: np.ndarray) -> tuple[bool, float]:
        """The protocol's own (force closure, quality) of contacts `P (k, 3)` m and `N (k, 3)` unit inward
        normals, object frame; (False, 0.0) without contacts."""
        if len(P) == 0:
            return False, 0.0
        s = self._main.evaluate(P, N)
        return bool(s.force_closure), float(s.quality)

    def force_closure(self, contacts: list[Contact]) -> bool:
        """The protocol's force-closure decision only (no hull, no quality): what robustness needs.

        Classical measure: the exact test (`is_force_closure`). Simox measure: Simox's criterion, the
        origin within 1e-4 of the hull of Simox's wrenches (its facets' slack), decided as the
        distance from the origin to the hull by NNLS instead of a 6-D hull. Like Simox it accepts
        flat wrench sets that contain the origin, such as a two-finger pinch; it can differ from the
        hull test only where the origin sits within 1e-4 of a sharp vertex."""
        if not contacts:
            return False
        return self.force_closure_points(np.array([c.point for c in contacts]), np.array([c.normal for c in contacts]))

    def force_closure_points(self, P: np.ndarray, N: np.ndarray) -> bool:
        """`force_closure` of contacts given as arrays: `P (k, 3)` points, m, object frame; `N (k, 3)`
        unit inward normals (in the order `ClosingResult.contacts` lists them: by link name)."""
        if len(P) == 0:
            return False
        p = self.protocol
        if p.measure == "simox":
            W = simox_contact_wrenches(P, N, self._simox_centre, self._simox_extent, None, p.mu, p.cone_edges,
                                       p.simox_cone)
            return simox_force_closure(W)
        return bool(is_force_closure(self._main.wrenches(P, N), p.fc_tol))


    def force_closure_many(self, points: list[np.ndarray], normals: list[np.ndarray]) -> np.ndarray:
        """`force_closure_points` for many contact sets at once: `(len(points),)` bool; `points[i]`,
        `normals[i]`: `(k_i, 3)` m / unit inward, object frame. Simox measure: the wrenches of all sets
        are built in one vectorised call (row by row the same numbers as one set at a time), then each
        set is decided. Epsilon measures: the sets padded and decided by `is_force_closure_batch` (the
        criterion of `is_force_closure`, which it can only contradict within 1e-9 σ₁ of the hull
        boundary: tests/test_quality.py; tests/test_evaluation.py checks it against one set at a time)."""
        out = np.zeros(len(points), dtype=bool)
        p = self.protocol
        if p.measure != "simox":  # the epsilon measures (hard or soft contacts): one batched exact test
            full = [i for i, P in enumerate(points) if len(P)]
            if full:
                Pp, Np, mask = pad_contacts([points[i] for i in full], [normals[i] for i in full])
                W, wmask = contact_wrenches_batch(Pp, Np, p.effective_mu, mask, p.cone_edges,
                                                  self._main.torque_reference, self._main.torque_scale, p.torsion)
                out[full] = is_force_closure_batch(W, wmask, p.fc_tol)
            return out
        counts = np.array([len(P) for P in points], dtype=np.int64)
        if not counts.sum():
            return out
        return self.force_closure_stacked(np.concatenate([P for P in points if len(P)]),
                                          np.concatenate([N for N in normals if len(N)]), counts)

    def force_closure_stacked(self, P: np.ndarray, N: np.ndarray, counts: np.ndarray) -> np.ndarray:
        """`force_closure_many` of S contact sets given stacked: `(S,)` bool. `P (K, 3)` points, m,
        object frame, and `N (K, 3)` unit inward normals, set after set (each in link-name order);
        `counts (S,)` int, contacts per set (0 allowed; sum K). Simox measure: every set's wrenches in
        one vectorised call and the decisions by `simox_force_closure_many` (the decisions of
        `simox_force_closure` one set at a time: tests/test_evaluation.py); no Python object per set."""
        counts = np.asarray(counts, dtype=np.int64).reshape(-1)
        p = self.protocol
        if p.measure != "simox":
            cuts = np.cumsum(counts)[:-1]
            return self.force_closure_many(np.split(np.asarray(P).reshape(-1, 3), cuts),
                                           np.split(np.asarray(N).reshape(-1, 3), cuts))
        if not counts.sum():
            return np.zeros(len(counts), dtype=bool)
        W = simox_contact_wrenches(P, N, self._simox_centre, self._simox_extent, None, p.mu, p.cone_edges,
                                   p.simox_cone)
        return simox_force_closure_many(W, counts * p.cone_edges)


class ScorerSet:
    """Several quality protocols on one object, scored on the same contacts (one closing, several
    scorers). The first protocol is the headline: `protocol`, and the flat keys of `score`, are its.

    protocols: presets or names, distinct names; all must share the pose-uncertainty settings
    (perturbation bounds, count, sampling), since the displaced closings are shared. vertices: (V, 3)
    float64, m, object frame; faces: (F, 3) int; center_of_mass: (3,) float64, m, object frame.
    """

    def __init__(self, protocols, vertices, faces, center_of_mass=None):
        protos = [get_protocol(p) if isinstance(p, str) else p for p in protocols]
        if not protos:
            raise ValueError("ScorerSet: no protocols")
        names = [p.name for p in protos]
        if len(set(names)) != len(names):
            raise ValueError(f"ScorerSet: protocol names repeat: {names}")
        check_shared_perturbations(protos)
        self.scorers: dict[str, GraspScorer] = {p.name: GraspScorer(p, vertices, faces, center_of_mass) for p in protos}
        self.headline = self.scorers[names[0]]

    @property
    def protocol(self) -> QualityProtocol:
        return self.headline.protocol

    @property
    def protocols(self) -> list[QualityProtocol]:
        return [s.protocol for s in self.scorers.values()]

    def score(self, contacts: list[Contact]) -> dict[str, Any]:
        """As `GraspScorer.score` (the headline's flat keys) with "protocols" holding every protocol's
        `{"force_closure", "quality"}`; each protocol's numbers are computed once."""
        if not contacts:
            return self.headline.score(contacts) | {
                "protocols": {n: {"force_closure": False, "quality": 0.0} for n in self.scorers}}
        P = np.array([c.point for c in contacts])
        N = np.array([c.normal for c in contacts])
        per = {n: s.score_protocol(P, N) for n, s in self.scorers.items()}
        head = self.headline
        fc, q = per[head.protocol.name]
        # the flat epsilon / simox_quality: reuse a protocol of the set that scores as the preset does
        eps = next((per[n][1] for n, s in self.scorers.items() if _scores_as(s.protocol, "classical")), None)
        sim = next((per[n][1] for n, s in self.scorers.items() if _scores_as(s.protocol, "simox")), None)
        if eps is None:
            eps = float(head._classical.evaluate(P, N).quality)
        if sim is None:
            sim = float(head._simox.evaluate(P, N).quality)
        return {"force_closure": fc, "quality": q, "epsilon": float(eps), "simox_quality": float(sim),
                "protocols": {n: {"force_closure": f, "quality": v} for n, (f, v) in per.items()}}


def _scores_as(protocol: QualityProtocol, preset: str) -> bool:
    """Whether `protocol` gives the nominal scores of preset `preset` (equal but for its name and its
    pose-uncertainty settings, which only robustness reads)."""
    ignore = {"name", *PERTURBATION_FIELDS}
    a, b = protocol.to_dict(), get_protocol(preset).to_dict()
    return all(a[k] == b[k] for k in a if k not in ignore)


def simox_force_closure(W: np.ndarray, slack: float = SIMOX_FC_SLACK) -> bool:
    """Simox's force-closure flag without its hull: distance(origin, conv(W)) <= `slack`.

    `W: (m, 6) float64` Simox wrenches. Needs at least 4 rows (Simox's hull needs 4 points). The
    min-norm point of conv(W) comes from NNLS on `[Wᵀ; ρ·1ᵀ] λ = [0; ρ]` (ρ large enforces Σλ = 1);
    before it, `hull_distance_decide` answers where certified bounds settle the comparison (they
    never change the decision: tests/test_quality.py)."""
    W = np.asarray(W, dtype=np.float64)
    W = W[np.any(W != 0.0, axis=1)]
    if len(W) < 4:
        return False
    if is_force_closure(W):  # strictly inside (the common case, ~40 µs): Simox says yes too
        return True
    decided = hull_distance_decide(W, slack)  # certified bounds settle most of the rest in µs
    if decided >= 0:
        return bool(decided)
    return simox_force_closure_nnls(W, slack)


def simox_force_closure_many(W: np.ndarray, rows: np.ndarray, slack: float = SIMOX_FC_SLACK) -> np.ndarray:
    """`simox_force_closure` of S wrench sets stacked: `(S,)` bool, the same decision set by set.

    W: (M, 6) float64 Simox wrenches, set after set; rows: (S,) int, rows per set (0 allowed, sum M).
    The decision is Simox's: distance(origin, conv(set)) <= `slack`. The reference settles it by the
    exact interior test, certified Gilbert bounds, then NNLS. Here one compiled call decides every
    set by Wolfe's min-norm-point algorithm with the same certified bounds and margin
    (`hull_distance_decide_many(..., wolfe=True)`: an answer is given only where a hull point or a
    separating plane proves it), and what it leaves undecided (a distance within 1e-9 of the
    threshold, a degenerate corral), or a set with a zero row (never from contacts: the edges are
    unit), goes to `simox_force_closure` itself. So the answers can differ from the reference's only
    where the reference itself is wrong beyond its own tolerances; tests/test_evaluation.py compares
    the two on recorded closings of every shipped hand and on random sets."""
    W = np.asarray(W, dtype=np.float64).reshape(-1, 6)
    rows = np.asarray(rows, dtype=np.int64).reshape(-1)
    out = np.zeros(len(rows), dtype=bool)
    starts = np.concatenate([[0], np.cumsum(rows)[:-1]]).astype(np.int64)
    full = np.flatnonzero(rows > 0)
    if not full.size:
        return out
    zero_rows = np.add.reduceat((~np.any(W != 0.0, axis=1)).astype(np.int64), starts[full]) > 0
    todo = full[~zero_rows & (rows[full] >= 4)]  # fewer than 4 rows: no (Simox's hull needs 4 points)
    ref = full[zero_rows]
    if todo.size:
        decided = hull_distance_decide_many(W, starts[todo], rows[todo], slack, True)
        out[todo] = decided == 1
        ref = np.concatenate([ref, todo[decided < 0]])
    for i in ref:
        out[i] = simox_force_closure(W[starts[i]:starts[i] + rows[i]], slack)
    return out


def simox_force_closure_nnls(W: np.ndarray, slack: float = SIMOX_FC_SLACK) -> bool:
    """The exact decision of `simox_force_closure` by NNLS alone (the reference of its shortcuts).
    `W: (m, 6) float64` Simox wrenches without zero rows, m >= 4."""
    from scipy.optimize import nnls

    rho = 1e3 * max(1.0, float(np.abs(W).max()))
    A = np.vstack([W.T, np.full((1, len(W)), rho)])
    b = np.zeros(7)
    b[6] = rho
    lam, _ = nnls(A, b, maxiter=50 * len(W))
    total = lam.sum()
    if not total > 0:
        return False
    return bool(np.linalg.norm(W.T @ (lam / total)) <= slack)


def cached_object_wrench_space(vertices, faces, protocol: QualityProtocol) -> ObjectWrenchSpace:
    """Simox's object wrench space (a 6-D hull of up to 2,400 points: seconds) cached on disk by a
    hash of the mesh and the protocol's OWS settings, in the user cache (`GRASPBENCH_CACHE`)."""
    import hashlib
    import json

    from graspbench import paths
    from graspbench.io import atomic_write_json

    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    key = hashlib.sha256(v.tobytes() + f.tobytes() + json.dumps(
        [protocol.ows_seed, protocol.ows_faces, protocol.cone_edges, protocol.mu, protocol.simox_cone]).encode()).hexdigest()[:24]
    path = paths.cache_dir() / "ows" / f"{key}.json"
    if path.is_file():
        try:
            return ObjectWrenchSpace.from_dict(json.loads(path.read_text()))
        except Exception:  # a corrupt entry is recomputed and replaced
            pass
    ows = object_wrench_space(v, f, seed=protocol.ows_seed, n_faces=protocol.ows_faces,
                              cone_edges=protocol.cone_edges, mu=protocol.mu, cone_bug=protocol.simox_cone)
    atomic_write_json(path, ows.to_dict())
    return ows


@dataclass
class GraspEvaluation:
    """One evaluated grasp. `reason` says in words why it is not force closure (empty if it is).
    The flat scores are the (headline) protocol's; `scores` is `{protocol name: {"force_closure",
    "quality"}}` for every protocol of the scorer (a `ScorerSet` has several)."""

    force_closure: bool
    quality: float
    epsilon: float
    simox_quality: float
    contacts: list[Contact]
    closing: ClosingResult
    protocol: str
    reason: str = ""
    scores: dict[str, dict[str, Any]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"force_closure": self.force_closure, "quality": self.quality, "epsilon": self.epsilon,
                "simox_quality": self.simox_quality, "protocol": self.protocol, "reason": self.reason,
                "scores": self.scores,
                "contacts": [{"link": c.link, "point": c.point.tolist(), "normal": c.normal.tolist(),
                              "distance": c.distance} for c in self.contacts],
                "joints": self.closing.q.tolist()}


def evaluate_grasp(scene: HandScene, scorer: GraspScorer | ScorerSet, T_obj_gcp, preshape: str | None = None,
                   *, method: str = "engine") -> GraspEvaluation:
    """Close the hand at GCP pose `T_obj_gcp` `(4, 4)` (object frame) from `preshape` and score it
    (one closing; a `ScorerSet` scores it under each of its protocols)."""
    scene.set_gcp_pose(np.asarray(T_obj_gcp, dtype=np.float64))
    closing = close_hand(scene, preshape, method=method)
    name = scorer.protocol.name
    if closing.initial_collision:
        zero = {n: {"force_closure": False, "quality": 0.0} for n in scorer.scorers}
        return GraspEvaluation(False, 0.0, 0.0, 0.0, [], closing, name,
                               f"the open hand collides with the object ({', '.join(closing.colliding_links)})", zero)
    s = scorer.score(closing.contacts)
    reason = ""
    if not s["force_closure"]:
        n = len(closing.contacts)
        reason = ("no finger touches the object" if n == 0 else
                  f"only {n} contact{'s' if n > 1 else ''} ({', '.join(c.link for c in closing.contacts)})"
                  if n < 2 else f"{n} contacts do not resist every wrench (not force closure)")
    return GraspEvaluation(s["force_closure"], s["quality"], s["epsilon"], s["simox_quality"],
                           closing.contacts, closing, name, reason, s["protocols"])


@dataclass
class RobustnessResult:
    """Simox's statistics over displaced object poses (see `graspbench.quality.RobustnessSummary`).

    `force_closure_rate_all` counts poses that start in collision as failures (Table I's column);
    `force_closure_rate_valid` averages over collision-free poses only. Only force closure is decided
    per pose (Table I reports the nominal grasp's quality, not a mean over displaced ones)."""

    n_tested: int
    n_valid: int
    n_collision: int
    n_force_closure: int
    force_closure_rate_all: float
    force_closure_rate_valid: float
    protocol: dict[str, Any] = field(default_factory=dict)
    seed: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def displaced_gcp_poses(P: np.ndarray, T_obj_gcp: np.ndarray) -> np.ndarray:
    """The GCP poses of the displaced copies, `P[i]⁻¹ · T_obj_gcp`: `(n, 4, 4)` float64, object frame.

    P: (n, 4, 4) float64 rigid object displacements (`perturbation_matrices`); T_obj_gcp: (4, 4)
    float64. One batched inversion and product instead of `transforms.invert` per copy, with the
    same operations, so the same numbers bit for bit (tests/test_evaluation.py)."""
    P = np.asarray(P, dtype=np.float64).reshape(-1, 4, 4)
    Rt = np.swapaxes(P[:, :3, :3], 1, 2)
    Pi = np.zeros_like(P)
    Pi[:, :3, :3] = Rt
    Pi[:, :3, 3] = -(Rt @ P[:, :3, 3, None])[..., 0]
    Pi[:, 3, 3] = 1.0
    return Pi @ np.asarray(T_obj_gcp, dtype=np.float64)


def displaced_gcp_poses_reference(P: np.ndarray, T_obj_gcp: np.ndarray) -> np.ndarray:
    """`displaced_gcp_poses` one copy at a time through `transforms.invert` (its reference)."""
    return np.array([invert(Pk) @ np.asarray(T_obj_gcp, dtype=np.float64) for Pk in P]).reshape(-1, 4, 4)


def _nominal_contacts(scene: HandScene, T_obj_gcp: np.ndarray, preshape: str | None, method: str) -> list[Contact]:
    """The nominal grasp's contacts, as `evaluate_grasp(...).contacts` gives them (no contacts when the
    open hand starts in collision), without scoring them: robustness reads only where they are."""
    scene.set_gcp_pose(T_obj_gcp)
    closing = close_hand(scene, preshape, method=method)
    return [] if closing.initial_collision else closing.contacts


def evaluate_robustness(scene: HandScene, scorer: GraspScorer, T_obj_gcp, preshape: str | None = None, *,
                        n: int | None = None, seed: int | np.random.SeedSequence = 0,
                        nominal: GraspEvaluation | None = None, method: str = "engine") -> RobustnessResult:
    """Force-closure rate of a grasp under object pose error (Simox `GraspEvaluationPoseUncertainty`)
    under `scorer`'s (headline) protocol: `evaluate_robustness_all` for that protocol alone."""
    return evaluate_robustness_all(scene, scorer, T_obj_gcp, preshape, n=n, seed=seed, nominal=nominal,
                                   method=method, only_headline=True)[scorer.protocol.name]


def evaluate_robustness_all(scene: HandScene, scorer: GraspScorer | ScorerSet, T_obj_gcp,
                            preshape: str | None = None, *, n: int | None = None,
                            seed: int | np.random.SeedSequence = 0, nominal: GraspEvaluation | None = None,
                            method: str = "engine", only_headline: bool = False) -> dict[str, RobustnessResult]:
    """`{protocol name: RobustnessResult}` of a grasp under object pose error, for every protocol of
    `scorer`, from ONE set of displaced closings (Simox `GraspEvaluationPoseUncertainty`).

    The perturbation centre is the mean of the nominal contact points; each sample moves the object
    by `P = T(C + δp)·R(δ)·T(−C)` with the hand fixed, which in the object frame puts the GCP at
    `P⁻¹·T_obj_gcp`. Deltas come from `sample_pose_perturbations` with the (headline) protocol's
    bounds, which every protocol of a `ScorerSet` shares; the stream is
    `numpy.random.default_rng(seed)`, so a seed gives the same numbers in any process. The closings
    are computed once; each protocol then decides force closure on the same contacts. Without
    `nominal` the nominal grasp is closed but not scored (only its contacts matter here). With the
    engine, the copies' contacts go to the scorers as stacked arrays (`force_closure_stacked`).
    """
    head = scorer.protocol
    scorers = scorer.scorers if not only_headline else {head.name: scorer.scorers[head.name]}
    n = head.n_perturbations if n is None else int(n)
    T = np.asarray(T_obj_gcp, dtype=np.float64)
    contacts = nominal.contacts if nominal is not None else _nominal_contacts(scene, T, preshape, method)
    seed_value = seed if isinstance(seed, int) else None
    if not contacts:
        return {name: RobustnessResult(n, 0, 0, 0, 0.0, 0.0, s.protocol.to_dict(), seed_value)
                for name, s in scorers.items()}
    C = np.mean([c.point for c in contacts], axis=0)
    rng = np.random.default_rng(seed)
    deltas = sample_pose_perturbations(n, rng, head.perturbation_pos_bound, head.perturbation_ori_bound,
                                       head.normal_sampling)
    P = perturbation_matrices(deltas, C)
    fc = {name: np.zeros(n, dtype=bool) for name in scorers}
    collision = np.zeros(n, dtype=bool)
    poses = displaced_gcp_poses(P, T)
    engine = None
    if method != "naive":
        from graspbench.sim.engine import engine_or_none

        engine = engine_or_none(scene)
    if engine is not None:  # all displaced closings in one call of the engine, warm-started from the
        # nominal grasp's closing where that is certified (graspbench.sim.warm: identical answers; the
        # engine backs off by itself on scenes where the record does not pay)
        batch = engine.close(poses, scene.hand.preshape_vector(preshape), warm=np.asarray(T, dtype=np.float64))
        collision[:] = batch.initial_collision
        order = engine.links_by_name
        free = ~collision
        touching = batch.touching[free][:, order]  # (F, L) bool, links by name: the contacts' order
        pts = batch.contact_point[free][:, order][touching]  # (K, 3) m, object frame, copy after copy
        nrm = batch.contact_normal[free][:, order][touching]
        counts = touching.sum(axis=1)
        for name, s in scorers.items():
            fc[name][free] = s.force_closure_stacked(pts, nrm, counts)
    else:
        for i in range(n):
            scene.set_gcp_pose(poses[i])
            closing = close_hand(scene, preshape, method=method)
            if closing.initial_collision:
                collision[i] = True
                continue
            for name, s in scorers.items():
                fc[name][i] = s.force_closure(closing.contacts)
    quality = np.zeros(n)
    out = {}
    for name, s in scorers.items():
        r = summarize_robustness(fc[name], quality, collision)
        out[name] = RobustnessResult(r.num_poses_tested, r.num_valid_poses, r.num_col_poses,
                                     r.num_force_closure_poses, r.force_closure_rate_col, r.force_closure_rate,
                                     s.protocol.to_dict(), seed_value)
    return out
