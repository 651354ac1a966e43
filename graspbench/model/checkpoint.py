"""Checkpoint folders: the configuration, orbax training state, and a params-only export.

A model folder (the training workdir; default `data_dir()/models/<name>/`):

    config.json              the full `Config` (`Config.to_dict`), written when training starts
    camera.json              optional: the intrinsics of the training images (width, height, fovy_deg,
                             focal_px, cx, cy), read by `python -m graspbench predict` for drawing
    training_depth.json      the training images' mean object-pixel depth and its spread (m): the target
                             of Z-compensation (graspbench.training_depth; required by DcnnMethod)
    params.msgpack           params-only export (flax.serialization msgpack, float32): what inference
                             loads; rewritten (atomically) with every checkpoint
    checkpoints/<step>/      orbax CheckpointManager steps, last `keep_checkpoints` kept; each holds
        state/               params, Adam state, step, RNG key data (orbax StandardSave)
        meta/                JSON: step, epoch, batch within the epoch, samples seen, wall time
    metrics_steps.csv, metrics_epochs.csv, metrics.json, loss_curve.png, train_info.json

Orbax writes each step to a temporary folder and renames it when complete, so an interrupted save
never leaves a checkpoint that looks finished.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from graspbench.errors import GraspbenchError
from graspbench.io import atomic_write_bytes, atomic_write_json, atomic_write_text
from graspbench.model.config import Config, ConfigError

CONFIG_FILE = "config.json"
CAMERA_FILE = "camera.json"
PARAMS_FILE = "params.msgpack"
CHECKPOINTS_DIR = "checkpoints"


class CheckpointError(GraspbenchError, RuntimeError):
    """A checkpoint folder is missing, incomplete, or does not match the configuration."""


# ---------------------------------------------------------------------- config and camera
def write_config(folder: str | Path, cfg: Config) -> Path:
    return atomic_write_text(Path(folder) / CONFIG_FILE, cfg.to_json())


def read_config(folder: str | Path) -> Config:
    path = Path(folder) / CONFIG_FILE
    if not path.is_file():
        raise CheckpointError(f"{folder}: no {CONFIG_FILE} (not a graspbench model folder)")
    try:
        return Config.from_dict(json.loads(path.read_text()))
    except (json.JSONDecodeError, ConfigError) as exc:
        raise CheckpointError(f"{path}: {exc}") from exc


def camera_dict(camera) -> dict[str, Any] | None:
    """Intrinsics of any camera-like object with width, height and fovy (rad) or focal — e.g.
    `graspbench.render.PinholeCamera` — as a JSON-able dict; None if it has none of them."""
    if camera is None:
        return None
    if isinstance(camera, dict):
        d = dict(camera)
    else:
        d = {k: getattr(camera, k) for k in ("width", "height", "fovy", "focal") if hasattr(camera, k)}
    if "width" not in d or "height" not in d:
        return None
    w, h = int(d["width"]), int(d["height"])
    if "focal_px" in d:
        f = float(d["focal_px"])
    elif "focal" in d:
        f = float(d["focal"])
    elif "fovy_deg" in d:
        f = 0.5 * h / np.tan(np.radians(float(d["fovy_deg"])) / 2)
    elif "fovy" in d:
        f = 0.5 * h / np.tan(float(d["fovy"]) / 2)
    else:
        return None
    return {"width": w, "height": h, "focal_px": f, "fovy_deg": float(np.degrees(2 * np.arctan(0.5 * h / f))),
            "cx": float(d.get("cx", 0.5 * w)), "cy": float(d.get("cy", 0.5 * h))}


def write_camera(folder: str | Path, camera) -> Path | None:
    d = camera_dict(camera)
    return None if d is None else atomic_write_json(Path(folder) / CAMERA_FILE, d)


def read_camera(folder: str | Path) -> dict[str, Any] | None:
    path = Path(folder) / CAMERA_FILE
    return json.loads(path.read_text()) if path.is_file() else None


# ---------------------------------------------------------------------- params-only export
def export_params(folder: str | Path, params) -> Path:
    """Write `params` (a pytree of arrays) to `folder/params.msgpack` atomically."""
    import flax.serialization
    import jax

    host = jax.tree_util.tree_map(lambda a: np.asarray(jax.device_get(a), dtype=np.float32), params)
    return atomic_write_bytes(Path(folder) / PARAMS_FILE, flax.serialization.to_bytes(host))


def load_params(folder: str | Path, cfg: Config | None = None):
    """Parameters for inference from a model folder: `params.msgpack`, else the params of the latest
    orbax checkpoint. Shapes are checked against `cfg` (default: the folder's config.json)."""
    import flax.serialization
    import jax

    from graspbench.model.dcnn import param_shapes

    folder = Path(folder)
    cfg = cfg or read_config(folder)
    target = jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), param_shapes(cfg))
    path = folder / PARAMS_FILE
    if path.is_file():
        try:
            params = flax.serialization.from_bytes(target, path.read_bytes())
        except Exception as exc:  # msgpack/structure errors come in many types
            raise CheckpointError(f"{path}: cannot read the parameters ({type(exc).__name__}: {exc})") from exc
        _check_shapes(params, target, path)
        return params
    if latest_step(folder) is None:
        raise CheckpointError(f"{folder}: neither {PARAMS_FILE} nor an orbax checkpoint under {CHECKPOINTS_DIR}/")
    from graspbench.model.state import create_train_state

    abstract = jax.eval_shape(lambda: create_train_state(cfg))
    state, _ = restore(folder, abstract, keep=1)
    return state.params


