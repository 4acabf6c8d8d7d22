"""Rest-to-rest eigen-axis slews planned from nominal data, and the true lower bound on a slew's time.

Eigen-axis slew (Wie, *Space Vehicle Dynamics and Control*, 2nd ed., §7.3): the reference turns about the fixed
principal axis ``e`` of the rotation from ``sigma_0`` to ``sigma_f`` through the principal angle ``Theta``::

    C_RN(t) = C(e, theta(t)) C_R0N,   omega_RN_N = theta_dot e_N,   omega_RN_dot_N = theta_ddot e_N

with ``e_N = C_NR0 e`` constant in N. The angle profile ``theta(t)`` is an acceleration pulse of duration
``T_a`` and peak ``alpha_max``, a coast at ``omega_c`` for ``T_c`` (only when the rate limit binds) and the
mirrored deceleration pulse; ``Theta = omega_c (T_a + T_c)``, ``omega_c = alpha_max T_a A`` with ``A`` the
pulse's area on ``[0, 1]``:

* ``versine``: ``p(s) = sin^2(pi s)`` (acceleration and jerk continuous), ``A = 1/2``;
* ``jerk_limited``: trapezoidal acceleration with linear ramps of a fraction ``f`` of the pulse on each side
  (piecewise-constant jerk), ``A = 1 - f``.

Sizing (nominal data only: ``spacecraft.J_s``, ``wheels.axes``, ``wheels.tau_max``, the reference's limits).
With zero system momentum (rest to rest, wheels at rest) the motor torques that turn the nominal rigid body
are ``u_s = -G^+ J_s e alpha`` (the gyroscopic term ``omega x H_B`` vanishes with ``H_B = 0``), so::

    alpha_max = m tau_max / ||G^+ J_s e||_inf                          (authority_margin m)
    omega_c  <= min(rate_limit, m_h h_w_max / ||G^+ J_s e||_inf)        (momentum_margin m_h)

The default ``m = 0.25`` is chosen for the unknown faults of the campaigns: with a truth inertia up to 1.3 J_s
and a wheel effectiveness down to 0.4 the feed-forward needs ``1.3 * 0.25 = 0.325`` of the nominal box where
0.4 is delivered, leaving about 20 % of the delivered box to the feedback (disturbance, inertia error).

Optional shaping convolves ``theta_ddot`` with a ZV/ZVD shaper of the nominal modes (:mod:`flexsat.guidance.shaping`):
the shaped profile is a convex combination of shifted copies, so it keeps the peak acceleration, the peak rate
and the angle, and lasts ``T_shaper`` longer.

Lower bound (:func:`slew_time_lower_bound`): for a rigid body whose momentum about its mass centre changes only
by the body torque (``|dH/dt| <= u_max``, any path, any allocation, gyroscopic terms included), a rest-to-rest
slew has ``|H(t)| <= u_max min(t, T - t)``, so ``|omega| <= |H| / J_min`` and the principal angle, at most the
path length ``int |omega| dt``, satisfies ``Theta <= u_max T^2 / (4 J_min)``::

    T >= 2 sqrt(Theta J_min / u_max)

``J_min`` is the smallest principal inertia and ``u_max`` the largest body-torque norm the torque box (and a
disturbance bound) can produce. It is a true bound, looser than the numerically solved minimum time.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from flexsat import attitude as att
from flexsat.guidance.shaping import Shaper, identity

__all__ = [
    "SlewPlan",
    "plan_slew",
    "pulse",
    "slew_time_lower_bound",
    "max_torque_norm",
    "eigen_axis",
]

_PROFILES = ("versine", "jerk_limited")


def pulse(s: np.ndarray, profile: str, f: float = 0.25):
    """Unit acceleration pulse on ``s in [0, 1]`` and its first two integrals: ``(p, P1, P2)``.

    ``versine``: ``p = sin^2(pi s)``, ``P1 = s/2 - sin(2 pi s)/(4 pi)``, ``P2 = s^2/4 + (cos(2 pi s) - 1)/(8 pi^2)``.
    ``jerk_limited``: ramps ``s/f`` and ``(1 - s)/f``, flat top 1; ``P1(1) = 1 - f``, ``P2(1) = (1 - f)/2``.
    """
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    if profile == "versine":
        p = np.sin(np.pi * s) ** 2
        P1 = s / 2.0 - np.sin(2.0 * np.pi * s) / (4.0 * np.pi)
        P2 = s * s / 4.0 + (np.cos(2.0 * np.pi * s) - 1.0) / (8.0 * np.pi**2)
        return p, P1, P2
    if profile != "jerk_limited":
        raise ValueError(f"unknown slew profile {profile!r} (one of {', '.join(_PROFILES)})")
    A = 1.0 - f
    up, top = s < f, (s >= f) & (s <= 1.0 - f)
    r = 1.0 - s
    p = np.where(up, s / f, np.where(top, 1.0, r / f))
    u = s - f
    P1 = np.where(up, s * s / (2 * f), np.where(top, f / 2 + u, A - r * r / (2 * f)))
    P2 = np.where(up, s**3 / (6 * f), np.where(top, f * f / 6 + f / 2 * u + u * u / 2, A / 2 - A * r + r**3 / (6 * f)))
    return p, P1, P2


def _pulse_area(profile: str, f: float) -> float:
    return 0.5 if profile == "versine" else 1.0 - f


def eigen_axis(sigma_0, sigma_f) -> tuple[np.ndarray, float]:
    """Principal axis ``e`` (components in R0, equal in R_f) and angle ``Theta`` in ``[0, pi]`` of the rotation
    from ``sigma_0`` to ``sigma_f``: ``C_RfR0 = C(e, Theta)``, i.e. ``sigma_RfR0 = e tan(Theta / 4)``."""
    d = att.mrp_subtract(np.asarray(sigma_f, dtype=float), np.asarray(sigma_0, dtype=float))  # sigma_Rf,R0
    n = float(np.linalg.norm(d))
    if n == 0.0:
        return np.array([1.0, 0.0, 0.0]), 0.0
    return d / n, 4.0 * math.atan(n)


def max_torque_norm(G, tau_max: float, effectiveness=None) -> float:
    """Largest body-torque norm ``max |G E tau|`` over the box ``|tau_i| <= tau_max`` (``E = diag(e)``).

    The norm is convex, so the maximum is at a vertex: every vertex for up to 12 wheels, else the upper bound
    ``tau_max sum_i e_i |g_i|`` (still valid in :func:`slew_time_lower_bound`, where a larger torque is safe).
    """
    G = np.asarray(G, dtype=float)
    n = G.shape[1]
    e = np.ones(n) if effectiveness is None else np.asarray(effectiveness, dtype=float)
    GE = G * e[None, :] * tau_max
    if n > 12:
        return float(np.sum(np.linalg.norm(GE, axis=0)))
    best = 0.0
    for signs in itertools.product((-1.0, 1.0), repeat=n - 1):
        v = GE @ np.array((1.0,) + signs)
        best = max(best, float(v @ v))
    return math.sqrt(best)


def slew_time_lower_bound(angle: float, J, u_max: float) -> float:
    """``T >= 2 sqrt(Theta J_min / u_max)``: no path of a rigid body with body-torque norm at most ``u_max``
    turns through the principal angle ``Theta`` (rad) from rest to rest faster (module docstring).

    ``J``: the (truth) inertia matrix, or its smallest eigenvalue. ``u_max``: N m (control plus disturbance).
    """
    J = np.asarray(J, dtype=float)
    J_min = float(np.linalg.eigvalsh(J)[0]) if J.ndim == 2 else float(J)
    if angle <= 0.0:
        return 0.0
    if not u_max > 0.0:
        return math.inf
    return 2.0 * math.sqrt(angle * J_min / u_max)


@dataclass(frozen=True)
class SlewPlan:
    """A planned rest-to-rest eigen-axis slew (times relative to its start ``t_start``).

    ``duration`` includes the shaper; ``authority`` is the torque along ``e`` the plan assumes,
    ``alpha_max e^T J_s e`` (N m), ``wheel_fraction`` the peak nominal motor torque as a fraction of
    ``tau_max``; ``lower_bound`` is :func:`slew_time_lower_bound` with the nominal inertia and box.
    """

    sigma_0: np.ndarray
    sigma_f: np.ndarray
    axis: np.ndarray  # e in R0 (= in R_f)
    axis_N: np.ndarray
    angle: float
    profile: str
    ramp_fraction: float
    alpha_max: float
    omega_c: float
    T_a: float
    T_c: float
    shaper: Shaper = field(default_factory=identity)
    t_start: float = 0.0
    authority: float = 0.0
    authority_margin: float = 0.0
    wheel_fraction: float = 0.0
    momentum_fraction: float = 0.0
    lower_bound: float = 0.0
    limited_by: str = ""

    @property
    def base_duration(self) -> float:
        """Duration of the unshaped profile, ``2 T_a + T_c``."""
        return 2.0 * self.T_a + self.T_c

    @property
    def duration(self) -> float:
        """Duration of the flown (shaped) profile, s."""
        return self.base_duration + self.shaper.duration

    @property
    def t_end(self) -> float:
        """Absolute end time of the slew, s."""
        return self.t_start + self.duration

    def _base(self, tau: np.ndarray):
        """Unshaped ``(theta, theta_dot, theta_ddot)`` at times ``tau`` after the start."""
        tau = np.asarray(tau, dtype=float)
        Ta, Tc, a = self.T_a, self.T_c, self.alpha_max
        Ttot = self.base_duration
        th = np.zeros_like(tau)
        w = np.zeros_like(tau)
        al = np.zeros_like(tau)
        if self.angle == 0.0 or Ttot == 0.0:
            return th, w, al
        A = _pulse_area(self.profile, self.ramp_fraction)

        def first(x):
            p, P1, P2 = pulse(x / Ta, self.profile, self.ramp_fraction)
            return a * Ta * Ta * P2, a * Ta * P1, a * p

        m1 = (tau > 0.0) & (tau < Ta)
        m2 = (tau >= Ta) & (tau <= Ta + Tc)
        m3 = (tau > Ta + Tc) & (tau < Ttot)
        m4 = tau >= Ttot
        t1, w1, a1 = first(tau[m1])
        th[m1], w[m1], al[m1] = t1, w1, a1
        th[m2] = a * Ta * Ta * A / 2.0 + self.omega_c * (tau[m2] - Ta)
        w[m2] = self.omega_c
        t3, w3, a3 = first(Ttot - tau[m3])
        th[m3], w[m3], al[m3] = self.angle - t3, w3, -a3
        th[m4] = self.angle
        return th, w, al

    def angle_profile(self, tau):
        """Flown ``(theta, theta_dot, theta_ddot)`` at times ``tau`` (s) after the start: the unshaped profile
        convolved with the shaper, ``theta(t) = sum_k A_k theta_0(t - t_k)``."""
        tau = np.asarray(tau, dtype=float)
        th = np.zeros_like(tau)
        w = np.zeros_like(tau)
        al = np.zeros_like(tau)
        for tk, Ak in zip(self.shaper.times, self.shaper.amplitudes):
            a, b, c = self._base(tau - tk)
            th += Ak * a
            w += Ak * b
            al += Ak * c
        done = tau >= self.duration
        th[done], w[done], al[done] = self.angle, 0.0, 0.0  # exact rest after the end
        return th, w, al

    def describe(self) -> dict:
        """The plan's facts for provenance (JSON-ready)."""
        return {
            "angle_deg": math.degrees(self.angle), "axis_N": [float(x) for x in self.axis_N],
            "profile": self.profile, "ramp_fraction": self.ramp_fraction if self.profile == "jerk_limited" else None,
            "t_start": self.t_start, "duration": self.duration, "t_end": self.t_end,
            "base_duration": self.base_duration, "shaper_duration": self.shaper.duration,
            "shaper_times": [float(x) for x in self.shaper.times],
            "shaper_amplitudes": [float(x) for x in self.shaper.amplitudes],
            "alpha_max": self.alpha_max, "omega_max": self.omega_c, "limited_by": self.limited_by,
            "authority_margin": self.authority_margin, "assumed_authority_Nm": self.authority,
            "peak_wheel_torque_fraction": self.wheel_fraction, "peak_wheel_momentum_fraction": self.momentum_fraction,
            "lower_bound_nominal_s": self.lower_bound,
        }


