r"""flexsat's own active-set QP solver with warm start (docs/model.md §5).

Problem and sign convention: :mod:`flexsat.qp.problem`,
``min 1/2 x'Hx + f'x  s.t.  A x <= b``, ``H = L L' > 0``, multipliers
``lam >= 0`` with ``H x + f + A' lam = 0``.

Algorithm
---------
The solver is the primal active-set method of Nocedal & Wright, *Numerical
Optimization*, 2nd ed., Alg. 16.3, with the corrections of docs/model.md §5. When the
warm start gives no feasible point, a dual Goldfarb–Idnani phase provides the
feasible start first.

*Fixed data.* ``H`` is constant for a given horizon (docs/model.md §4.3). The solver
factors it once, ``H = L L'``, and stores ``L^{-1}`` and ``L^{-T}`` explicitly,
so that ``H^{-1} g`` is two mat-vecs.

*Working-set factorisation.* For the working set ``W`` (``q <= n`` linearly
independent rows) the solver keeps the thin QR factorisation of the
transformed rows ``V = L^{-1} A_W' = Q R``. ``Q`` is ``n x q`` with orthonormal
columns and ``R`` is ``q x q`` upper triangular (stored as ``R'`` row-wise, with
``1/diag(R)`` cached). Adding a row costs one triangular mat-vec plus one
Gram–Schmidt step, with a second pass only when ``||w|| < 0.1 ||v||``:
``O(n^2 + 2qn)``. Removing one is a sequence of Givens rotations on ``R`` and on
the rows of ``Q'``: ``O((q-k)(q+n))``. Nothing is refactored during the
iterations. With ``u = -H^{-1} f`` the unconstrained minimiser and
``c_W = A_W u - b_W``, the minimiser on ``W`` is

.. math::

    \lambda_W = R^{-1} R^{-T} c_W, \qquad x_W = u - L^{-T} Q (R^{-T} c_W),

i.e. the textbook ``lambda = -(A_W H^{-1} A_W')^{-1}(...)``, evaluated over the
working set only and stably. The rank check of an addition is
``||(I - Q Q') L^{-1} a_j|| <= tol_rank ||L^{-1} a_j||``: such rows are linearly
dependent on ``W`` and are not added.

*Start (docs/model.md §5 step 0).* Given the warm start ``(x0, W0)``, either part
optional, the rows of ``W0`` are first factored: valid indices, duplicates
skipped, in the given order, each passing the rank check. Then:

a. If the minimiser ``x_W0`` on those rows is feasible, the primal method starts
   at ``(x_W0, W0)``. An exact warm start costs one iteration.
b. Otherwise, if ``x0`` is feasible and every row of ``W0`` is active at it
   (``W0`` may be empty), the primal method starts at ``(x0, W0)``: the textbook
   primal warm start.
c. Otherwise (no ``x0``, ``x0`` infeasible, or ``x0`` inconsistent with ``W0``,
   as with the receding-horizon shift whose right-hand sides move) the
   **dual Goldfarb–Idnani phase** (Goldfarb & Idnani 1983, Math. Prog. 27)
   starts from ``W0``. Rows with ``lambda < 0`` are removed one at a time (most
   negative first) until ``(x_W, lambda_W)`` is dual feasible. Then the most
   violated row is added with the usual primal–dual step; partial steps remove
   the blocking row. The phase ends at a primal-feasible point with its working
   set, which is already optimal, or it proves infeasibility. A violated row
   ``a_j`` that is a non-positive combination of the working rows
   (``a_j = sum_k c_k a_k`` with ``c <= 0``) admits no feasible point, so the
   status ``"infeasible"`` comes back immediately, never a loop.

Safeguard: if ``W0`` has rows with negative multipliers but the unconstrained
minimiser is feasible, that minimiser is returned (one mat-vec). A stale
working set then costs nothing when the true one is empty.

*Primal loop* (Alg. 16.3; after (c) it only verifies the KKT conditions, in one
pass). One pass computes ``(x_W, lambda_W)``, ``p = x_W - x`` and the ratio test
``alpha = min(1, min_{i not in W, a_i'p > 0} (b_i - a_i'x)/(a_i'p))``. A row
blocks only if the full step would violate it by more than ``0.1 tol_i``. A
blocked step adds the blocking row (lowest index on ties). A full step goes to
``x_W``: if ``min lambda_W >= -tol_opt`` the KKT conditions hold; otherwise the
single most negative multiplier's row is removed (lowest row index on ties).

*Refinement.* At an optimal exit with ``W`` non-empty, one step of iterative
refinement on the working-set KKT system removes the cancellation in ``x_W``
when ``||u|| >> ||x||``. It uses residuals computed in the original variables.

*Tolerances.* Row ``i`` counts as satisfied when
``a_i'x - b_i <= tol_i = tol_feas min(1, ||a_i||) max(1, |b_i|)``. This bound is
absolute for unit rows, a distance for short rows (the Lyapunov row of docs/model.md
§4.5 shrinks near the origin), and relative for large ``|b_i|``. A multiplier
counts as negative when ``lam_i ||a_i|| < -tol_opt``. The defaults are
``tol_feas = tol_opt = 1e-12``, tighter than the spec pseudo-code's 1e-9: with
1e-9 the MPC QPs agree with DAQP only to ~1e-7 in ``x``.

*Known sparsity.* A caller that knows which columns each row can touch passes
them as row supports (``solve(..., row_support=...)``: column ranges
``[lo_i, hi_i)``). Every pass over a row (norms, slacks, ``A p``, ``L^{-1} a_j``,
``a_j'u``, the residuals) then runs over its range only, and the column-form
``A'`` mat-vec is used only when the ranges cover more than 5/8 of ``A``. The
condensed MPC rows are block-triangular (the box rows of move ``i`` touch moves
``0..i``, a rate row one move, the Lyapunov row the first), so about 30 % of
``A`` is read at ``N_u = 10``; measured on the S2 closed-loop QPs
(``python -m benchmarks.run --only qp``): median solve 17 % faster at
``N = 10`` and 32 % at ``N = 20`` than with dense rows, with the same
iterations and solutions to 1e-12. (Skipping the zeros changes rounding: on
degenerate sets, such as the redundant rows of a 4-wheel pyramid, a tie can
then break the other way and cost an iteration more or less; ``x`` agrees to
1e-15.)

*Iterations* are counted as passes: one per working-set change (an addition or
a removal, in either phase) plus the final verifying pass. ``max_iter``
defaults to ``10 (n + m)`` (docs/model.md §5); on reaching it the status is
``"max_iterations"``.

*Memory safety.* The working set holds at most ``n`` rows (the arrays ``Q'``, ``R'``,
``W`` have ``n`` rows): every addition requires ``q < n`` and a passed rank check; in the
dual phase a violated row met with ``q = n`` is dependent on ``W`` by definition (pure
dual step or infeasibility), and ``_append`` refuses a full set (no write). The rank
check is only as good as the orthonormality of ``Q``: one Gram–Schmidt pass returns
``Q'w = (I - Q'Q) Q'v``, so the orthogonality loss of the old columns enters the new one
amplified by ``||v|| / ||w||`` and compounds over long runs of additions (a warm start
of 86 rows of the hybrid MPC's QP lost it completely; rows dependent to 1e-15 then
passed the test at 6e-6, and the working set outgrew its arrays). A second pass is
therefore made whenever the first leaves ``||Q'w|| > 1e-13 ||w||`` (measured, one
extra ``Q'w`` product), besides the ``||w|| < 0.1 ||v||`` rule; the loss then only adds up.

*Certified verdicts.* ``"optimal"`` is returned only after a KKT check relative to the
data (``tol_kkt``, default 1e-9), with the row scale ``r_i = 1 + |b_i| + ||a_i|| ||x||``:
primal ``a_i'x - b_i <= tol r_i``; dual ``lam >= 0``; complementarity ``|a_i'x - b_i|
<= tol r_i`` on the rows with ``lam_i > 0``; stationarity ``||H x + f + A'lam||_inf <=
tol (1 + ||f||_inf + ||H||_inf ||x||_inf + sum_i lam_i ||a_i||)``. ``"infeasible"``
comes with a Farkas certificate, returned in ``lam``: ``y >= 0`` (1 at the violated row
``j``, ``-c`` on the rows of ``W`` with ``a_j = sum c_k a_k``, ``c <= 0``), checked as
``b'y < -tol sum_i y_i max(1, |b_i|)`` and ``2 ||A'y|| X <= -b'y`` with ``X = max(1,
||x||, ||u||)``: no ``x`` with ``||x|| <= 2X`` is feasible (``y'(Ax - b) = (A'y)'x -
b'y > 0``). A verdict that fails its check is returned as ``"inaccurate"`` (status 3).
Because both verdicts are proofs, a warm start cannot change them; a warm-started
solve ending ``"max_iterations"`` or ``"inaccurate"`` is solved again cold, and a
verdict still ``"inaccurate"`` gets one refinement pass started from its own point and
working set (:meth:`ActiveSetSolver.solve`; a compiled caller of
:func:`active_set_kernel` does the same). On the seeded 10,000-problem bank
(``tests/qp_fuzz.py``) warm and cold starts then agree on every status.

Compiled interface
------------------
:func:`active_set_kernel` is the numba kernel (``@njit(cache=True)``, no
allocation inside). Another compiled kernel can call it directly with
``Hdata`` from :func:`factor_hessian` (stacked) and work arrays from
:func:`make_workspace`. :class:`ActiveSetSolver` is the thin Python wrapper
behind ``make_solver("active_set", H)``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.linalg import solve_triangular

from flexsat.jit import HELPER, KERNEL, by_reference
from flexsat.qp.problem import QPSolution, WarmStart, _as_matrix, check_qp_data

__all__ = [
    "ActiveSetSolver",
    "active_set_kernel",
    "certified_solve",
    "compile_certified_solve",
    "factor_hessian",
    "stack_hessian",
    "make_workspace",
    "workspace_sizes",
    "INFO_SIZE",
    "STATUS_CODES",
]

_FASTMATH = {"reassoc", "contract", "nsz"}
# default tolerance of the certificates of "optimal" and "infeasible" (params[3])
_TOL_KKT = 1e-9
# largest ||Q'w|| / ||w|| accepted from one Gram-Schmidt pass before a second one (_project)
_ORTH_TOL = 1e-13
# The helpers below are called only from the kernel: no CPython wrapper (about 10 % of the QP's
# compile time; benchmarks/compile_profile.py). Integer and boolean arguments that the kernel would
# pass as constants are spelt np.int64(...) / np.bool_(...): a literal argument makes numba compile
# the helper once more for ``Literal[int](0)`` beside ``int64`` (nine such duplicates before).
_HELPER = HELPER
# after this many iteration mat-vecs A p in row form, build A' once (column-form
# mat-vecs are ~1.6x faster at n = 30, the transpose costs ~3 of them)
_MV_ROWS = 4

#: Status codes written by the kernel into ``info[0]``.
STATUS_CODES = {0: "optimal", 1: "infeasible", 2: "max_iterations", 3: "inaccurate"}
_STATUS_NAMES = ("optimal", "infeasible", "max_iterations", "inaccurate")

#: Length of the kernel's ``info`` output:
#: ``[status, iterations, n_active, primal, dual, complementarity, gap, phase, input_flags]``
#: (``phase``: 0 primal start, cases a/b; 1 dual phase, case c; ``input_flags``
#: see :func:`active_set_kernel`).
INFO_SIZE = 9


def workspace_sizes(n, m):
    """Shapes of the kernel's work arrays ``(fw, fm, iw)`` for ``n`` variables, ``m`` rows."""
    return (15 * n + 4 * m,), (3 * n, max(n, m)), (n + 3 * m,)


