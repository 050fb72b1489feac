"""Build Pinocchio models of the PSM (modified DH) and the MTM (standard DH) from their descriptions.

The PSM model's joint frames coincide with the DH frames of ``robots/psm_classic.yaml``; a frame
``tool_tip`` carries the tool offset. The MTM model carries the approximate inertias and a frame
``tip`` at DH frame 7.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from app.models.descriptions import MtmDescription, PsmDescription

__all__ = ["TIP_FRAME", "TOOL_TIP_FRAME", "build_mtm_model", "build_psm_model"]

TOOL_TIP_FRAME = "tool_tip"
TIP_FRAME = "tip"


def _rot_x(angle: float) -> pin.SE3:
    return pin.SE3(pin.utils.rotate("x", angle), np.zeros(3))


def _rot_z(angle: float) -> pin.SE3:
    return pin.SE3(pin.utils.rotate("z", angle), np.zeros(3))


def _trans(x: float, y: float, z: float) -> pin.SE3:
    return pin.SE3(np.eye(3), np.array([x, y, z]))


def build_psm_model(desc: PsmDescription) -> pin.Model:
    """Modified DH: frame_i = frame_{i-1} RotX(alpha) TransX(a) RotZ(theta) TransZ(d)."""
    model = pin.Model()
    model.name = desc.name
    parent = 0
    for joint in desc.joints:
        if joint.type == "revolute":
            # RotZ(q + off) TransZ(d) == RotZ(off) TransZ(d) RotZ(q): the joint motion comes last.
            placement = (
                _rot_x(joint.alpha) * _trans(joint.a_m, 0, 0) * _trans(0, 0, joint.d_m) * _rot_z(joint.theta_offset)
            )
            jmodel: pin.JointModel = pin.JointModelRZ()
        else:
            placement = (
                _rot_x(joint.alpha) * _trans(joint.a_m, 0, 0) * _rot_z(joint.theta_offset) * _trans(0, 0, joint.d_m)
            )
            jmodel = pin.JointModelPZ()
        parent = model.addJoint(parent, jmodel, placement, joint.name)
        model.appendBodyToJoint(parent, pin.Inertia.Zero(), pin.SE3.Identity())
        model.addFrame(pin.Frame(f"{joint.name}_frame", parent, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    tool = pin.SE3(np.array(desc.tool_tip.rotation, dtype=float), np.array(desc.tool_tip.translation_m, dtype=float))
    model.addFrame(pin.Frame(TOOL_TIP_FRAME, parent, tool, pin.FrameType.OP_FRAME))
    return model


def build_mtm_model(desc: MtmDescription, *, inertia_scale: float = 1.0) -> pin.Model:
    """Standard DH: frame_i = frame_{i-1} RotZ(theta) TransZ(d) TransX(a) RotX(alpha).

    Joint i turns about z_{i-1}, so Pinocchio's joint frame i is DH frame i-1 turned by the offset;
    DH frame i sits on that body at TransZ(d) TransX(a) RotX(alpha). ``inertia_scale`` multiplies
    every mass and inertia (a "true" plant that differs from the controller's model).
    """
    model = pin.Model()
    model.name = desc.name
    model.gravity = pin.Motion(np.array([0.0, 0.0, -9.81]), np.zeros(3))
    parent = 0
    previous_link = pin.SE3.Identity()
    for joint in desc.joints:
        placement = previous_link * _rot_z(joint.theta_offset)
        parent = model.addJoint(
            parent,
            pin.JointModelRZ(),
            placement,
            joint.name,
            max_effort=np.array([1e3]),
            max_velocity=np.array([1e3]),
            min_config=np.array([np.radians(joint.lower_deg)]),
            max_config=np.array([np.radians(joint.upper_deg)]),
        )
        link = _trans(0, 0, joint.d_m) * _trans(joint.a_m, 0, 0) * _rot_x(joint.alpha)
        inertia = joint.inertia
        body = pin.Inertia(
            inertia_scale * inertia.mass_kg,
            np.array(inertia.com_m, dtype=float),
            inertia_scale * np.diag(np.array(inertia.diag_kgm2, dtype=float)),
        )
        model.appendBodyToJoint(parent, link.act(body), pin.SE3.Identity())
        model.addFrame(pin.Frame(f"dh{len(model.frames)}_{joint.name}", parent, link, pin.FrameType.OP_FRAME))
        previous_link = link
    model.addFrame(pin.Frame(TIP_FRAME, parent, previous_link, pin.FrameType.OP_FRAME))
    model.damping = np.array(desc.friction_viscous, dtype=float)
    return model
