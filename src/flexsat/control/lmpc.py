"""Condensed Lyapunov MPC on the feedback-linearised error dynamics (spec §4).

Error dynamics (spec §3.4): ``z = [e; e_dot]``, ``z_dot = A z + B v`` with
``A = [[0, I], [0, 0]]``, ``B = [[0], [I]]`` (three double integrators).

Discretisation (spec §4.1): exact zero-order hold ``A_d = I + t_s A``,
``B_d = [t_s^2/2 I; t_s I]`` (``A`` is nilpotent), or the paper's Euler
``B_d = t_s B`` as an option.

Incremental prediction (spec §4.2), decision ``dV = [dv_k; ...; dv_{k+N_u-1}]``::

    Z = Psi z_k + Gamma v_{k-1} + Theta dV = F + Theta dV
    Psi = [A_d; ...; A_d^N_p],  Gamma = [S_1; ...; S_N_p],  S_j = sum_{i<j} A_d^i B_d
    Theta_{j,l} = S_{j-l} for l < min(j, N_u) (block lower-Toeplitz)

Cost (spec §4.3): ``1/2 dV^T H dV + f^T dV`` with ``H = 2 (Theta^T Qbar Theta + Rbar)``
(constant: the solver factors it once) and ``f = 2 Theta^T Qbar F = K_z z_k + K_v v_{k-1}``.

Constraints ``A_in dV <= b_in`` (spec §4.4, §4.5), with ``D_k, E_k`` frozen at the
step. ``E_k`` here is the *effective* drift ``E(x_k) + xi_hat_k``: the inner law
applies ``u = D^-1 (v - xi_hat - E)``, so the torque of a planned ``v`` is
``D^-1 (v - E_eff)``; with the ESO off this is the spec's mapping exactly
(deviation: the spec's §4.4 writes ``E_k`` only). With ``W = G^+``
(allocation.py; ``W = I`` for three orthogonal wheels) and
``c = W D^-1 (v_{k-1} - E_eff)``, ``w_{k-1} = W u_{k-1}``:

1. torque box, every move ``i``: ``+-W D^-1 L_i dV <= tau_max -+ c``;
2. torque rate: ``i = 0``: ``+-W D^-1 dv_0 <= du_max -+ (c - w_{k-1})``; ``i >= 1``:
   ``+-W D^-1 dv_i <= du_max``;
3. Lyapunov row (spec §4.5): with ``a = 2 B^T P_L z_k``,
   ``a^T dv_0 <= a^T (v_aux,sat - v_{k-1}) - eps_L z^T z``, where
   ``v_aux = -K_e e - K_edot e_dot`` and
   ``v_aux,sat = E_eff + D box_sat(D^-1 (v_aux - E_eff))``. The row is divided by
   ``|a|`` (same half-space, better conditioned) and relaxed by :data:`LYAP_ROW_SLACK`.

Row order: ``[box+ | box- | rate+ | rate- | lyapunov]``, each box/rate block move-major
(row ``i n + j`` for move ``i``, wheel ``j``); 3 N_u variables and ``4 n N_u + 1`` rows
(30 x 121 by default).

Fallback (spec §4.6): 0 = full QP; 1 = the ``i = 0`` rate rows dropped; 2 =
``v = v_aux,sat``. Branch 1 is a property of the design, not a fault: at a slew
start ``u_prev = 0`` while the Lyapunov row asks for the saturated auxiliary law's
contraction (about ``u_max`` at once) and the rate row allows ``du_max``; it is taken
once per slew start in a stable loop (S2: 1 of 800 steps), and at every torque
reversal of a ``+-u_max`` limit cycle.

Warm start: the shifted previous solution ``[dv_1, ..., dv_{N_u-1}, 0]`` and the
previous active set shifted one move (rows of move ``i`` become rows of move
``i - 1``; the Lyapunov row is kept). The shifted point is often *infeasible* for the
new QP (S2: 43 % of the steps): ``E_k``, ``D_k``, ``xi_hat_k`` and ``u_prev`` move the box
and rate right-hand sides between samples (by up to ~0.8 N m while saturated) and the
Lyapunov row's target moves with ``z_k`` (violations ~1e-8). The solver therefore starts
from the shifted *active set* (its start rules, flexsat.qp.active_set); on the S2
closed loop the warm start is never worse than a cold start and its median is one
iteration.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from numba import njit

from flexsat.control.allocation import WheelAllocation, box_saturate
from flexsat.control.base import MPCRecord, make_mpc_record
from flexsat.params import ControllerConfig, ParameterError
from flexsat.qp import WarmStart, make_solver

__all__ = [
    "discretize",
    "prediction_matrices",
    "lyapunov_matrix",
    "cost_matrices",
    "assemble_qp",
    "fill_move_rows",
    "shift_warm_start",
    "ConstraintLayout",
    "QPRecord",
    "LMPC",
]

_NZ = 6  # error-state dimension
_NV = 3  # virtual-input dimension


def continuous_error_model() -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of spec §3.4 (Eq. 65)."""
    A = np.zeros((6, 6))
    A[0:3, 3:6] = np.eye(3)
    B = np.zeros((6, 3))
    B[3:6, :] = np.eye(3)
    return A, B


