"""`ScorerMethod` (`dcnn-score`): grasp candidates on the visible surface, ranked by the learned scorer.

From the depth image and the camera alone (no object model, no true pose): the candidates of
`graspbench.candidates` (at the visible surface's centroid, the hand's approach along the viewing ray
tilted and rolled), what each sees (`height_maps`), the scorer's predicted probability that it holds
(`graspbench.model.scorer.Scorer`, trained on labelled candidates of the training objects,
`graspbench.scorer_dataset`), and the best-scored candidate. The candidates' settings come from the
model folder (those its training data was made with). The method reads real geometry, so it skips
Z-compensation; AVPP applies to it as to any method.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from graspbench.methods.base import GraspMethod


class ScorerMethod(GraspMethod):
    """folder: a scorer model folder (scorer.json + params.msgpack); approach `(3,)`: the hand's
    approach axis (GCP frame)."""

    name = "dcnn-score"
    z_compensation = False
    #: what its predictions depend on beside this class (graspbench.benchmark.code_version)
    code_modules = ("candidates.py", "model/scorer.py")

    def __init__(self, folder: str | Path, approach=(0.0, 0.0, 1.0)):
        from graspbench.model.scorer import Scorer

        self.folder = Path(folder)
        self.checkpoint_dir = self.folder  # the fingerprint hashes its params.msgpack, not the path
        self.scorer = Scorer(self.folder)
        self.approach = tuple(float(x) for x in approach)
        self.last_scores: np.ndarray | None = None

    @classmethod
    def for_task(cls, task, folder) -> ScorerMethod:
        from graspbench.hands import load_hand

        return cls(folder, load_hand(task.config["hand"]).approach_axis)

    def predict(self, depth: np.ndarray, camera: Any = None) -> np.ndarray:
        """`depth: (H, W) float32, m` → `(4, 4) float64` T_cam_gcp, the best-scored candidate."""
        from graspbench.candidates import candidates, height_maps, object_points

        if camera is None:
            raise ValueError(f"{self.name}: needs the camera (its candidates are placed on the back-projected pixels)")
        c = self.scorer.data_config
        P = object_points(depth, camera)
        C = candidates(depth, camera, self.approach, int(c["rolls"]), math.radians(float(c["tilt_deg"])), points=P)
        maps = height_maps(depth, camera, C, int(c["grid"]), float(c["half"]), float(c["depth_range"]), self.approach,
                           points=P)
        s = self.scorer.scores(maps)
        self.last_scores = s
        return C[int(np.argmax(s))]

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "model": self.folder.name, "approach": list(self.approach),
                "candidates": self.scorer.data_config}
