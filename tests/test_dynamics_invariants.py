"""Physical invariants of the truth plant (docs/model.md §2.8 T1, T2; §2.1 shadow set; §11 T7).

Tolerances: momentum drift is RK4 truncation error (observed 1e-14 to 3e-12);
the limit 1e-9 is the brief's. Energy drift observed ~1e-12 relative.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flexsat.attitude import mrp_to_dcm
from flexsat.dynamics.inputs import InputSchedule
from flexsat.dynamics.integrate import integrate, propagate
from flexsat.dynamics.plant import Plant
from flexsat.params import Disturbance, Faults, FlexModes, InitialState, Piezo, Scenario, Spacecraft, Wheels

RIGID = FlexModes(omega_f=np.zeros(0), zeta=np.zeros(0), delta=np.zeros((0, 3)), delta_p=np.zeros((0, 3)))


def pyramid_axes(beta_deg: float = 54.7356) -> np.ndarray:
    b = np.deg2rad(beta_deg)
    az = np.deg2rad([45.0, 135.0, 225.0, 315.0])
    return np.vstack([np.sin(b) * np.cos(az), np.sin(b) * np.sin(az), np.full(4, np.cos(b))])


def random_inputs(n_wheels: int, t_final: float, seed: int, n_rows: int = 40, piezo: float = 0.02):
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.sort(rng.uniform(0.0, t_final, n_rows - 1))])
    return InputSchedule.from_arrays(
        t, rng.uniform(-1.0, 1.0, (n_rows, n_wheels)), up=rng.uniform(-piezo, piezo, (n_rows, 3))
    )


def spinning(scn: Scenario, n_wheels: int = 3) -> Scenario:
    init = InitialState(
        attitude_kind="mrp", attitude=np.array([0.2, -0.3, 0.1]), omega_BN_B=np.array([0.01, -0.02, 0.015]),
        eta=np.array([0.05, -0.02, 0.01]), eta_dot=np.array([0.0, 0.01, 0.0]),
        Omega=np.linspace(5.0, -3.0, n_wheels), i_a=np.zeros(n_wheels),
    )
    return replace(scn, initial=init)


def rel_drift(traj) -> float:
    H = traj.H_N
    return float(np.max(np.linalg.norm(H - H[0], axis=1)) / max(1.0, np.linalg.norm(H[0])))


@pytest.mark.parametrize("actuator, dt", [("dc_motor", 1e-3), ("ideal", 1e-2)])
def test_momentum_conserved_under_arbitrary_inputs(actuator, dt):
    """T1 over 100 s: piecewise-constant wheel and piezo inputs (40 random rows, off the dt grid),
    modal damping, piezo strain-rate loop on, faults on, d = 0."""
    scn = spinning(Scenario())
    scn = replace(
        scn, wheels=replace(scn.wheels, actuator=actuator),
        faults=Faults(np.array([0.6, 0.5, 0.4]), np.array([0.05, -0.05, 0.05]), 30.0),
    )
    assert scn.controller.piezo and scn.piezo.mode == "strain_rate"
    assert np.all(np.asarray(scn.spacecraft.modes.zeta) > 0)
    traj = propagate(scn, random_inputs(3, 100.0, seed=1), dt=dt, dt_out=0.5, t_final=100.0)
    assert traj.success and traj.t[-1] == 100.0
    assert np.linalg.norm(traj.H_N[0]) > 50.0  # a non-trivial momentum to conserve
    assert np.max(np.abs(traj.h_w[-1] - traj.h_w[0])) > 1.0  # the inputs did exchange momentum
    assert np.max(np.abs(traj.eta_dot)) > 1e-3  # and the modes moved
    assert np.max(np.abs(traj.ledger_N)) == 0.0
    assert rel_drift(traj) < 1e-9


def test_momentum_conserved_four_wheel_pyramid():
    scn = spinning(Scenario(), n_wheels=4)
    scn = replace(
        scn, wheels=replace(scn.wheels, axes=pyramid_axes(), I_w=np.full(4, 10.0)),
        faults=Faults(np.array([1.0, 0.5, 1.0, 0.7]), np.array([0.0, 0.02, 0.0, -0.01]), 0.0),
    )
    traj = propagate(scn, random_inputs(4, 50.0, seed=2), dt=1e-3, dt_out=0.5, t_final=50.0)
    assert traj.Omega.shape == (101, 4) and traj.i_a.shape == (101, 4)
    assert np.max(np.abs(traj.h_w[-1] - traj.h_w[0])) > 1.0
    assert rel_drift(traj) < 1e-9


def test_momentum_conserved_rigid_hub_n0():
    plant = Plant(Spacecraft(modes=RIGID), Wheels(actuator="ideal"))
    x0 = plant.initial_state(InitialState(omega_BN_B=np.array([0.05, 0.1, -0.02]), eta=np.zeros(0),
                                          eta_dot=np.zeros(0), Omega=np.array([10.0, -5.0, 3.0])))
    traj = integrate(plant, x0, random_inputs(3, 100.0, seed=3), 100.0, dt=1e-2, dt_out=1.0)
    assert traj.eta.shape == (101, 0)
    assert rel_drift(traj) < 1e-9


@pytest.mark.parametrize("modes", ["flex", "rigid"])
def test_energy_conserved_without_damping_friction_inputs(modes):
    """Kinetic + modal potential energy with zeta = 0, piezo off, ideal actuator, zero input."""
    fm = replace(FlexModes(), zeta=np.zeros(3)) if modes == "flex" else RIGID
    plant = Plant(Spacecraft(modes=fm), Wheels(actuator="ideal"), Piezo(mode="off"))
    N = fm.n_modes
    x0 = plant.initial_state(InitialState(
        omega_BN_B=np.array([0.03, -0.05, 0.04]), eta=np.full(N, 0.2), eta_dot=np.linspace(-0.1, 0.1, N),
        Omega=np.array([2.0, -1.0, 0.5])))
    traj = integrate(plant, x0, InputSchedule.zeros(3), 100.0, dt=1e-2, dt_out=0.5)
    E = traj.E_kin + traj.E_pot
    assert np.all(traj.E_mag == 0)
    if N:
        assert np.ptp(traj.E_pot) > 1e-3 * E[0]  # energy really sloshes between forms
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-10
    assert rel_drift(traj) < 1e-9


@pytest.mark.parametrize("actuator, dt", [("dc_motor", 1e-3), ("ideal", 1e-2)])
def test_momentum_ledger_with_eq78_disturbance(actuator, dt):
    """T2: H_N(t) - H_N(0) = int_0^t C_BN^T (d + L) dt, to integration accuracy."""
    scn = spinning(Scenario())
    scn = replace(scn, wheels=replace(scn.wheels, actuator=actuator),
                  disturbance=Disturbance(kind="eq78", amplitude=2.0, omega0=0.0011, phase=0.3))
    inp = random_inputs(3, 100.0, seed=4)
    inp = InputSchedule.from_arrays(inp.t, inp.us, L=np.random.default_rng(9).uniform(-0.5, 0.5, (inp.n_rows, 3)),
                                    up=inp.up)
    traj = propagate(scn, inp, dt=dt, dt_out=1.0, t_final=100.0)
    dH = traj.H_N - traj.H_N[0]
    assert np.linalg.norm(traj.ledger_N[-1]) > 100.0
    resid = np.max(np.linalg.norm(dH - traj.ledger_N, axis=1))
    assert resid < 1e-9 * np.max(np.linalg.norm(traj.ledger_N, axis=1))


@pytest.mark.parametrize("method", ["rk4", "solve_ivp"])
def test_shadow_switching_tumble(method):
    """T7-like: a 0.4 rad/s tumble passes 180 deg many times; |sigma| <= 1, C_BN continuous, H_N conserved."""
    plant = Plant(Spacecraft(), Wheels(actuator="ideal"), Piezo(mode="off"))
    init = InitialState(attitude_kind="euler321_deg", attitude=np.array([170.0, 10.0, -160.0]),
                        omega_BN_B=np.array([0.3, -0.2, 0.2]), Omega=np.array([4.0, 0.0, -2.0]))
    x0 = plant.initial_state(init)
    dt = 1e-2
    traj = integrate(plant, x0, random_inputs(3, 60.0, seed=5, n_rows=5), 60.0, dt=dt, dt_out=dt, method=method)
    assert traj.n_switches >= 3
    s = np.linalg.norm(traj.sigma_BN, axis=1)
    assert np.max(s) <= 1.0 + 1e-12
    C = np.array([mrp_to_dcm(sig) for sig in traj.sigma_BN])
    jump = np.max(np.linalg.norm(np.diff(C, axis=0), axis=(1, 2)))
    wmax = np.max(np.linalg.norm(traj.omega_BN_B, axis=1))
    assert jump < 1.5 * np.sqrt(2) * wmax * dt  # |dC| ~ sqrt(2)|w| dt; a wrong switch jumps by O(1)
    assert np.max(np.abs(np.diff(traj.sigma_BN, axis=0))) > 0.5  # the MRP itself did jump (switched)
    assert rel_drift(traj) < 1e-8
