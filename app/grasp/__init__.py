"""The grasp manifold (eqs. 5-7), the planned stitch (eqs. 1-4) and the cost with its exact
gradient (eqs. 8-17).

Owns: grasp frames, the stitch samples, H(z), its branches and feasibility. Imports models and
kinematics only; must not import optimiser, control, sim or any I/O library.
"""

from app.grasp.cost import Branch, CostBatch, FailKind, GraspCost, GraspTrajectory, JointLimits
from app.grasp.manifold import R_JAW_FLIP, R_PAPER_TO_TIP, GraspManifold, GraspProjection
from app.grasp.problem import GraspProblem, joint_limits, pose_matrix
from app.grasp.stitch import Stitch

__all__ = [
    "R_JAW_FLIP",
    "R_PAPER_TO_TIP",
    "Branch",
    "CostBatch",
    "FailKind",
    "GraspCost",
    "GraspManifold",
    "GraspProblem",
    "GraspProjection",
    "GraspTrajectory",
    "JointLimits",
    "Stitch",
    "joint_limits",
    "pose_matrix",
]
