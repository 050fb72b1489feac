"""Search for the least change to experiment 2's stitch (Selvaggio et al. IROS 2019, Sec. VI) that
makes its grasp pass near a genuine PSM singularity (peak executed joint speed >= 10x exp 3's z*),
while staying feasible at 51 and 201 samples. RCM pose, needle, limits and exp 1 are untouched.

Usage: /work/venv/bin/python tools/exp2_search.py scan-y | scan-yz | scan-xyz | detail ...
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.grasp import GraspProblem  # noqa: E402
from app.models import load_scenario  # noqa: E402

RCM_POS = [-0.0218, 0.0328, 0.0095]
RCM_RPY = [68.4, 31.2, 179.6]
EXP2 = dict(p_i=np.array([-0.08, -0.01, -0.106]), p_e=np.array([0.14, -0.01, -0.106]), c=np.array([0.03, -0.01, -0.105]))
Z_STAR = np.array([0.0, 0.2822])
Z_STAR_STITCH = np.array([0.0, -70.0, 0.0])  # exp 1 stitch = exp 2 moved by dy = -70 mm
GRASPS = {"[0.15,0]": np.array([0.15, 0.0]), "[0,0]": np.array([0.0, 0.0])}
PEAK_DSDT = 1.875  # min-jerk, T = 1 s
SC = load_scenario("paper-exp1")
SC = SC.model_copy(update={"rcm_pose_world": SC.rcm_pose_world.model_copy(update={"position_m": RCM_POS, "rpy_deg": RCM_RPY})})


def rot_z(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def stitch_points(dx=0.0, dy=0.0, dz=0.0, yaw_deg=0.0):
    """Exp 2 stitch rigidly moved: rotated by yaw about the tissue normal through its centre, then shifted."""
    R = rot_z(yaw_deg)
    c = EXP2["c"]
    d = np.array([dx, dy, dz])
    return {k: (c + R @ (v - c) + d) for k, v in EXP2.items()}


def problem(pts, samples=None) -> GraspProblem:
    st = SC.stitch.model_copy(update={"insertion_point_m": [float(v) for v in pts["p_i"]],
                                      "exit_point_m": [float(v) for v in pts["p_e"]],
                                      "centre_m": [float(v) for v in pts["c"]]})
    return GraspProblem.from_scenario(SC.model_copy(update={"stitch": st}), samples=samples)


def plan_metrics(P: GraspProblem, z) -> dict:
    tr = P.cost.trajectory(z)
    q = tr.q
    s = P.stitch.s
    dq = np.abs(np.diff(q, axis=0)) / np.diff(s)[:, None] * PEAK_DSDT
    lo, hi = P.limits.lower, P.limits.upper
    margin = np.minimum(q - lo, hi - q).min(axis=0)
    rev = [0, 1, 3, 4, 5]
    # timed figure: |dq/ds| at s(t) times ds/dt(t) of the T = 1 s minimum-jerk law
    sm = 0.5 * (s[1:] + s[:-1])
    tt = np.linspace(0.0, 1.0, 20001)
    st = 10 * tt**3 - 15 * tt**4 + 6 * tt**5
    dsdt = np.interp(sm, st, 30 * tt**2 * (1 - tt) ** 2)
    timed = dq / PEAK_DSDT * dsdt[:, None]
    kt = int(np.argmax(timed[:, rev].max(axis=1)))
    j = rev[int(np.argmax(dq[:, rev].max(axis=0)))]
    return {
        "feasible": tr.feasible, "reason": tr.reason, "branch": tr.branch.as_dict(),
        "bound_peak": float(dq[:, rev].max()), "bound_joint": j + 1,
        "timed_peak": float(timed[:, rev].max()), "timed_s": float(sm[kt]),
        "min_q2_to_90_deg": float(np.degrees(np.min(np.pi / 2 - np.abs(q[:, 1])))),
        "min_q5_to_90_deg": float(np.degrees(np.min(np.pi / 2 - np.abs(q[:, 4])))),
        "min_q3_m": float(q[:, 2].min()),
        "margins": [float(np.degrees(m)) if i != 2 else float(m) for i, m in enumerate(margin)],
    }


def screen(pts, z) -> dict:
    out = {}
    P51 = problem(pts)
    out["feas51"] = bool(P51.cost.evaluate(z).feasible[0])
    if not out["feas51"]:
        out["reason51"] = P51.cost.evaluate(z).reason(0)
        return out
    out["feas201"] = bool(problem(pts, 201).cost.evaluate(z).feasible[0])
    out.update(plan_metrics(problem(pts, 401), z))
    return out


def execute(pts, z) -> dict:
    from app.sim.stitch_execution import execute_grasp

    P = problem(pts)
    ex = execute_grasp(P, z)
    sm = ex.summary()
    qd = np.abs(ex.run.qdot)
    j = int(sm["peak_joint_speed_joint"]) if isinstance(sm["peak_joint_speed_joint"], (int, np.integer)) else None
    k = int(np.argmax(qd[:, [0, 1, 3, 4, 5]].max(axis=1)))
    sm["peak_t_s"] = float(ex.run.t_s[k])
    sm["q_at_peak_deg"] = [float(np.degrees(v)) if i != 2 else float(v) for i, v in enumerate(ex.run.q[k])]
    sm["exec_min_q2_to_90_deg"] = float(np.degrees(np.min(np.pi / 2 - np.abs(ex.run.q[:, 1]))))
    sm["exec_min_q5_to_90_deg"] = float(np.degrees(np.min(np.pi / 2 - np.abs(ex.run.q[:, 4]))))
    sm["exec_min_q3_m"] = float(ex.run.q[:, 2].min())
    _ = j
    return sm


def fmt(d):
    return json.dumps(d, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("stage")
    ap.add_argument("--dx", type=float, default=0.0)
    ap.add_argument("--dy", type=float, default=0.0)
    ap.add_argument("--dz", type=float, default=0.0)
    ap.add_argument("--yaw", type=float, default=0.0)
    ap.add_argument("--z", type=float, nargs=2, default=None)
    ap.add_argument("--lo", type=float, default=-0.07)
    ap.add_argument("--hi", type=float, default=0.11)
    ap.add_argument("--step", type=float, default=0.002)
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--box", type=float, default=80.0)
    ap.add_argument("--yawbox", type=float, default=180.0)
    ap.add_argument("--out", default="/tmp/exp2_random.json")
    ap.add_argument("--inp", default="/tmp/exp2_random.json")
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--iters", type=int, default=300)
    ap.add_argument("--grasp", default="")
    ap.add_argument("--move-weight", type=float, default=0.0)
    ap.add_argument("--cap", type=float, default=1e9)
    ap.add_argument("--robust", action="store_true")
    args = ap.parse_args()
    if args.stage == "scan-y":
        # dy relative to exp 2 (y = -0.01): y from -0.08 to +0.10
        for dy in np.arange(args.lo, args.hi + 1e-9, args.step):
            pts = stitch_points(args.dx, dy, args.dz, args.yaw)
            for name, z in GRASPS.items():
                r = screen(pts, z)
                if r.get("feas51"):
                    print(f"y={pts['c'][1]:+.3f} {name} f201={r['feas201']} bound={r['bound_peak']:.1f} j{r['bound_joint']} "
                          f"q2to90={r['min_q2_to_90_deg']:.2f} q5to90={r['min_q5_to_90_deg']:.2f} q3min={r['min_q3_m']:.4f}", flush=True)
                else:
                    print(f"y={pts['c'][1]:+.3f} {name} infeasible: {r['reason51']}", flush=True)
    elif args.stage == "detail":
        args.dx, args.dy, args.dz = args.dx * 1e-3, args.dy * 1e-3, args.dz * 1e-3  # given in mm
        pts = stitch_points(args.dx, args.dy, args.dz, args.yaw)
        zs = {"given": np.array(args.z)} if args.z else GRASPS
        print({k: v.round(5).tolist() for k, v in pts.items()})
        for name, z in zs.items():
            r = screen(pts, z)
            print(name, fmt(r))
            if r.get("feas51"):
                print(name, "EXEC", fmt(execute(pts, z)))
    elif args.stage != "scan-y" and args.stage not in ("detail", "zstar"):
        run_grid(args.stage, args)
    elif args.stage == "zstar":
        pts = stitch_points(0, -0.07, 0.0015 - 0.0015, 0)  # exp 1 stitch: y = -0.08
        print(fmt(execute({k: v for k, v in pts.items()}, Z_STAR)))



def grid(dxs, dys, dzs, yaws, grasps=GRASPS, top=25, min_peak=0.0):
    """Screen rigid moves of the exp 2 stitch; rows feasible at 51 and 201 samples, by planned peak."""
    rows = []
    for dx in dxs:
        for dy in dys:
            for dz in dzs:
                for yaw in yaws:
                    pts = stitch_points(dx, dy, dz, yaw)
                    for name, z in grasps.items():
                        r = screen(pts, z)
                        if r.get("feas51") and r.get("feas201") and r["bound_peak"] >= min_peak:
                            rows.append((r["bound_peak"], dx, dy, dz, yaw, name, r))
    rows.sort(key=lambda t: -t[0])
    for peak, dx, dy, dz, yaw, name, r in rows[:top]:
        print(f"peak={peak:6.1f} j{r['bound_joint']} dx={dx*1e3:+5.1f} dy={dy*1e3:+5.1f} dz={dz*1e3:+5.1f} yaw={yaw:+5.1f} "
              f"{name} q2to90={r['min_q2_to_90_deg']:.2f} q5to90={r['min_q5_to_90_deg']:.2f} q3min={r['min_q3_m']:.4f} "
              f"move={np.hypot(np.hypot(dx, dy + 0.0), dz)*1e3:.1f}mm", flush=True)
    return rows


def objective(x, z, move_weight=0.0, cap=1e9):
    """Timed peak joint speed of grasp z on the exp 2 stitch moved by x = (dx, dy, dz [mm], yaw [deg]);
    -inf where infeasible at 51 or 201 samples. ``move_weight`` trades speed for a smaller change."""
    r = screen(stitch_points(x[0] * 1e-3, x[1] * 1e-3, x[2] * 1e-3, x[3]), z)
    if not (r.get("feas51") and r.get("feas201") and r.get("feasible")):  # 401-sample plan too
        return -np.inf
    return min(r["timed_peak"], cap) - move_weight * (np.linalg.norm(x[:3]) + abs(x[3]))


ROBUST_DELTAS = [np.zeros(4)] + [sg * np.eye(4)[i] * 2.0 for i in range(3) for sg in (-1, 1)]


def robust_objective(x, z, move_weight=0.0, cap=1e9):
    """Worst objective over the candidate and its +-2 mm moves along x, y, z."""
    return min(objective(np.asarray(x) + d, z, move_weight, cap) for d in ROBUST_DELTAS)


def refine_one(x0, z, rng, iters=300, move_weight=0.0, cap=1e9, robust=False):
    objective_ = robust_objective if robust else objective
    x, f = np.array(x0, float), objective_(x0, z, move_weight, cap)
    sigma = np.array([3.0, 3.0, 3.0, 3.0])
    for _ in range(iters):
        y = x + rng.normal(size=4) * sigma
        g = objective_(y, z, move_weight, cap)
        if g > f:
            x, f = y, g
            sigma = np.minimum(sigma * 1.5, 10.0)
        else:
            sigma = np.maximum(sigma * 0.93, 0.05)
    return x, f


def run_grid(stage: str, args) -> None:
    mm = 1e-3
    if stage == "scan-yz":
        grid([0.0], np.arange(-70, 12.1, 2) * mm, np.arange(-40, 40.1, 2) * mm, [0.0])
    elif stage == "scan-xyz":
        grid(np.arange(-60, 60.1, 5) * mm, np.arange(-60, 60.1, 5) * mm, np.arange(-80, 40.1, 5) * mm, [0.0], top=40)
    elif stage == "scan-random":
        rng = np.random.default_rng(args.seed)
        rows = []
        for _ in range(args.n):
            dx, dy, dz = rng.uniform(-args.box, args.box, 3) * mm
            yaw = rng.uniform(-args.yawbox, args.yawbox)
            pts = stitch_points(dx, dy, dz, yaw)
            for name, z in GRASPS.items():
                r = screen(pts, z)
                if r.get("feas51") and r.get("feas201"):
                    rows.append(dict(peak=r["bound_peak"], joint=r["bound_joint"], dx=dx, dy=dy, dz=dz, yaw=yaw, grasp=name,
                                     q2to90=r["min_q2_to_90_deg"], q5to90=r["min_q5_to_90_deg"], q3min=r["min_q3_m"]))
        rows.sort(key=lambda d: -d["peak"])
        Path(args.out).write_text(json.dumps(rows))
        for d in rows[:30]:
            print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in d.items()), flush=True)
    elif stage == "refine":
        rows = json.loads(Path(args.inp).read_text())
        rng = np.random.default_rng(args.seed)
        seeds, out = [], []
        for d in rows:
            x = np.array([d["dx"] / mm, d["dy"] / mm, d["dz"] / mm, d["yaw"]])
            if (args.grasp and d["grasp"] != args.grasp) or any(np.linalg.norm((x - y) / [10, 10, 10, 10]) < 1 for y, _ in seeds):
                continue
            seeds.append((x, d["grasp"]))
            if len(seeds) >= args.k:
                break
        for x, gname in seeds:
            best, val = refine_one(x, GRASPS[gname], rng, iters=args.iters, move_weight=args.move_weight, cap=args.cap, robust=args.robust)
            r = screen(stitch_points(*(best[:3] * mm), best[3]), GRASPS[gname])
            out.append(dict(grasp=gname, dx=best[0], dy=best[1], dz=best[2], yaw=best[3], timed=r["timed_peak"], bound=r["bound_peak"],
                            timed_s=r["timed_s"], q2to90=r["min_q2_to_90_deg"], q5to90=r["min_q5_to_90_deg"], q3min=r["min_q3_m"],
                            joint=r["bound_joint"]))
            print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in out[-1].items()), flush=True)
        Path(args.out).write_text(json.dumps(out))
    elif stage == "robust":
        # executed peak of the grasp at the candidate and at +-2 mm along x, y, z and +-1 deg of yaw
        x0 = np.array([args.dx, args.dy, args.dz, args.yaw])
        z = np.array(args.z) if args.z else GRASPS["[0,0]"]
        zs = execute(stitch_points(*(Z_STAR_STITCH[:3] * mm), 0.0), Z_STAR)["peak_joint_speed_rad_s"]
        print(f"z* executed peak {zs:.3f} rad/s")
        deltas = [np.zeros(4)] + [sgn * np.eye(4)[i] * (2.0 if i < 3 else 1.0) for i in range(4) for sgn in (-1, 1)]
        for d in deltas:
            x = x0 + d
            pts = stitch_points(*(x[:3] * mm), x[3])
            r = screen(pts, z)
            if not (r.get("feas51") and r.get("feas201")):
                print(f"delta={d.tolist()} infeasible: {r.get('reason51') or 'at 201 samples'}")
                continue
            e = execute(pts, z)
            print(f"delta={d.tolist()} peak={e['peak_joint_speed_rad_s']:.1f} j{e['peak_joint_speed_joint']} t={e['peak_t_s']:.3f} "
                  f"ratio={e['peak_joint_speed_rad_s'] / zs:.1f} hit={e['joint_limit_hit']} q2to90={e['exec_min_q2_to_90_deg']:.2f} "
                  f"q5to90={e['exec_min_q5_to_90_deg']:.2f} err={e['max_tracking_error_m']:.1e} plan401={r['feasible']}", flush=True)
    elif stage == "scan-yaw":
        grid([0.0], np.arange(-70, 12.1, 4) * mm, [0.0], np.arange(-40, 40.1, 2.0))


if __name__ == "__main__":
    main()
