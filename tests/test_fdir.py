"""Wheel faults of the truth plant and the FDIR step (docs/fdir.md): the fault torques, the power switch, the
CUSUM threshold against its false-alarm design, detection / isolation / recovery of the runaway, bit-identity
when no alarm fires, the events in the result and in ``flexsat simulate``, one-line errors."""

from __future__ import annotations

import numpy as np
import pytest

from flexsat.config import load_builtin
from flexsat.control.fdir import cusum_threshold, fdir_model
from flexsat.dynamics.plant import Plant
from flexsat.params import ParameterError
from flexsat.sim import simulate


def _plant(**wf):
    sc = load_builtin("S2_runaway").with_({"fdir.enabled": False, **{f"wheel_faults.{k}": v for k, v in wf.items()}})
    return sc, Plant.from_scenario(sc)


def _wheel_torques(plant, sc, t, tau):
    x = plant.initial_state(sc.initial)
    L = plant.layout
    x[L.h_w] += 30.0  # the wheels spinning, so that friction terms are not zero
    xd = plant.derivative(t, x, np.asarray(tau, float))
    Om = x[L.h_w] / plant.I_w - plant.G.T @ x[3:6]
    return xd[L.h_w], Om, x


def test_no_wheel_fault_compiles_no_feature():
    sc = load_builtin("S2")
    assert Plant.from_scenario(sc).model.wheel_faults is None
    assert "wheel_faults" not in Plant.from_scenario(sc).model.features()


@pytest.mark.parametrize("kind", [2.0, 3.0, 6.0])
def test_motor_torque_of_dead_runaway_dropout_and_the_off_switch(kind):
    sc, p = _plant(kind=[kind, 0, 0, 0], onset=[1.0, 0, 0, 0], runaway_torque=[-1.5, 0, 0, 0])
    # the DC motor's net torque at a state with zero current is -b Omega; compare the faulty wheel's motor part
    tau = [0.7, -0.4, 0.2, 0.1]
    before, Om, _ = _wheel_torques(p, sc, 0.5, tau)
    after, _, _ = _wheel_torques(p, sc, 1.5, tau)
    b = sc.wheels.b
    np.testing.assert_array_equal(after[1:], before[1:])  # the healthy wheels do not see it
    # i_a = 0 in the initial state: the healthy motor torque is 0 too, so compare the replaced motor torque
    expect = {2.0: 0.0, 3.0: -1.5, 6.0: 0.0}[kind]
    assert after[0] + b * Om[0] == pytest.approx(expect, abs=1e-12)
    p.model.wheel_faults.off[0] = 1.0  # commanded off: the runaway stops pushing, friction only
    off, _, _ = _wheel_torques(p, sc, 1.5, tau)
    assert off[0] == pytest.approx(-b * Om[0], rel=1e-12)
    if kind == 6.0:  # intermittent: alive in the second half of each 2 s period
        p.model.wheel_faults.off[0] = 0.0
        alive, _, _ = _wheel_torques(p, sc, 1.0 + 1.5, tau)
        np.testing.assert_array_equal(alive, before)


def test_seized_and_rising_friction_oppose_the_speed():
    sc, p = _plant(kind=[4.0, 5.0, 0, 0], onset=[0.0, 10.0, 0, 0], friction_rate=[0.0, 0.02, 0, 0])
    base_sc, base = _plant(kind=[0.0, 0, 0, 0])
    tau = np.zeros(4)
    f, Om, _ = _wheel_torques(p, sc, 30.0, tau)
    f0, _, _ = _wheel_torques(base, base_sc, 30.0, tau)
    assert np.all(Om[:2] > 1.0)  # beyond the ramps
    assert f[0] - f0[0] == pytest.approx(-10.0, rel=1e-12)  # seize_torque, saturated
    assert f[1] - f0[1] == pytest.approx(-0.02 * 20.0, rel=1e-12)  # rate (t - onset)


def test_cusum_threshold_meets_its_average_run_length():
    # Siegmund's approximation against a Monte Carlo of the one-sided CUSUM on N(0, 1) samples
    k, arl0 = 0.5, 200.0
    h = cusum_threshold(k, arl0)
    rng = np.random.default_rng(1)
    n_seq, n = 400, 4000
    z = rng.standard_normal((n_seq, n))
    g = np.zeros(n_seq)
    rl = np.full(n_seq, n)
    for i in range(n):
        g = np.maximum(0.0, g + z[:, i] - k)
        hit = (g > h) & (rl == n)
        rl[hit] = i + 1
    assert np.all(rl < n)
    assert np.mean(rl) == pytest.approx(arl0, rel=0.15)
    assert cusum_threshold(k, 10 * arl0) > h


