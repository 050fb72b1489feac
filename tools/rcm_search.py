"""Search for a PSM base (RCM) placement and a joint-limit weight lambda that reproduce the
claims of Selvaggio et al. (IROS 2019), Section VI, with the paper's stitch points.

Claims checked for a candidate (world frame of the paper, needle 'paper-sim', r = 0.11 m):

1. exp 1: z = [0.15, 0] is infeasible because joint 4 (roll) reaches its limit during the stitch
   (s > 0), no other joint failing first; checked on every IK branch that starts inside the limits.
2. exp 1: z0 = [0, 0] is feasible; projected gradient descent from it converges to a feasible z*
   whose path stays clear of every limit.
3. exp 2 (stitch moved to y = -0.01): a grasp ([0.15, 0], else [0, 0]) is feasible but passes
   near a singularity (large peak joint speed).
4. peak joint speed of z* on exp 1 is >= 10x lower than exp 2's peak.

Joint speeds: T = 1 s minimum-jerk time law, |dq/ds| * max ds/dt (= 1.875 / T) on a 401-sample
path (the "bound" figure, used for the criterion); the timed figure |dq/ds(s(t))| * ds/dt(t) is
reported too.

Result of the 2026-12-13 run (about 420k random placements, 265 passing the claim-1/2/3 screen):
claims 1-3 hold at pos [-0.0218, 0.0328, 0.0095] m, rpy [68.4, 31.2, 179.6] deg (any lambda:
alpha only shifts q6, so z* and every joint speed except q6's do not depend on lambda);
claim 4 was not reached by any placement found (best peak ratio 2.9). See the stage "report".

Usage (one process, numpy only):
    /work/venv/bin/python tools/rcm_search.py random  --n 40000 --seed 1 --out /tmp/rcm_random.json
    /work/venv/bin/python tools/rcm_search.py refine  --inp /tmp/rcm_random.json --out /tmp/rcm_refined.json
    /work/venv/bin/python tools/rcm_search.py report  --pos X Y Z --rpy R P Yw --lam L
    /work/venv/bin/python tools/rcm_search.py robust  --pos X Y Z --rpy R P Yw --lam L
"""

from __future__ import annotations

import argparse
import os
import json
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # one core: the machine is shared
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.grasp import GraspProblem  # noqa: E402
from app.grasp.cost import ROLL_TURNS, Branch, GraspCost  # noqa: E402
from app.grasp.problem import pose_matrix  # noqa: E402
from app.grasp.stitch import Stitch  # noqa: E402
from app.kinematics.se3 import make_transform, matrix_from_rpy  # noqa: E402
from app.models import load_scenario  # noqa: E402
from app.models.registry import load_needle  # noqa: E402
from app.optimiser.descent import projected_gradient_descent  # noqa: E402

ROLL = 3
Z_BAD = np.array([0.15, 0.0])
Z0 = np.array([0.0, 0.0])
Z_PAPER = np.array([0.0, -0.138])
T_STITCH = 1.0
PEAK_DSDT = 1.875 / T_STITCH

EXP1 = dict(p_i=[-0.08, -0.08, -0.106], p_e=[0.14, -0.08, -0.106], c=[0.03, -0.08, -0.105])
EXP2 = dict(p_i=[-0.08, -0.01, -0.106], p_e=[0.14, -0.01, -0.106], c=[0.03, -0.01, -0.105])
C1 = np.array(EXP1["c"])

BASE_SC = load_scenario("paper-exp1")
BASE = GraspProblem.from_scenario(BASE_SC)
NEEDLE = load_needle(BASE_SC.needle)
KIN, LIM, MAN = BASE.kin, BASE.limits, BASE.manifold
RANGE = LIM.upper - LIM.lower


# ---------------------------------------------------------------------------- building blocks
def rpy_from_matrix(R: np.ndarray) -> np.ndarray:
    """[roll, pitch, yaw] [deg] with R = Rz(yaw) Ry(pitch) Rx(roll)."""
    pitch = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    roll = np.arctan2(R[2, 1], R[2, 2])
    yaw = np.arctan2(R[1, 0], R[0, 0])
    return np.degrees([roll, pitch, yaw])


