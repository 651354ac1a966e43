"""Joint couplings: joints that follow another joint while a hand closes.

A coupling says `y = y0 + sum_k c_k·(x - x0)^k` (MuJoCo's `<equality><joint polycoef>` convention;
`x0`, `y0` the joints' reference values), clamped to the follower's range. They come from three
places, in this order (`read_couplings`):

1. the MJCF's active `<equality><joint joint1 joint2 polycoef>` (a URDF's `<mimic>` is converted to
   one, `graspbench.hands.urdf`): joint1 follows joint2 — unless the
   manifest's `uncouple` names one of its joints (a self-centring gripper whose mirrored fingers are
   closed as independent actors, each until its own contact);
2. the MJCF's actuated fixed tendons (`<tendon><fixed>` driven by an actuator) with one member that
   an actor drives and members no actor drives: each such member follows with the coefficient ratio,
   an equal share of the tendon length (`c_k·q_k = c_d·q_d`; the Shadow Hand's J1/J2);
3. `[[couplings]]` in `hand.toml`, for closed chains the MJCF states only as `<connect>`/`<weld>`
   equalities (the Robotiq 2F-85's four-bar linkages), fitted by the hand's author.

`follow` and `apply_followers` are compiled with numba and called both by the reference closing loop
(through `HandScene.set_joints` and `graspbench.sim.closing`) and by the closing engine's kernel, so
both compute the very same follower values, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numba import njit


@dataclass(frozen=True)
class CouplingSpec:
    """A joint that follows another: `y = y0 + sum_k polycoef[k]·(x - x0)^k`, clamped to `range`.

    `joint` (follower) and `driver` are joint names (the driver is an actor joint or an earlier
    coupling's joint); `y0`, `x0` their reference values (MuJoCo's qpos0); `range` the follower's
    limits (rad or m); `root` the actor joint at the start of the chain; `gain` a bound on
    |dy/d root| over the driver's range (chained through earlier couplings), for the closing engine's
    distance bounds; `origin` where it was declared (for messages)."""

    joint: str
    driver: str
    polycoef: tuple[float, float, float, float, float]
    y0: float
    x0: float
    range: tuple[float, float]
    root: str
    gain: float
    origin: str


@njit(cache=True)
def follow(c0, c1, c2, c3, c4, y0, x0, lo, hi, x):
    """The coupled joint's value for driver value `x` (Horner's rule, then clamped to [lo, hi])."""
    dx = x - x0
    y = y0 + (c0 + dx * (c1 + dx * (c2 + dx * (c3 + dx * c4))))
    if y < lo:
        return lo
    if y > hi:
        return hi
    return y


@njit(cache=True)
def apply_followers(qpos, fol_i, fol_f, start, stop):
    """Write followers `start..stop-1` into `qpos (nq,)`: `fol_i (F, 2)` [follower qpos address,
    driver qpos address], `fol_f (F, 9)` [c0..c4, y0, x0, lo, hi]; drivers before their followers."""
    for t in range(start, stop):
        qpos[fol_i[t, 0]] = follow(fol_f[t, 0], fol_f[t, 1], fol_f[t, 2], fol_f[t, 3], fol_f[t, 4],
                                   fol_f[t, 5], fol_f[t, 6], fol_f[t, 7], fol_f[t, 8], qpos[fol_i[t, 1]])


def follow_value(c: CouplingSpec, x: float) -> float:
    """The follower's value for driver value `x` (a Python float through the compiled `follow`)."""
    a = c.polycoef
    return float(follow(a[0], a[1], a[2], a[3], a[4], c.y0, c.x0, c.range[0], c.range[1], float(x)))


