"""What a closing returns: the final joints and the contacts (the reference loop
`graspbench.sim.closing` and the engine `graspbench.sim.engine` return the same types)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Contact:
    """A finger (or palm) contact: `point (3,) float64, m, object frame` on the object surface,
    `normal (3,) float64` unit, pointing into the object (the push direction), `distance` m ≥ 0."""

    link: str
    point: np.ndarray
    normal: np.ndarray
    distance: float
    actor: str | None = None


@dataclass
class ClosingResult:
    """What `close_hand` returns. `q (n_joints,)` in `hand.joints` order."""

    q: np.ndarray
    contacts: list[Contact]
    initial_collision: bool = False
    colliding_links: list[str] = field(default_factory=list)
    iterations: int = 0
    rounds: int = 0
    collision_checks: int = 0
    stop_reason: dict[str, str] = field(default_factory=dict)

    @property
    def touching_links(self) -> frozenset[str]:
        return frozenset(c.link for c in self.contacts)

    @property
    def touching_actors(self) -> frozenset[str]:
        return frozenset(c.actor for c in self.contacts if c.actor is not None)
