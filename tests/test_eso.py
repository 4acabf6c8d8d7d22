"""Cascade ESO on the y_dot channel (control/eso.py; docs/model.md §6)."""

from dataclasses import replace

import numpy as np
import pytest

from flexsat.control.eso import (
    DEFAULT_BANDWIDTHS,
    PAPER_BETA,
    CascadeESO,
    bandwidth_gains,
    eso_parameters,
    eso_step,
    fal,
)
from flexsat.params import ControllerConfig, ParameterError

CFG = ControllerConfig()
PAPER = ControllerConfig(beta=np.array(PAPER_BETA))


def test_fal_shape():
    a, d = 0.1, 0.1
    # continuous at |e| = delta, odd, linear inside with slope delta^(alpha - 1)
    assert np.isclose(fal(d * (1 - 1e-12), a, d), fal(d, a, d), rtol=1e-10)
    for e in (0.05, 0.3, 2.0):
        assert fal(-e, a, d) == -fal(e, a, d)
    assert np.isclose(fal(0.05, a, d), 0.05 / d**0.9, rtol=1e-15)
    assert np.isclose(fal(2.0, a, d), 2.0**0.1, rtol=1e-15)
    assert fal(0.0, a, d) == 0.0


def _linearised_step_matrix(eprm):
    """Jacobian of one ESO step (one axis) in the linear fal region, by exact central differences."""
    x0 = np.zeros(12)
    J = np.zeros((4, 4))
    idx = [0, 3, 6, 9]  # axis 0: z1, z2, s1, s2
    h = 1e-6
    for c, i in enumerate(idx):
        xp, xm = x0.copy(), x0.copy()
        xp[i] += h
        xm[i] -= h
        eso_step(xp, np.zeros(3), np.zeros(3), eprm)
        eso_step(xm, np.zeros(3), np.zeros(3), eprm)
        J[:, c] = (xp[idx] - xm[idx]) / (2 * h)
    return J


def test_linear_region_poles_match_spec():
    """docs/model.md §6 (paper gains): beta2 / delta^0.9 = 397; poles -5 +- 19.3j (layer 1), -9.9 and -40.1 (layer 2)."""
    eprm = eso_parameters(PAPER)
    dt = PAPER.dt_c
    Ac = (_linearised_step_matrix(eprm) - np.eye(4)) / dt  # forward Euler: A_d = I + dt A_c
    poles = np.sort_complex(np.linalg.eigvals(Ac))
    expect = np.sort_complex(np.concatenate([np.roots([1, 10, 50 / 0.1**0.9]), np.roots([1, 50, 50 / 0.1**0.9])]))
    np.testing.assert_allclose(poles, expect, rtol=1e-6)
    np.testing.assert_allclose(np.sort(np.abs(expect.imag))[-1], 19.3, atol=0.05)
    np.testing.assert_allclose(np.sort(expect.real)[:2], [-40.1, -9.9], atol=0.05)
    # forward Euler at dt_c is stable, at t_s it is not (docs/model.md §6)
    assert np.max(np.abs(np.linalg.eigvals(np.eye(4) + dt * Ac))) < 1.0
    assert np.max(np.abs(np.linalg.eigvals(np.eye(4) + PAPER.t_s * Ac))) > 1.0


def test_default_gains_are_the_bandwidth_parameterisation():
    """Default beta = bandwidth_gains(1, 30): the linear-region poles of layer 1 are a double -1, of layer 2 a
    double -30 (control/eso.py); forward Euler at dt_c is stable."""
    np.testing.assert_allclose(CFG.beta, bandwidth_gains(*DEFAULT_BANDWIDTHS, CFG.alpha_fal, CFG.delta_fal),
                               rtol=1e-15)
    np.testing.assert_allclose(CFG.beta, [2.0, 0.1**0.9, 60.0, 900 * 0.1**0.9], rtol=1e-15)
    eprm = eso_parameters(CFG)
    Ac = (_linearised_step_matrix(eprm) - np.eye(4)) / CFG.dt_c
    # block-triangular: layer 1 (z1, z2) does not see layer 2
    np.testing.assert_allclose(Ac[0:2, 2:4], 0.0, atol=1e-9)
    for blk, w in ((Ac[0:2, 0:2], 1.0), (Ac[2:4, 2:4], 30.0)):
        np.testing.assert_allclose(np.trace(blk), -2 * w, rtol=1e-7)  # s^2 + 2 w s + w^2
        np.testing.assert_allclose(np.linalg.det(blk), w * w, rtol=1e-7)
    assert np.max(np.abs(np.linalg.eigvals(np.eye(4) + CFG.dt_c * Ac))) < 1.0
    # general bandwidths, other alpha/delta
    b = bandwidth_gains(3.0, 7.0, (0.5, 0.2), (0.05, 0.2))
    np.testing.assert_allclose(b, [6.0, 9 * 0.05**0.5, 14.0, 49 * 0.2**0.8], rtol=1e-15)
    with pytest.raises(ParameterError):
        bandwidth_gains(0.0, 1.0)
    with pytest.raises(ParameterError):
        bandwidth_gains(1.0, 1.0, delta_fal=(0.1, 0.0))


@pytest.mark.parametrize("cfg", [CFG, PAPER], ids=["default", "paper"])
@pytest.mark.parametrize("xi", [np.array([0.02, -0.01, 0.005]), np.array([-0.3, 0.2, 0.0])])
def test_converges_to_constant_disturbance(xi, cfg):
    """Channel y_ddot = v + xi (x_E = y_dot, exact integration with held v): xi_hat -> xi."""
    eso = CascadeESO(cfg)
    dt = CFG.dt_c
    ydot = np.array([0.01, -0.02, 0.0])
    eso.reset(ydot)
    t = 0.0
    for k in range(3000):  # 30 s
        v = 0.05 * np.array([np.sin(0.7 * t), np.cos(0.3 * t), np.sin(1.1 * t + 0.2)])
        eso.update(ydot, v)
        ydot = ydot + dt * (v + xi)  # exact: v held, xi constant
        t += dt
    np.testing.assert_allclose(eso.xi_hat, xi, rtol=0, atol=1e-9)
    assert np.max(np.abs(eso.state[0:3] - ydot)) < 1e-6


def test_no_disturbance_no_estimate():
    eso = CascadeESO(CFG)
    ydot = np.array([0.01, 0.0, -0.01])
    eso.reset(ydot)
    v = np.array([0.001, -0.002, 0.0])
    for _ in range(500):
        eso.update(ydot, v)
        ydot = ydot + CFG.dt_c * v
    assert np.max(np.abs(eso.xi_hat)) < 1e-12


def test_reset_values():
    eso = CascadeESO(CFG)
    eso.reset(np.array([1.0, 2.0, 3.0]), xi0=np.array([0.1, 0.2, 0.3]))
    np.testing.assert_array_equal(eso.state, [1, 2, 3, 0.1, 0.2, 0.3, 1, 2, 3, 0, 0, 0])
    np.testing.assert_array_equal(eso.xi_hat, [0.1, 0.2, 0.3])


def test_parameters_validated():
    with pytest.raises(ParameterError):
        eso_parameters(replace(CFG, delta_fal=np.array([0.1, 0.0])))
    with pytest.raises(ParameterError):
        eso_parameters(replace(CFG, beta=np.array([1.0, 2.0])))
    p = eso_parameters(PAPER)
    np.testing.assert_allclose(p, [0.01, 1.0, 10, 50, 50, 50, 0.1, 0.1, 0.1, 0.1, 0.1**-0.9, 0.1**-0.9], rtol=1e-15)
