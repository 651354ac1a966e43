"""Hand specifications: `assets/hands/<name>/hand.toml` plus its MJCF (or URDF).

The manifest maps *roles* (actors, closing directions, the grasp centre point, the approach axis,
preshapes, static links, collision groups) to names in the model, so metric code never uses raw MJCF
names. Loading checks every name against the compiled model and raises `SpecError` naming the file
and the entry at fault.

Schema (all lengths in m, angles in rad)::

    name = "armar3_right"
    mjcf = "armar3_right.xml"          # or: urdf = "gripper.urdf"
    base_body = "base"                 # the hand's root body
    gcp_site = "gcp"                   # grasp centre point; its approach_axis is the approach direction
    tcp_site = "tcp"
    approach_axis = [0, 0, 1]          # in the GCP site frame
    static_links = ["palm1", "palm2"]  # bodies that never move while closing
    closing_step = 0.02                # per-iteration step (rad for hinges, m for slides); per joint below

    [[actors]]                         # closing order, Simox's actor order
    name = "thumb"
    joints = ["thumb_j0", "thumb_j1"]  # stepped in this order (J0 before J1)
    directions = [1, 1]                # +1: closing increases q; -1: decreases
    # step = [0.02, 0.02]              # optional per-joint override of closing_step

    [collision]                        # what each actor link is checked against while closing
    thumb_proximal = ["actors"]        # Simox considerCollisions="Actors"
    thumb_distal = ["actors", "static"]  # "All" (the default for links not listed)

    [preshapes.precision]
    tcp_site = "tcp_precision"         # optional: the site a planner poses instead of the GCP
    joints = { ring_j0 = 1.0 }         # joints not listed keep their open value

    power_grasp_center = [-0.052, 0.02, 0.11]  # optional, base frame: where a 70 mm ball is held
    protocol = "simox"                 # optional: the quality protocol the planner accepts grasps under
                                       # (graspbench.quality presets; "soft" for two-pad grippers)
    min_quality = 0.01                 # optional: the planner's quality threshold under that protocol

    [sites.gcp]                        # optional extra sites, needed for URDF hands (URDF has none)
    body = "base_link"
    pos = [0, 0, 0.1]
    rpy = [0, 0, 0]

    [[couplings]]                      # optional: a joint that follows another (closed chains, e.g. a
    joint = "right_follower"           # four-bar, that the MJCF states as <connect> equalities)
    driver = "right_driver_joint"      # an actor joint or another coupled joint
    polycoef = [0, -1, 0, 0, 0]        # MuJoCo's <equality joint> convention: y-y0 = sum c_k (x-x0)^k

    visual_groups = [2]                # optional: geom groups `hands show` draws (default: see below)
    view_direction = [0.7, -0.5, 0.3]  # optional: `hands show` camera, base frame, from the ball to it

Couplings are also read from the MJCF: `<equality><joint joint1 joint2 polycoef>` (joint1 follows
joint2) and actuated fixed tendons whose other joints no actor drives (each follows the actor joint
with the tendon's coefficient ratio, an equal share of the tendon length). A coupled joint takes its
value from its driver, clamped to its own range, whenever the driver moves (a URDF's `<mimic>` is one).

The open hand (`HandSpec.open_q`): each actor joint at 0, or at the limit nearest 0 when its range
excludes 0; a joint that would close out of its range from there is a `SpecError` at load, as is a
joint nothing moves whose reference value lies outside its range. See docs/hands.md.
"""

from __future__ import annotations

import functools
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from graspbench import paths
from graspbench.errors import SpecError
from graspbench.hands.couplings import CouplingSpec, follow_value, read_couplings
from graspbench.hands.urdf import urdf_to_mjcf
from graspbench.hands.validate import (check_closed_chains, check_collision_bodies, check_held_joints,
                                       check_joint_types, collision_geoms)
from graspbench.transforms import invert, make_pose, quat_wxyz_from_matrix, rpy_to_matrix

_TOP_KEYS = {
    "name", "description", "mjcf", "urdf", "base_body", "gcp_site", "tcp_site", "approach_axis",
    "static_links", "closing_step", "actors", "collision", "preshapes", "sites", "source", "license",
    "power_grasp_center", "protocol", "min_quality", "couplings", "uncouple", "visual_groups", "view_direction",
    "hold",  # the dynamic hold test's servo gains, read by graspbench.physics.hold.hand_hold_gains
}
# `hands show`'s camera direction (base frame, from the ball towards the camera): azimuth -35°,
# elevation -15° when the base frame is the world frame
DEFAULT_VIEW = (-0.7912, 0.5540, 0.2588)
_ACTOR_KEYS = {"name", "joints", "directions", "step"}
_PRESHAPE_KEYS = {"tcp_site", "joints"}
_SITE_KEYS = {"body", "pos", "rpy"}
_COLLISION_GROUPS = {"actors", "static"}


