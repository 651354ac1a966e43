"""Grasp evaluation with MuJoCo: closing → contacts → wrenches → force closure, epsilon, Simox quality."""

import numpy as np
import pytest
import trimesh

from graspbench.evaluation import GraspScorer, evaluate_grasp, evaluate_robustness
from graspbench.hands import load_hand
from graspbench.sim import HandScene, primitive_object
from graspbench.transforms import make_pose

RADIUS = 0.035


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("GRASPBENCH_CACHE", str(tmp_path_factory.mktemp("cache")))
    hand = load_hand("armar3_right")
    scene = HandScene(hand, primitive_object("sphere", [RADIUS], name="ball"))
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=RADIUS)
    T_gcp = make_pose(t=-np.array(hand.power_grasp_center)) @ hand.site_pose_in_base("gcp")
    yield hand, scene, mesh, T_gcp
    mp.undo()


@pytest.mark.parametrize("protocol", ["simox", "classical"])
def test_ball_held_by_the_closed_hand_is_force_closure(setup, protocol):
    hand, scene, mesh, T_gcp = setup
    scorer = GraspScorer(protocol, mesh.vertices, mesh.faces, [0, 0, 0])
    e = evaluate_grasp(scene, scorer, T_gcp)
    assert e.force_closure and e.reason == ""
    assert e.epsilon > 0 and e.simox_quality > 0 and e.quality > 0
    assert len(e.contacts) >= 3
    assert e.protocol == protocol


def test_hand_moved_5cm_away_is_not_force_closure_and_says_why(setup):
    hand, scene, mesh, T_gcp = setup
    scorer = GraspScorer("simox", mesh.vertices, mesh.faces, [0, 0, 0])
    # the hand moved 5 cm along the finger row (the ball ends up beside the pinky): the hand is large
    # enough that a ball 5-7 cm further out in front of the palm is still pinched by the fingertips
    T_far = make_pose(t=-(np.array(hand.power_grasp_center) + [0, 0.05, 0])) @ hand.site_pose_in_base("gcp")
    e = evaluate_grasp(scene, scorer, T_far)
    assert not e.force_closure
    assert e.epsilon == 0.0  # (Simox's quality can stay > 0 without force closure: it is measured from the
    # hull's vertex centroid, not the origin; see graspbench.quality.simox)
    assert "not force closure" in e.reason or "contact" in e.reason, e.reason
    assert "thumb_distal" not in {c.link for c in e.contacts}


def test_open_hand_in_collision_is_reported(setup):
    hand, scene, mesh, T_gcp = setup
    scorer = GraspScorer("simox", mesh.vertices, mesh.faces, [0, 0, 0])
    T_in = make_pose(t=-(np.array(hand.power_grasp_center) + [0.03, 0, 0])) @ hand.site_pose_in_base("gcp")
    e = evaluate_grasp(scene, scorer, T_in)
    assert not e.force_closure and "collides" in e.reason and "palm2" in e.reason


def test_robustness_is_seeded_and_counts_collisions_as_failures(setup):
    hand, scene, mesh, T_gcp = setup
    scorer = GraspScorer("simox", mesh.vertices, mesh.faces, [0, 0, 0])
    a = evaluate_robustness(scene, scorer, T_gcp, n=40, seed=7)
    b = evaluate_robustness(scene, scorer, T_gcp, n=40, seed=7)
    c = evaluate_robustness(scene, scorer, T_gcp, n=40, seed=8)
    assert a.to_dict() == b.to_dict()
    assert a.n_tested == 40 and a.n_valid + a.n_collision == 40
    assert a.force_closure_rate_all == pytest.approx(a.n_force_closure / 40)
    if a.n_valid:
        assert a.force_closure_rate_valid == pytest.approx(a.n_force_closure / a.n_valid)
    assert a.force_closure_rate_all > 0.3  # a good power grasp stays force closure under small errors
    assert a.to_dict() != c.to_dict() or a.n_force_closure == 40
    assert a.protocol["name"] == "simox" and a.protocol["n_perturbations"] == 300


