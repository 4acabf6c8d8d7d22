"""1a: QP solve time on QPs recorded from closed-loop S2 runs, all solvers in one interleaved harness.

The QPs are those the hybrid controller attempted in a closed-loop run of S2 (ideal actuator, RK4 at
10 ms; ``simulate(scn, record_qps=True).qps``, :class:`flexsat.control.lmpc.QPRecord`) with
``N_p = N_u = N``. Each record carries the warm start the controller passed (the shifted previous
solution ``x`` and working set, sequence order). Each solver gets what of it its API takes:

* ``active_set``: flexsat's own solver as the controller calls it,
  ``make_solver("active_set", H).solve(f, A, b, warm, row_support)``: the full warm start (``x`` and
  working set) and the constraint layout's row supports (``QPRecord.row_support``; the solver reads
  only the ~30 % of ``A`` inside them; the others get the same ``A``, which is zero outside);
* ``active_set:W``: the same with the working set only (``WarmStart(active=...)``): the same
  warm-start information as DAQP's ``sense``; the own/DAQP ratio is reported for both;
* ``active_set:dense``: the full warm start but no row supports (every row read in full);
* ``active_set:kernel``: the duration of the kernel call inside an ``active_set`` solve (the numba
  dispatcher's argument unboxing included; the Python wrapper's overhead is the difference), measured
  by a timing proxy around ``flexsat.qp.active_set.active_set_kernel`` (a solver object of its own,
  interleaved with the others like any solver);
* ``daqp``, ``quadprog``, ``osqp``: the flexsat backends through ``make_solver(name, H).solve``
  (their extra time over the native calls is the KKT residuals computed in numpy);
* ``daqp:native``: ``daqp.Model.update(f, A, bupper, blower, sense)`` + ``solve()`` on a model set up
  once per row count (``H`` factored there), warm working set passed as ``sense = 1``;
  ``daqp:C`` is DAQP's own C timer ``solve_time`` of those solves (``setup_time`` is 0 after
  ``update``; the time of ``update`` itself, the LDP refresh, is in neither);
* ``daqp:solve``: the one-shot ``daqp.solve(H, f, A, bupper, blower, sense, **settings)`` (no model
  reuse, the warm working set as ``sense``), with the same tolerances as ``daqp:native`` and the
  backend (``primal_tol = dual_tol = 1e-12``, ``iter_limit = 10 (n + m)``); the own/DAQP ratio is
  taken against the faster of the two DAQP paths (named in the table);
* ``daqp:solve:default``: the same call with DAQP's default settings (``primal_tol = 1e-6``), for
  reference only (its solutions differ from the others' by up to ~1e-8);
* ``quadprog:native``: ``quadprog.solve_qp(L^-T, -f, -A^T, -b, 0, factorized=True)`` (no warm start);
* ``osqp:native``: an ``osqp.OSQP`` set up once per row count on the union sparsity pattern of the
  recorded ``A``, then ``update(q, u, Ax)``, ``update_settings(rho=0.1)`` (the default; an adapted rho
  carried over from an infeasible QP stalls the next one), ``warm_start(x, y = 0)`` and ``solve()``;
  tolerances as the backend (1e-10, polishing).

Data conversion into each native format (transposes, negations, int32 senses, CSC values) is done
outside the timed region; a QP sequence has two row counts (branch 0 and branch 1 of the fallback,
docs/model.md §4.6), so every solver object is held per row count. Per repetition, the QPs are visited in
sequence order and, for each QP, every solver is timed once, in an order drawn at random per
(repetition, QP) from a fixed seed (the solvers share the machine's noise, and none always follows
the same neighbour, whose cache footprint it would inherit). A QP's time is the median over
repetitions; the tables give the median and 95th percentile over QPs. Solutions are compared with
``daqp:native``: the max-abs difference of ``x`` over QPs that both call optimal, and the number of
QPs whose status differs.
"""

from __future__ import annotations

import contextlib
import os
import sys

import numpy as np

from flexsat.qp import WarmStart, factor_hessian, make_solver
from flexsat.sim import simulate

from .common import clock, s2_variant, stats_us

__all__ = ["record", "run", "SOLVERS"]

SOLVERS = ("active_set", "active_set:W", "active_set:dense", "active_set:kernel", "daqp", "daqp:native", "daqp:solve",
           "daqp:solve:default", "quadprog", "quadprog:native", "osqp", "osqp:native")

