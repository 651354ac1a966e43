"""The dynamic hold test: does the kinematically closed hand actually hold the object in MuJoCo?

From the closed configuration the kinematic closing returns (`graspbench.sim.closing.ClosingResult.q`)
a dynamic scene is built once per hand × object (`HoldTester`; every grasp only resets its `MjData`):

- the hand's base is a mocap body (welded in the world, placed per grasp at the grasp's pose); every
  hand joint gets a position servo (`<position>` actuator, gains and force limits `HandHoldGains`:
  `hand.toml [hold]`, or the documented defaults, said once per hand by a warning); actuated joints
  are commanded `grip` beyond their closed value along their closing direction, coupled joints what
  their coupling gives for that command (`graspbench.hands.couplings`), every other joint its value;
  the MJCF's own actuators, equality constraints and keyframes are dropped (the servos replace them);
- the object is a free body with the mass, centre of mass and inertia of its model (`object.toml`),
  starting at the identity: the world frame is the object frame, as in the kinematic scenes;
- gravity is off; hand geoms collide with the object only (no self-collision: the kinematic closing
  already kept the fingers apart), with the contact parameters of `HoldConfig` on every pair.

The test: `settle_steps` steps with no load (the grip builds up), then for each of the 6 directions
+x, −x, +y, −y, +z, −z (object frame) a force `force_factor · m · g` on the object's centre of mass
(`xfrc_applied`) for `steps` steps, each direction from the settled state. The grasp holds when the
centre of mass moves less than `position_threshold` and the object turns less than `angle_threshold`
from its settled pose (where the grip left it: the object may re-seat while the grip builds up,
which is recorded, not judged) in every direction. The test stops at the first direction
that breaks (its worst displacement is then the one that crossed a threshold). A simulation that
diverges (non-finite state, MuJoCo's bad-acceleration warning, the object's kinetic energy above
½·m·`max_speed`²) is a recorded failure with its reason (`HoldResult.failure`), never an exception.

docs/physics.md gives every constant with its source (DexGraspBench's values as the reference point).
"""

from __future__ import annotations

import copy
import math
import tomllib
import warnings
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import mujoco
import numpy as np

from graspbench.errors import GraspbenchError

#: The six load directions, object frame, in the order they are tested.
DIRECTIONS: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("+x", (1.0, 0.0, 0.0)), ("-x", (-1.0, 0.0, 0.0)), ("+y", (0.0, 1.0, 0.0)),
    ("-y", (0.0, -1.0, 0.0)), ("+z", (0.0, 0.0, 1.0)), ("-z", (0.0, 0.0, -1.0)),
)
INTEGRATORS = ("implicitfast", "implicit", "Euler", "RK4")
CONES = ("pyramidal", "elliptic")


class HoldError(GraspbenchError, ValueError):
    """A bad `[evaluation.hold]` section or `hand.toml [hold]` table (the message names it and the key)."""


