"""The two backends of the parallel stages (graspbench.workunits): the local process pool and Ray.

Identical results — every grasp database, dataset shard and evaluation record is the same, bit for
bit, on the local pool with 1 or 2 workers and on a Ray cluster (a local one with 2 CPUs started by
this module and shut down at its end); a Ray worker killed mid-evaluation loses nothing; an
interrupted driver resumes; bad input (Ray missing, an unreachable address, a method that does not
pickle) is a named error. Real planning, rendering and MuJoCo on a 60 mm ball, as test_benchmark.

Records are compared without their "seconds" (compute time, the only field that is not a function of
the inputs); grasp databases by their payload (grasps, not the run's timing metadata).
"""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import tiny_task, tiny_world

ray = pytest.importorskip("ray")

from graspbench.benchmark import evaluate, results_folder, run_identity, work_dir  # noqa: E402
from graspbench.cli import main  # noqa: E402
from graspbench.dataset import build_dataset  # noqa: E402
from graspbench.grasp_db import db_path, read_db  # noqa: E402
from graspbench.methods import CentroidMethod  # noqa: E402
from graspbench.methods.registry import method_slug  # noqa: E402
from graspbench.planner import plan_objects  # noqa: E402
from graspbench.tasks import load_task, planner_config  # noqa: E402
from graspbench.workunits import BackendError, RayBackend, make_backend  # noqa: E402

HAND = "armar3_right"
TASK = tiny_task({"samples_per_object": 2, "perturbations": 5, "chunk_size": 1, "bootstrap": 50},
                 dataset={"samples_per_object": 4, "shard_size": 2}, planner={"seed": 0, "grasps": 8})


@pytest.fixture(scope="module", autouse=True)
def env(tmp_path_factory):
    """Private assets, task, cache, data (the ball's grasp database, planned in this process)."""
    mp, dirs = tiny_world(tmp_path_factory, TASK)
    data = dirs["data"]
    tasks = dirs["tasks"]
    task = load_task("tiny")
    plan_objects(["ball"], hand=HAND, config=planner_config(task.config["planner"]), seed=0, workers=1)
    yield {"data": data, "tasks": tasks}
    mp.undo()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster(env, tmp_path_factory):
    """A local Ray cluster of 2 CPUs for the module: `ray start --head --block` in its own process, with
    none of the package's folder variables (so its workers can only read what is shipped to them),
    joined by this process as a driver through `RayBackend(address=...)`; stopped at the end (the
    blocking `ray start` stops its processes on SIGTERM). Yields the address."""
    port = _free_port()
    ray_bin = Path(sys.executable).with_name("ray")
    env_head = {k: v for k, v in os.environ.items() if not k.startswith("GRASPBENCH_")}
    env_head.update(RAY_DEDUP_LOGS="0", RAY_USAGE_STATS_ENABLED="0")
    log = open(tmp_path_factory.mktemp("ray") / "head.log", "w")
    head = subprocess.Popen([str(ray_bin) if ray_bin.exists() else "ray", "start", "--head", "--block",
                             f"--port={port}", "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats"],
                            env=env_head, stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path_factory.mktemp("cwd"))
    address = f"127.0.0.1:{port}"
    backend = RayBackend(address=address)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                backend.start()
                break
            except BackendError:
                if time.monotonic() > deadline or head.poll() is not None:
                    raise
                time.sleep(0.5)
        assert backend.workers == 2
        yield address
    finally:
        backend.close()
        head.send_signal(signal.SIGTERM)
        try:
            head.wait(timeout=30)
        except subprocess.TimeoutExpired:
            head.kill()
        log.close()
        # `ray start` left its address for `ray.init()` / `--address auto` to find; the cluster is gone
        current = Path(tempfile.gettempdir()) / "ray" / "ray_current_cluster"
        try:
            if current.read_text().strip().endswith(f":{port}"):
                current.unlink()
        except OSError:
            pass


@pytest.fixture
def task():
    return load_task("tiny")


def use_data(monkeypatch, folder: Path, grasps_from: Path | None = None) -> Path:
    """Fresh data and results folders (with a copy of the grasp databases, when given)."""
    folder.mkdir(parents=True)
    if grasps_from is not None:
        shutil.copytree(grasps_from / "grasps", folder / "data" / "grasps", ignore=shutil.ignore_patterns(".lock"))
    monkeypatch.setenv("GRASPBENCH_DATA", str(folder / "data"))
    monkeypatch.setenv("GRASPBENCH_RESULTS", str(folder / "results"))
    return folder


