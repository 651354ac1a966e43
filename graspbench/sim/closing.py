"""Kinematic hand closing with Simox's `closeActors` semantics, accelerated by conservative advancement.

Simox (shared/reference/armar3-hand.md §5): every iteration, each actor not yet done steps each of its
joints by +step in order (J0 before J1); a step that leaves the joint range is not taken (the joint is
finished); a step that makes (a) the actor's links hit the object, (b) the actor hit another actor, or
(c) the actor's "static"-group links hit a static link is reverted. An actor is done when none of its
joints moved. If a round took more than 2 iterations, the contacts are cleared and another round runs.
The contacts are the links whose last attempted step hit the object.

`method="naive"` is that loop, one collision check per joint step over the whole scene (the reference).
`method="fast"` (the default) computes exactly the same iterations (same joints, same contacts; the
benchmark checks it) with less work: actors that can never touch each other (ARMAR-III:
thumb+index+middle, ring, pinky) close independently with only their checked pairs switched on, so
"no contact at all" answers most checks; and while no step of a round has failed, conservative
advancement (exact `mj_geomDistance` pair distances over a per-geom speed bound) skips the
iterations in which every step certainly succeeds. Measured (benchmarks/bench_closing.py) it is
1.2-2x faster: near contact every Simox iteration must still be checked joint by joint.

Where this differs from Simox: collision is MuJoCo's convex-geometry penetration (distance < 0), not
PQP triangle intersection (a finger link entirely inside the object counts here, and is missed there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from graspbench.sim.scene import OBJECT, HandScene


@dataclass(frozen=True)
class Contact:
    """A finger (or palm) contact: `point (3,) float64, m, object frame` on the object surface,
    `normal (3,) float64` unit, pointing into the object (the push direction), `distance` m ≥ 0."""

    link: str
    point: np.ndarray
    normal: np.ndarray
    distance: float
    actor: str | None = None


@dataclass
class ClosingResult:
    """What `close_hand` returns. `q (n_joints,)` in `hand.joints` order."""

    q: np.ndarray
    contacts: list[Contact]
    initial_collision: bool = False
    colliding_links: list[str] = field(default_factory=list)
    iterations: int = 0
    rounds: int = 0
    collision_checks: int = 0
    stop_reason: dict[str, str] = field(default_factory=dict)

    @property
    def touching_links(self) -> frozenset[str]:
        return frozenset(c.link for c in self.contacts)

    @property
    def touching_actors(self) -> frozenset[str]:
        return frozenset(c.actor for c in self.contacts if c.actor is not None)


def close_hand(
    scene: HandScene,
    preshape: str | None = None,
    *,
    q0=None,
    method: str = "fast",
    max_rounds: int = 50,
    contact_distance: float = 0.01,
    check_initial: bool = True,
) -> ClosingResult:
    """Close the hand of `scene` from the open hand, a preshape, or `q0` at its current pose.

    Returns the final joints and the contacts. If the hand (any link, palms included) already
    penetrates the object before closing, nothing is closed: `initial_collision` is True and
    `colliding_links` says which links.
    """
    if method not in ("fast", "naive"):
        raise ValueError(f"method must be 'fast' or 'naive', got {method!r}")
    hand = scene.hand
    q = scene.hand.preshape_vector(preshape) if q0 is None else np.array(q0, dtype=np.float64)
    scene.set_joints(q)
    checks = 0
    if check_initial:
        colliding = scene.hand_object_collisions(include_static=True)
        checks += 1
        if colliding:
            return ClosingResult(q=q.copy(), contacts=[], initial_collision=True, colliding_links=colliding,
                                 collision_checks=checks)

    closer = _Closer(scene, q, fast=(method == "fast"))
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
    """State of one closing: joints and the per-step checks, for both methods."""

    def __init__(self, scene: HandScene, q: np.ndarray, fast: bool):
        self.scene = scene
        self.fast = fast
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
        self.joint_actor = np.array([i for i, js in enumerate(self.actor_joints) for _ in js])
        self.actor_mask = [self.joint_actor == i for i in range(len(self.actor_joints))]
        self.checks = 0
        self.R = scene._speed_radius  # (n_joints, ngeom) m per unit of each joint
        self.owner = scene.owner
        self._fromto = np.zeros(6)
        self._rel_cache = scene._closing_cache  # per scene: (pairs, movable) -> pairs that move, speeds
        self._m, self._d = scene.model, scene.data
        self._adr = [int(a) for a in scene.qadr]
        self._step_l = [float(x) for x in self.step]
        self._lo_l = [float(x) - 1e-12 for x in self.lo]
        self._hi_l = [float(x) + 1e-12 for x in self.hi]
        self._lo_raw = [float(x) for x in self.lo]
        self._hi_raw = [float(x) for x in self.hi]
        scene.set_joints(self.q)

    # -------------------------------------------------------------- helpers
    def _can_step(self) -> np.ndarray:
        v = self.q + self.step
        return (v >= self.lo - 1e-12) & (v <= self.hi + 1e-12)

    def _steps_left(self) -> np.ndarray:
        room = np.where(self.step > 0, self.hi - self.q, self.q - self.lo)
        return np.floor(room / np.abs(self.step) + 1e-9).astype(np.int64)

    def _check(self, actor: int) -> tuple[bool, set[str]]:
        """Does the current state violate actor `actor`'s checks? And which of its links hit the object.

        MJCF excludes (and `enable_only` in the fast path) leave exactly the checked hand pairs, so
        any penetrating pair involving the actor is a violation; no contact at all — most checks —
        needs no look at the contact array. The joints are written straight into MuJoCo's qpos."""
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

    def _step_actor(self, a: int, hit_links: set[str]) -> tuple[bool, bool]:
        """One Simox step of actor `a`: each joint in order, reverted if it hits. Returns
        (some joint moved, some step failed); object hits go into `hit_links`."""
        moved = failed = False
        qpos, adr = self._d.qpos, self._adr
        for j in self.actor_joints[a]:
            old = float(self.q[j])
            v = old + self._step_l[j]
            if v < self._lo_l[j] or v > self._hi_l[j]:
                continue  # finished: at its limit
            qpos[adr[j]] = v
            hit, links = self._check(a)
            if hit:
                qpos[adr[j]] = old
                failed = True
                hit_links |= links
            else:
                self.q[j] = v
                moved = True
        return moved, failed

    def _safe_iterations(self, movable: np.ndarray, pairs: tuple[np.ndarray, np.ndarray], cap: int) -> int:
        """How many whole iterations all `movable` joints can step with certainly no new contact.

        Conservative advancement: pair distance / (sum of both geoms' speed bounds per iteration).
        A bounding-sphere lower bound prunes pairs that cannot limit the answer below `cap`; the rest
        get an exact distance from `mj_geomDistance`."""
        scene = self.scene
        key = (id(pairs), movable.tobytes())
        cached = self._rel_cache.get(key)
        if cached is None:
            speed = (np.abs(self.step) * movable) @ self.R  # (ngeom,) m per iteration
            A, B = pairs
            rel = speed[A] + speed[B]
            live = rel > 0
            cached = self._rel_cache[key] = (A[live], B[live], rel[live])
        A, B, rel = cached
        if len(A) == 0:
            return cap
        m, d = scene.model, scene.data
        mujoco.mj_kinematics(m, d)
        centre = np.linalg.norm(d.geom_xpos[A] - d.geom_xpos[B], axis=1)
        ratio = (centre - m.geom_rbound[A] - m.geom_rbound[B]) / rel
        k = cap
        for i in np.argsort(ratio):
            if ratio[i] >= k:
                break  # sorted: no later pair can limit k further
            dist = mujoco.mj_geomDistance(m, d, int(A[i]), int(B[i]), float((k + 1) * rel[i]), self._fromto)
            self.checks += 1
            k = min(k, int(np.floor((dist - 1e-7) / rel[i])))
            if k <= 0:
                return 0
        return max(k, 0)

    # -------------------------------------------------------------- rounds
    def round(self) -> tuple[int, set[str]]:
        return self._round_fast() if self.fast else self._round_naive()

    def _round_naive(self) -> tuple[int, set[str]]:
        """Simox's loop: every joint of every active actor steps and is checked, every iteration."""
        done = np.zeros(len(self.actor_joints), dtype=bool)
        iterations = 0
        hit_links: set[str] = set()
        while not done.all():
            iterations += 1
            for a in range(len(self.actor_joints)):
                if not done[a] and not self._step_actor(a, hit_links)[0]:
                    done[a] = True
        self.scene.set_joints(self.q)
        return iterations, hit_links

    def _round_fast(self) -> tuple[int, set[str]]:
        """The same round, computed group by group (actors that can touch each other).

        Exactly Simox's iterations, with savings that change no result: (1) only the group's
        checked pairs collide (other groups cannot touch it; palm-object pairs do not matter while
        closing), so "no contact at all" answers most checks; (2) while no step of the round has
        failed, conservative advancement skips the iterations in which every step certainly succeeds;
        (3) a single step's check is answered without `mj_collision` where every checked pair of
        the actor is either certainly apart (an exact distance, less a bound on the motion since) or
        in the very pose of an earlier check (whose answer is then reused).
        The round's length is the longest group's, as all actors step in parallel in Simox."""
        iterations, hit_links = 0, set()
        fs = self._fast_state()
        m = self._m
        try:
            for gi in range(len(fs.groups)):
                m.geom_contype[:], m.geom_conaffinity[:] = fs.filters[gi]
                iterations = max(iterations, self._round_group(gi, fs, hit_links))
        finally:
            self.scene.restore_collisions()
        self.scene.set_joints(self.q)
        return iterations, hit_links

    def _fast_state(self) -> "_FastState":
        fs = self._rel_cache.get("fast_state")
        if fs is None:
            fs = self._rel_cache["fast_state"] = _FastState(self.scene, self)
        if self._slot_key is None:
            n = fs.n_slots
            self._slot_key = [None] * n   # joint values of the last answered pose
            self._slot_pen = [False] * n  # ... then: did the pair(s) penetrate,
            self._slot_obj = [False] * n  # ... and the object in particular
            self._slot_ref = [None] * n   # joint values of the last exact distance
            self._slot_dist = [0.0] * n   # ... and that distance (m)
            self._slot_tight = [0] * n    # > 0: lately within a step of contact (checks to wait)
            self._pair_ref = [[None] * len(p) for p in fs.slot_geoms]  # per pair of each slot: joints,
            self._pair_dist = [[0.0] * len(p) for p in fs.slot_geoms]  # ... and its exact distance then
            self.ql = [float(x) for x in self.q]
        return fs

    _slot_key = None

    def _safe_iterations_fast(self, fs: "_FastState", gi: int, cand: list[int], cap: int) -> int:
        """`_safe_iterations` with the per-(group, movable) arrays cached: the same arithmetic."""
        key = (gi, tuple(cand))
        cached = self._rel_cache.get(key)
        if cached is None:
            movable = np.zeros(len(self.q), dtype=bool)
            movable[cand] = True
            speed = (np.abs(self.step) * movable) @ self.R  # (ngeom,) m per iteration
            A, B = fs.group_pairs[gi]
            rel = speed[A] + speed[B]
            live = rel > 0
            A, B, rel = A[live], B[live], rel[live]
            m = self._m
            cached = self._rel_cache[key] = (A, B, rel, m.geom_rbound[A], m.geom_rbound[B],
                                             A.tolist(), B.tolist(), rel.tolist())
        A, B, rel, rA, rB, A_l, B_l, rel_l = cached
        if not A_l:
            return cap
        m, d = self._m, self._d
        mujoco.mj_kinematics(m, d)
        xpos = d.geom_xpos
        centre = np.linalg.norm(xpos[A] - xpos[B], axis=1)
        ratio = (centre - rA - rB) / rel
        k = cap
        order = np.argsort(ratio).tolist()
        ratio_l = ratio.tolist()
        fromto, geom_distance, floor = self._fromto, mujoco.mj_geomDistance, math.floor
        for i in order:
            if ratio_l[i] >= k:
                break  # sorted: no later pair can limit k further
            r = rel_l[i]
            dist = geom_distance(m, d, A_l[i], B_l[i], (k + 1) * r, fromto)
            self.checks += 1
            k = min(k, floor((dist - 1e-7) / r))
            if k <= 0:
                return 0
        return max(k, 0)

    def _slot_distance(self, fs: "_FastState", s: int, key: tuple) -> float:
        """A lower bound on slot `s`'s distance at the current joints `key` (kinematics done): per
        pair, its own bound from its last exact distance where that is comfortably clear, else a new
        exact distance (`mj_geomDistance`, capped at `_DIST_CAP`)."""
        m, d = self._m, self._d
        geom_distance, fromto = mujoco.mj_geomDistance, self._fromto
        refs, dists = self._pair_ref[s], self._pair_dist[s]
        charges = fs._charges[s]
        keep = _KEEP * fs.slot_step[s]
        best = _DIST_CAP
        for i, (g, h) in enumerate(fs.slot_geoms[s]):
            r = refs[i]
            if r is not None:
                b = dists[i]
                for x, y, c in zip(key, r, charges):
                    b -= abs(x - y) * c
                if b > keep:
                    if b < best:
                        best = b
                    continue
            dist = geom_distance(m, d, g, h, _DIST_CAP, fromto)
            self.checks += 1
            refs[i] = key
            dists[i] = dist
            if dist < best:
                best = dist
        return best

    def _check_fast(self, fs: "_FastState", a: int) -> tuple[bool, set[str] | frozenset[str]]:
        """`_check(a)` at the current (tentative) joints, answered from the actor's slots where each is
        certain: the same joints as an answered check (its answer again: poses are functions of the
        joints), or an exact distance less a bound on the motion since (`Σ|Δq|·speed`) above `_CLEAR`.
        Otherwise exact distances of the uncertain slots (unless one was lately within a step of
        contact), and `mj_collision`, exactly as in `_check`, if one of them is within `_CLEAR`."""
        ql = self.ql
        skey, spen, sobj, sref, sdist, stight = (self._slot_key, self._slot_pen, self._slot_obj, self._slot_ref,
                                                 self._slot_dist, self._slot_tight)
        info = fs.actor_slots[a]
        keys = [None] * len(info)
        unknown = None
        tight = False
        hit = False
        links = None
        for i, (s, J, charges, env) in enumerate(info):
            if hit and not env:
                break  # hand-hand slots come last and add no links: the answer is known
            key = tuple([ql[j] for j in J])
            keys[i] = key
            if key == skey[s]:
                if spen[s]:
                    hit = True
                    if sobj[s]:
                        if links is None:
                            links = set()
                        links.add(fs.slot_link[s])
                continue
            ref = sref[s]
            if ref is not None:
                b = sdist[s]
                for j, r, c in zip(J, ref, charges):
                    b -= abs(ql[j] - r) * c
                if b > _CLEAR:
                    continue
            if stight[s]:
                tight = True
            if unknown is None:
                unknown = [(i, s)]
            else:
                unknown.append((i, s))
        if unknown is None:
            return hit, (links or _NO_LINKS)
        m, d = self._m, self._d
        mujoco.mj_kinematics(m, d)
        if tight:  # a slot lately within a step of contact: straight to the collision check
            for i, s in unknown:
                if stight[s]:
                    stight[s] -= 1
        else:
            geom_distance, fromto = mujoco.mj_geomDistance, self._fromto
            for i, s in unknown:
                best = self._slot_distance(fs, s, keys[i])
                if best > _CLEAR:
                    sref[s] = keys[i]
                    sdist[s] = best
                    if best < fs.slot_step[s]:
                        stight[s] = _TIGHT
                else:
                    sref[s] = None
                    stight[s] = _TIGHT
                    tight = True
                    break
            if not tight:
                return hit, (links or _NO_LINKS)
        # some pair may penetrate: MuJoCo's collision decides, exactly as in `_check`
        mujoco.mj_collision(m, d)
        self.checks += 1
        hit = False
        links = None
        if d.ncon:
            pen = set()
            owner, link_of_geom = fs.owner, fs.link_of_geom
            con = d.contact
            for (g1, g2), dd in zip(con.geom.tolist(), con.dist.tolist()):
                if dd < 0:
                    o1, o2 = owner[g1], owner[g2]
                    if o1 == a or o2 == a:
                        hit = True
                        pen.add((g1, g2) if g1 < g2 else (g2, g1))
                        if o1 == OBJECT or o2 == OBJECT:
                            if links is None:
                                links = set()
                            links.add(link_of_geom[g1 if o1 == a else g2])
            if hit and not pen <= fs.actor_pairs[a]:
                # a penetrating pair outside the actor's slots: the slots could not speak for it
                raise AssertionError(f"closing: unexpected colliding pairs {pen - fs.actor_pairs[a]}")
        slot_pairs = fs.slot_pairs
        for (s, _, _, _), key in zip(info, keys):
            if key is None:
                continue
            p = o = False
            if hit:
                for pair, is_obj in slot_pairs[s]:
                    if pair in pen:
                        p = True
                        if is_obj:
                            o = True
            skey[s], spen[s], sobj[s] = key, p, o
        return hit, (links or _NO_LINKS)

    def _free_iterations(self, fs: "_FastState", a: int) -> int:
        """How many coming iterations actor `a`'s steps certainly succeed in: every slot's distance
        bound (refreshed where needed) less, per iteration, one step of every joint that moves it."""
        ql = self.ql
        sref, sdist, stight, skey = self._slot_ref, self._slot_dist, self._slot_tight, self._slot_key
        k = _MAX_FREE
        refreshed = False
        for s, J, charges, env in fs.actor_slots[a]:
            ref = sref[s]
            b = -1.0
            if ref is not None:
                b = sdist[s]
                for j, r, c in zip(J, ref, charges):
                    b -= abs(ql[j] - r) * c
            per = fs.slot_step[s]
            if b - _CLEAR < per:
                if stight[s]:
                    return 0
                m, d = self._m, self._d
                if not refreshed:
                    mujoco.mj_kinematics(m, d)
                    refreshed = True
                key = tuple([ql[j] for j in J])
                best = self._slot_distance(fs, s, key)
                if best > _CLEAR:
                    sref[s] = key
                    sdist[s] = b = best
                if b - _CLEAR < per:
                    if best <= _CLEAR or best < per:
                        stight[s] = _TIGHT
                    return 0
            n = int((b - 2 * _CLEAR) / per)
            if n < k:
                k = n
                if k <= 0:
                    return 0
        return k

    def _round_group(self, gi: int, fs: "_FastState", hit_links: set[str]) -> int:
        group = fs.groups[gi]
        actor_joints = self.actor_joints
        ql, st, lo, hi, adr = self.ql, self._step_l, self._lo_l, self._hi_l, self._adr
        qlo, qhi = self._lo_raw, self._hi_raw
        qpos = self._d.qpos
        active = list(group)
        iterations = 0
        clean = True  # no step of this round has failed yet: skipping ahead is exact
        skipping = True  # until advancement first finds nothing to skip: then contact is near
        floor = math.floor
        free = {a: 0 for a in group}  # iterations in which the actor's steps certainly succeed
        wait = {a: 0 for a in group}  # iterations before asking that again
        while active:
            if clean and skipping:
                cand = [j for a in active for j in actor_joints[a] if lo[j] <= ql[j] + st[j] <= hi[j]]
                if cand:
                    cap = min(floor(((qhi[j] - ql[j]) if st[j] > 0 else (ql[j] - qlo[j])) / abs(st[j]) + 1e-9)
                              for j in cand)
                    k = self._safe_iterations_fast(fs, gi, cand, cap)
                    if k >= 1:
                        for j in cand:
                            v = ql[j] + k * st[j]
                            ql[j] = v
                            qpos[adr[j]] = v
                        iterations += k
                        continue
                    skipping = False
            iterations += 1
            still = []
            for a in active:
                moved = False
                if free[a]:  # its steps certainly succeed this iteration: no check
                    free[a] -= 1
                    for j in actor_joints[a]:
                        v = ql[j] + st[j]
                        if v < lo[j] or v > hi[j]:
                            continue
                        qpos[adr[j]] = v
                        ql[j] = v
                        moved = True
                    if moved:
                        still.append(a)
                    continue
                failed = False
                for j in actor_joints[a]:
                    old = ql[j]
                    v = old + st[j]
                    if v < lo[j] or v > hi[j]:
                        continue  # finished: at its limit
                    qpos[adr[j]] = v
                    ql[j] = v
                    hit, links = self._check_fast(fs, a)
                    if hit:
                        qpos[adr[j]] = old
                        ql[j] = old
                        clean = False
                        failed = True
                        hit_links |= links
                    else:
                        moved = True
                if moved:
                    still.append(a)
                    if not failed:
                        if wait[a]:
                            wait[a] -= 1
                        else:
                            free[a] = self._free_iterations(fs, a)
                            if not free[a]:
                                wait[a] = _WAIT
            active = still
        self.q[:] = ql
        return iterations

    def stop_reason(self) -> dict[str, str]:
        names = self.scene.hand.joint_names
        can = self._can_step()
        return {n: ("contact" if can[i] else "limit") for i, n in enumerate(names)}


