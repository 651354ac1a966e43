"""Does the learned method learn? Pose errors of each shipped model beside a trivial predictor, on fresh views.

For every model folder under assets/models/ (and any `--model DIR`): on freshly drawn views — sample
indices k ≥ 100000 of the task's own view sampler (`graspbench.dataset.ObjectSampler`, the dataset's
rules, so never a training image) —

    (a) of the task's training objects (the ones a model held out of training, `train.val_objects`, are
        listed apart: unseen objects), and
    (b) of the evaluation objects (Table I's 19, never trained on),

the mean position error (mm) and geodesic rotation error (deg) of the model's grasp
    vs label   against the paper's label: the database grasp nearest Φ (Θ_best)
    vs set     against the nearest of the view's 8 database grasps nearest Φ (the multimodal label:
               `graspbench.model.targets`), in the combined distance ‖Δp‖/θ + angle/ω (θ = 0.02 m, ω = π/16)
beside the trivial predictor fitted on the same views: the visible depth pixels' centroid (camera
frame) plus one constant offset, and one fixed rotation (the chordal mean of the labels' rotations),
both least-squares fits to the labels of those very views (so the trivial predictor is, if anything,
favoured). Also the label multimodality rate of the views: the share whose second-best grasp under
the paper's penalty is within 10 % of the best's penalty and more than 50 mm or 45° away from it.
Training curves of every model: results/benchmarks/learning_curves.png.

    python benchmarks/bench_learning.py [--views 40] [--task table1] [--model DIR ...]

Writes results/benchmarks/learning.{json,md} and learning_curves.png; prints the table. The grasp
databases of the evaluation objects must be planned (`python -m graspbench plan --set eval`).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

THETA, OMEGA = 0.02, math.pi / 16
FIRST_K = 100_000          # fresh views: the dataset uses k < samples_per_object
TARGETS = 8
MULTIMODAL_REL, MULTIMODAL_POS, MULTIMODAL_ANG = 0.10, 0.050, math.radians(45)


def _angle(Ra, Rb) -> np.ndarray:
    """`(n, 3, 3)`, `(n, 3, 3)` → `(n,)` rad, angle of Raᵀ Rb."""
    M = np.einsum("nji,njk->nik", Ra, Rb)
    c = 0.5 * (np.trace(M, axis1=1, axis2=2) - 1.0)
    s = 0.5 * np.linalg.norm(np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], 1), axis=1)
    return np.arctan2(s, c)


def draw_views(task, objects: list[str], n: int) -> list[dict]:
    """`n` fresh views per object with their label, their 8 nearest grasps and the depth centroid."""
    from graspbench.dataset import ObjectSampler, SampleConfig, grasp_penalties
    from graspbench.grasp_db import db_path, read_db
    from graspbench.hands import load_hand
    from graspbench.model.targets import nearest_grasps
    from graspbench.render import PinholeCamera, backproject
    from graspbench.views import ObjectGeometry

    c = task.config["camera"]
    camera = PinholeCamera(c["width"], c["height"], math.radians(c["fovy_deg"]), c["near"], c["far"])
    hand = load_hand(task.config["hand"])
    cfg = SampleConfig.from_section(task.config["dataset"], hand.approach_axis)
    n_grasps = int(task.config["planner"]["grasps"])
    out = []
    for obj in objects:
        path = db_path(task.config["hand"], obj)
        if not path.is_file():
            sys.exit(f"{path}: no grasp database; plan it first (python -m graspbench plan --objects {obj})")
        grasps = read_db(path).poses[:n_grasps]
        sampler = ObjectSampler(ObjectGeometry.load(obj), grasps, camera, cfg)
        try:
            for k in range(FIRST_K, FIRST_K + n):
                s = sampler.sample(k)
                cam = s.object_pose @ grasps
                pen = np.sort(grasp_penalties(cam, cfg.phi, cfg.theta, cfg.omega))
                order = np.argsort(grasp_penalties(cam, cfg.phi, cfg.theta, cfg.omega), kind="stable")
                best, second = cam[order[0]], cam[order[1]] if len(order) > 1 else cam[order[0]]
                far = (np.linalg.norm(best[:3, 3] - second[:3, 3]) > MULTIMODAL_POS
                       or _angle(best[None, :3, :3], second[None, :3, :3])[0] > MULTIMODAL_ANG)
                multimodal = bool(len(pen) > 1 and pen[1] <= (1 + MULTIMODAL_REL) * pen[0] and far)
                pts = backproject(s.depth, camera)
                out.append({"object": obj, "k": k, "depth": s.depth.astype(np.float32), "label": s.label_pose,
                            "set": nearest_grasps(s.object_pose[None], grasps, cfg.phi, cfg.theta, cfg.omega, TARGETS)[0],
                            "centroid": pts.mean(axis=0), "multimodal": multimodal})
        finally:
            sampler.close()
    return out


def errors(pred: np.ndarray, views: list[dict]) -> dict[str, float]:
    """Mean errors of `pred: (n, 4, 4)` poses against the views' labels and label sets."""
    L = np.stack([v["label"] for v in views])
    pe = np.linalg.norm(pred[:, :3, 3] - L[:, :3, 3], axis=1)
    re = _angle(pred[:, :3, :3], L[:, :3, :3])
    S = np.stack([v["set"] for v in views])  # (n, M, 4, 4)
    spe = np.linalg.norm(pred[:, None, :3, 3] - S[..., :3, 3], axis=2)
    sre = np.stack([_angle(np.repeat(pred[i:i + 1, :3, :3], S.shape[1], 0), S[i, :, :3, :3]) for i in range(len(S))])
    j = np.argmin(spe / THETA + sre / OMEGA, axis=1)
    r = np.arange(len(S))
    return {"pos_mm": 1000 * float(pe.mean()), "rot_deg": math.degrees(float(re.mean())),
            "set_pos_mm": 1000 * float(spe[r, j].mean()), "set_rot_deg": math.degrees(float(sre[r, j].mean()))}


