"""`python -m graspbench dataset ...`: build, info, verify, show the depth-image training dataset."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from graspbench.cli.progress import ProgressLine
from graspbench.cli.progress import duration as _duration


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dataset", help="training samples: rendered depth images + selected grasps (build, info, verify, show)",
                       description="The training dataset of a task (paper III-C): random object poses in front of the "
                                   "depth camera, the grasp closest to the comfortable pose as the label. "
                                   "Written as checksummed shards under data/datasets/<task>-<hash>/.")
    dsub = p.add_subparsers(dest="dataset_command", metavar="SUBCOMMAND")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    q = dsub.add_parser("build", help="render the samples of a task (resumable; last stdout line: the dataset folder)")
    q.add_argument("--task", required=True, metavar="NAME", help="task name (tasks/NAME.toml) or a .toml path")
    q.add_argument("--hand", default=None, metavar="HAND",
                   help="build the task's dataset for this hand (a folder under assets/hands/) instead of the "
                        "task's own: its grasp databases label the views; its own folder under data/datasets/")
    q.add_argument("--samples-per-object", type=int, default=None, metavar="N",
                   help="override [dataset] samples_per_object (a different configuration: its own folder)")
    q.add_argument("--workers", type=int, default=None, metavar="N", help="processes (default: one per core)")
    q.add_argument("--no-plan", action="store_true",
                   help="fail on a missing grasp database instead of running the planner for it")
    from graspbench.workunits import add_arguments

    add_arguments(q)
    q.set_defaults(func=_build)

    q = dsub.add_parser("info", help="counts, size, camera and configuration of a dataset")
    q.add_argument("path", metavar="PATH", help="dataset folder (or a task name)")
    q.add_argument("--json", action="store_true", help="print the summary as JSON")
    q.set_defaults(func=_info)

    q = dsub.add_parser("verify", help="check every shard's checksum; non-zero exit if any is missing or corrupt")
    q.add_argument("path", metavar="PATH", help="dataset folder (or a task name)")
    q.add_argument("--quick", action="store_true", help="file SHA-256 only (do not decompress the shards)")
    q.set_defaults(func=_verify)

    q = dsub.add_parser("depth", help="the training images' mean object depth (Z-compensation's target) into a "
                                      "model folder: training_depth.json",
                        description="Write MODEL/training_depth.json: the mean (and spread) over the training images "
                                    "of each image's mean object-pixel depth. From the task's dataset when it is built "
                                    "here; otherwise (or with --views) by drawing the first N training views of every "
                                    "training object again with the task's sampler (deterministic; N and the seed are "
                                    "recorded).")
    q.add_argument("--task", required=True, metavar="NAME", help="the task the model was trained on")
    q.add_argument("--model", required=True, metavar="DIR", help="the model folder (holds config.json)")
    q.add_argument("--views", type=int, default=None, metavar="N",
                   help="draw N training views per object again instead of reading the dataset (default when the "
                        "dataset is not here: 500)")
    q.set_defaults(func=_depth)

    q = dsub.add_parser("show", help="picture of one sample: depth image with the selected grasp drawn in")
    q.add_argument("path", metavar="PATH", help="dataset folder (or a task name)")
    q.add_argument("--index", type=int, default=0, metavar="I", help="sample index (manifest order; default 0)")
    q.add_argument("--out", required=True, metavar="FILE.png")
    q.set_defaults(func=_show)


def _resolve(path: str) -> Path:
    """A dataset folder, or the folder of a task name."""
    p = Path(path)
    if p.is_dir() or p.name == "manifest.json":
        return p if p.is_dir() else p.parent
    from graspbench.dataset import DatasetError, dataset_dir
    from graspbench.tasks import TaskError, load_task, task_path

    if task_path(path).is_file():
        try:
            return dataset_dir(load_task(path))
        except TaskError:
            raise
    raise DatasetError(f"{p}: no dataset folder here (and no task named {path!r})")


class _Progress:
    """Samples and shards done, rate and time left; one line per planning message."""

    def __init__(self, stream=None):
        self.out = ProgressLine(stream)

    def __call__(self, e) -> None:
        if e.kind == "plan":
            self.out.final(e.message)
            return
        head = f"{e.samples_done}/{e.samples_total} samples, {e.shards_done}/{e.shards_total} shards"
        if e.kind == "start":
            if e.samples_done:
                self.out.final(f"resuming: {head} already on disk")
            return
        rate = f"{e.rate:.0f} samples/s" if e.rate > 0 else "-"
        line = f"{head} | {rate}, ~{_duration(e.seconds_left)} left, {e.seconds:.0f} s"
        if e.kind == "done":
            self.out.final(line)
        else:
            self.out.update(line)


def _build(args: argparse.Namespace) -> int:
    from graspbench.render import select_backend

    select_backend()  # first, before anything loads a GL library: may switch this process to OSMesa
    from graspbench.dataset import build_dataset
    from graspbench.tasks import load_task

    task = load_task(args.task, args.hand)
    if args.samples_per_object is not None:
        task = task.with_overrides(dataset={"samples_per_object": args.samples_per_object})
    from graspbench.workunits import from_args

    with from_args(args) as backend:
        r = build_dataset(task, workers=args.workers, progress=_Progress(), plan_missing=not args.no_plan,
                          backend=backend)
    m = r.manifest
    red = m["redraws"]
    n = m["counts"]["samples"]
    print(f"task {task.name} (task hash {task.hash[:12]}, dataset hash {m['dataset_hash'][:12]}), "
          f"render backend {r.backend}", file=sys.stderr)
    if r.planned:
        print(f"planned grasp databases for: {', '.join(r.planned)}", file=sys.stderr)
    if r.rewritten:
        print(f"rewrote invalid shards: {', '.join(r.rewritten)}", file=sys.stderr)
    print(f"{r.new_shards} new shards, {r.kept_shards} kept; {n} samples, {m['counts']['bytes'] / 1e6:.1f} MB "
          f"({m['counts']['bytes'] / max(n, 1) / 1e3:.1f} kB/sample) in {r.seconds:.1f} s; redrawn views: "
          f"{red['no_fit']} did not fit, {red['empty']} empty, {red['border']} cut by the border", file=sys.stderr)
    print(r.path)
    return 0


def _info(args: argparse.Namespace) -> int:
    from graspbench.dataset import dataset_info

    info = dataset_info(_resolve(args.path))
    if args.json:
        print(json.dumps(info, indent=2, sort_keys=True))
        return 0
    cam = info["camera"]
    ds = info["dataset"]
    print(f"{info['path']}")
    print(f"task {info['task']} (task hash {info['task_hash'][:12]}, dataset hash {info['dataset_hash'][:12]}), "
          f"{'complete' if info['complete'] else 'INCOMPLETE'}")
    print(f"{info['samples']} samples in {info['shards']} shards, {info['bytes'] / 1e6:.1f} MB "
          f"({info['bytes_per_sample'] / 1e3:.1f} kB/sample); rendered with {info['render_backend']}")
    print(f"camera {cam['width']}x{cam['height']} px, fovy {cam['fovy_deg']:.1f} deg (f = {cam['focal_px']:.1f} px); "
          f"distance {ds['distance']:.3f} +- {ds['distance_spread']:.3f} m, lateral {ds['lateral']}; "
          f"theta {ds['theta']} m, omega {ds['omega']:.4f} rad; hand {info['hand']['name']}")
    red = info["redraws"]
    print(f"redrawn views: {red.get('no_fit', 0)} did not fit, {red.get('empty', 0)} empty, "
          f"{red.get('border', 0)} cut by the border")
    width = max([len(o) for o in info["per_object"]] + [6])
    print(f"\n{'object'.ljust(width)}  samples")
    for o, n in info["per_object"].items():
        print(f"{o.ljust(width)}  {n:>7}")
    return 0


def _verify(args: argparse.Namespace) -> int:
    from graspbench.dataset import verify_dataset

    path = _resolve(args.path)
    rep = verify_dataset(path, deep=not args.quick)
    for name, problem in rep.problems:
        print(f"CORRUPT {name}: {problem}")
    state = "complete" if rep.complete else "incomplete (build again to finish it)"
    if rep.ok:
        print(f"ok: {rep.checked} shards verified ({state}): {path}")
        return 0
    print(f"{len(rep.problems)} problem(s) in {rep.checked} shards: {path}; rebuild with `python -m graspbench "
          "dataset build --task NAME` after deleting the corrupt files", file=sys.stderr)
    return 1


def _show(args: argparse.Namespace) -> int:
    from graspbench.dataset import draw_sample

    out = draw_sample(_resolve(args.path), args.index, args.out)
    print(out)
    return 0


def _depth(args: argparse.Namespace) -> int:
    from graspbench import training_depth
    from graspbench.dataset import dataset_dir
    from graspbench.model.checkpoint import read_config
    from graspbench.tasks import load_task

    task = load_task(args.task)
    model = Path(args.model)
    read_config(model)  # a model folder, before any work
    folder = dataset_dir(task)
    line = ProgressLine()
    if args.views is None and (folder / "manifest.json").is_file():
        stat = training_depth.from_dataset(folder)
    else:
        n = args.views or 500
        print(f"drawing {n} training views of each of {len(task.config['objects']['train'])} objects "
              f"({folder} is not here)" if args.views is None else f"drawing {n} training views per object", file=sys.stderr)
        stat = training_depth.from_views(task, n, progress=lambda d, t: line.update(f"views {d}/{t}"))
        line.final(f"views: {stat['images']} in {stat['source']['seconds']:.0f} s")
    path = training_depth.write(model, stat)
    print(f"training depth {stat['mean_m'] * 1000:.1f} mm (spread {stat['std_m'] * 1000:.1f} mm over {stat['images']} "
          f"images; {stat['source']['kind']}) -> {path}")
    print(path)
    return 0
