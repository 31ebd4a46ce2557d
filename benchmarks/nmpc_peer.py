"""The nmpc-fov OCP's solvers against each other and against do-mpc (the peer), on the same states, same run.

    pip install -e '.[peer]'
    python benchmarks/nmpc_peer.py [--horizon 2s] [--steps 80] [--tol 1e-8] [--solvers ipopt,sqp-rti:qpoases,...]

A solver name may end in ``+jit`` (the NLP's functions as cached C code, ``nmpc.jit``), ``+tuned`` (IPOPT
options :data:`TUNED`), ``+mehrotra`` and ``+mumps0`` (:data:`IPOPT_SUFFIXES`); do-mpc runs twice, with its
defaults and with the same :data:`TUNED` options (``do-mpc+tuned``), so that a ratio is not an option do-mpc
could have had too.

The OCP (gmt_mpc/nmpc/ocp.py) is written a second time as a do-mpc model: a discrete-time model with
states ``r, v, i`` (relative position, velocity, error integrals) as decision variables (do-mpc's multiple
shooting), the yaw-frame thrust vector ``w`` as its input, the target-acceleration estimate, yaw and
preferred height as time-varying parameters; the same exact zero-order-hold update, written from the
model's symbols (not from our condensed matrices); the cost as do-mpc's stage term ``l(x_k, u_k)`` on the
*next* state (so that it weighs ``x_1 ... x_P`` as ours does, with no terminal term); the footprint as
do-mpc soft nonlinear constraints (a slack per stage and row, linear penalty ``penalty_term_cons`` = our
``rho``), also on the next state; the tilt and thrust limits as hard nonlinear constraints, ``w_z >= f_min``
as a bound. Ours shares one slack between the two sides of each axis and adds ``1e-4 s^2 / 2``:
the two agree whenever the footprint has room (``h tan(fov/2) > margin``), as on every state here. do-mpc
solves with IPOPT (MUMPS), given the same ``--tol`` as ours. The same number is not the same test: IPOPT
bounds its scaled, multiplier-normalised optimality error, ``sqpmethod`` the unscaled primal and dual
infeasibility (docs/nmpc.md, round five); so each answer is also compared with ``u*``, the first input of
IPOPT on the unscaled problem at ``--tight-tol`` (not timed): that distance is the common measure.

The states are a closed loop of the prediction model itself, driven by the reference (IPOPT, fully
converged: ``max_iter`` 200); every solver, and do-mpc, is asked at the same states, each warm-started from
its own previous answer: the vehicle starts low and off-centre under a target that accelerates in bursts, so
that the camera constraint and the thrust limit bind for part of the run. Printed, per solver: solve time
per step (median, p95, p99), iterations (median, max), failures, the first-input difference (max and median
over the states) from the reference, from do-mpc and from ``u*`` where both succeeded, the same-run ratio of
each do-mpc run's median to this solver's, twice: ``make_step`` (what a do-mpc user calls, with its ~5 ms
of Python: the goal's measure, the time a controller step costs) and its IPOPT call alone (do-mpc's nlpsol
call, timed by :class:`TimedCall` around it: the floor any do-mpc user pays); and the load (``uptime``) before
and after.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import time
import warnings

import numpy as np

from gmt_mpc import build
from gmt_mpc.errors import GmtMpcError
from gmt_mpc.nmpc import Outcome
from gmt_mpc.nmpc.ocp import FovOCP, inputs_of
from gmt_mpc.nmpc.solver import NMPCSolver
from gmt_mpc.nmpc.vehicle import build_ocp


def dompc_controller(ocp: FovOCP, sc: object, tol: float, ipopt: dict | None = None) -> object:
    """The same OCP as a do-mpc MPC (module docstring); ``ipopt``: further IPOPT options."""
    import casadi as ca
    import do_mpc

    nm = sc.nmpc  # type: ignore[attr-defined]
    Ts, P, g, lim = ocp.Ts, ocp.P, ocp.g, ocp.limits
    model = do_mpc.model.Model("discrete")
    for name, size in (("r", 3), ("v", 3), ("i", 3)):
        model.set_variable("_x", name, (size, 1))
    model.set_variable("_u", "w", (3, 1))
    for name, size in (("a_mt", 3), ("psi", 1), ("h", 1)):
        model.set_variable("_tvp", name, (size, 1))

    def next_state(m: object) -> tuple:
        """``(r, v, i)`` at k + 1 (world frame), ``e_a``, the height offset and the yaw, from the model's symbols."""
        x, u, tvp = m.x, m.u, m.tvp  # type: ignore[attr-defined]
        r, v, i, psi, h, w = x["r"], x["v"], x["i"], tvp["psi"], tvp["h"], u["w"]
        c, s = ca.cos(psi), ca.sin(psi)
        e_a = ca.vertcat(c * w[0] - s * w[1], s * w[0] + c * w[1], w[2] - g) - tvp["a_mt"]  # eq. (6)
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
    mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0, "ipopt.tol": tol,
                                "ipopt.max_iter": 200, **{f"ipopt.{k}": v for k, v in (ipopt or {}).items()}}
    mpc.set_objective(lterm=model.aux["stage"], mterm=ca.DM(0))
    mpc.set_rterm(w=0.0)
    for name, expr in (("xp", xb - (r1[2] * tan_x - mx)), ("xm", -xb - (r1[2] * tan_x - mx)),
                       ("yp", yb - (r1[2] * tan_y - my)), ("ym", -yb - (r1[2] * tan_y - my))):
        mpc.set_nl_cons(name, expr, ub=0.0, soft_constraint=True, penalty_term_cons=nm.slack_penalty)
    w = model.u["w"]
    t_phi, t_theta = math.tan(lim.phi_max), math.tan(lim.theta_max)
    for name, expr in (("px", w[0] - t_theta * w[2]), ("mx", -w[0] - t_theta * w[2]),
                       ("py", w[1] - t_phi * ca.sqrt(w[0] ** 2 + w[2] ** 2)),
                       ("my", -w[1] - t_phi * ca.sqrt(w[0] ** 2 + w[2] ** 2)),
                       ("thrust", ca.sqrt(ca.sumsqr(w)) - lim.f_max)):
        mpc.set_nl_cons(name, expr, ub=0.0)
    lo, hi = lim.thrust_box()
    mpc.bounds["lower", "_u", "w"] = np.array(lo).reshape(3, 1)
    mpc.bounds["upper", "_u", "w"] = np.array(hi).reshape(3, 1)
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
    mpc.u0 = np.array(ocp.hover).reshape(3, 1)
    mpc.set_initial_guess()
    mpc.S = TimedCall(mpc.S)
    return mpc


