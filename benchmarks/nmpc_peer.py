"""The nmpc-fov OCP solved by gmt-mpc and by do-mpc (the peer), on the same states, in the same run.

    pip install -e '.[peer]'
    python benchmarks/nmpc_peer.py [--horizon 2s] [--steps 60] [--tol 1e-8]

The OCP (gmt_mpc/nmpc/ocp.py) is written a second time as a do-mpc model: a discrete-time model with
states ``r, v, i`` (relative position, velocity, error integrals), inputs ``u = [f, phi, theta]``, the
target-acceleration estimate, yaw and preferred height as time-varying parameters; the same exact
zero-order-hold update; the cost as do-mpc's stage term ``l(x_k, u_k)`` on the *next* state (so that it
weighs ``x_1 ... x_P`` as ours does, with no terminal term); the footprint as do-mpc soft nonlinear
constraints (a slack per stage and row, linear penalty ``penalty_term_cons`` = our ``rho``), also on the
next state. Ours shares one slack between the two sides of each axis: the two agree whenever the footprint
has room (``h tan(fov/2) > margin``), as on every state here. do-mpc solves with IPOPT (MUMPS) at the same
tolerance as ours.

The states are a closed loop of the prediction model itself (the plant is the OCP's model, driven by our
first input; do-mpc is asked at the same states): the vehicle starts low and off-centre under a target that
accelerates in bursts, so that the constraint binds for part of the run. Printed: per-step solve times
(median, p99) of each solver, the same-run ratio to do-mpc's median, and the largest first-input difference
where both converged.
"""

from __future__ import annotations

import argparse
import math
import time
import warnings

import numpy as np

from gmt_mpc import build
from gmt_mpc.nmpc import Outcome
from gmt_mpc.nmpc.ocp import FovOCP, acceleration
from gmt_mpc.nmpc.solver import NMPCSolver
from gmt_mpc.nmpc.vehicle import build_ocp


def dompc_controller(ocp: FovOCP, sc: object, tol: float) -> object:
    """The same OCP as a do-mpc MPC (module docstring)."""
    import casadi as ca
    import do_mpc

    nm = sc.nmpc  # type: ignore[attr-defined]
    Ts, P, g = ocp.Ts, ocp.P, ocp.g
    model = do_mpc.model.Model("discrete")
    for name, size in (("r", 3), ("v", 3), ("i", 3)):
        model.set_variable("_x", name, (size, 1))
    model.set_variable("_u", "u", (3, 1))
    for name, size in (("a_mt", 3), ("psi", 1), ("h", 1)):
        model.set_variable("_tvp", name, (size, 1))

    def next_state(m: object) -> tuple:
        """``(r, v, i)`` at k + 1 and ``e_a``: the OCP's exact update, from the model's symbols."""
        x, u, tvp = m.x, m.u, m.tvp  # type: ignore[attr-defined]
        r, v, i, psi, h = x["r"], x["v"], x["i"], tvp["psi"], tvp["h"]
        e_a = acceleration(u["u"], psi, g) - tvp["a_mt"]
        off = ca.vertcat(0, 0, h)
        return (r + Ts * v + Ts**2 / 2 * e_a, v + Ts * e_a, i + Ts * (r - off) + Ts**2 / 2 * v + Ts**3 / 6 * e_a,
                e_a, off, psi)

    r1, v1, i1, e_a, off, _ = next_state(model)
    model.set_rhs("r", r1)
    model.set_rhs("v", v1)
    model.set_rhs("i", i1)
    e1 = r1 - off
    q, qz = nm.Q, nm.Q_z
    stage = (q[0] * (e1[0] ** 2 + e1[1] ** 2) + q[1] * (v1[0] ** 2 + v1[1] ** 2) + q[2] * (i1[0] ** 2 + i1[1] ** 2)
             + qz[0] * e1[2] ** 2 + qz[1] * v1[2] ** 2 + qz[2] * i1[2] ** 2 + nm.R * ca.sumsqr(e_a))
    model.set_expression("stage", stage)
    model.setup()
    r1, _, _, _, _, psi = next_state(model)
    c, s = ca.cos(psi), ca.sin(psi)
    xb, yb = c * r1[0] + s * r1[1], -s * r1[0] + c * r1[1]
    (tan_x, tan_y), (mx, my) = ocp.tan_half, ocp.margins
    mpc = do_mpc.controller.MPC(model)
    mpc.settings.n_horizon = P
    mpc.settings.t_step = Ts
    mpc.settings.store_full_solution = False
    mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0, "ipopt.tol": tol}
    mpc.set_objective(lterm=model.aux["stage"], mterm=ca.DM(0))
    mpc.set_rterm(u=0.0)
    for name, expr in (("xp", xb - (r1[2] * tan_x - mx)), ("xm", -xb - (r1[2] * tan_x - mx)),
                       ("yp", yb - (r1[2] * tan_y - my)), ("ym", -yb - (r1[2] * tan_y - my))):
        mpc.set_nl_cons(name, expr, ub=0.0, soft_constraint=True, penalty_term_cons=nm.slack_penalty)
    lo, hi = ocp.limits.lower(), ocp.limits.upper()
    mpc.bounds["lower", "_u", "u"] = np.array(lo).reshape(3, 1)
    mpc.bounds["upper", "_u", "u"] = np.array(hi).reshape(3, 1)
    tvp = mpc.get_tvp_template()
    mpc.current = np.zeros(5)  # type: ignore[attr-defined]

    def tvp_fun(_t: float) -> object:
        for k in range(P + 1):
            tvp["_tvp", k, "a_mt"] = mpc.current[:3].reshape(3, 1)  # type: ignore[attr-defined]
            tvp["_tvp", k, "psi"] = mpc.current[3]  # type: ignore[attr-defined]
            tvp["_tvp", k, "h"] = mpc.current[4]  # type: ignore[attr-defined]
        return tvp

    mpc.set_tvp_fun(tvp_fun)
    mpc.setup()
    return mpc


