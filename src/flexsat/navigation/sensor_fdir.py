"""Sensor fault detection, isolation and recovery as flight software, inside the navigation step (docs/fdir.md §6).

It sees what the estimators see (the gyro, star-tracker, strain and tachometer messages, the MEKF's estimate and
covariance, the nominal spacecraft and sensor noise levels) and runs in :func:`flexsat.navigation.navigator.nav_step`,
so in the compiled periods (:func:`flexsat.fused.fused_periods_nav`) and in the Python driver alike.

Tests (each with its share ``p`` of the configured false-alarm rate per evaluation, :func:`sensor_fdir_model`):

1. **gyro axis variance** (dead, stuck): over blocks of ``n_g`` samples the statistic
   ``V_i = sum (w_i - mean w_i)^2 / s_w^2`` with ``s_w^2 = s_v^2 / dt + s_u^2 dt / 12`` the nominal per-sample
   noise; healthy it is at least a chi-square with ``n_g - 1`` degrees of freedom (a varying rate only adds a
   non-centrality), a dead or stuck axis gives 0: alarm when ``V_i < chi2.ppf(p, n_g - 1)``.
2. **gyro against star tracker** (bias jump; any axis fault while the body turns): for consecutive star-tracker
   samples the increment residual ``e = a(D_st D_g^T)`` with ``D_st = C_m(k) C_m(k-1)^T`` (the star tracker's
   rotation) and ``D_g = Q(k) Q(k-1)^T`` the gyro's rotation between the two sample times (``Q`` the rotation the
   MEKF's propagation integrates, kept over the latency), ``e ~
   (omega - omega_hat) T``; over a moving window of ``n_w`` samples the sum ``E_i = sum e_i`` (the star-tracker
   noise telescopes) with variance ``V_i = 2 R_B,ii + T_w s_v^2 + T_w^2 P_beta,ii``: alarm when ``E_i^2 / V_i >
   chi2.isf(p, 1)``; the axis whose statistic is largest is isolated.
3. **star-tracker stale output** (frozen): ``d = a(D_st)``, ``d^T (2 R_B)^-1 d`` is at least a chi-square with
   3 degrees of freedom for a healthy tracker (the body's rotation only adds to it); a repeated sample gives 0:
   alarm when it is below ``chi2.ppf(p, 3)``; run before the sample is used, so no frozen sample reaches the MEKF.
4. **star-tracker timeout** (blinded): no valid sample for ``star_tracker_timeout``; the MEKF already propagates
   on the gyro alone; a sample arriving later is used again (event ``readmission``).
5. **strain channel variance** (dead): test 1 on each strain channel over blocks of ``n_s`` updates, noise
   ``sensors.strain.sigma``.

Recovery (``recover``):

* gyro axis ``i``: its output is replaced by a rate predicted from the momentum exchange with the wheels,
  ``J_s d omega = -G I_w dOmega - delta^T d eta_dot_hat - omega_hat x H_B dt`` (``H_B = J_s omega_hat +
  delta^T eta_dot_hat + G I_w Omega``, docs/model.md §2.2; nominal ``J_s``, the tachometers, the modal estimate),
  started from the rate estimate two blocks before the variance alarm (or corrected by the window's mean increment
  residual for test 2); the axis's MEKF bias state becomes that model's error, with the random walk
  ``rate_model_sigma`` as process noise, so the star-tracker updates correct it;
* star tracker: no more updates, the MEKF propagates on the gyro alone;
* strain channel ``i``: its measurement variance is made ``1e12`` times larger (the modal observer's Kalman gain on
  it vanishes) and the observer's covariance recursion restarts.

Events ``[t, code, unit, test]`` (:data:`SENSOR_EVENT_NAMES`, :data:`SENSOR_UNITS`, :data:`SENSOR_TESTS`).
``sfd`` is ``None`` when ``sensor_fdir.enabled`` is false: every entry point here then compiles to nothing.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.core import types
from numba.extending import overload

from flexsat.jit import HELPER, KERNEL
from flexsat.navigation.sensors import dcm_small_angle, rotation_dcm
from flexsat.navigation.small import mm, mm_bt

__all__ = ["SensorFdirModel", "sensor_fdir_model", "SENSOR_EVENT_NAMES", "SENSOR_UNITS", "SENSOR_TESTS",
           "fdir_gyro", "fdir_after_propagate", "fdir_star", "fdir_no_star", "fdir_strain", "sensor_fdir_events",
           "sensor_fdir_summary", "N_TESTS", "MAX_SENSOR_EVENTS"]

#: Event codes (column 1 of ``SensorFdirModel.events``).
SENSOR_EVENT_NAMES = {1: "detection", 2: "isolation", 3: "exclusion", 4: "readmission"}
#: Unit codes (column 2).
SENSOR_UNITS = ("gyro x", "gyro y", "gyro z", "star tracker", "strain 1", "strain 2", "strain 3")
#: Test codes (column 3) and the index of each test's statistic in ``peak``.
SENSOR_TESTS = {1: "gyro_variance", 2: "gyro_star_tracker_increment", 3: "star_tracker_stale",
                4: "star_tracker_timeout", 5: "strain_variance"}
#: The tests sharing the false-alarm rate: 3 gyro variance, 3 increment, the stale star tracker, 3 strain variance.
N_TESTS = 10
#: Rows of the event log.
MAX_SENSOR_EVENTS = 64
_ST = 3  # unit code of the star tracker
_INFLATE_R = 1e12  # factor on an excluded strain channel's measurement variance


class SensorFdirModel(NamedTuple):
    """Design (nominal) and memory (arrays updated in place) of the sensor FDIR.

    Design: ``dt_c``, ``dt_g`` (s); ``n_g`` samples a gyro block, ``s_w`` rad/s its per-sample noise, ``c_g`` its
    lower threshold, ``g_test`` (whether the gyro variance test runs: not with a quantum above the noise);
    ``n_s``, ``s_s``, ``c_s`` the strain blocks; ``c_st`` the stale threshold, ``R2_inv`` (3, 3) ``(2 R_B)^-1``,
    ``R_B`` (3, 3), ``C_BS`` (3, 3); ``n_w``, ``h_inc`` the increment window and threshold, ``s_v`` rad/sqrt(s);
    ``n_timeout`` updates; ``n_lat`` the star tracker's latency in updates; ``J`` (3, 3), ``J_inv``, ``G`` (3, n), ``I_w`` (n,), ``delta`` (N, 3) nominal;
    ``q_r`` (rad^2/s^3); ``recover``.
    Memory: ``st`` (9,) ``[gyro block count, have star sample, (unused), star timed out, updates since the last
    star sample, events, strain block count, window count, initialised]``; ``g_ref``, ``g_s1``, ``g_s2`` (3,) block
    sums;
    ``anc_w``, ``anc_M`` (2, 3) rate anchors; ``M`` (3,) the model's integrated rate change; ``Om_prev`` (n,),
    ``psi_prev`` (N,) at the last gyro sample; ``excl`` (7,) 1 for an excluded unit (:data:`SENSOR_UNITS`);
    ``C_prev`` (3, 3) the last star sample in B, ``C_post`` (3, 3) ``Q`` at its sample time; ``Q`` (3, 3) the
    gyro's integrated rotation (``Q <- exp(-[omega_hat dt x]) Q`` per gyro sample, as the MEKF propagates) and
    ``Q_ring`` (n_lat + 1, 3, 3) its values over the latency; ``ebuf``
    (n_w, 3), ``tbuf`` (n_w,) the window, ``esum`` (3,), ``tsum`` (1,); ``s_ref``, ``s_s1``, ``s_s2`` (3,) strain
    blocks; ``peak`` (N_TESTS,) the largest statistic over its threshold (a lower-tail test: threshold over
    statistic) seen in health; ``events`` (MAX_SENSOR_EVENTS, 4)."""

    dt_c: float
    dt_g: float
    n_g: int
    s_w: float
    c_g: float
    g_test: bool
    n_s: int
    s_s: float
    c_s: float
    c_st: float
    R2_inv: np.ndarray
    R_B: np.ndarray
    C_BS: np.ndarray
    n_w: int
    h_inc: float
    s_v: float
    n_timeout: int
    n_lat: int
    J: np.ndarray
    J_inv: np.ndarray
    G: np.ndarray
    I_w: np.ndarray
    delta: np.ndarray
    q_r: float
    recover: bool
    st: np.ndarray
    g_ref: np.ndarray
    g_s1: np.ndarray
    g_s2: np.ndarray
    anc_w: np.ndarray
    anc_M: np.ndarray
    M: np.ndarray
    Om_prev: np.ndarray
    psi_prev: np.ndarray
    excl: np.ndarray
    C_prev: np.ndarray
    C_post: np.ndarray
    Q: np.ndarray
    Q_ring: np.ndarray
    ebuf: np.ndarray
    tbuf: np.ndarray
    esum: np.ndarray
    tsum: np.ndarray
    s_ref: np.ndarray
    s_s1: np.ndarray
    s_s2: np.ndarray
    peak: np.ndarray
    events: np.ndarray


def test_share(far_per_hour: float, t_eval: float) -> float:
    """The false-alarm probability of one evaluation of one of the :data:`N_TESTS` tests evaluated every
    ``t_eval`` seconds, their alarms adding up to ``far_per_hour``."""
    return far_per_hour / 3600.0 * t_eval / N_TESTS


def sensor_fdir_model(scenario, models, tuning, dt_g: float, n_st: int) -> SensorFdirModel | None:
    """The :class:`SensorFdirModel` of a scenario (nominal data: the sensor models' noise levels, the MEKF's
    ``tuning``); ``None`` when ``sensor_fdir.enabled`` is false."""
    from scipy import stats

    f = scenario.sensor_fdir
    if not f.enabled:
        return None
    far = float(f.false_alarms_per_hour)
    dt_c = float(scenario.controller.dt_c)
    g = models.gyro
    n_g = max(3, int(round(float(f.stale_window) / dt_g)))
    s_w = math.sqrt(g.sigma_v**2 / dt_g + g.sigma_u**2 * dt_g / 12.0)
    c_g = float(stats.chi2.ppf(test_share(far, n_g * dt_g), n_g - 1))
    g_test = not (g.quantum > 0.0 and g.quantum / dt_g > s_w)
    n_s = max(3, int(round(float(f.stale_window) / dt_c)))
    s_s = float(models.strain.sigma)
    c_s = float(stats.chi2.ppf(test_share(far, n_s * dt_c), n_s - 1))
    T_st = n_st * dt_c
    c_st = float(stats.chi2.ppf(test_share(far, T_st), 3))
    h_inc = float(stats.chi2.isf(test_share(far, T_st), 1))
    R_B = np.ascontiguousarray(tuning.R_B)
    n_w = int(f.increment_window)
    sc = scenario.spacecraft
    J = np.ascontiguousarray(np.asarray(sc.J_s, dtype=float))
    G = np.ascontiguousarray(np.asarray(scenario.wheels.axes, dtype=float))
    nw = G.shape[1]
    delta = np.ascontiguousarray(np.asarray(sc.modes.delta, dtype=float).reshape(-1, 3))
    nm = delta.shape[0]
    z = np.zeros
    return SensorFdirModel(
        dt_c=dt_c, dt_g=float(dt_g), n_g=n_g, s_w=s_w, c_g=c_g, g_test=g_test, n_s=n_s, s_s=s_s, c_s=c_s, c_st=c_st,
        R2_inv=np.ascontiguousarray(np.linalg.inv(2.0 * R_B)), R_B=R_B, C_BS=np.ascontiguousarray(tuning.C_BS),
        n_w=n_w, h_inc=h_inc, s_v=float(tuning.sigma_v),
        n_timeout=max(1, int(round(float(f.star_tracker_timeout) / dt_c))), n_lat=int(round(float(tuning.latency) / dt_c)), J=J,
        J_inv=np.ascontiguousarray(np.linalg.inv(J)), G=G,
        I_w=np.ascontiguousarray(np.asarray(scenario.wheels.I_w, dtype=float)), delta=delta,
        q_r=float(f.rate_model_sigma) ** 2, recover=bool(f.recover),
        st=z(9), g_ref=z(3), g_s1=z(3), g_s2=z(3), anc_w=z((2, 3)), anc_M=z((2, 3)), M=z(3), Om_prev=z(nw),
        psi_prev=z(nm), excl=z(len(SENSOR_UNITS)), C_prev=np.eye(3), C_post=np.eye(3), Q=np.eye(3),
        Q_ring=np.repeat(np.eye(3)[None], int(round(float(tuning.latency) / dt_c)) + 1, axis=0),
        ebuf=z((max(n_w, 1), 3)),
        tbuf=z(max(n_w, 1)), esum=z(3), tsum=z(1), s_ref=z(3), s_s1=z(3), s_s2=z(3), peak=z(N_TESTS),
        events=z((MAX_SENSOR_EVENTS, 4)))


def _none(x) -> bool:
    return x is None or isinstance(x, (types.NoneType, types.Omitted))


@njit(**KERNEL)
def _log(f, t, code, unit, test):
    n = int(f.st[5])
    if n < f.events.shape[0]:
        f.events[n, 0] = t
        f.events[n, 1] = code
        f.events[n, 2] = unit
        f.events[n, 3] = test
        f.st[5] = n + 1


@njit(**KERNEL)
def _isolate(f, t, unit, test):
    """Log detection, isolation and (with ``recover``) exclusion of ``unit``; returns whether it is excluded."""
    _log(f, t, 1.0, unit, test)
    _log(f, t, 2.0, unit, test)
    u = int(unit)
    if f.recover:
        f.excl[u] = 1.0
        _log(f, t, 3.0, unit, test)
        return True
    f.excl[u] = 2.0  # isolated, kept in use: no more tests on it
    return False


@njit(**KERNEL)
def _exclude_axis(f, i, rate, om_held, beta, P, dt_guess):
    """Start the rate model of gyro axis ``i`` at ``rate`` (rad/s): the held output so that ``omega_hat_i = rate``,
    the axis's covariance decoupled and widened by the jump and the attitude it may have cost over ``dt_guess``."""
    jump = rate - (om_held[i] - beta[i])
    om_held[i] = rate + beta[i]
    for r in (i, 3 + i):
        for c in range(6):
            if c != r:
                P[r, c] = 0.0
                P[c, r] = 0.0
    P[3 + i, 3 + i] += jump * jump + 1e-6
    P[i, i] += (jump * dt_guess) ** 2



