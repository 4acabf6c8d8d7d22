"""Run metrics and the physical time-optimal bound (docs/model.md §8, docs/deviations.md R4).

Settling-time definitions (docs/model.md §8, [C]; the paper never defines settling):

* ``settle_2pct_<axis>``: the last time ``|angle(t)| > 0.02 max_t |angle|`` (relative band);
* ``settle_abs_<axis>``: the last time ``|angle(t)| > 0.1 deg`` (absolute band, robust to small
  steady offsets);
* a signal that is still outside its band at the end of the run has settling time ``inf``
  (``settled`` is then false).

The per-axis reference time (:func:`per_axis_reference_time`, formerly called the time-optimal bound; the
reproduction tables keep that label and its numbers) is the bang-bang rest-to-rest time of a rigid single
axis, ``t_min = 2 sqrt(theta J_ii / u_i)`` with the *truth* inertia and the *delivered* (faulted) authority
``u_i = e_i tau_max`` (docs/deviations.md R4). It is a yardstick, **not a bound**: a coupled 3-axis slew can beat it
(S1's theta settles at 0.74x it). The true lower bound on a rest-to-rest slew is :func:`slew_lower_bound`
(docs/guidance.md): ``T >= 2 sqrt(Theta J_min / u_max)`` from the momentum the torque norm can build, valid
for any path.

Tracking metrics (:func:`tracking_metrics`, docs/guidance.md) are computed on arrays: the pointing error
``sigma_BR`` against the reference, the error against the final target per axis, the modal energy after a
slew ends and the peak torque.

Saturation diagnostics (:func:`limit_fractions`): the fraction of the logged samples at which a wheel
is at its torque, voltage or speed limit (``frac_torque_limit``, ``frac_voltage_limit``,
``frac_speed_limit``), the peak wheel momentum norm ``peak_hw_norm`` and when the wheels reach their speed
limit (:func:`saturation_times`: ``t_speed_limit`` observed, ``t_saturation_est`` extrapolated).

Step response (:func:`step_response`, python-control ``step_info`` for a rotation): ``rise_time`` (90 % to 10 %
of the initial error to the target), ``overshoot_pct``, and beside them ``peak_rate_deg_s``, ``peak_wheel_speed``,
``peak_hw_norm``, ``time_torque_limit`` / ``time_voltage_limit`` / ``time_speed_limit`` (s at each limit) and
``peak_tracking_error_deg`` (the largest principal angle of ``sigma_BR``).

The one metric set (:func:`run_metrics`) is :class:`Metrics` plus, where the run has them, the hold-phase APE /
RPE / knowledge error, the wheel-imbalance jitter and the ``track_*`` tracking metrics; ``flexsat simulate``,
``flexsat compare``, campaigns and ``flexsat.run_metrics`` all report it, every name with its unit in
:data:`METRIC_UNITS`.

A run that did not succeed (``SimResult.success`` false: non-finite or diverged) or whose log
stops before ``sim.t_final`` has no metrics: every metric computed from the trajectory is NaN
(never a finite-looking number from truncated data), ``has_nan`` is 1, and only the bounds
``t_min_*``, which depend on the scenario alone, are kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from flexsat.attitude import mrp_principal_angle, mrp_to_dcm, mrp_to_euler321
from flexsat.params import Scenario

__all__ = ["Metrics", "compute_metrics", "settling_time", "time_optimal_bound", "per_axis_reference_time",
           "slew_lower_bound", "disturbance_bound", "TrackingMetrics", "tracking_metrics", "tracking_metrics_of",
           "limit_fractions", "saturation_times", "hold_jitter", "AXES", "reference_target", "step_response",
           "METRIC_UNITS", "metric_unit", "metric_units", "pointing_metrics", "jitter_metrics", "run_metrics"]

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


def reference_target(scenario: Scenario) -> np.ndarray:
    """The attitude the run is commanded to, as an MRP of R relative to N: 0 for ``regulate``, ``reference.target``
    for ``inertial`` and ``slew``, the last schedule target, and the reference at t = 0 for the moving references
    (``spin``, ``nadir``, ``hill``)."""
    from flexsat.guidance import build_reference, reference_attitude

    r = scenario.reference
    if r.kind == "regulate":
        return np.zeros(3)
    if r.kind in ("inertial", "slew"):
        return np.asarray(reference_attitude(r.attitude_kind, r.target), dtype=float)
    if r.kind == "schedule":
        return np.asarray(reference_attitude(r.attitude_kind, np.atleast_2d(r.targets)[-1]), dtype=float)
    return np.asarray(build_reference(scenario).at(0.0).sigma_RN, dtype=float)


def per_axis_reference_time(scenario: Scenario) -> dict[str, float]:
    """Rigid bang-bang rest-to-rest times per axis for the scenario's IC (docs/deviations.md R4): reference times, no bound.

    Returns ``t_min_phi``, ``t_min_theta``, ``t_min_psi`` (per axis, the 3-2-1 Euler angle on that axis of the
    rotation from the initial attitude to the run's target, :func:`reference_target`; to the origin when
    regulating) and ``t_min_eigen`` (eigen-axis slew with the per-axis box).
    A coupled slew can settle faster than these (module docstring); the true bound is
    :func:`slew_lower_bound`.
    """
    J = scenario.truth_spacecraft().J_s
    u = _authority(scenario)
    sigma0 = np.asarray(scenario.initial.sigma_BN, dtype=float)
    if scenario.reference.kind != "regulate":  # the rotation still to fly: from the IC to the target
        sigma0 = _rows_subtract(sigma0, reference_target(scenario))[0]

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


#: The old name of :func:`per_axis_reference_time` (the reproduction tables print it as "time-optimal bound").
time_optimal_bound = per_axis_reference_time


def disturbance_bound(scenario: Scenario) -> float:
    """Largest norm of the scenario's external torque plus the fault biases, N m (a valid upper bound).

    eq78: ``|d|^2 = A_d^2 (p^2 + 2 p + 3)`` with ``p = cos + sin <= sqrt(2)``, so ``|d| <= A_d sqrt(5 + 2 sqrt 2)``;
    constant: ``|d|``; the biases add at most ``sum |u_bar_i|`` (unit spin axes).
    """
    d = scenario.disturbance
    out = {"none": 0.0, "constant": float(np.linalg.norm(d.constant)),
           "eq78": d.amplitude * float(np.sqrt(5.0 + 2.0 * np.sqrt(2.0)))}[d.kind]
    return out + float(np.sum(np.abs(scenario.faults.bias)))


def slew_lower_bound(scenario: Scenario, sigma_0=None, sigma_f=None) -> float:
    """True lower bound on the time of a rest-to-rest slew of the *truth* plant (docs/guidance.md), s.

    ``T >= 2 sqrt(Theta J_min / (u_max + d_max))`` (:func:`flexsat.guidance.slew.slew_time_lower_bound`) with
    ``Theta`` the principal angle from ``sigma_0`` (default: the initial attitude) to ``sigma_f`` (default: the
    reference's final target: 0 for regulate, ``reference.target`` for inertial and slew, the last schedule
    target), ``J_min`` the smallest eigenvalue of the truth inertia, ``u_max`` the largest body-torque norm of
    the *delivered* (faulted) box and ``d_max`` :func:`disturbance_bound`. It holds for any path and any
    controller of the rigid body.
    """
    from flexsat.guidance import reference_attitude
    from flexsat.guidance.slew import eigen_axis, max_torque_norm, slew_time_lower_bound

    s0 = scenario.initial.sigma_BN if sigma_0 is None else np.asarray(sigma_0, dtype=float)
    if sigma_f is None:
        r = scenario.reference
        if r.kind == "regulate":
            sigma_f = np.zeros(3)
        elif r.kind in ("inertial", "slew"):
            sigma_f = reference_attitude(r.attitude_kind, r.target)
        elif r.kind == "schedule":
            sigma_f = reference_attitude(r.attitude_kind, np.atleast_2d(r.targets)[-1])
        else:
            raise ValueError(f"reference.kind {r.kind!r} has no final target: give sigma_f")
    _, angle = eigen_axis(s0, np.asarray(sigma_f, dtype=float))
    u = max_torque_norm(scenario.wheels.axes, float(scenario.wheels.tau_max), scenario.faults.effectiveness)
    return slew_time_lower_bound(angle, scenario.truth_spacecraft().J_s, u + disturbance_bound(scenario))


@dataclass(frozen=True)
class TrackingMetrics:
    """Metrics of a tracking run (docs/guidance.md; times in s from the run's start, angles in deg).

    ``peak_error_slew_deg``: largest principal angle of ``sigma_BR`` while the slew runs (``t_start <= t <=
    t_end``); ``settle_<axis>``: last time the 3-2-1 angle of the error against the *final* target leaves the
    ``band_deg`` band (``inf`` if still outside at the end); ``settle_time``: their maximum;
    ``final_error_deg``: principal angle of ``sigma_BR`` at the last sample; ``modal_energy_end``: total modal
    energy ``sum (eta_dot_j^2 + w_j^2 eta_j^2) / 2`` at the first sample at or after ``t_end``;
    ``vib_settle``: last time the modal energy exceeds ``vib_rel^2`` times its peak over the run (``inf`` if at
    the end), ``vib_settle_after_slew = vib_settle - t_end``; ``peak_torque``: largest ``|tau|``;
    ``lower_bound``: the true slew bound given by the caller (NaN if not).
    """

    peak_error_slew_deg: float
    settle_phi: float
    settle_theta: float
    settle_psi: float
    settle_time: float
    final_error_deg: float
    modal_energy_end: float
    vib_settle: float
    vib_settle_after_slew: float
    peak_torque: float
    t_slew_start: float
    t_slew_end: float
    lower_bound: float

    def as_dict(self) -> dict[str, float]:
        """``name -> float``."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}


def _rows_subtract(sigma, sigma_ref) -> np.ndarray:
    from flexsat.guidance.reference import mrp_subtract_rows

    return mrp_subtract_rows(np.asarray(sigma, float).reshape(-1, 3), np.asarray(sigma_ref, float).reshape(-1, 3))


def tracking_metrics(t, sigma_BN, sigma_RN, eta, eta_dot, tau, *, omega_f, t_slew_start: float = 0.0,
                     t_slew_end: float | None = None, band_deg: float = 0.1, vib_rel: float = 0.02,
                     lower_bound: float = float("nan")) -> TrackingMetrics:
    """:class:`TrackingMetrics` from logged arrays (each ``(n, ...)`` on the grid ``t``).

    ``sigma_RN``: the reference (its last row is the final target); ``tau``: wheel torques ``(n, n_wheels)``
    (commanded or delivered); ``omega_f``: the modal frequencies of the energy (truth or nominal, rad/s);
    ``t_slew_end`` defaults to ``t_slew_start`` (a step).
    """
    from flexsat.attitude import mrp_principal_angle

    t = np.asarray(t, dtype=float)
    t_end = float(t_slew_start if t_slew_end is None else t_slew_end)
    sig, ref = np.asarray(sigma_BN, float), np.asarray(sigma_RN, float)
    err = _rows_subtract(sig, ref)
    ang = np.degrees([mrp_principal_angle(e) for e in err])
    during = (t >= t_slew_start) & (t <= t_end)
    peak = float(np.max(ang[during])) if np.any(during) else float(ang[np.searchsorted(t, t_slew_start)
                                                                       if t_slew_start <= t[-1] else -1])
    to_final = _rows_subtract(sig, np.broadcast_to(ref[-1], ref.shape))
    eul = np.degrees(np.array([mrp_to_euler321(e) for e in to_final]))
    st = [settling_time(t, eul[:, i], band=band_deg) for i in range(3)]
    w = np.atleast_1d(np.asarray(omega_f, float))
    eta, eta_dot = np.asarray(eta, float).reshape(t.size, -1), np.asarray(eta_dot, float).reshape(t.size, -1)
    E = 0.5 * np.sum(eta_dot**2 + (w[None, :] * eta) ** 2, axis=1) if w.size else np.zeros(t.size)
    k_end = int(np.searchsorted(t, t_end - 1e-12))
    E_end = float(E[min(k_end, t.size - 1)])
    vib = settling_time(t, np.sqrt(E), band=vib_rel * float(np.sqrt(np.max(E)))) if np.max(E) > 0 else float(t[0])
    return TrackingMetrics(
        peak_error_slew_deg=peak, settle_phi=st[0], settle_theta=st[1], settle_psi=st[2], settle_time=max(st),
        final_error_deg=float(ang[-1]), modal_energy_end=E_end, vib_settle=vib, vib_settle_after_slew=vib - t_end,
        peak_torque=float(np.max(np.abs(tau))) if np.size(tau) else float("nan"), t_slew_start=float(t_slew_start),
        t_slew_end=t_end, lower_bound=float(lower_bound))


def tracking_metrics_of(result, *, band_deg: float = 0.1, vib_rel: float = 0.02) -> TrackingMetrics:
    """:func:`tracking_metrics` of a :class:`flexsat.sim.SimResult`: its logged reference (``sigma_RN``; zeros
    when the run has none), the slew times of its reference (a slew, the last leg of a schedule, else 0), the
    delivered wheel torques ``tau_w`` and the truth modal frequencies; ``lower_bound`` is
    :func:`slew_lower_bound` where the reference has a final target."""
    from flexsat.guidance import build_reference

    scn = result.scenario
    ref = build_reference(scn)
    plan = getattr(ref, "plan", None)
    if plan is None and getattr(ref, "legs", None) and hasattr(ref.legs[-1], "plan"):
        plan = ref.legs[-1].plan
    t0, t1 = (plan.t_start, plan.t_end) if plan is not None else (0.0, 0.0)
    sigma_RN = getattr(result, "sigma_RN", None)
    if sigma_RN is None:
        sigma_RN = np.zeros_like(result.sigma_BN)
    try:
        lb = slew_lower_bound(scn)
    except ValueError:
        lb = float("nan")
    return tracking_metrics(result.t, result.sigma_BN, sigma_RN, result.eta, result.eta_dot, result.tau_w,
                            omega_f=scn.truth_spacecraft().modes.omega_f, t_slew_start=t0, t_slew_end=t1,
                            band_deg=band_deg, vib_rel=vib_rel, lower_bound=lb)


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
    overshoot_pct: float
    rise_time: float
    peak_rate_deg_s: float
    peak_wheel_speed: float
    time_torque_limit: float
    time_voltage_limit: float
    time_speed_limit: float
    peak_tracking_error_deg: float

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


def hold_jitter(result, t_from: float, window: float = 1.0) -> dict[str, float]:
    """Pointing stability during a hold from ``t_from`` to the end (docs/momentum.md, "Wheel imbalance (jitter)").

    ``err_max_arcsec``, ``err_p95_arcsec``: maximum and 95th percentile of the principal angle of ``sigma_BR``;
    ``rate_jitter_rms``: RMS over the axes and samples of ``omega_BN_B`` minus its centred moving mean over
    ``window`` s (the part faster than ``1 / window``; the ends, half a window each, left out), rad/s;
    ``T_jit_max``: peak norm of the logged wheel-imbalance torque (0 without it), N m.
    """
    t = np.asarray(result.t, dtype=float)
    k = t >= t_from
    if np.count_nonzero(k) < 3:
        raise ValueError(f"no hold samples after t_from = {t_from!r} s")
    err = np.degrees([mrp_principal_angle(s) for s in np.asarray(result.sigma_BR, float)[k]]) * 3600.0
    w = np.asarray(result.omega_BN_B, dtype=float)[k]
    n = max(1, int(round(window / float(t[1] - t[0])))) | 1  # odd: centred on each sample
    if w.shape[0] <= 2 * n:
        raise ValueError(f"the hold ({w.shape[0]} samples) is shorter than two windows of {window!r} s")
    mean = np.column_stack([np.convolve(w[:, i], np.ones(n) / n, mode="same") for i in range(3)])
    hf = (w - mean)[n:-n]
    T = np.asarray(result.T_jit, dtype=float)
    return {"err_max_arcsec": float(np.max(err)), "err_p95_arcsec": float(np.percentile(err, 95.0)),
            "rate_jitter_rms": float(np.sqrt(np.mean(hf**2))),
            "T_jit_max": float(np.max(np.linalg.norm(T, axis=1))) if T.size else 0.0}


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


def _target_error_rows(scenario: Scenario, t, sigma_BN) -> np.ndarray:
    """MRP rows of the attitude relative to the run's final target (the attitude itself when regulating)."""
    if scenario.reference.kind == "regulate":
        return np.asarray(sigma_BN, dtype=float).reshape(-1, 3)
    from flexsat.guidance import build_reference

    ref = build_reference(scenario)
    if ref.kind in ("spin", "nadir", "hill"):
        sig_ref = ref.sample(np.asarray(t, dtype=float)).sigma_RN
    else:
        sig_ref = np.broadcast_to(ref.at(float(t[-1])).sigma_RN, (np.size(t), 3))
    return _rows_subtract(sigma_BN, sig_ref)


def step_response(t, sigma_err) -> dict[str, float]:
    """Step-response figures of an attitude manoeuvre (python-control ``step_info`` for a rotation).

    ``sigma_err``: MRP rows of the attitude relative to the final target (``(n, 3)``). ``rise_time``: time the
    principal angle of the error takes to fall from 90 % to 10 % of its initial value, s; ``overshoot_pct``:
    the largest, over the axes whose initial 3-2-1 error angle is at least 1 % of the largest, excursion past
    the target against the initial error on that axis, ``100 max(0, -sign(e_0) e(t)) / |e_0|``, %. Both NaN
    without a step (initial error below 1e-6 deg).
    """
    t = np.asarray(t, dtype=float)
    err = np.asarray(sigma_err, dtype=float).reshape(-1, 3)
    nan = float("nan")
    if t.size < 2:
        return {"overshoot_pct": nan, "rise_time": nan}
    ang = np.degrees([mrp_principal_angle(e) for e in err])
    a0 = float(ang[0])
    if not a0 > 1e-6:
        return {"overshoot_pct": nan, "rise_time": nan}
    hi = np.flatnonzero(ang <= 0.9 * a0)
    lo = np.flatnonzero(ang <= 0.1 * a0)
    rise = float(t[lo[0]] - t[hi[0]]) if lo.size and hi.size else float("inf")
    eul = np.degrees(np.array([mrp_to_euler321(e) for e in err]))
    e0 = eul[0]
    big = np.abs(e0) >= 0.01 * np.max(np.abs(e0))
    over = 0.0
    for i in np.flatnonzero(big):
        past = float(np.max(-np.sign(e0[i]) * eul[:, i]))
        over = max(over, 100.0 * max(0.0, past) / abs(float(e0[i])))
    return {"overshoot_pct": over, "rise_time": rise}


def _failed_metrics(scn: Scenario, result) -> Metrics:
    """The metrics of a failed or truncated run: NaN everywhere but the scenario's bounds, ``has_nan = 1``."""
    nan = float("nan")
    nm, nw = int(result.eta.shape[1]), int(result.h_w.shape[1])
    bound = time_optimal_bound(scn)
    per_field = {"peak_eta_modes": (nan,) * nm, "eta_settle_modes": (nan,) * nm, "final_hw": (nan,) * nw,
                 "mpc_branch_fraction": (nan,) * 3, "has_nan": 1.0,
                 "t_min_bound": max(bound["t_min_phi"], bound["t_min_theta"], bound["t_min_psi"]), **bound}
    return Metrics(**{f.name: per_field.get(f.name, nan) for f in fields(Metrics)})


def target_error_euler_deg(scenario: Scenario, t, sigma_BN) -> np.ndarray:
    """3-2-1 Euler angles (deg, ``(n, 3)``) of the attitude error the settling metrics use with a reference:
    against the *final* target for references that end at rest on one (inertial, slew, schedule), against the
    moving reference (``sigma_BR``) for spin, nadir and hill."""
    t = np.asarray(t, dtype=float)
    err = _target_error_rows(scenario, t, sigma_BN)
    return np.degrees(np.array([mrp_to_euler321(e) for e in err])).reshape(t.size, 3)


def compute_metrics(result, scenario: Scenario | None = None) -> Metrics:
    """Metrics of a :class:`flexsat.sim.SimResult` (docs/model.md §8); all NaN but the bounds for a failed run.

    With a reference other than ``regulate`` the settling times use :func:`target_error_euler_deg` (the error
    to the target) instead of the Euler angles of ``sigma_BN``."""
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
    if scn.reference.kind != "regulate":  # settle on the error to the target (docs/guidance.md)
        eul = target_error_euler_deg(scn, t, result.sigma_BN)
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
    lim_frac = limit_fractions(result, scn)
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
        **lim_frac,
        **saturation_times(result, scn),
        **bound,
        **step_response(t, _target_error_rows(scn, t, result.sigma_BN)),
        peak_rate_deg_s=float(np.degrees(np.max(np.linalg.norm(result.omega_BN_B, axis=1)))),
        peak_wheel_speed=float(np.max(np.abs(result.Omega))) if np.size(result.Omega) else 0.0,
        **{f"time_{k[5:]}": v * float(t[-1] - t[0]) for k, v in lim_frac.items()},
        peak_tracking_error_deg=float(np.max(result.att_error_deg)),
    )


