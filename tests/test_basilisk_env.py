"""Cross-checks of the environment, magnetorquers and wheel limits against Basilisk (bsk 2.12).

Open loop: Basilisk integrates a rigid spacecraft (tumbling) on its orbit (point-mass Earth, no SPICE: the
planet sits at the origin of N); flexsat's environment functions are then evaluated on
Basilisk's own recorded orbit and attitude history, so the comparison is of the models, not of two
integrations (Basilisk's field and rod-torque messages of row k + 1 are computed from the state of row k): gravity-gradient torque (``GravityGradientEffector``), centred / tilted dipole field
(``magneticFieldCenteredDipole``, planet frame from a ``SpicePlanetStateMsg``) and the rods' torque
(``MtbEffector``), each within 1e-9 relative to the signal's peak. The wheel speed limit and
friction: three ``BalancedWheels`` wheels on a rigid hub, one spun up to its limit by a constant command, or
spun up from rest and braked through zero (Basilisk's per-wheel Stribeck / Coulomb flag), against flexsat's plant
(ideal actuator, the same RK4 step), within 1e-9 relative (measured: 1e-14). Integrated runs on the orbit:
gravity gradient (the torque evaluated at every RK4 stage in both) and an open-loop magnetorquer run through
``propagate``'s input table, within 1e-9 relative. The wheel
imbalance: three ``JitterSimple`` wheels coasting on a rigid hub, the rate, attitude, wheel speeds and angles
within 1e-12 relative.
"""

from __future__ import annotations

import math
from dataclasses import replace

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


#: The orbit of the Basilisk runs: a (m), e, i, Omega, omega, f (rad), for ``orbitalMotion.elem2rv``.
BSK_OE = (6.878137e6, 0.01, math.radians(97.4), 0.3, 0.2, 0.1)
#: The initial attitude and body rate of the Basilisk orbit runs (a tumble).
BSK_SIGMA0 = np.array([0.1, -0.2, 0.3])
BSK_OMEGA0 = np.array([0.01, -0.02, 0.015])


def _run_bsk_orbit(t_final, dt, theta, mtb_cmd, rod_axes, m_max, coeffs, mu=MU_BSK, gravity_gradient=True):
    """Basilisk rigid spacecraft on a LEO orbit (``BSK_OE``, gravitational parameter ``mu``) with gravity gradient,
    a dipole field and rods; returns the recorded position, attitude, gravity-gradient torque (zeros without it),
    field, rod torque and body rate."""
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
    oe.a, oe.e, oe.i, oe.Omega, oe.omega, oe.f = BSK_OE
    r0, v0 = orbitalMotion.elem2rv(mu, oe)
    sc.hub.r_CN_NInit = [[v] for v in r0]
    sc.hub.v_CN_NInit = [[v] for v in v0]
    sc.hub.sigma_BNInit = [[v] for v in BSK_SIGMA0]
    sc.hub.omega_BN_BInit = [[v] for v in BSK_OMEGA0]
    grav = simIncludeGravBody.gravBodyFactory()
    earth = grav.createEarth()
    earth.isCentralBody = True
    earth.mu = mu
    grav.addBodiesTo(sc)
    gg = GravityGradientEffector.GravityGradientEffector()
    gg.ModelTag = "gg"
    gg.addPlanetName(earth.planetName)
    if gravity_gradient:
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
    recs = [sc.scStateOutMsg.recorder(), mag.envOutMsgs[0].recorder(), mtb.mtbOutMsg.recorder()]
    if gravity_gradient:
        sim.AddModelToTask("task", gg, 0)
        recs.append(gg.gravityGradientOutMsg.recorder())
    for r in recs:
        sim.AddModelToTask("task", r)
    sim.InitializeSimulation()
    sim.ConfigureStopTime(macros.sec2nano(t_final))
    sim.ExecuteSimulation()
    s, m, q = recs[:3]
    T_gg = np.array(recs[3].gravityGradientTorque_B) if gravity_gradient else np.zeros((len(s.times()), 3))
    return (np.array(s.r_BN_N), np.array(s.sigma_BN), T_gg, np.array(m.magField_N), np.array(q.mtbNetTorque_B),
            np.array(s.omega_BN_B))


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
    (r_N, sigma, T_b, *_), *_ = bsk_orbit
    mine = np.empty_like(T_b)
    for k in range(r_N.shape[0]):
        r_B = _c_bn(sigma[k]) @ r_N[k]
        mine[k] = gravity_gradient_torque(MU_BSK, J_S, *r_B)
    assert np.max(np.abs(T_b)) > 1e-5  # a real torque, not zeros
    assert _rel(mine[1:], T_b[1:]) < REL


