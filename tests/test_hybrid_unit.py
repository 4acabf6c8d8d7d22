"""HybridController unit tests (control/hybrid.py; docs/model.md §0, §2.1, §3 to §6)."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import IDENTITY_RTOL, PATH_RTOL, assert_close_to_signal

from flexsat.attitude import mrp_G, mrp_principal_angle
from flexsat.control.allocation import pyramid_axes
from flexsat.control.base import Controller, ControlOutput, Measurement
from flexsat.control.allocation import WheelAllocation
from flexsat.control.eso import PAPER_BETA, CascadeESO, eso_parameters, eso_step
from flexsat.control.hybrid import (
    HybridController,
    mpc_ratio,
    small_signal_loop,
    small_signal_radius,
    unconstrained_mpc_gain,
)
from flexsat.control.lmpc import LMPC
from flexsat.dynamics.plant import Plant
from flexsat.params import (
    ControllerConfig,
    Disturbance,
    Faults,
    InitialState,
    ParameterError,
    Scenario,
    Uncertainty,
    Wheels,
)

RNG = np.random.default_rng(5)


def _meas(sigma, omega=None, eta=None, eta_dot=None, h_w=None, switched=False, nw=3):
    z3 = np.zeros(3)
    return Measurement(
        sigma_BN=np.asarray(sigma, float), omega_BN_B=z3 if omega is None else np.asarray(omega, float),
        eta=z3 if eta is None else np.asarray(eta, float), eta_dot=z3 if eta_dot is None else np.asarray(eta_dot, float),
        h_w=np.zeros(nw) if h_w is None else np.asarray(h_w, float), Omega=np.zeros(nw), switched=switched,
    )


def _random_meas(rng, nw=3):
    return _meas(rng.uniform(-0.2, 0.2, 3), rng.uniform(-0.01, 0.01, 3), rng.uniform(-0.02, 0.02, 3),
                 rng.uniform(-0.02, 0.02, 3), rng.uniform(-5, 5, nw), nw=nw)


def _run(ctl, meas_list):
    ctl.reset(0.0, meas_list[0])
    return [ctl.update(0.01 * k, m) for k, m in enumerate(meas_list)]


# ----------------------------------------------------------------------------- BLAS context
def _setup_arrays(ctl):
    """Every set-up matrix of a built-in controller (nominal model, allocation, MPC cost and prediction)."""
    out = {f"model.{k}": np.asarray(v) for k, v in ctl.model.data._asdict().items()}
    out["G_pinv"] = ctl.model.allocation.G_pinv
    mpc = ctl.lmpc if isinstance(ctl, HybridController) else ctl.mpc
    for name in ("H", "K_z", "K_v", "Psi", "Gamma", "Theta"):
        out[f"mpc.{name}"] = getattr(mpc, name)
    if isinstance(ctl, HybridController):
        out["mpc.P_L"] = ctl.lmpc.P_L
    elif ctl.accel_max is not None:
        out["accel_max"] = ctl.accel_max
    return out


@pytest.mark.parametrize("kind", ["hybrid", "baseline"])
def test_setup_is_the_same_inside_and_outside_a_single_threaded_blas_context(kind):
    """The built-in controllers compute their set-up inside ``single_threaded_blas()`` themselves, so a
    controller built under a multi-threaded BLAS and one built inside the context have bit-identical
    matrices and outputs (the same code path twice; issue: a result never depends on how the caller
    built the controller). Horizon 60: there a 4-thread OpenBLAS changes ``H`` by ~1e-12 when the
    context is missing."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    from flexsat.blas import single_threaded_blas
    from flexsat.config import load_builtin
    from flexsat.sim import build_controller

    scn = load_builtin("S2")
    scn = replace(scn, controller=replace(scn.controller, kind=kind, N_p=60, N_u=60),
                  baseline=replace(scn.baseline, N_p=60, N_u=60))
    with threadpoolctl.threadpool_limits(limits=4, user_api="blas"):
        outside = build_controller(scn)
    with single_threaded_blas():
        inside = build_controller(scn)
    a, b = _setup_arrays(outside), _setup_arrays(inside)
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    ms = [_random_meas(np.random.default_rng(3)) for _ in range(25)]
    for oa, ob in zip(_run(outside, ms), _run(inside, ms)):
        for name in ("tau_cmd", "u_c", "u_c_raw", "v", "v_eff", "xi_hat", "u_p"):
            np.testing.assert_array_equal(getattr(oa, name), getattr(ob, name), err_msg=name)