def make_workspace(n, m):
    """Allocate the kernel's work arrays ``(fw, fm, iw)`` for ``n`` variables and up to ``m`` rows.

    ``fw`` holds vectors, ``fm`` the matrices ``Q'``, ``R'`` and ``A'`` (rows
    ``0:n``, ``n:2n``, ``2n:3n``), ``iw`` the working set and membership flags.
    Arrays sized for the largest ``m`` serve every smaller one.
    """
    a, bb, c = workspace_sizes(n, m)
    return np.zeros(a), np.zeros(bb), np.zeros(c, dtype=np.int64)


def factor_hessian(H):
    """Cholesky factor data ``(H, Linv, LinvT)`` of an SPD Hessian, ``H = L L'``.

    ``np.stack([H, Linv, LinvT])`` is the ``Hdata`` argument of
    :func:`active_set_kernel` (see :func:`stack_hessian`).

    Raises
    ------
    ValueError
        If ``H`` is not square, not symmetric or not positive definite.
    """
    H = _as_matrix("H", H)
    n = H.shape[0]
    if H.shape != (n, n):
        raise ValueError(f"H must be square, got shape {H.shape}")
    scale = max(1.0, float(np.abs(H).max(initial=0.0)))
    if not np.allclose(H, H.T, rtol=1e-10, atol=1e-12 * scale):
        raise ValueError("H must be symmetric")
    H = np.ascontiguousarray(0.5 * (H + H.T))
    try:
        L = np.linalg.cholesky(H)
    except np.linalg.LinAlgError as exc:
        raise ValueError("H must be positive definite") from exc
    Linv = solve_triangular(L, np.eye(n), lower=True)
    Linv = np.ascontiguousarray(np.tril(Linv))
    LinvT = np.ascontiguousarray(Linv.T)
    return H, Linv, LinvT


def stack_hessian(H):
    """``Hdata = [H, L^{-1}, L^{-T}]`` (shape ``(3, n, n)``) for :func:`active_set_kernel`."""
    return np.ascontiguousarray(np.stack(factor_hessian(H)))


# --------------------------------------------------------------------------
# small compiled helpers (no allocation). Mat-vecs are written in "axpy" form
# over contiguous rows (no per-row horizontal reductions), which is what makes
# them fast at n = 30.
# --------------------------------------------------------------------------


@njit(**_HELPER)
def _all_finite(v, k):
    """``True`` iff ``v[:k]`` is finite.

    Compiled without fast-math flags on purpose: inside a fast-math function LLVM folds an
    ``isfinite`` test of a value it computed itself (measured: a row of ``A`` holding ``inf``
    passed), so the kernel's finiteness checks go through memory and this function.
    """
    for i in range(k):
        if not math.isfinite(v[i]):
            return False
    return True


@njit(**_HELPER, fastmath=_FASTMATH)
def _row_combination(M, a, out, n):
    """``out = M^T a = sum_k a_k M[k, :]`` over full contiguous rows of ``M``.

    With ``M = L^{-T}`` this is ``L^{-1} a`` (rows of ``L^{-T}`` are columns of
    ``L^{-1}``); with ``M = L^{-1}`` it is ``L^{-T} a``. Full-length rows (the
    stored zeros of the triangle included): regular length-``n`` axpys vectorise
    better than the triangular ones at n ~ 30.
    """
    for i in range(n):
        out[i] = 0.0
    for k in range(n):
        ak = a[k]
        if ak != 0.0:
            for i in range(n):
                out[i] += ak * M[k, i]


@njit(**_HELPER, fastmath=_FASTMATH)
def _row_combination_row(M, A, j, lo, hi, out, n):
    """``out = M^T a_j`` for row ``j`` of ``A``, over its support ``lo[j] <= k < hi[j]`` only."""
    for i in range(n):
        out[i] = 0.0
    for k in range(lo[j], hi[j]):
        ak = A[j, k]
        if ak != 0.0:
            for i in range(n):
                out[i] += ak * M[k, i]


@njit(**_HELPER, fastmath=_FASTMATH)
def _dot_row(A, j, lo, hi, x):
    """``a_j' x`` over the support of row ``j``."""
    acc = 0.0
    for k in range(lo[j], hi[j]):
        acc += A[j, k] * x[k]
    return acc


@njit(**_HELPER, fastmath=_FASTMATH)
def _matvec_T(AT, x, out, m, n):
    """``out = A x`` from ``AT = A'`` (``n x m``): length-``m`` axpys, 4 columns at a time."""
    for i in range(m):
        out[i] = 0.0
    k = 0
    while k + 3 < n:
        x0 = x[k]
        x1 = x[k + 1]
        x2 = x[k + 2]
        x3 = x[k + 3]
        for i in range(m):
            out[i] += x0 * AT[k, i] + x1 * AT[k + 1, i] + x2 * AT[k + 2, i] + x3 * AT[k + 3, i]
        k += 4
    while k < n:
        xk = x[k]
        for i in range(m):
            out[i] += xk * AT[k, i]
        k += 1


@njit(**_HELPER, fastmath=_FASTMATH)
def _matvec(A, AT, have_AT, lo, hi, x, out, m, n):
    """``out = A x``: row form from ``A`` over the row supports, or column form from ``AT`` once it exists."""
    if have_AT:
        _matvec_T(AT, x, out, m, n)
    else:
        for i in range(m):
            acc = 0.0
            for k in range(lo[i], hi[i]):
                acc += A[i, k] * x[k]
            out[i] = acc


