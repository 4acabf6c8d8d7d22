"""S2 regulated against S2 flown with its planned, shaped slew (issue 11, "Must show").

``python -m benchmarks.tracking [--out DIR]`` runs the built-in ``S2`` (today's regulation: a step to the
origin) and ``S2_shaped`` (the same plant, faults and disturbance, tracking the planned jerk-limited ZV-shaped
eigen-axis slew to the origin; docs/guidance.md) with their default hybrid controller, and prints per run the
0.1 deg settling time of each 3-2-1 axis against the final target, the final error, the vibration settling
(modal energy within 2 % of its peak amplitude, :func:`flexsat.metrics.tracking_metrics`), the peak
delivered wheel torque and the slew's timing, beside the minimum time of the whole manoeuvre on the faulted
1.3x truth plant (17.8 s, a free-final-time optimal control solution that knows the faults; the issue's
target is every axis within 1.5x it, 26.7 s), and the same slew with a faster plan (:data:`FAST_PLAN`).
``--out DIR`` also writes ``tracking.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from flexsat.config import load_builtin, validate_scenario
from flexsat.guidance import build_reference
from flexsat.metrics import tracking_metrics_of
from flexsat.sim import simulate

#: Minimum time of the whole S2 manoeuvre (rigid body, inertia 1.3x nominal, faulted limits 3/2.5/2 N m).
T_MIN_S2 = 17.8
#: The issue's targets: every axis within 1.5 t_min, vibration settled within 20 s of the slew's end, final error.
TARGET_SETTLE = 1.5 * T_MIN_S2
TARGET_VIB_AFTER = 20.0
TARGET_FINAL_DEG = 0.01

__all__ = ["run", "format_table", "T_MIN_S2"]


#: A faster plan for the same slew (row ``S2_fast``): 35 % of the nominal wheel box, 0.08 rad/s and the ZV
#: shaper on the first nominal mode only (``[reference]`` fields; nominal data only, as ``S2_shaped``).
FAST_PLAN = dict(authority_margin=0.35, rate_limit=0.08, shaper_modes=1)


def _scenario(name: str):
    if name == "S2_fast":
        base = load_builtin("S2_shaped")
        return replace(base, name="S2_fast", reference=replace(base.reference, **FAST_PLAN))
    return load_builtin(name)


def run(names=("S2", "S2_shaped", "S2_fast")) -> dict:
    """Metrics of each scenario in ``names`` (built-in names, or ``S2_fast``: ``S2_shaped`` with
    :data:`FAST_PLAN`); a JSON-ready dict."""
    out = {}
    for name in names:
        scn = _scenario(name)
        validate_scenario(scn)
        t0 = time.perf_counter()
        res = simulate(scn)
        wall = time.perf_counter() - t0
        m = tracking_metrics_of(res).as_dict()
        ref = build_reference(scn).describe()
        out[name] = dict(status=res.status, wall_s=wall, reference=ref.get("kind"),
                         slew_duration=ref.get("duration", 0.0), **m)
    return {"t_min": T_MIN_S2, "targets": dict(settle=TARGET_SETTLE, vib_after_slew=TARGET_VIB_AFTER,
                                                 final_error_deg=TARGET_FINAL_DEG), "runs": out}


def format_table(r: dict) -> str:
    L = [f"S2 regulated vs planned shaped slew (minimum time {r['t_min']:g} s; targets: every axis <= "
         f"{r['targets']['settle']:.1f} s, vibration <= {r['targets']['vib_after_slew']:g} s after the slew, "
         f"final error <= {r['targets']['final_error_deg']:g} deg)",
         f"{'run':<10} {'reference':<9} {'slew s':>7} {'phi s':>7} {'theta s':>7} {'psi s':>7} {'/t_min':>6} "
         f"{'final deg':>10} {'peak err':>9} {'vib s':>7} {'vib-end':>7} {'peak tau':>8}"]
    for name, m in r["runs"].items():
        L.append(f"{name:<10} {m['reference']:<9} {m['slew_duration']:>7.2f} {m['settle_phi']:>7.2f} "
                 f"{m['settle_theta']:>7.2f} {m['settle_psi']:>7.2f} {m['settle_time'] / r['t_min']:>6.2f} "
                 f"{m['final_error_deg']:>10.2e} {m['peak_error_slew_deg']:>9.4f} {m['vib_settle']:>7.2f} "
                 f"{m['vib_settle_after_slew']:>7.2f} {m['peak_torque']:>8.3f}")
    return "\n".join(L)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.tracking", description=__doc__.splitlines()[0])
    p.add_argument("--out", help="folder for tracking.json")
    a = p.parse_args(argv)
    r = run()
    print(format_table(r))
    if a.out:
        d = Path(a.out)
        d.mkdir(parents=True, exist_ok=True)
        (d / "tracking.json").write_text(json.dumps(r, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
