"""flexsat's own active-set QP solver (docs/model.md §5): Q1 (500 random QPs vs DAQP and quadprog),
Q4 (infeasibility), degenerate cases, warm starts, the compiled interface."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit
from conftest import PATH_RTOL, assert_close_to_signal, assert_iterations_close
from test_qp_cases import random_feasible_qp, random_infeasible_qp, random_spd

from flexsat.qp import QPProblem, QPSolution, WarmStart, make_solver
from flexsat.qp.active_set import (
    CERTIFIED_SIGNATURE,
    INFO_SIZE,
    KERNEL_SIGNATURE,
    ActiveSetSolver,
    active_set_kernel,
    certified_solve,
    compile_certified_solve,
    make_workspace,
    stack_hessian,
)

X_TOL = 1e-7  # docs/model.md §5 Q1
KKT_TOL = 1e-8  # docs/model.md §5 Q1

FULL = np.zeros((0, 2), dtype=np.int64)  # kernel row supports: every row full


def _check_kkt(H, f, A, b, sol, tol=KKT_TOL):
    prob = QPProblem(H, f, A, b)
    primal, dual, comp = prob.kkt_residuals(sol.x, sol.lam)
    assert primal <= tol and dual <= tol and comp <= tol, (primal, dual, comp)
    assert np.all(sol.lam >= 0.0)
    # the reported residuals are the true ones (up to roundoff in A x - b)
    assert sol.primal_residual == pytest.approx(primal, rel=0.05, abs=1e-10)
    assert sol.dual_residual == pytest.approx(dual, rel=0.05, abs=1e-10)
    assert sol.complementarity == pytest.approx(comp, rel=0.05, abs=1e-10)
    # the gap is a difference of O(x'Hx) terms: compare at that scale
    scale = abs(sol.x @ H @ sol.x) + abs(f @ sol.x) + abs(b @ sol.lam)
    assert sol.duality_gap == pytest.approx(prob.duality_gap(sol.x, sol.lam), abs=1e-10 + 1e-13 * scale)
    assert sol.duality_gap <= 1e-10 + 1e-12 * scale
    # lam vanishes outside the working set
    outside = np.ones(A.shape[0], bool)
    outside[sol.active] = False
    assert np.all(sol.lam[outside] == 0.0)


def test_q1_500_random_qps_match_daqp_and_quadprog():
    """docs/model.md §5 Q1: ||x - x_ref||_inf <= 1e-7 and KKT residuals <= 1e-8 on 500 QPs.

    References: DAQP on every QP; quadprog wherever it claims optimality (it
    fails on a few degenerate ones, see the count below).

    Each QP is solved cold, from the guaranteed feasible point (pure primal path,
    N&W Alg. 16.3) and from the optimal working set (one iteration).
    """
    pytest.importorskip("daqp")
    pytest.importorskip("quadprog")
    rng = np.random.default_rng(20240501)
    n_active_total = 0
    quadprog_failures = 0
    warm_extra = 0
    for trial in range(500):
        H, f, A, b, x_f = random_feasible_qp(rng)
        n, m = H.shape[0], A.shape[0]
        own = make_solver("active_set", H)
        ref_d = make_solver("daqp", H).solve(f, A, b)
        ref_q = make_solver("quadprog", H).solve(f, A, b)
        assert ref_d.is_optimal(KKT_TOL), trial
        cold = own.solve(f, A, b)
        assert cold.status == "optimal" and cold.success, trial
        assert np.abs(cold.x - ref_d.x).max() <= X_TOL, trial
        if ref_q.status == "optimal":
            assert np.abs(cold.x - ref_q.x).max() <= X_TOL, trial
        else:
            # quadprog declares some degenerate feasible QPs (many rows through
            # x_f, small n) "inconsistent"; DAQP and the own solver do not
            quadprog_failures += 1
        _check_kkt(H, f, A, b, cold)
        assert 1 <= cold.iterations < 10 * (n + m)
        n_active_total += len(cold.active)
        # primal start from the feasible point x_f (no working set)
        prim = own.solve(f, A, b, warm=WarmStart(x=x_f))
        assert prim.status == "optimal", trial
        assert np.abs(prim.x - ref_d.x).max() <= X_TOL, trial
        _check_kkt(H, f, A, b, prim)
        # warm start from the optimal working set: a single pass (within the rounding slack: on a degenerate
        # vertex the restarted factorisation may drop and re-add one row, as trial 219 does with
        # NUMBA_CPU_NAME=generic on an AMD EPYC)
        warm = own.solve(f, A, b, warm=WarmStart(x=cold.x, active=cold.active))
        assert warm.status == "optimal", trial
        assert_iterations_close(warm.iterations, 1, f"warm from the optimal set, trial {trial}")
        warm_extra += warm.iterations > 1
        assert np.abs(warm.x - cold.x).max() <= 1e-10
    assert n_active_total > 2000  # the bank exercises the constraints
    assert quadprog_failures <= 25  # 12 of 500 with this seed
    assert warm_extra <= 5  # a tie-break, not a pattern: 0 or 1 of 500 on the CPUs tried


def test_q4_infeasible_returns_promptly():
    """docs/model.md §5 Q4: infeasible instances return "infeasible", never raise or loop."""
    rng = np.random.default_rng(7)
    for trial in range(200):
        kind = ("pair", "box", "zero_row", "triangle")[trial % 4]
        H, f, A, b = random_infeasible_qp(rng, kind)
        n, m = H.shape[0], A.shape[0]
        solver = make_solver("active_set", H)
        for warm in (None, WarmStart(active=rng.choice(m, size=min(m, 3), replace=False)),
                     WarmStart(x=rng.standard_normal(n))):
            sol = solver.solve(f, A, b, warm=warm)
            assert sol.status == "infeasible", (trial, kind)
            assert not sol.success and not sol.is_optimal()
            assert sol.iterations <= n + m + 1, (trial, kind, sol.iterations)
            assert sol.primal_residual > 0.0
            assert sol.x.shape == (n,) and sol.lam.shape == (m,)


def test_hand_example_and_sign_convention():
    # min 1/2 x^2 - x  s.t.  x <= 0.5  ->  x = 0.5, lam = 0.5 (H x + f + A'lam = 0.5 - 1 + 0.5)
    solver = make_solver("active_set", [[1.0]])
    sol = solver.solve([-1.0], [[1.0]], [0.5])
    assert isinstance(sol, QPSolution)
    assert sol.status == "optimal"
    assert sol.x == pytest.approx([0.5], abs=1e-15)
    assert sol.lam == pytest.approx([0.5], abs=1e-15)
    assert list(sol.active) == [0]
    assert sol.is_optimal(1e-12)
    # inactive constraint: lam = 0, empty working set
    sol = solver.solve([-1.0], [[1.0]], [2.0])
    assert sol.x == pytest.approx([1.0]) and sol.lam == pytest.approx([0.0]) and len(sol.active) == 0
    # m = 0
    sol = solver.solve([-1.0], np.zeros((0, 1)), np.zeros(0))
    assert sol.status == "optimal" and sol.x == pytest.approx([1.0]) and sol.lam.shape == (0,)


def test_problem_residuals_by_hand():
    prob = QPProblem(np.eye(2), [0.0, 0.0], [[1.0, 0.0], [0.0, 1.0]], [1.0, -1.0])
    assert prob.n == 2 and prob.m == 2
    x = np.array([2.0, -1.0])  # row 0 violated by 1
    lam = np.array([0.0, 1.0])
    primal, dual, comp = prob.kkt_residuals(x, lam)
    assert primal == pytest.approx(1.0)
    assert dual == pytest.approx(2.0)  # H x + f + A'lam = [2, 0]
    assert comp == pytest.approx(0.0)
    assert prob.duality_gap(x, lam) == pytest.approx(abs(5.0 - 1.0))
    with pytest.raises(ValueError):
        QPProblem(np.eye(2), [0.0], np.zeros((0, 2)), [])
    with pytest.raises(ValueError):
        QPProblem([[1.0, 2.0], [0.0, 1.0]], [0.0, 0.0], np.zeros((0, 2)), [])


def _compare_quadprog(H, f, A, b, sol, tol=1e-8):
    pytest.importorskip("quadprog")
    ref = make_solver("quadprog", H).solve(f, A, b)
    assert ref.status == "optimal"
    assert sol.status == "optimal"
    assert np.abs(sol.x - ref.x).max() <= tol
    _check_kkt(H, f, A, b, sol)


def test_degenerate_duplicate_rows():
    rng = np.random.default_rng(11)
    for _ in range(30):
        H, f, A, b, x_f = random_feasible_qp(rng, n=int(rng.integers(2, 20)), m=int(rng.integers(5, 40)))
        base = make_solver("active_set", H).solve(f, A, b)
        A2, b2 = np.vstack([A, A, A]), np.concatenate([b, b, b])
        solver = make_solver("active_set", H)
        for warm in (None, WarmStart(active=np.concatenate([base.active, base.active + A.shape[0]])),
                     WarmStart(x=x_f)):
            sol = solver.solve(f, A2, b2, warm=warm)
            assert sol.status == "optimal"
            assert np.abs(sol.x - base.x).max() <= 1e-9
            _check_kkt(H, f, A2, b2, sol)
            # at most one copy of each row in the working set; the copies' multipliers add up
            rows = sol.active % A.shape[0]
            assert len(set(rows.tolist())) == len(rows)
            lam_sum = sol.lam.reshape(3, -1).sum(axis=0)
            assert np.abs(lam_sum - base.lam).max() <= 1e-7 * max(1.0, np.abs(base.lam).max())


def test_degenerate_redundant_rows():
    rng = np.random.default_rng(12)
    for _ in range(30):
        H, f, A, b, x_f = random_feasible_qp(rng, n=int(rng.integers(2, 20)), m=int(rng.integers(5, 40)))
        base = make_solver("active_set", H).solve(f, A, b)
        # scaled copies (same half-space) and looser parallel copies (never active)
        A2 = np.vstack([A, 3.0 * A, A])
        b2 = np.concatenate([b, 3.0 * b, b + 1.0])
        sol = make_solver("active_set", H).solve(f, A2, b2)
        assert np.abs(sol.x - base.x).max() <= 1e-9
        _check_kkt(H, f, A2, b2, sol)
        assert np.all(sol.lam[2 * A.shape[0] :] == 0.0)


def test_degenerate_equality_via_two_inequalities():
    quadprog = pytest.importorskip("quadprog")
    rng = np.random.default_rng(13)
    for _ in range(40):
        n = int(rng.integers(3, 25))
        p = int(rng.integers(1, n))
        H = random_spd(rng, n, 2.0)
        f = rng.standard_normal(n)
        C = rng.standard_normal((p, n))
        x_f = rng.standard_normal(n)
        d = C @ x_f
        m = int(rng.integers(0, 30))
        G = rng.standard_normal((m, n))
        h = G @ x_f + rng.random(m)
        A = np.vstack([C, -C, G])
        b = np.concatenate([d, -d, h])
        # reference: quadprog with native equalities
        x_ref = quadprog.solve_qp(H, -f, np.vstack([C, -G]).T.copy(), np.concatenate([d, -h]), p)[0]
        solver = make_solver("active_set", H)
        for warm in (None, WarmStart(x=x_f), WarmStart(active=np.arange(2 * p))):
            sol = solver.solve(f, A, b, warm=warm)
            assert sol.status == "optimal"
            assert np.abs(sol.x - x_ref).max() <= 1e-8
            assert np.abs(C @ sol.x - d).max() <= 1e-10
            _check_kkt(H, f, A, b, sol)


def test_degenerate_vertex_more_active_rows_than_variables():
    # five rows through the origin in R^2; the unconstrained minimiser (1, 2) is cut off
    H = np.eye(2)
    f = np.array([-1.0, -2.0])
    A = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [2.0, 1.0], [1.0, 3.0]])
    b = np.zeros(5)
    solver = make_solver("active_set", H)
    for warm in (None, WarmStart(active=[0, 1, 2, 3, 4]), WarmStart(x=[-1.0, -1.0]), WarmStart(x=[0.0, 0.0])):
        sol = solver.solve(f, A, b, warm=warm)
        assert sol.status == "optimal"
        assert np.abs(sol.x).max() <= 1e-12
        assert len(sol.active) <= 2
        _check_kkt(H, f, A, b, sol)


def test_zero_rows():
    H = np.eye(3)
    f = -np.ones(3)
    A = np.vstack([np.zeros(3), np.eye(3)])
    sol = make_solver("active_set", H).solve(f, A, np.array([1.0, 0.5, 0.5, 0.5]))
    assert sol.status == "optimal" and sol.x == pytest.approx([0.5] * 3)
    sol = make_solver("active_set", H).solve(f, A, np.array([-1.0, 0.5, 0.5, 0.5]))
    assert sol.status == "infeasible"


def test_warm_start_variants_on_random_qps():
    """Wrong, partial, redundant and infeasible warm starts all give the cold solution."""
    rng = np.random.default_rng(14)
    for _ in range(100):
        H, f, A, b, x_f = random_feasible_qp(rng, m=int(rng.integers(1, 150)))
        m = A.shape[0]
        solver = make_solver("active_set", H)
        cold = solver.solve(f, A, b)
        W = cold.active
        starts = [
            WarmStart(active=W[: len(W) // 2]),
            WarmStart(active=np.union1d(W, rng.choice(m, size=min(m, 5), replace=False))),
            WarmStart(active=rng.choice(m, size=min(m, 8), replace=False)),
            WarmStart(active=np.concatenate([W, W])),
            WarmStart(x=cold.x + 0.1 * rng.standard_normal(cold.x.size), active=W),
            WarmStart(x=x_f, active=W),
            WarmStart(x=x_f, active=rng.choice(m, size=min(m, 8), replace=False)),
        ]
        for ws in starts:
            sol = solver.solve(f, A, b, warm=ws)
            assert sol.status == "optimal"
            assert np.abs(sol.x - cold.x).max() <= 1e-8 * max(1.0, np.abs(cold.x).max())
            _check_kkt(H, f, A, b, sol)


def test_max_iterations_status():
    rng = np.random.default_rng(15)
    H, f, A, b, _ = random_feasible_qp(rng, n=30, m=150)
    full = make_solver("active_set", H).solve(f, A, b)
    assert full.iterations > 3
    capped = make_solver("active_set", H, max_iter=2).solve(f, A, b)
    assert capped.status == "max_iterations"
    assert capped.iterations == 2
    assert not capped.success


def test_rows_and_size_may_change_between_calls():
    rng = np.random.default_rng(16)
    H = random_spd(rng, 12, 2.0)
    solver = make_solver("active_set", H)
    pytest.importorskip("quadprog")
    quad = make_solver("quadprog", H)
    for m in (5, 80, 0, 200, 3):
        f = rng.standard_normal(12) * 5
        A = rng.standard_normal((m, 12))
        b = rng.random(m)
        sol = solver.solve(f, A, b)
        ref = quad.solve(f, A, b)
        assert np.abs(sol.x - ref.x).max() <= X_TOL


def test_compiled_kernel_callable_from_numba():
    rng = np.random.default_rng(17)
    H, f, A, b, x_f = random_feasible_qp(rng, n=20, m=60)
    solver = ActiveSetSolver(H)
    expected = solver.solve(f, A, b)
    n, m = H.shape[0], A.shape[0]

    @njit
    def outer(Hdata, f, A, b, rs, x0, W0, params, max_iter, x, lam, active, info, fw, fm, iw, cold, warm):
        # e.g. an MPC kernel solving its QP twice in a row, the second time warm. The flags are runtime
        # booleans, not literals: a literal True/False would make numba compile a separate
        # specialisation of the kernel (about 30 s each on a cold cache).
        active_set_kernel(Hdata, f, A, b, rs, x0, cold, W0, params, max_iter, x, lam, active, info, fw, fm, iw)
        q = int(info[2])
        W1 = active[:q].copy()
        active_set_kernel(Hdata, f, A, b, rs, x0, warm, W1, params, max_iter, x, lam, active, info, fw, fm, iw)
        return info[1]

    fw, fm, iw = make_workspace(n, m)
    params = np.array([1e-12, 1e-12, 1e-10])
    x = np.empty(n)
    lam = np.empty(m)
    active = np.empty(n, dtype=np.int64)
    info = np.empty(INFO_SIZE)
    its = outer(
        stack_hessian(H), f, A, b, FULL.copy(), expected.x, np.zeros(0, np.int64), params, 10 * (n + m),
        x, lam, active, info, fw, fm, iw, False, True,
    )
    assert its == 1
    assert info[0] == 0
    assert np.abs(x - expected.x).max() <= 1e-12
    assert np.abs(lam - expected.lam).max() <= 1e-10


def test_input_validation():
    solver = make_solver("active_set", np.eye(3))
    with pytest.raises(ValueError):
        solver.solve(np.zeros(2), np.zeros((1, 3)), np.zeros(1))
    with pytest.raises(ValueError):
        solver.solve(np.zeros(3), np.zeros((1, 2)), np.zeros(1))
    with pytest.raises(ValueError):
        solver.solve(np.zeros(3), np.zeros((2, 3)), np.zeros(1))
    with pytest.raises(ValueError):
        solver.solve(np.zeros(3), np.zeros((2, 3)), np.zeros(2), warm=WarmStart(active=[2]))
    with pytest.raises(ValueError):
        solver.solve(np.zeros(3), np.zeros((2, 3)), np.zeros(2), warm=WarmStart(x=np.zeros(2)))
    with pytest.raises(ValueError):
        solver.solve(np.zeros(3), np.zeros((2, 3)), np.zeros(2), warm=WarmStart(x=[0.0, np.nan, 0.0]))
    with pytest.raises(ValueError):
        solver.solve(np.zeros(3), np.zeros((2, 3)), np.zeros(2), warm=WarmStart(active=[-1]))
    with pytest.raises(ValueError):
        solver.solve(np.zeros(3), np.array([[0.0, np.inf, 0.0]]), np.zeros(1))
    with pytest.raises(ValueError):
        solver.solve(np.array([0.0, 0.0, np.nan]), np.zeros((1, 3)), np.zeros(1))
    with pytest.raises(TypeError):
        solver.solve(np.zeros(3), np.zeros((2, 3)), np.zeros(2), warm=(None, None))
    # the solver is still usable after refusing bad input
    assert solver.solve(-np.ones(3), np.eye(3), np.zeros(3)).x == pytest.approx([0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        make_solver("active_set", [[1.0, 0.0], [0.0, -1.0]])  # not positive definite
    with pytest.raises(ValueError):
        make_solver("active_set", [[1.0, 0.5], [0.0, 1.0]])  # not symmetric
    with pytest.raises(ValueError):
        make_solver("active_set", np.eye(2), tol_feas=0.0)
    with pytest.raises(TypeError):
        make_solver("active_set", np.eye(2), tolerance=1e-9)  # unknown option


def test_fast_and_converting_paths_agree_and_compile_nothing_new():
    # the wrapper passes writeable C-contiguous float64/int64 arrays to the kernel as they are and
    # converts everything else (lists, float32, strided, read-only, numba-allocated dtypes); same answer,
    # and no new kernel specialisation is compiled for the odd inputs
    rng = np.random.default_rng(21)
    H, f, A, b, x_f = random_feasible_qp(rng, n=10, m=30)
    solver = make_solver("active_set", H)
    ref = solver.solve(f, A, b)
    warm = WarmStart(x=ref.x.copy(), active=ref.active.copy())
    ref_w = solver.solve(f, A, b, warm)
    n_sigs = len(active_set_kernel.signatures)
    A_ro = A.copy()
    A_ro.flags.writeable = False
    A_f = np.asfortranarray(A)
    f_strided = np.repeat(f, 2)[::2]
    variants = [
        (f.tolist(), A.tolist(), b.tolist(), None),
        (f.astype(">f8"), A_f, b.astype(">f8"), None),
        (f_strided, A_ro, b, None),
        (f, A, b, WarmStart(x=ref.x.tolist(), active=ref.active.tolist())),
        (f, A, b, WarmStart(x=np.repeat(ref.x, 2)[::2], active=ref.active.astype(np.int32))),
    ]
    for fv, Av, bv, wv in variants:
        sol = solver.solve(fv, Av, bv, wv)
        expect = ref if wv is None else ref_w
        assert sol.status == "optimal"
        assert np.abs(sol.x - expect.x).max() <= 1e-14
        assert np.array_equal(sol.active, expect.active)
    assert len(active_set_kernel.signatures) == n_sigs
    # the returned arrays are new on every call (the solution owns them)
    s1 = solver.solve(f, A, b, warm)
    s2 = solver.solve(f, A, b, warm)
    assert s1.x is not s2.x and not np.shares_memory(s1.x, s2.x) and not np.shares_memory(s1.lam, s2.lam)
    assert not np.shares_memory(s1.active, s2.active)
    with pytest.raises(ValueError):
        solver.solve(f, A, b, WarmStart(x=np.zeros(3)))
    # row indices: 1-D integers only (no silent truncation of floats, no boolean masks, no 2-D)
    for bad in (ref.active.reshape(1, -1), ref.active.astype(float) + 0.5, np.ones(3, dtype=bool)):
        with pytest.raises(ValueError, match="warm.active"):
            solver.solve(f, A, b, WarmStart(active=bad))
    with pytest.raises(ValueError, match="warm.x"):
        solver.solve(f, A, b, WarmStart(x="abc"))


def test_bad_call_leaves_the_workspace_as_it_was():
    # a malformed call with more rows than ever before must not grow (or corrupt) the workspace
    rng = np.random.default_rng(24)
    H, f, A, b, _ = random_feasible_qp(rng, n=6, m=12)
    solver = make_solver("active_set", H)
    ref = solver.solve(f, A, b)
    cap = solver._m_cap
    with pytest.raises(ValueError, match="b must have shape"):
        solver.solve(f, np.vstack([A] * 4), np.zeros(10 * cap))
    assert solver._m_cap == cap
    assert np.array_equal(solver.solve(f, A, b).x, ref.x)


def test_kernel_rejects_inconsistent_shapes():
    # the compiled kernel checks every array length itself (flag 8, only info written)
    compile_certified_solve()  # its one signature, as a solve or a calling kernel compiles it
    rng = np.random.default_rng(22)
    H, f, A, b, _ = random_feasible_qp(rng, n=6, m=12)
    n, m = 6, 12
    Hdata = stack_hessian(H)
    params = np.array([1e-12, 1e-12, 1e-10])
    x = np.zeros(n)
    lam = np.zeros(m)
    active = np.zeros(n, dtype=np.int64)
    info = np.zeros(INFO_SIZE)
    fw, fm, iw = make_workspace(n, m)
    W0 = np.zeros(0, np.int64)
    active_set_kernel(Hdata, f, A, b, FULL, x, False, W0, params, 100, x, lam, active, info, fw, fm, iw)
    assert info[0] == 0 and info[8] == 0
    small = make_workspace(n, m - 1)
    cases = [
        (Hdata, f[:-1], A[:, :-1], b, x, False),  # f, A of n - 1 columns vs Hdata of n
        (Hdata, f, A[:-1], b, x, False),  # A has m - 1 rows
        (Hdata, f, A, b, x[:-1], True),  # x0 too short
        (Hdata[:, :-1, :-1], f, A, b, x, False),
    ]
    for Hd, fv, Av, bv, x0, use in cases:
        info[:] = -1.0
        active_set_kernel(np.ascontiguousarray(Hd), np.ascontiguousarray(fv), np.ascontiguousarray(Av), bv, FULL,
                          np.ascontiguousarray(x0),
                          use, W0, params, 100, x, lam, active, info, fw, fm, iw)
        assert info[0] == 2 and info[8] == 8
    info[:] = -1.0
    active_set_kernel(Hdata, f, A, b, FULL, x, False, W0, params, 100, x, lam, active, info, *small)
    assert info[0] == 2 and info[8] == 8


def test_kernel_signature_refuses_other_types_and_wrapper_converts():
    # the kernel has one signature (C-contiguous writeable float64/int64): anything else is a TypeError
    # in the dispatcher (never a silent recompilation); ActiveSetSolver.solve converts such input and
    # gives the same answer as for the canonical arrays
    rng = np.random.default_rng(23)
    H, f, A, b, _ = random_feasible_qp(rng, n=6, m=12)
    n, m = 6, 12
    solver = make_solver("active_set", H)
    ref = solver.solve(f, A, b)
    Hdata = stack_hessian(H)
    params = np.array([1e-12, 1e-12, 1e-10])
    out = (np.zeros(n), np.zeros(m), np.zeros(n, dtype=np.int64), np.zeros(INFO_SIZE), *make_workspace(n, m))
    AF = np.asfortranarray(A)
    ro = A.copy()
    ro.setflags(write=False)
    f32 = f.astype(np.float32)
    for bad_A, bad_f in ((AF, f), (ro, f), (A, f32), (np.repeat(A, 2, axis=1)[:, ::2], f)):
        with pytest.raises(TypeError):
            active_set_kernel(Hdata, bad_f, bad_A, b, FULL, f, False, np.zeros(0, np.int64), params, 100, *out)
        sol = solver.solve(bad_f, bad_A, b, WarmStart(x=list(ref.x), active=list(ref.active)))
        assert sol.status == "optimal"
        np.testing.assert_allclose(sol.x, ref.x, rtol=0, atol=1e-6 if bad_f is f32 else 1e-14)
    assert ro.flags.writeable is False  # input left as it was
    sol = solver.solve(list(f), A.tolist(), tuple(b))
    np.testing.assert_allclose(sol.x, ref.x, rtol=0, atol=1e-14)


def test_nonfinite_A_is_rejected():
    solver = make_solver("active_set", np.eye(3))
    A = np.eye(3)
    A[1, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        solver.solve(np.ones(3), A, np.ones(3))
    A[1, 2] = np.inf
    with pytest.raises(ValueError, match="finite"):
        solver.solve(np.ones(3), A, np.ones(3), WarmStart(active=np.array([0, 1])))


def _banded_qp(rng, n=24, m=70):
    """A feasible QP whose rows are zero outside random column ranges, with those ranges."""
    H, f, A, b, x_f = random_feasible_qp(rng, n=n, m=m)
    lo = rng.integers(0, n, m)
    hi = np.minimum(n, lo + rng.integers(0, n // 2, m))
    rs = np.stack([lo, hi], axis=1).astype(np.int64)
    cols = np.arange(n)
    inside = (cols >= rs[:, :1]) & (cols < rs[:, 1:])
    A = np.where(inside, A, 0.0)
    b = A @ x_f + np.abs(b - A @ x_f)  # keep x_f feasible for the banded rows
    return H, f, A, b, rs, inside


@pytest.mark.parametrize("seed", range(6))
def test_row_support_is_exact_and_entries_outside_are_never_read(seed):
    rng = np.random.default_rng(100 + seed)
    H, f, A, b, rs, inside = _banded_qp(rng)
    solver = make_solver("active_set", H)
    dense = solver.solve(f, A, b)
    sparse = solver.solve(f, A, b, row_support=rs)
    assert dense.status == sparse.status == "optimal"
    # supports vs dense: two code paths (the kernel skips the zeros, so its sums round differently)
    assert_iterations_close(sparse.iterations, dense.iterations, "supports vs dense")
    if sparse.iterations == dense.iterations:
        np.testing.assert_array_equal(dense.active, sparse.active)
    assert_close_to_signal(sparse.x, dense.x, PATH_RTOL, "supports vs dense", floor=1.0)
    assert sparse.is_optimal(1e-9)
    # garbage (even inf) outside the supports: the own solver never reads it, and every reference
    # backend solves the same QP (it zeroes the entries outside the supports)
    junk = np.where(inside, A, np.inf)
    again = solver.solve(f, junk, b, row_support=rs)
    np.testing.assert_array_equal(again.x, sparse.x)
    for backend in ("daqp", "quadprog"):
        pytest.importorskip(backend)
        ref = make_solver(backend, H).solve(f, np.where(inside, A, 1e3), b, row_support=rs)
        np.testing.assert_allclose(ref.x, sparse.x, rtol=0, atol=1e-8)


def test_row_support_validation():
    rng = np.random.default_rng(7)
    H, f, A, b, rs, _ = _banded_qp(rng, n=8, m=12)
    solver = make_solver("active_set", H)
    bad = rs.copy()
    bad[3] = (5, 9)  # beyond n
    with pytest.raises(ValueError, match=r"row_support\[3\]"):
        solver.solve(f, A, b, row_support=bad)
    bad[3] = (4, 2)  # hi < lo
    with pytest.raises(ValueError, match=r"row_support\[3\]"):
        solver.solve(f, A, b, row_support=bad)
    with pytest.raises(ValueError, match="shape"):
        solver.solve(f, A, b, row_support=rs[:-1])
    with pytest.raises(ValueError, match="integer"):
        solver.solve(f, A, b, row_support=rs.astype(float))
    # (0, 2) is not "all rows full" for a caller: rejected whatever the path (fast, converting, grown workspace)
    for A_ in (A, A.tolist()):
        with pytest.raises(ValueError, match="row_support must have shape"):
            solver.solve(f, A_, b, row_support=np.zeros((0, 2), dtype=np.int64))
    # lists, int32 and read-only arrays are converted
    ro = rs.copy()
    ro.flags.writeable = False
    dense = solver.solve(f, A, b).x
    assert_close_to_signal(solver.solve(f, A, b, row_support=ro).x, dense, PATH_RTOL, "read-only supports", floor=1.0)
    ok = solver.solve(f, A, b, row_support=rs.astype(np.int32).tolist())
    assert_close_to_signal(ok.x, dense, PATH_RTOL, "int32 list supports", floor=1.0)


def test_qp_kernels_compile_on_first_use_for_one_signature():
    # importing the controllers compiles no QP kernel (the compile helper of a cold start relies on it) ...
    import subprocess
    import sys

    code = ("import flexsat.sim, flexsat.control.hybrid, flexsat.control.baseline_smc\n"
            "from flexsat.qp.active_set import active_set_kernel, certified_solve\n"
            "assert not active_set_kernel.signatures and not certified_solve.signatures\n"
            "assert active_set_kernel._can_compile and certified_solve._can_compile\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    # ... and every caller (a solve, the MPC step of the hybrid, the baseline's outer step) gets the same one
    from numba.core.sigutils import normalize_signature

    from flexsat.config import load_builtin
    from flexsat.sim import simulate

    for name, kind in (("S2", "hybrid"), ("S4", "baseline")):
        res = simulate(load_builtin(name).with_(**{"sim.t_final": 0.05, "controller.kind": kind}))
        assert res.status == "ok"
    rng = np.random.default_rng(3)
    H, f, A, b, _ = random_feasible_qp(rng, n=5, m=9)
    assert ActiveSetSolver(H).solve(f, A, b).status == "optimal"
    assert active_set_kernel.signatures == [normalize_signature(KERNEL_SIGNATURE)[0]]
    assert certified_solve.signatures == [normalize_signature(CERTIFIED_SIGNATURE)[0]]
    assert not active_set_kernel._can_compile and not certified_solve._can_compile
