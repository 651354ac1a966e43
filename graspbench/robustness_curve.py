"""Robustness curves: the force-closure rate of already-evaluated grasps as the pose error grows.

Table I's "Average Force Closure" is the force-closure rate over copies of each grasp with the object
displaced by at most ±10 mm / ±5° (`evaluate_robustness`, the protocol's bounds). A curve repeats that
with both bounds multiplied by each of `scales` (default 0.25, 0.5, 1, 1.5, 2), on the grasps a run
executed, so methods can be compared on how fast their grasps degrade. It is cheap by design: a few
valid grasps per object and a few dozen displaced copies each (every size is in the JSON and on the plot).

Where the grasps come from (`load_grasps`):

* ``chunks`` — the evaluation chunks `data/evaluations/<task>/<method>/chunks/*.json` that
  `python -m graspbench run` writes (the executed pose T_cam_gcp and the object pose T_cam_obj of
  every sample). Only chunks written under the run key recorded in the results' table1.json count.
* ``recompute`` — the first samples of each object re-executed with the evaluation code itself
  (`graspbench.benchmark.evaluate_chunk` with no perturbations: the same view, method, AVPP and nominal
  grasp, which depend only on (seed, object, k)), each checked against the run's samples.csv (valid and
  nominal force closure must agree; disagreements are counted in the JSON). This is what the
  committed site uses, since `data/` is not in the repository.

Seeds: the displaced copies of grasp (object o, sample k) come from
`SeedSequence(seed, spawn_key=(object_key(o), k, CURVE_STREAM))` with the task's evaluation seed; the same
unit draws are used at every scale (common random numbers), so a curve's points differ only by the scale.
Both denominators are kept: ``rate_all`` counts copies that start in collision as failures (Table I's
choice), ``rate_valid`` leaves them out. Rates are over valid grasps only (invalid grasps have no curve).
"""

from __future__ import annotations

import copy
import json
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from graspbench.errors import GraspbenchError

CURVE_STREAM = 3  # third spawn-key entry: the view streams use 1, Table I's perturbations 2
DEFAULT_SCALES = (0.25, 0.5, 1.0, 1.5, 2.0)
FORMAT_VERSION = 1


class CurveError(GraspbenchError, RuntimeError):
    """A curve that cannot be computed: no grasps to start from, a bad configuration."""


@dataclass(frozen=True)
class CurveConfig:
    """The size of the experiment. objects: names (None: the task's evaluation objects);
    samples_per_object: valid grasps per object (the first ones by sample index); perturbations:
    displaced copies per grasp and scale; scales: multipliers of the protocol's position (m) and
    orientation (rad) bounds; bootstrap: resamples of the 95% CI over grasps."""

    objects: tuple[str, ...] | None = None
    samples_per_object: int = 4
    perturbations: int = 20
    scales: tuple[float, ...] = DEFAULT_SCALES
    bootstrap: int = 500

    def __post_init__(self) -> None:
        if int(self.samples_per_object) < 1 or int(self.perturbations) < 1 or int(self.bootstrap) < 1:
            raise CurveError("samples_per_object, perturbations and bootstrap must be >= 1")
        if not self.scales or any(not (float(s) >= 0.0 and np.isfinite(s)) for s in self.scales):
            raise CurveError(f"scales must be finite and >= 0, got {self.scales}")


@dataclass
class Grasp:
    """One executed, valid grasp: `T_cam_obj`, `T_cam_gcp` (4, 4) float64, m, camera frame; the run's
    robustness for it (Table I's per-sample value) where known."""

    object: str
    sample_index: int
    T_cam_obj: np.ndarray
    T_cam_gcp: np.ndarray
    table_robustness: float | None = None

    @property
    def T_obj_gcp(self) -> np.ndarray:
        """(4, 4) float64: the executed GCP pose in the object frame."""
        from graspbench.transforms import invert

        return invert(self.T_cam_obj) @ self.T_cam_gcp


