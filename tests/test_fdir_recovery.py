"""Recovery of the FDIR step beyond the first wheel (docs/fdir.md §2, §3): the remaining wheels' torque set
handed to the controller's allocation and MPC box (hand-worked on the isotropic pyramid), a second failure
reconfigured while the wheels on still span 3-D (and ``no_spare`` when they do not), the online effectiveness
estimate against the injected loss, and the residual on the navigation's noisy tachometers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexsat.config import load_builtin
from flexsat.control.fdir import fdir_model, fdir_step_py, remaining_authority
from flexsat.sim import simulate

#: the isotropic pyramid's sin and cos of the cant acos(1 / sqrt 3)
_S, _C = math.sqrt(2.0 / 3.0), math.sqrt(1.0 / 3.0)
_EST = {"navigation.mode": "estimated", "sensors.kind": "modelled"}


def test_remaining_box_of_the_pyramid_by_hand():
    """Wheel 1 (azimuth 0) off: v = a g2 + b g3 + d g4 solved by hand gives the rows of pinv(G_-1)."""
    sc = load_builtin("S2_runaway")
    fd = fdir_model(sc, np.zeros(4))
    hand = np.array([[0.0, 0.0, 0.0],
                     [1 / (2 * _S), 1 / (2 * _S), 1 / (2 * _C)],
                     [-1 / _S, 0.0, 0.0],
                     [1 / (2 * _S), -1 / (2 * _S), 1 / (2 * _C)]])
    np.testing.assert_allclose(fd.Gp[1], hand, atol=1e-12)
    assert fd.spans[1] == 1.0 and fd.spans[0b0011] == 0.0  # two of a pyramid's four cannot span 3-D
    fd.st[2] = 1.0
    tq, hm = remaining_authority(fd, 5.0, 100.0)
    np.testing.assert_allclose(tq, [5.0 * _S, 10.0 * _S, 10.0 * _C], rtol=1e-12)
    np.testing.assert_allclose(hm, [100.0 * _S, 200.0 * _S, 200.0 * _C], rtol=1e-12)


def test_isolation_writes_the_remaining_inverse_into_the_controller():
    sc = load_builtin("S2_runaway")
    G = np.asarray(sc.wheels.axes, float)
    ctl = np.ascontiguousarray(np.linalg.pinv(G))
    before = ctl.copy()
    fd = fdir_model(sc, np.zeros(4), (ctl,))
    tau = np.zeros(4)
    fdir_step_py(fd, 0.0, np.zeros(3), np.zeros(4), tau)
    np.testing.assert_array_equal(ctl, before)  # healthy: untouched
    fdir_step_py(fd, 0.01, np.zeros(3), np.array([0.0, 0.05, 0.0, 0.0]), tau)  # wheel 2 jumps: 50 N m residual
    assert fd.off[1] == 1.0 and int(fd.st[2]) == 0b0010
    np.testing.assert_allclose(ctl, fd.Gp[2], atol=0.0)
    assert np.all(ctl[1] == 0.0)
    np.testing.assert_allclose(G @ ctl, np.eye(3), atol=1e-12)


def _five_wheels():
    """The S2_runaway pyramid plus a fifth wheel on body z; wheel 1 runs away at 10 s, wheel 2 at 11 s."""
    from flexsat.config import loads_scenario

    G = np.asarray(load_builtin("S2_runaway").wheels.axes, float)
    axes = np.hstack([G, [[0.0], [0.0], [1.0]]])
    rows = ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in axes)
    return loads_scenario(f"""
