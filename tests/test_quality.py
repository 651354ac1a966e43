"""Tests of graspbench.quality: real computations against analytic cases and a plain-qhull reference."""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspbench.quality import (
    PRESETS,
    GraspEvaluator,
    ObjectWrenchSpace,
    QualityProtocol,
    contact_wrenches,
    contact_wrenches_batch,
    epsilon_quality,
    epsilon_quality_batch,
    force_closure_reference,
    get_protocol,
    grid_pose_perturbations,
    hull_margin_reference,
    is_force_closure,
    is_force_closure_batch,
    object_wrench_space,
    pad_contacts,
    perturbation_matrices,
    sample_pose_perturbations,
    simox_contact_wrenches,
    simox_object_constants,
    simox_quality,
    summarize_robustness,
    tangent_basis,
)

# ----------------------------------------------------------------------------------------------
# Builders


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def sphere_contacts(dirs, radius=0.05, center=(0.0, 0.0, 0.0)):
    """Contacts on a sphere at unit directions dirs (n, 3): points and inward normals."""
    d = unit(dirs)
    return np.asarray(center) + radius * d, -d


def equator(angles_deg, radius=0.05):
    a = np.deg2rad(np.asarray(angles_deg, dtype=float))
    return sphere_contacts(np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1), radius)


def icosphere(radius=0.04, subdivisions=2):
    """Triangulated sphere, outward counter-clockwise winding: vertices (V, 3) m, faces (F, 3)."""
    t = (1.0 + 5**0.5) / 2.0
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
         (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6),
         (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10),
         (8, 6, 7), (9, 8, 1)]
    verts = [unit(x) for x in v]
    faces = list(f)
    for _ in range(subdivisions):
        cache: dict = {}

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                verts.append(unit(verts[a] + verts[b]))
                cache[key] = len(verts) - 1
            return cache[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new
    return radius * np.array(verts), np.array(faces)


def box_mesh(half=(0.03, 0.02, 0.05), n=2):
    """Box with each face split into an n x n grid of quads (2 triangles each), outward winding."""
    half = np.asarray(half, dtype=float)
    verts, faces = [], []
    g = np.linspace(-1.0, 1.0, n + 1)
    for axis in range(3):
        for sgn in (1.0, -1.0):
            u, w = [a for a in range(3) if a != axis]
            base = len(verts)
            for i in g:
                for j in g:
                    p = np.zeros(3)
                    p[axis], p[u], p[w] = sgn, i, j
                    verts.append(p * half)
            for i in range(n):
                for j in range(n):
                    a = base + i * (n + 1) + j
                    b, c, d = a + (n + 1), a + (n + 1) + 1, a + 1
                    faces += [(a, b, c), (a, c, d)]
    V, F = np.array(verts), np.array(faces)
    tri = V[F]
    inward = np.einsum("ij,ij->i", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), tri.mean(axis=1)) < 0
    F[inward] = F[inward][:, ::-1]  # outward (counter-clockwise seen from outside) winding
    return V, F


def random_contact_set(rng, n_contacts):
    """Random contacts on a random sphere / ellipsoid / box / cylinder; a mix of closure and not.

    Returns points (n, 3) m, inward normals (n, 3), mu, torque_scale (1/m). 5 % of the sets are
    frictionless and 5 % put every contact on one flat face (degenerate on purpose).
    """
    kind = rng.integers(4)
    ax = rng.uniform(0.02, 0.1, 3)
    one_face = rng.random() < 0.05
    if kind == 0:  # sphere
        d = unit(rng.normal(size=(n_contacts, 3)))
        p, nrm = ax[0] * d, d
    elif kind == 1:  # ellipsoid
        d = unit(rng.normal(size=(n_contacts, 3)))
        p, nrm = d * ax, d / ax**2
    elif kind == 2:  # box
        face = np.full(n_contacts, rng.integers(6)) if one_face else rng.integers(6, size=n_contacts)
        axis, sgn = face % 3, np.where(face < 3, 1.0, -1.0)
        p = rng.uniform(-1, 1, (n_contacts, 3)) * ax
        p[np.arange(n_contacts), axis] = sgn * ax[axis]
        nrm = np.zeros((n_contacts, 3))
        nrm[np.arange(n_contacts), axis] = sgn
    else:  # cylinder along z: side or caps
        cap = rng.random(n_contacts) < 0.3
        phi = rng.uniform(0, 2 * np.pi, n_contacts)
        p = np.stack([ax[0] * np.cos(phi), ax[0] * np.sin(phi), rng.uniform(-ax[2], ax[2], n_contacts)], axis=1)
        nrm = np.stack([np.cos(phi), np.sin(phi), np.zeros(n_contacts)], axis=1)
        top = np.where(rng.random(n_contacts) < 0.5, 1.0, -1.0)
        rad = ax[0] * np.sqrt(rng.random(n_contacts))
        p[cap] = np.stack([rad * np.cos(phi), rad * np.sin(phi), top * ax[2]], axis=1)[cap]
        nrm[cap] = np.stack([np.zeros(n_contacts), np.zeros(n_contacts), top], axis=1)[cap]
    mu = 0.0 if rng.random() < 0.05 else rng.uniform(0.05, 1.0)
    return p, -unit(nrm), mu, 1.0 / np.max(ax)


