"""Nominal input-output feedback linearisation on ``y = sigma_BN`` (docs/model.md §3).

For the nominal design model (ideal wheels, ``d = 0``, docs/model.md §3.2)::

    y_dot  = G(sigma) omega
    y_ddot = E(x) + D(x) u
    E(x)   = G_dot(sigma, G(sigma) omega) omega + G(sigma) M^-1 N(x)        (3,)
    D(x)   = G(sigma) M^-1,   D^-1 = M G(sigma)^-1 = M (16/(1+|sigma|^2)^2) G(sigma)^T
    M      = J_b - delta^T delta,   J_b = J_s - G diag(I_w) G^T

``N(x)`` is :func:`flexsat.dynamics.model.nonlinear_term`, the same compiled
function the plant integrates (one implementation of the physics), evaluated
with the *nominal* parameters and the piezo input ``u_p = clip(K_p eta_dot)``
that the controller assumes (docs/model.md §2.4; zero when the controller's piezo switch
is off). The control law of docs/model.md §3.3 is::

    u_c,raw = D^-1 (v - xi_hat - E)
    tau_cmd = clip(-G^+ u_c,raw, +-tau_max),   u_c = -G tau_cmd        (allocation.py)
    v_eff   = E + D u_c                                               (realised virtual input)

With the exact nominal model, no saturation and ``xi_hat = 0``, ``y_ddot = v``
exactly (docs/model.md §3.3, test T4).

The parameters of the nominal model travel to the compiled kernels as one named structure,
:class:`NominalModelData` (a NamedTuple of arrays and scalars, built only by :func:`nominal_model`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from flexsat.attitude import mrp_G, mrp_G_dot, mrp_G_inv
from flexsat.blas import single_threaded_blas
from flexsat.control.allocation import WheelAllocation, allocate_saturate
from flexsat.dynamics.model import nonlinear_term, piezo_input
from flexsat.dynamics.plant import piezo_gain_matrix
from flexsat.jit import HELPER, KERNEL, by_reference
from flexsat.params import ParameterError, Piezo, Spacecraft, Wheels

__all__ = ["NominalModel", "NominalModelData", "nominal_model", "FBLTerms", "FBLResult", "fbl_terms",
           "fbl_tracking_terms", "fbl_control"]


class NominalModelData(NamedTuple):
    """The nominal design model as the compiled kernels see it (docs/model.md §2.2, §3); built by :func:`nominal_model`.

    Arrays are fresh, writable, C-contiguous float64 copies (treat them as constants), the plant's
    convention: every model has the same numba type and the kernels both call (``piezo_input``,
    ``matmul``) compile once (one signature per kernel for any number of modes and wheels).

    Attributes
    ----------
    J_b : (3, 3) ``J_s - G diag(I_w) G^T``, kg m^2.   M : (3, 3) ``J_b - delta^T delta``.   M_inv : (3, 3).
    delta, delta_p : (N, 3) rotational and piezo coupling.   c_diag, k_diag : (N,) ``2 zeta Omega_f``, ``Omega_f^2``.
    G : (3, n) wheel spin axes.   G_pinv : (n, 3) ``G^+`` (control/allocation.py).
    K_p : (3, N) piezo strain-rate gain (``dynamics.plant.piezo_gain_matrix``).
    up_max : piezo input limit.   tau_max : per-wheel torque limit, N m.   piezo_on : whether ``u_p`` enters ``N(x)``.
    """

    J_b: np.ndarray
    M: np.ndarray
    M_inv: np.ndarray
    delta: np.ndarray
    delta_p: np.ndarray
    c_diag: np.ndarray
    k_diag: np.ndarray
    G: np.ndarray
    G_pinv: np.ndarray
    K_p: np.ndarray
    up_max: float
    tau_max: float
    piezo_on: bool


def _c(a) -> np.ndarray:
    """A fresh, writable, C-contiguous float64 copy (one numba type for every array)."""
    return np.array(a, dtype=float, order="C", copy=True)


def nominal_model(spacecraft: Spacecraft, wheels: Wheels, piezo: Piezo, piezo_on: bool = True,
                  allocation: WheelAllocation | None = None) -> NominalModelData:
    """The one builder of :class:`NominalModelData` (docs/model.md §2.2) from *nominal* parameters.

    ``piezo_on`` is ``ControllerConfig.piezo``; ``allocation`` defaults to
    ``WheelAllocation.from_wheels(wheels)``. Computed inside :func:`~flexsat.blas.single_threaded_blas`.
    """
    with single_threaded_blas():
        modes = spacecraft.modes
        alloc = WheelAllocation.from_wheels(wheels) if allocation is None else allocation
        G = alloc.G
        Iw = np.asarray(wheels.I_w, dtype=float)
        if Iw.shape != (G.shape[1],):
            raise ParameterError("wheels.I_w", f"must have one entry per wheel ({G.shape[1]}), got {Iw.shape}")
        J_b = np.asarray(spacecraft.J_s, float) - G @ np.diag(Iw) @ G.T
        delta = np.asarray(modes.delta, dtype=float)
        M = J_b - delta.T @ delta
        if np.min(np.linalg.eigvalsh(0.5 * (M + M.T))) <= 0.0:
            raise ParameterError("spacecraft", "M = J_b - delta^T delta is not positive definite")
        M_inv = np.linalg.inv(M)
        c_diag = 2.0 * np.asarray(modes.zeta, float) * np.asarray(modes.omega_f, float)
        k_diag = np.asarray(modes.omega_f, float) ** 2
        K_p = piezo_gain_matrix(modes, piezo)
        return NominalModelData(
            J_b=_c(J_b), M=_c(M), M_inv=_c(M_inv), delta=_c(np.reshape(delta, (-1, 3))),
            delta_p=_c(np.reshape(np.asarray(modes.delta_p, dtype=float), (-1, 3))),
            c_diag=_c(c_diag), k_diag=_c(k_diag), G=_c(G), G_pinv=_c(alloc.G_pinv),
            K_p=_c(np.reshape(np.asarray(K_p, dtype=float), (3, -1))), up_max=float(piezo.u_max),
            tau_max=float(alloc.tau_max), piezo_on=bool(piezo_on))


@njit(**HELPER)  # called from kernels only
def matvec(A, x):
    """``A x`` with explicit loops (no BLAS call for tiny matrices)."""
    m, n = A.shape
    out = np.empty(m)
    for i in range(m):
        s = 0.0
        for k in range(n):
            s += A[i, k] * x[k]
        out[i] = s
    return out


@njit(**HELPER)  # called from kernels only
def matmul(A, B):
    """``A B`` with explicit loops (no BLAS call for tiny matrices)."""
    m, n = A.shape
    p = B.shape[1]
    out = np.empty((m, p))
    for i in range(m):
        for j in range(p):
            s = 0.0
            for k in range(n):
                s += A[i, k] * B[k, j]
            out[i, j] = s
    return out


@njit(**KERNEL)
def fbl_terms(model, sigma, omega, eta, eta_dot, h_w):
    """``(E, D, D_inv, y_dot, u_p)`` of the nominal model (:class:`NominalModelData`) at the measured state
    (docs/model.md §3.2); ``u_p = clip(K_p eta_dot, +-u_p,max)`` when the piezo switch is on, else 0.
    Regulation: :func:`fbl_tracking_terms` with a zero reference (``y = sigma``)."""
    zero3 = np.zeros(3)
    return fbl_tracking_terms(model, sigma, omega, eta, eta_dot, h_w, zero3, zero3)


@by_reference
@njit(**KERNEL)
def fbl_tracking_terms(model, sigma_BR, omega_BN, eta, eta_dot, h_w, omega_RN_B, domega_RN_B):
    """``(E, D, D_inv, y_dot, u_p)`` of the nominal model on the tracking error ``y = sigma_BR``
    (:class:`~flexsat.control.base.Measurement`, :mod:`flexsat.guidance.tracking`)::

        omega_BR = omega_BN - omega_RN_B
        y_dot    = G(sigma_BR) omega_BR
        y_ddot   = G_dot omega_BR + G (omega_BN_dot - domega_RN_B + omega_BN x omega_RN_B)
        E        = G_dot(sigma_BR, y_dot) omega_BR + G M^-1 N(x) + G (omega_BN x omega_RN_B - domega_RN_B)
        D        = G(sigma_BR) M^-1

    with ``omega_BN_dot = M^-1 (N(x) + u)`` the nominal dynamics (``N(x)`` at the body rate
    ``omega_BN``). With ``omega_RN_B = domega_RN_B = 0`` this is :func:`fbl_terms` at
    ``sigma = sigma_BR``, to the last bit (the feed-forward term is skipped when both are exactly zero).
    """
    if model.piezo_on:
        u_p = piezo_input(eta_dot, np.zeros(3), model.K_p, model.up_max)
    else:
        u_p = np.zeros(3)
    ff = False
    for k in range(3):
        if omega_RN_B[k] != 0.0 or domega_RN_B[k] != 0.0:
            ff = True
    omega = np.empty(3)
    for k in range(3):
        omega[k] = omega_BN[k] - omega_RN_B[k]
    Gs = mrp_G(sigma_BR)
    ydot = matvec(Gs, omega)
    Gd = mrp_G_dot(sigma_BR, ydot)
    Nx = nonlinear_term(omega_BN, eta, eta_dot, h_w, u_p, model.J_b, model.delta, model.delta_p, model.c_diag,
                        model.k_diag, model.G)
    D = matmul(Gs, model.M_inv)
    E = np.empty(3)
    for i in range(3):
        E[i] = (Gd[i, 0] * omega[0] + Gd[i, 1] * omega[1] + Gd[i, 2] * omega[2]
                + D[i, 0] * Nx[0] + D[i, 1] * Nx[1] + D[i, 2] * Nx[2])
    if ff:
        a = np.empty(3)  # omega_BN x omega_RN_B - domega_RN_B
        a[0] = omega_BN[1] * omega_RN_B[2] - omega_BN[2] * omega_RN_B[1] - domega_RN_B[0]
        a[1] = omega_BN[2] * omega_RN_B[0] - omega_BN[0] * omega_RN_B[2] - domega_RN_B[1]
        a[2] = omega_BN[0] * omega_RN_B[1] - omega_BN[1] * omega_RN_B[0] - domega_RN_B[2]
        for i in range(3):
            E[i] += Gs[i, 0] * a[0] + Gs[i, 1] * a[1] + Gs[i, 2] * a[2]
    D_inv = matmul(model.M, mrp_G_inv(sigma_BR))
    return E, D, D_inv, ydot, u_p


@njit(**KERNEL)
def fbl_control(model, E, D, D_inv, v, xi_hat):
    """Control law of docs/model.md §3.3 with per-wheel saturation.

    Returns ``(tau_cmd, u_c, u_c_raw, v_eff)``: wheel commands (n,), saturated body
    torque (3,), raw body torque ``D^-1 (v - xi_hat - E)`` (3,) and ``v_eff = E + D u_c`` (3,).
    """
    u_raw = matvec(D_inv, v - xi_hat - E)
    tau, u_c = allocate_saturate(u_raw, model.G, model.G_pinv, model.tau_max)
    v_eff = E + matvec(D, u_c)
    return tau, u_c, u_raw, v_eff


@dataclass(frozen=True)
class FBLTerms:
    """``E(x)``, ``D(x)``, ``D(x)^-1``, ``y_dot`` and the assumed ``u_p`` (docs/model.md §3.2)."""

    E: np.ndarray
    D: np.ndarray
    D_inv: np.ndarray
    y_dot: np.ndarray
    u_p: np.ndarray


@dataclass(frozen=True)
class FBLResult:
    """Output of the FBL law (docs/model.md §3.3); see :func:`fbl_control`."""

    tau_cmd: np.ndarray
    u_c: np.ndarray
    u_c_raw: np.ndarray
    v_eff: np.ndarray


@dataclass(frozen=True, eq=False)
class NominalModel:
    """The controller's nominal design model (docs/model.md §2.2, §3; never the truth plant).

    Build it with :meth:`from_parameters` from the *nominal* spacecraft (a
    scenario's ``spacecraft``, not ``truth_spacecraft()``), the wheels and the
    piezo description.

    Attributes
    ----------
    data : :class:`NominalModelData`, what the compiled kernels receive (its fields are also
        readable here: ``J_b``, ``M``, ``M_inv``, ``delta``, ``delta_p``, ``c_diag``, ``k_diag``,
        ``K_p``, ``up_max``, ``piezo_on``).
    allocation : :class:`~flexsat.control.allocation.WheelAllocation`.
    """

    data: NominalModelData
    allocation: WheelAllocation

    @classmethod
    def from_parameters(cls, spacecraft: Spacecraft, wheels: Wheels, piezo: Piezo, piezo_on: bool = True) -> "NominalModel":
        """Nominal model of docs/model.md §2.2 for the controller (``piezo_on``: ControllerConfig.piezo)."""
        alloc = WheelAllocation.from_wheels(wheels)
        return cls(data=nominal_model(spacecraft, wheels, piezo, piezo_on, allocation=alloc), allocation=alloc)

    def __getattr__(self, name):
        if name in NominalModelData._fields:
            return getattr(self.data, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def n_modes(self) -> int:
        return int(self.data.delta.shape[0])

    @property
    def n_wheels(self) -> int:
        return self.allocation.n_wheels

    def terms(self, sigma_BN, omega_BN_B, eta, eta_dot, h_w) -> FBLTerms:
        """:func:`fbl_terms` at a state given by its blocks."""
        E, D, D_inv, ydot, u_p = fbl_terms(self.data, *(np.ascontiguousarray(a, dtype=float)
                                                        for a in (sigma_BN, omega_BN_B, eta, eta_dot, h_w)))
        return FBLTerms(E=E, D=D, D_inv=D_inv, y_dot=ydot, u_p=u_p)

    def control(self, terms: FBLTerms, v, xi_hat=None) -> FBLResult:
        """:func:`fbl_control` for the terms of :meth:`terms`."""
        xi = np.zeros(3) if xi_hat is None else np.asarray(xi_hat, dtype=float)
        tau, u_c, u_raw, v_eff = fbl_control(self.data, terms.E, terms.D, terms.D_inv, np.asarray(v, dtype=float), xi)
        return FBLResult(tau_cmd=tau, u_c=u_c, u_c_raw=u_raw, v_eff=v_eff)

    def piezo_input(self, eta_dot) -> np.ndarray:
        """``u_p = clip(K_p eta_dot)`` the controller assumes (zero when its piezo switch is off)."""
        if not self.data.piezo_on:
            return np.zeros(3)
        return piezo_input(np.asarray(eta_dot, float), np.zeros(3), self.data.K_p, self.data.up_max)
