"""Compiled (numba) kernel of the grasp cost: IK, Jacobian, h_j, h_s and the exact gradient, per
stitch sample, for many grasps in parallel.

The maths is that of :mod:`app.grasp.cost` (which documents it) and :mod:`app.kinematics.psm`
(whose batched numpy functions are the reference the kernel is tested against). It lives in one
compiled loop because the optimiser evaluates it on up to 10^5 poses per request and numpy's
per-call overhead dominated at the optimiser's small batches (profiled: ~1.7 ms per cost+gradient
in numpy against tens of microseconds here).

Failure record per branch: (kind, joint, sample); kinds are :class:`app.grasp.cost.FailKind`.
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np

__all__ = ["evaluate_grasps", "trace_branch"]

_NONE, _UNREACHABLE, _JUMP, _BELOW, _ABOVE, _SINGULAR = 0, 1, 2, 3, 4, 5
_DEGENERATE = 1e-12
_PIVOT_EPS = 1e-12
TWO_PI = 2.0 * math.pi

_jit = nb.njit(cache=True, fastmath=False, nogil=True)


@_jit
def _wrap(a: float) -> float:
    return (a + math.pi) % TWO_PI - math.pi


@_jit
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@_jit
def _link(alpha, a, theta, d, A):
    """Modified-DH link transform RotX(alpha) TransX(a) RotZ(theta) TransZ(d) into A (4x4)."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    A[0, 0], A[0, 1], A[0, 2], A[0, 3] = ct, -st, 0.0, a
    A[1, 0], A[1, 1], A[1, 2], A[1, 3] = st * ca, ct * ca, -sa, -sa * d
    A[2, 0], A[2, 1], A[2, 2], A[2, 3] = st * sa, ct * sa, ca, ca * d
    A[3, 0], A[3, 1], A[3, 2], A[3, 3] = 0.0, 0.0, 0.0, 1.0


@_jit
def _frames(q, kp_alpha, kp_a, kp_th, kp_d, prismatic, R6t, p6t, origins, axes, tip, T, A, tmp):
    """DH origins/axes (6x3) and tool-tip pose (4x4) at q."""
    for i in range(4):
        for j in range(4):
            T[i, j] = 1.0 if i == j else 0.0
    for i in range(6):
        if prismatic[i]:
            _link(kp_alpha[i], kp_a[i], kp_th[i], q[i] + kp_d[i], A)
        else:
            _link(kp_alpha[i], kp_a[i], q[i] + kp_th[i], kp_d[i], A)
        for r in range(4):
            for c in range(4):
                acc = 0.0
                for m in range(4):
                    acc += T[r, m] * A[m, c]
                tmp[r, c] = acc
        T[:, :] = tmp
        for r in range(3):
            origins[i, r] = T[r, 3]
            axes[i, r] = T[r, 2]
    for r in range(3):
        for c in range(3):
            acc = 0.0
            for m in range(3):
                acc += T[r, m] * R6t[m, c]
            tip[r, c] = acc
        tip[r, 3] = T[r, 3] + T[r, 0] * p6t[0] + T[r, 1] * p6t[1] + T[r, 2] * p6t[2]
    tip[3, 0], tip[3, 1], tip[3, 2], tip[3, 3] = 0.0, 0.0, 0.0, 1.0


@_jit
def _jacobian(origins, axes, tip, prismatic, J):
    px, py, pz = tip[0, 3], tip[1, 3], tip[2, 3]
    for i in range(6):
        zx, zy, zz = axes[i, 0], axes[i, 1], axes[i, 2]
        if prismatic[i]:
            J[0, i], J[1, i], J[2, i] = zx, zy, zz
            J[3, i], J[4, i], J[5, i] = 0.0, 0.0, 0.0
        else:
            vx, vy, vz = _cross(zx, zy, zz, px - origins[i, 0], py - origins[i, 1], pz - origins[i, 2])
            J[0, i], J[1, i], J[2, i] = vx, vy, vz
            J[3, i], J[4, i], J[5, i] = zx, zy, zz