def discretize(t_s: float, method: str = "zoh") -> tuple[np.ndarray, np.ndarray]:
    """``(A_d, B_d)`` of the error dynamics at sample time ``t_s`` (spec §4.1).

    ``"zoh"``: ``A_d = I + t_s A``, ``B_d = [t_s^2/2 I; t_s I]`` (exact; ``A^2 = 0``).
    ``"euler"``: ``A_d = I + t_s A``, ``B_d = t_s B`` (paper Eq. 67, corrected dimensions).
    """
    if not t_s > 0.0:
        raise ParameterError("controller.t_s", "must be > 0")
    A, B = continuous_error_model()
    A_d = np.eye(6) + t_s * A
    if method == "zoh":
        B_d = np.vstack([0.5 * t_s**2 * np.eye(3), t_s * np.eye(3)])
    elif method == "euler":
        B_d = t_s * B
    else:
        raise ParameterError("controller.discretization", f"unknown method {method!r} (zoh, euler)")
    return A_d, B_d


def prediction_matrices(A_d: np.ndarray, B_d: np.ndarray, N_p: int, N_u: int):
    """``(Psi, Gamma, Theta)`` of spec §4.2 for any ``(A_d, B_d)``.

    Shapes ``(nz N_p, nz)``, ``(nz N_p, nv)``, ``(nz N_p, nv N_u)``; ``Theta`` is block
    lower-Toeplitz with block ``(j, l) = S_{j-l}`` (1-based ``j``) for ``l < min(j, N_u)``.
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


def lyapunov_matrix(K_e: float, K_edot: float) -> np.ndarray:
    """``P_L`` with ``A_cl^T P_L + P_L A_cl = -I_6``, ``A_cl = A - B [K_e I, K_edot I]`` (spec §4.5).

    Solved with :func:`scipy.linalg.solve_continuous_lyapunov`. Per axis, for the
    paper's gains (1, 7): ``[[51/14, 1/2], [1/2, 1/7]] = [[3.642857, 0.5], [0.5, 0.142857]]``.
    """
    A, B = continuous_error_model()
    K = np.hstack([K_e * np.eye(3), K_edot * np.eye(3)])
    A_cl = A - B @ K
    if np.max(np.linalg.eigvals(A_cl).real) >= 0.0:
        raise ParameterError("controller.K_e/K_edot", "auxiliary law is not stabilising (need K_e, K_edot > 0)")
    P = sla.solve_continuous_lyapunov(A_cl.T, -np.eye(6))
    return 0.5 * (P + P.T)


def cost_matrices(Psi, Gamma, Theta, Q, R, N_p: int, N_u: int):
    """``(H, K_z, K_v)``: ``H = 2 (Theta^T Qbar Theta + Rbar)``, ``f = K_z z + K_v v_prev`` (spec §4.3)."""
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
    N_u, n_wheels : horizon and wheel count.   rate_rows, lyapunov : which blocks exist.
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
        """Row of block ``kind`` (0 box+, 1 box-, 2 rate+, 3 rate-), move ``i``, wheel ``j``."""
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


#: Relative slack added to the normalised Lyapunov row. When ``v_aux,sat`` is the vertex of the
#: mapped torque box that minimises ``a^T v``, the feasible set of the first move is a single point;
#: the slack gives it an interior so that every backend finds it (the guarantee changes by 1e-10).
LYAP_ROW_SLACK = 1e-10

#: Layout of the ``aux`` vector returned by :func:`assemble_qp`.
AUX_VAUX, AUX_A, AUX_RHS, AUX_V, AUX_SIZE = 0, 3, 6, 7, 8


@njit(cache=True)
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


@njit(cache=True)
def assemble_qp(A, b, f, Kz, Kv, z, v_prev, u_prev, E_eff, D, G, G_pinv, P_L, iprm, fprm):
    """Fill the preallocated ``A (m, 3 N_u)``, ``b (m,)``, ``f (3 N_u,)`` in place (module docstring).

    ``iprm = [N_u, n_wheels, rate_rows, lyapunov]``, ``fprm = [tau_max, du_max, K_e, K_edot, eps_L]``.
    Only the structurally nonzero entries are written (``A`` is zeroed once by the caller).
    Returns ``aux = [v_aux_sat (3) | a (3) | lyap_rhs | V]`` with the *unnormalised*
    Lyapunov data ``a = 2 B^T P_L z``, ``lyap_rhs = a^T (v_aux,sat - v_prev) - eps_L z^T z``
    and ``V = z^T P_L z``.
    """
    N_u, nw, rate_on, lyap_on = iprm[0], iprm[1], iprm[2], iprm[3]
    tau_max, du_max, K_e, K_edot, eps_L = fprm[0], fprm[1], fprm[2], fprm[3], fprm[4]
    nv = 3 * N_u
    # D^-1 (3 x 3, cofactors), W D^-1, c = W D^-1 (v_prev - E), w_prev = W u_prev
    d00, d01, d02 = D[0, 0], D[0, 1], D[0, 2]
    d10, d11, d12 = D[1, 0], D[1, 1], D[1, 2]
    d20, d21, d22 = D[2, 0], D[2, 1], D[2, 2]
    c00 = d11 * d22 - d12 * d21
    c01 = d02 * d21 - d01 * d22
    c02 = d01 * d12 - d02 * d11
    det = d00 * c00 + d10 * c01 + d20 * c02
    D_inv = np.empty((3, 3))
    D_inv[0, 0] = c00 / det
    D_inv[0, 1] = c01 / det
    D_inv[0, 2] = c02 / det
    D_inv[1, 0] = (d12 * d20 - d10 * d22) / det
    D_inv[1, 1] = (d00 * d22 - d02 * d20) / det
    D_inv[1, 2] = (d02 * d10 - d00 * d12) / det
    D_inv[2, 0] = (d10 * d21 - d11 * d20) / det
    D_inv[2, 1] = (d01 * d20 - d00 * d21) / det
    D_inv[2, 2] = (d00 * d11 - d01 * d10) / det
    WDinv = np.empty((nw, 3))
    c = np.empty(nw)
    w_prev = np.empty(nw)
    for j in range(nw):
        for k in range(3):
            WDinv[j, k] = G_pinv[j, 0] * D_inv[0, k] + G_pinv[j, 1] * D_inv[1, k] + G_pinv[j, 2] * D_inv[2, k]
        c[j] = (WDinv[j, 0] * (v_prev[0] - E_eff[0]) + WDinv[j, 1] * (v_prev[1] - E_eff[1])
                + WDinv[j, 2] * (v_prev[2] - E_eff[2]))
        w_prev[j] = G_pinv[j, 0] * u_prev[0] + G_pinv[j, 1] * u_prev[1] + G_pinv[j, 2] * u_prev[2]
    for r in range(nv):
        s = 0.0
        for k in range(6):
            s += Kz[r, k] * z[k]
        for k in range(3):
            s += Kv[r, k] * v_prev[k]
        f[r] = s
    blk = N_u * nw
    fill_move_rows(A, WDinv, N_u, rate_on)
    for i in range(N_u):
        for j in range(nw):
            rp = i * nw + j
            rm = blk + rp
            b[rp] = tau_max - c[j]
            b[rm] = tau_max + c[j]
            if rate_on:
                qp_ = 2 * blk + rp
                qm = 3 * blk + rp
                if i == 0:
                    b[qp_] = du_max - (c[j] - w_prev[j])
                    b[qm] = du_max + (c[j] - w_prev[j])
                else:
                    b[qp_] = du_max
                    b[qm] = du_max
    # saturated auxiliary law (spec §4.5): v_aux,sat = E + D box_sat(D^-1 (v_aux - E))
    r3 = np.empty(3)
    for k in range(3):
        r3[k] = -K_e * z[k] - K_edot * z[3 + k] - E_eff[k]
    u_aux = np.empty(3)
    for k in range(3):
        u_aux[k] = D_inv[k, 0] * r3[0] + D_inv[k, 1] * r3[1] + D_inv[k, 2] * r3[2]
    u_sat = box_saturate(u_aux, G, G_pinv, tau_max)
    aux = np.empty(AUX_SIZE)
    for k in range(3):
        aux[AUX_VAUX + k] = E_eff[k] + D[k, 0] * u_sat[0] + D[k, 1] * u_sat[1] + D[k, 2] * u_sat[2]
    V = 0.0
    zz = 0.0
    for i in range(6):
        pz = 0.0
        for k in range(6):
            pz += P_L[i, k] * z[k]
        V += z[i] * pz
        zz += z[i] * z[i]
        if i >= 3:
            aux[AUX_A + i - 3] = 2.0 * pz
    rhs = 0.0
    for k in range(3):
        rhs += aux[AUX_A + k] * (aux[AUX_VAUX + k] - v_prev[k])
    rhs -= eps_L * zz
    aux[AUX_RHS] = rhs
    aux[AUX_V] = V
    if lyap_on:
        r = (4 if rate_on else 2) * blk
        a0, a1, a2 = aux[AUX_A], aux[AUX_A + 1], aux[AUX_A + 2]
        na = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        if na > 1e-200:
            A[r, 0] = a0 / na
            A[r, 1] = a1 / na
            A[r, 2] = a2 / na
            bn = rhs / na
            b[r] = bn + LYAP_ROW_SLACK * (1.0 + abs(bn))
        else:  # z = 0: the row is void
            A[r, 0] = 0.0
            A[r, 1] = 0.0
            A[r, 2] = 0.0
            b[r] = 1.0
    return aux


@njit(cache=True)
def shift_warm_start(x, active, shift):
    """Warm start of the next step: ``x`` shifted one move (``[dv_1, ..., dv_{N_u-1}, 0]``) and the
    active rows mapped through ``shift`` (rows leaving the horizon dropped), ascending."""
    n = x.shape[0]
    xs = np.zeros(n)
    for i in range(n - 3):
        xs[i] = x[i + 3]
    tmp = np.empty(active.shape[0], dtype=np.int64)
    q = 0
    for i in range(active.shape[0]):
        r = shift[active[i]]
        if r >= 0:
            tmp[q] = r
            q += 1
    return xs, np.sort(tmp[:q])


@dataclass(frozen=True)
class QPRecord:
    """One QP attempted by :class:`LMPC` (kept when ``record_qps=True``; spec §5 Q2 cross-checks).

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