# ----------------------------------------------------------------------------------------------
# Wrenches


def test_contact_wrenches_cone_and_torque():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(5, 3)) * 0.05
    n = unit(rng.normal(size=(5, 3)))
    ref = np.array([0.01, -0.02, 0.03])
    W = contact_wrenches(p, n, 0.4, cone_edges=6, torque_reference=ref, torque_scale=12.5)
    assert W.shape == (30, 6)
    f, tau = W[:, :3].reshape(5, 6, 3), W[:, 3:].reshape(5, 6, 3)
    normal_part = np.einsum("ikj,ij->ik", f, n)
    np.testing.assert_allclose(normal_part, 1.0, atol=1e-12)  # unit normal component
    tangential = f - normal_part[..., None] * n[:, None, :]
    np.testing.assert_allclose(np.linalg.norm(tangential, axis=-1), 0.4, atol=1e-12)  # on the cone
    np.testing.assert_allclose(tau, 12.5 * np.cross((p - ref)[:, None, :], f), atol=1e-12)
    # edges evenly spaced: consecutive tangential directions are 60 degrees apart
    cosang = np.einsum("ikj,ikj->ik", unit(tangential), unit(np.roll(tangential, -1, axis=1)))
    np.testing.assert_allclose(cosang, 0.5, atol=1e-12)


def test_tangent_basis_orthonormal_deterministic_and_continuous():
    rng = np.random.default_rng(2)
    n = unit(np.vstack([rng.normal(size=(500, 3)), [[0, 0, 1], [0, 0, -1], [1e-9, 0, -1], [1, 0, 0]]]))
    t1, t2 = tangent_basis(n)
    for a, b in [(t1, t1), (t2, t2)]:
        np.testing.assert_allclose(np.einsum("ij,ij->i", a, b), 1.0, atol=1e-12)
    for a, b in [(t1, t2), (t1, n), (t2, n)]:
        np.testing.assert_allclose(np.einsum("ij,ij->i", a, b), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(t1, t2), n, atol=1e-12)  # right-handed
    s1, s2 = tangent_basis(n.copy())
    assert np.array_equal(t1, s1) and np.array_equal(t2, s2)
    # continuity away from -z: a 1e-6 rad change of the normal moves the basis by O(1e-6)
    m = n[:500][n[:500, 2] > -0.9]
    axis = unit(np.cross(m, rng.normal(size=m.shape)))
    m2 = Rotation.from_rotvec(1e-6 * axis).apply(m)
    u1, u2 = tangent_basis(m2)
    t1m, t2m = tangent_basis(m)
    assert np.max(np.linalg.norm(u1 - t1m, axis=1)) < 1e-5
    assert np.max(np.linalg.norm(u2 - t2m, axis=1)) < 1e-5


def test_batched_wrenches_match_single_and_padding():
    rng = np.random.default_rng(3)
    sets = [random_contact_set(rng, k) for k in (3, 5, 4)]
    P, N, mask = pad_contacts([s[0] for s in sets], [s[1] for s in sets])
    mus = np.array([s[2] for s in sets])
    scales = np.array([s[3] for s in sets])
    W, wmask = contact_wrenches_batch(P, N, mus, mask, cone_edges=8, torque_scale=scales)
    assert W.shape == (3, 40, 6) and wmask.shape == (3, 40)
    for b, (p, n, mu, sc) in enumerate(sets):
        single = contact_wrenches(p, n, mu, 8, torque_scale=sc)
        np.testing.assert_allclose(W[b][wmask[b]], single, atol=0)
        assert np.all(W[b][~wmask[b]] == 0.0)
        assert is_force_closure_batch(W, wmask)[b] == is_force_closure(single)


# ----------------------------------------------------------------------------------------------
# Force closure: analytic cases


@pytest.mark.parametrize("mu", [0.0, 0.1, 0.5, 1.0, 3.0, 10.0])
def test_two_antipodal_contacts_on_sphere_never_force_closure(mu):
    p, n = sphere_contacts([[1, 0, 0], [-1, 0, 0]])
    W = contact_wrenches(p, n, mu, torque_scale=20.0)
    assert not is_force_closure(W)
    assert not force_closure_reference(W)
    assert epsilon_quality(W) == 0.0


