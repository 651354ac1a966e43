"""The `[evaluation]` section of a task (`EvaluationConfig`): what a run evaluates and how, checked
when the task is read, with the keys that change no record (`NOT_RESULT_KEYS`). One schema per task
section (STYLE.md); `graspbench.benchmark` runs what it describes."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from graspbench.errors import GraspbenchError
from graspbench.physics.hold import HoldConfig, HoldError

# The protocols a task scores when its [evaluation] section names none, in order (the first is the headline).
DEFAULT_PROTOCOLS = ("hand", "simox", "classical", "soft")
DEFAULT_PREDICT_TIMEOUT = 120.0  # s, [evaluation] predict_timeout
# [evaluation] keys that change neither a sample's record nor the table: not part of the evaluation key
# nor of a run's identity (`run_identity`). predict_timeout is handled per chunk (`read_chunk`).
NOT_RESULT_KEYS = ("chunk_size", "predict_timeout")


class EvaluationError(GraspbenchError, RuntimeError):
    """A run that cannot start or go on: a bad [evaluation] section, a folder locked by another run."""


@dataclass(frozen=True)
class EvaluationConfig:
    """The `[evaluation]` section of a task.

    samples_per_object: executed grasps per object (the paper: 256); perturbations: displaced copies
    per valid grasp (300); seed: root of the view and perturbation streams; chunk_size: samples per
    unit of work; protocols: the quality protocols every executed grasp and each of its displaced copies
    is scored under, on the same closings (graspbench.quality presets; the first is the headline, the
    one Table I's flat columns and the leaderboard's order use; "simox" is the paper's; "hand" names
    the hand's own `protocol` in hand.toml — "simox" unless the hand says otherwise, "soft" for
    two-pad grippers; `for_task` resolves it, drops repeats, and results record the concrete names);
    preshape:
    the hand preshape grasps are executed with (None = open hand, as the planner's grasps);
    checkpoint: the DCNN `dcnn` means (see graspbench.methods.registry); bootstrap: resamples of the
    95% confidence intervals; examples: pictures per object in examples.png; hold: the dynamic hold
    test's constants (`[evaluation.hold]`, `graspbench.physics.hold.HoldConfig`), run on every valid
    executed grasp unless `enabled = false`; predict_timeout: seconds
    one `predict` (or one chunk's `predict_batch`) may take before its samples are failures with the
    reason "timed out after N s" (`run --predict-timeout`; not part of the evaluation key, see
    `read_chunk`)."""

    samples_per_object: int = 256
    perturbations: int = 300
    seed: int = 0
    chunk_size: int = 16
    protocols: tuple[str, ...] = DEFAULT_PROTOCOLS
    preshape: str | None = None
    checkpoint: str | None = None
    bootstrap: int = 1000
    examples: int = 1
    hold: HoldConfig = field(default_factory=HoldConfig)
    predict_timeout: float = DEFAULT_PREDICT_TIMEOUT

    @classmethod
    def from_section(cls, section: dict[str, Any] | None, where: str = "[evaluation]") -> EvaluationConfig:
        section = dict(section or {})
        known = set(cls.__dataclass_fields__)
        if "protocol" in section:
            raise EvaluationError(f"{where}: protocol = {section['protocol']!r} is no longer a key; name the protocols "
                                  f"as a list, e.g. protocols = [{section['protocol']!r}] (the first is the headline)")
        unknown = sorted(set(section) - known)
        if unknown:
            import difflib

            hints = []
            for k in unknown:
                close = difflib.get_close_matches(k, sorted(known), n=1, cutoff=0.6)
                hints.append(f"{k!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
            raise EvaluationError(f"{where}: unknown key{'s' if len(unknown) > 1 else ''} {', '.join(hints)}; "
                                  f"known: {', '.join(sorted(known))}")
        if "protocols" in section:
            from graspbench.quality import parse_protocol_names

            try:
                section["protocols"] = parse_protocol_names(section["protocols"], f"{where} protocols")
            except ValueError as exc:
                raise EvaluationError(str(exc)) from None
        try:
            section["hold"] = HoldConfig.from_section(section.get("hold"), f"{where} hold")
        except HoldError as exc:
            raise EvaluationError(str(exc)) from None
        cfg = cls(**section)
        for key in ("samples_per_object", "chunk_size", "bootstrap"):
            if not (isinstance(getattr(cfg, key), int) and getattr(cfg, key) >= 1):
                raise EvaluationError(f"{where}: {key} must be a positive integer, got {getattr(cfg, key)!r}")
        if not (isinstance(cfg.perturbations, int) and cfg.perturbations >= 0):
            raise EvaluationError(f"{where}: perturbations must be an integer >= 0, got {cfg.perturbations!r}")
        t = cfg.predict_timeout
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not (t > 0 and t != float("inf")):
            raise EvaluationError(f"{where}: predict_timeout must be a number of seconds > 0, got {t!r}")
        return replace(cfg, predict_timeout=float(t))

    @classmethod
    def for_task(cls, task) -> EvaluationConfig:
        """The task's [evaluation] section, with protocol "hand" replaced by its hand's protocol and
        repeats dropped (the first occurrence keeps its place)."""
        cfg = cls.from_section(task.config.get("evaluation"), f"{task.path}: [evaluation]")
        if "hand" in cfg.protocols:
            from graspbench.hands.registry import require_hand

            cfg = cfg.resolved(require_hand(task.config["hand"]))
        return cfg

    def resolved(self, hand) -> EvaluationConfig:
        """This section with protocol "hand" replaced by `hand.protocol` (a `HandSpec`), repeats dropped
        (the first occurrence keeps its place)."""
        if "hand" not in self.protocols:
            return self
        names = tuple(dict.fromkeys(hand.protocol if n == "hand" else n for n in self.protocols))
        return replace(self, protocols=names)

    def to_dict(self) -> dict[str, Any]:
        return {k: (v.to_dict() if isinstance(v, HoldConfig) else list(v) if isinstance(v, tuple) else v)
                for k, v in self.__dict__.items()}

    @property
    def protocol(self) -> str:
        """The headline protocol's name (the first of `protocols`)."""
        return self.protocols[0]

    def quality_protocols(self) -> list:
        """The `QualityProtocol` of every name in `protocols`, in order, with `n_perturbations` set to
        this section's `perturbations` (the count actually used, so the recorded values are true).
        "hand" must have been resolved (`for_task`)."""
        from graspbench.quality import get_protocol

        if "hand" in self.protocols:
            raise EvaluationError('[evaluation] protocols: "hand" is resolved by EvaluationConfig.for_task(task)')

        return [get_protocol(n, n_perturbations=self.perturbations) for n in self.protocols]