def test_several_protocols_on_one_closing_equal_each_protocol_alone(setup):
    """A ScorerSet closes once and scores under each protocol: per protocol the same nominal decision
    and quality as that protocol's own scorer, and the same robustness counts (the displaced closings
    are shared, not re-drawn); soft contacts only add wrenches, so they never lose force closure."""
    from graspbench.evaluation import ScorerSet, evaluate_robustness_all

    hand, scene, mesh, T_gcp = setup
    names = ("simox", "classical", "soft")
    group = ScorerSet(names, mesh.vertices, mesh.faces, [0, 0, 0])
    assert group.protocol.name == "simox" and list(group.scorers) == list(names)
    T_edge = make_pose(t=-(np.array(hand.power_grasp_center) + [0, 0.04, 0])) @ hand.site_pose_in_base("gcp")
    for T in (T_gcp, T_edge):
        e = evaluate_grasp(scene, group, T)
        for name in names:
            alone = evaluate_grasp(scene, GraspScorer(name, mesh.vertices, mesh.faces, [0, 0, 0]), T)
            assert e.scores[name]["force_closure"] == alone.force_closure, name
            assert e.scores[name]["quality"] == pytest.approx(alone.quality, abs=1e-12), name
        assert e.force_closure == e.scores["simox"]["force_closure"]
        assert e.epsilon == pytest.approx(e.scores["classical"]["quality"], abs=1e-12)
        rob = evaluate_robustness_all(scene, group, T, n=25, seed=5, nominal=e)
        assert list(rob) == list(names)
        for name in names:
            alone = evaluate_robustness(scene, GraspScorer(name, mesh.vertices, mesh.faces, [0, 0, 0]), T, n=25, seed=5)
            assert rob[name].to_dict() == alone.to_dict(), name
        assert len({(r.n_tested, r.n_collision) for r in rob.values()}) == 1  # one set of closings
        assert rob["soft"].n_force_closure >= rob["classical"].n_force_closure


def test_protocols_with_different_perturbations_cannot_share_closings(setup):
    from graspbench.evaluation import ScorerSet
    from graspbench.quality import get_protocol

    _, _, mesh, _ = setup
    wide = get_protocol("classical").with_overrides(name="wide", perturbation_pos_bound=0.02)
    with pytest.raises(ValueError, match="'simox' and 'wide' differ in perturbation_pos_bound"):
        ScorerSet(["simox", wide], mesh.vertices, mesh.faces)
    with pytest.raises(ValueError, match="repeat"):
        ScorerSet(["simox", "simox"], mesh.vertices, mesh.faces)