def T_world_base(pos, rpy_deg) -> np.ndarray:
    r, p, y = np.radians(rpy_deg)
    return make_transform(matrix_from_rpy(r, p, y), np.asarray(pos, float))


SAMPLES = int(os.environ.get("RCM_SAMPLES", "51"))  # the scenario's stitch sampling (paper-exp1.yaml: 51)


def make_cost(pos, rpy_deg, lam: float, exp: dict, samples: int | None = None) -> GraspCost:
    samples = samples or SAMPLES
    st = Stitch.semicircular(
        insertion_point=exp["p_i"], exit_point=exp["p_e"], tissue_normal=[0, 0, 1], needle=NEEDLE,
        T_world_base=T_world_base(pos, rpy_deg), n_samples=samples, centre=exp["c"], duration_s=T_STITCH,
    )
    return GraspCost(KIN, LIM, MAN, st, joint_limit_lambda=lam, manipulability_weight=1.0)


def scenario(pos, rpy_deg, lam: float, exp: dict, name: str):
    """The same placement as an in-memory scenario (the documented route), for the final check."""
    sc = BASE_SC
    stitch = sc.stitch.model_copy(update={"insertion_point_m": list(exp["p_i"]), "exit_point_m": list(exp["p_e"]), "centre_m": list(exp["c"])})
    pose = sc.rcm_pose_world.model_copy(update={"position_m": [float(v) for v in pos], "rpy_deg": [float(v) for v in rpy_deg]})
    cost = sc.cost.model_copy(update={"joint_limit_lambda": float(lam)})
    return sc.model_copy(update={"name": name, "stitch": stitch, "rcm_pose_world": pose, "cost": cost})


def branch_report(cost: GraspCost, z) -> list[dict]:
    """Per IK branch (jaw flip x roll turn): starts inside?, first failing sample and what fails
    (joints outside their limits at that sample, from the public per-branch trajectory)."""
    N = cost.stitch.n_samples
    out = []
    for f in (False, True):
        for turns in ROLL_TURNS:
            tr = cost.trajectory(np.asarray(z, float), Branch(f, turns))
            fs = int(tr.fail_sample)
            rec = {"flip": f, "turns": turns, "starts_inside": bool(tr.starts_inside), "fail_sample": fs, "reason": tr.reason}
            if fs < N:
                rec["s"] = float(cost.stitch.s[fs])
                qk = tr.q[fs]
                rec["reach"] = bool(np.all(np.isfinite(qk)))
                rec["jump"] = "jumps" in (tr.reason or "")
                rec["singular"] = "singular" in (tr.reason or "")
                bad = (qk <= LIM.lower) | (qk >= LIM.upper)
                rec["limit_joints"] = [int(j) for j in np.flatnonzero(bad)]
                rec["value"] = [float(qk[j]) for j in np.flatnonzero(bad)]
            out.append(rec)
    return out


def roll_failure(branches: list[dict]) -> tuple[bool, bool, int]:
    """(every starting branch fails first on roll alone at s > 0, at least one does, #starting)."""
    start = [b for b in branches if b["starts_inside"]]

    def roll_only(b):
        return (b["fail_sample"] > 0 and b.get("reach", True) and not b.get("jump", False)
                and not b.get("singular", False) and b.get("limit_joints") == [ROLL])
    n_ok = sum(roll_only(b) for b in start)
    return (len(start) > 0 and n_ok == len(start)), n_ok > 0, len(start)


def peak_speeds(q: np.ndarray, s: np.ndarray) -> dict:
    """Peak |dq/dt| per joint: bound (|dq/ds| max * 1.875/T) and timed (min-jerk law)."""
    dqds = np.gradient(q, s, axis=0)
    bound = np.max(np.abs(dqds), axis=0) * PEAK_DSDT
    tau = np.linspace(0.0, 1.0, 4001)
    s_t = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    sdot = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T_STITCH
    timed = np.array([np.max(np.abs(np.interp(s_t, s, dqds[:, j]) * sdot)) for j in range(6)])
    imax = int(np.argmax(np.abs(dqds[:, [0, 1, 3, 4, 5]]).max(axis=1)))
    return {"bound": bound, "timed": timed, "s_at_peak": float(s[imax])}