@njit(**HELPER)
def _block_sums(vals, ref, s1, s2, n):
    """Add the sample ``vals`` (3,) to the sums of a variance block (the stale-output tests 1 and 5): at a block's
    first sample (``n = 0``) the sample becomes the reference ``ref`` and the sums restart; the sums are of the
    deviations from ``ref``, ``s1 = sum x``, ``s2 = sum x^2`` (shifted sums, exact for a constant signal). Returns
    the block's sample count."""
    for i in range(3):
        x = vals[i] - ref[i] if n > 0 else 0.0
        if n == 0:
            ref[i] = vals[i]
            s1[i] = 0.0
            s2[i] = 0.0
        s1[i] += x
        s2[i] += x * x
    return n + 1


@njit(**HELPER)
def _block_variance(s1, s2, n, scale):
    """The block's sum of squared deviations from its mean, ``s2 - s1^2 / n``, over the noise variance ``scale^2``
    (chi-square with ``n - 1`` degrees in health)."""
    return (s2 - s1 * s1 / n) / (scale * scale)


@njit(**KERNEL)
def _gyro_on(f, k, om, om_held, beta, P, Om, psi):
    t = k * f.dt_c
    nw = f.G.shape[1]
    nm = f.delta.shape[0]
    if f.st[8] == 0.0:  # the first sample: the model's references and anchors
        f.st[8] = 1.0
        for j in range(nw):
            f.Om_prev[j] = Om[j]
        for m in range(nm):
            f.psi_prev[m] = psi[m]
        for a in range(3):
            f.anc_w[0, a] = om[a] - beta[a]
            f.anc_w[1, a] = om[a] - beta[a]
    # the momentum-exchange rate model: J dw = -G I_w dOmega - delta^T d psi - w x H dt
    w = np.empty(3)
    for a in range(3):
        w[a] = om_held[a] - beta[a]
    H = np.empty(3)
    rhs = np.empty(3)
    for a in range(3):
        acc = f.J[a, 0] * w[0] + f.J[a, 1] * w[1] + f.J[a, 2] * w[2]
        d = 0.0
        for j in range(nw):
            acc += f.G[a, j] * f.I_w[j] * Om[j]
            d -= f.G[a, j] * f.I_w[j] * (Om[j] - f.Om_prev[j])
        for m in range(nm):
            acc += f.delta[m, a] * psi[m]
            d -= f.delta[m, a] * (psi[m] - f.psi_prev[m])
        H[a] = acc
        rhs[a] = d
    rhs[0] -= (w[1] * H[2] - w[2] * H[1]) * f.dt_g
    rhs[1] -= (w[2] * H[0] - w[0] * H[2]) * f.dt_g
    rhs[2] -= (w[0] * H[1] - w[1] * H[0]) * f.dt_g
    dw = np.empty(3)
    for a in range(3):
        dw[a] = f.J_inv[a, 0] * rhs[0] + f.J_inv[a, 1] * rhs[1] + f.J_inv[a, 2] * rhs[2]
        f.M[a] += dw[a]
    for j in range(nw):
        f.Om_prev[j] = Om[j]
    for m in range(nm):
        f.psi_prev[m] = psi[m]
    # excluded axes: the model's rate
    for i in range(3):
        if f.excl[i] == 1.0:
            om[i] = om_held[i] + dw[i]
    # test 1: the variance of each monitored axis over a block
    n = _block_sums(om, f.g_ref, f.g_s1, f.g_s2, int(f.st[0]))
    if n >= f.n_g:
        if f.g_test:
            for i in range(3):
                if f.excl[i] != 0.0:
                    continue
                v = _block_variance(f.g_s1[i], f.g_s2[i], n, f.s_w)
                ratio = f.c_g / v if v > 0.0 else math.inf
                if ratio >= 1.0:
                    if _isolate(f, t, float(i), 1.0):
                        rate = f.anc_w[1, i] + (f.M[i] - f.anc_M[1, i])
                        _exclude_axis(f, i, rate - dw[i], om_held, beta, P, 2.0 * f.n_g * f.dt_g)
                        om[i] = om_held[i] + dw[i]
                        f.st[7] = 0.0  # the increment window restarts
                        f.esum[:] = 0.0
                        f.tsum[0] = 0.0
                elif ratio > f.peak[i]:
                    f.peak[i] = ratio
        for a in range(3):
            f.anc_w[1, a] = f.anc_w[0, a]
            f.anc_M[1, a] = f.anc_M[0, a]
            f.anc_w[0, a] = om[a] - beta[a]
            f.anc_M[0, a] = f.M[a]
        n = 0
    f.st[0] = n


