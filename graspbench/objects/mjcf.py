"""The MJCF model of an object, for scenes composed with `dm_control.mjcf` (attach it at a frame).

Layout of the model returned by `object_mjcf(asset)` (names before attachment prefixes):

    <mujoco model="<object name>">
      <default> <default class="visual">  geom: mesh, contype 0, conaffinity 0, group 2, mass 0
                <default class="collision"> geom: mesh, contype 1, conaffinity 1, group 3, friction </default>
      <asset>  mesh "visual" (the original mesh), meshes "hull_000", "hull_001", ... (in-memory STL)
      <worldbody>
        <body name="object">                       (at the identity; no joint: the scene adds one)
          <inertial pos=centre of mass, mass, fullinertia>   (from the mesh, see ObjectAsset)
          <geom name="visual" class="visual" mesh="visual"/>
          <geom name="collision_000" class="collision" mesh="hull_000" mass=.../>  ...

The collision geoms' masses are proportional to their hull volumes and add up to the object's mass,
so the total is right even for a compiler that sets `inertiafromgeom="true"`; with the default
(`auto`) the explicit `<inertial>` (exact for a watertight mesh) is used.
"""

from __future__ import annotations

import io

import numpy as np
import trimesh

VISUAL_GROUP = 2
COLLISION_GROUP = 3
BODY_NAME = "object"


def _stl_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    buf = io.BytesIO()
    trimesh.Trimesh(vertices, faces, process=False).export(buf, file_type="stl")
    return buf.getvalue()


def object_mjcf(asset, model_name: str | None = None, rgba=(0.75, 0.6, 0.45, 1.0)):
    """Build the object's `dm_control.mjcf.RootElement` (see the module docstring for its layout).

    asset: a `graspbench.objects.asset.ObjectAsset` (this module does not import it: the asset module
    calls this one, `ObjectAsset.mjcf_model`), read for `name`, `spec.friction`, `mesh` (object frame,
    m), `hulls` (list of `(V (n, 3) m, F (k, 3))`), `mass` (kg), `center_of_mass` `(3,)` m,
    `inertia` `(3, 3)` kg·m² about the centre of mass, and `_model_assets` (its STL byte cache).

    Compiles alone: `mujoco.MjModel.from_xml_string(model.to_xml_string(), model.get_assets())`.
    """
    from dm_control import mjcf

    name = model_name or asset.name
    model = mjcf.RootElement(model=name)

    visual = model.default.add("default", dclass="visual")
    visual.geom.set_attributes(type="mesh", contype=0, conaffinity=0, group=VISUAL_GROUP, mass=0)
    collision = model.default.add("default", dclass="collision")
    collision.geom.set_attributes(
        type="mesh", contype=1, conaffinity=1, group=COLLISION_GROUP, friction=list(asset.spec.friction)
    )

    cache = asset._model_assets
    if "visual" not in cache:
        cache["visual"] = _stl_bytes(asset.mesh.vertices, asset.mesh.faces)
        for i, (v, f) in enumerate(asset.hulls):
            cache[f"hull_{i:03d}"] = _stl_bytes(v, f)
    # The visual mesh may be open: "shell" inertia never fails on it (it carries no mass anyway).
    model.asset.add("mesh", name="visual", file=mjcf.Asset(cache["visual"], ".stl"), inertia="shell")
    for i in range(len(asset.hulls)):
        model.asset.add("mesh", name=f"hull_{i:03d}", file=mjcf.Asset(cache[f"hull_{i:03d}"], ".stl"))

    body = model.worldbody.add("body", name=BODY_NAME)
    I = asset.inertia
    body.add(
        "inertial",
        pos=asset.center_of_mass.tolist(),
        mass=asset.mass,
        fullinertia=[I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]],
    )
    body.add("geom", name="visual", dclass="visual", mesh="visual", rgba=list(rgba))
    volumes = np.array([abs(trimesh.Trimesh(v, f, process=False).volume) for v, f in asset.hulls])
    masses = asset.mass * volumes / volumes.sum()
    for i, m in enumerate(masses):
        body.add(
            "geom",
            name=f"collision_{i:03d}",
            dclass="collision",
            mesh=f"hull_{i:03d}",
            mass=float(m),
            rgba=[0.3, 0.5, 0.9, 0.5],
        )
    return model
