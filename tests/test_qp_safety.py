"""Memory safety and certified verdicts of the own active-set QP kernel (flexsat.qp.active_set).

The two scenarios in ``tests/data/qp_overflow_*.toml`` made the kernel write past its
working-set arrays (heap corruption in the baseline case, silent in the hybrid one): a long
warm start lost the orthogonality of ``Q``, dependent rows then passed the rank test. They
run here in the normal build (every MPC QP certified) and, in a child process, with numba's
bounds checking on, together with a bank of random QPs.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from qp_fuzz import farkas_check, kkt_check, FuzzProblem
from test_qp_cases import random_feasible_qp, random_infeasible_qp

from flexsat.config import load_scenario
from flexsat.qp.active_set import ActiveSetSolver, _append
from flexsat.qp.problem import WarmStart
from flexsat.sim import simulate

DATA = Path(__file__).parent / "data"
OVERFLOW_CASES = ("qp_overflow_baseline.toml", "qp_overflow_hybrid.toml")


@pytest.mark.parametrize("name", OVERFLOW_CASES)
def test_overflow_scenarios_run_and_every_qp_verdict_holds(name):
    scn = load_scenario(DATA / name)
    res = simulate(scn, record_qps=True)
    assert res.t[-1] == pytest.approx(scn.sim.t_final)
    assert res.qps, "the controller recorded no QP"
    for k, q in enumerate(res.qps):
        p = FuzzProblem("mpc", q.H, q.f, np.asarray(q.A), q.b, None, None)
        assert q.status in ("optimal", "infeasible"), (k, q.status)
        if q.status == "optimal":
            ok, worst, what = kkt_check(p, q.x, q.lam)
            assert ok, (k, worst, what)
        else:
            assert farkas_check(p, q.lam), k


_CHILD = r"""
import sys
import numba
assert numba.config.BOUNDSCHECK, "NUMBA_BOUNDSCHECK did not reach the child"
sys.path.insert(0, sys.argv[1])
from qp_fuzz import run_bank, summary
from flexsat.blas import single_threaded_blas
from flexsat.config import load_scenario
from flexsat.sim import simulate
with single_threaded_blas():
    s = summary(run_bank(int(sys.argv[2]), 7, with_daqp=False))
assert s["out_of_bounds"] == 0, s
for path in sys.argv[3:]:
    simulate(load_scenario(path))  # an out-of-bounds access raises IndexError here
