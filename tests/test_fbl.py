"""Nominal feedback linearisation on y = sigma (control/fbl.py; docs/model.md §3, test T4)."""


import numpy as np
import pytest

from flexsat.attitude import mrp_G, mrp_G_dot
from flexsat.control.allocation import pyramid_axes
from flexsat.control.fbl import NominalModel
from flexsat.dynamics.plant import Plant
from flexsat.params import Piezo, Spacecraft, Wheels

RNG = np.random.default_rng(7)


def _wheels(kind, tau_max=1e6):
    if kind == "triad":
        return Wheels(actuator="ideal", tau_max=tau_max)
    return Wheels(axes=pyramid_axes(), I_w=np.full(4, 10.0), actuator="ideal", tau_max=tau_max)


def _random_state(plant, scale=1.0):
    L = plant.layout
    x = np.zeros(L.size)
    x[L.sigma] = scale * RNG.uniform(-0.4, 0.4, 3)
    x[L.omega] = scale * RNG.uniform(-0.05, 0.05, 3)
    x[L.eta] = scale * RNG.uniform(-0.05, 0.05, L.n_modes)
    x[L.eta_dot] = scale * RNG.uniform(-0.05, 0.05, L.n_modes)
    x[L.h_w] = scale * RNG.uniform(-20.0, 20.0, L.n_wheels)
    return x


def _terms(model, plant, x):
    L = plant.layout
    return model.terms(x[L.sigma], x[L.omega], x[L.eta], x[L.eta_dot], x[L.h_w])


def test_nominal_model_matrices():
    """M = J_b - delta^T delta with J_b = J_s - G diag(I_w) G^T; eig(M) of docs/model.md §2.2."""
    sc = Spacecraft()
    m = NominalModel.from_parameters(sc, Wheels(), Piezo())
    J_b = sc.J_s - 10.0 * np.eye(3)
    np.testing.assert_allclose(m.J_b, J_b, atol=1e-13)
    np.testing.assert_allclose(m.M, J_b - sc.modes.delta.T @ sc.modes.delta, atol=1e-12)
    np.testing.assert_allclose(np.linalg.eigvalsh(m.M), [169.6, 251.3, 297.8], atol=0.06)
    np.testing.assert_allclose(m.M_inv @ m.M, np.eye(3), atol=1e-14)
    pyr = NominalModel.from_parameters(sc, _wheels("pyramid"), Piezo())
    G = pyramid_axes()
    np.testing.assert_allclose(pyr.J_b, sc.J_s - 10.0 * G @ G.T, atol=1e-12)


@pytest.mark.parametrize("kind", ["triad", "pyramid"])
def test_E_D_match_the_plant_derivative(kind):
    """E + D u equals d/dt (G(sigma) omega) of the plant (same physics, any torque): 1e-12."""
    sc, wh, pz = Spacecraft(), _wheels(kind), Piezo()
    plant = Plant(sc, wh, pz)
    model = NominalModel.from_parameters(sc, wh, pz)
    L = plant.layout
    Gp = model.allocation.G_pinv
    for _ in range(20):
        x = _random_state(plant)
        T = _terms(model, plant, x)
        u = RNG.normal(scale=3.0, size=3)
        tau = -Gp @ u  # body receives -G tau = u
        xd = plant.derivative(0.0, x, tau)
        sig, w = x[L.sigma], x[L.omega]
        sig_dot = mrp_G(sig) @ w
        np.testing.assert_allclose(xd[L.sigma], sig_dot, atol=1e-15)
        yddot = mrp_G_dot(sig, sig_dot) @ w + mrp_G(sig) @ xd[L.omega]
        np.testing.assert_allclose(T.E + T.D @ u, yddot, rtol=0, atol=1e-12 * max(1.0, np.abs(yddot).max()))
        np.testing.assert_allclose(T.y_dot, sig_dot, atol=1e-16)
        np.testing.assert_allclose(T.D_inv @ T.D, np.eye(3), atol=1e-12)
        s2 = sig @ sig
        assert np.isclose(np.linalg.det(T.D), ((1 + s2) / 4) ** 3 / np.linalg.det(model.M), rtol=1e-12)


@pytest.mark.parametrize("kind", ["triad", "pyramid"])
def test_fbl_exactness_finite_differences(kind):
    """T4: with the nominal plant, ideal actuator, no saturation, no disturbance, y_ddot = v.

    y_ddot at t0 from a 5-point central difference of the RK4 trajectory (h = 0.01 s,
    100 substeps per h, forward and backward in time with the input held): |y_ddot - v| < 1e-8.
    """
    sc, wh, pz = Spacecraft(), _wheels(kind), Piezo()
    plant = Plant(sc, wh, pz)  # the plant's analog piezo loop uses the same K_p as the controller
    model = NominalModel.from_parameters(sc, wh, pz, piezo_on=True)
    L = plant.layout
    h, nsub = 0.01, 100
    for _ in range(4):
        x0 = _random_state(plant)
        T = _terms(model, plant, x0)
        v = RNG.normal(scale=0.02, size=3)
        r = model.control(T, v)
        np.testing.assert_allclose(r.u_c, r.u_c_raw, rtol=0, atol=1e-12)  # realised = raw
        assert np.max(np.abs(r.tau_cmd)) < 1e6  # not saturated
        ys = {}
        for k in (-2, -1, 1, 2):
            xk, nsw = plant.step(0.0, x0, k * h / nsub, nsub, r.tau_cmd)
            assert nsw == 0
            ys[k] = xk[L.sigma]
        y0 = x0[L.sigma]
        yddot = (-ys[2] + 16 * ys[1] - 30 * y0 + 16 * ys[-1] - ys[-2]) / (12 * h * h)
        err = np.max(np.abs(yddot - v))
        assert err < 1e-8, err
        np.testing.assert_allclose(r.v_eff, v, rtol=0, atol=1e-14)


