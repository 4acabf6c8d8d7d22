"""Closed-loop behaviour of the hybrid controller on the truth plant (issue 3, docs/model.md §9, §11).

Each case is a full multi-rate simulation (MPC at t_s, FBL/ESO at dt_c, RK4 at dt).
Tolerances are physical: the 0.1 deg absolute band of docs/model.md §8, the torque limit of
docs/model.md §2.5, and the momentum ledger of docs/model.md §2.8.
"""

from dataclasses import replace

import numpy as np
import pytest

from flexsat.config import load_builtin, validate_scenario
from flexsat.metrics import compute_metrics
from flexsat.sim import simulate


def _variant(name, *, actuator=None, t_final=None, eso=None, dt=None, **ctrl):
    scn = load_builtin(name)
    if actuator is not None:
        dt = dt if dt is not None else (1e-2 if actuator == "ideal" else 1e-3)
        scn = replace(scn, wheels=replace(scn.wheels, actuator=actuator))
    if dt is not None:
        scn = replace(scn, sim=replace(scn.sim, dt=dt))
    if t_final is not None:
        scn = replace(scn, sim=replace(scn.sim, t_final=t_final))
    if eso is not None:
        ctrl["eso"] = eso
    if ctrl:
        scn = replace(scn, controller=replace(scn.controller, **ctrl))
    validate_scenario(scn)
    return scn


@pytest.fixture(scope="module", params=["ideal", "dc_motor"])
def s0_run(request):
    scn = _variant("S0", actuator=request.param, t_final=70.0)
    res = simulate(scn)
    return scn, res, compute_metrics(res)


def test_nominal_slew_converges(s0_run):
    scn, res, m = s0_run
    assert m.has_nan == 0
    assert m.final_error_deg < 0.05
    assert np.isfinite(m.settle_time) and m.settle_time < 60.0
    # physics: no run can settle faster than the bang-bang bound
    assert m.settle_time >= m.t_min_bound


def test_delivered_torque_within_limit(s0_run):
    scn, res, m = s0_run
    lim = scn.wheels.tau_max
    assert m.torque_limit_breach == 0
    assert np.max(np.abs(res.tau_cmd)) <= lim * (1 + 1e-12)
    # delivered wheel torque: the command through the (ideal or DC-motor) actuator; friction is compensated
    assert np.max(np.abs(res.u_delivered)) <= lim * (1 + 1e-3)


def test_wheel_momentum_returns_to_zero(s0_run):
    """d = 0 and H_N(0) = 0: at rest the wheels hold no momentum (docs/model.md §2.8 T3, §13 #1)."""
    scn, res, m = s0_run
    peak = np.max(np.linalg.norm(res.h_w, axis=1))
    assert peak > 10.0  # the slew did exchange momentum
    assert np.linalg.norm(res.H_N[-1]) < 1e-8 * peak
    assert m.final_hw_norm < 2e-3 * peak


@pytest.fixture(scope="module")
def s2_pair():
    out = {}
    for eso in (False, True):
        scn = _variant("S2", actuator="ideal", eso=eso, t_final=80.0)
        res = simulate(scn)
        out[eso] = (scn, res, compute_metrics(res))
    return out


def test_faults_uncertainty_disturbance_settles(s2_pair):
    """E_f = diag(0.6, 0.5, 0.4), J_true = 1.3 J, A_d = 0.1: the attitude settles (docs/model.md §9 S2)."""
    scn, res, m = s2_pair[True]
    assert m.has_nan == 0 and m.torque_limit_breach == 0
    assert np.isfinite(m.settle_time) and m.settle_time < 75.0
    assert m.final_error_deg < 0.02
    # the faulted authority is what bounds the slew
    assert m.settle_time >= m.t_min_bound


def test_eso_removes_steady_offset(s2_pair):
    """Nominal MPC + FBL leaves an offset under the mean disturbance; the ESO removes it (docs/deviations.md §12 #25)."""
    _, res_off, _ = s2_pair[False]
    _, res_on, _ = s2_pair[True]
    late = res_on.t >= 60.0
    off = np.mean(res_off.att_error_deg[late])
    on = np.mean(res_on.att_error_deg[late])
    assert off > 3.0 * on
    # the estimate approaches the lumped mismatch: xi_hat is nonzero and steady late in the run
    xi = res_on.xi_hat[late]
    assert np.all(np.std(xi, axis=0) < 0.2 * np.max(np.abs(xi), axis=0) + 1e-6)


def test_paper_literal_disturbance_cannot_be_held():
    """S3a: |d_1| = 4 N m > E_1 u_max = 3 N m from t = 0, so no controller holds the attitude (docs/deviations.md §13 #2)."""
    scn = _variant("S3a", actuator="ideal", t_final=60.0)
    res = simulate(scn)
    authority = scn.faults.effectiveness * scn.wheels.tau_max
    assert abs(res.d[0, 0]) > authority[0]
    # attitude is lost: the error leaves any pointing band and is never recovered (the principal angle wraps
    # at 180 deg once the body tumbles, so test the band, not monotonic growth)
    late = res.t >= 30.0
    assert np.min(res.att_error_deg[late]) > 10.0
    assert np.max(res.att_error_deg) > 60.0


def test_rotation_through_180_deg_with_shadow_switch():
    """Start at 179 deg, rotating away at 0.05 rad/s: sigma crosses |sigma| = 1 and switches (docs/model.md §2.1, T7)."""
    from flexsat.params import InitialState

    axis = np.array([1.0, 2.0, -1.5])
    axis /= np.linalg.norm(axis)
    sigma0 = axis * np.tan(np.deg2rad(179.0) / 4)
    scn = _variant("S0", actuator="ideal", t_final=120.0)
    scn = replace(scn, initial=InitialState(attitude_kind="mrp", attitude=sigma0, omega_BN_B=0.05 * axis))
    validate_scenario(scn)
    res = simulate(scn)
    assert res.n_switches >= 1
    assert np.all(np.isfinite(res.sigma_BN))
    assert np.max(np.linalg.norm(res.sigma_BN, axis=1)) <= 1.0 + 1e-12
    assert res.att_error_deg[-1] < 0.5
