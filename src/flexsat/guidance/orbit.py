"""Circular orbit from a few elements: position, velocity, the Hill frame and the nadir frame.

Elements (Vallado, *Fundamentals of Astrodynamics and Applications*, 4th ed., §2.5): semi-major axis ``a``,
inclination ``i``, right ascension of the ascending node ``Omega`` and argument of latitude ``u(t) = u0 + n t``
with the mean motion ``n = sqrt(mu / a^3)``. With the node direction ``P = [cos Omega, sin Omega, 0]`` and
``Q = [-sin Omega cos i, cos Omega cos i, sin i]``::

    r_N = a (cos u P + sin u Q),   v_N = a n (-sin u P + cos u Q)

Hill frame H (Basilisk hillPoint, docs/guidance.md): ``o1 = r / |r|`` (radial), ``o3 = r x v / |r x v|`` (orbit
normal, ``= P x Q``), ``o2 = o3 x o1`` (along-track on a circular orbit); ``omega_HN = n o3``, constant in N.
Nadir frame D: ``d1 = o2`` (along-track), ``d2 = -o3``, ``d3 = -o1`` (towards the Earth's centre); it turns with
the same ``omega_DN = n o3``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["MU_EARTH", "R_EARTH", "CircularOrbit"]

#: Earth's gravitational parameter, m^3/s^2 (EGM-96 / WGS-84).
MU_EARTH = 3.986004418e14
#: Earth's equatorial radius, m (WGS-84).
R_EARTH = 6378.137e3


@dataclass(frozen=True)
class CircularOrbit:
    """A circular orbit: ``a`` (m), ``inclination``, ``raan``, ``arg_latitude`` at t = 0 (rad)."""

    a: float
    inclination: float
    raan: float
    arg_latitude: float
    mu: float = MU_EARTH

    @classmethod
    def from_altitude(cls, altitude: float, inclination_deg: float, raan_deg: float, arg_latitude_deg: float):
        """The orbit of ``a = R_E + altitude`` with the angles in degrees."""
        return cls(R_EARTH + altitude, math.radians(inclination_deg), math.radians(raan_deg),
                   math.radians(arg_latitude_deg))

    @property
    def n(self) -> float:
        """Mean motion ``sqrt(mu / a^3)``, rad/s."""
        return math.sqrt(self.mu / self.a**3)

    @property
    def period(self) -> float:
        """Orbit period ``2 pi / n``, s."""
        return 2.0 * math.pi / self.n

    def _PQ(self):
        O, i = self.raan, self.inclination
        P = np.array([math.cos(O), math.sin(O), 0.0])
        Q = np.array([-math.sin(O) * math.cos(i), math.cos(O) * math.cos(i), math.sin(i)])
        return P, Q

    @property
    def normal_N(self) -> np.ndarray:
        """Orbit normal ``o3 = P x Q`` in N."""
        P, Q = self._PQ()
        return np.cross(P, Q)

    def state(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``(r_N, v_N)`` at the times ``t`` (s), each ``(n, 3)`` (m, m/s)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        u = self.arg_latitude + self.n * t
        P, Q = self._PQ()
        c, s = np.cos(u)[:, None], np.sin(u)[:, None]
        return self.a * (c * P + s * Q), self.a * self.n * (-s * P + c * Q)

    def hill_dcm(self, t) -> np.ndarray:
        """``C_HN`` at the times ``t``, ``(n, 3, 3)``: rows ``o1, o2, o3`` in N."""
        r, v = self.state(t)
        o1 = r / np.linalg.norm(r, axis=1, keepdims=True)
        h = np.cross(r, v)
        o3 = h / np.linalg.norm(h, axis=1, keepdims=True)
        o2 = np.cross(o3, o1)
        return np.stack([o1, o2, o3], axis=1)

    def nadir_dcm(self, t) -> np.ndarray:
        """``C_DN`` at the times ``t``, ``(n, 3, 3)``: rows ``o2, -o3, -o1`` (z towards nadir)."""
        H = self.hill_dcm(t)
        return np.stack([H[:, 1], -H[:, 2], -H[:, 0]], axis=1)
