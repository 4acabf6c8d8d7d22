"""SimResult export, persistence with provenance, and the simulate command (issue 3, items 8 and 10)."""

import json
from dataclasses import replace

import numpy as np
import pytest
from conftest import IDENTITY_RTOL, assert_close_to_signal

from flexsat.cli import main
from flexsat.config import dumps_scenario, load_builtin, scenario_diff
from flexsat.metrics import compute_metrics
from flexsat.sim import SimResult, simulate


@pytest.fixture(scope="module")
def short_run():
    scn = load_builtin("S2")
    scn = replace(scn, wheels=replace(scn.wheels, actuator="dc_motor"), sim=replace(scn.sim, t_final=3.0, dt=1e-3))
    return scn, simulate(scn)


def test_result_has_every_signal(short_run):
    scn, res = short_run
    n = len(res.t)
    assert n == int(round(scn.sim.t_final / scn.sim.dt_log)) + 1
    for name in ("sigma_BN", "omega_BN_B", "u_c", "u_delivered", "u_p", "v", "v_eff", "xi_hat", "d", "H_N", "euler_deg"):
        assert getattr(res, name).shape == (n, 3), name
    assert res.eta.shape == (n, 3) and res.h_w.shape == (n, 3) and res.Omega.shape == (n, 3)
    assert res.i_a.shape == (n, 3) and res.voltage.shape == (n, 3)  # dc_motor: currents and voltages
    assert np.all(np.abs(res.voltage) <= scn.wheels.e_max + 1e-12)
    # per-MPC-step records: one per t_s
    assert len(res.mpc["t"]) == int(round(scn.sim.t_final / scn.controller.t_s)) + 1
    assert set(res.mpc) >= {"status", "iterations", "active_set_size", "branch", "solve_time", "V", "lyapunov_active"}
    # the delivered torque is the faulted command: |u_i| <= e_i tau_max (+ friction residual, deviations I1)
    eff = np.asarray(scn.faults.effectiveness)
    assert np.all(np.abs(res.u_delivered) <= eff * scn.wheels.tau_max + 1e-3)


def test_to_pandas_columns(short_run):
    _, res = short_run
    df = res.to_pandas()
    for col in ("t", "sigma1", "omega3", "Omega2", "hw1", "eta3", "etadot1", "uc1", "u2", "ia1", "volt3", "euler1", "att_error_deg"):
        assert col in df.columns
    assert len(df) == len(res.t)


def test_save_load_round_trip(short_run, tmp_path):
    scn, res = short_run
    res.save(tmp_path / "run")
    meta = json.loads((tmp_path / "run" / "result.json").read_text())
    assert meta["flexsat_version"] and meta["scenario_name"] == "S2"
    back = SimResult.load(tmp_path / "run")
    assert not scenario_diff(back.scenario, scn)
    for name in ("t", "sigma_BN", "omega_BN_B", "eta", "h_w", "u_c", "u_delivered", "xi_hat", "i_a"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name), err_msg=name)
    for k in res.mpc:
        np.testing.assert_array_equal(back.mpc[k], res.mpc[k], err_msg=k)
    assert compute_metrics(back).as_dict().keys() == compute_metrics(res).as_dict().keys()


def test_same_scenario_same_result_bit_for_bit(short_run):
    scn, res = short_run
    again = simulate(scn)
    np.testing.assert_array_equal(again.sigma_BN, res.sigma_BN)
    np.testing.assert_array_equal(again.u_c, res.u_c)


def test_controller_sees_nominal_model_only(short_run):
    """Scenario uncertainty must act on the plant only (docs/model.md §2.7): changing it changes the plant, not the controller."""
    from flexsat.sim import build_controller, build_plant

    scn, _ = short_run
    a = build_controller(scn)
    b = build_controller(replace(scn, uncertainty=replace(scn.uncertainty, inertia_scale=0.7)))
    np.testing.assert_array_equal(a.model.M, b.model.M)
    G = np.asarray(scn.wheels.axes)
    assert_close_to_signal(a.model.J_b, scn.spacecraft.J_s - G @ np.diag(scn.wheels.I_w) @ G.T, IDENTITY_RTOL, "J_b")
    pa, pb = build_plant(scn), build_plant(replace(scn, uncertainty=replace(scn.uncertainty, inertia_scale=0.7)))
    assert not np.allclose(pa.J_b, pb.J_b)


def test_simulate_cli_writes_result_and_metrics(tmp_path, capsys):
    toml = tmp_path / "s.toml"
    toml.write_text('base = "S1"\nname = "S1_short"\n[sim]\nt_final = 2.0\n[wheels]\nactuator = "ideal"\n[sim.x]\n')
    rc = main(["simulate", str(toml), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and "sim.x" in err
    toml.write_text('base = "S1"\nname = "S1_short"\n[sim]\nt_final = 2.0\ndt = 0.01\n[wheels]\nactuator = "ideal"\n')
    rc = main(["simulate", str(toml), "--out", str(tmp_path / "o")])
    out = capsys.readouterr().out
    assert rc == 0
    assert "settle_2pct_phi" in out
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert "t_min_phi" in m and "peak_torque" in m
    assert (tmp_path / "o" / "trajectory.parquet").exists()


def test_bad_controller_settings_are_one_line_errors(tmp_path, capsys):
    cases = {
        "controller.N_p": "[controller]\nN_p = 0\n",
        "controller.Q": "[controller]\nQ = [-1.0, 1.0, 1.0, 1.0, 1.0, 1.0]\n",
        "faults.bias": "[faults]\nbias = [6.0, 0.0, 0.0]\n",
    }
    for field, body in cases.items():
        f = tmp_path / "bad.toml"
        f.write_text('base = "S0"\n' + body)
        rc = main(["simulate", str(f), "--out", str(tmp_path / "o2")])
        err = capsys.readouterr().err.strip()
        assert rc == 2, field
        assert "Traceback" not in err and len(err.splitlines()) == 1
        assert field.split(".")[0] in err, (field, err)
