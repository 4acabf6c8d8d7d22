"""Environment, wheel limits, magnetorquers and momentum management (docs/momentum.md).

Orbit and Kepler solver against their own invariants; gravity gradient and dipole against independent
NumPy transcriptions; IGRF through ppigrf; the plant's speed limit and friction; the momentum ledger
with every external torque on; and the dumping law over five orbits against the same case without it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from conftest import IDENTITY_RTOL, INVARIANT_RTOL, assert_close_to_signal
from flexsat import config as cfg
from flexsat.attitude import mrp_to_dcm
from flexsat.control.momentum import MomentumManager, cross_product_dipole
from flexsat.dynamics import model as K
from flexsat.environment.field import dipole_field_series, field_table, igrf_field_N
from flexsat.environment.orbit import KEPLER_TOL, kepler_E, orbit_from_params
from flexsat.environment.torques import gravity_gradient_torque
from flexsat.metrics import compute_metrics
from flexsat.params import OrbitParams
from flexsat.sim import simulate


# ------------------------------------------------------------------ orbit


@pytest.mark.parametrize("e", [0.0, 1e-6, 0.1, 0.5, 0.9, 0.99, 0.999])
def test_kepler_equation_is_solved_to_a_few_ulps_for_any_mean_anomaly(e):
    M = np.concatenate([np.linspace(-40.0, 40.0, 4001), [0.0, np.pi, -np.pi, 1e-12, 2 * np.pi - 1e-12]])
    for m in M:
        E = kepler_E(m, e)
        assert abs(E - e * math.sin(E) - m) <= 8 * KEPLER_TOL * (1 + abs(m)) + 1e-15 * abs(m)
    E = np.array([kepler_E(m, e) for m in np.sort(M)])
    assert np.all(np.diff(E) >= -1e-12)  # monotonic in M


def test_keplerian_orbit_keeps_energy_and_angular_momentum_and_v_is_dr_dt():
    orb = orbit_from_params(OrbitParams(kind="keplerian", a=7.5e6, e=0.3, i_deg=63.4, raan_deg=40.0, argp_deg=270.0,
                                        f0_deg=30.0))
    t = np.linspace(0.0, 3 * orb.period, 701)
    r, v = orb.rv(t)
    rn = np.linalg.norm(r, axis=1)
    energy = 0.5 * np.sum(v * v, axis=1) - orb.mu / rn
    h = np.cross(r, v)
    assert_close_to_signal(energy, np.full_like(energy, -orb.mu / (2 * orb.a)), INVARIANT_RTOL, "energy")
    assert_close_to_signal(h, np.broadcast_to(h[0], h.shape), INVARIANT_RTOL, "angular momentum")
    assert np.all(rn >= orb.a * (1 - orb.e) * (1 - IDENTITY_RTOL)) and np.all(rn <= orb.a * (1 + orb.e) * (1 + IDENTITY_RTOL))
    dt = 1e-3
    rp, _ = orb.rv(t + dt)
    rm, _ = orb.rv(t - dt)
    assert_close_to_signal((rp - rm) / (2 * dt), v, 1e-8, "central difference of r")
    r1, _ = orb.rv(t + orb.period)
    assert_close_to_signal(r1, r, INVARIANT_RTOL, "periodicity")


def test_circular_orbit_of_the_defaults_is_500_km_with_period_5677_s():
    orb = orbit_from_params(OrbitParams())
    assert orb.e == 0.0 and abs(orb.period - 5677.0) < 1.0
    r, v = orb.rv(np.linspace(0, orb.period, 50))
    assert np.allclose(np.linalg.norm(r, axis=1), 6878137.0, rtol=IDENTITY_RTOL)


# ------------------------------------------------------------------ torques and field


def test_gravity_gradient_matches_its_formula_and_vanishes_on_a_principal_axis():
    rng = np.random.default_rng(3)
    J = np.array([[455.0, 3.9, 5.2], [3.9, 351.0, 13.0], [5.2, 13.0, 247.0]])
    for _ in range(20):
        r = rng.normal(size=3) * 7e6
        ref = 3 * 3.986e14 / np.linalg.norm(r) ** 5 * np.cross(r, J @ r)
        assert_close_to_signal(gravity_gradient_torque(3.986e14, J, *r), ref, IDENTITY_RTOL, "T_gg")
    w, V = np.linalg.eigh(J)
    assert np.max(np.abs(gravity_gradient_torque(3.986e14, J, *(7e6 * V[:, 0])))) < 1e-15


def test_dipole_field_is_minus_the_gradient_of_the_dipole_potential_and_rotates_with_the_earth():
    X = np.array([-2318.0e-9, 5817.0e-9, -30926.0e-9])
    R = 6371.2e3

    def potential(p):  # V = R^3 (X . p) / |p|^3, B = -grad V (Schaub & Junkins, degree-1 Gauss potential)
        return R**3 * (X @ p) / np.linalg.norm(p) ** 3

    rng = np.random.default_rng(5)
    for _ in range(10):
        p = rng.normal(size=3)
        p *= 6.9e6 / np.linalg.norm(p)
        h = 1.0
        grad = np.array([(potential(p + h * e) - potential(p - h * e)) / (2 * h) for e in np.eye(3)])
        B = dipole_field_series(p[None], 0.0, X, R, 0.0, 0.0)[0]
        assert_close_to_signal(B, -grad, 1e-7, "B = -grad V")
    # a point fixed to the rotating Earth sees the same field in the planet frame at any time
    th = 0.4
    c, s = math.cos(th), math.sin(th)
    C_PN = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    p = np.array([5e6, 3e6, 3.5e6])
    B0 = dipole_field_series(p[None], 0.0, X, R, 0.0, 0.0)[0]
    Bt = dipole_field_series((C_PN.T @ p)[None], 1000.0, X, R, th - 1000.0 * 7e-5, 7e-5)[0]
    assert_close_to_signal(C_PN @ Bt, B0, IDENTITY_RTOL, "co-rotating field")


def test_igrf_through_ppigrf_is_near_the_tilted_dipole_and_its_table_interpolates():
    pytest.importorskip("ppigrf")
    orb = orbit_from_params(OrbitParams())
    t = np.linspace(0.0, orb.period, 97)
    r, _ = orb.rv(t)
    B_igrf = igrf_field_N(r, t, "2025-01-01", 0.3, 7.2921159e-5)
    B_dip = dipole_field_series(r, t, [-2318.0e-9, 5817.0e-9, -30926.0e-9], 6371.2e3, 0.3, 7.2921159e-5)
    mag = np.linalg.norm(B_igrf, axis=1)
    assert np.all((mag > 15e-6) & (mag < 60e-6))  # LEO at 500 km
    cosang = np.sum(B_igrf * B_dip, axis=1) / (mag * np.linalg.norm(B_dip, axis=1))
    assert np.median(np.degrees(np.arccos(np.clip(cosang, -1, 1)))) < 15.0  # the dipole is its leading term
    t0, dtab, tab = field_table(orb, 200.0, 10.0, "2025-01-01", 0.3, 7.2921159e-5)
    tm = np.array([55.0])
    rm, _ = orb.rv(tm)
    exact = igrf_field_N(rm, tm, "2025-01-01", 0.3, 7.2921159e-5)[0]
    from flexsat.environment.field import table_field_N

    assert_close_to_signal(np.array(table_field_N(55.0, t0, dtab, tab)), exact, 5e-4, "IGRF table")  # measured 1.3e-4


# ------------------------------------------------------------------ wheels: friction and speed limit


def test_friction_is_continuous_odd_and_equals_coulomb_at_high_speed():
    for kind, fs in ((1, 0.0), (2, 0.03)):
        w = np.concatenate([-np.logspace(-6, 3, 400)[::-1], [0.0], np.logspace(-6, 3, 400)])
        f = np.array([K.friction_torque(x, kind, 0.01, fs, 2.0, 0.05) for x in w])
        assert np.allclose(f, -f[::-1], rtol=0, atol=1e-18)
        lc = K.friction_torque(0.05, kind, 0.01, fs, 2.0, 0.05)
        assert abs(K.friction_torque(0.05 * (1 - 1e-12), kind, 0.01, fs, 2.0, 0.05) - lc) < 1e-12
        assert K.friction_torque(500.0, kind, 0.01, fs, 2.0, 0.05) == 0.01
    assert K.friction_torque(0.3, 2, 0.01, 0.03, 2.0, 0.05) > 0.01  # the Stribeck peak above Coulomb


def test_stribeck_flag_follows_basilisk_rule():
    """Basilisk's frictionStribeck rule (docs/model.md §2.9): near rest the Stribeck law; kept while the wheel is not
    slowing down since the step's start; dropped at the first slowing stage and kept dropped until near rest again,
    where a wheel still slowing towards zero stays on the Coulomb law until it has crossed."""
    w_lc = 0.05
    assert K.stribeck_flag(0.0, 0.001, 0.0005, w_lc) == 1.0 and K.stribeck_flag(0.0, 0.0, 0.0, w_lc) == 1.0  # reset
    assert K.stribeck_flag(1.0, 0.5, 0.4, w_lc) == 1.0 and K.stribeck_flag(1.0, -0.5, -0.4, w_lc) == 1.0  # speeding up
    assert K.stribeck_flag(1.0, 0.5, 0.5, w_lc) == 1.0  # the step's first stage: no change
    assert K.stribeck_flag(1.0, 0.5, 0.6, w_lc) == 0.0 and K.stribeck_flag(1.0, -0.5, -0.6, w_lc) == 0.0  # slowing
    assert K.stribeck_flag(0.0, 0.5, 0.4, w_lc) == 0.0  # once Coulomb, speeding up is not enough
    assert K.stribeck_flag(0.0, 0.003, 0.004, w_lc) == 0.0  # near rest but still slowing down: Coulomb
    assert K.stribeck_flag(0.0, -0.003, -0.002, w_lc) == 1.0  # crossed zero, speeding up the other way
    assert K.stribeck_flag(0.0, -0.003, 0.002, w_lc) == 1.0  # crossed zero within the step: speeding up (signs)
    assert K.stribeck_flag(1.0, 0.001, 0.002, w_lc) == 0.0  # near rest but slowing: the reset does not hold


def test_stribeck_flags_in_the_closed_loop_are_plant_state():
    """The flags live in the truth state (after the ledger), are logged as stribeck1..n, switch in the closed loop
    of S2_dump's slew (wheels reversing), and the compiled periods carry them exactly as the period-by-period loop."""
    s = cfg.load_builtin("S2_dump")
    s = replace(s, wheels=replace(s.wheels, friction="stribeck", f_static=0.02, beta_static=0.5),
                sim=replace(s.sim, t_final=30.0, dt_log=0.1))
    cfg.validate_scenario(s)
    a, b = simulate(s), simulate(s, fused=False)
    assert a.success and a.friction_stribeck.shape == (a.t.shape[0], 3)
    assert np.all(a.friction_stribeck[0] == 1.0)  # the wheels start at rest
    assert np.any(a.friction_stribeck == 0.0) and np.sum(np.abs(np.diff(a.friction_stribeck, axis=0))) >= 3
    ca, cb = a.columns(), b.columns()
    assert [k for k in ca if k.startswith("stribeck")] == ["stribeck1", "stribeck2", "stribeck3"]
    assert all(np.array_equal(ca[k], cb[k], equal_nan=True) for k in ca)
    plain = cfg.load_builtin("S2_dump")
    assert not any(k.startswith("stribeck") for k in simulate(replace(plain, sim=replace(plain.sim, t_final=1.0))).columns())