@dataclass(frozen=True)
class JointSpec:
    """One actuated joint: `range` in rad (hinge) or m (slide), `direction` ±1, `step` per iteration,
    `open` its value in the open hand (rad or m): 0, or the limit nearest 0 when the range excludes 0
    (`open_value`)."""

    name: str
    kind: str  # "hinge" or "slide"
    range: tuple[float, float]
    direction: int
    step: float
    open: float = 0.0


def open_value(lo: float, hi: float) -> float:
    """A joint's value in the open hand: 0 if `[lo, hi]` holds it, else the limit nearest 0 (an
    Allegro-style thumb rotation with range [0.263, 1.396] opens at 0.263)."""
    return float(min(max(0.0, lo), hi))


@dataclass(frozen=True)
class ActorSpec:
    """A finger: joints stepped in order, and the links (bodies with geometry) they move."""

    name: str
    joints: tuple[JointSpec, ...]
    links: tuple[str, ...]


@dataclass(frozen=True)
class Preshape:
    name: str
    joints: dict[str, float]
    tcp_site: str | None = None


@dataclass(frozen=True)
class SiteSpec:
    body: str
    pos: tuple[float, float, float]
    rpy: tuple[float, float, float]


@dataclass(frozen=True)
class HandSpec:
    """A loaded, validated hand. `model_file` is the MJCF the scenes attach (converted if URDF)."""

    name: str
    folder: Path
    manifest: Path
    source_file: Path
    source_kind: str  # "mjcf" or "urdf"
    base_body: str
    gcp_site: str
    tcp_site: str
    approach_axis: tuple[float, float, float]
    static_links: tuple[str, ...]
    actors: tuple[ActorSpec, ...]
    link_collides: dict[str, frozenset[str]]
    preshapes: dict[str, Preshape]
    extra_sites: dict[str, SiteSpec] = field(default_factory=dict)
    description: str = ""
    power_grasp_center: tuple[float, float, float] | None = None  # base frame, m: a 70 mm ball held here
    protocol: str = "simox"  # the planner's acceptance protocol (graspbench.quality preset name)
    min_quality: float | None = None  # the planner's quality threshold for this hand (None: the planner's, 0.01)
    couplings: tuple[CouplingSpec, ...] = ()  # followers in evaluation order (a driver before its followers)
    visual_groups: tuple[int, ...] = (0, 1, 2)  # geom groups drawn as the hand's visual model
    view_direction: tuple[float, float, float] = DEFAULT_VIEW  # base frame: ball -> camera of `hands show`

    @property
    def joints(self) -> tuple[JointSpec, ...]:
        """All actuated joints in closing order (actor by actor, J0 before J1)."""
        return tuple(j for a in self.actors for j in a.joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def open_q(self) -> np.ndarray:
        """`(n_joints,) float64`, rad or m, `hand.joints` order: the open hand (`JointSpec.open`)."""
        return np.array([j.open for j in self.joints], dtype=np.float64)

    @property
    def links(self) -> tuple[str, ...]:
        return self.static_links + tuple(link for a in self.actors for link in a.links)

    def preshape_vector(self, preshape: str | None) -> np.ndarray:
        """Joint values `(n_joints,) float64`, rad or m, `hand.joints` order, of a preshape (None: the
        open hand, `open_q`); joints the preshape does not list keep their open value."""
        q = self.open_q
        if preshape is None:
            return q
        if preshape not in self.preshapes:
            raise SpecError(f"{self.manifest}: unknown preshape {preshape!r} (known: {sorted(self.preshapes)})")
        names = self.joint_names
        for jname, value in self.preshapes[preshape].joints.items():
            q[names.index(jname)] = value
        return q

    def mjcf_xml(self) -> str:
        """The hand's MJCF text, extra sites included (URDF hands are converted first)."""
        return _mjcf_text(self.source_file, self.source_kind, tuple(sorted(self.extra_sites.items())),
                          _file_mtime(self.source_file))

    def mjcf_model(self):
        """A fresh `dm_control.mjcf.RootElement` of the hand (callers may modify it)."""
        from dm_control import mjcf

        return mjcf.from_xml_string(self.mjcf_xml(), model_dir=str(self.source_file.parent))

    def compile(self) -> mujoco.MjModel:
        return _compile(self.mjcf_xml(), self.source_file)

    def site_pose_in_base(self, site: str) -> np.ndarray:
        """`(4, 4)` pose of `site` in the base body's frame at the open configuration (`open_q`)."""
        return _site_in_base(self, site)

    def base_in_model(self) -> np.ndarray:
        """`(4, 4)` pose of `base_body` in the hand model's own world frame (the frame the scene's
        free joint moves) at the open configuration: the root body's pos/quat and any offsets above."""
        return _body_in_model(self, self.base_body)

    def site_pose_in_model(self, site: str) -> np.ndarray:
        """`(4, 4)` pose of `site` in the hand model's own world frame at the open configuration."""
        return _site_in_model(self, site)


def _file_mtime(path: Path) -> int:
    """Modification time (ns) of `path`, 0 if missing: part of the model-text cache key, so an edited
    model file is read again."""
    try:
        return path.stat().st_mtime_ns
    except OSError:
        return 0


@functools.lru_cache(maxsize=32)
def _mjcf_text(source_file: Path, kind: str, extra_sites: tuple, _mtime_ns: int = 0) -> str:
    return read_model_text(source_file, kind, extra_sites)


def read_model_text(source_file: Path, kind: str, extra_sites: tuple) -> str:
    """The MJCF text of `source_file` ("mjcf" as is, "urdf" converted) with `extra_sites` (sorted
    `(name, SiteSpec)` pairs) added, read from disk now (no cache)."""
    if kind == "urdf":
        xml = urdf_to_mjcf(source_file)
    else:
        xml = source_file.read_text()
    if extra_sites:
        xml = _add_sites(xml, source_file, dict(extra_sites))
    return xml


def _add_sites(xml: str, source_file: Path, sites: dict[str, SiteSpec]) -> str:
    """Add the manifest's `[sites.*]` to the MJCF text (plain XML edit, so the file stays readable)."""
    root = ET.fromstring(xml)
    bodies = {b.get("name"): b for b in root.iter("body")}
    for name, s in sites.items():
        body = bodies.get(s.body)
        if body is None:
            raise SpecError(f"{source_file}: [sites.{name}] body {s.body!r} does not exist")
        quat = quat_wxyz_from_matrix(rpy_to_matrix(s.rpy))
        site = ET.Element("site", name=name, pos=" ".join(map(repr, s.pos)), quat=" ".join(f"{x:.9g}" for x in quat),
                          size="0.004", rgba="1 0 0 1", group="4")
        body.insert(0, site)
    return ET.tostring(root, encoding="unicode")


def _compile(xml: str, source_file: Path) -> mujoco.MjModel:
    from dm_control import mjcf

    try:
        root = mjcf.from_xml_string(xml, model_dir=str(source_file.parent))
        return mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    except Exception as exc:  # mujoco and mjcf raise ValueError / various parse errors
        raise SpecError(f"{source_file}: the model does not compile: {exc}") from exc


def _open_kinematics(hand: HandSpec):
    """The compiled hand at the open configuration (`open_q`; couplings applied: a follower may be
    non-zero there)."""
    m = hand.compile()
    d = mujoco.MjData(m)
    for j in hand.joints:
        d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j.name)]] = j.open
    for c in hand.couplings:
        x = d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, c.driver)]]
        d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, c.joint)]] = follow_value(c, float(x))
    mujoco.mj_kinematics(m, d)
    return m, d


