"""Cross-check of the rigid hub + reaction-wheel plant against Basilisk (docs/model.md §16).

Both codes integrate the same ODE with classical RK4 at the same fixed step, with the
wheel motor torques held over each step, and switch sigma_BN to its shadow set after
each step; flexsat's absolute wheel momentum h = I_w (Omega + g^T omega) is a linear change
of variables, under which RK4 is covariant, so the two agree to round-off (measured
~2e-15 in sigma and omega, ~3e-13 rad/s in Omega), far below the RK4 truncation error
(checked below). Mapping: flexsat J_s = Basilisk ``IHubPntBc_B`` with ``BalancedWheels``
(the inertia with wheels locked, including I_w g g^T); wheels at B, no friction, no torque
limit; flexsat actuator ``ideal``, piezo off, N = 0 modes or zero coupling.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexsat.dynamics.inputs import InputSchedule
from flexsat.dynamics.integrate import integrate
from flexsat.dynamics.plant import Plant
from flexsat.params import FlexModes, Piezo, Spacecraft, Wheels

pytestmark = pytest.mark.basilisk

J_S = np.array([[350.0, 3.0, 4.0], [3.0, 270.0, 10.0], [4.0, 10.0, 190.0]])
RIGID = FlexModes(omega_f=np.zeros(0), zeta=np.zeros(0), delta=np.zeros((0, 3)), delta_p=np.zeros((0, 3)))
ZERO_COUPLING = FlexModes(delta=np.zeros((3, 3)), delta_p=np.zeros((3, 3)))
TOL = 1e-10  # the brief asks for 1e-8 or better; measured <= 1e-12


def pyramid_axes(beta_deg: float = 54.7356) -> np.ndarray:
    b = np.deg2rad(beta_deg)
    az = np.deg2rad([45.0, 135.0, 225.0, 315.0])
    return np.vstack([np.sin(b) * np.cos(az), np.sin(b) * np.sin(az), np.full(4, np.cos(b))])


def run_basilisk(G, I_w, sigma0, omega0, Omega0, segments, t_final, dt):
    """Basilisk rigid hub + BalancedWheels RWs; ``segments`` = [(t_start, motor torques), ...]."""
    pytest.importorskip("Basilisk")
    from Basilisk.architecture import messaging
    from Basilisk.simulation import reactionWheelStateEffector, spacecraft
    from Basilisk.utilities import SimulationBaseClass, macros, simIncludeRW

    sim = SimulationBaseClass.SimBaseClass()
    proc = sim.CreateNewProcess("dyn")
    proc.addTask(sim.CreateNewTask("task", macros.sec2nano(dt)))
    sc = spacecraft.Spacecraft()
    sc.ModelTag = "hub"
    sc.hub.mHub = 750.0
    sc.hub.r_BcB_B = [[0.0], [0.0], [0.0]]
    sc.hub.IHubPntBc_B = J_S.tolist()
    sc.hub.sigma_BNInit = [[float(v)] for v in sigma0]
    sc.hub.omega_BN_BInit = [[float(v)] for v in omega0]
    factory = simIncludeRW.rwFactory()
    for j in range(G.shape[1]):
        factory.create("custom", [float(v) for v in G[:, j]], Js=float(I_w[j]), Omega=float(Omega0[j] / macros.RPM),
                       useMaxTorque=False, RWModel=messaging.BalancedWheels)
    rw = reactionWheelStateEffector.ReactionWheelStateEffector()
    factory.addToSpacecraft("rw", rw, sc)
    payload = messaging.ArrayMotorTorqueMsgPayload()
    payload.motorTorque = [float(v) for v in segments[0][1]]
    cmd = messaging.ArrayMotorTorqueMsg().write(payload)
    rw.rwMotorCmdInMsg.subscribeTo(cmd)
    sim.AddModelToTask("task", rw, 2)  # higher priority: reads the command before the hub integrates
    sim.AddModelToTask("task", sc, 1)
    rec_sc = sc.scStateOutMsg.recorder()
    rec_rw = rw.rwSpeedOutMsg.recorder()
    sim.AddModelToTask("task", rec_sc)
    sim.AddModelToTask("task", rec_rw)
    sim.InitializeSimulation()
    ends = [s[0] for s in segments[1:]] + [t_final]
    for (_, u), t_end in zip(segments, ends):
        payload = messaging.ArrayMotorTorqueMsgPayload()
        payload.motorTorque = [float(v) for v in u]
        cmd.write(payload, sim.TotalSim.CurrentNanos)
        sim.ConfigureStopTime(macros.sec2nano(t_end))
        sim.ExecuteSimulation()
    n = G.shape[1]
    return (rec_sc.times() * 1e-9, np.array(rec_sc.sigma_BN), np.array(rec_sc.omega_BN_B),
            np.array(rec_rw.wheelSpeeds)[:, :n])


def run_flexsat(modes, G, I_w, sigma0, omega0, Omega0, segments, t_final, dt):
    plant = Plant(Spacecraft(J_s=J_S, modes=modes), Wheels(axes=G, I_w=I_w, actuator="ideal", tau_max=np.inf),
                  Piezo(mode="off"))
    L = plant.layout
    x0 = np.zeros(L.size)
    x0[L.sigma], x0[L.omega] = sigma0, omega0
    x0[L.h_w] = I_w * (G.T @ omega0 + Omega0)
    inputs = InputSchedule.from_arrays([s[0] for s in segments], [s[1] for s in segments])
    return integrate(plant, x0, inputs, t_final, dt=dt, dt_out=dt, method="rk4")


def compare(modes, G, I_w, sigma0, omega0, Omega0, segments, t_final, dt):
    tb, sb, wb, Ob = run_basilisk(G, I_w, sigma0, omega0, Omega0, segments, t_final, dt)
    tr = run_flexsat(modes, G, I_w, sigma0, omega0, Omega0, segments, t_final, dt)
    assert tb.shape == tr.t.shape and np.max(np.abs(tb - tr.t)) < 1e-9
    errs = dict(sigma=np.max(np.abs(sb - tr.sigma_BN)), omega=np.max(np.abs(wb - tr.omega_BN_B)),
                Omega=np.max(np.abs(Ob - tr.Omega)))
    return errs, tr


def test_torque_free_tumble_with_spinning_wheels():
    """(a) 30 s torque-free tumble through several shadow switches, rigid hub (N = 0)."""
    G, I_w = np.eye(3), np.full(3, 10.0)
    sigma0, omega0, Omega0 = np.array([0.3, -0.4, 0.5]), np.array([0.2, -0.3, 0.25]), np.array([30.0, -20.0, 10.0])
    dt, T = 0.02, 30.0
    errs, tr = compare(RIGID, G, I_w, sigma0, omega0, Omega0, [(0.0, np.zeros(3))], T, dt)
    assert tr.n_switches >= 2
    assert all(v < TOL for v in errs.values()), errs
    # the agreement is far below RK4's own truncation error: the two codes take the same steps
    fine = run_flexsat(RIGID, G, I_w, sigma0, omega0, Omega0, [(0.0, np.zeros(3))], T, dt / 4)
    assert np.max(np.abs(fine.omega_BN_B[::4] - tr.omega_BN_B)) > 100 * errs["omega"]


def test_commanded_wheel_torques():
    """(b) piecewise-constant ArrayMotorTorqueMsg commands; flexsat with 3 modes of zero coupling."""
    G, I_w = np.eye(3), np.array([10.0, 8.0, 12.0])
    segments = [(0.0, np.array([0.0, 0.0, 0.0])), (5.0, np.array([0.2, -0.1, 0.3])),
                (12.0, np.array([-0.4, 0.25, 0.05])), (21.0, np.array([1.0, 0.5, -0.8]))]
    errs, tr = compare(ZERO_COUPLING, G, I_w, np.array([0.1, -0.2, 0.3]), np.array([0.02, -0.01, 0.03]),
                       np.array([5.0, -3.0, 8.0]), segments, 30.0, 0.01)
    assert np.max(np.abs(tr.Omega[-1] - tr.Omega[0])) > 0.5
    assert all(v < TOL for v in errs.values()), errs


def test_four_wheel_pyramid():
    """(c) 4 wheels in a pyramid, commanded torques, rigid hub."""
    G, I_w = pyramid_axes(), np.full(4, 5.0)
    segments = [(0.0, np.array([0.1, -0.2, 0.3, -0.1])), (10.0, np.array([-0.3, 0.1, 0.0, 0.2]))]
    errs, tr = compare(RIGID, G, I_w, np.array([0.0, 0.1, -0.1]), np.array([0.01, 0.05, -0.02]),
                       np.array([10.0, -10.0, 5.0, 0.0]), segments, 20.0, 0.01)
    assert all(v < TOL for v in errs.values()), errs
