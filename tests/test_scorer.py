"""The learned grasp scorer (`dcnn-score`): candidates, what they see, the network and its training loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graspbench.candidates import TILTS, candidates, height_maps
from graspbench.methods import is_rigid_transform
from graspbench.render import PinholeCamera

CAM = PinholeCamera(64, 64, math.radians(55.0), 0.05, 3.0)


def _box_depth(z=0.4, half=12):
    d = np.zeros((64, 64), np.float32)
    d[32 - half:32 + half, 32 - half // 2:32 + half // 2] = z   # a tall flat face, facing the camera
    return d


def test_candidates_are_rigid_poses_at_the_visible_centroid_with_the_approach_near_the_viewing_ray():
    from graspbench.methods.baselines import surface_centroid

    d = _box_depth()
    C = candidates(d, CAM, rolls=6, tilt=math.radians(25))
    assert C.shape == (len(TILTS) * 6, 4, 4) and all(is_rigid_transform(T) for T in C)
    c = surface_centroid(d, CAM)
    np.testing.assert_allclose(C[:, :3, 3], np.broadcast_to(c, (len(C), 3)))
    ray = c / np.linalg.norm(c)
    angles = np.degrees(np.arccos(np.clip(C[:, :3, 2] @ ray, -1, 1)))
    np.testing.assert_allclose(angles[:6], 0.0, atol=1e-6)       # untilted: GCP +z on the ray
    np.testing.assert_allclose(angles[6:], 25.0, atol=1e-6)      # tilted by 25°
    rolls = C[:6, :3, 1]                                          # six rolls: distinct finger directions
    assert np.linalg.matrix_rank(rolls) >= 2 and len({tuple(np.round(r, 6)) for r in rolls}) == 6


def test_height_maps_see_the_surface_and_ignore_a_shift_along_the_approach():
    d = _box_depth()
    C = candidates(d, CAM, rolls=4)
    M = height_maps(d, CAM, C, n=16, half=0.08)
    assert M.shape == (len(C), 16, 16, 2) and M.dtype == np.float32
    assert M[..., 1].sum(axis=(1, 2)).min() > 0                   # every candidate sees the face
    assert np.all((M[..., 0] >= 0) & (M[..., 0] <= 1))
    assert np.all(M[..., 0][M[..., 1] == 0] == 1.0)               # empty cells read "nothing there"
    shifted = C.copy()
    shifted[:, :3, 3] -= 0.03 * shifted[:, :3, 2]                 # 3 cm back along the approach (as AVPP)
    np.testing.assert_allclose(height_maps(d, CAM, shifted, n=16, half=0.08), M, atol=1e-6)
    # the untilted candidates rolled by 90° see the tall face turned by 90° in their frame
    occ0, occ1 = M[0, ..., 1], M[1, ..., 1]
    assert occ0.sum() == pytest.approx(occ1.sum(), rel=0.15) and not np.array_equal(occ0, occ1)


def _fake_data(tmp_path, n_views=12, per_view=10, seed=0):
    """Labelled maps where the label is the occupancy of the map's left half (a learnable rule)."""
    rng = np.random.default_rng(seed)
    X = (rng.random((n_views * per_view, 24, 24, 2)) < 0.5).astype(np.float32)
    y = X[:, :, :12, 1].mean(axis=(1, 2)).astype(np.float32)
    y = (y > 0.5).astype(np.float32)
    objects = np.array(["a"] * (per_view * 8) + ["golf_ball"] * (per_view * (n_views - 8)))
    path = tmp_path / "data.npz"
    np.savez(path, maps=X, robustness=y, force_closure=y > 0.5, view=np.repeat(np.arange(n_views), per_view),
             candidate=np.tile(np.arange(per_view), n_views), object=objects, key=np.array("k"),
             config=np.array('{"rolls": 2, "tilt_deg": 25.0, "grid": 24, "half": 0.1, "depth_range": 0.15}'))
    return path


def test_the_scorer_trains_resumes_and_loads(tmp_path):
    from graspbench.model.scorer import Scorer, ScorerConfig, train

    data = _fake_data(tmp_path)
    cfg = ScorerConfig(epochs=3, batch_size=16, conv=(4, 8), dense=8, val_objects=("golf_ball",))
    final = train(cfg, data, tmp_path / "m")
    assert final["samples"] == {"train": 80, "val": 40} and np.isfinite(final["val"]["loss"])
    assert 0 <= final["val"]["picked"] <= final["val"]["best_candidate"] <= 1
    rows = (tmp_path / "m" / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("epoch,") and len(rows) == 4
    s = Scorer(tmp_path / "m")
    X = np.load(data)["maps"][:5]
    assert s.scores(X).shape == (5,)
    # resumed from epoch 3 with more epochs: continues, keeps the earlier rows
    train(ScorerConfig(**{**cfg.__dict__, "epochs": 4}), data, tmp_path / "m", resume=True)
    assert len((tmp_path / "m" / "metrics.csv").read_text().splitlines()) == 5


def test_scorer_method_picks_its_best_scored_candidate(tmp_path):
    from graspbench.methods.scorer import ScorerMethod
    from graspbench.model.scorer import ScorerConfig, train

    data = _fake_data(tmp_path)
    train(ScorerConfig(epochs=1, batch_size=16, conv=(4, 8), dense=8, val_objects=("golf_ball",)), data, tmp_path / "m")
    m = ScorerMethod(tmp_path / "m")
    d = _box_depth()
    T = m.predict(d, CAM)
    C = candidates(d, CAM, rolls=2)
    assert is_rigid_transform(T) and m.last_scores.shape == (len(C),)
    np.testing.assert_allclose(T, C[int(np.argmax(m.last_scores))])
    with pytest.raises(ValueError, match="camera"):
        m.predict(d, None)


def test_a_scorer_folder_without_its_parameters_is_a_named_error(tmp_path):
    from graspbench.errors import GraspbenchError
    from graspbench.model.scorer import Scorer

    (tmp_path / "scorer.json").write_text("{}")
    with pytest.raises(GraspbenchError, match="without params.msgpack.*--config scorer"):
        Scorer(tmp_path)