def test_tilted_dipole_field_matches_basilisk(bsk_orbit):
    (r_N, _, _, B_b, *_), _, _, _, (g10, g11, h11), theta = bsk_orbit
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
    (r_N, sigma, _, _, T_b, _), axes, cmd, m_max, (g10, g11, h11), theta = bsk_orbit
    m_B = axes @ np.clip(cmd, -m_max, m_max)
    B_N = dipole_field_series(r_N, np.zeros(r_N.shape[0]), [g11, h11, g10], 6371.2e3, theta, 0.0)
    # Basilisk's message chain: the rod torque of row k + 1 uses the attitude of row k and the field message of
    # row k, itself computed from the position of row k - 1
    mine = np.array([magnetic_torque(*m_B, *(_c_bn(sigma[k]) @ B_N[k - 1])) for k in range(1, r_N.shape[0] - 1)])
    assert np.max(np.abs(T_b)) > 1e-4
    assert _rel(mine, T_b[2:]) < REL


def _flexsat_orbit_plant(mu, gravity_gradient, magnetic_field="none", coeffs=(0.0, 0.0, 0.0), theta=0.0):
    """flexsat's rigid plant of the Basilisk orbit runs: ``J_S``, Basilisk's orbit (``BSK_OE``), three wheels of
    negligible inertia at rest (the plant needs wheels), the environment asked for (planet frame fixed, as
    Basilisk's constant planet message)."""
    from flexsat.dynamics.plant import Plant
    from flexsat.params import Environment, InitialState

    a, e, i, raan, argp, f0 = BSK_OE
    orbit = OrbitParams(kind="keplerian", mu=mu, a=a, e=e, i_deg=math.degrees(i), raan_deg=math.degrees(raan),
                        argp_deg=math.degrees(argp), f0_deg=math.degrees(f0))
    g10, g11, h11 = coeffs
    env = Environment(gravity_gradient=gravity_gradient, magnetic_field=magnetic_field, g10=g10, g11=g11, h11=h11,
                      R_ref=6371.2e3, theta0=theta, omega_E=0.0, orbit=orbit)
    wh = Wheels(axes=np.eye(3), I_w=np.full(3, 1e-12), actuator="ideal", tau_max=math.inf, b=0.0)
    ini = InitialState(attitude_kind="mrp", attitude=BSK_SIGMA0, omega_BN_B=BSK_OMEGA0, eta=np.zeros(0),
                       eta_dot=np.zeros(0), Omega=np.zeros(3), i_a=np.zeros(3))
    return env, wh, ini, Plant(Spacecraft(J_s=J_S, modes=RIGID), wh, environment=env)


def test_gravity_gradient_attitude_run_matches_basilisk():
    """A tumbling rigid spacecraft on Basilisk's orbit with gravity gradient, 600 s at dt = 0.1 s: flexsat's attitude
    and rate against Basilisk's integration, within 1e-9 of the signal (measured: 2e-14 for the attitude, 5e-14 for
    the rate; Basilisk integrates the orbit, flexsat solves Kepler's equation). Basilisk evaluates the torque at each RK4 stage
    from its integrated position; a plant that holds the orbit position over a step (flexsat before it evaluated
    the environment at every stage) is first order in the step and 2e-7 of the attitude away."""
    pytest.importorskip("Basilisk")
    from flexsat.dynamics.inputs import InputSchedule
    from flexsat.dynamics.integrate import integrate

    t_final, dt = 600.0, 0.1
    _, sigma_b, T_b, _, _, w_b = _run_bsk_orbit(t_final, dt, 0.0, np.zeros(3), np.eye(3), np.full(3, 50.0),
                                                (0.0, 0.0, 0.0))
    _, _, ini, plant = _flexsat_orbit_plant(MU_BSK, True)
    x0 = plant.initial_state(ini)
    tr = integrate(plant, x0, InputSchedule.zeros(3), t_final, dt=dt, dt_out=dt)
    n = min(tr.n_samples, sigma_b.shape[0])
    assert n > 5990 and np.max(np.abs(T_b)) > 1e-5
    free = integrate(_flexsat_orbit_plant(MU_BSK, False)[3], x0, InputSchedule.zeros(3), t_final, dt=dt, dt_out=dt)
    assert _rel(free.omega_BN_B[:n], w_b[:n]) > 1e-4  # the gravity gradient moves the rate
    assert _rel(tr.sigma_BN[:n], sigma_b[:n]) < REL and _rel(tr.omega_BN_B[:n], w_b[:n]) < REL