# ------------------------------------------------------------------------------ the one metric set, with units
#: The unit of every metric of :func:`run_metrics` (the fields of :class:`Metrics`, the hold-phase pointing and
#: jitter figures, and ``track_<name>`` for :class:`TrackingMetrics`). Per-mode and per-wheel fields
#: (``peak_eta_modes_1``, ``final_hw_2``, ``mpc_branch_fraction_0``) take the unit of their field. ``-``:
#: dimensionless; a fraction is in ``-``, a percentage in ``%``.
METRIC_UNITS: dict[str, str] = {
    **{f"settle_{b}_{a}": "s" for b in ("2pct", "abs") for a in AXES},
    "settle_time": "s", "peak_torque": "N m", "peak_torque_cmd": "N m", "torque_limit_breach": "-",
    "peak_eta": "kg^1/2 m", "eta_settle": "s", "final_error_deg": "deg", "max_error_late_deg": "deg",
    "final_hw_norm": "N m s", "final_Hb_norm": "N m s", "ledger_residual": "N m s", "peak_up": "-", "has_nan": "-",
    "t_min_bound": "s", **{f"t_min_{a}": "s" for a in AXES}, "t_min_eigen": "s", "settle_over_bound": "-",
    "peak_eta_modes": "kg^1/2 m", "eta_settle_modes": "s", "final_hw": "N m s", "mpc_branch_fraction": "-",
    "qp_iterations_median": "-", "frac_torque_limit": "-", "frac_voltage_limit": "-", "frac_speed_limit": "-",
    "peak_hw_norm": "N m s", "t_speed_limit": "s", "t_saturation_est": "s",
    "overshoot_pct": "%", "rise_time": "s", "peak_rate_deg_s": "deg/s", "peak_wheel_speed": "rad/s",
    "time_torque_limit": "s", "time_voltage_limit": "s", "time_speed_limit": "s", "peak_tracking_error_deg": "deg",
    # hold phase (run_metrics): pointing on estimates, wheel-imbalance jitter
    "hold_from_s": "s", "ape_p95_arcsec": "arcsec", "rpe_p95_arcsec": "arcsec", "knowledge_p95_arcsec": "arcsec",
    "knowledge_rms_arcsec": "arcsec", "hold_error_p95_arcsec": "arcsec", "hold_rate_jitter_rms": "rad/s",
    "T_jit_max": "N m",
    # tracking (TrackingMetrics, prefixed track_)
    "track_peak_error_slew_deg": "deg", **{f"track_settle_{a}": "s" for a in AXES}, "track_settle_time": "s",
    "track_final_error_deg": "deg", "track_modal_energy_end": "J", "track_vib_settle": "s",
    "track_vib_settle_after_slew": "s", "track_peak_torque": "N m", "track_t_slew_start": "s",
    "track_t_slew_end": "s", "track_lower_bound": "s",
    # compare (flexsat.report.compare)
    "settle_2pct": "s", "torque_effort": "N^2 m^2 s", "electrical_energy": "J", "wall_time": "s",
}


