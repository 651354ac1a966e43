"""URDF hands: read with yourdfpy, turned into the MJCF that scenes attach.

Supported: revolute, prismatic, continuous (as unlimited hinge) and fixed joints; box, cylinder, sphere
and mesh collision geometry (the collision elements are the geometry; visual elements are ignored, as
the hand's collision shapes are drawn). The URDF's root link becomes the MJCF's root body, so the hand
manifest's `base_body` is the root link's name. A `<mimic joint multiplier offset>` becomes an
`<equality joint>`, hence a coupling (the mimicking joint follows its leader; docs/hands.md). Mesh files
keep the URDF's relative paths (the model directory is the URDF's folder), so the converted text, and
the hand's content hash, do not depend on where the folder lies.
"""

from __future__ import annotations

import os
import posixpath
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from graspbench.errors import SpecError
from graspbench.transforms import quat_wxyz_from_matrix


def _fmt(v) -> str:
    return " ".join(f"{round(float(x), 9):.9g}" for x in np.atleast_1d(v))


def _mesh_path(filename: str) -> str:
    """The mesh path as the MJCF names it: the URDF's own (relative to the URDF's folder, which is the
    model directory the MJCF is compiled with), normalised with forward slashes. Never made absolute:
    the converted text is part of the hand's content hash, which must not depend on where the
    checkout lies."""
    return posixpath.normpath(str(filename).replace(os.sep, "/"))


def _mimic_equality(path: Path, joint, joints: dict) -> ET.Element:
    """`<mimic joint=L multiplier=m offset=o>` on joint J (q_J = m·q_L + o) as MuJoCo's
    `<equality><joint joint1=J joint2=L polycoef="o m 0 0 0">` (both reference values are 0 in the
    converted model), which `graspbench.hands.couplings.read_couplings` makes a coupling: J follows L."""
    mimic = joint.mimic
    leader = joints.get(mimic.joint)
    where = f"{path}: joint {joint.name!r}: <mimic joint={mimic.joint!r}>"
    if leader is None:
        raise SpecError(f"{where}: no such joint (joints: {sorted(joints)})")
    for j in (joint, leader):
        if j.type not in ("revolute", "prismatic", "continuous"):
            raise SpecError(f"{where}: joint {j.name!r} is {j.type!r}; a mimic couples two moving joints")
    m = 1.0 if mimic.multiplier is None else float(mimic.multiplier)
    o = 0.0 if mimic.offset is None else float(mimic.offset)
    return ET.Element("joint", name=f"mimic_{joint.name}", joint1=joint.name, joint2=leader.name,
                      polycoef=_fmt([o, m, 0.0, 0.0, 0.0]))


