"""One view-drawing function for training and evaluation (graspbench.views.draw_view): with
[dataset.noise] on, an evaluation view is noisy exactly as a training view drawn from the same stream;
with noise off, the views of the committed Table I results are reproduced. Real rendering."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from conftest import make_private_assets, private_environment

from graspbench import paths
from graspbench.benchmark import EvaluationConfig, ObjectEvaluator, view_rng
from graspbench.dataset import ObjectSampler, SampleConfig
from graspbench.tasks import load_task
from graspbench.views import ObjectGeometry, draw_view

TASK = """name = "noisy"
hand = "armar3_right"
[objects]
train = ["ball"]
eval = ["ball"]
[camera]
width = 96
height = 96
[dataset.noise]
sigma = 0.002
sigma_quadratic = 0.001
dropout = 0.05
"""


@pytest.fixture
def noisy_task(tmp_path_factory):
    mp = pytest.MonkeyPatch()  # undone after the test: the next test sees the repository's assets
    root = tmp_path_factory.mktemp("assets")
    make_private_assets(root, {"ball": ("sphere", "radius = 0.03")})
    tasks = tmp_path_factory.mktemp("tasks")
    (tasks / "noisy.toml").write_text(TASK)
    private_environment(mp, tmp_path_factory, assets=root, tasks=tasks, data=tmp_path_factory.mktemp("data"))
    yield load_task("noisy")
    mp.undo()


def test_evaluation_views_are_noisy_exactly_as_training_views(noisy_task, monkeypatch):
    from graspbench.dataset import sampling as dataset  # ObjectSampler draws from sampling.sample_rng
    from graspbench.execution import HandPolytopes
    from graspbench.hands import load_hand

    hand = load_hand(noisy_task.config["hand"])
    cfg = EvaluationConfig(seed=5)
    ev = ObjectEvaluator(noisy_task, "ball", hand, HandPolytopes.from_hand(hand, None), cfg)
    sc = SampleConfig.from_section(noisy_task.config["dataset"])
    assert sc.noise.enabled
    # the training sampler, drawing from the evaluation's stream of each sample
    monkeypatch.setattr(dataset, "sample_rng", lambda seed, name, k: view_rng(cfg.seed, name, k))
    sampler = ObjectSampler(ev.geom, np.eye(4)[None], ev.camera, sc, renderer=ev.renderer)
    try:
        for k in range(3):
            T, depth = ev.view(k)
            s = sampler.sample(k)
            np.testing.assert_array_equal(T, s.object_pose)
            np.testing.assert_array_equal(depth, s.depth)
            clean = ev.depth(T)
            assert not np.array_equal(depth, clean)  # the noise model was applied
            assert ((clean > 0) & (depth == 0)).any()  # dropout
    finally:
        ev.close()


@pytest.mark.parametrize("obj", ["bleach", "hammer7"])
def test_noise_free_views_reproduce_the_committed_table1_quick_samples(obj):
    """The views of results/table1-quick (made before evaluation used draw_view) are drawn again
    pixel for pixel: the same object-pixel count for the first 6 samples."""
    from graspbench.render import DepthRenderer

    table = paths.REPO_ROOT / "results" / "table1-quick" / "dcnn" / "samples.csv"
    rows = {int(r["sample_index"]): int(r["object_pixels"]) for r in csv.DictReader(table.open()) if r["object"] == obj}
    task = load_task(paths.REPO_ROOT / "tasks" / "table1-quick.toml")
    sc = SampleConfig.from_section(task.config["dataset"])
    assert not (sc.noise and sc.noise.enabled)
    seed = EvaluationConfig.from_section(task.config["evaluation"]).seed
    geom = ObjectGeometry.load(obj)
    cam = task.camera()
    r = DepthRenderer.for_mesh(geom.vertices, geom.faces, cam, name=obj)
    try:
        got = {k: draw_view(view_rng(seed, obj, k), geom, cam, sc, r)[0].object_pixels for k in range(6)}
    finally:
        r.close()
    assert got == {k: rows[k] for k in range(6)}
