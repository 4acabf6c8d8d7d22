"""Cheap deterministic stand-ins for the simulator, to test and benchmark the campaign machinery.

They live in the package (not in ``tests/``) so that worker processes and Dask
workers can import them by name. Each is a pure function of the scenario's
values, so it exposes any seeding or common-random-number mistake as a
difference in the summary table. The run index is read from the scenario name
that :mod:`flexsat.campaign.cases` sets (``"<campaign>#<index>:<variant>"``).

Usage: ``flexsat campaign FILE --out DIR --run-fn flexsat.campaign.fakes:fake_run``.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass

import numpy as np

from flexsat.params import Scenario

__all__ = ["fake_run", "fake_run_slow", "FakeRun", "fake_trajectory", "run_index"]

_INDEX = re.compile(r"#(\d+):")


def run_index(scenario: Scenario) -> int:
    """The run index encoded in a campaign scenario's name (``-1`` if none)."""
    m = _INDEX.search(scenario.name)
    return int(m.group(1)) if m else -1


def _angle_deg(scn: Scenario) -> float:
    """Principal angle of the initial attitude from the commanded target (the origin when regulating), deg."""
    s = np.asarray(scn.initial.sigma_BN, dtype=float)
    r = scn.reference
    if r.kind in ("inertial", "slew", "spin"):
        from flexsat.attitude import mrp_subtract
        from flexsat.guidance import reference_attitude

        s = mrp_subtract(s, reference_attitude(r.attitude_kind, r.target))
    n = float(np.linalg.norm(s))
    return math.degrees(4.0 * math.atan(min(n, 1.0 / n) if n > 0 else 0.0))


def fake_run(scn: Scenario) -> dict[str, float]:
    """Metric-shaped numbers from the scenario: every dispersible field and the variant matter."""
    s = scn.uncertainty.inertia_scale + 0.01 * float(np.trace(np.asarray(scn.uncertainty.delta_J)))
    ang = _angle_deg(scn)
    w = float(np.linalg.norm(scn.initial.omega_BN_B))
    eff = float(np.min(scn.faults.effectiveness))
    bias = float(np.sum(np.abs(scn.faults.bias)))
    dist = scn.disturbance.amplitude * (1.0 + 0.1 * math.cos(scn.disturbance.phase)) if scn.disturbance.kind != "none" else 0.0
    tm = scn.truth_spacecraft().modes  # the plant's modes (nominal x uncertainty scales)
    modes = float(np.sum(tm.omega_f) + 10.0 * np.sum(tm.zeta))
    ctrl = scn.controller
    penalty = (0.0 if ctrl.eso else 3.0) + (8.0 if ctrl.kind == "baseline" else 0.0)
    settle = 5.0 + 10.0 * s + ang / 10.0 + 20.0 * (1.0 - eff) + 100.0 * w + 5.0 * bias + penalty \
        + 0.5 * scn.faults.onset + 0.1 * modes
    peak_torque = min(scn.wheels.tau_max, 0.02 * ang * s / max(eff, 0.1) + dist)
    final_err = 1e-3 * ang * s + 0.05 * dist + (0.02 if not ctrl.eso else 0.0) + 0.01 * bias
    if scn.sensors.kind == "modelled":  # the sensor suite and its noise seed
        sn = scn.sensors
        final_err += 1e-6 * (sn.star_tracker.sigma_cross + 100.0 * sn.gyro.arw + 100.0 * sn.gyro.bias_instability
                             + float(np.sum(np.abs(sn.gyro.bias))) + 1e3 * sn.strain.sigma + (sn.seed % 1000) / 1e3)
    return {
        "settle_time": settle,
        "settle_abs_phi": 0.9 * settle,
        "settle_abs_theta": 0.8 * settle,
        "settle_abs_psi": settle,
        "peak_torque": peak_torque,
        "torque_limit_breach": 0.0,
        "peak_eta": 1e-3 * ang / modes,
        "eta_settle": 0.5 * settle,
        "final_error_deg": final_err,
        "final_hw_norm": 0.1 * dist,
        "has_nan": 0.0,
        "qp_iterations_median": float("nan") if ctrl.kind == "baseline" else 3.0,
    }


def fake_run_slow(scn: Scenario) -> dict[str, float]:
    """:func:`fake_run` after a 0.2 s sleep (to interrupt a campaign in the middle)."""
    time.sleep(0.2)
    return fake_run(scn)


@dataclass(frozen=True)
class FakeRun:
    """:func:`fake_run` that raises for the indices ``fail``, returns NaN for ``nan`` (``has_nan = 1``
    and a NaN final error) and optionally sleeps ``sleep`` seconds per run."""

    fail: tuple[int, ...] = ()
    nan: tuple[int, ...] = ()
    sleep: float = 0.0

    def __call__(self, scn: Scenario) -> dict[str, float]:
        i = run_index(scn)
        if self.sleep:
            time.sleep(self.sleep)
        if i in self.fail:
            raise RuntimeError(f"injected failure in run {i}\nsecond line of the message")
        out = fake_run(scn)
        if i in self.nan:
            out.update(final_error_deg=float("nan"), has_nan=1.0)
        return out


def fake_trajectory(scn: Scenario):
    """A DataFrame ``t, att_error_deg`` decaying from the initial error at the fake settling rate."""
    import pandas as pd

    t = np.linspace(0.0, scn.sim.t_final, 51)
    tau = fake_run(scn)["settle_time"] / 5.0
    return pd.DataFrame({"t": t, "att_error_deg": _angle_deg(scn) * np.exp(-t / tau)})