def test_frictionless_contacts_on_sphere_never_force_closure():
    rng = np.random.default_rng(4)
    for _ in range(50):
        p, n = sphere_contacts(rng.normal(size=(rng.integers(3, 12), 3)))
        W = contact_wrenches(p, n, 0.0, torque_scale=20.0)
        np.testing.assert_allclose(W[:, 3:], 0.0, atol=1e-15)  # normals through the centre: no torque
        assert not is_force_closure(W)
        assert not is_force_closure_batch(W[None])[0]


def test_three_contacts_120deg_on_equator_with_friction_are_force_closure():
    p, n = equator([0, 120, 240])
    W = contact_wrenches(p, n, 0.5, torque_scale=20.0)
    assert is_force_closure(W)
    assert force_closure_reference(W)
    assert epsilon_quality(W) > 0.1
    assert not is_force_closure(contact_wrenches(p, n, 0.0, torque_scale=20.0))


@pytest.mark.parametrize("mu", [0.0, 0.5, 2.0])
def test_single_contact_never_force_closure(mu):
    rng = np.random.default_rng(5)
    for _ in range(10):
        p, n = sphere_contacts(rng.normal(size=(1, 3)))
        W = contact_wrenches(p, n, mu, cone_edges=16, torque_scale=20.0)
        assert not is_force_closure(W)
        assert epsilon_quality(W) == 0.0


def test_degenerate_inputs_return_false():
    assert not is_force_closure(np.zeros((0, 6)))
    assert not is_force_closure(np.zeros((48, 6)))
    assert not is_force_closure(np.eye(6))  # 6 wrenches cannot positively span R^6
    assert not is_force_closure(np.vstack([np.eye(6)[:5], -np.eye(6)[:5]]))  # +-e_1..e_5: rank 5
    # all contacts coplanar and frictionless (a flat face pushed from one side)
    p = np.array([[0.0, 0.0, 0.05], [0.02, 0.0, 0.05], [0.0, 0.02, 0.05], [0.02, 0.02, 0.05]])
    n = np.tile([0.0, 0.0, -1.0], (4, 1))
    assert not is_force_closure(contact_wrenches(p, n, 0.0, torque_scale=20.0))
    assert not is_force_closure_batch(np.zeros((3, 10, 6))).any()
    assert is_force_closure_batch(np.zeros((0, 10, 6))).shape == (0,)
    # +-e_i positively span R^6, and zero rows do not change that
    pm = np.vstack([np.eye(6), -np.eye(6)])
    assert is_force_closure(pm) and is_force_closure(np.vstack([pm, np.zeros((5, 6))]))
    assert not is_force_closure(pm[:-1])  # drop -e_6: the half-space x_6 >= 0 remains
    with pytest.raises(ValueError):
        is_force_closure(np.zeros((10, 5)))


def test_nan_and_inf_raise_value_error():
    W = contact_wrenches(*equator([0, 120, 240]), 0.5, torque_scale=20.0)
    for bad in (np.nan, np.inf):
        Wb = W.copy()
        Wb[3, 4] = bad
        with pytest.raises(ValueError, match="NaN or inf"):
            is_force_closure(Wb)
        with pytest.raises(ValueError, match="NaN or inf"):
            is_force_closure_batch(Wb[None])
        with pytest.raises(ValueError, match="NaN or inf"):
            epsilon_quality(Wb)
    p, n = equator([0, 120, 240])
    p[1, 0] = np.nan
    with pytest.raises(ValueError):
        contact_wrenches(p, n, 0.5)
    with pytest.raises(ValueError):
        contact_wrenches(*equator([0, 120, 240]), np.nan)
    with pytest.raises(ValueError):
        contact_wrenches(np.zeros((2, 3)), np.zeros((2, 3)), 0.5)  # zero normal


# ----------------------------------------------------------------------------------------------
# Force closure: agreement with a plain qhull reference

# Decisions may legitimately differ only where the origin is within this distance (relative to
# sigma_1 of W) of the hull boundary: the fast test's residual tolerance is 1e-9. Measured on the
# sets below: every in-band set is within 4e-17 sigma_1 (exactly on the boundary up to rounding:
# axis-aligned 4-edge pyramids on box faces), the next closest is 6e-6 sigma_1 away.
BOUNDARY_BAND = 1e-9


