"""Kinematic hand closing with Simox's `closeActors` semantics: the reference loop and the engine.

Simox (shared/reference/armar3-hand.md §5): every iteration, each actor not yet done steps each of its
joints by +step in order (J0 before J1); a step that leaves the joint range is not taken (the joint is
finished); a step that makes (a) the actor's links hit the object, (b) the actor hit another actor, or
(c) the actor's "static"-group links hit a static link is reverted (a step moves the joint and every
joint coupled to it, `graspbench.hands.couplings`; any link of the actor that then penetrates reverts
the whole step). An actor is done when none of its
joints moved. If a round took more than 2 iterations, the contacts are cleared and another round runs.
The contacts are the links whose last attempted step hit the object.

`method="naive"` is that loop, one `mj_kinematics` + `mj_collision` over the whole scene per joint
step: the reference. `method="engine"` (the default; `"fast"` is the same) runs the compiled
evaluation engine (`graspbench.sim.engine`, contract in DESIGN.md), which computes the very same
iterations and contacts with far fewer and cheaper collision queries; the tests compare the two on
every shipped hand. Where the engine cannot hold its contract for a scene, `close_hand` warns once
and runs the reference.

Where this differs from Simox: collision is MuJoCo's convex-geometry penetration (distance < 0), not
PQP triangle intersection (a finger link entirely inside the object counts here, and is missed there).
"""

from __future__ import annotations

import mujoco
import numpy as np

from graspbench.hands.couplings import apply_followers
from graspbench.sim.engine import engine_or_none
from graspbench.sim.result import ClosingResult, Contact
from graspbench.sim.scene import OBJECT, HandScene

__all__ = ["METHODS", "ClosingResult", "Contact", "close_hand"]

METHODS = ("engine", "fast", "naive")


def close_hand(
    scene: HandScene,
    preshape: str | None = None,
    *,
    q0=None,
    method: str = "engine",
    max_rounds: int = 50,
    contact_distance: float = 0.01,
    check_initial: bool = True,
) -> ClosingResult:
    """Close the hand of `scene` from the open hand, a preshape, or `q0` at its current pose.

    Returns the final joints and the contacts. If the hand (any link, palms included) already
    penetrates the object before closing, nothing is closed: `initial_collision` is True and
    `colliding_links` says which links. The scene is left at the final joints.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    q = scene.hand.preshape_vector(preshape) if q0 is None else np.array(q0, dtype=np.float64)
    if method != "naive":
        engine = engine_or_none(scene)
        if engine is not None:
            a = scene.root_qadr
            batch = engine.close(roots=scene.data.qpos[a:a + 7].copy()[None], q0=q, check_initial=check_initial,
                                 max_rounds=max_rounds, contact_distance=contact_distance)
            return engine.result(batch, 0)
    return _close_naive(scene, q, max_rounds=max_rounds, contact_distance=contact_distance,
                        check_initial=check_initial)


def _close_naive(scene: HandScene, q: np.ndarray, *, max_rounds: int, contact_distance: float,
                 check_initial: bool) -> ClosingResult:
    """The reference: Simox's loop with one full collision check per joint step."""
    hand = scene.hand
    scene.set_joints(q)
    checks = 0
    if check_initial:
        colliding = scene.hand_object_collisions(include_static=True)
        checks += 1
        if colliding:
            return ClosingResult(q=q.copy(), contacts=[], initial_collision=True, colliding_links=colliding,
                                 collision_checks=checks)

    closer = _Closer(scene, q)
    rounds = 0
    total_iterations = 0
    while True:
        rounds += 1
        iterations, hit_links = closer.round()
        total_iterations += iterations
        if iterations <= 2 or rounds >= max_rounds:
            break
    checks += closer.checks
    q = closer.q.copy()
    scene.set_joints(q)
    found = scene.contacts_of_links(hit_links, contact_distance)
    actor_of = {link: a.name for a in hand.actors for link in a.links}
    contacts = [Contact(link, p, n, max(float(dist), 0.0), actor_of.get(link))
                for link, (p, n, dist) in sorted(found.items())]
    return ClosingResult(q=q, contacts=contacts, iterations=total_iterations, rounds=rounds,
                         collision_checks=checks + 1, stop_reason=closer.stop_reason())


