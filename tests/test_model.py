"""The DCNN: architecture, LRN and max-pool against direct implementations, the loss on hand-computed
cases, training (one step, resume, NaN rejection), checkpoints, inference and the CLI. No mocks.

Everything trains the `tiny` configuration (32×32 input, ~1.7 k parameters) on small generated images;
only the parameter count looks at `paper`, through `jax.eval_shape` (nothing allocated).
"""

import json
import math
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from graspbench.methods import DcnnMethod, GraspMethod, is_rigid_transform
from graspbench.model import checkpoint as ckpt
from graspbench.model.config import PRESETS, Config, ConfigError, get_config
from graspbench.model.dcnn import build_model, init_params, lrn, max_pool, param_count
from graspbench.model.infer import InferenceError, Predictor, load_checkpoint, random_predictor
from graspbench.model.loss import geodesic_angle, loss_terms, rpy_to_matrix, wrap_angle
from graspbench.model.train import (
    ArraySource,
    BadBatchError,
    DatasetSource,
    TrainingError,
    create_train_state,
    make_train_step,
    split_indices,
    synthetic_arrays,
    train_and_evaluate,
)
from graspbench.transforms import rpy_to_matrix as np_rpy_to_matrix

TINY = get_config("tiny")


def _data(n=32, seed=0):
    return synthetic_arrays(n, 32, 32, seed=seed)


