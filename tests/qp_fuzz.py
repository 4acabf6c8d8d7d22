"""Seeded QP fuzz bank for flexsat's own active-set solver, checked against DAQP and the KKT conditions.

Command (from the repository root)::

    PYTHONPATH=src python tests/qp_fuzz.py --n-problems 10000 --seed 0 [--boundscheck]

prints, for a bank of random QPs ``min 1/2 x'Hx + f'x  s.t.  A x <= b`` (sizes like the MPC's:
``n <= 60``, ``m <= 250``): out-of-bounds accesses in the compiled kernel (``--boundscheck``
runs the bank in a child process with ``NUMBA_BOUNDSCHECK=1`` and a scratch numba cache),
"optimal" verdicts that fail an independent KKT check, feasible problems called infeasible,
warm/cold status disagreements, and the problems where flexsat and DAQP disagree, grouped by
reason. ``tests/test_qp_fuzz.py`` runs a smaller bank of the same generators as tests.

Problem kinds (:data:`KINDS`): ``random`` (Gaussian rows, some sparse, degenerate slack),
``degenerate`` (a vertex with up to ``2n`` active rows, duplicated and rescaled rows, the
optimum known: ``f`` is built so that ``x_f`` is a KKT point with partly zero multipliers),
``badly_scaled`` (``cond(H)`` up to 1e11, rows scaled over 8 decades), ``rank_deficient``
(``A = B C`` of rank ``< n``), ``infeasible`` (contradictory pairs, an empty box, a zero row
with negative right-hand side, a Farkas combination), ``mpc_like`` (condensed-MPC structure:
``n = 3 N_u``, ``m = 12 N_u + 1`` block-triangular box rows, rate rows and one Lyapunov-type
row, ``H`` from a condensed prediction with weights over 9 decades, row supports passed).
Each problem is solved cold and warm (the cold solution's working set with rows dropped
and random rows added, a perturbed point or none).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from collections import Counter
from dataclasses import dataclass

import numpy as np

KINDS = ("random", "degenerate", "badly_scaled", "rank_deficient", "infeasible", "mpc_like")

#: Relative tolerance of the independent KKT check (the solver certifies at 1e-9; this check is
#: computed with other arithmetic, so it is one decade looser).
KKT_TOL = 1e-8


@dataclass
class FuzzProblem:
    """One bank entry; ``feasible`` is known by construction (``None``: not known)."""

    kind: str
    H: np.ndarray
    f: np.ndarray
    A: np.ndarray
    b: np.ndarray
    row_support: np.ndarray | None
    feasible: bool | None
    x_opt: np.ndarray | None = None  # known optimum (degenerate kind)


def _spd(rng, n, log10_cond):
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eig = 10.0 ** rng.uniform(0.0, log10_cond, n)
    eig[0], eig[-1] = 1.0, 10.0 ** log10_cond
    H = (Q * eig) @ Q.T
    return 0.5 * (H + H.T)


def _random(rng):
    n = int(rng.integers(1, 61))
    m = int(rng.integers(0, 251))
    H = _spd(rng, n, rng.uniform(0.0, 4.0))
    A = rng.standard_normal((m, n))
    if m and rng.random() < 0.5:
        A *= rng.random((m, n)) < 0.3
    A *= 10.0 ** rng.uniform(-1.0, 1.0, (m, 1))
    x_f = rng.standard_normal(n)
    b = A @ x_f + rng.exponential(1.0, m) * (rng.random(m) > 0.1)
    f = -H @ (x_f + 3.0 * rng.standard_normal(n))
    return FuzzProblem("random", H, f, A, b, None, True)


def _degenerate(rng):
    n = int(rng.integers(2, 41))
    k = int(rng.integers(max(1, n // 2), 2 * n + 1))  # active rows at x_f, up to 2n
    m_free = int(rng.integers(0, 120))
    H = _spd(rng, n, rng.uniform(0.0, 3.0))
    x_f = rng.standard_normal(n)
    A_act = rng.standard_normal((k, n))
    if rng.random() < 0.5:  # duplicated and rescaled copies of active rows
        dup = rng.integers(0, k, int(rng.integers(1, k + 1)))
        A_act = np.vstack([A_act, A_act[dup] * 10.0 ** rng.uniform(-2, 2, (dup.size, 1))])
    mu = rng.exponential(1.0, A_act.shape[0]) * (rng.random(A_act.shape[0]) < 0.5)
    A_free = rng.standard_normal((m_free, n))
    A = np.vstack([A_act, A_free])
    b = np.concatenate([A_act @ x_f, A_free @ x_f + rng.exponential(1.0, m_free) + 1e-3])
    f = -H @ x_f - A_act.T @ mu
    perm = rng.permutation(A.shape[0])
    return FuzzProblem("degenerate", H, f, A[perm], b[perm], None, True, x_opt=x_f)


def _badly_scaled(rng):
    n = int(rng.integers(2, 61))
    m = int(rng.integers(1, 251))
    H = _spd(rng, n, rng.uniform(6.0, 11.0)) * 10.0 ** rng.uniform(-3, 3)
    A = rng.standard_normal((m, n)) * 10.0 ** rng.uniform(-4.0, 4.0, (m, 1))
    xs = 10.0 ** rng.uniform(-2, 2)
    x_f = xs * rng.standard_normal(n)
    b = A @ x_f + np.abs(A) @ np.full(n, xs) * rng.exponential(0.3, m) * (rng.random(m) > 0.2)
    f = 10.0 ** rng.uniform(-3, 3) * rng.standard_normal(n)
    return FuzzProblem("badly_scaled", H, f, A, b, None, True)


def _rank_deficient(rng):
    n = int(rng.integers(2, 61))
    m = int(rng.integers(2, 251))
    r = int(rng.integers(1, max(2, n // 2)))
    H = _spd(rng, n, rng.uniform(0.0, 4.0))
    A = rng.standard_normal((m, r)) @ rng.standard_normal((r, n))
    x_f = rng.standard_normal(n)
    b = A @ x_f + rng.exponential(1.0, m) * (rng.random(m) > 0.3)
    f = -H @ (x_f + 3.0 * rng.standard_normal(n))
    return FuzzProblem("rank_deficient", H, f, A, b, None, True)


def _infeasible(rng):
    n = int(rng.integers(2, 61))
    H = _spd(rng, n, rng.uniform(0.0, 4.0))
    f = rng.standard_normal(n) * 10.0 ** rng.uniform(-1, 2)
    m0 = int(rng.integers(1, 200))
    A0 = rng.standard_normal((m0, n))
    b0 = A0 @ rng.standard_normal(n) + rng.random(m0)
    kind = rng.choice(["pair", "box", "zero_row", "farkas", "farkas"])
    if kind == "pair":
        a = rng.standard_normal(n)
        beta = rng.standard_normal()
        Ab, bb = np.vstack([a, -a]), np.array([beta, -beta - 10.0 ** rng.uniform(-4, 0)])
    elif kind == "box":
        Ab = np.vstack([-np.eye(n), np.ones((1, n))])
        bb = np.concatenate([-np.ones(n), [n - 10.0 ** rng.uniform(-4, 0)]])
    elif kind == "zero_row":
        Ab, bb = np.zeros((1, n)), np.array([-1.0])
    else:  # a_new = -y'A_S, b_new = -y'b_S - delta with y >= 0 on a few rows S
        S = rng.choice(m0, size=int(rng.integers(1, min(m0, n) + 1)), replace=False)
        y = rng.exponential(1.0, S.size)
        Ab = -(y @ A0[S])[None, :]
        bb = np.array([-(y @ b0[S]) - 10.0 ** rng.uniform(-4, 0) * (1.0 + np.abs(y @ b0[S]))])
    A = np.vstack([A0, Ab])
    b = np.concatenate([b0, bb])
    perm = rng.permutation(A.shape[0])
    return FuzzProblem("infeasible", H, f, A[perm], b[perm], None, False)


def _mpc_like(rng):
    N = int(rng.integers(2, 21))
    n = 3 * N
    # condensed prediction of a double integrator per axis: y = G x (rates and angles of the
    # cumulative moves), weights over 9 decades: H = G'QG + R
    T = np.kron(np.tril(np.ones((N, N))), np.eye(3))  # cumulative moves v_i = v_prev + sum_k<=i dv_k
    Tc = np.kron(np.tril(np.ones((N, N))) @ np.tril(np.ones((N, N))), np.eye(3)) * 10.0 ** rng.uniform(-2, 0)
    G = np.vstack([T, Tc])
    qw = np.concatenate([np.tile(10.0 ** rng.uniform(-3, 4, 3), N), np.tile(10.0 ** rng.uniform(-3, 4, 3), N)])
    r = np.tile(10.0 ** rng.uniform(-5, 2, 3), N)
    H = G.T @ (qw[:, None] * G) + np.diag(r)
    H = 0.5 * (H + H.T)
    f = G.T @ (qw * rng.standard_normal(6 * N) * 10.0 ** rng.uniform(-1, 2))
    vmax = 10.0 ** rng.uniform(-1, 1)
    dmax = 10.0 ** rng.uniform(-2, 0) * vmax
    v_prev = rng.uniform(-0.9, 0.9, 3) * vmax
    vp = np.tile(v_prev, N)
    A = np.vstack([T, -T, np.eye(n), -np.eye(n), np.zeros((1, n))])
    b = np.concatenate([vmax - vp, vmax + vp, np.full(2 * n, dmax), [0.0]])
    a_l = rng.standard_normal(3) * 10.0 ** rng.uniform(-3, 1)
    A[-1, :3] = a_l
    feasible = True
    if rng.random() < 0.8:
        b[-1] = rng.exponential(1.0) * np.abs(a_l).sum() * dmax  # x = 0 feasible
    else:  # a Lyapunov margin that may not be reachable
        b[-1] = -rng.exponential(1.0) * np.abs(a_l).sum() * dmax
        feasible = None
    rs = np.zeros((A.shape[0], 2), dtype=np.int64)
    blk = np.repeat(np.arange(N), 3)
    rs[: 2 * n, 1] = np.tile(3 * (blk + 1), 2)
    rs[2 * n: 4 * n, 0] = np.tile(3 * blk, 2)
    rs[2 * n: 4 * n, 1] = np.tile(3 * blk + 3, 2)
    rs[-1] = (0, 3)
    return FuzzProblem("mpc_like", H, f, A, b, rs, feasible)


_GENERATORS = {
    "random": _random, "degenerate": _degenerate, "badly_scaled": _badly_scaled,
    "rank_deficient": _rank_deficient, "infeasible": _infeasible, "mpc_like": _mpc_like,
}


def make_problem(rng, kind):
    """One :class:`FuzzProblem` of ``kind`` (:data:`KINDS`) from the generator ``rng``."""
    return _GENERATORS[kind](rng)


def bank(n_problems, seed):
    """The bank: ``n_problems`` problems cycling through :data:`KINDS`, each from its own seed."""
    for i in range(n_problems):
        rng = np.random.default_rng([seed, i])
        yield i, rng, make_problem(rng, KINDS[i % len(KINDS)])


def kkt_check(p, x, lam, tol=KKT_TOL):
    """Independent KKT check of ``(x, lam)`` (numpy), relative to the data.

    Returns ``(ok, worst, what)``: ``worst`` the largest scaled residual, ``what`` its kind
    (``primal``, ``dual``, ``complementarity``, ``stationarity``). Scales: row ``i``
    ``1 + |b_i| + ||a_i|| ||x||``; stationarity ``1 + ||f|| + ||H|| ||x|| + sum lam_i ||a_i||`` (inf norms).
    """
    A, b = p.A, p.b
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(lam))):
        return False, np.inf, "non-finite"
    rn = np.linalg.norm(A, axis=1)
    row = 1.0 + np.abs(b) + rn * np.linalg.norm(x)
    viol = A @ x - b
    hx = p.H @ x
    res = {
        "primal": float(np.max(viol / row, initial=0.0)),
        "dual": float(np.max(-lam, initial=0.0)),
        "complementarity": float(np.max(np.abs(viol) * (lam > 0) / row, initial=0.0)),
        "stationarity": float(np.abs(hx + p.f + A.T @ lam).max(initial=0.0)
                              / (1.0 + np.abs(p.f).max(initial=0.0)
                                 + np.abs(p.H).sum(axis=1).max(initial=0.0) * np.abs(x).max(initial=0.0) + lam @ rn)),
    }
    what = max(res, key=res.get)
    return res[what] <= tol, res[what], what


def farkas_check(p, y, tol=KKT_TOL):
    """Independent check of an infeasibility certificate: ``y >= 0``, ``A'y ~ 0``, ``b'y < 0``.

    ``||A'y||_2 <= tol sum y_i ||a_i||`` or, weaker, the certificate's radius
    ``-b'y / ||A'y||`` exceeds the norm of the problem's own scale ``1 + ||H^-1 f||``.
    """
    if not np.all(np.isfinite(y)) or np.any(y < 0) or not np.any(y > 0):
        return False
    z = p.A.T @ y
    by = p.b @ y
    if not by < -tol * (y @ np.maximum(1.0, np.abs(p.b))):
        return False
    zn = np.linalg.norm(z)
    if zn <= tol * (y @ np.linalg.norm(p.A, axis=1)):
        return True
    return -by / zn > 1.0 + np.linalg.norm(np.linalg.solve(p.H, p.f))


def _warm_start(rng, p, cold):
    from flexsat.qp.problem import WarmStart

    m, n = p.A.shape
    act = np.asarray(cold.active, dtype=np.int64) if cold.status == "optimal" else np.zeros(0, np.int64)
    act = act[rng.random(act.size) > 0.3]
    if m and rng.random() < 0.25:
        # a long warm set (n rows or more, in row order as the MPC's shifted sets are): a long
        # run of additions to the factorisation, where Q can lose its orthogonality
        act = np.sort(np.concatenate([act, rng.permutation(m)[: n + int(rng.integers(0, n + 1))]]))
    else:
        if m:
            act = np.concatenate([act, rng.integers(0, m, int(rng.integers(0, max(1, n // 3))))])
        rng.shuffle(act)
    u = rng.random()
    if u < 1 / 3:
        x = None
    elif u < 2 / 3 and cold.status == "optimal":
        x = cold.x + 10.0 ** rng.uniform(-8, 0) * (1.0 + np.abs(cold.x)) * rng.standard_normal(n)
    else:
        x = rng.standard_normal(n)
    return WarmStart(x=x, active=act)


@dataclass
class Outcome:
    """Result of one bank entry (statuses, checks, comparison class)."""

    index: int
    kind: str
    n: int
    m: int
    feasible: bool | None
    cold: str
    warm: str
    daqp: str | None
    cold_kkt_ok: bool
    warm_kkt_ok: bool
    cold_cert_ok: bool
    dx_warm_cold: float
    daqp_class: str | None
    oob: int


def _x_close(x1, x2, tol=1e-6):
    return np.abs(x1 - x2).max(initial=0.0) <= tol * max(1.0, np.abs(x2).max(initial=0.0))


def classify_daqp(p, own, ref):
    """Reason class of a flexsat/DAQP comparison (``"agree"`` when they agree)."""
    own_ok = own.status == "optimal" and kkt_check(p, own.x, own.lam)[0]
    ref_ok = ref.status == "optimal" and kkt_check(p, ref.x, ref.lam)[0]
    if own.status == ref.status:
        if own.status != "optimal" or _x_close(own.x, ref.x):
            return "agree"
        if own_ok and ref_ok:
            return "x differs, both pass KKT (ill-conditioned)"
        if own_ok:
            return "x differs, DAQP fails KKT"
        if ref_ok:
            return "x differs, flexsat fails KKT"
        return "x differs, both fail KKT"
    tag = f"status flexsat {own.status} / DAQP {ref.status}"
    if own_ok and not ref_ok:
        return tag + ": flexsat certified optimal"
    if own.status == "infeasible" and p.feasible is False:
        return tag + ": infeasible by construction"
    if ref_ok and p.feasible is not False:
        return tag + ": DAQP optimal and KKT"
    return tag


def run_bank(n_problems, seed, *, with_daqp=True):
    """Solve the bank; returns the list of :class:`Outcome`."""
    from flexsat.qp.active_set import ActiveSetSolver
    from flexsat.qp.backends import make_solver

    out = []
    for i, rng, p in bank(n_problems, seed):
        oob = 0
        s = ActiveSetSolver(p.H)
        try:
            cold = s.solve(p.f, p.A, p.b, None, p.row_support)
        except IndexError:
            oob += 1
            cold = None
        if cold is None:
            out.append(Outcome(i, p.kind, p.H.shape[0], p.A.shape[0], p.feasible, "oob", "oob", None,
                               False, False, False, np.nan, None, oob))
            continue
        try:
            warm = s.solve(p.f, p.A, p.b, _warm_start(rng, p, cold), p.row_support)
        except IndexError:
            oob += 1
            warm = None
        cold_kkt = cold.status != "optimal" or kkt_check(p, cold.x, cold.lam)[0]
        if p.x_opt is not None and cold.status == "optimal" and not _x_close(cold.x, p.x_opt, 1e-5):
            # the known optimum (strictly convex: unique) must be found
            cold_kkt = cold_kkt and kkt_check(p, p.x_opt, cold.lam)[0]
        cert = cold.status != "infeasible" or farkas_check(p, cold.lam)
        if warm is None:
            wst, wkkt, dx = "oob", False, np.nan
        else:
            wst = warm.status
            wkkt = warm.status != "optimal" or kkt_check(p, warm.x, warm.lam)[0]
            dx = (float(np.abs(warm.x - cold.x).max(initial=0.0) / max(1.0, np.abs(cold.x).max(initial=0.0)))
                  if warm.status == cold.status == "optimal" else np.nan)
        dst = dcls = None
        if with_daqp:
            ref = make_solver("daqp", p.H).solve(p.f, p.A, p.b)
            dst = ref.status
            dcls = classify_daqp(p, cold, ref)
        out.append(Outcome(i, p.kind, p.H.shape[0], p.A.shape[0], p.feasible, cold.status, wst, dst,
                           cold_kkt, wkkt, cert, dx, dcls, oob))
    return out


_VERDICTS = {"optimal", "infeasible"}  # the certified ones


def summary(outcomes):
    """Counts of every finding (a dict of ints and Counters), the numbers the command prints."""
    o = outcomes
    return {
        "problems": len(o),
        "out_of_bounds": sum(r.oob for r in o),
        "optimal_failing_kkt_cold": sum(r.cold == "optimal" and not r.cold_kkt_ok for r in o),
        "optimal_failing_kkt_warm": sum(r.warm == "optimal" and not r.warm_kkt_ok for r in o),
        "infeasible_uncertified": sum(r.cold == "infeasible" and not r.cold_cert_ok for r in o),
        "feasible_called_infeasible": sum(r.feasible is True and "infeasible" in (r.cold, r.warm) for r in o),
        "infeasible_called_optimal": sum(r.feasible is False and "optimal" in (r.cold, r.warm) for r in o),
        "warm_cold_status_differ": sum(r.cold != r.warm for r in o),
        "warm_cold_verdicts_contradict": sum(r.cold != r.warm and {r.cold, r.warm} <= _VERDICTS for r in o),
        "warm_cold_max_dx": float(np.nanmax([r.dx_warm_cold for r in o] + [0.0])),
        "cold_status": Counter(r.cold for r in o),
        "daqp_status": Counter(r.daqp for r in o if r.daqp is not None),
        "not_optimal_by_kind": Counter(r.kind for r in o if r.cold != "optimal" and r.feasible is not False),
        "daqp_disagreements": Counter(r.daqp_class for r in o if r.daqp_class not in (None, "agree")),
    }


def format_summary(s):
    """The summary as the command's text."""
    lines = [f"QP fuzz bank: {s['problems']} problems ({', '.join(KINDS)})"]
    for key in ("out_of_bounds", "optimal_failing_kkt_cold", "optimal_failing_kkt_warm",
                "infeasible_uncertified", "feasible_called_infeasible", "infeasible_called_optimal",
                "warm_cold_status_differ", "warm_cold_verdicts_contradict"):
        lines.append(f"  {key.replace('_', ' '):<34} {s[key]}")
    lines.append(f"  {'warm/cold max |dx| (relative)':<34} {s['warm_cold_max_dx']:.2e}")
    for key in ("cold_status", "daqp_status", "not_optimal_by_kind"):
        lines.append(f"  {key.replace('_', ' ')}: " + ", ".join(f"{k} {v}" for k, v in sorted(s[key].items())))
    lines.append(f"  flexsat vs DAQP disagreements: {sum(s['daqp_disagreements'].values())}")
    for k, v in s["daqp_disagreements"].most_common():
        lines.append(f"    {v:>6}  {k}")
    return "\n".join(lines)


def _main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-problems", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-daqp", action="store_true", help="skip the DAQP comparison")
    ap.add_argument("--boundscheck", action="store_true",
                    help="run in a child process with NUMBA_BOUNDSCHECK=1 and a scratch numba cache")
    ap.add_argument("--cache-dir", default=None, help="scratch numba cache for --boundscheck")
    args = ap.parse_args(argv)
    if args.boundscheck:
        cache = args.cache_dir or os.path.join(tempfile.gettempdir(), "flexsat-numba-boundscheck")
        env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_CACHE_DIR=cache)
        cmd = [sys.executable, os.path.abspath(__file__), "--n-problems", str(args.n_problems),
               "--seed", str(args.seed)] + (["--no-daqp"] if args.no_daqp else [])
        return subprocess.call(cmd, env=env)
    from flexsat.blas import single_threaded_blas

    with single_threaded_blas():  # small LAPACK calls: OpenBLAS threads only stall on busy cores
        s = summary(run_bank(args.n_problems, args.seed, with_daqp=not args.no_daqp))
    print(f"NUMBA_BOUNDSCHECK={os.environ.get('NUMBA_BOUNDSCHECK', '0')}")
    print(format_summary(s))
    return 0


if __name__ == "__main__":
    sys.exit(_main())