@_jit
def _lu(A, LU, piv):
    """LU with partial pivoting of a 6x6 matrix; False if (numerically) singular."""
    LU[:, :] = A
    for k in range(6):
        p = k
        big = abs(LU[k, k])
        for i in range(k + 1, 6):
            if abs(LU[i, k]) > big:
                big, p = abs(LU[i, k]), i
        if big < _PIVOT_EPS or not math.isfinite(big):
            return False
        piv[k] = p
        if p != k:
            for j in range(6):
                LU[k, j], LU[p, j] = LU[p, j], LU[k, j]
        for i in range(k + 1, 6):
            LU[i, k] /= LU[k, k]
            f = LU[i, k]
            for j in range(k + 1, 6):
                LU[i, j] -= f * LU[k, j]
    return True


@_jit
def _lu_solve(LU, piv, b, x):
    """Solve A x = b from the LU of A."""
    x[:] = b
    for k in range(6):
        p = piv[k]
        if p != k:
            x[k], x[p] = x[p], x[k]
    for i in range(6):
        for j in range(i):
            x[i] -= LU[i, j] * x[j]
    for i in range(5, -1, -1):
        for j in range(i + 1, 6):
            x[i] -= LU[i, j] * x[j]
        x[i] /= LU[i, i]


@_jit
def _lu_solve_t(LU, piv, b, x):
    """Solve A^T x = b from the LU of A (P A = L U, so A^T = U^T L^T P)."""
    x[:] = b
    for i in range(6):  # U^T w = b
        for j in range(i):
            x[i] -= LU[j, i] * x[j]
        x[i] /= LU[i, i]
    for i in range(5, -1, -1):  # L^T v = w
        for j in range(i + 1, 6):
            x[i] -= LU[j, i] * x[j]
    for k in range(5, -1, -1):  # x = P^T v
        p = piv[k]
        if p != k:
            x[k], x[p] = x[p], x[k]


