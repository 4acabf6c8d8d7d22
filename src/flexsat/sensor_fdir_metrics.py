"""The sensor FDIR figures of one run (docs/fdir.md §6): the injected sensor fault (from the scenario, the truth) and
what the sensor FDIR made of it (from :attr:`flexsat.sim.SimResult.events`), as numbers a campaign can count.

``sensor_fault_unit`` (1 + the index in :data:`flexsat.navigation.sensor_fdir.SENSOR_UNITS` of the first faulty
unit, 0 none), ``sensor_fault_kind`` (its kind code, :data:`flexsat.params.SENSOR_FAULT_KINDS`),
``sensor_fault_onset`` (s, NaN none); ``sensor_fdir_detected`` (1 if that unit was isolated at or
after its onset), ``sensor_fdir_isolation_correct`` (1 if the first isolation at or after the onset names it; NaN
without a fault), ``sensor_fdir_delay`` (s, that isolation minus the onset; NaN if none), ``sensor_fdir_false_alarm``
(1 if a unit was isolated before the first onset, or at all in a fault-free run), ``sensor_fdir_isolations``
(count) and ``sensor_fdir_peak_ratio`` (the largest healthy statistic over its threshold among the tests, < 1 for
a run without an alarm: how close a healthy run came to one).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["sensor_fdir_metrics", "SENSOR_FDIR_METRIC_UNITS", "sensor_fdir_campaign_table", "first_fault"]

SENSOR_FDIR_METRIC_UNITS = {"sensor_fault_unit": "-", "sensor_fault_kind": "-", "sensor_fault_onset": "s",
                            "sensor_fdir_detected": "-",
                            "sensor_fdir_isolation_correct": "-", "sensor_fdir_delay": "s",
                            "sensor_fdir_false_alarm": "-", "sensor_fdir_isolations": "-",
                            "sensor_fdir_peak_ratio": "-"}


def first_fault(scenario, with_kind: bool = False):
    """``(unit, onset)`` of the scenario's first sensor fault (``(None, inf)`` none); with ``with_kind`` also its
    kind's name (:data:`flexsat.params.SENSOR_FAULT_KINDS`) and code."""
    from flexsat.params import SENSOR_FAULT_KINDS

    f = scenario.sensor_faults
    units = [(f"gyro {'xyz'[i]}", "gyro", f.gyro_kind[i], f.gyro_onset[i]) for i in range(3)]
    units.append(("star tracker", "star_tracker", f.star_tracker_kind, f.star_tracker_onset))
    units += [(f"strain {i + 1}", "strain", f.strain_kind[i], f.strain_onset[i]) for i in range(3)]
    faulty = [(float(on), u, s, float(k)) for u, s, k, on in units if float(k) != 0.0]
    if not faulty:
        return (None, math.inf, "none", 0.0) if with_kind else (None, math.inf)
    on, u, sensor, k = min(faulty)
    return (u, on, f"{sensor}_{SENSOR_FAULT_KINDS[sensor][int(k)]}", k) if with_kind else (u, on)


def sensor_fdir_metrics(result, scenario) -> dict[str, float]:
    """The :data:`SENSOR_FDIR_METRIC_UNITS` figures of ``result`` (module docstring)."""
    from flexsat.navigation.sensor_fdir import SENSOR_UNITS

    unit, t_on, _, code = first_fault(scenario, with_kind=True)
    nan = math.nan
    iso = [e for e in getattr(result, "events", []) if e["event"] == "isolation" and "unit" in e]
    early = [e for e in iso if e["t"] < t_on]
    late = [e for e in iso if e["t"] >= t_on]
    first = late[0] if late else None
    hit = [e for e in late if e["unit"] == unit]
    peak = ((getattr(result, "provenance", None) or {}).get("sensor_fdir") or {}).get("peak") or {}
    return dict(
        sensor_fault_unit=float(SENSOR_UNITS.index(unit) + 1) if unit else 0.0,
        sensor_fault_kind=code,
        sensor_fault_onset=t_on if unit else nan,
        sensor_fdir_detected=1.0 if hit else 0.0,
        sensor_fdir_isolation_correct=(nan if unit is None else
                                       (1.0 if first is not None and first["unit"] == unit else 0.0)),
        sensor_fdir_delay=float(hit[0]["t"] - t_on) if hit else nan,
        sensor_fdir_false_alarm=1.0 if early else 0.0,
        sensor_fdir_isolations=float(len(iso)),
        sensor_fdir_peak_ratio=float(np.max(list(peak.values()))) if peak else nan,
    )


def sensor_fdir_campaign_table(folder) -> str:
    """The sensor FDIR figures of a campaign's ``summary.parquet`` in ``folder`` (docs/fdir.md §6.4), as text: success
    per variant with its 95 % interval, runs with a false alarm, and per faulty unit kind (the gyro's for
    ``sensor_fdir``) the runs, detections, correct isolations and the delay p50 / p95::

        python -c "from flexsat.sensor_fdir_metrics import sensor_fdir_campaign_table as t; print(t('runs/x'))"
    """
    from pathlib import Path

    import pandas as pd

    from flexsat.fdir_metrics import clopper_pearson
    from flexsat.params import SENSOR_FAULT_KINDS

    d = pd.read_parquet(Path(folder) / "summary.parquet")
    lines = []
    for var, g in d.groupby("variant", sort=False):
        ok = int(g["success"].sum())
        lo, hi = clopper_pearson(ok, len(g))
        fa = int(g["metric.sensor_fdir_false_alarm"].sum())
        lines.append(f"{var}: success {ok}/{len(g)} = {100 * ok / len(g):.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]; "
                     f"runs with a false alarm {fa}")
    on = d[d["variant"] == d["variant"].iloc[0]]
    lines.append(f"per kind ({on['variant'].iloc[0]}): runs, detected, isolation correct, delay p50 / p95 (s)")
    units = on["metric.sensor_fault_unit"]
    sensor = np.where(units <= 3, "gyro", np.where(units == 4, "star_tracker", "strain"))
    for (sen, code), g in on.groupby([sensor, on["metric.sensor_fault_kind"]], sort=True):
        if code == 0:
            continue
        dl = g["metric.sensor_fdir_delay"].dropna()
        p50, p95 = (np.percentile(dl, 50), np.percentile(dl, 95)) if len(dl) else (math.nan, math.nan)
        lines.append(f"  {sen} {SENSOR_FAULT_KINDS[sen][int(code)]}: {len(g)} runs, "
                     f"{int(g['metric.sensor_fdir_detected'].sum())} detected, "
                     f"{int(np.nansum(g['metric.sensor_fdir_isolation_correct']))} correct, "
                     f"delay {p50:.3f} / {p95:.3f} s")
    return "\n".join(lines)
