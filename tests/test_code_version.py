"""The code version in the evaluation key covers every module whose code an evaluation runs (issue 22
point 11): in a fresh process, the centroid, the oracle and the shipped DCNN are built, fingerprinted
and hashed as `evaluate` does and one sample is evaluated (the centroid's: view, AVPP, closing, scoring,
a displaced copy; the DCNN's forward pass is left out, its compile costs minutes on 2 cores); every `graspbench.*` module it imported is either hashed into `code_version` (CODE_MODULES,
the DCNN's DCNN_MODULES, the method's own source) — and editing it changes the code version — or is in
CODE_EXCLUDED with the reason it cannot change a record."""

import inspect
import json
import subprocess
import sys
from fnmatch import fnmatch
from pathlib import Path

import pytest
from conftest import tiny_task, tiny_world

from graspbench import benchmark, paths
from graspbench.methods.registry import load_method
from graspbench.tasks import load_task

PKG = paths.REPO_ROOT / "graspbench"
DCNN = f"dcnn:{paths.REPO_ROOT / 'assets' / 'models' / 'table1-cpu'}"
TASK = tiny_task({"samples_per_object": 1, "perturbations": 1})
PROBE = """
import json, sys
from graspbench import benchmark
from graspbench.methods.registry import load_method
from graspbench.render import select_backend
from graspbench.tasks import load_task
task = load_task("tiny")
select_backend()
for spec in sys.argv[1:]:  # each method built, fingerprinted and hashed as evaluate does
    m = load_method(spec, task)
    benchmark.method_fingerprint(m, ["ball"])
    benchmark.code_version(m)
    benchmark.z_target(m, benchmark._exec_config(task))
# one sample evaluated (view, method, AVPP, closing, scoring, a displaced copy): the centroid's
job = {"run_key": "k", "task_path": str(task.path), "task_name": task.name, "task_config": task.config,
       "method": "centroid", "method_object": load_method("centroid", task), "object": "ball", "start": 0, "stop": 1}
benchmark.evaluate_chunk(job)
benchmark._close_objects()
print(json.dumps(sorted(n for n in sys.modules if n == "graspbench" or n.startswith("graspbench."))))
"""


def _file(module: str) -> Path:
    rel = module.split(".")[1:]
    p = PKG.joinpath(*rel)
    return p / "__init__.py" if p.is_dir() else p.with_suffix(".py")


def _rel(module: str) -> str:
    return _file(module).relative_to(PKG).as_posix()


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    """The graspbench modules a fresh process imports to evaluate one sample with each method."""
    mp, dirs = tiny_world(tmp_path_factory, TASK)
    out = subprocess.run([sys.executable, "-c", PROBE, "centroid", "oracle", DCNN], capture_output=True, text=True,
                         cwd=paths.REPO_ROOT, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    yield json.loads(out.stdout.strip().splitlines()[-1])
    mp.undo()


@pytest.fixture(scope="module")
def methods(imported):
    task = load_task("tiny")  # the private task of `imported` (its environment is still set)
    return {spec: load_method(spec, task) for spec in ("centroid", "oracle", DCNN)}


def _method_sources(methods) -> set[str]:
    """The source files of the methods' classes (code_version hashes them with the method)."""
    out = set()
    for m in methods.values():
        for cls in type(m).__mro__:
            f = Path(inspect.getsourcefile(cls) or "") if cls.__module__.startswith("graspbench") else None
            if f is not None and f.resolve().is_relative_to(PKG):
                out.add(f.resolve().relative_to(PKG).as_posix())
    return out


def _in_code_modules(rel: str) -> bool:
    return any(fnmatch(rel, pat) for pat in benchmark.CODE_MODULES + benchmark.DCNN_MODULES)


def _excluded(rel: str) -> str | None:
    return next((why for pat, why in benchmark.CODE_EXCLUDED.items() if fnmatch(rel, pat)), None)


def test_every_module_an_evaluation_imports_is_hashed_or_excluded_with_a_reason(imported, methods):
    files = [_rel(m) for m in imported]
    assert "benchmark.py" in files and "dataset/labels.py" in files and "training_depth.py" in files
    hashed = {f for f in files if _in_code_modules(f)} | _method_sources(methods)
    missing = [f for f in files if f not in hashed and not _excluded(f)]
    assert not missing, f"imported by an evaluation, neither in CODE_MODULES nor in CODE_EXCLUDED: {missing}"
    both = [f for f in files if f in hashed and _excluded(f)]
    assert not both, f"both hashed and excluded: {both}"
    assert all(len(why) > 20 for why in benchmark.CODE_EXCLUDED.values())  # a reason, not a placeholder


def test_the_exclusions_name_real_modules():
    every = [p.relative_to(PKG).as_posix() for p in PKG.rglob("*.py")]
    stale = [pat for pat in benchmark.CODE_EXCLUDED if not any(fnmatch(f, pat) for f in every)]
    assert not stale, f"CODE_EXCLUDED names no module: {stale}"


def test_editing_any_hashed_module_an_evaluation_imports_changes_the_code_version(imported, methods, monkeypatch):
    """A module of CODE_MODULES changes every method's code version; a method's own source, its method's."""
    before = {s: benchmark.code_version(m) for s, m in methods.items()}
    real = benchmark._read_source
    unchanged = []
    for rel in sorted({_rel(m) for m in imported}):
        if _excluded(rel):
            continue
        target = (PKG / rel).resolve()
        monkeypatch.setattr(benchmark, "_read_source",
                            lambda p, t=target: real(p) + (b"\n# edited\n" if p.resolve() == t else b""))
        changed = {s for s, m in methods.items() if benchmark.code_version(m) != before[s]}
        if (changed != set(methods)) if _in_code_modules(rel) and "model/" not in rel else not changed:
            unchanged.append((rel, sorted(set(methods) - changed)))
    monkeypatch.setattr(benchmark, "_read_source", real)
    assert not unchanged, f"editing these leaves these methods' code version unchanged: {unchanged}"