@_jit
def _ik(T, kp_a, kp_th, kp_d, R6t, p6t, rcm_excl, q):
    """Closed-form PSM IK (see app.kinematics.psm); returns an IkCode value, q filled if 0."""
    for r in range(3):
        for c in range(4):
            if not math.isfinite(T[r, c]):
                return 4
    if math.sqrt(T[0, 3] ** 2 + T[1, 3] ** 2 + T[2, 3] ** 2) < rcm_excl:
        return 1
    # R6 = R_tip R6t^T ; p6 = p_tip - R6 p6t
    R6 = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            R6[r, c] = T[r, 0] * R6t[c, 0] + T[r, 1] * R6t[c, 1] + T[r, 2] * R6t[c, 2]
    p6x = T[0, 3] - (R6[0, 0] * p6t[0] + R6[0, 1] * p6t[1] + R6[0, 2] * p6t[2])
    p6y = T[1, 3] - (R6[1, 0] * p6t[0] + R6[1, 1] * p6t[1] + R6[1, 2] * p6t[2])
    p6z = T[2, 3] - (R6[2, 0] * p6t[0] + R6[2, 1] * p6t[1] + R6[2, 2] * p6t[2])
    z6x, z6y, z6z = R6[0, 2], R6[1, 2], R6[2, 2]
    dot = -(p6x * z6x + p6y * z6y + p6z * z6z)
    ux, uy, uz = -p6x - dot * z6x, -p6y - dot * z6y, -p6z - dot * z6z
    un = math.sqrt(ux * ux + uy * uy + uz * uz)
    if un < _DEGENERATE:
        return 2
    ux, uy, uz = ux / un, uy / un, uz / un
    a6 = kp_a[5]
    wx, wy, wz = p6x + a6 * ux, p6y + a6 * uy, p6z + a6 * uz
    shaft = math.sqrt(wx * wx + wy * wy + wz * wz)
    if shaft < _DEGENERATE:
        return 3
    z3x, z3y, z3z = wx / shaft, wy / shaft, wz / shaft
    horiz = math.hypot(z3x, z3z)
    if horiz < _DEGENERATE:
        return 3
    q1 = math.atan2(z3x, -z3z)
    q2 = math.atan2(-z3y, horiz)
    q3 = shaft - kp_d[2] - kp_d[3]
    # R3 = RotX(pi/2)RotZ(q1+pi/2) RotX(-pi/2)RotZ(q2-pi/2) RotX(pi/2): evaluated through _link.
    A = np.empty((4, 4))
    B = np.empty((4, 4))
    C = np.empty((4, 4))
    _link(math.pi / 2, 0.0, q1 + kp_th[0], 0.0, A)
    _link(-math.pi / 2, 0.0, q2 + kp_th[1], 0.0, B)
    R3 = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            C[r, c] = A[r, 0] * B[0, c] + A[r, 1] * B[1, c] + A[r, 2] * B[2, c]
    _link(math.pi / 2, 0.0, kp_th[2], 0.0, A)
    for r in range(3):
        for c in range(3):
            R3[r, c] = C[r, 0] * A[0, c] + C[r, 1] * A[1, c] + C[r, 2] * A[2, c]
    x5x, x5y, x5z = -ux, -uy, -uz
    z5x, z5y, z5z = _cross(x5x, x5y, x5z, z6x, z6y, z6z)
    z53x = R3[0, 0] * z5x + R3[1, 0] * z5y + R3[2, 0] * z5z
    z53y = R3[0, 1] * z5x + R3[1, 1] * z5y + R3[2, 1] * z5z
    q4r = math.atan2(-z53x, z53y)
    x53x = R3[0, 0] * x5x + R3[1, 0] * x5y + R3[2, 0] * x5z
    x53y = R3[0, 1] * x5x + R3[1, 1] * x5y + R3[2, 1] * x5z
    x53z = R3[0, 2] * x5x + R3[1, 2] * x5y + R3[2, 2] * x5z
    x54x = math.cos(q4r) * x53x + math.sin(q4r) * x53y
    q5p = math.atan2(-x53z, x54x)
    ypx, ypy, ypz = _cross(z6x, z6y, z6z, x5x, x5y, x5z)
    c6 = x5x * R6[0, 0] + x5y * R6[1, 0] + x5z * R6[2, 0]
    s6 = ypx * R6[0, 0] + ypy * R6[1, 0] + ypz * R6[2, 0]
    q[0] = q1
    q[1] = q2
    q[2] = q3
    q[3] = _wrap(q4r - kp_th[3])
    q[4] = _wrap(q5p - kp_th[4])
    q[5] = _wrap(math.atan2(s6, c6) - kp_th[5])
    return 0


@_jit
def _workspace():
    """Scratch arrays of one per-sample pass: origins, axes, tip, 3 transforms, J, LU, pivots, 2 vectors."""
    return (
        np.empty((6, 3)), np.empty((6, 3)), np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4)),
        np.empty((6, 6)), np.empty((6, 6)), np.empty(6, dtype=np.int64), np.empty(6), np.empty(6),
    )  # fmt: skip


@_jit
def _unit_twist(k, tip, T_bn, v_c, w_s, inv_len_sq, xh):
    """x_hat of eq. (9) at sample k: x_dot = [v_c + w x (p_tip - c); w] over its norm
    sqrt(|v|^2 / L^2 + |w|^2) (inv_len_sq = 1 / L^2; 1 is the paper's plain vector); returns the norm."""
    wx, wy, wz = w_s[k, 0], w_s[k, 1], w_s[k, 2]
    cx, cy, cz = _cross(wx, wy, wz, tip[0, 3] - T_bn[k, 0, 3], tip[1, 3] - T_bn[k, 1, 3], tip[2, 3] - T_bn[k, 2, 3])
    xh[0], xh[1], xh[2] = v_c[k, 0] + cx, v_c[k, 1] + cy, v_c[k, 2] + cz
    xh[3], xh[4], xh[5] = wx, wy, wz
    nrm = math.sqrt(inv_len_sq * (xh[0] * xh[0] + xh[1] * xh[1] + xh[2] * xh[2]) + wx * wx + wy * wy + wz * wz)
    xh /= nrm
    return nrm


