"""Every built-in controller tracks a commanded attitude (docs/guidance.md; the closed loop of flexsat.sim).

References here are small objects with the interface ``simulate(..., reference=...)`` takes (``kind``
and ``sample(t)``), so that each test states its reference's kinematics exactly.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from conftest import CLOSED_LOOP_PATH_RTOL, IDENTITY_RTOL, assert_close_to_signal
from flexsat.attitude import mrp_add, mrp_switch
from flexsat.config import load_builtin, validate_scenario
from flexsat.control.base import make_control_output
from flexsat.guidance.tracking import mrp_set_switched, tracking_errors
from flexsat.sim import build_controller, simulate


class GridReference:
    """A reference given by a function ``t -> (sigma_RN, omega_RN_N, domega_RN_N)`` of (n,) times."""

    def __init__(self, kind, fn):
        self.kind, self._fn = kind, fn

    def sample(self, t):
        return self._fn(np.asarray(t, float))


def constant(sigma_RN):
    return GridReference("inertial", lambda t: (np.tile(sigma_RN, (len(t), 1)), np.zeros((len(t), 3)),
                                                np.zeros((len(t), 3))))


def spin(axis, rate):
    """R turns about the inertially fixed unit ``axis`` at ``rate`` from R = N: sigma_RN = axis tan(rate t / 4)
    (short set), omega_RN_N = rate axis, no acceleration."""
    e = np.asarray(axis, float) / np.linalg.norm(axis)

    def fn(t):
        s = np.array([mrp_switch(e * np.tan(rate * tk / 4.0))[0] for tk in t])
        return s, np.tile(rate * e, (len(t), 1)), np.zeros((len(t), 3))
    return GridReference("spin", fn)


def _case(name="S1", kind="hybrid", t_final=30.0, **initial):
    s = load_builtin(name)
    s = replace(s, controller=replace(s.controller, kind=kind), sim=replace(s.sim, t_final=float(t_final)))
    if initial:
        s = replace(s, initial=replace(s.initial, **initial))
    validate_scenario(s)
    return s


@pytest.mark.parametrize("kind", ["hybrid", "baseline"])
def test_a_zero_reference_through_the_tracking_path_equals_regulation(kind):
    scn = _case("S2", kind, 20.0)
    reg = simulate(scn)
    trk = simulate(scn, reference=constant(np.zeros(3)))
    np.testing.assert_array_equal(trk.sigma_RN, 0.0)
    for name in ("sigma_BN", "omega_BN_B", "eta", "h_w", "tau_cmd", "u_c", "v", "xi_hat", "sigma_BR", "omega_BR_B",
                 "att_error_deg"):
        assert_close_to_signal(getattr(trk, name), getattr(reg, name), CLOSED_LOOP_PATH_RTOL, name)
    np.testing.assert_array_equal(reg.sigma_BR, reg.sigma_BN)  # regulation: the error is the attitude
    np.testing.assert_array_equal(reg.omega_BR_B, reg.omega_BN_B)


@pytest.mark.parametrize("kind", ["hybrid", "baseline"])
def test_tracking_a_constant_target_is_regulating_in_a_rotated_frame(kind):
    """sigma_BN(0) = s0 (+) r and the target r: sigma_BR(0) = s0, the regulated case's sigma_BN(0). The
    wheels, the modes and the Eq. 78 disturbance are body-fixed, so the body-frame motion is the same up
    to the rounding of the MRP subtraction, fed back through the loop (a different code path: the
    closed-loop path tier)."""
    base = _case("S1", kind, 30.0)
    s0 = base.initial.sigma_BN
    r = np.array([0.3, -0.45, 0.2])
    rot = replace(base, initial=replace(base.initial, attitude_kind="mrp", attitude=mrp_add(r, s0)))
    validate_scenario(rot)
    reg = simulate(base)
    trk = simulate(rot, reference=constant(r))
    assert trk.success and reg.success
    assert_close_to_signal(trk.sigma_BR[0], s0, IDENTITY_RTOL, "sigma_BR(0)")
    for name, a, b in (("sigma", trk.sigma_BR, reg.sigma_BN), ("omega", trk.omega_BR_B, reg.omega_BN_B),
                       ("att_error_deg", trk.att_error_deg, reg.att_error_deg), ("eta", trk.eta, reg.eta),
                       ("h_w", trk.h_w, reg.h_w), ("tau_cmd", trk.tau_cmd, reg.tau_cmd)):
        assert_close_to_signal(a, b, CLOSED_LOOP_PATH_RTOL, name)  # measured: at most 4e-11 (tau_cmd)
    # ... while the inertial attitude is the rotated one
    assert float(np.max(np.abs(trk.sigma_BN - reg.sigma_BN))) > 0.1


@pytest.mark.parametrize("kind", ["hybrid", "baseline"])
def test_a_spinning_reference_is_tracked(kind):
    """R spins at 0.02 rad/s about a skew axis (the body must follow through 69 deg in 60 s): after the
    acquisition the pointing error is a small fraction of a degree and the rate error near zero."""
    scn = _case("S1", kind, 60.0)
    w = 0.02
    res = simulate(scn, reference=spin([1.0, 2.0, 2.0], w))
    assert res.success
    late = res.t >= 40.0
    # measured: 6e-8 deg (hybrid), 3e-3 deg (baseline); without the rate feed-forward about 1.9 deg
    assert float(np.max(res.att_error_deg[late])) < 0.01
    assert float(np.max(np.abs(res.omega_BR_B[late]))) < 1e-5
    # the body turns with the reference: its inertial rate is the reference rate
    e = np.array([1.0, 2.0, 2.0]) / 3.0
    err_N = tracking_errors(res.sigma_BN[late], res.omega_BN_B[late], res.sigma_RN[late], np.tile(w * e, (late.sum(), 1)))
    assert float(np.max(np.abs(err_N.omega_BR_B))) < 1e-3


class Recorder:
    """Forwards to a controller and keeps every measurement (``inner`` None: zero torque)."""

    def __init__(self, inner, n_wheels=3):
        self.inner, self.meas, self.nw = inner, [], n_wheels

    def reset(self, t0, meas):
        self.meas.append(meas)
        if self.inner is not None:
            self.inner.reset(t0, meas)

    def update(self, t, meas):
        self.meas.append(meas)
        if self.inner is not None:
            return self.inner.update(t, meas)
        z = np.zeros(3)
        return make_control_output(np.zeros(self.nw), z, z, z, z, z, z)


def test_the_controller_sees_the_sampled_nominal_reference_and_its_error():
    scn = _case("S2", "hybrid", 5.0)
    ref = spin([0.0, 0.0, 1.0], 0.05)
    rec = Recorder(build_controller(scn))
    simulate(scn, controller=rec, reference=ref)
    m = rec.meas[1:]  # the update calls, t_k = k dt_c
    t = np.arange(len(m)) * scn.controller.dt_c
    s_rn, w_rn, dw_rn = ref.sample(t)
    np.testing.assert_array_equal(np.array([x.sigma_RN for x in m]), s_rn)
    np.testing.assert_array_equal(np.array([x.omega_RN_N for x in m]), w_rn)
    S, W = np.array([x.sigma_BN for x in m]), np.array([x.omega_BN_B for x in m])
    e = tracking_errors(S, W, s_rn, w_rn, dw_rn)
    for name in ("sigma_BR", "omega_BR_B", "omega_RN_B", "domega_RN_B"):
        np.testing.assert_array_equal(np.array([getattr(x, name) for x in m]), getattr(e, name))
    # a truth that differs (faults, inertia) changes the plant, not what the controller is told about R
    truth = replace(scn, uncertainty=replace(scn.uncertainty, inertia_scale=1.0))
    rec2 = Recorder(build_controller(truth))
    simulate(truth, controller=rec2, reference=ref)
    np.testing.assert_array_equal(np.array([x.sigma_RN for x in rec2.meas[1:]]), s_rn)


def test_the_error_set_switch_is_flagged_once_when_the_error_passes_180_deg():
    """Body at rest, zero torque, R spinning at 0.3 rad/s: sigma_BR passes 180 deg at t = pi / 0.3 and
    the short set jumps to the shadow there, the one update flagged ``switched``."""
    scn = _case("S0", "hybrid", 15.0, attitude=np.zeros(3))
    rec = Recorder(None)
    simulate(scn, controller=rec, reference=spin([0.0, 0.0, 1.0], 0.3))
    m = rec.meas[1:]
    flags = np.array([x.switched for x in m])
    S = np.array([x.sigma_BR for x in m])
    jumps = np.linalg.norm(np.diff(S, axis=0), axis=1) > 0.5
    assert flags.sum() == 1 and np.array_equal(np.flatnonzero(flags), np.flatnonzero(jumps) + 1)
    t_sw = np.flatnonzero(flags)[0] * scn.controller.dt_c
    # the flag is the criterion on consecutive errors; at rest sigma_BR = -sigma_RN passes 180 deg at pi / 0.3
    assert all(flags[k] == mrp_set_switched(S[k - 1], S[k]) for k in range(1, len(S)))
    assert abs(t_sw - np.pi / 0.3) <= 2 * scn.controller.dt_c


def test_with_a_zero_reference_the_switch_flags_are_the_plants():
    """A body spinning through 180 deg under zero torque: the plant switches sigma_BN; regulation passes
    its flag, the tracking path (zero reference) flags the same updates by the set criterion."""
    scn = _case("S0", "hybrid", 12.0, omega_BN_B=np.array([0.1, -0.2, 0.3]))
    a, b = Recorder(None), Recorder(None)
    ra = simulate(scn, controller=a)
    simulate(scn, controller=b, reference=constant(np.zeros(3)))
    fa, fb = np.array([x.switched for x in a.meas[1:]]), np.array([x.switched for x in b.meas[1:]])
    assert ra.n_switches >= 1 and fa.sum() == ra.n_switches
    np.testing.assert_array_equal(fa, fb)


def test_nadir_pointing_acquires_and_holds_the_nadir_frame():
    """Nadir pointing on a 500 km orbit (flexsat.guidance, kind "nadir") from 10 deg off the nadir frame,
    turning at the orbit rate: sigma_BR goes to zero under the hybrid controller, and the reference rate
    the controller is fed is the orbit rate n = sqrt(mu / a^3) about the orbit normal, constant in N."""
    from flexsat.attitude import mrp_to_dcm
    from flexsat.guidance import build_reference

    scn = _case("S0", "hybrid", 200.0)
    scn = replace(scn, reference=replace(scn.reference, kind="nadir"),
                  environment=replace(scn.environment, orbit=replace(scn.environment.orbit, a=6878137.0, i_deg=45.0)),
                  wheels=replace(scn.wheels, actuator="ideal"), sim=replace(scn.sim, dt=0.01, dt_log=0.1))
    ref = build_reference(scn)
    s0, w0, _ = ref.sample(np.zeros(1))
    s_err = np.array([np.tan(np.deg2rad(10.0) / 4.0), 0.0, 0.0])  # 10 deg about body x
    sigma_BN0 = mrp_add(s0[0], s_err)
    scn = replace(scn, initial=replace(scn.initial, attitude_kind="mrp", attitude=sigma_BN0,
                                       omega_BN_B=mrp_to_dcm(sigma_BN0) @ w0[0]))
    validate_scenario(scn)
    res = simulate(scn)
    assert res.success
    assert abs(res.att_error_deg[0] - 10.0) < 1e-9
    n = np.sqrt(3.986004418e14 / (6378.137e3 + 500e3) ** 3)
    _, w_rn, dw_rn = ref.sample(res.t)
    assert_close_to_signal(np.linalg.norm(w_rn, axis=1), np.full(len(res.t), n), IDENTITY_RTOL, "|omega_RN|")
    np.testing.assert_array_equal(dw_rn, 0.0)
    late = res.t >= 100.0
    assert float(np.max(res.att_error_deg[late])) < 1e-3
    assert float(np.max(np.abs(res.omega_BR_B[late]))) < 1e-5
    # the body turns at the orbit rate: |omega_BN| -> n
    assert_close_to_signal(np.linalg.norm(res.omega_BN_B[late], axis=1), np.full(late.sum(), n), 1e-2, "|omega_BN|")
