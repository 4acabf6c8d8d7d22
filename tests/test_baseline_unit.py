"""ref[17]-style baseline, reconstructed (control/baseline_smc.py; docs/model.md §7)."""

import itertools
import logging
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import IDENTITY_RTOL, PATH_RTOL, assert_close_to_signal, assert_iterations_close, signal_scale

import flexsat.control.baseline_smc as bsmc
from flexsat.attitude import mrp_G, mrp_principal_angle
from flexsat.config import load_builtin
from flexsat.control.allocation import pyramid_axes
from flexsat.control.base import Controller, Measurement
from flexsat.control.baseline_smc import (
    SPEC_LITERAL,
    BaselineController,
    KinematicMPC,
    acceleration_limits,
    kinematic_prediction,
    spec_literal_baseline,
)
from flexsat.dynamics.plant import Plant
from flexsat.metrics import compute_metrics
from flexsat.params import (
    BaselineConfig,
    ControllerConfig,
    Disturbance,
    Faults,
    ParameterError,
    Scenario,
    Uncertainty,
    Wheels,
)
from flexsat.sim import simulate


def _meas(rng):
    return Measurement(rng.uniform(-0.2, 0.2, 3), rng.uniform(-0.03, 0.03, 3), rng.uniform(-0.02, 0.02, 3),
                       rng.uniform(-0.02, 0.02, 3), rng.uniform(-5, 5, 3), np.zeros(3), False)


def _baseline_scenario(name, *, actuator="ideal", t_final=100.0, baseline=None):
    """A builtin scenario run by the baseline with the flexsat defaults of BaselineConfig (the builtin
    S0.toml lists only the docs/model.md §7 fields of [baseline]), ideal actuator at dt = 10 ms by default."""
    scn = load_builtin(name)
    scn = replace(scn, controller=replace(scn.controller, kind="baseline"),
                  baseline=BaselineConfig() if baseline is None else baseline,
                  sim=replace(scn.sim, t_final=t_final))
    if actuator == "ideal":
        scn = replace(scn, wheels=replace(scn.wheels, actuator="ideal"), sim=replace(scn.sim, dt=0.01))
    return scn


def _chatter(res, t_from):
    """Mean |u_c(k+1) - u_c(k)| per inner step (log = every dt_c) after ``t_from``, N m."""
    late = res.t >= t_from
    return float(np.mean(np.abs(np.diff(res.u_c[late], axis=0))))


def test_labelled_as_reconstruction():
    assert "reconstruct" in bsmc.__doc__.lower()
    assert "reconstructed" in BaselineController.__doc__


def test_nominal_parameters_only(monkeypatch):
    monkeypatch.setattr(Scenario, "truth_spacecraft", lambda self: (_ for _ in ()).throw(AssertionError("truth")))
    wild = Scenario(uncertainty=Uncertainty(inertia_scale=2.5), faults=Faults(effectiveness=np.zeros(3)),
                    disturbance=Disturbance(kind="eq78", amplitude=2.0))
    a = BaselineController.from_scenario(wild)
    clean = Scenario()
    b = BaselineController.from_scenario(SimpleNamespace(spacecraft=clean.spacecraft, wheels=clean.wheels,
                                                         piezo=clean.piezo, controller=clean.controller,
                                                         baseline=clean.baseline))
    for fa, fb in zip(a.model.data, b.model.data):
        np.testing.assert_array_equal(fa, fb)
    np.testing.assert_array_equal(a.accel_max, b.accel_max)
    assert isinstance(a, Controller)
    rng = np.random.default_rng(0)
    ms = [_meas(rng) for _ in range(120)]
    a.reset(0.0, ms[0])
    b.reset(0.0, ms[0])
    for k, m in enumerate(ms):
        oa, ob = a.update(0.01 * k, m), b.update(0.01 * k, m)
        np.testing.assert_array_equal(oa.tau_cmd, ob.tau_cmd)


def test_spec_literal_helper():
    lit = spec_literal_baseline()
    for k, v in SPEC_LITERAL.items():
        np.testing.assert_array_equal(getattr(lit, k), v)
    # docs/model.md §7 / §14 values
    assert (lit.t_s, lit.N_p, lit.N_u, lit.omega_max) == (0.1, 10, 10, 0.05)
    assert (lit.accel_margin, lit.phi_bl, lit.rate_hold) == (0.0, 0.0, "zoh_filter")
    np.testing.assert_array_equal(lit.R_o, [0.1, 0.1, 0.1])
    assert spec_literal_baseline(phi_bl=1e-3).phi_bl == 1e-3
    with pytest.raises(TypeError):
        spec_literal_baseline(gain=1.0)
    # the defaults differ from the literal design only in the fields added for the reconstruction
    d = BaselineConfig()
    changed = {k for k, v in SPEC_LITERAL.items() if not np.array_equal(getattr(d, k), v)}
    assert changed == {"t_s", "N_p", "N_u", "accel_margin", "phi_bl", "rate_hold"}