def urdf_to_mjcf(path: str | Path) -> str:
    """Convert the URDF at `path` to MJCF text (model name = the URDF robot name)."""
    import yourdfpy

    path = Path(path)
    try:
        robot = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False,
                                   build_collision_scene_graph=False, load_collision_meshes=False)
    except Exception as exc:
        raise SpecError(f"{path}: cannot read URDF: {exc}") from exc
    urdf = robot.robot
    links = {link.name: link for link in urdf.links}
    children: dict[str, list] = {}
    child_links = set()
    for joint in urdf.joints:
        if joint.parent not in links or joint.child not in links:
            raise SpecError(f"{path}: joint {joint.name!r} connects unknown links {joint.parent!r} → {joint.child!r}")
        children.setdefault(joint.parent, []).append(joint)
        child_links.add(joint.child)
    roots = [name for name in links if name not in child_links]
    if len(roots) != 1:
        raise SpecError(f"{path}: a hand URDF needs exactly one root link, found {roots}")

    root = ET.Element("mujoco", model=urdf.name)
    ET.SubElement(root, "compiler", angle="radian")
    asset = ET.SubElement(root, "asset")
    world = ET.SubElement(root, "worldbody")

    def add_geoms(body: ET.Element, link) -> None:
        for i, col in enumerate(link.collisions):
            attrs = {"name": f"{link.name}_{i}" if len(link.collisions) > 1 else link.name, "group": "1",
                     "contype": "1", "conaffinity": "1", "rgba": "0.6 0.6 0.65 1"}
            T = col.origin if col.origin is not None else np.eye(4)
            attrs["pos"] = _fmt(T[:3, 3])
            attrs["quat"] = _fmt(quat_wxyz_from_matrix(T[:3, :3]))
            g = col.geometry
            if g.box is not None:
                # a box becomes the hull of its corners (MuJoCo's mesh collider reports exact distances)
                half = np.asarray(g.box.size, dtype=float) / 2
                corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
                ET.SubElement(asset, "mesh", name=attrs["name"], vertex=_fmt(corners.ravel()))
                attrs.update(type="mesh", mesh=attrs["name"])
            elif g.cylinder is not None:
                attrs.update(type="cylinder", size=_fmt([g.cylinder.radius, g.cylinder.length / 2]))
            elif g.sphere is not None:
                attrs.update(type="sphere", size=_fmt([g.sphere.radius]))
            elif g.mesh is not None:
                if not (path.parent / g.mesh.filename).is_file():
                    raise SpecError(f"{path}: link {link.name!r}: mesh file {g.mesh.filename!r} not found")
                scale = g.mesh.scale if g.mesh.scale is not None else [1, 1, 1]
                ET.SubElement(asset, "mesh", name=attrs["name"], file=_mesh_path(g.mesh.filename),
                              scale=_fmt(np.broadcast_to(scale, 3)))
                attrs.update(type="mesh", mesh=attrs["name"])
            else:
                raise SpecError(f"{path}: link {link.name!r}: unsupported collision geometry")
            ET.SubElement(body, "geom", **attrs)
        if link.inertial is not None and link.inertial.mass:
            T = link.inertial.origin if link.inertial.origin is not None else np.eye(4)
            inertia = link.inertial.inertia if link.inertial.inertia is not None else np.eye(3) * 1e-5
            ET.SubElement(body, "inertial", pos=_fmt(T[:3, 3]), mass=_fmt(link.inertial.mass),
                          diaginertia=_fmt(np.maximum(np.diag(inertia), 1e-9)))

    def add_link(parent_el: ET.Element, name: str, T=None, joint=None) -> None:
        attrs = {"name": name}
        if T is not None:
            attrs["pos"] = _fmt(T[:3, 3])
            attrs["quat"] = _fmt(quat_wxyz_from_matrix(T[:3, :3]))
        body = ET.SubElement(parent_el, "body", **attrs)
        if joint is not None and joint.type != "fixed":
            jattrs = {"name": joint.name, "axis": _fmt(joint.axis if joint.axis is not None else [1, 0, 0])}
            if joint.type in ("revolute", "continuous"):
                jattrs["type"] = "hinge"
            elif joint.type == "prismatic":
                jattrs["type"] = "slide"
            else:
                raise SpecError(f"{path}: joint {joint.name!r}: unsupported type {joint.type!r}")
            if joint.type != "continuous":
                if joint.limit is None or joint.limit.lower is None or joint.limit.upper is None:
                    raise SpecError(f"{path}: joint {joint.name!r} needs <limit lower upper>")
                jattrs.update(limited="true", range=_fmt([joint.limit.lower, joint.limit.upper]))
            ET.SubElement(body, "joint", **jattrs)
        add_geoms(body, links[name])
        for j in children.get(name, []):
            add_link(body, j.child, j.origin if j.origin is not None else np.eye(4), j)

    add_link(world, roots[0])
    mimics = [j for j in urdf.joints if j.mimic is not None]
    if mimics:
        equality = ET.SubElement(root, "equality")
        for j in mimics:
            equality.append(_mimic_equality(path, j, {jj.name: jj for jj in urdf.joints}))
    tree = ET.ElementTree(root)
    ET.indent(tree, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"