@_jit
def _grasp_pose(z0, z1, radius, arc, R_p2t, flip, out):
    """T_needle_tip(z) of eq. (5) in the tool-tip convention, turned by pi about z if flip."""
    phi = z0 * arc
    c, s = math.cos(phi), math.sin(phi)
    ca, sa = math.cos(z1), math.sin(z1)
    # Rp = [[1,0,0],[0,s,c],[0,-c,s]]; Ry(alpha) = [[ca,0,sa],[0,1,0],[-sa,0,ca]]
    Rp = np.array([[1.0, 0.0, 0.0], [0.0, s, c], [0.0, -c, s]])
    Ry = np.array([[ca, 0.0, sa], [0.0, 1.0, 0.0], [-sa, 0.0, ca]])
    M = np.zeros((3, 3))
    G = np.zeros((3, 3))
    for r in range(3):
        for col in range(3):
            for m in range(3):
                M[r, col] += Rp[r, m] * Ry[m, col]
    for r in range(3):
        for col in range(3):
            for m in range(3):
                G[r, col] += M[r, m] * R_p2t[m, col]
    if flip:
        for r in range(3):
            G[r, 0], G[r, 1] = -G[r, 0], -G[r, 1]
    out[:3, :3] = G
    out[0, 3], out[1, 3], out[2, 3] = 0.0, -radius * c, -radius * s
    out[3, 0], out[3, 1], out[3, 2], out[3, 3] = 0.0, 0.0, 0.0, 1.0


@_jit
def _branch_pass(
    z0, z1, flip, T_bn, v_c, w_s, inv_len_sq, radius, arc, R_p2t,
    kp_alpha, kp_a, kp_th, kp_d, prismatic, R6t, p6t, rcm_excl, max_step,
    lo, hi, turns_set, stop_when_dead,
    q_path, code_path, jump_path, hs_path, sing_path,
):  # fmt: skip
    """IK along the stitch for one grasp and jaw orientation (roll turn 0), continuous branch.

    With ``stop_when_dead`` the pass ends at the first sample where no roll turn of this jaw
    orientation is still feasible: the samples after it are never read (each branch's first failure
    is at or before it), and most of a cost map's cells are infeasible."""
    N = T_bn.shape[0]
    K = turns_set.shape[0]
    alive = np.ones(K, dtype=np.bool_)
    Tg = np.empty((4, 4))
    _grasp_pose(z0, z1, radius, arc, R_p2t, flip, Tg)
    T = np.empty((4, 4))
    q = np.empty(6)
    origins, axes, tip, W1, W2, W3, J, LU, piv, xh, y = _workspace()
    have_prev = False
    for k in range(N):
        for r in range(4):
            for c in range(4):
                T[r, c] = (
                    T_bn[k, r, 0] * Tg[0, c]
                    + T_bn[k, r, 1] * Tg[1, c]
                    + T_bn[k, r, 2] * Tg[2, c]
                    + T_bn[k, r, 3] * Tg[3, c]
                )
        code = _ik(T, kp_a, kp_th, kp_d, R6t, p6t, rcm_excl, q)
        code_path[k] = code
        jump_path[k] = -1
        sing_path[k] = False
        hs_path[k] = 0.0
        if code != 0:
            q_path[k, :] = 0.0
            if stop_when_dead:
                _mark_unread(code_path, jump_path, sing_path, hs_path, q_path, k + 1)
                return
            continue
        if have_prev:
            for j in range(6):
                if not prismatic[j]:
                    q[j] += TWO_PI * round((q_path[k - 1, j] - q[j]) / TWO_PI)
                if abs(q[j] - q_path[k - 1, j]) > max_step and jump_path[k] < 0:
                    jump_path[k] = j
        q_path[k, :] = q
        have_prev = True
        if stop_when_dead:
            any_alive = False
            for t in range(K):
                if alive[t]:
                    if jump_path[k] >= 0:
                        alive[t] = False
                    else:
                        for j in range(6):
                            qj = q[j] + (TWO_PI * turns_set[t] if j == 3 else 0.0)
                            if qj <= lo[j] or qj >= hi[j]:
                                alive[t] = False
                                break
                any_alive = any_alive or alive[t]
            if not any_alive:
                _mark_unread(code_path, jump_path, sing_path, hs_path, q_path, k + 1)
                return
        _frames(q, kp_alpha, kp_a, kp_th, kp_d, prismatic, R6t, p6t, origins, axes, tip, W1, W2, W3)
        _jacobian(origins, axes, tip, prismatic, J)
        _unit_twist(k, tip, T_bn, v_c, w_s, inv_len_sq, xh)
        if not _lu(J, LU, piv):
            sing_path[k] = True
            continue
        _lu_solve(LU, piv, xh, y)
        hs_path[k] = np.sum(y * y)


