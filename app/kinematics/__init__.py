"""Kinematics of the PSM (and, for guidance, the MTM): forward, differential and inverse.

Owns: batched numpy FK/Jacobian/IK of the PSM, SE(3) helpers. Imports only ``app.models``; must not
import grasp, optimiser, control or any I/O library.
"""

from app.kinematics.psm import ChainFrames, IkCode, IkSolution, PsmKinematics

__all__ = ["ChainFrames", "IkCode", "IkSolution", "PsmKinematics"]
