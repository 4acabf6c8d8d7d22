"""S2 with truth feedback against estimated feedback: settling, APE, RPE and knowledge error (arcsec).

``python -m benchmarks.navigation_table [--t-final 100]``: runs S2 (the shipped scenario, dc_motor,
RK4 at 1 ms) on the truth, then on the estimates of the default sensor suite (star tracker 5 arcsec
across / 40 arcsec about the boresight at 4 Hz, gyro 100 Hz with ARW 0.005 deg/sqrt(h) and bias
instability 0.01 deg/h, strain sensors 1e-3 (1 % of the S2 modal peak 0.1), tachometers 0.01 rad/s),
then the same with a constant gyro bias (1, -0.5, 0.3) deg/h and a 50 ms star-tracker latency.
Statistics over the hold phase after the truth run's 0.1 deg settling time; 95th percentiles and RMS.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from flexsat.config import load_builtin, validate_scenario
from flexsat.metrics import settling_time
from flexsat.navigation.metrics import pointing_summary
from flexsat.sim import simulate


def cases(t_final: float):
    s2 = load_builtin("S2")
    s2 = replace(s2, sim=replace(s2.sim, t_final=t_final))
    est = replace(s2, sensors=replace(s2.sensors, kind="modelled"), navigation=replace(s2.navigation, mode="estimated"))
    est_b = replace(est, sensors=replace(est.sensors, gyro=replace(est.sensors.gyro, bias=(1.0, -0.5, 0.3)),
                                         star_tracker=replace(est.sensors.star_tracker, latency=0.05)))
    out = {"truth feedback": s2, "estimated feedback": est, "estimated, gyro bias + 50 ms latency": est_b}
    for s in out.values():
        validate_scenario(s)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--t-final", type=float, default=100.0)
    p.add_argument("--t-from", type=float, default=None, help="start of the hold phase, s (default: the truth "
                   "run's 0.1 deg settling time)")
    a = p.parse_args(argv)
    rows, t_from = [], a.t_from
    for name, scn in cases(a.t_final).items():
        r = simulate(scn)
        settle = settling_time(r.t, r.att_error_deg, band=0.1)
        if t_from is None:
            t_from = settle
        m = pointing_summary(r, t_from=t_from)
        m["settle_s"] = settle
        rows.append((name, r.status, m))
    how = "given" if a.t_from is not None else "truth run's 0.1 deg settling time"
    print(f"S2, {a.t_final:g} s; hold phase t >= {t_from:.2f} s ({how}); arcsec")
    print(f"| case | status | settling 0.1 deg (s) | APE p95 | APE rms | RPE 1 s p95 | RPE rms | knowledge p95 "
          f"| knowledge rms |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, st, m in rows:
        print(f"| {name} | {st} | {m['settle_s']:.2f} | {m['ape_p']:.3g} | {m['ape_rms']:.3g} | {m['rpe_p']:.3g} | "
              f"{m['rpe_rms']:.3g} | {m['ke_p']:.3g} | {m['ke_rms']:.3g} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