# ----------------------------------------------------------------------------- nominal only
def test_never_touches_truth_parameters(monkeypatch):
    """Extreme uncertainty, faults and disturbance change nothing in the controller."""
    wild = Scenario(
        uncertainty=Uncertainty(inertia_scale=3.0, delta_J=np.array([[50.0, 5, 0], [5, -20, 0], [0, 0, 10]])),
        faults=Faults(effectiveness=np.zeros(3), bias=np.array([1.0, -1.0, 2.0]), onset=0.0),
        disturbance=Disturbance(kind="eq78", amplitude=2.0),
    )
    clean = Scenario()

    def boom(self):
        raise AssertionError("the controller asked for the truth spacecraft")

    monkeypatch.setattr(Scenario, "truth_spacecraft", boom)
    a = HybridController.from_scenario(wild)
    b = HybridController.from_scenario(clean)
    for fa, fb in zip(a.model.data, b.model.data):
        np.testing.assert_array_equal(fa, fb)
    M_formula = clean.spacecraft.J_s - 10 * np.eye(3) - clean.spacecraft.modes.delta.T @ clean.spacecraft.modes.delta
    assert_close_to_signal(a.model.M, M_formula, IDENTITY_RTOL, "M")  # the model's arithmetic vs this formula
    # only the four nominal sections are read: a bare namespace with them suffices
    c = HybridController.from_scenario(SimpleNamespace(spacecraft=clean.spacecraft, wheels=clean.wheels,
                                                       piezo=clean.piezo, controller=clean.controller))
    ms = [_random_meas(np.random.default_rng(1)) for _ in range(25)]
    for oa, ob, oc in zip(_run(a, ms), _run(b, ms), _run(c, ms)):
        for name in ("tau_cmd", "u_c", "u_c_raw", "v", "v_eff", "xi_hat", "u_p"):
            np.testing.assert_array_equal(getattr(oa, name), getattr(ob, name))
            np.testing.assert_array_equal(getattr(oa, name), getattr(oc, name))


def test_protocol_and_guards():
    ctl = HybridController.from_scenario(Scenario())
    assert isinstance(ctl, Controller)
    with pytest.raises(RuntimeError):
        ctl.update(0.0, _meas(np.zeros(3)))
    with pytest.raises(NotImplementedError):
        HybridController.from_scenario(Scenario(controller=ControllerConfig(alpha_output=0.1)))
    with pytest.raises(ParameterError):
        HybridController.from_scenario(Scenario(controller=ControllerConfig(t_s=0.105)))
    assert mpc_ratio(0.1, 0.01) == 10 and mpc_ratio(0.05, 0.01) == 5 and mpc_ratio(0.3, 0.1) == 3


@pytest.mark.parametrize("t_s,ratio", [(0.1, 10), (0.05, 5), (0.01, 1)])
def test_mpc_runs_every_ratio_calls(t_s, ratio):
    ctl = HybridController.from_scenario(Scenario(controller=ControllerConfig(t_s=t_s)))
    m = _random_meas(RNG)
    ctl.reset(0.0, m)
    ran = []
    for k in range(35):
        t = k * 0.01 + 1e-13 * (k % 3)  # float noise in t must not matter
        ran.append(ctl.update(t, m).mpc is not None)
    assert [k for k, r in enumerate(ran) if r] == list(range(0, 35, ratio))


