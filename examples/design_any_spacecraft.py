"""Design for your own spacecraft (docs/analysis.md): linearise, check the linear model, analyse the margins, fly.

    python examples/design_any_spacecraft.py           # every number of docs/analysis.md §5 (a few minutes)
    python examples/design_any_spacecraft.py --quick   # the checks and a 60 s flight of the bus (seconds)

Prints: the linearisation's error against central differences of the plant derivative and against a
small-amplitude chirp of the nonlinear plant; the bus's margins for the PD, the LQR and the hybrid; the slew
table (settling to 0.1 deg, torque-limit breach, the first mode's decay time constant after the slew); and the
tuned hybrid on S2 and on two spacecraft 10x away from it (a 40 deg slew each, its margins against the rules).
"""

from __future__ import annotations

import argparse
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the checks and a 60 s flight only")
    args = ap.parse_args()
    warnings.filterwarnings("ignore", module="control")
    from flexsat.analysis.checks import chirp_check, jacobian_check
    from flexsat.analysis.decay import modal_decay
    from flexsat.analysis.loops import analysis_plant, loop_system
    from flexsat.analysis.margins import analyze
    from flexsat.config import load_scenario
    from flexsat.control.allocation import pseudo_inverse
    from flexsat.metrics import compute_metrics
    from flexsat.sim import simulate

    bus = load_scenario(HERE / "bus_150kg.toml")
    plant, lin = analysis_plant(bus)
    ea, eb = jacobian_check(plant, lin)
    print(f"linearisation vs central differences: A {ea:.2e}, B {eb:.2e} (relative, max norm)")
    ring = 400.0  # 6.3 structural decay times of mode 1: the record ends at rest (docs/analysis.md §1.2)
    for ax in (0,) if args.quick else (0, 1, 2):
        c = chirp_check(plant, lin, pseudo_inverse(np.asarray(bus.wheels.axes)), axis=ax, t_chirp=60.0,
                        t_ring=ring, dt=2e-3, f_hi=1.0 / (3.0 * bus.controller.dt_c))
        print(f"chirp about axis {ax} to {c.f_hi:.4g} Hz: max {c.max_db:.3f} dB, {c.max_deg:.3f} deg over "
              f"{c.bins} bins (worst {c.worst})")
    for kind in ("pd", "lqr", "hybrid"):
        scn = replace(bus, controller=replace(bus.controller, kind=kind))
        res = analyze(loop_system(scn), scn.analysis)
        rg = min(lm.rigid_gm_db for lm in res.loops)
        rp = min(lm.rigid_pm_deg for lm in res.loops)
        print(f"margins {kind:6s}: {'PASS' if res.passed else 'FAIL'} ({sum(c[3] for c in res.checks)}/"
              f"{len(res.checks)}), smallest rigid GM {rg:.3g} dB, PM {rp:.3g} deg")
    t_final = 60.0 if args.quick else 200.0
    runs = [("pd", {}), ("lqr", {}), ("hybrid", {}), ("hybrid", {"tuning.mode": "spacecraft"})]
    print(f"\nbus, {t_final:g} s | settle 0.1 deg (s) | breach | final error (deg) | mode 1 tau (s) | structural (s)")
    for kind, extra in runs[:2] if args.quick else runs:
        scn = bus.with_(**{"controller.kind": kind, "sim.t_final": t_final, **extra})
        r = simulate(scn)
        m = compute_metrics(r, scn)
        d = modal_decay(r, scn)
        label = kind + (" (tuned)" if extra else "")
        print(f"{label:16s} | {m.settle_time:8.2f} | {m.torque_limit_breach:g} | {m.final_error_deg:.3g} | "
              f"{d.tau:.3g} | {d.tau_structural:.3g}")
    if args.quick:
        return
    print("\ntuned hybrid, 40 deg slew | settle 0.1 deg (s) | final error (deg) | breach | margins")
    for name in ("S2_40deg", "small_40deg", "large_40deg"):
        scn = load_scenario(HERE / "tuned_hybrid" / f"{name}.toml")
        t0 = time.perf_counter()
        res = analyze(loop_system(scn), scn.analysis)
        r = simulate(scn)
        m = compute_metrics(r, scn)
        print(f"{name:12s} | {m.settle_time:8.2f} | {m.final_error_deg:.3g} | {m.torque_limit_breach:g} | "
              f"{'PASS' if res.passed else 'FAIL'} ({sum(c[3] for c in res.checks)}/{len(res.checks)}) "
              f"[{time.perf_counter() - t0:.1f} s]")


if __name__ == "__main__":
    main()