def revolute_peak(v: np.ndarray) -> tuple[float, int]:
    rev = [0, 1, 3, 4, 5]
    j = rev[int(np.argmax(v[rev]))]
    return float(v[j]), j


def clearance(q: np.ndarray) -> np.ndarray:
    """Per joint, min distance to either limit along the path, as a fraction of the range."""
    return np.min(np.minimum(q - LIM.lower, LIM.upper - q), axis=0) / RANGE


# ---------------------------------------------------------------------------- evaluation
def quick(pos, rpy) -> dict | None:
    """Cheap screen: claim 1 (picked branch) and z0 feasible on exp 1, a grasp feasible on exp 2."""
    c1 = make_cost(pos, rpy, 1.0, EXP1)
    b = c1.evaluate(np.stack((Z_BAD, Z0)))
    if b.feasible[0] or not b.feasible[1]:
        return None
    kind, joint, sample, starts_inside, _ = (int(v) for v in b.fail[0])
    if not (joint == ROLL and kind in (3, 4) and sample > 0 and starts_inside):
        return None
    c2 = make_cost(pos, rpy, 1.0, EXP2)
    b2 = c2.evaluate(np.stack((Z_BAD, Z0)))
    if not (b2.feasible[0] or b2.feasible[1]):
        return None
    return {"exp2_grasp": "0.15" if b2.feasible[0] else "0"}


def full(pos, rpy, lam, fine: int = 401, descent: bool = True) -> dict:
    """All the numbers for one placement; 'ok' says whether claims 1-4 hold."""
    res: dict = {"pos": [float(v) for v in pos], "rpy": [float(v) for v in rpy], "lam": float(lam)}
    res["rcm_to_centre_m"] = float(np.linalg.norm(np.asarray(pos) - C1))
    c1 = make_cost(pos, rpy, lam, EXP1)
    c2 = make_cost(pos, rpy, lam, EXP2)
    c1f = make_cost(pos, rpy, lam, EXP1, fine)
    c2f = make_cost(pos, rpy, lam, EXP2, fine)
    # claim 1
    br = branch_report(c1, Z_BAD)
    b1 = c1.evaluate(Z_BAD)
    all_roll, any_roll, n_start = roll_failure(br)
    kind, joint, sample, starts_inside, _ = (int(v) for v in b1.fail[0])
    picked_roll = (not b1.feasible[0]) and joint == ROLL and kind in (3, 4) and sample > 0 and bool(starts_inside)
    res["c1"] = {"feasible": bool(b1.feasible[0]), "reason": b1.reason(0), "picked_roll": picked_roll,
                 "all_roll": all_roll, "n_start": n_start, "branches": br}
    brf = branch_report(c1f, Z_BAD)
    res["c1"]["fine_all_roll"], res["c1"]["fine_any_roll"], _ = roll_failure(brf)
    res["c1"]["fine_reason"] = c1f.evaluate(Z_BAD).reason(0)
    # claim 2
    b0 = c1.evaluate(Z0, grad=True)
    res["H_z0"] = float(b0.H[0])
    ok = picked_roll and bool(b0.feasible[0])
    if ok and descent:
        r = projected_gradient_descent(c1, Z0)
        zs = np.asarray(r.z, float)
        res["desc"] = {"z": zs.tolist(), "H": float(r.H), "converged": bool(r.converged), "iterations": int(r.iterations),
                       "stop": r.stop_reason, "branch": None if r.branch is None else r.branch.as_dict()}
        tr = c1f.trajectory(zs)
        res["zs_fine_feasible"] = bool(tr.feasible)
        res["zs_clear"] = clearance(tr.q).tolist()
        res["zs_q3"] = [float(tr.q[:, 2].min()), float(tr.q[:, 2].max())]
        sp = peak_speeds(tr.q, c1f.stitch.s)
        res["zs_speed_bound"] = sp["bound"].tolist()
        res["zs_speed_timed"] = sp["timed"].tolist()
        res["zs_dist_paper"] = float(np.linalg.norm(zs - Z_PAPER))
        ok = ok and r.converged and np.isfinite(r.H) and tr.feasible
        tr0 = c1f.trajectory(Z0)
        res["z0_q3"] = [float(tr0.q[:, 2].min()), float(tr0.q[:, 2].max())]
        res["z0_speed_bound"] = peak_speeds(tr0.q, c1f.stitch.s)["bound"].tolist()
    # claim 3
    b2 = c2.evaluate(np.stack((Z_BAD, Z0)))
    res["exp2_feasible"] = {"0.15": bool(b2.feasible[0]), "0": bool(b2.feasible[1])}
    res["exp2_reason"] = {"0.15": b2.reason(0), "0": b2.reason(1)}
    res["exp2_H"] = {"0.15": float(b2.H[0]), "0": float(b2.H[1])}
    g = 0 if b2.feasible[0] else (1 if b2.feasible[1] else None)
    if g is not None:
        zg = Z_BAD if g == 0 else Z0
        res["exp2_grasp"] = zg.tolist()
        tr2 = c2f.trajectory(zg)
        res["exp2_fine_feasible"] = bool(tr2.feasible)
        sp2 = peak_speeds(tr2.q, c2f.stitch.s)
        res["exp2_speed_bound"] = sp2["bound"].tolist()
        res["exp2_speed_timed"] = sp2["timed"].tolist()
        res["exp2_s_at_peak"] = sp2["s_at_peak"]
        res["exp2_q3"] = [float(tr2.q[:, 2].min()), float(tr2.q[:, 2].max())]
        res["exp2_clear"] = clearance(tr2.q).tolist()
        res["exp2_q5_absmax_deg"] = float(np.degrees(np.abs(tr2.q[:, 4]).max()))
    else:
        ok = False
    if ok and "zs_speed_bound" in res:
        p2, j2 = revolute_peak(np.array(res["exp2_speed_bound"]))
        ps, js = revolute_peak(np.array(res["zs_speed_bound"]))
        p2t, _ = revolute_peak(np.array(res["exp2_speed_timed"]))
        pst, _ = revolute_peak(np.array(res["zs_speed_timed"]))
        res["ratio"] = p2 / ps
        res["ratio_timed"] = p2t / pst
        res["exp2_peak"] = [p2, j2 + 1]
        res["zs_peak"] = [ps, js + 1]
        res["zs_min_clear"] = float(min(res["zs_clear"]))
        ok = ok and res["exp2_fine_feasible"]
    else:
        ok = False
    res["ok"] = bool(ok)
    return res


