"""Body-torque to reaction-wheel allocation and saturation (docs/model.md §2.3, §3.3, §4.4, §16).

The controllers compute a 3-axis body torque ``u_c``; the ``n >= 3`` wheels with
unit spin axes ``G = [g_1 .. g_n]`` (3 x n) realise it. With the Basilisk sign
(docs/model.md §16) a wheel motor torque ``tau_i > 0`` spins wheel ``i`` up and pushes the
hub by ``-tau_i g_i``, so the body receives ``u = -G tau``. The allocation is the
minimum-norm one::

    tau_cmd = -G^+ u_c,            G^+ = G^T (G G^T)^-1        (G G^+ = I_3)
    tau_sat = clip(tau_cmd, -tau_max, +tau_max)                 (each wheel on its own)
    u_c,sat = -G tau_sat                                        (realised body torque)

In the MPC the per-wheel limit is a constraint on ``w := G^+ u = -tau``
(:func:`wheel_space_map`): ``|G^+ D^-1 (v - E)| <= tau_max`` row by row. With
three orthogonal wheels, ``G = I``, this is exactly the element-wise box
``|u_c,i| <= u_max`` (docs/model.md §4.4) and the saturation above is ``clip(u_c)``.

With ``n > 3`` wheels the box ``{u : |G^+ u| <= tau_max}`` is the set of torques
whose *minimum-norm* allocation respects the limits; it is a subset of what the
wheels could deliver with a null-space allocation (a conservative choice, [C]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from flexsat.blas import single_threaded_blas
from flexsat.jit import KERNEL
from flexsat.params import ParameterError, Wheels

__all__ = [
    "WheelAllocation",
    "pseudo_inverse",
    "wheel_space_map",
    "allocate_saturate",
    "box_saturate",
    "pyramid_axes",
]


def pseudo_inverse(G: np.ndarray) -> np.ndarray:
    """Right pseudo-inverse ``G^+ = G^T (G G^T)^-1`` of the (3, n) axis matrix.

    Raises :class:`~flexsat.params.ParameterError` when the axes do not span 3-D.
    For ``G = I`` the result is exactly ``I`` (no rounding).
    """
    G = np.asarray(G, dtype=float)
    if G.ndim != 2 or G.shape[0] != 3 or G.shape[1] < 3:
        raise ParameterError("wheels.axes", f"must be (3, n) with n >= 3, got {G.shape}")
    GGt = G @ G.T
    if np.linalg.cond(GGt) > 1e12:
        raise ParameterError("wheels.axes", "wheel axes do not span 3-D")
    return np.ascontiguousarray(G.T @ np.linalg.inv(GGt))


def wheel_space_map(G_pinv: np.ndarray, D_inv: np.ndarray) -> np.ndarray:
    """``W D^-1`` with ``W = G^+``: maps a virtual-input offset to wheel-space torques ``w = -tau``."""
    return G_pinv @ D_inv


@njit(**KERNEL)
def allocate_saturate(u_raw, G, G_pinv, tau_max):
    """Minimum-norm allocation with per-wheel saturation (module docstring).

    Returns ``(tau_sat, u_sat)`` with ``tau_sat = clip(-G^+ u_raw, +-tau_max)`` (n,)
    and the realised body torque ``u_sat = -G tau_sat`` (3,).
    """
    n = G.shape[1]
    tau = np.empty(n)
    for j in range(n):
        s = 0.0
        for k in range(3):
            s += G_pinv[j, k] * u_raw[k]
        s = -s
        if s > tau_max:
            s = tau_max
        elif s < -tau_max:
            s = -tau_max
        tau[j] = s
    u = np.empty(3)
    for k in range(3):
        s = 0.0
        for j in range(n):
            s += G[k, j] * tau[j]
        u[k] = -s
    return tau, u


@njit(**KERNEL)
def box_saturate(u, G, G_pinv, tau_max):
    """Project a body torque into the QP's torque box ``{u : |G^+ u|_inf <= tau_max}``.

    Used for the saturated auxiliary law of docs/model.md §4.5 so that it is feasible for
    the mapped torque box by construction. For ``n = 3`` wheels (``G^+ = G^-1``)
    this clips ``G^-1 u`` element-wise and maps back (``clip(u)`` when ``G = I``,
    identical to :func:`allocate_saturate`); for ``n > 3`` it scales ``u``
    uniformly, which keeps it in the box (element-wise clipping would not, because
    ``G^+ G`` is only a projection).
    """
    n = G.shape[1]
    w = G_pinv @ u
    out = np.empty(3)
    if n == 3:
        for j in range(3):
            if w[j] > tau_max:
                w[j] = tau_max
            elif w[j] < -tau_max:
                w[j] = -tau_max
        for k in range(3):
            s = 0.0
            for j in range(3):
                s += G[k, j] * w[j]
            out[k] = s
        return out
    wmax = 0.0
    for j in range(n):
        if abs(w[j]) > wmax:
            wmax = abs(w[j])
    scale = 1.0 if wmax <= tau_max else tau_max / wmax
    for k in range(3):
        out[k] = scale * u[k]
    return out


def pyramid_axes(beta_deg: float = 54.7356103172453, n: int = 4) -> np.ndarray:
    """Unit spin axes of an ``n``-wheel pyramid with cant angle ``beta`` from the body z axis.

    ``g_i = [sin(beta) cos(phi_i), sin(beta) sin(phi_i), cos(beta)]``, ``phi_i = 2 pi i / n``.
    The default cant (``acos(1/sqrt(3))``) makes the four-wheel pyramid isotropic, ``G G^T = (4/3) I``.
    """
    b = np.deg2rad(beta_deg)
    phi = 2.0 * np.pi * np.arange(n) / n
    return np.vstack([np.sin(b) * np.cos(phi), np.sin(b) * np.sin(phi), np.full(n, np.cos(b))])


@dataclass(frozen=True)
class WheelAllocation:
    """Allocation of body torque to ``n`` wheels (module docstring).

    Attributes
    ----------
    G : (3, n) unit spin axes as columns.
    G_pinv : (n, 3) minimum-norm right inverse ``G^+``.
    tau_max : per-wheel motor torque limit, N m [P 5].

    ``G`` and ``G_pinv`` are fresh, writable, C-contiguous float64 arrays (treat them as constants):
    the type the kernels are compiled for everywhere (one signature each).
    """

    G: np.ndarray
    G_pinv: np.ndarray
    tau_max: float

    @classmethod
    def from_wheels(cls, wheels: Wheels) -> "WheelAllocation":
        """Allocation of a wheel set; ``G^+`` computed inside :func:`~flexsat.blas.single_threaded_blas`."""
        G = np.array(wheels.axes, dtype=float, order="C", copy=True)
        if not wheels.tau_max > 0.0:
            raise ParameterError("wheels.tau_max", "must be > 0")
        with single_threaded_blas():
            Gp = np.array(pseudo_inverse(G), dtype=float, order="C", copy=True)
        return cls(G=G, G_pinv=Gp, tau_max=float(wheels.tau_max))

    @property
    def n_wheels(self) -> int:
        return int(self.G.shape[1])

    def wheel_command(self, u_c) -> np.ndarray:
        """Unsaturated wheel commands ``tau = -G^+ u_c`` (n,)."""
        return -(self.G_pinv @ np.asarray(u_c, dtype=float))

    def body_torque(self, tau) -> np.ndarray:
        """Body torque ``-G tau`` of wheel motor torques ``tau`` (3,)."""
        return -(self.G @ np.asarray(tau, dtype=float))

    def saturate(self, u_raw) -> tuple[np.ndarray, np.ndarray]:
        """``(tau_sat, u_sat)`` of :func:`allocate_saturate`."""
        return allocate_saturate(np.asarray(u_raw, dtype=float), self.G, self.G_pinv, self.tau_max)

    def box_saturate(self, u) -> np.ndarray:
        """:func:`box_saturate` for this wheel set."""
        return box_saturate(np.asarray(u, dtype=float), self.G, self.G_pinv, self.tau_max)

    def in_box(self, u, tol: float = 1e-9) -> bool:
        """Whether ``|G^+ u|_inf <= tau_max (1 + tol)`` (the QP's torque box)."""
        return bool(np.max(np.abs(self.G_pinv @ np.asarray(u, float))) <= self.tau_max * (1.0 + tol))
