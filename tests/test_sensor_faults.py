"""Sensor faults (truth side) and the sensor FDIR in the navigation step (docs/fdir.md §6)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from flexsat.config import load_builtin
from flexsat.navigation.sensor_faults import (
    gyro_faults,
    sensor_fault_model,
    star_tracker_blinded,
    star_tracker_frozen,
    strain_faults,
)
from flexsat.params import ParameterError
from flexsat.sim import simulate


@njit(cache=False)
def _gyro(f, t, w):
    gyro_faults(f, t, w)
    return w


@njit(cache=False)
def _star(f, t, C):
    blind = star_tracker_blinded(f, t)
    star_tracker_frozen(f, t, C)
    return blind


@njit(cache=False)
def _strain(f, t, y):
    strain_faults(f, t, y)
    return y


def _base(t_final=8.0, **changes):
    """S2 on estimates with the sensor FDIR on and no fault, ``t_final`` s, plus ``changes`` (dotted paths)."""
    over = {"sensor_faults.gyro_kind": [0.0, 0.0, 0.0], "sim.t_final": t_final}
    over.update({k.replace("__", "."): v for k, v in changes.items()})
    return load_builtin("S2_gyro_fail").with_(over)


def test_the_gyro_faults_act_on_their_axis_in_their_window_only():
    sc = _base(**{"sensor_faults.gyro_kind": [1.0, 2.0, 3.0], "sensor_faults.gyro_onset": [1.0, 1.0, 1.0],
                  "sensor_faults.gyro_end": [2.0, 2.0, 2.0], "sensor_faults.gyro_bias_jump": [0.0, 0.5, 0.0]})
    f = sensor_fault_model(sc)
    before = _gyro(f, 0.99, np.array([0.1, 0.2, 0.3]))
    np.testing.assert_array_equal(before, [0.1, 0.2, 0.3])  # healthy before the onset
    during = _gyro(f, 1.0, np.array([0.4, 0.5, 0.6]))
    assert during[0] == 0.0  # dead
    assert during[1] == pytest.approx(0.5 + math.radians(0.5), abs=1e-15)  # bias jump, deg/s
    assert during[2] == 0.3  # stuck at the last output before the onset
    assert _gyro(f, 1.5, np.array([0.7, 0.8, 0.9]))[2] == 0.3  # ... and held
    np.testing.assert_array_equal(_gyro(f, 2.0, np.array([1.0, 1.1, 1.2])), [1.0, 1.1, 1.2])  # the window's end


def test_a_frozen_star_tracker_repeats_its_first_sample_and_a_blinded_one_takes_none():
    sc = _base(**{"sensor_faults.star_tracker_kind": 1.0, "sensor_faults.star_tracker_onset": 1.0})
    f = sensor_fault_model(sc)
    A, B = np.eye(3), np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    C = A.copy()
    assert not _star(f, 0.5, C) and np.array_equal(C, A)
    C = B.copy()
    _star(f, 1.0, C)
    assert np.array_equal(C, B)  # the first sample of the window goes out, and is latched
    C = A.copy()
    _star(f, 1.25, C)
    assert np.array_equal(C, B)  # then the same sample again, flagged valid
    g = sensor_fault_model(_base(**{"sensor_faults.star_tracker_kind": 2.0, "sensor_faults.star_tracker_onset": 1.0,
                                    "sensor_faults.star_tracker_end": 2.0}))
    assert [_star(g, t, np.eye(3)) for t in (0.9, 1.0, 1.9, 2.0)] == [False, True, True, False]


def test_a_dead_strain_channel_reads_zero():
    f = sensor_fault_model(_base(**{"sensor_faults.strain_kind": [0.0, 1.0, 0.0],
                                    "sensor_faults.strain_onset": [0.0, 3.0, 0.0]}))
    np.testing.assert_array_equal(_strain(f, 2.0, np.array([0.1, 0.2, 0.3])), [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(_strain(f, 3.0, np.array([0.1, 0.2, 0.3])), [0.1, 0.0, 0.3])


def test_without_faults_the_sensors_compile_none_of_it():
    assert sensor_fault_model(_base()) is None


def test_a_fault_changes_nothing_before_its_onset():
    """The healthy sensor models run underneath: the run with a fault at 3 s equals the fault-free run before 3 s."""
    a = simulate(_base(t_final=4.0, **{"sensor_fdir.enabled": False}))
    b = simulate(_base(t_final=4.0, **{"sensor_fdir.enabled": False, "sensor_faults.gyro_kind": [1.0, 0.0, 0.0],
                                       "sensor_faults.gyro_onset": [3.0, 0.0, 0.0]}))
    pre = a.t < 3.0 - 1e-9
    np.testing.assert_array_equal(a.sigma_BN[pre], b.sigma_BN[pre])
    assert not np.array_equal(a.sigma_BN[~pre], b.sigma_BN[~pre])


def _isolations(res):
    return [(e["t"], e["unit"], e["kind"]) for e in res.events if e["event"] == "isolation"]


@pytest.mark.parametrize("changes, unit, onset, max_delay", [
    ({"sensor_faults.gyro_kind": [1.0, 0.0, 0.0], "sensor_faults.gyro_onset": [5.0, 0.0, 0.0]}, "gyro x", 5.0, 0.25),
    ({"sensor_faults.gyro_kind": [0.0, 0.0, 3.0], "sensor_faults.gyro_onset": [0.0, 0.0, 5.0]}, "gyro z", 5.0, 0.25),
    ({"sensor_faults.gyro_kind": [0.0, 2.0, 0.0], "sensor_faults.gyro_onset": [0.0, 5.0, 0.0]}, "gyro y", 5.0, 1.0),
    ({"sensor_faults.star_tracker_kind": 1.0, "sensor_faults.star_tracker_onset": 5.0}, "star tracker", 5.0, 0.3),
    ({"sensor_faults.star_tracker_kind": 2.0, "sensor_faults.star_tracker_onset": 5.0,
      "sensor_faults.star_tracker_end": 7.0}, "star tracker", 5.0, 1.1),
    ({"sensor_faults.strain_kind": [0.0, 1.0, 0.0], "sensor_faults.strain_onset": [0.0, 5.0, 0.0]}, "strain 2", 5.0,
     0.25),
], ids=["gyro_dead", "gyro_stuck", "gyro_bias_jump", "star_tracker_frozen", "star_tracker_blinded", "strain_dead"])
def test_each_sensor_failure_is_detected_and_isolated_to_its_unit(changes, unit, onset, max_delay):
    res = simulate(_base(**changes))
    iso = _isolations(res)
    assert iso, "no isolation"
    t, who, _ = iso[0]
    assert who == unit
    assert onset <= t <= onset + max_delay
    events = {e["event"] for e in res.events if e.get("unit") == unit}
    assert {"onset", "detection", "isolation"} <= events
    if "star_tracker_end" not in str(changes):  # a blinded tracker is not excluded: it comes back (readmission)
        assert "exclusion" in events
    else:
        assert "readmission" in events


@pytest.mark.parametrize("latency", [0.0, 0.05])
def test_no_alarm_on_a_fault_free_run(latency):
    """Also with a star-tracker latency (the increment test compares the gyro's rotation between the sample times)."""
    res = simulate(_base(t_final=20.0, **{"sensors.star_tracker.latency": latency}))
    assert _isolations(res) == []
    assert max(res.provenance["sensor_fdir"]["peak"].values()) < 1.0


@pytest.mark.parametrize("name", ["S2_gyro_fail", "S2_st_frozen"])
def test_excluding_the_failed_sensor_keeps_the_pointing(name):
    """With the failed unit excluded the slew settles as the healthy one does; without, the estimate is lost."""
    on = simulate(load_builtin(name).with_({"sim.t_final": 45.0}))
    off = simulate(load_builtin(name).with_({"sim.t_final": 45.0, "sensor_fdir.enabled": False}))
    late_on, late_off = on.att_error_deg[on.t >= 40.0], off.att_error_deg[off.t >= 40.0]
    assert late_on.max() < 0.05  # deg (the healthy run: 0.002 deg)
    assert late_off.max() > 1.0


def test_the_compiled_periods_and_the_python_driver_give_the_same_run():
    sc = load_builtin("S2_gyro_fail").with_({"sim.t_final": 6.0})
    a, b = simulate(sc), simulate(sc, fused=False)
    assert a.events == b.events
    np.testing.assert_array_equal(a.sigma_BN, b.sigma_BN)


@pytest.mark.parametrize("changes, field", [
    ({"sensor_faults.gyro_kind": [1.5, 0.0, 0.0]}, "sensor_faults.gyro_kind"),
    ({"sensor_faults.gyro_end": [4.0, math.inf, math.inf]}, "sensor_faults.gyro_end"),
    ({"sensor_faults.star_tracker_kind": 3.0}, "sensor_faults.star_tracker_kind"),
    ({"navigation.mode": "truth", "sensor_fdir.enabled": False}, "sensor_faults.gyro_kind"),
])
def test_bad_sensor_faults_are_one_line_errors(changes, field):
    with pytest.raises(ParameterError) as err:
        load_builtin("S2_gyro_fail").with_(changes)
    assert field in str(err.value) and "\n" not in str(err.value)


def test_sensor_events_are_saved_printed_drawn_and_counted(tmp_path, capsys):
    from flexsat.cli import main
    from flexsat.metrics import run_metrics
    from flexsat.report.quicklook import plot_overview
    from flexsat.sim import SimResult

    rc = main(["simulate", "S2_st_frozen", "--out", str(tmp_path / "r"), "--t-final", "6"])
    text = capsys.readouterr().out
    assert rc == 0
    assert "event t =    5.000 s: onset star tracker (frozen)" in text
    assert "event t =    5.250 s: exclusion star tracker (star_tracker_stale)" in text
    back = SimResult.load(tmp_path / "r")
    assert [e["event"] for e in back.events] == ["onset", "detection", "isolation", "exclusion"]
    fig, ax = plot_overview(back)
    labels = [ln.get_label() for ln in ax[0, 0].get_lines()]
    assert "exclusion (star tracker)" in labels
    m = run_metrics(back, back.scenario)
    assert (m["sensor_fdir_detected"], m["sensor_fdir_isolation_correct"], m["sensor_fdir_false_alarm"]) == (1, 1, 0)
    assert m["sensor_fdir_delay"] == pytest.approx(0.25)
    assert m["sensor_fdir_isolations"] == 1.0


def test_the_shipped_sensor_campaigns_draw_single_gyro_failures_and_none(tmp_path):
    from flexsat.campaign import builtin_campaign_path
    from flexsat.campaign.runner import run_campaign
    from flexsat.campaign.spec import load_campaign
    from flexsat.sensor_fdir_metrics import sensor_fdir_campaign_table

    nominal = load_campaign(builtin_campaign_path("sensor_fdir_nominal"))
    assert nominal.runs >= 500 and tuple(nominal.variant_names) == ("sensor_fdir",)
    c = load_campaign(builtin_campaign_path("sensor_fdir"))
    assert c.runs >= 200 and set(c.variant_names) == {"sensor_fdir", "no_sensor_fdir"}
    out = run_campaign(c.with_runs(2), tmp_path / "c", trajectories=False)
    df = out.summary
    assert len(df) == 4 and (df["status"] == "ok").all()
    units, kinds = df["metric.sensor_fault_unit"], df["metric.sensor_fault_kind"]
    assert ((units >= 1) & (units <= 3)).all() and ((kinds >= 1) & (kinds <= 3)).all()
    onset = df["metric.sensor_fault_onset"]
    assert ((onset >= 1.0) & (onset <= 60.0)).all()
    assert (df[df.variant == "no_sensor_fdir"]["metric.sensor_fdir_isolations"] == 0).all()
    text = sensor_fdir_campaign_table(tmp_path / "c")
    assert "sensor_fdir: success" in text and "no_sensor_fdir: success" in text


def test_the_variance_statistic_of_a_healthy_gyro_is_chi_square_with_n_minus_1_degrees():
    """The gyro variance test's scale ``s_w`` is the integrating gyro's per-sample noise: on a gyro at rest the block
    statistic has the mean ``n - 1`` and the variance ``2 (n - 1)`` of its chi-square law (docs/fdir.md §6.2)."""
    from flexsat.navigation.navigator import Navigator
    from flexsat.navigation.sensors import gyro_series

    from flexsat.loop import measurement_layout

    scn = _base()
    nav = Navigator(scn, 1, measurement_layout(scn.spacecraft.modes.n_modes, scn.wheels.n_wheels))
    f, g = nav.sfd, nav.models.gyro
    rng = np.random.default_rng(7)
    blocks = 4000
    w, _ = gyro_series(np.zeros((blocks * f.n_g, 3)), g, rng.standard_normal((blocks * f.n_g, 9)), np.zeros(9))
    W = w[:, 0].reshape(blocks, f.n_g)
    V = ((W - W.mean(axis=1, keepdims=True)) ** 2).sum(axis=1) / f.s_w**2
    dof = f.n_g - 1
    assert V.mean() == pytest.approx(dof, rel=4.0 * math.sqrt(2.0 / (dof * blocks)))  # 4 sigma of the mean
    assert V.var() == pytest.approx(2.0 * dof, rel=0.15)
    assert f.c_g < 0.01 * dof  # the alarm sits far in the lower tail