def fdir_gyro(f, k, om, om_held, beta, P, Om, psi):
    """On a new gyro sample ``om`` (3,, modified in place: an excluded axis gets the rate model's value): the rate
    model's step, the gyro variance test and the exclusion of a failed axis (``om_held``, ``beta``, ``P`` the
    MEKF's held rate, bias and covariance before the propagation; ``Om`` the tachometers, ``psi`` the modal
    rates ``eta_dot_hat``)."""


@overload(fdir_gyro, inline="always")
def _ol_fdir_gyro(f, k, om, om_held, beta, P, Om, psi):
    if _none(f):
        return lambda f, k, om, om_held, beta, P, Om, psi: None
    return lambda f, k, om, om_held, beta, P, Om, psi: _gyro_on(f, k, om, om_held, beta, P, Om, psi)


@njit(**KERNEL)
def _after_propagate_on(f, P, om, beta):
    dt = f.dt_g
    w = np.empty(3)
    for a in range(3):
        w[a] = (om[a] - beta[a]) * dt
    f.Q[:, :] = mm(rotation_dcm(w), f.Q)
    q = f.q_r
    for i in range(3):
        if f.excl[i] == 1.0:
            P[i, i] += q * dt * dt * dt / 3.0
            P[i, 3 + i] -= 0.5 * q * dt * dt
            P[3 + i, i] -= 0.5 * q * dt * dt
            P[3 + i, 3 + i] += q * dt