def test_runaway_detected_isolated_and_recovered():
    sc = load_builtin("S2_runaway").with_({"sim.t_final": 20.0})
    r = simulate(sc)
    ev = [(e["event"], e["wheel"]) for e in r.events]
    assert ev == [("onset", 1), ("detection", 1), ("isolation", 1), ("reconfiguration", 1)]
    t_iso = r.events[2]["t"]
    assert 10.0 < t_iso <= 10.05
    after = r.t > t_iso + 1e-9
    assert np.all(r.tau_cmd[after, 0] == 0.0)  # wheel 1 out of the allocation
    # off: its net torque is the viscous friction alone, no more -1.5 N m
    assert np.max(np.abs(r.tau_w[r.t > t_iso + 0.05, 0])) < 0.05
    # the re-allocated command keeps the body torque the controller asked for (unsaturated samples)
    u = -(np.asarray(sc.wheels.axes) @ r.tau_cmd[after].T).T
    ok = np.max(np.abs(r.tau_cmd[after]), axis=1) < sc.wheels.tau_max * 0.999
    np.testing.assert_allclose(u[ok], r.u_c[after][ok], rtol=1e-9, atol=1e-9)
    no = simulate(sc.with_({"fdir.enabled": False}))
    assert [e["event"] for e in no.events] == ["onset"]
    # momentum: without FDIR the runaway keeps loading wheel 1 at -1.5 N m (minus its viscous friction)
    i0 = np.searchsorted(r.t, 10.5)
    dh_no = no.h_w[-1, 0] - no.h_w[i0, 0]
    dh_on = r.h_w[-1, 0] - r.h_w[i0, 0]
    assert dh_no == pytest.approx(-1.5 * (r.t[-1] - r.t[i0]), rel=0.1)
    assert abs(dh_on) < 0.1 * abs(dh_no)


