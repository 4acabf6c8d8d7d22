"""Run metrics and the physical time-optimal bound (spec §8, anchors §2.1).

Settling-time definitions (spec §8, [C]; the paper never defines settling):

* ``settle_2pct_<axis>``: the last time ``|angle(t)| > 0.02 max_t |angle|`` (relative band);
* ``settle_abs_<axis>``: the last time ``|angle(t)| > 0.1 deg`` (absolute band, robust to small
  steady offsets);
* a signal that is still outside its band at the end of the run has settling time ``inf``
  (``settled`` is then false).

The time-optimal bound per axis is the bang-bang rest-to-rest time of a rigid
single axis, ``t_min = 2 sqrt(theta J_ii / u_i)`` with the *truth* inertia and the
*delivered* (faulted) authority ``u_i = e_i tau_max`` (anchors §2.1). No
controller can settle faster on the same case, so ``settle / t_min >= 1`` is a
physical sanity check of every run.

Saturation diagnostics (:func:`limit_fractions`): the fraction of the logged samples at which a wheel
is at its torque, voltage or speed limit (``frac_torque_limit``, ``frac_voltage_limit``,
``frac_speed_limit``), the peak wheel momentum norm ``peak_hw_norm`` and when the wheels reach their speed
limit (:func:`saturation_times`: ``t_speed_limit`` observed, ``t_saturation_est`` extrapolated).

A run that did not succeed (``SimResult.success`` false: non-finite or diverged) or whose log
stops before ``sim.t_final`` has no metrics: every metric computed from the trajectory is NaN
(never a finite-looking number from truncated data), ``has_nan`` is 1, and only the bounds
``t_min_*``, which depend on the scenario alone, are kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from flexsat.attitude import mrp_principal_angle, mrp_to_dcm
from flexsat.params import Scenario

__all__ = ["Metrics", "compute_metrics", "settling_time", "time_optimal_bound", "limit_fractions", "saturation_times", "AXES"]

AXES = ("phi", "theta", "psi")


def settling_time(t: np.ndarray, y: np.ndarray, *, rel: float | None = None, band: float | None = None) -> float:
    """Last time ``|y|`` is outside its band: ``rel * max|y|`` or the absolute ``band``.

    Returns ``t[0]`` if ``|y|`` never leaves the band and ``inf`` if it is still
    outside at the last sample.
    """
    a = np.abs(np.asarray(y, float))
    if a.size == 0 or not np.all(np.isfinite(a)):
        return float("inf")
    thr = band if band is not None else rel * float(a.max())
    outside = np.flatnonzero(a > thr)
    if outside.size == 0:
        return float(t[0])
    last = outside[-1]
    if last == a.size - 1:
        return float("inf")
    return float(t[last + 1])


def _authority(scenario: Scenario) -> np.ndarray:
    """Delivered body-torque authority per body axis, N m: ``tau_max * sum_j |G_ij| e_j``."""
    G = np.asarray(scenario.wheels.axes)
    eff = np.asarray(scenario.faults.effectiveness)
    return scenario.wheels.tau_max * np.abs(G) @ eff


def time_optimal_bound(scenario: Scenario) -> dict[str, float]:
    """Rigid bang-bang rest-to-rest bounds for the scenario's IC (anchors §2.1).

    Returns ``t_min_phi``, ``t_min_theta``, ``t_min_psi`` (per axis, Euler angle of
    the IC on that axis) and ``t_min_eigen`` (eigen-axis slew with the per-axis box).
    """
    J = scenario.truth_spacecraft().J_s
    u = _authority(scenario)
    sigma0 = scenario.initial.sigma_BN
    from flexsat.attitude import mrp_to_euler321

    ang = np.abs(mrp_to_euler321(sigma0))
    out = {f"t_min_{ax}": float(2.0 * np.sqrt(ang[i] * J[i, i] / u[i])) if u[i] > 0 else float("inf") for i, ax in enumerate(AXES)}
    phi = float(mrp_principal_angle(sigma0))
    n = np.linalg.norm(sigma0)
    if n > 0 and np.all(u > 0):
        e = sigma0 / n
        J_e = float(e @ J @ e)
        u_e = float(np.min(u / np.maximum(np.abs(e), 1e-300)))
        out["t_min_eigen"] = float(2.0 * np.sqrt(phi * J_e / u_e))
    else:
        out["t_min_eigen"] = 0.0
    return out


@dataclass(frozen=True)
class Metrics:
    """Scalar metrics of one run (see module docstring for definitions)."""

    settle_2pct_phi: float
    settle_2pct_theta: float
    settle_2pct_psi: float
    settle_abs_phi: float
    settle_abs_theta: float
    settle_abs_psi: float
    settle_time: float
    peak_torque: float
    peak_torque_cmd: float
    torque_limit_breach: float
    peak_eta: float
    eta_settle: float
    final_error_deg: float
    max_error_late_deg: float
    final_hw_norm: float
    final_Hb_norm: float
    ledger_residual: float
    peak_up: float
    has_nan: float
    t_min_bound: float
    t_min_phi: float
    t_min_theta: float
    t_min_psi: float
    t_min_eigen: float
    settle_over_bound: float
    peak_eta_modes: tuple
    eta_settle_modes: tuple
    final_hw: tuple
    mpc_branch_fraction: tuple = field(metadata={"first_index": 0})  # index = the MPC branch number
    qp_iterations_median: float
    frac_torque_limit: float
    frac_voltage_limit: float
    frac_speed_limit: float
    peak_hw_norm: float
    t_speed_limit: float
    t_saturation_est: float

    def as_dict(self) -> dict[str, float]:
        """Flat ``name -> float`` mapping; tuple fields become ``name_1``, ``name_2``, ... (per mode, per wheel).

        ``mpc_branch_fraction`` is numbered by the branch it counts, as logged in ``SimResult.mpc["branch"]``:
        ``mpc_branch_fraction_0`` (full QP), ``_1`` (i = 0 rate rows dropped), ``_2`` (bounded fallback).
        """
        out: dict[str, float] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                first = f.metadata.get("first_index", 1)
                for i, x in enumerate(v):
                    out[f"{f.name}_{i + first}"] = float(x)
            else:
                out[f.name] = float(v)
        return out


#: A signal is "at its limit" when within this relative margin of it (:func:`limit_fractions`).
LIMIT_RTOL = 1e-9


def limit_fractions(result, scenario: Scenario | None = None) -> dict[str, float]:
    """Fractions of the logged samples at which any wheel is at a limit (the saturation diagnostics).

    ``frac_torque_limit``: ``|tau_cmd| >= tau_max`` (the command is clipped); ``frac_voltage_limit``:
    ``|e| >= e_max`` (dc_motor; the back-EMF or the current loop saturates the driver, the torque falls
    short); ``frac_speed_limit``: ``|Omega| >= Omega_max`` (the wheel refuses to spin further up).
    Each is ``0`` when its limit is ``inf`` or absent; margins ``LIMIT_RTOL``.
    """
    scn = scenario if scenario is not None else result.scenario
    w = scn.wheels
    n = max(int(np.shape(result.t)[0]), 1)

    def frac(a, lim):
        a = np.asarray(a, dtype=float)
        if not np.isfinite(lim) or a.size == 0:
            return 0.0
        return float(np.count_nonzero(np.any(np.abs(a) >= lim * (1.0 - LIMIT_RTOL), axis=1)) / n)

    volt = result.voltage if w.actuator == "dc_motor" else np.zeros((0, 0))
    return {"frac_torque_limit": frac(result.tau_cmd, w.tau_max), "frac_voltage_limit": frac(volt, w.e_max),
            "frac_speed_limit": frac(result.Omega, w.Omega_max)}


def saturation_times(result, scenario: Scenario | None = None) -> dict[str, float]:
    """When the wheels reach their speed limit: observed and extrapolated, s.

    ``t_speed_limit``: the first logged time at which a wheel is at ``Omega_max`` (``inf`` if never).
    ``t_saturation_est``: for each wheel, the straight line fitted to ``Omega`` over the second half of the run
    extrapolated to ``|Omega| = Omega_max`` (the secular growth of a wheel that absorbs a secular external
    torque, as the momentum ledger predicts); the earliest wheel, ``t_speed_limit`` if already reached, ``inf``
    when no wheel grows towards its limit or ``Omega_max`` is ``inf``.
    """
    scn = scenario if scenario is not None else result.scenario
    wmax = scn.wheels.Omega_max
    t = np.asarray(result.t, dtype=float)
    Om = np.asarray(result.Omega, dtype=float)
    inf = float("inf")
    if not np.isfinite(wmax) or t.size < 4:
        return {"t_speed_limit": inf, "t_saturation_est": inf}
    hit = np.flatnonzero(np.any(np.abs(Om) >= wmax * (1.0 - LIMIT_RTOL), axis=1))
    t_hit = float(t[hit[0]]) if hit.size else inf
    if hit.size:
        return {"t_speed_limit": t_hit, "t_saturation_est": t_hit}
    half = t >= 0.5 * (t[0] + t[-1])
    est = inf
    for j in range(Om.shape[1]):
        slope, icpt = np.polyfit(t[half], Om[half, j], 1)
        end = slope * t[-1] + icpt
        if slope != 0.0 and np.sign(slope) == np.sign(end):
            est = min(est, float(t[-1] + (wmax - abs(end)) / abs(slope)))
    return {"t_speed_limit": t_hit, "t_saturation_est": est}


def _failed_metrics(scn: Scenario, result) -> Metrics:
    """The metrics of a failed or truncated run: NaN everywhere but the scenario's bounds, ``has_nan = 1``."""
    nan = float("nan")
    nm, nw = int(result.eta.shape[1]), int(result.h_w.shape[1])
    bound = time_optimal_bound(scn)
    per_field = {"peak_eta_modes": (nan,) * nm, "eta_settle_modes": (nan,) * nm, "final_hw": (nan,) * nw,
                 "mpc_branch_fraction": (nan,) * 3, "has_nan": 1.0,
                 "t_min_bound": max(bound["t_min_phi"], bound["t_min_theta"], bound["t_min_psi"]), **bound}
    return Metrics(**{f.name: per_field.get(f.name, nan) for f in fields(Metrics)})


