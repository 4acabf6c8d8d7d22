"""Wheel imbalance (Basilisk ``JitterSimple``, docs/momentum.md "Wheel imbalance (jitter)") as physics.

The torque is the closed form ``sum_i Omega_i^2 (U_s,i r_i x w2_i(theta_i) + U_d,i w2_i(theta_i))``; its
frequency is the wheel speed and its size ``U_d Omega^2`` / ``U_s Omega^2 |r x w2|``; the wheel angle
integrates the wheel speed; the ledger still closes (the torque is external); off, nothing changes (the
golden runs check that against stored data; here: imbalance on with zero imbalance is bit for bit the run
without it). The Basilisk cross-check is in tests/test_basilisk_env.py.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from flexsat import config as cfg
from flexsat.dynamics.inputs import InputSchedule
from flexsat.dynamics.integrate import integrate
from flexsat.dynamics.plant import Plant, wheel_frame_axes
from flexsat.params import FlexModes, InitialState, ParameterError, Scenario, ScenarioErrors, Spacecraft, Wheels
from flexsat.sim import simulate

RIGID = FlexModes(omega_f=np.zeros(0), zeta=np.zeros(0), delta=np.zeros((0, 3)), delta_p=np.zeros((0, 3)))
G3 = np.array([[0.6, 0.0, 0.8], [0.0, 1.0, 0.0], [-0.8, 0.0, 0.6]]).T.copy()


def _plant(U_s, U_d, r=np.zeros((3, 3)), w2=np.zeros((3, 3)), spacecraft=None, **wheels):
    wh = Wheels(axes=G3, I_w=np.full(3, 0.05), actuator="ideal", tau_max=math.inf, b=0.0, imbalance="jitter_simple",
                U_s=np.asarray(U_s, float), U_d=np.asarray(U_d, float), r_WB_B=np.asarray(r, float),
                w2Hat0_B=np.asarray(w2, float), **wheels)
    sc = spacecraft if spacecraft is not None else Spacecraft(J_s=np.diag([350.0, 270.0, 190.0]), modes=RIGID)
    return Plant(sc, wh)


def _initial(Omega, theta=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), n_modes=0):
    return InitialState(attitude_kind="mrp", attitude=np.zeros(3), omega_BN_B=np.asarray(omega, float),
                        eta=np.zeros(n_modes), eta_dot=np.zeros(n_modes), Omega=np.asarray(Omega, float),
                        i_a=np.zeros(3), theta_w=np.asarray(theta, float))


def test_default_wheel_frame_is_basilisks_rw_factory_choice():
    """Zero rows: g x e_x normalised, g x e_y when g is within 0.01 of e_x (Basilisk simIncludeRW); W3 = g x W2."""
    G = np.column_stack([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.6, 0.0, 0.8]])
    W2, W3 = wheel_frame_axes(G, np.zeros((3, 3)))
    assert np.allclose(W2[0], [0.0, 0.0, 1.0]) and np.allclose(W2[1], [0.0, 0.0, -1.0])  # e_x: g x e_y
    assert np.allclose(W2[2], [0.0, 1.0, 0.0])
    for i in range(3):
        R = np.column_stack([G[:, i], W2[i], W3[i]])
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-15) and np.isclose(np.linalg.det(R), 1.0)


def test_torque_is_the_closed_form_at_any_angle():
    """T = Omega^2 (U_s r x w2 + U_d w2), w2 = cos(theta) W2 + sin(theta) W3, summed over the wheels (1e-15)."""
    rng = np.random.default_rng(3)
    U_s, U_d, r = rng.uniform(0, 1e-4, 3), rng.uniform(0, 1e-5, 3), rng.uniform(-0.5, 0.5, (3, 3))
    plant = _plant(U_s, U_d, r)
    W2, W3 = wheel_frame_axes(G3, np.zeros((3, 3)))
    for _ in range(5):
        Om, th, w = rng.uniform(-400, 400, 3), rng.uniform(-50, 50, 3), rng.uniform(-0.1, 0.1, 3)
        x = plant.initial_state(_initial(Om, th, w))
        want = np.zeros(3)
        for i in range(3):
            w2 = math.cos(th[i]) * W2[i] + math.sin(th[i]) * W3[i]
            want += Om[i] ** 2 * (U_s[i] * np.cross(r[i], w2) + U_d[i] * w2)
        got = plant.jitter_torque(x)
        assert np.allclose(got, want, rtol=0, atol=1e-15 * np.max(np.abs(want)) * 10)
        # it enters the hub equation as an external torque: omega_dot differs by M^-1 T from the balanced plant
        xd = plant.derivative(0.0, x, np.zeros(3))
        xd0 = _plant(np.zeros(3), np.zeros(3), r).derivative(0.0, x, np.zeros(3))
        assert np.allclose(xd[3:6] - xd0[3:6], plant.M_inv @ want, rtol=1e-12, atol=1e-18)
        assert np.allclose(xd[plant.layout.theta_w], plant.wheel_speed(x), rtol=1e-15)


def _coast(plant, Omega, t_final=2.0, dt=1e-3, dt_out=1e-3, theta=(0.0, 0.0, 0.0)):
    x0 = plant.initial_state(_initial(Omega, theta))
    tr = integrate(plant, x0, InputSchedule.constant(3, np.zeros(3)), t_final, dt=dt, dt_out=dt_out)
    T = np.array([plant.jitter_torque(x) for x in tr.x])
    return tr, T


def test_torque_frequency_is_the_wheel_speed_and_its_size_U_Omega_squared():
    """One wheel imbalanced at Omega = 200 rad/s: the FFT peak of each torque component lies at Omega / 2 pi
    (to the bin width 1/T); |T| = U_d Omega^2 (dynamic, r = 0) and U_s Omega^2 |r x w2| (static, r along g: |r x w2|
    = |r|), both to the small change of Omega as the hub turns (1e-6 relative), and T stays perpendicular to g."""
    Om0 = np.array([200.0, 0.0, 0.0])
    t_final, dt = 4.0, 1e-3
    for U_s, U_d, r, size in ((0.0, 5e-6, np.zeros(3), 5e-6), (5e-5, 0.0, 0.4 * G3[:, 0], 5e-5 * 0.4)):
        plant = _plant([U_s, 0.0, 0.0], [U_d, 0.0, 0.0], np.vstack([r, np.zeros((2, 3))]))
        tr, T = _coast(plant, Om0, t_final, dt, dt)
        Om = tr.Omega[:, 0]
        assert np.max(np.abs(Om - Om0[0])) < 1e-6 * Om0[0]
        assert np.allclose(np.linalg.norm(T, axis=1), size * Om**2, rtol=1e-12)
        assert np.max(np.abs(T @ G3[:, 0])) < 1e-12 * size * Om0[0] ** 2
        f = np.fft.rfftfreq(T.shape[0] - 1, dt)
        for k in range(3):
            if np.ptp(T[:, k]) < 1e-3 * size * Om0[0] ** 2:
                continue  # the component along g is zero
            peak = f[np.argmax(np.abs(np.fft.rfft(T[:-1, k] - np.mean(T[:-1, k]))))]
            assert abs(peak - Om0[0] / (2 * math.pi)) <= 1.0 / t_final


def test_wheel_angle_integrates_the_wheel_speed():
    """theta(t) = theta(0) + int_0^t Omega dt (trapezoid on a 1 ms grid of a varying Omega: to 1e-9 relative)."""
    plant = _plant([3e-5, 1e-5, 2e-5], [2e-6, 4e-6, 1e-6], np.full((3, 3), 0.3))
    x0 = plant.initial_state(_initial([150.0, -80.0, 60.0], theta=(0.3, -1.0, 2.0), omega=(0.02, 0.0, -0.01)))
    rows = np.linspace(0.0, 3.0, 7)
    sched = InputSchedule.from_arrays(rows, np.random.default_rng(1).uniform(-0.2, 0.2, (7, 3)))
    tr = integrate(plant, x0, sched, 3.0, dt=1e-3, dt_out=1e-3)
    assert np.ptp(tr.Omega[:, 0]) > 1.0  # the wheels are driven: Omega varies
    integral = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (tr.Omega[1:] + tr.Omega[:-1]) * 1e-3, axis=0)])
    want = tr.theta_w[0] + integral
    assert np.array_equal(tr.theta_w[0], [0.3, -1.0, 2.0])
    assert np.max(np.abs(tr.theta_w - want)) < 1e-9 * np.max(np.abs(want))


def test_momentum_ledger_holds_with_the_imbalance_on():
    """H_N(t) - H_N(0) = ledger(t): the imbalance torque is external (not momentum-conserving, as in Basilisk's
    simple model), and the ledger integrates it with the state. The flexible S2 spacecraft, dc_motor wheels,
    eq78 disturbance and a driven wheel: residual at RK4 accuracy, < 1e-9 of the impulse, while the imbalance
    alone moves H_N by far more."""
    scn = cfg.load_builtin("S2")
    w = replace(scn.wheels, imbalance="jitter_simple", U_s=np.array([5e-5, 3e-5, 1e-4]),
                U_d=np.array([5e-6, 1e-5, 2e-6]), r_WB_B=np.array([[0.4, 0.1, -0.2], [0.0, 0.5, 0.3], [-0.3, 0.2, 0.6]]))
    plant = Plant(scn.truth_spacecraft(), w, None, scn.faults, scn.disturbance)
    nm = scn.spacecraft.modes.n_modes
    x0 = plant.initial_state(replace(_initial([40.0, -60.0, 80.0], omega=(0.01, -0.02, 0.005), n_modes=nm),
                                     eta=np.array([0.05, -0.02, 0.01])))
    tr = integrate(plant, x0, InputSchedule.constant(3, [0.5, -0.3, 0.2]), 3.0, dt=1e-3, dt_out=0.01)
    resid = tr.H_N - tr.H_N[0] - tr.ledger_N
    imp = np.max(np.linalg.norm(tr.ledger_N, axis=1))
    assert np.max(np.linalg.norm(resid, axis=1)) < 1e-9 * imp
    plain = Plant(scn.truth_spacecraft(), replace(w, imbalance="none", U_s=np.zeros(3), U_d=np.zeros(3),
                                                  r_WB_B=np.zeros((3, 3))), None, scn.faults, scn.disturbance)
    tr0 = integrate(plain, x0[:plain.layout.size], InputSchedule.constant(3, [0.5, -0.3, 0.2]), 3.0, dt=1e-3,
                    dt_out=0.01)
    assert np.max(np.linalg.norm(tr.ledger_N - tr0.ledger_N, axis=1)) > 1e-3 * imp


@pytest.fixture(scope="module")
def short_runs():
    scn = cfg.load_builtin("S2")
    scn = replace(scn, sim=replace(scn.sim, t_final=1.0))
    zero = replace(scn, wheels=replace(scn.wheels, imbalance="jitter_simple"))
    on = replace(scn, wheels=replace(scn.wheels, imbalance="jitter_simple", U_s=np.full(3, 1e-4),
                                     U_d=np.full(3, 1e-5), r_WB_B=np.full((3, 3), 0.3)),
                 initial=replace(scn.initial, Omega=np.array([100.0, -150.0, 200.0])))
    return simulate(scn), simulate(zero), simulate(on)


def test_zero_imbalance_is_bit_for_bit_the_run_without_it(short_runs):
    """The model on with U_s = U_d = 0 adds +0.0 to the torque: every common signal equal bit for bit; without
    it the log has no wheel-angle or imbalance-torque column (the default log is unchanged)."""
    off, zero, _ = short_runs
    c_off, c_zero = off.columns(), zero.columns()
    assert not any(k.startswith(("thetaw", "Tjit")) for k in c_off)
    assert set(c_zero) - set(c_off) == {"thetaw1", "thetaw2", "thetaw3", "Tjit1", "Tjit2", "Tjit3"}
    for k, v in c_off.items():
        assert np.array_equal(v, c_zero[k]), k
    assert np.ptp(zero.theta_w) > 0 and not np.any(zero.T_jit)


def test_closed_loop_logs_the_imbalance_torque_of_its_states(short_runs, tmp_path):
    """The log's T_jit is the plant's torque at the logged state; it survives save / load."""
    *_, on = short_runs
    plant = Plant.from_scenario(on.scenario)
    L = plant.layout
    for k in (0, 37, len(on.t) - 1):
        x = np.concatenate([on.sigma_BN[k], on.omega_BN_B[k], on.eta[k], on.eta_dot[k], on.h_w[k], on.i_a[k],
                            on.ledger_N[k], on.theta_w[k]])
        assert x.shape == (L.size,)
        assert np.array_equal(on.T_jit[k], plant.jitter_torque(x))
    assert np.max(np.abs(on.T_jit)) > 1e-2
    from flexsat.sim import SimResult

    back = SimResult.load(on.save(tmp_path / "run"))
    assert np.array_equal(back.theta_w, on.theta_w) and np.array_equal(back.T_jit, on.T_jit)


def test_bad_imbalance_input_is_a_one_line_error():
    base = "[wheels]\nimbalance = \"jitter_simple\"\n"
    cases = (("U_s = [-1e-5, 0.0, 0.0]\n", "wheels.U_s", "must be >= 0"),
             ("U_d = [1e-6, 0.0]\n", "wheels.U_d", "expected shape (3,)"),
             ("r_WB_B = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]\n", "wheels.r_WB_B", "expected shape (3, 3)"),
             ("w2Hat0_B = [[0.6, 0.0, 0.8], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]\n", "wheels.w2Hat0_B",
              "not perpendicular"))
    for text, field, reason in cases:
        with pytest.raises(ScenarioErrors) as ei:
            cfg.loads_scenario(base + text, source="t.toml")
        assert ei.value.field == field and reason in ei.value.reason, str(ei.value)
        assert "\n" not in str(ei.value)
    with pytest.raises(ParameterError, match="wheels.w2Hat0_B: row 0 must be a unit vector perpendicular"):
        _plant(np.zeros(3), np.zeros(3), w2=np.array([[0.6, 0.0, 0.8], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))


def test_four_wheel_layout_resizes_the_neutral_imbalance_rows():
    """A pyramid of 4 wheels inherits the all-zero r_WB_B / w2Hat0_B rows resized to 4 rows, and its plant has
    4 wheel angles after the ledger."""
    scn = cfg.loads_scenario('[wheels]\nlayout = "pyramid"\nI_w = [10.0, 10.0, 10.0, 10.0]\n'
                             'imbalance = "jitter_simple"\nU_d = [1e-6, 1e-6, 1e-6, 1e-6]\n'
                             '[faults]\neffectiveness = [1.0, 1.0, 1.0, 1.0]\nbias = [0.0, 0.0, 0.0, 0.0]\n',
                             source="t.toml")
    assert scn.wheels.r_WB_B.shape == (4, 3) and scn.wheels.w2Hat0_B.shape == (4, 3)
    L = Plant.from_scenario(scn).layout
    assert L.theta_w == slice(L.ledger.stop, L.ledger.stop + 4) and L.size == L.ledger.stop + 4
    assert Scenario().wheels.imbalance == "none"


def test_hold_jitter_measures_the_fast_rate_and_the_pointing_error():
    """A 10 Hz rate of amplitude A on a slow drift: rate_jitter_rms = A / sqrt(2) per axis (the drift removed by
    the centred 1 s moving mean); the pointing error of a known MRP in arcsec; the torque norm's peak."""
    from types import SimpleNamespace

    from flexsat.metrics import hold_jitter

    t = np.arange(0.0, 20.0 + 1e-9, 0.01)
    A = 3e-6
    w = np.column_stack([A * np.sin(2 * np.pi * 10.0 * t) + 1e-4 * t, np.zeros_like(t), np.full_like(t, 2e-3)])
    ang = np.radians(np.where(t >= 5.0, 1.0, 10.0) / 3600.0)  # 1 arcsec in the hold, 10 before it
    sigma = np.column_stack([np.tan(ang / 4), np.zeros_like(t), np.zeros_like(t)])
    T = np.column_stack([np.zeros_like(t), 0.2 * np.cos(t), 0.2 * np.sin(t)])
    out = hold_jitter(SimpleNamespace(t=t, sigma_BR=sigma, omega_BN_B=w, T_jit=T), t_from=5.0)
    # one axis of three; the 101-sample mean keeps 1/101 of the tone (its leakage), the drift is removed exactly
    assert out["rate_jitter_rms"] == pytest.approx(A / math.sqrt(2) / math.sqrt(3) * (1.0 - 1.0 / 101.0), rel=1e-3)
    assert out["err_max_arcsec"] == pytest.approx(1.0, rel=1e-12) and out["err_p95_arcsec"] == pytest.approx(1.0)
    assert out["T_jit_max"] == pytest.approx(0.2, rel=1e-12)
    with pytest.raises(ValueError, match="no hold samples"):
        hold_jitter(SimpleNamespace(t=t, sigma_BR=sigma, omega_BN_B=w, T_jit=T), t_from=30.0)