def test_fast_force_closure_agrees_with_qhull_on_10000_random_sets(capsys):
    rng = np.random.default_rng(12345)
    n_sets = 10_000
    Ws, edges = [], []
    for i in range(n_sets):
        k = 8 if i % 20 == 0 else 4  # mostly 4-edge pyramids to keep qhull (the slow side) under ~15 s
        p, n, mu, sc = random_contact_set(rng, int(rng.integers(3, 7)))
        Ws.append(contact_wrenches(p, n, mu, cone_edges=k, torque_scale=sc))
        edges.append(k)
    fast = np.array([is_force_closure(W) for W in Ws])
    margins = np.array([hull_margin_reference(W) for W in Ws])  # one qhull call per set
    ref = margins > 0.0  # = force_closure_reference(W)
    # the batched path must give the same decisions (ragged sets padded with zero rows)
    m_max = max(len(W) for W in Ws)
    Wpad = np.zeros((n_sets, m_max, 6))
    for i, W in enumerate(Ws):
        Wpad[i, : len(W)] = W
    batch = is_force_closure_batch(Wpad)

    sigma1 = np.array([np.linalg.norm(W, 2) for W in Ws])
    assert all(force_closure_reference(Ws[i]) == ref[i] for i in range(0, n_sets, 500))
    in_band = np.isfinite(margins) & (np.abs(margins) <= BOUNDARY_BAND * sigma1)
    # Where qhull fails (flat input) the set cannot be force closure: the reference says False.
    qhull_failed = ~np.isfinite(margins)
    disagree = np.flatnonzero(fast != ref)
    for i in disagree:
        assert in_band[i], f"set {i}: fast={fast[i]} qhull={ref[i]} margin={margins[i]:.3e} sigma_1={sigma1[i]:.3g}"
    # single-set and batched paths use different NNLS codes: they may differ only in the band too
    split = np.flatnonzero(batch != fast)
    assert np.all(in_band[split]), split[~in_band[split]]
    n_fc = int(ref.sum())
    assert 0.25 * n_sets < n_fc < 0.8 * n_sets  # a real mix
    assert not np.any(fast[qhull_failed])
    # On the boundary itself the exact answer is "no" (the origin is not interior); qhull's sign
    # there is rounding noise, the fast test should say no nearly always.
    assert np.count_nonzero(fast[in_band]) <= 0.05 * max(1, np.count_nonzero(in_band))
    with capsys.disabled():
        print(
            f"\n[force closure vs qhull] {n_sets} sets: {n_fc} closure, {int(qhull_failed.sum())} flat (qhull error), "
            f"{int(in_band.sum())} within {BOUNDARY_BAND:g} sigma_1 of the boundary (fast says closure for "
            f"{int(fast[in_band].sum())}, qhull for {int(ref[in_band].sum())}); disagreements: "
            f"{len(disagree)} with qhull, {len(split)} single vs batch, all inside the band"
        )


# ----------------------------------------------------------------------------------------------
# Epsilon: invariances and monotonicity


def _fc_examples(n, seed, edges=8):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        p, nrm, mu, sc = random_contact_set(rng, int(rng.integers(4, 6)))
        mu = max(mu, 0.3)
        if is_force_closure(contact_wrenches(p, nrm, mu, edges, torque_scale=sc)):
            out.append((p, nrm, mu, sc))
    return out


def test_epsilon_invariant_to_order_and_translation():
    rng = np.random.default_rng(7)
    for p, n, mu, sc in _fc_examples(6, seed=8):
        e0 = epsilon_quality(contact_wrenches(p, n, mu, torque_scale=sc))
        assert e0 > 0
        perm = rng.permutation(len(p))
        e1 = epsilon_quality(contact_wrenches(p[perm], n[perm], mu, torque_scale=sc))
        shift = rng.normal(size=3) * 0.3
        e2 = epsilon_quality(contact_wrenches(p + shift, n, mu, torque_reference=shift, torque_scale=sc))
        W = contact_wrenches(p, n, mu, torque_scale=sc)
        e3 = epsilon_quality(W[rng.permutation(len(W))])
        np.testing.assert_allclose([e1, e2, e3], e0, rtol=1e-9)


