"""Soft-finger contacts (protocol "soft"): torsional friction about the contact normal.

The reference beside the linearised model: force closure of the same wrench rows decided by qhull
(`force_closure_reference`), and the generators checked against the elliptic limit surface they are
meant to be inscribed in.
"""

import numpy as np
import pytest
import trimesh

from graspbench.evaluation import GraspScorer
from graspbench.hands import load_hand
from graspbench.quality import (
    GraspEvaluator,
    QualityProtocol,
    contact_wrenches,
    contact_wrenches_batch,
    force_closure_reference,
    get_protocol,
    is_force_closure,
    rows_per_contact,
    soft_torsion,
    tangent_basis,
)
from graspbench.sim import HandScene, close_hand
from graspbench.sim.approach import surface_approach
from graspbench.sim.scene import convex_parts_object

_ELLIPSE_TOL = 1e-12  # generators on the limit surface: rounding of the same formulas


def _antipodal_box():
    box = trimesh.creation.box(extents=[0.06, 0.05, 0.12])
    P = np.array([[0.03, 0.0, 0.02], [-0.03, 0.0, 0.02]])
    N = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])  # into the object
    return box, P, N


def test_soft_torsion_is_the_uniform_disc_limit():
    assert soft_torsion(0.35, 0.005) == pytest.approx(2 / 3 * 0.35 * 0.005, rel=1e-15)
    assert get_protocol("soft").torsion == pytest.approx(soft_torsion(0.35, 0.005), rel=1e-15)
    assert get_protocol("classical").torsion == 0.0 and get_protocol("simox").torsion == 0.0
    with pytest.raises(ValueError):
        soft_torsion(-0.1, 0.005)


def test_antipodal_two_pad_grasp_on_a_box_is_force_closure_only_with_soft_contacts():
    box, P, N = _antipodal_box()
    hard = GraspEvaluator(get_protocol("classical"), box.vertices, box.faces)
    soft = GraspEvaluator(get_protocol("soft"), box.vertices, box.faces)
    h, s = hard.evaluate(P, N), soft.evaluate(P, N)
    assert not h.force_closure and h.quality == 0.0
    assert s.force_closure and s.quality > 0.0
    # The reference (a 6-D hull by qhull) agrees on both wrench sets.
    assert not force_closure_reference(hard.wrenches(P, N))
    assert force_closure_reference(soft.wrenches(P, N))
    # Without friction the torsion is gone too (gamma = (2/3) mu r): no closure.
    with pytest.raises(ValueError):
        get_protocol("soft", mu=0.0)


def test_soft_generators_lie_on_the_elliptic_limit_surface():
    rng = np.random.default_rng(3)
    P = rng.normal(size=(5, 3)) * 0.05
    N = rng.normal(size=(5, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    mu, k, gamma = 0.35, 8, soft_torsion(0.35, 0.005)
    W = contact_wrenches(P, N, mu, k, torque_scale=1.0, torsion=gamma)
    r = rows_per_contact(k, gamma)
    assert r == k + 2 and W.shape == (5 * r, 6)
    hard = contact_wrenches(P, N, mu, k)
    t1, t2 = tangent_basis(N)
    for i in range(5):
        rows = W[i * r:(i + 1) * r]
        np.testing.assert_array_equal(rows[:k], hard[i * k:(i + 1) * k])  # the cone edges are the hard rows
        f, tau = rows[:, :3], rows[:, 3:]
        fn = f @ N[i]
        ft1, ft2 = f @ t1[i], f @ t2[i]
        tn = (tau - np.cross(P[i], f)) @ N[i]  # torque about the normal beyond the force's moment
        np.testing.assert_allclose(fn, 1.0, atol=_ELLIPSE_TOL)
        np.testing.assert_allclose((ft1 / mu) ** 2 + (ft2 / mu) ** 2 + (tn / gamma) ** 2, 1.0, atol=1e-9)
        np.testing.assert_allclose(tn[k:], [gamma, -gamma], atol=_ELLIPSE_TOL)
    # torsion 0 is exactly the hard contact
    np.testing.assert_array_equal(contact_wrenches(P, N, mu, k, torsion=0.0), hard)


def test_soft_force_closure_agrees_with_qhull_on_random_sets():
    rng = np.random.default_rng(7)
    gamma = soft_torsion(0.35, 0.01)
    agree = 0
    decided = {True: 0, False: 0}
    for _ in range(300):
        n = int(rng.integers(2, 7))
        P = rng.normal(size=(n, 3)) * 0.04
        N = -P / np.linalg.norm(P, axis=1, keepdims=True) + rng.normal(size=(n, 3)) * 0.4
        N /= np.linalg.norm(N, axis=1, keepdims=True)
        W = contact_wrenches(P, N, 0.35, 8, torque_scale=1 / 0.05, torsion=gamma)
        a, b = is_force_closure(W), force_closure_reference(W)
        agree += a == b
        decided[b] += 1
    assert agree == 300
    assert min(decided.values()) > 20  # both answers occur: the test can fail either way


def test_batch_wrenches_mask_soft_rows():
    _, P, N = _antipodal_box()
    gamma = soft_torsion(0.35, 0.005)
    Pb = np.stack([P, P])
    Nb = np.stack([N, N])
    mask = np.array([[True, True], [True, False]])
    W, wmask = contact_wrenches_batch(Pb, Nb, 0.35, mask, 8, torsion=gamma)
    assert W.shape == (2, 20, 6) and wmask.shape == (2, 20)
    assert wmask[1, :10].all() and not wmask[1, 10:].any()
    np.testing.assert_array_equal(W[1, 10:], 0.0)
    np.testing.assert_array_equal(W[0], contact_wrenches(P, N, 0.35, 8, torsion=gamma))


def test_protocol_rejects_soft_simox_and_unknown_models():
    with pytest.raises(ValueError, match="simox measure"):
        QualityProtocol(contact_model="soft")
    with pytest.raises(ValueError, match="contact_model"):
        get_protocol("classical", contact_model="squishy")
    with pytest.raises(ValueError, match="patch_radius"):
        get_protocol("soft", patch_radius=-1.0)
    assert QualityProtocol.from_dict(get_protocol("soft").to_dict()) == get_protocol("soft")


def test_parallel_gripper_closed_on_a_box_in_mujoco():
    """The shipped parallel gripper closes on a real box in MuJoCo: two pad contacts, antipodal; the
    hard-contact protocol rejects the grasp, the soft one accepts it (and the scorer's batched
    decision agrees with the one-at-a-time one)."""
    box = trimesh.creation.box(extents=[0.06, 0.05, 0.12])
    scene = HandScene(load_hand("parallel_gripper"), convex_parts_object("box", [box]))
    T, _ = surface_approach(scene, np.array([0.0, 0.0, 0.06]), np.array([0.0, 0.0, 1.0]), 0.0)
    assert T is not None
    scene.set_gcp_pose(T)
    result = close_hand(scene)
    assert len(result.contacts) == 2
    P = np.array([c.point for c in result.contacts])
    N = np.array([c.normal for c in result.contacts])
    assert float(N[0] @ N[1]) < -0.999  # antipodal pads
    hard = GraspScorer("classical", box.vertices, box.faces)
    soft = GraspScorer("soft", box.vertices, box.faces)
    assert not hard.score(result.contacts)["force_closure"]
    s = soft.score(result.contacts)
    assert s["force_closure"] and s["quality"] > 0.0
    many = soft.force_closure_many([P, P[:1]], [N, N[:1]])
    assert many.tolist() == [True, False]
