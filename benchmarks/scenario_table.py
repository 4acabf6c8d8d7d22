"""Closed-loop metrics of S0, S1 and S2 with and without the cascade ESO, beside the time-optimal bound.

``python -m benchmarks.scenario_table``: one 100 s run per row with each built-in's own settings
(DC-motor wheels, RK4 at 1 ms), printing settling (2 % and 0.1 deg bands), the per-axis bound, peak
torque and vibration, final error, final wheel momentum, the fraction of MPC steps per fallback branch
(docs/model.md §4.6) and the median QP iterations.
"""

from __future__ import annotations

from dataclasses import replace

from flexsat.config import load_builtin
from flexsat.metrics import compute_metrics
from flexsat.sim import simulate


def main() -> None:
    for name in ("S0", "S1", "S2"):
        for eso in (False, True):
            scn = load_builtin(name)
            scn = replace(scn, controller=replace(scn.controller, eso=eso))
            r = simulate(scn)
            m = compute_metrics(r)
            br = m.mpc_branch_fraction
            print(
                f"{name} ESO {'on ' if eso else 'off'} | 2%: {m.settle_2pct_phi:5.1f}/{m.settle_2pct_theta:5.1f}/"
                f"{m.settle_2pct_psi:5.1f} s | 0.1deg: {m.settle_abs_phi:5.1f}/{m.settle_abs_theta:5.1f}/"
                f"{m.settle_abs_psi:5.1f} s | bound {m.t_min_phi:4.1f}/{m.t_min_theta:4.1f}/{m.t_min_psi:4.1f} s | "
                f"peak u {m.peak_torque:.2f} N m | peak eta {m.peak_eta:.3f} | final err {m.final_error_deg:.2e} deg | "
                f"|hw(T)| {m.final_hw_norm:.3g} N m s | branch 0/1/2 {br[0]:.4f}/{br[1]:.4f}/{br[2]:.4f} | "
                f"QP it median {m.qp_iterations_median:.0f} | wall {r.wall_time:.2f} s"
            )


if __name__ == "__main__":
    main()
