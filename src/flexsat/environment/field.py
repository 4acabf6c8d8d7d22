"""Geomagnetic field models in N: centred / tilted dipole (compiled) and IGRF (tabulated, optional ``ppigrf``).

Earth rotation model (stated once, used by both models): the planet-fixed frame P turns
uniformly about N's z axis, ``C_PN = R3(theta)`` with ``theta(t) = theta0 + omega_E t``
(:func:`planet_angle`; ``omega_E = 7.2921159e-5 rad/s``, ``theta0`` the angle of P's x axis
(Greenwich) at ``t = 0``). No precession, nutation or polar motion: over days their effect on the
field direction is far below the dipole model's own error.

Dipole (Basilisk ``magneticFieldCenteredDipole``, Schaub & Junkins §4.6 / doi:10.1007/978-1-4939-0802-8
p. 405)::

    B_P = (R_ref / |r|)^3 [3 r_hat_P (r_hat_P . X) - X],    X = [g11, h11, g10]
    B_N = C_PN^T B_P,                                       r_P = C_PN r_N

with the first three Gauss coefficients (T). ``centred_dipole`` keeps only the axial ``g10``
(``g11 = h11 = 0``); ``tilted_dipole`` all three (Basilisk's ``centeredDipoleMagField(.., "earth")``
values by default). IGRF: :func:`field_table` evaluates ``ppigrf.igrf_gc`` (geocentric
spherical components) on a uniform time grid along the orbit; the plant interpolates the table
linearly in time (relative error about 1.3e-4 at the default 10 s on a 500 km orbit, measured in
``tests/test_environment.py``; it falls as the square of the step).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flexsat.jit import KERNEL

__all__ = ["planet_angle", "dipole_field_N", "dipole_field_rate_N", "dipole_field_series", "field_table", "table_field_N",
           "igrf_field_N"]

_JIT = KERNEL  # the JIT policy (flexsat.jit)


@njit(**_JIT)
def planet_angle(t, theta0, omega_E):
    """``theta(t) = theta0 + omega_E t``: the rotation angle of the planet-fixed frame about N's z axis, rad."""
    return theta0 + omega_E * t


@njit(**_JIT)
def dipole_field_N(r0, r1, r2, theta, X, R_ref):
    """Dipole field ``B_N`` (T, a 3-tuple) at ``r_N`` (m) with the planet frame at angle ``theta`` (module docstring)."""
    c = np.cos(theta)
    s = np.sin(theta)
    p0 = c * r0 + s * r1
    p1 = -s * r0 + c * r1
    p2 = r2
    rn = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    h0 = p0 / rn
    h1 = p1 / rn
    h2 = p2 / rn
    q = R_ref / rn
    k = q * q * q
    d = 3.0 * (h0 * X[0] + h1 * X[1] + h2 * X[2])
    b0 = k * (d * h0 - X[0])
    b1 = k * (d * h1 - X[1])
    b2 = k * (d * h2 - X[2])
    return c * b0 - s * b1, s * b0 + c * b1, b2


@njit(**_JIT)
def dipole_field_rate_N(r0, r1, r2, v0, v1, v2, theta, omega_E, X, R_ref):
    """Time derivative ``dB_N/dt`` (T/s, a 3-tuple) of :func:`dipole_field_N` along a path with velocity ``v_N`` (m/s)
    while the planet frame turns at ``omega_E`` (rad/s)::

        r_P = C_PN r_N,   r_P' = C_PN v_N - omega_E e_z x r_P,   B_P = R_ref^3 [3 r_P (r_P . X) / r^5 - X / r^3]
        B_P' = R_ref^3 [3 (r_P' (r_P . X) + r_P (r_P' . X)) / r^5 - 15 r_P (r_P . X)(r_P . r_P') / r^7
                        + 3 X (r_P . r_P') / r^5]
        B_N' = C_PN^T (B_P' + omega_E e_z x B_P)

    (``C_PN = R3(theta)``). Used by the plant for the cubic Hermite interpolation of the field between its exact
    evaluations (:func:`flexsat.dynamics.model.rk4_advance`)."""
    c = np.cos(theta)
    s = np.sin(theta)
    p0 = c * r0 + s * r1
    p1 = -s * r0 + c * r1
    p2 = r2
    q0 = c * v0 + s * v1 + omega_E * p1
    q1 = -s * v0 + c * v1 - omega_E * p0
    q2 = v2
    rr = p0 * p0 + p1 * p1 + p2 * p2
    i3 = 1.0 / (rr * np.sqrt(rr))
    i5 = i3 / rr
    i7 = i5 / rr
    k = R_ref * R_ref * R_ref
    px = p0 * X[0] + p1 * X[1] + p2 * X[2]
    qx = q0 * X[0] + q1 * X[1] + q2 * X[2]
    pq = p0 * q0 + p1 * q1 + p2 * q2
    b0 = k * (3.0 * p0 * px * i5 - X[0] * i3)
    b1 = k * (3.0 * p1 * px * i5 - X[1] * i3)
    a = 3.0 * i5
    e = 15.0 * px * pq * i7
    f = 3.0 * pq * i5
    u0 = k * (a * (q0 * px + p0 * qx) - e * p0 + f * X[0]) - omega_E * b1
    u1 = k * (a * (q1 * px + p1 * qx) - e * p1 + f * X[1]) + omega_E * b0
    u2 = k * (a * (q2 * px + p2 * qx) - e * p2 + f * X[2])
    return c * u0 - s * u1, s * u0 + c * u1, u2