def trivial(views: list[dict]) -> np.ndarray:
    """The trivial predictor fitted on `views`: centroid + mean offset, the chordal mean rotation."""
    L = np.stack([v["label"] for v in views])
    C = np.stack([v["centroid"] for v in views])
    offset = (L[:, :3, 3] - C).mean(axis=0)
    U, _, Vt = np.linalg.svd(L[:, :3, :3].mean(axis=0))
    R = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    T = np.tile(np.eye(4), (len(views), 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, C + offset
    return T


def model_poses(folder: Path, views: list[dict], camera) -> tuple[np.ndarray, float]:
    """The model's grasps on the views (Z-compensation to the paper's 0.42 m, as the evaluation does by
    default; AVPP is not applied: these are the network's poses) and the ms per image at batch 1. A
    scorer folder (scorer.json): its best-scored candidate (no Z-compensation, as in the evaluation)."""
    from graspbench.execution import restore_z, z_compensate
    from graspbench.methods.dcnn import DcnnMethod

    if (folder / "scorer.json").is_file():
        from graspbench.methods.scorer import ScorerMethod

        s = ScorerMethod(folder)
        s.predict(views[0]["depth"], camera)
        t0 = time.perf_counter()
        P = np.stack([s.predict(v["depth"], camera) for v in views])
        return P, 1000 * (time.perf_counter() - t0) / len(views)
    m = DcnnMethod(folder)
    shifted, shifts = zip(*(z_compensate(v["depth"], 0.42) for v in views))
    P = m.predict_batch(np.stack(shifted))
    m.predict(shifted[0])
    t0 = time.perf_counter()
    for d in shifted[:20]:
        m.predict(d)
    ms = 1000 * (time.perf_counter() - t0) / min(20, len(shifted))
    return np.stack([restore_z(p, s) for p, s in zip(P, shifts)]), ms


def curves(folders: list[Path], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for f in folders:
        p = f / "metrics_epochs.csv"
        if not p.is_file():
            continue
        rows = [r for r in csv.DictReader(open(p)) if r.get("val_pos_err_mm")]
        steps = [float(r["step"]) for r in rows]
        for ax, key in zip(axes, ("val_pos_err_mm", "val_rot_err_deg")):
            ax.plot(steps, [float(r[key]) for r in rows], marker="o", label=f.name)
    axes[0].set(xlabel="training step", ylabel="validation position error (mm)")
    axes[1].set(xlabel="training step", ylabel="validation rotation error (°)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=9)
    fig.suptitle("Validation during training (each model's own validation: see learning.md)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="table1")
    ap.add_argument("--views", type=int, default=40, help="fresh views per object (default 40)")
    ap.add_argument("--model", action="append", default=[], help="a model folder (default: every assets/models/*)")
    args = ap.parse_args()

    from graspbench import paths
    from graspbench.io import atomic_write_json, atomic_write_text
    from graspbench.model.checkpoint import read_config
    from graspbench.tasks import load_task

    task = load_task(args.task)
    folders = [Path(m) for m in args.model] or sorted(p for p in (paths.assets_dir() / "models").iterdir()
                                                      if (p / "config.json").is_file() or (p / "scorer.json").is_file())
    t0 = time.perf_counter()
    train_objs = list(task.config["objects"]["train"])
    eval_objs = list(task.config["objects"]["eval"])
    sets = {"training objects": draw_views(task, train_objs, args.views),
            "evaluation objects": draw_views(task, eval_objs, args.views)}
    print(f"drew {sum(len(v) for v in sets.values())} fresh views in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    result = {"task": task.name, "views_per_object": args.views, "first_sample_index": FIRST_K, "targets": TARGETS,
              "theta_m": THETA, "omega_rad": OMEGA, "multimodality": {}, "models": {}, "trivial": {},
              "command": "python benchmarks/bench_learning.py" + (f" --views {args.views}" if args.views != 40 else "")}
    for name, views in sets.items():
        result["multimodality"][name] = float(np.mean([v["multimodal"] for v in views]))
        result["trivial"][name] = errors(trivial(views), views)
    camera = task.camera()
    for f in folders:
        if (f / "scorer.json").is_file():
            meta = json.loads((f / "scorer.json").read_text())
            held = list(meta["config"]["val_objects"])
            entry = {"config": "scorer", "head": "scorer", "hypotheses": 0, "val_objects": held, "sets": {}}
        else:
            cfg = read_config(f)
            held = list(cfg.train.val_objects)
            entry = {"config": cfg.name, "head": cfg.model.head, "hypotheses": cfg.model.hypotheses,
                     "val_objects": held, "sets": {}}
        for name, views in sets.items():
            P, ms = model_poses(f, views, camera)
            entry["sets"][name] = errors(P, views)
            entry["ms_per_image"] = ms
            if name == "training objects" and held:
                seen = [i for i, v in enumerate(views) if v["object"] not in held]
                unseen = [i for i, v in enumerate(views) if v["object"] in held]
                for label, idx in (("training objects, seen", seen), ("training objects, held out", unseen)):
                    sub = [views[i] for i in idx]
                    entry["sets"][label] = errors(P[idx], sub)
                    entry["sets"][label]["trivial"] = errors(trivial(sub), sub)
        for name in sets:
            e, t = entry["sets"][name], result["trivial"][name]
            entry["sets"][name]["ratio_to_trivial"] = {k: e[k] / t[k] for k in t}
        result["models"][f.name] = entry
    out = paths.results_dir() / "benchmarks"
    out.mkdir(parents=True, exist_ok=True)
    result["curves"] = str(curves(folders, out / "learning_curves.png").relative_to(paths.results_dir()))
    result["seconds"] = round(time.perf_counter() - t0, 1)
    atomic_write_json(out / "learning.json", result)
    text = markdown(result)
    atomic_write_text(out / "learning.md", text)
    print(text)


def markdown(r: dict) -> str:
    lines = ["# Does the learned method learn? (`benchmarks/bench_learning.py`)", "",
             f"Fresh views (sample indices ≥ {r['first_sample_index']} of the task's view sampler, {r['views_per_object']} per "
             f"object) of the `{r['task']}` training objects and of the evaluation objects (never trained on). "
             "Mean errors of each model's grasp (Z-compensated to 0.42 m, before AVPP) against the paper's label "
             f"(Θ_best) and against the nearest of the view's {r['targets']} database grasps nearest Φ (the "
             "multimodal label); the trivial predictor (depth-pixel centroid + a constant offset, one fixed rotation) "
             "is fitted on the very views it is scored on. Ratio: model / trivial (≤ 0.7 is the issue's target on the "
             "evaluation objects).", "",
             "| model | head | views | pos vs label (mm) | rot vs label (°) | pos vs set (mm) | rot vs set (°) | ratio pos / rot (label) | ratio pos / rot (set) |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    for name in r["trivial"]:
        t = r["trivial"][name]
        lines.append(f"| trivial | – | {name} | {t['pos_mm']:.1f} | {t['rot_deg']:.1f} | {t['set_pos_mm']:.1f} | {t['set_rot_deg']:.1f} | 1 | 1 |")
    for m, e in r["models"].items():
        for name, s in e["sets"].items():
            ratio = s.get("ratio_to_trivial")
            rl = f"{ratio['pos_mm']:.2f} / {ratio['rot_deg']:.2f}" if ratio else "–"
            rs = f"{ratio['set_pos_mm']:.2f} / {ratio['set_rot_deg']:.2f}" if ratio else "–"
            extra = ""
            if "trivial" in s:
                tt = s["trivial"]
                extra = f" (trivial {tt['pos_mm']:.1f} mm / {tt['rot_deg']:.1f}°)"
            lines.append(f"| `{m}` | {e['head']}{'×' + str(e['hypotheses']) if e['head'] == 'multi' else ''} | {name}{extra} | "
                         f"{s['pos_mm']:.1f} | {s['rot_deg']:.1f} | {s['set_pos_mm']:.1f} | {s['set_rot_deg']:.1f} | {rl} | {rs} |")
    lines += ["", "`scorer` (method `dcnn-score`) regresses no pose: it picks one of its 60 candidates at the visible "
              "surface's centroid, so its errors against the label say little; its measure is the force closure of "
              "the executed grasp (the committed Table I runs).", "",
              "Inference, one image on this machine: " + ", ".join(
        f"`{m}` {e['ms_per_image']:.1f} ms" for m, e in r["models"].items()) + ".", "",
        "Held-out training objects (validation on unseen objects during training): " + "; ".join(
            f"`{m}`: {', '.join(e['val_objects']) or 'none (a seeded split of views)'}" for m, e in r["models"].items()) + ".", "",
        "**Label multimodality**: share of views whose second-best grasp under the paper's penalty is within "
        f"{int(100 * MULTIMODAL_REL)} % of the best's and more than {int(1000 * MULTIMODAL_POS)} mm or "
        f"{int(math.degrees(MULTIMODAL_ANG))}° away from it: " + ", ".join(
            f"{name} {100 * v:.1f} %" for name, v in r["multimodality"].items()) + ".", "",
        f"Training curves: `{r['curves']}`. Made by `{r['command']}` in {r['seconds']:.0f} s.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
