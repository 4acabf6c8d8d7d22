"""Two-body Keplerian orbit from minimal elements: position and velocity in N at any time.

Elements (:class:`flexsat.params.OrbitParams`): semi-major axis ``a``, eccentricity ``e``
(``0`` for a circular orbit), inclination ``i``, right ascension of the ascending node ``Omega``,
argument of periapsis ``omega`` and true anomaly ``f0`` at ``t = 0`` (for a circular orbit
``omega + f0`` is the argument of latitude). With the mean motion ``n = sqrt(mu / a^3)``::

    M(t) = M0 + n t,          E - e sin E = M          (Kepler's equation)
    r_N = a (cos E - e) P + a sqrt(1 - e^2) sin E Q
    v_N = sqrt(mu a) / |r| (-sin E P + sqrt(1 - e^2) cos E Q)

with the perifocal unit vectors ``P``, ``Q`` in N (Vallado, Fundamentals of Astrodynamics,
§2.3 and Algorithm 10 ``COE2RV``; Basilisk ``orbitalMotion.elem2rv`` gives the same state,
``tests/test_basilisk_env.py``). Kepler's equation is solved by :func:`kepler_E`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from flexsat.jit import KERNEL

__all__ = ["Orbit", "kepler_E", "orbit_rv", "orbit_from_params", "perifocal_axes", "KEPLER_TOL", "KEPLER_MAX_ITER"]

_JIT = KERNEL  # the JIT policy (flexsat.jit)

#: Kepler's equation is solved to ``|E - e sin E - M| <= KEPLER_TOL (1 + |M|)`` (a few ulps of the angle).
KEPLER_TOL = 4e-16
#: Newton steps of :func:`kepler_E` at most (converges in <= 6 for e <= 0.99 from its starting guess).
KEPLER_MAX_ITER = 60


class Orbit(NamedTuple):
    """A Keplerian orbit as the compiled kernels take it (built by :func:`orbit_from_params`).

    ``mu`` (m^3/s^2), ``a`` (m), ``e`` (-), ``n`` mean motion (rad/s), ``M0`` mean anomaly at
    ``t = 0`` (rad), ``P``, ``Q`` (3,) perifocal unit vectors in N.
    """

    mu: float
    a: float
    e: float
    n: float
    M0: float
    P: np.ndarray
    Q: np.ndarray

    @property
    def period(self) -> float:
        """Orbital period ``2 pi / n``, s."""
        return 2.0 * math.pi / self.n

    def rv(self, t):
        """Position (m) and velocity (m/s) in N at the times ``t`` (scalar or 1-D): arrays ``(..., 3)``."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        r = np.empty((tt.shape[0], 3))
        v = np.empty((tt.shape[0], 3))
        for k in range(tt.shape[0]):
            out = orbit_rv(float(tt[k]), self.mu, self.a, self.e, self.n, self.M0, self.P, self.Q)
            r[k] = out[:3]
            v[k] = out[3:]
        if np.ndim(t) == 0:
            return r[0], v[0]
        return r, v


def perifocal_axes(i: float, raan: float, argp: float) -> tuple[np.ndarray, np.ndarray]:
    """Perifocal unit vectors ``P`` (to periapsis) and ``Q`` in N of the angles (rad), ``R3(-raan) R1(-i) R3(-argp)``."""
    cO, sO, ci, si, cw, sw = math.cos(raan), math.sin(raan), math.cos(i), math.sin(i), math.cos(argp), math.sin(argp)
    P = np.array([cO * cw - sO * sw * ci, sO * cw + cO * sw * ci, sw * si])
    Q = np.array([-cO * sw - sO * cw * ci, -sO * sw + cO * cw * ci, cw * si])
    return P, Q


def mean_from_true(f: float, e: float) -> float:
    """Mean anomaly of the true anomaly ``f`` (rad): ``E = 2 atan2(sqrt(1-e) sin(f/2), sqrt(1+e) cos(f/2))``, ``M = E - e sin E``."""
    E = 2.0 * math.atan2(math.sqrt(1.0 - e) * math.sin(0.5 * f), math.sqrt(1.0 + e) * math.cos(0.5 * f))
    return E - e * math.sin(E)


def orbit_from_params(p) -> Orbit:
    """The :class:`Orbit` of :class:`flexsat.params.OrbitParams` (angles in degrees there; ``circular`` forces ``e = 0``)."""
    e = 0.0 if p.kind == "circular" else float(p.e)
    a = float(p.a)
    mu = float(p.mu)
    P, Q = perifocal_axes(math.radians(p.i_deg), math.radians(p.raan_deg), math.radians(p.argp_deg))
    return Orbit(mu=mu, a=a, e=e, n=math.sqrt(mu / a**3), M0=mean_from_true(math.radians(p.f0_deg), e),
                 P=np.ascontiguousarray(P), Q=np.ascontiguousarray(Q))


@njit(**_JIT)
def kepler_E(M, e):
    """Eccentric anomaly ``E`` with ``E - e sin E = M`` for ``0 <= e < 1`` (rad).

    ``M`` is reduced to ``[-pi, pi]``; Newton's method from ``E0 = M + e sin M`` (``E0 = pi sign(M)``
    for ``e > 0.8``, Vallado Algorithm 2), each step kept inside the bracket ``[M - e, M + e]`` of the
    root (``|E - M| <= e``) by bisection when it would leave it, until
    ``|E - e sin E - M| <= KEPLER_TOL (1 + |M|)``. Returns ``E`` in the branch of the unreduced ``M``.
    """
    two_pi = 2.0 * np.pi
    k = np.floor((M + np.pi) / two_pi)
    Mr = M - k * two_pi
    if e == 0.0:
        return M
    lo = Mr - e
    hi = Mr + e
    if e > 0.8:
        E = np.pi if Mr >= 0.0 else -np.pi
        if E > hi:
            E = hi
        if E < lo:
            E = lo
    else:
        E = Mr + e * np.sin(Mr)
    tol = KEPLER_TOL * (1.0 + abs(Mr))
    for _ in range(KEPLER_MAX_ITER):
        f = E - e * np.sin(E) - Mr
        if abs(f) <= tol:
            break
        if f > 0.0:
            hi = E
        else:
            lo = E
        En = E - f / (1.0 - e * np.cos(E))
        if not (lo < En < hi):
            En = 0.5 * (lo + hi)
        E = En
    return E + k * two_pi


@njit(**_JIT)
def orbit_rv(t, mu, a, e, n, M0, P, Q):
    """``(r_N, v_N)`` at time ``t`` as a 6-tuple of floats (module docstring), m and m/s."""
    E = kepler_E(M0 + n * t, e)
    cE = np.cos(E)
    sE = np.sin(E)
    b = np.sqrt(1.0 - e * e)
    x = a * (cE - e)
    y = a * b * sE
    r = a * (1.0 - e * cE)
    c = np.sqrt(mu * a) / r
    vx = -c * sE
    vy = c * b * cE
    return (x * P[0] + y * Q[0], x * P[1] + y * Q[1], x * P[2] + y * Q[2],
            vx * P[0] + vy * Q[0], vx * P[1] + vy * Q[1], vx * P[2] + vy * Q[2])
