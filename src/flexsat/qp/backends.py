"""QP backends selectable by name, all on the conventions of :mod:`flexsat.qp.problem`.

``make_solver(backend, H)`` returns an object with ``solve(f, A, b, warm=None,
row_support=None) -> QPSolution`` for the fixed Hessian ``H`` (``row_support``: known
column ranges of the rows of ``A``, entries outside them taken as zero by every backend;
only the own solver uses it to skip work) (docs/model.md §4.3: ``H`` is constant for a
given horizon, so every backend factors or sets it up once):

``"active_set"``
    flexsat's own primal active-set solver, :mod:`flexsat.qp.active_set`.
``"daqp"``
    DAQP (Arnström, Bemporad & Axehill 2022, dual active set) through its native
    Python API ``daqp.Model``: ``setup`` once per row count ``m`` (``H`` is
    factored there), ``update(f, A, b)`` afterwards. Warm start: the rows of
    ``warm.active`` are passed as active (``sense = 1``); ``warm.x`` is unused.
``"quadprog"``
    quadprog (Goldfarb–Idnani dual method) with ``factorized=True``: ``L^{-T}``
    (``H = L L'``) is computed once and passed on each call. No warm start.
``"osqp"``
    OSQP (ADMM, Stellato et al. 2020) with tight tolerances and solution polishing,
    ``setup`` on every call (``A`` changes sparsity pattern and size). Warm start:
    ``warm.x``. Only a loose cross-check (about 1e-6).

Sign conventions mapped onto flexsat's: quadprog solves
``min 1/2 x'Gx - a'x  s.t.  C'x >= b`` (so ``a = -f``, ``C = -A'``, ``b = -b``;
its Lagrangian equals our ``lam``); DAQP and OSQP use ``l <= A x <= u`` with
``H x + f + A'y = 0``, positive ``y`` on active upper bounds (equal to ``lam``).

Status mapping: optimal (DAQP exit flag 1 or 2, quadprog success, OSQP
``solved``); infeasible (DAQP -1, quadprog "constraints are inconsistent", OSQP
primal infeasible, inaccurate or not); everything else (iteration limit,
cycling, OSQP inaccurate solution, a quadprog return that fails its KKT check)
is reported as ``"max_iterations"``. No backend raises on infeasible data.

DAQP, quadprog and OSQP are optional (the ``qp`` extra: ``pip install "flexsat[qp]"``) and
imported only when their backend is built; a missing one raises
:class:`BackendUnavailableError` (a :class:`~flexsat.errors.FlexsatError`, so the CLI prints one
line) naming the package and the extra. The own solver needs neither.

Known limitation of quadprog (seen in the tests): on degenerate data (many rows
through one vertex) it can declare a feasible QP "inconsistent" or return a
non-KKT point; the latter is caught by the KKT check above, the former is
reported as quadprog says ("infeasible").
"""

from __future__ import annotations

import logging

import numpy as np

from flexsat.errors import FlexsatError
from flexsat.qp.active_set import ActiveSetSolver, _check_row_support, factor_hessian
from flexsat.qp.problem import QPSolution, WarmStart, _solution_from_residuals, check_qp_data

__all__ = ["BACKENDS", "make_solver", "backend_available", "BackendUnavailableError", "DaqpSolver", "QuadprogSolver",
           "OsqpSolver", "ActiveSetSolver"]

_log = logging.getLogger(__name__)

#: Backend names accepted by :func:`make_solver`.
BACKENDS = ("active_set", "daqp", "quadprog", "osqp")

_ACTIVE_TOL = 1e-12

#: The Python package each reference backend imports (all three in the ``qp`` extra).
_PACKAGES = {"daqp": "daqp", "quadprog": "quadprog", "osqp": "osqp"}


class BackendUnavailableError(FlexsatError, ImportError):
    """A QP backend was asked for whose package is not installed."""


def _import_backend(backend):
    """The module of a reference backend's package, or :class:`BackendUnavailableError`."""
    import importlib

    package = _PACKAGES[backend]
    try:
        return importlib.import_module(package)
    except ImportError as exc:
        raise BackendUnavailableError(
            f"QP backend {backend!r} needs the package {package!r}, which is not installed "
            f"(pip install \"flexsat[qp]\"; the default backend \"active_set\" needs no extra package)"
        ) from exc


