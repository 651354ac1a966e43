"""`ObjectAsset`: a loaded, checked, decomposed object, ready for scenes (`mjcf_model()`) and metrics.

    asset = load_object("bleach")
    model = asset.mjcf_model()        # dm_control.mjcf.RootElement named "bleach", body "object"
    asset.mesh                        # visual trimesh.Trimesh, metres, object frame
    asset.hulls                       # [(vertices (n,3) float64, faces (m,3) int32)], convex, object frame
    asset.center_of_mass, asset.mass, asset.inertia, asset.max_extent

All arrays are in the object frame: the mesh file's own frame (never recentred), in metres.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from graspbench.errors import MeshError
from graspbench.objects.decompose import Decomposition, DecompositionParams, Hull, convexity, decompose
from graspbench.objects.mesh import check_and_repair, load_mesh_file
from graspbench.objects.procedural import make_procedural, procedural_hulls
from graspbench.objects.spec import ObjectSpec


@dataclass
class MassProperties:
    """mass: kg; center_of_mass: (3,) float64, m, object frame; inertia: (3, 3) float64, kg·m², about
    the centre of mass, object-frame axes; volume: m³ of the solid they were computed from;
    basis: "mesh" (the watertight mesh, uniform density) or "hulls" (the hull union, for open meshes)."""

    mass: float
    center_of_mass: np.ndarray
    inertia: np.ndarray
    volume: float
    basis: str


def _mass_properties(spec: ObjectSpec, mesh: trimesh.Trimesh, watertight: bool, hulls: list[Hull]) -> MassProperties:
    if watertight:
        volume = float(mesh.volume)
        com = np.asarray(mesh.center_mass, dtype=np.float64)
        inertia_unit = np.asarray(mesh.moment_inertia, dtype=np.float64) / (float(mesh.density) * volume)
        basis = "mesh"
    else:
        # Open mesh: use the hulls as the solid (overlaps are counted twice; documented approximation).
        vols, coms, inertias = [], [], []
        for v, f in hulls:
            h = trimesh.Trimesh(v, f, process=False)
            vols.append(float(h.volume))
            coms.append(np.asarray(h.center_mass))
            inertias.append(np.asarray(h.moment_inertia) / float(h.density))
        vols_a = np.asarray(vols)
        volume = float(vols_a.sum())
        com = (np.asarray(coms) * vols_a[:, None]).sum(axis=0) / volume
        total = np.zeros((3, 3))
        for vi, ci, ii in zip(vols, coms, inertias):
            d = ci - com
            total += ii + vi * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
        inertia_unit = total / volume
        basis = "hulls"
    mass = spec.mass if spec.mass is not None else float(spec.density) * volume
    inertia = 0.5 * (inertia_unit + inertia_unit.T) * mass
    return MassProperties(mass=float(mass), center_of_mass=com, inertia=inertia, volume=volume, basis=basis)


@dataclass
class ObjectAsset:
    """A loaded object. Build with `load_object`.

    spec: the parsed object.toml.
    mesh: visual mesh (trimesh.Trimesh), metres, object frame; repaired, not recentred, not decimated.
    hulls: collision hulls, list of (vertices (n, 3) float64 m, faces (m, 3) int32), object frame, convex.
    mass_properties: mass (kg), centre of mass (m, object frame), inertia about it (kg·m²).
    mesh_report: what the mesh checks found and repaired (see `graspbench.objects.mesh.check_and_repair`).
    decomposition: how the hulls were obtained (method, cache status, compute time).
    """

    spec: ObjectSpec
    mesh: trimesh.Trimesh
    hulls: list[Hull]
    mass_properties: MassProperties
    mesh_report: dict[str, Any]
    decomposition: Decomposition
    load_seconds: float = 0.0
    _model_assets: dict[str, bytes] = field(default_factory=dict, repr=False)

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def mass(self) -> float:
        """kg"""
        return self.mass_properties.mass

    @property
    def center_of_mass(self) -> np.ndarray:
        """(3,) float64, m, object frame: volume centroid at uniform density."""
        return self.mass_properties.center_of_mass

    @property
    def inertia(self) -> np.ndarray:
        """(3, 3) float64, kg·m², about the centre of mass, object-frame axes."""
        return self.mass_properties.inertia

    @property
    def watertight(self) -> bool:
        return bool(self.mesh_report["watertight"])

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float64, m, object frame: min and max corner of the visual mesh's axis-aligned box."""
        return np.asarray(self.mesh.bounds, dtype=np.float64)

    @property
    def extents(self) -> np.ndarray:
        """(3,) float64, m: sides of the visual mesh's axis-aligned bounding box in the object frame."""
        return np.asarray(self.mesh.extents, dtype=np.float64)

    @property
    def max_extent(self) -> float:
        """Largest AABB side of the collision mesh, m (Simox's L for the Ferrari–Canny torque scale)."""
        v = self.collision_vertices
        return float(np.max(v.max(axis=0) - v.min(axis=0)))

    @cached_property
    def _collision(self) -> tuple[np.ndarray, np.ndarray]:
        vs, fs, off = [], [], 0
        for v, f in self.hulls:
            vs.append(v)
            fs.append(f + off)
            off += len(v)
        return np.concatenate(vs).astype(np.float64), np.concatenate(fs).astype(np.int32)

    @property
    def collision_vertices(self) -> np.ndarray:
        """(n, 3) float64, m, object frame: all hull vertices, hull after hull."""
        return self._collision[0]

    @property
    def collision_faces(self) -> np.ndarray:
        """(m, 3) int32: triangles of all hulls, indexing `collision_vertices`."""
        return self._collision[1]

    @property
    def surface_vertices(self) -> np.ndarray:
        """(V, 3) float64, m, object frame: vertices of the object's repaired surface (visual) mesh —
        what grasp quality is computed on (the object wrench space, Simox's centre and L), so that it
        does not depend on the convex decomposition."""
        return np.asarray(self.mesh.vertices, dtype=np.float64)

    @property
    def surface_faces(self) -> np.ndarray:
        """(F, 3) int64: outward triangles of the repaired surface mesh, indexing `surface_vertices`."""
        return np.asarray(self.mesh.faces, dtype=np.int64)

    @property
    def quality_reference(self) -> np.ndarray:
        """(3,) float64, m, object frame: the torque reference of the classical epsilon — the volume
        centroid of the watertight surface mesh (`center_of_mass`), or, for an open mesh (whose mass
        properties come from the hulls), the area-weighted centroid of its triangles: never the hulls."""
        if self.mass_properties.basis == "mesh":
            return np.asarray(self.center_of_mass, dtype=np.float64)
        tri = self.surface_vertices[self.surface_faces]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        return (tri.mean(axis=1) * area[:, None]).sum(axis=0) / area.sum()

    @property
    def collision_vertex_mean(self) -> np.ndarray:
        """(3,) float64, m, object frame: mean of the collision vertices (Simox's "centre of mass")."""
        return self.collision_vertices.mean(axis=0)

    def hull_meshes(self) -> list[trimesh.Trimesh]:
        """The hulls as trimesh meshes (metres, object frame)."""
        return [trimesh.Trimesh(v, f, process=False) for v, f in self.hulls]

    def volume_error(self) -> float | None:
        """(sum of hull volumes − mesh volume) / mesh volume, or None when the mesh is not watertight."""
        if not self.watertight:
            return None
        mesh_volume = float(self.mesh.volume)
        return sum(float(h.volume) for h in self.hull_meshes()) / mesh_volume - 1.0

    def mjcf_model(self, model_name: str | None = None):
        """A `dm_control.mjcf.RootElement` holding this object; see `graspbench.objects.mjcf.object_mjcf`."""
        from graspbench.objects.mjcf import object_mjcf

        return object_mjcf(self, model_name=model_name)

    def report(self) -> dict[str, Any]:
        """A JSON-serialisable summary: checks, repairs, hull count, volume error, mass properties."""
        hull_vertices = [len(v) for v, _ in self.hulls]
        vol_err = self.volume_error()
        return {
            "name": self.name,
            "set": self.spec.set,
            "paper_name": self.spec.paper_name,
            "source_kind": self.spec.source_kind,
            "source": self.spec.source,
            "license": self.spec.license,
            "object_toml": str(self.spec.path),
            "extents_mm": (self.extents * 1000).round(1).tolist(),
            "mesh": self.mesh_report,
            "hulls": len(self.hulls),
            "hull_vertices_max": max(hull_vertices),
            "hull_vertices_total": int(sum(hull_vertices)),
            "decomposition": {
                "method": self.decomposition.method,
                "cache": self.decomposition.cache,
                "cache_problem": self.decomposition.cache_problem,
                "key": self.decomposition.key,
                "compute_seconds": round(self.decomposition.seconds, 3),
                "convexity": self.decomposition.convexity,
            },
            "volume_error": vol_err,
            "mass_kg": self.mass,
            "mass_from": "mass" if self.spec.mass is not None else "density",
            "mass_basis": self.mass_properties.basis,
            "center_of_mass_m": self.center_of_mass.tolist(),
            "inertia_kgm2": self.inertia.tolist(),
            "max_extent_m": self.max_extent,
            "friction": list(self.spec.friction),
            "load_seconds": round(self.load_seconds, 3),
        }