def compute_metrics(result, scenario: Scenario | None = None) -> Metrics:
    """Metrics of a :class:`flexsat.sim.SimResult` (spec §8); all NaN but the bounds for a failed run."""
    scn = scenario if scenario is not None else result.scenario
    t = result.t
    eul = result.euler_deg
    has_nan = not all(np.all(np.isfinite(a)) for a in (result.sigma_BN, result.omega_BN_B, result.eta, result.h_w))
    has_nan = has_nan or not getattr(result, "success", True)  # a non-finite or diverged run (SimResult.status)
    # the last sample the closed loop logs (every dt_log, at inner steps of dt_c; see flexsat.sim)
    dt_c = scn.controller.dt_c
    log_every = max(1, int(round(scn.sim.dt_log / dt_c))) if scn.sim.dt_log > dt_c else 1
    n_inner = int(round(scn.sim.t_final / dt_c))
    t_last = (n_inner // log_every) * log_every * dt_c
    truncated = t.size == 0 or t[-1] < t_last - 1e-9
    if truncated or has_nan:
        return _failed_metrics(scn, result)
    s2 = [settling_time(t, eul[:, i], rel=0.02) for i in range(3)]
    sa = [settling_time(t, eul[:, i], band=0.1) for i in range(3)]
    if truncated:
        s2 = sa = [float("inf")] * 3
    nm = result.eta.shape[1]
    peak_eta_modes = tuple(float(np.max(np.abs(result.eta[:, j]))) if t.size else float("nan") for j in range(nm))
    eta_settle_modes = tuple(
        float("inf") if truncated else settling_time(t, result.eta[:, j], rel=0.02) for j in range(nm)
    )
    lim = scn.wheels.tau_max
    tau_w = result.tau_w
    # the delivered wheel torque may exceed tau_max only by the bias fault and friction of the motor model
    allow = lim + float(np.max(np.abs(scn.faults.bias))) + 1e-6 * lim
    if scn.wheels.friction != "none":  # bearing friction adds to the net wheel torque
        allow += max(scn.wheels.f_coulomb, scn.wheels.f_static)
    breach = float(np.any(np.abs(tau_w) > allow + scn.wheels.b * np.max(np.abs(result.Omega), initial=0.0)))
    breach = max(breach, float(np.any(np.abs(result.tau_cmd) > lim * (1 + 1e-9))))
    bound = time_optimal_bound(scn)
    t_min = max(bound["t_min_phi"], bound["t_min_theta"], bound["t_min_psi"])
    settle = max(sa)
    if t.size:
        C = mrp_to_dcm(result.sigma_BN[-1])
        Hb = C @ result.H_N[-1]
        ledger_res = float(np.linalg.norm(result.H_N[-1] - result.H_N[0] - (result.ledger_N[-1] - result.ledger_N[0])))
        late = t >= t[-1] - 0.1 * scn.sim.t_final
        max_late = float(np.max(result.att_error_deg[late]))
    else:
        Hb = np.full(3, np.nan)
        ledger_res = max_late = float("nan")
    mpc = result.mpc
    if len(mpc.get("branch", [])):
        br = np.asarray(mpc["branch"])
        frac = tuple(float(np.mean(br == b)) for b in range(3))
        itmed = float(np.median(mpc["iterations"]))
    else:
        frac = (float("nan"),) * 3
        itmed = float("nan")
    return Metrics(
        settle_2pct_phi=s2[0], settle_2pct_theta=s2[1], settle_2pct_psi=s2[2],
        settle_abs_phi=sa[0], settle_abs_theta=sa[1], settle_abs_psi=sa[2],
        settle_time=settle,
        peak_torque=float(np.max(np.abs(result.u_delivered))) if t.size else float("nan"),
        peak_torque_cmd=float(np.max(np.abs(result.u_c))) if t.size else float("nan"),
        torque_limit_breach=breach,
        peak_eta=max(peak_eta_modes) if nm else 0.0,
        eta_settle=max(eta_settle_modes) if nm else 0.0,
        final_error_deg=float(result.att_error_deg[-1]) if t.size else float("nan"),
        max_error_late_deg=max_late,
        final_hw_norm=float(np.linalg.norm(result.h_w[-1])) if t.size else float("nan"),
        final_Hb_norm=float(np.linalg.norm(Hb)),
        ledger_residual=ledger_res,
        peak_up=float(np.max(np.abs(result.u_p))) if t.size else float("nan"),
        has_nan=float(has_nan or truncated),
        t_min_bound=t_min,
        settle_over_bound=settle / t_min if t_min > 0 else float("inf"),
        peak_eta_modes=peak_eta_modes, eta_settle_modes=eta_settle_modes,
        final_hw=tuple(float(v) for v in result.h_w[-1]) if t.size else (),
        mpc_branch_fraction=frac, qp_iterations_median=itmed,
        peak_hw_norm=float(np.max(np.linalg.norm(result.h_w, axis=1))) if t.size else float("nan"),
        **limit_fractions(result, scn),
        **saturation_times(result, scn),
        **bound,
    )
