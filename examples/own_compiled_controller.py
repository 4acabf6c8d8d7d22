"""Your own controller as a compiled kernel: the MRP PD of examples/own_controller.py written for numba, so
that it runs inside flexsat's compiled periods at the built-in controller's speed (docs/controllers.md,
"A compiled controller").

Run it:  python examples/own_compiled_controller.py [--quick]

It runs the PD three ways and times them on the same scenario: the Python PD of examples/own_controller.py
(one Python call per update), this compiled PD named from a scenario file (``controller.kind = "python"``,
``entry = "own_compiled_controller:build"``; its update runs inside the compiled periods) and the same
compiled PD driven through its Python ``update`` (``simulate(..., fused=False)``): the last two are the same
run, bit for bit.
"""

from __future__ import annotations

import argparse
import time
from typing import NamedTuple

import numpy as np
from numba import njit

from flexsat.control.compiled import UPDATE_OK, CompiledController


# --- the compiled controller of docs/controllers.md (kept identical: tests/test_examples.py checks it) --------
class PDState(NamedTuple):
    """The kernel's options and constants (it has no memory): gains, nominal inertia and wheel set."""

    K: np.ndarray  # (3, 3) attitude gain
    P: np.ndarray  # (3, 3) rate gain
    J: np.ndarray  # (3, 3) nominal inertia
    G: np.ndarray  # (3, n) spin axes
    G_pinv: np.ndarray  # (n, 3)
    I_w: np.ndarray  # (n,)
    tau_max: float


@njit(cache=True)
def pd_update(state, t, meas, out, rec):
    """u = -K sigma_BR - P omega_BR + omega x H + J (domega_RN_B - omega x omega_RN_B), tau = -G^+ u, clipped."""
    w, G, J = meas.omega_BN_B, state.G, state.J
    nw = G.shape[1]
    H = J @ w
    for i in range(3):
        for j in range(nw):
            H[i] += G[i, j] * state.I_w[j] * meas.Omega[j]
    a = meas.domega_RN_B - np.cross(w, meas.omega_RN_B)
    u = -(state.K @ meas.sigma_BR) - state.P @ meas.omega_BR_B + np.cross(w, H) + J @ a
    for j in range(nw):
        acc = 0.0
        for i in range(3):
            acc -= state.G_pinv[j, i] * u[i]
        out.tau_cmd[j] = min(max(acc, -state.tau_max), state.tau_max)
    for i in range(3):  # the logged body torque command u_c = -G tau_cmd (u_c_raw: before the clip)
        acc = 0.0
        for j in range(nw):
            acc -= G[i, j] * out.tau_cmd[j]
        out.u_c[i] = acc
        out.u_c_raw[i] = u[i]
    return UPDATE_OK


def build(scenario, omega_n=0.1, zeta=0.9):
    """The entry of ``[controller] entry = "own_compiled_controller:build"``: nominal parameters only."""
    J = np.ascontiguousarray(scenario.spacecraft.J_s, dtype=float)
    G = np.ascontiguousarray(scenario.wheels.axes, dtype=float)
    state = PDState(K=4.0 * omega_n**2 * J, P=2.0 * zeta * omega_n * J, J=J, G=G,
                    G_pinv=np.ascontiguousarray(np.linalg.pinv(G)),
                    I_w=np.ascontiguousarray(np.broadcast_to(scenario.wheels.I_w, (G.shape[1],)), dtype=float),
                    tau_max=float(scenario.wheels.tau_max))
    return CompiledController(pd_update, state, G.shape[1])
# --- end of the compiled controller of docs/controllers.md ----------------------------------------------------


SCENARIO_TOML = """
name = "S2_compiled_pd"
description = "S2 with the compiled PD controller of examples/own_compiled_controller.py"
base = "S2"

[controller]
kind = "python"
entry = "own_compiled_controller:build"

[controller.options]
omega_n = 0.1
zeta = 0.9
"""


def run(quick: bool = False) -> dict:
    """The three runs (each after a warm-up run); returns their wall times, final errors and the identity."""
    from dataclasses import replace

    from flexsat.config import loads_scenario
    from flexsat.sim import simulate
    from own_controller import MrpPD

    t_final = 10.0 if quick else 100.0
    scn = loads_scenario(SCENARIO_TOML, source="own_compiled_controller.toml")
    scn = replace(scn, sim=replace(scn.sim, t_final=t_final))

    def timed(**kw):
        simulate(scn, **kw)  # compile or load the kernels first
        t0 = time.perf_counter()
        res = simulate(scn, **kw)
        return res, time.perf_counter() - t0

    res_c, wall_c = timed()  # builds own_compiled_controller:build: its update inside the compiled periods
    res_cp, wall_cp = timed(fused=False)  # the same kernel through its Python update, period by period
    res_py, wall_py = timed(controller=MrpPD.from_scenario(scn, omega_n=0.1, zeta=0.9))
    same = all(np.array_equal(getattr(res_c, k), getattr(res_cp, k)) for k in ("sigma_BN", "omega_BN_B", "tau_cmd"))
    return {"t_final": t_final, "wall_compiled": wall_c, "wall_compiled_python": wall_cp, "wall_python": wall_py,
            "error_compiled_deg": float(res_c.att_error_deg[-1]), "error_python_deg": float(res_py.att_error_deg[-1]),
            "identical": bool(same), "status": res_c.status}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10 s instead of 100 s")
    out = run(ap.parse_args(argv).quick)
    print(f"compiled PD in the compiled periods: {out['wall_compiled']:.3f} s wall for {out['t_final']:g} s "
          f"({out['status']}), final attitude error {out['error_compiled_deg']:.4f} deg")
    print(f"compiled PD through its Python update: {out['wall_compiled_python']:.3f} s wall "
          f"(same trajectory: {out['identical']})")
    print(f"Python PD (examples/own_controller.py): {out['wall_python']:.3f} s wall, final attitude error "
          f"{out['error_python_deg']:.4f} deg")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
