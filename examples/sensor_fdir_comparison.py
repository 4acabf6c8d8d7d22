"""The sensor FDIR's must-show (docs/fdir.md §6.4): the pointing error of ``S2_gyro_fail`` (gyro x dead) and
``S2_st_frozen`` (star tracker frozen), each with the sensor FDIR, without it and without the fault::

    python examples/sensor_fdir_comparison.py            # both scenarios, 60 s each
    python examples/sensor_fdir_comparison.py --quick    # S2_gyro_fail only, 45 s (the test suite's run)
"""

from __future__ import annotations

import numpy as np

from flexsat.config import load_builtin
from flexsat.sensor_fdir_metrics import first_fault
from flexsat.sim import simulate


def sensor_fdir_comparison(name: str, times=(4.9, 30.0, 40.0, 60.0), t_final: float = 60.0) -> str:
    """The pointing error of built-in scenario ``name`` (a sensor fault on estimates, e.g. ``S2_gyro_fail``) at
    ``times`` and its largest value from 40 s on, with the sensor FDIR, without it, and without the fault, plus the
    sensor FDIR's isolation (docs/fdir.md §6), as text::

        python examples/sensor_fdir_comparison.py
    """
    base = load_builtin(name).with_({"sim.t_final": t_final})
    healthy = {"sensor_faults.gyro_kind": [0.0, 0.0, 0.0], "sensor_faults.star_tracker_kind": 0.0,
               "sensor_faults.strain_kind": [0.0, 0.0, 0.0]}
    cases = (("sensor FDIR on", {}), ("sensor FDIR off", {"sensor_fdir.enabled": False}), ("no fault", healthy))
    head = " | ".join(f"error at {t:g} s" for t in times)
    lines = [f"{name} (deg) | {head} | max error from 40 s | knowledge error p95 after the onset | isolation",
             "|".join(["---"] * (len(times) + 4))]
    unit, t_on = first_fault(base)  # (the faulty unit and its onset)
    for label, ov in cases:
        r = simulate(base.with_(ov))
        t, e = r.t, r.att_error_deg
        kn = r.navigation["knowledge_error_arcsec"]
        iso = [f"{ev['unit']} at {ev['t']:.3f} s ({ev['kind']})" for ev in r.events if ev["event"] == "isolation"]
        vals = " | ".join(f"{float(np.interp(x, t, e)):.4g}" for x in times)
        lines.append(f"{label} | {vals} | {float(e[t >= 40.0].max()):.4g} | "
                     f"{float(np.percentile(kn[t >= t_on], 95)):.1f} arcsec | {', '.join(iso) or 'none'}")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    if "--quick" in sys.argv[1:]:
        print(sensor_fdir_comparison("S2_gyro_fail", times=(4.9, 30.0, 40.0), t_final=45.0))
    else:
        for name in ("S2_gyro_fail", "S2_st_frozen"):
            print(sensor_fdir_comparison(name))
            print()
