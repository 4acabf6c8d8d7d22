"""Attitude tracking error (Basilisk ``attTrackingError``), compiled for the closed loop.

Given the body attitude and rate (``sigma_BN``, ``omega_BN_B``) and the reference
(``sigma_RN``, ``omega_RN_N``, ``domega_RN_N``, rad/s and rad/s^2 in N)::

    sigma_BR     = sigma_BN (-) sigma_RN      C(sigma_BR) = C(sigma_BN) C(sigma_RN)^T, |sigma_BR| <= 1
    omega_RN_B   = C_BN omega_RN_N
    domega_RN_B  = C_BN domega_RN_N
    omega_BR_B   = omega_BN_B - omega_RN_B

(Schaub & Junkins, *Analytical Mechanics of Space Systems*, Eq. 3.154 for the MRP subtraction
:func:`flexsat.attitude.mrp_subtract`, which returns the short set; Basilisk's
``attTrackingError`` module for the rates). ``domega_RN_B`` is the reference acceleration mapped
into B, *not* the B-frame derivative of ``omega_RN_B``: ``d/dt_B omega_RN_B = domega_RN_B -
omega_BN_B x omega_RN_B`` (the term the tracking controllers add, docs/guidance.md).

Shadow-set switch of ``sigma_BR`` between consecutive updates (:func:`mrp_set_switched`): the
short set is chosen afresh at every update, so ``sigma_BR`` jumps to its shadow when the error
passes 180 deg, or when the subtraction's own set changes. With ``q(sigma)`` the scalar-first
quaternion of an MRP, the set switched between updates ``k-1`` and ``k`` when
``q(sigma_BR,k) . q(sigma_BR,k-1) < 0``: the two MRPs lie on different sheets of the double cover
(the error turns far less than 180 deg in one update, so a continuous path keeps the sign of the
quaternion dot product). In MRPs, with ``a = sigma_BR,k-1`` and ``b = sigma_BR,k``::

    switched  <=>  (1 - |a|^2) (1 - |b|^2) + 4 a . b < 0

For a zero reference ``sigma_BR = sigma_BN`` and the criterion flags exactly the updates over
which the plant switched ``sigma_BN`` (the plant switches at ``|sigma| > 1``, which maps ``q`` to
``-q``); the closed loop uses the plant's own flag there (``flexsat.sim``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from flexsat.attitude import mrp_subtract, mrp_to_dcm
from flexsat.jit import KERNEL

__all__ = ["TrackingError", "TRACKING_SIZE", "tracking_error", "tracking_error_into", "mrp_set_switched",
           "tracking_errors"]

#: Length of the block :func:`tracking_error_into` writes: ``[sigma_BR | omega_BR_B | omega_RN_B | domega_RN_B]``.
TRACKING_SIZE = 12


class TrackingError(NamedTuple):
    """The tracking error of one sample (module docstring); every field (3,).

    sigma_BR : MRP of B relative to R, ``|sigma_BR| <= 1``.   omega_BR_B : ``omega_BN_B - omega_RN_B``, rad/s.
    omega_RN_B : reference rate in B, rad/s.   domega_RN_B : ``C_BN domega_RN_N``, rad/s^2.
    """

    sigma_BR: np.ndarray
    omega_BR_B: np.ndarray
    omega_RN_B: np.ndarray
    domega_RN_B: np.ndarray


@njit(**KERNEL)
def tracking_error_into(sigma_BN, omega_BN_B, sigma_RN, omega_RN_N, domega_RN_N, out):
    """Write ``[sigma_BR | omega_BR_B | omega_RN_B | domega_RN_B]`` (module docstring) into ``out[0:12]``."""
    s = mrp_subtract(sigma_BN, sigma_RN)
    C = mrp_to_dcm(sigma_BN)
    for i in range(3):
        w = C[i, 0] * omega_RN_N[0] + C[i, 1] * omega_RN_N[1] + C[i, 2] * omega_RN_N[2]
        dw = C[i, 0] * domega_RN_N[0] + C[i, 1] * domega_RN_N[1] + C[i, 2] * domega_RN_N[2]
        out[i] = s[i]
        out[3 + i] = omega_BN_B[i] - w
        out[6 + i] = w
        out[9 + i] = dw


@njit(**KERNEL)
def mrp_set_switched(sigma_prev, sigma):
    """Whether ``sigma`` lies on the other sheet of the double cover than ``sigma_prev``
    (``q(sigma) . q(sigma_prev) < 0``; module docstring)."""
    a2 = sigma_prev[0] * sigma_prev[0] + sigma_prev[1] * sigma_prev[1] + sigma_prev[2] * sigma_prev[2]
    b2 = sigma[0] * sigma[0] + sigma[1] * sigma[1] + sigma[2] * sigma[2]
    ab = sigma_prev[0] * sigma[0] + sigma_prev[1] * sigma[1] + sigma_prev[2] * sigma[2]
    return (1.0 - a2) * (1.0 - b2) + 4.0 * ab < 0.0


def tracking_error(sigma_BN, omega_BN_B, sigma_RN, omega_RN_N, domega_RN_N) -> TrackingError:
    """:class:`TrackingError` of one sample (arguments (3,) each; module docstring)."""
    out = np.empty(TRACKING_SIZE)
    tracking_error_into(*(np.ascontiguousarray(a, dtype=float) for a in
                          (sigma_BN, omega_BN_B, sigma_RN, omega_RN_N, domega_RN_N)), out)
    return TrackingError(out[0:3].copy(), out[3:6].copy(), out[6:9].copy(), out[9:12].copy())


@njit(**KERNEL)
def _tracking_rows(sigma_BN, omega_BN_B, sigma_RN, omega_RN_N, domega_RN_N, out):
    for k in range(sigma_BN.shape[0]):
        tracking_error_into(sigma_BN[k], omega_BN_B[k], sigma_RN[k], omega_RN_N[k], domega_RN_N[k], out[k])


def tracking_errors(sigma_BN, omega_BN_B, sigma_RN, omega_RN_N, domega_RN_N=None) -> TrackingError:
    """:class:`TrackingError` of every row of ``(n, 3)`` histories (``domega_RN_N`` default zero)."""
    a = [np.ascontiguousarray(np.reshape(x, (-1, 3)), dtype=float) for x in (sigma_BN, omega_BN_B, sigma_RN, omega_RN_N)]
    n = a[0].shape[0]
    dw = np.zeros((n, 3)) if domega_RN_N is None else np.ascontiguousarray(np.reshape(domega_RN_N, (-1, 3)), float)
    if any(x.shape[0] != n for x in a[1:]) or dw.shape[0] != n:
        raise ValueError("tracking_errors: every history must have the same number of rows")
    out = np.empty((n, TRACKING_SIZE))
    _tracking_rows(a[0], a[1], a[2], a[3], dw, out)
    return TrackingError(out[:, 0:3].copy(), out[:, 3:6].copy(), out[:, 6:9].copy(), out[:, 9:12].copy())
