"""`python -m graspbench train ...`: train the DCNN on a task's dataset (or on a synthetic toy set)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

# Keys a task's [model] section may hold (graspbench.tasks passes the section through unchecked).
TASK_MODEL_KEYS = {
    "preset": "default --config",
    "batch_size": "train.batch_size (applies to the paper preset; cpu/tiny keep their own)",
    "theta": "loss.theta, m",
    "omega": "loss.omega, rad",
    "loss": "loss.variant (paper | wrapped | geodesic)",
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the DCNN (paper III-D/E) on a task's dataset; resumable",
                       description="Train the DCNN on the dataset of a task (python -m graspbench dataset build "
                                   "--task NAME first). Writes config, metrics (CSV/JSON), loss curve, orbax "
                                   "checkpoints and params.msgpack to the workdir (default data/models/<task>-<config>/). "
                                   "Last stdout line: the workdir.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--task", metavar="NAME", help="task name (tasks/NAME.toml) or a .toml path")
    p.add_argument("--hand", default=None, metavar="HAND",
                   help="with --task: train for this hand (a folder under assets/hands/; its dataset: `dataset build "
                        "--task T --hand HAND`); "
                        "the model goes to data/models/<task>@<hand>-<config>/")
    src.add_argument("--synthetic", type=int, metavar="N",
                     help="SMOKE TEST ONLY: train on N generated toy images (one elliptical dome each; not the "
                          "paper's data) held in memory")
    p.add_argument("--config", choices=["paper", "cpu", "mh", "scorer", "tiny", "tiny-mh"], default=None,
                   help="preset (default: the task's [model] preset, else cpu): paper = the paper's network "
                        "(61.6 M parameters, batch 128, for a GPU); cpu = reduced for 2 CPU cores; mh = the "
                        "multi-hypothesis DCNN (method dcnn-mh, ~30 min on 2 cores); scorer = the learned grasp scorer (method "
                        "dcnn-score: labels its candidates on the training objects, ~15 min, then trains, ~5 min); "
                        "tiny, tiny-mh = tests")
    p.add_argument("--steps", type=int, default=None, metavar="N", help="total training steps (overrides the preset)")
    p.add_argument("--workdir", default=None, metavar="DIR", help="model folder (default data/models/<task>-<config>)")
    p.add_argument("--resume", action="store_true", help="continue from the latest checkpoint in the workdir")
    p.add_argument("--workers", type=int, default=2, metavar="N", help="--config scorer: processes labelling candidates")
    p.add_argument("--bf16", action="store_true", help="bfloat16 compute (model.dtype; for GPUs)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set train.learning_rate=3e-4 --set loss.variant=geodesic "
                        "(VALUE is JSON, or a bare string)")
    p.set_defaults(func=_train)


def _parse_sets(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq:
            from graspbench.model.config import ConfigError

            raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def _task_overrides(task, preset: str) -> dict:
    from graspbench.model.config import ConfigError

    section = dict(task.config.get("model", {}) or {})
    unknown = set(section) - set(TASK_MODEL_KEYS)
    if unknown:
        known = ", ".join(f"{k} ({v})" for k, v in TASK_MODEL_KEYS.items())
        raise ConfigError(f"{task.path}: [model] has unknown keys {sorted(unknown)}; known: {known}")
    out = {}
    if "batch_size" in section and preset == "paper":
        out["train.batch_size"] = section["batch_size"]
    if "theta" in section:
        out["loss.theta"] = section["theta"]
    if "omega" in section:
        out["loss.omega"] = section["omega"]
    if "loss" in section:
        out["loss.variant"] = section["loss"]
    return out


class _Progress:
    """stderr (graspbench.cli.progress.ProgressLine): the step line rewritten in place on a terminal
    (else one line every 10 s), and one line per validation and checkpoint."""

    def __init__(self, stream=None):
        from graspbench.cli.progress import ProgressLine

        self.line = ProgressLine(stream)

    def __call__(self, p) -> None:
        from graspbench.cli.progress import duration

        m = p.metrics
        if p.kind == "step":
            text = (f"step {p.step}/{p.total_steps} (epoch {p.epoch}) | loss {m.get('loss', float('nan')):.4g} "
                    f"pos {m.get('pos_err_mm', float('nan')):.1f} mm rot {m.get('rot_err_deg', float('nan')):.1f}° | "
                    f"{p.images_per_s:.0f} img/s, ~{duration(p.seconds_left)} left")
            (self.line.final if p.step == p.total_steps else self.line.update)(text)
        elif p.kind == "eval":
            if "val_loss" in m:
                self.line.final(f"  validation after epoch {int(m['epoch'])} (step {p.step}): loss {m['val_loss']:.4g}, "
                                f"pos {m['val_pos_err_mm']:.1f} mm, rot {m['val_rot_err_deg']:.1f}° "
                                f"({int(m['val_samples'])} samples)")
            else:
                self.line.final(f"  epoch {int(m['epoch'])} done (step {p.step}): mean train loss "
                                f"{m.get('train_loss', float('nan')):.4g}")
        elif p.message:
            self.line.final(f"  {p.message}")


def _train_scorer(args: argparse.Namespace) -> int:
    """`train --task T --config scorer`: the scorer's labelled candidates (cached), then the scorer."""
    from graspbench import scorer_dataset
    from graspbench.cli.progress import duration
    from graspbench.model.scorer import ScorerConfig, train
    from graspbench.paths import data_dir
    from graspbench.tasks import load_task

    task = load_task(args.task, getattr(args, "hand", None))
    say = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    data = scorer_dataset.build(task, workers=args.workers, progress=say)
    say(f"scorer data: {data}")
    cfg = ScorerConfig()
    sets = _parse_sets(args.set)
    if sets:
        cfg = ScorerConfig.from_dict({**cfg.to_dict(), **{k.removeprefix("scorer."): v for k, v in sets.items()}})
    workdir = Path(args.workdir) if args.workdir else data_dir() / "models" / f"{task.name}-score"
    final = train(cfg, data, workdir, resume=args.resume, progress=say,
                  info={"task": task.name, "task_hash": task.hash, "hand": task.config["hand"]})
    v = final["val"]
    if v:
        print(f"validation (unseen objects): top-scored candidate {100 * v['picked']:.1f} % of displaced copies in force "
              f"closure, mean candidate {100 * v['mean_candidate']:.1f} %, best candidate {100 * v['best_candidate']:.1f} %")
    print(f"{duration(final['seconds'])} of training")
    print(workdir)
    return 0