print("bounds-checked:", s["problems"], "QPs and", len(sys.argv) - 3, "closed loops")
"""


@pytest.mark.slow
def test_kernel_is_in_bounds_under_numba_boundscheck(request, tmp_path_factory):
    """A QP bank and the overflow scenarios with ``NUMBA_BOUNDSCHECK=1`` (scratch numba cache kept
    in pytest's cache directory, or a temporary one under ``-p no:cacheprovider``: the first run
    compiles the kernels, about a minute)."""
    pytest_cache = getattr(request.config, "cache", None)
    cache = (pytest_cache.mkdir("numba_boundscheck") if pytest_cache is not None
             else tmp_path_factory.mktemp("numba_boundscheck"))
    src = Path(__file__).resolve().parents[1] / "src"
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_CACHE_DIR=str(cache),
               PYTHONPATH=os.pathsep.join([str(src), os.environ.get("PYTHONPATH", "")]))
    cmd = [sys.executable, "-c", _CHILD, str(Path(__file__).parent), "300"] + [str(DATA / n) for n in OVERFLOW_CASES]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    assert "bounds-checked: 300 QPs and 2 closed loops" in proc.stdout


@njit
def _call_append(QT, RT, dinv, W, inW, cW, lamW, nW, j, d, w, rho, cj, lamj, n):
    return _append(QT, RT, dinv, W, inW, cW, lamW, nW, j, d, w, rho, cj, lamj, n)  # compiled-only helper


def test_append_refuses_a_full_working_set():
    """``_append`` with ``nW = n`` writes nothing and returns ``n`` (the arrays hold ``n`` rows)."""
    n = 3
    QT, RT = np.zeros((n, n)), np.zeros((n, n))
    dinv, cW, lamW = np.zeros(n), np.zeros(n), np.zeros(n)
    W, inW = np.arange(n, dtype=np.int64), np.zeros(5, dtype=np.int64)
    before = [a.copy() for a in (QT, RT, dinv, W, inW, cW, lamW)]
    assert _call_append(QT, RT, dinv, W, inW, cW, lamW, n, 4, np.ones(n), np.ones(n), 1.0, 2.0, 3.0, n) == n
    for a, b in zip((QT, RT, dinv, W, inW, cW, lamW), before):
        assert np.array_equal(a, b)
    assert _call_append(QT, RT, dinv, W, inW, cW, lamW, 0, 4, np.ones(n), np.ones(n), 2.0, 2.0, 3.0, n) == 1
    assert W[0] == 4 and inW[4] == 1 and RT[0, 0] == 2.0


def test_infeasible_verdict_carries_a_checked_farkas_certificate():
    rng = np.random.default_rng(3)
    for kind in ("pair", "box", "zero_row", "triangle"):
        for _ in range(5):
            H, f, A, b = random_infeasible_qp(rng, kind)
            sol = ActiveSetSolver(H).solve(f, A, b)
            assert sol.status == "infeasible", kind
            y = sol.lam
            scale = y @ np.linalg.norm(A, axis=1)
            assert np.all(y >= 0.0) and np.any(y == 1.0), kind  # y_j = 1 at the violated row
            assert np.abs(A.T @ y).max() <= 1e-9 * scale, kind
            assert b @ y < 0.0, kind


def test_a_verdict_that_fails_its_check_is_inaccurate():
    """With a KKT tolerance below rounding no verdict can be certified: "inaccurate", never "optimal"."""
    rng = np.random.default_rng(5)
    seen = 0
    for _ in range(10):
        H, f, A, b, _ = random_feasible_qp(rng, n=12, m=30)
        ref = ActiveSetSolver(H).solve(f, A, b)
        strict = ActiveSetSolver(H, tol_kkt=1e-300).solve(f, A, b)
        assert ref.status == "optimal"
        assert strict.status in ("optimal", "inaccurate")
        if strict.status == "inaccurate":
            seen += 1
            assert np.abs(strict.x - ref.x).max() <= 1e-12 * max(1.0, np.abs(ref.x).max())
        else:  # exact arithmetic happened to hold: every residual is zero
            assert strict.primal_residual == strict.dual_residual == strict.complementarity == 0.0
    assert seen >= 5
    with pytest.raises(ValueError, match="tol_kkt"):
        ActiveSetSolver(np.eye(2), tol_kkt=-1.0)


def test_uncertified_warm_start_is_solved_again_cold():
    """A warm start whose solve hits the iteration cap is re-solved cold; the passes of both count."""
    rng = np.random.default_rng(11)
    H, f, A, b, _ = random_feasible_qp(rng, n=20, m=80)
    cold = ActiveSetSolver(H).solve(f, A, b)
    assert cold.status == "optimal" and cold.iterations > 2
    # a warm set of rows that are all wrong costs at least one removal each before the
    # right rows can come in; a cap of cold.iterations stops the warm solve, not the cold one
    wrong = np.setdiff1d(np.arange(A.shape[0]), cold.active)[:15]
    capped = ActiveSetSolver(H, max_iter=cold.iterations)
    warm_only = capped.solve(f, A, b, WarmStart(active=wrong))
    assert warm_only.status == "optimal"
    assert warm_only.iterations > cold.iterations  # more than the cap: the cold re-solve ran
    assert np.abs(warm_only.x - cold.x).max() <= 1e-9 * max(1.0, np.abs(cold.x).max())


def test_certificate_tolerances_scale_with_the_data():
    """The same QP scaled by 10^k (cost and rows) is certified optimal at every k."""
    rng = np.random.default_rng(2)
    H, f, A, b, _ = random_feasible_qp(rng, n=15, m=40)
    for k in (-6, -3, 0, 3, 6):
        s = 10.0 ** k
        sol = ActiveSetSolver(H * s).solve(f * s, A * s, b * s)
        assert sol.status == "optimal", k
        assert math.isfinite(sol.dual_residual)