#: Seed of the per-(repetition, QP) solver order.
ORDER_SEED = 20261212

_INF = 1e30


def record(N: int, t_final: float):
    """``(H, qps)``: the QPs of an S2 closed loop (ideal actuator) with horizon ``N``."""
    res = simulate(s2_variant(actuator="ideal", t_final=t_final, N=N), record_qps=True)
    qps = list(res.qps)
    if not qps:
        raise RuntimeError("the controller recorded no QPs")
    return qps[0].H, qps


def _warm(q):
    if q.warm_x is None and q.warm_active is None:
        return None
    return WarmStart(x=q.warm_x, active=q.warm_active)


class _Prepared:
    """Per-QP data in every solver's native format (built outside the timed region)."""

    def __init__(self, q, osqp_pattern):
        self.q = q
        self.m = q.A.shape[0]
        self.warm = _warm(q)
        self.warm_W = None if q.warm_active is None else WarmStart(active=q.warm_active)
        rs = getattr(q, "row_support", None)  # the MPC layout's row supports (None: dense)
        self.rs = None if rs is None else np.array(rs, dtype=np.int64, order="C")  # writeable, as the LMPC's
        self.f = np.ascontiguousarray(q.f, dtype=float)
        self.A = np.ascontiguousarray(q.A, dtype=float)
        self.b = np.ascontiguousarray(q.b, dtype=float)
        self.sense = np.zeros(self.m, dtype=np.int32)
        if q.warm_active is not None and len(q.warm_active):
            self.sense[np.asarray(q.warm_active, dtype=np.int64)] = 1
        self.blower = np.full(self.m, -_INF)
        self.qp_a = -self.f
        self.qp_C = np.ascontiguousarray(-self.A.T)
        self.qp_b = -self.b
        rows, cols = osqp_pattern[self.m]
        # CSC value order: column-major over the pattern (pattern sorted by column, then row)
        self.osqp_Ax = self.A[rows, cols].copy()
        self.warm_x = None if q.warm_x is None else np.ascontiguousarray(q.warm_x, dtype=float)


def _osqp_patterns(qps):
    """Per row count: the union of the nonzero positions of the recorded ``A`` (CSC order)."""
    masks: dict[int, np.ndarray] = {}
    for q in qps:
        m = q.A.shape[0]
        nz = q.A != 0.0
        masks[m] = nz if m not in masks else (masks[m] | nz)
    out = {}
    for m, mask in masks.items():
        cols, rows = np.nonzero(mask.T)  # column-major
        out[m] = (rows, cols)
    return out