# ----------------------------------------------------------------------------- the inner update
@pytest.mark.parametrize("nw", [3, 4])
def test_output_consistency(nw):
    """u_raw = D^-1 (v - xi - E); tau = clip(-G^+ u_raw); u_c = -G tau; v_eff = E + D u_c."""
    wheels = Wheels() if nw == 3 else Wheels(axes=pyramid_axes(), I_w=np.full(4, 10.0))
    ctl = HybridController.from_scenario(Scenario(wheels=wheels))
    rng = np.random.default_rng(9)
    ms = [_random_meas(rng, nw) for _ in range(30)]
    ctl.reset(0.0, ms[0])
    al = ctl.model.allocation
    sat = 0
    for k, m in enumerate(ms):
        xi_prior = ctl.xi_hat
        out = ctl.update(0.01 * k, m)
        assert isinstance(out, ControlOutput)
        T = ctl.model.terms(m.sigma_BN, m.omega_BN_B, m.eta, m.eta_dot, m.h_w)
        np.testing.assert_array_equal(out.xi_hat, xi_prior)  # the prior estimate, handed on
        np.testing.assert_allclose(out.u_c_raw, T.D_inv @ (out.v - out.xi_hat - T.E), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.tau_cmd, np.clip(-al.G_pinv @ out.u_c_raw, -5, 5), rtol=0, atol=1e-12)
        np.testing.assert_allclose(out.u_c, -al.G @ out.tau_cmd, rtol=0, atol=1e-13)
        np.testing.assert_allclose(out.v_eff, T.E + T.D @ out.u_c, rtol=0, atol=1e-14)
        np.testing.assert_allclose(out.u_p, 5e-4 * Scenario().spacecraft.modes.delta_p.T @ m.eta_dot, atol=1e-16)
        np.testing.assert_array_equal(out.v, ctl.v_hold)
        sat += np.any(np.abs(out.u_c_raw) > 5)
        assert out.tau_cmd.shape == (nw,)
    assert sat > 0  # random states do saturate: the clip path is exercised


def test_eso_inside_equals_standalone():
    ctl = HybridController.from_scenario(Scenario())
    eso = CascadeESO(ctl.config)
    rng = np.random.default_rng(2)
    ms = [_random_meas(rng) for _ in range(40)]
    ctl.reset(0.0, ms[0])
    eso.reset(mrp_G(ms[0].sigma_BN) @ ms[0].omega_BN_B)
    for k, m in enumerate(ms):
        out = ctl.update(0.01 * k, m)
        # the controller's ESO vs the standalone class: two code paths, same equations
        assert_close_to_signal(out.xi_hat, eso.xi_hat, PATH_RTOL, "xi_hat", floor=1e-3)
        eso.update(mrp_G(m.sigma_BN) @ m.omega_BN_B, out.v_eff)
    assert np.max(np.abs(eso.xi_hat)) > 1e-3  # inconsistent random data: a visible estimate


@pytest.mark.parametrize("eso,piezo", [(False, True), (True, False)])
def test_switches(eso, piezo):
    pytest.importorskip("daqp")
    cfg = ControllerConfig(eso=eso, piezo=piezo, lyapunov=False, rate_rows=False, qp_backend="daqp")
    ctl = HybridController.from_scenario(Scenario(controller=cfg))
    assert ctl.lmpc.layout.n_rows == 60 and ctl.lmpc.solver.name == "daqp"
    rng = np.random.default_rng(4)
    for o in _run(ctl, [_random_meas(rng) for _ in range(15)]):
        if not eso:
            assert not np.any(o.xi_hat)
        if not piezo:
            assert not np.any(o.u_p)
        if o.mpc is not None:
            assert not o.mpc.lyapunov_active


def test_record_qps_attribute():
    ctl = HybridController.from_scenario(Scenario())
    assert ctl.recorded_qps is None
    ctl.record_qps = True
    _run(ctl, [_random_meas(RNG) for _ in range(21)])
    assert len(ctl.recorded_qps) >= 3 and ctl.recorded_qps[0].A.shape == (121, 30)


