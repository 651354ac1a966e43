"""Content hashes cover content only (issue 22 point 5): a grasp database's content hash is over its
arrays and configuration, never its timing; datasets and the oracle refer to databases by content, so
planning the same grasps again (`plan --force`) recomputes nothing downstream.

Real planning, rendering and evaluation on a 60 mm ball with a private task, as test_backends."""

import numpy as np
import pytest
from conftest import tiny_task, tiny_world

from graspbench.benchmark import evaluate
from graspbench.dataset import build_dataset, read_shard
from graspbench.grasp_db import TIMING_META, GraspDatabase, db_path, read_db, write_db
from graspbench.methods.baselines import OracleMethod
from graspbench.planner import plan_objects
from graspbench.tasks import load_task, planner_config

HAND = "armar3_right"
TASK = tiny_task({"samples_per_object": 2, "perturbations": 3, "chunk_size": 1, "bootstrap": 20},
                 dataset={"samples_per_object": 4, "shard_size": 2}, planner={"seed": 0, "grasps": 6})


@pytest.fixture(scope="module")
def task(tmp_path_factory):
    mp, dirs = tiny_world(tmp_path_factory, TASK)
    yield load_task("tiny")
    mp.undo()


def _database(**meta) -> GraspDatabase:
    grasp = {"poses": np.eye(4), "preshape": "", "joints": np.zeros(2), "contact_link": np.array([0, 1]),
             "contact_points": np.zeros((2, 3)), "contact_normals": np.tile([0.0, 0.0, 1.0], (2, 1)),
             "contact_distances": np.zeros(2), "force_closure": True, "quality": 0.1, "epsilon": 0.05,
             "simox_quality": 0.2, "attempt": 3, "surface_points": np.zeros(3), "surface_normals": [0.0, 0.0, 1.0],
             "retreat": 0.01, "retries": 0}
    base = {"hand": HAND, "object": "ball", "seed": 0, "config": {"grasps": 1}, "joint_names": ["a", "b"],
            "link_names": ["l0", "l1"], "seconds": 1.5, "cpu_seconds": 2.5, "message": "1 grasp in 4 attempts, 1.5 s"}
    return GraspDatabase.from_grasps({**base, **meta}, [grasp])


def test_content_hash_covers_grasps_and_configuration_not_timing(tmp_path):
    ref = _database()
    slow = _database(seconds=99.0, cpu_seconds=180.0, message="1 grasp in 4 attempts, 99.0 s")
    assert set(TIMING_META) == {"seconds", "cpu_seconds", "message"}
    assert slow.content_sha256 == ref.content_sha256
    write_db(ref, tmp_path / "a.npz")
    write_db(slow, tmp_path / "b.npz")
    assert ref.payload_sha256 != slow.payload_sha256  # the file checksum still covers everything
    assert read_db(tmp_path / "b.npz").content_sha256 == ref.content_sha256  # and survives the round trip
    assert _database(config={"grasps": 2}).content_sha256 != ref.content_sha256
    assert _database(seed=1).content_sha256 != ref.content_sha256
    moved = _database()
    moved.arrays["poses"] = moved.arrays["poses"].copy()
    moved.arrays["poses"][0, 0, 3] = 1e-9
    assert moved.content_sha256 != ref.content_sha256


def test_replanning_identical_grasps_recomputes_nothing_downstream(task):
    """plan, dataset build, oracle evaluation; then `plan --force` (same grasps, other timing): the
    dataset keeps every shard (same bytes), the oracle's fingerprint and records are kept."""
    cfg = planner_config(task.config["planner"])
    plan_objects(["ball"], hand=HAND, config=cfg, seed=0, workers=1)
    first = read_db(db_path(HAND, "ball"))
    r1 = build_dataset(task, workers=1, plan_missing=False)
    shards = {p.name: p.read_bytes() for p in (r1.path / "shards").glob("*.npz")}
    assert len(shards) == 2
    assert str(read_shard(r1.path / "shards" / "ball-0000.npz")["grasp_db_sha256"]) == first.content_sha256
    oracle = OracleMethod.for_task(task)
    digest = oracle.input_digests(["ball"])
    e1 = evaluate(task, "oracle", write_results=False, workers=1)
    assert e1.new_samples == 2

    [again] = plan_objects(["ball"], hand=HAND, config=cfg, seed=0, workers=1, force=True)
    assert "replaced" in again.message
    second = read_db(db_path(HAND, "ball"))
    assert second.equals(first) and second.content_sha256 == first.content_sha256
    assert second.meta["seconds"] != first.meta["seconds"]  # the file differs: its timing
    assert second.payload_sha256 != first.payload_sha256

    r2 = build_dataset(task, workers=1, plan_missing=False)
    assert (r2.new_shards, r2.kept_shards, r2.rewritten) == (0, 2, [])
    assert {p.name: p.read_bytes() for p in (r2.path / "shards").glob("*.npz")} == shards
    assert OracleMethod.for_task(task).input_digests(["ball"]) == digest
    e2 = evaluate(task, "oracle", write_results=False, workers=1)
    assert (e2.new_samples, e2.kept_samples) == (0, 2)