def fdir_after_propagate(f, P, om, beta):
    """After the MEKF's propagation on the gyro sample ``om`` with the bias ``beta``: the gyro's integrated rotation
    ``Q``, and the rate model's process noise on each excluded gyro axis added to the covariance ``P``."""


@overload(fdir_after_propagate, inline="always")
def _ol_after_propagate(f, P, om, beta):
    if _none(f):
        return lambda f, P, om, beta: None
    return lambda f, P, om, beta: _after_propagate_on(f, P, om, beta)


@njit(**KERNEL)
def _keep_q(f, k):
    """``Q`` of update ``k`` into the ring; returns ``Q`` at update ``k - n_lat`` (a sample's time)."""
    n = f.Q_ring.shape[0]
    f.Q_ring[k % n] = f.Q
    return f.Q_ring[(k - f.n_lat) % n].copy()


@njit(**KERNEL)
def _star_on(f, k, C_m, C, P, om_held, beta):
    """Tests 3 and 2 on the delivered sample ``C_m`` (C_SN,m) before it is used; returns whether to use it."""
    t = k * f.dt_c
    T = (f.st[4] + 1.0) * f.dt_c  # the time since the last sample
    Q_s = _keep_q(f, k)
    if f.st[3] == 1.0:  # back after a timeout
        f.st[3] = 0.0
        if f.excl[_ST] != 1.0:
            _log(f, t, 4.0, float(_ST), 4.0)
    f.st[4] = 0.0
    if f.excl[_ST] == 1.0:
        return False
    C_B = mm(f.C_BS, C_m)
    use = True
    if f.st[1] == 1.0 and f.excl[_ST] == 0.0:
        D_st = mm_bt(C_B, f.C_prev)
        d = dcm_small_angle(D_st)
        v = 0.0
        for a in range(3):
            for b in range(3):
                v += d[a] * f.R2_inv[a, b] * d[b]
        ratio = f.c_st / v if v > 0.0 else math.inf
        if ratio >= 1.0:
            use = not _isolate(f, t, float(_ST), 3.0)
        else:
            if ratio > f.peak[6]:
                f.peak[6] = ratio
            # test 2: the increment residual against the gyro's propagation since the last sample
            e = dcm_small_angle(mm_bt(D_st, mm_bt(Q_s, f.C_post)))
            nwin = int(f.st[7])
            pos = nwin % f.n_w
            if nwin >= f.n_w:
                for a in range(3):
                    f.esum[a] -= f.ebuf[pos, a]
                f.tsum[0] -= f.tbuf[pos]
            for a in range(3):
                f.ebuf[pos, a] = e[a]
                f.esum[a] += e[a]
            f.tbuf[pos] = T
            f.tsum[0] += T
            f.st[7] = nwin + 1
            Tw = f.tsum[0]
            best, ib = 0.0, -1
            for i in range(3):
                if f.excl[i] != 0.0:
                    continue
                V = f.R_B[i, i] * 2.0 + Tw * f.s_v * f.s_v + Tw * Tw * P[3 + i, 3 + i]
                r = f.esum[i] * f.esum[i] / V / f.h_inc
                if r >= 1.0 and r > best:
                    best, ib = r, i
                elif r < 1.0 and r > f.peak[3 + i]:
                    f.peak[3 + i] = r
            if ib >= 0:
                if _isolate(f, t, float(ib), 2.0):
                    n_in = min(int(f.st[7]), f.n_w)  # samples in the window
                    rate = om_held[ib] - beta[ib] + f.esum[ib] / Tw if Tw > 0.0 else om_held[ib] - beta[ib]
                    _exclude_axis(f, ib, rate, om_held, beta, P, Tw / max(n_in, 1))
                f.st[7] = 0.0
                f.esum[:] = 0.0
                f.tsum[0] = 0.0
    if f.excl[_ST] == 1.0:
        return False
    f.C_prev[:, :] = C_B
    f.C_post[:, :] = Q_s
    f.st[1] = 1.0
    return use


