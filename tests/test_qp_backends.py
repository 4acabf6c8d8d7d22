"""QP backends selectable by name (active_set, daqp, quadprog, osqp): selection, sign
conventions, mutual agreement, infeasibility, warm starts (docs/model.md §5)."""

from __future__ import annotations

import numpy as np
import pytest
from test_qp_cases import random_feasible_qp, random_infeasible_qp, random_spd

from flexsat.qp import BACKENDS, QPProblem, WarmStart, make_solver

for _package in ("daqp", "quadprog", "osqp"):  # the `qp` extra; `make test` installs it
    pytest.importorskip(_package)

EXACT = ("active_set", "daqp", "quadprog")


def test_backend_names():
    assert BACKENDS == ("active_set", "daqp", "quadprog", "osqp")
    with pytest.raises(ValueError) as exc:
        make_solver("gurobi", np.eye(2))
    for name in BACKENDS:
        assert name in str(exc.value)
    with pytest.raises(ValueError):
        make_solver(None, np.eye(2))
    for name in BACKENDS:
        solver = make_solver(name, np.eye(2))
        assert solver.name == name and solver.n == 2


def test_unknown_option_is_an_error():
    for name in BACKENDS:
        with pytest.raises(TypeError):
            make_solver(name, np.eye(2), no_such_option=1)


def test_non_spd_hessian_rejected_by_every_backend():
    for name in BACKENDS:
        with pytest.raises(ValueError):
            make_solver(name, np.diag([1.0, -1.0]))


def _kkt_ok(H, f, A, b, sol, tol):
    primal, dual, comp = QPProblem(H, f, A, b).kkt_residuals(sol.x, sol.lam)
    return primal <= tol and dual <= tol and comp <= tol and np.all(sol.lam >= 0.0)


def test_backends_agree_with_each_other():
    rng = np.random.default_rng(99)
    for trial in range(60):
        H, f, A, b, x_f = random_feasible_qp(rng, n=int(rng.integers(1, 40)), m=int(rng.integers(0, 120)))
        b = b + 1e-3  # strictly feasible x_f: keeps quadprog out of its degenerate failures
        sols = {name: make_solver(name, H).solve(f, A, b) for name in BACKENDS}
        for name in EXACT:
            sol = sols[name]
            assert sol.status == "optimal", (trial, name)
            assert sol.backend == name
            # same sign convention everywhere: H x + f + A'lam = 0, lam >= 0
            assert _kkt_ok(H, f, A, b, sol, 1e-8), (trial, name)
            assert np.abs(sol.x - sols["active_set"].x).max() <= 1e-7, (trial, name)
            lam_scale = max(1.0, np.abs(sol.lam).max(initial=0.0))
            assert np.abs(sol.lam - sols["active_set"].lam).max(initial=0.0) <= 1e-6 * lam_scale
        # identical working sets for the exact solvers (nondegenerate data)
        assert set(sols["daqp"].active.tolist()) == set(sols["active_set"].active.tolist()), trial
        osqp_sol = sols["osqp"]
        if osqp_sol.status == "optimal":
            assert np.abs(osqp_sol.x - sols["active_set"].x).max() <= 1e-5 * max(1.0, np.abs(osqp_sol.x).max())


def test_every_backend_reports_infeasible_without_raising():
    rng = np.random.default_rng(5)
    for kind in ("pair", "box", "zero_row", "triangle"):
        for _ in range(3):
            H, f, A, b = random_infeasible_qp(rng, kind)
            for name in BACKENDS:
                sol = make_solver(name, H).solve(f, A, b)
                assert sol.status == "infeasible", (kind, name)
                assert not sol.success
                assert sol.x.shape == (H.shape[0],) and sol.lam.shape == (A.shape[0],)


def test_no_rows_and_changing_row_count():
    rng = np.random.default_rng(6)
    H = random_spd(rng, 8, 2.0)
    solvers = {name: make_solver(name, H) for name in BACKENDS}
    for m in (0, 10, 25, 0, 4):
        f = 5.0 * rng.standard_normal(8)
        A = rng.standard_normal((m, 8))
        b = rng.random(m)
        ref = solvers["active_set"].solve(f, A, b)
        for name, solver in solvers.items():
            sol = solver.solve(f, A, b)
            assert sol.status == "optimal", (name, m)
            tol = 1e-5 if name == "osqp" else 1e-8
            assert np.abs(sol.x - ref.x).max() <= tol, (name, m)


def test_warm_starts_are_accepted_and_harmless():
    rng = np.random.default_rng(8)
    for _ in range(10):
        H, f, A, b, x_f = random_feasible_qp(rng, n=15, m=60)
        b = b + 1e-3
        ref = make_solver("active_set", H).solve(f, A, b)
        for name in BACKENDS:
            solver = make_solver(name, H)
            for warm in (WarmStart(x=ref.x, active=ref.active), WarmStart(x=x_f), WarmStart(active=[0, 1, 2])):
                sol = solver.solve(f, A, b, warm=warm)
                assert sol.status == "optimal", name
                tol = 1e-5 if name == "osqp" else 1e-8
                assert np.abs(sol.x - ref.x).max() <= tol, name
        with pytest.raises(ValueError):
            make_solver("daqp", H).solve(f, A, b, warm=WarmStart(active=[A.shape[0]]))


def test_daqp_warm_start_saves_iterations():
    rng = np.random.default_rng(9)
    H, f, A, b, _ = random_feasible_qp(rng, n=30, m=120)
    solver = make_solver("daqp", H)
    cold = solver.solve(f, A, b)
    warm = solver.solve(f, A, b, warm=WarmStart(active=cold.active))
    assert cold.iterations > 3
    assert warm.iterations < cold.iterations
    assert np.abs(warm.x - cold.x).max() <= 1e-9


def test_quadprog_non_kkt_return_is_not_reported_optimal(monkeypatch):
    solver = make_solver("quadprog", np.eye(2))
    real = solver._qp.solve_qp

    class Broken:
        @staticmethod
        def solve_qp(G, a, C, b, meq, factorized):
            out = list(real(G, a, C, b, meq, factorized))
            out[0] = out[0] + 1.0  # off the KKT point
            return tuple(out)

    monkeypatch.setattr(solver, "_qp", Broken)
    sol = solver.solve(np.array([-1.0, -1.0]), np.eye(2), np.array([0.5, 0.5]))
    assert sol.status == "max_iterations"