@pytest.mark.parametrize("hold", ["zoh", "foh"])
def test_kinematic_prediction(hold):
    """sigma_{k+j} = sigma_k + t_s sum_{i<j} w_{k+i} (zoh) or (w_{k+i-1} + w_{k+i}) / 2 (foh)."""
    t_s, N_p, N_u = 0.5, 12, 7
    Psi, Gamma, Theta = kinematic_prediction(t_s, N_p, N_u, hold)
    rng = np.random.default_rng(1)
    s0, wp, dW = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3 * N_u)
    S = Psi @ s0 + Gamma @ wp + Theta @ dW
    s, w, ref = s0.copy(), wp.copy(), []
    for j in range(N_p):
        w_old = w.copy()
        if j < N_u:
            w = w + dW[3 * j:3 * j + 3]
        s = s + t_s * (w if hold == "zoh" else 0.5 * (w_old + w))
        ref.append(s)
    np.testing.assert_allclose(S, np.concatenate(ref), rtol=0, atol=1e-12)
    with pytest.raises(ParameterError):
        kinematic_prediction(t_s, N_p, N_u, "cubic")


@pytest.mark.parametrize("axes", ["orthogonal", "pyramid"])
def test_acceleration_limits_fit_the_nominal_box(axes):
    """Every omega_dot in the box needs |G^+ J_b omega_dot| <= margin tau_max, attained at a vertex."""
    scn = load_builtin("S4")
    wheels = scn.wheels if axes == "orthogonal" else Wheels(axes=pyramid_axes(), I_w=np.full(4, 10.0))
    ctl = BaselineController(scn.spacecraft, wheels, scn.piezo, scn.controller, BaselineConfig())
    J_b, Gp = ctl.model.J_b, ctl.model.allocation.G_pinv
    alpha = ctl.accel_max
    assert alpha.shape == (3,) and np.all(alpha > 0)
    worst = max(np.max(np.abs(Gp @ J_b @ (np.array(sg) * alpha))) for sg in itertools.product((-1, 1), repeat=3))
    assert worst == pytest.approx(0.25 * 5.0, rel=1e-12)
    # S4, orthogonal wheels, J_b = J17 - 10 I: alpha_j J_b,jj = 0.25 tau_max / (worst row 1 of |J_b| / J_b,jj)
    if axes == "orthogonal":
        np.testing.assert_allclose(alpha * np.diag(J_b), 1.25 / (1 + 14.95 / 167 + 1.2 / 394), rtol=1e-12)
    # proportional to the margin, independent of anything but nominal J_b, G, tau_max
    np.testing.assert_allclose(acceleration_limits(J_b, Gp, 5.0, 0.5), 2.0 * alpha, rtol=1e-14)


def test_kinematic_mpc_rate_and_acceleration_limits():
    cfg, bl = ControllerConfig(), BaselineConfig()
    alpha = np.array([0.0024, 0.0068, 0.0029])
    mpc = KinematicMPC(cfg, bl, accel_max=alpha)
    assert mpc.qp.A.shape == (12 * bl.N_u, 3 * bl.N_u)
    dw = alpha * bl.t_s
    rng = np.random.default_rng(3)
    for _ in range(30):
        sig = rng.uniform(-0.4, 0.4, 3)
        wd_prev = rng.uniform(-bl.omega_max, bl.omega_max, 3)
        omega_d, w0, status, *_ = mpc.step(sig, wd_prev)
        assert status == "optimal"
        assert np.max(np.abs(omega_d)) <= bl.omega_max * (1 + 1e-9)
        assert np.all(np.abs(omega_d - wd_prev) <= dw * (1 + 1e-9))
        np.testing.assert_allclose(mrp_G(sig) @ omega_d, w0, atol=1e-14)
    # from rest with a large error the first move uses the whole acceleration bound, toward sigma = 0
    mpc.reset()
    sig = np.array([0.2, -0.15, 0.18])
    omega_d, *_ = mpc.step(sig, np.zeros(3))
    np.testing.assert_allclose(np.abs(omega_d), dw, rtol=1e-6)
    assert np.all(np.sign(omega_d) == -np.sign(sig))
    # without accel_max (spec literal) there are no acceleration rows and the rate limit is reached at once
    lit = KinematicMPC(cfg, spec_literal_baseline())
    assert lit.qp.A.shape == (60, 30) and lit.t_s == 0.1
    omega_d, *_ = lit.step(sig, np.zeros(3))
    assert np.isclose(np.max(np.abs(omega_d)), bl.omega_max, rtol=1e-6)


