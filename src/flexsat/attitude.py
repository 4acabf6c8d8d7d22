"""Attitude kinematics: MRP, DCM, quaternion and Euler 3-2-1 conversions.

Ground floor of flexsat: pure functions on arrays, compiled with numba so that
the plant and the controllers can call them from their own compiled kernels.

Conventions (docs/model.md §2.1, shared with Basilisk, docs/model.md §16):

* ``sigma_BN`` is the modified Rodrigues parameter (MRP) of the body frame B
  relative to the inertial frame N, ``sigma = e tan(Phi/4)``.
* ``C_BN`` is the direction cosine matrix mapping N-frame components into
  B-frame components, ``v_B = C_BN v_N``.
* Quaternions are scalar first, ``q = [q0, q1, q2, q3]`` with
  ``q0 = cos(Phi/2)``, ``q1..3 = e sin(Phi/2)``.
* Euler angles are the 3-2-1 sequence (yaw psi, pitch theta, roll phi) with
  ``C_BN = R1(phi) R2(theta) R3(psi)``; functions take and return them in
  the order ``(phi, theta, psi)`` as the paper's tables do.

References: Schaub & Junkins, *Analytical Mechanics of Space Systems*, 4th ed.,
§3.5 (MRP); docs/model.md §2.1.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flexsat.jit import KERNEL

__all__ = [
    "skew",
    "cross",
    "mrp_G",
    "mrp_G_inv",
    "mrp_G_dot",
    "mrp_to_dcm",
    "dcm_to_mrp",
    "mrp_to_quat",
    "quat_to_mrp",
    "quat_to_dcm",
    "dcm_to_quat",
    "euler321_to_dcm",
    "dcm_to_euler321",
    "euler321_to_mrp",
    "mrp_to_euler321",
    "mrp_shadow",
    "mrp_switch",
    "mrp_add",
    "mrp_subtract",
    "mrp_principal_angle",
]


@njit(**KERNEL)
def skew(a):
    """Skew-symmetric matrix ``a×`` with ``skew(a) @ b == cross(a, b)``."""
    S = np.zeros((3, 3))
    S[0, 1] = -a[2]
    S[0, 2] = a[1]
    S[1, 0] = a[2]
    S[1, 2] = -a[0]
    S[2, 0] = -a[1]
    S[2, 1] = a[0]
    return S


@njit(**KERNEL)
def mrp_G(sigma):
    """MRP kinematic matrix, ``sigma_dot = G(sigma) omega_BN_B`` (docs/model.md §2.1).

    ``G(sigma) = 1/4 [ (1 - sigma.sigma) I + 2 sigma× + 2 sigma sigma^T ]``
    """
    s2 = sigma[0] ** 2 + sigma[1] ** 2 + sigma[2] ** 2
    G = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            G[i, j] = 2.0 * sigma[i] * sigma[j]
        G[i, i] += 1.0 - s2
    G[0, 1] -= 2.0 * sigma[2]
    G[0, 2] += 2.0 * sigma[1]
    G[1, 0] += 2.0 * sigma[2]
    G[1, 2] -= 2.0 * sigma[0]
    G[2, 0] -= 2.0 * sigma[1]
    G[2, 1] += 2.0 * sigma[0]
    for i in range(3):  # loops, not array expressions: these compile faster (same arithmetic)
        for j in range(3):
            G[i, j] *= 0.25
    return G


@njit(**KERNEL)
def mrp_G_inv(sigma):
    """Inverse of ``G(sigma)``: ``G^-1 = 16 / (1 + sigma.sigma)^2 G^T`` (never singular; Schaub & Junkins
    §3.5). The one implementation in flexsat; returns a new C-contiguous (3, 3) array."""
    s2 = sigma[0] ** 2 + sigma[1] ** 2 + sigma[2] ** 2
    c = 16.0 / (1.0 + s2) ** 2
    G = mrp_G(sigma)
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = c * G[j, i]
    return out


@njit(**KERNEL)
def mrp_G_dot(sigma, sigma_dot):
    """Time derivative of ``G`` along ``sigma_dot`` (docs/model.md §2.1).

    ``G_dot = 1/4 [ -2 (sigma.sigma_dot) I + 2 sigma_dot× + 2 (sigma_dot sigma^T + sigma sigma_dot^T) ]``
    """
    sd = sigma[0] * sigma_dot[0] + sigma[1] * sigma_dot[1] + sigma[2] * sigma_dot[2]
    Gd = skew(sigma_dot)
    for i in range(3):
        for j in range(3):
            Gd[i, j] = 2.0 * Gd[i, j] + 2.0 * (sigma_dot[i] * sigma[j] + sigma[i] * sigma_dot[j])
        Gd[i, i] -= 2.0 * sd
    for i in range(3):
        for j in range(3):
            Gd[i, j] *= 0.25
    return Gd


@njit(**KERNEL)
def mrp_to_dcm(sigma):
    """DCM ``C_BN`` from the MRP ``sigma_BN``.

    ``C = I + [8 (sigma×)^2 - 4 (1 - sigma.sigma) sigma×] / (1 + sigma.sigma)^2``
    """
    s2 = sigma[0] ** 2 + sigma[1] ** 2 + sigma[2] ** 2
    S = skew(sigma)
    SS = S @ S
    c4 = 4.0 * (1.0 - s2)
    den = (1.0 + s2) ** 2
    C = np.empty((3, 3))
    for i in range(3):  # a loop, not array expressions and np.eye: compiles faster (same arithmetic)
        for j in range(3):
            C[i, j] = (1.0 if i == j else 0.0) + (8.0 * SS[i, j] - c4 * S[i, j]) / den
    return C


@njit(**KERNEL)
def quat_to_mrp(q):
    """MRP from a scalar-first unit quaternion; returns the set with ``|sigma| <= 1``."""
    n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])  # x * x: as compiled, also in Python
    q0 = q[0] / n
    sign = 1.0 if q0 >= 0.0 else -1.0
    sigma = np.empty(3)
    for i in range(3):
        sigma[i] = sign * (q[i + 1] / n) / (1.0 + sign * q0)
    return sigma


@njit(**KERNEL)
def mrp_to_quat(sigma):
    """Scalar-first unit quaternion from an MRP (``q0 >= 0`` when ``|sigma| <= 1``)."""
    s2 = sigma[0] ** 2 + sigma[1] ** 2 + sigma[2] ** 2
    q = np.empty(4)
    q[0] = (1.0 - s2) / (1.0 + s2)
    for i in range(3):
        q[i + 1] = 2.0 * sigma[i] / (1.0 + s2)
    return q


@njit(**KERNEL)
def quat_to_dcm(q):
    """DCM ``C_BN`` from a scalar-first quaternion (normalised first)."""
    n = np.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    b0, b1, b2, b3 = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    C = np.empty((3, 3))
    C[0, 0] = b0 * b0 + b1 * b1 - b2 * b2 - b3 * b3
    C[0, 1] = 2.0 * (b1 * b2 + b0 * b3)
    C[0, 2] = 2.0 * (b1 * b3 - b0 * b2)
    C[1, 0] = 2.0 * (b1 * b2 - b0 * b3)
    C[1, 1] = b0 * b0 - b1 * b1 + b2 * b2 - b3 * b3
    C[1, 2] = 2.0 * (b2 * b3 + b0 * b1)
    C[2, 0] = 2.0 * (b1 * b3 + b0 * b2)
    C[2, 1] = 2.0 * (b2 * b3 - b0 * b1)
    C[2, 2] = b0 * b0 - b1 * b1 - b2 * b2 + b3 * b3
    return C


@njit(**KERNEL)
def dcm_to_quat(C):
    """Scalar-first quaternion (``q0 >= 0``) from a DCM, Sheppard's method."""
    tr = C[0, 0] + C[1, 1] + C[2, 2]
    b2 = np.array(
        [
            0.25 * (1.0 + tr),
            0.25 * (1.0 + 2.0 * C[0, 0] - tr),
            0.25 * (1.0 + 2.0 * C[1, 1] - tr),
            0.25 * (1.0 + 2.0 * C[2, 2] - tr),
        ]
    )
    i = int(np.argmax(b2))
    q = np.empty(4)
    if i == 0:
        q[0] = np.sqrt(b2[0])
        q[1] = (C[1, 2] - C[2, 1]) / (4.0 * q[0])
        q[2] = (C[2, 0] - C[0, 2]) / (4.0 * q[0])
        q[3] = (C[0, 1] - C[1, 0]) / (4.0 * q[0])
    elif i == 1:
        q[1] = np.sqrt(b2[1])
        q[0] = (C[1, 2] - C[2, 1]) / (4.0 * q[1])
        q[2] = (C[0, 1] + C[1, 0]) / (4.0 * q[1])
        q[3] = (C[2, 0] + C[0, 2]) / (4.0 * q[1])
    elif i == 2:
        q[2] = np.sqrt(b2[2])
        q[0] = (C[2, 0] - C[0, 2]) / (4.0 * q[2])
        q[1] = (C[0, 1] + C[1, 0]) / (4.0 * q[2])
        q[3] = (C[1, 2] + C[2, 1]) / (4.0 * q[2])
    else:
        q[3] = np.sqrt(b2[3])
        q[0] = (C[0, 1] - C[1, 0]) / (4.0 * q[3])
        q[1] = (C[2, 0] + C[0, 2]) / (4.0 * q[3])
        q[2] = (C[1, 2] + C[2, 1]) / (4.0 * q[3])
    if q[0] < 0.0:
        q = -q
    return q