def test_piezo_input_and_switch():
    sc = Spacecraft()
    eta_dot = np.array([0.3, -0.2, 0.1])
    on = NominalModel.from_parameters(sc, Wheels(), Piezo(), piezo_on=True)
    off = NominalModel.from_parameters(sc, Wheels(), Piezo(), piezo_on=False)
    np.testing.assert_allclose(on.piezo_input(eta_dot), 5e-4 * sc.modes.delta_p.T @ eta_dot, atol=1e-16)
    assert np.array_equal(off.piezo_input(eta_dot), np.zeros(3))
    Tz = off.terms(np.zeros(3), np.zeros(3), np.zeros(3), eta_dot, np.zeros(3))
    assert np.array_equal(Tz.u_p, np.zeros(3))
    To = on.terms(np.zeros(3), np.zeros(3), np.zeros(3), eta_dot, np.zeros(3))
    np.testing.assert_allclose(To.u_p, on.piezo_input(eta_dot), atol=0)
    # the piezo reaction delta^T delta_p u_p enters N(x), hence E
    dE = To.E - Tz.E
    expect = mrp_G(np.zeros(3)) @ on.M_inv @ (sc.modes.delta.T @ (sc.modes.delta_p @ To.u_p))
    np.testing.assert_allclose(dE, expect, atol=1e-15)
    clipped = NominalModel.from_parameters(sc, Wheels(), Piezo(k_p=1.0, u_max=0.05))
    assert np.max(np.abs(clipped.piezo_input(eta_dot))) == 0.05


def test_saturation_and_realised_virtual_input():
    """Saturated law: u_c = clip, v_eff = E + D u_c, and the plant's y_ddot equals v_eff (not v)."""
    sc, wh, pz = Spacecraft(), Wheels(actuator="ideal"), Piezo()
    plant = Plant(sc, wh, pz)
    model = NominalModel.from_parameters(sc, wh, pz)
    L = plant.layout
    x = _random_state(plant)
    T = _terms(model, plant, x)
    v = np.array([0.5, -0.4, 0.3])  # needs >> 5 N m
    xi = np.array([0.01, 0.0, -0.02])
    r = model.control(T, v, xi)
    np.testing.assert_allclose(r.u_c_raw, T.D_inv @ (v - xi - T.E), rtol=1e-13)
    np.testing.assert_array_equal(r.u_c, np.clip(r.u_c_raw, -5, 5))
    assert np.any(np.abs(r.u_c_raw) > 5)
    np.testing.assert_array_equal(r.tau_cmd, -r.u_c)
    np.testing.assert_allclose(r.v_eff, T.E + T.D @ r.u_c, atol=1e-15)
    xd = plant.derivative(0.0, x, r.tau_cmd)
    sig, w = x[L.sigma], x[L.omega]
    yddot = mrp_G_dot(sig, mrp_G(sig) @ w) @ w + mrp_G(sig) @ xd[L.omega]
    np.testing.assert_allclose(yddot, r.v_eff, atol=1e-13)


def test_rigid_hub_supported():
    """N = 0 modes: the modal terms vanish, M = J_b."""
    from flexsat.params import FlexModes

    sc = Spacecraft(modes=FlexModes(omega_f=np.zeros(0), zeta=np.zeros(0), delta=np.zeros((0, 3)),
                                    delta_p=np.zeros((0, 3))))
    m = NominalModel.from_parameters(sc, Wheels(), Piezo())
    np.testing.assert_allclose(m.M, sc.J_s - 10 * np.eye(3), atol=1e-13)
    T = m.terms(np.array([0.1, 0.0, 0.0]), np.array([0.01, 0.0, 0.0]), np.zeros(0), np.zeros(0), np.zeros(3))
    assert np.all(np.isfinite(T.E))


@pytest.mark.parametrize("kind", ["triad", "pyramid"])
def test_model_arrays_have_the_plants_numba_type(kind):
    """The arrays the kernels receive are fresh, writable C-contiguous float64 (the plant's type), so
    that a kernel that both call (``piezo_input``, ``matmul``) compiles once; they are copies."""
    import numba

    wheels = _wheels(kind)
    model = NominalModel.from_parameters(Spacecraft(), wheels, Piezo(), piezo_on=True)
    arrays = {f: a for f, a in zip(model.data._fields, model.data) if isinstance(a, np.ndarray)}
    arrays.update(alloc_G=model.allocation.G, alloc_G_pinv=model.allocation.G_pinv)
    for name, a in arrays.items():
        assert numba.typeof(a) == numba.typeof(np.zeros(a.shape)), name
    assert not np.shares_memory(model.allocation.G, np.asarray(wheels.axes))
    assert not np.shares_memory(model.data.G, model.allocation.G)
