"""Condensed Lyapunov MPC (control/lmpc.py; docs/model.md §4, tests T5, T6)."""

from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg as sla

from conftest import (
    ITERATION_SLACK,
    PATH_RTOL,
    assert_close_to_signal,
    assert_iterations_close,
)

from flexsat.control.allocation import WheelAllocation, pyramid_axes
from flexsat.control.fbl import NominalModel
from flexsat.control.lmpc import LMPC, continuous_error_model, discretize, lyapunov_matrix
from flexsat.control.mpc_core import ConstraintLayout, cost_matrices, prediction_matrices
from flexsat.params import ControllerConfig, Piezo, Spacecraft, Wheels
from flexsat.qp import WarmStart, make_solver

RNG = np.random.default_rng(11)
ALLOC3 = WheelAllocation.from_wheels(Wheels())


def _simulate_discrete(A_d, B_d, z0, v_prev, dV, N_p, N_u):
    """Brute force: z_{k+1} = A_d z_k + B_d v_k with v_k = v_prev + sum_{l <= min(k, N_u-1)} dv_l."""
    z = z0.copy()
    v = v_prev.copy()
    out = []
    for k in range(N_p):
        if k < N_u:
            v = v + dV[3 * k : 3 * k + 3]
        z = A_d @ z + B_d @ v
        out.append(z)
    return np.concatenate(out)


# ----------------------------------------------------------------------------- prediction model
def test_zoh_is_exact():
    A, B = continuous_error_model()
    for ts in (0.1, 0.37):
        A_d, B_d = discretize(ts, "zoh")
        Mx = sla.expm(np.block([[A, B], [np.zeros((3, 9))]]) * ts)
        np.testing.assert_allclose(A_d, Mx[:6, :6], atol=1e-14)
        np.testing.assert_allclose(B_d, Mx[:6, 6:], atol=1e-14)
    A_e, B_e = discretize(0.1, "euler")
    np.testing.assert_allclose(A_e, np.eye(6) + 0.1 * A, atol=0)
    np.testing.assert_allclose(B_e, 0.1 * B, atol=0)
    with pytest.raises(ValueError):
        discretize(0.1, "tustin")


@pytest.mark.parametrize("method", ["zoh", "euler"])
@pytest.mark.parametrize("N_p,N_u", [(10, 10), (12, 4), (5, 1)])
def test_prediction_matches_brute_force(method, N_p, N_u):
    """T5: Z = Psi z + Gamma v_prev + Theta dV equals stepping the discrete model (1e-12)."""
    A_d, B_d = discretize(0.1, method)
    Psi, Gam, Th = prediction_matrices(A_d, B_d, N_p, N_u)
    assert Psi.shape == (6 * N_p, 6) and Gam.shape == (6 * N_p, 3) and Th.shape == (6 * N_p, 3 * N_u)
    for _ in range(20):
        z0 = RNG.normal(size=6)
        vp = RNG.normal(size=3)
        dV = RNG.normal(size=3 * N_u)
        Z = Psi @ z0 + Gam @ vp + Th @ dV
        np.testing.assert_allclose(Z, _simulate_discrete(A_d, B_d, z0, vp, dV, N_p, N_u), rtol=0, atol=1e-12)


def test_theta_block_lower_toeplitz():
    A_d, B_d = discretize(0.1, "zoh")
    N_p, N_u = 10, 6
    Th = prediction_matrices(A_d, B_d, N_p, N_u)[2]
    blk = lambda j, l: Th[6 * j : 6 * j + 6, 3 * l : 3 * l + 3]  # noqa: E731 (0-based block indices)
    for j in range(N_p):
        for l in range(N_u):
            if l > j:
                assert not np.any(blk(j, l)), (j, l)
            elif j > 0 and l > 0:
                np.testing.assert_array_equal(blk(j, l), blk(j - 1, l - 1))  # constant along diagonals
    # first block column is S_1..S_Np; S_1 = B_d
    np.testing.assert_array_equal(blk(0, 0), B_d)


