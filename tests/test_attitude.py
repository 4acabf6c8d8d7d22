"""Property tests of flexsat.attitude (docs/model.md §2.1, §8): conversions, identities, shadow set, composition.

Reference values: docs/model.md §8 / §14 (sigma(0) of the Euler 3-2-1 angles (30, -20, 25) deg).
Tolerances are tight (1e-12 .. 1e-9): every identity here is exact in real arithmetic.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from conftest import IDENTITY_RTOL, assert_close_to_signal

from flexsat import attitude as att

SETTINGS = settings(max_examples=150, deadline=None)

coord = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


def _vec(lo_norm: float, hi_norm: float):
    """3-vectors with lo_norm <= |v| <= hi_norm (direction uniform enough, magnitude drawn separately)."""

    @st.composite
    def build(draw):
        d = np.array([draw(coord), draw(coord), draw(coord)])
        assume(np.linalg.norm(d) > 1e-3)
        r = draw(st.floats(lo_norm, hi_norm, allow_nan=False))
        return d / np.linalg.norm(d) * r

    return build()


mrp_short = _vec(0.0, 1.0)  # |sigma| <= 1
mrp_inner = _vec(0.0, 0.98)  # away from the 180 deg ambiguity
mrp_any = _vec(1e-2, 50.0)  # long and short sets


@st.composite
def quats(draw):
    q = np.array([draw(coord) for _ in range(4)])
    n = np.linalg.norm(q)
    assume(n > 1e-2)
    return q / n


angle = st.floats(-math.pi + 1e-6, math.pi - 1e-6, allow_nan=False)
pitch = st.floats(math.radians(-85.0), math.radians(85.0), allow_nan=False)  # away from gimbal lock


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def _assert_rotation(C, tol=1e-12):
    np.testing.assert_allclose(C @ C.T, np.eye(3), atol=tol, rtol=0)
    assert abs(np.linalg.det(C) - 1.0) < tol


# ---------------------------------------------------------------------------- reference values (docs/model.md §8)


def test_spec_initial_attitude():
    sigma = att.euler321_to_mrp(math.radians(30.0), math.radians(-20.0), math.radians(25.0))
    np.testing.assert_allclose(sigma, [0.148594, -0.056586, 0.130156], atol=1e-6, rtol=0)
    # docs/model.md §8 quotes the eigen-angle as 46.4 deg (46.4465 deg; independently from the DCM trace)
    phi_deg = math.degrees(att.mrp_principal_angle(sigma))
    assert abs(phi_deg - 46.4) < 0.05
    C = att.euler321_to_dcm(math.radians(30.0), math.radians(-20.0), math.radians(25.0))
    assert abs(phi_deg - math.degrees(math.acos(0.5 * (np.trace(C) - 1.0)))) < 1e-10
    np.testing.assert_allclose(np.degrees(att.mrp_to_euler321(sigma)), [30.0, -20.0, 25.0], atol=1e-10)


def test_identity_and_known_rotation():
    np.testing.assert_array_equal(att.mrp_to_dcm(np.zeros(3)), np.eye(3))
    # 90 deg about body z: sigma = e3 tan(22.5 deg); C_BN maps N-x into B -y ... v_B = C v_N
    s = np.array([0.0, 0.0, math.tan(math.radians(22.5))])
    C = att.mrp_to_dcm(s)
    np.testing.assert_allclose(C, [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(C, att.euler321_to_dcm(0.0, 0.0, math.pi / 2), atol=1e-15)


# ---------------------------------------------------------------------------- DCMs


@SETTINGS
@given(mrp_any)
def test_mrp_dcm_orthonormal(s):
    _assert_rotation(att.mrp_to_dcm(s))


@SETTINGS
@given(quats())
def test_quat_dcm_orthonormal(q):
    _assert_rotation(att.quat_to_dcm(q))


@SETTINGS
@given(angle, pitch, angle)
def test_euler_dcm_orthonormal(phi, theta, psi):
    _assert_rotation(att.euler321_to_dcm(phi, theta, psi))


# ---------------------------------------------------------------------------- round trips


@SETTINGS
@given(mrp_inner)
def test_mrp_dcm_mrp(s):
    np.testing.assert_allclose(att.dcm_to_mrp(att.mrp_to_dcm(s)), s, atol=1e-12, rtol=0)


@SETTINGS
@given(mrp_short)
def test_mrp_dcm_mrp_near_180(s):
    """Near |sigma| = 1 the short set is ambiguous; the DCM must still come back."""
    s2 = att.dcm_to_mrp(att.mrp_to_dcm(s))
    assert np.linalg.norm(s2) <= 1.0 + 1e-12
    np.testing.assert_allclose(att.mrp_to_dcm(s2), att.mrp_to_dcm(s), atol=1e-12, rtol=0)


@SETTINGS
@given(mrp_short)
def test_mrp_quat_mrp(s):
    q = att.mrp_to_quat(s)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-14
    assert q[0] >= -1e-15
    s2 = att.quat_to_mrp(q)
    if np.linalg.norm(s) < 0.98:
        np.testing.assert_allclose(s2, s, atol=1e-12, rtol=0)
    else:  # |sigma| ~ 1 (180 deg): q0 ~ 0 and either short set is correct
        assert np.linalg.norm(s2) <= 1.0 + 1e-12
        np.testing.assert_allclose(att.mrp_to_dcm(s2), att.mrp_to_dcm(s), atol=1e-12, rtol=0)
    np.testing.assert_allclose(att.quat_to_dcm(q), att.mrp_to_dcm(s), atol=1e-12, rtol=0)


@SETTINGS
@given(quats())
def test_quat_dcm_quat(q):
    q2 = att.dcm_to_quat(att.quat_to_dcm(q))
    sign = 1.0 if q[0] >= 0 else -1.0
    if abs(q[0]) < 1e-9:  # q and -q both have q0 ~ 0
        sign = 1.0 if np.dot(q2, q) >= 0 else -1.0
    np.testing.assert_allclose(q2, sign * q, atol=1e-12, rtol=0)
    assert q2[0] >= 0.0


@SETTINGS
@given(quats(), st.floats(0.1, 10.0))
def test_quat_to_mrp_normalises(q, scale):
    if abs(q[0]) > 1e-9:  # at q0 = 0 (180 deg) both short sets are valid and the sign may flip
        np.testing.assert_allclose(att.quat_to_mrp(scale * q), att.quat_to_mrp(q), atol=1e-12, rtol=0)
    np.testing.assert_allclose(
        att.mrp_to_dcm(att.quat_to_mrp(scale * q)), att.quat_to_dcm(q), atol=1e-12, rtol=0
    )
    s = att.quat_to_mrp(q)
    assert np.linalg.norm(s) <= 1.0 + 1e-12
    np.testing.assert_allclose(att.mrp_to_dcm(s), att.quat_to_dcm(q), atol=1e-12, rtol=0)


@SETTINGS
@given(angle, pitch, angle)
def test_euler_dcm_euler(phi, theta, psi):
    e = att.dcm_to_euler321(att.euler321_to_dcm(phi, theta, psi))
    np.testing.assert_allclose(_wrap(e - np.array([phi, theta, psi])), 0.0, atol=1e-9)


@SETTINGS
@given(angle, pitch, angle)
def test_euler_mrp_euler(phi, theta, psi):
    s = att.euler321_to_mrp(phi, theta, psi)
    assert np.linalg.norm(s) <= 1.0 + 1e-12
    e = att.mrp_to_euler321(s)
    np.testing.assert_allclose(_wrap(e - np.array([phi, theta, psi])), 0.0, atol=1e-9)


@SETTINGS
@given(angle, pitch, angle)
def test_euler_to_mrp_equals_the_compiled_chain(phi, theta, psi):
    """euler321_to_mrp runs the Python source of the compiled conversions (no compile on a first run)."""
    s = att.euler321_to_mrp(phi, theta, psi)
    assert_close_to_signal(s, att.dcm_to_mrp(att.euler321_to_dcm(phi, theta, psi)), IDENTITY_RTOL,
                           "euler321_to_mrp vs compiled chain", floor=1.0)


def test_euler_elementary_rotations():
    """C_BN = R1(phi) R2(theta) R3(psi) (docs/model.md §2.1)."""
    a, b, c = 0.3, -0.4, 1.1

    def R1(x):
        return np.array([[1, 0, 0], [0, math.cos(x), math.sin(x)], [0, -math.sin(x), math.cos(x)]])

    def R2(x):
        return np.array([[math.cos(x), 0, -math.sin(x)], [0, 1, 0], [math.sin(x), 0, math.cos(x)]])

    def R3(x):
        return np.array([[math.cos(x), math.sin(x), 0], [-math.sin(x), math.cos(x), 0], [0, 0, 1]])

    assert_close_to_signal(att.euler321_to_dcm(a, b, c), R1(a) @ R2(b) @ R3(c), IDENTITY_RTOL, "C_321")


# ---------------------------------------------------------------------------- shadow set


@SETTINGS
@given(mrp_any)
def test_shadow_same_dcm(s):
    sh = att.mrp_shadow(s)
    np.testing.assert_allclose(att.mrp_to_dcm(sh), att.mrp_to_dcm(s), atol=1e-12, rtol=0)
    np.testing.assert_allclose(np.linalg.norm(sh) * np.linalg.norm(s), 1.0, rtol=1e-14)
    np.testing.assert_allclose(att.mrp_shadow(sh), s, rtol=1e-13, atol=1e-15)


@SETTINGS
@given(mrp_any)
def test_switch_keeps_unit_ball(s):
    s2, switched = att.mrp_switch(s)
    assert np.linalg.norm(s2) <= 1.0 + 1e-15
    s2norm = s[0] ** 2 + s[1] ** 2 + s[2] ** 2
    if abs(s2norm - 1.0) > 1e-12:  # the flag at |sigma| = 1 depends on the last bit
        assert switched == bool(s2norm > 1.0)
    if not switched:
        np.testing.assert_array_equal(s2, s)
    np.testing.assert_allclose(att.mrp_to_dcm(s2), att.mrp_to_dcm(s), atol=1e-12, rtol=0)
    # principal angle is the short one, in [0, pi], for either set
    phi = att.mrp_principal_angle(s)
    assert 0.0 <= phi <= math.pi + 1e-15
    assert abs(phi - att.mrp_principal_angle(s2)) < 1e-12
    C = att.mrp_to_dcm(s)
    assert abs(math.cos(phi) - 0.5 * (np.trace(C) - 1.0)) < 1e-12


def test_switch_returns_copy():
    s = np.array([0.1, 0.2, 0.3])
    s2, switched = att.mrp_switch(s)
    assert not switched
    s2[0] = 9.0
    assert s[0] == 0.1


# ---------------------------------------------------------------------------- G matrix


@SETTINGS
@given(mrp_any)
def test_G_orthogonality(s):
    G = att.mrp_G(s)
    k = ((1.0 + s @ s) / 4.0) ** 2
    np.testing.assert_allclose(G.T @ G, k * np.eye(3), rtol=1e-12, atol=1e-12 * k)
    np.testing.assert_allclose(att.mrp_G_inv(s) @ G, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(G @ att.mrp_G_inv(s), np.eye(3), atol=1e-12)


@SETTINGS
@given(mrp_short, _vec(0.0, 1.0))
def test_G_dot_finite_difference(s, sd):
    h = 1e-6
    fd = (att.mrp_G(s + h * sd) - att.mrp_G(s - h * sd)) / (2.0 * h)
    np.testing.assert_allclose(att.mrp_G_dot(s, sd), fd, atol=1e-9, rtol=0)


@SETTINGS
@given(mrp_short, _vec(0.0, 1.0))
def test_G_kinematics_match_dcm(s, w):
    """sigma_dot = G(sigma) omega_BN_B reproduces C_BN_dot = -omega_BN_B x C_BN."""
    h = 1e-6
    sd = att.mrp_G(s) @ w
    Cd = (att.mrp_to_dcm(s + h * sd) - att.mrp_to_dcm(s - h * sd)) / (2.0 * h)
    np.testing.assert_allclose(Cd, -att.skew(w) @ att.mrp_to_dcm(s), atol=1e-8, rtol=0)


@SETTINGS
@given(_vec(0.0, 10.0), _vec(0.0, 10.0))
def test_skew(a, b):
    np.testing.assert_allclose(att.skew(a) @ b, np.cross(a, b), atol=1e-12, rtol=0)
    np.testing.assert_array_equal(att.skew(a), -att.skew(a).T)


# ---------------------------------------------------------------------------- composition


@SETTINGS
@given(mrp_any, mrp_any)
def test_mrp_add_matches_dcm_product(s1, s2):
    out = att.mrp_add(s1, s2)
    assert np.linalg.norm(out) <= 1.0 + 1e-12
    np.testing.assert_allclose(att.mrp_to_dcm(out), att.mrp_to_dcm(s2) @ att.mrp_to_dcm(s1), atol=1e-10, rtol=0)


@SETTINGS
@given(mrp_short)
def test_mrp_add_singular_denominator(s):
    """sigma1 = shadow-aligned with sigma2 (a composed 360 deg rotation): den = 0 is handled."""
    assume(np.linalg.norm(s) > 0.05)
    s_long = att.mrp_shadow(-s)  # |s||s_long| = 1 and parallel: 1 + |s1|^2|s2|^2 - 2 s1.s2 = 0
    out = att.mrp_add(s_long, s)
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(att.mrp_to_dcm(out), att.mrp_to_dcm(s) @ att.mrp_to_dcm(s_long), atol=1e-10, rtol=0)


@SETTINGS
@given(mrp_any, mrp_any)
def test_mrp_subtract_matches_dcm_product(s, r):
    err = att.mrp_subtract(s, r)
    assert np.linalg.norm(err) <= 1.0 + 1e-12
    np.testing.assert_allclose(att.mrp_to_dcm(err), att.mrp_to_dcm(s) @ att.mrp_to_dcm(r).T, atol=1e-10, rtol=0)


@SETTINGS
@given(mrp_short)
def test_mrp_subtract_self_is_zero(s):
    np.testing.assert_allclose(att.mrp_subtract(s, s), 0.0, atol=1e-12)


@pytest.mark.parametrize("bad", [np.array([0.0, 0.0, 0.0])])
def test_shadow_of_zero_is_not_finite(bad):
    """Documented limitation: the shadow of the identity is at infinity."""
    with np.errstate(divide="ignore", invalid="ignore"):
        assert not np.all(np.isfinite(att.mrp_shadow(bad)))
