"""Step-size independence: RK4 is 4th order on ZOH segments, and agrees with solve_ivp.

Measured (this problem, 20 s): ideal error(dt) = 1.6e-7, 9.3e-9, 5.4e-10 at dt = 40, 20, 10 ms
(ratio 16.8, 17.4); dc_motor 2.3e-10, 1.4e-11 at 8, 4 ms (ratio 16.1). RK4 (fine) vs LSODA
(rtol 1e-12) differ by ~4e-11 (ideal) and ~8e-12 (dc_motor).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flexsat.attitude import mrp_to_dcm
from flexsat.dynamics.inputs import InputSchedule
from flexsat.dynamics.integrate import output_times, propagate
from flexsat.params import Scenario


def case(actuator: str) -> Scenario:
    scn = Scenario()
    init = replace(scn.initial, omega_BN_B=np.array([0.05, -0.04, 0.03]), Omega=np.array([5.0, -3.0, 2.0]),
                   eta=np.array([0.05, -0.02, 0.01]))
    return replace(scn, initial=init, wheels=replace(scn.wheels, actuator=actuator))


INPUTS = InputSchedule.from_arrays(
    [0, 4, 10, 15], [[0.5, -0.2, 0.1], [-0.5, 0.4, 0.2], [0.1, 0.1, -0.3], [0, 0, 1]],
    up=[[0.01, 0.02, -0.01], [0, 0, 0], [-0.02, 0.01, 0], [0, 0, 0]],
)


@pytest.mark.parametrize("actuator, dts", [("ideal", (0.04, 0.02, 0.005)), ("dc_motor", (0.008, 0.004, 0.001))])
def test_rk4_fourth_order(actuator, dts):
    scn = case(actuator)
    X = [propagate(scn, INPUTS, dt=dt, dt_out=1.0, t_final=20.0, method="rk4").x for dt in dts]
    e1 = np.max(np.abs(X[0] - X[2]))
    e2 = np.max(np.abs(X[1] - X[2]))
    # e1 / e2 = (1 - r^4) / (1/16 - r^4) with r = dt_ref/dt_coarse: 16.1 (dc) to 17.1 (ideal)
    assert 14.0 < e1 / e2 < 19.0
    assert e2 < 1e-8  # and the values themselves are accurate


@pytest.mark.parametrize("actuator, dt, ivp_method, tol",
                         [("ideal", 5e-3, "LSODA", 1e-9), ("ideal", 5e-3, "DOP853", 1e-9),
                          ("dc_motor", 1e-3, "LSODA", 1e-9)])
def test_rk4_agrees_with_solve_ivp(actuator, dt, ivp_method, tol):
    """DOP853 is explicit: on dc_motor (current pole at -300 1/s) it sits at its stability limit and
    its current error is ~1e-6 A, so the dc_motor comparison uses LSODA."""
    scn = case(actuator)
    a = propagate(scn, INPUTS, dt=dt, dt_out=0.5, t_final=20.0, method="rk4")
    b = propagate(scn, INPUTS, dt_out=0.5, t_final=20.0, method="solve_ivp", ivp_method=ivp_method,
                  rtol=1e-12, atol=1e-14)
    assert b.success and b.method == f"solve_ivp/{ivp_method}"
    assert np.array_equal(a.t, b.t)
    assert np.max(np.abs(a.x - b.x)) < tol


def test_zoh_segments_off_grid_are_hit_exactly():
    """An input change between two RK4 grid points is honoured: results with the change at
    t = 2.0 and t = 2.0 + 0.3 dt differ at first order in the shift, and the propagator's
    shortened steps keep 4th-order accuracy against a fine reference."""
    scn = case("ideal")
    dt = 0.01
    inp = InputSchedule.from_arrays([0.0, 2.003], [[0.0, 0.0, 0.0], [1.0, -1.0, 0.5]])
    coarse = propagate(scn, inp, dt=dt, dt_out=1.0, t_final=5.0)
    fine = propagate(scn, inp, dt=dt / 8, dt_out=1.0, t_final=5.0)
    assert np.max(np.abs(coarse.x - fine.x)) < 1e-9
    inp2 = InputSchedule.from_arrays([0.0, 2.0], [[0.0, 0.0, 0.0], [1.0, -1.0, 0.5]])
    other = propagate(scn, inp2, dt=dt, dt_out=1.0, t_final=5.0)
    assert np.max(np.abs(other.h_w[-1] - coarse.h_w[-1])) == pytest.approx(0.003, rel=1e-6)


def test_output_grid_and_t_final():
    assert np.allclose(output_times(1.0, 0.3), [0, 0.3, 0.6, 0.9, 1.0])
    assert np.allclose(output_times(1.0, 0.1), np.linspace(0, 1, 11)) and output_times(1.0, 0.1)[-1] == 1.0
    tr = propagate(case("ideal"), INPUTS, dt=0.01, dt_out=0.25, t_final=2.1)
    assert tr.t[-1] == 2.1 and tr.n_samples == 10


def test_solve_ivp_and_rk4_dcm_agree_through_switches():
    scn = case("ideal")
    scn = replace(scn, initial=replace(scn.initial, omega_BN_B=np.array([0.4, -0.2, 0.1])))
    a = propagate(scn, INPUTS, dt=5e-3, dt_out=0.5, t_final=20.0)
    b = propagate(scn, INPUTS, dt_out=0.5, t_final=20.0, method="solve_ivp", rtol=1e-12, atol=1e-14)
    assert a.n_switches >= 1 and b.n_switches == a.n_switches
    Ca = np.array([mrp_to_dcm(s) for s in a.sigma_BN])
    Cb = np.array([mrp_to_dcm(s) for s in b.sigma_BN])
    assert np.max(np.abs(Ca - Cb)) < 1e-8


def test_solve_ivp_shadow_switch_before_the_first_output_of_a_segment():
    """One-second input rows with outputs every 5 s: the shadow switch fires in a segment before its first output
    time, where SciPy returns ``sol.t`` as an empty list (``propagate --method solve_ivp`` crashed there with an
    AttributeError). The run completes, switches as RK4 does and agrees with it."""
    scn = case("ideal")
    scn = replace(scn, initial=replace(scn.initial, omega_BN_B=np.array([0.4, -0.2, 0.1])))
    rng = np.random.default_rng(3)
    inp = InputSchedule.from_arrays(np.arange(20.0), rng.uniform(-0.3, 0.3, (20, 3)))
    a = propagate(scn, inp, dt=5e-3, dt_out=5.0, t_final=20.0)
    b = propagate(scn, inp, dt_out=5.0, t_final=20.0, method="solve_ivp", rtol=1e-12, atol=1e-14)
    assert b.success and a.n_switches >= 1 and b.n_switches == a.n_switches
    assert np.array_equal(a.t, b.t) and b.n_samples == 5
    Ca = np.array([mrp_to_dcm(s) for s in a.sigma_BN])
    Cb = np.array([mrp_to_dcm(s) for s in b.sigma_BN])
    assert np.max(np.abs(Ca - Cb)) < 1e-8 and np.max(np.abs(a.h_w - b.h_w)) < 1e-8


def _env_plant():
    """A tumbling rigid spacecraft with every orbit-dependent torque on: gravity gradient, a tilted dipole field
    turning with the Earth, a residual dipole; a Keplerian orbit (e = 0.02)."""
    import math

    from flexsat.dynamics.plant import Plant
    from flexsat.params import Environment, FlexModes, InitialState, OrbitParams, Spacecraft, Wheels

    J = np.array([[350.0, 3.0, 4.0], [3.0, 270.0, 10.0], [4.0, 10.0, 190.0]])
    rigid = FlexModes(omega_f=np.zeros(0), zeta=np.zeros(0), delta=np.zeros((0, 3)), delta_p=np.zeros((0, 3)))
    G = np.column_stack([[0.6, 0.0, 0.8], [0.0, 1.0, 0.0], [-0.8, 0.0, 0.6]])
    wh = Wheels(axes=G, I_w=np.full(3, 0.1), actuator="ideal", tau_max=math.inf, b=0.0)
    env = Environment(gravity_gradient=True, magnetic_field="tilted_dipole", residual_dipole=np.array([2.0, -3.0, 1.0]),
                      orbit=OrbitParams(kind="keplerian", a=6878137.0, e=0.02, i_deg=97.4, raan_deg=30.0,
                                        argp_deg=40.0, f0_deg=10.0))
    plant = Plant(Spacecraft(J_s=J, modes=rigid), wh, environment=env)
    ini = InitialState(attitude_kind="mrp", attitude=np.array([0.1, -0.2, 0.3]), omega_BN_B=np.array([2e-3, -3e-3, 1e-3]),
                       eta=np.zeros(0), eta_dot=np.zeros(0), Omega=np.array([20.0, -10.0, 5.0]), i_a=np.zeros(3))
    return plant, plant.initial_state(ini)


def test_rk4_fourth_order_with_the_environment():
    """RK4 keeps its fourth order with the orbit-dependent torques on (gravity gradient, field, residual dipole and a
    magnetorquer dipole from the input table), the orbit and field evaluated at every stage: the attitude error
    against a 0.125 s reference after 2000 s falls 16-fold per halving of the step (measured: 2.7e-8, 1.7e-9,
    1.0e-10 rad at 4, 2, 1 s; ratios 16.3, 16.2). A plant that holds the orbit position and field over each step
    (flexsat before) is first order: ratios 2.1, 2.1 (2.9e-3 rad at 4 s, without the magnetorquer dipole)."""
    from flexsat.dynamics.integrate import integrate

    plant, x0 = _env_plant()
    inp = InputSchedule.from_arrays([0.0, 1000.0], np.zeros((2, 3)), mtb=[[10.0, -20.0, 5.0], [-15.0, 0.0, 25.0]])
    runs = [integrate(plant, x0, inp, 2000.0, dt=dt, dt_out=500.0) for dt in (4.0, 2.0, 1.0, 0.125)]
    ref = runs[-1]
    assert np.max(np.abs(ref.ledger_N[-1])) > 0.1  # the environment's impulse is large, not a rounding residue

    def angle(tr):
        C = mrp_to_dcm(tr.sigma_BN[-1]) @ mrp_to_dcm(ref.sigma_BN[-1]).T
        return 0.5 * float(np.linalg.norm([C[1, 2] - C[2, 1], C[2, 0] - C[0, 2], C[0, 1] - C[1, 0]]))

    e = [angle(tr) for tr in runs[:-1]]
    assert 14.0 < e[0] / e[1] < 19.0 and 14.0 < e[1] / e[2] < 19.0
    assert e[2] < 1e-9


def test_solve_ivp_refuses_stribeck_friction():
    """Each wheel's switch to the Coulomb law is decided per RK4 stage (docs/model.md §2.9): solve_ivp would keep
    the initial law, so it refuses, naming the parameter."""
    from flexsat.params import ParameterError

    scn = case("ideal")
    scn = replace(scn, wheels=replace(scn.wheels, friction="stribeck", f_coulomb=0.01, f_static=0.02))
    with pytest.raises(ParameterError, match=r"wheels.friction.*rk4 integrator"):
        propagate(scn, INPUTS, dt_out=1.0, t_final=2.0, method="solve_ivp")
    assert propagate(scn, INPUTS, dt=0.01, dt_out=1.0, t_final=2.0).friction_stribeck.shape == (3, 3)