def score(res: dict) -> float:
    """Lower is better. Infeasible claims are heavily penalised; then ratio, z* near the paper,
    clearance of z*'s path, all-branches roll failure, a plausible distance."""
    if not res.get("picked_roll", res.get("c1", {}).get("picked_roll")):
        return 1e3
    if not np.isfinite(res.get("H_z0", np.inf)):
        return 900.0
    if "ratio" not in res:
        return 800.0
    sc = 0.0
    sc += 10.0 * max(0.0, np.log(15.0 / res["ratio"]))  # want ratio >= 15 (margin over 10)
    sc += 10.0 * max(0.0, np.log(15.0 / res["ratio_timed"]))
    sc += 5.0 * res["zs_dist_paper"]
    sc += 20.0 * max(0.0, 0.10 - res["zs_min_clear"])  # z* path at least 10 % of each range from limits
    sc += 0.0 if res["c1"]["all_roll"] else 2.0
    sc += 0.0 if res["c1"]["fine_all_roll"] else 1.0
    sc += 0.0 if res["exp2_feasible"]["0.15"] else 1.0
    d = res["rcm_to_centre_m"]
    sc += 20.0 * max(0.0, 0.10 - d) + 20.0 * max(0.0, d - 0.25)
    sc += 0.0 if res["desc"]["converged"] else 3.0
    return float(sc)


# ---------------------------------------------------------------------------- search stages
def random_orientation(rng, pos) -> np.ndarray:
    """Half the time the base -z axis aims near the needle centre (within ~40 deg), else uniform."""
    if rng.random() < 0.7:
        d = C1 - pos
        d /= np.linalg.norm(d)
        d = d + rng.normal(scale=0.35, size=3)
        d /= np.linalg.norm(d)
        zb = -d
        tmp = rng.normal(size=3)
        xb = tmp - tmp @ zb * zb
        xb /= np.linalg.norm(xb)
        yb = np.cross(zb, xb)
        R = np.stack((xb, yb, zb), axis=1)
    else:
        qv = rng.normal(size=4)
        qv /= np.linalg.norm(qv)
        w, x, y, z = qv
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    return rpy_from_matrix(R)


