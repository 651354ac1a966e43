"""Grasp-synthesis methods behind one interface (`GraspMethod`: depth image + camera → GCP pose).

    from graspbench.methods import DcnnMethod
    method = DcnnMethod("data/models/table1-cpu")
    T = method.predict(depth, camera)     # (4, 4) float64, camera frame

`DcnnMethod` imports JAX on first use, not when this package is imported.
"""

from graspbench.methods.base import GraspMethod, GroundTruthMethod, is_rigid_transform
from graspbench.methods.baselines import CentroidMethod, OracleMethod, RandomMethod
from graspbench.methods.registry import load_method, method_slug

__all__ = ["GraspMethod", "GroundTruthMethod", "DcnnMethod", "CentroidMethod", "RandomMethod", "OracleMethod",
           "load_method", "method_slug", "is_rigid_transform"]


def __getattr__(name):
    if name == "DcnnMethod":
        from graspbench.methods.dcnn import DcnnMethod
        return DcnnMethod
    raise AttributeError(name)