def chunk_records(task, spec) -> list[dict]:
    """Every record of a run's chunk files, in (object, sample) order, without its compute time."""
    folder = work_dir(run_identity(task).name, method_slug(spec)) / "chunks"  # task~hash for an override
    out = [r for f in sorted(folder.glob("*.json")) for r in json.loads(f.read_text())["records"]]
    return [{k: v for k, v in r.items() if k != "seconds"} for r in sorted(out, key=lambda r: (r["object"], r["sample_index"]))]


def run_eval(task, spec, monkeypatch, folder, **kw) -> list[dict]:
    use_data(monkeypatch, folder, kw.pop("grasps_from", None))
    evaluate(task, spec, write_results=False, **kw)
    return chunk_records(task, spec)


# ---------------------------------------------------------------------- identical results
DCNN = f"dcnn:{Path(__file__).resolve().parent.parent / 'assets' / 'models' / 'table1-cpu'}"  # the shipped model


@pytest.mark.parametrize("spec", ["centroid", DCNN, "oracle"], ids=["centroid", "dcnn", "oracle"])
def test_evaluation_records_are_identical_on_one_or_two_local_workers_and_on_ray(cluster, task, env, spec, tmp_path,
                                                                                monkeypatch):
    t = task.with_overrides(evaluation={"samples_per_object": 3})
    events = []
    runs = {}
    runs["local-1"] = run_eval(t, spec, monkeypatch, tmp_path / "l1", workers=1, grasps_from=env["data"])
    if spec == "centroid":  # the local pool with two processes (as test_benchmark), once
        runs["local-2"] = run_eval(t, spec, monkeypatch, tmp_path / "l2", workers=2, grasps_from=env["data"])
    runs["ray"] = run_eval(t, spec, monkeypatch, tmp_path / "ray", backend="ray", progress=events.append,
                           grasps_from=env["data"])
    ref = runs["local-1"]
    assert len(ref) == 3 and any(r["status"] == "ok" for r in ref)
    for name, recs in runs.items():
        assert recs == ref, name
    # progress: the same events on Ray, ending with every sample counted
    assert events[0].kind == "start" and events[-1].done == events[-1].total == 3
    assert sum(e.kind == "chunk" for e in events) == 3


def test_dataset_shards_are_identical_on_the_local_pool_and_on_ray(cluster, task, env, tmp_path, monkeypatch):
    shards = {}
    for name, kw in {"local-1": {"workers": 1}, "local-2": {"workers": 2}, "ray": {"backend": "ray"}}.items():
        use_data(monkeypatch, tmp_path / name, env["data"])
        r = build_dataset(task, plan_missing=False, **kw)
        assert r.manifest["complete"] and r.manifest["counts"]["samples"] == 4
        shards[name] = ({p.name: p.read_bytes() for p in sorted((r.path / "shards").glob("*.npz"))},
                        [{k: v for k, v in s.items() if k != "seconds"} for s in r.manifest["shards"]])
    assert len(shards["local-1"][0]) == 2
    assert shards["local-2"] == shards["local-1"] and shards["ray"] == shards["local-1"]


def test_plan_then_dataset_build_gives_identical_npz_files_on_the_local_pool_and_on_ray(cluster, task, tmp_path,
                                                                                        monkeypatch):
    """Issue 22 point 5: each backend plans its own grasp database (its file differs: the run's timing)
    and builds the dataset from it; the shards refer to the database by content, so their bytes agree."""
    from graspbench.grasp_db import TIMING_META

    shards, dbs = {}, {}
    for name, kw in {"local-1": {"workers": 1}, "ray": {"backend": "ray"}}.items():
        use_data(monkeypatch, tmp_path / name)
        plan_objects(["ball"], hand=HAND, config=planner_config(task.config["planner"]), seed=0, **kw)
        dbs[name] = read_db(db_path(HAND, "ball"))
        r = build_dataset(task, plan_missing=False, **kw)
        assert r.manifest["complete"] and r.manifest["counts"]["samples"] == 4
        shards[name] = {p.name: p.read_bytes() for p in sorted((r.path / "shards").glob("*.npz"))}
    assert dbs["ray"].equals(dbs["local-1"]) and dbs["ray"].content_sha256 == dbs["local-1"].content_sha256
    timing = {k: v for k, v in dbs["ray"].meta.items() if k not in TIMING_META}
    assert timing == {k: v for k, v in dbs["local-1"].meta.items() if k not in TIMING_META}
    assert len(shards["local-1"]) == 2 and shards["ray"] == shards["local-1"]


