"""The surgeon's rule of thumb for where to hold a curved needle, as a grasp z = [n, alpha].

Surgical teaching is to grasp a curved needle at a right angle, at the junction of its proximal and middle
thirds (MSD Manual, Professional Edition, "How To Repair a Laceration With Simple Interrupted Sutures"):
on its body, a third of the way from the swage, never on the point, which must stay free and sharp, nor
on the swage, which holds the suture. In the manifold of eq. (5) that is n = 1/3 and alpha = 0: the
tangent along the jaw hinge and the approach axis z_tip along the normal of the needle's plane.
"""

from __future__ import annotations

import numpy as np

from app.grasp.manifold import GraspManifold
from app.kinematics.se3 import Array

__all__ = ["SURGEON_RULE_ALPHA_RAD", "SURGEON_RULE_N", "surgeon_rule_grasp"]

SURGEON_RULE_N = 1.0 / 3.0  # a third of the arc from the swage (n = 0) towards the point (n = 1)
SURGEON_RULE_ALPHA_RAD = 0.0  # the needle at right angles to the jaws, approach normal to its plane


def surgeon_rule_grasp(manifold: GraspManifold) -> Array:
    """The rule-of-thumb grasp [1/3, 0], moved into the manifold's box of eq. (12) if it lies outside."""
    return manifold.clip(np.array([SURGEON_RULE_N, SURGEON_RULE_ALPHA_RAD]))
