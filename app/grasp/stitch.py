"""The planned stitch zeta(s), s in [0, 1] (eqs. 1-3): sampled needle poses in the PSM base frame.

A semicircular stitch turns the needle about its own centre c and normal x_n, its tip going from
the insertion point p_i down through the tissue to the exit point p_e. With c at the midpoint of
p_i p_e the turn is exactly pi; with the paper's c (1 mm above the midpoint) it is the angle from
(p_i - c) to (p_e - c) passing under the tissue (178.96 degrees for experiment 1).

A stitch may also come from a file of sampled poses (a stitch learned from demonstration); it is
resampled along s by geodesic interpolation and its velocity taken segment by segment.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from app.errors import DescriptionError
from app.kinematics.se3 import (
    Array,
    cross,
    log_so3,
    make_transform,
    matrix_from_quaternion_xyzw,
    transform_inverse,
)
from app.models.descriptions import NeedleDescription, NeedleTrajectory, StitchDescription
from app.models.registry import validate

__all__ = ["Stitch", "axis_angle_matrix", "trapezoid_weights"]

# |p_i - c| and |p_e - c| must match the needle radius to this tolerance [m].
RADIUS_TOLERANCE_M = 5e-4


def trapezoid_weights(n_samples: int) -> Array:
    """Quadrature weights of the trapezoid rule on n evenly spaced samples of [0, 1]."""
    w = np.full(n_samples, 1.0 / (n_samples - 1))
    w[[0, -1]] *= 0.5
    return w


def axis_angle_matrix(axis: Array, angle: ArrayLike) -> Array:
    """Rodrigues' formula for unit ``axis`` (3,) and angles (...,)."""
    angle = np.asarray(angle, dtype=float)
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _exp_so3(w: Array) -> Array:
    angle = np.linalg.norm(w, axis=-1)
    axis = w / np.where(angle < 1e-12, 1.0, angle)[..., None]
    out = np.empty((*w.shape[:-1], 3, 3))
    for idx in np.ndindex(w.shape[:-1]):
        out[idx] = axis_angle_matrix(axis[idx], angle[idx]) if angle[idx] > 1e-12 else np.eye(3)
    return out