def _params_bytes(folder):
    return (folder / ckpt.PARAMS_FILE).read_bytes()


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny model trained 10 steps without interruption (crosses two epoch boundaries: 24 training
    samples, batch 4 → 6 steps per epoch), checkpoints every 4 steps."""
    cfg = TINY.override({"train.num_steps": 10})
    depth, label = _data(32)
    train, val = ArraySource.split(depth, label, 0.25, cfg.train.seed)
    wd = tmp_path_factory.mktemp("uninterrupted")
    result = train_and_evaluate(cfg, wd, train, val_source=val)
    return cfg, wd, result, (depth, label)


# ---------------------------------------------------------------------- architecture
def test_paper_configuration_has_the_papers_61_5_million_parameters():
    n = param_count(get_config("paper"))  # eval_shape: no 246 MB allocation
    assert abs(n - 61.5e6) <= 0.5e6
    assert n == 61_619_590  # conv 1,664 + 102,464; dense 61,440,384 + 73,920 + 1,158 ('SAME': 200 → 100 → 50)
    assert param_count(get_config("cpu")) < 2e6 and param_count(TINY) < 5e3


def test_output_shape_and_dtype():
    params = init_params(TINY, jax.random.key(0))
    out = build_model(TINY).apply({"params": params}, jnp.full((3, 32, 32, 1), 0.42))
    assert out.shape == (3, 6) and out.dtype == jnp.float32
    for name in ("paper", "cpu"):
        cfg = get_config(name)
        shape = jax.eval_shape(lambda p, x: build_model(cfg).apply({"params": p}, x),
                               jax.eval_shape(lambda: init_params(cfg, jax.random.key(0))),
                               jax.ShapeDtypeStruct((2, 200, 200, 1), jnp.float32))
        assert shape.shape == (2, 6)


def _lrn_loop(x, r, bias, alpha, beta):
    """tf.nn.local_response_normalization, written out: sqr_sum over channels [c − r, c + r]."""
    out = np.empty_like(x, dtype=np.float64)
    C = x.shape[-1]
    for idx in np.ndindex(x.shape[:-1]):
        for c in range(C):
            s = sum(float(x[idx + (k,)]) ** 2 for k in range(max(0, c - r), min(C, c + r + 1)))
            out[idx + (c,)] = x[idx + (c,)] / (bias + alpha * s) ** beta
    return out


def test_lrn_matches_a_direct_loop_and_its_gradient_matches_autodiff():
    x = np.random.default_rng(0).normal(0, 20, (2, 3, 2, 11)).astype(np.float32)  # large: the denominator matters
    for r, bias, alpha, beta in ((4, 1.0, 0.001 / 9, 0.75), (2, 2.0, 0.01, 0.5)):
        np.testing.assert_allclose(np.asarray(lrn(jnp.asarray(x), r, bias, alpha, beta)), _lrn_loop(x, r, bias, alpha, beta),
                                   rtol=2e-6, atol=1e-6)  # float32 arithmetic against float64

        def plain(v):  # the same formula, differentiated by JAX (no custom VJP)
            sq = jnp.stack([jnp.sum(v[..., max(0, c - r):c + r + 1] ** 2, -1) for c in range(v.shape[-1])], -1)
            return v / (bias + alpha * sq) ** beta

        w = jnp.asarray(np.random.default_rng(1).normal(size=x.shape).astype(np.float32))
        g1 = jax.grad(lambda v: jnp.sum(w * lrn(v, r, bias, alpha, beta)))(jnp.asarray(x))
        g2 = jax.grad(lambda v: jnp.sum(w * plain(v)))(jnp.asarray(x))
        np.testing.assert_allclose(np.asarray(g1), np.asarray(g2), rtol=1e-4, atol=1e-6)


def test_max_pool_values_and_gradient_equal_flax_including_ties():
    import flax.linen as nn

    x = jnp.asarray(np.round(np.random.default_rng(2).normal(size=(2, 9, 10, 3)) * 2) / 2, jnp.float32)  # many ties
    w = jnp.arange(1.0, 4.0)
    for window, stride, padding in ((3, 2, "SAME"), (3, 2, "VALID"), (2, 2, "SAME"), (3, 3, "SAME")):
        ours = lambda v: jnp.sum(jnp.sin(max_pool(v, window, stride, padding)) * w)
        ref = lambda v: jnp.sum(jnp.sin(nn.max_pool(v, (window, window), (stride, stride), padding)) * w)
        # two compiled graphs: the pooled values are exact (max), the weighted sums are float32 round-off
        assert float(ours(x)) == pytest.approx(float(ref(x)), rel=1e-6, abs=1e-6)
        np.testing.assert_allclose(np.asarray(jax.grad(ours)(x)), np.asarray(jax.grad(ref)(x)), rtol=1e-6, atol=1e-7)


# ---------------------------------------------------------------------- loss
def _labels(pos, rpy):
    return jnp.asarray(np.concatenate([np.atleast_2d(pos), np.atleast_2d(rpy)], axis=1), jnp.float32)


def test_loss_on_hand_computed_examples():
    cfg = TINY.loss
    theta, omega = 0.02, math.pi / 16
    assert cfg.theta == theta and cfg.omega == omega and cfg.variant == "paper"
    # positions only: errors of 20 mm and 40 mm → mean 30 mm → ΔPos = (0.03 / 0.02)² = 2.25
    label = _labels([[0, 0, 0.42], [0.01, 0, 0.4]], [[0, 0, 0], [0.1, 0.2, 0.3]])
    pred = _labels([[0.02, 0, 0.42], [0.01, 0.04, 0.4]], [[0, 0, 0], [0.1, 0.2, 0.3]])
    t = loss_terms(pred, label, cfg)
    assert float(t.dpos) == pytest.approx(2.25, rel=1e-5) and float(t.drot) == pytest.approx(0.0, abs=1e-9)
    assert float(t.loss) == pytest.approx(2.25, rel=1e-5) and float(t.pos_err_mm) == pytest.approx(30.0, rel=1e-5)
    # rotation only: roll off by π/16 in one sample, 0 in the other → mean π/32 → ΔRot = 0.25
    pred = _labels([[0, 0, 0.42], [0.01, 0, 0.4]], [[omega, 0, 0], [0.1, 0.2, 0.3]])
    for variant in ("paper", "wrapped", "geodesic"):
        t = loss_terms(pred, label, TINY.override({"loss.variant": variant}).loss)
        assert float(t.drot) == pytest.approx(0.25, rel=1e-4) and float(t.dpos) == pytest.approx(0.0, abs=1e-9)
        assert float(t.rot_err_deg) == pytest.approx(math.degrees(omega) / 2, rel=1e-4)


def test_the_paper_loss_breaks_at_plus_minus_pi_and_the_variants_do_not():
    label = _labels([0, 0, 0.42], [0, 0, math.pi - 0.01])
    pred = _labels([0, 0, 0.42], [0, 0, -math.pi + 0.01])  # 0.02 rad apart as rotations
    omega = math.pi / 16
    drot = {v: float(loss_terms(pred, label, TINY.override({"loss.variant": v}).loss).drot)
            for v in ("paper", "wrapped", "geodesic")}
    assert drot["paper"] == pytest.approx(((2 * math.pi - 0.02) / omega) ** 2, rel=1e-4)  # ≈ 1011
    assert drot["wrapped"] == pytest.approx((0.02 / omega) ** 2, rel=2e-3)
    assert drot["geodesic"] == pytest.approx((0.02 / omega) ** 2, rel=2e-3)
    t = loss_terms(pred, label, TINY.loss)  # the metric is geodesic whatever the loss
    assert float(t.rot_err_deg) == pytest.approx(math.degrees(0.02), rel=2e-3)
    assert float(wrap_angle(jnp.float32(math.pi))) == pytest.approx(math.pi)
    assert float(wrap_angle(jnp.float32(-math.pi))) == pytest.approx(math.pi)  # (−π, π]


def test_rotations_match_transforms_and_the_geodesic_angle_matches_scipy():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    a, b = rng.uniform(-3, 3, (20, 3)), rng.uniform(-3, 3, (20, 3))
    np.testing.assert_allclose(np.asarray(rpy_to_matrix(jnp.asarray(a))), np.stack([np_rpy_to_matrix(r) for r in a]), atol=2e-6)
    want = [Rotation.from_matrix(np_rpy_to_matrix(x).T @ np_rpy_to_matrix(y)).magnitude() for x, y in zip(a, b)]
    np.testing.assert_allclose(np.asarray(geodesic_angle(jnp.asarray(a), jnp.asarray(b))), want, atol=1e-5)


def test_the_loss_gradient_is_finite_at_zero_error():
    label = _labels([[0, 0, 0.42]], [[0.1, 0.2, 0.3]])
    for variant in ("paper", "wrapped", "geodesic"):
        g = jax.grad(lambda p: loss_terms(p, label, TINY.override({"loss.variant": variant}).loss).loss)(label)
        assert np.isfinite(np.asarray(g)).all()


# ---------------------------------------------------------------------- configuration
def test_configs_round_trip_through_json_and_reject_unknown_fields():
    for name in PRESETS:
        cfg = get_config(name)
        assert Config.from_dict(json.loads(cfg.to_json())) == cfg
    with pytest.raises(ConfigError, match="unknown fields"):
        TINY.override({"train.learning_rat": 1.0})
    with pytest.raises(ConfigError, match="loss.variant"):
        TINY.override({"loss.variant": "quaternion"})
    with pytest.raises(ConfigError, match="unknown config preset"):
        get_config("huge")
    p = get_config("paper").model
    assert (p.input_height, p.conv_features, p.dense_features, p.padding, get_config("paper").train.batch_size) == \
        (200, (64, 64), (384, 192), "SAME", 128)


# ---------------------------------------------------------------------- training
def test_one_training_step_reduces_the_loss_on_a_fixed_batch():
    depth, label = _data(8)
    state = create_train_state(TINY)
    model = build_model(TINY)
    loss = lambda params: float(loss_terms(model.apply({"params": params}, depth), label, TINY.loss).loss)
    before = loss(state.params)
    state, metrics = make_train_step(TINY, 1)(state, jnp.asarray(depth), jnp.asarray(label))
    assert float(metrics["loss"]) == pytest.approx(before, rel=1e-5)  # the step reports the loss it descended
    assert int(state.step) == 1 and loss(state.params) < before


def test_training_writes_config_metrics_curve_checkpoints_and_export(trained):
    cfg, wd, result, _ = trained
    assert result.steps == 10 and result.final_val["samples"] == 8
    assert ckpt.read_config(wd) == cfg
    steps = (wd / "metrics_steps.csv").read_text().splitlines()
    assert steps[0].startswith("step,epoch,loss") and len(steps) == 11
    epochs = (wd / "metrics_epochs.csv").read_text().splitlines()
    assert len(epochs) == 1 + 2  # end of epoch 0 (step 6) and the end (step 10)
    m = json.loads((wd / "metrics.json").read_text())
    assert len(m["steps"]) == 10 and m["final_val"]["samples"] == 8
    assert (wd / "loss_curve.png").stat().st_size > 10_000
    assert ckpt.latest_step(wd) == 10 and sorted(int(p.name) for p in (wd / "checkpoints").iterdir()) == [8, 10]  # keep 2
    assert (wd / ckpt.PARAMS_FILE).is_file()


def test_resume_after_k_steps_equals_an_uninterrupted_run(trained, tmp_path):
    cfg, wd, _, (depth, label) = trained
    train, val = ArraySource.split(depth, label, 0.25, cfg.train.seed)
    part = train_and_evaluate(cfg, tmp_path, train, val_source=val, stop_after=5)  # "interrupted" after step 5
    assert part.steps == 5 and ckpt.latest_step(tmp_path) == 5
    with pytest.raises(TrainingError, match="resume"):
        train_and_evaluate(cfg, tmp_path, train, val_source=val)  # no silent overwrite
    rest = train_and_evaluate(cfg, tmp_path, train, val_source=val, resume=True)
    assert rest.resumed_from == 5 and rest.steps == 10
    assert _params_bytes(tmp_path) == _params_bytes(wd)  # bit for bit
    a = [r.split(",")[:8] for r in (wd / "metrics_steps.csv").read_text().splitlines()]
    b = [r.split(",")[:8] for r in (tmp_path / "metrics_steps.csv").read_text().splitlines()]
    assert a == b  # same batches, same losses, step by step
    ea = [r.split(",")[:10] for r in (wd / "metrics_epochs.csv").read_text().splitlines()]
    eb = [r.split(",")[:10] for r in (tmp_path / "metrics_epochs.csv").read_text().splitlines()]
    assert ea == eb


def test_a_batch_with_nan_depth_is_rejected_naming_the_step_and_sample(tmp_path):
    depth, label = _data(16)
    src = ArraySource(depth, label)
    third = next(b for i, b in enumerate(src.epoch(TINY.train.seed, 0, 4)) if i == 2)  # the batch of step 3
    bad = int(third[2]["index"][1])
    depth[bad, 5, 7, 0] = np.nan
    with pytest.raises(BadBatchError, match=rf"step 3 .*sample 1 of the batch \(dataset index {bad}\)"):
        train_and_evaluate(TINY.override({"train.checkpoint_every_steps": 2}), tmp_path, ArraySource(depth, label))
    rows = (tmp_path / "metrics_steps.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == [1, 2]  # step 3 never ran
    assert ckpt.latest_step(tmp_path) == 2


def test_split_is_seeded_and_disjoint():
    a, b = split_indices(100, 0.1, 0)
    assert len(b) == 10 and not set(a) & set(b) and len(a) + len(b) == 100
    assert np.array_equal(split_indices(100, 0.1, 0)[1], b) and not np.array_equal(split_indices(100, 0.1, 1)[1], b)


def _write_dataset(folder, depth, label, shard_size=5):
    """A dataset folder in graspbench.dataset's format (manifest + checksummed shards), by hand."""
    from graspbench.dataset import Sample, npz_bytes, shard_arrays

    (folder / "shards").mkdir(parents=True)
    shards = []
    for obj_i, obj in enumerate(("a", "b")):
        rows = np.arange(obj_i, len(depth), 2)
        for s, g in enumerate(range(0, len(rows), shard_size)):
            samples = [Sample(obj, int(k), depth[r, ..., 0], np.eye(4), np.eye(4), label[r].astype(np.float64), 0, 0.0,
                              0.42, 1, {"no_fit": 0, "empty": 0, "border": 0}) for k, r in enumerate(rows[g:g + shard_size], g)]
            name = f"shards/{obj}-{s:04d}.npz"
            (folder / name).write_bytes(npz_bytes(shard_arrays(samples, obj, s, 0)))
            shards.append({"file": name, "object": obj, "samples": len(samples)})
    manifest = {"format": "graspbench depth dataset", "format_version": 1, "objects": {"a": {}, "b": {}},
                "shards": shards, "complete": True,
                "camera": {"width": 32, "height": 32, "fovy": math.radians(55), "near": 0.05, "far": 3.0}}
    (folder / "manifest.json").write_text(json.dumps(manifest))