def _env_case(name="S2_dump", **sections):
    s = cfg.load_builtin(name)
    return replace(s, **sections)


def test_speed_limit_holds_in_the_closed_loop_and_is_reported():
    s = cfg.load_builtin("S2")
    s = replace(s, wheels=replace(s.wheels, Omega_max=1.0), sim=replace(s.sim, t_final=30.0, dt_log=0.1))
    cfg.validate_scenario(s)
    r = simulate(s)
    m = compute_metrics(r).as_dict()
    tmax, Iw = s.wheels.tau_max, np.asarray(s.wheels.I_w)
    assert np.max(np.abs(r.Omega)) <= 1.0 + 2 * tmax / Iw.min() * s.controller.dt_c
    assert m["frac_speed_limit"] > 0.05 and m["frac_torque_limit"] > 0.0
    free = compute_metrics(simulate(replace(s, wheels=replace(s.wheels, Omega_max=math.inf)))).as_dict()
    assert free["frac_speed_limit"] == 0.0
    assert free["peak_hw_norm"] > m["peak_hw_norm"]


# ------------------------------------------------------------------ momentum ledger with every torque


def test_momentum_ledger_holds_with_every_external_torque_on():
    """H_N(t) - H_N(0) = int C_BN^T (d + T_gg + m_res x B + m_mtb x B) dt to integration accuracy."""
    s = cfg.load_builtin("S2_dump")
    s = replace(s, disturbance=replace(s.disturbance, kind="eq78", amplitude=0.01),
                wheels=replace(s.wheels, friction="stribeck", f_static=0.02, Omega_max=4.0),
                environment=replace(s.environment, residual_dipole=np.array([2.0, -3.0, 5.0])),
                sim=replace(s.sim, t_final=60.0, dt_log=0.5))
    cfg.validate_scenario(s)
    r = simulate(s)
    assert r.success
    assert np.max(np.abs(r.T_env)) > 1e-4 and np.max(np.abs(r.T_mtb)) > 1e-4 and np.max(np.abs(r.d)) > 1e-3
    dH = r.H_N - r.H_N[0]
    assert_close_to_signal(dH, r.ledger_N - r.ledger_N[0], INVARIANT_RTOL, "H_N - H_N(0) vs ledger")


