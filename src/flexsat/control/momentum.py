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

import numpy as np

from flexsat.environment.field import dipole_field_N
from flexsat.environment.orbit import orbit_from_params, orbit_rv
from flexsat.environment.torques import dcm_BN_apply

__all__ = ["MomentumManager", "cross_product_dipole"]


def cross_product_dipole(dh_B, B_B, gain: float) -> np.ndarray:
    """``m_B = k (dh x B) / |B|^2`` (A m^2); zero for a zero field."""
    dh = np.asarray(dh_B, dtype=float)
    B = np.asarray(B_B, dtype=float)
    bb = float(B @ B)
    if not bb > 0.0:
        return np.zeros(3)
    return gain * np.cross(dh, B) / bb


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
    """

    def __init__(self, *, orbit, X, R_ref, theta0, omega_E, rod_axes, m_max, G, I_w, gain, h_target):
        self.orbit = orbit
        self.X = np.ascontiguousarray(X, dtype=float)
        self.R_ref, self.theta0, self.omega_E = float(R_ref), float(theta0), float(omega_E)
        self.A = np.ascontiguousarray(rod_axes, dtype=float)
        self.A_pinv = np.linalg.pinv(self.A)
        self.m_max = np.asarray(m_max, dtype=float)
        self.G = np.asarray(G, dtype=float)
        self.I_w = np.asarray(I_w, dtype=float)
        self.gain = float(gain)
        self.h_target = np.asarray(h_target, dtype=float)
        self.last_rods = np.zeros(self.A.shape[1])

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
        """The body dipole ``A sat(A^+ m_B)`` (A m^2, (3,)) for the measured attitude and wheel speeds."""
        dh = self.wheel_momentum_B(Omega) - self.h_target
        m_B = cross_product_dipole(dh, self.field_B(t, sigma_BN), self.gain)
        rods = np.clip(self.A_pinv @ m_B, -self.m_max, self.m_max)
        self.last_rods = rods
        return np.ascontiguousarray(self.A @ rods)
