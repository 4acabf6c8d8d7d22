"""The FDIR figures of one run (docs/fdir.md §4): the injected wheel fault (from the scenario, the truth) and
what the FDIR step made of it (from :attr:`flexsat.sim.SimResult.events`), as numbers a campaign can count.

``fault_kind`` (the code of :data:`flexsat.params.WHEEL_FAULT_KINDS` of the first faulty wheel, 0 none),
``fault_wheel`` (1-based, 0 none), ``fault_onset`` (s, NaN none); ``fdir_detected`` (1 if the FDIR step isolated
a wheel at or after the onset), ``fdir_wheel`` (the first isolated wheel, 0 none), ``fdir_isolation_correct``
(1 if that is the faulty wheel; NaN without a fault), ``fdir_delay`` (s, first isolation minus onset; NaN if
none), ``fdir_false_alarm`` (1 if a wheel was isolated before any fault's onset or in a fault-free run), and
``fdir_isolations`` (count).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["fdir_metrics", "FDIR_METRIC_UNITS"]

FDIR_METRIC_UNITS = {"fault_kind": "-", "fault_wheel": "-", "fault_onset": "s", "fdir_detected": "-",
                     "fdir_wheel": "-", "fdir_isolation_correct": "-", "fdir_delay": "s", "fdir_false_alarm": "-",
                     "fdir_isolations": "-"}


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
    iso = [e for e in getattr(result, "events", []) if e["event"] == "isolation"]
    early = [e for e in iso if e["t"] < t_on]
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
    )
    return out
