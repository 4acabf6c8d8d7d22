"""Multiplicative extended Kalman filter: attitude and gyro bias from a rate gyro and a star tracker.

Flight-software side: the filter knows the nominal sensor parameters only. Formulation of
Markley & Crassidis, *Fundamentals of Spacecraft Attitude Determination and Control* (2014), §6.2,
and Crassidis & Junkins, *Optimal Estimation of Dynamic Systems*, 2nd ed., §7.2, written with DCMs:

* true attitude ``C_BN = exp(-[dtheta x]) C_hat``; error state ``dx = [dtheta (3) | dbeta (3)]``,
  ``dbeta = beta - beta_hat`` (rad, rad/s);
* gyro model ``omega_m = omega + beta + n_v``, ``beta_dot = n_u`` (ARW ``s_v``, RRW ``s_u``);
* propagation over a gyro period ``dt`` with ``omega_hat = omega_m - beta_hat``:
  ``C_hat <- exp(-[omega_hat dt x]) C_hat``, ``P <- Phi P Phi^T + Q_d`` with
  ``Phi = [[exp(-[omega_hat dt x]), -(I dt - [omega_hat x] dt^2 / 2)], [0, I]]`` and
  ``Q_d = [[(s_v^2 dt + s_u^2 dt^3 / 3) I, -s_u^2 dt^2 / 2 I], [-s_u^2 dt^2 / 2 I, s_u^2 dt I]]``
  (Crassidis & Junkins Eq. 7.43);
* star-tracker update with ``C_BN,m = C_BS C_SN,m``: residual ``z = a(C_BN,m C_hat(t - L)^T)``
  (:func:`~flexsat.navigation.sensors.dcm_small_angle`), ``H = [I 0]``, measurement covariance
  ``R_B = C_BS diag(s_c^2, s_c^2, s_a^2) C_SB``, Joseph-form covariance update
  ``P <- (I - K H) P (I - K H)^T + K R K^T``; reset ``C_hat <- exp(-[dtheta x]) C_hat``,
  ``beta_hat <- beta_hat + dbeta``. A measurement of latency ``L`` is compared with the estimate
  turned back by ``omega_hat L`` (constant rate over the latency).

The rate estimate is ``omega_hat = omega_m - beta_hat``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from flexsat.attitude import dcm_to_mrp, mrp_switch, mrp_to_dcm
from flexsat.jit import KERNEL
from flexsat.navigation.sensors import dcm_small_angle, rotation_dcm
from flexsat.navigation.small import copy_into, inv3, mm, mm_bt, mv, sym_into

__all__ = ["MEKFTuning", "MEKF", "mekf_propagate", "mekf_update", "measurement_covariance", "run_mekf"]


class MEKFTuning(NamedTuple):
    """Filter noise model: ``sigma_v`` (rad/sqrt(s)), ``sigma_u`` (rad/s^(3/2)), ``R_B`` (3, 3) star-tracker
    covariance in B (rad^2), ``C_BS`` (3, 3) nominal mounting, ``latency`` (s)."""

    sigma_v: float
    sigma_u: float
    R_B: np.ndarray
    C_BS: np.ndarray
    latency: float


def measurement_covariance(sigma_cross: float, sigma_about: float, C_SB: np.ndarray) -> np.ndarray:
    """``R_B = C_BS diag(s_c^2, s_c^2, s_a^2) C_SB`` (rad^2; boresight along S z)."""
    C_SB = np.asarray(C_SB, dtype=float)
    return np.ascontiguousarray(C_SB.T @ np.diag([sigma_cross**2, sigma_cross**2, sigma_about**2]) @ C_SB)


@njit(**KERNEL)
def mekf_propagate(C, beta, P, omega_m, dt, tun):
    """Propagate ``C`` (3, 3), ``P`` (6, 6) in place over ``dt`` with the gyro output ``omega_m`` (module doc)."""
    w = np.empty(3)
    for i in range(3):
        w[i] = (omega_m[i] - beta[i]) * dt
    R = rotation_dcm(w)
    Cn = mm(R, C)
    copy_into(Cn, C)
    Phi = np.eye(6)
    for i in range(3):
        for j in range(3):
            Phi[i, j] = R[i, j]
    # Phi12 = -(I dt - [w x] dt / 2) with w = omega_hat dt
    for i in range(3):
        Phi[i, 3 + i] = -dt
    Phi[0, 4] += -0.5 * w[2] * dt
    Phi[0, 5] += 0.5 * w[1] * dt
    Phi[1, 3] += 0.5 * w[2] * dt
    Phi[1, 5] += -0.5 * w[0] * dt
    Phi[2, 3] += -0.5 * w[1] * dt
    Phi[2, 4] += 0.5 * w[0] * dt
    Pn = mm_bt(mm(Phi, P), Phi)
    sv2, su2 = tun.sigma_v * tun.sigma_v, tun.sigma_u * tun.sigma_u
    q11 = sv2 * dt + su2 * dt * dt * dt / 3.0
    q12 = -0.5 * su2 * dt * dt
    q22 = su2 * dt
    for i in range(3):
        Pn[i, i] += q11
        Pn[i, 3 + i] += q12
        Pn[3 + i, i] += q12
        Pn[3 + i, 3 + i] += q22
    sym_into(Pn, P)


@njit(**KERNEL)
def mekf_update(C, beta, P, C_SN_m, omega_hat, tun, out):
    """Star-tracker update of ``C``, ``beta``, ``P`` in place (Joseph form); ``out`` (3,) receives the
    residual ``z``; returns the NIS ``z^T S^-1 z``."""
    C_BN_m = mm(tun.C_BS, C_SN_m)
    L = tun.latency
    if L > 0.0:
        back = np.empty(3)
        for i in range(3):
            back[i] = -omega_hat[i] * L
        Cc = mm(rotation_dcm(back), C)
    else:
        Cc = C
    z = dcm_small_angle(mm_bt(C_BN_m, Cc))
    PHt = np.ascontiguousarray(P[:, 0:3])  # P H^T
    S = PHt[0:3, :] + tun.R_B
    S_inv = inv3(S)
    K = mm(PHt, S_inv)  # (6, 3)
    dx = mv(K, z)
    IKH = np.eye(6)
    for i in range(6):
        for j in range(3):
            IKH[i, j] -= K[i, j]
    Pn = mm_bt(mm(IKH, P), IKH) + mm_bt(mm(K, tun.R_B), K)
    sym_into(Pn, P)
    Cn = mm(rotation_dcm(dx[0:3]), C)
    # re-orthonormalise through the MRP (C_hat stays a rotation to rounding)
    s, _ = mrp_switch(dcm_to_mrp(Cn))
    copy_into(mrp_to_dcm(s), C)
    for i in range(3):
        beta[i] += dx[3 + i]
        out[i] = z[i]
    v = mv(S_inv, z)
    return z[0] * v[0] + z[1] * v[1] + z[2] * v[2]


@njit(**KERNEL)
def run_mekf(C0, beta0, P0, omega_m, dt, st_index, C_SN_m, tun):
    """The filter over a gyro series ``omega_m`` (n, 3) of period ``dt`` with star-tracker measurements
    ``C_SN_m`` (m, 3, 3) applied after gyro sample ``st_index[i]`` (sorted).

    Returns the estimates after each gyro sample: ``C_hat`` (n, 3, 3), ``beta_hat`` (n, 3), the
    covariance ``P`` (n, 6, 6), and the NIS of each star-tracker update (m,).
    """
    n = omega_m.shape[0]
    C = C0.copy()
    beta = beta0.copy()
    P = P0.copy()
    Cs = np.empty((n, 3, 3))
    bs = np.empty((n, 3))
    Ps = np.empty((n, 6, 6))
    nis = np.full(C_SN_m.shape[0], np.nan)
    z = np.empty(3)
    j = 0
    for k in range(n):
        mekf_propagate(C, beta, P, omega_m[k], dt, tun)
        while j < st_index.shape[0] and st_index[j] == k:
            wh = omega_m[k] - beta
            nis[j] = mekf_update(C, beta, P, C_SN_m[j], wh, tun, z)
            j += 1
        Cs[k] = C
        bs[k] = beta
        Ps[k] = P
    return Cs, bs, Ps, nis


class MEKF:
    """The filter as an object (flight software): :meth:`propagate` per gyro sample, :meth:`update` per
    star-tracker sample; :attr:`sigma_BN`, :attr:`omega_BN_B` (``omega_m - beta_hat``), :attr:`beta`, :attr:`P`.

    Parameters
    ----------
    tuning : :class:`MEKFTuning`.
    sigma_BN0 : initial attitude estimate (MRP).
    beta0 : initial bias estimate, rad/s.
    P0 : (6, 6) initial covariance (rad^2, (rad/s)^2).
    """

    def __init__(self, tuning: MEKFTuning, sigma_BN0, beta0, P0):
        self.tuning = tuning
        self.C = np.ascontiguousarray(mrp_to_dcm(np.asarray(sigma_BN0, dtype=float)))
        self.beta = np.array(beta0, dtype=float)
        self.P = np.array(P0, dtype=float)
        self.omega_m = np.zeros(3)
        self.z = np.zeros(3)
        self.nis = math.nan

    def propagate(self, omega_m, dt: float) -> None:
        self.omega_m = np.ascontiguousarray(omega_m, dtype=float)
        mekf_propagate(self.C, self.beta, self.P, self.omega_m, float(dt), self.tuning)

    def update(self, C_SN_m) -> float:
        self.nis = mekf_update(self.C, self.beta, self.P, np.ascontiguousarray(C_SN_m, dtype=float),
                               self.omega_BN_B, self.tuning, self.z)
        return self.nis

    @property
    def sigma_BN(self) -> np.ndarray:
        s, _ = mrp_switch(dcm_to_mrp(self.C))
        return s

    @property
    def omega_BN_B(self) -> np.ndarray:
        return self.omega_m - self.beta