@njit(**_HELPER, fastmath=_FASTMATH)
def _slack(A, AT, have_AT, lo, hi, b, x, s, tolv, m, n):
    """``s = b - A x``; returns ``max_i (a_i'x - b_i - tolv_i)`` (``<= 0``: feasible; ``-inf`` if ``m == 0``)."""
    _matvec(A, AT, have_AT, lo, hi, x, s, m, n)
    w0 = -np.inf
    w1 = -np.inf
    w2 = -np.inf
    w3 = -np.inf
    i = 0
    while i + 3 < m:
        s0 = b[i] - s[i]
        s1 = b[i + 1] - s[i + 1]
        s2 = b[i + 2] - s[i + 2]
        s3 = b[i + 3] - s[i + 3]
        s[i] = s0
        s[i + 1] = s1
        s[i + 2] = s2
        s[i + 3] = s3
        w0 = max(w0, -s0 - tolv[i])
        w1 = max(w1, -s1 - tolv[i + 1])
        w2 = max(w2, -s2 - tolv[i + 2])
        w3 = max(w3, -s3 - tolv[i + 3])
        i += 4
    while i < m:
        si = b[i] - s[i]
        s[i] = si
        w0 = max(w0, -si - tolv[i])
        i += 1
    return max(max(w0, w1), max(w2, w3))


@njit(**_HELPER, fastmath=_FASTMATH)
def _scales_slack(A, lo, hi, b, x, tol_feas, s, tolv, ainv, m, n):
    """One pass over ``A`` (row supports): per-row tolerance ``tolv_i = tol_feas min(1, ||a_i||) max(1, |b_i|)``,
    ``ainv_i = 1/||a_i||`` and the slack ``s = b - A x``.

    Returns ``(finite, worst)``: ``finite`` is ``False`` if ``A`` has a non-finite entry;
    ``worst = max_i (a_i'x - b_i - tolv_i)`` as :func:`_slack` (``-inf`` if ``m == 0``).
    """
    for i in range(m):
        nn = 0.0
        acc = 0.0
        for k in range(lo[i], hi[i]):
            a = A[i, k]
            nn += a * a
            acc += a * x[k]
        ainv[i] = nn  # squared norm: checked below, then replaced by 1/||a_i||
        s[i] = b[i] - acc
    finite = _all_finite(ainv, m)
    worst = -np.inf
    for i in range(m):
        nrm = math.sqrt(ainv[i])
        t = tol_feas * min(nrm, 1.0) * max(abs(b[i]), 1.0)
        tolv[i] = t
        ainv[i] = 1.0 / max(nrm, 1e-300)
        worst = max(worst, -s[i] - t)
    return finite, worst


@njit(**_HELPER)
def _reject(x, lam, info, flags, m, n):
    """Invalid input: zero outputs, ``info = [2, 0, ..., 0, flags]`` (nothing solved)."""
    if flags & 8 == 0:
        for k in range(n):
            x[k] = 0.0
        for i in range(m):
            lam[i] = 0.0
    info[0] = 2
    for k in range(1, INFO_SIZE - 1):
        info[k] = 0.0
    info[INFO_SIZE - 1] = flags


@njit(**_HELPER)
def _transpose(A, AT, lo, hi, m, n):
    """``AT = A'`` with zeros outside the row supports (built lazily, once iterations need several ``A p``)."""
    for i in range(m):
        for k in range(lo[i]):
            AT[k, i] = 0.0
        for k in range(lo[i], hi[i]):
            AT[k, i] = A[i, k]
        for k in range(hi[i], n):
            AT[k, i] = 0.0


@njit(**_HELPER, fastmath=_FASTMATH)
def _project(QT, nW, v, d, w, y, n):
    """Gram–Schmidt: ``d = Q'v``, ``w = v - Q d`` (re-orthogonalised if needed); returns ``||w||``."""
    vv = 0.0
    for k in range(n):
        w[k] = v[k]
        vv += v[k] * v[k]
    for l in range(nW):
        acc = 0.0
        for k in range(n):
            acc += QT[l, k] * v[k]
        d[l] = acc
    for l in range(nW):
        dl = d[l]
        for k in range(n):
            w[k] -= dl * QT[l, k]
    ww = 0.0
    for k in range(n):
        ww += w[k] * w[k]
    if nW == 0:
        return math.sqrt(ww)
    # y = Q'w: what the first pass left of w along Q
    yy = 0.0
    for l in range(nW):
        acc = 0.0
        for k in range(n):
            acc += QT[l, k] * w[k]
        y[l] = acc
        yy += acc * acc
    if ww < 1e-2 * vv or yy > _ORTH_TOL * _ORTH_TOL * ww:
        # one classical re-orthogonalisation pass ("twice is enough", Giraud et al. 2005) when
        # ||w|| < 0.1 ||v|| or when the first pass left ||Q'w|| > _ORTH_TOL ||w||. The second test
        # is what keeps Q orthonormal: a single pass returns Q'w = (I - Q'Q) Q'v, so the loss of
        # orthogonality ||I - Q'Q|| of the old columns enters the new column amplified by
        # ||v|| / ||w|| (up to 10), and over a long run of additions it grows geometrically
        # (measured: 1e-8 at 38 rows, 1 at 72 on a warm start of 86 rows). Every column then
        # has |Q'q| <= _ORTH_TOL, so the loss only adds up, and the rank test
        # ||(I - QQ')v|| <= tol_rank ||v|| measures the distance of v from the span of W.
        for l in range(nW):
            yl = y[l]
            d[l] += yl
            for k in range(n):
                w[k] -= yl * QT[l, k]
        ww = 0.0
        for k in range(n):
            ww += w[k] * w[k]
    return math.sqrt(ww)


@njit(**_HELPER)
def _append(QT, RT, dinv, W, inW, cW, lamW, nW, j, d, w, rho, cj, lamj, n):
    """Append row ``j`` (projection ``d``, residual ``w``, ``rho = ||w||``) to the factorisation.

    ``RT`` holds ``R'`` row-wise (row ``k`` of ``RT`` is column ``k`` of ``R``) and
    ``dinv`` the reciprocals of ``diag(R)``.

    A full working set (``nW >= n``: ``W`` spans ``R^n``, so no row is independent of it)
    is left as it is and ``nW`` returned unchanged: the callers test ``nW < n`` before they
    append, and this guard makes a write past the ``n``-row arrays impossible even if one
    did not (the kernel then ends on its iteration cap, a defined status).
    """
    if nW >= n:
        return nW
    for l in range(nW):
        RT[nW, l] = d[l]
    RT[nW, nW] = rho
    dinv[nW] = 1.0 / rho
    inv = 1.0 / rho
    for k in range(n):
        QT[nW, k] = w[k] * inv
    W[nW] = j
    inW[j] = 1
    cW[nW] = cj
    lamW[nW] = lamj
    return nW + 1


@njit(**_HELPER, fastmath=_FASTMATH)
def _remove(QT, RT, dinv, W, inW, cW, lamW, nW, pos, n):
    """Remove working-set slot ``pos``: delete column ``pos`` of ``R`` and restore
    triangularity with Givens rotations, applied to the rows of ``Q'`` as well."""
    inW[W[pos]] = 0
    for col in range(pos, nW - 1):
        for row in range(col + 2):
            RT[col, row] = RT[col + 1, row]
        W[col] = W[col + 1]
        cW[col] = cW[col + 1]
        lamW[col] = lamW[col + 1]
    # R is upper Hessenberg in columns pos..nW-2: eliminate R[i+1, i] = RT[i, i+1]
    for i in range(pos, nW - 1):
        a = RT[i, i]
        bb = RT[i, i + 1]
        r = math.sqrt(a * a + bb * bb)
        if r == 0.0:
            continue
        rinv = 1.0 / r
        c = a * rinv
        sn = bb * rinv
        RT[i, i] = r
        RT[i, i + 1] = 0.0
        for col in range(i + 1, nW - 1):
            t1 = RT[col, i]
            t2 = RT[col, i + 1]
            RT[col, i] = c * t1 + sn * t2
            RT[col, i + 1] = -sn * t1 + c * t2
        for k in range(n):
            q1 = QT[i, k]
            q2 = QT[i + 1, k]
            QT[i, k] = c * q1 + sn * q2
            QT[i + 1, k] = -sn * q1 + c * q2
    for k in range(pos, nW - 1):
        dinv[k] = 1.0 / RT[k, k]
    return nW - 1


@njit(**_HELPER, fastmath=_FASTMATH)
def _solve_R(RT, dinv, nW, rhs, out, t):
    """``out = R^{-1} rhs`` by column-oriented back substitution (``t``: scratch)."""
    for k in range(nW):
        t[k] = rhs[k]
    for k in range(nW - 1, -1, -1):
        ok = t[k] * dinv[k]
        out[k] = ok
        for l in range(k):
            t[l] -= RT[k, l] * ok