def test_fdir_without_alarm_is_bit_identical_and_drivers_agree():
    sc = load_builtin("S2_runaway").with_({"sim.t_final": 12.0, "wheel_faults.kind": [0.0, 0, 0, 0]})
    on = simulate(sc)
    off = simulate(sc.with_({"fdir.enabled": False}))
    assert on.events == []
    for name in ("sigma_BN", "omega_BN_B", "h_w", "tau_cmd", "tau_w", "eta"):
        np.testing.assert_array_equal(getattr(on, name), getattr(off, name))
    faulty = load_builtin("S2_runaway").with_({"sim.t_final": 12.0})
    a, b = simulate(faulty), simulate(faulty, fused=False)
    assert a.events == b.events
    for name in ("sigma_BN", "h_w", "tau_cmd"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_events_saved_and_printed(tmp_path, capsys):
    from flexsat.cli import main

    rc = main(["simulate", "S2_runaway", "--out", str(tmp_path / "r"), "--t-final", "11"])
    text = capsys.readouterr().out
    assert rc == 0
    assert "event t =   10.010 s: isolation wheel 1" in text
    assert "onset wheel 1 (runaway)" in text
    from flexsat.sim import SimResult

    back = SimResult.load(tmp_path / "r")
    assert [e["event"] for e in back.events] == ["onset", "detection", "isolation", "reconfiguration"]


def test_reallocation_matrices_keep_the_body_torque():
    sc = load_builtin("S2_runaway")
    fd = fdir_model(sc, np.zeros(4))
    G = np.asarray(sc.wheels.axes)
    tau = np.array([0.3, -1.2, 0.8, 0.5])
    for j in range(4):
        t2 = fd.P[1 << j] @ tau  # (indexed by the mask of the wheels off)
        assert t2[j] == 0.0
        np.testing.assert_allclose(G @ t2, G @ tau, atol=1e-12)


@pytest.mark.parametrize("change, where", [
    ({"wheel_faults.kind": [8.0, 0, 0, 0]}, "wheel_faults.kind"),
    ({"wheel_faults.kind": [1.5, 0, 0, 0]}, "wheel_faults.kind"),
    ({"wheel_faults.end": [5.0, np.inf, np.inf, np.inf]}, "wheel_faults.end"),
])
def test_bad_fault_is_one_line(change, where):
    from flexsat.params import ScenarioErrors

    with pytest.raises((ParameterError, ScenarioErrors)) as exc:
        sc = load_builtin("S2_runaway").with_(change)
        Plant.from_scenario(sc)
    assert where in str(exc.value) and "\n" not in str(exc.value)


def test_overview_marks_the_events():
    from flexsat.report.quicklook import plot_overview

    r = simulate(load_builtin("S2_runaway").with_({"sim.t_final": 11.0}))
    fig, ax = plot_overview(r)
    labels = [ln.get_label() for ln in ax[0, 0].get_lines()]
    assert "onset (wheel 1)" in labels and "reconfiguration (wheel 1)" in labels
    assert "detection (wheel 1)" in labels


def test_three_wheels_isolate_but_keep_the_wheel():
    sc = load_builtin("S2").with_({"sim.t_final": 11.0, "fdir.enabled": True, "wheel_faults.kind": [3.0, 0, 0],
                                   "faults.effectiveness": [1.0, 1.0, 1.0],
                                   "wheel_faults.onset": [10.0, 0, 0], "wheel_faults.runaway_torque": [-1.5, 0, 0]})
    r = simulate(sc)
    assert [(e["event"], e["wheel"]) for e in r.events] == [("onset", 1), ("detection", 1), ("isolation", 1),
                                                            ("no_spare", 1)]
    assert np.any(r.tau_cmd[r.t > 10.1, 0] != 0.0)  # still commanded: the other two cannot span 3-D


def test_shipped_campaigns_draw_single_failures(tmp_path):
    from flexsat.campaign import builtin_campaign_path
    from flexsat.campaign.runner import run_campaign
    from flexsat.campaign.spec import load_campaign
    from flexsat.fdir_metrics import fdir_campaign_table

    nominal = load_campaign(builtin_campaign_path("wheel_fdir_nominal"))
    assert nominal.runs >= 1000
    c = load_campaign(builtin_campaign_path("wheel_fdir"))
    assert c.runs >= 300 and set(c.variant_names) == {"fdir", "no_fdir"}
    out = run_campaign(c.with_runs(3), tmp_path / "c", trajectories=False)
    df = out.summary
    assert len(df) == 6 and (df["status"] == "ok").all()
    kinds = df["metric.fault_kind"]
    assert ((kinds >= 1) & (kinds <= 7)).all()
    onset = df["metric.fault_onset"]
    assert ((onset >= 0.0) & (onset <= 60.0)).all()
    assert (df[df.variant == "no_fdir"]["metric.fdir_detected"] == 0).all()
    text = fdir_campaign_table(tmp_path / "c")
    assert "fdir: success" in text and "no_fdir: success" in text


@pytest.mark.parametrize("name, kind, by", [("S2_wheel_loss", "loss_of_effectiveness", 6.0),
                                            ("S2_wheel_dead", "dead", 6.0), ("S2_wheel_stuck", "stuck", 5.1),
                                            ("S2_wheel_friction", "friction_rise", 12.0),
                                            ("S2_wheel_dropout", "dropout", 6.0), ("S2_wheel_tach", "tachometer", 5.1)])
def test_each_shipped_wheel_fault_scenario_isolates_wheel_1(name, kind, by):
    """The shipped scenario of each failure kind (docs/fdir.md §1): onset at 5 s during the slew, wheel 1 isolated
    and reconfigured before ``by`` s, no other wheel named, and the attitude held afterwards."""
    sc = load_builtin(name).with_({"sim.t_final": 40.0})
    r = simulate(sc)
    assert r.status == "ok"
    assert r.events[0]["event"] == "onset" and r.events[0]["kind"] == kind and r.events[0]["t"] == 5.0
    named = [(e["event"], e["wheel"]) for e in r.events[1:]]
    assert named == [("detection", 1), ("isolation", 1), ("reconfiguration", 1)]
    assert 5.0 <= r.events[2]["t"] < by
    assert np.max(r.att_error_deg[r.t > 35.0]) < 0.1  # settled (S2's slew takes about 25 s)