@dataclass
class GraspSource:
    """The grasps a curve is computed on and where they came from."""

    kind: str  # "chunks" or "recompute"
    grasps: list[Grasp]
    checked: int = 0  # recompute: samples compared with samples.csv
    mismatches: list[str] = field(default_factory=list)


def _results_meta(results: Path) -> dict[str, Any]:
    try:
        return json.loads((results / "table1.json").read_text()).get("meta", {}) or {}
    except (OSError, ValueError):
        return {}


def _samples_csv(results: Path) -> dict[tuple[str, int], dict[str, str]]:
    import csv

    path = results / "samples.csv"
    if not path.is_file():
        return {}
    with path.open(newline="") as f:
        return {(r["object"], int(r["sample_index"])): r for r in csv.DictReader(f)}


def _select(records: list[dict], objects: list[str], per_object: int) -> list[Grasp]:
    out = []
    for name in objects:
        recs = sorted((r for r in records if r.get("object") == name and r.get("status", "ok") == "ok"
                       and r.get("valid") and r.get("T_cam_gcp") is not None),
                      key=lambda r: int(r["sample_index"]))
        for r in recs[:per_object]:
            out.append(Grasp(name, int(r["sample_index"]), np.asarray(r["T_cam_obj"], dtype=np.float64),
                             np.asarray(r["T_cam_gcp"], dtype=np.float64),
                             None if r.get("robustness") is None else float(r["robustness"])))
    return out


def load_grasps(task, method_spec: str, cfg: CurveConfig, *, recompute: bool = False) -> GraspSource:
    """The valid executed grasps of `method_spec` on `task` (see the module docstring).

    Without `recompute`, only the evaluation chunks are read; none there is a `CurveError` that says
    what to run first."""
    from graspbench.benchmark import results_folder, work_dir
    from graspbench.methods.registry import method_slug

    slug = method_slug(method_spec)
    objects = list(cfg.objects or task.config["objects"]["eval"])
    # the run on exactly these objects (`run --objects`) when there is one, else the task's
    own = curve_folder(task, method_spec, cfg).parent.name
    name = own if (results_folder(own, slug) / "table1.json").is_file() else task.name
    results = results_folder(name, slug)
    if not recompute:
        chunk_dir = work_dir(name, slug) / "chunks"
        key = _results_meta(results).get("evaluation_key")
        records = []
        for path in sorted(chunk_dir.glob("*.json")) if chunk_dir.is_dir() else []:
            try:
                c = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if isinstance(c, dict) and (key is None or c.get("key") == key):
                records += [r for r in c.get("records", []) if r.get("object") in objects]
        if not records:
            raise CurveError(
                f"no evaluation chunks of task {task.name!r}, method {method_spec!r} in {chunk_dir}"
                + (f" written under the run key {key} of {results / 'table1.json'}" if key else "")
                + f"; run `python -m graspbench run --task {task.name} --method {method_spec}` first (it writes "
                "them), or pass --recompute to re-execute the first samples of each object (cheap; checked "
                "against samples.csv)")
        return GraspSource("chunks", _select(records, objects, cfg.samples_per_object))
    return _recompute(task, method_spec, objects, cfg, results)