def fdir_star(f, k, C_m, C, P, om_held, beta):
    """On a delivered star-tracker sample ``C_m`` (C_SN,m; ``C``, ``P`` the MEKF's propagated estimate and
    covariance): the stale and increment tests; returns whether the MEKF uses the sample."""


@overload(fdir_star, inline="always")
def _ol_fdir_star(f, k, C_m, C, P, om_held, beta):
    if _none(f):
        return lambda f, k, C_m, C, P, om_held, beta: True
    return lambda f, k, C_m, C, P, om_held, beta: _star_on(f, k, C_m, C, P, om_held, beta)


@njit(**KERNEL)
def _no_star_on(f, k):
    t = k * f.dt_c
    _keep_q(f, k)
    f.st[4] += 1.0
    if f.st[4] > f.n_timeout and f.st[3] == 0.0 and f.excl[_ST] == 0.0:
        f.st[3] = 1.0
        _log(f, t, 1.0, float(_ST), 4.0)
        _log(f, t, 2.0, float(_ST), 4.0)


def fdir_no_star(f, k):
    """An update without a star-tracker sample: test 4 (the timeout)."""


@overload(fdir_no_star, inline="always")
def _ol_no_star(f, k):
    if _none(f):
        return lambda f, k: None
    return lambda f, k: _no_star_on(f, k)