def test_epsilon_under_rotation_stays_within_cone_linearisation_bounds():
    """A rotated grasp has the same exact-cone epsilon; the 8-edge polygon only differs in azimuth.

    The polygon (vertex radius mu) contains the disc of radius mu cos(pi/8) and lies inside the disc
    of radius mu, so for ANY tangent basis: eps(mu cos(pi/8)) <= eps_rotated(mu) <= eps(mu / cos(pi/8)),
    both bounds computed on the unrotated grasp. That is the bound tested: the rotated grasp behaves
    like the original with mu changed by at most -7.6 % / +8.2 %.
    """
    rng = np.random.default_rng(9)
    k = 8
    c = math.cos(math.pi / k)
    for p, n, mu, sc in _fc_examples(6, seed=10):
        R = Rotation.random(random_state=rng).as_matrix()
        e_rot = epsilon_quality(contact_wrenches(p @ R.T, n @ R.T, mu, k, torque_scale=sc))
        lo = epsilon_quality(contact_wrenches(p, n, mu * c, k, torque_scale=sc))
        hi = epsilon_quality(contact_wrenches(p, n, mu / c, k, torque_scale=sc))
        e0 = epsilon_quality(contact_wrenches(p, n, mu, k, torque_scale=sc))
        assert lo <= e0 <= hi and e0 > 0.0
        assert lo - 1e-12 <= e_rot <= hi + 1e-12
    # Rotations about z by one edge spacing are exact: the shortest-arc basis turns with the grasp
    # up to an in-plane turn of 2 pi / k, which maps every polygon onto itself.
    for p, n, mu, sc in _fc_examples(3, seed=14):
        Rz = Rotation.from_euler("z", 2 * math.pi / k).as_matrix()
        e0 = epsilon_quality(contact_wrenches(p, n, mu, k, torque_scale=sc))
        e1 = epsilon_quality(contact_wrenches(p @ Rz.T, n @ Rz.T, mu, k, torque_scale=sc))
        assert e1 == pytest.approx(e0, rel=1e-9)


def test_epsilon_never_decreases_with_mu():
    for p, n, _, sc in _fc_examples(5, seed=11):
        eps = [epsilon_quality(contact_wrenches(p, n, mu, torque_scale=sc)) for mu in np.linspace(0.0, 1.5, 13)]
        assert np.all(np.diff(eps) >= -1e-12), eps
        assert eps[-1] > 0


def test_epsilon_batch_matches_single():
    ex = _fc_examples(4, seed=12)
    P, N, mask = pad_contacts([e[0] for e in ex], [e[1] for e in ex])
    W, wm = contact_wrenches_batch(P, N, np.array([e[2] for e in ex]), mask, torque_scale=np.array([e[3] for e in ex]))
    W = np.concatenate([W, np.zeros((1,) + W.shape[1:])])  # plus an empty grasp
    wm = np.concatenate([wm, np.zeros((1, wm.shape[1]), dtype=bool)])
    eb = epsilon_quality_batch(W, wm)
    es = [epsilon_quality(contact_wrenches(*e[:3], torque_scale=e[3])) for e in ex]
    np.testing.assert_allclose(eb[:-1], es, rtol=1e-12)
    assert eb[-1] == 0.0


# ----------------------------------------------------------------------------------------------
# Simox quality


@pytest.fixture(scope="module")
def sphere_mesh():
    return icosphere(0.04, 1)  # 80 faces (the Simox OWS hull grows fast: 300 faces take ~9 s)


@pytest.fixture(scope="module")
def sphere_ows(sphere_mesh):
    return object_wrench_space(*sphere_mesh, seed=0)


def test_simox_object_constants_and_wrench_construction(sphere_mesh):
    V, F = box_mesh((0.03, 0.02, 0.05))
    center, L = simox_object_constants(V, F)
    np.testing.assert_allclose(center, 0.0, atol=1e-12)
    assert L == pytest.approx(0.10)
    p = np.array([[0.03, 0.0, 0.01], [-0.03, 0.005, 0.0], [0.0, 0.02, 0.0]])
    n_in = np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0]])
    for mu in (0.1, 0.35, 2.0):  # the cone bug: always 45 degrees
        W = simox_contact_wrenches(p, n_in, center, L, mu=mu)
        e = W[:, :3].reshape(3, 8, 3)
        np.testing.assert_allclose(np.linalg.norm(e, axis=-1), 1.0, atol=1e-12)
        np.testing.assert_allclose(np.einsum("ikj,ij->ik", e, -n_in), math.cos(math.pi / 4), atol=1e-12)
        np.testing.assert_allclose(W[:, 3:].reshape(3, 8, 3), -(2 / L) * np.cross((p - center)[:, None, :], e), atol=1e-12)
    W = simox_contact_wrenches(p, n_in, center, L, mu=0.35, cone_bug=False)
    np.testing.assert_allclose(np.einsum("ikj,ij->ik", W[:, :3].reshape(3, 8, 3), -n_in), math.cos(math.atan(0.35)), atol=1e-12)
    W = simox_contact_wrenches(p, n_in, center, L, force_sign=[1.0, -0.3, 0.0])
    assert np.all(W[16:] == 0.0)  # s = 0: zero edges
    np.testing.assert_allclose(W[8:16], -simox_contact_wrenches(p[1:2], n_in[1:2], center, L), atol=1e-15)  # s < 0 flips