# A pair certainly does not penetrate if its exact distance, less the motion bound since, exceeds this
# (m): far above GJK's tolerance, far below a step's motion (~1 mm).
_CLEAR = 1e-5
_DIST_CAP = 0.05  # distances are asked for up to this (m): farther is "at least this far"
_WAIT = 3  # iterations to wait after `_free_iterations` found none
_MAX_FREE = 1 << 30
_KEEP = 4  # a pair's own bound is used (not a new distance) while above this many iterations' motion
_TIGHT = 3  # a slot found within one step of contact goes straight to `mj_collision` this many times


class _FastState:
    """Per scene (cached): collision filters of each group and the "slots" of `_check_fast`.

    A slot is what part of one actor's check looks at: one link of the actor against the object and
    the static links ("env"), or all pairs of links of two actors of a group. Each has its geom
    pairs, the joints that move them, and per joint a bound (m per rad or m) on how fast the slot's
    distance shrinks."""

    def __init__(self, scene: HandScene, closer: _Closer):
        m = scene.model
        self.groups = [list(g) for g in scene.actor_groups]
        self.group_pairs = scene.group_pairs
        self.owner = [int(o) for o in scene.owner]
        self.link_of_geom = dict(scene.link_of_geom)
        self.filters = []
        try:
            for g in self.groups:
                scene.enable_only(g)
                self.filters.append((m.geom_contype.copy(), m.geom_conaffinity.copy()))
        finally:
            scene.restore_collisions()
        R = closer.R
        step = np.abs(closer.step)
        owner = self.owner
        self.slot_geoms, self.slot_pairs, self.slot_link, self.slot_step = [], [], [], []
        self._joints: list[list[int]] = []
        self._charges: list[list[float]] = []
        env_slots: dict[int, list] = {a: [] for a in range(len(closer.actor_joints))}
        hand_slots: dict[int, list] = {a: [] for a in range(len(closer.actor_joints))}
        for A, B in self.group_pairs:
            env: dict[int, list[tuple[int, int]]] = {}
            hand: dict[tuple[int, int], list[tuple[int, int]]] = {}
            for g, h in zip(A.tolist(), B.tolist()):
                if owner[g] < 0:
                    g, h = h, g
                if owner[h] < 0:  # object or static: the link's environment slot
                    env.setdefault(g, []).append((g, h))
                else:
                    hand.setdefault(tuple(sorted((owner[g], owner[h]))), []).append((g, h))
            for g, pairs in env.items():
                s = self._add_slot(pairs, R, step, scene.link_of_geom[g])
                env_slots[owner[g]].append((s, True))
            for (a, b), pairs in hand.items():
                s = self._add_slot(pairs, R, step, None)
                hand_slots[a].append((s, False))
                hand_slots[b].append((s, False))
        self.n_slots = len(self.slot_geoms)
        self.actor_slots = {a: [(s, self._joints[s], self._charges[s], env) for s, env in env_slots[a] + hand_slots[a]]
                            for a in env_slots}
        self.actor_pairs = {a: {p for s, *_ in ss for p, _ in self.slot_pairs[s]} for a, ss in self.actor_slots.items()}

    def _add_slot(self, pairs, R, step, link) -> int:
        s = len(self.slot_geoms)
        hand_geoms = {x for p in pairs for x in p if self.owner[x] >= 0}
        joints = [j for j in range(R.shape[0]) if any(R[j, x] > 0 for x in hand_geoms)]
        # per unit of joint j, a pair's distance shrinks by at most R[j,g] + R[j,h] (hand geoms move)
        charges = [float(max(sum(R[j, x] for x in p if self.owner[x] >= 0) for p in pairs) * (1 + 1e-9))
                   for j in joints]
        self.slot_geoms.append(pairs)
        self.slot_pairs.append([((min(g, h), max(g, h)), self.owner[h] == OBJECT) for g, h in pairs])
        self.slot_link.append(link)
        self.slot_step.append(float(sum(c * step[j] for j, c in zip(joints, charges))))
        self._joints.append(joints)
        self._charges.append(charges)
        return s