# ------------------------------------------------------------------ the dumping law


def test_dumping_dipole_torque_opposes_the_momentum_across_the_field():
    rng = np.random.default_rng(11)
    for _ in range(50):
        dh, B = rng.normal(size=3), rng.normal(size=3) * 3e-5
        m = cross_product_dipole(dh, B, 5e-3)
        T = np.cross(m, B)
        perp = dh - B * (B @ dh) / (B @ B)
        assert_close_to_signal(T, -5e-3 * perp, IDENTITY_RTOL, "m x B = -k dh_perp")
    assert np.all(cross_product_dipole([1.0, 0, 0], [0, 0, 0], 1.0) == 0.0)


def test_momentum_manager_clips_each_rod_and_sees_only_nominal_data():
    s = cfg.load_builtin("S2_dump")
    mm = MomentumManager.from_scenario(s)
    m_B = mm.update(100.0, np.zeros(3), np.array([50.0, -30.0, 20.0]))  # 500 N m s: far beyond what rods give
    assert np.all(np.abs(mm.last_rods) <= np.asarray(s.magnetorquers.m_max) + 1e-12)
    assert np.max(np.abs(mm.last_rods)) == 50.0 and np.allclose(m_B, mm.A @ mm.last_rods)
    truth_only = replace(s, uncertainty=replace(s.uncertainty, inertia_scale=0.5))
    assert np.array_equal(MomentumManager.from_scenario(truth_only).update(100.0, np.zeros(3), np.ones(3)),
                          mm.update(100.0, np.zeros(3), np.ones(3)))