@njit(**_JIT)
def table_field_N(t, t0, dt_tab, BN):
    """``B_N`` (a 3-tuple) linearly interpolated in the table ``BN`` (K, 3) sampled at ``t0 + k dt_tab``; held beyond it."""
    u = (t - t0) / dt_tab
    K = BN.shape[0]
    if u <= 0.0:
        return BN[0, 0], BN[0, 1], BN[0, 2]
    if u >= K - 1:
        return BN[K - 1, 0], BN[K - 1, 1], BN[K - 1, 2]
    k = int(np.floor(u))
    w = u - k
    return ((1.0 - w) * BN[k, 0] + w * BN[k + 1, 0], (1.0 - w) * BN[k, 1] + w * BN[k + 1, 1],
            (1.0 - w) * BN[k, 2] + w * BN[k + 1, 2])


def dipole_field_series(r_N, t, X, R_ref, theta0, omega_E) -> np.ndarray:
    """``B_N`` (K, 3) of :func:`dipole_field_N` at the positions ``r_N`` (K, 3) and times ``t`` (K,)."""
    r_N = np.asarray(r_N, dtype=float).reshape(-1, 3)
    t = np.broadcast_to(np.asarray(t, dtype=float), (r_N.shape[0],))
    X = np.ascontiguousarray(X, dtype=float)
    out = np.empty_like(r_N)
    for k in range(r_N.shape[0]):
        out[k] = dipole_field_N(r_N[k, 0], r_N[k, 1], r_N[k, 2], planet_angle(t[k], theta0, omega_E), X, R_ref)
    return out


def igrf_field_N(r_N, t, epoch: str, theta0: float, omega_E: float) -> np.ndarray:
    """IGRF ``B_N`` (K, 3), T, at ``r_N`` (K, 3) m and ``t`` (K,) s after ``epoch`` (ISO date), through ``ppigrf``.

    ``ppigrf.igrf_gc(r_km, colatitude_deg, longitude_deg, date)`` gives ``(B_r, B_theta, B_phi)`` in nT;
    ``B_P = B_r r_hat + B_theta theta_hat + B_phi phi_hat``, then ``B_N = C_PN^T B_P``. The Gauss
    coefficients are those of ``epoch`` (the secular variation over one run is neglected).
    Raises ``ImportError`` naming the extra when ``ppigrf`` is missing.
    """
    try:
        import ppigrf
    except ImportError:  # pragma: no cover - depends on the installation
        raise ImportError("environment.magnetic_field = 'igrf' needs the ppigrf package: pip install 'flexsat[igrf]'") from None
    import datetime as _dt

    date = _dt.datetime.fromisoformat(epoch)
    r_N = np.asarray(r_N, dtype=float).reshape(-1, 3)
    t = np.broadcast_to(np.asarray(t, dtype=float), (r_N.shape[0],))
    th = theta0 + omega_E * t
    c, s = np.cos(th), np.sin(th)
    px = c * r_N[:, 0] + s * r_N[:, 1]
    py = -s * r_N[:, 0] + c * r_N[:, 1]
    pz = r_N[:, 2]
    rn = np.sqrt(px * px + py * py + pz * pz)
    colat = np.arccos(np.clip(pz / rn, -1.0, 1.0))
    lon = np.arctan2(py, px)
    Br, Bt, Bp = ppigrf.igrf_gc(rn / 1e3, np.degrees(colat), np.degrees(lon), date)
    Br, Bt, Bp = (np.asarray(b, dtype=float).reshape(-1) * 1e-9 for b in (Br, Bt, Bp))
    st, ct, sp, cp = np.sin(colat), np.cos(colat), np.sin(lon), np.cos(lon)
    bx = Br * st * cp + Bt * ct * cp - Bp * sp
    by = Br * st * sp + Bt * ct * sp + Bp * cp
    bz = Br * ct - Bt * st
    return np.column_stack([c * bx - s * by, s * bx + c * by, bz])


def field_table(orbit, t_final: float, dt_tab: float, epoch: str, theta0: float, omega_E: float):
    """IGRF ``B_N`` sampled every ``dt_tab`` on ``[0, t_final + dt_tab]`` along ``orbit``: ``(t0, dt_tab, BN (K, 3))``."""
    K = int(math.ceil(t_final / dt_tab)) + 2
    t = np.arange(K) * dt_tab
    r, _ = orbit.rv(t)
    return 0.0, float(dt_tab), np.ascontiguousarray(igrf_field_N(r, t, epoch, theta0, omega_E))
