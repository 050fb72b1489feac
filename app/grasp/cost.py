"""The grasp cost H(z) of eq. (11) and its exact gradient, batched over grasps.

For a grasp z the tool must follow T_base_tip(s) = T_base_needle(s) T_needle_tip(z) (eq. 3), and
q(s) = IK(T_base_tip(s)) (eq. 4) on one IK branch, followed continuously along the stitch. Per
sample, eq. (10): h = h_j + w_s h_s with

    h_j(q) = (1/lambda) sum_i (q_i+ - q_i-)^2 / ((q_i+ - q_i)(q_i - q_i-))          (eq. 8)
    h_s(q) = x_hat^T (J J^T)^-1 x_hat = || J^-1 x_hat ||^2                          (eq. 9)

(J is the square 6x6 PSM Jacobian, so the pseudo-inverse of eq. 16 is its inverse), x_hat the unit
twist of the grasp point along the stitch. H is the trapezoid rule on the N samples.

Grasp point. The kinematics here (IK, J, x_hat) are those of the grasp point, the tool tip moved d
along the jaws (:attr:`GraspManifold.T_tip_grasp`): the kernel's tool is T_6_tip T_tip_grasp.

Task length. x_hat = x_dot / |x_dot|_L with |x_dot|_L = sqrt(|v|^2 / L^2 + |w|^2). The paper's plain
vector (``task_length_m=None``) mixes metres and radians as if L = 1 m. On a stitch turning about
the needle centre |v| = r |w|, so its linear part is r / sqrt(1 + r^2): 0.109 for the paper's
0.11 m needle, 0.008 for a 26 mm half circle, and h_s is then almost pure rotational
manipulability. L only rescales x_hat (its direction is that of x_dot): L = r weighs the two
halves equally and halves h_s on such a stitch; on a stitch with a translation it changes h_s
sample by sample.

Branches. The jaws are symmetric, so a grasp can be held with the tool turned by pi about its
approach axis (the "wrist-flipped" solution, q4 + pi and -q5), and the roll q4 may start on any
2 pi turn inside its limits. Every branch that starts inside the limits is followed along the
whole stitch; the grasp's cost is that of its cheapest feasible branch, and the result says which.
A branch is infeasible (+inf) if any sample leaves the joint limits, is unreachable, or the joint
path jumps (a singular crossing, where the continuous branch is lost).

Gradient. dH/dz = sum_k w_k dh(q_k, x_hat_k)/dz with dq_k/dz = J^-1 R_n J_g(z) (eqs. 15-16). The
paper's eq. (17) stops at dh/dq dq/dz; but x_hat depends on z too: the grasp point p_g(z) moves, and
the tool's linear velocity is v_c + w x (p_g - c). The exact derivative adds, for h_s = ||y||^2
with y = J^-1 x_hat,

    dh_s/dz = 2 (J^-T y)^T (d x_hat/dz - (dJ/dq . dq/dz) y),
    d x_hat/dz = (I - x_hat x_hat^T) [w x dp_g/dz; 0] / ||x_dot||,

where the dJ/dq term is the kinematic Hessian (which eq. 17 includes implicitly through dh/dq).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike

from app.grasp.kernel import evaluate_grasps, trace_branch
from app.grasp.manifold import R_PAPER_TO_TIP, GraspManifold
from app.grasp.stitch import Stitch
from app.kinematics.psm import IkCode, PsmKinematics
from app.kinematics.se3 import Array

__all__ = ["Branch", "CostBatch", "FailKind", "GraspCost", "GraspTrajectory", "JointLimits"]

# A joint step larger than this between consecutive samples means the branch was lost [rad or m].
MAX_JOINT_STEP = 1.0
ROLL_TURNS = (0, -1, 1)  # 2 pi turns of q4 considered for each jaw orientation
_TURNS = np.array(ROLL_TURNS, dtype=np.int64)


class FailKind(IntEnum):
    NONE = 0
    UNREACHABLE = 1
    JUMP = 2
    BELOW_LIMIT = 3
    ABOVE_LIMIT = 4
    SINGULAR = 5


@dataclass(frozen=True)
class JointLimits:
    names: tuple[str, ...]
    lower: Array
    upper: Array
    revolute: Array  # bool (6,)

    def describe_joint(self, i: int) -> str:
        return f"joint {i + 1} ({self.names[i]})"

    def format_value(self, i: int, value: float) -> str:
        return f"{np.degrees(value):.2f} deg" if self.revolute[i] else f"{value * 1e3:.1f} mm"


@dataclass(frozen=True)
class Branch:
    jaw_flipped: bool
    roll_turns: int

    def as_dict(self) -> dict[str, object]:
        return {"jaw_flipped": self.jaw_flipped, "roll_turns": self.roll_turns}


@dataclass(frozen=True)
class CostBatch:
    """Costs of G grasps; arrays indexed by grasp. ``reason(g)`` explains an infeasible one."""

    z: Array  # (G, 2)
    H: Array  # (G,) +inf where infeasible
    grad: Array | None  # (G, 2)
    feasible: Array  # (G,) bool
    flip: Array  # (G,) chosen branch: jaw flipped
    turns: Array  # (G,) chosen branch: roll turns
    fail: Array  # (G, 5) int: kind, joint, sample, starts_inside, code (of the branch explained)
    fail_value: Array  # (G,) joint value at the failure
    limits: JointLimits
    s: Array

    def branch(self, g: int) -> Branch | None:
        if not self.feasible[g]:
            return None
        return Branch(bool(self.flip[g]), int(self.turns[g]))

    def reason(self, g: int) -> str | None:
        if self.feasible[g]:
            return None
        kind, joint, sample, starts_inside, code = (int(v) for v in self.fail[g])
        where = f"at s = {self.s[sample]:.3f} (sample {sample} of {len(self.s)})"
        prefix = "" if starts_inside else "no IK branch starts inside the joint limits: "
        if kind == FailKind.UNREACHABLE:
            return f"{prefix}unreachable {where}: {IkCode(code).describe()}"
        if kind == FailKind.JUMP:
            return f"{prefix}the joint path jumps {where} on {self.limits.describe_joint(joint)} (singular crossing)"
        if kind == FailKind.SINGULAR:
            return f"{prefix}the PSM Jacobian is singular {where}"
        side, bound = (
            ("below its lower", self.limits.lower[joint])
            if kind == FailKind.BELOW_LIMIT
            else ("above its upper", self.limits.upper[joint])
        )
        return (
            f"{prefix}{self.limits.describe_joint(joint)} goes {side} limit "
            f"{self.limits.format_value(joint, float(bound))} {where} "
            f"(value {self.limits.format_value(joint, float(self.fail_value[g]))})"
        )


@dataclass(frozen=True)
class GraspTrajectory:
    """The joint path of one grasp on one branch, with the per-sample cost terms."""

    z: Array
    branch: Branch
    feasible: bool
    reason: str | None
    q: Array  # (N, 6)
    h_joint: Array  # (N,)
    h_manip: Array  # (N,)
    H: float
    fail_sample: int  # first failing sample (N if feasible)
    starts_inside: bool


class GraspCost:
    """H(z) and its gradient for one PSM, limit profile, needle manifold and stitch."""

    def __init__(
        self,
        kin: PsmKinematics,
        limits: JointLimits,
        manifold: GraspManifold,
        stitch: Stitch,
        *,
        joint_limit_lambda: float = 1.0,
        manipulability_weight: float = 1.0,
        task_length_m: float | None = None,
    ) -> None:
        if task_length_m is not None and not (np.isfinite(task_length_m) and task_length_m > 0.0):
            raise ValueError(f"task_length_m must be a positive length [m] or None, got {task_length_m!r}")
        self.kin = kin
        self.limits = limits
        self.manifold = manifold
        self.stitch = stitch
        self.inv_lambda = 1.0 / joint_limit_lambda
        self.w_manip = manipulability_weight
        self.task_length_m = task_length_m
        self.inv_len_sq = 1.0 if task_length_m is None else 1.0 / task_length_m**2
        self._range_sq = (limits.upper - limits.lower) ** 2
        d_grasp = manifold.grasp_distance_m
        self._p_6_grasp = np.ascontiguousarray(kin.p_6_tip + d_grasp * kin.R_6_tip[:, 2])

    def with_stitch(self, stitch: Stitch) -> GraspCost:
        return GraspCost(
            self.kin,
            self.limits,
            self.manifold,
            stitch,
            joint_limit_lambda=1.0 / self.inv_lambda,
            manipulability_weight=self.w_manip,
            task_length_m=self.task_length_m,
        )

    # -------------------------------------------------------------- public API
    def evaluate(self, z: ArrayLike, *, grad: bool = False, whole_needle: bool = False) -> CostBatch:
        """Cost (and gradient) of each grasp in ``z`` (shape (G, 2) or (2,)), within the box of eq. (12);
        with ``whole_needle`` any n in [0, 1] (the cost map's cells outside the usable range)."""
        z = np.atleast_2d(np.asarray(z, dtype=float))
        z = self._check_whole_needle(z) if whole_needle else self.manifold.check(z)
        G = len(z)
        H = np.empty(G)
        gradient = np.zeros((G, 2))
        flip = np.zeros(G, dtype=np.int64)
        turns = np.zeros(G, dtype=np.int64)
        fail = np.zeros((G, 5), dtype=np.int64)
        fail_value = np.zeros(G)
        evaluate_grasps(
            np.ascontiguousarray(z), grad, *self._stitch_args(), *self._kin_args(), *self._limit_args(),
            _TURNS, H, gradient, flip, turns, fail, fail_value,
        )  # fmt: skip
        return CostBatch(
            z=z,
            H=H,
            grad=gradient if grad else None,
            feasible=np.isfinite(H),
            flip=flip.astype(bool),
            turns=turns,
            fail=fail,
            fail_value=fail_value,
            limits=self.limits,
            s=self.stitch.s,
        )

    def value(self, z: ArrayLike) -> float:
        return float(self.evaluate(z).H[0])

    def trajectory(self, z: ArrayLike, branch: Branch | None = None) -> GraspTrajectory:
        """Joint path of a grasp: on ``branch``, else on its best feasible branch, else on the
        branch that starts inside the limits and gets furthest (the one a robot would follow)."""
        z = self.manifold.check(np.asarray(z, dtype=float).reshape(2))
        if branch is None:
            traces = [self._trace(z, Branch(bool(f), t)) for f in (0, 1) for t in ROLL_TURNS]
            feasible = [tr for tr in traces if tr.feasible]
            if feasible:
                return min(feasible, key=lambda tr: tr.H)
            return max(traces, key=lambda tr: tr.fail_sample if tr.starts_inside else -1)
        return self._trace(z, branch)

    # -------------------------------------------------------------- internals
    def _check_whole_needle(self, z: Array) -> Array:
        return self.manifold.whole_needle().check(z)

    def _stitch_args(self) -> tuple[object, ...]:
        st, m = self.stitch, self.manifold
        return (
            st.T_base_needle, st.v_base, st.w_base, self.inv_len_sq, st.weights, m.radius_m, m.arc_rad, R_PAPER_TO_TIP,
        )  # fmt: skip

    def _kin_args(self) -> tuple[object, ...]:
        k = self.kin
        return (
            k.alpha,
            k.a,
            k.theta_offset,
            k.d_offset,
            k.prismatic,
            k.R_6_tip,
            self._p_6_grasp,
            k.rcm_exclusion_m,
            MAX_JOINT_STEP,
        )

    def _limit_args(self) -> tuple[object, ...]:
        return (self.limits.lower, self.limits.upper, self.inv_lambda, self.w_manip)

    def _trace(self, z: Array, branch: Branch) -> GraspTrajectory:
        N = self.stitch.n_samples
        q = np.empty((N, 6))
        h_j = np.empty(N)
        h_s = np.empty(N)
        H, kind, joint, sample, starts, value, code = trace_branch(
            z[0], z[1], branch.jaw_flipped, branch.roll_turns, *self._stitch_args(), *self._kin_args(),
            *self._limit_args(), q, h_j, h_s,
        )  # fmt: skip
        feasible = bool(np.isfinite(H))
        record = CostBatch(
            z=z[None],
            H=np.array([H]),
            grad=None,
            feasible=np.array([feasible]),
            flip=np.array([branch.jaw_flipped]),
            turns=np.array([branch.roll_turns]),
            fail=np.array([[kind, joint, min(sample, N - 1), int(starts), code]]),
            fail_value=np.array([value]),
            limits=self.limits,
            s=self.stitch.s,
        )
        return GraspTrajectory(z, branch, feasible, record.reason(0), q, h_j, h_s, float(H), int(sample), bool(starts))