@njit(**_HELPER, fastmath=_FASTMATH)
def _eqp(QT, RT, dinv, cW, nW, u, Linv, e, lamW, y, xW, t, n):
    """Minimiser on the working set: ``e = R^-T c_W``, ``lam_W = R^-1 e``, ``x_W = u - L^-T Q e``."""
    for k in range(nW):
        acc = cW[k]
        for l in range(k):
            acc -= RT[k, l] * e[l]
        e[k] = acc * dinv[k]
    _solve_R(RT, dinv, nW, e, lamW, t)
    for k in range(n):
        y[k] = 0.0
    for l in range(nW):
        el = e[l]
        for k in range(n):
            y[k] += el * QT[l, k]
    _row_combination(Linv, y, xW, n)
    for k in range(n):
        xW[k] = u[k] - xW[k]


@njit(**_HELPER)
def _argmin_lam(lamW, W, nW, ainv):
    """Slot of the most negative scaled multiplier ``lam_k ||a_k||``; exact ties go to the lowest row index.

    Returns ``(slot, scaled value)``; the scaling makes the test invariant to row
    scaling (``lam_k ||a_k||`` is what dropping row ``k`` adds to the dual residual).
    """
    best = 0
    bval = lamW[0] / ainv[W[0]]
    for k in range(1, nW):
        val = lamW[k] / ainv[W[k]]
        if val < bval or (val == bval and W[k] < W[best]):
            best = k
            bval = val
    return best, bval


@njit(**_HELPER, fastmath=_FASTMATH)
def _dot(a, b, n):
    acc = 0.0
    for k in range(n):
        acc += a[k] * b[k]
    return acc


@njit(**_HELPER)
def _row_scale(b, ainv, i, xn):
    """Rounding scale of row ``i`` at a point of norm ``xn``: ``1 + |b_i| + ||a_i|| ||x||``."""
    return 1.0 + abs(b[i]) + xn / ainv[i]


@njit(**_HELPER)
def _certify(H, hnorm, b, s, W, nW, lam, ainv, f, x, dual, tol, m, n):
    """KKT certificate of an optimal exit (module docstring, "Certified verdicts").

    ``s = b - A x``, ``dual = ||H x + f + A' lam||_inf``, ``lam >= 0``; ``hnorm = ||H||_inf``
    (computed here if negative).
    Written with ``not (... <= ...)`` so that a NaN fails every test.
    """
    xn = 0.0
    for k in range(n):
        xn += x[k] * x[k]
    xn = math.sqrt(xn)
    for i in range(m):  # primal feasibility
        if not (-s[i] <= tol * _row_scale(b, ainv, i, xn)):
            return False
    fmax = 0.0
    xmax = 0.0
    for k in range(n):
        fmax = max(fmax, abs(f[k]))
        xmax = max(xmax, abs(x[k]))
    if hnorm < 0.0:
        hnorm = 0.0
        for k in range(n):
            acc = 0.0
            for i in range(n):
                acc += abs(H[k, i])
            hnorm = max(hnorm, acc)
    scale = 1.0 + fmax + hnorm * xmax
    for l in range(nW):
        j = W[l]
        lj = lam[j]
        if not (lj >= 0.0):  # dual feasibility
            return False
        if lj > 0.0:
            scale += lj / ainv[j]
            if not (abs(s[j]) <= tol * _row_scale(b, ainv, j, xn)):  # complementarity
                return False
    return dual <= tol * scale  # stationarity


@njit(**_HELPER)
def _farkas(A, lo, hi, b, W, nW, c, j, x, u, ainv, tol, z, n):
    """Check the infeasibility certificate ``y = e_j + sum_k c_k e_{W_k}`` (``c >= 0``).

    ``y >= 0`` and ``y'(A x - b) = z'x - b'y`` with ``z = A'y``: if ``b'y < 0`` and
    ``2 ||z|| X <= -b'y`` with ``X = max(1, ||x||, ||u||)``, no ``x`` with
    ``||x|| <= 2 X`` satisfies ``A x <= b``; ``b'y`` must also be below
    ``-tol sum_i y_i max(1, |b_i|)`` (beyond the rounding of ``b``).
    (Module docstring, "Certified verdicts".) ``z``: scratch of length ``n``.
    """
    if j < 0:
        return False
    for k in range(n):
        z[k] = 0.0
    for k in range(lo[j], hi[j]):
        z[k] += A[j, k]
    by = b[j]
    sb = max(1.0, abs(b[j]))
    for l in range(nW):
        cl = c[l]
        if not (cl >= 0.0):
            return False
        i = W[l]
        for k in range(lo[i], hi[i]):
            z[k] += cl * A[i, k]
        by += cl * b[i]
        sb += cl * max(1.0, abs(b[i]))
    zn = 0.0
    xn = 0.0
    un = 0.0
    for k in range(n):
        zn += z[k] * z[k]
        xn += x[k] * x[k]
        un += u[k] * u[k]
    X = max(1.0, math.sqrt(max(xn, un)))
    return by < -tol * sb and 2.0 * math.sqrt(zn) * X <= -by


# --------------------------------------------------------------------------
# the kernel
# --------------------------------------------------------------------------


@njit(**_HELPER, fastmath=_FASTMATH)
def _factor_rows(A, lo, hi, b, u, LinvT, QT, RT, dinv, W, inW, cW, lamW, nW, W0, v, d, w, y, tol_rank, m, n):
    """Add the rows of ``W0`` (valid, not yet in ``W``, independent; in the given order)."""
    for idx in range(W0.shape[0]):
        j = W0[idx]
        if j < 0 or j >= m or inW[j] != 0:
            continue
        if nW >= n:
            break
        _row_combination_row(LinvT, A, j, lo, hi, v, n)
        vn = math.sqrt(_dot(v, v, n))
        rho = _project(QT, nW, v, d, w, y, n)
        if rho <= tol_rank * vn or rho == 0.0:
            continue
        nW = _append(QT, RT, dinv, W, inW, cW, lamW, nW, j, d, w, rho, _dot_row(A, j, lo, hi, u) - b[j], 0.0, n)
    return nW


#: The kernel's one compiled signature (:func:`compile_certified_solve`). Fixing it (instead of compiling per
#: argument type) makes a call with anything else (a list, float32, a strided or read-only view) raise ``TypeError``
#: in the dispatcher, which :meth:`ActiveSetSolver.solve` catches to convert and retry; the hot path
#: then needs no Python-side checks at all.
KERNEL_SIGNATURE = (
    "void(float64[:, :, ::1], float64[::1], float64[:, ::1], float64[::1], int64[:, ::1], float64[::1], boolean,"
    " int64[::1], float64[::1], int64, float64[::1], float64[::1], int64[::1], float64[::1], float64[::1],"
    " float64[:, ::1], int64[::1])"
)