@_jit
def _mark_unread(code_path, jump_path, sing_path, hs_path, q_path, start):
    """Fill samples a pass skipped (no branch can reach them) with a harmless placeholder."""
    for k in range(start, code_path.shape[0]):
        code_path[k] = 0
        jump_path[k] = -1
        sing_path[k] = False
        hs_path[k] = 0.0
        q_path[k, :] = q_path[start - 1, :]


@_jit
def _turn_branch(q_path, code_path, jump_path, sing_path, turns, lo, hi, weights, hs_path, inv_lambda, w_manip):
    """Feasibility and H of one jaw orientation shifted by ``turns`` roll turns.

    Returns (H or inf, fail kind, fail joint, fail sample, starts_inside, fail value)."""
    N = q_path.shape[0]
    H = 0.0
    for k in range(N):
        kind = _NONE
        joint = 0
        value = 0.0
        if code_path[k] != 0:
            kind = _UNREACHABLE
        elif jump_path[k] >= 0:
            kind, joint = _JUMP, jump_path[k]
            value = q_path[k, joint]
        elif sing_path[k]:
            kind = _SINGULAR
        hj = 0.0
        if kind == _NONE:
            for j in range(6):
                qj = q_path[k, j] + (TWO_PI * turns if j == 3 else 0.0)
                if qj <= lo[j]:
                    kind, joint, value = _BELOW, j, qj
                    break
                if qj >= hi[j]:
                    kind, joint, value = _ABOVE, j, qj
                    break
                rng = hi[j] - lo[j]
                hj += rng * rng / ((hi[j] - qj) * (qj - lo[j]))
        if kind != _NONE:
            return math.inf, kind, joint, k, k > 0, value
        H += weights[k] * (inv_lambda * hj + w_manip * hs_path[k])
    return H, _NONE, 0, N, True, 0.0