def _site_in_model(hand: HandSpec, site: str) -> np.ndarray:
    m, d = _open_kinematics(hand)
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
    if sid < 0:
        raise SpecError(f"{hand.manifest}: {site!r} is not a site of {hand.source_file.name}")
    return make_pose(d.site_xmat[sid].reshape(3, 3).copy(), d.site_xpos[sid].copy())


def _body_in_model(hand: HandSpec, body: str) -> np.ndarray:
    m, d = _open_kinematics(hand)
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
    return make_pose(d.xmat[bid].reshape(3, 3).copy(), d.xpos[bid].copy())


def _site_in_base(hand: HandSpec, site: str) -> np.ndarray:
    return invert(_body_in_model(hand, hand.base_body)) @ _site_in_model(hand, site)


def hand_folder(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.is_dir():
        return p
    if p.name == "hand.toml" and p.is_file():
        return p.parent
    folder = paths.hands_dir() / str(name_or_path)
    if not folder.is_dir():
        known = ", ".join(list_hands()) or "none"
        raise SpecError(f"{folder}: no such hand folder (known hands: {known})")
    return folder


def list_hands() -> list[str]:
    root = paths.hands_dir()
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / "hand.toml").is_file())


def load_hand(name_or_path: str | Path) -> HandSpec:
    """Load and validate a hand by folder name (under `assets/hands/`) or by path."""
    folder = hand_folder(name_or_path).resolve()
    manifest = folder / "hand.toml"
    # the cache key holds every file's modification time: an edited model or mesh is loaded again
    stamp = tuple(sorted((str(p), _file_mtime(p)) for p in folder.rglob("*") if p.is_file()))
    return _load_hand_cached(manifest, stamp)