# ----------------------------------------------------------------------------- shadow switch
def test_shadow_switch_mapping():
    """docs/model.md §2.1: z1 = s1 = y_dot+, z2 = D(x+) D(x-)^-1 xi-, s2 = 0; the last torque is reproduced."""
    scn = Scenario(wheels=Wheels(tau_max=1e4))  # large authority: the torque is not clipped
    ctl = HybridController.from_scenario(scn)
    e = np.array([0.6, -0.5, 0.55])
    sig_m = e / np.linalg.norm(e) * 1.02  # just outside the unit ball: the plant would switch
    sig_p = -sig_m / (sig_m @ sig_m)
    w = np.array([0.004, -0.002, 0.003])
    kw = dict(omega=w, eta=np.full(3, 0.01), eta_dot=np.full(3, -0.005), h_w=np.array([3.0, -2.0, 1.0]))
    m_minus = _meas(sig_m, **kw)
    ctl.reset(0.0, m_minus)
    for k in range(15):  # y_dot held although v_eff != 0: the ESO builds an estimate
        last = ctl.update(0.01 * k, m_minus)
    xi_m = ctl.xi_hat
    assert np.max(np.abs(xi_m)) > 1e-4
    T_m = ctl.model.terms(sig_m, w, kw["eta"], kw["eta_dot"], kw["h_w"])
    T_p = ctl.model.terms(sig_p, w, kw["eta"], kw["eta_dot"], kw["h_w"])
    u_last = last.u_c.copy()
    assert 1 < np.max(np.abs(u_last)) < 1e4  # unsaturated, so the reproduction is a real check
    out = ctl.update(0.15, _meas(sig_p, switched=True, **kw))
    assert out.mpc is None  # call 15: not an MPC step
    xi_p = T_p.D @ np.linalg.solve(T_m.D, xi_m)
    np.testing.assert_allclose(out.xi_hat, xi_p, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(out.u_c, u_last, rtol=0, atol=1e-11)
    np.testing.assert_allclose(out.v, T_p.E + xi_p + T_p.D @ u_last, rtol=1e-12, atol=1e-15)
    assert ctl.lmpc.warm_start is None
    # the ESO state right after the reset (before its first step), on a second controller
    ctl2 = HybridController.from_scenario(scn)
    ctl2.reset(0.0, m_minus)
    for k in range(15):
        ctl2.update(0.01 * k, m_minus)
    ctl2._on_switch(ctl2._arrays(_meas(sig_p, **kw)))
    st = ctl2._state.eso
    ydot_p = mrp_G(sig_p) @ w
    np.testing.assert_allclose(st[0:3], ydot_p, atol=1e-17)
    np.testing.assert_allclose(st[6:9], ydot_p, atol=1e-17)
    np.testing.assert_allclose(st[3:6], xi_p, rtol=1e-12, atol=1e-15)
    assert not np.any(st[9:12])


# ----------------------------------------------------------------------------- tiny closed loops
def _closed_loop(scn, t_final, dt=0.01):
    plant = Plant(scn.truth_spacecraft(), scn.wheels, scn.piezo if scn.controller.piezo else None,
                  scn.faults, scn.disturbance)
    L = plant.layout
    ctl = HybridController.from_scenario(scn)
    x = plant.initial_state(scn.initial)

    def meas(x, sw):
        return Measurement(x[L.sigma].copy(), x[L.omega].copy(), x[L.eta].copy(), x[L.eta_dot].copy(),
                           x[L.h_w].copy(), plant.wheel_speed(x), sw)

    ctl.reset(0.0, meas(x, False))
    sw = False
    n = int(round(t_final / dt))
    log = dict(u=np.zeros((n, 3)), tau=np.zeros((n, L.n_wheels)), branch=[], angle=np.zeros(n), V=[],
               n_switches=0, sigma_max=0.0)
    for k in range(n):
        out = ctl.update(k * dt, meas(x, sw))
        if out.mpc is not None:
            log["branch"].append(out.mpc.branch)
            log["V"].append(out.mpc.V)
        log["u"][k], log["tau"][k] = out.u_c, out.tau_cmd
        x, nsw = plant.step(k * dt, x, dt, 1, out.tau_cmd)
        sw = nsw > 0
        log["n_switches"] += nsw
        log["sigma_max"] = max(log["sigma_max"], float(np.linalg.norm(x[L.sigma])))
        log["angle"][k] = np.rad2deg(mrp_principal_angle(x[L.sigma]))
    return plant, x, log


@pytest.mark.parametrize("nw", [3, 4])
def test_nominal_slew_converges(nw):
    paper = ControllerConfig(variant="paper")  # the paper's T3 (the robust variant brakes earlier: slower)
    if nw == 3:
        scn = Scenario(wheels=Wheels(actuator="ideal"), controller=paper)
    else:
        scn = Scenario(wheels=Wheels(axes=pyramid_axes(), I_w=np.full(4, 10.0), actuator="ideal"),
                       faults=Faults(effectiveness=np.ones(4), bias=np.zeros(4)),
                       initial=InitialState(Omega=np.zeros(4), i_a=np.zeros(4)), controller=paper)
    plant, x, log = _closed_loop(scn, 40.0)
    assert log["angle"][0] > 40
    assert log["angle"][-1] < 1e-3
    assert np.max(np.abs(log["tau"])) <= 5.0
    assert np.max(np.abs(log["u"])) > 4.9  # the slew uses the authority
    b = np.bincount(log["branch"], minlength=3)
    assert b[2] == 0 and b[0] >= 0.95 * b.sum()
    # T3: H_N(0) = 0 => at rest the wheels carry no body momentum (G h_w = 0; with 4 wheels a
    # null-space spin left by per-wheel clipping is allowed)
    assert np.linalg.norm(plant.G @ x[plant.layout.h_w]) < 1e-3
    V = np.array(log["V"])
    assert V[-1] < 1e-12 * V[0]


def test_eso_removes_offset_under_mismatch():
    """1.3 J truth, constant disturbance: with the ESO the attitude error goes to ~0; without it an offset stays."""
    base = Scenario(wheels=Wheels(actuator="ideal"), uncertainty=Uncertainty(inertia_scale=1.3),
                    disturbance=Disturbance(kind="constant", constant=np.array([0.1, -0.05, 0.08])))
    final = {}
    for eso in (True, False):
        scn = replace(base, controller=replace(base.controller, eso=eso))
        _, _, log = _closed_loop(scn, 60.0)
        final[eso] = log["angle"][-1]
    assert final[True] < 1e-3
    assert final[False] > 10 * final[True]


@pytest.mark.parametrize("eso", [False, True])
def test_slew_through_180_deg_with_shadow_switch(eso):
    """T7: start at 179 deg rotating away at 0.05 rad/s; sigma crosses |sigma| = 1, the plant switches
    to the shadow set and the controller (ESO and MPC memory mapped) converges."""
    axis = np.array([1.0, 2.0, -1.5]) / np.linalg.norm([1.0, 2.0, -1.5])
    scn = Scenario(wheels=Wheels(actuator="ideal"),
                   initial=InitialState(attitude_kind="mrp", attitude=axis * np.tan(np.deg2rad(179.0) / 4),
                                        omega_BN_B=0.05 * axis),
                   controller=ControllerConfig(eso=eso))
    plant, x, log = _closed_loop(scn, 100.0)
    assert log["n_switches"] >= 1
    assert log["sigma_max"] <= 1.0
    assert np.all(np.isfinite(x))
    assert log["angle"][-1] < 1e-3
    assert np.max(np.abs(log["tau"])) <= 5.0


def test_cascade_eso_limit_cycle_at_low_effectiveness():
    """The paper's cascade ESO (beta = 10/50/50/50, b0 = 1) limit-cycles where the small-signal model says
    (stable only for b/b0 > 0.55): with every wheel at 40 % effectiveness the attitude does not settle and
    the torque chatters at the limit, at 65 % it converges. The default bandwidth gains converge at 40 %
    and at 15 % (S2's weakest axis is b = 0.30)."""
    def run(beta, e):
        scn = Scenario(wheels=Wheels(actuator="ideal"), faults=Faults(effectiveness=np.full(3, e)),
                       controller=ControllerConfig(eso=True) if beta is None else
                       ControllerConfig(eso=True, beta=np.array(beta)))
        _, _, log = _closed_loop(scn, 80.0 if e > 0.2 else 150.0)
        return log["angle"][-1000:].max(), np.abs(log["u"][-1000:]).max()

    err, umax = run(PAPER_BETA, 0.4)
    assert err > 1e-3 and umax > 4.9
    err, umax = run(PAPER_BETA, 0.65)
    assert err < 1e-5 and umax < 0.01
    for e in (0.4, 0.15):
        err, umax = run(None, e)
        assert err < 1e-5 and umax < 0.01, e


# ----------------------------------------------------------------------------- small-signal analysis
def test_unconstrained_mpc_gain_matches_lmpc():
    """The gain of small_signal_loop is the LMPC's first move when no row is active (D = I, E = 0)."""
    cfg = ControllerConfig(lyapunov=False)
    lm = LMPC(cfg, WheelAllocation.from_wheels(Wheels()))
    for axis in range(3):
        k = unconstrained_mpc_gain(cfg, axis)
        z = np.zeros(6)
        z[axis], z[3 + axis] = 1e-3, -4e-4
        vp = np.zeros(3)
        vp[axis] = 2e-4
        lm.invalidate_warm_start()
        v, rec = lm.step(z, vp, vp, np.zeros(3), np.eye(3))
        assert rec.branch == 0 and rec.active_set_size == 0
        dv = v - vp
        np.testing.assert_allclose(dv[axis], k @ [z[axis], z[3 + axis], vp[axis]], rtol=1e-10, atol=1e-16)
        np.testing.assert_allclose(np.delete(dv, axis), 0.0, atol=1e-15)  # decoupled axes
    np.testing.assert_allclose(unconstrained_mpc_gain(ControllerConfig()), [-3.7532, -5.7872, -0.81741], rtol=1e-4)


@pytest.mark.parametrize("beta", [None, PAPER_BETA], ids=["default", "paper"])
@pytest.mark.parametrize("b", [0.3, 1.0, 2.5])
def test_small_signal_loop_matches_the_kernels(beta, b):
    """One MPC period of the linear model equals stepping the real kernels: LMPC.step (unconstrained), the
    compiled eso_step and the exact ZOH plant y_ddot = b v_eff, with the inner law v_eff = v - xi_hat."""
    cfg = ControllerConfig(lyapunov=False) if beta is None else ControllerConfig(lyapunov=False, beta=np.array(beta))
    lm = LMPC(cfg, WheelAllocation.from_wheels(Wheels()))
    eprm = eso_parameters(cfg)
    dt, ratio = cfg.dt_c, mpc_ratio(cfg.t_s, cfg.dt_c)
    x0 = np.array([1e-4, -2e-5, 1e-5, 3e-6, -1e-5, -2e-6, 1e-5])  # [y, w, z1, z2, s1, s2, v], axis 0
    Mo = small_signal_loop(cfg, b)
    y, w = x0[0], x0[1]
    eso = np.zeros(12)
    eso[[0, 3, 6, 9]] = x0[2:6]
    v = np.array([x0[6], 0.0, 0.0])
    for period in range(3):
        z = np.array([y, 0, 0, w, 0, 0])
        v, rec = lm.step(z, v, v, np.zeros(3), np.eye(3))
        assert rec.active_set_size == 0
        for _ in range(ratio):
            u = v[0] - (eso[3] + eso[9])  # prior estimate
            eso_step(eso, np.array([w, 0, 0]), np.array([u, 0, 0]), eprm)
            y, w = y + dt * w + 0.5 * dt * dt * b * u, w + dt * b * u
        x_model = np.linalg.matrix_power(Mo, period + 1) @ x0
        np.testing.assert_allclose([y, w, *eso[[0, 3, 6, 9]], v[0]], x_model, rtol=1e-9, atol=1e-13 * np.abs(x0).max())


def test_small_signal_stability_ranges():
    """control/eso.py: the paper's gains destabilise the loop at S2's gains b = 0.30 .. 0.44 (stable only for
    b/b0 > 0.55, > 0.60 with the 3.3 ms current loop); the default bandwidth gains keep it stable for
    0.076 < b/b0 < 5.8 with that lag, 0.074 .. 6.6 without; the bounds are tight (the test can fail)."""
    paper = ControllerConfig(beta=np.array(PAPER_BETA))
    default = ControllerConfig()
    for b in (0.30, 0.38, 0.44, 0.50):
        assert small_signal_radius(paper, b) > 1.0
        assert small_signal_radius(paper, b, actuator_tau=1 / 300) > 1.0
    for b in (0.56, 0.75, 1.0, 1.5):
        assert small_signal_radius(paper, b) < 1.0
    assert small_signal_radius(paper, 0.58, actuator_tau=1 / 300) > 1.0
    for tau, lo, hi in ((0.0, 0.074, 6.6), (1 / 300, 0.076, 5.8)):
        for b in np.geomspace(lo * 1.01, hi / 1.01, 40):
            assert small_signal_radius(default, b, actuator_tau=tau) < 1.0, (tau, b)
        assert small_signal_radius(default, lo * 0.97, actuator_tau=tau) > 1.0
        assert small_signal_radius(default, hi * 1.03, actuator_tau=tau) > 1.0
    # the convergence rate over S0..S2's range is that of the MPC loop itself (b = 1: 0.9307 per t_s)
    rate = [small_signal_radius(default, b, actuator_tau=1 / 300) for b in np.geomspace(0.3, 1.55, 15)]
    assert max(rate) < 0.933
    # the ESO off loop (MPC alone) tolerates any b in [0.01, 4]
    off = ControllerConfig(eso=False)
    assert all(small_signal_radius(off, b) < 1.0 for b in np.geomspace(0.01, 4.0, 20))


def test_rate_rows_use_the_last_applied_torque():
    """docs/model.md §4.4 row 2: the i = 0 rate row bounds u_k - u_{k-1} with u_{k-1} the torque applied over the
    last inner period (saturated), and u_k = D_k^-1 (v - xi_hat - E_k) is exactly the torque the inner law
    then applies at t_k (same E, D, prior xi_hat). The paper variant (its memory is the held v)."""
    ctl = HybridController.from_scenario(Scenario(controller=ControllerConfig(variant="paper")))
    ctl.record_qps = True
    rng = np.random.default_rng(8)
    a, b = _random_meas(rng), _random_meas(rng)  # a smooth path between two random states
    ms = [_meas(*((1 - s) * np.asarray(getattr(a, f)) + s * np.asarray(getattr(b, f))
                  for f in ("sigma_BN", "omega_BN_B", "eta", "eta_dot", "h_w"))) for s in np.linspace(0, 1, 61)]
    ctl.reset(0.0, ms[0])
    prev = None
    checked = 0
    du = ctl.config.du_max
    for k, m in enumerate(ms):
        xi = ctl.xi_hat
        v_prev = ctl.v_hold
        out = ctl.update(0.01 * k, m)
        if out.mpc is not None and prev is not None:
            q = ctl.recorded_qps[-1]
            T = ctl.model.terms(m.sigma_BN, m.omega_BN_B, m.eta, m.eta_dot, m.h_w)
            c = T.D_inv @ (v_prev - T.E - xi)
            lay = ctl.lmpc.layout
            rows_p = [lay.row(2, 0, j) for j in range(3)]
            rows_m = [lay.row(3, 0, j) for j in range(3)]
            full = q.b if q.branch == 0 else None
            if full is not None:
                np.testing.assert_allclose(full[rows_p], du - (c - prev.u_c), rtol=1e-12, atol=1e-12)
                np.testing.assert_allclose(full[rows_m], du + (c - prev.u_c), rtol=1e-12, atol=1e-12)
                np.testing.assert_allclose(q.A[rows_p][:, 0:3], T.D_inv, rtol=1e-12, atol=1e-15)
                checked += 1
            np.testing.assert_allclose(out.u_c_raw, T.D_inv @ (out.v - xi - T.E), rtol=1e-12, atol=1e-12)
        prev = out
    assert checked >= 4
