"""The FDIR figures of one run (docs/fdir.md §4): the injected wheel fault (from the scenario, the truth) and
what the FDIR step made of it (from :attr:`flexsat.sim.SimResult.events`), as numbers a campaign can count.

``fault_kind`` (the code of :data:`flexsat.params.WHEEL_FAULT_KINDS` of the first faulty wheel, 0 none),
``fault_wheel`` (1-based, 0 none), ``fault_onset`` (s, NaN none); ``fdir_detected`` (1 if the FDIR step isolated
a wheel at or after the onset), ``fdir_wheel`` (the first isolated wheel, 0 none), ``fdir_isolation_correct``
(1 if that is the faulty wheel; NaN without a fault), ``fdir_delay`` (s, first isolation minus onset; NaN if
none), ``fdir_false_alarm`` (1 if a wheel was isolated before any fault's onset or in a fault-free run), and
``fdir_isolations`` (count), ``fdir_peak_ratio`` (the largest CUSUM statistic over the threshold, < 1 for a
run without an alarm: how close a healthy run came to one), ``fdir_reconfigurations`` and ``fdir_no_spare``
(counts of those events), ``fdir_eff_fault`` (the effectiveness estimate of the faulty wheel at the end, NaN
without a fault or when never exercised) and ``fdir_eff_min`` (the smallest estimate of any wheel).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["fdir_metrics", "FDIR_METRIC_UNITS", "clopper_pearson", "fdir_campaign_table"]

FDIR_METRIC_UNITS = {"fault_kind": "-", "fault_wheel": "-", "fault_onset": "s", "fdir_detected": "-",
                     "fdir_wheel": "-", "fdir_isolation_correct": "-", "fdir_delay": "s", "fdir_false_alarm": "-",
                     "fdir_isolations": "-", "fdir_peak_ratio": "-", "fdir_reconfigurations": "-",
                     "fdir_no_spare": "-", "fdir_eff_fault": "-", "fdir_eff_min": "-"}


def fdir_metrics(result, scenario) -> dict[str, float]:
    """The :data:`FDIR_METRIC_UNITS` figures of ``result`` (module docstring)."""
    wf = scenario.wheel_faults
    kind = np.asarray(wf.kind, float)
    faulty = np.flatnonzero(kind != 0.0)
    nan = math.nan
    out = dict(fault_kind=0.0, fault_wheel=0.0, fault_onset=nan)
    t_on = math.inf
    if faulty.size:
        j = int(faulty[np.argmin(np.asarray(wf.onset)[faulty])])
        t_on = float(wf.onset[j])
        out.update(fault_kind=float(kind[j]), fault_wheel=float(j + 1), fault_onset=t_on)
    iso = [e for e in getattr(result, "events", []) if e["event"] == "isolation" and "wheel" in e]  # (wheels only)
    early = [e for e in iso if e["t"] < t_on]  # (every isolation of a fault-free run: t_on = inf)
    late = [e for e in iso if e["t"] >= t_on]
    first = late[0] if late else None
    out.update(
        fdir_detected=1.0 if first is not None else 0.0,
        fdir_wheel=float(first["wheel"]) if first is not None else 0.0,
        fdir_isolation_correct=(nan if not faulty.size else
                                (1.0 if first is not None and first["wheel"] == out["fault_wheel"] else 0.0)),
        fdir_delay=float(first["t"] - t_on) if first is not None else nan,
        fdir_false_alarm=1.0 if early else 0.0,
        fdir_isolations=float(len(iso)),
        fdir_peak_ratio=_peak_ratio(result),
        fdir_reconfigurations=float(sum(e["event"] == "reconfiguration" for e in getattr(result, "events", []))),
        fdir_no_spare=float(sum(e["event"] == "no_spare" for e in getattr(result, "events", []))),
    )
    f = (getattr(result, "provenance", None) or {}).get("fdir") or {}
    eff = np.asarray(f.get("effectiveness", []), float)
    out["fdir_eff_fault"] = float(eff[int(out["fault_wheel"]) - 1]) if faulty.size and eff.size else nan
    out["fdir_eff_min"] = float(np.nanmin(eff)) if eff.size and np.isfinite(eff).any() else nan
    return out


def _peak_ratio(result) -> float:
    """The largest CUSUM statistic of the run over its threshold ``h`` (NaN without the FDIR step)."""
    f = (getattr(result, "provenance", None) or {}).get("fdir")
    if not f:
        return math.nan
    return max(f["peak_statistic"]) / f["h"]


def clopper_pearson(k: int, n: int) -> tuple[float, float]:
    """The exact (Clopper-Pearson) two-sided 95 % interval of a proportion ``k / n``."""
    from scipy import stats

    lo = float(stats.beta.ppf(0.025, k, n - k + 1)) if k > 0 else 0.0
    hi = float(stats.beta.ppf(0.975, k + 1, n - k)) if k < n else 1.0
    return lo, hi


def fdir_campaign_table(folder) -> str:
    """The FDIR figures of a campaign's ``summary.parquet`` in ``folder`` (docs/fdir.md §4), as text: success per
    variant with its 95 % interval, runs with a false alarm (an isolation before the onset, or in a fault-free
    run), and per failure kind the detections, the correct isolations and the detection delay p50 / p95::

        python -c "from flexsat.fdir_metrics import fdir_campaign_table as t; print(t('runs/wheel_fdir'))"
    """
    import pandas as pd

    from flexsat.params import WHEEL_FAULT_KINDS

    d = pd.read_parquet(f"{folder}/summary.parquet")
    lines = []
    for v, g in d.groupby("variant"):
        n, k = len(g), int(g.success.sum())
        lo, hi = clopper_pearson(k, n)
        lines.append(f"{v}: success {k}/{n} = {100 * k / n:.1f} % (95 % CI {100 * lo:.1f} to {100 * hi:.1f} %)")
        fa = int((g["metric.fdir_false_alarm"] > 0).sum())
        iso = int((g["metric.fdir_isolations"] > 0).sum())
        lines.append(f"   runs with a false alarm: {fa}/{n}; runs with any isolation: {iso}/{n}")
        lines.append("   kind                    runs  success  detected  isolation correct  delay p50 / p95 (s)")
        for kc, gk in g.groupby("metric.fault_kind"):
            dl = gk["metric.fdir_delay"].dropna()
            p = f"{dl.quantile(.5):.3f} / {dl.quantile(.95):.3f}" if len(dl) else "-"
            lines.append(f"   {WHEEL_FAULT_KINDS[int(kc)]:22s} {len(gk):4d}  {int(gk.success.sum()):6d}  "
                         f"{int(gk['metric.fdir_detected'].sum()):8d}  "
                         f"{int(gk['metric.fdir_isolation_correct'].fillna(0).sum()):17d}  {p}")
    return "\n".join(lines)