@functools.lru_cache(maxsize=32)
def _load_hand_cached(manifest: Path, _stamp: tuple) -> HandSpec:
    if not manifest.is_file():
        raise SpecError(f"{manifest}: missing hand manifest")
    try:
        raw = tomllib.loads(manifest.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{manifest}: not valid TOML: {exc}") from exc
    err = lambda entry, msg: SpecError(f"{manifest}: {entry}: {msg}")  # noqa: E731

    unknown = set(raw) - _TOP_KEYS
    if unknown:
        raise err(", ".join(sorted(unknown)), f"unknown key(s); allowed: {sorted(_TOP_KEYS)}")
    for key in ("name", "base_body", "gcp_site", "tcp_site", "actors"):
        if key not in raw:
            raise err(key, "missing required entry")
    if ("mjcf" in raw) == ("urdf" in raw):
        raise err("mjcf/urdf", "give exactly one of `mjcf = FILE` or `urdf = FILE`")
    kind = "mjcf" if "mjcf" in raw else "urdf"
    source_file = (manifest.parent / raw[kind]).resolve()
    if not source_file.is_file():
        raise err(kind, f"file {raw[kind]!r} not found in {manifest.parent}")

    extra_sites = {}
    for sname, s in raw.get("sites", {}).items():
        bad = set(s) - _SITE_KEYS
        if bad or "body" not in s:
            raise err(f"sites.{sname}", f"needs `body` and optional `pos`, `rpy` (unknown: {sorted(bad)})")
        extra_sites[sname] = SiteSpec(s["body"], tuple(map(float, s.get("pos", (0, 0, 0)))),
                                      tuple(map(float, s.get("rpy", (0, 0, 0)))))

    try:
        xml = _mjcf_text(source_file, kind, tuple(sorted(extra_sites.items())), _file_mtime(source_file))
    except SpecError:
        raise
    except Exception as exc:
        raise err(kind, f"cannot read {source_file.name}: {exc}") from exc
    model = _compile(xml, source_file)

    def names(obj):
        return {mujoco.mj_id2name(model, obj, i) for i in range(_count(model, obj))} - {None}

    bodies, joints, sites = names(mujoco.mjtObj.mjOBJ_BODY), names(mujoco.mjtObj.mjOBJ_JOINT), names(mujoco.mjtObj.mjOBJ_SITE)
    for key, pool in (("base_body", bodies), ("gcp_site", sites), ("tcp_site", sites)):
        if raw[key] not in pool:
            raise err(key, f"{raw[key]!r} is not a {key.split('_')[1]} of {source_file.name} (has: {sorted(pool)})")
    static = tuple(raw.get("static_links", ()))
    for link in static:
        if link not in bodies:
            raise err("static_links", f"unknown body {link!r} (bodies: {sorted(bodies)})")
    axis = np.asarray(raw.get("approach_axis", (0.0, 0.0, 1.0)), dtype=float)
    if axis.shape != (3,) or not np.isfinite(axis).all() or np.linalg.norm(axis) < 1e-9:
        raise err("approach_axis", "must be a non-zero 3-vector")
    axis = axis / np.linalg.norm(axis)
    default_step = float(raw.get("closing_step", 0.02))

    actors = []
    seen = set()
    for i, a in enumerate(raw["actors"]):
        where = f"actors[{i}]"
        bad = set(a) - _ACTOR_KEYS
        if bad:
            raise err(where, f"unknown key(s) {sorted(bad)}; allowed: {sorted(_ACTOR_KEYS)}")
        if "name" not in a or "joints" not in a:
            raise err(where, "needs `name` and `joints`")
        jnames = list(a["joints"])
        dirs = list(a.get("directions", [1] * len(jnames)))
        steps = list(a.get("step", [default_step] * len(jnames)))
        if len(dirs) != len(jnames) or len(steps) != len(jnames):
            raise err(where, "`directions` and `step` need one entry per joint")
        jspecs = []
        for jname, direction, step in zip(jnames, dirs, steps):
            if jname not in joints:
                raise err(f"{where}.joints", f"unknown joint {jname!r} (joints of {source_file.name}: {sorted(joints)})")
            if jname in seen:
                raise err(f"{where}.joints", f"joint {jname!r} appears in two actors")
            seen.add(jname)
            if direction not in (1, -1):
                raise err(f"{where}.directions", f"{direction!r} must be +1 or -1")
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, jname)
            jtype = int(model.jnt_type[jid])
            if jtype not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise err(f"{where}.joints", f"joint {jname!r} must be a hinge or a slide")
            if not model.jnt_limited[jid]:
                raise err(f"{where}.joints", f"joint {jname!r} has no range; closing needs limits")
            if not step > 0:
                raise err(f"{where}.step", f"{step!r} must be positive")
            lo, hi = (float(v) for v in model.jnt_range[jid])
            kind_j = "hinge" if jtype == int(mujoco.mjtJoint.mjJNT_HINGE) else "slide"
            jspecs.append(JointSpec(jname, kind_j, (lo, hi), int(direction), float(step), open_value(lo, hi)))
        actors.append(ActorSpec(str(a["name"]), tuple(jspecs), ()))

    raw_couplings = raw.get("couplings", [])
    if not isinstance(raw_couplings, list):
        raise err("couplings", "must be an array of tables: [[couplings]]")
    uncouple = raw.get("uncouple", [])
    if not (isinstance(uncouple, list) and all(isinstance(n, str) for n in uncouple)):
        raise err("uncouple", "must be a list of joint names")
    couplings = read_couplings(model, raw_couplings, sorted(seen), source_file.name, err, tuple(uncouple))
    check_joint_types(model, source_file.name, err)
    for i, a in enumerate(actors):
        _check_opens_inside(a, f"actors[{i}].directions", err)
    jid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)  # noqa: E731
    actors = [ActorSpec(a.name, a.joints, _moved_links(model, [jid(j.name) for j in a.joints] + [
        jid(c.joint) for c in couplings if c.root in {j.name for j in a.joints}])) for a in actors]
    owners: dict[str, str] = {}
    for a in actors:
        for link in a.links:
            if link in owners:
                raise err("actors", f"link {link!r} is moved by two actors, {owners[link]!r} and {a.name!r}")
            owners[link] = a.name
    actor_links = set(owners)
    check_closed_chains(model, seen | {c.joint for c in couplings}, source_file.name, err)
    check_held_joints(model, seen | {c.joint for c in couplings}, source_file.name, err)
    check_collision_bodies(model, static, actor_links, couplings, sorted(seen), source_file.name, err)
    visual_groups = _visual_groups(model, raw, err)
    collides: dict[str, frozenset[str]] = {link: frozenset(_COLLISION_GROUPS) for link in actor_links}
    for link, groups in raw.get("collision", {}).items():
        if link not in actor_links:
            raise err(f"collision.{link}", f"not a link moved by an actor (actor links: {sorted(actor_links)})")
        bad = set(groups) - _COLLISION_GROUPS
        if bad:
            raise err(f"collision.{link}", f"unknown group(s) {sorted(bad)}; use 'actors' and/or 'static'")
        collides[link] = frozenset(groups)

    preshapes = {}
    jspec_by_name = {j.name: j for a in actors for j in a.joints}
    for pname, p in raw.get("preshapes", {}).items():
        bad = set(p) - _PRESHAPE_KEYS
        if bad:
            raise err(f"preshapes.{pname}", f"unknown key(s) {sorted(bad)}")
        tcp = p.get("tcp_site")
        if tcp is not None and tcp not in sites:
            raise err(f"preshapes.{pname}.tcp_site", f"unknown site {tcp!r} (sites: {sorted(sites)})")
        values = {}
        for jname, v in p.get("joints", {}).items():
            if jname not in jspec_by_name:
                raise err(f"preshapes.{pname}.joints", f"{jname!r} is not an actuated joint")
            lo, hi = jspec_by_name[jname].range
            if not lo - 1e-9 <= float(v) <= hi + 1e-9:
                raise err(f"preshapes.{pname}.joints.{jname}", f"{v} outside the joint range [{lo}, {hi}]")
            values[jname] = float(v)
        preshapes[pname] = Preshape(pname, values, tcp)

    return HandSpec(
        name=str(raw["name"]), folder=manifest.parent, manifest=manifest, source_file=source_file,
        source_kind=kind, base_body=raw["base_body"], gcp_site=raw["gcp_site"], tcp_site=raw["tcp_site"],
        approach_axis=tuple(axis), static_links=static, actors=tuple(actors), link_collides=collides,
        preshapes=preshapes, extra_sites=extra_sites, description=str(raw.get("description", "")),
        power_grasp_center=_vec3(raw, "power_grasp_center", err), protocol=_protocol(raw, err),
        min_quality=_min_quality(raw, err),
        couplings=couplings,
        visual_groups=visual_groups,
        view_direction=_vec3(raw, "view_direction", err) or DEFAULT_VIEW,
    )


