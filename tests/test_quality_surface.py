"""Grasp quality is computed on the object's repaired surface mesh, not on its convex decomposition
(graspbench.planner.scorer_for, docs/quality.md): two decompositions of one mesh score a fixed set of
contacts identically. Real coacd on a small procedural hammer written as a mesh file."""

from __future__ import annotations

import numpy as np
import pytest

from graspbench.evaluation import GraspScorer
from graspbench.objects import load_object
from graspbench.objects.procedural import make_procedural, validate_procedural
from graspbench.planner import QUALITY_MESH, scorer_for
from graspbench.sim.closing import Contact

HAMMER = {"shape": "hammer", "handle_length": 0.2, "handle_radius": 0.012, "head_length": 0.1, "head_width": 0.03,
          "head_height": 0.03}


def _toml(name: str, threshold: float) -> str:
    return (f'name = "{name}"\nset = "train"\nsource = "test"\nlicense = "CC0"\nmesh = "hammer.obj"\nmass = 0.2\n'
            f"friction = 0.7\n\n[decomposition]\nthreshold = {threshold}\n")


@pytest.fixture(scope="module")
def two_decompositions(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    root = tmp_path_factory.mktemp("assets")
    (root / "objects").mkdir()
    mp.setenv("GRASPBENCH_ASSETS", str(root))
    mp.setenv("GRASPBENCH_CACHE", str(tmp_path_factory.mktemp("cache")))
    mesh = make_procedural(validate_procedural(HAMMER, "t"))
    assets = []
    for name, threshold in (("fine", 0.03), ("coarse", 0.3)):
        (root / "objects" / name).mkdir()
        mesh.export(root / "objects" / name / "hammer.obj")
        (root / "objects" / name / "object.toml").write_text(_toml(name, threshold))
        assets.append(load_object(name, use_cache=False))
    yield assets
    mp.undo()


def _contacts(asset) -> list[Contact]:
    """Four contacts on the surface: the head's two end faces and the handle's two sides, inward normals."""
    import trimesh

    mesh = asset.mesh
    lo, hi = mesh.bounds
    mid = 0.5 * (lo + hi)
    probes = np.array([[lo[0] - 0.05, mid[1], hi[2] - 0.01], [hi[0] + 0.05, mid[1], hi[2] - 0.01],
                       [mid[0], lo[1] - 0.05, lo[2] + 0.05], [mid[0], hi[1] + 0.05, lo[2] + 0.05]])
    pts, _, tri = trimesh.proximity.closest_point(mesh, probes)
    return [Contact(link=f"l{i}", point=p, normal=-mesh.face_normals[t], distance=0.0)
            for i, (p, t) in enumerate(zip(pts, tri))]


def test_two_decompositions_give_different_hulls(two_decompositions):
    a, b = two_decompositions
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
    assert len(a.hulls) != len(b.hulls) or not np.array_equal(a.collision_vertices, b.collision_vertices)


@pytest.mark.parametrize("protocol", ["simox", "classical"])
def test_the_quality_of_a_fixed_grasp_does_not_depend_on_the_decomposition(two_decompositions, protocol):
    a, b = two_decompositions
    contacts = _contacts(a)
    sa, sb = scorer_for(a, protocol).score(contacts), scorer_for(b, protocol).score(contacts)
    assert sa == sb
    assert sa["simox_quality"] > 0 or sa["epsilon"] > 0  # a real grasp, not two zeros


def test_scoring_on_the_hulls_would_depend_on_the_decomposition(two_decompositions):
    """What scorer_for did before: the same contacts scored against each decomposition differ."""
    a, b = two_decompositions
    contacts = _contacts(a)
    on_hulls = [GraspScorer("simox", x.collision_vertices, x.collision_faces, x.center_of_mass).score(contacts)
                for x in (a, b)]
    assert on_hulls[0]["simox_quality"] != on_hulls[1]["simox_quality"]


def test_grasp_databases_record_the_quality_mesh():
    assert QUALITY_MESH == "surface"


def test_the_evaluations_scorer_set_scores_as_the_planner(two_decompositions):
    """Evaluation scores every protocol with `scorer_set_for` (the same surface-mesh constants as the
    planner's `scorer_for`): a fixed contact set scores the same under both, and under both
    decompositions."""
    from graspbench.planner import scorer_set_for

    a, b = two_decompositions
    contacts = _contacts(a)
    for asset in (a, b):
        sets = scorer_set_for(asset, ["simox", "classical", "soft"]).score(contacts)
        for name in ("simox", "classical", "soft"):
            one = scorer_for(asset, name).score(contacts)
            assert sets["protocols"][name] == {"force_closure": one["force_closure"], "quality": one["quality"]}
    sa = scorer_set_for(a, ["simox", "classical", "soft"]).score(contacts)["protocols"]
    sb = scorer_set_for(b, ["simox", "classical", "soft"]).score(contacts)["protocols"]
    assert sa == sb