class TimedCall:
    """do-mpc's nlpsol, with the wall time of its last call (``last_us``): the IPOPT call inside ``make_step``."""

    def __init__(self, solver: object) -> None:
        self.solver, self.last_us = solver, math.nan

    def __call__(self, **kwargs: object) -> object:
        t0 = time.perf_counter()
        out = self.solver(**kwargs)  # type: ignore[operator]
        self.last_us = (time.perf_counter() - t0) * 1e6
        return out

    def __getattr__(self, name: str) -> object:  # stats() and the rest, as the solver's
        return getattr(self.solver, name)


#: IPOPT options tried for speed (``<name>+tuned``), given to do-mpc's IPOPT too (``do-mpc+tuned``): no
#: gradient scaling (IPOPT's ``tol`` then applies to the unscaled problem, whose objective gradient is up to
#: ``rho`` = 1e4: stricter, not looser) and the adaptive barrier update.
TUNED = {"nlp_scaling_method": "none", "mu_strategy": "adaptive"}


#: IPOPT option sets by suffix (``ipopt+mehrotra``, ...): :data:`TUNED`; Mehrotra's predictor-corrector, which
#: IPOPT recommends for LPs and convex QPs (it sets ``mu_oracle = "probing"``, the adaptive barrier update and an
#: affine corrector itself, and switches the line search off); MUMPS without its scaling and permutation.
IPOPT_SUFFIXES = {"tuned": TUNED, "mehrotra": {"mehrotra_algorithm": "yes"},
                  "mumps0": {"mumps_scaling": 0, "mumps_permuting_scaling": 0}}


def variant(name: str) -> dict:
    """The settings of a solver name with the benchmark's suffixes: ``+jit`` (cached C code of the NLP's
    functions, ``nmpc.jit``) and those of :data:`IPOPT_SUFFIXES` (IPOPT only), merged in order."""
    opts = {k: v for suffix in name.split("+")[1:] for k, v in IPOPT_SUFFIXES.get(suffix, {}).items()}
    return {"ipopt": opts} if opts else {}


