"""The multi-hypothesis head (graspbench.model.hypotheses), its targets (graspbench.model.targets), the
`dcnn-mh` method, the Z-compensation target and the paired comparison against a baseline."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspbench.methods import DcnnMethod, is_rigid_transform
from graspbench.model.config import ConfigError, get_config
from graspbench.model.hypotheses import (
    matrix_to_sixd,
    multi_loss_terms,
    pack_targets,
    selected_errors,
    sixd_to_matrix,
    to_poses,
    unpack_targets,
)
from graspbench.model.infer import InferenceError, load_checkpoint
from graspbench.model.targets import nearest_grasps
from graspbench.model.train import ArraySource, synthetic_arrays, train_and_evaluate
from graspbench.transforms import make_pose

TINY_MH = get_config("tiny-mh")
# float32 Gram–Schmidt of an exact rotation's columns: round-off of unit vectors
SIXD_ATOL = 1e-6


def _rotations(n, seed):
    return Rotation.random(n, random_state=seed).as_matrix()


def test_sixd_round_trip_and_gram_schmidt_gives_rotations():
    R = _rotations(50, 1)
    back = np.asarray(sixd_to_matrix(jnp.asarray(matrix_to_sixd(R), jnp.float32)))
    np.testing.assert_allclose(back, R, atol=SIXD_ATOL)
    raw = np.random.default_rng(2).normal(size=(40, 6)).astype(np.float32)  # any 6-vector → a rotation
    M = np.asarray(sixd_to_matrix(jnp.asarray(raw)))
    np.testing.assert_allclose(np.einsum("nji,njk->nik", M, M), np.broadcast_to(np.eye(3), M.shape), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(M), 1.0, atol=1e-5)


def _out(pos, R, logits):
    """(B, K, 10) network output from positions (B, K, 3), rotations (B, K, 3, 3), logits (B, K)."""
    return jnp.asarray(np.concatenate([pos, matrix_to_sixd(R), logits[..., None]], axis=-1), jnp.float32)


def test_the_winner_is_the_hypothesis_nearest_any_target_and_only_it_is_pulled():
    cfg = TINY_MH.loss  # 2 targets, wta_epsilon 0.05
    rng = np.random.default_rng(3)
    tpos = rng.normal(scale=0.05, size=(1, 2, 3)) + [0, 0, 0.42]
    trot = _rotations(2, 4)[None]
    label = jnp.asarray(pack_targets(np.stack([make_pose(r, p) for r, p in zip(trot[0], tpos[0])])[None]))
    # hypothesis 1 sits exactly on target 1; 0 and 2 are far away
    pos = np.stack([tpos[0, 0] + 0.2, tpos[0, 1], tpos[0, 0] - 0.3])[None]
    R = np.stack([_rotations(1, 5)[0], trot[0, 1], _rotations(1, 6)[0]])[None]
    logits = np.array([[0.0, 0.0, 0.0]])
    out = _out(pos, R, logits)
    terms = multi_loss_terms(out, label, cfg)
    assert float(terms.dpos) == pytest.approx(0.0, abs=1e-4) and float(terms.drot) == pytest.approx(0.0, abs=1e-3)
    g = np.asarray(jax.grad(lambda o: multi_loss_terms(o, label, cfg).loss)(out))
    # a non-winner is pulled with the relaxed share ε/(K−1) of d_k, whose position gradient is a unit vector / θ
    share = cfg.wta_epsilon / (3 - 1)
    assert np.linalg.norm(g[0, 0, :3]) == pytest.approx(share / cfg.theta, rel=1e-3)
    assert np.linalg.norm(g[0, 2, :3]) == pytest.approx(share / cfg.theta, rel=1e-3)
    # the confidence logits are pushed towards the winner (1)
    assert g[0, 1, 9] < 0 and g[0, 0, 9] > 0 and g[0, 2, 9] > 0
    # the selected hypothesis is the most confident one, measured against the target nearest it
    pe, re = selected_errors(_out(pos, R, np.array([[0.0, 5.0, 0.0]])), label, cfg)
    assert float(pe[0]) == pytest.approx(0.0, abs=1e-6) and float(re[0]) == pytest.approx(0.0, abs=1e-3)
    pe, _ = selected_errors(_out(pos, R, np.array([[5.0, 0.0, 0.0]])), label, cfg)
    assert float(pe[0]) == pytest.approx(np.linalg.norm(pos[0, 0] - tpos[0, 0]), rel=1e-5)


def test_pack_and_unpack_targets_are_inverse_and_to_poses_gives_rigid_poses():
    R, p = _rotations(6, 7), np.random.default_rng(8).normal(size=(6, 3))
    P = np.stack([make_pose(r, t) for r, t in zip(R, p)]).reshape(2, 3, 4, 4)
    tp, tr = unpack_targets(jnp.asarray(pack_targets(P)), 3)
    np.testing.assert_allclose(np.asarray(tp), P[..., :3, 3], atol=1e-6)
    np.testing.assert_allclose(np.asarray(tr), P[..., :3, :3], atol=1e-6)
    T, conf = to_poses(_out(P[..., :3, 3], P[..., :3, :3], np.array([[0.0, 1.0, 2.0], [3.0, 0.0, 0.0]])))
    assert T.shape == (2, 3, 4, 4) and conf.shape == (2, 3)
    np.testing.assert_allclose(conf.sum(axis=1), 1.0)
    assert np.argmax(conf[0]) == 2 and np.argmax(conf[1]) == 0
    assert all(is_rigid_transform(t) for t in T.reshape(-1, 4, 4))
    np.testing.assert_allclose(T, P, atol=SIXD_ATOL)


def test_nearest_grasps_puts_the_papers_label_first_in_ascending_penalty():
    from graspbench.dataset import grasp_penalties, phi_pose, select_grasp

    rng = np.random.default_rng(9)
    grasps = np.stack([make_pose(r, t) for r, t in zip(_rotations(40, 10), rng.normal(scale=0.05, size=(40, 3)))])
    views = np.stack([make_pose(r, [0, 0, 0.42]) for r in _rotations(5, 11)])
    phi = phi_pose()
    near = nearest_grasps(views, grasps, phi, 0.04, np.pi / 16, 6)
    for v, n in zip(views, near):
        cam = v @ grasps
        i, _ = select_grasp(cam, phi, 0.04, np.pi / 16)
        np.testing.assert_allclose(n[0], cam[i], atol=1e-12)
        pen = grasp_penalties(n, phi, 0.04, np.pi / 16)
        assert np.all(np.diff(pen) >= -1e-12)
    assert nearest_grasps(views[:1], grasps[:2], phi, 0.04, np.pi / 16, 4).shape == (1, 4, 4, 4)  # repeats the last


def _multi_data(n=32, seed=0, targets=2):
    """Synthetic images (`synthetic_arrays`) with their pose label as the first target and a second target
    10 cm to the side, turned 90° about the approach (a second mode)."""
    from graspbench.transforms import pose_from_xyz_rpy, rotation_about

    depth, label = synthetic_arrays(n, 32, 32, seed=seed)
    P = np.stack([pose_from_xyz_rpy(l[:3], l[3:]) for l in label.astype(np.float64)])
    other = P.copy()
    other[:, :3, 3] += [0.1, 0, 0]
    other[:, :3, :3] = other[:, :3, :3] @ rotation_about([0, 0, 1], np.pi / 2)
    return depth, pack_targets(np.stack([P, other][:targets], axis=1))


@pytest.fixture(scope="module")
def mh_model(tmp_path_factory):
    cfg = TINY_MH.override({"train.num_steps": 8})
    depth, label = _multi_data()
    train, val = ArraySource.split(depth, label, 0.25, cfg.train.seed)
    wd = tmp_path_factory.mktemp("mh")
    result = train_and_evaluate(cfg, wd, train, val_source=val)
    return cfg, wd, result, depth


def test_a_multi_head_model_trains_and_predicts_its_most_confident_hypothesis(mh_model):
    cfg, wd, result, depth = mh_model
    assert result.steps == 8 and np.isfinite(result.final_val["pos_err_mm"])
    pred = load_checkpoint(wd)
    assert pred.multi
    T, conf = pred.predict_hypotheses(depth[:5, ..., 0])
    assert T.shape == (5, 3, 4, 4) and conf.shape == (5, 3)
    chosen = pred.predict_poses(depth[:5, ..., 0])
    np.testing.assert_allclose(chosen, T[np.arange(5), np.argmax(conf, axis=1)])
    # one image (the transposed first dense kernel) vs the batch: two compiled graphs, float32 round-off
    one = pred.predict_poses(depth[0, ..., 0])
    np.testing.assert_allclose(one[0], chosen[0], atol=1e-5)
    labels = pred.predict_labels(depth[:2, ..., 0])
    assert labels.shape == (2, 6)
    m = DcnnMethod(wd)
    assert all(is_rigid_transform(t) for t in m.predict_batch(depth[:3, ..., 0]))
    single = load_checkpoint(wd)
    with pytest.raises(InferenceError, match="32×32"):
        single.predict_hypotheses(np.zeros((40, 40), np.float32))


def test_training_rejects_labels_of_the_wrong_width(tmp_path):
    from graspbench.model.sources import TrainingError

    depth, label = synthetic_arrays(16, 32, 32, seed=1)  # (N, 6): the rpy head's labels
    with pytest.raises(TrainingError, match=r"label \(4, 24\)"):
        train_and_evaluate(TINY_MH.override({"train.num_steps": 2}), tmp_path / "w", ArraySource(depth, label))


def test_multi_head_configuration_is_checked():
    with pytest.raises(ConfigError, match="geodesic"):
        TINY_MH.override({"loss.variant": "paper"})
    with pytest.raises(ConfigError, match="head"):
        TINY_MH.override({"model.head": "quaternion"})
    with pytest.raises(ConfigError, match="hypotheses"):
        get_config("tiny").override({"model.hypotheses": 3})
    assert get_config("mh").train.val_objects and get_config("mh").model.output_shape == (8, 10)


def test_dcnn_mh_method_needs_a_multi_head_checkpoint(monkeypatch, tmp_path):
    from graspbench.methods.registry import MethodError, dcnn_checkpoint, load_method
    from graspbench.tasks import load_task

    task = load_task("smoke")
    assert dcnn_checkpoint(task, "mh") == "table1-mh"
    with pytest.raises(MethodError, match="single-pose head"):
        # the shipped single-pose model passed as a multi-head one
        monkeypatch.setattr("graspbench.methods.registry.dcnn_checkpoint", lambda t, preset="cpu": "table1-cpu")
        load_method("dcnn-mh", task)


def test_z_compensation_targets_the_papers_42_cm_unless_told_to_use_the_training_depth():
    from graspbench.benchmark import z_target
    from graspbench.execution import ExecutionConfig, ExecutionError

    class M:
        training_depth = 0.3949

    assert z_target(M(), ExecutionConfig()) == pytest.approx(0.42)
    assert z_target(M(), ExecutionConfig(z_target="training")) == pytest.approx(0.3949)
    assert z_target(object(), ExecutionConfig(z_target="training")) == pytest.approx(0.42)
    assert z_target(M(), ExecutionConfig.from_section({"distance": 0.5})) == pytest.approx(0.5)
    with pytest.raises(ExecutionError, match="z_target"):
        ExecutionConfig(z_target="mean")


def _records(fc, objects=("a", "b"), n=20, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for o in objects:
        for k in range(n):
            v = float(rng.random() < fc[o])
            out.append({"object": o, "sample_index": k, "status": "ok", "valid": True, "force_closure": bool(v),
                        "robustness": v, "robustness_valid": v, "quality": 0.1 * v})
    return out


def test_paired_difference_on_the_same_views():
    from graspbench.paired import paired_difference

    base = _records({"a": 0.5, "b": 0.5}, seed=1)
    same = paired_difference(base, base)
    for m in same["measures"].values():
        assert m["difference"] == 0 and m["ci"] == [0.0, 0.0] and m["ties"] == 2
    better = [dict(r, robustness=1.0, robustness_valid=1.0, force_closure=True) if r["object"] == "a" else r for r in base]
    d = paired_difference(better, base)
    fa = 1.0 - np.mean([r["robustness"] for r in base if r["object"] == "a"])
    m = d["measures"]["force_closure"]
    assert m["difference"] == pytest.approx(fa / 2) and m["wins"] == 1 and m["ties"] == 1 and m["losses"] == 0
    assert m["ci"][0] <= m["difference"] <= m["ci"][1]
    assert d["pairs"] == 40 and d["unmatched"] == 0
    # an invalid grasp scores 0 whatever the record says (report.sample_values), and unmatched samples are counted
    worse = [dict(r, valid=False) for r in base[:5]] + base[5:-3]
    w = paired_difference(worse, base)
    assert w["unmatched"] == 3 and w["measures"]["force_closure"]["difference"] <= 0


def test_paired_comparison_reads_the_baselines_samples_csv(tmp_path):
    from graspbench.benchmark import write_samples_csv
    from graspbench.paired import against_baseline, markdown, records_from_samples_csv

    base = _records({"a": 0.3, "b": 0.6}, seed=2)
    (tmp_path / "centroid").mkdir()
    write_samples_csv(tmp_path / "centroid" / "samples.csv", base)
    back = records_from_samples_csv(tmp_path / "centroid" / "samples.csv")
    assert [r["robustness"] for r in back] == [r["robustness"] for r in base]
    assert against_baseline(base, tmp_path, "centroid") is None           # the baseline itself
    assert against_baseline(base, tmp_path / "nothing", "dcnn") is None   # no baseline run
    out = against_baseline(base, tmp_path, "dcnn")
    assert out["measures"]["force_closure"]["difference"] == 0 and len(out["baseline_samples_sha256"]) == 64
    text = "\n".join(markdown(out))
    assert "Paired against `centroid`" in text and "+0.0" in text
