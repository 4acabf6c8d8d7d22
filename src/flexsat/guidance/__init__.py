"""Guidance: the commanded attitude a controller tracks (docs/guidance.md).

Floor between the attitude math and parameters below and the closed loop above: it reads only the *nominal*
data of a scenario (``spacecraft``, ``wheels``, the ``[reference]`` section and the initial attitude the
navigation knows at t = 0), never the truth model, the faults or the uncertainty.

:func:`build_reference` turns a scenario's ``[reference]`` section into a :class:`Reference`; ``sample(t)``
gives :class:`ReferenceSamples` (``sigma_RN``, ``omega_RN_N``, ``domega_RN_N``) on a time grid and
``describe()`` the facts of the reference (for a slew: its duration and assumed authority).
"""

from __future__ import annotations

import numpy as np

from flexsat import attitude as att
from flexsat.guidance.orbit import CircularOrbit
from flexsat.params import wheel_momentum_capacity
from flexsat.guidance.reference import (
    Inertial,
    OrbitPointing,
    Reference,
    ReferenceSamples,
    Regulate,
    Schedule,
    Slew,
    Spin,
)
from flexsat.guidance.shaping import Shaper, mode_shaper
from flexsat.guidance.slew import SlewPlan, plan_slew, slew_time_lower_bound

__all__ = [
    "build_reference",
    "Reference",
    "ReferenceSamples",
    "reference_attitude",
    "reference_shaper",
    "plan_for",
    "SlewPlan",
    "slew_time_lower_bound",
]


def reference_attitude(kind: str, a) -> np.ndarray:
    """The MRP (short set) of an attitude given as ``mrp``, ``quaternion`` (scalar first) or ``euler321_deg``."""
    a = np.asarray(a, dtype=float)
    if kind == "mrp":
        return att.mrp_switch(a)[0]
    if kind == "quaternion":
        return att.quat_to_mrp(a / np.linalg.norm(a))
    if kind == "euler321_deg":
        phi, th, psi = np.deg2rad(a)
        return att.euler321_to_mrp(phi, th, psi)
    raise ValueError(f"unknown attitude kind {kind!r}")


def reference_shaper(scenario) -> Shaper:
    """The ZV/ZVD shaper of ``reference.shaper`` for the lowest ``shaper_modes`` nominal modes (0 = all)."""
    r = scenario.reference
    m = scenario.spacecraft.modes
    w, z = np.asarray(m.omega_f, dtype=float), np.asarray(m.zeta, dtype=float)
    order = np.argsort(w, kind="stable")
    k = w.size if r.shaper_modes == 0 else min(int(r.shaper_modes), w.size)
    return mode_shaper(r.shaper, w[order[:k]], z[order[:k]])


def plan_for(scenario, sigma_0, sigma_f, t_start: float) -> SlewPlan:
    """The slew from ``sigma_0`` to ``sigma_f`` planned with the scenario's nominal data and ``[reference]``
    limits (:func:`flexsat.guidance.slew.plan_slew`)."""
    r = scenario.reference
    return plan_slew(sigma_0, sigma_f, J=scenario.spacecraft.J_s, G=scenario.wheels.axes,
                     tau_max=float(scenario.wheels.tau_max), authority_margin=r.authority_margin,
                     rate_limit=r.rate_limit, h_w_max=wheel_momentum_capacity(scenario.wheels),
                     momentum_margin=r.momentum_margin,
                     profile=r.profile, ramp_fraction=r.ramp_fraction, shaper=reference_shaper(scenario),
                     t_start=t_start)


def circular_orbit_of(scenario) -> CircularOrbit:
    """The :class:`CircularOrbit` of the run's one orbit, ``environment.orbit`` (semi-major axis, inclination,
    node, argument of latitude ``argp_deg + f0_deg`` at t = 0, ``mu``); the nadir and hill frames read it."""
    import math

    o = scenario.environment.orbit
    return CircularOrbit(float(o.a), math.radians(o.i_deg), math.radians(o.raan_deg),
                         math.radians(o.argp_deg + o.f0_deg), float(o.mu))


def build_reference(scenario) -> Reference:
    """The :class:`Reference` of ``scenario.reference`` (nominal data only; docs/guidance.md).

    ``slew`` and the ``schedule`` legs start from ``scenario.initial`` (the attitude at t = 0, which the
    navigation knows); the planner uses ``spacecraft.J_s``, ``wheels.axes``, ``wheels.tau_max`` and the
    section's margins, never the truth inertia or the faults.
    """
    r = scenario.reference
    kind = r.kind
    if kind == "regulate":
        return Regulate()
    if kind == "inertial":
        return Inertial(reference_attitude(r.attitude_kind, r.target))
    if kind == "spin":
        return Spin(reference_attitude(r.attitude_kind, r.target), r.omega_RN_N)
    if kind in ("nadir", "hill"):
        return OrbitPointing(circular_orbit_of(scenario), kind)
    sigma_0 = scenario.initial.sigma_BN
    if kind == "slew":
        return Slew(plan_for(scenario, sigma_0, reference_attitude(r.attitude_kind, r.target), r.t_start))
    if kind == "schedule":
        targets = np.atleast_2d(np.asarray(r.targets, dtype=float))
        times = np.asarray(r.times, dtype=float)
        legs = []
        prev = sigma_0
        for t_i, row in zip(times, targets):
            s = reference_attitude(r.attitude_kind, row)
            legs.append(Slew(plan_for(scenario, prev, s, float(t_i))) if r.transition == "slew" else Inertial(s))
            prev = s
        return Schedule(times, legs, Inertial(sigma_0), r.transition)
    raise ValueError(f"unknown reference kind {kind!r}")