@by_reference
@njit(**KERNEL, fastmath=_FASTMATH)
def active_set_kernel(Hdata, f, A, b, rs, x0, use_x0, W0, params, max_iter, x, lam, active, info, fw, fm, iw):
    """Solve ``min 1/2 x'Hx + f'x  s.t.  A x <= b`` (module docstring; docs/model.md §5).

    Compiled entry point: callable from other numba kernels; it allocates nothing. "optimal" and
    "infeasible" come with checked certificates (module docstring, "Certified verdicts"), which do
    not depend on the start. A caller that passed a warm start and gets status 2 or 3
    ("max_iterations", "inaccurate") calls again cold (``use_x0 = False``, empty ``W0``), as
    :meth:`ActiveSetSolver.solve` does, so that a warm start never changes the verdict. (The
    re-solve is not inside the kernel: a second compiled unit around it cost about 4 s of compile.)

    Parameters
    ----------
    Hdata : (3, n, n) float64, C-contiguous
        ``[H, L^{-1}, L^{-T}]`` with ``H = L L'``, from :func:`stack_hessian`.
    f : (n,) float64
    A : (m, n) float64, C-contiguous
    b : (m,) float64
    rs : (m, 2) or (0, 2) int64, C-contiguous
        Row supports: row ``i`` of ``A`` is read only in columns ``rs[i, 0] <= k < rs[i, 1]``,
        the entries outside are taken as zero (structure the caller knows, e.g. the
        block-triangular MPC rows; flexsat.control.lmpc.ConstraintLayout.row_support).
        ``(0, 2)``: every row is full, ``[0, n)``.
    x0 : (n,) float64
        Warm-start point; read only if ``use_x0``.
    use_x0 : bool
    W0 : (k,) int64
        Warm working set (row indices ``0 <= i < m``; repeated entries are
        skipped, linearly dependent rows dropped).
    params : (3,), (4,) or (5,) float64
        ``[tol_feas, tol_opt, tol_rank, tol_kkt, ||H||_inf]`` (module docstring,
        "Tolerances" and "Certified verdicts"; the rank-check tolerance is relative;
        ``tol_kkt`` defaults to ``1e-9``, ``||H||_inf`` is computed when missing).
    max_iter : int
        Iteration cap (passes).
    x : (n,) float64, out
        Solution (last iterate if not optimal).
    lam : (m,) float64, out
        Multipliers, ``lam >= 0``, ``H x + f + A'lam = 0``; after "infeasible" the
        certificate ``y >= 0`` (``A'y = 0``, ``b'y < 0``, ``y_j = 1`` at the violated row).
    active : (n,) int64, out
        ``active[:q]`` is the working set at exit (ascending), ``q = info[2]``.
    info : (INFO_SIZE,) float64, out
        ``[status, iterations, q, primal, dual, complementarity, gap, phase,
        input_flags]``; status codes :data:`STATUS_CODES`; phase 0 = primal
        start, 1 = dual phase used; ``input_flags`` (nothing solved if non-zero):
        1 non-finite ``f``, ``A`` (in the supports) or ``b``, 2 non-finite ``x0``,
        4 ``W0`` index out of range, 8 inconsistent shapes (``A`` not ``(m, n)``,
        ``x0`` not ``(n,)`` with ``use_x0``, ``Hdata`` not ``(3, n, n)``, ``rs`` not
        ``(m, 2)`` or ``(0, 2)`` or a support outside ``0 <= lo <= hi <= n``, outputs
        or work arrays too small; then only ``info`` is written).
    fw, fm, iw : work arrays from :func:`make_workspace` (for ``>= m`` rows)
    """
    n = f.shape[0]
    m = b.shape[0]
    if (
        Hdata.shape[0] != 3 or Hdata.shape[1] != n or Hdata.shape[2] != n or A.shape[0] != m or A.shape[1] != n
        or (use_x0 and x0.shape[0] != n) or x.shape[0] < n or lam.shape[0] < m or active.shape[0] < n
        or info.shape[0] < INFO_SIZE or params.shape[0] < 3 or fw.shape[0] < 15 * n + 4 * m
        or fm.shape[0] < 3 * n or fm.shape[1] < max(n, m) or iw.shape[0] < n + 3 * m
        or rs.shape[1] != 2 or (rs.shape[0] != m and rs.shape[0] != 0)
    ):
        if info.shape[0] >= INFO_SIZE:
            _reject(x, lam, info, np.int64(8), m, n)
        return
    H = Hdata[0]
    Linv = Hdata[1]
    LinvT = Hdata[2]
    tol_feas = params[0]
    tol_opt = params[1]
    tol_rank = params[2]
    tol_kkt = params[3] if params.shape[0] > 3 else _TOL_KKT
    hnorm = params[4] if params.shape[0] > 4 else -1.0  # ||H||_inf if the caller has it
    # work-array views
    u = fw[0:n]
    yu = fw[n : 2 * n]
    p = fw[2 * n : 3 * n]
    v = fw[3 * n : 4 * n]
    w = fw[4 * n : 5 * n]
    d = fw[5 * n : 6 * n]
    e = fw[6 * n : 7 * n]
    xW = fw[7 * n : 8 * n]
    cW = fw[8 * n : 9 * n]
    lamW = fw[9 * n : 10 * n]
    rdir = fw[10 * n : 11 * n]
    y = fw[11 * n : 12 * n]
    hx = fw[12 * n : 13 * n]
    tq = fw[13 * n : 14 * n]
    dinv = fw[14 * n : 15 * n]
    o = 15 * n
    s = fw[o : o + m]
    Ap = fw[o + m : o + 2 * m]
    tolv = fw[o + 2 * m : o + 3 * m]
    ainv = fw[o + 3 * m : o + 4 * m]
    QT = fm[0:n]
    RT = fm[n : 2 * n]
    AT = fm[2 * n : 3 * n]
    W = iw[0:n]
    inW = iw[n : n + m]
    lo = iw[n + m : n + 2 * m]
    hi = iw[n + 2 * m : n + 3 * m]
    for i in range(m):
        inW[i] = 0
    nnz = 0
    if rs.shape[0] == 0:
        for i in range(m):
            lo[i] = 0
            hi[i] = n
        nnz = m * n
    else:
        for i in range(m):
            a0 = rs[i, 0]
            a1 = rs[i, 1]
            if a0 < 0 or a1 < a0 or a1 > n:
                _reject(x, lam, info, np.int64(8), m, n)
                return
            lo[i] = a0
            hi[i] = a1
            nnz += a1 - a0
    # A' (column-form mat-vecs, ~1.6x faster per entry at n ~ 30) pays only for dense enough rows;
    # below that the row form over the supports does less work
    allow_AT = 8 * nnz > 5 * m * n

    # input checks (reported in info[8]; the Python wrapper raises ValueError)
    flags = 0
    if not (_all_finite(f, n) and _all_finite(b, m)):
        flags |= 1
    if use_x0 and not _all_finite(x0, n):
        flags |= 2
    for idx in range(W0.shape[0]):
        if W0[idx] < 0 or W0[idx] >= m:
            flags |= 4
    if flags != 0:
        _reject(x, lam, info, flags, m, n)
        return

    # unconstrained minimiser u = -H^-1 f = -L^-T L^-1 f, both products from L^-1 alone (row dot
    # products, then a row combination): one n x n matrix read instead of two
    for i in range(n):
        acc = 0.0
        for k in range(n):
            acc += Linv[i, k] * f[k]
        yu[i] = acc
    _row_combination(Linv, yu, u, n)
    for k in range(n):
        u[k] = -u[k]

    it = 0
    status = -1
    jinf = np.int64(-1)
    # ---------------- start (module docstring, "Start") ----------------
    nW = _factor_rows(A, lo, hi, b, u, LinvT, QT, RT, dinv, W, inW, cW, lamW, np.int64(0), W0, v, d, w, y, tol_rank,
                      m, n)
    _eqp(QT, RT, dinv, cW, nW, u, Linv, e, lamW, y, xW, tq, n)
    have_AT = np.bool_(False)
    n_mv = 0  # iteration mat-vecs done in row form; A' is built after _MV_ROWS of them
    # row scales, A's finiteness check and the slack at x_W0 in one pass over A
    finite, worst = _scales_slack(A, lo, hi, b, xW, tol_feas, s, tolv, ainv, m, n)
    if not finite:
        _reject(x, lam, info, np.int64(1), m, n)
        return
    feasible = worst <= 0.0
    negative = False
    if nW > 0:
        negative = _argmin_lam(lamW, W, nW, ainv)[1] < -tol_opt
    primal_start = False
    # (x_W, lam_W) are the minimiser on the current W: the primal loop's first pass reuses them
    eqp_valid = False
    if feasible:
        # (a) the minimiser on W0 is feasible: primal start at (x_W0, W0)
        primal_start = True
        eqp_valid = True
        for k in range(n):
            x[k] = xW[k]
    if negative and _slack(A, AT, have_AT, lo, hi, b, u, Ap, tolv, m, n) <= 0.0:
        # safeguard: W0 has rows to remove, but the unconstrained minimiser is
        # feasible, hence optimal (one mat-vec, no iteration)
        for k in range(nW):
            inW[W[k]] = 0
        nW = np.int64(0)
        primal_start = True
        eqp_valid = False
        for k in range(n):
            x[k] = u[k]
        for i in range(m):
            s[i] = Ap[i]
    if not primal_start and use_x0 and _slack(A, AT, have_AT, lo, hi, b, x0, Ap, tolv, m, n) <= 0.0:
        # (b) feasible x0 on which every row of W0 is active: primal start at (x0, W0)
        consistent = True
        for k in range(nW):
            if abs(Ap[W[k]]) > tolv[W[k]]:
                consistent = False
                break
        if consistent:
            primal_start = True
            eqp_valid = True
            for k in range(n):
                x[k] = x0[k]
            for i in range(m):
                s[i] = Ap[i]

    if not primal_start:
        # ---------------- (c) dual Goldfarb–Idnani phase ----------------
        # make the warm working set dual feasible (lam_W, x_W from the last _eqp)
        while nW > 0:
            kmin, lmin = _argmin_lam(lamW, W, nW, ainv)
            if lmin >= -tol_opt:
                break
            if it >= max_iter:
                status = 2
                break
            it += 1
            nW = _remove(QT, RT, dinv, W, inW, cW, lamW, nW, kmin, n)
            _eqp(QT, RT, dinv, cW, nW, u, Linv, e, lamW, y, xW, tq, n)
        for k in range(nW):
            if lamW[k] < 0.0:
                lamW[k] = 0.0
        for k in range(n):
            x[k] = xW[k]
        _slack(A, AT, have_AT, lo, hi, b, x, s, tolv, m, n)
        while status < 0:
            # most violated row outside W (lowest index on ties)
            j = np.int64(-1)
            worst = 0.0
            for i in range(m):
                if inW[i] == 0 and -s[i] > tolv[i] and -s[i] > worst:
                    worst = -s[i]
                    j = i
            if j < 0:
                break
            _row_combination_row(LinvT, A, j, lo, hi, v, n)
            vn = math.sqrt(_dot(v, v, n))
            sj = s[j]
            tcand = 0.0
            while True:
                if it >= max_iter:
                    status = 2
                    break
                it += 1
                rho = _project(QT, nW, v, d, w, y, n)
                # dual direction r = -R^-1 d: the multipliers of W move as lam_W + t r
                _solve_R(RT, dinv, nW, d, rdir, tq)
                for k in range(nW):
                    rdir[k] = -rdir[k]
                tdual = np.inf
                kd = np.int64(-1)
                for k in range(nW):
                    if rdir[k] < 0.0:
                        ratio = lamW[k] / (-rdir[k])
                        if ratio < tdual or (ratio == tdual and W[k] < W[kd]):
                            tdual = ratio
                            kd = k
                if nW >= n or rho <= tol_rank * vn or rho == 0.0:
                    # a_j depends on the rows of W (always so once W has n rows): pure dual
                    # step, or infeasibility (a_j = sum c_k a_k with c <= 0 proves A x <= b
                    # empty; the certificate y = (1 at j, -c on W) is checked below)
                    if kd < 0:
                        status = 1
                        jinf = j
                        break
                    for k in range(nW):
                        lamW[k] += tdual * rdir[k]
                    tcand += tdual
                    nW = _remove(QT, RT, dinv, W, inW, cW, lamW, nW, kd, n)
                    continue
                # primal direction -L^-T w, along which a_j'x decreases at rate rho^2
                _row_combination(Linv, w, p, n)
                tfull = -sj / (rho * rho)
                if tfull <= tdual:
                    for k in range(n):
                        x[k] -= tfull * p[k]
                    for k in range(nW):
                        lamW[k] += tfull * rdir[k]
                    tcand += tfull
                    cj = _dot_row(A, j, lo, hi, u) - b[j]
                    nW = _append(QT, RT, dinv, W, inW, cW, lamW, nW, j, d, w, rho, cj, tcand, n)
                    n_mv += 1
                    if allow_AT and n_mv >= _MV_ROWS and not have_AT:
                        _transpose(A, AT, lo, hi, m, n)
                        have_AT = True
                    _slack(A, AT, have_AT, lo, hi, b, x, s, tolv, m, n)
                    break
                for k in range(n):
                    x[k] -= tdual * p[k]
                for k in range(nW):
                    lamW[k] += tdual * rdir[k]
                tcand += tdual
                sj += tdual * rho * rho
                nW = _remove(QT, RT, dinv, W, inW, cW, lamW, nW, kd, n)

    # ---------------- primal active-set loop (N&W Alg. 16.3) ----------------
    n_excl = 0
    while status < 0:
        if it >= max_iter:
            status = 2
            break
        it += 1
        if eqp_valid:
            eqp_valid = False
        else:
            _eqp(QT, RT, dinv, cW, nW, u, Linv, e, lamW, y, xW, tq, n)
        pmax = 0.0
        for k in range(n):
            p[k] = xW[k] - x[k]
            if abs(p[k]) > pmax:
                pmax = abs(p[k])
        alpha = 1.0
        blk = np.int64(-1)
        if pmax > 0.0:
            n_mv += 1
            if allow_AT and n_mv >= _MV_ROWS and not have_AT:
                _transpose(A, AT, lo, hi, m, n)
                have_AT = True
            _matvec(A, AT, have_AT, lo, hi, p, Ap, m, n)
            for i in range(m):
                if inW[i] != 0:
                    continue
                api = Ap[i]
                tau = 0.1 * tolv[i]
                if api > tau and api - s[i] > tau:
                    si = s[i] if s[i] > 0.0 else 0.0
                    ai = si / api
                    if ai < alpha:
                        alpha = ai
                        blk = i
        if blk < 0:
            for k in range(n):
                x[k] = xW[k]
            if pmax > 0.0:
                for i in range(m):
                    s[i] -= Ap[i]
            if nW == 0:
                status = 0
                break
            kmin, lmin = _argmin_lam(lamW, W, nW, ainv)
            if lmin >= -tol_opt:
                status = 0
                break
            nW = _remove(QT, RT, dinv, W, inW, cW, lamW, nW, kmin, n)
            if n_excl > 0:
                # rows excluded as dependent on the old W may block again
                for i in range(m):
                    if inW[i] == 2:
                        inW[i] = 0
                n_excl = 0
        else:
            for k in range(n):
                x[k] += alpha * p[k]
            for i in range(m):
                s[i] -= alpha * Ap[i]
            s[blk] = 0.0
            _row_combination_row(LinvT, A, blk, lo, hi, v, n)
            vn = math.sqrt(_dot(v, v, n))
            rho = _project(QT, nW, v, d, w, y, n)
            if rho <= tol_rank * vn or rho == 0.0 or nW >= n:
                # numerically dependent blocking row (a_j'p > 0 excludes exact
                # dependence): exclude it from later ratio tests
                inW[blk] = 2
                n_excl += 1
                continue
            nW = _append(QT, RT, dinv, W, inW, cW, lamW, nW, blk, d, w, rho, _dot_row(A, blk, lo, hi, u) - b[blk], 0.0, n)

    # ---------------- one step of iterative refinement on the working set ----------------
    # x_W = u - L^-T Q e cancels when ||u|| >> ||x||; correct (x, lam_W) once with
    # the KKT residuals computed in the original variables:
    #   [H A_W'; A_W 0] [dx; dlam] = [-r_d; r_p],  r_d = Hx + f + A_W'lam_W,  r_p = b_W - A_W x
    #   t = R^-T r_p + Q'L^-1 r_d,  dlam = -R^-1 t,  dx = -L^-T (L^-1 r_d - Q t)
    if status == 0 and nW > 0:
        for k in range(nW):
            j = W[k]
            tq[k] = b[j] - _dot_row(A, j, lo, hi, x)
        for i in range(n):
            hx[i] = f[i]
        for k in range(n):
            xk = x[k]
            for i in range(n):
                hx[i] += xk * H[k, i]
        for l in range(nW):
            lj = lamW[l]
            j = W[l]
            for k in range(lo[j], hi[j]):
                hx[k] += lj * A[j, k]
        _row_combination(LinvT, hx, v, n)
        for k in range(nW):  # e = R^-T r_p
            acc = tq[k]
            for l in range(k):
                acc -= RT[k, l] * e[l]
            e[k] = acc * dinv[k]
        for l in range(nW):
            e[l] += _dot(QT[l], v, n)
        _solve_R(RT, dinv, nW, e, rdir, tq)
        for l in range(nW):
            lamW[l] -= rdir[l]
            el = e[l]
            for k in range(n):
                v[k] -= el * QT[l, k]
        _row_combination(Linv, v, p, n)
        for k in range(n):
            x[k] -= p[k]
        _slack(A, AT, have_AT, lo, hi, b, x, s, tolv, m, n)

    # ---------------- outputs and residuals (fresh, from x and lam) ----------------
    for i in range(m):
        lam[i] = 0.0
    if status == 1 and not _farkas(A, lo, hi, b, W, nW, rdir, jinf, x, u, ainv, tol_kkt, p, n):
        status = 3  # the infeasibility certificate does not hold
    if status == 1:
        # the certificate y: 1 at the violated row j, -c >= 0 on the rows that a_j depends on
        lam[jinf] = 1.0
        for k in range(nW):
            lam[W[k]] = rdir[k]
    else:
        for k in range(nW):
            lk = lamW[k]
            lam[W[k]] = lk if lk > 0.0 else 0.0
    for k in range(nW):
        active[k] = W[k]
    for k in range(1, nW):  # ascending (insertion sort, q <= n)
        key = active[k]
        l = k - 1
        while l >= 0 and active[l] > key:
            active[l + 1] = active[l]
            l -= 1
        active[l + 1] = key
    if status != 0:
        # (after an optimal exit s = b - A x is up to date: maintained by the primal
        # loop, recomputed after the refinement)
        _slack(A, AT, have_AT, lo, hi, b, x, s, tolv, m, n)
    primal = 0.0
    for i in range(m):
        if -s[i] > primal:
            primal = -s[i]
    # stationarity H x + f + A_W' lam_W (H symmetric: column form over its rows)
    for i in range(n):
        hx[i] = 0.0
    for k in range(n):
        xk = x[k]
        for i in range(n):
            hx[i] += xk * H[k, i]
    xhx = _dot(x, hx, n)
    for k in range(n):
        y[k] = hx[k] + f[k]
    blam = 0.0
    comp = 0.0
    for l in range(nW):
        j = W[l]
        lj = lam[j]
        if lj != 0.0:
            for k in range(lo[j], hi[j]):
                y[k] += lj * A[j, k]
            blam += lj * b[j]
            c = abs(lj * s[j])
            if c > comp:
                comp = c
    dual = 0.0
    for k in range(n):
        if abs(y[k]) > dual:
            dual = abs(y[k])
    if status == 0 and not _certify(H, hnorm, b, s, W, nW, lam, ainv, f, x, dual, tol_kkt, m, n):
        status = 3
    info[0] = status
    info[1] = it
    info[2] = nW
    info[3] = primal
    info[4] = dual
    info[5] = comp
    info[6] = abs(xhx + _dot(f, x, n) + blam)
    info[7] = 0.0 if primal_start else 1.0
    info[8] = 0.0


