"""Configuration as data: frozen dataclasses, JSON round trip, presets (`paper`, `cpu`, `tiny`).

    cfg = get_config("cpu")                                   # a preset
    cfg = cfg.override({"train.batch_size": 16, "loss.variant": "geodesic"})
    Config.from_dict(json.loads(text)) == cfg                 # what the workdir's config.json holds

Every constant of a training run is in here, the seed included; nothing in `graspbench.model` reads a
default from anywhere else. SI units (m, rad) unless a field's name says otherwise.

Presets (parameter counts: `graspbench.model.dcnn.param_count`; speeds: docs/model.md):

- `paper` — Schmidt et al. 2018, Fig. 4: 200×200×1 input, conv 5×5/64 → ReLU → max-pool 3×3/2 → LRN
  → conv 5×5/64 → ReLU → LRN → max-pool 3×3/2 → dense 384 → dense 192 → dense 6, 'SAME' padding
  (TF's CIFAR-10 model, which this architecture is: 200 → 100 → 50, 50·50·64·384 weights in the first
  dense layer); 61,619,590 parameters (the paper: "approximately 61.5 million"); batch 128.
- `cpu` — the same code path, reduced for a 2-core CPU: the 200×200 image is average-pooled 4×4 to
  50×50 inside the model, conv 32/32 filters, dense 192/96.
- `tiny` — for tests: 32×32 input, average-pooled 2×2 to 16×16, conv 4/4, dense 16/8, batch 4.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any

from graspbench.errors import GraspbenchError

FORMAT_VERSION = 1
LOSS_VARIANTS = ("paper", "wrapped", "geodesic")
HEADS = ("rpy", "multi")
LR_SCHEDULES = ("constant", "cosine", "warmup_cosine")
DTYPES = ("float32", "bfloat16")


class ConfigError(GraspbenchError, ValueError):
    """A model/training configuration is invalid (unknown preset or field, bad value)."""


@dataclass(frozen=True)
class ModelConfig:
    """The network (`graspbench.model.dcnn.DCNN`).

    The model takes `(B, input_height, input_width, 1) float32` depth in m (0 = background) and
    normalises it itself: x = (depth − input_offset) · input_scale (recorded here so that a checkpoint
    carries it), then average-pools by `downsample` (1 = off). Its 6 outputs are
    label_offset + label_scale · (W h + b): (x, y, z) m and (roll, pitch, yaw) rad of the GCP in the
    camera frame — a fixed affine map of the linear output layer, so that initial predictions sit near
    the label distribution (z ≈ 0.42 m) instead of at 0; it adds no parameters.
    """

    input_height: int = 200
    input_width: int = 200
    downsample: int = 1                    # average-pooling factor applied first (cpu/tiny presets)
    input_offset: float = 0.42             # m: the paper's rendering distance
    input_scale: float = 10.0              # 1/m: ±5 cm around 0.42 m → ±0.5
    conv_features: tuple[int, ...] = (64, 64)
    kernel_size: int = 5
    pool_window: int = 3
    pool_stride: int = 2
    padding: str = "SAME"                  # 'SAME' (TF CIFAR-10): 200 → 100 → 50; gives the paper's 61.5 M
    lrn_radius: int = 4                    # TF local_response_normalization semantics (see dcnn.lrn)
    lrn_bias: float = 1.0
    lrn_alpha: float = 0.001 / 9.0
    lrn_beta: float = 0.75
    dense_features: tuple[int, ...] = (384, 192)
    label_offset: tuple[float, ...] = (0.0, 0.0, 0.42, 0.0, 0.0, 0.0)
    label_scale: tuple[float, ...] = (0.1, 0.1, 0.1, 1.0, 1.0, 1.0)
    dtype: str = "float32"                 # compute dtype ("bfloat16" on GPUs); parameters stay float32
    remat: bool = False                    # recompute the conv blocks in the backward pass (less memory)
    # "rpy": the paper's head, 6 outputs (x, y, z, roll, pitch, yaw). "multi": `hypotheses` poses, each
    # (x, y, z) m + a 6-D rotation (two columns of R, Zhou et al. 2019) + a confidence logit
    # (graspbench.model.hypotheses); label_offset[3:] is then the reference rotation (rpy) the 6-D
    # outputs start from.
    head: str = "rpy"
    hypotheses: int = 1

    @property
    def input_shape(self) -> tuple[int, int]:
        return (self.input_height, self.input_width)

    @property
    def output_shape(self) -> tuple[int, ...]:
        """Per image: (6,) for the rpy head, (hypotheses, 10) for the multi head."""
        return (6,) if self.head == "rpy" else (self.hypotheses, 10)


@dataclass(frozen=True)
class LossConfig:
    """The loss (`graspbench.model.loss`, paper III-D). variant: "paper" compares the rpy vectors
    directly (as written; breaks at ±π), "wrapped" wraps each angle difference to (−π, π], "geodesic"
    uses the angle between the two rotation matrices."""

    variant: str = "paper"
    theta: float = 0.02                    # m, position normaliser (III-D)
    omega: float = math.pi / 16            # rad, rotation normaliser
    # multi head only (graspbench.model.hypotheses): each sample's label is its `targets` database grasps
    # nearest Φ (the paper's label first); relaxed winner-takes-all with weight `wta_epsilon` spread over
    # the other hypotheses; the confidence logits learn which hypothesis wins (cross-entropy, weight
    # `confidence_weight`).
    targets: int = 1
    wta_epsilon: float = 0.05
    confidence_weight: float = 0.5

    def label_width(self, head: str) -> int:
        """Columns of a label row: 6 (x, y, z, roll, pitch, yaw) for the rpy head; for the multi head
        targets × 12 (x, y, z m, then R row-major, camera frame, per target)."""
        return 6 if head == "rpy" else 12 * self.targets


@dataclass(frozen=True)
class TrainConfig:
    """The training loop (`graspbench.model.train`)."""

    seed: int = 0                          # parameter init, batch order, validation split
    batch_size: int = 128
    num_steps: int = 0                     # total optimizer steps; 0 → num_epochs · steps per epoch
    num_epochs: int = 100
    learning_rate: float = 1e-4            # Adam (peak, for the schedules)
    lr_schedule: str = "constant"          # constant | cosine (to lr_final_fraction) | warmup_cosine
    warmup_steps: int = 0
    lr_final_fraction: float = 0.01
    adam_b1: float = 0.9
    adam_b2: float = 0.999
    adam_eps: float = 1e-8
    grad_clip_norm: float = 0.0            # 0 = off
    val_fraction: float = 0.05             # of the samples, a seeded index split
    # training objects held out entirely: validation on unseen objects (replaces val_fraction where set;
    # never the evaluation objects)
    val_objects: tuple[str, ...] = ()
    val_every_steps: int = 0               # 0 → once per epoch (and at the end)
    val_max_batches: int = 0               # 0 → the whole validation split
    log_every_steps: int = 10              # metrics are fetched from the device this often
    checkpoint_every_steps: int = 1000
    keep_checkpoints: int = 3
    prefetch_batches: int = 2              # background reader queue depth
    pool_shards: int = 4                   # dataset shards shuffled together (memory ≈ pool · shard size)


@dataclass(frozen=True)
class Config:
    name: str = "paper"
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def __post_init__(self):
        validate(self)

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for sec in ("model", "loss", "train"):
            d[sec] = {k: list(v) if isinstance(v, tuple) else v for k, v in d[sec].items()}
        d["format_version"] = FORMAT_VERSION
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n"

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Config:
        d = dict(d)
        version = d.pop("format_version", FORMAT_VERSION)
        if version != FORMAT_VERSION:
            raise ConfigError(f"config format_version {version} is not {FORMAT_VERSION}")
        unknown = set(d) - {"name", "model", "loss", "train"}
        if unknown:
            raise ConfigError(f"config: unknown sections {sorted(unknown)}")
        return cls(name=str(d.get("name", "custom")),
                   model=_section(ModelConfig, d.get("model", {}), "model"),
                   loss=_section(LossConfig, d.get("loss", {}), "loss"),
                   train=_section(TrainConfig, d.get("train", {}), "train"))

    def override(self, changes: dict[str, Any]) -> Config:
        """A copy with dotted fields replaced: {"train.batch_size": 16, "model.dtype": "bfloat16"}."""
        parts: dict[str, dict[str, Any]] = {"model": {}, "loss": {}, "train": {}}
        name = self.name
        for key, value in changes.items():
            if key == "name":
                name = str(value)
                continue
            sec, _, fld = key.partition(".")
            if sec not in parts or not fld:
                raise ConfigError(f"config override {key!r}: expected 'model.X', 'loss.X' or 'train.X'")
            parts[sec][fld] = value
        sections = {}
        for sec, fields_ in parts.items():
            current = dataclasses.asdict(getattr(self, sec))
            current.update(fields_)
            sections[sec] = _section(type(getattr(self, sec)), current, sec)
        return Config(name=name, **sections)


def _section(cls, raw: dict[str, Any], where: str):
    if not isinstance(raw, dict):
        raise ConfigError(f"config section {where!r} must be a table, got {type(raw).__name__}")
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(raw) - set(known)
    if unknown:
        raise ConfigError(f"config section {where!r}: unknown fields {sorted(unknown)} (known: {sorted(known)})")
    out = {}
    for k, v in raw.items():
        default = getattr(cls(), k)
        try:
            if isinstance(default, tuple):
                v = tuple(type(default[0])(x) for x in v) if default else tuple(v)
            elif isinstance(default, bool):
                if not isinstance(v, bool):
                    raise TypeError
            elif isinstance(default, int):
                if isinstance(v, bool) or float(v) != int(v):
                    raise TypeError
                v = int(v)
            elif isinstance(default, float):
                v = float(v)
            elif isinstance(default, str):
                if not isinstance(v, str):
                    raise TypeError
        except (TypeError, ValueError):
            raise ConfigError(f"config {where}.{k}: expected {type(default).__name__}, got {v!r}") from None
        out[k] = v
    return cls(**out)


def validate(cfg: Config) -> None:
    m, l, t = cfg.model, cfg.loss, cfg.train
    problems = []
    if m.input_height < 1 or m.input_width < 1:
        problems.append(f"model input {m.input_height}×{m.input_width} must be positive")
    if m.downsample < 1 or m.input_height % m.downsample or m.input_width % m.downsample:
        problems.append(f"model.downsample {m.downsample} must be ≥ 1 and divide the input {m.input_height}×{m.input_width}")
    if not m.input_scale > 0:
        problems.append("model.input_scale must be > 0")
    if len(m.conv_features) < 1 or min(m.conv_features) < 1:
        problems.append("model.conv_features must be positive")
    if len(m.dense_features) < 1 or min(m.dense_features) < 1:
        problems.append("model.dense_features must be positive")
    if m.padding not in ("SAME", "VALID"):
        problems.append(f"model.padding must be 'SAME' or 'VALID', got {m.padding!r}")
    if len(m.label_offset) != 6 or len(m.label_scale) != 6:
        problems.append("model.label_offset and label_scale need 6 entries")
    if m.head not in HEADS:
        problems.append(f"model.head must be one of {HEADS}, got {m.head!r}")
    if m.hypotheses < 1 or (m.head == "rpy" and m.hypotheses != 1):
        problems.append(f"model.hypotheses must be ≥ 1 (1 for the rpy head), got {m.hypotheses}")
    if l.targets < 1 or not 0.0 <= l.wta_epsilon < 1.0 or l.confidence_weight < 0:
        problems.append("loss.targets must be ≥ 1, loss.wta_epsilon in [0, 1), loss.confidence_weight ≥ 0")
    if m.head == "multi" and l.variant != "geodesic":
        problems.append("the multi head compares rotation matrices: loss.variant must be 'geodesic'")
    if m.dtype not in DTYPES:
        problems.append(f"model.dtype must be one of {DTYPES}, got {m.dtype!r}")
    if l.variant not in LOSS_VARIANTS:
        problems.append(f"loss.variant must be one of {LOSS_VARIANTS}, got {l.variant!r}")
    if not (l.theta > 0 and l.omega > 0):
        problems.append("loss.theta and loss.omega must be > 0")
    if t.batch_size < 1:
        problems.append("train.batch_size must be ≥ 1")
    if t.num_steps < 0 or t.num_epochs < 0 or (t.num_steps == 0 and t.num_epochs == 0):
        problems.append("train: need num_steps > 0 or num_epochs > 0")
    if t.lr_schedule not in LR_SCHEDULES:
        problems.append(f"train.lr_schedule must be one of {LR_SCHEDULES}, got {t.lr_schedule!r}")
    if not t.learning_rate > 0:
        problems.append("train.learning_rate must be > 0")
    if not 0.0 <= t.val_fraction < 1.0:
        problems.append("train.val_fraction must be in [0, 1)")
    if t.checkpoint_every_steps < 1 or t.keep_checkpoints < 1 or t.log_every_steps < 1:
        problems.append("train: checkpoint_every_steps, keep_checkpoints and log_every_steps must be ≥ 1")
    if t.prefetch_batches < 1:
        problems.append("train.prefetch_batches must be ≥ 1")
    if problems:
        raise ConfigError(f"config {cfg.name!r}: " + "; ".join(problems))


# ---------------------------------------------------------------------- presets
def paper() -> Config:
    """Exactly the paper's network and batch size (Fig. 4, III-D)."""
    return Config(name="paper", model=ModelConfig(), loss=LossConfig(),
                  train=TrainConfig(batch_size=128, num_epochs=100, learning_rate=1e-4,
                                    checkpoint_every_steps=1000, log_every_steps=50))