def _check_opens_inside(actor: ActorSpec, entry: str, err) -> None:
    """Each joint of `actor` can close from the open hand: one that opens at a limit (0 at an end of its
    range, or the limit nearest 0 of a range that excludes 0) must not close past that limit."""
    for j in actor.joints:
        lo, hi = j.range
        if (j.open == lo and j.direction < 0) or (j.open == hi and j.direction > 0):
            at = "lower" if j.open == lo else "upper"
            excl = "" if lo <= 0 <= hi else ", the limit nearest 0, as the range excludes 0"
            raise err(entry, f"joint {j.name!r} (range [{lo:g}, {hi:g}]) opens at its {at} limit {j.open:g}{excl}, "
                             f"and direction {j.direction:+d} closes out of the range: the joint would never "
                             "move; flip its direction (see docs/hands.md, 'The open hand')")


def _min_quality(raw: dict, err) -> float | None:
    if "min_quality" not in raw:
        return None
    v = raw["min_quality"]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < float("inf"):
        raise err("min_quality", f"{v!r} must be a finite number ≥ 0")
    return float(v)


def _protocol(raw: dict, err) -> str:
    from graspbench.quality import protocol_names

    name = raw.get("protocol", "simox")
    if not isinstance(name, str) or name not in protocol_names():
        raise err("protocol", f"{name!r} is not a quality protocol (known: {', '.join(protocol_names())})")
    return name