# --------------------------------------------------------------------------
# Python wrapper
# --------------------------------------------------------------------------

_EMPTY_INT = np.zeros(0, dtype=np.int64)
_FULL_ROWS = np.zeros((0, 2), dtype=np.int64)  # kernel's "every row is full"
_ND = np.ndarray
_F8 = np.dtype(np.float64)
_I8 = np.dtype(np.int64)


CERTIFIED_SIGNATURE = (
    "int64(float64[:, :, ::1], float64[::1], float64[:, ::1], float64[::1], int64[:, ::1], float64[::1], boolean,"
    " int64[::1], float64[::1], int64, float64[::1], float64[::1], int64[::1], float64[::1], float64[::1],"
    " float64[:, ::1], int64[::1], float64[::1], float64[::1], int64[::1])"
)


@by_reference
@njit(**KERNEL)
def certified_solve(Hdata, f, A, b, rs, x0, use_x0, W0, params, max_iter, x, lam, active, info, fw, fm, iw, x0_none,
                    x_ref, w_ref):
    """The certified solve (module docstring, "Certified verdicts"): the one compiled door to the QP, which
    :meth:`ActiveSetSolver.solve` and the MPC steps (:mod:`flexsat.control.lmpc`) call. The arguments of
    :func:`active_set_kernel` (the workspace ``Hdata, params, fw, fm, iw`` and the outputs ``x, lam, active,
    info``), then ``x0_none`` (n,) zeros (the start of a cold solve) and ``x_ref`` (n,), ``w_ref`` (n,) int64, the
    refinement's scratch. A warm solve that ends uncertified (status 2 or 3) is solved again cold; a status-3
    verdict is refined once from its own point and working set; ``info[1]`` sums the iterations of all.
    Returns the kernel's input flags (``info[8]``; 0: the data were accepted)."""
    n = f.shape[0]
    active_set_kernel(Hdata, f, A, b, rs, x0, use_x0, W0, params, max_iter, x, lam, active, info, fw, fm, iw)
    if info[0] >= 2.0 and info[8] == 0.0 and (use_x0 or W0.shape[0] > 0):
        it_warm = info[1]
        active_set_kernel(Hdata, f, A, b, rs, x0_none, np.bool_(False), W0[:0], params, max_iter, x, lam, active,
                          info, fw, fm, iw)
        info[1] += it_warm
    if info[0] == 3.0 and info[8] == 0.0:
        it_first = info[1]
        q = int(info[2])
        for i in range(n):
            x_ref[i] = x[i]
        for i in range(q):
            w_ref[i] = active[i]
        active_set_kernel(Hdata, f, A, b, rs, x_ref, np.bool_(True), w_ref[:q], params, max_iter, x, lam, active,
                          info, fw, fm, iw)
        info[1] += it_first
    return int(info[8])