def random_stage(n: int, seed: int, out: Path, budget_s: float) -> None:
    rng = np.random.default_rng(seed)
    t0 = time.time()
    passed = []
    n_tried = 0
    for n_tried in range(1, n + 1):
        if time.time() - t0 > budget_s:
            break
        # At alpha = 0 the tool approaches along the needle-plane normal x_n = -y (world), so the
        # RCM sits on the +y side of the needle; offsets within ~0.35 m of the centre.
        pos = C1 + np.array([rng.uniform(-0.15, 0.15), rng.uniform(0.0, 0.28), rng.uniform(-0.08, 0.22)])
        rpy = random_orientation(rng, pos)
        q = quick(pos, rpy)
        if q is None:
            continue
        lam = float(10 ** rng.uniform(-2, 1))
        res = full(pos, rpy, lam)
        res["score"] = score(res)
        passed.append(res)
        if len(passed) % 20 == 0:
            best = min(passed, key=lambda r: r["score"])
            print(f"[{time.time() - t0:6.0f}s] tried {n_tried}, screened {len(passed)}, ok {sum(r['ok'] for r in passed)}, best score {best['score']:.3f}", flush=True)
    passed.sort(key=lambda r: r["score"])
    print(f"tried {n_tried}, screened {len(passed)}, ok {sum(r['ok'] for r in passed)} in {time.time() - t0:.0f}s")
    out.write_text(json.dumps(passed, default=float))


def refine_stage(inp: Path, out: Path, top: int, iters: int, budget_s: float, seed: int) -> None:
    """Stochastic hill climbing from the best random candidates in (pos, rpy, log lambda)."""
    rng = np.random.default_rng(seed)
    cands = json.loads(inp.read_text())
    cands = sorted(cands, key=lambda r: r["score"])[:top]
    t0 = time.time()
    results = []
    for ci, c in enumerate(cands):
        x = np.concatenate((c["pos"], c["rpy"], [np.log10(c["lam"])]))
        best = c
        step = np.array([0.01] * 3 + [4.0] * 3 + [0.3])
        for it in range(iters):
            if time.time() - t0 > budget_s * (ci + 1) / len(cands):
                break
            xn = x + rng.normal(size=7) * step
            r = full(xn[:3], xn[3:6], 10 ** xn[6])
            r["score"] = score(r)
            if r["score"] < best["score"]:
                best, x = r, xn
            elif it % 15 == 14:
                step *= 0.7
        print(f"cand {ci}: {c['score']:.3f} -> {best['score']:.3f} ratio {best.get('ratio', 0):.1f} z* {best.get('desc', {}).get('z')}", flush=True)
        results.append(best)
    results.sort(key=lambda r: r["score"])
    out.write_text(json.dumps(results, default=float))


def robust_stage(pos, rpy, lam, n: int, seed: int, dpos: float, drpy: float) -> dict:
    """Fraction of nearby placements (uniform +-dpos per axis, +-drpy deg per angle) keeping claims 1-4."""
    rng = np.random.default_rng(seed)
    stats = {"ok": 0, "all_roll": 0, "ratio_ge10": 0, "n": n, "ratios": []}
    for _ in range(n):
        p = np.asarray(pos) + rng.uniform(-dpos, dpos, 3)
        a = np.asarray(rpy) + rng.uniform(-drpy, drpy, 3)
        r = full(p, a, lam)
        stats["ok"] += int(r["ok"] and r["ratio"] >= 10)
        stats["all_roll"] += int(r["c1"]["all_roll"])
        stats["ratio_ge10"] += int(r.get("ratio", 0) >= 10)
        stats["ratios"].append(round(r.get("ratio", 0.0), 1))
    return stats