@njit(**KERNEL)
def dcm_to_mrp(C):
    """MRP with ``|sigma| <= 1`` from a DCM (through the quaternion)."""
    return quat_to_mrp(dcm_to_quat(C))


@njit(**KERNEL)
def euler321_to_dcm(phi, theta, psi):
    """``C_BN = R1(phi) R2(theta) R3(psi)`` for 3-2-1 Euler angles in radians (scalars).

    ``math.cos``/``math.sin``: the C library's functions both compiled and in Python
    (:func:`euler321_to_mrp` runs this source in Python; NumPy's own SIMD versions may differ by an ulp).
    """
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    C = np.empty((3, 3))
    C[0, 0] = cth * cps
    C[0, 1] = cth * sps
    C[0, 2] = -sth
    C[1, 0] = sph * sth * cps - cph * sps
    C[1, 1] = sph * sth * sps + cph * cps
    C[1, 2] = sph * cth
    C[2, 0] = cph * sth * cps + sph * sps
    C[2, 1] = cph * sth * sps - sph * cps
    C[2, 2] = cph * cth
    return C


@njit(**KERNEL)
def dcm_to_euler321(C):
    """3-2-1 Euler angles ``(phi, theta, psi)`` in radians from ``C_BN`` (docs/model.md §2.1).

    ``phi = atan2(C23, C33)``, ``theta = -asin(C13)``, ``psi = atan2(C12, C11)``.
    """
    out = np.empty(3)
    out[0] = np.arctan2(C[1, 2], C[2, 2])
    out[1] = -np.arcsin(min(1.0, max(-1.0, C[0, 2])))
    out[2] = np.arctan2(C[0, 1], C[0, 0])
    return out