def _make_callables(H, qps, patterns):
    """Solver name -> (setup per row count, call(prepared) -> (x or None, optimal, iterations))."""
    import daqp
    import osqp
    import quadprog
    from scipy import sparse

    n = H.shape[0]
    row_counts = sorted({q.A.shape[0] for q in qps})
    wrappers = {name: {m: make_solver(name, H) for m in row_counts} for name in ("active_set", "daqp", "quadprog",
                                                                             "osqp")}
    calls = {}

    def wrapper_call(name):
        solvers = wrappers[name]
        if name == "active_set":  # as the controller calls it: warm start and the layout's row supports
            def call(p):
                s = solvers[p.m].solve(p.f, p.A, p.b, p.warm, p.rs)
                return s.x, s.status == "optimal", int(s.iterations), s.status
        else:
            def call(p):
                s = solvers[p.m].solve(p.f, p.A, p.b, p.warm)
                return s.x, s.status == "optimal", int(s.iterations), s.status
        return call

    for name in wrappers:
        calls[name] = wrapper_call(name)
    own_W = {m: make_solver("active_set", H) for m in row_counts}
    own_D = {m: make_solver("active_set", H) for m in row_counts}

    def own_w_only(p):
        s = own_W[p.m].solve(p.f, p.A, p.b, p.warm_W, p.rs)
        return s.x, s.status == "optimal", int(s.iterations), s.status

    def own_dense(p):
        s = own_D[p.m].solve(p.f, p.A, p.b, p.warm)
        return s.x, s.status == "optimal", int(s.iterations), s.status

    calls["active_set:W"] = own_w_only
    calls["active_set:dense"] = own_dense

    # --- own kernel: the time inside the compiled kernel of a wrapper call
    kern = _own_kernel(H, row_counts)
    if kern is not None:
        calls["active_set:kernel"] = kern

    # --- DAQP native
    first = {}
    for q in qps:
        first.setdefault(q.A.shape[0], q)
    models = {}
    settings = {"primal_tol": 1e-12, "dual_tol": 1e-12}
    for m, q in first.items():
        md = daqp.Model()
        md.settings = dict(settings, iter_limit=10 * (n + m))
        flag = md.setup(H, np.ascontiguousarray(q.f), np.ascontiguousarray(q.A), np.ascontiguousarray(q.b),
                        np.full(m, -_INF), np.zeros(m, dtype=np.int32))
        flag = flag[0] if isinstance(flag, tuple) else flag
        if flag is not None and flag < 0:
            raise RuntimeError(f"DAQP setup refused the first QP with {m} rows (flag {flag})")
        models[m] = md

    def daqp_native(p):
        md = models[p.m]
        flag = md.update(f=p.f, A=p.A, bupper=p.b, blower=p.blower, sense=p.sense)
        flag = flag[0] if isinstance(flag, tuple) else flag
        if flag is not None and flag < 0:  # refused in update: not solved (reported, never compared)
            return None, False, 0, f"update flag {flag}", None
        x, _fval, flag, info = md.solve()
        ok = flag in (1, 2)
        return x, ok, int(info["iterations"]), "optimal" if ok else ("infeasible" if flag == -1 else str(flag)), info

    calls["daqp:native"] = daqp_native
    solve_settings = dict(settings)

    def daqp_solve(p):
        # the one-shot function API with the same tolerances: no model reuse, but also no update()
        # bookkeeping; often the faster native path for these small QPs
        x, _fval, flag, info = daqp.solve(H, p.f, p.A, p.b, p.blower, p.sense, **solve_settings,
                                          iter_limit=10 * (n + p.m))
        ok = flag in (1, 2)
        return x, ok, int(info["iterations"]), "optimal" if ok else ("infeasible" if flag == -1 else str(flag))

    calls["daqp:solve"] = daqp_solve

    def daqp_solve_default(p):
        # the same call with DAQP's default settings (primal_tol 1e-6): how DAQP is usually called;
        # shown for reference, never the ratio's reference (its x differs from the tight solution by ~1e-8)
        x, _fval, flag, info = daqp.solve(H, p.f, p.A, p.b, p.blower, p.sense)
        ok = flag in (1, 2)
        return x, ok, int(info["iterations"]), "optimal" if ok else ("infeasible" if flag == -1 else str(flag))

    calls["daqp:solve:default"] = daqp_solve_default

    # --- quadprog native (factor once)
    LinvT = np.ascontiguousarray(factor_hessian(H)[2])  # L^-T with H = L L'
    LinvT_ref = LinvT.copy()

    def quadprog_native(p):
        try:
            x, _fv, _xu, iters, _lag, _iact = quadprog.solve_qp(LinvT, p.qp_a, p.qp_C, p.qp_b, 0, True)
        except ValueError:
            return None, False, 0, "infeasible"
        return x, True, int(iters[0]), "optimal"

    calls["quadprog:native"] = quadprog_native

    # --- OSQP native (set up once per row count on the union pattern)
    P = sparse.csc_matrix(np.triu(H))
    osqp_models = {}
    for m, (rows, cols) in patterns.items():
        q = first[m]
        Asp = sparse.csc_matrix((q.A[rows, cols], (rows, cols)), shape=(m, n))
        Asp.sort_indices()
        prob = osqp.OSQP()
        prob.setup(P, np.ascontiguousarray(q.f), Asp, np.full(m, -np.inf), np.ascontiguousarray(q.b), verbose=False,
                   eps_abs=1e-10, eps_rel=1e-10, eps_prim_inf=1e-9, eps_dual_inf=1e-9, max_iter=200000,
                   polishing=True)
        osqp_models[m] = prob
    solved = int(osqp.SolverStatus.OSQP_SOLVED)
    zeros_n = np.zeros(n)

    def osqp_native(p):
        prob = osqp_models[p.m]
        prob.update(q=p.f, u=p.b, Ax=p.osqp_Ax)
        # like the backend (a fresh setup per call): rho back to its default (an adapted rho carried over
        # from an infeasible QP stalls the next solve at max_iter), primal warm start, duals from zero
        prob.update_settings(rho=0.1)
        prob.warm_start(x=p.warm_x if p.warm_x is not None else zeros_n, y=np.zeros(p.m))
        r = prob.solve(raise_error=False)
        ok = int(r.info.status_val) == solved
        return (np.array(r.x) if ok else None), ok, int(r.info.iter), str(r.info.status)

    calls["osqp:native"] = osqp_native
    return calls, (LinvT, LinvT_ref)


