"""The compiled plant right-hand side against an independent NumPy transcription of docs/model.md §2.

The reference below solves the *coupled* hub/modal equations (2.2a)-(2.2b) as one
linear system instead of using the kernel's ``M = J_b - delta^T delta``
elimination, takes ``G(sigma)`` and ``C_BN`` from :mod:`flexsat.attitude`, and
implements the actuators of docs/model.md §2.3 / §2.5 literally.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import IDENTITY_RTOL, assert_close_to_signal

from flexsat.attitude import mrp_G, mrp_to_dcm
from flexsat.dynamics import model as K
from flexsat.dynamics.plant import Plant
from flexsat.params import (
    Disturbance,
    Faults,
    FlexModes,
    InitialState,
    ParameterError,
    Piezo,
    Scenario,
    Spacecraft,
    Wheels,
)

RIGID = FlexModes(omega_f=np.zeros(0), zeta=np.zeros(0), delta=np.zeros((0, 3)), delta_p=np.zeros((0, 3)))


def pyramid_axes(beta_deg: float = 54.7356) -> np.ndarray:
    b = np.deg2rad(beta_deg)
    az = np.deg2rad([45.0, 135.0, 225.0, 315.0])
    return np.vstack([np.sin(b) * np.cos(az), np.sin(b) * np.sin(az), np.full(4, np.cos(b))])


def reference_rhs(plant: Plant, t, x, tau_cmd, up_ext, L_ext):
    """Literal docs/model.md §2.2-§2.6 right-hand side (coupled solve, no elimination)."""
    sc, wh, fl, dist = plant.spacecraft, plant.wheels, plant.faults, plant.disturbance_params
    L = plant.layout
    N, n = L.n_modes, L.n_wheels
    G = np.asarray(wh.axes, float)
    Iw = np.asarray(wh.I_w, float)
    J_b = np.asarray(sc.J_s) - G @ np.diag(Iw) @ G.T
    delta = np.asarray(sc.modes.delta, float).reshape(N, 3)
    delta_p = np.asarray(sc.modes.delta_p, float).reshape(N, 3)
    C = np.diag(2 * np.asarray(sc.modes.zeta) * np.asarray(sc.modes.omega_f)).reshape(N, N)
    Kst = np.diag(np.asarray(sc.modes.omega_f) ** 2).reshape(N, N)
    sigma, w = x[0:3], x[3:6]
    eta, psi, h = x[L.eta], x[L.eta_dot], x[L.h_w]
    Om = h / Iw - G.T @ w
    tc = np.clip(tau_cmd, -wh.tau_max, wh.tau_max)
    faulted = t >= fl.onset
    E = np.asarray(fl.effectiveness) if faulted else np.ones(n)
    ub = np.asarray(fl.bias) if faulted else np.zeros(n)
    xd = np.zeros_like(x)
    if L.dc_motor:
        i = x[L.i_a]
        ic = (tc + wh.b_hat * Om) / wh.K_m
        e = np.clip(wh.R_a * ic + wh.K_b * Om + (wh.L_a / wh.tau_c) * (ic - i), -wh.e_max, wh.e_max)
        xd[L.i_a] = (e - wh.R_a * i - wh.K_b * Om) / wh.L_a
        tau_w = E * wh.K_m * i - ub - wh.b * Om
    else:
        tau_w = E * tc - ub
    Kp = {"strain_rate": lambda: plant.piezo.k_p * delta_p.T, "paper_literal": lambda: plant.piezo.P_gain * delta.T,
          "off": lambda: np.zeros((3, N))}[plant.piezo.mode]()
    up = np.clip(up_ext + Kp @ psi, -plant.piezo.u_max, plant.piezo.u_max)
    if dist.kind == "eq78":
        a = dist.omega0 * t + dist.phase
        d = dist.amplitude * np.array([np.cos(a) + 1, np.cos(a) + np.sin(a), np.sin(a) + 1])
    elif dist.kind == "constant":
        d = np.asarray(dist.constant, float)
    else:
        d = np.zeros(3)
    d = d + L_ext
    H = J_b @ w + delta.T @ psi + G @ h
    A = np.block([[J_b, delta.T], [delta, np.eye(N)]])
    rhs = np.concatenate([d - np.cross(w, H) - G @ tau_w, -C @ psi - Kst @ eta - delta_p @ up])
    sol = np.linalg.solve(A, rhs)
    xd[0:3] = mrp_G(sigma) @ w
    xd[3:6] = sol[:3]
    xd[L.eta] = psi
    xd[L.eta_dot] = sol[3:]
    xd[L.h_w] = tau_w
    xd[L.ledger] = mrp_to_dcm(sigma).T @ d
    return xd


CASES = [
    dict(actuator="ideal", modes=None, axes=None, piezo="strain_rate", dist="eq78", onset=0.0),
    dict(actuator="dc_motor", modes=None, axes=None, piezo="strain_rate", dist="eq78", onset=0.0),
    dict(actuator="dc_motor", modes=None, axes=None, piezo="paper_literal", dist="constant", onset=5.0),
    dict(actuator="ideal", modes=RIGID, axes=None, piezo="off", dist="none", onset=0.0),
    dict(actuator="dc_motor", modes=RIGID, axes="pyramid", piezo="off", dist="eq78", onset=0.0),
    dict(actuator="ideal", modes="bench4", axes="pyramid", piezo="strain_rate", dist="none", onset=0.0),
]


def make_plant(actuator, modes, axes, piezo, dist, onset):
    if modes is None:
        modes = FlexModes()
    elif modes == "bench4":
        from flexsat.params import DELTA_BENCHMARK, OMEGA_F_BENCHMARK, ZETA_BENCHMARK

        modes = FlexModes(omega_f=OMEGA_F_BENCHMARK, zeta=ZETA_BENCHMARK, delta=DELTA_BENCHMARK,
                          delta_p=np.vstack([np.array(FlexModes().delta_p), [[3.0, -2.0, 5.0]]]))
    G = np.eye(3) if axes is None else pyramid_axes()
    n = G.shape[1]
    wheels = Wheels(axes=G, I_w=np.linspace(8.0, 12.0, n), actuator=actuator, tau_max=0.8, e_max=3.0)
    faults = Faults(np.linspace(0.4, 0.9, n), np.linspace(-0.05, 0.05, n), onset)
    disturbance = Disturbance(kind=dist, amplitude=0.3, phase=0.4, constant=np.array([0.1, -0.2, 0.05]))
    return Plant(Spacecraft(modes=modes), wheels, Piezo(mode=piezo, u_max=0.5), faults, disturbance)


@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(str(v if not isinstance(v, FlexModes) else "N0")
                                                              for v in c.values()))
def test_derivative_matches_reference(case):
    rng = np.random.default_rng(7)
    plant = make_plant(**case)
    n = plant.layout.size
    worst = 0.0
    for trial in range(20):
        x = rng.normal(size=n)
        x[0:3] *= 0.5
        x[3:6] *= 0.1
        x[plant.layout.h_w] *= 50.0
        if plant.layout.dc_motor:
            x[plant.layout.i_a] *= 5.0
        tau = rng.normal(size=plant.n_wheels)  # some beyond tau_max = 0.8 (clipped)
        up = rng.normal(size=3) * 0.3  # piezo saturation at 0.5 is hit sometimes
        L = rng.normal(size=3) * 0.1
        t = rng.uniform(0, 10)
        a = plant.derivative(t, x, tau, up, L)
        b = reference_rhs(plant, t, x, tau, up, L)
        scale = np.maximum(1.0, np.abs(b))
        worst = max(worst, float(np.max(np.abs(a - b) / scale)))
    assert worst < 1e-12


def test_derivative_into_and_rk4_do_not_touch_inputs():
    plant = make_plant(**CASES[1])
    x = np.random.default_rng(1).normal(size=plant.layout.size) * 0.1
    x_copy = x.copy()
    tau = np.array([0.1, 0.2, -0.3])
    xd = np.full_like(x, np.nan)
    K.derivative_into(0.3, x, tau, np.zeros(3), np.zeros(3), np.zeros(K.N_EXT), plant.model, xd)
    assert np.array_equal(xd, K.derivative(0.3, x, tau, np.zeros(3), np.zeros(3), np.zeros(3), plant.model))
    x1, nsw = K.rk4_steps(0.0, x, 1e-3, 10, tau, np.zeros(3), np.zeros(3), np.zeros(3), plant.model)
    assert np.array_equal(x, x_copy)
    x2, _ = plant.step(0.0, x, 1e-3, 10, tau)
    assert np.array_equal(x1, x2) and np.array_equal(x, x_copy)
    x3 = x.copy()
    plant.advance(0.0, x3, 1e-3, 10, tau)
    assert np.array_equal(x1, x3)


def test_rk4_single_step_is_classical_rk4():
    """One kernel step equals a hand-written RK4 step on the reference right-hand side."""
    plant = make_plant(**CASES[1])
    rng = np.random.default_rng(3)
    x = rng.normal(size=plant.layout.size) * 0.1
    tau, up, L = np.array([0.3, -0.1, 0.2]), np.array([0.01, 0.0, -0.02]), np.array([0.01, 0.02, 0.0])
    t, h = 1.25, 2e-3

    def f(t, x):
        return reference_rhs(plant, t, x, tau, up, L)

    k1 = f(t, x)
    k2 = f(t + h / 2, x + h / 2 * k1)
    k3 = f(t + h / 2, x + h / 2 * k2)
    k4 = f(t + h, x + h * k3)
    ref = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    got, nsw = plant.step(t, x, h, 1, tau, up, L)
    assert nsw == 0
    assert np.max(np.abs(got - ref)) < 1e-14 * max(1.0, np.abs(ref).max())


def test_helpers_agree_with_kernel():
    plant = make_plant(**CASES[1])
    rng = np.random.default_rng(5)
    x = rng.normal(size=plant.layout.size) * 0.2
    L = plant.layout
    tau = np.array([0.2, -0.5, 0.1])
    xd = plant.derivative(0.0, x, tau)
    Om = plant.wheel_speed(x)
    # dc_motor after the fault onset (docs/model.md §2.3, §2.5): tau_w = e_f K_m i_a - u_bar - b Omega, independent of the kernel
    w, fl = plant.wheels, plant.faults
    expected = fl.effectiveness * w.K_m * x[L.i_a] - fl.bias - w.b * (x[L.h_w] / plant.I_w - plant.G.T @ x[L.omega])
    # the kernel's loops vs NumPy/BLAS products: identity tier, relative to the signal (at least 1 N m, 1 rad/s)
    assert_close_to_signal(plant.wheel_torque(0.0, x, tau), expected, IDENTITY_RTOL, "tau_w", floor=1.0)
    assert_close_to_signal(xd[L.h_w], expected, IDENTITY_RTOL, "h_w dot", floor=1.0)
    assert_close_to_signal(Om, x[L.h_w] / plant.I_w - plant.G.T @ x[L.omega], IDENTITY_RTOL, "Omega", floor=1.0)
    # nonlinear_term is the hub's N(x): M omega_dot = N - G tau_w + d
    up = plant.piezo_input(x)
    Nx = K.nonlinear_term(x[L.omega], x[L.eta], x[L.eta_dot], x[L.h_w], up, plant.J_b, plant.model.delta,
                          plant.model.delta_p, plant.model.c_diag, plant.model.k_diag, plant.G)
    d = plant.disturbance(0.0)
    assert np.allclose(plant.M @ xd[L.omega], Nx - plant.G @ xd[L.h_w] + d, rtol=0, atol=1e-12)
    e = plant.motor_voltage(x, tau)
    assert np.all(np.abs(e) <= plant.wheels.e_max)
    assert plant.electrical_power(x, tau) == pytest.approx(float(e @ x[L.i_a]), abs=0)


def test_rigid_hub_n0_equals_zero_coupling():
    """N = 0 modes (empty arrays) gives the same rigid motion as N = 3 modes with delta = 0."""
    zero = FlexModes(delta=np.zeros((3, 3)), delta_p=np.zeros((3, 3)))
    w = Wheels(actuator="dc_motor")
    p0 = Plant(Spacecraft(modes=RIGID), w)
    p3 = Plant(Spacecraft(modes=zero), w)
    init0 = InitialState(attitude_kind="mrp", attitude=np.array([0.2, -0.1, 0.3]), omega_BN_B=np.array([0.05, 0.02, -0.03]),
                         eta=np.zeros(0), eta_dot=np.zeros(0), Omega=np.array([3.0, -2.0, 1.0]))
    init3 = InitialState(attitude_kind="mrp", attitude=np.array([0.2, -0.1, 0.3]), omega_BN_B=np.array([0.05, 0.02, -0.03]),
                         eta=np.array([0.1, 0, 0]), Omega=np.array([3.0, -2.0, 1.0]))
    x0, x3 = p0.initial_state(init0), p3.initial_state(init3)
    assert x0.shape == (6 + 3 + 3 + 3,)
    tau = np.array([0.3, -0.2, 0.1])
    a, _ = p0.step(0.0, x0, 1e-3, 2000, tau)
    b, _ = p3.step(0.0, x3, 1e-3, 2000, tau)
    assert np.max(np.abs(a[:6] - b[:6])) < 1e-14
    assert np.max(np.abs(a[6:] - b[p3.layout.h_w.start:])) < 1e-12
    assert abs(b[p3.layout.eta][0]) > 1e-3  # the decoupled mode did move


def test_plant_rejects_inconsistent_sizes():
    with pytest.raises(ParameterError, match="faults.effectiveness"):
        Plant(Spacecraft(), Wheels(axes=pyramid_axes(), I_w=np.full(4, 10.0)), faults=Faults())
    with pytest.raises(ParameterError, match="wheels.I_w"):
        Plant(Spacecraft(), Wheels(axes=pyramid_axes()))
    with pytest.raises(ParameterError, match="wheels.axes"):
        Plant(Spacecraft(), Wheels(axes=np.eye(3)[:, :2], I_w=np.ones(2)))
    with pytest.raises(ParameterError, match="positive definite"):
        Plant(Spacecraft(J_s=np.eye(3) * 20.0), Wheels())
    p = Plant(Spacecraft(), Wheels())
    with pytest.raises(ParameterError, match="initial.Omega"):
        p.initial_state(InitialState(Omega=np.zeros(4)))
    with pytest.raises(ValueError, match="tau_cmd"):
        p.derivative(0.0, np.zeros(p.layout.size), np.zeros(4))


def test_from_scenario_uses_truth_inertia_and_piezo_switch():
    scn = Scenario()
    scn = scn.replace(uncertainty=scn.uncertainty.__class__(inertia_scale=1.3))
    p = Plant.from_scenario(scn)
    assert np.allclose(p.spacecraft.J_s, 1.3 * np.asarray(scn.spacecraft.J_s))
    assert p.piezo.mode == scn.piezo.mode and np.any(p.K_p != 0)
    off = Plant.from_scenario(scn.replace(controller=scn.controller.__class__(piezo=False)))
    assert np.all(off.K_p == 0)


def test_plant_and_validator_share_the_axis_tolerance():
    """A spin axis of norm 1 + AXIS_NORM_TOL / 10 passes both; 1 + 10 AXIS_NORM_TOL fails both."""
    from dataclasses import replace

    from flexsat import params
    from flexsat.config import validate_scenario

    scn = Scenario()
    for factor, ok in ((1.0 + 0.1 * params.AXIS_NORM_TOL, True), (1.0 + 10.0 * params.AXIS_NORM_TOL, False)):
        G = np.array(scn.wheels.axes, dtype=float)
        G[:, 0] *= factor
        s = replace(scn, wheels=replace(scn.wheels, axes=G))
        if ok:
            validate_scenario(s)
            Plant.from_scenario(s)
        else:
            with pytest.raises(ParameterError, match="wheels.axes"):
                validate_scenario(s)
            with pytest.raises(ParameterError, match="wheels.axes"):
                Plant.from_scenario(s)