def test_compiled_dumping_law_equals_the_law_written_in_numpy():
    """MomentumManager.update (one compiled call) against the module docstring's law in NumPy, on random states."""
    s = cfg.load_builtin("S2_dump")
    mm = MomentumManager.from_scenario(s)
    rng = np.random.default_rng(5)
    n_clipped = 0
    for _ in range(200):
        t = float(rng.uniform(0.0, 3e4))
        sigma = rng.uniform(-0.5, 0.5, 3)
        Omega = rng.normal(size=3) * rng.choice([1e-3, 1e-2, 0.1, 3.0])
        m_B = mm.update(t, sigma, Omega)
        dh = mm.wheel_momentum_B(Omega) - mm.h_target
        ideal = np.linalg.pinv(mm.A) @ cross_product_dipole(dh, mm.field_B(t, sigma), mm.gain)
        rods = np.clip(ideal, -mm.m_max, mm.m_max)
        n_clipped += int(np.any(rods != ideal))
        assert_close_to_signal(mm.last_rods, rods, IDENTITY_RTOL, "rod dipoles")
        assert_close_to_signal(m_B, mm.A @ rods, IDENTITY_RTOL, "body dipole")
    assert 10 < n_clipped < 190  # both the linear and the saturated regime were exercised


def _five_orbits(dump: bool):
    """S2_dump held at its target for five orbits (no slew: the long part of the scenario), ideal wheels."""
    s = cfg.load_builtin("S2_dump")
    s = replace(s, initial=replace(s.initial, attitude=np.zeros(3)),
                wheels=replace(s.wheels, actuator="ideal"),
                momentum=replace(s.momentum, enabled=dump),
                sim=replace(s.sim, dt=0.01, dt_log=10.0))
    cfg.validate_scenario(s)
    return s, simulate(s)


