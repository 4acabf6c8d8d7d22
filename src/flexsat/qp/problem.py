"""Quadratic-program data, solution record and KKT residuals (docs/model.md §5).

The problem class used throughout flexsat is the strictly convex inequality QP

.. math::

    \\min_x \\; \\tfrac12 x^T H x + f^T x \\quad \\text{s.t.} \\quad A x \\le b ,
    \\qquad H = H^T \\succ 0 ,

with ``n`` variables and ``m`` rows (the condensed LNMPC QP of docs/model.md §4 has
``n = 3 N_u`` and ``m = 12 N_u + 1``).

Sign convention of the multipliers (every backend is mapped onto it)
--------------------------------------------------------------------
The Lagrangian is ``L(x, lam) = 1/2 x^T H x + f^T x + lam^T (A x - b)`` with
``lam >= 0``; at a KKT point

.. math::

    H x + f + A^T \\lambda = 0, \\quad A x \\le b, \\quad \\lambda \\ge 0,
    \\quad \\lambda_i (a_i^T x - b_i) = 0 .

Residuals (absolute, infinity norms; qpsolvers' definitions)
-------------------------------------------------------------
* primal residual ``max(0, max_i (a_i^T x - b_i))``;
* dual residual ``max(||H x + f + A^T lam||_inf, max(0, -min_i lam_i))``;
* complementarity ``max_i |lam_i (a_i^T x - b_i)|``;
* duality gap ``|x^T H x + f^T x + b^T lam|``: the primal objective minus the
  Lagrange dual objective ``-1/2 x^T H x - b^T lam`` evaluated at ``x``
  (which is the dual's maximiser when the dual residual is zero).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "QPProblem",
    "QPSolution",
    "WarmStart",
    "STATUSES",
    "kkt_residuals",
    "duality_gap",
]

#: The statuses a :class:`QPSolution` can carry.
STATUSES = ("optimal", "infeasible", "max_iterations", "inaccurate")


def _as_matrix(name, value, shape=None):
    arr = np.ascontiguousarray(value, dtype=np.float64)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array, got shape {arr.shape}")
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite entries")
    return arr


def _as_vector(name, value, size=None):
    arr = np.ascontiguousarray(value, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array, got shape {arr.shape}")
    if size is not None and arr.shape[0] != size:
        raise ValueError(f"{name} must have length {size}, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite entries")
    return arr


def kkt_residuals(H, f, A, b, x, lam):
    """KKT residuals of ``(x, lam)`` for ``min 1/2 x'Hx + f'x s.t. Ax <= b``.

    Parameters
    ----------
    H : (n, n) array
        Hessian.
    f : (n,) array
        Linear cost.
    A : (m, n) array
        Constraint matrix.
    b : (m,) array
        Right-hand side.
    x : (n,) array
        Primal point.
    lam : (m,) array
        Multipliers, convention ``H x + f + A^T lam = 0``, ``lam >= 0``.

    Returns
    -------
    primal, dual, complementarity : float
        ``max(0, max(Ax - b))``; ``max(||Hx + f + A'lam||_inf, max(0, -min lam))``;
        ``max |lam_i (a_i'x - b_i)|`` (module docstring, docs/model.md §5 Q1).
    """
    viol = A @ x - b
    primal = float(max(0.0, viol.max())) if viol.size else 0.0
    stat = H @ x + f + A.T @ lam
    dual = float(np.abs(stat).max()) if stat.size else 0.0
    if lam.size:
        dual = max(dual, float(max(0.0, -lam.min())))
        comp = float(np.abs(lam * viol).max())
    else:
        comp = 0.0
    return primal, dual, comp


def duality_gap(H, f, b, x, lam):
    """Duality gap ``|x'Hx + f'x + b'lam|`` (module docstring)."""
    return float(abs(x @ (H @ x) + f @ x + b @ lam))


@dataclass(frozen=True, eq=False)
class QPProblem:
    """Strictly convex QP ``min 1/2 x'Hx + f'x  s.t.  A x <= b`` (docs/model.md §5).

    Parameters
    ----------
    H : (n, n) array_like
        Symmetric positive definite Hessian.
    f : (n,) array_like
        Linear cost.
    A : (m, n) array_like
        Constraint matrix; ``m = 0`` (shape ``(0, n)``) is allowed.
    b : (m,) array_like
        Right-hand side.

    Notes
    -----
    The arrays are stored as C-contiguous float64 copies (or views when the
    input already is one). Symmetry of ``H`` is checked to ``1e-10`` relative;
    positive definiteness is checked by the solvers that factor ``H``.
    """

    H: np.ndarray
    f: np.ndarray
    A: np.ndarray
    b: np.ndarray

    def __post_init__(self):
        H = _as_matrix("H", self.H)
        n = H.shape[0]
        if H.shape != (n, n):
            raise ValueError(f"H must be square, got shape {H.shape}")
        if not np.allclose(H, H.T, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(H).max(initial=0.0))):
            raise ValueError("H must be symmetric")
        f = _as_vector("f", self.f, n)
        A = np.asarray(self.A, dtype=np.float64)
        if A.ndim == 2 and A.shape[0] == 0:
            A = np.zeros((0, n))
        A = _as_matrix("A", A)
        if A.shape[1] != n:
            raise ValueError(f"A must have {n} columns, got shape {A.shape}")
        b = _as_vector("b", self.b, A.shape[0])
        object.__setattr__(self, "H", H)
        object.__setattr__(self, "f", f)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "b", b)

    @property
    def n(self) -> int:
        """Number of variables."""
        return self.H.shape[0]

    @property
    def m(self) -> int:
        """Number of inequality rows."""
        return self.A.shape[0]

    def objective(self, x) -> float:
        """Cost ``1/2 x'Hx + f'x``."""
        x = np.asarray(x, dtype=np.float64)
        return float(0.5 * x @ (self.H @ x) + self.f @ x)

    def kkt_residuals(self, x, lam):
        """``(primal, dual, complementarity)`` residuals; see :func:`kkt_residuals`."""
        x = _as_vector("x", x, self.n)
        lam = _as_vector("lam", lam, self.m)
        return kkt_residuals(self.H, self.f, self.A, self.b, x, lam)

    def duality_gap(self, x, lam) -> float:
        """Duality gap ``|x'Hx + f'x + b'lam|``; see :func:`duality_gap`."""
        x = _as_vector("x", x, self.n)
        lam = _as_vector("lam", lam, self.m)
        return duality_gap(self.H, self.f, self.b, x, lam)