def compile_certified_solve() -> None:
    """Compile (or load from the cache) :func:`certified_solve` and :func:`active_set_kernel` for their one
    signature (:data:`CERTIFIED_SIGNATURE`, :data:`KERNEL_SIGNATURE`), then let them compile nothing else: a call
    with other types raises ``TypeError``. Idempotent and cheap once done.

    Done on first use, not at import (:meth:`ActiveSetSolver.solve` calls it; the MPC steps' kernels compile the
    same signature when they are compiled): a process that imports the controllers without solving a QP, such as
    the compile helper of :func:`flexsat.kernels.compile_ahead`, does not compile the QP's kernels, the largest
    share of a cold start."""
    if _DOOR["ready"]:
        return
    from numba.core.sigutils import normalize_signature

    # by the argument types alone, as a calling kernel's compilation asks for them: one cache entry, whichever
    # comes first (numba keys its cache index on the signature as asked)
    for kernel, signature in _DOOR["kernels"]:
        if kernel._can_compile:
            kernel.compile(normalize_signature(signature)[0])
            kernel.disable_compile()
    _DOOR["ready"] = True


#: The dispatchers :func:`compile_certified_solve` compiles (bound here: a caller may wrap the module's names, as the
#: QP benchmark's timing proxy does) and whether it has.
_DOOR = {"kernels": ((active_set_kernel, KERNEL_SIGNATURE), (certified_solve, CERTIFIED_SIGNATURE)), "ready": False}


def _c_float(name, value, n):
    """``value`` as a writeable C-contiguous float64 ``(n,)`` array (slow path of ``solve``)."""
    try:
        arr = np.array(value, dtype=np.float64, order="C")
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of {n} numbers ({exc})") from None
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    return arr


def _c_index(name, value):
    """``value`` as a writeable C-contiguous 1-D int64 array of row indices (slow path of ``solve``).

    Integer entries only (no silent truncation of floats, no boolean masks), at most one dimension.
    """
    arr = np.asarray(value)
    if arr.ndim > 1:
        raise ValueError(f"{name} must be a 1-D sequence of row indices, got shape {arr.shape}")
    if arr.size and not (np.issubdtype(arr.dtype, np.integer) and arr.dtype != np.bool_):
        raise ValueError(f"{name} must hold integer row indices, got dtype {arr.dtype}")
    return np.array(arr.reshape(-1), dtype=np.int64, order="C")