@dataclass(frozen=True)
class Stitch:
    """N samples of the needle trajectory, all in the PSM base frame.

    ``v_base`` and ``w_base`` are the velocity of the needle frame's origin and its angular
    velocity per unit s: multiply by ds/dt for a timed trajectory.
    """

    s: Array  # (N,)
    weights: Array  # (N,) quadrature weights of eq. (11)
    T_base_needle: Array  # (N, 4, 4)
    v_base: Array  # (N, 3) [m per unit s]
    w_base: Array  # (N, 3) [rad per unit s]
    T_world_base: Array  # (4, 4) the PSM base (RCM) pose in the world
    duration_s: float
    # Semicircle parameters in the world (None for a sampled stitch): centre, axis, start rotation, sweep.
    centre_world: Array | None = None
    axis_world: Array | None = None
    R_world_needle0: Array | None = None
    sweep_rad: float = 0.0
    samples_world: Array | None = None  # (M, 4, 4) source samples of a sampled stitch

    @property
    def n_samples(self) -> int:
        return len(self.s)

    # -------------------------------------------------------------- construction
    @classmethod
    def semicircular(
        cls,
        *,
        insertion_point: ArrayLike,
        exit_point: ArrayLike,
        tissue_normal: ArrayLike,
        needle: NeedleDescription,
        T_world_base: Array,
        n_samples: int,
        centre: ArrayLike | None = None,
        duration_s: float = 1.0,
        source: str = "stitch",
    ) -> Stitch:
        p_i = np.asarray(insertion_point, dtype=float)
        p_e = np.asarray(exit_point, dtype=float)
        up = np.asarray(tissue_normal, dtype=float)
        up = up / np.linalg.norm(up)
        c = (p_i + p_e) / 2.0 if centre is None else np.asarray(centre, dtype=float)
        r = needle.radius
        for label, point in (("insertion_point_m", p_i), ("exit_point_m", p_e)):
            dist = float(np.linalg.norm(point - c))
            if abs(dist - r) > RADIUS_TOLERANCE_M:
                raise DescriptionError(
                    source,
                    label,
                    f"lies {dist * 1e3:.2f} mm from the needle centre but needle '{needle.name}' has radius "
                    f"{r * 1e3:.2f} mm (tolerance {RADIUS_TOLERANCE_M * 1e3:.1f} mm)",
                )
        bite = p_e - p_i
        x_n = cross(bite, up)
        if np.linalg.norm(x_n) < 1e-9:
            raise DescriptionError(source, "tissue_normal", "must not be parallel to the insertion-exit line")
        e1 = (p_i - c) / np.linalg.norm(p_i - c)
        x_n = x_n - np.dot(x_n, e1) * e1
        x_n /= np.linalg.norm(x_n)
        e2 = cross(x_n, e1)
        # Needle-frame direction of the tip (n = 1), at angle beta_t from y_n in the y-z plane.
        beta_t = np.arctan2(-np.sin(needle.arc), -np.cos(needle.arc))
        y_n = np.cos(beta_t) * e1 - np.sin(beta_t) * e2
        z_n = cross(x_n, y_n)
        R0 = np.stack((x_n, y_n, z_n), axis=-1)
        e_end = (p_e - c) / np.linalg.norm(p_e - c)
        sweep = float(np.arctan2(np.dot(x_n, cross(e1, e_end)), np.dot(e1, e_end)) % (2 * np.pi))
        s = np.linspace(0.0, 1.0, n_samples)
        R = axis_angle_matrix(x_n, sweep * s) @ R0
        T_world_needle = make_transform(R, np.broadcast_to(c, (n_samples, 3)))
        w_world = np.broadcast_to(sweep * x_n, (n_samples, 3))
        return cls._in_base(
            s,
            T_world_needle,
            np.zeros((n_samples, 3)),
            w_world,
            T_world_base,
            duration_s,
            centre_world=c,
            axis_world=x_n,
            R_world_needle0=R0,
            sweep_rad=sweep,
        )

    @classmethod
    def from_poses(
        cls, T_world_needle: Array, *, T_world_base: Array, n_samples: int, duration_s: float = 1.0
    ) -> Stitch:
        """Resample M >= 3 poses evenly spaced over s in [0, 1] to n_samples."""
        samples = np.asarray(T_world_needle, dtype=float)
        s = np.linspace(0.0, 1.0, n_samples)
        T, v, w = _interpolate(samples, s)
        return cls._in_base(s, T, v, w, T_world_base, duration_s, samples_world=samples)

    @classmethod
    def from_description(
        cls,
        desc: StitchDescription,
        *,
        needle: NeedleDescription,
        T_world_base: Array,
        n_samples: int,
        base_dir: Path,
        source: str,
    ) -> Stitch:
        if desc.trajectory_file is not None:
            path = Path(desc.trajectory_file)
            path = path if path.is_absolute() else base_dir / path
            return cls.from_poses(
                load_trajectory_file(path), T_world_base=T_world_base, n_samples=n_samples, duration_s=desc.duration_s
            )
        assert desc.insertion_point_m is not None and desc.exit_point_m is not None  # schema guarantees it
        return cls.semicircular(
            insertion_point=desc.insertion_point_m,
            exit_point=desc.exit_point_m,
            tissue_normal=desc.tissue_normal,
            needle=needle,
            T_world_base=T_world_base,
            n_samples=n_samples,
            centre=desc.centre_m,
            duration_s=desc.duration_s,
            source=source,
        )

    @classmethod
    def _in_base(
        cls,
        s: Array,
        T_world_needle: Array,
        v_world: Array,
        w_world: Array,
        T_world_base: Array,
        duration_s: float,
        **extra: object,
    ) -> Stitch:
        T_base_world = transform_inverse(T_world_base)
        R_bw = T_base_world[:3, :3]
        return cls(
            s=s,
            weights=trapezoid_weights(len(s)),
            T_base_needle=T_base_world @ T_world_needle,
            v_base=v_world @ R_bw.T,
            w_base=w_world @ R_bw.T,
            T_world_base=np.asarray(T_world_base, dtype=float),
            duration_s=duration_s,
            **extra,  # type: ignore[arg-type]
        )

    # -------------------------------------------------------------- queries
    def T_world_needle(self, s: ArrayLike) -> Array:
        """Needle pose at any s in [0, 1] (exact for a semicircle, geodesic interpolation otherwise)."""
        s_arr = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
        if self.centre_world is not None:
            assert self.axis_world is not None and self.R_world_needle0 is not None
            R = axis_angle_matrix(self.axis_world, self.sweep_rad * s_arr) @ self.R_world_needle0
            return make_transform(R, np.broadcast_to(self.centre_world, (*s_arr.shape, 3)))
        assert self.samples_world is not None
        T, _, _ = _interpolate(self.samples_world, np.atleast_1d(s_arr))
        return T.reshape(*s_arr.shape, 4, 4)

    def T_base_needle_at(self, s: ArrayLike) -> Array:
        return transform_inverse(self.T_world_base) @ self.T_world_needle(s)

    def twist_base_at(self, s: ArrayLike) -> tuple[Array, Array]:
        """(v of the needle origin, angular velocity), per unit s, base frame, at any s."""
        s_arr = np.atleast_1d(np.clip(np.asarray(s, dtype=float), 0.0, 1.0))
        R_bw = transform_inverse(self.T_world_base)[:3, :3]
        if self.centre_world is not None:
            assert self.axis_world is not None
            w = np.broadcast_to(R_bw @ (self.sweep_rad * self.axis_world), (len(s_arr), 3))
            return np.zeros((len(s_arr), 3)), np.array(w)
        assert self.samples_world is not None
        _, v, w = _interpolate(self.samples_world, s_arr)
        return v @ R_bw.T, w @ R_bw.T

    def moved(self, T_delta_world: Array, n_samples: int | None = None) -> Stitch:
        """The same stitch after a rigid world-frame move T_delta (tissue or needle displaced)."""
        n = self.n_samples if n_samples is None else n_samples
        if self.centre_world is not None:
            assert self.axis_world is not None and self.R_world_needle0 is not None
            R_d, p_d = T_delta_world[:3, :3], T_delta_world[:3, 3]
            s = np.linspace(0.0, 1.0, n)
            c = R_d @ self.centre_world + p_d
            axis = R_d @ self.axis_world
            R0 = R_d @ self.R_world_needle0
            T = make_transform(axis_angle_matrix(axis, self.sweep_rad * s) @ R0, np.broadcast_to(c, (n, 3)))
            w = np.broadcast_to(self.sweep_rad * axis, (n, 3))
            return Stitch._in_base(
                s, T, np.zeros((n, 3)), w, self.T_world_base, self.duration_s,
                centre_world=c, axis_world=axis, R_world_needle0=R0, sweep_rad=self.sweep_rad,
            )  # fmt: skip
        assert self.samples_world is not None
        return Stitch.from_poses(
            T_delta_world @ self.samples_world, T_world_base=self.T_world_base, n_samples=n, duration_s=self.duration_s
        )

    def resampled(self, n_samples: int) -> Stitch:
        return self.moved(np.eye(4), n_samples)


