"""The evaluation engine: one hand closed from one start configuration against many poses at once.

Contract (DESIGN.md, "The evaluation engine"): `ClosingEngine.close(T_obj_gcp (N, 4, 4), q0)` →
`BatchClosing` with the final joints `(N, n_joints)`, the links whose last step hit and their
contacts (point on the object, inward normal, distance; object frame = world), and an
initial-collision flag (and the colliding links) per pose. Its semantics are Simox's `closeActors`
exactly as the reference loop `graspbench.sim.closing` (`method="naive"`) computes it; the tests
compare the two on every shipped hand. A GPU implementation (MuJoCo Warp, JAX) would implement the
same contract and be checked against the same reference.

The CPU implementation is the numba kernel `graspbench.sim.kernel.close_batch` (see its docstring
for how a check is answered). It supports hinge and slide finger joints, joint couplings
(`graspbench.hands.couplings`: a step moves the joint's followers too) and every MuJoCo collider
(box–box with the very post-filter `mj_collideGeoms` applies to its contacts), each called only where
`mj_collision`'s own filters would call it (bounding spheres, the midphase's box tests down the bodies'
BVH trees: `midphase_path`); a scene outside that
gets an `EngineUnsupported` naming the reason, and `close_hand` then falls back to the reference
loop with one warning per scene.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import mujoco
import numpy as np

from graspbench.sim.result import ClosingResult, Contact
from graspbench.sim.scene import OBJECT, STATIC, HandScene

_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
MAX_HULL_POINTS = 64  # a mesh geom with more convex-hull vertices is bounded by its box's 8 corners


class EngineUnsupported(RuntimeError):
    """The engine cannot hold its contract for this scene (the message says why)."""


class EngineFallbackWarning(UserWarning):
    """`close_hand` uses the reference loop because the engine does not support the scene."""


class BatchClosing(NamedTuple):
    """N closings of one hand. Links are `ClosingEngine.links` (actor links, actor order);
    `colliding` uses `ClosingEngine.hand_links` (every collidable hand link).

    q: (N, n_joints) float64, rad or m, `hand.joints` order, final joints.
    initial_collision: (N,) bool — the open hand already penetrated the object (nothing closed).
    colliding: (N, n_hand_links) bool — which hand links penetrated it then.
    hit: (N, n_links) bool — links whose last step hit the object (the contacts' links).
    touching: (N, n_links) bool — hit links with a contact within `contact_distance`.
    contact_point: (N, n_links, 3) float64, m, object frame — closest object point of each link.
    contact_normal: (N, n_links, 3) float64, unit, pointing into the object.
    contact_distance: (N, n_links) float64, m, signed (clipped at 0 in `Contact`).
    iterations, rounds, queries: (N,) int64 — Simox iterations, rounds, exact pair queries.
    """

    q: np.ndarray
    initial_collision: np.ndarray
    colliding: np.ndarray
    hit: np.ndarray
    touching: np.ndarray
    contact_point: np.ndarray
    contact_normal: np.ndarray
    contact_distance: np.ndarray
    iterations: np.ndarray
    rounds: np.ndarray
    queries: np.ndarray


def mujoco_tests_pair(m: mujoco.MjModel, g: int, h: int) -> bool:
    """Whether `mj_collision` would hand geoms `g`, `h` to a narrow-phase collider (MuJoCo's filters:
    same or welded bodies, two dof-less welds, parent–child welds unless `filterparent` is off,
    `<exclude>`, the contype/conaffinity bitmask, and the existence of a collider)."""
    b1, b2 = int(m.geom_bodyid[g]), int(m.geom_bodyid[h])
    if b1 == b2:
        return False
    w1, w2 = int(m.body_weldid[b1]), int(m.body_weldid[b2])
    if w1 == w2 or (m.body_dofnum[w1] == 0 and m.body_dofnum[w2] == 0):
        return False
    if not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT:
        p1, p2 = int(m.body_weldid[m.body_parentid[w1]]), int(m.body_weldid[m.body_parentid[w2]])
        if w1 != 0 and w2 != 0 and (w1 == p2 or w2 == p1):
            return False
    sig = (min(b1, b2) << 16) + max(b1, b2)
    if sig in set(int(s) for s in m.exclude_signature):
        return False
    if not ((m.geom_contype[g] & m.geom_conaffinity[h]) or (m.geom_contype[h] & m.geom_conaffinity[g])):
        return False
    f1, f2 = collider_order(m, g, h)
    from graspbench.sim.mjffi import collision_function

    return collision_function(int(m.geom_type[f1]), int(m.geom_type[f2])) != 0


def midphase_path(m: mujoco.MjModel, g: int, h: int) -> tuple[int, int, int, int, int, list[tuple[int, int]]]:
    """How `mj_collision` reaches geom pair `g`, `h` (MuJoCo's `engine_collision_driver.c`): its bodies
    `b1 < b2` (the pair's signature order), their geoms `n1`, `n2`, and `mode` 0 (two single-geom
    bodies or no midphase: only the bounding-sphere filter of `mj_collideGeoms`), 1 (through the
    midphase `mj_collideTree`: `nodes` are the absolute BVH node pairs its descent tests with
    `mj_collideOBB` before the two leaves; the descent is fixed by the trees and their boxes' areas),
    or 2 (no leaf of the trees holds the pair: never tested)."""
    n1, n2 = (g, h) if m.geom_bodyid[g] < m.geom_bodyid[h] else (h, g)
    b1, b2 = int(m.geom_bodyid[n1]), int(m.geom_bodyid[n2])
    adr1, adr2 = int(m.body_bvhadr[b1]), int(m.body_bvhadr[b2])
    if ((m.body_geomnum[b1] == 1 and m.body_geomnum[b2] == 1) or adr1 < 0 or adr2 < 0
            or m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_MIDPHASE):
        return 0, b1, b2, int(n1), int(n2), []
    child, nodeid, box = m.bvh_child, m.bvh_nodeid, m.bvh_aabb

    def leaf(adr, k):
        return child[adr + k, 0] < 0 and child[adr + k, 1] < 0

    def holds(adr, k, geom) -> bool:
        if leaf(adr, k):
            return int(nodeid[adr + k]) == geom
        return any(c >= 0 and holds(adr, int(c), geom) for c in child[adr + k])

    def surface(adr, k) -> float:
        b = [float(v) for v in box[adr + k]]
        x, y, z = b[3] - b[0], b[4] - b[1], b[5] - b[2]  # as mj_collideTree computes it
        return x * y + y * z + z * x

    def descend(adr, k, geom):
        for c in child[adr + k]:
            if c >= 0 and holds(adr, int(c), geom):
                return int(c)
        return None

    if not (holds(adr1, 0, int(n1)) and holds(adr2, 0, int(n2))):
        return 2, b1, b2, int(n1), int(n2), []
    k1 = k2 = 0
    nodes = []
    while not (leaf(adr1, k1) and leaf(adr2, k2)):
        nodes.append((adr1 + k1, adr2 + k2))
        if not leaf(adr1, k1) and (leaf(adr2, k2) or surface(adr1, k1) > surface(adr2, k2)):
            k1 = descend(adr1, k1, int(n1))
        else:
            k2 = descend(adr2, k2, int(n2))
    return 1, b1, b2, int(n1), int(n2), nodes


def collider_order(m: mujoco.MjModel, g: int, h: int) -> tuple[int, int]:
    """The geom order in which `mj_collision` calls the collider: the geom of the lower body first
    (its body-pair loops), then swapped if its type is larger (`mj_collideGeoms`)."""
    a, b = (g, h) if (m.geom_bodyid[g], g) < (m.geom_bodyid[h], h) else (h, g)
    if m.geom_type[a] > m.geom_type[b]:
        a, b = b, a
    return int(a), int(b)


class ClosingEngine:
    """The compiled closing of one scene's hand (build once per scene: `ClosingEngine.of(scene)`).

    `last_stats`: `(N, 16)` int64 counters of the last `close` call, for benchmarks (see
    `graspbench.sim.kernel.close_batch`)."""

    def __init__(self, scene: HandScene):
        from graspbench.sim import mjffi

        self.scene = scene
        m, d, hand = scene.model, scene.data, scene.hand
        self._check_model(m)
        nJ = len(hand.joints)
        self.fn = np.array([mjffi.address("mj_kinematics"), mjffi.address("mj_geomDistance"),
                            mjffi.address("mju_outsideBox"), mjffi.address("mj_collideOBB")], dtype=np.intp)
        lo = np.array([j.range[0] for j in hand.joints])
        hi = np.array([j.range[1] for j in hand.joints])
        self.lo, self.hi = lo - 1e-12, hi + 1e-12
        self.lo_raw, self.hi_raw = lo, hi
        self.step = np.array([j.step * j.direction for j in hand.joints], dtype=np.float64)
        self.qadr = np.asarray(scene.qadr, dtype=np.int64)
        k, aj = 0, []
        for a in hand.actors:
            aj.append((k, k + len(a.joints)))
            k += len(a.joints)
        self.actor_j = np.array(aj, dtype=np.int64).reshape(-1, 2)
        self._build_kinematics(m, scene)
        # links: actor links (hit/contact reporting) and every collidable hand link (initial test)
        self.links = [link for a in hand.actors for link in a.links]
        self.link_actor = [a.name for a in hand.actors for _ in a.links]
        self.links_by_name = np.array(sorted(range(len(self.links)), key=lambda i: self.links[i]), dtype=np.int64)
        link_index = {link: i for i, link in enumerate(self.links)}
        self.hand_links = sorted(set(scene.link_of_geom.values()))
        hand_link_index = {link: i for i, link in enumerate(self.hand_links)}
        geoms_of = {link: sorted(g for g, lk in scene.link_of_geom.items() if lk == link) for link in self.links}
        self.link_geom_ptr = np.cumsum([0] + [len(geoms_of[lk]) for lk in self.links]).astype(np.int64)
        self.link_geom = np.array([g for lk in self.links for g in geoms_of[lk]], dtype=np.int64)
        self.object_geoms = np.asarray(scene.object_geoms, dtype=np.int64)
        self._build_pairs(m, scene, link_index)
        self._build_initial_pairs(m, scene, hand_link_index)
        self._build_filters(m)
        self.con = np.zeros((mjffi.MAXCONPAIR, mjffi.PRECONTACT_DOUBLES))
        self.fromto = np.zeros(6)
        self.geom_size = np.array(m.geom_size)
        self.geom_kind = np.asarray(m.geom_type, dtype=np.int64)
        self.box_scratch = np.zeros(3)  # a box's half-sizes + margin, for mju_outsideBox
        self.con_good = np.zeros(mjffi.MAXCONPAIR, dtype=np.bool_)
        self._nJ = nJ
        self._warm_backoff = 0  # calls left that ignore `warm` (see `close`)
        self._warm_saved: list[float] = []  # the share of checks saved by the last warm calls
        self.last_warm_start = None

    # ------------------------------------------------------------------ building
    @classmethod
    def of(cls, scene: HandScene) -> "ClosingEngine":
        """The scene's engine (built on first use and kept); raises `EngineUnsupported` (also kept)."""
        cache = scene._closing_cache
        got = cache.get("engine")
        if got is None:
            try:
                got = cls(scene)
            except EngineUnsupported as exc:
                got = exc
            cache["engine"] = got
        if isinstance(got, EngineUnsupported):
            raise got
        return got

    @staticmethod
    def _check_model(m: mujoco.MjModel) -> None:
        if m.npair:
            raise EngineUnsupported("the scene has explicit <pair> contacts")
        if m.nflex:
            raise EngineUnsupported("the scene has flex bodies")
        if m.opt.enableflags & mujoco.mjtEnableBit.mjENBL_OVERRIDE:
            raise EngineUnsupported("contact override is enabled")
        off = mujoco.mjtDisableBit
        if m.opt.disableflags & (off.mjDSBL_CONTACT | off.mjDSBL_CONSTRAINT):
            raise EngineUnsupported("contacts are disabled in the scene")

    def _build_kinematics(self, m: mujoco.MjModel, scene: HandScene) -> None:
        """The bodies the finger joints move (own forward kinematics) and, per joint, which of them."""
        parent = m.body_parentid
        subtree: dict[int, list[int]] = {}
        for j, jid in enumerate(scene.joint_ids):
            # the bodies below the joint and below every joint coupled to it
            tops = [int(m.jnt_bodyid[jid])] + [int(m.jnt_bodyid[f]) for f in
                                               scene.follower_ids[scene.fol_ptr[j]:scene.fol_ptr[j + 1]]]
            subtree[j] = [b for b in range(m.nbody) if any(_is_ancestor(parent, t, b) for t in tops)]
        fk = sorted({b for bs in subtree.values() for b in bs})
        for b in fk:
            for k in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
                if m.jnt_type[k] not in (_HINGE, _SLIDE):
                    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, k) or str(k)
                    raise EngineUnsupported(f"joint {name!r} below a finger joint is neither hinge nor slide")
        index = {b: i for i, b in enumerate(fk)}
        self.fk_body = np.array(fk, dtype=np.int64)
        ptr, flat = [0], []
        for j in range(len(scene.joint_ids)):
            flat += [index[b] for b in subtree[j]]
            ptr.append(len(flat))
        self.joint_fk_ptr = np.array(ptr, dtype=np.int64)
        self.joint_fk = np.array(flat, dtype=np.int64)
        self.body_parent = np.asarray(m.body_parentid, dtype=np.int64)
        self.body_pos = np.array(m.body_pos)
        self.body_quat = np.array(m.body_quat)
        self.body_jnt = np.stack([m.body_jntadr, m.body_jntnum], axis=1).astype(np.int64)
        self.jnt_type = np.asarray(m.jnt_type, dtype=np.int64)
        self.jnt_axis = np.array(m.jnt_axis)
        self.jnt_pos = np.array(m.jnt_pos)
        self.jnt_qadr = np.asarray(m.jnt_qposadr, dtype=np.int64)
        self.qpos0 = np.array(m.qpos0)
        self.body_geom = np.stack([m.body_geomadr, m.body_geomnum], axis=1).astype(np.int64)
        self.geom_pos = np.array(m.geom_pos)
        self.geom_quat = np.array(m.geom_quat)
        self.geom_rbound = np.array(m.geom_rbound)
        self.geom_aabb = np.array(m.geom_aabb)
        self._build_hulls(m, scene)

    def _build_hulls(self, m, scene: HandScene) -> None:
        """Per hand and object geom, points in its frame whose convex hull contains it: a mesh's convex
        hull vertices, or where those are more than `MAX_HULL_POINTS` (Menagerie meshes have
        thousands) the corners of its bounding box (`geom_aabb`, geom frame); the corners of a
        primitive's local bounding box. Any superset of the geom gives valid bounds: the kernel takes
        maxima of convex functions (displacement, support) over these points."""
        from scipy.spatial import ConvexHull, QhullError

        pts: list[np.ndarray] = []
        used = set(int(g) for g in scene.hand_geoms) | set(int(g) for g in scene.object_geoms)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        for g in range(m.ngeom):
            if g not in used:
                pts.append(np.zeros((0, 3)))
            elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                i = int(m.geom_dataid[g])
                v = np.array(m.mesh_vert[m.mesh_vertadr[i]:m.mesh_vertadr[i] + m.mesh_vertnum[i]], dtype=np.float64)
                try:
                    v = v[ConvexHull(v).vertices] if len(v) > 8 else v
                except QhullError:  # flat or degenerate: keep every vertex
                    pass
                if len(v) > MAX_HULL_POINTS:
                    box = np.array(m.geom_aabb[g], dtype=np.float64)
                    v = box[:3] + corners * box[3:]
                pts.append(v)
            else:
                half = _primitive_half_extents(int(m.geom_type[g]), m.geom_size[g], float(m.geom_rbound[g]))
                pts.append(corners * half)
        self.geom_vert_ptr = np.cumsum([0] + [len(p) for p in pts]).astype(np.int64)
        self.geom_vert = np.concatenate(pts).reshape(-1, 3) if pts else np.zeros((0, 3))

    def _pair_row(self, m, scene, g: int, h: int):
        from graspbench.sim import mjffi

        f1, f2 = collider_order(m, g, h)
        fn = mjffi.collision_function(int(m.geom_type[f1]), int(m.geom_type[f2]))
        # box-box: mj_collideGeoms post-filters the collider's contacts; the kernel applies the same filter
        boxbox = int(fn == mjffi.collision_function(int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_BOX)))
        return f1, f2, fn, float(max(m.geom_margin[g], m.geom_margin[h])), boxbox

    def _build_pairs(self, m, scene: HandScene, link_index: dict[str, int]) -> None:
        """Per actor: every geom pair with one geom of the actor that `mj_collision` tests — against
        the object first, then static links and other actors — with the joints that move it."""
        R = scene._speed_radius  # (n_joints, ngeom) m per unit of each joint
        absstep = np.abs(self.step)
        owner = scene.owner
        rows_i, rows_f, kidx, kch, fns, ranges = [], [], [], [], [], []
        groups_i, groups_f, granges = [], [], []
        for a in range(len(scene.hand.actors)):
            start = len(rows_i)
            mine = [int(g) for g in scene.actor_geoms[a]]
            others = [int(h) for h in np.flatnonzero((owner >= STATIC) & (owner != a))]
            for want_object in (True, False):
                rows = []
                for g in mine:
                    cands = [int(h) for h in scene.object_geoms] if want_object else others
                    for h in cands:
                        if not mujoco_tests_pair(m, g, h):
                            continue
                        f1, f2, fn, margin, boxbox = self._pair_row(m, scene, g, h)
                        js = [j for j in range(R.shape[0]) if R[j, g] + R[j, h] > 0]
                        ch = [float((R[j, g] + R[j, h]) * (1 + 1e-9)) for j in js]
                        rows.append(([g, h, f1, f2, int(owner[h] == OBJECT), link_index[scene.link_of_geom[g]],
                                      int(owner[h] >= 0), boxbox],
                                     [float(m.geom_rbound[g] + m.geom_rbound[h]), margin,
                                      float(sum(c * absstep[j] for j, c in zip(js, ch)))], js, ch, fn))
                if not want_object:
                    # hand-hand pairs by body pair (the answer of a check does not depend on the order
                    # of its pairs); a body pair with several geom pairs is a group with one bound
                    rows.sort(key=lambda r: (int(m.geom_bodyid[r[0][0]]), int(m.geom_bodyid[r[0][1]])))
                    gstart = len(groups_i)
                    k0 = 0
                    while k0 < len(rows):
                        bodies = (int(m.geom_bodyid[rows[k0][0][0]]), int(m.geom_bodyid[rows[k0][0][1]]))
                        k1 = k0
                        while k1 < len(rows) and (int(m.geom_bodyid[rows[k1][0][0]]),
                                                  int(m.geom_bodyid[rows[k1][0][1]])) == bodies:
                            k1 += 1
                        if k1 - k0 >= 2:
                            sides = [self._body_sphere(m, bodies[s], [r[0][s] for r in rows[k0:k1]]) for s in (0, 1)]
                            groups_i.append([len(rows_i) + k0, len(rows_i) + k1, bodies[0], bodies[1]])
                            groups_f.append([*sides[0], *sides[1], max(r[1][2] for r in rows[k0:k1])])
                        k0 = k1
                    granges.append((gstart, len(groups_i)))
                for ri, rf, js, ch, fn in rows:
                    rows_i.append(ri)
                    rows_f.append(rf)
                    kidx.append(js)
                    kch.append(ch)
                    fns.append(fn)
            ranges.append((start, len(rows_i)))
        self.actor_groups = np.array(granges, dtype=np.int64).reshape(-1, 2)
        self.group_i = np.array(groups_i, dtype=np.int64).reshape(-1, 4)
        self.group_f = np.array(groups_f, dtype=np.float64).reshape(-1, 9)
        K = max([len(k) for k in kidx], default=1) or 1
        self.actor_pairs = np.array(ranges, dtype=np.int64).reshape(-1, 2)
        self.pair_i = np.array(rows_i, dtype=np.int64).reshape(-1, 8)
        self.pair_f = np.array(rows_f, dtype=np.float64).reshape(-1, 3)
        self.pair_kidx = np.full((len(kidx), K), -1, dtype=np.int64)
        self.pair_kch = np.zeros((len(kidx), K))
        for p, (js, ch) in enumerate(zip(kidx, kch)):
            self.pair_kidx[p, :len(js)] = js
            self.pair_kch[p, :len(ch)] = ch
        self.pair_fn = np.array(fns, dtype=np.intp)

    def _body_sphere(self, m, b: int, geoms) -> list[float]:
        """A sphere (centre in body `b`'s frame, m, and radius) that contains the given geoms of `b`:
        around their hull points (`geom_vert`, a superset of each geom) placed in the body frame."""
        pts = []
        for g in sorted(set(int(g) for g in geoms)):
            v = self.geom_vert[self.geom_vert_ptr[g]:self.geom_vert_ptr[g + 1]]
            if len(v) == 0:  # no points: the geom's bounding sphere, by its box's corners
                r = float(m.geom_rbound[g])
                v = r * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, m.geom_quat[g])
            pts.append(np.asarray(m.geom_pos[g]) + v @ rot.reshape(3, 3).T)
        pts = np.concatenate(pts)
        c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        r = float(np.sqrt(((pts - c) ** 2).sum(axis=1)).max())
        return [float(c[0]), float(c[1]), float(c[2]), r * (1 + 1e-9) + 1e-12]

    def _build_initial_pairs(self, m, scene: HandScene, hand_link_index: dict[str, int]) -> None:
        """Every hand geom (fingers and static links) against every object geom, as `mj_collision`
        tests them for `HandScene.hand_object_collisions`."""
        rows_i, rows_f, fns = [], [], []
        for g in scene.hand_geoms:
            for h in scene.object_geoms:
                g, h = int(g), int(h)
                if not mujoco_tests_pair(m, g, h):
                    continue
                f1, f2, fn, margin, boxbox = self._pair_row(m, scene, g, h)
                rows_i.append([g, h, f1, f2, hand_link_index[scene.link_of_geom[g]], boxbox])
                rows_f.append([float(m.geom_rbound[g] + m.geom_rbound[h]), margin])
                fns.append(fn)
        self.init_i = np.array(rows_i, dtype=np.int64).reshape(-1, 6)
        self.init_f = np.array(rows_f, dtype=np.float64).reshape(-1, 2)
        self.init_fn = np.array(fns, dtype=np.intp)

    def _build_filters(self, m) -> None:
        """Per closing pair, then per initial pair: how `mj_collision` filters it before its collider
        (see `graspbench.sim.kernel_pairs._mujoco_filters_pass`)."""
        rows_i, rows_f, path = [], [], []
        for g, h, margin in [(int(r[0]), int(r[1]), float(f[1])) for r, f in zip(self.pair_i, self.pair_f)] + [
                (int(r[0]), int(r[1]), float(f[1])) for r, f in zip(self.init_i, self.init_f)]:
            mode, b1, b2, n1, n2, nodes = midphase_path(m, g, h)
            rows_i.append([mode, b1, b2, n1, n2, len(path), len(path) + len(nodes)])
            rows_f.append([margin, float(max(m.body_margin[b1], m.body_margin[b2]))])
            path += nodes
        self.flt_i = np.array(rows_i, dtype=np.int64).reshape(-1, 7)
        self.flt_f = np.array(rows_f, dtype=np.float64).reshape(-1, 2)
        self.flt_path = np.array(path, dtype=np.int64).reshape(-1, 2)
        self.obb_scratch = np.zeros(48)  # mj_collideOBB's product (36) and offset (12)
        self.obb_init = np.zeros(1, dtype=np.uint8)
        d = self.scene.data
        self.obb_addr = np.array([m.bvh_aabb.ctypes.data, m.geom_aabb.ctypes.data, d.xipos.ctypes.data,
                                  d.ximat.ctypes.data, d.geom_xpos.ctypes.data, d.geom_xmat.ctypes.data,
                                  self.obb_scratch.ctypes.data, self.obb_scratch.ctypes.data + 36 * 8], dtype=np.intp)

    # ------------------------------------------------------------------ the contract
    def root_poses(self, T_obj_gcp) -> np.ndarray:
        """`(N, 4, 4)` GCP poses (object frame) → `(N, 7)` free-joint qpos of the hand (m, quaternion
        wxyz), the very numbers `HandScene.root_qpos` (so `set_gcp_pose`) gives the reference: the same
        `invert` (once per call instead of once per pose), the same matrix product (numpy's matmul
        loop over the stack calls the routine of one 4×4 product) and the same `mju_mat2Quat` with
        its sign rule. `root_poses_reference` is the plain per-pose loop; the tests compare the two."""
        from graspbench.transforms import invert

        T = np.asarray(T_obj_gcp, dtype=np.float64).reshape(-1, 4, 4)
        W = np.matmul(T, invert(self.scene._site_in_frame[self.scene.hand.gcp_site]))
        out = np.empty((len(T), 7))
        out[:, :3] = W[:, :3, 3]
        rot = np.ascontiguousarray(W[:, :3, :3]).reshape(-1, 9)
        quat = np.empty(4)
        for n in range(len(T)):
            mujoco.mju_mat2Quat(quat, rot[n])
            out[n, 3:] = quat if quat[0] >= 0 else -quat
        return out

    def root_poses_reference(self, T_obj_gcp) -> np.ndarray:
        """`root_poses` one pose at a time through `HandScene.root_qpos` (the reference)."""
        T = np.asarray(T_obj_gcp, dtype=np.float64).reshape(-1, 4, 4)
        return np.array([self.scene.root_qpos(t) for t in T]).reshape(-1, 7)

    def close(self, T_obj_gcp=None, q0=None, *, roots=None, check_initial: bool = True, max_rounds: int = 50,
              contact_distance: float = 0.01, warm=None) -> BatchClosing:
        """Close the hand from joints `q0` (`(n_joints,)`, default open) at each GCP pose
        `T_obj_gcp (N, 4, 4)` (object frame; an object displaced by P with the hand fixed is
        `P⁻¹·T`), or at free-joint qpos `roots (N, 7)`. Leaves the scene at the last closing.

        warm: None (default), or the nominal GCP pose `(4, 4)` (object frame) of which the N poses are
        small displacements (`evaluate_robustness`'s copies): the nominal is closed once in record mode
        and each copy replays its certified prefix (`graspbench.sim.warm`); the answers are the same.
        `last_warm_start` then holds each copy's start (-1 scratch, 0 replayed whole, t iteration t).
        Where the copies of this engine's last `warm.SAVED_WINDOW` warm calls saved on average less
        than `warm.MIN_SAVED` of the nominal's steps each (replayed or answered from the record: the
        record does not pay on this scene), its next `warm.BACKOFF` calls close plainly
        (a speed policy: the answers are the same)."""
        from graspbench.sim import warm as ws

        scene = self.scene
        roots = self.root_poses(T_obj_gcp) if roots is None else np.ascontiguousarray(roots, dtype=np.float64).reshape(-1, 7)
        q0 = scene.hand.open_q if q0 is None else np.ascontiguousarray(q0, dtype=np.float64)
        if warm is None or len(roots) == 0:
            self.last_warm_start = None
            return self._close(roots, q0, check_initial, max_rounds, contact_distance, 0, ws.off_record(self),
                               np.full(len(roots), -1, np.int64), np.zeros(len(roots)), np.zeros(len(roots), np.int64))
        if self._warm_backoff > 0:  # the warm start did not pay on this scene lately: plain closings
            self._warm_backoff -= 1
            self.last_warm_start = None
            return self._close(roots, q0, check_initial, max_rounds, contact_distance, 0, ws.off_record(self),
                               np.full(len(roots), -1, np.int64), np.zeros(len(roots)), np.zeros(len(roots), np.int64))
        Tn = np.asarray(warm, dtype=np.float64).reshape(4, 4)
        nominal = self.root_poses(Tn)
        centre, a, b = ws.centre_and_bounds(nominal[0], roots, Tn[:3, 3])
        rec = ws.new_record(self, centre, a, b, max_rounds)
        try:
            self._close(nominal, q0, check_initial, max_rounds, contact_distance, 1, rec, np.full(1, -1, np.int64),
                        np.zeros(1), np.zeros(1, np.int64))
            nominal_steps = float(self.last_stats[0, 6])  # (record mode checks every step: count steps)
            start, k = ws.resume_ticks(rec, a, b)
            self.last_warm_start = start
            out = self._close(roots, q0, check_initial, max_rounds, contact_distance, 2, rec, start,
                              np.ascontiguousarray(a), k)
            # the share of the nominal's steps per copy that the copies did not take and check themselves
            computed = float((self.last_stats[:, 6] - self.last_stats[:, 15]).sum())
            saved = self._warm_saved
            saved.append(1.0 - computed / max(nominal_steps * len(roots), 1.0))
            del saved[:-ws.SAVED_WINDOW]
            if len(saved) == ws.SAVED_WINDOW and sum(saved) / len(saved) < ws.MIN_SAVED:
                self._warm_backoff = ws.BACKOFF
            return out
        finally:
            ws.release(rec)

    def _close(self, roots, q0, check_initial, max_rounds, contact_distance, wmode, rec, wstart, wa, wk) -> BatchClosing:
        """One kernel call (`wmode`, `rec`, `wstart`, `wa`, `wk`: `close_batch`'s warm-start arguments)."""
        from graspbench.sim.kernel import close_batch

        scene = self.scene
        m, d = scene.model, scene.data
        N, nL = len(roots), len(self.links)
        out = BatchClosing(
            q=np.zeros((N, self._nJ)), initial_collision=np.zeros(N, bool),
            colliding=np.zeros((N, len(self.hand_links)), bool), hit=np.zeros((N, nL), bool),
            touching=np.zeros((N, nL), bool), contact_point=np.zeros((N, nL, 3)),
            contact_normal=np.zeros((N, nL, 3)), contact_distance=np.full((N, nL), np.inf),
            iterations=np.zeros(N, np.int64), rounds=np.zeros(N, np.int64), queries=np.zeros(N, np.int64))
        need_py = np.zeros(N, bool)
        stats = np.zeros((N, 16), np.int64)
        close_batch(self.fn, m._address, d._address, d.qpos, d.xpos, d.xquat, d.xmat, d.geom_xpos, d.geom_xmat,
                    self.geom_rbound, self.geom_aabb, int(scene.root_qadr), roots, q0, self.qadr, self.lo, self.hi, self.step,
                    self.actor_j, self.fk_body, self.body_parent, self.body_pos, self.body_quat, self.body_jnt,
                    self.jnt_type, self.jnt_axis, self.jnt_pos, self.jnt_qadr, self.qpos0, self.body_geom,
                    self.geom_pos, self.geom_quat, self.joint_fk_ptr, self.joint_fk, self.geom_vert_ptr, self.geom_vert,
                    self.actor_pairs, self.pair_i, self.pair_f, self.pair_kidx, self.pair_kch, self.pair_fn,
                    self.actor_groups, self.group_i, self.group_f, self.init_i, self.init_f, self.init_fn,
                    self.link_geom_ptr, self.link_geom, self.object_geoms,
                    bool(check_initial), int(max_rounds), float(contact_distance), self.con, self.con.ctypes.data,
                    self.fromto, self.fromto.ctypes.data,
                    scene.fol_i, scene.fol_f, scene.fol_ptr, self.geom_size, self.box_scratch,
                    self.box_scratch.ctypes.data, d.geom_xpos.ctypes.data, d.geom_xmat.ctypes.data, self.con_good,
                    self.flt_i, self.flt_f, self.flt_path, self.obb_addr, self.obb_init, self.geom_kind,
                    out.q, out.initial_collision, out.colliding, out.hit, out.touching, out.contact_point,
                    out.contact_normal, out.contact_distance, need_py, stats, int(wmode), *rec, wstart, wa, wk)
        out.iterations[:], out.rounds[:], out.queries[:] = stats[:, 0], stats[:, 1], stats[:, 2]
        self.last_stats = stats
        for n in np.flatnonzero(need_py):
            self._reference_contacts(out, int(n), roots[n], contact_distance)
        if need_py.any():  # the reference moved the scene: back to the last closing, as the kernel left it
            scene.data.qpos[scene.root_qadr:scene.root_qadr + 7] = roots[-1]
            scene.set_joints(out.q[-1])
            mujoco.mj_kinematics(m, d)
        return out

    def _reference_contacts(self, out: BatchClosing, n: int, root, contact_distance: float) -> None:
        """Contacts of closing `n` by `HandScene.contacts_of_links` (a touching pair's normal is
        MuJoCo's contact frame, which the kernel leaves to the reference)."""
        scene = self.scene
        scene.data.qpos[scene.root_qadr:scene.root_qadr + 7] = root
        scene.set_joints(out.q[n])
        names = {self.links[i] for i in np.flatnonzero(out.hit[n])}
        found = scene.contacts_of_links(names, contact_distance)
        out.touching[n] = False
        for i, link in enumerate(self.links):
            if link in found:
                p, nrm, dist = found[link]
                out.touching[n, i] = True
                out.contact_point[n, i], out.contact_normal[n, i], out.contact_distance[n, i] = p, nrm, dist

    def result(self, batch: BatchClosing, n: int):
        """Closing `n` of a batch as the reference's `ClosingResult`."""
        q = batch.q[n].copy()
        if batch.initial_collision[n]:
            links = [self.hand_links[i] for i in np.flatnonzero(batch.colliding[n])]
            return ClosingResult(q=q, contacts=[], initial_collision=True, colliding_links=links,
                                 collision_checks=int(batch.queries[n]))
        contacts = [Contact(self.links[i], batch.contact_point[n, i].copy(), batch.contact_normal[n, i].copy(),
                            max(float(batch.contact_distance[n, i]), 0.0), self.link_actor[i])
                    for i in np.flatnonzero(batch.touching[n])]
        contacts.sort(key=lambda c: c.link)
        can = ((q + self.step >= self.lo) & (q + self.step <= self.hi))
        names = self.scene.hand.joint_names
        return ClosingResult(q=q, contacts=contacts, iterations=int(batch.iterations[n]), rounds=int(batch.rounds[n]),
                             collision_checks=int(batch.queries[n]),
                             stop_reason={nm: ("contact" if can[i] else "limit") for i, nm in enumerate(names)})