def test_cost_matrices():
    cfg = ControllerConfig()
    A_d, B_d = discretize(cfg.t_s)
    Psi, Gam, Th = prediction_matrices(A_d, B_d, 10, 10)
    H, Kz, Kv = cost_matrices(Psi, Gam, Th, cfg.Q, cfg.R, 10, 10)
    Qb = np.kron(np.eye(10), np.diag(cfg.Q))
    Rb = np.kron(np.eye(10), np.diag(cfg.R))
    np.testing.assert_allclose(H, 2 * (Th.T @ Qb @ Th + Rb), rtol=1e-14)
    assert np.array_equal(H, H.T)
    assert np.min(np.linalg.eigvalsh(H)) > 2 * 10 * 0.999
    z, vp = RNG.normal(size=6), RNG.normal(size=3)
    F = Psi @ z + Gam @ vp
    np.testing.assert_allclose(Kz @ z + Kv @ vp, 2 * Th.T @ Qb @ F, rtol=1e-12, atol=1e-9)
    # the unconstrained minimiser equals the least-squares minimiser of the stacked cost
    dV = np.linalg.solve(H, -(Kz @ z + Kv @ vp))
    Aq = np.vstack([np.sqrt(Qb) @ Th, np.sqrt(Rb)])
    rq = np.concatenate([-np.sqrt(Qb) @ F, np.zeros(30)])
    np.testing.assert_allclose(dV, np.linalg.lstsq(Aq, rq, rcond=None)[0], rtol=1e-9, atol=1e-12)


# ----------------------------------------------------------------------------- Lyapunov matrix
def test_lyapunov_matrix_against_scipy_and_spec():
    P = lyapunov_matrix(1.0, 7.0)
    A, B = continuous_error_model()
    Acl = A - B @ np.hstack([np.eye(3), 7 * np.eye(3)])
    np.testing.assert_allclose(Acl.T @ P + P @ Acl, -np.eye(6), atol=1e-13)
    np.testing.assert_allclose(P, sla.solve_continuous_lyapunov(Acl.T, -np.eye(6)), atol=1e-13)
    per_axis = np.array([[51 / 14, 0.5], [0.5, 1 / 7]])  # exact solution for (K_e, K_edot) = (1, 7)
    np.testing.assert_allclose(P, np.kron(per_axis, np.eye(3)), atol=1e-13)
    printed = np.array([[3.642857, 0.5], [0.5, 0.142857]])  # docs/model.md §4.5 / §14
    np.testing.assert_allclose(P[np.ix_([0, 3], [0, 3])], printed, atol=5e-7)
    assert np.all(np.linalg.eigvalsh(P) > 0)
    with pytest.raises(ValueError):
        lyapunov_matrix(-1.0, 7.0)


# ----------------------------------------------------------------------------- constraints
def _frozen_terms(rng, model):
    sig = rng.uniform(-0.3, 0.3, 3)
    w = rng.uniform(-0.02, 0.02, 3)
    T = model.terms(sig, w, rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.05, 0.05, 3), rng.uniform(-10, 10, 3))
    z = np.concatenate([sig, T.y_dot])
    return T, z


def test_layout_rows():
    lay = ConstraintLayout(10, 3, True, True)
    assert lay.n_rows == 121 and lay.lyap_row == 120
    keep = lay.keep_branch1
    assert keep.size == 115 and not np.isin([60, 61, 62, 90, 91, 92], keep).any()
    sh = lay.shift
    assert sh[0] == -1 and sh[3] == 0 and sh[33] == 30 and sh[120] == 120
    assert np.all(np.diff(sh[sh >= 0]) > 0)  # monotone: shifted active sets stay sorted
    assert ConstraintLayout(10, 4, False, False).n_rows == 80