@_jit
def _gradient(
    z0, z1, q_path, turns, T_bn, v_c, w_s, inv_len_sq, weights, radius, arc,
    kp_alpha, kp_a, kp_th, kp_d, prismatic, R6t, p6t, lo, hi, inv_lambda, w_manip, out,
):  # fmt: skip
    """Exact dH/dz on one feasible branch (see app.grasp.cost for the formulas)."""
    N = T_bn.shape[0]
    phi = z0 * arc
    tgx, tgy, tgz = 0.0, math.sin(phi), -math.cos(phi)  # needle tangent, needle frame
    origins, axes, tip, W1, W2, W3, J, LU, piv, xh, y = _workspace()
    lam = np.empty(6)
    V = np.empty((6, 2))
    col = np.empty(6)
    dq = np.empty((6, 2))
    tmp = np.empty(6)
    q = np.empty(6)
    g0 = 0.0
    g1 = 0.0
    for k in range(N):
        q[:] = q_path[k]
        q[3] += TWO_PI * turns
        _frames(q, kp_alpha, kp_a, kp_th, kp_d, prismatic, R6t, p6t, origins, axes, tip, W1, W2, W3)
        _jacobian(origins, axes, tip, prismatic, J)
        _lu(J, LU, piv)
        # V = R_bn J_g(z): dn -> [arc r t; arc x_n], dalpha -> [0; t]
        for r in range(3):
            rt = T_bn[k, r, 0] * tgx + T_bn[k, r, 1] * tgy + T_bn[k, r, 2] * tgz
            rx = T_bn[k, r, 0]
            V[r, 0] = arc * radius * rt
            V[r + 3, 0] = arc * rx
            V[r, 1] = 0.0
            V[r + 3, 1] = rt
        for m in range(2):
            col[:] = V[:, m]
            _lu_solve(LU, piv, col, tmp)
            dq[:, m] = tmp
        wx, wy, wz = w_s[k, 0], w_s[k, 1], w_s[k, 2]
        nrm = _unit_twist(k, tip, T_bn, v_c, w_s, inv_len_sq, xh)
        _lu_solve(LU, piv, xh, y)
        _lu_solve_t(LU, piv, y, lam)
        # joint-limit term
        dhj0 = 0.0
        dhj1 = 0.0
        for i in range(6):
            gap = (hi[i] - q[i]) * (q[i] - lo[i])
            d = -inv_lambda * (hi[i] - lo[i]) ** 2 * (hi[i] + lo[i] - 2.0 * q[i]) / (gap * gap)
            dhj0 += d * dq[i, 0]
            dhj1 += d * dq[i, 1]
        # (dJ/dq_i) y for each i via prefix sums over revolute columns
        dhs0 = 0.0
        dhs1 = 0.0
        for m in range(2):
            # d x_dot = [w x V_lin; 0]; d x_hat = (I - xh xh^T W) d x_dot / |x_dot|_W, W = diag(I / L^2, I)
            dvx, dvy, dvz = _cross(wx, wy, wz, V[0, m], V[1, m], V[2, m])
            proj = inv_len_sq * (xh[0] * dvx + xh[1] * dvy + xh[2] * dvz)
            acc = 0.0
            for r in range(6):
                dxd = (dvx, dvy, dvz, 0.0, 0.0, 0.0)[r]
                acc += lam[r] * (dxd - xh[r] * proj) / nrm
            Dy = np.zeros(6)
            for i in range(6):
                if dq[i, m] == 0.0:
                    continue
                # distal part: (sum_{k<=i, k revolute} y_k z_k) x Jv_i
                sx = 0.0
                sy = 0.0
                sz = 0.0
                for kk in range(i + 1):
                    if not prismatic[kk]:
                        sx += y[kk] * axes[kk, 0]
                        sy += y[kk] * axes[kk, 1]
                        sz += y[kk] * axes[kk, 2]
                ax, ay, az = _cross(sx, sy, sz, J[0, i], J[1, i], J[2, i])
                Dy[0] += dq[i, m] * ax
                Dy[1] += dq[i, m] * ay
                Dy[2] += dq[i, m] * az
                if not prismatic[i]:
                    # proximal part: z_i x sum_{k>i} y_k [Jv_k; Jw_k]
                    vx = 0.0
                    vy = 0.0
                    vz = 0.0
                    ox = 0.0
                    oy = 0.0
                    oz = 0.0
                    for kk in range(i + 1, 6):
                        vx += y[kk] * J[0, kk]
                        vy += y[kk] * J[1, kk]
                        vz += y[kk] * J[2, kk]
                        ox += y[kk] * J[3, kk]
                        oy += y[kk] * J[4, kk]
                        oz += y[kk] * J[5, kk]
                    bx, by, bz = _cross(axes[i, 0], axes[i, 1], axes[i, 2], vx, vy, vz)
                    ex, ey, ez = _cross(axes[i, 0], axes[i, 1], axes[i, 2], ox, oy, oz)
                    Dy[0] += dq[i, m] * bx
                    Dy[1] += dq[i, m] * by
                    Dy[2] += dq[i, m] * bz
                    Dy[3] += dq[i, m] * ex
                    Dy[4] += dq[i, m] * ey
                    Dy[5] += dq[i, m] * ez
            for r in range(6):
                acc -= lam[r] * Dy[r]
            if m == 0:
                dhs0 = 2.0 * acc
            else:
                dhs1 = 2.0 * acc
        g0 += weights[k] * (dhj0 + w_manip * dhs0)
        g1 += weights[k] * (dhj1 + w_manip * dhs1)
    out[0] = g0
    out[1] = g1


