"""1d: how the cost grows with the horizon ``N`` and with the number of flexible modes.

Horizon (``N_p = N_u = N``), on S2 with the ideal actuator: QP solve time of the own solver and of
DAQP native on the recorded QPs (the :mod:`benchmarks.qp` harness with those two solvers), the
controller's MPC-step and inner-only ``update()`` (:mod:`benchmarks.controller`) and the closed-loop
wall time per simulated second. The QP sizes are the recorded ones: ``n_vars`` from the recorded
``H``, ``row_counts`` the distinct row counts of the recorded ``A`` (branch-1 QPs of the fallback have
fewer rows) and ``n_rows`` the largest of them.

Modes (benchmark data extended, :func:`benchmarks.common.with_modes`), on S2: closed-loop wall time
per simulated second with the ideal actuator (RK4 at 10 ms) and with the dc_motor actuator (RK4 at
1 ms), the controller's inner-only and MPC-step ``update()``, and one RK4 step of the plant
(``Plant.advance``, dc_motor: the median over 3 timed calls of ``rk4_steps`` steps each, per step).
The mode sets are nested (each system's modes are the first ones of the next larger system).

Each series gets its log-log slope (least squares on ``log cost`` against ``log N``). The plot is a
PNG written by :func:`plot` (matplotlib, Agg backend).
"""

from __future__ import annotations

import numpy as np

from flexsat.sim import build_plant, simulate

from . import controller as ctl_bench
from . import qp as qp_bench
from .common import clock, s2_variant, with_modes

__all__ = ["run", "plot", "slope"]