def backend_available(backend) -> bool:
    """True when ``make_solver(backend, H)`` can import what it needs (no import error raised)."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown QP backend {backend!r}; allowed: {', '.join(BACKENDS)}")
    if backend == "active_set":
        return True
    import importlib.util

    return importlib.util.find_spec(_PACKAGES[backend]) is not None


def _check_warm(warm, n, m):
    if warm is None:
        return None, None
    if not isinstance(warm, WarmStart):
        raise TypeError(f"warm must be a WarmStart or None, got {type(warm).__name__}")
    x0 = None
    W0 = None
    if warm.x is not None:
        x0 = np.ascontiguousarray(warm.x, dtype=np.float64)
        if x0.shape != (n,):
            raise ValueError(f"warm.x must have shape ({n},), got {x0.shape}")
    if warm.active is not None:
        W0 = np.unique(np.asarray(warm.active, dtype=np.int64).reshape(-1))
        if W0.size and (W0[0] < 0 or W0[-1] >= m):
            raise ValueError(f"warm.active holds row indices outside [0, {m})")
    return x0, W0


def _restrict_to_support(A, row_support, n):
    """``A`` with the entries outside ``row_support`` set to zero (a copy), so that every backend solves
    the QP the own solver solves (it never reads them); ``A`` itself when ``row_support`` is None."""
    if row_support is None:
        return A
    rs = _check_row_support(row_support, A.shape[0], n)
    cols = np.arange(n)
    mask = (cols >= rs[:, :1]) & (cols < rs[:, 1:])
    return np.where(mask, A, 0.0)


def _unconstrained(solver, f, A, b, name):
    """``m = 0``: ``x = -H^{-1} f`` from the stored factor (quadprog and OSQP need >= 1 row)."""
    x = -(solver._LinvT @ (solver._Linv @ f))
    return _solution_from_residuals(
        (solver.H, f, A, b), x, np.zeros(0), np.zeros(0, dtype=np.int64), "optimal", 0, name
    )


class DaqpSolver:
    """DAQP through ``daqp.Model`` for a fixed Hessian (module docstring).

    Parameters
    ----------
    H : (n, n) array_like
        SPD Hessian.
    primal_tol, dual_tol : float, default 1e-12
        DAQP's feasibility and optimality tolerances (DAQP's own default
        ``primal_tol = 1e-6`` leaves ~1e-4 errors in ``x`` on the LNMPC QPs).
    iter_limit : int or None
        DAQP's iteration cap; default ``10 (n + m)``.

    Notes
    -----
    ``setup`` (which factors ``H``) runs once per row count ``m``; later calls
    with the same ``m`` only ``update`` ``f``, ``A`` and ``b``. On QPs whose
    feasible set has (numerically) zero volume, DAQP at 1e-12 and the own
    solver can disagree on feasibility; both verdicts are then within 1e-12.
    """

    name = "daqp"

    def __init__(self, H, *, primal_tol=1e-12, dual_tol=1e-12, iter_limit=None):
        self._daqp = _import_backend("daqp")
        self.H, self._Linv, self._LinvT = factor_hessian(H)
        self.n = self.H.shape[0]
        self.primal_tol = float(primal_tol)
        self.dual_tol = float(dual_tol)
        self.iter_limit = None if iter_limit is None else int(iter_limit)
        self._model = None
        self._m = -1

    def solve(self, f, A, b, warm=None, row_support=None) -> QPSolution:
        """Solve with DAQP; see :meth:`flexsat.qp.active_set.ActiveSetSolver.solve`."""
        n = self.n
        f, A, b = check_qp_data(n, f, A, b)
        A = _restrict_to_support(A, row_support, n)
        m = A.shape[0]
        _, W0 = _check_warm(warm, n, m)
        sense = np.zeros(m, dtype=np.int32)
        if W0 is not None and W0.size:
            sense[W0] = 1
        blower = np.full(m, -1e30)
        settings = {
            "primal_tol": self.primal_tol,
            "dual_tol": self.dual_tol,
            "iter_limit": self.iter_limit if self.iter_limit is not None else 10 * (n + m),
        }
        if self._model is None or m != self._m:
            self._model = self._daqp.Model()
            self._model.settings = settings
            flag = self._model.setup(self.H, f, A, b, blower, sense)
            self._m = m
        else:
            self._model.settings = settings
            flag = self._model.update(f=f, A=A, bupper=b, blower=blower, sense=sense)
        flag = flag[0] if isinstance(flag, tuple) else flag
        if flag is not None and flag < 0:
            # DAQP's setup detects some infeasibilities itself (e.g. a zero row with b < 0)
            self._model = None
            status = "infeasible" if flag == -1 else "max_iterations"
            return _solution_from_residuals(
                (self.H, f, A, b), np.zeros(n), np.zeros(m), np.zeros(0, dtype=np.int64), status, 0, "daqp"
            )
        x, _fval, exitflag, info = self._model.solve()
        x = np.array(x, dtype=np.float64)
        lam = np.array(info["lam"], dtype=np.float64).reshape(-1)[:m] if m else np.zeros(0)
        if exitflag in (1, 2):
            status = "optimal"
        elif exitflag == -1:
            status = "infeasible"
        else:
            status = "max_iterations"
        if status == "infeasible" or lam.shape != (m,) or not np.all(np.isfinite(lam)):
            lam = np.zeros(m)
        if not np.all(np.isfinite(x)):
            x = np.nan_to_num(x)
        active = np.flatnonzero(np.abs(lam) > _ACTIVE_TOL)
        return _solution_from_residuals((self.H, f, A, b), x, lam, active, status, info["iterations"], "daqp")


class QuadprogSolver:
    """quadprog (Goldfarb–Idnani) with the Hessian factored once (module docstring).

    Parameters
    ----------
    H : (n, n) array_like
        SPD Hessian.
    check_tol : float, default 1e-6
        quadprog has no status output: a returned point whose primal or dual
        residual exceeds ``check_tol (1 + max(|f|, |b|))`` is reported as
        ``"max_iterations"`` (numerical failure), not as optimal.
    """

    name = "quadprog"

    def __init__(self, H, *, check_tol=1e-6):
        self._qp = _import_backend("quadprog")
        self.check_tol = float(check_tol)
        self.H, self._Linv, self._LinvT = factor_hessian(H)
        self.n = self.H.shape[0]

    def solve(self, f, A, b, warm=None, row_support=None) -> QPSolution:
        """Solve with quadprog; ``warm`` is validated and ignored."""
        n = self.n
        f, A, b = check_qp_data(n, f, A, b)
        A = _restrict_to_support(A, row_support, n)
        m = A.shape[0]
        _check_warm(warm, n, m)
        if m == 0:
            return _unconstrained(self, f, A, b, "quadprog")
        Rinv = self._LinvT.copy()  # quadprog may work in place on G
        try:
            x, _fv, _xu, iters, lagr, iact = self._qp.solve_qp(Rinv, -f, np.ascontiguousarray(-A.T), -b, 0, True)
        except ValueError as exc:
            if "inconsistent" in str(exc):
                x = np.zeros(n)
                return _solution_from_residuals(
                    (self.H, f, A, b), x, np.zeros(m), np.zeros(0, dtype=np.int64), "infeasible", 0, "quadprog"
                )
            raise
        lam = np.array(lagr, dtype=np.float64)
        active = np.sort(np.asarray(iact, dtype=np.int64) - 1)
        active = active[active >= 0]
        sol = _solution_from_residuals(
            (self.H, f, A, b), np.array(x), lam, active, "optimal", int(iters[0]), "quadprog"
        )
        scale = 1.0 + max(float(np.abs(f).max(initial=0.0)), float(np.abs(b).max(initial=0.0)))
        if not (sol.primal_residual <= self.check_tol * scale and sol.dual_residual <= self.check_tol * scale):
            # quadprog occasionally returns without error but off the KKT point on
            # degenerate data (many rows through one vertex)
            _log.warning(
                "quadprog returned a non-KKT point (primal %.3g, dual %.3g); reported as max_iterations",
                sol.primal_residual,
                sol.dual_residual,
            )
            sol = QPSolution(**{**sol.__dict__, "status": "max_iterations"})
        return sol


class OsqpSolver:
    """OSQP with tight tolerances and polishing (module docstring).

    Parameters
    ----------
    H : (n, n) array_like
        SPD Hessian.
    eps_abs, eps_rel : float, default 1e-10
        OSQP tolerances.
    max_iter : int, default 200000
        OSQP's ADMM iteration cap.
    """

    name = "osqp"

    def __init__(self, H, *, eps_abs=1e-10, eps_rel=1e-10, max_iter=200000):
        from scipy import sparse

        self._osqp = _import_backend("osqp")
        self._sparse = sparse
        self.H, self._Linv, self._LinvT = factor_hessian(H)
        self.n = self.H.shape[0]
        self._P = sparse.csc_matrix(np.triu(self.H))
        self.eps_abs = float(eps_abs)
        self.eps_rel = float(eps_rel)
        self.max_iter = int(max_iter)

    def solve(self, f, A, b, warm=None, row_support=None) -> QPSolution:
        """Solve with OSQP; ``warm.x`` seeds the ADMM iterate."""
        n = self.n
        f, A, b = check_qp_data(n, f, A, b)
        A = _restrict_to_support(A, row_support, n)
        m = A.shape[0]
        x0, _ = _check_warm(warm, n, m)
        if m == 0:
            return _unconstrained(self, f, A, b, "osqp")
        prob = self._osqp.OSQP()
        prob.setup(
            self._P,
            f,
            self._sparse.csc_matrix(A),
            np.full(m, -np.inf),
            b,
            verbose=False,
            eps_abs=self.eps_abs,
            eps_rel=self.eps_rel,
            eps_prim_inf=1e-9,
            eps_dual_inf=1e-9,
            max_iter=self.max_iter,
            polishing=True,
        )
        if x0 is not None:
            prob.warm_start(x=x0)
        res = prob.solve(raise_error=False)
        sv = int(res.info.status_val)
        S = self._osqp.SolverStatus
        if sv == int(S.OSQP_SOLVED):
            status = "optimal"
        elif sv in (int(S.OSQP_PRIMAL_INFEASIBLE), int(S.OSQP_PRIMAL_INFEASIBLE_INACCURATE)):
            status = "infeasible"
        else:
            status = "max_iterations"
        x = np.array(res.x, dtype=np.float64)
        lam = np.array(res.y, dtype=np.float64)
        if status == "infeasible" or not np.all(np.isfinite(x)):
            x = np.nan_to_num(x)
            lam = np.zeros(m)
        lam = np.maximum(lam, 0.0)
        active = np.flatnonzero(lam > 1e-9 * max(1.0, float(lam.max(initial=0.0))))
        return _solution_from_residuals((self.H, f, A, b), x, lam, active, status, int(res.info.iter), "osqp")


_FACTORIES = {
    "active_set": ActiveSetSolver,
    "daqp": DaqpSolver,
    "quadprog": QuadprogSolver,
    "osqp": OsqpSolver,
}


def make_solver(backend, H, **options):
    """Solver for a fixed Hessian ``H`` by backend name (module docstring).

    Parameters
    ----------
    backend : str
        One of :data:`BACKENDS`.
    H : (n, n) array_like
        Symmetric positive definite Hessian, factored once.
    **options
        Backend options (``ActiveSetSolver``: ``tol_feas``, ``tol_opt``,
        ``tol_rank``, ``max_iter``; ``DaqpSolver``: ``primal_tol``, ``dual_tol``,
        ``iter_limit``; ``QuadprogSolver``: ``check_tol``; ``OsqpSolver``:
        ``eps_abs``, ``eps_rel``, ``max_iter``).
        Unknown options raise ``TypeError``.

    Returns
    -------
    object
        With ``solve(f, A, b, warm=None) -> QPSolution`` and attributes
        ``name``, ``n``, ``H``.

    Raises
    ------
    ValueError
        Unknown backend name (the message lists :data:`BACKENDS`), or ``H`` not
        symmetric positive definite.
    BackendUnavailableError
        The backend's package (``qp`` extra) is not installed.
    """
    try:
        factory = _FACTORIES[backend]
    except (KeyError, TypeError):
        raise ValueError(f"unknown QP backend {backend!r}; allowed: {', '.join(BACKENDS)}") from None
    return factory(H, **options)