def _check_shapes(params, target, where) -> None:
    import jax

    got = jax.tree_util.tree_map(np.shape, params)
    want = jax.tree_util.tree_map(np.shape, target)
    if got != want:
        raise CheckpointError(f"{where}: parameter shapes do not match the configuration")


# ---------------------------------------------------------------------- orbax training state
def manager(folder: str | Path, keep: int):
    """An orbax `CheckpointManager` for `folder/checkpoints/` keeping the last `keep` steps
    (synchronous saves: when `save` returns, the step is on disk)."""
    import orbax.checkpoint as ocp

    directory = (Path(folder) / CHECKPOINTS_DIR).resolve()
    options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True, enable_async_checkpointing=False)
    return ocp.CheckpointManager(directory, options=options, item_names=("state", "meta"))


def latest_step(folder: str | Path) -> int | None:
    """The newest complete checkpoint step in `folder`, or None."""
    directory = Path(folder) / CHECKPOINTS_DIR
    if not directory.is_dir():
        return None
    steps = [int(p.name) for p in directory.iterdir() if p.is_dir() and p.name.isdigit()]
    return max(steps) if steps else None


def save(mngr, state, meta: dict[str, Any]) -> None:
    """Save the training state (a `TrainState`) and `meta` (JSON) at `state.step`."""
    import orbax.checkpoint as ocp

    step = int(state.step)
    mngr.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(_to_saveable(state)),
                                            meta=ocp.args.JsonSave(meta)), force=True)
    mngr.wait_until_finished()


def restore(folder: str | Path, abstract_state, step: int | None = None, keep: int = 3):
    """(state, meta) of checkpoint `step` (default: the latest); `abstract_state` gives the structure."""
    import orbax.checkpoint as ocp

    step = latest_step(folder) if step is None else step
    if step is None:
        raise CheckpointError(f"{folder}: no checkpoint to restore under {CHECKPOINTS_DIR}/")
    mngr = manager(folder, keep)
    try:
        out = mngr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(_to_saveable(abstract_state)),
                                                         meta=ocp.args.JsonRestore()))
    except Exception as exc:  # orbax raises a variety of types for missing/corrupt items
        raise CheckpointError(f"{folder}: cannot restore checkpoint {step} ({type(exc).__name__}: {exc})") from exc
    finally:
        mngr.close()
    return _from_saveable(out["state"], abstract_state), dict(out["meta"])


def _to_saveable(state):
    # Orbax stores plain pytrees of arrays; the TrainState dataclass goes in as a dict.
    return {"step": state.step, "params": state.params, "opt_state": state.opt_state, "rng": state.rng}


def _from_saveable(tree, like):
    return like.replace(step=tree["step"], params=tree["params"], opt_state=tree["opt_state"], rng=tree["rng"])