def test_sig_boundary_layer():
    phi = 1e-3
    for s in (-0.3, -2e-3, 2e-3, 0.05):  # outside: the pure sig^a
        assert bsmc._sig_bl(s, 0.5, phi) == bsmc._sig(s, 0.5)
    for s in (-9e-4, -1e-6, 0.0, 4e-4):  # inside: linear with slope phi^(a-1)
        assert bsmc._sig_bl(s, 0.5, phi) == pytest.approx(s / np.sqrt(phi), rel=1e-14, abs=0)
    assert bsmc._sig_bl(phi * (1 - 1e-12), 0.5, phi) == pytest.approx(np.sqrt(phi), rel=1e-9)  # continuous
    assert bsmc._sig_bl(1e-8, 0.5, 0.0) == bsmc._sig(1e-8, 0.5)  # phi = 0: pure law


def _check_smc_law(scn, n_steps):
    ctl = BaselineController.from_scenario(scn)
    plant = Plant(scn.spacecraft, scn.wheels, scn.piezo)
    L = plant.layout
    bl = scn.baseline
    rng = np.random.default_rng(2)
    ctl.reset(0.0, _meas(rng))
    M = ctl.model.M
    foh = bl.rate_hold == "foh"
    cmd_prev = np.zeros(3)
    for k in range(n_steps):
        m = _meas(rng)
        wdd_before = ctl._state.omega_d_dot.copy()
        out = ctl.update(0.01 * k, m)
        if out.mpc is not None:  # new outer command
            cmd = out.mpc.v
            slope = (cmd - cmd_prev) / bl.t_s
            j0, start = k, (cmd_prev if foh else cmd)
            cmd_prev = cmd
        if foh:  # ramp from the previous command; omega_d_dot is the exact slope
            assert_close_to_signal(out.v, start + (k - j0) * 0.01 * slope, IDENTITY_RTOL, "ramp", scale=bl.omega_max)
            wdd = slope
        else:  # held command; omega_d_dot filtered (exact first-order lag of the held raw derivative)
            np.testing.assert_array_equal(out.v, start)
            wdd = ctl._state.omega_d_dot
            alpha = 1 - np.exp(-0.01 / bl.tau_filter)
            assert_close_to_signal(wdd, wdd_before + alpha * (ctl._state.omega_d_dot_raw - wdd_before), IDENTITY_RTOL, "lag",
                                   floor=signal_scale(ctl._state.omega_d_dot_raw))
        x = np.zeros(L.size)
        x[L.sigma], x[L.omega], x[L.eta], x[L.eta_dot], x[L.h_w] = m.sigma_BN, m.omega_BN_B, m.eta, m.eta_dot, m.h_w
        N = M @ plant.derivative(0.0, x, np.zeros(3))[L.omega]  # omega_dot = M^-1 N(x) at zero torque
        s = m.omega_BN_B - out.v
        sig = lambda p: np.abs(s) ** p * np.sign(s)  # noqa: E731
        sig_a = np.where(np.abs(s) < bl.phi_bl, s * bl.phi_bl ** (bl.a - 1.0) if bl.phi_bl > 0 else 0.0, sig(bl.a))
        u = -N + M @ wdd - M @ (bl.k1 * sig_a + bl.k2 * sig(bl.b_exp)) - bl.k3 * np.tanh(s / bl.eps)
        np.testing.assert_allclose(out.u_c_raw, u, rtol=1e-10, atol=1e-10)
        np.testing.assert_array_equal(out.u_c, np.clip(out.u_c_raw, -5, 5))
        np.testing.assert_array_equal(out.xi_hat, np.zeros(3))


def test_smc_law_spec_literal():
    """u_raw = -N + M omega_d_dot - M [k1 sig^a(s) + k2 sig^b(s)] - k3 tanh(s / eps), held omega_d, filter."""
    _check_smc_law(Scenario(wheels=Wheels(actuator="ideal"), baseline=spec_literal_baseline()), 25)


