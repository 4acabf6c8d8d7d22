"""Cross-checks of the environment, magnetorquers and wheel limits against Basilisk (bsk 2.12).

Open loop: Basilisk integrates a rigid spacecraft (tumbling) on its orbit (point-mass Earth, no SPICE: the
planet sits at the origin of N); flexsat's environment functions are then evaluated on
Basilisk's own recorded orbit and attitude history, so the comparison is of the models, not of two
integrations (Basilisk's field and rod-torque messages of row k + 1 are computed from the state of row k): gravity-gradient torque (``GravityGradientEffector``), centred / tilted dipole field
(``magneticFieldCenteredDipole``, planet frame from a ``SpicePlanetStateMsg``) and the rods' torque
(``MtbEffector``), each within 1e-9 relative to the signal's peak. The wheel speed limit and
friction: one ``BalancedWheels`` wheel on a rigid hub spun up to its limit by a constant command,
against flexsat's plant (ideal actuator, the same RK4 step), within 1e-8 rad/s relative. The wheel
imbalance: three ``JitterSimple`` wheels coasting on a rigid hub, the rate, attitude, wheel speeds and angles
within 1e-12 relative.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexsat.environment.field import dipole_field_series
from flexsat.environment.orbit import Orbit, kepler_E, orbit_from_params
from flexsat.environment.torques import gravity_gradient_torque, magnetic_torque
from flexsat.params import FlexModes, OrbitParams, Spacecraft, Wheels

pytestmark = pytest.mark.basilisk

J_S = np.array([[350.0, 3.0, 4.0], [3.0, 270.0, 10.0], [4.0, 10.0, 190.0]])
RIGID = FlexModes(omega_f=np.zeros(0), zeta=np.zeros(0), delta=np.zeros((0, 3)), delta_p=np.zeros((0, 3)))
MU_BSK = 0.3986004415e15  # Basilisk's Earth mu
REL = 1e-9


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def _c_bn(sigma):
    from flexsat.attitude import mrp_to_dcm

    return mrp_to_dcm(np.asarray(sigma, float))


def test_orbit_matches_basilisk_elem2rv():
    pytest.importorskip("Basilisk")
    from Basilisk.utilities import orbitalMotion

    for e, f0 in ((0.0, 10.0), (0.3, 200.0), (0.9, 45.0)):
        p = OrbitParams(kind="keplerian" if e else "circular", mu=MU_BSK, a=7.2e6, e=e, i_deg=51.6, raan_deg=30.0,
                        argp_deg=120.0, f0_deg=f0)
        orb = orbit_from_params(p)
        for t in (0.0, 1234.5, 9000.0):
            M = orb.M0 + orb.n * t
            E = kepler_E(M, e)
            oe = orbitalMotion.ClassicElements()
            oe.a, oe.e, oe.i = p.a, e, math.radians(p.i_deg)
            oe.Omega, oe.omega = math.radians(p.raan_deg), math.radians(p.argp_deg)
            oe.f = orbitalMotion.E2f(E, e) if e else M  # circular: f = M
            r_b, v_b = orbitalMotion.elem2rv(MU_BSK, oe)
            r, v = orb.rv(t)
            assert _rel(r, r_b) < REL and _rel(v, v_b) < REL


def _run_bsk_orbit(t_final, dt, theta, mtb_cmd, rod_axes, m_max, coeffs):
    """Basilisk rigid spacecraft on a LEO orbit with gravity gradient, a dipole field and rods."""
    from Basilisk.architecture import messaging
    from Basilisk.simulation import GravityGradientEffector, MtbEffector, magneticFieldCenteredDipole, spacecraft
    from Basilisk.utilities import SimulationBaseClass, macros, orbitalMotion, simIncludeGravBody

    sim = SimulationBaseClass.SimBaseClass()
    proc = sim.CreateNewProcess("dyn")
    proc.addTask(sim.CreateNewTask("task", macros.sec2nano(dt)))
    sc = spacecraft.Spacecraft()
    sc.ModelTag = "sc"
    sc.hub.mHub = 500.0
    sc.hub.r_BcB_B = [[0.0], [0.0], [0.0]]
    sc.hub.IHubPntBc_B = J_S.tolist()
    oe = orbitalMotion.ClassicElements()
    oe.a, oe.e, oe.i, oe.Omega, oe.omega, oe.f = 6.878137e6, 0.01, math.radians(97.4), 0.3, 0.2, 0.1
    r0, v0 = orbitalMotion.elem2rv(MU_BSK, oe)
    sc.hub.r_CN_NInit = [[v] for v in r0]
    sc.hub.v_CN_NInit = [[v] for v in v0]
    sc.hub.sigma_BNInit = [[0.1], [-0.2], [0.3]]
    sc.hub.omega_BN_BInit = [[0.01], [-0.02], [0.015]]
    grav = simIncludeGravBody.gravBodyFactory()
    earth = grav.createEarth()
    earth.isCentralBody = True
    earth.mu = MU_BSK
    grav.addBodiesTo(sc)
    gg = GravityGradientEffector.GravityGradientEffector()
    gg.ModelTag = "gg"
    gg.addPlanetName(earth.planetName)
    sc.addDynamicEffector(gg)
    mag = magneticFieldCenteredDipole.MagneticFieldCenteredDipole()
    mag.ModelTag = "mag"
    mag.g10, mag.g11, mag.h11 = coeffs
    mag.planetRadius = 6371.2e3
    planet = messaging.SpicePlanetStateMsgPayload()
    planet.J20002Pfix = [[math.cos(theta), math.sin(theta), 0.0], [-math.sin(theta), math.cos(theta), 0.0],
                         [0.0, 0.0, 1.0]]
    planet_msg = messaging.SpicePlanetStateMsg().write(planet)
    mag.planetPosInMsg.subscribeTo(planet_msg)
    mag.addSpacecraftToModel(sc.scStateOutMsg)
    mtb = MtbEffector.MtbEffector()
    mtb.ModelTag = "mtb"
    cfg = messaging.MTBArrayConfigMsgPayload()
    cfg.numMTB = rod_axes.shape[1]
    cfg.GtMatrix_B = [float(v) for v in rod_axes.reshape(-1)]  # row-major 3 x numMTB
    cfg.maxMtbDipoles = [float(v) for v in m_max]
    cfg_msg = messaging.MTBArrayConfigMsg().write(cfg)
    cmd = messaging.MTBCmdMsgPayload()
    cmd.mtbDipoleCmds = [float(v) for v in mtb_cmd]
    cmd_msg = messaging.MTBCmdMsg().write(cmd)
    mtb.mtbCmdInMsg.subscribeTo(cmd_msg)
    mtb.mtbParamsInMsg.subscribeTo(cfg_msg)
    mtb.magInMsg.subscribeTo(mag.envOutMsgs[0])
    sc.addDynamicEffector(mtb)
    sim.AddModelToTask("task", mag, 3)
    sim.AddModelToTask("task", mtb, 2)
    sim.AddModelToTask("task", sc, 1)
    sim.AddModelToTask("task", gg, 0)
    recs = [sc.scStateOutMsg.recorder(), gg.gravityGradientOutMsg.recorder(), mag.envOutMsgs[0].recorder(),
            mtb.mtbOutMsg.recorder()]
    for r in recs:
        sim.AddModelToTask("task", r)
    sim.InitializeSimulation()
    sim.ConfigureStopTime(macros.sec2nano(t_final))
    sim.ExecuteSimulation()
    s, g, m, q = recs
    return (np.array(s.r_BN_N), np.array(s.sigma_BN), np.array(g.gravityGradientTorque_B), np.array(m.magField_N),
            np.array(q.mtbNetTorque_B))


@pytest.fixture(scope="module")
def bsk_orbit():
    pytest.importorskip("Basilisk")
    axes = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.6, 0.8]]).T.copy()
    cmd = np.array([30.0, -80.0, 20.0])  # the second beyond its limit: clipped to -50 by both
    m_max = np.array([50.0, 50.0, 50.0])
    coeffs = (-30926.00e-9, -2318.00e-9, 5817.00e-9)
    theta = 0.7
    # dt = 0.01 s: Basilisk's effectors report their value at the last RK4 stage of a step, not at the recorded
    # state; the difference (0.2 m in position at dt = 1 s) falls as a power of dt, far below 1e-9 here
    out = _run_bsk_orbit(30.0, 0.01, theta, cmd, axes, m_max, coeffs)
    return (out, axes, cmd, m_max, coeffs, theta)


def test_gravity_gradient_torque_matches_basilisk(bsk_orbit):
    (r_N, sigma, T_b, _, _), *_ = bsk_orbit
    mine = np.empty_like(T_b)
    for k in range(r_N.shape[0]):
        r_B = _c_bn(sigma[k]) @ r_N[k]
        mine[k] = gravity_gradient_torque(MU_BSK, J_S, *r_B)
    assert np.max(np.abs(T_b)) > 1e-5  # a real torque, not zeros
    assert _rel(mine[1:], T_b[1:]) < REL


def test_tilted_dipole_field_matches_basilisk(bsk_orbit):
    (r_N, _, _, B_b, _), _, _, _, (g10, g11, h11), theta = bsk_orbit
    mine = dipole_field_series(r_N, np.zeros(r_N.shape[0]), [g11, h11, g10], 6371.2e3, theta, 0.0)
    assert 1e-5 < np.max(np.abs(B_b)) < 1e-4
    assert _rel(mine[:-1], B_b[1:]) < REL  # Basilisk's row k + 1 holds the field of the state of row k


def test_centred_dipole_field_matches_basilisk():
    pytest.importorskip("Basilisk")
    axes = np.eye(3)
    out = _run_bsk_orbit(20.0, 0.01, 0.0, np.zeros(3), axes, np.full(3, 50.0), (-30926.00e-9, 0.0, 0.0))
    r_N, B_b = out[0], out[3]
    mine = dipole_field_series(r_N, np.zeros(r_N.shape[0]), [0.0, 0.0, -30926.00e-9], 6371.2e3, 0.0, 0.0)
    assert _rel(mine[:-1], B_b[1:]) < REL


def test_magnetorquer_torque_matches_basilisk_mtb_effector(bsk_orbit):
    (r_N, sigma, _, _, T_b), axes, cmd, m_max, (g10, g11, h11), theta = bsk_orbit
    m_B = axes @ np.clip(cmd, -m_max, m_max)
    B_N = dipole_field_series(r_N, np.zeros(r_N.shape[0]), [g11, h11, g10], 6371.2e3, theta, 0.0)
    # Basilisk's message chain: the rod torque of row k + 1 uses the attitude of row k and the field message of
    # row k, itself computed from the position of row k - 1
    mine = np.array([magnetic_torque(*m_B, *(_c_bn(sigma[k]) @ B_N[k - 1])) for k in range(1, r_N.shape[0] - 1)])
    assert np.max(np.abs(T_b)) > 1e-4
    assert _rel(mine, T_b[2:]) < REL


# ------------------------------------------------------------------ wheel speed limit and friction


def _bsk_spinup(Js, u, Omega_max, fC, fS, beta, cV, w_lc, t_final, dt):
    from Basilisk.architecture import messaging
    from Basilisk.simulation import reactionWheelStateEffector, spacecraft
    from Basilisk.utilities import SimulationBaseClass, macros, simIncludeRW

    sim = SimulationBaseClass.SimBaseClass()
    proc = sim.CreateNewProcess("dyn")
    proc.addTask(sim.CreateNewTask("task", macros.sec2nano(dt)))
    sc = spacecraft.Spacecraft()
    sc.hub.mHub = 500.0
    sc.hub.r_BcB_B = [[0.0], [0.0], [0.0]]
    sc.hub.IHubPntBc_B = J_S.tolist()
    factory = simIncludeRW.rwFactory()
    g = np.array([0.6, 0.0, 0.8])
    RW = factory.create("custom", g.tolist(), Js=Js, Omega=0.0, useMaxTorque=False, RWModel=messaging.BalancedWheels)
    RW.Omega_max = Omega_max
    RW.fCoulomb, RW.fStatic, RW.betaStatic, RW.cViscous, RW.omegaLimitCycle = fC, fS, beta, cV, w_lc
    rw = reactionWheelStateEffector.ReactionWheelStateEffector()
    factory.addToSpacecraft("rw", rw, sc)
    p = messaging.ArrayMotorTorqueMsgPayload()
    p.motorTorque = [u]
    cmd = messaging.ArrayMotorTorqueMsg().write(p)
    rw.rwMotorCmdInMsg.subscribeTo(cmd)
    sim.AddModelToTask("task", rw, 2)
    sim.AddModelToTask("task", sc, 1)
    rec = rw.rwSpeedOutMsg.recorder()
    sim.AddModelToTask("task", rec)
    sim.InitializeSimulation()
    sim.ConfigureStopTime(macros.sec2nano(t_final))
    sim.ExecuteSimulation()
    return g, rec.times() * 1e-9, np.array(rec.wheelSpeeds)[:, 0]


def _flexsat_spinup(g, Js, u, Omega_max, friction, fC, fS, beta, cV, w_lc, t_final, dt):
    from flexsat.dynamics.inputs import InputSchedule
    from flexsat.dynamics.integrate import integrate
    from flexsat.dynamics.plant import Plant

    # three wheels (the plant needs 3-D spin axes): the other two idle, frictionless, far from any limit
    G = np.column_stack([g, [0.0, 1.0, 0.0], [-0.8, 0.0, 0.6]])
    I_w = np.array([Js, 1e-3, 1e-3])
    wh = Wheels(axes=G, I_w=I_w, actuator="ideal", tau_max=math.inf, Omega_max=Omega_max, friction=friction,
                f_coulomb=fC, f_static=fS, beta_static=beta, omega_limit_cycle=w_lc, b=cV)
    # Basilisk's IHubPntBc_B with BalancedWheels is flexsat's J_s of the driven wheel (tests/test_basilisk.py); the
    # idle wheels keep h = 0, so their axial inertia is added to make the hub the same
    sc = Spacecraft(J_s=J_S + G[:, 1:] @ np.diag(I_w[1:]) @ G[:, 1:].T, modes=RIGID)
    plant = Plant(sc, wh)
    x0 = plant.initial_state(type("I", (), dict(sigma_BN=np.zeros(3), omega_BN_B=np.zeros(3), eta=np.zeros(0),
                                                 eta_dot=np.zeros(0), Omega=np.zeros(3), i_a=np.zeros(3)))())
    tr = integrate(plant, x0, InputSchedule.constant(3, [u, 0.0, 0.0]), t_final, dt=dt, dt_out=dt)
    return tr.t, tr.Omega[:, 0]


@pytest.mark.parametrize("friction, fS, beta", [("coulomb", 0.0, -1.0), ("stribeck", 0.03, 2.0)])
def test_wheel_spin_up_to_the_speed_limit_matches_basilisk(friction, fS, beta):
    pytest.importorskip("Basilisk")
    Js, u, Om_max, fC, cV, w_lc, t_final, dt = 0.05, 0.2, 100.0, 0.01, 5e-5, 0.05, 40.0, 0.01
    g, t_b, Om_b = _bsk_spinup(Js, u, Om_max, fC, fS, beta, cV, w_lc, t_final, dt)
    t_f, Om_f = _flexsat_spinup(g, Js, u, Om_max, friction, fC, fS, abs(beta), cV, w_lc, t_final, dt)
    n = min(len(t_b), len(t_f))
    assert np.allclose(t_b[:n], t_f[:n], atol=1e-9)
    assert Om_b[n - 1] > 0.99 * Om_max and np.max(Om_b) < Om_max + u / Js * dt  # at the limit, not beyond
    assert np.mean(Om_b > 0.999 * Om_max) > 0.2  # a good part of the run at the limit
    assert _rel(Om_f[:n], Om_b[:n]) < 1e-8


# ------------------------------------------------------------------ wheel imbalance (JitterSimple)

#: Three wheels of the imbalance cross-check: spin axes (columns), speeds, imbalances, positions, and one
#: explicit w2Hat0_B (wheel 2; the others take the rwFactory default, as flexsat's all-zero rows do).
JIT_G = np.array([[0.6, 0.0, 0.8], [0.0, 1.0, 0.0], [-0.8, 0.0, 0.6]]).T.copy()
JIT_OMEGA = np.array([300.0, -200.0, 150.0])
JIT_US = np.array([2e-5, 5e-5, 1e-5])
JIT_UD = np.array([4e-6, 1e-6, 8e-6])
JIT_R = np.array([[0.5, -0.2, 0.3], [0.1, 0.4, -0.3], [-0.3, 0.2, 0.6]])
JIT_W2 = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.6, 0.0, 0.8]])


def _bsk_jitter(Js, omega0, t_final, dt):
    """Basilisk rigid hub with three JitterSimple wheels coasting (zero command, no friction)."""
    from Basilisk.architecture import messaging
    from Basilisk.simulation import reactionWheelStateEffector, spacecraft
    from Basilisk.utilities import SimulationBaseClass, macros, simIncludeRW

    sim = SimulationBaseClass.SimBaseClass()
    proc = sim.CreateNewProcess("dyn")
    proc.addTask(sim.CreateNewTask("task", macros.sec2nano(dt)))
    sc = spacecraft.Spacecraft()
    sc.hub.mHub = 500.0
    sc.hub.r_BcB_B = [[0.0], [0.0], [0.0]]  # the hub's centre of mass at B: its translation does not turn it
    sc.hub.IHubPntBc_B = J_S.tolist()
    sc.hub.omega_BN_BInit = [[v] for v in omega0]
    factory = simIncludeRW.rwFactory()
    for i in range(3):
        RW = factory.create("custom", JIT_G[:, i].tolist(), Js=Js, Omega=0.0, useMaxTorque=False,
                            RWModel=messaging.JitterSimple, rWB_B=JIT_R[i].tolist())
        RW.Omega = float(JIT_OMEGA[i])  # rad/s (the factory's Omega is in RPM)
        RW.U_s, RW.U_d = float(JIT_US[i]), float(JIT_UD[i])
        RW.fCoulomb, RW.cViscous, RW.betaStatic = 0.0, 0.0, -1.0
        if np.any(JIT_W2[i]):
            RW.w2Hat0_B = [[v] for v in JIT_W2[i]]
            RW.w3Hat0_B = [[v] for v in np.cross(JIT_G[:, i], JIT_W2[i])]
    rw = reactionWheelStateEffector.ReactionWheelStateEffector()
    factory.addToSpacecraft("rw", rw, sc)
    p = messaging.ArrayMotorTorqueMsgPayload()
    p.motorTorque = [0.0, 0.0, 0.0]
    cmd = messaging.ArrayMotorTorqueMsg().write(p)
    rw.rwMotorCmdInMsg.subscribeTo(cmd)
    sim.AddModelToTask("task", rw, 2)
    sim.AddModelToTask("task", sc, 1)
    rec_w, rec_s = rw.rwSpeedOutMsg.recorder(), sc.scStateOutMsg.recorder()
    sim.AddModelToTask("task", rec_w)
    sim.AddModelToTask("task", rec_s)
    sim.InitializeSimulation()
    sim.ConfigureStopTime(macros.sec2nano(t_final))
    sim.ExecuteSimulation()
    return (rec_s.times() * 1e-9, np.array(rec_s.omega_BN_B), np.array(rec_s.sigma_BN),
            np.array(rec_w.wheelSpeeds)[:, :3], np.array(rec_w.wheelThetas)[:, :3])


def _flexsat_jitter(Js, omega0, t_final, dt, imbalance="jitter_simple"):
    from flexsat.dynamics.inputs import InputSchedule
    from flexsat.dynamics.integrate import integrate
    from flexsat.dynamics.plant import Plant
    from flexsat.params import InitialState

    wh = Wheels(axes=JIT_G, I_w=np.full(3, Js), actuator="ideal", tau_max=math.inf, b=0.0,
                imbalance=imbalance, U_s=JIT_US, U_d=JIT_UD, r_WB_B=JIT_R, w2Hat0_B=JIT_W2)
    plant = Plant(Spacecraft(J_s=J_S, modes=RIGID), wh)  # Basilisk's IHubPntBc_B is flexsat's J_s
    ini = InitialState(attitude_kind="mrp", attitude=np.zeros(3), omega_BN_B=np.asarray(omega0), eta=np.zeros(0),
                       eta_dot=np.zeros(0), Omega=JIT_OMEGA, i_a=np.zeros(3))
    tr = integrate(plant, plant.initial_state(ini), InputSchedule.constant(3, np.zeros(3)), t_final, dt=dt, dt_out=dt)
    return tr, plant


def test_wheel_imbalance_jitter_simple_matches_basilisk():
    """Three JitterSimple wheels (static and dynamic imbalance, wheels off the origin, one explicit w2Hat0_B)
    coasting on a rigid hub: the body rate, attitude, wheel speeds and angles of flexsat's plant against
    Basilisk's, the same RK4 step; within 1e-12 relative to each signal's peak (measured: 4e-15). Both integrate
    the same equations with the same RK4 (flexsat's absolute wheel momenta are a linear change of Basilisk's
    relative speeds, which RK4 preserves), so only rounding separates them. Basilisk also pushes the hub with the
    static-imbalance force; with the hub's centre of mass at B and this Basilisk's massless simple wheels
    the translation does not couple into the rotation, so the wheels can sit off the origin (r_WB_B x F counted)."""
    pytest.importorskip("Basilisk")
    Js, omega0, t_final, dt = 0.05, [0.01, -0.005, 0.002], 2.0, 0.001
    t_b, w_b, s_b, Om_b, th_b = _bsk_jitter(Js, omega0, t_final, dt)
    tr, plant = _flexsat_jitter(Js, omega0, t_final, dt)
    n = min(len(t_b), tr.n_samples)
    assert n > 1500 and np.allclose(t_b[:n], tr.t[:n], atol=1e-9)
    # the imbalance moves the hub: without it the rate departs from Basilisk's by 1e4 times the tolerance
    free, _ = _flexsat_jitter(Js, omega0, t_final, dt, imbalance="none")
    assert _rel(free.omega_BN_B[:n], w_b[:n]) > 1e-5
    for mine, theirs in ((tr.omega_BN_B, w_b), (tr.sigma_BN, s_b), (tr.Omega, Om_b), (tr.theta_w, th_b)):
        assert _rel(mine[:n], theirs[:n]) < 1e-12