def test_a_users_method_from_a_folder_travels_by_value(cluster, task, tmp_path, monkeypatch):
    """`package.module:Class` from a folder on the driver's path only: its code is pickled by value."""
    pkg = tmp_path / "user_methods_ray"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "mine.py").write_text(
        "from graspbench.methods import CentroidMethod\n\n"
        "class Shifted(CentroidMethod):\n"
        "    def predict(self, depth, camera=None):\n"
        "        T = super().predict(depth, camera)\n"
        "        T[2, 3] += 0.001\n"
        "        return T\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = "user_methods_ray.mine:Shifted"
    local = run_eval(task, spec, monkeypatch, tmp_path / "l1", workers=1)
    on_ray = run_eval(task, spec, monkeypatch, tmp_path / "ray", backend="ray")
    assert len(local) == 2 and all(r["status"] == "ok" for r in local)
    assert on_ray == local


def test_grasp_databases_are_identical_on_the_local_pool_and_on_ray(cluster, task, tmp_path, monkeypatch):
    cfg = planner_config(task.config["planner"]).with_(grasps=6)
    dbs = {}
    for name, kw in {"local-1": {"workers": 1}, "local-2": {"workers": 2}, "ray": {"backend": "ray"}}.items():
        use_data(monkeypatch, tmp_path / name)
        [r] = plan_objects(["ball"], hand=HAND, config=cfg, seed=3, **kw)
        assert r.status == "complete" and r.accepted == 6
        dbs[name] = read_db(db_path(HAND, "ball"))
    ref = dbs["local-1"]
    for name, db in dbs.items():  # every grasp array, and the attempts and outcomes that made them
        assert db.equals(ref), name
        assert (db.meta["attempts_done"], db.meta["outcomes"]) == (ref.meta["attempts_done"], ref.meta["outcomes"])


def test_run_command_on_ray_reproduces_the_local_table(cluster, task, tmp_path, monkeypatch, capsys):
    tables = {}
    for name, extra in {"local": ["--workers", "1"], "ray": ["--backend", "ray"]}.items():
        use_data(monkeypatch, tmp_path / name)
        assert main(["run", "--task", "tiny", "--method", "centroid", *extra]) == 0
        folder = results_folder("tiny", "centroid")
        tables[name] = (json.loads((folder / "table1.json").read_text())["table"], chunk_records(task, "centroid"))
        if name == "ray":
            assert json.loads((folder / "provenance.json").read_text())["backend"] == "ray"
    assert tables["ray"] == tables["local"]
    assert "backend ray" in capsys.readouterr().err


def test_python_m_graspbench_run_on_the_cluster_reproduces_the_local_results(cluster, task, tmp_path, monkeypatch):
    """`python -m graspbench run --backend ray --address HOST:PORT` as its own driver process."""
    use_data(monkeypatch, tmp_path / "local")
    assert main(["run", "--task", "tiny", "--method", "oracle", "--workers", "1"]) == 0
    local = (json.loads((results_folder("tiny", "oracle") / "table1.json").read_text())["table"],
             chunk_records(task, "oracle"), read_db(db_path(HAND, "ball")))
    use_data(monkeypatch, tmp_path / "ray")
    r = subprocess.run([sys.executable, "-m", "graspbench", "run", "--task", "tiny", "--method", "oracle",
                        "--backend", "ray", "--address", cluster], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "[3/4] plan" in r.stderr  # the grasp database was planned on the cluster too
    table = json.loads((results_folder("tiny", "oracle") / "table1.json").read_text())["table"]
    assert table == local[0] and chunk_records(task, "oracle") == local[1]
    assert read_db(db_path(HAND, "ball")).equals(local[2])


# ---------------------------------------------------------------------- faults
def _unit_pids() -> list[int]:
    """Ray worker processes running a unit now (their title is `ray::_graspbench_unit`)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if (d / "cmdline").read_bytes().startswith(b"ray::_graspbench_unit"):
                    out.append(int(d.name))
            except OSError:
                pass
    return out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="finds Ray's worker processes under /proc")
def test_a_ray_worker_killed_mid_evaluation_loses_nothing(cluster, task, env, tmp_path, monkeypatch):
    t = task.with_overrides(evaluation={"samples_per_object": 6})
    reference = run_eval(t, "centroid", monkeypatch, tmp_path / "local", workers=1)
    killed: list[int] = []

    def kill_one(ev) -> None:  # after the first finished chunk, kill a worker that is running another
        if ev.kind != "chunk" or killed:
            return
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not killed:
            pids = _unit_pids()
            if pids:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])
            else:
                time.sleep(0.05)

    recs = run_eval(t, "centroid", monkeypatch, tmp_path / "ray", backend="ray", progress=kill_one)
    assert killed, "no Ray worker was running a unit to kill"
    assert recs == reference


def test_an_interrupted_ray_run_resumes_locally_to_the_same_records(cluster, task, tmp_path, monkeypatch):
    t = task.with_overrides(evaluation={"samples_per_object": 3})
    reference = run_eval(t, "random", monkeypatch, tmp_path / "straight", workers=1)
    use_data(monkeypatch, tmp_path / "resumed")
    part = evaluate(t, "random", backend="ray", max_chunks=2, write_results=False)  # "interrupted" after 2 chunks
    assert part.new_samples == 2
    rest = evaluate(t, "random", workers=1, write_results=False)
    assert rest.kept_samples == 2 and rest.new_samples == 1
    assert chunk_records(t, "random") == reference


# ---------------------------------------------------------------------- bad input
def test_ray_not_installed_is_one_line_saying_how_to_install_it(task, monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(BackendError, match=r'pip install "graspbench\[ray\]"'):
        make_backend("ray")
    use_data(monkeypatch, tmp_path / "x")
    assert main(["run", "--task", "tiny", "--method", "centroid", "--backend", "ray"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'pip install "graspbench[ray]"' in err[0], err


def test_an_unreachable_address_is_a_named_error_within_seconds_and_writes_nothing(task, tmp_path, monkeypatch,
                                                                                   capsys):
    folder = use_data(monkeypatch, tmp_path / "x")
    address = f"127.0.0.1:{_free_port()}"
    t0 = time.monotonic()
    assert main(["run", "--task", "tiny", "--method", "centroid", "--backend", "ray", "--address", address]) == 2
    assert time.monotonic() - t0 < 30
    err = capsys.readouterr().err
    assert f"the Ray cluster at '{address}' is unreachable" in err
    for cmd in (["plan", "--objects", "ball"], ["dataset", "build", "--task", "tiny"]):
        assert main([*cmd, "--backend", "ray", "--address", address]) == 2
        assert "unreachable" in capsys.readouterr().err
    with pytest.raises(BackendError, match="unreachable"):
        evaluate(task, "centroid", backend=RayBackend(address=address))
    # something that answers, but not Ray (Ray itself would retry it for minutes)
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen()

        def answer():
            conn, _ = srv.accept()
            with conn:
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\n")

        threading.Thread(target=answer, daemon=True).start()
        other = f"127.0.0.1:{srv.getsockname()[1]}"
        t0 = time.monotonic()
        with pytest.raises(BackendError, match="something answers there, but not Ray"):
            evaluate(task, "centroid", backend=RayBackend(address=other))
        assert time.monotonic() - t0 < 30
    assert not (folder / "results").exists()
    assert not (folder / "data" / "evaluations").exists() and not (folder / "data" / "datasets").exists()
    assert not (folder / "data" / "grasps").exists()


def test_address_auto_pointing_at_a_stopped_cluster_is_a_named_error_within_seconds(tmp_path, monkeypatch):
    """`ray start` leaves its address in <RAY_TMPDIR>/ray/ray_current_cluster; after the cluster is gone,
    `--address auto` would make Ray retry it for minutes. A driver process of its own (this one is joined)."""
    folder = use_data(monkeypatch, tmp_path / "x")
    (tmp_path / "raytmp" / "ray").mkdir(parents=True)
    (tmp_path / "raytmp" / "ray" / "ray_current_cluster").write_text(f"127.0.0.1:{_free_port()}")
    env = {**os.environ, "RAY_TMPDIR": str(tmp_path / "raytmp")}
    env.pop("RAY_ADDRESS", None)
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "graspbench", "run", "--task", "tiny", "--method", "centroid",
                        "--backend", "ray", "--address", "auto"], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and time.monotonic() - t0 < 60
    assert "from ray_current_cluster" in r.stderr and "unreachable" in r.stderr, r.stderr
    assert not (folder / "results").exists()


class Unpicklable(CentroidMethod):
    name = "unpicklable"

    def __init__(self):
        self.lock = threading.Lock()


def test_a_method_that_cannot_be_sent_to_workers_is_a_named_error_before_any_unit(cluster, task, tmp_path,
                                                                               monkeypatch):
    use_data(monkeypatch, tmp_path / "x")
    with pytest.raises(BackendError, match=r"method 'unpicklable' \(Unpicklable\) cannot be sent to Ray workers"):
        evaluate(task, "unpicklable", method=Unpicklable(), backend="ray", write_results=False)
    assert not list((work_dir("tiny", "unpicklable") / "chunks").glob("*.json"))


def test_the_local_backend_takes_no_address():
    with pytest.raises(BackendError, match="--address needs --backend ray"):
        make_backend("local", address="auto")
    with pytest.raises(BackendError, match="unknown backend 'spark'"):
        make_backend("spark")
    assert make_backend("local", workers=1).in_process and not make_backend("local", workers=2).in_process
    np.testing.assert_equal(make_backend(None).name, "local")