def test_open_loop_magnetorquer_run_through_propagate_matches_basilisk(tmp_path):
    """Open-loop magnetorquer check through ``propagate``'s input table (columns mtb1..mtb3): three rods commanded
    beyond and within their limits in a tilted-dipole field, a tumbling rigid spacecraft, 60 s at dt = 0.01 s,
    against Basilisk's ``MtbEffector`` (Basilisk clips the rod commands and maps them through its ``GtMatrix_B``;
    flexsat's table takes that body dipole). Basilisk holds the field message of the previous step over each task
    step while flexsat evaluates the field at every RK4 stage, so the orbit is made slow (mu = 1e-6: the spacecraft
    moves 23 micrometres in the run) for the field to be the same in both; the rod torque then turns the spacecraft with the
    attitude at every stage in both. Within 1e-9 of the signal (measured: 4e-15)."""
    pytest.importorskip("Basilisk")
    from flexsat.dynamics.inputs import InputSchedule, read_inputs_csv
    from flexsat.dynamics.integrate import propagate
    from flexsat.params import Scenario

    mu, t_final, dt, theta = 1e-6, 60.0, 0.01, 0.7
    axes = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.6, 0.8]]).T.copy()
    cmd, m_max = np.array([30.0, -80.0, 20.0]), np.array([50.0, 50.0, 50.0])
    coeffs = (-30926.00e-9, -2318.00e-9, 5817.00e-9)  # g10, g11, h11
    _, sigma_b, _, B_b, T_b, w_b = _run_bsk_orbit(t_final, dt, theta, cmd, axes, m_max, coeffs, mu=mu,
                                                  gravity_gradient=False)
    env, wh, ini, _ = _flexsat_orbit_plant(mu, False, "tilted_dipole", coeffs, theta)
    scn = Scenario().replace(spacecraft=Spacecraft(J_s=J_S, modes=RIGID), wheels=wh, environment=env, initial=ini,
                             sim=replace(Scenario().sim, t_final=t_final, dt=dt, dt_log=dt))
    scn = scn.replace(controller=replace(scn.controller, piezo=False), disturbance=replace(scn.disturbance,
                                                                                           kind="none"))
    m_B = axes @ np.clip(cmd, -m_max, m_max)
    (tmp_path / "in.csv").write_text("t,us1,us2,us3,mtb1,mtb2,mtb3\n0,0,0,0," + ",".join(f"{v:.17g}" for v in m_B)
                                     + "\n")
    tr = propagate(scn, read_inputs_csv(tmp_path / "in.csv", 3))
    n = min(tr.n_samples, sigma_b.shape[0])
    assert n > 5990 and np.max(np.abs(T_b)) > 1e-4
    assert _rel(B_b[1:], np.broadcast_to(B_b[1], B_b[1:].shape)) < 1e-10  # the field is constant in both
    free = propagate(scn, InputSchedule.zeros(3))
    assert _rel(free.omega_BN_B[:n], w_b[:n]) > 1e-3  # the rods turn the spacecraft
    assert _rel(tr.sigma_BN[:n], sigma_b[:n]) < REL and _rel(tr.omega_BN_B[:n], w_b[:n]) < REL


