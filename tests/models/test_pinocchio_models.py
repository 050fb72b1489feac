"""The Pinocchio models built from the descriptions."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from app.models import TIP_FRAME, build_mtm_model, load_mtm


def test_psm_model_has_dh_joints_and_tool_frame(psm_model) -> None:
    assert psm_model.nq == 6
    assert [psm_model.names[i] for i in range(1, 7)][2] == "outer_insertion"
    assert psm_model.existFrame("tool_tip")


def test_mtm_model_carries_inertias_limits_and_friction() -> None:
    desc = load_mtm()
    model = build_mtm_model(desc)
    assert model.nq == 7
    assert model.existFrame(TIP_FRAME)
    masses = [model.inertias[i].mass for i in range(1, 8)]
    np.testing.assert_allclose(masses, [j.inertia.mass_kg for j in desc.joints])
    np.testing.assert_allclose(model.upperPositionLimit, np.radians([j.upper_deg for j in desc.joints]))
    np.testing.assert_allclose(model.damping, desc.friction_viscous)
    data = model.createData()
    M = pin.crba(model, data, np.zeros(7))
    assert np.all(np.linalg.eigvalsh((M + M.T) / 2) > 0)


def test_mtm_inertia_scale_changes_the_plant() -> None:
    desc = load_mtm()
    q = np.full(7, 0.1)
    nominal, heavier = build_mtm_model(desc), build_mtm_model(desc, inertia_scale=1.2)
    g0 = pin.computeGeneralizedGravity(nominal, nominal.createData(), q)
    g1 = pin.computeGeneralizedGravity(heavier, heavier.createData(), q)
    np.testing.assert_allclose(g1, 1.2 * g0, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(g1 - g0)) > 0.1  # the shoulder carries newton-metres of gravity