def _check_section(section: Any, known, where: str) -> dict[str, Any]:
    if section is None:
        return {}
    if not isinstance(section, dict):
        raise HoldError(f"{where}: must be a table, got {section!r}")
    unknown = sorted(set(section) - set(known))
    if unknown:
        raise HoldError(f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; known: {', '.join(sorted(known))}")
    return dict(section)


def _number(value: Any, where: str, *, positive: bool = False, nonneg: bool = False, integer: bool = False):
    ok_type = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok_type or not math.isfinite(value):
        raise HoldError(f"{where}: expected {'an integer' if integer else 'a finite number'}, got {value!r}")
    if positive and not value > 0:
        raise HoldError(f"{where} = {value!r}: must be > 0")
    if nonneg and not value >= 0:
        raise HoldError(f"{where} = {value!r}: must be >= 0")
    return int(value) if integer else float(value)


# ---------------------------------------------------------------------- the task's constants
@dataclass(frozen=True)
class HoldConfig:
    """The constants of the hold test: a task's `[evaluation.hold]` section (docs/physics.md).

    enabled: run the test on every executed nominal grasp of a run. force_factor: k of the load
    k·m·g (DexGraspBench: 10·m N ≈ 1·m·g). gravity: m/s², the g of the load (the scene has no
    gravity). timestep: s. settle_steps: unloaded steps before the loads. steps: steps per
    direction. check_every: steps between displacement checks. position_threshold: m, of the
    centre of mass; angle_threshold: rad. grip_hinge: rad, grip_slide: m, the command beyond the
    closed joints. mu: sliding friction; torsional: m (MuJoCo's torsional coefficient: torque per
    unit normal force); condim: 3 (point contact with friction), 4 (+ torsion), 6 (+ rolling) or
    "hand": 4 for a hand whose protocol is "soft", else 3. solref: [timeconst s, dampratio];
    solimp: MuJoCo's 5 impedance numbers. integrator, cone, impratio, noslip_iterations, iterations: MuJoCo
    options. max_speed: m/s, the divergence bound on the object's kinetic energy (½·m·max_speed²)."""

    enabled: bool = True
    force_factor: float = 1.0
    gravity: float = 9.81
    timestep: float = 0.002
    settle_steps: int = 40
    steps: int = 100
    check_every: int = 5
    position_threshold: float = 0.02
    angle_threshold: float = math.radians(15.0)
    grip_hinge: float = 0.1
    grip_slide: float = 0.005
    mu: float = 0.35
    torsional: float = (2.0 / 3.0) * 0.35 * 0.005
    condim: int | str = "hand"
    solref: tuple[float, float] = (0.02, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.5, 2.0)
    integrator: str = "implicitfast"
    cone: str = "pyramidal"
    impratio: float = 1.0
    noslip_iterations: int = 0
    iterations: int = 50
    max_speed: float = 10.0

    @classmethod
    def from_section(cls, section: Any, where: str = "[evaluation.hold]") -> HoldConfig:
        """Validate a section (a dict as read from TOML; None: the defaults). Raises HoldError naming
        `where` and the key."""
        raw = _check_section(section, [f.name for f in fields(cls)], where)
        out: dict[str, Any] = {}
        for key, value in raw.items():
            w = f"{where} {key}"
            if key == "enabled":
                if not isinstance(value, bool):
                    raise HoldError(f"{w}: expected true or false, got {value!r}")
                out[key] = value
            elif key in ("settle_steps",):
                out[key] = _number(value, w, nonneg=True, integer=True)
            elif key in ("steps", "check_every", "iterations"):
                out[key] = _number(value, w, positive=True, integer=True)
            elif key == "noslip_iterations":
                out[key] = _number(value, w, nonneg=True, integer=True)
            elif key in ("torsional",):
                out[key] = _number(value, w, nonneg=True)
            elif key == "mu":
                out[key] = _number(value, w, nonneg=True)
            elif key == "condim":
                if value not in (3, 4, 6, "hand") or isinstance(value, bool):
                    raise HoldError(f"{w} = {value!r}: must be 3, 4, 6 or \"hand\"")
                out[key] = value
            elif key in ("solref", "solimp"):
                n = 2 if key == "solref" else 5
                if not (isinstance(value, list) and len(value) == n):
                    raise HoldError(f"{w}: expected {n} numbers, got {value!r}")
                out[key] = tuple(_number(v, f"{w}[{i}]") for i, v in enumerate(value))
            elif key == "integrator":
                if value not in INTEGRATORS:
                    raise HoldError(f"{w} = {value!r}: must be one of {', '.join(INTEGRATORS)}")
                out[key] = value
            elif key == "cone":
                if value not in CONES:
                    raise HoldError(f"{w} = {value!r}: must be one of {', '.join(CONES)}")
                out[key] = value
            else:
                out[key] = _number(value, w, positive=key not in ("force_factor",), nonneg=True)
        cfg = cls(**out)
        if cfg.solref[0] < 2 * cfg.timestep and cfg.solref[0] > 0:
            raise HoldError(f"{where}: solref timeconst {cfg.solref[0]} s is below 2 × timestep ({cfg.timestep} s); "
                            "MuJoCo would stiffen it silently")
        return cfg

    def to_dict(self) -> dict[str, Any]:
        """JSON form (tuples as lists): what the evaluation key and the results carry."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    def resolved_condim(self, hand) -> int:
        if self.condim == "hand":
            return 4 if getattr(hand, "protocol", "simox") == "soft" else 3
        return int(self.condim)


# ---------------------------------------------------------------------- the hand's servos
@dataclass(frozen=True)
class HandHoldGains:
    """A hand's joint servos for the hold test: `hand.toml [hold]` (every key optional).

    kp_hinge: N·m/rad, kp_slide: N/m (position gains); force_hinge: N·m, force_slide: N (force
    limits); damping_hinge: N·m·s/rad, damping_slide: N·s/m (joint damping, integrated implicitly
    by implicitfast); armature_hinge: kg·m², armature_slide: kg (rotor inertia added to each joint:
    keeps the servo stable at the test's timestep whatever the links' own masses). `source` says
    where they come from."""

    kp_hinge: float = 5.0
    kp_slide: float = 2000.0
    force_hinge: float = 2.0
    force_slide: float = 40.0
    damping_hinge: float = 0.2
    damping_slide: float = 28.0
    armature_hinge: float = 0.002
    armature_slide: float = 0.1
    source: str = "defaults"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


_GAIN_KEYS = tuple(f.name for f in fields(HandHoldGains) if f.name != "source")
_WARNED: set[str] = set()


def hand_hold_gains(hand) -> HandHoldGains:
    """The `[hold]` table of `hand`'s manifest (a `HandSpec`), or the defaults with a warning (once
    per hand and process). Raises HoldError for a bad table (naming the file and the key)."""
    try:
        raw = tomllib.loads(hand.manifest.read_text()).get("hold")
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise HoldError(f"{hand.manifest}: cannot read [hold] ({exc})") from exc
    if raw is None:
        if hand.name not in _WARNED:
            _WARNED.add(hand.name)
            warnings.warn(f"hand {hand.name!r}: {hand.manifest.name} has no [hold] table; the hold test uses the "
                          f"default servo gains {HandHoldGains().to_dict()} (docs/physics.md)", RuntimeWarning,
                          stacklevel=2)
        return HandHoldGains()
    where = f"{hand.manifest} [hold]"
    raw = _check_section(raw, _GAIN_KEYS, where)
    values = {k: _number(v, f"{where} {k}", positive=k.startswith(("kp", "force")), nonneg=True) for k, v in raw.items()}
    return replace(HandHoldGains(), **values, source=str(hand.manifest.name) + " [hold]")


# ---------------------------------------------------------------------- one result
@dataclass(frozen=True)
class HoldResult:
    """One hold test. held: every direction stayed under both thresholds (and nothing diverged).
    position: m, the largest centre-of-mass displacement under load, from the settled pose; angle:
    rad, the largest rotation from it; direction: the first direction that broke the grasp (None if
    held or diverged); settle_position m, settle_angle rad: how far the object moved while the grip
    built up (the object re-seating in the hand; not a failure by itself); penetration: m ≥ 0, the deepest hand–object penetration at the start;
    failure: why the simulation is not trusted ("" if it ran normally); max_kinetic_energy: J, of
    the object; steps: steps simulated."""

    held: bool
    position: float
    angle: float
    direction: str | None
    penetration: float
    failure: str = ""
    max_kinetic_energy: float = 0.0
    steps: int = 0
    per_direction: dict[str, list[float]] = field(default_factory=dict)
    settle_position: float = 0.0
    settle_angle: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"held": self.held, "position": self.position, "angle": self.angle, "direction": self.direction,
                "penetration": self.penetration, "failure": self.failure,
                "max_kinetic_energy": self.max_kinetic_energy, "steps": self.steps,
                "settle_position": self.settle_position, "settle_angle": self.settle_angle}


# ---------------------------------------------------------------------- the tester
class HoldTester:
    """The dynamic scene of one hand × object, built once; `test` runs one grasp on a reset `MjData`.

    hand: a `HandSpec`. obj: the object's model (`dm_control.mjcf.RootElement`, e.g.
    `ObjectAsset.mjcf_model()` or `graspbench.sim.scene.primitive_object`); its body's mass and
    inertia are what the object weighs. cfg: `HoldConfig`. gains: `HandHoldGains` (default: from
    hand.toml, `hand_hold_gains`). kinematic: a `HandScene` of the same hand (any object) used to
    apply the hand's couplings to the commands; one without an object is built if not given."""

    def __init__(self, hand, obj, cfg: HoldConfig | None = None, gains: HandHoldGains | None = None,
                 kinematic=None):
        from graspbench.sim.scene import HandScene

        self.hand = hand
        self.cfg = cfg or HoldConfig()
        self.gains = gains or hand_hold_gains(hand)
        self.condim = self.cfg.resolved_condim(hand)
        self.kin = kinematic if kinematic is not None else HandScene(hand, None)
        self._build(obj)
        self._index()

    # ------------------------------------------------------------------ model
    def _build(self, obj) -> None:
        from dm_control import mjcf

        cfg, g = self.cfg, self.gains
        root = mjcf.RootElement(model="hold")
        root.compiler.angle = "radian"
        obj_frame = root.attach(copy.deepcopy(obj))  # the caller's model may be attached elsewhere already
        self._obj_joint = obj_frame.add("freejoint", name="object_root")
        mount = root.worldbody.add("body", name="hand_mount", mocap="true")
        site = mount.add("site", name="hand_frame")
        hand_model = self.hand.mjcf_model()
        for section in (hand_model.actuator, hand_model.equality, hand_model.keyframe):
            for child in list(section.all_children()):
                child.remove()
        # the hand model's own <option> (Menagerie: elliptic cones, impratio) would conflict with the
        # scene's; every option the test depends on is set on the compiled model (`_index`)
        hand_model.option.set_attributes(**{k: None for k in hand_model.option.get_attributes()})
        for child in list(hand_model.option.all_children()):
            child.remove()
        self._joints = [j for j in hand_model.find_all("joint") if (j.type or "hinge") in ("hinge", "slide")]
        others = [j for j in hand_model.find_all("joint") if (j.type or "hinge") not in ("hinge", "slide")]
        if others:
            raise HoldError(f"hand {self.hand.name}: joint {others[0].name!r} of type {others[0].type!r} cannot be "
                            "servoed (hinge and slide joints only)")
        site.attach(hand_model)
        for j in self._joints:
            slide = j.type == "slide"
            f = g.force_slide if slide else g.force_hinge
            root.actuator.add("position", joint=j, kp=g.kp_slide if slide else g.kp_hinge,
                              forcelimited="true", forcerange=[-f, f], ctrllimited="false")
        self._hand_model = hand_model
        try:
            self.model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
        except Exception as exc:
            raise HoldError(f"hold scene of hand {self.hand.name!r} does not compile: {exc}") from exc
        self.data = mujoco.MjData(self.model)

    def _index(self) -> None:
        m, kin, cfg, g = self.model, self.kin, self.cfg, self.gains
        m.opt.gravity[:] = 0.0
        m.opt.timestep = cfg.timestep
        m.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{cfg.integrator.upper()}")
        m.opt.cone = getattr(mujoco.mjtCone, f"mjCONE_{cfg.cone.upper()}")
        m.opt.impratio = cfg.impratio
        m.opt.noslip_iterations = cfg.noslip_iterations
        m.opt.iterations = cfg.iterations
        ids = [m.joint(j.full_identifier).id for j in self._joints]
        self.dyn_qadr = m.jnt_qposadr[ids].copy()
        self.kin_qadr = np.array([kin.model.jnt_qposadr[kin.model.joint(j.full_identifier).id] for j in self._joints],
                                 dtype=np.int64)
        slide = np.array([m.jnt_type[i] == mujoco.mjtJoint.mjJNT_SLIDE for i in ids])
        dof = m.jnt_dofadr[ids]
        m.dof_armature[dof] = np.where(slide, g.armature_slide, g.armature_hinge)
        m.dof_damping[dof] = np.where(slide, g.damping_slide, g.damping_hinge)
        oj = m.joint(self._obj_joint.full_identifier)
        self.obj_qadr = int(m.jnt_qposadr[oj.id])
        self.obj_dadr = int(m.jnt_dofadr[oj.id])
        # the free joint sits on the attachment frame (massless); the object's bodies hang below it
        frame = int(m.jnt_bodyid[oj.id])
        obj_bodies = {frame} | {b for b in range(m.nbody) if self._below(b, frame)}
        self.mass = float(m.body_subtreemass[frame])
        if not self.mass > 0:
            raise HoldError(f"hold scene of hand {self.hand.name!r}: the object has no mass")
        self.obj_body = max(obj_bodies, key=lambda b: float(m.body_mass[b]))  # the load acts at its centre of mass
        d0 = mujoco.MjData(m)
        mujoco.mj_forward(m, d0)  # the object frame at the identity: world coordinates are object coordinates
        self.com_local = d0.subtree_com[frame].copy()
        inertia = np.zeros((3, 3))
        for b in obj_bodies:  # composite inertia about the centre of mass (parallel-axis theorem)
            R = d0.ximat[b].reshape(3, 3)
            r = d0.xipos[b] - self.com_local
            inertia += R @ np.diag(m.body_inertia[b]) @ R.T + m.body_mass[b] * (float(r @ r) * np.eye(3) - np.outer(r, r))
        self.inertia = inertia
        # bound on ½ωᵀIω about the frame origin (the free joint's angular velocity is about it)
        self._rot_bound = float(np.linalg.eigvalsh(inertia).max()) + self.mass * float(self.com_local @ self.com_local)
        # contact filtering and parameters: hand geoms collide with the object's only
        collidable = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        is_obj = np.array([int(m.geom_bodyid[i]) in obj_bodies for i in range(m.ngeom)])
        hand_g, obj_g = collidable & ~is_obj, collidable & is_obj
        m.geom_contype[hand_g], m.geom_conaffinity[hand_g] = 2, 0
        m.geom_contype[obj_g], m.geom_conaffinity[obj_g] = 0, 2
        both = hand_g | obj_g
        m.geom_friction[both] = [cfg.mu, cfg.torsional, 0.0]
        m.geom_condim[both] = self.condim
        m.geom_solref[both] = cfg.solref
        m.geom_solimp[both] = cfg.solimp
        m.geom_margin[both] = 0.0
        m.geom_gap[both] = 0.0
        m.geom_priority[both] = 0
        self.mocap = int(m.body_mocapid[m.body("hand_mount").id])
        self.grip = np.zeros(len(self.hand.joints))
        for k, j in enumerate(self.hand.joints):
            self.grip[k] = j.direction * (cfg.grip_slide if j.kind == "slide" else cfg.grip_hinge)

    def _below(self, b: int, ancestor: int) -> bool:
        m = self.model
        while b > 0:
            if b == ancestor:
                return True
            b = int(m.body_parentid[b])
        return False

    # ------------------------------------------------------------------ one grasp
    def _hand_qpos(self, q: np.ndarray) -> np.ndarray:
        """Every servoed joint's value `(n,)` when the actuated joints are `q (n_joints,)` (couplings applied)."""
        kin = self.kin
        saved = kin.data.qpos.copy()
        kin.set_joints(q)
        out = kin.data.qpos[self.kin_qadr].copy()
        kin.data.qpos[:] = saved
        return out

    def reset(self, T_obj_gcp, q_closed) -> float:
        """Put the scene at the grasp's start: hand at GCP pose `T_obj_gcp (4, 4)` (object frame), joints
        `q_closed (n_joints,)` rad/m in `hand.joints` order, object at rest at the identity, servos
        commanded the grip. Returns the deepest hand–object penetration, m ≥ 0."""
        m, d = self.model, self.data
        q = np.asarray(q_closed, dtype=np.float64)
        mujoco.mj_resetData(m, d)
        d.qpos[self.dyn_qadr] = self._hand_qpos(q)
        d.qpos[self.obj_qadr:self.obj_qadr + 7] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
        root = self.kin.root_qpos(np.asarray(T_obj_gcp, dtype=np.float64))
        d.mocap_pos[self.mocap] = root[:3]
        d.mocap_quat[self.mocap] = root[3:]
        d.ctrl[:] = self._hand_qpos(q + self.grip)
        mujoco.mj_forward(m, d)
        n = d.ncon
        return float(max(0.0, -float(d.contact.dist[:n].min()))) if n else 0.0

    def _pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre of mass `(3,)` m, object frame at the start; unit quaternion `(4,)` wxyz) of the object now."""
        d, a = self.data, self.obj_qadr
        pos, quat = d.qpos[a:a + 3], d.qpos[a + 3:a + 7]
        quat = quat / max(float(np.linalg.norm(quat)), 1e-300)
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, quat)
        return pos + R.reshape(3, 3) @ self.com_local, quat

    def _state(self) -> tuple[float, float, float]:
        """(centre-of-mass displacement m, rotation angle rad — both from the reference pose `_ref` —,
        kinetic energy J) of the object now."""
        d = self.data
        com, quat = self._pose()
        if not np.isfinite(com).all():
            return math.inf, math.inf, math.inf
        disp = float(np.linalg.norm(com - self._ref[0]))
        angle = 2.0 * math.acos(min(1.0, abs(float(quat @ self._ref[1]))))
        v = d.qvel[self.obj_dadr:self.obj_dadr + 6]
        ke = 0.5 * self.mass * float(v[:3] @ v[:3]) + 0.5 * self._rot_bound * float(v[3:] @ v[3:])  # an upper estimate
        return disp, angle, ke

    def _run(self, n: int, track: list, check: bool = True) -> str:
        """Step `n` times, checking every `check_every` steps; `track` = [worst pos, worst angle, max
        energy, steps]. Returns "" (ran), "broke" (a threshold crossed; only if `check`), or a
        divergence reason."""
        m, d, cfg = self.model, self.data, self.cfg
        limit = 0.5 * self.mass * cfg.max_speed ** 2
        done = 0
        while done < n:
            k = min(cfg.check_every, n - done)
            try:
                for _ in range(k):
                    mujoco.mj_step(m, d)
            except Exception as exc:  # noqa: BLE001 - MuJoCo's own error: a recorded failure
                return f"MuJoCo raised {type(exc).__name__}: {exc}"
            done += k
            track[3] += k
            if d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0:
                return "diverged: MuJoCo's bad-acceleration warning (NaN, Inf or huge qacc; it reset the state)"
            if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
                return "diverged: the state is not finite"
            disp, angle, ke = self._state()
            track[0], track[1], track[2] = max(track[0], disp), max(track[1], angle), max(track[2], ke)
            if ke > limit:
                return (f"diverged: the object's kinetic energy {ke:.3g} J exceeds ½·m·max_speed² = {limit:.3g} J "
                        f"(max_speed {cfg.max_speed} m/s)")
            if check and (disp > cfg.position_threshold or angle > cfg.angle_threshold):
                return "broke"
        return ""

    def test(self, T_obj_gcp, q_closed) -> HoldResult:
        """Run the hold test of one grasp: GCP pose `T_obj_gcp (4, 4)` (object frame) and the closed
        actuated joints `q_closed (n_joints,)` (rad/m, `hand.joints` order: `ClosingResult.q`)."""
        cfg, d = self.cfg, self.data
        penetration = self.reset(T_obj_gcp, q_closed)
        self._ref = self._pose()
        track = [0.0, 0.0, 0.0, 0]
        per: dict[str, list[float]] = {}
        settle = [0.0, 0.0]

        def result(held: bool, direction, failure: str = "") -> HoldResult:
            return HoldResult(held, float(track[0]), float(track[1]), direction, penetration, failure,
                              float(track[2]), int(track[3]), per, settle[0], settle[1])

        status = self._run(cfg.settle_steps, track, check=False)
        settle[:] = track[:2]
        track[0] = track[1] = 0.0
        if status:
            return result(False, None, status)
        self._ref = self._pose()  # loads are measured from the settled grip
        saved = (d.time, d.qpos.copy(), d.qvel.copy(), d.act.copy(), d.qacc_warmstart.copy())
        force = cfg.force_factor * self.mass * cfg.gravity
        for name, u in DIRECTIONS:
            d.time = saved[0]
            d.qpos[:], d.qvel[:], d.act[:], d.qacc_warmstart[:] = saved[1:]
            d.xfrc_applied[:] = 0.0
            d.xfrc_applied[self.obj_body, :3] = force * np.asarray(u)
            before = list(track)
            track[0] = track[1] = 0.0
            status = self._run(cfg.steps, track)
            per[name] = [track[0], track[1]]
            track[0], track[1] = max(track[0], before[0]), max(track[1], before[1])
            d.xfrc_applied[:] = 0.0
            if status == "broke":
                return result(False, name)
            if status:
                return result(False, None, status)
        return result(True, None)