@dataclass(frozen=True, eq=False)
class WarmStart:
    """Warm start for a QP solve: a previous primal point and/or working set.

    Parameters
    ----------
    x : (n,) array_like or None
        Primal guess (e.g. the shifted previous ``Delta V*``, docs/model.md §4.6).
    active : sequence of int or None
        Row indices of the guessed working set (e.g. the shifted previous
        ``QPSolution.active``). Indices refer to the rows of the *new* ``A``
        and must lie in ``[0, m)``.

    Notes
    -----
    For the receding-horizon LNMPC the working set carries the useful
    information: pass the previous ``active`` shifted by one stage (rows of
    stage ``i`` to stage ``i - 1``, stage-0 rows dropped; box rows active at the
    last stage kept there as well). The own solver uses ``x`` only when it is
    feasible and every row of ``active`` is active at it (textbook primal warm
    start); see :mod:`flexsat.qp.active_set`.
    """

    x: np.ndarray | None = None
    active: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class QPSolution:
    """Result of one QP solve (docs/model.md §5).

    Attributes
    ----------
    x : (n,) ndarray
        Primal solution (last iterate when not optimal).
    lam : (m,) ndarray
        Multipliers, ``lam >= 0`` with ``H x + f + A^T lam = 0`` (module
        docstring); zero outside the working set. Own solver, status
        ``"infeasible"``: the Farkas certificate ``y >= 0``, ``A^T y = 0``,
        ``b^T y < 0`` instead.
    active : (q,) ndarray of int
        Working set at exit, ascending row indices (linearly independent rows).
    status : str
        One of :data:`STATUSES`: ``"optimal"`` (own solver: KKT conditions checked),
        ``"infeasible"`` (own solver: certificate checked), ``"max_iterations"``, or
        ``"inaccurate"`` (own solver: the solve ended, but its verdict failed its check;
        :mod:`flexsat.qp.active_set`, "Certified verdicts").
    iterations : int
        Iteration count as the backend defines it (own solver: working-set
        changes + 1, see :mod:`flexsat.qp.active_set`).
    primal_residual, dual_residual, duality_gap, complementarity : float
        Absolute KKT residuals (module docstring).
    backend : str
        Name of the backend that produced the solution.
    """

    x: np.ndarray
    lam: np.ndarray
    active: np.ndarray
    status: str
    iterations: int
    primal_residual: float
    dual_residual: float
    duality_gap: float
    complementarity: float = 0.0
    backend: str = ""

    @property
    def success(self) -> bool:
        """``True`` iff ``status == "optimal"``."""
        return self.status == "optimal"

    def is_optimal(self, eps: float = 1e-8) -> bool:
        """Optimal status and primal, dual, gap and complementarity all ``<= eps``."""
        return (
            self.status == "optimal"
            and self.primal_residual <= eps
            and self.dual_residual <= eps
            and self.duality_gap <= eps
            and self.complementarity <= eps
        )

    @classmethod
    def _fast(cls, x, lam, active, status, iterations, primal, dual, gap, comp, backend):
        """Construct without the frozen-dataclass ``__init__`` (hot path, ~1 us saved).

        Equivalent to ``cls(x, lam, active, status, ...)``; used by the solvers
        whose output is already validated.
        """
        obj = object.__new__(cls)
        d = obj.__dict__
        d["x"] = x
        d["lam"] = lam
        d["active"] = active
        d["status"] = status
        d["iterations"] = iterations
        d["primal_residual"] = primal
        d["dual_residual"] = dual
        d["duality_gap"] = gap
        d["complementarity"] = comp
        d["backend"] = backend
        return obj