def slope(xs, ys) -> float:
    """Least-squares slope of ``log y`` against ``log x`` (NaN with fewer than two finite points)."""
    x = np.asarray(xs, float)
    y = np.asarray(ys, float)
    ok = np.isfinite(y) & (y > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def _wall(scn, reps):
    simulate(s2_variant(actuator=scn.wheels.actuator, t_final=min(1.0, scn.sim.t_final), base=scn))  # warm-up
    walls = []
    completed = True
    for _ in range(reps):
        t0 = clock()
        res = simulate(scn)
        walls.append(clock() - t0)
        completed = completed and abs(res.t[-1] - scn.sim.t_final) < 1e-9
    return float(np.median(walls)), completed


def _rk4_step_us(scn, steps: int, reps: int = 3) -> float:
    """One RK4 step of ``scn``'s plant, us: the median over ``reps`` timed calls of ``steps`` steps each."""
    plant = build_plant(scn)
    x = plant.initial_state(scn.initial)
    tau = np.zeros(plant.n_wheels)
    plant.advance(0.0, x, scn.sim.dt, 10, tau)  # warm-up
    walls = []
    for _ in range(reps):
        t0 = clock()
        plant.advance(0.0, x, scn.sim.dt, steps, tau)
        walls.append(clock() - t0)
    return float(np.median(walls)) / steps * 1e6


def run(*, horizons=(5, 10, 20, 30, 40), modes=(3, 5, 10, 15, 20), t_final: float = 100.0, reps: int = 3,
        qp_reps: int = 3, rk4_steps: int = 20000) -> dict:
    """Benchmark 1d; returns a JSON-ready dict."""
    hz = []
    q = qp_bench.run(horizons=horizons, t_final=t_final, reps=qp_reps, solvers=("active_set", "daqp:native"))
    for N in horizons:
        scn = s2_variant(actuator="ideal", t_final=t_final, N=N)
        c = ctl_bench.run(scn=scn, reps=reps)
        wall, completed = _wall(scn, reps)
        qd = q["by_N"][str(N)]  # sizes as recorded: H.shape[0] and the row counts of the recorded A
        qs = qd["solvers"]
        hz.append({"N": N, "n_vars": int(qd["n_vars"]), "n_rows": int(max(qd["row_counts"])),
                   "row_counts": [int(m) for m in qd["row_counts"]],
                   "qp_own_us": qs["active_set"]["median_us"], "qp_daqp_native_us": qs["daqp:native"]["median_us"],
                   "qp_own_iterations": qs["active_set"]["iterations_median"],
                   "mpc_step_us": c["mpc_step"]["median_us"], "inner_only_us": c["inner_only"]["median_us"],
                   "wall_per_sim_s_us": wall / t_final * 1e6, "completed": completed})
    md = []
    for nm in modes:
        ideal = with_modes(s2_variant(actuator="ideal", t_final=t_final), nm)
        dc = with_modes(s2_variant(actuator="dc_motor", t_final=t_final), nm)
        c = ctl_bench.run(scn=ideal, reps=reps)
        w_i, ok_i = _wall(ideal, reps)
        w_d, ok_d = _wall(dc, reps)
        md.append({"n_modes": nm, "wall_ideal_per_sim_s_us": w_i / t_final * 1e6,
                   "wall_dc_motor_per_sim_s_us": w_d / t_final * 1e6, "inner_only_us": c["inner_only"]["median_us"],
                   "mpc_step_us": c["mpc_step"]["median_us"], "rk4_step_dc_motor_us": _rk4_step_us(dc, rk4_steps),
                   "completed": bool(ok_i and ok_d)})
    h_keys = ("qp_own_us", "qp_daqp_native_us", "mpc_step_us", "inner_only_us", "wall_per_sim_s_us")
    m_keys = ("wall_ideal_per_sim_s_us", "wall_dc_motor_per_sim_s_us", "inner_only_us", "mpc_step_us",
              "rk4_step_dc_motor_us")
    return {
        "t_final": t_final, "reps": reps,
        "horizon": hz, "modes": md,
        "slopes_horizon": {k: slope([r["N"] for r in hz], [r[k] for r in hz]) for k in h_keys},
        "slopes_modes": {k: slope([r["n_modes"] for r in md], [r[k] for r in md]) for k in m_keys},
    }


def plot(result: dict, path) -> None:
    """Log-log plot of :func:`run`'s series (two panels: horizon, modes) into ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.4), constrained_layout=True)
    hz = result["horizon"]
    N = [r["N"] for r in hz]
    labels_h = {"qp_own_us": "QP own (active_set)", "qp_daqp_native_us": "QP DAQP native",
                "mpc_step_us": "controller update with MPC", "inner_only_us": "controller inner update",
                "wall_per_sim_s_us": "closed loop per simulated s (ideal)"}
    for k, lab in labels_h.items():
        a1.loglog(N, [r[k] for r in hz], "o-", label=f"{lab} (slope {result['slopes_horizon'][k]:.2f})")
    a1.set_xlabel("horizon N (N_p = N_u)")
    a1.set_ylabel("time, us (median)")
    a1.set_title("S2, ideal actuator: cost against horizon")
    md = result["modes"]
    nm = [r["n_modes"] for r in md]
    labels_m = {"wall_ideal_per_sim_s_us": "closed loop per simulated s (ideal, 10 ms)",
                "wall_dc_motor_per_sim_s_us": "closed loop per simulated s (dc_motor, 1 ms)",
                "mpc_step_us": "controller update with MPC", "inner_only_us": "controller inner update",
                "rk4_step_dc_motor_us": "plant RK4 step (dc_motor)"}
    for k, lab in labels_m.items():
        a2.loglog(nm, [r[k] for r in md], "s-", label=f"{lab} (slope {result['slopes_modes'][k]:.2f})")
    a2.set_xlabel("number of flexible modes")
    a2.set_title("S2, N = 10: cost against modes")
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    for a, ticks in ((a1, N), (a2, nm)):
        a.set_xticks(ticks)
        a.xaxis.set_major_formatter(ScalarFormatter())
        a.xaxis.set_minor_formatter(NullFormatter())
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=7)
    fig.savefig(path, dpi=120)
    plt.close(fig)