def verify(pos, rpy, lam) -> dict:
    """The documented route: in-memory scenarios through GraspProblem.from_scenario."""
    out = {}
    for label, exp in (("exp1", EXP1), ("exp2", EXP2)):
        sc = scenario(pos, rpy, lam, exp, f"rcm-search-{label}")
        P = GraspProblem.from_scenario(sc)
        assert np.allclose(P.stitch.T_world_base, pose_matrix(sc.rcm_pose_world))
        b = P.cost.evaluate(np.stack((Z_BAD, Z0)), grad=True)
        out[label] = {"H": b.H.tolist(), "feasible": b.feasible.tolist(), "reason": [b.reason(0), b.reason(1)]}
        if label == "exp1":
            r = projected_gradient_descent(P.cost, P.z0)
            out[label]["descent"] = {"z": r.z.tolist(), "H0": r.H0, "H": r.H, "iterations": r.iterations, "converged": r.converged, "stop": r.stop_reason}
    return out


def exp_at_y(y: float) -> dict:
    """The paper's stitch moved to world y (exp 1: -0.08, exp 2: -0.01)."""
    return {k: [v[0], y, v[2]] for k, v in EXP1.items()}


def yscan_stage(inputs: list[Path], top: int, ys: np.ndarray, out: Path) -> None:
    """Fallback: for placements satisfying claims 1-2, the exp-2 stitch y that maximises the peak
    ratio while the exp-2 grasp stays feasible at the scenario sampling (and at 401 samples)."""
    cands = [r for p in inputs for r in json.loads(p.read_text()) if r.get("ok")]
    cands = sorted(cands, key=lambda r: r["score"])[:top]
    rows = []
    for ci, c in enumerate(cands):
        ps = c["zs_peak"][0]
        best = None
        for y in ys:
            exp = exp_at_y(float(y))
            c2 = make_cost(c["pos"], c["rpy"], c["lam"], exp)
            b2 = c2.evaluate(np.stack((Z_BAD, Z0)))
            for g, zg in ((0, Z_BAD), (1, Z0)):
                if not b2.feasible[g]:
                    continue
                c2f = make_cost(c["pos"], c["rpy"], c["lam"], exp, 401)
                tr = c2f.trajectory(zg)
                if not tr.feasible:
                    continue
                p2, j2 = revolute_peak(peak_speeds(tr.q, c2f.stitch.s)["bound"])
                if best is None or p2 > best["exp2_peak"]:
                    best = {"y": float(y), "grasp": zg.tolist(), "exp2_peak": p2, "joint": j2 + 1, "ratio": p2 / ps}
        rows.append({"cand": ci, "pos": c["pos"], "rpy": c["rpy"], "lam": c["lam"], "zs_peak": ps, "best": best})
        if best:
            print(f"cand {ci}: z* peak {ps:.2f}, best exp2 y {best['y']:+.3f} grasp {best['grasp']} peak {best['exp2_peak']:.1f} (joint {best['joint']}) ratio {best['ratio']:.1f}", flush=True)
    out.write_text(json.dumps(rows, default=float))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("stage", choices=["random", "refine", "report", "robust", "yscan"])
    ap.add_argument("--n", type=int, default=40000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--budget", type=float, default=900.0)
    ap.add_argument("--top", type=int, default=8)
    ap.add_argument("--iters", type=int, default=60)
    ap.add_argument("--inp", type=Path)
    ap.add_argument("--inputs", nargs="*", default=[])
    ap.add_argument("--out", type=Path)
    ap.add_argument("--pos", type=float, nargs=3)
    ap.add_argument("--rpy", type=float, nargs=3)
    ap.add_argument("--lam", type=float)
    ap.add_argument("--dpos", type=float, default=0.005)
    ap.add_argument("--drpy", type=float, default=2.0)
    a = ap.parse_args()
    np.set_printoptions(precision=4, suppress=True)
    if a.stage == "random":
        random_stage(a.n, a.seed, a.out, a.budget)
    elif a.stage == "refine":
        refine_stage(a.inp, a.out, a.top, a.iters, a.budget, a.seed)
    elif a.stage == "report":
        r = full(a.pos, a.rpy, a.lam)
        r["score"] = score(r)
        r["verify"] = verify(a.pos, a.rpy, a.lam)
        print(json.dumps(r, indent=1, default=float))
    elif a.stage == "yscan":
        yscan_stage([Path(p) for p in a.inputs], a.top, np.arange(-0.08, 0.1001, 0.0025), a.out)
    else:
        print(json.dumps(robust_stage(a.pos, a.rpy, a.lam, a.n, a.seed, a.dpos, a.drpy), default=float))


if __name__ == "__main__":
    main()
