"""The closed loop flown on estimates (navigation.mode = "estimated"): reproducible, close to the truth,
and the default (truth) loop untouched."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flexsat.config import load_builtin, validate_scenario
from flexsat.navigation.metrics import pointing_summary
from flexsat.sim import simulate

T_FINAL = 4.0


def _s2(**sensors):
    s = load_builtin("S2")
    s = replace(s, wheels=replace(s.wheels, actuator="ideal"), sim=replace(s.sim, dt=0.01, t_final=T_FINAL))
    sn = replace(s.sensors, kind="modelled", **sensors)
    s = replace(s, sensors=sn, navigation=replace(s.navigation, mode="estimated"))
    validate_scenario(s)
    return s


@pytest.fixture(scope="module")
def estimated_run():
    return simulate(_s2())


def test_modelled_sensors_with_truth_feedback_leave_the_loop_bit_identical():
    est = _s2()
    truth = replace(est, navigation=replace(est.navigation, mode="truth"))
    plain = replace(truth, sensors=replace(truth.sensors, kind="ideal"))
    a, b = simulate(truth), simulate(plain)
    assert a.navigation is None and b.navigation is None
    for name in ("sigma_BN", "omega_BN_B", "eta", "tau_cmd"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_estimates_track_the_truth(estimated_run):
    r = estimated_run
    assert r.status == "ok"
    nv = r.navigation
    n = len(r.t)
    assert all(v.shape[0] == n for v in nv.values())
    ke = nv["knowledge_error_arcsec"]
    # boresight along body z: 5 arcsec across it (x, y) at 4 Hz with a 0.005 deg/sqrt(h) gyro, 40 about it
    assert np.sqrt(np.mean(ke[:, :2] ** 2)) < 8.0
    assert np.sqrt(np.mean(ke[:, 2] ** 2)) < 60.0
    # the 3-sigma attitude bound of the filter covers the error most of the time
    sig3 = 3.0 * np.sqrt(nv["P_att_beta_diag"][:, :3]) * 180 / np.pi * 3600
    assert np.mean(np.abs(nv["knowledge_error_arcsec"]) <= sig3) > 0.95
    # modal estimates: the error is a small part of the modal motion
    err = nv["eta_hat"] - r.eta
    assert np.sqrt(np.mean(err[n // 2:] ** 2)) < 0.05 * np.max(np.abs(r.eta))
    # rate estimate within the gyro noise level
    w_err = nv["omega_hat"] - r.omega_BN_B
    assert np.sqrt(np.mean(w_err**2)) < 1e-4


def test_a_run_on_estimates_is_reproducible_and_the_seed_moves_the_noise(estimated_run):
    again = simulate(_s2())
    assert np.array_equal(again.sigma_BN, estimated_run.sigma_BN)
    assert np.array_equal(again.navigation["sigma_hat"], estimated_run.navigation["sigma_hat"])
    other = simulate(replace(_s2(), sensors=replace(_s2().sensors, seed=1)))
    assert not np.array_equal(other.navigation["sigma_hat"], estimated_run.navigation["sigma_hat"])


def test_star_tracker_latency_and_outage_are_handled():
    st = replace(load_builtin("S2").sensors.star_tracker, latency=0.05, outage_start=(1.0,), outage_end=(2.0,))
    r = simulate(_s2(star_tracker=st))
    assert r.status == "ok"
    nis = r.navigation["nis_star_tracker"]
    t = r.t
    # no update delivered inside the outage (samples at 1.0 .. 1.75 s are not taken; 0.75 s + 50 ms arrives)
    assert not np.any(np.isfinite(nis[(t > 0.85) & (t < 2.0)]))
    assert np.any(np.isfinite(nis[(t >= 2.0) & (t < 2.2)]))
    # the covariance grows during the outage and shrinks after it
    P = r.navigation["P_att_beta_diag"][:, 0]
    i1, i2, i3 = np.searchsorted(t, [1.0, 1.99, 2.5])
    assert P[i2] > P[i1] and P[i3] < P[i2]


def test_pointing_summary_of_truth_and_estimates(estimated_run):
    m = pointing_summary(estimated_run, t_from=1.0)
    assert np.isfinite(m["ape_p"]) and np.isfinite(m["rpe_p"]) and np.isfinite(m["ke_p"])
    r = estimated_run
    sel = r.t >= 1.0
    ape = 4.0 * np.arctan(np.linalg.norm(r.sigma_BR[sel], axis=1)) * 180 / np.pi * 3600
    assert m["ape_p"] == pytest.approx(np.percentile(ape, 95), rel=1e-9)
    truth = replace(_s2(), navigation=replace(_s2().navigation, mode="truth"))
    mt = pointing_summary(simulate(truth), t_from=1.0)
    assert np.isnan(mt["ke_p"])


def test_navigation_figures(estimated_run):
    from flexsat.report.figures import figure_to_png
    from flexsat.report.navigation_figures import plot_estimation_errors, plot_pointing_spectrum

    fig, axes = plot_estimation_errors(estimated_run, label="S2")
    assert axes.shape == (4, 1) and len(axes[0, 0].lines) == 3
    assert figure_to_png(fig)[:4] == b"\x89PNG"
    fig, axes = plot_pointing_spectrum(estimated_run, t_from=1.0)
    assert len(axes[0, 0].lines) == 3
    truth = simulate(replace(_s2(), navigation=replace(_s2().navigation, mode="truth")))
    with pytest.raises(ValueError, match="no estimates"):
        plot_estimation_errors(truth)


def test_a_planned_slew_flown_on_estimates_reaches_its_target():
    """The tracking error the controller sees is that of the estimated attitude (S2_shaped's slew)."""
    s = load_builtin("S2_shaped")
    s = replace(s, wheels=replace(s.wheels, actuator="ideal"), sim=replace(s.sim, dt=0.01, t_final=60.0),
                sensors=replace(s.sensors, kind="modelled"), navigation=replace(s.navigation, mode="estimated"))
    validate_scenario(s)
    r = simulate(s)
    assert r.status == "ok"
    assert r.att_error_deg[-1] < 0.01  # the true error against the target, degrees
    ke = r.navigation["knowledge_error_arcsec"]
    assert np.sqrt(np.mean(ke[:, :2] ** 2)) < 8.0


def test_save_writes_the_estimates(estimated_run, tmp_path):
    import pyarrow.parquet as pq

    estimated_run.save(tmp_path)
    tab = pq.read_table(tmp_path / "navigation.parquet").to_pydict()
    assert np.array_equal(tab["sigma_hat1"], estimated_run.navigation["sigma_hat"][:, 0])
    assert np.array_equal(tab["t"], estimated_run.t)
    assert "knowledge_error_arcsec3" in tab and "nis_modal" in tab


def test_load_reads_the_estimates_back(estimated_run, tmp_path):
    from flexsat.sim import SimResult

    estimated_run.save(tmp_path)
    back = SimResult.load(tmp_path)
    assert back.navigation.keys() == estimated_run.navigation.keys()
    for k, v in estimated_run.navigation.items():  # the same numbers through Parquet: bit equality
        assert np.array_equal(back.navigation[k], np.asarray(v, dtype=float), equal_nan=True), k


def test_simulate_cli_reports_pointing_metrics_of_a_run_on_estimates(tmp_path, capsys):
    import json

    from flexsat.cli import main

    scn = tmp_path / "nav.toml"
    scn.write_text('base = "S2"\nname = "S2_nav"\n[sensors]\nkind = "modelled"\n[navigation]\nmode = "estimated"\n',
                   encoding="utf-8")
    assert main(["simulate", str(scn), "--out", str(tmp_path / "out"), "--t-final", "45"]) == 0
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert 25.0 < m["hold_from_s"] < 45.0  # the slowest axis settles near 29 s
    # a few arcsec of knowledge error with the default suite; the hold phase starts when every axis is inside its
    # 0.1 deg band, so its APE stays below 0.1 deg = 360 arcsec
    assert 0.5 < m["knowledge_p95_arcsec"] < 30.0 and 0.5 < m["ape_p95_arcsec"] <= 360.0
    assert m["rpe_p95_arcsec"] < m["ape_p95_arcsec"]
    assert "ape_p95_arcsec" in capsys.readouterr().out


def test_modal_observer_is_consistent_in_the_faulted_slew_and_estimates_the_torque_mismatch():
    """S2's first 20 s: the torque saturates at 5 N m while the actuators deliver 60/50/40 % of it to a spacecraft
    30 % heavier than the nominal model. With the torque-mismatch state the modal NIS is that of a consistent
    filter (mean within 20 % of 3, 95 % band per sample); without it (torque_mismatch_sigma = 0, white torque
    noise only) the mean NIS is above 10. The estimated mismatch at saturation is the rigid-body
    estimate -(1 - E_i / s) u_c (E_i the effectiveness, s = 1.3 the inertia scale) within 0.15 u_c."""
    from flexsat.navigation import metrics

    def run(**nav):
        s = replace(_s2(), sim=replace(_s2().sim, t_final=20.0))
        s = replace(s, navigation=replace(s.navigation, **nav))
        validate_scenario(s)
        return simulate(s)

    r = run()
    nis = r.navigation["nis_modal"][1:]
    lo, hi = metrics.chi2_band(3, 1)
    assert 0.8 * 3 < nis.mean() < 1.2 * 3
    assert np.mean((nis >= lo) & (nis <= hi)) >= 0.93
    E, s = np.asarray(r.scenario.faults.effectiveness), r.scenario.uncertainty.inertia_scale
    d_hat, u_c = r.navigation["torque_mismatch_hat"], r.u_c
    for i in range(3):
        sat = (np.abs(u_c[:, i]) > 0.999 * r.scenario.wheels.tau_max) & (r.t > 2.0)
        assert np.sum(sat) > 500
        assert abs(np.mean(d_hat[sat, i] / u_c[sat, i]) + (1 - E[i] / s)) < 0.15, i
    old = run(torque_mismatch_sigma=0.0)
    assert np.nanmean(old.navigation["nis_modal"][1:]) > 10.0
    assert np.all(np.isnan(old.navigation["torque_mismatch_hat"]))
