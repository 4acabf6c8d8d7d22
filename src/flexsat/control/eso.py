"""Cascade extended state observer on the ``y_dot`` channel (docs/model.md §6).

Per axis ``i`` the measured channel is ``x_E = y_dot_i = (G(sigma) omega)_i`` with
the model ``x_E_dot = b0 v_eff,i + xi_i`` (``b0 = 1`` [C]; paper Eqs. 56-58 with
the channel fixed, docs/model.md §6). Two cascaded fal-ESO layers (Lakomy & Madonski 2020;
Yan et al. 2024 [R])::

    layer 1:  e1 = z1 - y_dot;   z1_dot = z2 - beta1 e1 + b0 v_eff;        z2_dot = -beta2 fal(e1, alpha1, delta1)
    layer 2:  es = s1 - y_dot;   s1_dot = s2 - beta3 es + z2 + b0 v_eff;   s2_dot = -beta4 fal(es, alpha2, delta2)
    xi_hat = z2 + s2
    fal(e, a, d) = e / d^(1-a) if |e| < d else |e|^a sign(e)

The observer is integrated with forward Euler at the inner period ``dt_c``
(stable there; docs/model.md §6 notes forward Euler at ``t_s`` is not). The estimate used
at update ``k`` is the prior ``xi_hat_k``; the update then propagates the state to
``k + 1`` with the held realised input ``v_eff,k`` and the error ``e_k``, i.e. exact
forward Euler of the continuous observer with sampled inputs.

Gains (deviation from the paper's values, [C])
----------------------------------------------
In the linear fal region (``|e| < delta``) layer ``j`` has the characteristic
polynomial ``s^2 + beta s + g`` with ``g = beta_even delta^(alpha - 1)``. The cascade is
then a disturbance observer with the filter ``Q_c``, ``1 - Q_c = (1 - Q_1)(1 - Q_2)``,
``Q_j = g_j / (s^2 + beta_j s + g_j)``: symmetric in the two layers and of type 2
(``1 - Q_c ~ s^2``). With a plant gain ``b`` (truth ``y_ddot = b v_eff + ...``, from
wheel faults and inertia error: ``b ~ e_i (M M_true^-1)_ii``) the compensated plant is
``b / (s (1 + (b - 1) Q_c))``; as ``b/b0 -> 0`` two of its poles go to the origin with
vanishing damping. With the paper's gains (layer poles ``-5 +- 19.3j`` and
``-9.9, -40.1``) this pair sits near 10 rad/s, inside the bandwidth of the MPC loop
(unconstrained ``dv_0 = -3.75 e - 5.79 e_dot - 0.817 v_prev`` per ``t_s``, i.e. a PD of
about ``4.6 e + 7.1 e_dot``), and the sampled loop is unstable for ``b/b0 < 0.55``
(``< 0.60`` with the 3.3 ms DC-motor current loop). S2's axes sit at
``b = 0.44, 0.38, 0.30``: the ``+-5 N m`` limit cycle seen in simulation. The
instability is structural, not a discretisation artefact: the continuous-time loop
with the PD equivalent of the MPC is unstable for ``b/b0 < 0.38`` as well.

The default gains therefore come from the bandwidth parameterisation (Gao 2003)
applied per layer, :func:`bandwidth_gains`, with the two layers' bandwidths
separated: layer 1 ``omega_o1 = 1 rad/s`` (double pole ``-1``; estimates the slow part
of the total disturbance), layer 2 ``omega_o2 = 30 rad/s`` (double pole ``-30``;
the residual), keeping the paper's ordering ``beta1 < beta3``, its ``alpha``,
``delta`` and ``b0 = 1``. The loop (FBL + unconstrained MPC + cascade ESO, sampled
exactly as implemented, :func:`flexsat.control.hybrid.small_signal_radius`) is then
stable for ``0.076 < b/b0 < 5.8`` with a 3.3 ms actuator lag (the DC-motor current
loop) and ``0.074 < b/b0 < 6.6`` without, against ``0.60 .. 1.68`` and ``0.55 .. 2.98``
with the paper's gains. S2 over an inertia scale of 0.7 to 1.3 needs ``0.30 .. 0.93``,
S0/S1 ``0.75 .. 1.55``. Only the sum ``xi_hat`` matters in the linear region, so
swapping the two bandwidths gives the same loop. The paper's values stay available as
:data:`PAPER_BETA`.

State layout (flat, 12): ``[z1 (3) | z2 (3) | s1 (3) | s2 (3)]``. Parameters: the named
:class:`ESOParameters` (built by :func:`eso_parameters`).

Shadow switch (docs/model.md §2.1): :func:`eso_reset` sets ``z1 = s1 = y_dot+``,
``z2 = xi_hat+``, ``s2 = 0`` with ``xi_hat+ = D(x+) D(x-)^-1 xi_hat-`` computed by the caller.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from flexsat.jit import HELPER, KERNEL
from flexsat.params import ControllerConfig, ParameterError

__all__ = [
    "fal",
    "ESOParameters",
    "eso_parameters",
    "eso_step",
    "eso_estimate",
    "eso_reset",
    "bandwidth_gains",
    "CascadeESO",
    "ESO_STATE_SIZE",
    "PAPER_BETA",
    "DEFAULT_BANDWIDTHS",
]

ESO_STATE_SIZE = 12

#: The paper's gains ``beta1..beta4`` [P] (docs/model.md §6, §14); unstable with the FBL + MPC loop for
#: ``b/b0 < 0.55`` (module docstring). Use ``ControllerConfig(beta=np.array(PAPER_BETA))``.
PAPER_BETA = (10.0, 50.0, 50.0, 50.0)

#: Default layer bandwidths ``(omega_o1, omega_o2)`` in rad/s [C] (module docstring); with the
#: paper's ``alpha = delta = 0.1`` they give ``ControllerConfig().beta``.
DEFAULT_BANDWIDTHS = (1.0, 30.0)


def bandwidth_gains(omega1: float, omega2: float, alpha_fal=(0.1, 0.1), delta_fal=(0.1, 0.1)) -> np.ndarray:
    """ESO gains that put each layer's linear-region poles at a double ``-omega_j`` (Gao 2003).

    ``beta = [2 w1, w1^2 d1^(1-a1), 2 w2, w2^2 d2^(1-a2)]``: in ``|e| < delta`` layer ``j`` obeys
    ``s^2 + beta_odd s + beta_even delta^(alpha-1) = (s + omega_j)^2``.

    Parameters
    ----------
    omega1, omega2 : layer bandwidths, rad/s (> 0).
    alpha_fal, delta_fal : (2,) fal exponents and widths of the two layers.
    """
    w = np.array([omega1, omega2], dtype=float)
    a = np.asarray(alpha_fal, dtype=float)
    d = np.asarray(delta_fal, dtype=float)
    if not np.all(w > 0.0) or a.shape != (2,) or d.shape != (2,) or np.any(d <= 0.0):
        raise ParameterError("controller.beta", "bandwidth_gains needs omega > 0, 2 alphas, 2 deltas > 0")
    g = w**2 * d ** (1.0 - a)
    return np.array([2.0 * w[0], g[0], 2.0 * w[1], g[1]])


@njit(**KERNEL)
def fal(e, alpha, delta):
    """``fal(e, alpha, delta)``: linear ``e / delta^(1-alpha)`` inside ``|e| < delta``, ``|e|^alpha sign(e)`` outside."""
    if abs(e) < delta:
        return e / delta ** (1.0 - alpha)
    return abs(e) ** alpha * (1.0 if e > 0.0 else -1.0)


class ESOParameters(NamedTuple):
    """Gains of the cascade ESO as the compiled kernels see them (module docstring); built by :func:`eso_parameters`.

    ``dt`` step, s; ``b0`` input gain; ``beta1..beta4`` layer gains; ``alpha1, alpha2``, ``delta1, delta2``
    fal exponents and widths; ``lin1, lin2 = delta^(alpha - 1)`` the fal slopes of the linear region.
    """

    dt: float
    b0: float
    beta1: float
    beta2: float
    beta3: float
    beta4: float
    alpha1: float
    alpha2: float
    delta1: float
    delta2: float
    lin1: float
    lin2: float


def eso_parameters(config: ControllerConfig, dt: float | None = None) -> ESOParameters:
    """:class:`ESOParameters` from a config (``dt`` defaults to ``config.dt_c``).

    ``lin_i = delta_i^(alpha_i - 1)`` are the fal slopes of the linear region (precomputed).
    """
    beta = np.asarray(config.beta, dtype=float)
    alpha = np.asarray(config.alpha_fal, dtype=float)
    dfal = np.asarray(config.delta_fal, dtype=float)
    if beta.shape != (4,) or alpha.shape != (2,) or dfal.shape != (2,):
        raise ParameterError("controller.beta/alpha_fal/delta_fal", "must have 4, 2 and 2 entries")
    if np.any(dfal <= 0.0):
        raise ParameterError("controller.delta_fal", "must be > 0")
    step = float(config.dt_c if dt is None else dt)
    if not step > 0.0:
        raise ParameterError("controller.dt_c", "must be > 0")
    lin = dfal ** (alpha - 1.0)
    return ESOParameters(step, float(config.b0), *(float(x) for x in beta), *(float(x) for x in alpha),
                         *(float(x) for x in dfal), *(float(x) for x in lin))


@njit(**HELPER)  # called from kernels only
def _fal_lin(e, alpha, delta, lin):
    """``fal`` with the linear-region slope ``lin = delta^(alpha - 1)`` precomputed."""
    if abs(e) < delta:
        return e * lin
    return abs(e) ** alpha * (1.0 if e > 0.0 else -1.0)


@njit(**KERNEL)
def eso_step(x, ydot, v_eff, p):
    """One forward-Euler step of both layers, in place on the flat state ``x`` (module docstring);
    ``p`` is :class:`ESOParameters`."""
    dt, b0 = p.dt, p.b0
    b1, b2, b3, b4 = p.beta1, p.beta2, p.beta3, p.beta4
    a1, a2, d1, d2 = p.alpha1, p.alpha2, p.delta1, p.delta2
    g1, g2 = p.lin1, p.lin2
    for i in range(3):
        z1, z2, s1, s2 = x[i], x[3 + i], x[6 + i], x[9 + i]
        e1 = z1 - ydot[i]
        es = s1 - ydot[i]
        dz1 = z2 - b1 * e1 + b0 * v_eff[i]
        dz2 = -b2 * _fal_lin(e1, a1, d1, g1)
        ds1 = s2 - b3 * es + z2 + b0 * v_eff[i]
        ds2 = -b4 * _fal_lin(es, a2, d2, g2)
        x[i] = z1 + dt * dz1
        x[3 + i] = z2 + dt * dz2
        x[6 + i] = s1 + dt * ds1
        x[9 + i] = s2 + dt * ds2


@njit(**KERNEL)
def eso_estimate(x):
    """``xi_hat = z2 + s2`` (3,)."""
    out = np.empty(3)
    for i in range(3):
        out[i] = x[3 + i] + x[9 + i]
    return out


@njit(**KERNEL)
def eso_reset(x, ydot, xi):
    """``z1 = s1 = y_dot``, ``z2 = xi``, ``s2 = 0`` (initialisation: ``xi = 0``; shadow switch: mapped estimate)."""
    for i in range(3):
        x[i] = ydot[i]
        x[3 + i] = xi[i]
        x[6 + i] = ydot[i]
        x[9 + i] = 0.0


class CascadeESO:
    """Stand-alone cascade ESO (docs/model.md §6, §10: ``CascadeESO.update(ydot, v_eff) -> xi_hat``).

    The hybrid controller runs the same kernels inside its compiled inner update;
    this class is the reference object for tests and analysis.

    Parameters
    ----------
    config : the controller configuration (``beta``, ``alpha_fal``, ``delta_fal``, ``b0``, ``dt_c``).
    dt : integration step, s (default ``config.dt_c``).
    """

    def __init__(self, config: ControllerConfig, dt: float | None = None):
        self.params = eso_parameters(config, dt)
        self.state = np.zeros(ESO_STATE_SIZE)

    @property
    def dt(self) -> float:
        return self.params.dt

    @property
    def xi_hat(self) -> np.ndarray:
        """Current total-disturbance estimate ``z2 + s2``."""
        return eso_estimate(self.state)

    def reset(self, ydot0, xi0=None) -> None:
        """Initial values ``z1 = s1 = y_dot(0)``, ``z2 = xi0`` (default 0), ``s2 = 0`` (docs/model.md §6)."""
        xi = np.zeros(3) if xi0 is None else np.asarray(xi0, dtype=float)
        eso_reset(self.state, np.asarray(ydot0, dtype=float), xi)

    def update(self, ydot, v_eff) -> np.ndarray:
        """Propagate one step with the measurement ``y_dot_k`` and held ``v_eff,k``; returns ``xi_hat_{k+1}``."""
        eso_step(self.state, np.asarray(ydot, dtype=float), np.asarray(v_eff, dtype=float), self.params)
        return eso_estimate(self.state)