def _random_directions(rng, k: int, pinch: bool) -> np.ndarray:
    """(k, 3) unit directions (object frame) for a random contact set; with `pinch` and k == 2 the second
    is nearly opposite the first (an antipodal-ish pinch, where hard and soft contacts differ)."""
    d = rng.normal(size=(k, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    if k == 2 and pinch:
        d[1] = -d[0] + 0.05 * rng.normal(size=3)
        d[1] /= np.linalg.norm(d[1])
    return d


@pytest.mark.parametrize("protocol", ["classical", "soft"])
def test_batched_force_closure_many_equals_one_set_at_a_time(setup, protocol):
    """The epsilon measures' `force_closure_many` (padded sets, `is_force_closure_batch`) against its
    reference, `force_closure_points` one set at a time: the same decision for every set — on 300
    random contact sets of 0 to 5 contacts on the sphere, pinches (2 antipodal-ish contacts, where hard
    and soft differ) included. (The two tests share one criterion; tests/test_quality.py shows they can
    differ only for sets within 1e-9 σ₁ of the hull boundary, where no random set here lies.)"""
    _, _, mesh, _ = setup
    scorer = GraspScorer(protocol, mesh.vertices, mesh.faces, [0, 0, 0])
    rng = np.random.default_rng(11)
    points, normals = [], []
    for i in range(300):
        d = _random_directions(rng, int(rng.integers(0, 6)), pinch=bool(i % 2))
        points.append(RADIUS * d)
        normals.append(-d)
    fast = scorer.force_closure_many(points, normals)
    ref = np.array([scorer.force_closure_points(P, N) for P, N in zip(points, normals)])
    assert fast.dtype == bool and fast.shape == (300,)
    assert ref.any() and not ref.all()  # both outcomes occur: the comparison means something
    bad = np.flatnonzero(fast != ref)
    assert bad.size == 0, [(int(i), len(points[i])) for i in bad]


def _box_scorer(protocol="simox"):
    box = trimesh.creation.box(extents=[0.06, 0.05, 0.12])  # benchmarks/bench_closing.py's box
    return GraspScorer(protocol, box.vertices, box.faces)


def test_simox_many_sets_equal_one_set_at_a_time_on_recorded_closings():
    """`simox_force_closure_many` (one compiled Wolfe call over all sets, then the reference for what
    it leaves) against its reference, `simox_force_closure` one set at a time, on 400 recorded
    contact sets of engine closings (every shipped hand, the closing benchmark's displaced box grasps:
    tests/fixtures/simox_contact_sets/make.py): the same decision for every set (tolerance: none)."""
    from pathlib import Path

    from graspbench.evaluation import simox_force_closure, simox_force_closure_many
    from graspbench.quality import simox_contact_wrenches
    from graspbench.quality.minnorm import hull_distance_decide_many

    rec = np.load(Path(__file__).parent / "fixtures" / "simox_contact_sets" / "sets.npz")
    scorer = _box_scorer()
    p = scorer.protocol
    W = simox_contact_wrenches(rec["points"], rec["normals"], scorer._simox_centre, scorer._simox_extent, None,
                               p.mu, p.cone_edges, p.simox_cone)
    rows = rec["counts"] * p.cone_edges
    starts = np.concatenate([[0], np.cumsum(rows)[:-1]])
    ref = np.array([simox_force_closure(W[a:a + r]) for a, r in zip(starts, rows)])
    fast = simox_force_closure_many(W, rows)
    assert set(rec["hand"].tolist()) >= {"armar3_right", "shadow_hand_right", "leap_hand_right", "robotiq_2f85",
                                          "parallel_gripper"}
    assert ref.any() and not ref.all()
    assert np.flatnonzero(fast != ref).tolist() == []
    # the compiled stage itself settles (nearly) every recorded set: the fallback is rare
    assert np.count_nonzero(hull_distance_decide_many(W, starts, rows, 1e-4, True) < 0) <= 4
    # the scorer's stacked entry point gives the same answers from the contacts
    assert scorer.force_closure_stacked(rec["points"], rec["normals"], rec["counts"]).tolist() == ref.tolist()


def test_simox_many_sets_equal_one_set_at_a_time_on_random_and_degenerate_sets():
    """The same comparison on 400 random Simox wrench sets on the box (0 to 6 contacts, pinches
    included), translated so that the origin lies around the 1e-4 slack, plus sets with a zero row
    and sets of fewer than 4 rows: identical decisions."""
    from graspbench.evaluation import simox_force_closure, simox_force_closure_many
    from graspbench.quality import simox_contact_wrenches

    scorer = _box_scorer()
    p = scorer.protocol
    rng = np.random.default_rng(3)
    sets = []
    for i in range(400):
        d = _random_directions(rng, int(rng.integers(1, 7)), pinch=bool(i % 2))
        W = simox_contact_wrenches(0.03 * d, -d, scorer._simox_centre, scorer._simox_extent, None, p.mu,
                                   p.cone_edges, p.simox_cone)
        W = W + rng.normal(size=6) * rng.choice([0.0, 1e-5, 1e-4, 1e-3])
        if i % 50 == 0:
            W = np.vstack([W, np.zeros(6)])
        sets.append(W)
    sets += [np.ones((3, 6)), np.zeros((0, 6))]
    rows = np.array([len(W) for W in sets])
    ref = np.array([len(W) > 0 and simox_force_closure(W) for W in sets])
    fast = simox_force_closure_many(np.concatenate(sets), rows)
    assert ref.any() and not ref.all()
    assert np.flatnonzero(fast != ref).tolist() == []


@pytest.mark.parametrize("protocol", ["simox", "classical", "soft"])
def test_stacked_force_closure_equals_the_list_form(protocol):
    """`force_closure_stacked` (contacts stacked, counts per set) gives `force_closure_many`'s answers
    for every protocol, empty sets included."""
    scorer = _box_scorer(protocol)
    rng = np.random.default_rng(4)
    points, normals = [], []
    for _ in range(120):
        k = int(rng.integers(0, 6))
        d = rng.normal(size=(k, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        points.append(0.03 * d)
        normals.append(-d)
    counts = np.array([len(P) for P in points])
    stacked = scorer.force_closure_stacked(np.concatenate(points), np.concatenate(normals), counts)
    one_by_one = [scorer.force_closure_points(P, N) for P, N in zip(points, normals)]
    assert stacked.tolist() == one_by_one


def test_displaced_poses_equal_the_per_copy_inversion_bit_for_bit():
    """`displaced_gcp_poses` (one batched inversion) against `invert(P[i]) @ T` per copy on 20 x 300
    sampled displacements: the same float64 numbers (tolerance: none), so the closings cannot move."""
    from scipy.spatial.transform import Rotation

    from graspbench.evaluation import displaced_gcp_poses, displaced_gcp_poses_reference
    from graspbench.quality import perturbation_matrices, sample_pose_perturbations

    for seed in range(20):
        rng = np.random.default_rng(seed)
        P = perturbation_matrices(sample_pose_perturbations(300, rng, 0.01, np.radians(5), True), rng.normal(size=3) * 0.05)
        T = make_pose(Rotation.from_rotvec(rng.normal(size=3)).as_matrix(), rng.normal(size=3) * 0.1)
        assert np.array_equal(displaced_gcp_poses(P, T), displaced_gcp_poses_reference(P, T)), seed


def test_robustness_without_a_nominal_equals_robustness_from_the_scored_nominal(setup):
    """Without `nominal`, robustness closes the nominal grasp but does not score it; the result is the
    one from `evaluate_grasp`'s nominal, with the engine and the naive loop alike."""
    hand, scene, mesh, T_gcp = setup
    scorer = GraspScorer("simox", mesh.vertices, mesh.faces, [0, 0, 0])
    for method in ("engine", "naive"):
        nominal = evaluate_grasp(scene, scorer, T_gcp, method=method)
        a = evaluate_robustness(scene, scorer, T_gcp, n=20, seed=3, method=method)
        b = evaluate_robustness(scene, scorer, T_gcp, n=20, seed=3, nominal=nominal, method=method)
        assert a.to_dict() == b.to_dict()


def test_the_flat_epsilon_reuses_the_set_s_classical_score(setup, monkeypatch):
    """With protocols whose perturbation count is the task's (not the preset's 300), the flat epsilon
    and Simox quality are still taken from the set's classical and simox scores, not computed again."""
    from graspbench.evaluation import ScorerSet
    from graspbench.quality import get_protocol

    hand, scene, mesh, T_gcp = setup
    group = ScorerSet([get_protocol(n, n_perturbations=50) for n in ("simox", "classical", "soft")],
                      mesh.vertices, mesh.faces, [0, 0, 0])
    calls = []
    for attr in ("_classical", "_simox"):
        ev = getattr(group.headline, attr)
        monkeypatch.setattr(ev, "evaluate", lambda *a, _f=ev.evaluate, **k: calls.append(1) or _f(*a, **k))
    e = evaluate_grasp(scene, group, T_gcp)
    assert e.epsilon == e.scores["classical"]["quality"] and e.simox_quality == e.scores["simox"]["quality"]
    assert e.epsilon > 0
    assert calls == [1]  # the headline (simox) is its own _simox: one evaluate, no second classical one
