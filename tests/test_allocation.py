"""Body torque -> wheel allocation and saturation (control/allocation.py; docs/model.md §2.3, §4.4, §16)."""

import numpy as np
import pytest
from conftest import IDENTITY_RTOL, assert_close_to_signal

from flexsat.control.allocation import (
    WheelAllocation,
    allocate_saturate,
    box_saturate,
    pseudo_inverse,
    pyramid_axes,
)
from flexsat.params import ParameterError, Wheels

RNG = np.random.default_rng(20240611)


def _pyramid(tau_max=5.0):
    return WheelAllocation.from_wheels(Wheels(axes=pyramid_axes(), I_w=np.full(4, 10.0), tau_max=tau_max))


def test_identity_wheels_reduce_to_elementwise_clip():
    """G = I: tau = -u, saturation = clip(u) exactly (the spec's element-wise box, §2.5)."""
    al = WheelAllocation.from_wheels(Wheels())
    assert np.array_equal(al.G_pinv, np.eye(3))
    for _ in range(200):
        u = RNG.normal(scale=6.0, size=3)
        tau, us = al.saturate(u)
        assert np.array_equal(us, np.clip(u, -5.0, 5.0))
        assert np.array_equal(tau, -np.clip(u, -5.0, 5.0))
        assert np.array_equal(al.box_saturate(u), np.clip(u, -5.0, 5.0))
        assert np.array_equal(al.wheel_command(u), -u)


def test_pyramid_geometry():
    G = pyramid_axes()
    assert G.shape == (3, 4)
    np.testing.assert_allclose(np.linalg.norm(G, axis=0), 1.0, atol=1e-15)
    np.testing.assert_allclose(G @ G.T, 4.0 / 3.0 * np.eye(3), atol=1e-14)  # isotropic cant


def test_pyramid_minimum_norm_allocation():
    al = _pyramid(tau_max=1e9)
    G, Gp = al.G, al.G_pinv
    assert_close_to_signal(G @ Gp, np.eye(3), IDENTITY_RTOL, "G G^+")  # LAPACK inverse, BLAS products
    np.testing.assert_allclose(Gp, np.linalg.pinv(G), atol=1e-14)
    null = np.linalg.svd(G)[2][-1]  # null-space direction of G
    for _ in range(100):
        u = RNG.normal(scale=3.0, size=3)
        tau, us = al.saturate(u)
        np.testing.assert_allclose(-G @ tau, u, rtol=0, atol=1e-13)  # body receives -G tau = u
        np.testing.assert_allclose(us, u, rtol=0, atol=1e-13)
        assert abs(tau @ null) < 1e-13  # minimum norm: no null-space component


def test_pyramid_per_wheel_saturation():
    al = _pyramid(tau_max=2.0)
    hit = 0
    for _ in range(300):
        u = RNG.normal(scale=5.0, size=3)
        tau, us = al.saturate(u)
        raw = -al.G_pinv @ u
        np.testing.assert_allclose(tau, np.clip(raw, -2.0, 2.0), rtol=0, atol=1e-14)
        np.testing.assert_allclose(us, -al.G @ tau, atol=1e-14)
        hit += np.any(np.abs(raw) > 2.0)
    assert hit > 50


def test_pyramid_box_saturation_stays_in_the_qp_box():
    """n > 3: box_saturate scales uniformly, so |G^+ u_sat| <= tau_max (the QP rows hold)."""
    al = _pyramid(tau_max=2.0)
    for _ in range(300):
        u = RNG.normal(scale=5.0, size=3)
        us = al.box_saturate(u)
        assert al.in_box(us, tol=1e-12)
        w = al.G_pinv @ u
        if np.max(np.abs(w)) <= 2.0:
            np.testing.assert_array_equal(us, u)
        else:
            np.testing.assert_allclose(np.cross(us, u), 0.0, atol=1e-12)  # same direction
            assert np.isclose(np.max(np.abs(al.G_pinv @ us)), 2.0, rtol=1e-12)


def test_rotated_triad_box_saturation_exact():
    """n = 3, G an orthonormal rotation: box_saturate = G clip(G^T u) and agrees with allocate_saturate."""
    q, _ = np.linalg.qr(RNG.normal(size=(3, 3)))
    al = WheelAllocation.from_wheels(Wheels(axes=q, I_w=np.full(3, 10.0), tau_max=1.5))
    for _ in range(100):
        u = RNG.normal(scale=3.0, size=3)
        expect = q @ np.clip(q.T @ u, -1.5, 1.5)
        np.testing.assert_allclose(al.box_saturate(u), expect, atol=1e-14)
        np.testing.assert_allclose(al.saturate(u)[1], expect, atol=1e-14)


def test_kernels_match_methods():
    al = _pyramid()
    u = np.array([3.0, -7.0, 1.0])
    t1, u1 = allocate_saturate(u, al.G, al.G_pinv, al.tau_max)
    t2, u2 = al.saturate(u)
    assert np.array_equal(t1, t2) and np.array_equal(u1, u2)
    assert np.array_equal(box_saturate(u, al.G, al.G_pinv, al.tau_max), al.box_saturate(u))


def test_degenerate_axes_rejected():
    G = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    with pytest.raises(ParameterError):
        pseudo_inverse(G)
    with pytest.raises(ParameterError):
        pseudo_inverse(np.eye(3)[:, :2])