def test_dataset_source_streams_every_training_sample_once_per_epoch_and_trains(tmp_path):
    depth, label = _data(26)
    _write_dataset(tmp_path / "ds", depth, label)
    train, val = DatasetSource.split(tmp_path / "ds", val_fraction=0.2, seed=0, pool_shards=2)
    assert train.num_samples + val.num_samples == 26 and val.num_samples == 5
    seen = []
    for d, l, meta in train.epoch(0, 0, 4):
        assert d.shape == (4, 32, 32, 1) and d.dtype == np.float32
        seen.extend(meta["index"].tolist())
    assert len(seen) == len(set(seen)) == train.num_samples // 4 * 4 and not set(seen) & set(val.indices.tolist())
    assert [m["index"].tolist() for _, _, m in train.epoch(0, 0, 4)] == [m["index"].tolist() for _, _, m in train.epoch(0, 0, 4)]
    assert [m["index"].tolist() for _, _, m in train.epoch(0, 1, 4)] != [m["index"].tolist() for _, _, m in train.epoch(0, 0, 4)]
    skipped = [m["index"].tolist() for _, _, m in train.epoch(0, 0, 4, start=2)]
    assert skipped == [m["index"].tolist() for _, _, m in train.epoch(0, 0, 4)][2:]
    # manifest order: object a's shards, then b's; sample g of the dataset has the depth we wrote
    order = np.concatenate([np.arange(0, 26, 2), np.arange(1, 26, 2)])
    d, l, meta = next(iter(val.epoch(0, 0, 8)))
    np.testing.assert_allclose(d[..., 0], depth[order[meta["index"]], ..., 0], atol=5.1e-5)  # 0.1 mm storage
    np.testing.assert_allclose(l, label[order[meta["index"]]], atol=1e-6)
    r = train_and_evaluate(TINY.override({"train.num_steps": 3}), tmp_path / "wd", train, val_source=val)
    assert r.steps == 3 and r.final_val["samples"] == 5


