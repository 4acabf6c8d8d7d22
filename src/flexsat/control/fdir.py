"""Wheel fault detection, isolation and recovery (FDIR) as flight software (docs/fdir.md).

The FDIR step runs once per inner period, after the controller's update and before the command is held
for the period (:func:`flexsat.fused.fused_periods` and the Python driver of :func:`flexsat.sim.simulate`
call the same kernel, :func:`fdir_step`), for any controller. It sees what flight software sees: the wheel
commands it issued, the tachometers (``Omega``) and the gyro (``omega``), with the nominal wheel data
(spin axes, axial inertias, the current loop's time constant); never the truth plant.

Residual of wheel ``j`` over the period ``[t_{k-1}, t_k]`` (docs/fdir.md §2)::

    h_j(k)  = I_w,j (g_j . omega(k) + Omega_j(k))          absolute axial momentum, measured
    r_j(k)  = (h_j(k) - h_j(k-1)) / dt_c - tbar_j(k-1)     measured minus expected axial torque

with ``tbar`` the mean over the period of the nominal first-order current loop driven by the held command
(time constant ``1 / (R_a / L_a + 1 / tau_c)`` of the analog loop's linear range; the friction feed-forward cancels the viscous friction nominally). A two-sided CUSUM
on ``z = r / sigma`` per wheel, ``g+ = max(0, g+ + z - k)``, ``g- = max(0, g- - z - k)``, alarms at ``h``;
``k = min_fault / (2 sigma)`` and ``h`` from the configured false-alarm rate (:func:`cusum_threshold`).
The wheel whose test fires is isolated (each residual involves one tachometer and the common gyro only);
recovery commands it off (the plant's power switch) and re-allocates every later command on the others:
``tau <- P_j tau`` with ``P_j = pinv(G_-j) G`` (the same body torque ``-G tau`` from the remaining
columns), scaled down as a whole if a wheel would exceed ``tau_max`` (direction kept).

``fd`` is ``None`` when ``fdir.enabled`` is false: :func:`fdir_step` then compiles to nothing and the run is
bit-identical to a run without FDIR.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.core import types
from numba.extending import overload

__all__ = ["FdirModel", "EVENT_NAMES", "fdir_model", "fdir_step", "fdir_events", "fdir_summary", "cusum_threshold",
           "MAX_EVENTS"]

#: Event codes of the FDIR log (column 1 of ``FdirModel.events``).
EVENT_NAMES = {1: "detection", 2: "isolation", 3: "reconfiguration"}
#: Rows of the event log of one run.
MAX_EVENTS = 64

_JIT = dict(cache=True, error_model="numpy")


class FdirModel(NamedTuple):
    """The FDIR step's data (nominal) and memory (arrays updated in place).

    ``G`` (3, n) nominal spin axes; ``I_w`` (n,) nominal axial inertias, kg m^2; ``tau_max`` N m; ``dt_c`` s;
    ``motor`` (8,) the nominal DC motor ``[R_a, L_a, K_m, K_b, e_max, tau_c, b_hat, dc]`` (``dc`` 0 for the ideal
    actuator) integrated in ``n_m`` Euler sub-steps a period; ``P`` (n, n, n) the re-allocation of each isolated wheel; ``spans`` (n,) 1.0 where the other wheels
    still span 3-D (else that wheel is isolated but kept); ``sigma`` N m, ``k``, ``h``
    the CUSUM's scale, drift and threshold; ``reconfigure``; memory: ``h_prev``, ``tau_prev``, ``i_hat`` (the nominal model's currents),
    ``g_pos``, ``g_neg``, ``g_peak`` (the largest statistic so far), ``isolated`` (n,), ``st`` (3,) ``[initialised, events, reallocated wheel or -1]``,
    ``events`` (MAX_EVENTS, 3) rows ``[t, code, wheel]``, ``residual`` (n,) the last residuals, N m;
    ``off`` (n,) the plant's power switches (the same array as the plant's, the command channel)."""

    G: np.ndarray
    I_w: np.ndarray
    tau_max: float
    dt_c: float
    motor: np.ndarray
    n_m: int
    P: np.ndarray
    spans: np.ndarray
    sigma: float
    k: float
    h: float
    reconfigure: bool
    h_prev: np.ndarray
    Om_prev: np.ndarray
    tau_prev: np.ndarray
    i_hat: np.ndarray
    g_pos: np.ndarray
    g_neg: np.ndarray
    g_peak: np.ndarray
    isolated: np.ndarray
    st: np.ndarray
    events: np.ndarray
    residual: np.ndarray
    off: np.ndarray


def cusum_threshold(k: float, arl0: float) -> float:
    """The CUSUM threshold ``h`` whose in-control average run length is ``arl0`` samples for a standardised
    Gaussian residual and drift ``k`` (Siegmund's approximation, ``b = h + 1.166``:
    ``ARL0 = (exp(2 k b) - 2 k b - 1) / (2 k^2)``), by bisection."""
    def arl(h):
        b = h + 1.166
        return (math.expm1(2.0 * k * b) - 2.0 * k * b) / (2.0 * k * k)

    lo, hi = 0.0, 1.0
    while arl(hi) < arl0:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if arl(mid) < arl0:
            lo = mid
        else:
            hi = mid
    return hi


def fdir_model(scenario, off: np.ndarray) -> FdirModel | None:
    """The :class:`FdirModel` of a scenario (nominal data only), sharing ``off`` with the plant; ``None`` when
    ``fdir.enabled`` is false."""
    f = scenario.fdir
    if not f.enabled:
        return None
    w = scenario.wheels
    G = np.ascontiguousarray(w.axes, dtype=float)
    nw = G.shape[1]
    dt_c = float(scenario.controller.dt_c)
    dc = w.actuator == "dc_motor"
    motor = np.array([w.R_a, w.L_a, w.K_m, w.K_b, w.e_max, w.tau_c, w.b_hat, 1.0 if dc else 0.0], dtype=float)
    # Euler sub-steps of at most a tenth of the analog loop's time constant 1 / (R_a / L_a + 1 / tau_c)
    tau_i = 1.0 / (float(w.R_a) / float(w.L_a) + 1.0 / float(w.tau_c))
    n_m = max(1, int(math.ceil(dt_c / (0.1 * tau_i)))) if dc else 1
    P = np.zeros((nw, nw, nw))
    spans = np.zeros(nw)
    for j in range(nw):
        Gr = G.copy()
        Gr[:, j] = 0.0
        spans[j] = 1.0 if np.linalg.svd(Gr, compute_uv=False)[2] >= 1e-3 else 0.0
        P[j] = np.linalg.pinv(Gr) @ G
        P[j][j, :] = 0.0
    k = float(f.min_fault) / (2.0 * float(f.sigma_residual))
    # 2 n one-sided tests; ARL0 in samples so that their alarms add up to the configured rate
    arl0 = 2.0 * nw * 3600.0 / (float(f.false_alarms_per_hour) * dt_c)
    h = cusum_threshold(k, arl0)
    z = np.zeros
    return FdirModel(G=G, I_w=np.ascontiguousarray(w.I_w, dtype=float), tau_max=float(w.tau_max), dt_c=dt_c,
                     motor=motor, n_m=n_m, P=P, spans=spans, sigma=float(f.sigma_residual), k=k, h=h, reconfigure=bool(f.reconfigure),
                     h_prev=z(nw), Om_prev=z(nw), tau_prev=z(nw), i_hat=z(nw), g_pos=z(nw), g_neg=z(nw), g_peak=z(nw), isolated=z(nw),
                     st=np.array([0.0, 0.0, -1.0]), events=z((MAX_EVENTS, 3)), residual=z(nw), off=off)


@njit(**_JIT)
def _log_event(fd, t, code, j):
    """Append the event ``(t, code, wheel j)`` to the log (dropped when it is full)."""
    n = int(fd.st[1])
    if n < fd.events.shape[0]:
        fd.events[n, 0] = t
        fd.events[n, 1] = code
        fd.events[n, 2] = j
        fd.st[1] = n + 1



@njit(**_JIT)
def _expected_torque(fd, j, tc, Om):
    """The nominal mean net axial torque of wheel ``j`` over the last period under the held command ``tc``
    (the plant's analog current loop, docs/model.md §2.3, with the nominal constants and the measured speed
    ``Om`` at the period's start; ``b_hat`` taken as the viscous friction it compensates); ``tc`` itself for the
    ideal actuator; 0 for a wheel commanded off."""
    mo = fd.motor
    if mo[7] == 0.0:
        return tc
    if fd.off[j] >= 0.5:
        return -mo[6] * Om
    R, L, Km, Kb, emax, tauc, bh = mo[0], mo[1], mo[2], mo[3], mo[4], mo[5], mo[6]
    ic = (tc + bh * Om) / Km
    h = fd.dt_c / fd.n_m
    i = fd.i_hat[j]
    acc = 0.0
    for _ in range(fd.n_m):
        e = R * ic + Kb * Om + (L / tauc) * (ic - i)
        if e > emax:
            e = emax
        elif e < -emax:
            e = -emax
        i_new = i + h * (e - R * i - Kb * Om) / L
        acc += 0.5 * (i + i_new)
        i = i_new
    fd.i_hat[j] = i
    return Km * acc / fd.n_m - bh * Om


@njit(**_JIT)
def _fdir_on(fd, t, omega, Omega, tau):
    G, Iw = fd.G, fd.I_w
    nw = G.shape[1]
    tmax = fd.tau_max
    first = fd.st[0] == 0.0
    for j in range(nw):
        hj = Iw[j] * (G[0, j] * omega[0] + G[1, j] * omega[1] + G[2, j] * omega[2] + Omega[j])
        if not first:
            tbar = _expected_torque(fd, j, fd.tau_prev[j], fd.Om_prev[j])
            r = (hj - fd.h_prev[j]) / fd.dt_c - tbar
            fd.residual[j] = r
            if fd.isolated[j] == 0.0:
                z = r / fd.sigma
                gp = fd.g_pos[j] + z - fd.k
                gm = fd.g_neg[j] - z - fd.k
                fd.g_pos[j] = gp if gp > 0.0 else 0.0
                fd.g_neg[j] = gm if gm > 0.0 else 0.0
                if fd.g_pos[j] > fd.g_peak[j]:
                    fd.g_peak[j] = fd.g_pos[j]
                if fd.g_neg[j] > fd.g_peak[j]:
                    fd.g_peak[j] = fd.g_neg[j]
                if fd.g_pos[j] > fd.h or fd.g_neg[j] > fd.h:
                    fd.isolated[j] = 1.0
                    _log_event(fd, t, 1.0, j)
                    _log_event(fd, t, 2.0, j)
                    if fd.reconfigure and fd.st[2] < 0.0 and fd.spans[j] == 1.0:  # one wheel out, the rest span 3-D
                        fd.st[2] = j
                        fd.off[j] = 1.0
                        _log_event(fd, t, 3.0, j)
        fd.h_prev[j] = hj
        fd.Om_prev[j] = Omega[j]
    fd.st[0] = 1.0
    a = int(fd.st[2])
    if a >= 0:  # re-allocate: the same body torque from the remaining wheels, the direction kept under the limit
        P = fd.P[a]
        new = np.empty(nw)
        big = 0.0
        for i in range(nw):
            acc = 0.0
            for j in range(nw):
                acc += P[i, j] * tau[j]
            new[i] = acc
            if abs(acc) > big:
                big = abs(acc)
        s = tmax / big if big > tmax else 1.0
        for i in range(nw):
            tau[i] = new[i] * s
    for j in range(nw):
        tc = tau[j]
        if tc > tmax:
            tc = tmax
        elif tc < -tmax:
            tc = -tmax
        fd.tau_prev[j] = 0.0 if fd.off[j] >= 0.5 else tc


def fdir_step(fd, t, omega, Omega, tau):
    """The FDIR step at the update time ``t``: the residuals of the last period from the gyro ``omega`` (3,) and
    the tachometers ``Omega`` (n,) of this period's measurement, the tests, isolation and recovery, then the
    controller's new command ``tau`` (n,) re-allocated in place; nothing at all when ``fd`` is ``None``."""


@overload(fdir_step, inline="always")
def _ol_fdir_step(fd, t, omega, Omega, tau):
    if fd is None or isinstance(fd, (types.NoneType, types.Omitted)):
        return lambda fd, t, omega, Omega, tau: None
    return lambda fd, t, omega, Omega, tau: _fdir_on(fd, t, omega, Omega, tau)


@njit(**_JIT)
def fdir_step_py(fd, t, omega, Omega, tau):
    """:func:`fdir_step` callable from Python (the Python driver of the loop)."""
    fdir_step(fd, t, omega, Omega, tau)


def fdir_summary(fd: FdirModel) -> dict:
    """The test's design and how close each wheel's statistic came to it: ``{"h", "k", "sigma_residual",
    "peak_statistic"}`` (the largest ``max(g+, g-)`` of each wheel while it was monitored)."""
    return dict(h=float(fd.h), k=float(fd.k), sigma_residual=float(fd.sigma),
                peak_statistic=[float(v) for v in fd.g_peak])


def fdir_events(fd: FdirModel | None) -> list[dict]:
    """The FDIR step's events of a run, in time order: ``{"t", "event", "wheel"}`` (wheel numbered from 1)."""
    if fd is None:
        return []
    n = int(fd.st[1])
    return [dict(t=float(fd.events[i, 0]), event=EVENT_NAMES[int(fd.events[i, 1])], wheel=int(fd.events[i, 2]) + 1)
            for i in range(n)]