def test_box_rows_identity_wheels_equal_spec_formula():
    """G = I: the mapped box is exactly [+(I (x) D^-1) L; -(I (x) D^-1) L] dV <= [u_max - c; u_max + c]."""
    cfg = ControllerConfig()
    lm = LMPC(cfg, ALLOC3)
    model = NominalModel.from_parameters(Spacecraft(), Wheels(), Piezo())
    T, z = _frozen_terms(RNG, model)
    vp, up = RNG.normal(scale=0.01, size=3), RNG.normal(size=3)
    f, A, b, aux = lm.build(z, vp, up, T.E, T.D)
    Dinv = np.linalg.inv(T.D)
    Lm = np.kron(np.tril(np.ones((10, 10))), np.eye(3))
    Ib = np.kron(np.eye(10), Dinv)
    c = np.tile(Dinv @ (vp - T.E), 10)
    np.testing.assert_allclose(A[:30], Ib @ Lm, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(A[30:60], -Ib @ Lm, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b[:30], 5 - c, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b[30:60], 5 + c, rtol=1e-12, atol=1e-12)
    # rate rows: i = 0 exact with u_prev, i >= 1 frozen D^-1 dv_i
    np.testing.assert_allclose(A[60:90], Ib, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b[60:63], 1.0 - (Dinv @ (vp - T.E) - up), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b[63:90], 1.0, atol=0)
    np.testing.assert_allclose(b[90:93], 1.0 + (Dinv @ (vp - T.E) - up), rtol=1e-12, atol=1e-12)
    # Lyapunov row: a = 2 B^T P_L z, normalised
    a = 2 * (lm.P_L @ z)[3:]
    np.testing.assert_allclose(A[120, :3], a / np.linalg.norm(a), atol=1e-14)
    assert not np.any(A[120, 3:])
    np.testing.assert_allclose(aux.a, a, atol=1e-15)
    np.testing.assert_allclose(f, lm.K_z @ z + lm.K_v @ vp, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("lyapunov", [True, False])
@pytest.mark.parametrize("wheels", ["triad", "pyramid"])
def test_first_move_torque_within_limits(wheels, lyapunov):
    """The planned first-move torque W D^-1 (v - E - xi) respects the per-wheel box (every branch)
    and the rate limit (branch 0), and the inner law applied with that v does not saturate.
    Without the Lyapunov row, box and rate rows are jointly feasible (u = u_prev is), so branch 0."""
    if wheels == "triad":
        wh = Wheels()
    else:
        wh = Wheels(axes=pyramid_axes(), I_w=np.full(4, 10.0), tau_max=3.0)
    cfg = replace(ControllerConfig(), lyapunov=lyapunov)
    model = NominalModel.from_parameters(Spacecraft(), wh, Piezo())
    al = model.allocation
    lm = LMPC(cfg, al)
    branches = []
    for _ in range(40):
        T, z = _frozen_terms(RNG, model)
        xi = RNG.normal(scale=1e-3, size=3)
        u_prev = al.box_saturate(RNG.uniform(-0.5, 0.5, 3) * al.tau_max)
        vp = T.E + xi + T.D @ u_prev  # the v that reproduces u_prev
        lm.invalidate_warm_start()
        v, rec = lm.step(z, vp, u_prev, T.E, T.D, xi_hat=xi)
        branches.append(rec.branch)
        w = al.G_pinv @ (T.D_inv @ (v - T.E - xi))
        assert np.max(np.abs(w)) <= al.tau_max * (1 + 1e-9)
        r = model.control(T, v, xi)
        np.testing.assert_allclose(r.u_c, r.u_c_raw, atol=1e-9)  # no saturation needed
        if rec.branch == 0:
            assert np.max(np.abs(w - al.G_pinv @ u_prev)) <= cfg.du_max * (1 + 1e-9)
    if not lyapunov:
        assert set(branches) == {0}


def _linear_lmpc(**over):
    cfg = replace(ControllerConfig(), **over)
    return LMPC(cfg, ALLOC3), cfg


def test_lyapunov_decrease_on_nominal_linear_model():
    """T6: on z+ = A_d z + B_d v (D = I, E = 0: torque = v), the row is satisfied at every step, and
    whenever v_aux,sat = v_aux, V(z_{k+1}) < V(z_k)."""
    lm, cfg = _linear_lmpc()
    A_d, B_d = lm.A_d, lm.B_d
    checked = 0
    for trial in range(6):
        z = np.concatenate([RNG.uniform(-0.5, 0.5, 3), RNG.uniform(-0.3, 0.3, 3)]) * (10.0 ** -trial)
        v = np.zeros(3)
        lm.reset()
        for k in range(150):
            f, A, b, aux = lm.build(z, v, v, np.zeros(3), np.eye(3))
            vaux = -cfg.K_e * z[:3] - cfg.K_edot * z[3:]
            unsat = np.array_equal(aux.v_aux_sat, vaux)
            v_new, rec = lm.step(z, v, v, np.zeros(3), np.eye(3))
            a = 2 * (lm.P_L @ z)[3:]
            lhs, rhs = a @ (v_new - v), a @ (aux.v_aux_sat - v)
            assert lhs <= rhs + 1e-9 * (1 + abs(rhs)), (trial, k, rec.branch)
            z_next = A_d @ z + B_d @ v_new
            if unsat and rec.branch < 2 and lm.V(z) > 1e-24:
                assert lm.V(z_next) < lm.V(z), (trial, k)
                checked += 1
            z, v = z_next, v_new
    assert checked > 300


def test_fallback_branch_1_rate_rows_conflict():
    """t = 0 of a slew: u_prev = 0, the Lyapunov row needs ~u_max at once, the 1 N m rate row
    forbids it -> the i = 0 rate rows are dropped (branch 1)."""
    lm, cfg = _linear_lmpc()
    z = np.array([0.15, -0.06, 0.13, 0, 0, 0]) * 20  # large error: v_aux,sat saturates at 5
    v, rec = lm.step(z, np.zeros(3), np.zeros(3), np.zeros(3), np.eye(3))
    assert rec.branch == 1 and rec.status == "optimal"
    assert np.max(np.abs(v)) > cfg.du_max * 1.5  # the dropped rate limit is really exceeded
    assert np.max(np.abs(v)) <= 5 * (1 + 1e-9)
    # the same case without the Lyapunov row is feasible on branch 0
    lm2, _ = _linear_lmpc(lyapunov=False)
    v2, rec2 = lm2.step(z, np.zeros(3), np.zeros(3), np.zeros(3), np.eye(3))
    assert rec2.branch == 0 and np.max(np.abs(v2)) <= 1 + 1e-9


@pytest.mark.parametrize("rate_rows", [True, False])
def test_fallback_branch_2_bounded_controller(rate_rows):
    """An unreachable Lyapunov margin (huge eps_L) makes every QP infeasible: v = v_aux,sat."""
    lm, cfg = _linear_lmpc(eps_L=1e6, rate_rows=rate_rows)
    lm.record_qps = True
    z = np.array([0.1, -0.05, 0.02, 0.01, 0, -0.01])
    vp = np.array([0.3, 0.0, -0.2])
    v, rec = lm.step(z, vp, vp, np.zeros(3), np.eye(3))
    vaux = np.clip(-z[:3] - 7 * z[3:], -5, 5)
    assert rec.branch == 2 and rec.status == "infeasible"
    np.testing.assert_allclose(v, vaux, atol=1e-15)
    assert [r.branch for r in lm.records] == ([0, 1] if rate_rows else [0])
    assert lm.warm_start is None


def test_warm_start_is_the_shifted_solution():
    lm, _ = _linear_lmpc()
    lm.record_qps = True
    z = np.array([0.02, -0.01, 0.015, 0.0, 0.001, 0.0])
    v, rec = lm.step(z, np.zeros(3), np.zeros(3), np.zeros(3), np.eye(3))
    x = lm.records[-1].x
    ws = lm.warm_start
    np.testing.assert_array_equal(ws.x, np.concatenate([x[3:], np.zeros(3)]))
    act = lm.records[-1].active
    expect = np.sort(lm.layout.shift[act][lm.layout.shift[act] >= 0])
    np.testing.assert_array_equal(ws.active, expect)
    np.testing.assert_allclose(v, x[:3], atol=0)
    # the next step is warm-started with exactly that
    z2 = lm.A_d @ z + lm.B_d @ v
    lm.step(z2, v, v, np.zeros(3), np.eye(3))
    np.testing.assert_array_equal(lm.records[-1].warm_x, ws.x)


def test_shift_warm_start_maps_and_sorts_any_active_set():
    """The compiled shift (insertion sort) against NumPy's mapping and sort, for unsorted active sets."""
    from flexsat.control.mpc_core import shift_warm_start

    layout = ConstraintLayout(4, 3, True, True)
    shift = layout.shift
    rng = np.random.default_rng(5)
    x = rng.normal(size=3 * layout.N_u)
    for size in (0, 1, 2, 7, layout.n_rows):
        active = rng.permutation(layout.n_rows)[:size].astype(np.int64)
        xs, act = shift_warm_start(x, active, shift)
        np.testing.assert_array_equal(xs, np.concatenate([x[3:], np.zeros(3)]))
        mapped = shift[active]
        np.testing.assert_array_equal(act, np.sort(mapped[mapped >= 0]))


@pytest.mark.parametrize("backend", ["active_set", "daqp", "quadprog"])
def test_recorded_qps_agree_with_reference_solver(backend):
    """Every recorded QP's solution matches quadprog on the same data (1e-7)."""
    pytest.importorskip("quadprog")
    if backend != "active_set":
        pytest.importorskip(backend)
    lm, cfg = _linear_lmpc(qp_backend=backend)
    lm.record_qps = True
    model = NominalModel.from_parameters(Spacecraft(), Wheels(), Piezo())
    ref = make_solver("quadprog", lm.H)
    rng = np.random.default_rng(3)
    for _ in range(10):
        T, z = _frozen_terms(rng, model)
        u_prev = rng.uniform(-2, 2, 3)
        lm.step(z, T.E + T.D @ u_prev, u_prev, T.E, T.D)
    assert len(lm.records) >= 10
    for r in lm.records:
        s = ref.solve(r.f, r.A, r.b)
        assert s.status == r.status
        if r.status == "optimal":
            np.testing.assert_allclose(r.x, s.x, rtol=0, atol=1e-7)


# ----------------------------------------------------------------------------- closed-loop QP sequence (docs/model.md §5 Q3)
@pytest.fixture(scope="module")
def s2_qp_sequence():
    """The QPs of the S2 closed loop (ideal actuator, default controller), as recorded by the LMPC."""
    from flexsat.config import load_builtin, validate_scenario
    from flexsat.sim import simulate

    scn = load_builtin("S2")
    scn = replace(scn, wheels=replace(scn.wheels, actuator="ideal"), sim=replace(scn.sim, dt=0.01, t_final=80.0))
    validate_scenario(scn)
    res = simulate(scn, record_qps=True)
    return scn, res


def test_closed_loop_warm_start_never_worse_than_cold(s2_qp_sequence):
    """docs/model.md §5 Q3 on the S2 closed loop: re-solving every recorded QP cold and with the warm start the LMPC
    passed (shifted solution and active set), warm never takes more iterations than cold; median warm <= 3.
    The fallback branch 1 is taken only at the slew start (u_prev = 0 against the saturated Lyapunov
    target, docs/model.md §4.6), not in a limit cycle. The re-solves read A dense, the closed loop read it through
    the row supports: two code paths, so iteration counts agree within ITERATION_SLACK, the solutions to
    PATH_RTOL of their scale, and warm vs cold is "never worse" up to that slack (a rounding tie-break)."""
    scn, res = s2_qp_sequence
    qps = res.qps
    solver = make_solver("active_set", qps[0].H)
    warm_its, cold_its = [], []
    for q in qps:
        cold = solver.solve(q.f, q.A, q.b)
        warm = solver.solve(q.f, q.A, q.b, warm=None if q.warm_active is None else
                            WarmStart(x=q.warm_x, active=q.warm_active))
        assert_iterations_close(warm.iterations, q.iterations, "re-solve vs recorded")  # the run is reproduced
        assert cold.status == warm.status == q.status
        if q.status == "optimal":
            assert_close_to_signal(warm.x, cold.x, PATH_RTOL, "warm vs cold", floor=1.0)
        warm_its.append(warm.iterations)
        cold_its.append(cold.iterations)
    warm_its, cold_its = np.array(warm_its), np.array(cold_its)
    assert np.all(warm_its <= cold_its + ITERATION_SLACK)
    assert np.sum(warm_its > cold_its) <= 0.01 * len(qps)  # a tie-break flip, not a pattern
    assert np.median(warm_its) <= 3
    assert np.mean(warm_its) < 0.5 * np.mean(cold_its)
    br = np.asarray(res.mpc["branch"])
    assert 1 <= np.sum(br == 1) <= 2 and np.all(res.mpc["t"][br == 1] < 0.25)  # only at the slew start
    assert not np.any(br == 2)


def test_warm_start_chain_in_closed_loop(s2_qp_sequence):
    """Each warm start is the previous applied solution shifted one move; branch 1 maps the active rows."""
    scn, res = s2_qp_sequence
    qps = res.qps

    lay = ConstraintLayout(scn.controller.N_u, 3, True, True)
    keep1 = lay.keep_branch1
    prev = None
    for q in qps:
        if prev is not None and q.warm_x is not None:
            np.testing.assert_array_equal(q.warm_x, np.concatenate([prev[0][3:], np.zeros(3)]))
            sh = lay.shift[prev[1]]
            expect = np.sort(sh[sh >= 0])
            if q.branch == 1:
                full_to_1 = np.full(lay.n_rows, -1)
                full_to_1[keep1] = np.arange(keep1.size)
                expect = full_to_1[expect]
                expect = expect[expect >= 0]
            np.testing.assert_array_equal(q.warm_active, expect)
        if q.status == "optimal":
            act = q.active if q.branch == 0 else keep1[q.active]
            prev = (q.x, act)


def test_row_support_covers_the_assembled_rows_and_changes_nothing(s2_qp_sequence):
    """The layout's row supports (block-triangular box rows, one-move rate rows, the Lyapunov row on move 0)
    hold every nonzero of every assembled A (branch 0 and 1), and the solver gives the same answer with
    and without them (with them it reads about 30 % of A): two code paths, so the solutions agree to
    PATH_RTOL of their scale and the iteration counts within ITERATION_SLACK (the recorded run used the
    supports too, but on the solver's workspace of the closed loop)."""
    scn, res = s2_qp_sequence
    qps = res.qps
    solver = make_solver("active_set", qps[0].H)
    n = qps[0].H.shape[0]
    cols = np.arange(n)
    covered = []
    for q in qps:
        rs = q.row_support
        assert rs is not None and rs.shape == (q.A.shape[0], 2)
        inside = (cols >= rs[:, :1]) & (cols < rs[:, 1:])
        assert not np.any(q.A[~inside])  # nothing outside the support
        covered.append(inside.mean())
        warm = None if q.warm_active is None else WarmStart(x=q.warm_x, active=q.warm_active)
        dense = solver.solve(q.f, q.A, q.b, warm)
        sparse = solver.solve(q.f, q.A, q.b, warm, q.row_support)
        assert dense.status == sparse.status == q.status
        assert_iterations_close(sparse.iterations, dense.iterations, "supports vs dense")
        # the recorded solve read the supports too, but in the closed loop's solver workspace and BLAS
        # context: another path, so the counts agree within the slack (exact on an AVX-512 Intel core,
        # one more iteration on an AMD EPYC: a rounding tie-break between two equally good rows)
        assert_iterations_close(sparse.iterations, q.iterations, "re-solve with supports vs recorded")
        # (the active sets are not compared: at a degenerate vertex the two paths may end on different
        # but equally optimal sets of rows, as they do on an AMD EPYC; the solution is what must agree)
        assert_close_to_signal(sparse.x, dense.x, PATH_RTOL, "supports vs dense", floor=1.0)
    assert 0.25 < np.mean(covered) < 0.4


@pytest.mark.parametrize("over", [{}, {"eps_L": 10.0}, {"eps_L": 10.0, "rate_rows": False}, {"lyapunov": False}])
def test_compiled_step_is_the_python_reference_path_bit_for_bit(over):
    """:func:`lmpc_solve_step` (the compiled step) against the Python path :meth:`LMPC._solve_chain`
    (``record_qps``: the QPs through the solver's Python wrapper, its answers written into the handle, then
    the same compiled chain kernels): the same v, record (but the solve time), warm start and branch on a
    closed loop of the linear model with every branch taken (a Lyapunov margin the box cannot always meet)."""
    fast, cfg = _linear_lmpc(**over)
    ref, _ = _linear_lmpc(**over)
    ref.record_qps = True
    assert fast.compiled and not ref.compiled
    A_d, B_d = fast.A_d, fast.B_d
    rng = np.random.default_rng(5)
    branches = set()
    for trial in range(4):
        z = np.concatenate([rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.3, 0.3, 3)]) * (10.0 ** -trial)
        v = np.zeros(3)
        fast.reset()
        ref.reset()
        for k in range(40):
            E = rng.normal(0.0, 0.05, 3)
            D = np.eye(3) + rng.normal(0.0, 0.02, (3, 3))
            vf, rf = fast.step(z, v, v, E, D, t=0.1 * k)
            vr, rr = ref.step(z, v, v, E, D, t=0.1 * k)
            np.testing.assert_array_equal(vf, vr)
            for name in ("t", "status", "iterations", "active_set_size", "branch", "V", "lyapunov_active"):
                assert getattr(rf, name) == getattr(rr, name), name
            np.testing.assert_array_equal(rf.v, rr.v)
            np.testing.assert_array_equal(rf.z, rr.z)
            assert rf.solve_time > 0.0
            wf, wr = fast.warm_start, ref.warm_start
            assert (wf is None) == (wr is None)
            if wf is not None:
                np.testing.assert_array_equal(wf.x, wr.x)
                np.testing.assert_array_equal(wf.active, wr.active)
            branches.add(rf.branch)
            z = A_d @ z + B_d @ vf
            v = vf
    if over.get("eps_L"):
        assert branches >= ({0, 1, 2} if cfg.rate_rows else {0, 2})


@pytest.mark.parametrize("backend", ["daqp", "quadprog"])
@pytest.mark.parametrize("rate_rows", [True, False])
def test_another_backend_runs_the_one_fallback_chain(backend, rate_rows):
    """Another QP backend solves the QPs in Python and the compiled chain kernels do the rest
    (:meth:`LMPC._solve_chain`): on a linear closed loop that takes every branch (a Lyapunov margin the box
    cannot always meet), each step's recorded QPs are branch 0 then branch 1 exactly when branch 0 was not
    optimal and the layout has rate rows; the record holds the last QP's own status string, the summed
    iterations and the accepted rows; ``v`` is ``v_prev + dv_0`` of the accepted solution (the same
    addition) or ``v_aux,sat``; each warm start passed to the backend is the last accepted solution shifted
    one move (cold after branch 2), branch 1's its rows mapped to the reduced QP."""
    pytest.importorskip(backend)
    lm, cfg = _linear_lmpc(eps_L=10.0, rate_rows=rate_rows, qp_backend=backend)
    assert not lm.compiled
    lm.record_qps = True
    lay = lm.layout
    keep1 = lay.keep_branch1
    full_to_1 = np.full(lay.n_rows, -1)
    full_to_1[keep1] = np.arange(keep1.size)
    rng = np.random.default_rng(5)
    branches = set()
    for trial in range(3):
        z = np.concatenate([rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.3, 0.3, 3)]) * (10.0 ** -trial)
        v = np.zeros(3)
        lm.reset()
        expect_warm = None  # (x, rows) the next branch 0 must start from
        for k in range(30):
            E = rng.normal(0.0, 0.05, 3)
            D = np.eye(3) + rng.normal(0.0, 0.02, (3, 3))
            aux = lm.build(z, v, v, E, D)[3]
            n0 = len(lm.records)
            v_new, rec = lm.step(z, v, v, E, D, t=0.1 * k)
            qs = lm.records[n0:]
            assert [q.branch for q in qs] == ([0, 1] if qs[0].status != "optimal" and rate_rows else [0])
            if expect_warm is None:
                assert all(q.warm_x is None and q.warm_active is None for q in qs)
            else:
                mapped = [expect_warm[1], full_to_1[expect_warm[1]][full_to_1[expect_warm[1]] >= 0]]
                for q in qs:
                    np.testing.assert_array_equal(q.warm_x, expect_warm[0])
                    np.testing.assert_array_equal(q.warm_active, mapped[q.branch])
            last = qs[-1]
            assert rec.status == last.status and rec.iterations == sum(q.iterations for q in qs)
            if last.status == "optimal":
                rows = last.active if last.branch == 0 else keep1[last.active]
                assert rec.branch == last.branch and rec.active_set_size == rows.size
                np.testing.assert_array_equal(v_new, v + last.x[:3])
                sh = lay.shift[rows]
                expect_warm = (np.concatenate([last.x[3:], np.zeros(3)]), np.sort(sh[sh >= 0]))
            else:
                assert rec.branch == 2 and rec.active_set_size == 0 and lm.warm_start is None
                np.testing.assert_array_equal(v_new, aux.v_aux_sat)
                expect_warm = None
            branches.add(rec.branch)
            z = lm.A_d @ z + lm.B_d @ v_new
            v = v_new
    assert branches == ({0, 1, 2} if rate_rows else {0, 2})