def metric_unit(name: str) -> str:
    """The unit of metric ``name`` (:data:`METRIC_UNITS`; ``peak_eta_modes_2`` -> the unit of ``peak_eta_modes``);
    ``""`` for a name flexsat does not define (a user run function's own metric)."""
    if name in METRIC_UNITS:
        return METRIC_UNITS[name]
    from flexsat.fdir_metrics import FDIR_METRIC_UNITS

    if name in FDIR_METRIC_UNITS:
        return FDIR_METRIC_UNITS[name]
    from flexsat.sensor_fdir_metrics import SENSOR_FDIR_METRIC_UNITS

    if name in SENSOR_FDIR_METRIC_UNITS:
        return SENSOR_FDIR_METRIC_UNITS[name]
    stem, _, idx = name.rpartition("_")
    if idx.isdigit() and stem in METRIC_UNITS:
        return METRIC_UNITS[stem]
    return ""


def metric_units(names) -> dict[str, str]:
    """``name -> unit`` for the names flexsat defines (:func:`metric_unit`); unknown names are left out."""
    return {n: u for n in names if (u := metric_unit(n))}


def _hold_start(metrics: dict[str, float]) -> float:
    settle = [metrics.get(f"settle_abs_{a}", float("nan")) for a in AXES]
    return max(settle) if all(np.isfinite(v) for v in settle) else float("inf")