def engine_or_none(scene: HandScene) -> ClosingEngine | None:
    """The scene's engine, or None (with one `EngineFallbackWarning` per scene) where it is unsupported."""
    try:
        return ClosingEngine.of(scene)
    except EngineUnsupported as exc:
        if not scene._closing_cache.get("engine_warned"):
            scene._closing_cache["engine_warned"] = True
            warnings.warn(f"closing engine: hand {scene.hand.name!r}: {exc}; using the reference loop",
                          EngineFallbackWarning, stacklevel=3)
        return None


def _primitive_half_extents(kind: int, size, rbound: float) -> np.ndarray:
    """Half-extents (m) of a primitive geom's bounding box in its own frame."""
    G = mujoco.mjtGeom
    if kind == G.mjGEOM_BOX or kind == G.mjGEOM_ELLIPSOID:
        return np.array(size[:3], dtype=np.float64)
    if kind == G.mjGEOM_CAPSULE:
        return np.array([size[0], size[0], size[1] + size[0]])
    if kind == G.mjGEOM_CYLINDER:
        return np.array([size[0], size[0], size[1]])
    return np.full(3, rbound)  # sphere and anything else: the bounding sphere's box


def _is_ancestor(parent, a: int, b: int) -> bool:
    """Whether body `a` is `b` or one of its ancestors."""
    while b > 0:
        if b == a:
            return True
        b = int(parent[b])
    return a == b


def _geom_name(m, g: int) -> str:
    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom {g}"
