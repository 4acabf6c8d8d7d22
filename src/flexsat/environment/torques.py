"""Environment torques on the spacecraft, in B (compiled scalar kernels, shared by the plant and the tests).

* Gravity gradient (Schaub & Junkins, Analytical Mechanics of Space Systems, §4.4; Basilisk
  ``GravityGradientEffector``)::

      T_gg = 3 mu / |r|^5  (r_B x J r_B),    r_B = C_BN r_N

  ``J`` is the truth inertia about the centre of mass with the wheels included and the appendages
  undeformed (``Scenario.truth_spacecraft().J_s``): the modal deformation changes the inertia at
  second order in ``eta`` in this linear modal model, which is neglected.
* Magnetic torque of a dipole ``m`` (A m^2, in B) in the field ``B_B`` (T): ``T = m x B_B``
  (residual dipole and magnetorquers alike; Basilisk ``MtbEffector``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flexsat.jit import KERNEL

__all__ = ["gravity_gradient_torque", "magnetic_torque", "dcm_BN_apply"]

_JIT = KERNEL  # the JIT policy (flexsat.jit)


@njit(**_JIT)
def dcm_BN_apply(s0, s1, s2, v0, v1, v2):
    """``C_BN v`` for the MRP ``sigma_BN = (s0, s1, s2)``: ``v + [8 s x (s x v) - 4 (1 - s.s) s x v] / (1 + s.s)^2``."""
    ss = s0 * s0 + s1 * s1 + s2 * s2
    sv = s0 * v0 + s1 * v1 + s2 * v2
    c1 = 4.0 * (1.0 - ss)
    q = 1.0 / ((1.0 + ss) * (1.0 + ss))
    x0 = s1 * v2 - s2 * v1
    x1 = s2 * v0 - s0 * v2
    x2 = s0 * v1 - s1 * v0
    return (v0 + q * (8.0 * (s0 * sv - ss * v0) - c1 * x0),
            v1 + q * (8.0 * (s1 * sv - ss * v1) - c1 * x1),
            v2 + q * (8.0 * (s2 * sv - ss * v2) - c1 * x2))


@njit(**_JIT)
def gravity_gradient_torque(mu, J, r0, r1, r2):
    """``3 mu / |r|^5 (r x J r)`` for ``r`` in B (m) and ``J`` (3, 3) in B (kg m^2): a 3-tuple, N m."""
    rr = r0 * r0 + r1 * r1 + r2 * r2
    c = 3.0 * mu / (rr * rr * np.sqrt(rr))
    j0 = J[0, 0] * r0 + J[0, 1] * r1 + J[0, 2] * r2
    j1 = J[1, 0] * r0 + J[1, 1] * r1 + J[1, 2] * r2
    j2 = J[2, 0] * r0 + J[2, 1] * r1 + J[2, 2] * r2
    return c * (r1 * j2 - r2 * j1), c * (r2 * j0 - r0 * j2), c * (r0 * j1 - r1 * j0)


@njit(**_JIT)
def magnetic_torque(m0, m1, m2, b0, b1, b2):
    """``m x B`` (A m^2 x T = N m): a 3-tuple."""
    return m1 * b2 - m2 * b1, m2 * b0 - m0 * b2, m0 * b1 - m1 * b0