# ------------------------------------------------------------------ wheel speed limit and friction


#: The wheels of the speed-limit and friction cross-checks: the driven wheel first, two idle ones (the plant needs
#: 3-D spin axes); Basilisk gets the same three wheels, so that the idle wheels' friction acts in both.
WH_G = np.column_stack([[0.6, 0.0, 0.8], [0.0, 1.0, 0.0], [-0.8, 0.0, 0.6]])
WH_IW = np.array([0.05, 1e-3, 1e-3])


def _bsk_wheels(segments, Omega_max, fC, fS, beta, cV, w_lc, dt):
    """Basilisk rigid hub with the three ``BalancedWheels`` of ``WH_G``, ``WH_IW`` from rest; ``segments`` is a list of
    ``(t_end, u)``: the first wheel's motor torque ``u`` held until ``t_end`` (the command message rewritten between
    runs of the simulation, so ``u`` applies from the previous ``t_end`` on), the others at zero. Returns the times,
    the wheel speeds (K, 3), the attitude and the body rate."""
    from Basilisk.architecture import messaging
    from Basilisk.simulation import reactionWheelStateEffector, spacecraft
    from Basilisk.utilities import SimulationBaseClass, macros, simIncludeRW

    sim = SimulationBaseClass.SimBaseClass()
    proc = sim.CreateNewProcess("dyn")
    proc.addTask(sim.CreateNewTask("task", macros.sec2nano(dt)))
    sc = spacecraft.Spacecraft()
    sc.hub.mHub = 500.0
    sc.hub.r_BcB_B = [[0.0], [0.0], [0.0]]
    # Basilisk's IHubPntBc_B with BalancedWheels is flexsat's J_s (tests/test_basilisk.py)
    sc.hub.IHubPntBc_B = _wheel_hub_J().tolist()
    factory = simIncludeRW.rwFactory()
    for i in range(3):
        RW = factory.create("custom", WH_G[:, i].tolist(), Js=float(WH_IW[i]), Omega=0.0, useMaxTorque=False,
                            RWModel=messaging.BalancedWheels)
        RW.Omega_max = Omega_max
        RW.fCoulomb, RW.fStatic, RW.betaStatic, RW.cViscous, RW.omegaLimitCycle = fC, fS, beta, cV, w_lc
    rw = reactionWheelStateEffector.ReactionWheelStateEffector()
    factory.addToSpacecraft("rw", rw, sc)
    p = messaging.ArrayMotorTorqueMsgPayload()
    p.motorTorque = [segments[0][1], 0.0, 0.0]
    cmd = messaging.ArrayMotorTorqueMsg().write(p)
    rw.rwMotorCmdInMsg.subscribeTo(cmd)
    sim.AddModelToTask("task", rw, 2)
    sim.AddModelToTask("task", sc, 1)
    rec_w, rec_s = rw.rwSpeedOutMsg.recorder(), sc.scStateOutMsg.recorder()
    sim.AddModelToTask("task", rec_w)
    sim.AddModelToTask("task", rec_s)
    sim.InitializeSimulation()
    for k, (t_end, u) in enumerate(segments):
        if k:
            p.motorTorque = [u, 0.0, 0.0]
            cmd.write(p)
        sim.ConfigureStopTime(macros.sec2nano(t_end))
        sim.ExecuteSimulation()
    return (rec_w.times() * 1e-9, np.array(rec_w.wheelSpeeds)[:, :3], np.array(rec_s.sigma_BN),
            np.array(rec_s.omega_BN_B))


def _wheel_hub_J():
    return J_S + WH_G[:, 1:] @ np.diag(WH_IW[1:]) @ WH_G[:, 1:].T