def test_smc_law_default_foh_boundary_layer():
    """The same law with sig_phi^a and the first-order hold: omega_d ramps, omega_d_dot is the exact slope."""
    bl = replace(BaselineConfig(), phi_bl=0.02)  # wide layer so that the random s fall on both sides
    _check_smc_law(Scenario(wheels=Wheels(actuator="ideal"), baseline=bl), 120)


def test_guards(caplog):
    for bad in (dict(a=1.2), dict(omega_max=0.0), dict(accel_margin=1.5), dict(accel_margin=-0.1),
                dict(phi_bl=-1e-3), dict(t_s=0.015), dict(N_p=10, N_u=20), dict(t_s=0.0)):
        with pytest.raises(ParameterError):
            BaselineController.from_scenario(Scenario(baseline=replace(BaselineConfig(), **bad)))
    ctl = BaselineController.from_scenario(Scenario())
    with pytest.raises(RuntimeError):
        ctl.update(0.0, _meas(np.random.default_rng(0)))
    # a horizon shorter than the longest planned stop is reported (logging, never print)
    with caplog.at_level(logging.WARNING, logger="flexsat.control.baseline_smc"):
        BaselineController.from_scenario(Scenario(baseline=replace(BaselineConfig(), N_p=10, N_u=10)))
    assert "shorter than the longest stop" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="flexsat.control.baseline_smc"):
        BaselineController.from_scenario(load_builtin("S4"))
    assert caplog.text == ""


def test_nominal_slew_converges():
    scn = Scenario(wheels=Wheels(actuator="ideal"))
    plant = Plant(scn.spacecraft, scn.wheels, scn.piezo)
    L = plant.layout
    ctl = BaselineController.from_scenario(scn)
    ctl.record_qps = True
    x = plant.initial_state(scn.initial)

    def meas(x):
        return Measurement(x[L.sigma].copy(), x[L.omega].copy(), x[L.eta].copy(), x[L.eta_dot].copy(),
                           x[L.h_w].copy(), plant.wheel_speed(x), False)

    ctl.reset(0.0, meas(x))
    wmax = umax = 0.0
    wd_prev = np.zeros(3)
    for k in range(6000):
        out = ctl.update(0.01 * k, meas(x))
        assert out.mpc is None or out.mpc.branch == 0
        # first-order hold: omega_d is continuous, its slope within the planned acceleration bound
        assert np.all(np.abs(out.v - wd_prev) <= ctl.accel_max * 0.01 * (1 + 1e-9) + 1e-15)
        wd_prev = out.v
        umax = max(umax, np.max(np.abs(out.tau_cmd)))
        x, _ = plant.step(0.01 * k, x, 0.01, 1, out.tau_cmd)
        wmax = max(wmax, np.max(np.abs(x[L.omega])))
    assert np.rad2deg(mrp_principal_angle(x[L.sigma])) < 1e-3
    assert umax <= 0.3 * 5.0  # the plan spends 25 % of the nominal authority (+ flex and gyroscopic terms)
    assert wmax < 1.1 * scn.baseline.omega_max
    assert len(ctl.recorded_qps) == 6000 // 50


@pytest.mark.parametrize("name, settle_max", [("S4", 42.0), ("S2", 37.0)])
def test_settles_in_faulted_scenarios(name, settle_max):
    """S4 (J17 plant, E_f, 1.3 J, A_d = 0.1) and S2: settles, in band, no breach, no chattering at rest."""
    res = simulate(_baseline_scenario(name, t_final=60.0))
    met = compute_metrics(res)
    sa = (met.settle_abs_phi, met.settle_abs_theta, met.settle_abs_psi)
    s2 = (met.settle_2pct_phi, met.settle_2pct_theta, met.settle_2pct_psi)
    assert max(sa) < settle_max and max(s2) < settle_max
    assert min(sa) > met.t_min_bound * 0.9  # and never faster than physics allows (docs/deviations.md R4)
    assert met.final_error_deg < 0.02 and met.max_error_late_deg < 0.02
    assert met.torque_limit_breach == 0.0 and met.has_nan == 0.0
    assert _chatter(res, 50.0) < 1e-4
    assert np.all(res.mpc["branch"] == 0)


def test_spec_literal_limit_cycles_in_S4():
    """The docs/model.md §7 literal design never settles on the faulted J17 plant (why the defaults differ)."""
    res = simulate(_baseline_scenario("S4", t_final=100.0, baseline=spec_literal_baseline()))
    met = compute_metrics(res)
    assert met.settle_abs_phi == np.inf and met.max_error_late_deg > 5.0