def gain_bound(polycoef, x0: float, lo: float, hi: float) -> float:
    """An upper bound on |dy/dx| of the polynomial over x in [lo, hi] (exact maximum of the derivative's
    magnitude: end points and the derivative's critical points), widened by 1e-9 relative."""
    c = np.asarray(polycoef, dtype=float)
    d1 = np.array([c[1], 2 * c[2], 3 * c[3], 4 * c[4]])  # dy/dx in powers of dx
    d2 = np.array([d1[1], 2 * d1[2], 3 * d1[3]])
    cands = [lo - x0, hi - x0]
    nz = np.flatnonzero(np.abs(d2) > 0)
    if nz.size:
        roots = np.roots(d2[: nz.max() + 1][::-1])
        cands += [float(r.real) for r in roots if abs(r.imag) < 1e-12 and lo - x0 <= r.real <= hi - x0]
    best = max(abs(float(np.polyval(d1[::-1], t))) for t in cands)
    return best * (1 + 1e-9) + 1e-12


def read_couplings(model: mujoco.MjModel, manifest_entries: list, actor_joints: list[str], where: str, err,
                   uncouple: tuple[str, ...] = ()):
    """Every coupling of the hand, drivers before followers (see the module docstring).

    `actor_joints`: the joints the actors drive; `where`: the model file's name for messages; `err(entry,
    message)` makes the `SpecError`; `uncouple`: joints whose MJCF `<equality joint>` is not a coupling
    for closing (each must be in one). Returns a tuple of `CouplingSpec`."""
    J = mujoco.mjtObj.mjOBJ_JOINT
    jname = lambda j: mujoco.mj_id2name(model, J, j)  # noqa: E731
    actors = set(actor_joints)
    raw: dict[str, tuple[str, tuple, str]] = {}  # follower -> (driver, polycoef, origin)

    def add(follower: str, driver: str, coef, origin: str, entry: str):
        if follower in actors:
            raise err(entry, f"joint {follower!r} is driven by an actor but {origin} couples it to {driver!r}: "
                             "list only the driver in `actors` (the coupled joint follows it)")
        if follower in raw:
            raise err(entry, f"joint {follower!r} is coupled twice: by {raw[follower][2]} and by {origin}")
        raw[follower] = (driver, tuple(float(x) for x in coef), origin)

    joint_eqs = [e for e in range(model.neq)
                 if int(model.eq_type[e]) == int(mujoco.mjtEq.mjEQ_JOINT) and model.eq_active0[e]]
    in_eqs = {jname(int(j)) for e in joint_eqs for j in (model.eq_obj1id[e], model.eq_obj2id[e]) if j >= 0}
    for n in uncouple:
        if n not in in_eqs:
            raise err("uncouple", f"joint {n!r} is in no active <equality joint> of {where}: nothing to uncouple")
    for e in joint_eqs:
        j1, j2 = int(model.eq_obj1id[e]), int(model.eq_obj2id[e])
        if {jname(j1), jname(j2) if j2 >= 0 else None} & set(uncouple):
            continue
        coef = np.array(model.eq_data[e, :5], dtype=float)
        ename = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_EQUALITY, e)
        named = f" name={ename!r}" if ename else ""  # a converted URDF <mimic>: name='mimic_<joint>'
        origin = f"{where} <equality joint{named} joint1={jname(j1)!r} joint2={jname(j2) if j2 >= 0 else None!r}>"
        if j2 < 0:
            raise err("couplings", f"{origin} fixes a joint to a constant: not supported, remove it")
        a, b = jname(j1), jname(j2)
        if a in actors and b not in actors and not coef[2:].any() and coef[1] != 0:
            # the actor drives joint1: joint2 follows the inverted (linear) relation
            add(b, a, [-coef[0] / coef[1], 1.0 / coef[1], 0, 0, 0], origin + " (inverted)", "couplings")
        else:
            add(a, b, coef, origin, "couplings")

    actuated_tendons = {int(model.actuator_trnid[i, 0]) for i in range(model.nu)
                        if int(model.actuator_trntype[i]) == int(mujoco.mjtTrn.mjTRN_TENDON)}
    actuated_joints = {jname(int(model.actuator_trnid[i, 0])) for i in range(model.nu)
                       if int(model.actuator_trntype[i]) == int(mujoco.mjtTrn.mjTRN_JOINT)}
    for t in sorted(actuated_tendons):
        adr, num = int(model.tendon_adr[t]), int(model.tendon_num[t])
        if any(int(model.wrap_type[w]) != int(mujoco.mjtWrap.mjWRAP_JOINT) for w in range(adr, adr + num)):
            continue  # a spatial tendon: not a joint coupling
        members = [(jname(int(model.wrap_objid[w])), float(model.wrap_prm[w])) for w in range(adr, adr + num)]
        drivers = [(n, c) for n, c in members if n in actors]
        if len(drivers) != 1:
            continue
        dname, dcoef = drivers[0]
        tname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_TENDON, t) or f"tendon {t}"
        for n, c in members:
            if n == dname or n in raw or n in actuated_joints or c == 0:
                continue
            add(n, dname, [0.0, dcoef / c, 0, 0, 0], f"{where} actuated fixed tendon {tname!r}", "couplings")

    joints = {jname(j) for j in range(model.njnt)}
    for i, c in enumerate(manifest_entries):
        entry = f"couplings[{i}]"
        bad = set(c) - {"joint", "driver", "polycoef"}
        if bad or "joint" not in c or "driver" not in c or "polycoef" not in c:
            raise err(entry, f"needs `joint`, `driver`, `polycoef` (unknown keys: {sorted(bad)})")
        for key in ("joint", "driver"):
            if c[key] not in joints:
                raise err(f"{entry}.{key}", f"unknown joint {c[key]!r} (joints of {where}: {sorted(joints - {None})})")
        coef = list(c["polycoef"])
        if not 1 <= len(coef) <= 5 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in coef):
            raise err(f"{entry}.polycoef", "needs 1 to 5 finite numbers (c0 + c1·dx + ... + c4·dx^4)")
        add(c["joint"], c["driver"], coef + [0.0] * (5 - len(coef)), f"hand.toml {entry}", entry)

    # order: drivers first; every chain must end at an actor joint
    out, done = [], {}
    jid = lambda n: mujoco.mj_name2id(model, J, n)  # noqa: E731

    def resolve(follower: str, stack: tuple) -> tuple[str, float]:
        if follower in done:
            return done[follower]
        driver, coef, origin = raw[follower]
        if follower in stack:
            raise err("couplings", f"couplings form a cycle: {' -> '.join(stack + (follower,))}")
        fj, dj = jid(follower), jid(driver)
        for n, j in ((follower, fj), (driver, dj)):
            if int(model.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise err("couplings", f"{origin}: joint {n!r} must be a hinge or a slide")
        if not model.jnt_limited[fj]:
            raise err("couplings", f"{origin}: coupled joint {follower!r} has no range; couplings clamp to it")
        if driver in actors:
            root, g_driver = driver, 1.0
        elif driver in raw:
            root, g_driver = resolve(driver, stack + (follower,))
        else:
            raise err("couplings", f"{origin}: driver {driver!r} of {follower!r} is neither an actor joint nor "
                                   f"coupled to one (actor joints: {sorted(actors)})")
        lo_d, hi_d = (float(v) for v in model.jnt_range[dj])
        if not model.jnt_limited[dj]:
            raise err("couplings", f"{origin}: driver {driver!r} has no range")
        x0, y0 = float(model.qpos0[model.jnt_qposadr[dj]]), float(model.qpos0[model.jnt_qposadr[fj]])
        gain = g_driver * gain_bound(coef, x0, lo_d, hi_d)
        lo, hi = (float(v) for v in model.jnt_range[fj])
        out.append(CouplingSpec(follower, driver, coef, y0, x0, (lo, hi), root, gain, origin))
        done[follower] = (root, gain)
        return done[follower]

    for follower in raw:
        resolve(follower, ())
    return tuple(out)
