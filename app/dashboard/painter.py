"""The shared viser scene: one node per concept, updated in place from the tick thread.

Node names (server-scoped, every client sees the same scene):

    /site/pad, /site/insertion, /site/exit       tissue pad, insertion and exit points
    /stitch/tip_path                             planned path of the needle tip
    /needle                                      needle frame (pose = needle/measured_cp)
    /needle/tube                                 the needle, a curved tube
    /needle/costband/feasible, .../infeasible    cost map on the needle
    /needle/ghost/optimum, /needle/ghost/alt_<k> z* and the ranked alternatives as ghost grippers
    /psm/rcm, /psm/rcm_label                     the remote centre of motion, marked
    /psm/shaft, /psm/wrist, /psm/jaws            the instrument at the measured joints and jaw angle
    /psm/tool_frame                              the measured tool-tip frame
    /guidance/force, /guidance/force_label       the guidance force at the tool and its value

Geometry under /needle is built in the needle frame (identity pose passed to the pure functions), so
a needle move is one pose update.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from app.bus.schemas import Costmap, Optimum
from app.dashboard.costband import cost_band
from app.dashboard.force import ForceArrow
from app.dashboard.heatmap import OUT_OF_RANGE_RGB
from app.dashboard.instrument import InstrumentGeometry, gripper_geometry
from app.dashboard.needle import needle_arc_world, stitch_tip_path_world, tube_mesh
from app.dashboard.site import tissue_pad
from app.grasp.problem import GraspProblem
from app.kinematics.se3 import Array, quaternion_xyzw_from_matrix

__all__ = ["MAX_GHOSTS", "NODE_NAMES", "ScenePainter", "wxyz_of"]

MAX_GHOSTS = 5  # alternatives drawn as ghosts (the optimiser ranks up to 64)
_OPTIMUM_RGB = (80, 255, 140)
_ALT_RGB = (170, 200, 185)
_INSTRUMENT_RGB = (190, 195, 205)
_JAW_RGB = (230, 230, 240)
_NEEDLE_RGB = (200, 200, 215)
NODE_NAMES = (
    "/site/pad",
    "/site/insertion",
    "/site/exit",
    "/stitch/tip_path",
    "/needle",
    "/needle/tube",
    "/needle/costband/feasible",
    "/needle/costband/infeasible",
    "/needle/ghost/optimum",
    "/psm/rcm",
    "/psm/rcm_label",
    "/psm/shaft",
    "/psm/wrist",
    "/psm/jaws",
    "/psm/tool_frame",
    "/guidance/force",
    "/guidance/force_label",
)


def wxyz_of(T: ArrayLike) -> Array:
    """viser's quaternion order [w, x, y, z] of a 4x4 transform (the bus uses [x, y, z, w])."""
    xyzw = quaternion_xyzw_from_matrix(np.asarray(T, dtype=float)[:3, :3])
    return np.array([xyzw[3], xyzw[0], xyzw[1], xyzw[2]])


def _segments(points: Array) -> Array:
    """Consecutive polyline points (K, 3) as K-1 segments (K-1, 2, 3)."""
    return np.stack((points[:-1], points[1:]), axis=1)


