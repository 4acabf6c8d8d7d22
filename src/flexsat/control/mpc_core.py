"""The condensed-MPC core shared by the hybrid LMPC and the baseline's kinematic MPC (docs/model.md §4, §7).

Both outer loops are condensed incremental MPCs over ``N_u`` moves of a 3-vector input
(:mod:`flexsat.control.lmpc`: the virtual input ``v`` of the FBL error dynamics;
:mod:`flexsat.control.baseline_smc`: the MRP rate ``w``). What they share lives here, once:

* prediction (docs/model.md §4.2): ``Z = Psi z_k + Gamma v_{k-1} + Theta dV`` (:func:`prediction_matrices`);
* cost (docs/model.md §4.3): ``1/2 dV^T H dV + f^T dV``, ``H = 2 (Theta^T Qbar Theta + Rbar)``,
  ``f = K_z z_k + K_v v_{k-1}`` (:func:`cost_matrices`);
* constraint layout ``A dV <= b`` (:class:`ConstraintLayout`): for a map ``M`` (``n_r x 3``) of one
  move to the ``n_r`` limited quantities, the rows ``[box+ | box- | rate+ | rate- | lyapunov]``,
  each box/rate block move-major (row ``i n_r + j``)::

      box,  move i:   +-M L_i dV <= box_limit -+ box_offset        (L_i sums moves 0..i)
      rate, move 0:   +-M dv_0   <= rate_limit -+ rate_offset_0
      rate, move i>0: +-M dv_i   <= rate_limit

  written by :func:`fill_move_rows` (``A``) and :func:`fill_move_bounds` (``b``); its row supports
  and its one-move shift are :attr:`ConstraintLayout.row_support` and :attr:`ConstraintLayout.shift`;
* the warm start of the next step (:func:`shift_warm_start`) and the solve-and-record bookkeeping
  (:class:`CondensedMPC`, :class:`QPRecord`).

The LMPC's Lyapunov row (docs/model.md §4.5) is the last row of its layout and is written by the LMPC.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from flexsat.jit import HELPER, KERNEL
from flexsat.params import ParameterError
from flexsat.qp import WarmStart, make_solver

__all__ = [
    "prediction_matrices",
    "cost_matrices",
    "ConstraintLayout",
    "QPBuffers",
    "fill_move_rows",
    "fill_move_bounds",
    "shift_warm_start",
    "shift_warm_start_into",
    "QPRecord",
    "CondensedMPC",
]


def prediction_matrices(A_d: np.ndarray, B_d: np.ndarray, N_p: int, N_u: int):
    """``(Psi, Gamma, Theta)`` of docs/model.md §4.2 for any ``(A_d, B_d)``.

    Shapes ``(nz N_p, nz)``, ``(nz N_p, nv)``, ``(nz N_p, nv N_u)``; ``Theta`` is block
    lower-Toeplitz with block ``(j, l) = S_{j-l}`` (1-based ``j``) for ``l < min(j, N_u)``,
    ``S_j = sum_{i<j} A_d^i B_d``.
    """
    if not (1 <= N_u <= N_p):
        raise ParameterError("controller.N_u", f"need 1 <= N_u <= N_p, got N_u={N_u}, N_p={N_p}")
    nz, nv = B_d.shape
    powers = [np.eye(nz)]
    for _ in range(N_p):
        powers.append(A_d @ powers[-1])
    S = [np.zeros((nz, nv))]
    for j in range(1, N_p + 1):
        S.append(S[-1] + powers[j - 1] @ B_d)
    Psi = np.vstack(powers[1:])
    Gamma = np.vstack(S[1:])
    Theta = np.zeros((nz * N_p, nv * N_u))
    for j in range(1, N_p + 1):
        for l in range(min(j, N_u)):
            Theta[(j - 1) * nz : j * nz, l * nv : (l + 1) * nv] = S[j - l]
    return Psi, Gamma, Theta


def cost_matrices(Psi, Gamma, Theta, Q, R, N_p: int, N_u: int):
    """``(H, K_z, K_v)``: ``H = 2 (Theta^T Qbar Theta + Rbar)``, ``f = K_z z + K_v v_prev`` (docs/model.md §4.3).

    ``Qbar = I_Np (x) diag(Q)``, ``Rbar = I_Nu (x) diag(R)``; ``H`` is symmetrised.
    """
    Qbar = np.kron(np.eye(N_p), np.diag(np.asarray(Q, dtype=float)))
    Rbar = np.kron(np.eye(N_u), np.diag(np.asarray(R, dtype=float)))
    TQ = Theta.T @ Qbar
    H = 2.0 * (TQ @ Theta + Rbar)
    H = 0.5 * (H + H.T)
    return H, np.ascontiguousarray(2.0 * TQ @ Psi), np.ascontiguousarray(2.0 * TQ @ Gamma)


@dataclass(frozen=True)
class ConstraintLayout:
    """Row bookkeeping of the constraint matrix (module docstring).

    Attributes
    ----------
    N_u, n_wheels : horizon and number ``n_r`` of limited quantities per move (wheels for the
        LMPC, body axes for the baseline).   rate_rows, lyapunov : which blocks exist.
    n_rows : total rows.   lyap_row : index of the Lyapunov row (-1 if absent).
    keep_branch1 : full-row indices kept on fallback branch 1 (i = 0 rate rows dropped).
    shift : full index -> index after a one-move shift (-1: the row leaves the horizon).
    row_support : ``(n_rows, 2)`` column ranges ``[lo, hi)`` outside which a row is zero (the
        solver skips the rest: box rows of move ``i`` span moves ``0..i``, rate rows move ``i``,
        the Lyapunov row move 0; about 30 % of ``A`` for ``N_u = 10``).
    """

    N_u: int
    n_wheels: int
    rate_rows: bool
    lyapunov: bool

    @property
    def block(self) -> int:
        return self.N_u * self.n_wheels

    @property
    def n_blocks(self) -> int:
        return 4 if self.rate_rows else 2

    @property
    def n_rows(self) -> int:
        return self.n_blocks * self.block + (1 if self.lyapunov else 0)

    @property
    def lyap_row(self) -> int:
        return self.n_blocks * self.block if self.lyapunov else -1

    def row(self, kind: int, i: int, j: int) -> int:
        """Row of block ``kind`` (0 box+, 1 box-, 2 rate+, 3 rate-), move ``i``, quantity ``j``."""
        return kind * self.block + i * self.n_wheels + j

    @property
    def keep_branch1(self) -> np.ndarray:
        rows = np.arange(self.n_rows)
        if not self.rate_rows:
            return rows
        drop = [self.row(k, 0, j) for k in (2, 3) for j in range(self.n_wheels)]
        return np.setdiff1d(rows, drop)

    @property
    def row_support(self) -> np.ndarray:
        out = np.zeros((self.n_rows, 2), dtype=np.int64)
        for i in range(self.N_u):
            for j in range(self.n_wheels):
                for k in (0, 1):
                    out[self.row(k, i, j)] = (0, 3 * (i + 1))
                if self.rate_rows:
                    for k in (2, 3):
                        out[self.row(k, i, j)] = (3 * i, 3 * (i + 1))
        if self.lyapunov:
            out[self.lyap_row] = (0, 3)
        return out

    @property
    def shift(self) -> np.ndarray:
        out = np.full(self.n_rows, -1, dtype=np.int64)
        nw = self.n_wheels
        for k in range(self.n_blocks):
            for i in range(1, self.N_u):
                for j in range(nw):
                    out[self.row(k, i, j)] = self.row(k, i - 1, j)
        if self.lyapunov:
            out[self.lyap_row] = self.lyap_row
        return out


class QPBuffers(NamedTuple):
    """The preallocated QP of one MPC, filled in place by the compiled assembly every step.

    ``A`` (``n_rows``, ``3 N_u``) is zeroed once: only the entries inside the row supports are
    written. ``b`` (``n_rows``,), ``f`` (``3 N_u``,).
    """

    A: np.ndarray
    b: np.ndarray
    f: np.ndarray


@njit(**HELPER)  # called from kernels only
def fill_move_rows(A, M, N_u, rate_on):
    """Write the structurally nonzero entries of the move-constraint rows into ``A`` (in place).

    ``M`` (``n_r x 3``) maps a move ``dv_i`` to the ``n_r`` limited quantities of that move
    (``W D^-1`` for the LMPC's wheel torques, ``G(sigma)^-1`` for the baseline's body rates).
    Rows as :class:`ConstraintLayout` with ``n_wheels = n_r``, move-major within each block:
    ``[+M L_i; -M L_i]`` (``L_i`` sums the moves ``0..i``: the cumulative box) and, with
    ``rate_on``, ``[+M E_i; -M E_i]`` (``E_i`` picks move ``i``: the per-move rate limit). The
    zeros (outside :attr:`ConstraintLayout.row_support`) are not written.
    """
    nr = M.shape[0]
    blk = N_u * nr
    for i in range(N_u):
        for j in range(nr):
            rp = i * nr + j
            rm = blk + rp
            for l in range(i + 1):
                for k in range(3):
                    A[rp, 3 * l + k] = M[j, k]
                    A[rm, 3 * l + k] = -M[j, k]
            if rate_on:
                qp_ = 2 * blk + rp
                qm = 3 * blk + rp
                for k in range(3):
                    A[qp_, 3 * i + k] = M[j, k]
                    A[qm, 3 * i + k] = -M[j, k]


@njit(**HELPER)  # called from kernels only
def fill_move_bounds(b, box_limit, box_offset, rate_limit, rate_offset0, N_u, rate_on):
    """Write the right-hand sides of the rows of :func:`fill_move_rows` into ``b`` (in place).

    Per quantity ``j`` (all arrays ``(n_r,)``): box rows of every move ``box_limit_j -+ box_offset_j``;
    with ``rate_on``, rate rows of move 0 ``rate_limit_j -+ rate_offset0_j`` and of moves ``i >= 1``
    ``rate_limit_j`` (module docstring).
    """
    nr = box_limit.shape[0]
    blk = N_u * nr
    for i in range(N_u):
        for j in range(nr):
            rp = i * nr + j
            b[rp] = box_limit[j] - box_offset[j]
            b[blk + rp] = box_limit[j] + box_offset[j]
            if rate_on:
                if i == 0:
                    b[2 * blk + rp] = rate_limit[j] - rate_offset0[j]
                    b[3 * blk + rp] = rate_limit[j] + rate_offset0[j]
                else:
                    b[2 * blk + rp] = rate_limit[j]
                    b[3 * blk + rp] = rate_limit[j]


@njit(**KERNEL)
def shift_warm_start_into(x, active, n_active, shift, xs, out):
    """:func:`shift_warm_start` into caller-owned arrays: ``x`` shifted one move into ``xs`` (same length) and
    the first ``n_active`` rows of ``active`` mapped through ``shift`` into ``out`` (at least ``n_active``
    long), ascending; returns how many rows of ``out`` are set. Allocates nothing."""
    n = x.shape[0]
    for i in range(n - 3):
        xs[i] = x[i + 3]
    for i in range(max(n - 3, 0), n):
        xs[i] = 0.0
    q = 0
    for i in range(n_active):
        r = shift[active[i]]
        if r >= 0:
            j = q
            while j > 0 and out[j - 1] > r:
                out[j] = out[j - 1]
                j -= 1
            out[j] = r
            q += 1
    return q


@njit(**KERNEL)
def shift_warm_start(x, active, shift):
    """Warm start of the next step: ``x`` shifted one move (``[dv_1, ..., dv_{N_u-1}, 0]``) and the
    active rows mapped through ``shift`` (rows leaving the horizon dropped), ascending
    (:func:`shift_warm_start_into` on new arrays).

    The rows are sorted by insertion as they are mapped (an active set holds a few rows; ``np.sort``
    would compile numba's quicksort, most of this kernel's compile time)."""
    xs = np.empty(x.shape[0])
    out = np.empty(active.shape[0], dtype=np.int64)
    q = shift_warm_start_into(x, active, active.shape[0], shift, xs, out)
    return xs, out[:q]


@dataclass(frozen=True)
class QPRecord:
    """One QP attempted by an MPC (kept when ``record_qps=True``; docs/model.md §5 Q2 cross-checks).

    ``minimize 1/2 x^T H x + f^T x  s.t.  A x <= b``; ``branch`` is the fallback try
    (0 or 1) this problem belongs to; ``x``, ``lam``, ``active`` and ``status`` are the
    solver's answer; ``warm_x``/``warm_active`` the warm start passed (``None``: cold).
    """

    t: float
    branch: int
    H: np.ndarray
    f: np.ndarray
    A: np.ndarray
    b: np.ndarray
    x: np.ndarray | None
    lam: np.ndarray | None
    active: np.ndarray
    status: str
    iterations: int
    warm_x: np.ndarray | None
    warm_active: np.ndarray | None
    row_support: np.ndarray | None = None


def _read_only(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


class CondensedMPC:
    """What a condensed MPC keeps between steps: the cost (``H``, factored once by the QP solver, and
    ``f = K_z z + K_v v_prev``), the buffers, the layout's row supports and shift, the warm start and
    the QP records.

    Subclasses (:class:`~flexsat.control.lmpc.LMPC`, :class:`~flexsat.control.baseline_smc.KinematicMPC`)
    assemble :attr:`qp` in their compiled kernels; their Python paths solve through :meth:`_solve` (the LMPC's
    compiled chain kernels then shift the warm start in its arrays; the kinematic MPC calls :meth:`_accept`).
    """

    def __init__(self, H: np.ndarray, K_z: np.ndarray, K_v: np.ndarray, layout: ConstraintLayout, qp_backend: str,
                 *, record_qps: bool = False):
        self.H, self.K_z, self.K_v = H, K_z, K_v
        self.layout = layout
        self.solver = make_solver(qp_backend, H)
        self.qp = QPBuffers(A=np.zeros((layout.n_rows, 3 * layout.N_u)), b=np.zeros(layout.n_rows),
                            f=np.zeros(3 * layout.N_u))
        self._shift = layout.shift
        self._row_support = layout.row_support  # the solver reads nothing else of A
        self.record_qps = bool(record_qps)
        self.records: list[QPRecord] = []
        self._warm: WarmStart | None = None

    # ------------------------------------------------------------- warm start (in arrays: the compiled steps)
    @property
    def _warm(self) -> WarmStart | None:
        """The warm start of the next step, kept in the arrays of :class:`LMPCRun` (the compiled steps
        write them); a fresh :class:`~flexsat.qp.WarmStart` of copies, ``None`` when cold."""
        wn = self._warm_n
        if wn[0] == 0:
            return None
        return WarmStart(x=self._warm_x.copy() if wn[1] else None,
                         active=self._warm_act[:wn[2]].copy() if wn[3] else None)

    @_warm.setter
    def _warm(self, warm: WarmStart | None) -> None:
        if "_warm_n" not in self.__dict__:  # first set (CondensedMPC.__init__): the buffers
            n = 3 * self.layout.N_u
            self._warm_x = np.zeros(n)
            self._warm_act = np.zeros(max(n, self.layout.n_rows), dtype=np.int64)
            self._warm_n = np.zeros(4, dtype=np.int64)
        wn = self._warm_n
        if warm is None:
            wn[0] = 0
            return
        x, act = warm.x, warm.active
        if x is not None:
            self._warm_x[:] = np.asarray(x, dtype=float).reshape(self._warm_x.shape)
        q = 0
        if act is not None:
            act = np.asarray(act, dtype=np.int64).reshape(-1)
            if act.size > self._warm_act.size:
                raise ValueError(f"warm.active holds {act.size} rows, more than the {self._warm_act.size} of the QP")
            q = act.size
            self._warm_act[:q] = act
        wn[:] = (1, x is not None, q, act is not None)

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the warm start (and the recorded QPs)."""
        self._warm = None
        self.records = []

    def invalidate_warm_start(self) -> None:
        """Drop the warm start (after a shadow switch the old plan is in other coordinates)."""
        self._warm = None

    @property
    def warm_start(self) -> WarmStart | None:
        return self._warm

    # ------------------------------------------------------------------ steps
    def _solve(self, t, branch, f, A, b, warm, row_support):
        """Solve one QP (timed with ``time.perf_counter``), record it when recording; ``(solution, seconds)``."""
        t0 = time.perf_counter()
        sol = self.solver.solve(f, A, b, warm, row_support)
        dt = time.perf_counter() - t0
        if self.record_qps:
            self.records.append(QPRecord(
                t=float(t), branch=branch, H=self.H, f=f.copy(), A=A.copy(), b=b.copy(),
                x=None if sol.x is None else np.array(sol.x, dtype=float),
                lam=None if getattr(sol, "lam", None) is None else np.array(sol.lam, dtype=float),
                active=np.array(sol.active, dtype=np.int64), status=str(sol.status), iterations=int(sol.iterations),
                warm_x=None if warm is None or warm.x is None else np.array(warm.x, dtype=float),
                warm_active=None if warm is None or warm.active is None else np.array(warm.active, dtype=np.int64),
                row_support=None if row_support is None else _read_only(row_support),
            ))
        return sol, dt

    def _accept(self, x: np.ndarray, active_full: np.ndarray) -> None:
        """Warm start of the next step from the applied solution (:func:`shift_warm_start`)."""
        xs, act = shift_warm_start(x, active_full, self._shift)
        self._warm = WarmStart(x=xs, active=act)