#: The bound the dumping keeps over five orbits, N m s: the secular torque (~1e-4 N m) over the law's time
#: constant 1/k = 200 s, with the part along the field waiting for it to turn (measured 0.086; without
#: dumping 2.69 after five orbits and growing).
DUMPED_BOUND = 0.2


@pytest.mark.slow
def test_dumping_bounds_the_wheel_momentum_over_five_orbits_and_without_it_it_grows_as_the_ledger():
    s, on = _five_orbits(True)
    _, off = _five_orbits(False)
    assert on.success and off.success and on.t[-1] >= 5 * 5677.0
    h_on = np.linalg.norm(on.h_w, axis=1)
    h_off = np.linalg.norm(off.h_w, axis=1)
    assert np.max(h_on) < DUMPED_BOUND
    assert h_off[-1] > 10 * DUMPED_BOUND and np.all(np.diff(h_off[::284]) > 0)  # grows every half orbit
    # when the wheels would reach their capacity, extrapolated from the secular growth: a few months of orbits
    m_off, m_on = compute_metrics(off).as_dict(), compute_metrics(on).as_dict()
    assert m_off["t_speed_limit"] == math.inf and 20 * 5677.0 < m_off["t_saturation_est"] < 1e4 * 5677.0
    assert m_on["t_saturation_est"] == math.inf or m_on["t_saturation_est"] > 10 * m_off["t_saturation_est"]
    # without dumping, the body holds still, so G h_w = H_B = C_BN (H_N(0) + ledger): the ledger predicts it
    G = np.asarray(s.wheels.axes)
    pred = np.array([mrp_to_dcm(sg) @ (off.H_N[0] + L - off.ledger_N[0]) for sg, L in zip(off.sigma_BN, off.ledger_N)])
    body = np.array([mrp_to_dcm(sg) @ H for sg, H in zip(off.sigma_BN, off.H_N)])
    assert_close_to_signal(body, pred, INVARIANT_RTOL, "H_B vs ledger")
    assert_close_to_signal((G @ off.h_w.T).T, pred, 1e-3, "G h_w vs ledger", floor=1.0)


def test_simulate_warns_when_the_wheels_sat_at_their_speed_limit(tmp_path, capsys):
    from flexsat.cli import main

    f = tmp_path / "sat.toml"
    f.write_text('base = "S2"\nname = "sat"\n[wheels]\nOmega_max = 1.0\n[sim]\nt_final = 10.0\ndt_log = 0.1\n')
    assert main(["simulate", str(f), "--out", str(tmp_path / "out")]) == 0
    cap = capsys.readouterr()
    assert "flexsat: warning: the wheels were at their" in cap.err and "speed limit" in cap.err
    assert "frac_speed_limit" in cap.out
    f2 = tmp_path / "free.toml"
    f2.write_text('base = "S2"\nname = "free"\n[sim]\nt_final = 2.0\n')
    assert main(["simulate", str(f2), "--out", str(tmp_path / "out2")]) == 0
    assert "warning" not in capsys.readouterr().err