def euler321_to_mrp(phi, theta, psi):
    """MRP with ``|sigma| <= 1`` from 3-2-1 Euler angles in radians: ``euler321_to_dcm``, then
    ``dcm_to_quat``, then ``quat_to_mrp``.

    Called from Python only (a scenario's initial attitude), so it runs the Python source of the
    three compiled functions (``py_func``) instead of compiling them (about 1.4 s of a cold first
    run); the result is the compiled chain's to the last bit (the same IEEE operations and the C
    library's ``sin``/``cos``).
    """
    C = euler321_to_dcm.py_func(float(phi), float(theta), float(psi))
    return quat_to_mrp.py_func(dcm_to_quat.py_func(C))


@njit(**KERNEL)
def mrp_to_euler321(sigma):
    """3-2-1 Euler angles ``(phi, theta, psi)`` in radians from an MRP."""
    return dcm_to_euler321(mrp_to_dcm(sigma))


@njit(**KERNEL)
def mrp_shadow(sigma):
    """Shadow MRP ``-sigma / (sigma.sigma)``: the same attitude (same DCM)."""
    s2 = sigma[0] ** 2 + sigma[1] ** 2 + sigma[2] ** 2
    return -sigma / s2


@njit(**KERNEL)
def mrp_switch(sigma):
    """Return ``(sigma', switched)`` with ``|sigma'| <= 1`` (docs/model.md §2.1 shadow-set rule)."""
    s2 = sigma[0] ** 2 + sigma[1] ** 2 + sigma[2] ** 2
    if s2 > 1.0:
        return -sigma / s2, True
    return sigma.copy(), False


@njit(**KERNEL)
def cross(a, b):
    """``a x b`` for 3-vectors (allocates). numba's ``np.cross`` computes the same products and differences, but
    also compiles its shape checks' error messages (about a second of a cold start)."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit(**KERNEL)
def mrp_add(sigma1, sigma2):
    """Compose MRPs: ``C(result) = C(sigma2) C(sigma1)``.

    With ``sigma1 = sigma_BN`` and ``sigma2 = sigma_RB`` the result is
    ``sigma_RN`` (Schaub & Junkins Eq. 3.152). Singular denominators (a
    composed 360 deg rotation) are handled by switching ``sigma1`` to its shadow.
    Returns the set with ``|sigma| <= 1``.
    """
    s1 = sigma1.copy()
    s12 = s1 @ s1
    s22 = sigma2 @ sigma2
    den = 1.0 + s12 * s22 - 2.0 * (s1 @ sigma2)
    if abs(den) < 1e-6:
        s1 = -s1 / s12
        s12 = s1 @ s1
        den = 1.0 + s12 * s22 - 2.0 * (s1 @ sigma2)
    num = (1.0 - s12) * sigma2 + (1.0 - s22) * s1 - 2.0 * cross(sigma2, s1)
    out = num / den
    res, _ = mrp_switch(out)
    return res


@njit(**KERNEL)
def mrp_subtract(sigma, sigma_ref):
    """Attitude error ``sigma_BR`` of ``sigma = sigma_BN`` relative to ``sigma_ref = sigma_RN``.

    ``C(sigma_BR) = C(sigma_BN) C(sigma_RN)^T``; returns ``|sigma_BR| <= 1``.
    """
    return mrp_add(-sigma_ref, sigma)


@njit(**KERNEL)
def mrp_principal_angle(sigma):
    """Principal rotation angle in radians, in [0, pi] for the short set."""
    n = np.sqrt(sigma @ sigma)
    if n > 1.0:
        n = 1.0 / n
    return 4.0 * np.arctan(n)