def _train(args: argparse.Namespace) -> int:
    from graspbench.model.config import get_config
    from graspbench.model.train import ArraySource, synthetic_arrays, train_and_evaluate
    from graspbench.paths import data_dir

    if args.config == "scorer":
        if not args.task:
            from graspbench.model.config import ConfigError

            raise ConfigError("--config scorer needs --task (its labels come from the task's training objects)")
        return _train_scorer(args)
    camera = None
    info: dict = {}
    if args.task:
        from graspbench.dataset import Dataset, DatasetError, dataset_dir
        from graspbench.tasks import load_task

        task = load_task(args.task, getattr(args, "hand", None))
        preset = args.config or task.config.get("model", {}).get("preset", "cpu")
        cfg = get_config(preset)
        overrides = _task_overrides(task, preset)
        folder = dataset_dir(task)
        ds = Dataset(folder)
        if not ds.manifest.get("complete", False):
            raise DatasetError(f"{folder}: the dataset is incomplete; finish it first "
                               f"(python -m graspbench dataset build --task {task.name})")
        camera = ds.camera
        name = f"{task.name}-{preset}"
        info = {"task": task.name, "task_hash": task.hash, "hand": task.config["hand"], "task_overrides": overrides}
    else:
        preset = args.config or "tiny"
        cfg = get_config(preset)
        overrides = {}
        name = f"synthetic-{preset}"
        info = {"synthetic": args.synthetic, "note": "generated toy images (graspbench.model.train.synthetic_arrays), "
                                                      "not the paper's data"}
    if args.steps is not None:
        overrides["train.num_steps"] = args.steps
    if args.bf16:
        overrides["model.dtype"] = "bfloat16"
    overrides.update(_parse_sets(args.set))
    cfg = cfg.override(overrides) if overrides else cfg
    if args.task:
        from graspbench.model.targets import object_split_source

        train, val = object_split_source(ds, cfg)
        if cfg.train.val_objects:
            print(f"validation on unseen objects: {', '.join(cfg.train.val_objects)} held out of training "
                  f"({val.num_samples if val else 0} samples)", file=sys.stderr)
    else:
        h, w = cfg.model.input_shape
        print(f"SYNTHETIC toy data: {args.synthetic} generated {h}×{w} images (smoke test, not the paper's data)",
              file=sys.stderr)
        depth, label = synthetic_arrays(args.synthetic, h, w, seed=cfg.train.seed)
        train, val = ArraySource.split(depth, label, cfg.train.val_fraction, cfg.train.seed, name="synthetic")
        camera = {"width": w, "height": h, "fovy_deg": 55.0}
    workdir = Path(args.workdir) if args.workdir else data_dir() / "models" / name
    result = train_and_evaluate(cfg, workdir, train, val_source=val, resume=args.resume, progress=_Progress(),
                                camera=camera, info=info)
    v = result.final_val
    if v:
        print(f"validation: loss {v['loss']:.4g}, position error {v['pos_err_mm']:.1f} mm, "
              f"rotation error {v['rot_err_deg']:.1f}° over {v['samples']} samples")
    from graspbench.cli.progress import duration

    print(f"{result.steps} steps, {result.images_per_s:.0f} images/s, {duration(result.elapsed_s)}")
    print(result.workdir)
    return 0