def _flexsat_wheels(segments, Omega_max, friction, fC, fS, beta, cV, w_lc, dt):
    """flexsat's plant (ideal actuator, the same three wheels and hub) under the profile of :func:`_bsk_wheels`."""
    from flexsat.dynamics.inputs import InputSchedule
    from flexsat.dynamics.integrate import integrate
    from flexsat.dynamics.plant import Plant

    wh = Wheels(axes=WH_G, I_w=WH_IW, actuator="ideal", tau_max=math.inf, Omega_max=Omega_max, friction=friction,
                f_coulomb=fC, f_static=fS, beta_static=beta, omega_limit_cycle=w_lc, b=cV)
    plant = Plant(Spacecraft(J_s=_wheel_hub_J(), modes=RIGID), wh)
    x0 = plant.initial_state(type("I", (), dict(sigma_BN=np.zeros(3), omega_BN_B=np.zeros(3), eta=np.zeros(0),
                                                 eta_dot=np.zeros(0), Omega=np.zeros(3), i_a=np.zeros(3)))())
    t_rows = [0.0] + [t_end for t_end, _ in segments[:-1]]
    sched = InputSchedule.from_arrays(t_rows, [[u, 0.0, 0.0] for _, u in segments])
    return integrate(plant, x0, sched, segments[-1][0], dt=dt, dt_out=dt)


@pytest.mark.parametrize("friction, fS, beta", [("coulomb", 0.0, -1.0), ("stribeck", 0.03, 2.0)])
def test_wheel_spin_up_to_the_speed_limit_matches_basilisk(friction, fS, beta):
    pytest.importorskip("Basilisk")
    u, Om_max, fC, cV, w_lc, t_final, dt = 0.2, 100.0, 0.01, 5e-5, 0.05, 40.0, 0.01
    t_b, Om_b, s_b, w_b = _bsk_wheels([(t_final, u)], Om_max, fC, fS, beta, cV, w_lc, dt)
    tr = _flexsat_wheels([(t_final, u)], Om_max, friction, fC, fS, abs(beta), cV, w_lc, dt)
    n = min(len(t_b), tr.n_samples)
    assert n > 3900 and np.allclose(t_b[:n], tr.t[:n], atol=1e-9)
    Om = Om_b[:, 0]
    assert Om[n - 1] > 0.99 * Om_max and np.max(Om) < Om_max + u / WH_IW[0] * dt  # at the limit, not beyond
    assert np.mean(Om > 0.999 * Om_max) > 0.2  # a good part of the run at the limit
    for mine, theirs in ((tr.Omega, Om_b), (tr.sigma_BN, s_b), (tr.omega_BN_B, w_b)):
        assert _rel(mine[:n], theirs[:n]) < REL


def test_stribeck_wheel_braked_through_zero_matches_basilisk():
    """A wheel spun up from rest (Stribeck law), then braked through zero and spun up the other way: Basilisk's
    per-wheel flag puts it on the Coulomb law from the first slow-down until it has crossed zero, then back on the
    Stribeck law (docs/model.md §2.3). At 0.5 rad/s the two laws give 0.004 and 0.002 N m here: a plant on the
    Stribeck law all along (flexsat before the flag) ends 0.12 rad/s and 1e-3 rad away; with the flag the wheel
    speeds, attitude and rate agree to rounding (measured: 4e-15 relative)."""
    pytest.importorskip("Basilisk")
    segments = [(30.0, 0.01), (120.0, -0.01)]
    args = (math.inf, 0.002, 0.004, 0.5, 5e-5, 0.05, 0.01)  # Omega_max, f_coulomb, f_static, beta, c_v, w_lc, dt
    t_b, Om_b, s_b, w_b = _bsk_wheels(segments, *args)
    tr = _flexsat_wheels(segments, args[0], "stribeck", *args[1:])
    n = min(len(t_b), tr.n_samples)
    assert n > 11900 and np.allclose(t_b[:n], tr.t[:n], atol=1e-9)
    flag, Om = tr.friction_stribeck[:, 0], tr.Omega[:, 0]
    braking = (tr.t > 30.0) & (Om > 0.0)
    assert np.all(flag[tr.t < 30.0] == 1.0) and np.all(flag[braking] == 0.0)  # Stribeck up, Coulomb down
    assert np.all(flag[Om < -0.05] == 1.0) and np.min(Om) < -10.0  # Stribeck again after the zero crossing
    for mine, theirs in ((tr.Omega, Om_b), (tr.sigma_BN, s_b), (tr.omega_BN_B, w_b)):
        assert _rel(mine[:n], theirs[:n]) < REL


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
