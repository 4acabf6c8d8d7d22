"""1b: the hybrid controller's ``update()``: steps with an MPC step and inner-only steps.

The measurements of a closed-loop S2 run (ideal actuator, RK4 at 10 ms) are recorded once
(:class:`benchmarks.common.MeasurementRecorder`); each repetition builds a fresh controller from
the scenario, resets it with the first measurement and replays the recorded calls in order, timing
every ``update(t, meas)``. The controller is deterministic, so every repetition does the same work
(same QPs, same warm starts). A call's time is the median over repetitions; reported are the median
and 95th percentile over the calls that ran an MPC step (FBL + QP assembly + QP solve + fallback
chain + ESO) and over the inner-only calls (FBL + allocation + ESO). The QP solver's own time inside
the MPC steps (``MPCRecord.solve_time``) is reported alongside.

The same replay on ``S2_shaped`` (S2 tracking its planned, shaped slew: the measurements carry the
reference and the tracking error, the controller runs the feed-forward terms) gives the step cost with
guidance (``"tracking"``).
"""

from __future__ import annotations

import numpy as np

from flexsat.config import load_builtin
from flexsat.sim import build_controller, simulate

from .common import MeasurementRecorder, clock, s2_variant, stats_us

__all__ = ["record_measurements", "replay", "run"]


def record_measurements(scn):
    """``(reset_args, calls)`` of a closed-loop run of ``scn`` with its default controller."""
    rec = MeasurementRecorder(build_controller(scn))
    simulate(scn, controller=rec)
    return rec.reset_args, rec.calls


def replay(scn, reset_args, calls, reps: int):
    """Times ``(reps, n_calls)`` of ``update`` and the MPC mask, the QP solve times of the last repetition."""
    T = np.empty((reps, len(calls)))
    mpc = np.zeros(len(calls), dtype=bool)
    solve = []
    for r in range(reps):
        ctrl = build_controller(scn)
        ctrl.reset(*reset_args)
        update = ctrl.update
        for i, (t, meas) in enumerate(calls):
            t0 = clock()
            out = update(t, meas)
            T[r, i] = clock() - t0
            if r == 0:
                mpc[i] = out.mpc is not None
            if r == reps - 1 and out.mpc is not None:
                solve.append(out.mpc.solve_time)
    return T, mpc, np.asarray(solve)


def _measure(scn, reps: int) -> dict:
    reset_args, calls = record_measurements(scn)
    T, mpc, solve = replay(scn, reset_args, calls, reps)
    per_call = np.median(T, axis=0)
    return {
        "N": int(scn.controller.N_u), "n_modes": int(scn.spacecraft.modes.n_modes), "t_final": scn.sim.t_final,
        "reps": reps, "n_calls": len(calls),
        "mpc_step": stats_us(per_call[mpc]),
        "inner_only": stats_us(per_call[~mpc]),
        "all_calls": stats_us(per_call),
        "qp_solve_in_mpc_step": stats_us(solve),
        "total_per_simulated_s_us": float(per_call.sum() / scn.sim.t_final * 1e6),
    }


def run(*, N: int = 10, t_final: float = 100.0, reps: int = 3, scn=None, tracking: bool = True) -> dict:
    """Benchmark 1b at horizon ``N`` (and, with ``tracking``, the same on ``S2_shaped``); a JSON-ready dict."""
    scn = scn if scn is not None else s2_variant(actuator="ideal", t_final=t_final, N=N)
    out = _measure(scn, reps)
    if tracking:
        trk = s2_variant(actuator="ideal", t_final=t_final, N=N, base=load_builtin("S2_shaped"))
        out["tracking"] = dict(_measure(trk, reps), scenario="S2_shaped", reference=trk.reference.kind)
    return out