@_jit
def _evaluate_one(
    g,
    z, want_grad, T_bn, v_c, w_s, inv_len_sq, weights, radius, arc, R_p2t,
    kp_alpha, kp_a, kp_th, kp_d, prismatic, R6t, p6t, rcm_excl, max_step,
    lo, hi, inv_lambda, w_manip, turns_set,
    H_out, grad_out, flip_out, turns_out, fail_out, failval_out,
):  # fmt: skip
    """H, gradient, chosen branch and failure record of grasp z[g] (see :func:`evaluate_grasps`)."""
    N = T_bn.shape[0]
    K = turns_set.shape[0]
    q_paths = np.empty((2, N, 6))
    codes = np.empty((2, N), dtype=np.int64)
    jumps = np.empty((2, N), dtype=np.int64)
    hss = np.empty((2, N))
    sings = np.empty((2, N), dtype=np.bool_)
    for f in range(2):
        _branch_pass(
            z[g, 0], z[g, 1], f == 1, T_bn, v_c, w_s, inv_len_sq, radius, arc, R_p2t,
            kp_alpha, kp_a, kp_th, kp_d, prismatic, R6t, p6t, rcm_excl, max_step,
            lo, hi, turns_set, True,
            q_paths[f], codes[f], jumps[f], hss[f], sings[f],
        )  # fmt: skip
    best_H = math.inf
    best_f = 0
    best_t = 0
    ex_progress = -2
    ex = (0, 0, 0, 0, 0, 0.0)
    for f in range(2):
        for t in range(K):
            H, kind, joint, sample, starts, value = _turn_branch(
                q_paths[f], codes[f], jumps[f], sings[f], turns_set[t], lo, hi, weights, hss[f], inv_lambda, w_manip
            )
            if best_H > H:
                best_H, best_f, best_t = H, f, t
            progress = sample if starts else -1
            if kind != _NONE and progress > ex_progress:
                ex_progress = progress
                code = codes[f, min(sample, N - 1)]
                ex = (kind, joint, sample, 1 if starts else 0, code, value)
    H_out[g] = best_H
    if math.isfinite(best_H):
        flip_out[g] = best_f
        turns_out[g] = turns_set[best_t]
        fail_out[g, 0], fail_out[g, 1], fail_out[g, 2], fail_out[g, 3], fail_out[g, 4] = 0, 0, N, 1, 0
        failval_out[g] = 0.0
        if want_grad:
            _gradient(
                z[g, 0], z[g, 1], q_paths[best_f], turns_set[best_t], T_bn, v_c, w_s, inv_len_sq, weights, radius, arc,
                kp_alpha, kp_a, kp_th, kp_d, prismatic, R6t, p6t, lo, hi, inv_lambda, w_manip, grad_out[g],
            )  # fmt: skip
    else:
        flip_out[g] = 0
        turns_out[g] = 0
        fail_out[g, 0], fail_out[g, 1], fail_out[g, 2], fail_out[g, 3], fail_out[g, 4] = (
            ex[0],
            ex[1],
            ex[2],
            ex[3],
            ex[4],
        )
        failval_out[g] = ex[5]
        grad_out[g, 0] = 0.0
        grad_out[g, 1] = 0.0


@_jit
def evaluate_grasps_serial(
    z, want_grad, T_bn, v_c, w_s, inv_len_sq, weights, radius, arc, R_p2t,
    kp_alpha, kp_a, kp_th, kp_d, prismatic, R6t, p6t, rcm_excl, max_step,
    lo, hi, inv_lambda, w_manip, turns_set,
    H_out, grad_out, flip_out, turns_out, fail_out, failval_out,
):  # fmt: skip
    for g in range(z.shape[0]):
        _evaluate_one(
            g, z, want_grad, T_bn, v_c, w_s, inv_len_sq, weights, radius, arc, R_p2t,
            kp_alpha, kp_a, kp_th, kp_d, prismatic, R6t, p6t, rcm_excl, max_step,
            lo, hi, inv_lambda, w_manip, turns_set,
            H_out, grad_out, flip_out, turns_out, fail_out, failval_out,
        )  # fmt: skip