class ActiveSetSolver:
    """flexsat's primal active-set QP solver for a fixed Hessian (docs/model.md §5).

    Parameters
    ----------
    H : (n, n) array_like
        Symmetric positive definite Hessian; factored once here.
    tol_feas : float, default 1e-12
        Feasibility tolerance: row ``i`` counts as satisfied when
        ``a_i'x - b_i <= tol_feas min(1, ||a_i||)`` (absolute for rows of norm
        >= 1, a distance for shorter rows).
    tol_opt : float, default 1e-12
        Optimality tolerance: ``lam_i ||a_i|| >= -tol_opt``.
    tol_rank : float, default 1e-10
        Relative rank-check tolerance for additions to the working set.
    tol_kkt : float, default 1e-9
        Tolerance of the certificates checked before "optimal" and "infeasible"
        are returned (module docstring, "Certified verdicts"); a verdict that fails
        its check comes back as "inaccurate".
    max_iter : int or None
        Iteration cap; default ``10 (n + m)`` per solve (docs/model.md §5).

    Notes
    -----
    The pseudo-code of docs/model.md §5 lists ``tol_feas = tol_opt = 1e-9``; with those the
    MPC QPs of docs/model.md §4 (ill-conditioned along the active face; the Lyapunov row
    becomes short near the origin) agree with DAQP and quadprog only to ~1e-7 in
    ``x``, so the defaults are 1e-12 (scaled per row as above).

    See the module docstring for the algorithm, the feasible-start rule and the
    iteration count. ``solve`` never raises on infeasible data; it raises
    ``ValueError`` on malformed input (shapes, warm-start indices out of range).
    """

    name = "active_set"

    def __init__(self, H, *, tol_feas=1e-12, tol_opt=1e-12, tol_rank=1e-10, tol_kkt=_TOL_KKT, max_iter=None):
        self.H, Linv, LinvT = factor_hessian(H)
        self.n = self.H.shape[0]
        self._Linv = Linv
        self._LinvT = LinvT
        self._Hdata = np.ascontiguousarray(np.stack([self.H, Linv, LinvT]))
        for name, val in (("tol_feas", tol_feas), ("tol_opt", tol_opt), ("tol_rank", tol_rank), ("tol_kkt", tol_kkt)):
            if not (val > 0.0 and math.isfinite(val)):
                raise ValueError(f"{name} must be a positive finite number, got {val!r}")
        if max_iter is not None and int(max_iter) < 1:
            raise ValueError(f"max_iter must be >= 1, got {max_iter!r}")
        self.tol_feas = float(tol_feas)
        self.tol_opt = float(tol_opt)
        self.tol_rank = float(tol_rank)
        self.tol_kkt = float(tol_kkt)
        self.max_iter = None if max_iter is None else int(max_iter)
        hnorm = float(np.abs(self.H).sum(axis=1).max(initial=0.0))
        self._params = np.array([self.tol_feas, self.tol_opt, self.tol_rank, self.tol_kkt, hnorm])
        self._m_cap = -1
        self._converting = False
        self._info = np.zeros(INFO_SIZE)
        self._x0 = np.zeros(self.n)
        self._x_ref = np.zeros(self.n)  # the refinement's scratch (certified_solve)
        self._w_ref = np.zeros(self.n, dtype=np.int64)
        self._ensure(0)

    def _ensure(self, m):
        if m > self._m_cap:
            cap = max(m, 2 * self._m_cap)
            self._fw, self._fm, self._iw = make_workspace(self.n, cap)
            self._m_cap = cap
        # everything solve() reads from self, in one tuple (one attribute lookup per call)
        self._state = (
            self._Hdata, self._params, self._info, self._fw, self._fm, self._iw, self._m_cap, self.n, self._x0,
        )

    def solve(self, f, A, b, warm=None, row_support=None) -> QPSolution:
        """Solve ``min 1/2 x'Hx + f'x  s.t.  A x <= b``.

        Parameters
        ----------
        f : (n,) array_like
        A : (m, n) array_like
            May change between calls, ``m`` included.
        b : (m,) array_like
        warm : WarmStart or None
            Previous point and/or working set (module docstring, "Start").
        row_support : (m, 2) array_like of int or None
            Known sparsity: row ``i`` of ``A`` is zero outside columns
            ``row_support[i, 0] <= k < row_support[i, 1]``, and the solver reads it only
            there (entries outside are taken as zero). ``None``: dense rows. The MPC
            passes its block-triangular layout
            (:attr:`flexsat.control.lmpc.ConstraintLayout.row_support`).

        Returns
        -------
        QPSolution

        Notes
        -----
        Writeable C-contiguous float64 ``f, A, b, warm.x`` (int64 ``warm.active``) go to
        the kernel as they are: no conversion and no copy. Python checks that they are
        arrays and that ``A`` is writeable and C-contiguous (about 0.1 us); the kernel
        checks shapes and finiteness, the numba dispatcher the remaining types against
        :data:`KERNEL_SIGNATURE`. Anything else is validated and converted first, as is
        the first call with more rows than any before: a few microseconds more for lists
        or a transposed or read-only ``A``, about 0.3 ms for what only the dispatcher
        catches (float32 data, a read-only ``f`` or ``b``: numba explains the mismatch
        before the conversion). The returned arrays are new.
        """
        Hdata, params, info, fw, fm, iw, m_cap, n, x0_none = self._state
        rs = _FULL_ROWS if row_support is None else row_support
        if warm is None:
            x0 = x0_none
            use_x0 = False
            W0 = _EMPTY_INT
        elif type(warm) is WarmStart:
            x0 = warm.x
            use_x0 = x0 is not None
            if not use_x0:
                x0 = x0_none
            W0 = warm.active
            if W0 is None:
                W0 = _EMPTY_INT
        else:
            raise TypeError(f"warm must be a WarmStart or None, got {type(warm).__name__}")
        if not (
            type(A) is _ND and type(f) is _ND and type(b) is _ND and type(x0) is _ND and type(W0) is _ND
            and type(rs) is _ND and A.flags.carray and b.size <= m_cap
        ):
            # lists, a transposed or read-only A (the common misses, caught for ~0.1 us), or more rows
            # than the workspace holds: validate and convert first
            return self._solve_converted(f, A, b, warm, row_support)
        m = b.shape[0] if b.ndim else 0
        if row_support is not None and not (rs.dtype is _I8 and rs.flags.carray and rs.ndim == 2 and rs.shape[0] == m):
            # (0, 2) is the kernel's "all rows full", not a valid user value; int32, read-only or lists:
            # convert here (the dispatcher's mismatch path costs ~0.25 ms)
            return self._solve_converted(f, A, b, warm, row_support)
        x = _empty(n)
        lam = _empty(m)
        active = _empty(n, _I8)
        max_iter = self.max_iter
        if not _DOOR["ready"]:
            compile_certified_solve()
        try:  # the certified solve (warm, cold again if uncertified, one refinement): the one compiled door
            certified_solve(Hdata, f, A, b, rs, x0, use_x0, W0, params, 10 * (n + m) if max_iter is None else max_iter,
                            x, lam, active, info, fw, fm, iw, x0_none, self._x_ref, self._w_ref)
        except TypeError:
            # the dispatcher found another type than CERTIFIED_SIGNATURE's (float32, a read-only f, ...;
            # slow: numba explains the mismatch first); converted inputs cannot fail this way again
            if self._converting:
                raise
            return self._solve_converted(f, A, b, warm, row_support)
        st, its, q, primal, dual, comp, gap, _, flags = info.tolist()
        if flags != 0.0:
            if flags == 8.0:  # inconsistent shapes: the converting path names the offending argument
                check_qp_data(n, f, A, b)
                if use_x0:
                    _c_float("warm.x", x0, n)
                if row_support is not None:
                    _check_row_support(row_support, m, n)
            _raise_input_flags(int(flags), m)
        sol = _new(QPSolution)
        d = sol.__dict__
        d["x"] = x
        d["lam"] = lam
        d["active"] = active[: int(q)]
        d["status"] = _STATUS_NAMES[int(st)]
        d["iterations"] = int(its)
        d["primal_residual"] = primal
        d["dual_residual"] = dual
        d["duality_gap"] = gap
        d["complementarity"] = comp
        d["backend"] = "active_set"
        return sol

    def _solve_converted(self, f, A, b, warm, row_support=None):
        """``solve`` for inputs that are not the kernel's types already: validate, convert, solve.

        Validation comes before the workspace grows: a malformed call leaves the solver as it was.
        """
        if self._converting:  # pragma: no cover (converted inputs always take the fast path)
            raise RuntimeError("internal error: converted QP data did not match the kernel's signature")
        n = self.n
        f, A, b = check_qp_data(n, f, A, b)
        f, A, b = (np.array(arr, dtype=np.float64, order="C") for arr in (f, A, b))  # own writeable copies
        if warm is not None:
            x0 = None if warm.x is None else _c_float("warm.x", warm.x, n)
            W0 = None if warm.active is None else _c_index("warm.active", warm.active)
            warm = WarmStart(x=x0, active=W0)
        if row_support is not None:
            row_support = _check_row_support(row_support, A.shape[0], n)
        if A.shape[0] > self._m_cap:
            self._ensure(A.shape[0])
        self._converting = True
        try:
            return self.solve(f, A, b, warm, row_support)
        finally:
            self._converting = False


def _check_row_support(row_support, m, n):
    """``row_support`` as a C-contiguous int64 ``(m, 2)`` array of ranges ``0 <= lo <= hi <= n``; else ``ValueError``."""
    rs = np.asarray(row_support)
    if rs.shape != (m, 2):
        raise ValueError(f"row_support must have shape ({m}, 2), got {rs.shape}")
    if rs.size and not (np.issubdtype(rs.dtype, np.integer) and rs.dtype != np.bool_):
        raise ValueError(f"row_support must hold integer column indices, got dtype {rs.dtype}")
    # astype, not np.array(rs, dtype=...): the latter keeps a non-canonical int64 dtype object (an
    # unpickled array's), which the fast path's identity test would send back here for ever
    rs = rs.astype(np.int64, order="C")
    bad = (rs[:, 0] < 0) | (rs[:, 1] < rs[:, 0]) | (rs[:, 1] > n)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"row_support[{i}] = {rs[i].tolist()} is not a column range 0 <= lo <= hi <= {n}")
    return rs


def _raise_input_flags(fl, m):
    """The ``ValueError`` for the kernel's ``input_flags`` ``fl`` (``info[8]``)."""
    if fl & 1:
        raise ValueError("f, A and b must be finite, and every row of A of norm below about 1e154 (its square finite)")
    if fl & 8:
        raise ValueError("inconsistent array shapes passed to the kernel")
    if fl & 2:
        raise ValueError("warm.x contains non-finite entries")
    raise ValueError(f"warm.active holds row indices outside [0, {m})")


_new = object.__new__
_empty = np.empty