def test_object_wrench_space_deterministic_and_serialisable(sphere_mesh, sphere_ows):
    V, F = sphere_mesh
    again = object_wrench_space(V, F, seed=0)
    assert again == sphere_ows
    assert sphere_ows.n_faces == 80 and sphere_ows.min_offset > 0 and sphere_ows.volume > 0  # all 80 faces
    d = json.loads(json.dumps(sphere_ows.to_dict()))
    assert ObjectWrenchSpace.from_dict(d) == sphere_ows
    # a random subset (here 40 of 80 faces): fixed by the seed
    a, b = object_wrench_space(V, F, seed=0, n_faces=40), object_wrench_space(V, F, seed=0, n_faces=40)
    c = object_wrench_space(V, F, seed=1, n_faces=40)
    assert a == b and a.n_faces == 40
    assert c.min_offset != a.min_offset
    assert abs(c.min_offset / a.min_offset - 1) < 0.2  # a different subset, a similar value
    box = object_wrench_space(*box_mesh(), seed=5)
    assert box.n_faces == 48  # fewer faces than 300: all of them, whatever the seed
    assert object_wrench_space(*box_mesh(), seed=6).min_offset == box.min_offset


def test_simox_quality_good_and_bad_grasps(sphere_mesh, sphere_ows):
    r = 0.04
    good = simox_quality(*equator([0, 120, 240], r), sphere_ows)
    assert good.force_closure and good.quality > 0.05
    # two antipodal fingers: 16 wrenches in two 2-D affine pieces, a flat GWS. Joggled qhull still
    # builds a sliver around it, so the quality is ~0 — and Simox's 1e-4 slack can even call it
    # force closure (a Simox quirk, kept); the exact test says no.
    two = simox_quality(*equator([0, 180], r), sphere_ows)
    assert two.quality < 1e-6 and two.volume_ratio < 1e-9
    assert not is_force_closure(simox_contact_wrenches(*equator([0, 180], r), np.asarray(sphere_ows.center), sphere_ows.max_extent))
    # the same fingers as the good grasp but bunched within 20 degrees: worse than the good one
    bunched = simox_quality(*equator([0, 10, 20], r), sphere_ows)
    assert bunched.quality < good.quality
    # Simox's cone does not depend on mu: identical quality for any recorded mu
    ows_mu = object_wrench_space(*sphere_mesh, seed=0, mu=1.5)
    assert simox_quality(*equator([0, 120, 240], r), ows_mu).quality == pytest.approx(good.quality, rel=1e-12)


def test_simox_quality_on_a_box_mesh():
    V, F = box_mesh((0.03, 0.02, 0.05))
    ows = object_wrench_space(V, F)
    # a tripod: two fingers on +x, one on -x between them (thumb opposition)
    p = np.array([[0.03, 0.0, 0.02], [0.03, 0.0, -0.02], [-0.03, 0.0, 0.0]])
    n = np.array([[-1.0, 0, 0], [-1.0, 0, 0], [1.0, 0, 0]])
    good = simox_quality(p, n, ows)
    assert good.force_closure and good.quality > 0.01
    # all three on the same face: no closure (nothing resists a pull along +x)
    same = simox_quality(p * [1, 1, 1] + [[0, 0, 0], [0, 0, 0], [0.06, 0, 0]], np.tile([-1.0, 0, 0], (3, 1)), ows)
    assert not same.force_closure and same.quality < good.quality


def test_simox_quality_positive_without_force_closure(sphere_mesh, sphere_ows):
    """Simox measures from the GWS vertex centroid, so a grasp can score > 0 without force closure.

    Three fingers all pushing down on the top of a sphere cannot resist an upward pull; the exact
    test and Simox's own flag both say so, yet the quality is positive.
    """
    r = 0.04
    dirs = [[0.3, 0.0, 1.0], [-0.15, 0.26, 1.0], [-0.15, -0.26, 1.0]]
    p, n = sphere_contacts(dirs, r)
    s = simox_quality(p, n, sphere_ows)
    W = simox_contact_wrenches(p, n, np.asarray(sphere_ows.center), sphere_ows.max_extent)
    assert not s.force_closure
    assert not is_force_closure(W)
    assert s.quality > 0.0


def test_simox_force_closure_matches_exact_test_on_clear_cases(sphere_ows):
    rng = np.random.default_rng(13)
    agree = total = 0
    for _ in range(40):
        p, n = sphere_contacts(rng.normal(size=(int(rng.integers(3, 6)), 3)), 0.04)
        s = simox_quality(p, n, sphere_ows)
        W = simox_contact_wrenches(p, n, np.asarray(sphere_ows.center), sphere_ows.max_extent)
        margin = hull_margin_reference(W)
        if np.isfinite(margin) and abs(margin) > 1e-3:  # away from Simox's 1e-4 slack and the joggle
            total += 1
            agree += s.force_closure == is_force_closure(W)
    assert total > 20 and agree == total