def _own_kernel(H, row_counts):
    """``active_set`` with the duration of its kernel call as the result's time.

    The module global that ``ActiveSetSolver.solve`` calls, ``flexsat.qp.active_set.certified_solve`` (the one
    compiled door: the kernel, its cold re-solve and refinement when uncertified; ``active_set_kernel`` in older
    versions), is replaced, for the duration of one call, by a proxy that times the real one (numba's argument
    unboxing included); so this works whatever the kernel's signature (replacing a module global for one call
    costs nothing measurable: 0.05 us on a 9 us solve).
    """
    import flexsat.qp.active_set as AS

    name = "certified_solve" if hasattr(AS, "certified_solve") else "active_set_kernel"
    if not hasattr(AS, name):  # pragma: no cover
        return None
    real = getattr(AS, name)
    solvers = {m: make_solver("active_set", H) for m in row_counts}
    box = [float("nan")]

    def timed(*args):
        t0 = clock()
        r = real(*args)
        box[0] = clock() - t0
        return r

    def call(p):
        setattr(AS, name, timed)
        try:
            s = solvers[p.m].solve(p.f, p.A, p.b, p.warm, p.rs)
        finally:
            setattr(AS, name, real)
        return s.x, s.status == "optimal", int(s.iterations), s.status, box[0]

    return call


def _one_rep(r, prepared, names, calls, T, first, osqp_reps, extra=None):
    """Repetition ``r``: every QP in sequence order, every solver once per QP, in an order drawn per QP.

    A result's 5th element, when there is one, is either the time to record (the kernel proxy) or
    DAQP's ``info`` dict (its C timer goes to ``extra[r, i]``).
    """
    ns = len(names)
    rng = np.random.default_rng([ORDER_SEED, r, ns])
    for i, p in enumerate(prepared):
        for si in rng.permutation(ns):
            name = names[si]
            if name.startswith("osqp") and r >= osqp_reps:
                continue
            fn = calls[name]
            t0 = clock()
            res = fn(p)
            t = clock() - t0
            if len(res) >= 5:
                if isinstance(res[4], dict):
                    if extra is not None:
                        extra[r, i] = res[4]["solve_time"]
                elif res[4] is not None:
                    t = res[4]
                res = res[:4]
            T[r, si, i] = t
            if r == 0:
                first[name][i] = res