def test_simulate_cli_reports_the_hold_jitter_with_the_imbalance_on(tmp_path, capsys):
    import json

    from flexsat.cli import main

    assert main(["simulate", "S2_jitter", "--t-final", "40", "--out", str(tmp_path / "on")]) == 0
    m = json.loads((tmp_path / "on" / "metrics.json").read_text())
    assert 0.0 < m["hold_from_s"] < 40.0
    assert m["hold_rate_jitter_rms"] > 0.0 and m["hold_error_p95_arcsec"] > 0.0
    # the numbers are flexsat.metrics.hold_jitter of the saved run over the hold from the 0.1 deg settling
    from flexsat.metrics import hold_jitter
    from flexsat.sim import SimResult

    hj = hold_jitter(SimResult.load(tmp_path / "on"), t_from=m["hold_from_s"])
    assert (m["hold_error_p95_arcsec"], m["hold_rate_jitter_rms"], m["T_jit_max"]) == pytest.approx(
        (hj["err_p95_arcsec"], hj["rate_jitter_rms"], hj["T_jit_max"]), rel=1e-12)
    assert m["T_jit_max"] > 0.0
    assert "hold_rate_jitter_rms" in capsys.readouterr().out
    assert main(["simulate", "S2", "--t-final", "1", "--out", str(tmp_path / "off")]) == 0
    assert "hold_rate_jitter_rms" not in json.loads((tmp_path / "off" / "metrics.json").read_text())