# ----------------------------------------------------------------------------------------------
# Pose-uncertainty sampling


def test_perturbation_sampling_seeded_and_bounded():
    a = sample_pose_perturbations(100, np.random.default_rng(42))
    b = sample_pose_perturbations(100, np.random.default_rng(42))
    c = sample_pose_perturbations(100, 42)
    assert np.array_equal(a, b) and np.array_equal(a, c)
    assert not np.array_equal(a, sample_pose_perturbations(100, 43))
    pos, ori = 0.010, np.deg2rad(5.0)
    d = sample_pose_perturbations(10_000, np.random.default_rng(0), pos, ori)
    assert d.shape == (10_000, 6)
    bound = np.array([pos] * 3 + [ori] * 3)
    assert np.all(np.abs(d) <= bound)
    # std of N(0, 1/3) truncated at +-1 (3 sigma) is 0.3289; the std estimate's own error at
    # n = 10 000 is ~0.7 %, so 3 % is a >4-sigma tolerance
    np.testing.assert_allclose(d.std(axis=0) / bound, 0.3289, rtol=0.03)
    np.testing.assert_allclose(d.mean(axis=0) / bound, 0.0, atol=0.02)
    u = sample_pose_perturbations(10_000, np.random.default_rng(0), pos, ori, normal=False)
    assert np.all(np.abs(u) <= bound)
    np.testing.assert_allclose(u.std(axis=0) / bound, 1 / math.sqrt(3), rtol=0.03)
    off = sample_pose_perturbations(10, 0, dims=(True, False, True, False, False, True))
    assert np.all(off[:, [1, 3, 4]] == 0.0) and np.all(off[:, [0, 2, 5]] != 0.0)


