"""Scenes: a hand (placed by the pose of its GCP) and an object, composed with `dm_control.mjcf`.

This is the only layer that talks to MuJoCo's collision API. The object sits at the world origin, so
the world frame *is* the object frame; the hand hangs from a free joint whose pose is set directly
(kinematics only, no dynamics). Collision tests use `mj_collision` (penetration), distances use
`mj_geomDistance` (exact GJK/EPA; MuJoCo's margin-based contact distances miss separated mesh pairs).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from graspbench.errors import SimulationError
from graspbench.hands.couplings import apply_followers
from graspbench.hands.spec import HandSpec
from graspbench.transforms import invert, make_pose, quat_wxyz_from_matrix

_EMPTY_I = np.zeros(0, dtype=np.int32)
_EMPTY_F = np.zeros(0)

# Owner codes of a geom (`HandScene.owner`): actors are 0..n_actors-1.
OBJECT = -2
STATIC = -1
IGNORED = -3


@dataclass(frozen=True)
class CollisionPair:
    """One reported pair: geoms `g1`, `g2`, signed distance `dist` (m, < 0 is penetration)."""

    g1: int
    g2: int
    dist: float


def primitive_object(kind: str, size, *, rgba=(0.8, 0.3, 0.3, 1.0), name: str = "primitive"):
    """A one-geom object model (`sphere` radius, `box` half-sizes, `cylinder` radius+half-height), m."""
    from dm_control import mjcf

    root = mjcf.RootElement(model=name)
    body = root.worldbody.add("body", name="object")
    body.add("geom", name="collision", type=kind, size=list(np.atleast_1d(size).astype(float)),
             rgba=list(rgba), contype=1, conaffinity=1, group=3)
    body.add("geom", name="visual", type=kind, size=list(np.atleast_1d(size).astype(float)),
             rgba=list(rgba), contype=0, conaffinity=0, group=2)
    return root


def convex_parts_object(name: str, parts, *, rgba=(0.8, 0.3, 0.3, 1.0)):
    """An object model whose collision geometry is the given convex parts (`trimesh.Trimesh` each,
    m, object frame), one mesh geom per part as coacd hulls are: for tests and benchmarks."""
    from dm_control import mjcf

    root = mjcf.RootElement(model=name)
    body = root.worldbody.add("body", name="object")
    for i, part in enumerate(parts):
        root.asset.add("mesh", name=f"part{i}", vertex=np.asarray(part.vertices).ravel().tolist(),
                       face=np.asarray(part.faces).ravel().tolist())
        body.add("geom", name=f"hull{i}", type="mesh", mesh=f"part{i}", contype=1, conaffinity=1, group=3,
                 rgba=list(rgba))
    return root


class HandScene:
    """A compiled hand + object scene with fast pose/joint setters and collision queries.

    `hand`: a loaded `HandSpec`. `obj`: an object model (`dm_control.mjcf.RootElement`, any number of
    bodies/geoms; geoms with contype or conaffinity set are the object's collision geometry) or None.
    `visual`: add a light for pictures (no effect on collision). `free_object`: the object hangs from
    a free joint of its own (`object_root`, at the origin by default; for dynamics), else it is welded
    to the world.

    Ids (joints, bodies, sites) are taken from the elements this scene built, never guessed from names,
    and the hand's free joint moves the attachment frame of the hand model, so placement accounts for
    the pose of the model's root body (`HandSpec.base_in_model`).
    """

    def __init__(self, hand: HandSpec, obj=None, *, visual: bool = False, free_object: bool = False):
        from dm_control import mjcf

        self.hand = hand
        root = mjcf.RootElement(model="scene")
        root.option.gravity = [0, 0, 0]
        root.compiler.angle = "radian"
        if visual:
            root.visual.headlight.ambient = [0.4, 0.4, 0.4]
            root.visual.headlight.diffuse = [0.6, 0.6, 0.6]
            root.worldbody.add("light", pos=[0.3, -0.3, 0.8], dir=[-0.3, 0.3, -0.8], diffuse=[0.6, 0.6, 0.6])
        self._object_joint = None
        if obj is not None:
            obj_frame = root.attach(obj)
            if free_object:
                self._object_joint = obj_frame.add("freejoint", name="object_root")
        hand_model = hand.mjcf_model()
        self._hand_model = hand_model
        frame = root.attach(hand_model)
        self._root_joint = frame.add("freejoint", name="hand_root")
        self._add_excludes(root, hand_model)
        self.mjcf_root = root
        try:
            self.model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
        except Exception as exc:
            raise SimulationError(f"scene with hand {hand.name!r} does not compile: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        self._index()
        self.set_joints(hand.open_q)
        self.set_gcp_pose(np.eye(4))

    # ------------------------------------------------------------------ composition
    def _add_excludes(self, root, hand_model) -> None:
        """Exclude hand-hand body pairs that closing never checks (Simox's collision groups)."""
        hand = self.hand
        actor_of = {link: i for i, a in enumerate(hand.actors) for link in a.links}
        bodies = list(hand.static_links) + list(actor_of)
        separated = _separated_link_pairs(hand)
        self.actor_groups = _interaction_groups(hand, separated)
        for i, a in enumerate(bodies):
            for b in bodies[i + 1:]:
                if _hand_pair_checked(hand, actor_of, a, b) and frozenset((a, b)) not in separated:
                    continue
                root.contact.add("exclude", body1=hand_model.find("body", a), body2=hand_model.find("body", b))

    def _hand_id(self, kind: str, name: str) -> int:
        """Id in the compiled scene of the hand model's element `kind` ("joint", "body", "site") `name`."""
        el = self._hand_model.find(kind, name)
        if el is None:
            raise SimulationError(f"hand {self.hand.name}: no {kind} {name!r} in its model")
        return int(getattr(self.model, kind)(el.full_identifier).id)

    def _index(self) -> None:
        m, hand = self.model, self.hand
        self.joint_ids = np.array([self._hand_id("joint", j.name) for j in hand.joints], dtype=np.int64)
        self.qadr = m.jnt_qposadr[self.joint_ids].copy()
        self.root_qadr = int(m.jnt_qposadr[m.joint(self._root_joint.full_identifier).id])
        self.object_qadr = (None if self._object_joint is None
                            else int(m.jnt_qposadr[m.joint(self._object_joint.full_identifier).id]))
        self.base_body = self._hand_id("body", hand.base_body)
        self.site_ids = {
            s: self._hand_id("site", s)
            for s in {hand.gcp_site, hand.tcp_site, *[p.tcp_site for p in hand.preshapes.values() if p.tcp_site]}
        }
        self._site_in_base = {s: hand.site_pose_in_base(s) for s in self.site_ids}
        self._site_in_frame = {s: hand.site_pose_in_model(s) for s in self.site_ids}
        self._base_in_frame = hand.base_in_model()
        self._index_couplings()

        actor_of = {link: i for i, a in enumerate(hand.actors) for link in a.links}
        link_of_body = {int(m.body(b.full_identifier).id): b.name for b in self._hand_model.find_all("body")}
        self.link_of_geom: dict[int, str] = {}
        owner = np.full(m.ngeom, IGNORED, dtype=np.int64)
        checks_static = np.zeros(m.ngeom, dtype=bool)
        for g in range(m.ngeom):
            link = link_of_body.get(int(m.geom_bodyid[g]))
            collidable = m.geom_contype[g] != 0 or m.geom_conaffinity[g] != 0
            if link is not None:
                if not collidable:
                    continue
                self.link_of_geom[g] = link
                if link in actor_of:
                    owner[g] = actor_of[link]
                    checks_static[g] = "static" in hand.link_collides[link]
                elif link in hand.static_links:
                    owner[g] = STATIC
            elif collidable:
                owner[g] = OBJECT
        self.owner = owner
        self.checks_static = checks_static
        self.hand_geoms = np.flatnonzero(owner >= STATIC)
        self.object_geoms = np.flatnonzero(owner == OBJECT)
        self.actor_geoms = [np.flatnonzero(owner == i) for i in range(len(hand.actors))]
        self._speed_radius = self._joint_geom_radius()
        self._contype0 = m.geom_contype.copy()
        self._conaffinity0 = m.geom_conaffinity.copy()
        self.group_pairs = [self._checked_pairs(g) for g in self.actor_groups]
        self._closing_cache: dict = {}

    def _index_couplings(self) -> None:
        """Followers (`graspbench.hands.couplings`) grouped by their root actor joint: `fol_i (F, 2)`
        [follower qpos address, driver qpos address], `fol_f (F, 9)` [c0..c4, y0, x0, lo, hi] and
        `fol_ptr (n_joints + 1,)`: joint k's followers are rows fol_ptr[k]..fol_ptr[k+1]-1."""
        m, hand = self.model, self.hand
        index = {j.name: k for k, j in enumerate(hand.joints)}
        order = sorted(range(len(hand.couplings)), key=lambda i: index[hand.couplings[i].root])  # stable
        cs = [hand.couplings[i] for i in order]
        adr = lambda n: int(m.jnt_qposadr[self._hand_id("joint", n)])  # noqa: E731
        self.follower_ids = np.array([self._hand_id("joint", c.joint) for c in cs], dtype=np.int64)
        self.fol_i = np.array([[adr(c.joint), adr(c.driver)] for c in cs], dtype=np.int64).reshape(-1, 2)
        self.fol_f = np.array([[*c.polycoef, c.y0, c.x0, c.range[0], c.range[1]] for c in cs],
                              dtype=np.float64).reshape(-1, 9)
        counts = np.bincount([index[c.root] for c in cs], minlength=len(hand.joints)) if cs else np.zeros(len(hand.joints), int)
        self.fol_ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.fol_gain = np.array([c.gain for c in cs], dtype=np.float64)
        self.fol_root = np.array([index[c.root] for c in cs], dtype=np.int64)

    def _checked_pairs(self, group: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Geom pairs `(a, b)` that closing checks for the actors in `group`: their links against the
        object, against each other (other actors, unless provably separated), and — for links in the
        "static" collision group — against the static links."""
        m = self.model
        excluded = {(int(m.exclude_signature[i]) >> 16, int(m.exclude_signature[i]) & 0xFFFF) for i in range(m.nexclude)}
        A, B = [], []
        mine = [g for g in self.hand_geoms if self.owner[g] in group]
        for g in mine:
            others = list(self.object_geoms)
            others += [h for h in mine if h > g and self.owner[h] != self.owner[g]]
            if self.checks_static[g]:
                others += [h for h in self.hand_geoms if self.owner[h] == STATIC]
            for h in others:
                b1, b2 = sorted((int(m.geom_bodyid[g]), int(m.geom_bodyid[h])))
                if (b1, b2) in excluded:
                    continue
                A.append(g)
                B.append(h)
        return np.array(A, dtype=np.int64), np.array(B, dtype=np.int64)

    def pair_distance(self, g1: int, g2: int, distmax: float) -> tuple[float, np.ndarray]:
        """Exact signed distance (m) between two geoms (GJK/EPA via `mj_geomDistance`), capped at
        `distmax`, and the closest points `(6,)`: from (on g1), to (on g2), world frame."""
        fromto = np.zeros(6)
        dist = mujoco.mj_geomDistance(self.model, self.data, int(g1), int(g2), float(distmax), fromto)
        return float(dist), fromto

    # ------------------------------------------------------------------ collision filtering
    def enable_only(self, actors) -> None:
        """Collide only the links of `actors` (with the object, each other and, where their collision
        group says so, the static links); every other hand geom is switched off. Pairs between the
        object and static links are off too. `restore_collisions()` undoes it."""
        m = self.model
        m.geom_contype[:] = self._contype0
        m.geom_conaffinity[:] = self._conaffinity0
        on = np.zeros(m.ngeom, dtype=bool)
        for a in actors:
            on |= self.owner == a
        m.geom_contype[self.object_geoms] = 1
        m.geom_conaffinity[self.object_geoms] = 1
        off = (self.owner >= STATIC) & ~on
        m.geom_contype[off] = 0
        m.geom_conaffinity[off] = 0
        m.geom_contype[on] = 3
        m.geom_conaffinity[on] = 3
        if self.checks_static[on].any():
            static = self.owner == STATIC
            m.geom_contype[static] = 2
            m.geom_conaffinity[static] = 2

    def restore_collisions(self) -> None:
        self.model.geom_contype[:] = self._contype0
        self.model.geom_conaffinity[:] = self._conaffinity0

    def _joint_geom_radius(self) -> np.ndarray:
        """`(n_joints, ngeom)`: bound on how far (m) a point of each geom moves per unit of each actor
        joint, its coupled joints included (each weighted by its `CouplingSpec.gain`).

        Hinge: the largest distance of the geom from the joint anchor over all configurations of the
        joints in between (sum of the body offsets on the path + geom offset + bounding radius). Slide:
        1. Zero where the geom does not move with the joint. Used for conservative advancement.
        """
        R = self._radius_rows(self.joint_ids)
        if len(self.follower_ids):
            F = self._radius_rows(self.follower_ids)
            for t in range(len(self.follower_ids)):
                R[self.fol_root[t]] += self.fol_gain[t] * F[t]
        return R

    def _radius_rows(self, joint_ids) -> np.ndarray:
        m = self.model
        R = np.zeros((len(joint_ids), m.ngeom))
        for k, j in enumerate(joint_ids):
            jbody = int(m.jnt_bodyid[j])
            for g in self.hand_geoms:
                b = int(m.geom_bodyid[g])
                path = 0.0
                while b != jbody and b > 0:
                    path += float(np.linalg.norm(m.body_pos[b]))
                    b = int(m.body_parentid[b])
                if b != jbody:
                    continue
                if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
                    R[k, g] = 1.0
                else:
                    R[k, g] = (float(np.linalg.norm(m.jnt_pos[j])) + path + float(np.linalg.norm(m.geom_pos[g]))
                               + float(m.geom_rbound[g]))
        return R

    # ------------------------------------------------------------------ state
    def set_joints(self, q) -> None:
        """`q: (n_joints,) float64`, rad or m, in `hand.joints` order; coupled joints follow."""
        self.data.qpos[self.qadr] = q
        if len(self.fol_i):
            apply_followers(self.data.qpos, self.fol_i, self.fol_f, 0, len(self.fol_i))

    def joints(self) -> np.ndarray:
        return self.data.qpos[self.qadr].copy()

    def _write_root(self, T_world_frame) -> None:
        a = self.root_qadr
        self.data.qpos[a:a + 3] = T_world_frame[:3, 3]
        self.data.qpos[a + 3:a + 7] = quat_wxyz_from_matrix(T_world_frame[:3, :3])

    def set_base_pose(self, T_world_base) -> None:
        """Place the hand's base body: `(4, 4)` pose of `base_body` in the object (= world) frame."""
        self._write_root(np.asarray(T_world_base, dtype=np.float64) @ invert(self._base_in_frame))

    def root_qpos(self, T_world_site, site: str | None = None) -> np.ndarray:
        """`(7,)` free-joint qpos (m, quaternion wxyz) that `set_site_pose(T_world_site, site)` writes:
        the pose of the hand model's attachment frame, `T_world_site · T_frame_site⁻¹`."""
        site = site or self.hand.gcp_site
        T = np.asarray(T_world_site, dtype=np.float64) @ invert(self._site_in_frame[site])
        out = np.empty(7)
        out[:3] = T[:3, 3]
        out[3:] = quat_wxyz_from_matrix(T[:3, :3])
        return out

    def set_site_pose(self, T_world_site, site: str | None = None) -> None:
        """Place the hand so that `site` (default: the GCP) has pose `T_world_site` `(4, 4)`."""
        a = self.root_qadr
        self.data.qpos[a:a + 7] = self.root_qpos(T_world_site, site)

    def set_gcp_pose(self, T_world_gcp) -> None:
        self.set_site_pose(T_world_gcp, self.hand.gcp_site)

    def base_pose(self) -> np.ndarray:
        """`(4, 4)` world pose of `base_body` that the free joint holds now (the inverse of `set_base_pose`)."""
        a = self.root_qadr
        from graspbench.transforms import matrix_from_quat_wxyz

        q = self.data.qpos[a + 3:a + 7]
        return make_pose(matrix_from_quat_wxyz(q / np.linalg.norm(q)), self.data.qpos[a:a + 3]) @ self._base_in_frame

    def site_pose(self, site: str | None = None) -> np.ndarray:
        """Current `(4, 4)` world pose of `site` (default: GCP); needs `forward()` after changes."""
        sid = self.site_ids[site or self.hand.gcp_site]
        return make_pose(self.data.site_xmat[sid].reshape(3, 3), self.data.site_xpos[sid])

    def forward(self) -> None:
        mujoco.mj_kinematics(self.model, self.data)

    # ------------------------------------------------------------------ collision queries
    def collide(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Kinematics + collision at the current state. Returns `(g1, g2, dist)` arrays of the
        touching or penetrating pairs (dist in m, negative = penetration); views, valid until the next call."""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        n = d.ncon
        if n == 0:
            return _EMPTY_I, _EMPTY_I, _EMPTY_F
        c = d.contact
        geom = c.geom[:n]
        return geom[:, 0], geom[:, 1], c.dist[:n]

    def hand_object_collisions(self, *, include_static: bool = True, tol: float = 0.0) -> list[str]:
        """Hand links (sorted) that penetrate the object deeper than `tol` m at the current state."""
        g1, g2, dist = self.collide()
        o1, o2 = self.owner[g1], self.owner[g2]
        allowed = STATIC if include_static else 0
        hit = (dist < -tol) & (((o1 == OBJECT) & (o2 >= allowed)) | ((o2 == OBJECT) & (o1 >= allowed)))
        links = {self.link_of_geom[int(a if self.owner[a] != OBJECT else b)] for a, b in zip(g1[hit], g2[hit])}
        return sorted(links)

    def contacts_of_links(self, links, max_distance: float):
        """Closest object point of each named hand link within `max_distance` m at the current state.

        Returns `{link: (point_on_object (3,), inward_normal (3,), distance)}` in the world (= object)
        frame. As in Simox, the normal is the direction from the finger's closest point to the
        object's (it points into the object: the push direction); for touching or penetrating pairs,
        where that direction is undefined, MuJoCo's contact normal is used instead."""
        mujoco.mj_kinematics(self.model, self.data)
        out = {}
        for g, link in self.link_of_geom.items():
            if link not in links:
                continue
            for h in self.object_geoms:
                dist, fromto = self.pair_distance(g, h, max_distance)
                if dist >= max_distance:
                    continue
                finger, obj = fromto[:3], fromto[3:]
                direction = obj - finger
                if dist > 1e-6 and np.linalg.norm(direction) > 1e-9:
                    normal = direction / np.linalg.norm(direction)
                else:
                    normal = self._contact_normal(g, h, finger)
                if link not in out or dist < out[link][2]:
                    out[link] = (obj.copy(), normal, dist)
        return out

    def _contact_normal(self, hand_geom: int, obj_geom: int, near) -> np.ndarray:
        """MuJoCo's contact normal (pointing into the object) for a touching pair."""
        m = self.model
        saved = m.geom_margin[hand_geom]
        m.geom_margin[hand_geom] = 1e-4
        g1, g2, dist = self.collide()
        m.geom_margin[hand_geom] = saved
        d = self.data
        for k in range(len(dist)):
            if {int(g1[k]), int(g2[k])} == {hand_geom, obj_geom}:
                n = d.contact.frame[k, :3].copy()
                return n if int(g1[k]) == hand_geom else -n  # frame normal points geom1 → geom2
        # fall back: from the finger point towards the object's geom centre
        v = d.geom_xpos[obj_geom] - near
        return v / np.linalg.norm(v)


def _hand_pair_checked(hand: HandSpec, actor_of: dict[str, int], a: str, b: str) -> bool:
    """Whether closing checks hand links `a` and `b` against each other (Simox's rules (b), (c))."""
    ia, ib = actor_of.get(a), actor_of.get(b)
    if ia is not None and ib is not None:
        return ia != ib
    if ia is None and ib is None:
        return False  # two static links
    link = a if ia is not None else b
    return "static" in hand.link_collides[link]


def _separated_link_pairs(hand: HandSpec) -> set[frozenset[str]]:
    """Pairs of actor links that can never touch, whatever the joint values.

    If every joint above two links is a hinge about one common direction u (in the base frame), each
    link's extent along u never changes; links whose extents along u do not overlap can never collide
    (the ARMAR-III fingers side by side). Excluding them is exact and lets conservative advancement take
    long steps: fingers moving in parallel would otherwise bound each other to one step at a time.
    """
    from graspbench.hands.spec import _open_kinematics

    m, d = _open_kinematics(hand)
    body_id = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
    links = [link for a in hand.actors for link in a.links]
    actor_of = {link: i for i, a in enumerate(hand.actors) for link in a.links}

    moving = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
              for n in [*hand.joint_names, *(c.joint for c in hand.couplings)]}

    def chain_axes(b: int):
        """Axes of the joints above body `b` that move while closing (the others keep their values)."""
        axes = []
        while b > 0:
            for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
                if j not in moving:
                    continue
                if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                    return None
                axes.append(d.xaxis[j].copy())
            b = int(m.body_parentid[b])
        return axes

    def extent(b: int, u: np.ndarray):
        lo, hi = np.inf, -np.inf
        for g in range(m.body_geomadr[b], m.body_geomadr[b] + m.body_geomnum[b]):
            c = float(d.geom_xpos[g] @ u)
            R = d.geom_xmat[g].reshape(3, 3)
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                mid = int(m.geom_dataid[g])
                verts = m.mesh_vert[m.mesh_vertadr[mid]:m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
                proj = verts @ (R.T @ u) + c
                lo, hi = min(lo, float(proj.min())), max(hi, float(proj.max()))
                continue
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
                half = float(np.abs(R.T @ u) @ m.geom_size[g])
            else:
                half = float(m.geom_rbound[g])
            lo, hi = min(lo, c - half), max(hi, c + half)
        return lo, hi

    out = set()
    for i, a in enumerate(links):
        for b in links[i + 1:]:
            if actor_of[a] == actor_of[b]:
                continue
            ba, bb = body_id(a), body_id(b)
            axes = (chain_axes(ba) or [None]) + (chain_axes(bb) or [None])
            if any(x is None for x in axes):
                continue
            u = axes[0] / np.linalg.norm(axes[0])
            dev = [float(np.linalg.norm(np.cross(x / np.linalg.norm(x), u))) for x in axes]
            if max(dev) > 1e-3:
                continue
            # Axes a few 1e-6 off parallel (rounded quaternions, as in LEAP's model) let a link's extent
            # along u drift: rotating by any angle about an axis at angle s from u moves a point's
            # u-coordinate by at most 3·s·r (r: its distance from a point of the axis) and turns any
            # later axis by at most 2.5·s further off u; the drifts of a chain add up.
            reach = max(_reach(m, d, ba, jb) for jb in (ba, bb)) + max(_reach(m, d, bb, jb) for jb in (ba, bb))
            drift = 3.0 * sum(x + 2.5 * sum(dev[:k]) for k, x in enumerate(dev)) * reach
            (la, ha), (lb, hb) = extent(ba, u), extent(bb, u)
            if ha < lb - 1e-6 - drift or hb < la - 1e-6 - drift:
                out.add(frozenset((a, b)))
    return out


def _reach(m, d, b: int, chain_of: int) -> float:
    """Largest distance (m) from any joint anchor above body `chain_of` to any point of body `b`'s
    geoms (bounding spheres) at the open configuration: a bound on the lever arm of any of those joints."""
    anchors = []
    c = chain_of
    while c > 0:
        anchors += [d.xanchor[j] for j in range(m.body_jntadr[c], m.body_jntadr[c] + m.body_jntnum[c])]
        c = int(m.body_parentid[c])
    if not anchors:
        return 0.0
    geoms = range(m.body_geomadr[b], m.body_geomadr[b] + m.body_geomnum[b])
    return max((float(np.linalg.norm(d.geom_xpos[g] - x)) + float(m.geom_rbound[g]) for g in geoms for x in anchors),
               default=0.0)


def _interaction_groups(hand: HandSpec, separated: set[frozenset[str]]) -> list[list[int]]:
    """Actors (indices) grouped so that links of different groups can never touch each other.

    Groups close independently: Simox interleaves all actors' steps, but actors that cannot collide
    do not influence each other, so the result is the same. For ARMAR-III: thumb + index + middle
    (they meet in a pinch), ring, pinky."""
    n = len(hand.actors)
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if any(frozenset((a, b)) not in separated for a in hand.actors[i].links for b in hand.actors[j].links):
                parent[find(j)] = find(i)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return list(groups.values())