@contextlib.contextmanager
def _quiet_c_stdout(active: bool):
    """Send file descriptor 1 to /dev/null (OSQP's C code prints polishing notes after ``update_settings``)."""
    if not active:
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def run(*, horizons=(5, 10, 20), t_final: float = 100.0, reps: int = 5, osqp_reps: int = 1,
        solvers=SOLVERS) -> dict:
    """Benchmark 1a; returns a JSON-ready dict keyed by ``N``.

    ``reps`` repetitions of the whole interleaved sequence; the OSQP entries (ms per QP, and their
    cache footprint slows the others down) take part in the first ``osqp_reps`` only. ``solvers`` is a
    subset of :data:`SOLVERS` (``daqp:native`` and ``active_set`` are always included).
    """
    unknown = set(solvers) - set(SOLVERS)
    if unknown:
        raise ValueError(f"unknown solvers {sorted(unknown)}; known: {', '.join(SOLVERS)}")
    wanted = set(solvers) | {"active_set", "daqp:native"}
    if osqp_reps < 1:
        wanted = {s_ for s_ in wanted if not s_.startswith("osqp")}
    out = {"t_final": t_final, "reps": reps, "osqp_reps": osqp_reps, "by_N": {}}
    for N in horizons:
        H, qps = record(N, t_final)
        patterns = _osqp_patterns(qps)
        prepared = [_Prepared(q, patterns) for q in qps]
        calls, (LinvT, LinvT_ref) = _make_callables(H, qps, patterns)
        names = [s for s in SOLVERS if s in calls and s in wanted]
        nq, ns = len(prepared), len(names)
        T = np.full((reps, ns, nq), np.nan)
        C = np.full((reps, nq), np.nan)  # DAQP's C solve_time of the daqp:native calls
        first = {s: [None] * nq for s in names}
        for r in range(reps):
            with _quiet_c_stdout(r < osqp_reps and any(s.startswith("osqp") for s in names)):
                _one_rep(r, prepared, names, calls, T, first, osqp_reps, extra=C)
        per_qp = np.nanmedian(T, axis=0)  # (ns, nq)
        # head-to-head pass: only the own solver and DAQP's two native paths, interleaved per QP, so that
        # the other solvers' cache footprint (OSQP, quadprog) does not weigh on the comparison
        h2h_names = [s_ for s_ in ("active_set", "active_set:W", "daqp:native", "daqp:solve") if s_ in calls]
        T2 = np.full((reps, len(h2h_names), nq), np.nan)
        first2 = {s_: [None] * nq for s_ in h2h_names}
        for r in range(reps):
            _one_rep(r, prepared, h2h_names, calls, T2, first2, 0)
        h2h = np.nanmedian(T2, axis=0)
        h2h_med = {s_: float(np.median(h2h[i]) * 1e6) for i, s_ in enumerate(h2h_names)}
        ref = first["daqp:native"]
        solvers = {}
        for si, name in enumerate(names):
            res = first[name]
            its = np.array([r[2] for r in res], dtype=float)
            n_opt = sum(1 for r in res if r[1])
            dx = [float(np.max(np.abs(np.asarray(r[0]) - np.asarray(g[0]))))
                  for r, g in zip(res, ref) if r[1] and g[1] and r[0] is not None and g[0] is not None]
            mismatch = sum(1 for r, g in zip(res, ref) if r[1] != g[1])
            solvers[name] = dict(stats_us(per_qp[si]), iterations_median=float(np.median(its)),
                                 iterations_mean=float(np.mean(its)), n_optimal=n_opt,
                                 status_mismatch_vs_daqp=int(mismatch),
                                 max_dx_vs_daqp=(max(dx) if dx else float("nan")))
        solvers["daqp:C"] = dict(stats_us(np.nanmedian(C, axis=0)),
                                 note="DAQP's own C timer solve_time of the daqp:native solves (median over "
                                      "repetitions per QP; the update() before each solve is not in it)")
        own = solvers["active_set"]["median_us"]
        # compare against the FASTER of DAQP's two native Python paths (Model.update + solve, or daqp.solve)
        best = min((n for n in ("daqp:native", "daqp:solve") if n in solvers), key=lambda n: solvers[n]["median_us"])
        dq = solvers[best]["median_us"]
        i_own, i_dq = names.index("active_set"), names.index(best)
        ratio_per_qp = per_qp[i_own] / per_qp[i_dq]
        out["by_N"][str(N)] = {
            "n_vars": int(H.shape[0]), "row_counts": sorted({p.m for p in prepared}), "n_qps": nq,
            "n_branch1": int(sum(1 for q in qps if q.branch == 1)), "solvers": solvers,
            "ratio_own_over_daqp_native": own / dq,
            "daqp_native_reference": best,
            "head_to_head_median_us": h2h_med,
            "head_to_head_ratio": h2h_med["active_set"] / min(v for k_, v in h2h_med.items()
                                                              if k_.startswith("daqp")),
            "head_to_head_ratio_W": (h2h_med["active_set:W"] / min(v for k_, v in h2h_med.items()
                                                                  if k_.startswith("daqp"))
                                     if "active_set:W" in h2h_med else None),
            "ratio_own_W_over_daqp_native": (solvers["active_set:W"]["median_us"] / dq
                                             if "active_set:W" in solvers else None),
            "ratio_own_over_daqp_native_per_qp_median": float(np.median(ratio_per_qp)),
            "ratio_own_kernel_over_daqp_native": (solvers["active_set:kernel"]["median_us"] / dq
                                                  if "active_set:kernel" in solvers else None),
            "quadprog_factor_untouched": bool(np.array_equal(LinvT, LinvT_ref)),
        }
    return out