def target_accel(t: float) -> np.ndarray:
    """Bursts of 2 m/s^2 per axis (about 0.8 of the tilt authority at the default limits)."""
    phase = t % 8.0
    a = 2.0 if 1.0 <= phase < 3.0 else (-2.0 if 5.0 <= phase < 7.0 else 0.0)
    return np.array([a, -0.5 * a, 0.0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--horizon", default="2s")
    ap.add_argument("--steps", type=int, default=80)
    ap.add_argument("--tol", type=float, default=1e-8)
    ap.add_argument("--solvers", default="ipopt+jit,ipopt+jit+tuned,ipopt+jit+tuned+mumps0,sqpmethod:qpoases,"
                                         "sqpmethod:piqp,"
                                         "sqp-rti:qpoases,sqp-rti:daqp,sqp-rti:osqp,sqp-rti:piqp")
    ap.add_argument("--no-peer", action="store_true", help="skip do-mpc")
    ap.add_argument("--peers", default="do-mpc,do-mpc+tuned,do-mpc+tuned+mumps0",
                    help="do-mpc runs, with the IPOPT options of their suffixes (IPOPT_SUFFIXES)")
    ap.add_argument("--h-pref", type=float, default=0.9,
                    help="the preferred height above the target, m: lower makes the footprint bind on more states")
    ap.add_argument("--tight-tol", type=float, default=1e-10,
                    help="tolerance of the accuracy reference u* (IPOPT, unscaled; not timed)")
    args = ap.parse_args()
    for flag, value in (("--h-pref", args.h_pref), ("--tol", args.tol), ("--tight-tol", args.tight_tol)):
        if not (math.isfinite(value) and value > 0):
            ap.error(f"{flag} ({value}) must be a finite number > 0")
    if args.steps < 1:
        ap.error(f"--steps ({args.steps}) must be >= 1")
    print("load before:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        horizon = f'"{args.horizon}"' if args.horizon.endswith("s") else args.horizon
        try:
            sc = build.load("paper-nominal", ['vehicles=["nmpc-fov"]', f"nmpc.horizon={horizon}"])
        except GmtMpcError as exc:
            ap.error(f"--horizon ({args.horizon!r}): {exc}")
    ocp = build_ocp(sc)
    names = ["ipopt", *(n for n in args.solvers.split(",") if n != "ipopt")]
    ours = {name: NMPCSolver(ocp, name.split("+")[0], variant(name), math.inf, 200, args.tol, jit="+jit" in name,
                             fallback=()) for name in names}
    # the accuracy reference u*: IPOPT on the unscaled problem, far tighter than --tol, no acceptable-level stop
    tight = NMPCSolver(ocp, "ipopt", {"ipopt": {"nlp_scaling_method": "none", "acceptable_tol": args.tight_tol}},
                       math.inf, 500, args.tight_tol, fallback=())
    peers = {} if args.no_peer else {name: dompc_controller(ocp, sc, args.tol, variant(name).get("ipopt"))
                                     for name in args.peers.split(",")}
    h_pref = args.h_pref
    state = np.array([0.6, -0.4, 1.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # r, v, i
    rows = [*ours, *peers]
    times: dict[str, list[float]] = {name: [] for name in rows}
    nlp_times: dict[str, list[float]] = {name: [] for name in peers}  #: do-mpc's IPOPT call alone
    iters: dict[str, list[int]] = {name: [] for name in rows}
    fails = dict.fromkeys(rows, 0)
    to_ref: dict[str, list[float]] = {name: [] for name in rows}
    to_peer: dict[str, list[float]] = {name: [] for name in rows}
    to_tight: dict[str, list[float]] = {name: [] for name in rows}
    tight_fails = 0
    active = thrust = 0
    for k in range(args.steps):
        a_mt = target_accel(k * ocp.Ts)
        psi = 0.3 * math.sin(0.05 * k)
        p = np.concatenate([state, a_mt, [psi, h_pref]])
        moves = {name: s.step(p) for name, s in ours.items()}
        ref = moves["ipopt"]
        star = tight.step(p)
        tight_fails += star.outcome != Outcome.OK
        u_peer, peer_ok = None, False
        for pname, peer in peers.items():
            peer.current = np.array([*a_mt, psi, h_pref])  # type: ignore[attr-defined]
            t0 = time.perf_counter()
            w_peer = np.array(peer.make_step(state.reshape(-1, 1))).ravel()  # type: ignore[attr-defined]
            times[pname].append((time.perf_counter() - t0) * 1e6)
            stats = peer.solver_stats  # type: ignore[attr-defined]
            nlp_times[pname].append(peer.S.last_us)  # type: ignore[attr-defined]
            ok = bool(stats["success"])
            iters[pname].append(int(stats["iter_count"]))
            fails[pname] += not ok
            u = inputs_of(w_peer)
            if ok and ref.outcome == Outcome.OK:
                to_ref[pname].append(float(np.max(np.abs(u - ref.u))))
            if ok and star.outcome == Outcome.OK:
                to_tight[pname].append(float(np.max(np.abs(u - star.u))))
            if pname == "do-mpc":
                u_peer, peer_ok = u, ok
            elif ok and peer_ok:
                to_peer[pname].append(float(np.max(np.abs(u - u_peer))))
        for name, m in moves.items():
            times[name].append(m.solve_us)
            iters[name].append(m.iterations)
            fails[name] += m.outcome != Outcome.OK
            if m.outcome == Outcome.OK and ref.outcome == Outcome.OK:
                to_ref[name].append(float(np.max(np.abs(m.u - ref.u))))
            if m.outcome == Outcome.OK and star.outcome == Outcome.OK:
                to_tight[name].append(float(np.max(np.abs(m.u - star.u))))
            if peer_ok and m.outcome == Outcome.OK:
                to_peer[name].append(float(np.max(np.abs(m.u - u_peer))))
        _, margin, e_a = ocp.predict(ours["ipopt"].last_x, p)
        active += int(np.min(np.array(margin)) < 1e-3)
        thrust += int(ref.u[0] > ocp.limits.f_max - 1e-6)
        e_a = np.array(e_a)[:, 0]  # the plant: the model, driven by the reference
        r, v, i = state[0:3], state[3:6], state[6:9]
        off = np.array([0.0, 0.0, h_pref])
        Ts = ocp.Ts
        state = np.concatenate([r + Ts * v + Ts**2 / 2 * e_a, v + Ts * e_a,
                                i + Ts * (r - off) + Ts**2 / 2 * v + Ts**3 / 6 * e_a])
    print(f"horizon {ocp.P} steps ({ocp.P * ocp.Ts:g} s), {args.steps} states, tolerance {args.tol:g}; the footprint "
          f"constraint binds on {active} of them, the thrust limit on {thrust}; u* (IPOPT, unscaled, tolerance "
          f"{args.tight_tol:g}) failed on {tight_fails}")
    med = {name: float(np.median(times[name])) for name in peers}
    med_nlp = {name: float(np.median(nlp_times[name])) for name in peers}
    for name in peers:
        print(f"{name}: make_step median {med[name]:.0f} us, of which its IPOPT call "
              f"{med_nlp[name]:.0f} us: {med[name] - med_nlp[name]:.0f} us of do-mpc's Python per step")
    print("| solver | median us | p95 us | p99 us | iterations median / max | failures | "
          "abs(u - u_ipopt) max / median (states) | abs(u - u_do-mpc) max / median | abs(u - u*) max / median | "
          + "".join(f"{name} make_step / this | " for name in peers)
          + "".join(f"{name} IPOPT call / this | " for name in peers).rstrip())
    print("|---" * (9 + 2 * len(peers)) + "|")
    for name in rows:
        ts = np.array(times[name])

        def worst(d: list[float]) -> str:
            return f"{max(d):.1e} / {np.median(d):.1e} ({len(d)})" if d else "-"

        print(f"| {name} | {np.median(ts):.0f} | {np.percentile(ts, 95):.0f} | {np.percentile(ts, 99):.0f} | "
              f"{np.median(iters[name]):.0f} / {max(iters[name])} | {fails[name]} | "
              f"{worst(to_ref[name]) if name != 'ipopt' else '(reference)'} | {worst(to_peer.get(name, []))} | "
              f"{worst(to_tight[name])} | "
              + "".join(f"{med[peer] / float(np.median(ts)):.1f} | " for peer in peers)
              + "".join(f"{med_nlp[peer] / float(np.median(ts)):.1f} | " for peer in peers).rstrip())
    print("load after:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())


if __name__ == "__main__":
    main()