def pointing_metrics(result, metrics: dict[str, float]) -> dict[str, float]:
    """APE, RPE (over ``navigation.rpe_window``) and knowledge error, 95th percentiles in arcsec, over the hold
    phase from the slowest 0.1 deg settling time to the end (flexsat.navigation.metrics.pointing_summary);
    empty when the run did not settle before its end."""
    from flexsat.navigation.metrics import pointing_summary

    t_from = _hold_start(metrics)
    if not np.isfinite(t_from) or t_from >= float(result.t[-1]):
        return {}
    ps = pointing_summary(result, t_from=t_from, q=95.0)
    return {"hold_from_s": t_from, "ape_p95_arcsec": ps["ape_p"], "rpe_p95_arcsec": ps["rpe_p"],
            "knowledge_p95_arcsec": ps.get("ke_p", float("nan")),
            "knowledge_rms_arcsec": ps.get("ke_rms", float("nan"))}


def jitter_metrics(result, metrics: dict[str, float]) -> dict[str, float]:
    """With the wheel imbalance on: the hold phase's pointing stability (docs/momentum.md, "Wheel imbalance
    (jitter)"; :func:`hold_jitter`) from the slowest 0.1 deg settling time to the end: the 95th percentile of the
    error (arcsec), the RMS rate jitter faster than 1 Hz (rad/s) and the peak imbalance torque (N m). Empty when
    the run did not settle or the hold is shorter than a few seconds."""
    t_from = _hold_start(metrics)
    if not np.isfinite(t_from):
        return {}
    try:
        hj = hold_jitter(result, t_from=t_from)
    except ValueError:  # too short a hold
        return {}
    return {"hold_from_s": t_from, "hold_error_p95_arcsec": hj["err_p95_arcsec"],
            "hold_rate_jitter_rms": hj["rate_jitter_rms"], "T_jit_max": hj["T_jit_max"]}


