"""The training data's object depth: what Z-compensation shifts an image to under `[execution] z_target =
"training"`. (The paper, §III-F, shifts "by the difference to the desired average distance of 42cm",
its rendering distance — `z_target = "paper"`, the default; this statistic is the named alternative.)

The statistic is over the training images: for each image the mean depth of its object pixels
(`graspbench.views.object_depth_mean`, the quantity `graspbench.execution.z_compensate` shifts),
then the mean and standard deviation of those per-image means over all images (m). It is *not*
`[dataset] distance`, the depth of the object's bounding-box centre: the object pixels are the
surface facing the camera, about 34 mm nearer on the table1 dataset.

Where it comes from and where it goes:

* a dataset's manifest records it (`"object_depth"`, summed shard by shard from the stored images by
  `graspbench.views.depth_sums`; `graspbench.dataset`);
* `python -m graspbench train --task NAME` copies it into the model folder as `training_depth.json`
  (a synthetic training set: from its images);
* a model folder without it (trained before the statistic existed, e.g. on a dataset that is no longer
  here) gets it with `python -m graspbench dataset depth --task NAME --model DIR`: from the task's
  dataset manifest when the dataset is here, else by drawing the first N training views of every
  training object again (`graspbench.views.draw_view` on the sample streams `sample_rng(seed, o, k)`,
  k < N: the dataset's own first N samples per object, not stored, so deterministic);
* `graspbench.methods.DcnnMethod` reads it (`training_depth`, m) and the evaluation shifts to it
  under `z_target = "training"`;
  a model folder without the file is an error naming the folder and the command above.

`training_depth.json`: {"mean_m", "std_m", "images", "pixel_mean_m", "definition", "source": {...}}.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from graspbench.io import atomic_write_json
from graspbench.views import DepthStatError as TrainingDepthError
from graspbench.views import add_depth_sums, depth_sums, depth_summary

FILE = "training_depth.json"


# ---------------------------------------------------------------------- model folders
def how_to_add(folder) -> str:
    return (f"add it with: python -m graspbench dataset depth --task TASK --model {folder} "
            "(TASK: the task the model was trained on; from its dataset's manifest, or by drawing its training views "
            "again when the dataset is not here)")


def read(folder: str | Path) -> dict[str, Any]:
    """The training depth of a model folder. Raises TrainingDepthError naming the folder and how to add it."""
    path = Path(folder) / FILE
    if not path.is_file():
        raise TrainingDepthError(f"{folder}: the model folder has no {FILE} (the training data's mean object depth, "
                                 f"the target of Z-compensation); {how_to_add(folder)}")
    try:
        d = json.loads(path.read_text())
        mean = float(d["mean_m"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise TrainingDepthError(f"{path}: unreadable ({type(exc).__name__}: {exc}); {how_to_add(folder)}") from exc
    if not (math.isfinite(mean) and mean > 0):
        raise TrainingDepthError(f"{path}: mean_m must be a positive depth in m, got {d['mean_m']!r}; {how_to_add(folder)}")
    return d


def write(folder: str | Path, stat: dict[str, Any]) -> Path:
    return atomic_write_json(Path(folder) / FILE, stat)


# ---------------------------------------------------------------------- computing it
def from_manifest(manifest: dict[str, Any]) -> dict[str, Any] | None:
    """A dataset manifest's "object_depth" (None when its shards predate the statistic)."""
    od = manifest.get("object_depth")
    return dict(od) if isinstance(od, dict) and od.get("mean_m") else None


def from_dataset(path: str | Path) -> dict[str, Any]:
    """The statistic of a built dataset: its manifest's "object_depth", else summed over its shards'
    stored images (a dataset built before the manifest recorded it)."""
    from graspbench.dataset import DEPTH_UNIT, Dataset

    ds = Dataset(path)
    stat = from_manifest(ds.manifest)
    if stat is not None:
        return {**stat, "source": {**stat.get("source", {}), "path": str(ds.path)}}
    parts = [depth_sums(ds.load_shard(i, keys=("depth",))["depth"], DEPTH_UNIT) for i in range(len(ds.shards))]
    return depth_summary(add_depth_sums(parts), {"kind": "dataset shards", "path": str(ds.path),
                                                 "task": ds.manifest.get("task"),
                                                 "dataset_hash": ds.manifest.get("dataset_hash"), "shards": len(parts)})


def from_images(depths, source: dict[str, Any]) -> dict[str, Any]:
    """The statistic of images held in memory `(n, H, W)` or `(n, H, W, 1)` float, m (a synthetic set)."""
    d = np.asarray(depths)
    return depth_summary(depth_sums(d[..., 0] if d.ndim == 4 else d), source)


def from_views(task, samples_per_object: int, progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """The statistic over the first `samples_per_object` training views of every training object of
    `task`, drawn again (`draw_view` on `sample_rng(seed, o, k)`, exactly the dataset's samples k, before
    the uint16 storage rounding of ≤ 0.05 mm)."""
    from graspbench.dataset import SampleConfig, sample_rng
    from graspbench.render import DepthRenderer, select_backend
    from graspbench.views import ObjectGeometry, draw_view

    if samples_per_object < 1:
        raise TrainingDepthError(f"samples per object must be >= 1, got {samples_per_object}")
    select_backend()
    cfg = SampleConfig.from_section(task.config["dataset"])
    camera = task.camera()
    objects = list(task.config["objects"]["train"])
    parts, done, total = [], 0, len(objects) * samples_per_object
    t0 = time.perf_counter()
    for o in objects:
        geom = ObjectGeometry.load(o)
        r = DepthRenderer.for_mesh(geom.vertices, geom.faces, camera, name=o)
        try:
            imgs = []
            for k in range(samples_per_object):
                view, redraws = draw_view(sample_rng(cfg.seed, o, k), geom, camera, cfg, r)
                if view is None:
                    raise TrainingDepthError(f"{task.path}: training object {o}, sample {k}: no view in "
                                             f"{cfg.max_redraws} draws ({redraws})")
                imgs.append(view.depth)
            parts.append(depth_sums(np.stack(imgs)))
        finally:
            r.close()
        done += samples_per_object
        if progress:
            progress(done, total)
    source = {"kind": "redrawn training views", "task": task.name, "task_hash": task.hash,
              "dataset_hash": task.stage_hash("dataset"), "seed": cfg.seed, "samples_per_object": samples_per_object,
              "objects": objects, "streams": "graspbench.dataset.sample_rng(seed, object, k), k < samples_per_object",
              "seconds": round(time.perf_counter() - t0, 1)}
    return depth_summary(add_depth_sums(parts), source)
