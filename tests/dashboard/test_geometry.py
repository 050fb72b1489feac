"""The dashboard's pure geometry: needle tube, ghost grippers, instrument, cost colours, heat map, force arrow."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.dashboard.colors import INFEASIBLE_RGB, CostScale, relative_luminance
from app.dashboard.costband import cost_band
from app.dashboard.force import ARROW_M_PER_N, force_arrow
from app.dashboard.heatmap import OPTIMUM_RGB, OUT_OF_RANGE_RGB, PATH_RGB, heat_map
from app.dashboard.instrument import JAW_LENGTH_M, gripper_geometry, instrument_geometry
from app.dashboard.needle import needle_arc_world, stitch_tip_path_world, tube_mesh
from app.dashboard.site import tissue_pad
from app.grasp import GraspProblem
from app.kinematics.se3 import make_transform, matrix_from_rpy
from tests.conftest import random_q


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    return make_transform(matrix_from_rpy(*rng.uniform(-np.pi, np.pi, 3)), rng.uniform(-0.1, 0.1, 3))


def test_needle_tube_centreline_lies_on_the_arc(port: GraspProblem, rng: np.random.Generator) -> None:
    m = port.manifold
    for _ in range(20):
        T = _random_pose(rng)
        points = needle_arc_world(m, T, count=33)
        rel = points - T[:3, 3]
        np.testing.assert_allclose(np.linalg.norm(rel, axis=1), m.radius_m, atol=1e-9)  # on the circle
        np.testing.assert_allclose(rel @ T[:3, 0], 0.0, atol=1e-9)  # in the needle plane (x_n normal)
        angles = np.unwrap(np.arctan2(rel @ T[:3, 2], rel @ T[:3, 1]))
        np.testing.assert_allclose(abs(angles[-1] - angles[0]), m.arc_rad, atol=1e-9)  # the whole arc, no more
        tube = tube_mesh(points, radius_m=4e-4, sides=8)
        ring_offsets = tube.vertices.reshape(33, 8, 3) - points[:, None, :]
        np.testing.assert_allclose(np.linalg.norm(ring_offsets, axis=2), 4e-4, atol=1e-12)
        assert tube.faces.max() < len(tube.vertices)


def test_ghost_gripper_jaw_axis_is_the_needle_tangent(port: GraspProblem, rng: np.random.Generator) -> None:
    m = port.manifold
    for z in rng.uniform(m.lower, m.upper, size=(50, 2)):
        ghost = gripper_geometry(m.T_needle_tip(z))
        h = 1e-6
        p_plus = m.T_needle_grasp([z[0] + h, z[1]])[:3, 3]
        p_minus = m.T_needle_grasp([z[0] - h, z[1]])[:3, 3]
        tangent = (p_plus - p_minus) / np.linalg.norm(p_plus - p_minus)
        assert abs(abs(float(ghost.hinge_axis_world @ tangent)) - 1.0) < 1e-8
        approach = m.T_needle_tip(z)[:3, 2]
        assert m.grasp_distance_m == 0.005  # the hinge sits mid-jaw behind the needle: it is held between the jaws
        np.testing.assert_allclose(ghost.hinge_world + 0.005 * approach, m.T_needle_grasp(z)[:3, 3], atol=1e-12)
        for jaw in ghost.jaws_world:  # closed jaws run along the approach, perpendicular to the needle
            assert np.linalg.norm(jaw[1] - jaw[0]) == pytest.approx(JAW_LENGTH_M)
            assert abs(float((jaw[1] - jaw[0]) @ tangent)) < 1e-9


def test_jaws_open_by_the_jaw_angle(port: GraspProblem) -> None:
    ghost = gripper_geometry(np.eye(4), jaw_rad=0.8)
    a, b = (jaw[1] - jaw[0] for jaw in ghost.jaws_world)
    assert np.degrees(np.arccos(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))) == pytest.approx(np.degrees(0.8))
    assert abs(a @ ghost.hinge_axis_world) < 1e-12 and abs(b @ ghost.hinge_axis_world) < 1e-12


def test_psm_shaft_passes_through_the_rcm(port: GraspProblem, rng: np.random.Generator) -> None:
    for q in random_q(rng, 50):
        geom = instrument_geometry(port.kin, q, jaw_rad=0.3, T_world_base=port.stitch.T_world_base)
        a, b = geom.shaft_world
        d = (b - a) / np.linalg.norm(b - a)
        off = geom.rcm_world - a
        assert np.linalg.norm(off - (off @ d) * d) < 1e-9  # RCM on the shaft line
        assert 0.0 < off @ d < np.linalg.norm(b - a)  # and between its ends
        np.testing.assert_allclose(geom.wrist_world[0], b, atol=1e-12)  # wrist starts where the shaft ends
        np.testing.assert_allclose(geom.gripper.hinge_world, geom.T_world_tip[:3, 3], atol=1e-12)
        np.testing.assert_allclose(geom.T_world_tip, port.stitch.T_world_base @ port.kin.fk(q), atol=1e-12)


def test_cost_colours_map_H_monotonically(rng: np.random.Generator) -> None:
    H = np.sort(rng.lognormal(0.0, 2.0, 400))
    scale = CostScale.fit(H)
    t = scale.position(H)
    assert np.all(np.diff(t) >= 0.0) and t[0] == 0.0 and t[-1] == pytest.approx(1.0)
    rgb, feasible = scale.colors(H)
    assert feasible.all()
    assert np.all(np.diff(relative_luminance(rgb)) >= -1.0)  # lightness never falls (1 unit: uint8 rounding)
    assert relative_luminance(rgb[-1]) - relative_luminance(rgb[0]) > 150


def test_infeasible_cells_are_flagged_on_the_band_and_the_map(port: GraspProblem) -> None:
    n, alpha = np.linspace(0, 1, 5), np.linspace(-1, 1, 4)
    H: list[list[float | None]] = [[float(i + j) for j in range(4)] for i in range(5)]
    H[1][2], H[3][0] = None, float("nan")
    whole_needle = dataclasses.replace(port.manifold, n_min=0.0, n_max=1.0)
    band = cost_band(whole_needle, n, alpha, H, T_world_needle=np.eye(4))
    assert (~band.feasible).sum() == 2 and not band.feasible[1, 2] and not band.feasible[3, 0]
    assert tuple(band.colors[1, 2]) == INFEASIBLE_RGB
    assert all(tuple(band.colors[i, j]) != INFEASIBLE_RGB for i in range(5) for j in range(4) if band.feasible[i, j])
    hm = heat_map(n, alpha, H, z_star=(0.0, -1.0), cell_px=8)
    row, col = hm.pixel_of((n[1], alpha[2]))  # the infeasible cell: red and hatched
    cell = hm.image[row - 4 : row + 4, col - 4 : col + 4].reshape(-1, 3)
    assert (cell == INFEASIBLE_RGB).all(axis=1).sum() > 32 and not (cell == INFEASIBLE_RGB).all(axis=1).all()
    r0, c0 = hm.pixel_of((0.0, -1.0))  # z* bottom-left (alpha up), ringed
    assert r0 > hm.image.shape[0] // 2 and c0 < hm.image.shape[1] // 2
    ring = hm.image[max(r0 - 6, 0) : r0 + 7, max(c0 - 6, 0) : c0 + 7].reshape(-1, 3)
    assert (ring == OPTIMUM_RGB).all(axis=1).sum() >= 8


def test_the_optimisation_path_is_drawn_at_its_exact_grasps() -> None:
    n, alpha = np.linspace(0, 1, 11), np.linspace(-1, 1, 11)
    H = [[1.0 + i + j for j in range(11)] for i in range(11)]
    path = [(0.12, -0.83), (0.5, 0.0), (0.88, 0.77)]
    hm = heat_map(n, alpha, H, path=path, cell_px=6)
    painted = (hm.image == PATH_RGB).all(axis=-1)
    for z in path:
        assert painted[hm.exact_pixel_of(z)]
    assert hm.exact_pixel_of((0.5, 0.0)) == hm.pixel_of((0.5, 0.0))  # on a cell centre both agree
    r0, c0 = hm.exact_pixel_of(path[0])
    r1, c1 = hm.exact_pixel_of(path[1])
    rm, cm = (r0 + r1) // 2, (c0 + c1) // 2
    assert painted[rm - 1 : rm + 2, cm - 1 : cm + 2].any()  # the segment between two iterates
    assert not (heat_map(n, alpha, H, cell_px=6).image == PATH_RGB).all(axis=-1).any()


def test_the_first_camera_frames_the_needle_from_above_beside_the_shaft(port: GraspProblem) -> None:
    from app.dashboard.site import initial_camera

    T_wn, rcm = port.stitch.T_world_needle(0.0), port.stitch.T_world_base[:3, 3]
    pose = initial_camera(T_wn, rcm, [0.0, 0.0, 1.0], port.manifold.radius_m)
    view = pose.position - pose.look_at
    np.testing.assert_allclose(pose.look_at, T_wn[:3, 3])
    assert np.linalg.norm(view) == pytest.approx(0.08 + 3.0 * port.manifold.radius_m)
    assert np.degrees(np.arcsin(view[2] / np.linalg.norm(view))) == pytest.approx(45.0)  # above the tissue
    to_rcm = rcm - T_wn[:3, 3]
    assert abs(np.dot(view[:2], to_rcm[:2])) < 1e-12  # beside the shaft, not along it
    straight_up = initial_camera(np.eye(4), [0.0, 0.0, 0.1], [0.0, 0.0, 1.0], 0.01)  # RCM above the needle
    assert np.all(np.isfinite(straight_up.position)) and straight_up.position[2] > 0


def test_band_cells_sit_behind_the_grasp_along_the_approach(port: GraspProblem) -> None:
    n, alpha = np.array([0.3]), np.array([0.4])
    band = cost_band(port.manifold, n, alpha, [[1.0]], T_world_needle=np.eye(4), offset_m=0.002)
    T = port.manifold.T_needle_held([0.3, 0.4])  # the point the jaws hold, not the hinge 5 mm behind it
    np.testing.assert_allclose(band.points_world[0, 0], T[:3, 3] - 0.002 * T[:3, 2], atol=1e-12)


def test_cells_outside_the_usable_range_are_drawn_out_of_range_with_the_reason(port: GraspProblem) -> None:
    n, alpha = np.linspace(0, 1, 5), np.linspace(-1, 1, 4)  # n = 0 and 0.75, 1 lie outside [0.15, 0.7]
    H = [[1.0 + i + j for j in range(4)] for i in range(5)]
    band = cost_band(port.manifold, n, alpha, H, T_world_needle=np.eye(4))
    assert band.in_range[:, 0].tolist() == [False, True, True, False, False]
    assert not band.feasible[~band.in_range].any() and band.feasible[band.in_range].all()
    hm = heat_map(n, alpha, H, cell_px=8, usable_n=(port.manifold.n_min, port.manifold.n_max))
    row, col = hm.pixel_of((n[4], alpha[1]))
    cell = hm.image[row - 4 : row + 4, col - 4 : col + 4].reshape(-1, 3)
    assert (cell == OUT_OF_RANGE_RGB).all(axis=1).sum() > 32
    assert hm.reason(4, 1) == "outside the usable grasp range n in [0.15, 0.7] (too close to the point)"
    assert "swage" in str(hm.reason(0, 0)) and hm.reason(2, 3) is None
    assert hm.scale.H_max == pytest.approx(1.0 + 2 + 3)  # the colour scale spans the usable cells only


def test_force_arrow_is_scaled_coloured_and_labelled() -> None:
    R = matrix_from_rpy(0.3, 0.0, 0.0)
    arrow = force_arrow([0.0, 3.0, 4.0, 0, 0, 0.05], tool_world=[0.1, 0, 0], R_world_psmbase=R, force_cap_N=5.0)
    assert arrow.force_N == pytest.approx(5.0)
    np.testing.assert_allclose(arrow.end_world - arrow.start_world, ARROW_M_PER_N * (R @ [0.0, 3.0, 4.0]))
    assert arrow.label.startswith("5.00 N")
    weak = force_arrow([0.1, 0, 0, 0, 0, 0], tool_world=[0, 0, 0], R_world_psmbase=np.eye(3), force_cap_N=5.0)
    assert relative_luminance(np.array(weak.color)) < relative_luminance(np.array(arrow.color))
    with pytest.raises(ValueError, match="finite"):
        force_arrow([np.nan] * 6, tool_world=[0, 0, 0], R_world_psmbase=np.eye(3), force_cap_N=3.0)


def test_tissue_pad_and_tip_path_meet_the_insertion_and_exit_points(port: GraspProblem) -> None:
    pad = tissue_pad(port.scenario.stitch)
    assert pad.insertion_world is not None and pad.exit_world is not None
    path = stitch_tip_path_world(port.manifold, port.stitch, count=65)
    # The tip enters at the insertion point and leaves at the exit (semicircular stitch, eq. 1-2).
    assert np.min(np.linalg.norm(path - pad.insertion_world, axis=1)) < 1e-3
    assert np.min(np.linalg.norm(path - pad.exit_world, axis=1)) < 1e-3
    np.testing.assert_allclose(pad.T_world_pad[:3, 2], [0, 0, 1], atol=1e-12)


def test_guidance_text_says_pulling_off_or_the_fault() -> None:
    from app.bus.schemas import GuidanceState
    from app.dashboard.force import guidance_switched_on, guidance_text

    base = GuidanceState(
        stamp=1.0, seq=1, enabled=True, fault=None, wrench=(3.0, 0.0, 0.0, 0.0, 0.0, 0.0), distance_m=0.05,
        force_cap_N=3.0, torque_cap_Nm=0.1, status="capped",
    )  # fmt: skip
    assert guidance_text(base) == "**Guidance on:** pulling your hand with 3.0 N (capped), 50 mm from the best grasp"
    assert "no target" in guidance_text(base.model_copy(update={"distance_m": None}))
    assert guidance_text(base.model_copy(update={"enabled": False})) == "**Guidance off**"
    faulted = guidance_text(base.model_copy(update={"enabled": False, "fault": "no target: optimum stale 3.0 s"}))
    assert faulted.startswith("**Guidance fault:** no target: optimum stale 3.0 s")
    gap = base.model_copy(
        update={"enabled": False, "fault": "input gap: MTMR/measured_js 3.2 ms", "fault_kind": "dropout"}
    )
    assert guidance_text(gap).startswith("**Guidance: input gap**") and "fault" not in guidance_text(gap)
    waiting = base.model_copy(update={"enabled": False, "fault": "waiting for MTM state", "fault_kind": "waiting"})
    assert guidance_text(waiting) == "**Guidance:** waiting for MTM state"
    assert "no state" in guidance_text(None)
    assert guidance_switched_on(base) and guidance_switched_on(gap) and not guidance_switched_on(waiting)
    assert not guidance_switched_on(base.model_copy(update={"enabled": False, "fault": "x", "fault_kind": "watchdog"}))
