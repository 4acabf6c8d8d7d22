"""Wheel momentum management with magnetorquers: the cross-product law of the flight software.

Runs beside any attitude controller, every ``momentum.dt`` (Basilisk ``mtbMomentumManagement``
family; Camillo & Markley, "Magnetic torquer control laws", and Sidi, Spacecraft Dynamics and
Control, §7.6)::

    h_w,B = G (I_w Omega)                     (measured speeds, nominal I_w and axes)
    dh    = h_w,B - h_target
    m_B   = k (dh x B_B) / |B_B|^2            -> torque m_B x B_B = -k dh_perp
    m     = sat_{m_max}(A^+ m_B),             m_B,applied = A m

``dh_perp`` is the part of ``dh`` across the field: the rods can never act along ``B``, so a
momentum along the field waits for the field to turn (it does, twice per orbit on an inclined
orbit). The attitude controller sees the dipole torque as a disturbance and the wheels absorb it,
which is what moves their momentum towards ``h_target``. Per-rod clipping keeps each rod within its
limit (it may turn ``m_B`` slightly away from the ideal direction).

Flight-side field model (what it assumes): the dipole of the scenario's ``environment`` section
(``momentum.field_model``: tilted or centred) evaluated on the scenario's orbit (perfect orbit and
time knowledge), rotated into B with the *measured* attitude. With an ``igrf`` truth field that is a
model error of a few degrees in direction and ~10 % in magnitude, as on a real spacecraft that
carries a dipole model; with a dipole truth field it is exact. It reads only nominal parameters:
``scenario.wheels``, ``scenario.magnetorquers``, ``scenario.environment`` and ``scenario.momentum``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from flexsat.environment.field import dipole_field_N
from flexsat.environment.orbit import Orbit, orbit_from_params, orbit_rv
from flexsat.environment.torques import dcm_BN_apply
from flexsat.jit import KERNEL

__all__ = ["MomentumManager", "DumpingLaw", "cross_product_dipole", "dumping_dipole_into"]


def cross_product_dipole(dh_B, B_B, gain: float) -> np.ndarray:
    """``m_B = k (dh x B) / |B|^2`` (A m^2); zero for a zero field."""
    dh = np.asarray(dh_B, dtype=float)
    B = np.asarray(B_B, dtype=float)
    bb = float(B @ B)
    if not bb > 0.0:
        return np.zeros(3)
    return gain * np.cross(dh, B) / bb


class DumpingLaw(NamedTuple):
    """The nominal data of the law as :func:`dumping_dipole_into` takes it (:class:`MomentumManager` attributes).

    ``orbit`` the flight orbit (:class:`flexsat.environment.orbit.Orbit`); ``X`` (3,) the dipole ``[g11, h11, g10]`` (T), ``R_ref`` (m),
    ``theta0`` (rad), ``omega_E`` (rad/s) the flight field model; ``A`` (3, n_rods) rod axes, ``A_pinv``
    (n_rods, 3) its pseudo-inverse, ``m_max`` (n_rods,) A m^2; ``G`` (3, n), ``I_w`` (n,) kg m^2 the nominal
    wheels; ``gain`` 1/s; ``h_target`` (3,) N m s in B.
    """

    orbit: Orbit
    X: np.ndarray
    R_ref: float
    theta0: float
    omega_E: float
    A: np.ndarray
    A_pinv: np.ndarray
    m_max: np.ndarray
    G: np.ndarray
    I_w: np.ndarray
    gain: float
    h_target: np.ndarray


@njit(**KERNEL)
def dumping_dipole_into(t, sigma_BN, Omega, law, rods, m_B):
    """The law of the module docstring at time ``t`` for the measured ``sigma_BN`` and wheel speeds ``Omega``:
    the rod dipoles ``sat_{m_max}(A^+ k (dh x B_B) / |B_B|^2)`` into ``rods`` (n_rods,) and the body dipole
    ``A rods`` into ``m_B`` (3,), A m^2 (``law``: :class:`DumpingLaw`). A zero field gives zero dipoles.

    ``dh = G (I_w Omega) - h_target``; ``B_B = C_BN B_N`` with ``B_N`` the flight dipole model at the flight
    orbit's ``r_N(t)`` (:func:`~flexsat.environment.orbit.orbit_rv`,
    :func:`~flexsat.environment.field.dipole_field_N`, :func:`~flexsat.environment.torques.dcm_BN_apply`).
    """
    G = law.G
    Iw = law.I_w
    ht = law.h_target
    dh0 = 0.0
    dh1 = 0.0
    dh2 = 0.0
    for j in range(G.shape[1]):
        hj = Iw[j] * Omega[j]
        dh0 += G[0, j] * hj
        dh1 += G[1, j] * hj
        dh2 += G[2, j] * hj
    dh0 -= ht[0]
    dh1 -= ht[1]
    dh2 -= ht[2]
    o = law.orbit
    r = orbit_rv(t, o.mu, o.a, o.e, o.n, o.M0, o.P, o.Q)
    bn = dipole_field_N(r[0], r[1], r[2], law.theta0 + law.omega_E * t, law.X, law.R_ref)
    b = dcm_BN_apply(sigma_BN[0], sigma_BN[1], sigma_BN[2], bn[0], bn[1], bn[2])
    bb = b[0] * b[0] + b[1] * b[1] + b[2] * b[2]
    k = law.gain
    c0 = 0.0
    c1 = 0.0
    c2 = 0.0
    if bb > 0.0:
        c0 = k * (dh1 * b[2] - dh2 * b[1]) / bb
        c1 = k * (dh2 * b[0] - dh0 * b[2]) / bb
        c2 = k * (dh0 * b[1] - dh1 * b[0]) / bb
    Ap = law.A_pinv
    mx = law.m_max
    for i in range(Ap.shape[0]):
        v = Ap[i, 0] * c0 + Ap[i, 1] * c1 + Ap[i, 2] * c2
        if v > mx[i]:
            v = mx[i]
        elif v < -mx[i]:
            v = -mx[i]
        rods[i] = v
    A = law.A
    for r_ in range(3):
        v = 0.0
        for i in range(A.shape[1]):
            v += A[r_, i] * rods[i]
        m_B[r_] = v


class MomentumManager:
    """The cross-product dumping law (module docstring), with its own nominal copy of every parameter.

    Parameters
    ----------
    orbit : :class:`flexsat.environment.orbit.Orbit` of the flight model.
    X, R_ref, theta0, omega_E : the flight field model's dipole ``[g11, h11, g10]`` (T), its radius (m)
        and the Earth rotation (rad, rad/s) (:mod:`flexsat.environment.field`).
    rod_axes : (3, n_rods) unit rod axes ``A``; ``m_max`` (n_rods,) their dipole limits, A m^2.
    G, I_w : nominal wheel axes (3, n) and spin inertias (n,).
    gain : ``k``, 1/s; ``h_target`` (3,) N m s in B.

    :meth:`update` is one compiled call (:func:`dumping_dipole_into`, about 9 us against 235 us for the
    same law in NumPy on a 2-core AMD EPYC: 5700 updates per orbit at ``momentum.dt = 1 s``).
    """

    def __init__(self, *, orbit, X, R_ref, theta0, omega_E, rod_axes, m_max, G, I_w, gain, h_target):
        self.orbit = orbit
        self.X = np.ascontiguousarray(X, dtype=float)
        self.R_ref, self.theta0, self.omega_E = float(R_ref), float(theta0), float(omega_E)
        self.A = np.ascontiguousarray(rod_axes, dtype=float)
        self.A_pinv = np.ascontiguousarray(np.linalg.pinv(self.A))
        self.m_max = np.ascontiguousarray(m_max, dtype=float)
        self.G = np.ascontiguousarray(G, dtype=float)
        self.I_w = np.ascontiguousarray(I_w, dtype=float)
        self.gain = float(gain)
        self.h_target = np.ascontiguousarray(h_target, dtype=float)
        self.last_rods = np.zeros(self.A.shape[1])
        self.law = DumpingLaw(
            orbit=orbit, X=self.X, R_ref=self.R_ref, theta0=self.theta0, omega_E=self.omega_E, A=self.A, A_pinv=self.A_pinv,
            m_max=self.m_max, G=self.G, I_w=self.I_w, gain=self.gain, h_target=self.h_target)

    @classmethod
    def from_scenario(cls, scenario) -> "MomentumManager":
        """The law of a scenario from its nominal sections (module docstring)."""
        env, mm, rods, wh = scenario.environment, scenario.momentum, scenario.magnetorquers, scenario.wheels
        X = [0.0, 0.0, env.g10] if mm.field_model == "centred_dipole" else [env.g11, env.h11, env.g10]
        return cls(orbit=orbit_from_params(env.orbit), X=X, R_ref=env.R_ref, theta0=env.theta0, omega_E=env.omega_E,
                   rod_axes=rods.axes, m_max=rods.m_max, G=wh.axes, I_w=wh.I_w, gain=mm.gain, h_target=mm.h_target)

    def field_B(self, t: float, sigma_BN) -> np.ndarray:
        """The flight model's ``B_B`` (T) at time ``t`` and the attitude ``sigma_BN``."""
        o = self.orbit
        r = orbit_rv(float(t), o.mu, o.a, o.e, o.n, o.M0, o.P, o.Q)
        bn = dipole_field_N(r[0], r[1], r[2], self.theta0 + self.omega_E * float(t), self.X, self.R_ref)
        s = sigma_BN
        return np.array(dcm_BN_apply(float(s[0]), float(s[1]), float(s[2]), bn[0], bn[1], bn[2]))

    def wheel_momentum_B(self, Omega) -> np.ndarray:
        """``G (I_w Omega)``, N m s (Basilisk's ``Gs Js Omega``)."""
        return self.G @ (self.I_w * np.asarray(Omega, dtype=float))

    def update(self, t: float, sigma_BN, Omega) -> np.ndarray:
        """The body dipole ``A sat(A^+ m_B)`` (A m^2, a new (3,) array) for the measured attitude and wheel
        speeds (:func:`dumping_dipole_into`); the rod dipoles in :attr:`last_rods`."""
        rods = np.empty(self.A.shape[1])
        m_B = np.empty(3)
        dumping_dipole_into(float(t), np.ascontiguousarray(sigma_BN, dtype=float),
                            np.ascontiguousarray(Omega, dtype=float), self.law, rods, m_B)
        self.last_rods = rods
        return m_B