def plan_slew(sigma_0, sigma_f, *, J, G, tau_max: float, authority_margin: float = 0.25,
              rate_limit: float = math.inf, h_w_max: float = math.inf, momentum_margin: float = 0.7,
              profile: str = "jerk_limited", ramp_fraction: float = 0.25, shaper: Shaper | None = None,
              t_start: float = 0.0) -> SlewPlan:
    """Plan the rest-to-rest eigen-axis slew from ``sigma_0`` to ``sigma_f`` (module docstring for the sizing).

    ``J``: nominal inertia ``J_s`` (kg m^2); ``G``: wheel axes (3, n); ``tau_max``: per-wheel torque limit (N m,
    finite). The plan is the fastest of its shape inside ``authority_margin tau_max`` per wheel, the rate limit
    and ``momentum_margin h_w_max`` per wheel.
    """
    if profile not in _PROFILES:
        raise ValueError(f"unknown slew profile {profile!r} (one of {', '.join(_PROFILES)})")
    if not math.isfinite(tau_max) or tau_max <= 0.0:
        raise ValueError(f"a slew is planned inside a finite torque box, got tau_max = {tau_max!r}")
    J = np.asarray(J, dtype=float)
    G = np.asarray(G, dtype=float)
    sigma_0 = np.asarray(sigma_0, dtype=float)
    sigma_f = np.asarray(sigma_f, dtype=float)
    e, Theta = eigen_axis(sigma_0, sigma_f)
    e_N = att.mrp_to_dcm(sigma_0).T @ e
    shaper = identity() if shaper is None else shaper
    Je = J @ e
    w_per = float(np.max(np.abs(np.linalg.pinv(G) @ Je)))  # ||G^+ J e||_inf: wheel torque per unit alpha
    alpha = authority_margin * tau_max / w_per
    A = _pulse_area(profile, ramp_fraction)
    w_cap_h = momentum_margin * h_w_max / w_per
    w_cap = min(rate_limit, w_cap_h)
    lb = slew_time_lower_bound(Theta, J, max_torque_norm(G, tau_max))
    common = dict(sigma_0=sigma_0, sigma_f=sigma_f, axis=e, axis_N=e_N, angle=Theta, profile=profile,
                  ramp_fraction=ramp_fraction, alpha_max=alpha, shaper=shaper, t_start=float(t_start),
                  authority=alpha * float(e @ Je), authority_margin=authority_margin, lower_bound=lb)
    if Theta == 0.0:
        return SlewPlan(omega_c=0.0, T_a=0.0, T_c=0.0, wheel_fraction=0.0, momentum_fraction=0.0,
                        limited_by="none", **common)
    T_a = math.sqrt(Theta / (alpha * A))
    w_c = alpha * T_a * A
    T_c = 0.0
    limited = "torque"
    if w_c > w_cap:
        w_c = w_cap
        T_a = w_c / (alpha * A)
        T_c = Theta / w_c - T_a
        limited = "rate" if rate_limit <= w_cap_h else "momentum"
    return SlewPlan(omega_c=w_c, T_a=T_a, T_c=T_c, wheel_fraction=authority_margin,
                    momentum_fraction=(w_c * w_per / h_w_max) if math.isfinite(h_w_max) else 0.0,
                    limited_by=limited, **common)