base = "S2_runaway"
[wheels]
layout = "custom"
axes = [{rows}]
I_w = [10.0, 10.0, 10.0, 10.0, 10.0]
[faults]
effectiveness = [1.0, 1.0, 1.0, 1.0, 1.0]
bias = [0.0, 0.0, 0.0, 0.0, 0.0]
[wheel_faults]
kind = [3.0, 3.0, 0.0, 0.0, 0.0]
onset = [10.0, 11.0, 0.0, 0.0, 0.0]
runaway_torque = [-1.5, 1.0, 0.0, 0.0, 0.0]
[sim]
t_final = 40.0
""")


def test_second_failure_reconfigured_and_controller_restored():
    sc = _five_wheels()
    r = simulate(sc)
    ev = [(e["event"], e["wheel"]) for e in r.events if e["event"] != "onset"]
    assert ev == [("detection", 1), ("isolation", 1), ("reconfiguration", 1),
                  ("detection", 2), ("isolation", 2), ("reconfiguration", 2)]
    t2 = [e["t"] for e in r.events if e["event"] == "reconfiguration"][1]
    assert 11.0 < t2 < 11.1
    after = r.t > t2 + 1e-9
    assert np.all(r.tau_cmd[after, :2] == 0.0)
    assert r.provenance["fdir"]["off"] == [1, 2]
    # both runaways off: wheel 1 and 2 feel their viscous friction only
    assert np.max(np.abs(r.tau_w[r.t > t2 + 0.05, :2])) < 0.05
    assert r.att_error_deg[-1] < 0.1  # settled on the three wheels left
    # the remaining box is the three wheels' and the delivered body torque is what the controller asked for
    G = np.asarray(sc.wheels.axes, float)
    ok = np.max(np.abs(r.tau_cmd[after]), axis=1) < sc.wheels.tau_max * 0.999
    np.testing.assert_allclose(-(G @ r.tau_cmd[after][ok].T).T, r.u_c[after][ok], atol=1e-9)
    # the controller's allocation is given back after the run: the same controller flies a healthy run again
    from flexsat.sim import build_controller

    ctl = build_controller(sc)
    g0 = [a.copy() for a in ctl.allocation_inverses()]
    simulate(sc, controller=ctl)
    for a, b in zip(ctl.allocation_inverses(), g0):
        np.testing.assert_array_equal(a, b)


def test_pyramid_second_failure_has_no_spare():
    """A second runaway on the pyramid: two wheels left cannot span 3-D, so it is isolated and kept in use."""
    sc = load_builtin("S2_runaway").with_({"sim.t_final": 12.0, "wheel_faults.kind": [3.0, 3.0, 0.0, 0.0],
                                           "wheel_faults.onset": [10.0, 11.0, 0.0, 0.0],
                                           "wheel_faults.runaway_torque": [-1.5, 1.0, 0.0, 0.0]})
    r = simulate(sc)
    names = [(e["event"], e["wheel"]) for e in r.events if e["event"] in ("isolation", "reconfiguration", "no_spare")]
    assert names == [("isolation", 1), ("reconfiguration", 1), ("isolation", 2), ("no_spare", 2)]
    assert r.provenance["fdir"]["off"] == [1]
    t2 = [e["t"] for e in r.events if e["event"] == "no_spare"][0]
    assert np.any(r.tau_cmd[r.t > t2 + 0.05, 1] != 0.0)  # wheel 2 still in the allocation


def test_effectiveness_estimate_converges_to_the_injected_loss():
    """S2's own faults: effectiveness 0.6, 0.5, 0.4 from t = 0 (three wheels: isolated, kept in use)."""
    r = simulate(load_builtin("S2").with_({"sim.t_final": 20.0, "fdir.enabled": True}))
    est = np.asarray(r.provenance["fdir"]["effectiveness"])
    np.testing.assert_allclose(est, [0.6, 0.5, 0.4], atol=0.02)
    assert [e["event"] for e in r.events].count("no_spare") == 3


def test_noisy_tachometers_no_alarm_and_runaway_isolated():
    healthy = load_builtin("S2_runaway").with_({"sim.t_final": 30.0, "wheel_faults.kind": [0.0] * 4, **_EST})
    r = simulate(healthy)
    f = r.provenance["fdir"]
    assert f["tach_R"] == pytest.approx([(10.0 * 0.01) ** 2] * 4)  # I_w sigma_tach, (N m s)^2
    assert r.events == [] and max(f["peak_statistic"]) < f["h"]
    faulty = load_builtin("S2_runaway").with_({"sim.t_final": 30.0, **_EST})
    a = simulate(faulty)
    ev = [(e["event"], e["wheel"]) for e in a.events]
    assert ev == [("onset", 1), ("detection", 1), ("isolation", 1), ("reconfiguration", 1)]
    assert 10.0 < a.events[1]["t"] < 11.5  # slower than on the noise-free tachometers (10.01 s): the filter
    assert a.att_error_deg[-1] < 0.1
    b = simulate(faulty, fused=False)  # the Python driver reads the same noisy tachometers
    assert a.events == b.events
    np.testing.assert_array_equal(a.tau_cmd, b.tau_cmd)


def test_low_effectiveness_estimate_isolates_the_wheel():
    """With the CUSUM made blind (min_fault 1000 N m), a wheel at 30 % effectiveness from 0 s is isolated by its
    estimate below fdir.min_effectiveness = 0.5 and taken out; without the threshold it is not."""
    base = {"sim.t_final": 12.0, "fdir.min_fault": 1000.0, "wheel_faults.kind": [0.0, 1.0, 0.0, 0.0],
            "wheel_faults.onset": [0.0, 0.0, 0.0, 0.0], "wheel_faults.effectiveness": [0.0, 0.3, 0.0, 0.0]}
    blind = simulate(load_builtin("S2_runaway").with_(base))
    assert [e["event"] for e in blind.events] == ["onset"]
    assert blind.provenance["fdir"]["effectiveness"][1] == pytest.approx(0.3, abs=0.01)
    r = simulate(load_builtin("S2_runaway").with_({**base, "fdir.min_effectiveness": 0.5}))
    ev = [(e["event"], e["wheel"]) for e in r.events]
    assert ev == [("onset", 2), ("detection", 2), ("isolation", 2), ("reconfiguration", 2)]
    assert 0.5 * 5.0 <= r.events[1]["t"] < 8.0  # after half a window of gated samples