def test_perturbation_matrices_rotate_about_contact_centroid():
    rng = np.random.default_rng(3)
    C = np.array([0.1, -0.2, 0.3])
    d = sample_pose_perturbations(50, rng)
    P = perturbation_matrices(d, C)
    assert P.shape == (50, 4, 4)
    R = P[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    # R = Rz(yaw) Ry(pitch) Rx(roll)
    ref = Rotation.from_euler("ZYX", d[:, [5, 4, 3]]).as_matrix()
    np.testing.assert_allclose(R, ref, atol=1e-12)
    # the centroid moves by exactly dp; the composition is T(C + dp) R T(-C)
    np.testing.assert_allclose(P[:, :3, :3] @ C + P[:, :3, 3], C + d[:, :3], atol=1e-12)
    T = lambda t: np.block([[np.eye(3), np.reshape(t, (3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]])  # noqa: E731
    H = np.eye(4)
    H[:3, :3] = ref[7]
    np.testing.assert_allclose(P[7], T(C + d[7, :3]) @ H @ T(-C), atol=1e-12)
    np.testing.assert_allclose(perturbation_matrices(np.zeros((1, 6)), C)[0], np.eye(4), atol=0)


def test_grid_perturbations():
    g = grid_pose_perturbations()
    assert g.shape == (15_625, 6)
    assert np.isclose(g[:, 0].max(), 0.010) and np.isclose(g[:, 5].min(), -np.deg2rad(5))
    assert len(np.unique(g[:, 2])) == 5


def test_summarize_robustness():
    fc = np.array([True, True, False, True, False])
    q = np.array([0.2, 0.4, 0.0, 0.9, 0.1])
    col = np.array([False, False, False, True, False])
    s = summarize_robustness(fc, q, col)
    assert (s.num_poses_tested, s.num_valid_poses, s.num_col_poses, s.num_force_closure_poses) == (5, 4, 1, 2)
    assert s.force_closure_rate == pytest.approx(0.5) and s.force_closure_rate_col == pytest.approx(0.4)
    assert s.avg_quality == pytest.approx(0.7 / 4) and s.avg_quality_col == pytest.approx(0.7 / 5)


# ----------------------------------------------------------------------------------------------
# Protocols


def test_protocol_presets_and_serialisation():
    simox, classical = get_protocol("simox"), get_protocol("classical")
    assert simox.simox_cone and simox.effective_mu == 1.0 and simox.mu == 0.35
    assert simox.n_perturbations == 300 and simox.perturbation_pos_bound == 0.010
    assert simox.perturbation_ori_bound == pytest.approx(np.deg2rad(5))
    assert not classical.simox_cone and classical.effective_mu == 0.35 and classical.measure == "epsilon"
    from dataclasses import asdict

    for p in [*PRESETS.values(), get_protocol("soft", patch_radius=0.004, n_perturbations=40)]:
        d = json.loads(json.dumps(p.to_dict()))
        assert QualityProtocol.from_dict(d) == p
        # the field-by-field to_dict is dataclasses.asdict: the same keys, order, values and types
        assert list(p.to_dict().items()) == list(asdict(p).items())
        assert [type(v) for v in p.to_dict().values()] == [type(v) for v in asdict(p).values()]
    with pytest.raises(ValueError, match="known: classical, simox"):
        get_protocol("simoxx")
    with pytest.raises(ValueError, match="unknown quality protocol field"):
        QualityProtocol.from_dict({**simox.to_dict(), "frictoin": 0.5})
    with pytest.raises(ValueError):
        get_protocol("classical", cone_edges=2)
    assert get_protocol("classical", mu=0.5).mu == 0.5


def test_grasp_evaluator_both_presets(sphere_mesh, sphere_ows):
    V, F = sphere_mesh
    good, bad = equator([0, 120, 240], 0.04), equator([0, 180], 0.04)
    ev_s = GraspEvaluator(get_protocol("simox"), V, F, ows=sphere_ows)
    ev_c = GraspEvaluator(get_protocol("classical"), V, F)
    assert ev_c.torque_scale == pytest.approx(1 / 0.04)
    gs, gc = ev_s.evaluate(*good), ev_c.evaluate(*good)
    assert gs.force_closure and gc.force_closure and gs.quality > 0 and gc.quality > 0
    assert ev_s.evaluate(*bad).quality < 1e-6 and ev_c.evaluate(*bad) == (False, 0.0)
    assert ev_c.evaluate(np.zeros((0, 3)), np.zeros((0, 3))) == (False, 0.0)


def test_quality_package_does_not_import_mujoco():
    import subprocess

    code = "import sys, graspbench.quality; sys.exit(int('mujoco' in sys.modules))"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_wolfe_hull_distance_bounds_never_change_the_decision():
    """`hull_distance_decide_wolfe` (Wolfe's min-norm-point method, the certified bounds of
    `hull_distance_decide`) on the same 3000 random sets around the threshold as the Gilbert test
    above, plus sets far inside (distance 0) and far outside: every answer equals the exact NNLS
    decision; and, being finite, it leaves almost none undecided (Gilbert leaves interior sets)."""
    from graspbench.evaluation import simox_force_closure_nnls
    from graspbench.quality.minnorm import hull_distance_decide_many, hull_distance_decide_wolfe

    rng = np.random.default_rng(5)
    decided, sets = 0, []
    for k in range(3000):
        m = int(rng.integers(4, 40))
        W = rng.normal(size=(m, 6))
        centre = W.mean(axis=0)
        W = W - centre + rng.normal(size=6) * rng.choice([0.0, 1e-5, 1e-4, 1e-3, 1.0])
        got = hull_distance_decide_wolfe(W, 1e-4)
        if got >= 0:
            decided += 1
            assert bool(got) == simox_force_closure_nnls(W, 1e-4), f"set {k}"
        sets.append((W, got))
    assert decided > 2700
    # the many-set form is the single-set function, set by set
    rows = np.array([len(W) for W, _ in sets])
    many = hull_distance_decide_many(np.concatenate([W for W, _ in sets]), np.concatenate([[0], np.cumsum(rows)[:-1]]),
                                     rows, 1e-4, True)
    assert many.tolist() == [g for _, g in sets]


def test_certified_hull_distance_bounds_never_change_the_decision():
    """`hull_distance_decide` (Gilbert's algorithm with certified bounds) answers only where a
    bound settles distance(origin, hull) <= threshold; on 3000 random sets placed around the
    threshold every answer equals the exact NNLS decision, and most sets are answered."""
    from graspbench.evaluation import simox_force_closure_nnls
    from graspbench.quality.minnorm import hull_distance_decide

    rng = np.random.default_rng(5)
    decided = 0
    for k in range(3000):
        m = int(rng.integers(4, 40))
        W = rng.normal(size=(m, 6))
        # shift the set so the origin lies near its hull boundary: distances ~ 0 .. 2e-4
        centre = W.mean(axis=0)
        W = W - centre + rng.normal(size=6) * rng.choice([1e-5, 1e-4, 1e-3, 1.0])
        threshold = 1e-4
        got = hull_distance_decide(W, threshold)
        if got >= 0:
            decided += 1
            assert bool(got) == simox_force_closure_nnls(W, threshold), f"set {k}"
    assert decided > 1500