def cpu() -> Config:
    """Same code path, sized for 2 CPU cores: 4×4 average pooling to 50×50, conv 32/32, dense 192/96."""
    return Config(name="cpu",
                  model=ModelConfig(downsample=4, conv_features=(32, 32), dense_features=(192, 96)),
                  loss=LossConfig(),
                  train=TrainConfig(batch_size=32, num_steps=6250, num_epochs=0, learning_rate=3e-4,
                                    lr_schedule="warmup_cosine", warmup_steps=200,
                                    checkpoint_every_steps=500, log_every_steps=10))


def tiny() -> Config:
    """For tests: 32×32 input pooled to 16×16, conv 4/4, dense 16/8 (a few thousand parameters)."""
    return Config(name="tiny",
                  model=ModelConfig(input_height=32, input_width=32, downsample=2, conv_features=(4, 4),
                                    dense_features=(16, 8)),
                  loss=LossConfig(),
                  train=TrainConfig(batch_size=4, num_steps=8, num_epochs=0, learning_rate=1e-3,
                                    val_fraction=0.25, checkpoint_every_steps=4, keep_checkpoints=2,
                                    log_every_steps=1, prefetch_batches=2))


def mh() -> Config:
    """Multi-hypothesis DCNN (`dcnn-mh`), sized for 2 CPU cores: the cpu preset's 50×50 input (4×4
    average pooling of the 200×200 image), three conv blocks 3×3 32/48/64, dense 256/128, and a head of 8
    hypotheses (pose + 6-D rotation + confidence) trained against each view's 8 database grasps nearest
    Φ (graspbench.model.hypotheses)."""
    return Config(name="mh",
                  model=ModelConfig(downsample=4, conv_features=(32, 48, 64), kernel_size=3, dense_features=(256, 128),
                                    head="multi", hypotheses=8,
                                    label_offset=(0.0, 0.0, 0.42, 0.0, -0.3490658503988659, 0.0)),
                  loss=LossConfig(variant="geodesic", targets=8),
                  train=TrainConfig(batch_size=64, num_steps=4000, num_epochs=0, learning_rate=1e-3,
                                    lr_schedule="warmup_cosine", warmup_steps=300, lr_final_fraction=0.02,
                                    grad_clip_norm=5.0, val_every_steps=1000, val_max_batches=100,
                                    checkpoint_every_steps=500,
                                    val_objects=("golf_ball", "gelatin_box", "tuna_fish_can"),
                                    log_every_steps=20))


def tiny_mh() -> Config:
    """The multi head for tests: the tiny network with 3 hypotheses against 2 targets."""
    t = tiny()
    return Config(name="tiny-mh", model=dataclasses.replace(t.model, head="multi", hypotheses=3),
                  loss=dataclasses.replace(t.loss, variant="geodesic", targets=2), train=t.train)


PRESETS = {"paper": paper, "cpu": cpu, "tiny": tiny, "mh": mh, "tiny-mh": tiny_mh}


def get_config(name: str) -> Config:
    try:
        return PRESETS[name]()
    except KeyError:
        raise ConfigError(f"unknown config preset {name!r} (known: {', '.join(PRESETS)})") from None