class ScenePainter:
    """Owns the scene nodes of one viser server; call from one thread (the tick thread)."""

    def __init__(self, scene: Any) -> None:
        self.scene = scene
        self.handles: dict[str, Any] = {}
        self._ghosts = 0

    def _put(self, name: str, handle: Any) -> Any:
        self.handles[name] = handle
        return handle

    # ------------------------------------------------------------------ static per scenario
    def draw_scenario(self, problem: GraspProblem) -> None:
        pad = tissue_pad(problem.scenario.stitch)
        self._put(
            "/site/pad",
            self.scene.add_box(
                "/site/pad",
                color=(225, 160, 150),
                dimensions=pad.size_m,
                position=pad.T_world_pad[:3, 3] - pad.T_world_pad[:3, 2] * pad.size_m[2] / 2,
                wxyz=wxyz_of(pad.T_world_pad),
                opacity=0.85,
            ),
        )
        for name, point, rgb in (
            ("insertion", pad.insertion_world, (40, 90, 255)),
            ("exit", pad.exit_world, (255, 140, 0)),
        ):
            if point is not None:
                self._put(
                    f"/site/{name}", self.scene.add_icosphere(f"/site/{name}", radius=0.0008, color=rgb, position=point)
                )
        path = stitch_tip_path_world(problem.manifold, problem.stitch)
        self._put(
            "/stitch/tip_path",
            self.scene.add_line_segments("/stitch/tip_path", _segments(path), (255, 220, 0), thickness=0.0003),
        )
        self._put("/needle", self.scene.add_frame("/needle", show_axes=False))
        arc = needle_arc_world(problem.manifold, np.eye(4))
        tube = tube_mesh(arc)
        self._put(
            "/needle/tube",
            self.scene.add_mesh_simple("/needle/tube", tube.vertices, tube.faces, color=_NEEDLE_RGB, side="double"),
        )
        rcm = problem.stitch.T_world_base[:3, 3]
        self._put("/psm/rcm", self.scene.add_icosphere("/psm/rcm", radius=0.002, color=(255, 60, 200), position=rcm))
        self._put("/psm/rcm_label", self.scene.add_label("/psm/rcm_label", "RCM", position=rcm))
        self._put(
            "/psm/tool_frame",
            self.scene.add_frame("/psm/tool_frame", axes_length=0.008, axes_radius=0.0004),
        )

    # ------------------------------------------------------------------ live
    def update_needle(self, T_world_needle: Array) -> None:
        handle = self.handles["/needle"]
        handle.position = T_world_needle[:3, 3]
        handle.wxyz = wxyz_of(T_world_needle)

    def update_instrument(self, geom: InstrumentGeometry) -> None:
        self._put(
            "/psm/shaft",
            self.scene.add_line_segments("/psm/shaft", geom.shaft_world[None], _INSTRUMENT_RGB, thickness=0.0042),
        )
        self._put(
            "/psm/wrist",
            self.scene.add_line_segments("/psm/wrist", geom.wrist_world[None], _INSTRUMENT_RGB, thickness=0.002),
        )
        self._put(
            "/psm/jaws", self.scene.add_line_segments("/psm/jaws", geom.gripper.jaws_world, _JAW_RGB, thickness=0.0012)
        )
        frame = self.handles["/psm/tool_frame"]
        frame.position = geom.T_world_tip[:3, 3]
        frame.wxyz = wxyz_of(geom.T_world_tip)

    def update_optimum(self, optimum: Optimum, problem: GraspProblem) -> None:
        zs: list[tuple[str, Sequence[float], tuple[int, int, int], float]] = []
        if optimum.feasible and optimum.z_star is not None:
            zs.append(("/needle/ghost/optimum", optimum.z_star, _OPTIMUM_RGB, 0.0009))
        for k, alt in enumerate(optimum.alternatives[:MAX_GHOSTS]):
            zs.append((f"/needle/ghost/alt_{k}", alt.z, _ALT_RGB, 0.0004))
        for name in [n for n in self.handles if n.startswith("/needle/ghost/")]:
            if name not in {z[0] for z in zs}:
                self.handles.pop(name).remove()
        for name, z, rgb, thickness in zs:
            z_arr = problem.manifold.clip(np.asarray(z, dtype=float))
            T_tip = problem.manifold.T_needle_tip(z_arr)  # the hinge, d behind the point held
            ghost = gripper_geometry(T_tip, jaw_rad=0.0, jaw_length_m=problem.psm.grasp.jaw_length_m)
            self._put(name, self.scene.add_line_segments(name, ghost.segments(), rgb, thickness=thickness))

    def update_costmap(self, costmap: Costmap, problem: GraspProblem) -> None:
        band = cost_band(problem.manifold, costmap.n, costmap.alpha, costmap.H, T_world_needle=np.eye(4))
        ok, inside = band.feasible.reshape(-1), band.in_range.reshape(-1)
        points, colors = band.points_world.reshape(-1, 3), band.colors.reshape(-1, 3).copy()
        colors[~inside] = OUT_OF_RANGE_RGB
        cells = (
            ("/needle/costband/feasible", ok, "circle"),
            ("/needle/costband/infeasible", ~ok & inside, "diamond"),
            ("/needle/costband/out_of_range", ~inside, "square"),
        )
        for name, mask, shape in cells:
            if np.any(mask):
                cloud = self.scene.add_point_cloud(
                    name, points[mask], colors[mask], point_size=0.0006, point_shape=shape
                )
                self._put(name, cloud)
            elif name in self.handles:
                self.handles.pop(name).remove()

    def update_force(self, arrow: ForceArrow | None) -> None:
        if arrow is None:
            for name in ("/guidance/force", "/guidance/force_label"):
                if name in self.handles:
                    self.handles[name].visible = False
            return
        points = np.stack((arrow.start_world, arrow.end_world))[None]
        self._put(
            "/guidance/force",
            self.scene.add_arrows(
                "/guidance/force", points, arrow.color, shaft_radius=0.0005, head_radius=0.0012, head_length=0.002
            ),
        )
        label = self.handles.get("/guidance/force_label")
        if label is None:
            label = self._put("/guidance/force_label", self.scene.add_label("/guidance/force_label", arrow.label))
        label.text = arrow.label
        label.position = arrow.end_world
        label.visible = True