def run_metrics(result, scenario: Scenario | None = None) -> dict[str, float]:
    """The one metric set of a run, ``name -> float`` (units: :func:`metric_unit`), that ``flexsat simulate``,
    ``flexsat compare``, campaigns and ``flexsat.simulate(...).metrics()`` share.

    :func:`compute_metrics` (settling, peaks, the step response, the limits, the ledgers); on estimates, the hold
    phase's APE / RPE / knowledge error (:func:`pointing_metrics`); with the wheel imbalance, its jitter
    (:func:`jitter_metrics`); with a reference other than ``regulate``, :func:`tracking_metrics_of` as
    ``track_<name>`` (NaN when the run did not succeed). A failed run keeps the NaN of :func:`compute_metrics`
    and no hold-phase figures.
    """
    scn = scenario if scenario is not None else result.scenario
    out = compute_metrics(result, scn).as_dict()
    ok = out["has_nan"] == 0.0
    if ok and getattr(result, "navigation", None) is not None:
        out.update(pointing_metrics(result, out))
    if ok and scn.wheels.imbalance != "none":
        out.update(jitter_metrics(result, out))
    if scn.reference.kind != "regulate":
        track = tracking_metrics_of(result).as_dict() if ok else None
        out.update({f"track_{f.name}": (track[f.name] if track is not None else float("nan"))
                    for f in fields(TrackingMetrics)})
    if scn.fdir.enabled or scn.wheel_faults.any:  # the injected wheel fault and the FDIR step's answer
        from flexsat.fdir_metrics import fdir_metrics

        out.update(fdir_metrics(result, scn))
    if scn.sensor_fdir.enabled or scn.sensor_faults.any:  # the injected sensor fault and the sensor FDIR's answer
        from flexsat.sensor_fdir_metrics import sensor_fdir_metrics

        out.update(sensor_fdir_metrics(result, scn))
    return out
