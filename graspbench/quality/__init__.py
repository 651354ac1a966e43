"""graspbench.quality — grasp quality from contacts: pure NumPy/SciPy, no MuJoCo.

Contacts in, numbers out: points (n, 3) m and normals (n, 3) pointing INTO the object, both in the
object frame. `contact_wrenches` builds linearised friction cones, `is_force_closure` decides
force closure exactly (NNLS, no qhull), `epsilon_quality` is the classical Ferrari-Canny epsilon,
`simox_quality` reproduces Simox's normalised score (what Schmidt et al. 2018 report),
`sample_pose_perturbations` / `perturbation_matrices` draw Simox's pose-uncertainty samples, and
`QualityProtocol` presets ("simox", "classical") record which of all this a result used.
"""

from .closure import (
    DEFAULT_TOL,
    RANK_TOL,
    epsilon_quality,
    epsilon_quality_batch,
    force_closure_reference,
    hull_margin_reference,
    is_force_closure,
    is_force_closure_batch,
)
from .perturbation import (
    RobustnessSummary,
    grid_pose_perturbations,
    perturbation_matrices,
    rpy_matrices,
    sample_pose_perturbations,
    summarize_robustness,
    truncated_normal_unit,
)
from .protocol import (
    PRESETS,
    GraspEvaluator,
    GraspScore,
    QualityProtocol,
    get_protocol,
    protocol_names,
    torque_scale_for,
)
from .simox import (
    SIMOX_FC_SLACK,
    HullMeasures,
    ObjectWrenchSpace,
    SimoxQuality,
    face_centroids_normals,
    object_wrench_space,
    simox_contact_wrenches,
    simox_hull_measures,
    simox_object_constants,
    simox_quality,
)
from .wrenches import contact_wrenches, contact_wrenches_batch, pad_contacts, rows_per_contact, soft_torsion, tangent_basis

__all__ = [
    "DEFAULT_TOL",
    "RANK_TOL",
    "contact_wrenches",
    "contact_wrenches_batch",
    "rows_per_contact",
    "soft_torsion",
    "pad_contacts",
    "tangent_basis",
    "is_force_closure",
    "is_force_closure_batch",
    "epsilon_quality",
    "epsilon_quality_batch",
    "force_closure_reference",
    "hull_margin_reference",
    "SIMOX_FC_SLACK",
    "HullMeasures",
    "ObjectWrenchSpace",
    "SimoxQuality",
    "face_centroids_normals",
    "object_wrench_space",
    "simox_contact_wrenches",
    "simox_hull_measures",
    "simox_object_constants",
    "simox_quality",
    "RobustnessSummary",
    "grid_pose_perturbations",
    "perturbation_matrices",
    "rpy_matrices",
    "sample_pose_perturbations",
    "summarize_robustness",
    "truncated_normal_unit",
    "PRESETS",
    "GraspEvaluator",
    "GraspScore",
    "QualityProtocol",
    "get_protocol",
    "protocol_names",
    "torque_scale_for",
]
