"""Wheel fault detection, isolation and recovery (FDIR) as flight software (docs/fdir.md).

The FDIR step runs once per inner period, after the controller's update and before the command is held
for the period (:func:`flexsat.fused.fused_periods` and the Python driver of :func:`flexsat.sim.simulate`
call the same kernel, :func:`fdir_step`), for any controller. It sees what flight software sees: the wheel
commands it issued, the tachometers (``Omega``) and the gyro (``omega``), with the nominal wheel data
(spin axes, axial inertias, the current loop's time constant); never the truth plant.

Residual of wheel ``j`` over the period ``[t_{k-1}, t_k]`` (docs/fdir.md §2)::

    h_j(k)  = I_w,j (g_j . omega(k) + Omega_j(k))          absolute axial momentum, measured
    h^-     = h^(k-1) + dt_c tbar_j(k-1)                    predicted by the nominal wheel
    nu_j(k) = h_j(k) - h^-,   S = P^- + R_j,   z = nu / sqrt(S)   (a scalar Kalman filter per wheel)

with ``tbar`` the mean over the period of the nominal first-order current loop driven by the held command
(time constant ``1 / (R_a / L_a + 1 / tau_c)`` of the analog loop's linear range; the friction feed-forward
cancels the viscous friction nominally), ``R_j = I_w,j^2 (sigma_tach^2 + q^2 / 12)`` the tachometer noise
(0 with noise-free tachometers: then ``z = r / sigma`` with ``r = (h(k) - h(k-1)) / dt_c - tbar``) and
``Q = (sigma dt_c)^2`` the model error. A two-sided CUSUM on ``z`` per wheel, ``g+ = max(0, g+ + z - k)``,
``g- = max(0, g- - z - k)``, alarms at ``h``; ``k = min_fault / (2 sigma)`` and ``h`` from the configured
false-alarm rate (:func:`cusum_threshold`). The wheel whose test fires is isolated (each residual involves one
tachometer and the common gyro only); recovery commands it off (the plant's power switch) and re-allocates every
later command on the others: ``tau <- P_m tau`` with ``P_m = pinv(G_m) G`` for the set ``m`` of wheels still on
(the same body torque ``-G tau`` from the remaining columns), scaled down as a whole if a wheel would exceed
``tau_max`` (direction kept), and writes ``pinv(G_m)`` into the controller's allocation (its MPC's torque box),
after each isolation while the wheels on still span 3-D. An online estimate of each wheel's effectiveness (the
ratio of measured to expected motor torque, least squares with forgetting, gated on the command's size) is kept
and, below ``fdir.min_effectiveness``, isolates the wheel too.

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

from flexsat.jit import HELPER, KERNEL

__all__ = ["FdirModel", "EVENT_NAMES", "fdir_model", "fdir_step", "fdir_events", "fdir_summary", "cusum_threshold",
           "MAX_EVENTS", "MAX_WHEELS", "allocation_inverses", "restore_allocation", "effectiveness_estimate",
           "remaining_authority"]

#: Event codes of the FDIR log (column 1 of ``FdirModel.events``).
EVENT_NAMES = {1: "detection", 2: "isolation", 3: "reconfiguration", 4: "no_spare"}
#: Rows of the event log of one run.
MAX_EVENTS = 64
#: The most wheels the FDIR step handles (it keeps the re-allocation of every set of wheels off: 2^n of them).
MAX_WHEELS = 10



class FdirModel(NamedTuple):
    """The FDIR step's data (nominal) and memory (arrays updated in place).

    ``G`` (3, n) nominal spin axes; ``I_w`` (n,) nominal axial inertias, kg m^2; ``tau_max`` N m; ``dt_c`` s;
    ``motor`` (8,) the nominal DC motor ``[R_a, L_a, K_m, K_b, e_max, tau_c, b_hat, dc]`` (``dc`` 0 for the ideal
    actuator) integrated in ``n_m`` Euler sub-steps a period; for every set of wheels switched off (a bit mask
    ``m``, bit ``j`` for wheel ``j``): ``P`` (2^n, n, n) the re-allocation ``pinv(G_m) G`` (rows of off wheels
    zero), ``Gp`` (2^n, n, 3) ``pinv(G_m)`` and ``spans`` (2^n,) 1.0 where the wheels on span 3-D;
    ``ctl_pinv`` the controller's allocation inverses (a tuple of (n, 3) arrays it reads every update: the
    FDIR step writes ``Gp[m]`` into them at a reconfiguration; a private array for a controller without one;
    ``ctl_orig`` their values before the run, :func:`restore_allocation`);
    ``sigma`` N m, ``k``, ``h`` the CUSUM's scale, drift and threshold; ``R`` (n,) the tachometer noise of each
    wheel's measured momentum, (N m s)^2, ``Q`` the model error per period, (N m s)^2; ``reconfigure``;
    ``lam`` the effectiveness estimate's forgetting factor a stride of ``n_stride`` periods, ``gate`` N m the
    smallest mean expected torque of a stride it uses, ``min_eff`` (isolate below it; 0 never), ``n_eff`` the
    weighted periods it needs first;
    memory: ``h_prev``, ``Om_prev``, ``tau_prev``, ``i_hat`` (the nominal model's currents), ``h_hat``,
    ``P_kf`` (the filter's momentum and its variance), ``g_pos``, ``g_neg``, ``g_peak`` (the largest statistic
    so far), ``isolated`` (n,), ``eff`` (n, 7) ``[sum c m, sum c^2, weighted periods, stride's sum of c, its sum of the friction
    feed-forward, its periods, h at its start]`` of the estimate,
    ``st`` (3,) ``[initialised, events, mask of the wheels off]``, ``events`` (MAX_EVENTS, 3) rows
    ``[t, code, wheel]``, ``residual`` (n,) the last residuals ``z sigma``, N m; ``off`` (n,) the plant's power
    switches (the same array as the plant's, the command channel)."""

    G: np.ndarray
    I_w: np.ndarray
    tau_max: float
    dt_c: float
    motor: np.ndarray
    n_m: int
    P: np.ndarray
    Gp: np.ndarray
    spans: np.ndarray
    ctl_pinv: tuple
    ctl_orig: tuple
    sigma: float
    k: float
    h: float
    R: np.ndarray
    Q: float
    reconfigure: bool
    lam: float
    gate: float
    min_eff: float
    n_eff: float
    n_stride: int
    h_prev: np.ndarray
    Om_prev: np.ndarray
    tau_prev: np.ndarray
    i_hat: np.ndarray
    h_hat: np.ndarray
    P_kf: np.ndarray
    g_pos: np.ndarray
    g_neg: np.ndarray
    g_peak: np.ndarray
    isolated: np.ndarray
    eff: np.ndarray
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
        if 2.0 * k * b > 700.0:  # beyond any run length a float holds (a drift k far above the noise)
            return math.inf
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


def fdir_model(scenario, off: np.ndarray, ctl_pinv=()) -> FdirModel | None:
    """The :class:`FdirModel` of a scenario (nominal data only), sharing ``off`` with the plant and ``ctl_pinv``
    (the controller's allocation inverses, :func:`allocation_inverses`) with the controller; ``None`` when
    ``fdir.enabled`` is false. The tachometer noise ``R`` is that of ``sensors.tachometer`` when the loop's
    measurement carries it (``navigation.mode = "estimated"``: the FDIR step reads the navigation's
    tachometers), else 0."""
    f = scenario.fdir
    if not f.enabled:
        return None
    w = scenario.wheels
    G = np.ascontiguousarray(w.axes, dtype=float)
    nw = G.shape[1]
    if nw > MAX_WHEELS:
        from flexsat.params import ParameterError

        raise ParameterError("fdir.enabled", f"the FDIR step handles up to {MAX_WHEELS} wheels, got {nw}")
    dt_c = float(scenario.controller.dt_c)
    dc = w.actuator == "dc_motor"
    motor = np.array([w.R_a, w.L_a, w.K_m, w.K_b, w.e_max, w.tau_c, w.b_hat, 1.0 if dc else 0.0], dtype=float)
    # Euler sub-steps of at most a tenth of the analog loop's time constant 1 / (R_a / L_a + 1 / tau_c)
    tau_i = 1.0 / (float(w.R_a) / float(w.L_a) + 1.0 / float(w.tau_c))
    n_m = max(1, int(math.ceil(dt_c / (0.1 * tau_i)))) if dc else 1
    nm = 1 << nw
    P = np.zeros((nm, nw, nw))
    Gp = np.zeros((nm, nw, 3))
    spans = np.zeros(nm)
    for m in range(nm):  # every set of wheels switched off (bit j: wheel j off)
        Gr = G.copy()
        gone = [j for j in range(nw) if (m >> j) & 1]
        Gr[:, gone] = 0.0
        spans[m] = 1.0 if np.linalg.svd(Gr, compute_uv=False)[2] >= 1e-3 else 0.0
        Gp[m] = np.linalg.pinv(Gr)
        Gp[m][gone, :] = 0.0
        P[m] = Gp[m] @ G
    k = float(f.min_fault) / (2.0 * float(f.sigma_residual))
    # 2 n one-sided tests; ARL0 in samples so that their alarms add up to the configured rate
    arl0 = 2.0 * nw * 3600.0 / (float(f.false_alarms_per_hour) * dt_c)
    h = cusum_threshold(k, arl0)
    I_w = np.ascontiguousarray(w.I_w, dtype=float)
    R = np.zeros(nw)
    if scenario.navigation.mode == "estimated":  # the navigation's tachometers: noise and quantisation
        ta = scenario.sensors.tachometer
        R = I_w**2 * (float(ta.sigma)**2 + float(ta.quantization)**2 / 12.0)
    targets, seen = [], set()
    for a in ctl_pinv:
        if id(a) not in seen and isinstance(a, np.ndarray) and a.shape == (nw, 3) and a.dtype == np.float64:
            seen.add(id(a))
            targets.append(a)
    if not targets:
        targets = [np.zeros((nw, 3))]
    window = float(f.effectiveness_window)
    # the effectiveness estimate's stride: long enough that the momentum noise over it, sqrt(2 R) / (N dt_c), is
    # at most the gate (1 period with noise-free tachometers)
    n_stride = max(1, int(math.ceil(math.sqrt(2.0 * float(np.max(R))) / (float(f.effectiveness_gate) * dt_c))))
    z = np.zeros
    return FdirModel(G=G, I_w=I_w, tau_max=float(w.tau_max), dt_c=dt_c,
                     motor=motor, n_m=n_m, P=P, Gp=Gp, spans=spans, ctl_pinv=tuple(targets),
                     ctl_orig=tuple(a.copy() for a in targets),
                     sigma=float(f.sigma_residual), k=k, h=h, R=R, Q=(float(f.sigma_residual) * dt_c)**2,
                     reconfigure=bool(f.reconfigure), lam=math.exp(-n_stride * dt_c / window),
                     gate=float(f.effectiveness_gate), min_eff=float(f.min_effectiveness),
                     n_eff=0.5 * window / dt_c, n_stride=n_stride,
                     h_prev=z(nw), Om_prev=z(nw), tau_prev=z(nw), i_hat=z(nw), h_hat=z(nw), P_kf=z(nw),
                     g_pos=z(nw), g_neg=z(nw), g_peak=z(nw), isolated=z(nw), eff=z((nw, 7)),
                     st=np.array([0.0, 0.0, 0.0]), events=z((MAX_EVENTS, 3)), residual=z(nw), off=off)


def allocation_inverses(controller) -> tuple:
    """The controller's allocation inverses the FDIR step rewrites at a reconfiguration: what its
    ``allocation_inverses()`` returns (the built-in hybrid: its allocation's and its MPC's ``G^+``), else ``()``."""
    get = getattr(controller, "allocation_inverses", None)
    return tuple(get()) if callable(get) else ()


def restore_allocation(fd: FdirModel | None) -> None:
    """Put the controller's allocation inverses back as they were before the run (a controller object may fly
    again)."""
    if fd is not None:
        for a, a0 in zip(fd.ctl_pinv, fd.ctl_orig):
            a[:, :] = a0


@njit(**HELPER)
def _log_event(fd, t, code, j):
    """Append the event ``(t, code, wheel j)`` to the log (dropped when it is full)."""
    n = int(fd.st[1])
    if n < fd.events.shape[0]:
        fd.events[n, 0] = t
        fd.events[n, 1] = code
        fd.events[n, 2] = j
        fd.st[1] = n + 1



@njit(**HELPER)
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


@njit(**HELPER)
def _isolate(fd, t, j):
    """Isolate wheel ``j`` at ``t`` (events ``detection`` and ``isolation``) and, with ``reconfigure``, switch it
    off and hand the wheels still on to the re-allocation and the controller's allocation when they span 3-D
    (event ``reconfiguration``); else keep it in use (event ``no_spare``)."""
    fd.isolated[j] = 1.0
    _log_event(fd, t, 1.0, j)
    _log_event(fd, t, 2.0, j)
    if not fd.reconfigure:
        return
    m = int(fd.st[2]) | (1 << j)
    if fd.spans[m] == 1.0:
        fd.st[2] = m
        fd.off[j] = 1.0
        Gp = fd.Gp[m]
        for a in fd.ctl_pinv:
            for i in range(a.shape[0]):
                for c in range(3):
                    a[i, c] = Gp[i, c]
        _log_event(fd, t, 3.0, j)
    else:
        _log_event(fd, t, 4.0, j)


@njit(**HELPER)
def _fdir_on(fd, t, omega, Omega, tau):
    G, Iw = fd.G, fd.I_w
    nw = G.shape[1]
    tmax = fd.tau_max
    first = fd.st[0] == 0.0
    for j in range(nw):
        hj = Iw[j] * (G[0, j] * omega[0] + G[1, j] * omega[1] + G[2, j] * omega[2] + Omega[j])
        if first:  # the filter starts on the first measurement (its error: the tachometer's noise)
            fd.h_hat[j] = hj
            fd.P_kf[j] = fd.R[j]
        else:
            tbar = _expected_torque(fd, j, fd.tau_prev[j], fd.Om_prev[j])
            # the scalar Kalman filter of the axial momentum: innovation nu, its variance S
            h_pred = fd.h_hat[j] + fd.dt_c * tbar
            Pp = fd.P_kf[j] + fd.Q
            S = Pp + fd.R[j]
            nu = hj - h_pred
            K = Pp / S
            fd.h_hat[j] = h_pred + K * nu
            fd.P_kf[j] = (1.0 - K) * Pp
            z = nu / math.sqrt(S)
            fd.residual[j] = z * fd.sigma
            # effectiveness: measured against expected motor torque (viscous feed-forward added back), over
            # strides of n_stride periods (1 on noise-free tachometers; longer on noisy ones: docs/fdir.md §2)
            e = fd.eff[j]
            if fd.off[j] < 0.5:
                fr = fd.motor[6] * fd.Om_prev[j] if fd.motor[7] != 0.0 else 0.0
                if e[5] == 0.0:
                    e[6] = fd.h_prev[j]
                e[3] += tbar + fr
                e[4] += fr
                e[5] += 1.0
                if e[5] >= fd.n_stride:
                    c = e[3] / e[5]
                    if abs(c) >= fd.gate:
                        mt = (hj - e[6]) / (e[5] * fd.dt_c) + e[4] / e[5]
                        e[0] = fd.lam * e[0] + c * mt
                        e[1] = fd.lam * e[1] + c * c
                        e[2] = fd.lam * e[2] + e[5]
                    e[3] = 0.0
                    e[4] = 0.0
                    e[5] = 0.0
            else:
                e[5] = 0.0
                e[3] = 0.0
                e[4] = 0.0
            if fd.isolated[j] == 0.0:
                gp = fd.g_pos[j] + z - fd.k
                gm = fd.g_neg[j] - z - fd.k
                fd.g_pos[j] = gp if gp > 0.0 else 0.0
                fd.g_neg[j] = gm if gm > 0.0 else 0.0
                if fd.g_pos[j] > fd.g_peak[j]:
                    fd.g_peak[j] = fd.g_pos[j]
                if fd.g_neg[j] > fd.g_peak[j]:
                    fd.g_peak[j] = fd.g_neg[j]
                low = (fd.min_eff > 0.0 and fd.eff[j, 2] >= fd.n_eff
                       and fd.eff[j, 0] < fd.min_eff * fd.eff[j, 1])
                if fd.g_pos[j] > fd.h or fd.g_neg[j] > fd.h or low:
                    _isolate(fd, t, j)
        fd.h_prev[j] = hj
        fd.Om_prev[j] = Omega[j]
    fd.st[0] = 1.0
    a = int(fd.st[2])
    if a > 0:  # re-allocate: the same body torque from the wheels on, the direction kept under the limit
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


@njit(**KERNEL)
def fdir_step_py(fd, t, omega, Omega, tau):
    """:func:`fdir_step` callable from Python (the Python driver of the loop)."""
    fdir_step(fd, t, omega, Omega, tau)


def effectiveness_estimate(fd: FdirModel) -> np.ndarray:
    """Each wheel's estimated effectiveness (measured over expected motor torque, docs/fdir.md §2); NaN for a
    wheel whose expected torque never reached ``fdir.effectiveness_gate``."""
    e = fd.eff
    return np.where(e[:, 1] > 0.0, e[:, 0] / np.where(e[:, 1] > 0.0, e[:, 1], 1.0), np.nan)


def remaining_authority(fd: FdirModel, tau_max: float, h_max: float) -> tuple[list, list]:
    """The per-axis body torque and momentum the minimum-norm allocation of the wheels still on delivers inside
    the per-wheel limits (``tau_max / max_j |G_m^+_ji|``, the same with the wheels' capacity ``h_max``): the
    axis-aligned box inside the MPC's torque set, and the momentum authority, after the run's reconfigurations."""
    Gp = fd.Gp[int(fd.st[2])]
    col = np.max(np.abs(Gp), axis=0)
    return [float(tau_max / c) for c in col], [float(h_max / c) if math.isfinite(h_max) else math.inf for c in col]


def fdir_summary(fd: FdirModel, h_max: float = math.inf) -> dict:
    """The test's design and how close each wheel's statistic came to it: ``{"h", "k", "sigma_residual",
    "peak_statistic"}`` (the largest ``max(g+, g-)`` of each wheel while it was monitored), the tachometer
    noise ``R`` the filter used, each wheel's ``effectiveness`` estimate (NaN: never exercised), the wheels
    ``off`` at the end (1-based) and the per-axis ``torque_authority`` (N m) and ``momentum_authority`` (N m s,
    from the wheels' capacity ``h_max``) of the wheels still on."""
    tq, hm = remaining_authority(fd, fd.tau_max, h_max)
    m = int(fd.st[2])
    return dict(h=float(fd.h), k=float(fd.k), sigma_residual=float(fd.sigma),
                peak_statistic=[float(v) for v in fd.g_peak],
                tach_R=[float(v) for v in fd.R],
                effectiveness=[float(v) for v in effectiveness_estimate(fd)],
                off=[j + 1 for j in range(fd.G.shape[1]) if (m >> j) & 1],
                torque_authority=tq, momentum_authority=hm)


def fdir_events(fd: FdirModel | None) -> list[dict]:
    """The FDIR step's events of a run, in time order: ``{"t", "event", "wheel"}`` (wheel numbered from 1)."""
    if fd is None:
        return []
    n = int(fd.st[1])
    return [dict(t=float(fd.events[i, 0]), event=EVENT_NAMES[int(fd.events[i, 1])], wheel=int(fd.events[i, 2]) + 1)
            for i in range(n)]