def build_mesh(spec: ObjectSpec) -> tuple[trimesh.Trimesh, dict[str, Any]]:
    """The visual mesh of `spec` (metres, object frame) and its check report. Raises MeshError/SpecError."""
    if spec.procedural is not None:
        mesh = make_procedural(spec.procedural)
        mesh, report = check_and_repair(mesh, f"{spec.path} [procedural]")
        report["scale"] = 1.0
        report["file"] = None
        if not report["watertight"]:  # a generator bug, not a user error
            raise MeshError(f"{spec.path}: procedural {spec.procedural['shape']} is not watertight")
        return mesh, report
    path = spec.mesh_path
    assert path is not None
    label = f"{path} ({spec.mesh} in {spec.path})" if spec.source_kind == "ycb" else str(path)
    return load_mesh_file(path, scale=spec.scale, label=label, allow_non_manifold=spec.allow_non_manifold)


def load_object(obj: str | Path | ObjectSpec, use_cache: bool = True) -> ObjectAsset:
    """Load, check and decompose an object: a registered name (or Table I alias), a folder, or a spec.

    Raises SpecError (object.toml), MeshError (mesh file) naming the file and the problem.
    """
    from graspbench.objects.registry import resolve_spec

    t0 = time.perf_counter()
    spec = obj if isinstance(obj, ObjectSpec) else resolve_spec(obj)
    mesh, report = build_mesh(spec)
    params = DecompositionParams.from_overrides(dict(spec.decomposition), label=str(spec.path))
    if spec.procedural is not None:
        # The generator knows its convex pieces: exact, instant, no cache needed.
        t1 = time.perf_counter()
        hulls = procedural_hulls(spec.procedural, params.max_hull_vertices)
        dt = time.perf_counter() - t1
        dec = Decomposition(hulls, "procedural", "", dt, dt, "off", convexity(mesh))
    else:
        dec = decompose(mesh, params, label=str(spec.path), use_cache=use_cache)
    mp = _mass_properties(spec, mesh, bool(report["watertight"]), dec.hulls)
    return ObjectAsset(
        spec=spec,
        mesh=mesh,
        hulls=dec.hulls,
        mass_properties=mp,
        mesh_report=report,
        decomposition=dec,
        load_seconds=time.perf_counter() - t0,
    )