def _interpolate(samples: Array, s: Array) -> tuple[Array, Array, Array]:
    """Geodesic interpolation of M poses (evenly spaced in [0, 1]) at s; velocities per unit s."""
    m = len(samples)
    ds = 1.0 / (m - 1)
    seg = np.clip((s / ds).astype(int), 0, m - 2)
    frac = (s - seg * ds) / ds
    R0, R1 = samples[seg, :3, :3], samples[seg + 1, :3, :3]
    p0, p1 = samples[seg, :3, 3], samples[seg + 1, :3, 3]
    w_local = log_so3(np.swapaxes(R0, -1, -2) @ R1)  # body-frame rotation over the segment
    R = R0 @ _exp_so3(w_local * frac[:, None])
    p = p0 + (p1 - p0) * frac[:, None]
    v = (p1 - p0) / ds
    w = np.einsum("nij,nj->ni", R0, w_local) / ds
    return make_transform(R, p), v, w


def load_trajectory_file(path: Path) -> Array:
    """Read a JSON needle trajectory (:class:`NeedleTrajectory`) as (M, 4, 4) world poses."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DescriptionError(str(path), "<file>", f"cannot be read: {exc.strerror or exc}") from exc
    except json.JSONDecodeError as exc:
        raise DescriptionError(str(path), "<file>", f"is not valid JSON: {exc}") from exc
    traj = validate(NeedleTrajectory, data, str(path))
    pos = np.array([p.position_m for p in traj.poses])
    rot = matrix_from_quaternion_xyzw(np.array([p.quaternion_xyzw for p in traj.poses]))
    return make_transform(rot, pos)
