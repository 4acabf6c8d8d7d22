"""Tracking error (flexsat.guidance.tracking) and the tracking protocol of the controllers.

Unit checks of the Basilisk attTrackingError definitions against an independent DCM computation, of
the shadow-set switch criterion, and of the FBL on the tracking error against finite differences
of the error kinematics (docs/guidance.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import IDENTITY_RTOL, assert_close_to_signal
from flexsat.attitude import mrp_add, mrp_G, mrp_shadow, mrp_subtract, mrp_to_dcm, mrp_to_quat
from flexsat.config import load_builtin
from flexsat.control.base import Measurement, tracking_arrays
from flexsat.control.fbl import NominalModel, fbl_tracking_terms
from flexsat.guidance.tracking import mrp_set_switched, tracking_error, tracking_errors


def _random_mrp(rng, short=True):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    if short:
        q *= np.sign(q[0])
    return q[1:] / (1.0 + q[0])


def test_tracking_error_matches_the_dcm_definitions():
    rng = np.random.default_rng(3)
    for _ in range(200):
        s_bn, s_rn = _random_mrp(rng), _random_mrp(rng)
        w_bn, w_rn, dw_rn = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        e = tracking_error(s_bn, w_bn, s_rn, w_rn, dw_rn)
        C_bn = mrp_to_dcm(s_bn)
        assert_close_to_signal(mrp_to_dcm(e.sigma_BR), C_bn @ mrp_to_dcm(s_rn).T, IDENTITY_RTOL, "C_BR", scale=1.0)
        assert np.linalg.norm(e.sigma_BR) <= 1.0
        assert_close_to_signal(e.omega_RN_B, C_bn @ w_rn, IDENTITY_RTOL, "omega_RN_B", scale=np.linalg.norm(w_rn))
        assert_close_to_signal(e.domega_RN_B, C_bn @ dw_rn, IDENTITY_RTOL, "domega_RN_B", scale=np.linalg.norm(dw_rn))
        np.testing.assert_array_equal(e.omega_BR_B, w_bn - e.omega_RN_B)


def test_a_zero_reference_gives_the_attitude_itself():
    rng = np.random.default_rng(4)
    S = np.array([_random_mrp(rng) for _ in range(100)])
    W = rng.normal(size=(100, 3))
    e = tracking_errors(S, W, np.zeros((100, 3)), np.zeros((100, 3)))
    np.testing.assert_array_equal(e.sigma_BR, S)
    np.testing.assert_array_equal(e.omega_BR_B, W)
    np.testing.assert_array_equal(e.omega_RN_B, 0.0)


def test_set_switch_is_the_sign_of_the_quaternion_product():
    rng = np.random.default_rng(5)
    for _ in range(300):
        a = _random_mrp(rng)
        b = a + 0.01 * rng.normal(size=3)  # a small turn on the same sheet (possibly |b| > 1)
        assert not mrp_set_switched(a, b)
        assert mrp_set_switched(a, mrp_shadow(b))
        for x, y in ((a, b), (a, mrp_shadow(b)), (mrp_shadow(a), b)):
            assert mrp_set_switched(x, y) == (float(mrp_to_quat(x) @ mrp_to_quat(y)) < 0.0)


def _model(name="S2"):
    scn = load_builtin(name)
    return scn, NominalModel.from_parameters(scn.spacecraft, scn.wheels, scn.piezo, piezo_on=bool(scn.controller.piezo))


def _rk4_mrp(sigma, rate, t0, t1, steps=400):
    """Integrate ``sigma_dot = G(sigma) rate(t)`` from t0 to t1 (classic RK4, no set switch)."""
    if t1 == t0:
        return np.array(sigma, float)
    h = (t1 - t0) / steps
    s, t = np.array(sigma, float), t0
    f = lambda tt, ss: mrp_G(ss) @ rate(tt)  # noqa: E731
    for _ in range(steps):
        k1 = f(t, s)
        k2 = f(t + h / 2, s + h / 2 * k1)
        k3 = f(t + h / 2, s + h / 2 * k2)
        k4 = f(t + h, s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
    return s


def test_fbl_tracking_terms_give_the_second_derivative_of_the_error():
    """y = sigma_BR along a nominal motion (omega_BN_dot = M^-1 (N + u)) and a reference with
    omega_RN_N(t) = w0 + t dw0: the central second difference of y equals E + D u, and y_dot = G omega_BR."""
    scn, model = _model()
    d = model.data
    rng = np.random.default_rng(7)
    N, n = model.n_modes, model.n_wheels
    s_bn, s_rn = np.array([0.2, -0.1, 0.15]), np.array([-0.1, 0.25, 0.05])
    w_bn, w0, dw0 = np.array([0.02, -0.03, 0.01]), np.array([0.01, 0.02, -0.015]), np.array([1e-3, -2e-3, 5e-4])
    eta, eta_dot, h_w = 0.01 * rng.normal(size=N), 0.01 * rng.normal(size=N), rng.normal(size=n)
    u = np.array([0.3, -0.2, 0.1])
    e = tracking_error(s_bn, w_bn, s_rn, w0, dw0)
    E, D, _, ydot, _ = fbl_tracking_terms(d, e.sigma_BR, w_bn, eta, eta_dot, h_w, e.omega_RN_B, e.domega_RN_B)
    from flexsat.dynamics.model import nonlinear_term, piezo_input

    up = piezo_input(eta_dot, np.zeros(3), d.K_p, d.up_max) if d.piezo_on else np.zeros(3)
    Nx = nonlinear_term(w_bn, eta, eta_dot, h_w, up, d.J_b, d.delta, d.delta_p, d.c_diag, d.k_diag, d.G)
    acc = d.M_inv @ (Nx + u)  # the nominal body acceleration held over the window

    def y(t):
        sb = _rk4_mrp(s_bn, lambda tt: w_bn + tt * acc, 0.0, t)
        return mrp_subtract(sb, _ref_attitude(s_rn, w0, dw0, t))

    h = 1e-3
    y0, yp, ym = y(0.0), y(h), y(-h)
    assert_close_to_signal((yp - ym) / (2 * h), ydot, 1e-6, "y_dot", scale=np.linalg.norm(ydot))
    assert_close_to_signal(mrp_G(e.sigma_BR) @ e.omega_BR_B, ydot, IDENTITY_RTOL, "G omega_BR")
    ydd = (yp - 2 * y0 + ym) / h**2
    assert_close_to_signal(ydd, E + D @ u, 1e-4, "y_ddot", scale=np.linalg.norm(E + D @ u))


def _ref_attitude(s_rn, w0, dw0, t, steps=400):
    """sigma_RN(t) for omega_RN_N(t) = w0 + t dw0 (R's kinematics with its rate mapped into R)."""
    h = t / steps if t != 0.0 else 0.0
    s = np.array(s_rn, float)
    if t == 0.0:
        return s

    def f(tt, ss):
        return mrp_G(ss) @ (mrp_to_dcm(ss) @ (w0 + tt * dw0))

    tt = 0.0
    for _ in range(steps):
        k1 = f(tt, s)
        k2 = f(tt + h / 2, s + h / 2 * k1)
        k3 = f(tt + h / 2, s + h / 2 * k2)
        k4 = f(tt + h, s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        tt += h
    return s


def test_measurement_defaults_are_regulation():
    s, w = np.array([0.1, 0.2, 0.3]), np.array([0.01, 0.0, -0.02])
    m = Measurement(sigma_BN=s, omega_BN_B=w, eta=np.zeros(3), eta_dot=np.zeros(3), h_w=np.zeros(3), Omega=np.zeros(3))
    assert m.sigma_BR is s and m.omega_BR_B is w
    for name in ("sigma_RN", "omega_RN_N", "omega_RN_B", "domega_RN_B"):
        np.testing.assert_array_equal(getattr(m, name), np.zeros(3))
    arr = tracking_arrays(m)
    assert len(arr) == 7 and arr[0] is not None
    np.testing.assert_array_equal(arr[0], s)
    with pytest.raises(ValueError):
        tracking_arrays(Measurement(sigma_BN=s, omega_BN_B=w, eta=np.zeros(3), eta_dot=np.zeros(3), h_w=np.zeros(3),
                                    Omega=np.zeros(3), omega_RN_B=np.zeros(2)))
