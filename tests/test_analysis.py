"""Linear models, margins, standard controllers and tuning (docs/analysis.md).

Reference values: the Jacobians against central differences of the compiled plant derivative; the margins against
python-control's ``stability_margins`` and against the loop's own frequency response at the reported crossings;
the LQR gain against SciPy's discrete Riccati solution through python-control's ``dlqr``.
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flexsat.analysis.checks import chirp_check, jacobian_check
from flexsat.analysis.linear import OperatingPoint, linearize_plant
from flexsat.analysis.loops import analysis_plant, closed_loop, loop_system
from flexsat.config import load_builtin, load_scenario
from flexsat.control.allocation import pseudo_inverse
from flexsat.dynamics.plant import Plant

REPO = Path(__file__).resolve().parents[1]
BUS = REPO / "examples" / "bus_150kg.toml"


@pytest.fixture(scope="module")
def bus():
    return load_scenario(BUS)


@pytest.mark.parametrize("name", ["S0", "S2", "bus"])
def test_linearisation_matches_central_differences_of_the_plant_derivative(name, bus):
    """The analytic Jacobian (hub, modes, wheels with the dc motor's current loop, the piezo loop) equals central
    differences of Plant.derivative to 1e-7 relative, at rest and with spinning wheels at an attitude."""
    scn = bus if name == "bus" else load_builtin(name)
    p = Plant.from_scenario(scn)
    for op in (OperatingPoint(), OperatingPoint(sigma_BN=(0.1, -0.2, 0.05),
                                                Omega=tuple(np.linspace(50.0, -80.0, p.n_wheels)))):
        lin = linearize_plant(p, op)
        ea, eb = jacobian_check(p, lin)
        assert ea < 1e-7 and eb < 1e-7, (name, op, ea, eb)


def test_linearisation_has_named_states_inputs_outputs_with_units(bus):
    pytest.importorskip("control")
    p, lin = analysis_plant(bus)
    sys = lin.to_control()
    assert sys.state_labels[:3] == ["sigma_BN[0]", "sigma_BN[1]", "sigma_BN[2]"]
    assert sys.input_labels[0] == "tau_cmd[0]" and sys.output_labels[-1] == "Omega[3]"
    assert len(lin.state_units) == lin.A.shape[0] and lin.input_units[0] == "N m"
    # the rigid hub responds to a wheel command with omega_dot = -M^-1 g_1 tau (Basilisk sign)
    assert np.allclose(lin.B[3:6, 0], -p.M_inv @ p.G[:, 0], rtol=1e-12)


def test_small_amplitude_chirp_of_the_nonlinear_plant_matches_the_linear_model(bus):
    """A 1e-3 N m chirp to a third of the 100 Hz control rate: within 0.5 dB and 5 deg of the linear model."""
    p, lin = analysis_plant(bus)
    # the ring-down lasts 400 s = 6.3 structural decay times of mode 1, so that the record ends at rest
    c = chirp_check(p, lin, pseudo_inverse(np.asarray(bus.wheels.axes)), axis=0, t_chirp=60.0, t_ring=400.0,
                    dt=2e-3, f_hi=1.0 / (3.0 * bus.controller.dt_c))
    assert c.bins > 1000
    assert c.max_db < 0.5 and c.max_deg < 5.0, c


@pytest.mark.parametrize("kind", ["pd", "lqr", "hybrid"])
def test_margins_equal_python_control_and_the_loop_at_its_crossings(kind, bus):
    ct = pytest.importorskip("control")
    from flexsat.analysis.margins import analyze, frequency_grid

    scn = replace(bus, controller=replace(bus.controller, kind=kind))
    ls = loop_system(scn)
    res = analyze(ls, scn.analysis)
    assert len(res.loops) == 6
    for lm in res.loops:
        sys = lm.loop.to_control()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gm, pm, _, wg, wp, _ = ct.stability_margins(ct.frd(sys, frequency_grid(ls.dt, ls.modes)))
        assert lm.pm_deg == pm and (lm.gm_db == 20 * np.log10(gm) or (np.isinf(gm) and np.isinf(lm.gm_db)))
        # independent: at the reported crossover |L| = 1 and arg L = pm - 180 (python-control's evalfr)
        h = complex(ct.evalfr(sys, np.exp(1j * lm.w_pm * ls.dt)))
        assert abs(abs(h) - 1.0) < 1e-3
        assert abs(np.degrees(np.angle(h)) - (lm.pm_deg - 180.0)) < 0.05
    poles = np.abs(np.linalg.eigvals(closed_loop(ls)))
    assert np.max(poles) < 1.0  # the conserved momentum removed, the loop is asymptotically stable
    # the controller's and the closed loop's StateSpace: closing python-control's feedback gives the same poles
    cl = ct.feedback(ls.plant.to_control(), ls.controller_model().to_control(), sign=+1)
    np.testing.assert_allclose(np.sort_complex(ct.poles(cl)), np.sort_complex(np.linalg.eigvals(closed_loop(ls))),
                               rtol=1e-6, atol=1e-9)
    assert ls.closed_loop_model().to_control().nstates == closed_loop(ls).shape[0]


def test_lqr_gain_is_python_controls_dlqr_on_the_same_model(bus):
    ct = pytest.importorskip("control")
    from flexsat.control.standard import LQRController, design_model

    scn = replace(bus, controller=replace(bus.controller, kind="lqr"))
    ctl = LQRController.from_scenario(scn)
    A, B = design_model(scn)
    sysd = ct.c2d(ct.ss(A, B, np.eye(A.shape[0]), 0), scn.controller.dt_c, "zoh")
    K, _, _ = ct.dlqr(sysd.A, sysd.B, ctl.Q, ctl.R)
    np.testing.assert_allclose(ctl.K_lqr, K, rtol=1e-6, atol=1e-9 * np.max(np.abs(K)))


def test_pd_kernel_is_the_mrp_feedback_law_and_scale_allocation_keeps_the_direction(bus):
    from flexsat.control.base import Measurement
    from flexsat.control.standard import PDController

    scn = replace(bus, controller=replace(bus.controller, kind="pd"))
    ctl = PDController.from_scenario(scn)
    rng = np.random.default_rng(3)
    sig, w, h = 0.01 * rng.normal(size=3), 1e-3 * rng.normal(size=3), 0.1 * rng.normal(size=4)
    wr, dwr = 1e-3 * rng.normal(size=3), 1e-5 * rng.normal(size=3)
    m = Measurement(sigma_BN=sig, omega_BN_B=w, eta=np.zeros(2), eta_dot=np.zeros(2), h_w=h, Omega=np.zeros(4),
                    sigma_BR=sig, omega_RN_B=wr, domega_RN_B=dwr)
    ctl.reset(0.0, m)
    out = ctl.update(0.0, m)
    G, J = ctl.allocation.G, ctl.J_b
    u = (-ctl.K * sig - ctl.P * (w - wr) + np.cross(w, J @ w + G @ h) + J @ (dwr - np.cross(w, wr)))
    np.testing.assert_allclose(out.u_c_raw, u, rtol=1e-12, atol=1e-15)
    big = replace(m, sigma_BR=np.array([0.3, -0.2, 0.1]))
    o2 = ctl.update(0.0, big)
    assert np.max(np.abs(o2.tau_cmd)) <= ctl.allocation.tau_max * (1 + 1e-12)
    c = np.dot(o2.u_c, o2.u_c_raw) / (np.linalg.norm(o2.u_c) * np.linalg.norm(o2.u_c_raw))
    assert c > 1 - 1e-12 and np.linalg.norm(o2.u_c) < np.linalg.norm(o2.u_c_raw)


def test_tuning_rules_follow_the_spacecraft_and_paper_scenarios_keep_their_gains(bus):
    from flexsat.control.tuning import bandwidth, pd_tuning, tuned_scenario

    s2 = load_builtin("S2")
    assert tuned_scenario(s2) is s2  # tuning.mode = "auto": the hybrid as printed
    w, why = bandwidth(bus)
    assert "authority" in why and w < 3.14 / 5.0
    tu = pd_tuning(bus)
    J = np.diag(np.asarray(bus.spacecraft.J_s))
    np.testing.assert_allclose(tu.values["standard.K"], 4 * J * w * w, rtol=1e-12)
    # ten times the torque authority with the same inertia: faster (the torque rule scales with sqrt(tau_max)),
    # until another rule binds (here the momentum authority of the same wheels)
    fast = replace(bus, wheels=replace(bus.wheels, tau_max=5.0))
    w2, why2 = bandwidth(fast)
    assert w < w2 <= w * np.sqrt(10.0) * (1 + 1e-12) and "torque" not in why2
    slow = replace(bus, wheels=replace(bus.wheels, tau_max=0.05))
    assert bandwidth(slow)[0] == pytest.approx(w / np.sqrt(10.0), rel=1e-12)


def test_analyze_cli_writes_the_report_and_exits_by_the_rules(tmp_path, capsys):
    pytest.importorskip("control")
    from flexsat.cli import main

    rc = main(["analyze", str(BUS), "--controller", "lqr", "--out", str(tmp_path / "a")])
    assert rc == 0
    for f in ("margins.md", "margins.csv", "poles.md", "report.html", "figures/bode_actuators.png",
              "figures/nichols_sensors.png"):
        assert (tmp_path / "a" / f).is_file()
    assert "data:image/png;base64" in (tmp_path / "a" / "report.html").read_text()
    strict = tmp_path / "strict.toml"
    strict.write_text(f'base = "{BUS}"\n[analysis]\nphase_margin_deg = 80.0\n')
    rc = main(["analyze", str(strict), "--controller", "lqr", "--out", str(tmp_path / "b")])
    assert rc == 1 and "FAIL" in capsys.readouterr().out


def test_analyze_without_python_control_fails_with_one_line_naming_the_extra(tmp_path, capsys, monkeypatch):
    import builtins

    from flexsat.cli import main

    real = builtins.__import__

    def no_control(name, *a, **k):
        if name == "control" or name.startswith("control."):
            raise ImportError("no control")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_control)
    rc = main(["analyze", str(BUS), "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "flexsat[analysis]" in err[0]
    assert not (tmp_path / "x").exists()


def test_tune_prints_a_commented_section_that_loads_back(tmp_path, capsys):
    import tomllib

    from flexsat.cli import main

    assert main(["tune", str(BUS), "--controller", "pd", "--out", str(tmp_path / "t.toml")]) == 0
    text = capsys.readouterr().out
    d = tomllib.loads((tmp_path / "t.toml").read_text())
    assert d["tuning"]["mode"] == "manual" and len(d["standard"]["K"]) == 3
    assert text.count("# 4 J_ii omega_c^2") == 1
    scn = load_scenario(BUS).with_(**{"controller.kind": "pd", "tuning.mode": "manual",
                                      "standard.K": d["standard"]["K"], "standard.P": d["standard"]["P"]})
    from flexsat.control.standard import PDController

    auto = PDController.from_scenario(load_scenario(BUS).with_(**{"controller.kind": "pd"}))
    np.testing.assert_allclose(PDController.from_scenario(scn).K, auto.K, rtol=1e-5)


def test_simulate_names_the_controller_and_where_its_variant_came_from():
    from flexsat.cli.origin import controller_line

    line = controller_line(str(BUS), load_scenario(BUS))
    assert "variant paper (from S0.toml (the base of bus_150kg.toml))" in line


@pytest.mark.slow
def test_lqr_damps_the_first_mode_of_the_bus_within_a_fifth_of_its_structural_decay(bus):
    """The issue's bus: the LQR settles the slew to 0.1 deg, breaches no torque limit and the first mode's decay
    time constant after the slew is at most 64 s / 5 (the PD's is reported beside it in docs/analysis.md)."""
    from flexsat.analysis.decay import modal_decay
    from flexsat.metrics import compute_metrics
    from flexsat.sim import simulate

    scn = bus.with_(**{"controller.kind": "lqr"})
    r = simulate(scn)
    m = compute_metrics(r, scn)
    d = modal_decay(r, scn)
    assert r.success and np.isfinite(m.settle_time) and m.torque_limit_breach == 0.0
    assert d.tau <= d.tau_structural / 5.0, d.tau


@pytest.mark.slow
def test_tuned_hybrid_settles_a_40_deg_slew_with_margins_on_an_authority_limited_spacecraft():
    """S2 with J / 10 and a wheel torque authority / 100 (examples/tuned_hybrid/small_40deg.toml), tuning.mode =
    "spacecraft" and nothing else: the lifted loop meets the [analysis] rules and the slew settles to 0.1 deg."""
    from flexsat.analysis.margins import analyze
    from flexsat.control.tuning import bandwidth
    from flexsat.metrics import compute_metrics
    from flexsat.sim import simulate

    scn = load_scenario(REPO / "examples" / "tuned_hybrid" / "small_40deg.toml")
    assert "torque authority" in bandwidth(scn)[1]
    res = analyze(loop_system(scn), scn.analysis, use_control=False)
    assert res.passed, [c for c in res.checks if not c[3]]
    r = simulate(scn)
    m = compute_metrics(r, scn)
    assert r.success and m.settle_time < scn.sim.t_final and m.torque_limit_breach == 0.0