# ---------------------------------------------------------------------- checkpoints and inference
# Two compiled graphs (the training state's apply vs the loaded checkpoint's predict) may fuse and order
# float32 sums differently per CPU (14/30 elements differed by up to 6e-8 on an AMD EPYC): the parity is
# to float32 round-off of the network's outputs (|y| < ~10), not bit equality.
CKPT_RTOL, CKPT_ATOL = 1e-5, 1e-6


def test_checkpoint_save_then_load_gives_identical_predictions(trained):
    cfg, wd, _, (depth, _) = trained
    state_params = ckpt.restore(wd, create_train_state(cfg))[0].params
    direct = np.asarray(build_model(cfg).apply({"params": state_params}, depth[:5]))
    loaded = load_checkpoint(wd)
    np.testing.assert_allclose(loaded.predict_labels(depth[:5]), direct.astype(np.float64),
                               rtol=CKPT_RTOL, atol=CKPT_ATOL)
    one = loaded.predict_labels(depth[0, ..., 0])  # the single-image path (transposed dense kernel)
    np.testing.assert_allclose(one[0], direct[0], rtol=CKPT_RTOL, atol=CKPT_ATOL)
    no_export = wd.parent / "no_export"
    shutil.copytree(wd, no_export, ignore=shutil.ignore_patterns(ckpt.PARAMS_FILE, ".lock"))
    np.testing.assert_allclose(load_checkpoint(no_export).predict_labels(depth[:5]), direct.astype(np.float64),
                               rtol=CKPT_RTOL, atol=CKPT_ATOL)


