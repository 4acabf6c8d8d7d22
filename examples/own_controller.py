"""Your own controller in flexsat: an MRP PD law with gyroscopic feed-forward (docs/controllers.md).

Run it:  python examples/own_controller.py [--quick]

It simulates the same PD controller twice, and the two runs are the same run:

1. from Python, ``simulate(scenario, controller=MrpPD.from_scenario(scenario))``;
2. from a scenario file with ``controller.kind = "python"`` and ``entry = "own_controller:MrpPD"``
   (this folder must be importable: running this script puts it on ``sys.path``; elsewhere use
   ``PYTHONPATH=examples``).
"""

from __future__ import annotations

import argparse

import numpy as np

from flexsat.control.base import ControlOutput


# --- the controller of docs/controllers.md (kept identical: tests/test_examples.py checks it) ---------------
class MrpPD:
    """u = -K sigma_BR - P omega_BR + omega x H + J (domega_RN_B - omega x omega_RN_B), tau = -G^+ u, clipped."""

    def __init__(self, J, G, I_w, tau_max, omega_n=0.1, zeta=0.9):
        J = np.asarray(J, dtype=float)
        self.K = 4.0 * omega_n**2 * J  # small angles: sigma ~ theta / 4, so J theta'' = -K theta / 4 - P theta'
        self.P = 2.0 * zeta * omega_n * J
        self.J, self.G, self.I_w = J, np.asarray(G, dtype=float), np.asarray(I_w, dtype=float)
        self.G_pinv, self.tau_max = np.linalg.pinv(self.G), float(tau_max)

    @classmethod
    def from_scenario(cls, scenario, **options):
        """Nominal parameters only: spacecraft and wheels, never the truth plant."""
        sc, w = scenario.spacecraft, scenario.wheels
        return cls(sc.J_s, w.axes, w.I_w, w.tau_max, **options)

    def reset(self, t0, meas):
        pass  # no internal state

    def update(self, t, meas):
        omega = meas.omega_BN_B  # tracking errors sigma_BR, omega_BR_B: = sigma_BN, omega_BN_B when regulating
        H = self.J @ omega + self.G @ (self.I_w * meas.Omega)  # total angular momentum, body frame
        ff = self.J @ (meas.domega_RN_B - np.cross(omega, meas.omega_RN_B))  # reference feed-forward
        u = -self.K @ meas.sigma_BR - self.P @ meas.omega_BR_B + np.cross(omega, H) + ff
        tau = np.clip(-self.G_pinv @ u, -self.tau_max, self.tau_max)  # u_c = -G tau_cmd (Basilisk sign)
        return ControlOutput(tau_cmd=tau)
# --- end of the controller of docs/controllers.md ---------------------------------------------------------


SCENARIO_TOML = """
name = "S0_own_pd"
description = "S0 with the PD controller of examples/own_controller.py"
base = "S0"

[controller]
kind = "python"
entry = "own_controller:MrpPD"

[controller.options]
omega_n = 0.1
zeta = 0.9
"""


def run(quick: bool = False) -> dict:
    """Both runs; returns their final attitude errors (deg) and whether the trajectories are identical."""
    from dataclasses import replace

    from flexsat.config import load_builtin, loads_scenario
    from flexsat.sim import simulate

    t_final = 10.0 if quick else 100.0
    scn = load_builtin("S0")
    scn = replace(scn, sim=replace(scn.sim, t_final=t_final, dt_log=0.1))
    res_py = simulate(scn, controller=MrpPD.from_scenario(scn))

    from_file = loads_scenario(SCENARIO_TOML, source="own_controller.toml")
    from_file = replace(from_file, sim=replace(from_file.sim, t_final=t_final, dt_log=0.1))
    res_file = simulate(from_file)  # builds own_controller:MrpPD with the [controller.options]
    return {"t_final": t_final, "error_python_deg": float(res_py.att_error_deg[-1]),
            "error_file_deg": float(res_file.att_error_deg[-1]),
            "identical": bool(np.array_equal(res_py.sigma_BN, res_file.sigma_BN)),
            "peak_torque_cmd": float(np.max(np.abs(res_file.u_c)))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10 s instead of 100 s")
    out = run(ap.parse_args(argv).quick)
    print(f"PD from Python:        final attitude error {out['error_python_deg']:.4f} deg after {out['t_final']:g} s")
    print(f"PD from scenario file: final attitude error {out['error_file_deg']:.4f} deg "
          f"(same trajectory: {out['identical']}); peak body torque command {out['peak_torque_cmd']:.3f} N m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