def _solution_from_residuals(problem_arrays, x, lam, active, status, iterations, backend):
    """Build a :class:`QPSolution` and compute its residuals in numpy (backends)."""
    H, f, A, b = problem_arrays
    primal, dual, comp = kkt_residuals(H, f, A, b, x, lam)
    gap = duality_gap(H, f, b, x, lam)
    return QPSolution(
        x=x,
        lam=lam,
        active=np.asarray(active, dtype=np.int64),
        status=status,
        iterations=int(iterations),
        primal_residual=primal,
        dual_residual=dual,
        duality_gap=gap,
        complementarity=comp,
        backend=backend,
    )


def _float_array(name, value):
    """``value`` as a C-contiguous float64 array of its own shape (0-d stays 0-d); ``ValueError`` naming it."""
    if value is None:
        raise ValueError(f"{name} is missing (got None)")
    try:
        return np.asarray(value, dtype=np.float64, order="C")
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of numbers ({exc})") from None


def check_qp_data(n, f, A, b):
    """Validate and convert ``(f, A, b)`` of an ``n``-variable QP to contiguous float64 arrays.

    ``A`` may be empty (``m = 0``); raises :class:`ValueError` naming the wrong shape.
    """
    f, A, b = (_float_array(name, v) for name, v in (("f", f), ("A", A), ("b", b)))
    if f.shape != (n,):
        raise ValueError(f"f must have shape ({n},), got {f.shape}")
    if A.ndim != 2 or A.shape[1] != n:
        if A.size == 0 and b.size == 0:
            A = np.zeros((0, n))
        else:
            raise ValueError(f"A must have shape (m, {n}), got {A.shape}")
    if b.shape != (A.shape[0],):
        raise ValueError(f"b must have shape ({A.shape[0]},), got {b.shape}")
    return f, A, b
