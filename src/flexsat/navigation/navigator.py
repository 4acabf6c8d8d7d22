"""The navigation chain of the closed loop: sensors sampled from the truth, estimators fed only the sensors.

Per inner update ``k`` (``t = k dt_c``), one compiled call (:func:`navigation_step`) of two parts:

1. **truth side**, :func:`sensors_step`: from the loop's truth measurement vector ``y``
   (``[sigma_BN | omega_BN_B | eta | eta_dot | h_w | Omega | ...]``) it samples the gyro every
   ``n_g = dt_g / dt_c`` updates (the true rotation since its previous sample, an integrating gyro;
   at ``k = 0`` the instantaneous rate), the star tracker every ``n_st`` updates outside outages
   (delivered ``n_lat`` updates later), the strain sensors and the tachometers every update, and
   writes the sensor message ``msg = [gyro_new | omega_m (3) | st_new | C_SN,m (9, row-major) |
   y_strain (3) | Omega_m (n)]``;
2. **flight side**, :func:`nav_step`: from ``msg`` and the previous command ``u_c`` only, it
   propagates the MEKF on a new gyro sample, updates it on a delivered star-tracker sample, steps
   the modal observer (predict with ``u_c`` held over the last period, update with the strain
   measurement) and writes the estimated measurement ``y_est`` in the loop's layout:
   ``sigma_hat``, ``omega_hat = omega_m - beta_hat``, ``eta_hat``, ``eta_dot_hat``,
   ``h_w,hat = I_w (G^T omega_hat + Omega_m)`` (nominal wheels), ``Omega_m`` and the tracking
   block of the *estimated* attitude and rate (:func:`flexsat.guidance.tracking.tracking_error_into`).

The filters assume the configured sensor noise levels (no mismatch) and do not estimate the scale
factor, misalignment or quantisation, which act as unmodelled errors.

Initialisation (:meth:`Navigator.reset`): the MEKF starts from the star-tracker sample of ``t = 0``
(``C_hat = C_BS C_SN,m``, ``P_att = R_B``; that sample is not used again), a zero bias estimate
with ``navigation.bias_sigma0``, the modal observer from zero with ``navigation.eta_sigma0``, its torque-mismatch state (``navigation.torque_mismatch_sigma > 0``)
from zero with that stationary 1-sigma.

Noise: each sensor draws standard normals from its own stream (:func:`~flexsat.navigation.sensors.sensor_rng`)
in blocks of :data:`CHUNK` samples, so a run's noise does not depend on its length.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from numba import njit

from flexsat.attitude import dcm_to_mrp, mrp_switch, mrp_to_dcm
from flexsat.guidance.tracking import mrp_set_switched, tracking_error_into
from flexsat.handles import make_handle
from flexsat.jit import KERNEL, by_reference
from flexsat.navigation.mekf import MEKFTuning, measurement_covariance, mekf_propagate, mekf_update
from flexsat.navigation.modal_observer import modal_model, modal_step
from flexsat.navigation.sensor_faults import (
    gyro_faults,
    sensor_fault_model,
    star_tracker_blinded,
    star_tracker_frozen,
    strain_faults,
)
from flexsat.navigation.sensor_fdir import (
    fdir_after_propagate,
    fdir_gyro,
    fdir_no_star,
    fdir_star,
    fdir_strain,
    sensor_fdir_model,
)
from flexsat.navigation.sensors import (
    DEG_PER_H,
    gyro_sample,
    rotation_vector,
    sensor_models,
    sensor_rng,
    star_tracker_available,
    star_tracker_sample,
    strain_sample,
    tachometer_sample,
)
from flexsat.navigation.small import copy_into, mm_bt
from flexsat.params import Piezo

__all__ = ["Navigator", "NavigationRun", "sensors_step", "nav_step", "navigation_step", "CHUNK", "NAV_LOG_NAMES",
           "nav_log_widths"]

#: Samples per block of pre-drawn normals of each sensor.
CHUNK = 4096

#: Offsets of the blocks of the sensor message ``msg`` (module docstring; written by :func:`sensors_step`, read by
#: :func:`nav_step`): a new gyro sample (flag), its increments (3), a star-tracker sample due (flag), its attitude
#: C_SN,m (9, row-major), the strain samples (3), the tachometer speeds (n), :data:`MSG_TACH` + n in all.
MSG_GYRO_NEW, MSG_GYRO, MSG_ST_NEW, MSG_ST, MSG_STRAIN, MSG_TACH = 0, 1, 4, 5, 14, 17


@by_reference
@njit(**KERNEL)
def sensors_step(k, y, ml, C_last, gstate, st_pend, ipend, Zg, Zst, Zs, Zt, cnt, n_g, n_st, n_lat, dt_c,
                 models, msg, faults=None):
    """The truth side of update ``k`` (module docstring); returns 1 when a noise block is used up
    (the caller refills it), else 0. ``ipend[0]`` is the update index of the pending star-tracker
    sample (``-1``: none), ``cnt`` the next row of each block ``[gyro, star tracker, strain, tach]``.
    ``faults``: the sensor faults (:mod:`flexsat.navigation.sensor_faults`; ``None``: none). ``y`` is the truth
    measurement vector, read by the block offsets of ``ml`` (the loop's ``MeasurementLayout``)."""
    nw = ml.n_wheels
    C_BN = mrp_to_dcm(y[ml.sigma_BN:ml.sigma_BN + 3])
    t = k * dt_c
    msg[MSG_GYRO_NEW] = 0.0
    msg[MSG_ST_NEW] = 0.0
    if k == 0 or k % n_g == 0:
        if k == 0:
            phi = y[ml.omega_BN_B:ml.omega_BN_B + 3] * models.gyro.period  # the instantaneous rate, first sample
        else:
            phi = rotation_vector(mm_bt(C_BN, C_last))
        w = gyro_sample(phi, gstate, models.gyro, Zg[cnt[0]])
        gyro_faults(faults, t, w)
        cnt[0] += 1
        copy_into(C_BN, C_last)
        msg[MSG_GYRO_NEW] = 1.0
        for i in range(3):
            msg[MSG_GYRO + i] = w[i]
    if k % n_st == 0 and star_tracker_available(t, models.star_tracker) and not star_tracker_blinded(faults, t):
        C_st = star_tracker_sample(C_BN, models.star_tracker, Zst[cnt[1]])
        star_tracker_frozen(faults, t, C_st)
        copy_into(C_st, st_pend)
        cnt[1] += 1
        ipend[0] = k
    if ipend[0] >= 0 and k == ipend[0] + n_lat:
        msg[MSG_ST_NEW] = 1.0
        for i in range(3):
            for j in range(3):
                msg[MSG_ST + 3 * i + j] = st_pend[i, j]
        ipend[0] = -1
    ys = strain_sample(y[ml.eta:ml.eta_dot], models.strain, Zs[cnt[2]])
    strain_faults(faults, t, ys)
    cnt[2] += 1
    for i in range(3):
        msg[MSG_STRAIN + i] = ys[i]
    om = tachometer_sample(y[ml.Omega:ml.Omega + nw], models.tachometer, Zt[cnt[3]])
    cnt[3] += 1
    for j in range(nw):
        msg[MSG_TACH + j] = om[j]
    full = 0
    for i in range(4):
        if cnt[i] >= Zg.shape[0]:
            full = 1
    return full


@by_reference
@njit(**KERNEL)
def nav_step(k, u_prev, k_ref, y_prev, y, log_row, msg, C, beta, P, om_held, dt_g, tun, xm, Pm, gain, steady, mm, I_w,
             G, ml, ref, nis, R, sfd=None):
    """The flight side of update ``k`` (module docstring); returns whether the MRP set of the regulated
    error (``sigma_BR`` of the estimate; ``sigma_hat`` when regulating) switched against ``y_prev``.
    ``nis`` (2,) receives the NIS of a star-tracker update and of the modal update (NaN when none).
    If ``log_row >= 0`` the estimates are written into ``R[log_row]`` (:data:`NAV_LOG_NAMES` layout).
    ``sfd``: the sensor FDIR (:mod:`flexsat.navigation.sensor_fdir`; ``None``: none). The estimate ``y`` is written
    by the block offsets of ``ml`` (the loop's ``MeasurementLayout``)."""
    nm, nw = ml.n_modes, ml.n_wheels
    nis[0] = np.nan
    nis[1] = np.nan
    if msg[MSG_GYRO_NEW] > 0.5:
        om_new = msg[MSG_GYRO:MSG_GYRO + 3].copy()
        fdir_gyro(sfd, k, om_new, om_held, beta, P, msg[MSG_TACH:MSG_TACH + nw], xm[nm:2 * nm])
        if k > 0:
            mekf_propagate(C, beta, P, om_new, dt_g, tun)
            fdir_after_propagate(sfd, P, om_new, beta)
        for i in range(3):
            om_held[i] = om_new[i]
    w_hat = om_held - beta
    if msg[MSG_ST_NEW] > 0.5:
        C_m = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                C_m[i, j] = msg[MSG_ST + 3 * i + j]
        if fdir_star(sfd, k, C_m, C, P, om_held, beta):
            w_hat = om_held - beta
            z = np.empty(3)
            nis[0] = mekf_update(C, beta, P, C_m, w_hat, tun, z)
        w_hat = om_held - beta
    else:
        fdir_no_star(sfd, k)
    if k > 0:
        ys = msg[MSG_STRAIN:MSG_STRAIN + 3].copy()
        fdir_strain(sfd, k, ys, mm.R, steady)
        nis[1] = modal_step(xm, Pm, u_prev, ys, mm, gain, steady)
    s, _ = mrp_switch(dcm_to_mrp(C))
    o_s, o_w = ml.sigma_BN, ml.omega_BN_B
    for i in range(3):
        y[o_s + i] = s[i]
        y[o_w + i] = w_hat[i]
    for j in range(nm):
        y[ml.eta + j] = xm[j]
        y[ml.eta_dot + j] = xm[nm + j]
    for j in range(nw):
        gw = G[0, j] * w_hat[0] + G[1, j] * w_hat[1] + G[2, j] * w_hat[2]
        y[ml.h_w + j] = I_w[j] * (gw + msg[MSG_TACH + j])
        y[ml.Omega + j] = msg[MSG_TACH + j]
    o = ml.error
    if ref.on:
        tracking_error_into(y[o_s:o_s + 3], y[o_w:o_w + 3], ref.sigma_RN[k_ref], ref.omega_RN_N[k_ref],
                            ref.domega_RN_N[k_ref], y[o:o + 12])
        for i in range(3):
            y[o + 12 + i] = ref.sigma_RN[k_ref, i]
            y[o + 15 + i] = ref.omega_RN_N[k_ref, i]
    else:
        for i in range(3):
            y[o + i] = y[o_s + i]
            y[o + 3 + i] = y[o_w + i]
        for i in range(6, 18):
            y[o + i] = 0.0
    sw = mrp_set_switched(y_prev[o:o + 3], y[o:o + 3]) if k > 0 else False
    if log_row >= 0:
        row = R[log_row]
        for i in range(3):
            row[i] = y[o_s + i]
            row[3 + i] = w_hat[i]
            row[6 + i] = beta[i]
        for i in range(6):
            row[9 + i] = P[i, i]
        for j in range(2 * nm):
            row[15 + j] = xm[j]
            row[15 + 2 * nm + j] = Pm[j, j]
        row[15 + 4 * nm] = nis[0]
        row[16 + 4 * nm] = nis[1]
        for j in range(xm.shape[0] - 2 * nm):  # the torque-mismatch estimate (none: the log keeps NaN)
            row[17 + 4 * nm + j] = xm[2 * nm + j]
            row[20 + 4 * nm + j] = Pm[2 * nm + j, 2 * nm + j]
    return sw


class NavigationRun(NamedTuple):
    """The per-run data of :func:`navigation_step` (built in :meth:`Navigator.reset`), passed as one
    :class:`~flexsat.handles.RunHandle`; the arrays are the :class:`Navigator`'s own, updated in place.

    Truth side (:func:`sensors_step`): ``ml`` the loop's ``MeasurementLayout`` (the blocks of the measurement
    vectors, their mode and wheel counts); ``C_last`` (3, 3) attitude at
    the previous gyro sample; ``gstate`` (9,) gyro model state; ``st_pend`` (3, 3) pending star-tracker
    sample and ``ipend`` (1,) its update index; ``Zg``, ``Zst``, ``Zs``, ``Zt`` pre-drawn normals of
    each sensor and ``cnt`` (4,) their next rows; ``n_g``, ``n_st``, ``n_lat`` gyro and star-tracker
    periods and latency in updates; ``dt_c`` (s); ``models`` the sensor models; ``msg`` the sensor message.
    Flight side (:func:`nav_step`): MEKF ``C``, ``beta``, ``P``, held rate ``om_held``, gyro period
    ``dt_g`` (s), tuning ``tun``; modal observer ``xm`` (``2 nm + mm.n_d``: ``eta``, ``eta_dot`` and the
    torque mismatch), ``Pm``, ``gain``, ``steady``, model ``mm``;
    nominal ``I_w``, ``G``; the reference grid ``ref``; ``nis`` (2,); the navigation log ``R``.
    """

    ml: object
    C_last: np.ndarray
    gstate: np.ndarray
    st_pend: np.ndarray
    ipend: np.ndarray
    Zg: np.ndarray
    Zst: np.ndarray
    Zs: np.ndarray
    Zt: np.ndarray
    cnt: np.ndarray
    n_g: int
    n_st: int
    n_lat: int
    dt_c: float
    models: object
    msg: np.ndarray
    C: np.ndarray
    beta: np.ndarray
    P: np.ndarray
    om_held: np.ndarray
    dt_g: float
    tun: object
    xm: np.ndarray
    Pm: np.ndarray
    gain: np.ndarray
    steady: np.ndarray
    mm: object
    I_w: np.ndarray
    G: np.ndarray
    ref: object
    nis: np.ndarray
    R: np.ndarray
    faults: object = None
    sfd: object = None


@by_reference
@njit(**KERNEL)
def navigation_step(k, y, u_prev, k_ref, y_prev, y_est, log_row, run):
    """:func:`sensors_step` then :func:`nav_step` in one compiled call (the loop's per-update entry);
    ``run`` is the :class:`~flexsat.handles.RunHandle` of the run's :class:`NavigationRun`.

    Returns ``switched + 2 * refill``: the switch flag of :func:`nav_step` and whether a noise block is
    used up (the caller refills it)."""
    p = run.payload
    full = sensors_step(k, y, p.ml, p.C_last, p.gstate, p.st_pend, p.ipend, p.Zg, p.Zst, p.Zs, p.Zt, p.cnt,
                        p.n_g, p.n_st, p.n_lat, p.dt_c, p.models, p.msg, p.faults)
    sw = nav_step(k, u_prev, k_ref, y_prev, y_est, log_row, p.msg, p.C, p.beta, p.P, p.om_held, p.dt_g, p.tun, p.xm,
                  p.Pm, p.gain, p.steady, p.mm, p.I_w, p.G, p.ml, p.ref, p.nis, p.R, p.sfd)
    return (1 if sw else 0) + 2 * full


#: Column groups of the navigation log (``SimResult.navigation``), in order, with their widths.
NAV_LOG_NAMES = ("sigma_hat", "omega_hat", "beta_hat", "P_att_beta_diag", "eta_hat", "eta_dot_hat",
                 "P_modal_diag", "nis_star_tracker", "nis_modal", "torque_mismatch_hat", "P_mismatch_diag")


def nav_log_widths(nm: int) -> tuple[int, ...]:
    """Widths of the groups of :data:`NAV_LOG_NAMES` for ``nm`` modes; the torque-mismatch groups
    (estimate and variance, N m and N^2 m^2) stay NaN without that state."""
    return (3, 3, 3, 6, nm, nm, 2 * nm, 1, 1, 3, 3)


def _entry(dispatcher, args):
    """The compiled entry of ``dispatcher`` for the types of ``args`` (skips per-call type resolution)."""
    return dispatcher.compile(tuple(numba.typeof(a) for a in args))


class Navigator:
    """Sensors (truth side) and estimators (flight side) of one closed-loop run.

    Parameters
    ----------
    scenario : the run's scenario; the sensors use its ``[sensors]`` section, the estimators the nominal
        ``spacecraft``, ``wheels``, ``piezo``, ``sensors`` (noise levels) and ``navigation`` sections.
    n_log : number of log rows.
    meas_layout : the loop's ``MeasurementLayout`` (:func:`flexsat.loop.measurement_layout` of the plant): the
        blocks of the truth measurement the sensors read and of the estimate the estimators write.
    """

    def __init__(self, scenario, n_log: int, meas_layout):
        self.scn = scenario
        self.ml = meas_layout
        ctl, sn, nv = scenario.controller, scenario.sensors, scenario.navigation
        self.dt_c = float(ctl.dt_c)
        self.models = sensor_models(scenario)
        g = self.models.gyro
        self.n_g = max(1, int(round(g.period / self.dt_c)))
        self.n_st = max(1, int(round(self.models.star_tracker.period / self.dt_c)))
        self.n_lat = int(round(self.models.star_tracker.latency / self.dt_c))
        self.dt_g = self.n_g * self.dt_c
        self.nm = scenario.spacecraft.modes.n_modes
        self.nw = scenario.wheels.n_wheels
        if (meas_layout.n_modes, meas_layout.n_wheels) != (self.nm, self.nw):
            raise ValueError(f"navigation: the measurement layout has {meas_layout.n_modes} modes and "
                             f"{meas_layout.n_wheels} wheels, the scenario {self.nm} and {self.nw}")
        self.G = np.ascontiguousarray(scenario.wheels.axes, dtype=float)
        self.I_w = np.ascontiguousarray(scenario.wheels.I_w, dtype=float)
        st = self.models.star_tracker
        # filter noise: ARW; RRW plus the Gauss-Markov bias seen as a random walk (2 s_g^2 / tau_g)
        su = float(np.sqrt(g.sigma_u**2 + 2.0 * g.sigma_g**2 / g.tau_g))
        self.tuning = MEKFTuning(g.sigma_v, su, measurement_covariance(st.sigma_cross, st.sigma_about, st.C_SB),
                                 np.ascontiguousarray(st.C_SB.T), self.n_lat * self.dt_c)
        # the nominal piezo loop: the scenario's when controller.piezo is on (the rule of the plant)
        piezo = scenario.piezo if ctl.piezo else Piezo(mode="off")
        self.mm = modal_model(scenario.spacecraft, scenario.wheels, piezo, self.dt_c, torque_sigma=nv.torque_sigma,
                              modal_sigma=nv.modal_sigma, strain_sigma=sn.strain.sigma,
                              mismatch_sigma=nv.torque_mismatch_sigma, mismatch_tau=nv.torque_mismatch_tau)
        self.rngs = [sensor_rng(sn.seed, name) for name in ("gyro", "star_tracker", "strain", "tachometer")]
        self.widths = (9, 3, 3, self.nw)
        self.Z = [r.standard_normal((CHUNK, w)) for r, w in zip(self.rngs, self.widths)]
        self.cnt = np.zeros(4, dtype=np.int64)
        self.C_last = np.eye(3)
        self.gstate = np.zeros(9)
        self.st_pend = np.eye(3)
        self.ipend = np.full(1, -1, dtype=np.int64)
        self.msg = np.zeros(MSG_TACH + self.nw)
        self.C = np.eye(3)
        self.beta = np.zeros(3)
        self.P = np.zeros((6, 6))
        self.om_held = np.zeros(3)
        n2 = 2 * self.nm
        nx = n2 + self.mm.n_d
        self.xm = np.zeros(nx)
        self.Pm = np.eye(nx) * nv.eta_sigma0**2
        self.Pm[n2:, n2:] = np.eye(self.mm.n_d) * nv.torque_mismatch_sigma**2
        self.gain = np.zeros((nx + 3, 3))
        self.steady = np.zeros(1, dtype=np.int64)
        self.nis = np.zeros(2)
        self.width = sum(nav_log_widths(self.nm))
        self.R = np.full((n_log, self.width), np.nan)
        self._bias_sigma0 = float(nv.bias_sigma0) * DEG_PER_H
        self.faults = sensor_fault_model(scenario)  # the truth's sensor faults (None: none)
        self.sfd = sensor_fdir_model(scenario, self.models, self.tuning, self.dt_g, self.n_st)  # (None: off)

    def reset(self, y, ref, y_est) -> None:
        """Sample the sensors at ``k = 0`` (truth ``y``), initialise the filters and write ``y_est``."""
        args = (0, y, self.ml, self.C_last, self.gstate, self.st_pend, self.ipend, *self.Z, self.cnt,
                self.n_g, self.n_st, self.n_lat, self.dt_c, self.models, self.msg, self.faults)
        self._k_sensors = _entry(sensors_step, args)
        self._k_sensors(*args)
        if self.ipend[0] != 0 and self.msg[MSG_ST_NEW] < 0.5:
            raise ValueError("navigation: no star-tracker sample at t = 0 to initialise the MEKF (an outage at t = 0)")
        C_SN = self.st_pend.copy()
        self.C[:, :] = self.tuning.C_BS @ C_SN
        self.ipend[0] = -1
        self.msg[MSG_ST_NEW] = 0.0  # the initial sample is not used again as an update
        self.P[:, :] = 0.0
        self.P[:3, :3] = self.tuning.R_B
        self.P[3:, 3:] = np.eye(3) * self._bias_sigma0**2
        # the arguments that stay the same objects for the whole run, after the per-update ones
        self._s_args = (self.ml, self.C_last, self.gstate, self.st_pend, self.ipend, *self.Z, self.cnt,
                        self.n_g, self.n_st, self.n_lat, self.dt_c, self.models, self.msg)
        self._n_args = (self.msg, self.C, self.beta, self.P, self.om_held, self.dt_g, self.tuning, self.xm, self.Pm,
                        self.gain, self.steady, self.mm, self.I_w, self.G, self.ml, ref, self.nis, self.R,
                        self.sfd)
        args = (0, np.zeros(3), 0, y_est, y_est, 0) + self._n_args
        _entry(nav_step, args)(*args)
        self.run = make_handle(NavigationRun(*self._s_args, self.C, self.beta, self.P, self.om_held, self.dt_g,
                                              self.tuning, self.xm, self.Pm, self.gain, self.steady, self.mm,
                                              self.I_w, self.G, ref, self.nis, self.R, self.faults, self.sfd))
        self._k_step = _entry(navigation_step, (1, y, np.zeros(3), 0, y_est, y_est, -1, self.run))

    def step(self, k: int, y, u_prev, k_ref: int, y_prev, y_est, log_row: int) -> bool:
        """Update ``k``: sensors from the truth ``y``, estimators from the sensors and ``u_prev`` (the reference
        is the one given to :meth:`reset`, sampled at ``k_ref``); writes ``y_est`` and returns the switch flag
        of the estimated error."""
        code = self._k_step(k, y, u_prev, k_ref, y_prev, y_est, log_row, self.run)
        if code > 1:
            self.refill()
        return (code & 1) == 1

    def refill(self) -> None:
        """Draw a new block of normals for every sensor whose block is used up."""
        for i, (r, w) in enumerate(zip(self.rngs, self.widths)):
            if self.cnt[i] >= CHUNK:
                self.Z[i][:, :] = r.standard_normal((CHUNK, w))
                self.cnt[i] = 0

    def columns(self, n_rows: int) -> dict[str, np.ndarray]:
        """The navigation log as named arrays (first ``n_rows`` rows; :data:`NAV_LOG_NAMES`)."""
        R, nm = self.R[:n_rows], self.nm
        out, o = {}, 0
        for name, w in zip(NAV_LOG_NAMES, nav_log_widths(nm)):
            out[name] = R[:, o].copy() if w == 1 else np.ascontiguousarray(R[:, o:o + w])
            o += w
        return out