_NO_LINKS: frozenset[str] = frozenset()


class _Closer:
    """State of one reference closing: joints and the per-step checks."""

    def __init__(self, scene: HandScene, q: np.ndarray):
        self.scene = scene
        hand = scene.hand
        self.q = q.copy()
        self.lo = np.array([j.range[0] for j in hand.joints])
        self.hi = np.array([j.range[1] for j in hand.joints])
        self.step = np.array([j.step * j.direction for j in hand.joints])
        self.actor_joints = []
        k = 0
        for a in hand.actors:
            self.actor_joints.append(list(range(k, k + len(a.joints))))
            k += len(a.joints)
        self.checks = 0
        self.owner = scene.owner
        self._m, self._d = scene.model, scene.data
        self._adr = [int(a) for a in scene.qadr]
        self._step_l = [float(x) for x in self.step]
        self._lo_l = [float(x) - 1e-12 for x in self.lo]
        self._hi_l = [float(x) + 1e-12 for x in self.hi]
        self._fol_i, self._fol_f = scene.fol_i, scene.fol_f
        self._fol_ptr = [int(x) for x in scene.fol_ptr]
        scene.set_joints(self.q)

    def _can_step(self) -> np.ndarray:
        v = self.q + self.step
        return (v >= self.lo - 1e-12) & (v <= self.hi + 1e-12)

    def _check(self, actor: int) -> tuple[bool, set[str]]:
        """Does the current state violate actor `actor`'s checks? And which of its links hit the object.

        MJCF excludes leave exactly the checked hand pairs, so any penetrating pair involving the actor
        is a violation; no contact at all needs no look at the contact array. The joints are written
        straight into MuJoCo's qpos."""
        m, d = self._m, self._d
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        self.checks += 1
        n = d.ncon
        if n == 0:
            return False, _NO_LINKS
        geom = d.contact.geom[:n]
        g1, g2, dist = geom[:, 0], geom[:, 1], d.contact.dist[:n]
        o1, o2 = self.owner[g1], self.owner[g2]
        bad = (dist < 0) & ((o1 == actor) | (o2 == actor))
        if not bad.any():
            return False, _NO_LINKS
        obj = bad & ((o1 == OBJECT) | (o2 == OBJECT))
        links = {self.scene.link_of_geom[int(a if self.owner[a] == actor else b)] for a, b in zip(g1[obj], g2[obj])}
        return True, links

    def _step_actor(self, a: int, hit_links: set[str]) -> bool:
        """One Simox step of actor `a`: each joint in order, reverted if it hits. Returns whether some
        joint moved; object hits go into `hit_links`."""
        moved = False
        qpos, adr = self._d.qpos, self._adr
        for j in self.actor_joints[a]:
            old = float(self.q[j])
            v = old + self._step_l[j]
            if v < self._lo_l[j] or v > self._hi_l[j]:
                continue  # finished: at its limit
            qpos[adr[j]] = v
            f0, f1 = self._fol_ptr[j], self._fol_ptr[j + 1]
            if f1 > f0:  # coupled joints follow the step
                apply_followers(qpos, self._fol_i, self._fol_f, f0, f1)
            hit, links = self._check(a)
            if hit:
                qpos[adr[j]] = old
                if f1 > f0:
                    apply_followers(qpos, self._fol_i, self._fol_f, f0, f1)
                hit_links |= links
            else:
                self.q[j] = v
                moved = True
        return moved

    def round(self) -> tuple[int, set[str]]:
        """Simox's loop: every joint of every active actor steps and is checked, every iteration."""
        done = np.zeros(len(self.actor_joints), dtype=bool)
        iterations = 0
        hit_links: set[str] = set()
        while not done.all():
            iterations += 1
            for a in range(len(self.actor_joints)):
                if not done[a] and not self._step_actor(a, hit_links):
                    done[a] = True
        self.scene.set_joints(self.q)
        return iterations, hit_links

    def stop_reason(self) -> dict[str, str]:
        names = self.scene.hand.joint_names
        can = self._can_step()
        return {n: ("contact" if can[i] else "limit") for i, n in enumerate(names)}