def _recompute(task, method_spec: str, objects: list[str], cfg: CurveConfig, results: Path) -> GraspSource:
    """Re-execute samples 0.. of each object with the evaluation code (no perturbations) until
    `samples_per_object` valid grasps are found (at most 4× as many samples), checking each against
    samples.csv."""
    from graspbench.benchmark import EvaluationConfig, evaluate_chunk
    from graspbench.render import select_backend

    ecfg = EvaluationConfig.from_section(task.config.get("evaluation"))
    rows = _samples_csv(results)
    config = copy.deepcopy(task.config)
    config.setdefault("evaluation", {})["perturbations"] = 0
    select_backend()
    grasps: list[Grasp] = []
    checked, mismatches = 0, []
    limit = min(ecfg.samples_per_object, 4 * cfg.samples_per_object)
    for name in objects:
        found, start = 0, 0
        while found < cfg.samples_per_object and start < limit:
            stop = min(start + cfg.samples_per_object, limit)
            job = {"run_key": f"robustness-curve:{task.name}:{method_spec}", "task_path": str(task.path),
                   "task_name": task.name, "task_config": config, "method": method_spec, "object": name,
                   "start": start, "stop": stop}
            chunk = evaluate_chunk(job)
            for r in chunk["records"]:
                row = rows.get((name, int(r["sample_index"])))
                if row is not None:
                    checked += 1
                    want = (row["valid"] == "True", row["force_closure"] == "True")
                    got = (bool(r.get("valid")), bool(r.get("force_closure")))
                    if want != got:
                        mismatches.append(f"{name} #{r['sample_index']}: samples.csv valid/FC {want}, recomputed {got}")
                        continue
                    r["robustness"] = float(row["robustness"])
                else:
                    r["robustness"] = None
                if found < cfg.samples_per_object and r.get("status") == "ok" and r.get("valid"):
                    grasps += _select([r], [name], 1)
                    found += 1
            start = stop
    _close_worker()
    return GraspSource("recompute", grasps, checked, mismatches)


def _close_worker() -> None:
    from graspbench import benchmark

    benchmark._close_objects()
    benchmark._WORKER["context"] = None


def _scaled(scorer, scale: float):
    """A copy of `scorer` whose protocol's perturbation bounds are multiplied by `scale`."""
    s = copy.copy(scorer)
    p = scorer.protocol
    s.protocol = p.with_overrides(perturbation_pos_bound=p.perturbation_pos_bound * scale,
                                  perturbation_ori_bound=p.perturbation_ori_bound * scale)
    return s


def _ci(values: np.ndarray, n_boot: int, key: str) -> list[float | None]:
    """95% percentile bootstrap CI of the mean of `values` (n,), seeded by `key`."""
    if len(values) == 0:
        return [None, None]
    rng = np.random.default_rng(zlib.crc32(key.encode()))
    B = values[rng.integers(0, len(values), size=(n_boot, len(values)))].mean(axis=1)
    lo, hi = np.percentile(B, [2.5, 97.5])
    return [float(lo), float(hi)]