def _vec3(raw: dict, key: str, err):
    if key not in raw:
        return None
    v = np.asarray(raw[key], dtype=float)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise err(key, "must be a 3-vector of finite numbers (m)")
    return tuple(float(x) for x in v)


def _count(model: mujoco.MjModel, obj) -> int:
    return {mujoco.mjtObj.mjOBJ_BODY: model.nbody, mujoco.mjtObj.mjOBJ_JOINT: model.njnt,
            mujoco.mjtObj.mjOBJ_SITE: model.nsite}[obj]


def _moved_links(model: mujoco.MjModel, joint_ids: list[int]) -> tuple[str, ...]:
    """Names of bodies with collision geometry that move with any of `joint_ids` (their bodies and
    descendants)."""
    roots = {int(model.jnt_bodyid[j]) for j in joint_ids}
    moved = []
    for b in range(model.nbody):
        c = b
        while c > 0 and c not in roots:
            c = int(model.body_parentid[c])
        if c in roots and collision_geoms(model, b):
            moved.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b))
    return tuple(moved)


def _visual_groups(model: mujoco.MjModel, raw: dict, err) -> tuple[int, ...]:
    """`visual_groups` from the manifest, else the groups of the hand's non-colliding geoms (Menagerie:
    2), else those of its collision geoms (graspbench's own models draw their collision shapes)."""
    if "visual_groups" in raw:
        v = raw["visual_groups"]
        if not isinstance(v, list) or not v or not all(isinstance(g, int) and 0 <= g < 6 for g in v):
            raise err("visual_groups", "must be a non-empty list of geom groups 0..5")
        return tuple(v)
    visual = sorted({int(model.geom_group[g]) for g in range(model.ngeom)
                     if not (model.geom_contype[g] or model.geom_conaffinity[g])})
    return tuple(visual) or tuple(sorted({int(g) for g in model.geom_group}))