@nb.njit(cache=True, nogil=True, parallel=True)
def evaluate_grasps_parallel(
    z, want_grad, T_bn, v_c, w_s, inv_len_sq, weights, radius, arc, R_p2t,
    kp_alpha, kp_a, kp_th, kp_d, prismatic, R6t, p6t, rcm_excl, max_step,
    lo, hi, inv_lambda, w_manip, turns_set,
    H_out, grad_out, flip_out, turns_out, fail_out, failval_out,
):  # fmt: skip
    for g in nb.prange(z.shape[0]):
        _evaluate_one(
            g, z, want_grad, T_bn, v_c, w_s, inv_len_sq, weights, radius, arc, R_p2t,
            kp_alpha, kp_a, kp_th, kp_d, prismatic, R6t, p6t, rcm_excl, max_step,
            lo, hi, inv_lambda, w_manip, turns_set,
            H_out, grad_out, flip_out, turns_out, fail_out, failval_out,
        )  # fmt: skip


# Threads pay off on maps, not on the optimiser's single grasp. (Two distinct functions: numba's
# cache is keyed by function, so one body compiled twice would share, and confuse, cache entries.)
PARALLEL_MIN_GRASPS = 64


def evaluate_grasps(z: Any, *args: Any) -> None:
    """H, gradient, chosen branch and failure record of each grasp z[g], in place.

    fail_out[g] = (kind, joint, sample, starts_inside, ik_code) of the chosen branch if feasible
    (kind 0) else of the branch that starts inside the limits and gets furthest."""
    kernel = evaluate_grasps_parallel if z.shape[0] >= PARALLEL_MIN_GRASPS else evaluate_grasps_serial
    kernel(z, *args)


@_jit
def _trace_branch(
    z0, z1, flip, turns, T_bn, v_c, w_s, inv_len_sq, weights, radius, arc, R_p2t,
    kp_alpha, kp_a, kp_th, kp_d, prismatic, R6t, p6t, rcm_excl, max_step, lo, hi, inv_lambda, w_manip,
    q_out, hj_out, hs_out,
):  # fmt: skip
    """Joint path (roll turns applied), per-sample h_j and h_s of one branch; returns the
    failure record (H, kind, joint, sample, starts_inside, value, ik_code)."""
    N = T_bn.shape[0]
    codes = np.empty(N, dtype=np.int64)
    jumps = np.empty(N, dtype=np.int64)
    sings = np.empty(N, dtype=np.bool_)
    _branch_pass(
        z0, z1, flip, T_bn, v_c, w_s, inv_len_sq, radius, arc, R_p2t,
        kp_alpha, kp_a, kp_th, kp_d, prismatic, R6t, p6t, rcm_excl, max_step,
        lo, hi, np.array([turns], dtype=np.int64), False,
        q_out, codes, jumps, hs_out, sings,
    )  # fmt: skip
    H, kind, joint, sample, starts, value = _turn_branch(
        q_out, codes, jumps, sings, turns, lo, hi, weights, hs_out, inv_lambda, w_manip
    )
    for k in range(N):
        q_out[k, 3] += TWO_PI * turns
        hj = 0.0
        for j in range(6):
            qj = q_out[k, j]
            rng = hi[j] - lo[j]
            gap = (hi[j] - qj) * (qj - lo[j])
            hj += rng * rng / gap if gap > 0 else math.inf
        hj_out[k] = inv_lambda * hj if codes[k] == 0 else math.nan
        if codes[k] != 0:
            q_out[k, :] = math.nan
    return H, kind, joint, sample, starts, value, codes[min(sample, N - 1)]


trace_branch: Any = _trace_branch  # a numba dispatcher, called with positional arrays