class LMPC:
    """Condensed Lyapunov MPC of spec §4 (interface of spec §10: ``step(z, v_prev, u_prev, E, D)``).

    Parameters
    ----------
    config : horizons ``N_p, N_u``, ``t_s``, weights ``Q (6,)``, ``R (3,)``, gains
        ``K_e, K_edot``, ``du_max``, ``discretization``, ``lyapunov``, ``eps_L``,
        ``rate_rows`` and ``qp_backend``.
    allocation : wheel set whose per-wheel limit ``tau_max`` defines the torque box.
    record_qps : keep every QP attempted in :attr:`records` (:class:`QPRecord`).
    """

    def __init__(self, config: ControllerConfig, allocation: WheelAllocation, *, record_qps: bool = False):
        self.config = config
        self.allocation = allocation
        N_p, N_u = int(config.N_p), int(config.N_u)
        self.N_p, self.N_u = N_p, N_u
        self.t_s = float(config.t_s)
        Q = np.asarray(config.Q, dtype=float)
        R = np.asarray(config.R, dtype=float)
        if Q.shape != (6,) or np.any(Q < 0):
            raise ParameterError("controller.Q", "must be 6 non-negative weights")
        if R.shape != (3,) or np.any(R <= 0):
            raise ParameterError("controller.R", "must be 3 positive weights")
        if not config.du_max > 0.0:
            raise ParameterError("controller.du_max", "must be > 0")
        if not np.isfinite(allocation.tau_max):
            raise ParameterError("wheels.tau_max", "the LMPC torque box needs a finite per-wheel limit")
        self.A_d, self.B_d = discretize(self.t_s, config.discretization)
        self.Psi, self.Gamma, self.Theta = prediction_matrices(self.A_d, self.B_d, N_p, N_u)
        self.H, self.K_z, self.K_v = cost_matrices(self.Psi, self.Gamma, self.Theta, Q, R, N_p, N_u)
        self.P_L = np.ascontiguousarray(lyapunov_matrix(config.K_e, config.K_edot))
        self.layout = ConstraintLayout(N_u, allocation.n_wheels, bool(config.rate_rows), bool(config.lyapunov))
        self._keep1 = self.layout.keep_branch1
        self._rs0 = self.layout.row_support
        self._rs1 = np.ascontiguousarray(self._rs0[self._keep1])
        self._rs_views = {}  # read-only views for the records (the solver keeps the writeable arrays)
        for rs in (self._rs0, self._rs1):
            v = rs.view()
            v.flags.writeable = False
            self._rs_views[id(rs)] = v
        full_to_1 = np.full(self.layout.n_rows, -1, dtype=np.int64)
        full_to_1[self._keep1] = np.arange(self._keep1.size)
        self._full_to_1 = full_to_1
        self._shift = self.layout.shift
        self.solver = make_solver(config.qp_backend, self.H)
        self._A = np.zeros((self.layout.n_rows, 3 * N_u))
        self._b = np.zeros(self.layout.n_rows)
        self._f = np.zeros(3 * N_u)
        self.iprm = np.array([N_u, allocation.n_wheels, int(config.rate_rows), int(config.lyapunov)], dtype=np.int64)
        self.fprm = np.array([allocation.tau_max, config.du_max, config.K_e, config.K_edot, config.eps_L], dtype=float)
        self.record_qps = bool(record_qps)
        self.records: list[QPRecord] = []
        self._warm: WarmStart | None = None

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

    def V(self, z) -> float:
        """Lyapunov function ``z^T P_L z``."""
        z = np.asarray(z, dtype=float)
        return float(z @ self.P_L @ z)

    # ------------------------------------------------------------------- step
    def build(self, z, v_prev, u_prev, E, D, xi_hat=None):
        """Assemble the QP of the step; returns ``(f, A, b, aux)`` (``A, b, f`` are internal buffers,
        ``aux`` as :func:`assemble_qp`)."""
        E_eff = np.asarray(E, dtype=float) if xi_hat is None else np.asarray(E, dtype=float) + np.asarray(xi_hat, float)
        aux = assemble_qp(
            self._A, self._b, self._f, self.K_z, self.K_v,
            np.ascontiguousarray(z, dtype=float), np.ascontiguousarray(v_prev, dtype=float),
            np.ascontiguousarray(u_prev, dtype=float), np.ascontiguousarray(E_eff, dtype=float),
            np.ascontiguousarray(D, dtype=float), self.allocation.G, self.allocation.G_pinv,
            self.P_L, self.iprm, self.fprm,
        )
        return self._f, self._A, self._b, aux

    @property
    def buffers(self):
        """``(A, b, f)`` buffers that :func:`assemble_qp` fills (for callers that assemble in their own kernel)."""
        return self._A, self._b, self._f

    def _solve(self, t, branch, f, A, b, warm, row_support):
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
                row_support=None if row_support is None else self._rs_views[id(row_support)],
            ))
        return sol, dt

    def step(self, z, v_prev, u_prev, E, D, xi_hat=None, t: float = 0.0) -> tuple[np.ndarray, MPCRecord]:
        """One receding-horizon step (spec §4.6).

        Parameters
        ----------
        z : (6,) error state ``[e; e_dot]``.   v_prev : (3,) virtual input applied since the last step.
        u_prev : (3,) last applied (saturated) body torque, N m (rate rows).
        E, D : FBL terms at the current state (spec §3.2).   xi_hat : (3,) ESO estimate (``None``: 0).
        t : time stamp for the record, s.

        Returns
        -------
        v : (3,) virtual input to hold until the next step, ``v_{k-1} + dv_0`` (or ``v_aux,sat`` on branch 2).
        record : :class:`~flexsat.control.base.MPCRecord`.
        """
        z = np.array(z, dtype=float)
        v_prev = np.array(v_prev, dtype=float)
        aux = self.build(z, v_prev, u_prev, E, D, xi_hat)[3]
        return self.solve_assembled(t, z, v_prev, aux)

    def solve_assembled(self, t: float, z: np.ndarray, v_prev: np.ndarray, aux: np.ndarray):
        """Second half of :meth:`step`: solve the QP already in :attr:`buffers` (filled by
        :func:`assemble_qp`, which returned ``aux``), run the fallback chain, update the warm start.

        ``z`` and ``v_prev`` must be arrays the caller will not modify (they go into the record).
        """
        f, A, b = self._f, self._A, self._b
        warm = self._warm
        sol, solve_time = self._solve(t, 0, f, A, b, warm, self._rs0)
        iters = int(sol.iterations)
        branch = 0
        active_full = None
        if sol.status == "optimal":
            active_full = np.asarray(sol.active, dtype=np.int64)
        elif self.layout.rate_rows:
            keep = self._keep1
            w1 = None
            if warm is not None:
                act = None
                if warm.active is not None:
                    m = self._full_to_1[np.asarray(warm.active, dtype=np.int64)]
                    act = m[m >= 0]
                w1 = WarmStart(x=warm.x, active=act)
            sol, dt = self._solve(t, 1, f, A[keep], b[keep], w1, self._rs1)
            iters += int(sol.iterations)
            solve_time += dt
            branch = 1
            if sol.status == "optimal":
                active_full = keep[np.asarray(sol.active, dtype=np.int64)]
        if active_full is not None:
            x = np.asarray(sol.x, dtype=float)
            v = v_prev + x[0:3]
            xs, act = shift_warm_start(x, active_full, self._shift)
            self._warm = WarmStart(x=xs, active=act)
            n_active = int(active_full.size)
        else:
            branch = 2
            v = aux[AUX_VAUX:AUX_VAUX + 3].copy()
            self._warm = None
            n_active = 0
        rhs = float(aux[AUX_RHS])
        if self.layout.lyapunov:
            a = aux[AUX_A:AUX_A + 3]
            slack = rhs - float(a[0] * (v[0] - v_prev[0]) + a[1] * (v[1] - v_prev[1]) + a[2] * (v[2] - v_prev[2]))
            lyap_active = slack <= 1e-9 * (1.0 + abs(rhs) + abs(a[0]) + abs(a[1]) + abs(a[2]))
        else:
            lyap_active = False
        rec = make_mpc_record(float(t), str(sol.status), iters, n_active, branch, solve_time,
                              float(aux[AUX_V]), bool(lyap_active), v.copy(), z)
        return v, rec