def target_accel(t: float) -> np.ndarray:
    """Bursts of 2 m/s^2 per axis (about 0.8 of the tilt authority at the default limits)."""
    phase = t % 8.0
    a = 2.0 if 1.0 <= phase < 3.0 else (-2.0 if 5.0 <= phase < 7.0 else 0.0)
    return np.array([a, -0.5 * a, 0.0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--horizon", default="2s")
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--tol", type=float, default=1e-8)
    ap.add_argument("--solvers", default="sqpmethod:qpoases,sqpmethod:qrqp,ipopt")
    args = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        horizon = f'"{args.horizon}"' if args.horizon.endswith("s") else args.horizon
        sc = build.load("paper-nominal", ['vehicles=["nmpc-fov"]', f"nmpc.horizon={horizon}"])
    ocp = build_ocp(sc)
    ours = {name: NMPCSolver(ocp, name, {}, math.inf, sc.nmpc.max_iter, args.tol) for name in args.solvers.split(",")}
    peer = dompc_controller(ocp, sc, args.tol)
    h_pref = 0.9
    state = np.array([0.6, -0.4, 1.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # r, v, i
    times: dict[str, list[float]] = {name: [] for name in [*ours, "do-mpc"]}
    diffs: dict[str, list[float]] = {name: [] for name in ours}
    active = 0
    first = next(iter(ours))
    for k in range(args.steps):
        a_mt = target_accel(k * ocp.Ts)
        p = np.concatenate([state, a_mt, [0.0, h_pref]])
        moves = {name: s.step(p) for name, s in ours.items()}
        peer.current = np.array([*a_mt, 0.0, h_pref])  # type: ignore[attr-defined]
        t0 = time.perf_counter()
        u_peer = np.array(peer.make_step(state.reshape(-1, 1))).ravel()  # type: ignore[attr-defined]
        times["do-mpc"].append((time.perf_counter() - t0) * 1e6)
        peer_ok = bool(peer.solver_stats["success"])  # type: ignore[attr-defined]
        for name, m in moves.items():
            times[name].append(m.solve_us)
            if peer_ok and m.outcome == Outcome.OK:
                diffs[name].append(float(np.max(np.abs(m.u - u_peer))))
        _, margin, _ = ocp.predict(ours[first].last_x, p)
        active += int(np.min(np.array(margin)) < 1e-3)
        e_a = np.array(ocp.predict(ocp.guess(np.tile(moves[first].u, (ocp.P, 1))), p)[2])[:, 0]
        r, v, i = state[0:3], state[3:6], state[6:9]
        off = np.array([0.0, 0.0, h_pref])
        Ts = ocp.Ts
        state = np.concatenate([r + Ts * v + Ts**2 / 2 * e_a, v + Ts * e_a,
                                i + Ts * (r - off) + Ts**2 / 2 * v + Ts**3 / 6 * e_a])
    peer_med = float(np.median(times["do-mpc"]))
    print(f"horizon {ocp.P} steps ({ocp.P * ocp.Ts:g} s), {args.steps} states, tolerance {args.tol:g}; "
          f"the footprint constraint is active on {active} of them")
    print("| solver | median us | p99 us | do-mpc median / this median | max |u - u_do-mpc| (both converged) |")
    print("|---|---|---|---|---|")
    for name, ts in times.items():
        ratio = peer_med / float(np.median(ts))
        d = f"{max(diffs[name]):.2e} ({len(diffs[name])} states)" if diffs.get(name) else "-"
        print(f"| {name} | {np.median(ts):.0f} | {np.percentile(ts, 99):.0f} | {ratio:.2f} | {d} |")


if __name__ == "__main__":
    main()