def test_boundary_layer_removes_chattering_at_rest():
    """Nominal S0 from 0.01 deg: the pure sig^0.5 at dt_c = 10 ms chatters (~0.5 N m steps), sig_phi does not."""
    scn = _baseline_scenario("S0", t_final=10.0)
    scn = replace(scn, initial=replace(scn.initial, attitude=np.array([0.01, 0.0, 0.0])))
    pure = simulate(replace(scn, baseline=replace(BaselineConfig(), phi_bl=0.0)))
    layer = simulate(scn)
    assert _chatter(pure, 5.0) > 0.1
    assert _chatter(layer, 5.0) < 1e-5
    assert compute_metrics(layer).final_error_deg < 1e-3


def test_row_supports_cover_the_kinematic_qp_rows():
    """The baseline's row supports hold every nonzero of its assembled A, and the own solver gives the
    same answer with and without them (the reference backends as well: they zero A outside)."""
    from flexsat.qp import WarmStart, make_solver

    scn = load_builtin("S4")
    scn = replace(scn, controller=replace(scn.controller, kind="baseline"), sim=replace(scn.sim, t_final=20.0))
    ctl = BaselineController.from_scenario(scn)
    ctl.record_qps = True
    simulate(scn, controller=ctl)
    qps = ctl.recorded_qps
    assert len(qps) > 10
    solver = make_solver("active_set", qps[0].H)
    n = qps[0].H.shape[0]
    cols = np.arange(n)
    for q in qps[::5]:
        rs = q.row_support
        inside = (cols >= rs[:, :1]) & (cols < rs[:, 1:])
        assert not np.any(q.A[~inside])
        warm = None if q.warm_active is None else WarmStart(x=q.warm_x, active=q.warm_active)
        dense = solver.solve(q.f, q.A, q.b, warm)
        sparse = solver.solve(q.f, q.A, q.b, warm, rs)
        assert dense.status == sparse.status == q.status == "optimal"
        # dense vs supports vs the closed loop's own solve: different code paths (conftest.py tiers)
        assert_iterations_close(sparse.iterations, dense.iterations, "supports vs dense")
        assert_iterations_close(sparse.iterations, q.iterations, "re-solve vs recorded")
        assert_close_to_signal(sparse.x, dense.x, PATH_RTOL, "supports vs dense", floor=1.0)


def test_kinematic_mpc_one_step_end_for_the_compiled_and_the_python_path():
    """The outer step ends in one kernel (``_kinematic_finish``) whether the QP was solved compiled
    (:func:`~flexsat.control.baseline_smc.kinematic_step`) or in Python (:meth:`KinematicMPC.step`): the same
    command, warm start and counts on every step, and on a failed solve the previous command clipped to
    ``omega_max`` with the warm start dropped."""
    scn = _baseline_scenario("S4")
    a = BaselineController.from_scenario(scn).mpc  # its step() solves in Python
    b = BaselineController.from_scenario(scn).mpc  # kinematic_step on its handle
    rng = np.random.default_rng(3)
    wd_a = wd_b = np.zeros(3)
    for k in range(40):
        sigma = np.ascontiguousarray(0.3 * rng.standard_normal(3) / (1 + k))
        wd_a, w0, status, its, nact, branch, _ = a.step(sigma, wd_a)
        assert bsmc.kinematic_step(b.handle, sigma, np.ascontiguousarray(wd_b)) == 0
        wd_b = b.handle.payload.omega_d.copy()
        assert status == "optimal" and branch == 0
        np.testing.assert_array_equal(wd_a, wd_b)
        assert a.warm_start is not None and b.warm_start is not None
        np.testing.assert_array_equal(a.warm_start.x, b.warm_start.x)
        np.testing.assert_array_equal(a.warm_start.active, b.warm_start.active)
    failed = SimpleNamespace(status="infeasible", x=None, active=np.zeros(0, dtype=np.int64), iterations=7, lam=None)
    a.solver.solve = lambda *args, **kw: failed
    big = np.array([10.0, -10.0, 0.01])
    wd, w0, status, its, nact, branch, _ = a.step(np.array([0.1, 0.0, 0.0]), big)
    np.testing.assert_array_equal(wd, np.clip(big, -a.omega_max, a.omega_max))
    assert (status, its, nact, branch) == ("infeasible", 7, 0, 2)
    assert a.warm_start is None