def compute_curve(task, method_spec: str, source: GraspSource, cfg: CurveConfig,
                  progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Re-run `evaluate_robustness` on every grasp of `source` at every scale; the curve as a JSON dict.

    Per scale: `rate_all` / `rate_valid` (mean over grasps of the per-grasp rates; see the module
    docstring), their 95% bootstrap CI over grasps, and per-object means; per grasp the counts."""
    from graspbench.benchmark import EvaluationConfig
    from graspbench.dataset import object_key
    from graspbench.evaluation import evaluate_grasp, evaluate_robustness
    from graspbench.hands import load_hand
    from graspbench.objects import load_object
    from graspbench.planner import scorer_for
    from graspbench.sim.scene import HandScene

    ecfg = EvaluationConfig.for_task(task)
    hand = load_hand(task.config["hand"])
    scales = [float(s) for s in cfg.scales]
    per_grasp = []
    by_object: dict[str, list[Grasp]] = {}
    for g in source.grasps:
        by_object.setdefault(g.object, []).append(g)
    done, total = 0, len(source.grasps)
    protocol = None
    for name, grasps in by_object.items():
        asset = load_object(name)
        scene = HandScene(hand, asset.mjcf_model())
        scorer = scorer_for(asset, ecfg.protocol)
        protocol = scorer.protocol
        scorers = [_scaled(scorer, s) for s in scales]
        for g in grasps:
            T = g.T_obj_gcp
            nominal = evaluate_grasp(scene, scorer, T, ecfg.preshape)
            entry = {"object": name, "sample_index": g.sample_index, "table_robustness": g.table_robustness,
                     "nominal_force_closure": bool(nominal.force_closure), "n_tested": [], "n_collision": [],
                     "n_force_closure": []}
            for sc in scorers:
                seed = np.random.SeedSequence(ecfg.seed, spawn_key=(object_key(name), g.sample_index, CURVE_STREAM))
                r = evaluate_robustness(scene, sc, T, ecfg.preshape, n=cfg.perturbations, seed=seed, nominal=nominal)
                entry["n_tested"].append(int(r.n_tested))
                entry["n_collision"].append(int(r.n_collision))
                entry["n_force_closure"].append(int(r.n_force_closure))
            per_grasp.append(entry)
            done += 1
            if progress:
                progress(done, total)
    if protocol is None:
        raise CurveError(f"{task.name}/{method_spec}: no valid grasps to compute a curve on")
    nt = np.array([e["n_tested"] for e in per_grasp], dtype=np.float64)  # (grasps, scales)
    nc = np.array([e["n_collision"] for e in per_grasp], dtype=np.float64)
    nf = np.array([e["n_force_closure"] for e in per_grasp], dtype=np.float64)
    rate_all = np.divide(nf, nt, out=np.zeros_like(nf), where=nt > 0)
    nv = nt - nc
    rate_valid = np.divide(nf, nv, out=np.zeros_like(nf), where=nv > 0)
    points = []
    names = np.array([e["object"] for e in per_grasp])
    for j, s in enumerate(scales):
        points.append({
            "scale": s, "pos_bound_mm": 1000 * protocol.perturbation_pos_bound * s,
            "ori_bound_deg": float(np.degrees(protocol.perturbation_ori_bound * s)),
            "rate_all": float(rate_all[:, j].mean()), "rate_all_ci": _ci(rate_all[:, j], cfg.bootstrap, f"all{j}"),
            "rate_valid": float(rate_valid[:, j].mean()),
            "rate_valid_ci": _ci(rate_valid[:, j], cfg.bootstrap, f"valid{j}"),
            "collision_share": float((nc[:, j] / np.maximum(nt[:, j], 1)).mean()),
            "per_object_rate_all": {o: float(rate_all[names == o, j].mean()) for o in by_object},
        })
    table = [e["table_robustness"] for e in per_grasp if e["table_robustness"] is not None]
    return {
        "format_version": FORMAT_VERSION, "task": task.name, "method": method_spec, "seed": ecfg.seed,
        "protocol": ecfg.protocol, "source": source.kind, "checked_against_samples_csv": source.checked,
        "mismatches": source.mismatches,
        "size": {"objects": len(by_object), "grasps": len(per_grasp), "samples_per_object": cfg.samples_per_object,
                 "perturbations": cfg.perturbations, "scales": scales},
        "base_bounds": {"pos_mm": 1000 * protocol.perturbation_pos_bound,
                        "ori_deg": float(np.degrees(protocol.perturbation_ori_bound))},
        "table_robustness_same_grasps": float(np.mean(table)) if table else None,
        "table_perturbations": ecfg.perturbations,
        "points": points, "grasps": per_grasp,
        "note": "rates over valid executed grasps only; rate_all counts displaced copies that start in collision as "
                "failures (Table I's denominator), rate_valid leaves them out; the same unit draws at every scale",
    }


def size_label(curve: dict[str, Any]) -> str:
    """A one-line description of the experiment's size, for plots and pages."""
    z = curve.get("size", {})
    source = {"chunks": "grasps from the run's evaluation chunks",
              "recompute": "grasps re-executed, checked against samples.csv"}.get(curve.get("source"), "?")
    return (f"{z.get('grasps', '?')} valid grasps ({z.get('samples_per_object', '?')}/object, "
            f"{z.get('objects', '?')} objects) × {z.get('perturbations', '?')} copies per scale; {source}")


def plot_curves(curves: list[dict[str, Any]], out: Path, *, title: str | None = None) -> Path:
    """A PNG: force-closure rate (both denominators) against the scale, one line per curve, with 95% CIs.
    Each method keeps its colour (`graspbench.viz.method_colour`); the legend and the size note sit
    outside the axes (they never cover data) and the note is wrapped, never cut."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from graspbench.viz import method_colour, save_figure

    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6), sharey=True)
    for key, ax, label in [("rate_all", axes[0], "colliding copies count as failures (Table I)"),
                           ("rate_valid", axes[1], "colliding copies left out")]:
        for c in curves:
            x = [p["scale"] for p in c["points"]]
            y = [p[key] for p in c["points"]]
            lo = [p[f"{key}_ci"][0] for p in c["points"]]
            hi = [p[f"{key}_ci"][1] for p in c["points"]]
            (line,) = ax.plot(x, y, marker="o", label=c["method"], color=method_colour(c["method"]))
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15, linewidth=0)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("perturbation scale (1 = ±10 mm / ±5°)")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("force-closure rate")
    axes[1].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, title="method",
                   title_fontsize=8)
    sizes = sorted({size_label(c) for c in curves})
    note = "\n".join(textwrap.wrap("; ".join(sizes), 150))
    fig.suptitle(title or "Robustness curves", fontsize=10)
    fig.tight_layout()
    fig.text(0.5, -0.01, note, ha="center", va="top", fontsize=7)
    return save_figure(fig, out, bbox_inches="tight", pad_inches=0.1)  # legend and note outside: keep them whole


def write_curve(folder: Path, curve: dict[str, Any]) -> dict[str, Path]:
    """`robustness_curve.json` and `robustness_curve.png` in `folder` (`curve_folder`)."""
    from graspbench.io import atomic_write_json

    folder = Path(folder)
    return {"json": atomic_write_json(folder / "robustness_curve.json", curve),
            "png": plot_curves([curve], folder / "robustness_curve.png",
                               title=f"Robustness curve — {curve['task']}, {curve['method']}")}


def read_curve(path: Path) -> dict[str, Any]:
    """A robustness_curve.json; a `CurveError` if it is not one."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise CurveError(f"{path}: unreadable: {exc}") from exc
    if not isinstance(doc, dict) or not isinstance(doc.get("points"), list) or not doc["points"]:
        raise CurveError(f"{path}: not a robustness curve (no points)")
    return doc


def curve_folder(task, method_spec: str, cfg: CurveConfig) -> Path:
    """Where a curve is written: results/<task>/<method>/ for the task's evaluation objects, else the
    folder of the run on those objects, results/<task>~<hash12>/<method>/ (`graspbench.benchmark.
    run_identity`), so a curve of a subset never replaces the task's."""
    from graspbench.benchmark import results_folder, run_identity
    from graspbench.methods.registry import method_slug

    run = task
    if cfg.objects is not None and list(cfg.objects) != list(task.config["objects"]["eval"]):
        try:
            run = task.with_overrides(objects={"eval": list(cfg.objects)})
        except GraspbenchError as exc:
            raise CurveError(f"--objects: {exc}") from None
    return results_folder(run_identity(run).name, method_slug(method_spec))


def run_curve(task, method_spec: str, cfg: CurveConfig | None = None, *, recompute: bool = False,
              progress: Callable[[int, int], None] | None = None) -> tuple[dict[str, Any], dict[str, Path]]:
    """Load the grasps, compute the curve, write it into `curve_folder` (results/<task>/<method>/, or
    results/<task>~<hash12>/<method>/ for a subset of the objects)."""
    cfg = cfg or CurveConfig()
    folder = curve_folder(task, method_spec, cfg)
    source = load_grasps(task, method_spec, cfg, recompute=recompute)
    if not source.grasps:
        raise CurveError(f"{task.name}/{method_spec}: no valid grasps among the samples looked at")
    curve = compute_curve(task, method_spec, source, cfg, progress)
    curve["config"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()}
    curve["objects"] = sorted({g.object for g in source.grasps})
    return curve, write_curve(folder, curve)