@njit(**KERNEL)
def _strain_on(f, k, y, mm_R, steady):
    t = k * f.dt_c
    n = _block_sums(y, f.s_ref, f.s_s1, f.s_s2, int(f.st[6]))
    if n >= f.n_s:
        for i in range(3):
            if f.excl[4 + i] != 0.0:
                continue
            v = _block_variance(f.s_s1[i], f.s_s2[i], n, f.s_s)
            ratio = f.c_s / v if v > 0.0 else math.inf
            if ratio >= 1.0:
                if _isolate(f, t, float(4 + i), 5.0):
                    mm_R[i, i] *= _INFLATE_R
                    steady[0] = 0
            elif ratio > f.peak[7 + i]:
                f.peak[7 + i] = ratio
        n = 0
    f.st[6] = n


def fdir_strain(f, k, y, mm_R, steady):
    """On a strain sample ``y`` (3,): test 5 and the exclusion of a dead channel (its variance in the modal
    observer's ``mm_R`` inflated, the observer's ``steady`` flag cleared)."""


@overload(fdir_strain, inline="always")
def _ol_fdir_strain(f, k, y, mm_R, steady):
    if _none(f):
        return lambda f, k, y, mm_R, steady: None
    return lambda f, k, y, mm_R, steady: _strain_on(f, k, y, mm_R, steady)


def sensor_fdir_events(f: SensorFdirModel | None) -> list[dict]:
    """The sensor FDIR's events of a run: ``{"t", "event", "unit", "kind"}`` (``kind``: the test that fired)."""
    if f is None:
        return []
    return [dict(t=float(f.events[i, 0]), event=SENSOR_EVENT_NAMES[int(f.events[i, 1])],
                 unit=SENSOR_UNITS[int(f.events[i, 2])], kind=SENSOR_TESTS[int(f.events[i, 3])])
            for i in range(int(f.st[5]))]


def sensor_fdir_summary(f: SensorFdirModel) -> dict:
    """The tests' thresholds and how close each came to an alarm in health (``peak``: statistic over threshold,
    for the lower-tail tests threshold over statistic; an alarm is at 1)."""
    names = ["gyro_variance_x", "gyro_variance_y", "gyro_variance_z", "increment_x", "increment_y", "increment_z",
             "star_tracker_stale", "strain_variance_1", "strain_variance_2", "strain_variance_3"]
    return dict(c_gyro=float(f.c_g), c_strain=float(f.c_s), c_star_tracker=float(f.c_st), h_increment=float(f.h_inc),
                peak={n: float(v) for n, v in zip(names, f.peak)})
