"""Load-time checks of a hand model, each raising a `SpecError` that names the file, the entry and
the bodies, geoms or joints at fault (called by `graspbench.hands.spec.load_hand`):

- only hinge and slide joints (the scene places the hand with its own free joint);
- no collision geometry directly in `<worldbody>`;
- every body with collision geometry is a static link or moved by an actor (or a coupled joint), and
  no static link is moved;
- a joint that nothing moves while closing holds its reference value (MuJoCo's qpos0: the MJCF's
  `ref`, 0 by default), which must lie in its range;
- every `<connect>`/`<weld>` equality that closes a chain through moving joints has all of them
  driven or coupled.

`err(entry, message)` is the manifest's error factory (`SpecError(f"{manifest}: {entry}: {message}")`).
"""

from __future__ import annotations

import mujoco


def collision_geoms(model: mujoco.MjModel, b: int) -> list[int]:
    """Geoms of body `b` that take part in collisions (contype or conaffinity set)."""
    return [g for g in range(model.body_geomadr[b], model.body_geomadr[b] + model.body_geomnum[b])
            if model.geom_contype[g] or model.geom_conaffinity[g]]


_JOINT_TYPE_NAMES = {int(mujoco.mjtJoint.mjJNT_FREE): "free", int(mujoco.mjtJoint.mjJNT_BALL): "ball",
                     int(mujoco.mjtJoint.mjJNT_SLIDE): "slide", int(mujoco.mjtJoint.mjJNT_HINGE): "hinge"}


def check_joint_types(model: mujoco.MjModel, where: str, err) -> None:
    """Hands have hinge and slide joints only: the scene places the hand by its own free joint."""
    for j in range(model.njnt):
        kind = int(model.jnt_type[j])
        if kind in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            continue
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or "(unnamed)"
        body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.jnt_bodyid[j]))
        hint = ("graspbench places the hand with its own free joint: remove it from the model"
                if kind == int(mujoco.mjtJoint.mjJNT_FREE) else "only hinge and slide joints are supported")
        raise err(where, f"joint {name} of body {body!r} is a {_JOINT_TYPE_NAMES.get(kind, kind)} joint; {hint}")


def check_collision_bodies(model, static, actor_links, couplings, actor_joints, where, err) -> None:
    """Every body with collision geometry is a static link or moved by an actor (or a coupled joint);
    a static link is not moved by an actor."""
    B = mujoco.mjtObj.mjOBJ_BODY
    for link in static:
        if link in actor_links:
            raise err("static_links", f"{link!r} is moved by an actor, so it is not static")
    world = collision_geoms(model, 0)
    if world:
        raise err(where, f"geoms {[_geom_label(model, g) for g in world]} sit directly in <worldbody>: put "
                         "them in a body (the base body) so that they move with the hand")
    for b in range(1, model.nbody):
        name = mujoco.mj_id2name(model, B, b)
        geoms = collision_geoms(model, b)
        if not geoms or name in static or name in actor_links:
            continue
        gnames = [_geom_label(model, g) for g in geoms]
        above = []
        c = b
        while c > 0:
            above += [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
                      for j in range(model.body_jntadr[c], model.body_jntadr[c] + model.body_jntnum[c])]
            c = int(model.body_parentid[c])
        why = (f"it hangs on joint(s) {above} that no actor drives" if above else "it has no joint")
        raise err("static_links", f"body {name!r} of {where} has collision geometry (geoms {gnames}) but is "
                                  f"neither a static link nor moved by an actor ({why}): add it to "
                                  "`static_links`, or drive (or couple) its joint")


def _geom_label(model, g: int) -> str:
    """A geom's name, or for an unnamed one its type and place in its body ("box #2 of its body")."""
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
    if name and not name.startswith("//unnamed"):
        return name
    kind = mujoco.mjtGeom(int(model.geom_type[g])).name.removeprefix("mjGEOM_").lower()
    return f"unnamed {kind} #{g - int(model.body_geomadr[model.geom_bodyid[g]])} of its body"


def check_closed_chains(model, moving: set[str], where: str, err) -> None:
    """A `<connect>`/`<weld>` equality between two bodies closes a kinematic chain: every joint on it
    that moves while closing must be an actor joint or coupled (closing moves joints, not constraints)."""
    B, J = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_JOINT
    for e in range(model.neq):
        if int(model.eq_type[e]) not in (int(mujoco.mjtEq.mjEQ_CONNECT), int(mujoco.mjtEq.mjEQ_WELD)) or not model.eq_active0[e]:
            continue
        b1, b2 = int(model.eq_obj1id[e]), int(model.eq_obj2id[e])

        def chain(b):
            out = []
            while b > 0:
                out.append(b)
                b = int(model.body_parentid[b])
            return out

        c1, c2 = chain(b1), chain(b2)
        path = set(c1) ^ set(c2)
        joints = [mujoco.mj_id2name(model, J, j) for b in path
                  for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b])]
        if any(j in moving for j in joints):
            free = sorted(j for j in joints if j not in moving)
            if free:
                kind = "connect" if model.eq_type[e] == mujoco.mjtEq.mjEQ_CONNECT else "weld"
                raise err("couplings", f"{where}: <{kind} body1={mujoco.mj_id2name(model, B, b1)!r} "
                                       f"body2={mujoco.mj_id2name(model, B, b2)!r}> closes a chain through "
                                       f"joints {free} that neither an actor nor a coupling moves: declare "
                                       "them under [[couplings]] (see docs/hands.md)")


def check_held_joints(model, moving: set[str], where: str, err) -> None:
    """A limited joint that neither an actor nor a coupling moves holds its reference value qpos0 while
    closing; one outside the joint's range would put its links where the model says they cannot be."""
    J = mujoco.mjtObj.mjOBJ_JOINT
    for j in range(model.njnt):
        name = mujoco.mj_id2name(model, J, j)
        if name in moving or not model.jnt_limited[j]:
            continue
        if int(model.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            continue
        lo, hi = (float(v) for v in model.jnt_range[j])
        q0 = float(model.qpos0[model.jnt_qposadr[j]])
        if not lo <= q0 <= hi:
            body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.jnt_bodyid[j]))
            raise err(where, f"joint {name!r} of body {body!r} is moved by no actor or coupling, so it holds "
                             f"its reference value {q0:g}, outside its range [{lo:g}, {hi:g}]: drive it in an "
                             "actor (it then opens at the limit nearest 0), couple it, or give it a `ref` in "
                             "its range")
