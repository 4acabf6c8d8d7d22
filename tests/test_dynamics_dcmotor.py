"""DC-motor actuator (docs/model.md §2.3), faults at the motor-torque level (docs/model.md §2.5), command limit."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flexsat.dynamics.inputs import InputSchedule
from flexsat.dynamics.integrate import integrate
from flexsat.dynamics.plant import Plant
from flexsat.params import Faults, FlexModes, InitialState, Piezo, Spacecraft, Wheels


def rk4_augmented(f, t0, z0, dt, n):
    z, t = z0.copy(), t0
    for _ in range(n):
        k1 = f(t, z)
        k2 = f(t + dt / 2, z + dt / 2 * k1)
        k3 = f(t + dt / 2, z + dt / 2 * k2)
        k4 = f(t + dt, z + dt * k3)
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
    return z


def _power_balance_residual(dt):
    """Relative residual of the energy balance over a 3 s run at RK4 step ``dt``."""
    wheels = Wheels(actuator="dc_motor", K_b=0.2, K_m=0.2, b=0.02, b_hat=0.01)
    plant = Plant(Spacecraft(), wheels, Piezo(mode="strain_rate"))
    L = plant.layout
    x0 = plant.initial_state(InitialState(omega_BN_B=np.array([0.02, -0.01, 0.03]), eta=np.array([0.1, 0.0, -0.1]),
                                          Omega=np.array([100.0, -60.0, 10.0])))
    c_diag, delta_p = plant.model.c_diag, plant.model.delta_p
    segments = [  # (t0, t1, tau_cmd, up_ext, L_ext)
        (0.0, 1.0, np.array([-5.0, 5.0, 2.0]), np.array([0.01, 0.0, 0.0]), np.array([0.1, 0.0, -0.1])),
        (1.0, 2.0, np.array([3.0, -1.0, -4.0]), np.zeros(3), np.zeros(3)),
        (2.0, 3.0, np.array([0.5, 0.2, 5.0]), np.array([0.0, -0.02, 0.01]), np.array([0.0, 0.3, 0.0])),
    ]
    z = np.concatenate([x0, np.zeros(6)])
    n = L.size
    saturated = False
    for t0, t1, tau, up_ext, L_ext in segments:

        def f(t, z, tau=tau, up_ext=up_ext, L_ext=L_ext):
            nonlocal saturated
            x = z[:n]
            e = plant.motor_voltage(x, tau)
            saturated |= bool(np.any(np.abs(e) >= wheels.e_max))
            i, Om, psi = x[L.i_a], plant.wheel_speed(x), x[L.eta_dot]
            up = plant.piezo_input(x, up_ext)
            powers = [
                e @ i, x[L.omega] @ L_ext, wheels.R_a * i @ i, wheels.b * Om @ Om, psi @ (c_diag * psi),
                psi @ (delta_p @ up),
            ]
            return np.concatenate([plant.derivative(t, x, tau, up_ext, L_ext), powers])

        z = rk4_augmented(f, t0, z, dt, int(round((t1 - t0) / dt)))
    x1 = z[:n]
    W_in, W_ext, W_R, W_b, W_C, W_p = z[n:]

    def stored(x):
        return plant.kinetic_energy(x) + plant.potential_energy(x) + plant.magnetic_energy(x)

    dE = stored(x1) - stored(x0)
    assert saturated
    assert min(abs(W_in), W_R, W_b, W_C, abs(W_p), abs(W_ext)) > 1e-4  # every term really participates
    balance = W_in + W_ext - (dE + W_R + W_b + W_C + W_p)
    return abs(balance) / max(abs(W_in), abs(dE), W_R)


def test_power_balance():
    """int sum e_i i_i + int omega.L = Delta(T + V + 1/2 L_a |i|^2) + int (R |i|^2 + b |Omega|^2
    + eta_dot^T C eta_dot + eta_dot^T delta_p u_p), with K_b = K_m, voltage saturation active,
    modal damping and the piezo loop on. The work integrals ride along in the same RK4, so the
    residual is pure integration error: measured 5.9e-7 at dt = 1 ms and 3.4e-8 at 0.5 ms
    (4th order; the fast current pole -300 1/s after each command step dominates it)."""
    r1 = _power_balance_residual(1e-3)
    r2 = _power_balance_residual(5e-4)
    assert r1 < 3e-6
    assert r2 < r1 / 10.0


def _plant(**kw):
    wheels = Wheels(**{"actuator": "dc_motor", **kw})
    return Plant(Spacecraft(), wheels, Piezo(mode="off"))


def test_current_loop_tracks_torque_command():
    """After a few tau_c, the net wheel torque equals the command (b_hat = b compensates friction)."""
    plant = _plant()
    x0 = plant.initial_state(InitialState(Omega=np.array([10.0, -5.0, 0.0])))
    tau = np.array([1.0, -2.0, 0.5])
    x, _ = plant.step(0.0, x0, 1e-3, 200, tau)
    tw = plant.wheel_torque(0.2, x, tau)
    assert np.max(np.abs(tw - tau)) < 1e-6
    # with a friction-estimate error the residual is (b_hat - b) Omega
    plant2 = _plant(b_hat=0.0)
    x, _ = plant2.step(0.0, plant2.initial_state(InitialState(Omega=np.array([10.0, -5.0, 0.0]))), 1e-3, 200, tau)
    Om = plant2.wheel_speed(x)
    assert np.allclose(plant2.wheel_torque(0.2, x, tau), tau - plant2.wheels.b * Om, rtol=0, atol=1e-6)


def test_small_inductance_limit_is_ideal():
    """L_a, tau_c -> 0 without saturation: the dc_motor trajectory tends to the ideal one (docs/model.md §2.3)."""
    init = InitialState(omega_BN_B=np.array([0.01, 0.02, -0.01]), Omega=np.array([3.0, 1.0, -2.0]))
    inp = InputSchedule.from_arrays([0.0, 2.0], [[0.5, -0.3, 0.2], [-0.2, 0.4, 0.1]])
    ideal_p = Plant(Spacecraft(), Wheels(actuator="ideal"), Piezo(mode="off"))
    ref = integrate(ideal_p, ideal_p.initial_state(init), inp, 5.0, dt=1e-3, dt_out=1.0)
    errs = []
    for scale in (1.0, 0.1):
        p = _plant(L_a=5e-3 * scale, tau_c=0.01 * scale)
        tr = integrate(p, p.initial_state(init), inp, 5.0, dt=1e-3 * scale, dt_out=1.0)
        errs.append(np.max(np.abs(tr.omega_BN_B - ref.omega_BN_B)))
    assert errs[1] < 0.2 * errs[0]  # first order in the lag
    assert errs[1] < 1e-6


def test_voltage_saturation_limits_torque():
    """At high wheel speed the back-EMF eats the voltage: |e| <= e_max and the current stays below
    (e_max - K_b |Omega|) / R_a."""
    plant = _plant()
    x0 = plant.initial_state(InitialState(Omega=np.array([120.0, 0.0, 0.0])))
    tau = np.array([5.0, 5.0, 0.0])
    x, _ = plant.step(0.0, x0, 1e-3, 300, tau)
    e = plant.motor_voltage(x, tau)
    assert e[0] == pytest.approx(plant.wheels.e_max) and e[1] < plant.wheels.e_max
    i = x[plant.layout.i_a]
    Om = plant.wheel_speed(x)
    assert i[0] < (plant.wheels.e_max - plant.wheels.K_b * Om[0]) / plant.wheels.R_a + 1e-3  # (lags a little)
    assert plant.wheel_torque(0.3, x, tau)[0] < 0.5 * tau[0]
    assert plant.wheel_torque(0.3, x, tau)[1] == pytest.approx(tau[1], abs=1e-4)


@pytest.mark.parametrize("actuator", ["ideal", "dc_motor"])
def test_faults_at_motor_torque_level(actuator):
    """u = E_f u_c + u_bar on the body after the onset, none before (docs/model.md §2.5, aligned wheels).

    dc_motor: tau_m = e_f K_m i - u_bar with i -> (tau_c + b_hat Omega)/K_m, so the body gets
    E_f u_c + u_bar + (1 - e_f) b Omega (the spec's "approximately")."""
    eff, bias = np.array([0.6, 0.5, 0.4]), np.array([0.05, -0.05, 0.05])
    plant = Plant(Spacecraft(), Wheels(actuator=actuator), Piezo(mode="off"), Faults(eff, bias, 1.0))
    x = plant.initial_state(InitialState(Omega=np.array([2.0, -1.0, 0.5])))
    tau = np.array([1.0, -2.0, 3.0])  # wheel motor torques; body command u_c = -G tau
    u_c = -plant.G @ tau
    x, _ = plant.step(0.0, x, 1e-3, 500, tau)
    u_before = -plant.G @ plant.wheel_torque(0.5, x, tau)
    x, _ = plant.step(0.5, x, 1e-3, 1000, tau)
    u_after = -plant.G @ plant.wheel_torque(1.5, x, tau)
    tol = 1e-12 if actuator == "ideal" else 1e-5  # dc: current-loop lag behind the b_hat Omega ramp
    assert np.allclose(u_before, u_c, rtol=0, atol=tol)
    expected = eff * u_c + bias
    if actuator == "dc_motor":  # the loop's friction feed-forward b_hat Omega is scaled by e_f as well
        expected = expected + (1.0 - eff) * plant.wheels.b * plant.wheel_speed(x)
        assert np.max(np.abs(expected - (eff * u_c + bias))) > 1e-4  # (a visible correction)
    assert np.allclose(u_after, expected, rtol=0, atol=tol)


@pytest.mark.parametrize("actuator", ["ideal", "dc_motor"])
def test_command_limit(actuator):
    p = Plant(Spacecraft(), Wheels(actuator=actuator, tau_max=2.0), Piezo(mode="off"))
    q = Plant(Spacecraft(), Wheels(actuator=actuator, tau_max=np.inf), Piezo(mode="off"))
    x = p.initial_state(InitialState())
    big, clipped = np.array([7.0, -3.0, 1.0]), np.array([2.0, -2.0, 1.0])
    a, _ = p.step(0.0, x, 1e-3, 100, big)
    b, _ = q.step(0.0, x, 1e-3, 100, clipped)
    c, _ = q.step(0.0, x, 1e-3, 100, big)
    assert np.array_equal(a, b) and not np.allclose(a, c)


def test_rigid_dc_motor_n0():
    rigid = FlexModes(omega_f=np.zeros(0), zeta=np.zeros(0), delta=np.zeros((0, 3)), delta_p=np.zeros((0, 3)))
    p = Plant(Spacecraft(modes=rigid), Wheels(actuator="dc_motor"))
    x0 = p.initial_state(replace(InitialState(), eta=np.zeros(0), eta_dot=np.zeros(0)))
    tr = integrate(p, x0, InputSchedule.constant(3, [0.2, 0.1, -0.1]), 2.0, dt=1e-3, dt_out=0.5)
    assert tr.i_a.shape == (5, 3) and np.all(np.isfinite(tr.x))
    # the current rises with time constant 1/(R/L + 1/tau_c) = 1/300 s, so h = tau (t - 1/300)
    assert np.allclose(tr.h_w[-1], np.array([0.2, 0.1, -0.1]) * (2.0 - 1.0 / 300.0), rtol=1e-4, atol=0)