def test_training_writes_the_training_depth_that_the_dcnn_method_reads(trained):
    from graspbench import training_depth

    cfg, wd, _, (depth, _) = trained
    stat = training_depth.read(wd)
    train_rows = split_indices(len(depth), 0.25, cfg.train.seed)[0]
    d = depth[train_rows, ..., 0].astype(np.float64)
    expect = np.mean([img[img > 0].mean() for img in d])
    assert stat["mean_m"] == pytest.approx(expect, abs=1e-9) and stat["images"] == len(train_rows)
    assert DcnnMethod(wd).training_depth == stat["mean_m"]


def test_dcnn_method_returns_rigid_transforms_and_rejects_wrong_sizes(trained):
    cfg, wd, _, (depth, _) = trained
    method = DcnnMethod(wd)
    assert isinstance(method, GraspMethod) and method.name == f"dcnn:{wd.name}"
    T = method.predict(depth[0, ..., 0], camera=object())  # any camera object: the DCNN needs none
    assert T.shape == (4, 4) and T.dtype == np.float64 and is_rigid_transform(T)
    Ts = method.predict_batch(depth[:3, ..., 0])
    assert Ts.shape == (3, 4, 4) and all(is_rigid_transform(t) for t in Ts)
    np.testing.assert_allclose(Ts[0], T, atol=1e-5)
    labels = method.predict_labels(depth[:1, ..., 0])[0]
    np.testing.assert_allclose(T[:3, 3], labels[:3], atol=1e-6)
    np.testing.assert_allclose(T[:3, :3], np_rpy_to_matrix(labels[3:]), atol=1e-6)
    with pytest.raises(InferenceError, match="32×32"):
        method.predict(np.zeros((40, 40), np.float32))
    with pytest.raises(InferenceError, match="NaN"):
        method.predict(np.full((32, 32), np.nan, np.float32))
    rnd = DcnnMethod(predictor=random_predictor(TINY))
    assert is_rigid_transform(rnd.predict(depth[1, ..., 0]))


def test_cli_train_synthetic_then_predict_draws_the_grasp(tmp_path, capsys):
    import matplotlib.image

    from graspbench.cli import main

    wd = tmp_path / "m"
    assert main(["train", "--synthetic", "24", "--config", "tiny", "--steps", "2", "--workdir", str(wd)]) == 0
    out = capsys.readouterr()
    assert "SYNTHETIC" in out.err and out.out.strip().splitlines()[-1] == str(wd)
    depth, _ = _data(1, seed=9)
    np.save(tmp_path / "d.npy", depth[0, ..., 0])
    png = tmp_path / "p.png"
    assert main(["predict", "--checkpoint", str(wd), "--depth", str(tmp_path / "d.npy"), "--out", str(png)]) == 0
    text = capsys.readouterr().out
    assert "GCP position" in text and "camera.json" in text and text.strip().splitlines()[-1] == str(png)
    img = matplotlib.image.imread(png)
    assert img.shape[0] > 300 and np.std(img[..., :3]) > 0.05
    assert main(["predict", "--checkpoint", str(tmp_path / "nothing"), "--depth", str(tmp_path / "d.npy"), "--out", str(png)]) == 2
