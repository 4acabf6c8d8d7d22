"""Commanded attitudes: ``sigma_RN(t)``, ``omega_RN_N(t)`` and ``omega_RN_dot_N(t)`` of each reference kind.

Every kind reduces to one of two motions of the reference frame R, each with closed-form kinematics:

* a rotation about an axis ``e_N`` fixed in N through an angle ``theta(t)`` from ``C_R0N`` (spin, nadir, hill
  with ``theta = |omega| t``; a planned slew with its profile)::

      C_RN(t) = C_R0N C(e_N, theta(t))  =  C(e, theta(t)) C_R0N   (e = C_R0N e_N)
      omega_RN_N = theta_dot e_N,   omega_RN_dot_N = theta_ddot e_N

  with ``C(e, theta) = cos theta I + (1 - cos theta) e e^T - sin theta [e x]`` (Schaub & Junkins §3.4);
  in MRPs ``sigma_RN = sigma_R0N (+) e_N tan(theta / 4)`` (MRP composition, Schaub & Junkins Eq. 3.152);
* a constant attitude (regulate, inertial, a step of a schedule): zero rates.

``sigma_RN`` is returned in the short set ``|sigma| <= 1``. The tracking errors ``sigma_BR = sigma_BN (-)
sigma_RN`` and ``omega_BR_B = omega_BN_B - C_BN omega_RN_N`` are formed in the closed loop as Basilisk's
attTrackingError defines them (:mod:`flexsat.guidance.tracking`, docs/guidance.md).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from flexsat import attitude as att
from flexsat.guidance.orbit import CircularOrbit
from flexsat.guidance.slew import SlewPlan

__all__ = [
    "ReferenceSamples",
    "Reference",
    "Regulate",
    "Inertial",
    "AxisRotation",
    "Spin",
    "OrbitPointing",
    "Slew",
    "Schedule",
    "mrp_compose",
    "mrp_subtract_rows",
    "mrp_short",
]


class ReferenceSamples(NamedTuple):
    """A reference sampled on a time grid of ``n`` points."""

    sigma_RN: np.ndarray  # (n, 3), |sigma| <= 1
    omega_RN_N: np.ndarray  # (n, 3) rad/s
    domega_RN_N: np.ndarray  # (n, 3) rad/s^2


def mrp_short(s: np.ndarray) -> np.ndarray:
    """Rows of ``s`` (``(n, 3)``) in the short set ``|sigma| <= 1`` (shadow ``-sigma / |sigma|^2`` otherwise)."""
    s = np.asarray(s, dtype=float)
    s2 = np.einsum("ij,ij->i", s, s)
    out = s.copy()
    long = s2 > 1.0
    out[long] = -s[long] / s2[long, None]
    return out


def mrp_compose(s_AN: np.ndarray, s_RA: np.ndarray) -> np.ndarray:
    """``sigma_RN`` with ``C_RN = C_RA C_AN``, row by row (Schaub & Junkins Eq. 3.152), in the short set.

    ``(1 - |a|^2) b + (1 - |b|^2) a - 2 b x a`` over ``1 + |a|^2 |b|^2 - 2 a . b`` with ``a = sigma_AN``,
    ``b = sigma_RA``; where the denominator vanishes (a composed 360 deg turn) ``a`` is replaced by its shadow.
    """
    a = np.array(np.broadcast_to(s_AN, np.broadcast_shapes(np.shape(s_AN), np.shape(s_RA))), dtype=float)
    b = np.broadcast_to(np.asarray(s_RA, dtype=float), a.shape)
    a2 = np.einsum("ij,ij->i", a, a)
    b2 = np.einsum("ij,ij->i", b, b)
    den = 1.0 + a2 * b2 - 2.0 * np.einsum("ij,ij->i", a, b)
    bad = np.abs(den) < 1e-6
    if np.any(bad):
        a[bad] = -a[bad] / a2[bad, None]
        a2 = np.einsum("ij,ij->i", a, a)
        den = 1.0 + a2 * b2 - 2.0 * np.einsum("ij,ij->i", a, b)
    num = (1.0 - a2)[:, None] * b + (1.0 - b2)[:, None] * a - 2.0 * np.cross(b, a)
    return mrp_short(num / den[:, None])


def mrp_subtract_rows(sigma_BN, sigma_RN) -> np.ndarray:
    """``sigma_BR`` with ``C_BR = C_BN C_RN^T``, row by row, short set (:func:`flexsat.attitude.mrp_subtract`
    vectorised): ``mrp_compose(-sigma_RN, sigma_BN)``."""
    return mrp_compose(-np.asarray(sigma_RN, dtype=float), np.asarray(sigma_BN, dtype=float))


def _grid(t) -> np.ndarray:
    return np.atleast_1d(np.asarray(t, dtype=float))


class Reference:
    """A commanded attitude of R relative to N. Subclasses implement :meth:`sample` and :meth:`describe`.

    ``kind`` names the scenario's ``reference.kind``. ``sample(t)`` is vectorised over a 1-D time grid and
    returns :class:`ReferenceSamples`; ``describe()`` returns a JSON-ready dict (``kind`` first) for provenance.
    """

    kind: str = ""

    def sample(self, t) -> ReferenceSamples:  # pragma: no cover - abstract
        raise NotImplementedError

    def describe(self) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError

    def at(self, t: float) -> ReferenceSamples:
        """:meth:`sample` at one time: each field a ``(3,)`` vector."""
        s = self.sample(np.array([float(t)]))
        return ReferenceSamples(s.sigma_RN[0], s.omega_RN_N[0], s.domega_RN_N[0])


class Inertial(Reference):
    """A fixed attitude ``sigma_RN`` (zero rates)."""

    kind = "inertial"

    def __init__(self, sigma_RN):
        self.sigma = mrp_short(np.asarray(sigma_RN, dtype=float).reshape(1, 3))[0]

    def sample(self, t) -> ReferenceSamples:
        n = _grid(t).shape[0]
        z = np.zeros((n, 3))
        return ReferenceSamples(np.tile(self.sigma, (n, 1)), z, z.copy())

    def describe(self) -> dict:
        return {"kind": self.kind, "sigma_RN": [float(x) for x in self.sigma],
                "angle_deg": math.degrees(float(att.mrp_principal_angle(self.sigma)))}


class Regulate(Inertial):
    """``sigma_RN = 0`` with zero rates: regulation to the origin (the paper's case, the default)."""

    kind = "regulate"

    def __init__(self):
        super().__init__(np.zeros(3))

    def describe(self) -> dict:
        return {"kind": self.kind}


class AxisRotation(Reference):
    """R turns about ``e_N`` (fixed in N) through ``theta(t)`` from ``C_R0N`` (module docstring)."""

    def __init__(self, sigma_R0N, axis_N):
        self.sigma_0 = mrp_short(np.asarray(sigma_R0N, dtype=float).reshape(1, 3))[0]
        e = np.asarray(axis_N, dtype=float)
        n = float(np.linalg.norm(e))
        self.axis_N = e / n if n > 0.0 else np.array([1.0, 0.0, 0.0])

    def angle(self, t: np.ndarray):
        """``(theta, theta_dot, theta_ddot)`` on the grid ``t``."""
        raise NotImplementedError  # pragma: no cover - abstract

    def sample(self, t) -> ReferenceSamples:
        t = _grid(t)
        th, w, al = self.angle(t)
        th = th - 2.0 * np.pi * np.round(th / (2.0 * np.pi))  # the same rotation, |theta| <= pi: |tan(theta/4)| <= 1
        s_AN = np.tan(th / 4.0)[:, None] * self.axis_N[None, :]  # sigma_AN of C(e_N, theta)
        sigma = mrp_compose(s_AN, np.broadcast_to(self.sigma_0, s_AN.shape))
        return ReferenceSamples(sigma, w[:, None] * self.axis_N, al[:, None] * self.axis_N)


class Spin(AxisRotation):
    """Constant ``omega_RN_N`` from ``sigma_RN(0)``: ``theta = |omega| t`` about ``omega / |omega|``."""

    kind = "spin"

    def __init__(self, sigma_R0N, omega_RN_N):
        self.omega = np.asarray(omega_RN_N, dtype=float).copy()
        super().__init__(sigma_R0N, self.omega)
        self.rate = float(np.linalg.norm(self.omega))

    def angle(self, t):
        return self.rate * t, np.full_like(t, self.rate), np.zeros_like(t)

    def describe(self) -> dict:
        return {"kind": self.kind, "sigma_RN_0": [float(x) for x in self.sigma_0],
                "omega_RN_N": [float(x) for x in self.omega]}


class OrbitPointing(Spin):
    """Hill-frame (``frame = "hill"``) or nadir (``"nadir"``) pointing on a circular orbit.

    Both frames turn at ``omega_RN = n o3`` (constant in N), so the reference is the spin from the frame at
    t = 0 (:mod:`flexsat.guidance.orbit`).
    """

    def __init__(self, orbit: CircularOrbit, frame: str):
        if frame not in ("hill", "nadir"):
            raise ValueError(f"orbit frame must be 'hill' or 'nadir', got {frame!r}")
        self.orbit = orbit
        self.frame = frame
        C0 = (orbit.hill_dcm if frame == "hill" else orbit.nadir_dcm)(np.zeros(1))[0]
        super().__init__(att.dcm_to_mrp(C0), orbit.n * orbit.normal_N)
        self.kind = frame

    def dcm(self, t) -> np.ndarray:
        """``C_RN`` built directly from ``r`` and ``v`` (:class:`CircularOrbit`), ``(n, 3, 3)``."""
        return (self.orbit.hill_dcm if self.frame == "hill" else self.orbit.nadir_dcm)(t)

    def describe(self) -> dict:
        o = self.orbit
        return {"kind": self.kind, "semi_major_axis_m": o.a, "inclination_deg": math.degrees(o.inclination),
                "raan_deg": math.degrees(o.raan), "arg_latitude_deg": math.degrees(o.arg_latitude),
                "mean_motion_rad_s": o.n, "period_s": o.period}


class Slew(AxisRotation):
    """A planned rest-to-rest eigen-axis slew (:class:`flexsat.guidance.slew.SlewPlan`); the start attitude is
    held before ``t_start``, the target after the end."""

    kind = "slew"

    def __init__(self, plan: SlewPlan):
        self.plan = plan
        super().__init__(plan.sigma_0, plan.axis_N)

    def angle(self, t):
        return self.plan.angle_profile(t - self.plan.t_start)

    def describe(self) -> dict:
        return {"kind": self.kind, "sigma_RN_0": [float(x) for x in self.plan.sigma_0],
                "sigma_RN_f": [float(x) for x in self.plan.sigma_f], **self.plan.describe()}


class Schedule(Reference):
    """Targets commanded from given times; before ``times[0]`` the start attitude is held.

    ``legs`` are the references in force from each time: :class:`Slew` legs (each planned rest to rest from the
    previous target, ending before the next time) or :class:`Inertial` steps.
    """

    kind = "schedule"

    def __init__(self, times, legs, hold: Reference, transition: str):
        self.times = np.asarray(times, dtype=float)
        self.legs = list(legs)
        self.hold = hold
        self.transition = transition

    def sample(self, t) -> ReferenceSamples:
        t = _grid(t)
        out = self.hold.sample(t)
        sigma, w, dw = (np.array(a) for a in out)
        idx = np.searchsorted(self.times, t, side="right") - 1
        for i, leg in enumerate(self.legs):
            m = idx == i
            if np.any(m):
                s = leg.sample(t[m])
                sigma[m], w[m], dw[m] = s.sigma_RN, s.omega_RN_N, s.domega_RN_N
        return ReferenceSamples(sigma, w, dw)

    def describe(self) -> dict:
        return {"kind": self.kind, "transition": self.transition, "times": [float(x) for x in self.times],
                "legs": [leg.describe() for leg in self.legs]}
