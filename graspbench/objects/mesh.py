"""Mesh loading and checks: units, empty/corrupt/degenerate meshes, manifoldness, watertightness.

`load_mesh_file` reads anything trimesh reads (STL, OBJ, PLY, OFF, GLB, ...), applies the scale and
runs `check_and_repair`. The mesh frame is kept as given (never recentred): grasp poses, centres of mass
and hulls are all expressed in it.

What is repaired (each recorded in the report's `repairs`): duplicate vertices merged, degenerate and
duplicate faces removed, stray components of fewer than four faces removed (scanned meshes carry
zero-volume slivers that make them non-manifold), inconsistent winding and inward normals fixed, small
holes filled. What cannot be repaired is recorded in `problems`: a mesh that is still open (not
watertight) is flagged but still decomposed; a mesh that is still non-manifold (an edge shared by more
than two faces) is an error unless the object allows it (`allow_non_manifold = true`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from graspbench.errors import MeshError

# Largest side of a graspable object, metres: outside this range without an explicit scale, the file is
# almost certainly in other units.
MIN_EXTENT_M = 0.005
MAX_EXTENT_M = 1.0
# Sides shorter than this (metres) make a mesh flat, i.e. degenerate.
FLAT_EXTENT_M = 1e-4

_UNITS = [(0.001, "millimetres"), (0.01, "centimetres"), (0.0254, "inches"), (0.1, "decimetres")]


def suggest_scale(largest_side: float, how: str = "set scale = {} in object.toml") -> str:
    """A hint naming the likely unit of a mesh whose largest side is `largest_side` (in file units).

    Among the common units that make the object 2 cm .. 50 cm long, the one giving a size nearest
    10 cm (in log scale) is named first; a second plausible one is named after it. `how`: how the
    reader sets the scale, "{}" the value (`objects add` says "pass --scale {}").
    """
    import math

    fits = [(abs(math.log(largest_side * f / 0.1)), f, unit) for f, unit in _UNITS if 0.02 <= largest_side * f <= 0.5]
    fits.sort()
    if fits:
        hint = f"looks like {fits[0][2]}: {how.format(fits[0][1])}"
        if len(fits) > 1:
            hint += f" (or {fits[1][2]}: {how.format(fits[1][1])})"
        return hint
    where = how.format("S")
    if largest_side < MIN_EXTENT_M:
        return f"if the file is in metres it is too small to grasp; otherwise {where} (S: metres per file unit)"
    return f"{where} (S: metres per file unit)"


def read_mesh(path: str | Path) -> trimesh.Trimesh:
    """Read one mesh file into a single `trimesh.Trimesh` (all parts concatenated), without repairs.

    Raises MeshError naming `path` if it is missing, empty, unreadable or holds no triangles.
    """
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"{path}: mesh file not found")
    if path.stat().st_size == 0:
        raise MeshError(f"{path}: mesh file is empty (0 bytes)")
    try:
        loaded = trimesh.load(path, force="mesh", process=True, skip_materials=True)
    except Exception as exc:  # trimesh raises many types on corrupt input
        raise MeshError(f"{path}: cannot read mesh ({type(exc).__name__}: {exc})") from exc
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)] if loaded.geometry else []
        loaded = trimesh.util.concatenate(geoms) if geoms else None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0 or len(loaded.vertices) == 0:
        raise MeshError(f"{path}: no triangles in the file (empty or corrupt mesh)")
    if not np.all(np.isfinite(loaded.vertices)):
        raise MeshError(f"{path}: vertices contain NaN or infinite coordinates (corrupt mesh)")
    return loaded


def check_units(mesh: trimesh.Trimesh, scale: float | None, label: str) -> float:
    """Apply the unit check and return the scale to use (metres per file unit).

    `mesh` is in file units. Without an explicit `scale`, a largest side outside
    [MIN_EXTENT_M, MAX_EXTENT_M] is a MeshError suggesting the likely scale.
    """
    largest = float(np.max(mesh.extents))
    if scale is None:
        if not MIN_EXTENT_M <= largest <= MAX_EXTENT_M:
            raise MeshError(
                f"{label}: largest side is {largest:g} file units, outside {MIN_EXTENT_M * 1000:g} mm .. "
                f"{MAX_EXTENT_M:g} m if the file is in metres; {suggest_scale(largest)}"
            )
        return 1.0
    return float(scale)


def _edge_face_counts(mesh: trimesh.Trimesh) -> np.ndarray:
    """How many faces share each unique undirected edge: (n_edges,) int."""
    if len(mesh.faces) == 0:
        return np.zeros(0, dtype=int)
    _, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    return counts


def check_and_repair(
    mesh: trimesh.Trimesh, label: str, allow_non_manifold: bool = False
) -> tuple[trimesh.Trimesh, dict[str, Any]]:
    """Repair what trimesh can and check the rest. `mesh` is in metres; it is modified in place.

    Returns (mesh, report) with report keys: repairs (list of str), problems (list of str),
    watertight, winding_consistent, non_manifold_edges, boundary_edges, components, n_vertices,
    n_faces, volume_m3 (None if not watertight), extents_m.
    Raises MeshError naming `label` for a degenerate (flat, zero-area, zero-volume) or, unless
    `allow_non_manifold`, non-manifold mesh.
    """
    repairs: list[str] = []
    problems: list[str] = []

    n_v = len(mesh.vertices)
    mesh.merge_vertices()
    if len(mesh.vertices) < n_v:
        repairs.append(f"merged {n_v - len(mesh.vertices)} duplicate vertices")
    keep = mesh.nondegenerate_faces(height=1e-12)
    if not keep.all():
        repairs.append(f"removed {int((~keep).sum())} degenerate faces")
        mesh.update_faces(keep)
    unique = mesh.unique_faces()
    if len(unique) < len(mesh.faces):
        repairs.append(f"removed {len(mesh.faces) - len(unique)} duplicate faces")
        mesh.update_faces(unique)
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise MeshError(f"{label}: degenerate mesh (every face has zero area)")

    # Stray components: fewer than 4 faces cannot enclose volume (scan slivers, lone triangles).
    comps = trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(mesh.faces)), min_len=1)
    small = [c for c in comps if len(c) < 4]
    if small and len(small) < len(comps):
        drop = np.concatenate(small)
        keep = np.ones(len(mesh.faces), dtype=bool)
        keep[drop] = False
        mesh.update_faces(keep)
        mesh.remove_unreferenced_vertices()
        repairs.append(f"removed {len(small)} stray components ({len(drop)} faces)")

    faces_before = mesh.faces.copy()
    trimesh.repair.fix_normals(mesh, multibody=True)
    if faces_before.shape != mesh.faces.shape or not np.array_equal(faces_before, mesh.faces):
        repairs.append("fixed face winding / normal direction")

    counts = _edge_face_counts(mesh)
    boundary = int((counts == 1).sum())
    if boundary:
        trimesh.repair.fill_holes(mesh)
        counts = _edge_face_counts(mesh)
        filled = boundary - int((counts == 1).sum())
        if filled > 0:
            repairs.append(f"filled holes ({filled} of {boundary} open edges closed)")
            trimesh.repair.fix_normals(mesh, multibody=True)
            counts = _edge_face_counts(mesh)
    boundary = int((counts == 1).sum())
    non_manifold = int((counts > 2).sum())

    extents = np.asarray(mesh.extents, dtype=np.float64)
    if float(extents.min()) < FLAT_EXTENT_M:
        raise MeshError(
            f"{label}: degenerate mesh, flat (extents {np.round(extents * 1000, 3).tolist()} mm; "
            f"thinnest side under {FLAT_EXTENT_M * 1000:g} mm)"
        )
    if float(mesh.area) <= 0:
        raise MeshError(f"{label}: degenerate mesh (zero surface area)")

    if non_manifold:
        where = _first_bad_edge(mesh)
        msg = f"non-manifold mesh: {non_manifold} edges shared by more than two faces (first near {where} mm)"
        if not allow_non_manifold:
            raise MeshError(
                f"{label}: {msg}; repair it in a mesh editor, or set allow_non_manifold = true in "
                "object.toml to decompose it anyway (coacd remeshes it first)"
            )
        problems.append(msg)
    watertight = bool(mesh.is_watertight) and non_manifold == 0
    volume = None
    if watertight:
        volume = float(mesh.volume)
        if volume <= 0 or volume < 1e-6 * float(np.prod(extents)):
            raise MeshError(f"{label}: degenerate mesh (encloses no volume: {volume:.3g} m^3)")
    elif boundary:
        problems.append(f"not watertight: {boundary} open edges remain after hole filling")
    if not mesh.is_winding_consistent:
        problems.append("inconsistent face winding remains")
    groups = _separate_part_groups(mesh)
    if groups > 1:
        problems.append(f"{groups} separate parts with gaps between them (kept as one rigid body)")

    report = {
        "repairs": repairs,
        "problems": problems,
        "watertight": watertight,
        "winding_consistent": bool(mesh.is_winding_consistent),
        "non_manifold_edges": non_manifold,
        "boundary_edges": boundary,
        "components": len(trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(mesh.faces)))),
        "n_vertices": len(mesh.vertices),
        "n_faces": len(mesh.faces),
        "volume_m3": volume,
        "extents_m": extents.tolist(),
    }
    return mesh, report


def _separate_part_groups(mesh: trimesh.Trimesh, gap: float = 0.001) -> int:
    """Number of groups of connected components whose bounding boxes (grown by `gap`, m) do not touch."""
    comps = trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(mesh.faces)))
    if len(comps) < 2:
        return 1
    boxes = []
    for c in comps:
        v = mesh.vertices[np.unique(mesh.faces[c])]
        boxes.append((v.min(axis=0) - gap, v.max(axis=0) + gap))
    lo = np.array([b[0] for b in boxes])
    hi = np.array([b[1] for b in boxes])
    touch = np.all((lo[:, None, :] <= hi[None, :, :]) & (lo[None, :, :] <= hi[:, None, :]), axis=2)
    from scipy.sparse.csgraph import connected_components

    n, _ = connected_components(touch, directed=False)
    return int(n)


def _first_bad_edge(mesh: trimesh.Trimesh) -> list[float]:
    edges, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    bad = edges[counts > 2]
    if len(bad) == 0:
        return []
    return np.round(mesh.vertices[bad[0]].mean(axis=0) * 1000, 1).tolist()


def load_mesh_file(
    path: str | Path, scale: float | None = None, label: str | None = None, allow_non_manifold: bool = False
) -> tuple[trimesh.Trimesh, dict[str, Any]]:
    """Read, unit-check, scale and repair a mesh file.

    Args:
        path: the mesh file.
        scale: metres per file unit, or None to require a file in metres (checked by size).
        label: how errors name the mesh (default: the path).
    Returns (mesh, report): the mesh in metres in its own frame (not recentred); the report of
    `check_and_repair` plus `scale` and `file`.
    """
    label = label or str(path)
    mesh = read_mesh(path)
    s = check_units(mesh, scale, label)
    if s != 1.0:
        mesh.apply_scale(s)
    mesh, report = check_and_repair(mesh, label, allow_non_manifold=allow_non_manifold)
    report["scale"] = s
    report["file"] = str(path)
    if scale is not None:
        largest = float(np.max(mesh.extents))
        if not MIN_EXTENT_M <= largest <= MAX_EXTENT_M:
            report["problems"].append(
                f"largest side {largest * 1000:.1f} mm after scale = {scale:g} is outside "
                f"{MIN_EXTENT_M * 1000:g} mm .. {MAX_EXTENT_M * 1000:g} mm"
            )
    return mesh, report


def mesh_digest_arrays(mesh: trimesh.Trimesh) -> bytes:
    """Canonical bytes of a mesh's geometry (little-endian float64 vertices, int64 faces) for hashing."""
    v = np.ascontiguousarray(mesh.vertices, dtype="<f8")
    f = np.ascontiguousarray(mesh.faces, dtype="<i8")
    return v.shape[0].to_bytes(8, "little") + v.tobytes() + f.shape[0].to_bytes(8, "little") + f.tobytes()
