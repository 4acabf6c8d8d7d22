"""Condensed Lyapunov MPC on the feedback-linearised error dynamics (docs/model.md §4).

Error dynamics (docs/model.md §3.4): ``z = [e; e_dot]``, ``z_dot = A z + B v`` with
``A = [[0, I], [0, 0]]``, ``B = [[0], [I]]`` (three double integrators).

Discretisation (docs/model.md §4.1): exact zero-order hold ``A_d = I + t_s A``,
``B_d = [t_s^2/2 I; t_s I]`` (``A`` is nilpotent), or the paper's Euler
``B_d = t_s B`` as an option.

Incremental prediction (docs/model.md §4.2), decision ``dV = [dv_k; ...; dv_{k+N_u-1}]``::

    Z = Psi z_k + Gamma v_{k-1} + Theta dV = F + Theta dV
    Psi = [A_d; ...; A_d^N_p],  Gamma = [S_1; ...; S_N_p],  S_j = sum_{i<j} A_d^i B_d
    Theta_{j,l} = S_{j-l} for l < min(j, N_u) (block lower-Toeplitz)

Cost (docs/model.md §4.3): ``1/2 dV^T H dV + f^T dV`` with ``H = 2 (Theta^T Qbar Theta + Rbar)``
(constant: the solver factors it once) and ``f = 2 Theta^T Qbar F = K_z z_k + K_v v_{k-1}``.

Constraints ``A_in dV <= b_in`` (docs/model.md §4.4, §4.5), with ``D_k, E_k`` frozen at the
step. ``E_k`` here is the *effective* drift ``E(x_k) + xi_hat_k``: the inner law
applies ``u = D^-1 (v - xi_hat - E)``, so the torque of a planned ``v`` is
``D^-1 (v - E_eff)``; with the ESO off this is the mapping of docs/model.md §4.4 exactly
(the paper writes ``E_k`` only). With ``W = G^+``
(allocation.py; ``W = I`` for three orthogonal wheels) and
``c = W D^-1 (v_{k-1} - E_eff)``, ``w_{k-1} = W u_{k-1}``:

1. torque box, every move ``i``: ``+-W D^-1 L_i dV <= tau_max -+ c``;
2. torque rate: ``i = 0``: ``+-W D^-1 dv_0 <= du_max -+ (c - w_{k-1})``; ``i >= 1``:
   ``+-W D^-1 dv_i <= du_max``;
3. Lyapunov row (docs/model.md §4.5): with ``a = 2 B^T P_L z_k``,
   ``a^T dv_0 <= a^T (v_aux,sat - v_{k-1}) - eps_L z^T z``, where
   ``v_aux = -K_e e - K_edot e_dot`` and
   ``v_aux,sat = E_eff + D box_sat(D^-1 (v_aux - E_eff))``. The row is divided by
   ``|a|`` (same half-space, better conditioned) and relaxed by :data:`LYAP_ROW_SLACK`.

Braking-distance shaping (the robust variant, ``brake_alpha`` given; docs/deviations.md): the cost and
the Lyapunov row see ``z_s = [e_s; e_dot]`` with, per axis,
``e_s,i = sign(e_i) min(|e_i|, w_i / kappa)``, ``w_i = (1 + |e|^2) sqrt(2 alpha_i atan|e_i|)``, with
``kappa = k_e / k_edot`` of the unconstrained first move (:func:`unconstrained_move_ratio`). The
unconstrained MPC holds ``v`` (no acceleration) where ``k_e e_s + k_edot e_dot = 0``, i.e. at
``|e_dot_i| = kappa |e_s,i| = w_i``: the MRP image of the braking curve ``theta_dot = sqrt(2 a_i theta)`` of an
eigenaxis rotation (``theta = 4 atan|sigma|``, ``|sigma|_dot = (1 + |sigma|^2) theta_dot / 4``, body
deceleration ``a_i = 4 alpha_i``), the rate from which ``a_i`` stops the axis exactly at ``e_i = 0``. With
``alpha_i`` a conservative fraction of the nominal authority (:func:`braking_authority`) the braking arc stays
inside what the faulty, heavier truth can deliver, which a 1 s horizon on the nominal model cannot see.
Near the target (``|e_i| <~ 2 alpha_i / kappa^2``, about 2 deg for S2) ``e_s = e``: the paper's loop.

Row order: ``[box+ | box- | rate+ | rate- | lyapunov]``, each box/rate block move-major
(row ``i n + j`` for move ``i``, wheel ``j``); 3 N_u variables and ``4 n N_u + 1`` rows
(30 x 121 by default). Prediction, cost, layout, the box/rate row writers and the warm-start
shift are the shared core of :mod:`flexsat.control.mpc_core` (with ``M = W D^-1``,
``box_offset = c``, ``rate_offset_0 = c - w_{k-1}``); the Lyapunov row is written here.

Fallback (docs/model.md §4.6): 0 = full QP; 1 = the ``i = 0`` rate rows dropped; 2 =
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

Execution: a step is one compiled call, :func:`lmpc_step_at_state` (FBL terms, assembly,
the certified active-set solve of :class:`~flexsat.qp.active_set.ActiveSetSolver` with its
cold re-solve and refinement, the fallback chain, the Lyapunov-activity test, the warm-start
shift and the record, on the buffers of one :class:`LMPCRun` handle); :meth:`LMPC.step_at_state`
(the controller's update) and the closed loop's compiled periods (:mod:`flexsat.fused`) call
the same kernel. The fallback chain has one implementation, three compiled steps on the handle
(:func:`lmpc_branch0_done`: accept branch 0 or prepare branch 1; :func:`lmpc_branch1_done`: accept
branch 1 or fall to branch 2; :func:`lmpc_finish_step`: ``v``, the warm-start shift, the
Lyapunov-activity test and the record), which :func:`lmpc_solve_step` runs around its certified
solves. With ``record_qps`` or another QP backend the QPs are solved in Python through
:attr:`LMPC.solver` (:meth:`LMPC._solve_chain`: recorded there, the backend's status string kept for
the record), each answer written into the handle's arrays, and the same three steps run on it; the
warm start lives only in the handle's arrays (the backends' :class:`~flexsat.qp.WarmStart` is built
from them). The own solver through its Python wrapper gives the compiled step's numbers bit for bit
(``tests/test_lmpc.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg as sla
from numba import njit

from flexsat.blas import single_threaded_blas
from flexsat.control.allocation import WheelAllocation, box_saturate
from flexsat.control.base import MPCRecord, ResolvedKernels, make_mpc_record, resolve_kernel
from flexsat.control.compiled import MPC_RECORD_FIELDS, REC
from flexsat.control.eso import eso_estimate
from flexsat.control.fbl import fbl_tracking_terms
from flexsat.control.mpc_core import (
    CondensedMPC,
    ConstraintLayout,
    QPRecord,
    cost_matrices,
    fill_move_bounds,
    fill_move_rows,
    prediction_matrices,
    shift_warm_start_into,
)
from flexsat.handles import make_handle
from flexsat.jit import BORROW_HELPER, KERNEL, by_reference
from flexsat.params import ControllerConfig, ParameterError
from flexsat.qp import WarmStart
from flexsat.qp.active_set import INFO_SIZE, STATUS_CODES, ActiveSetSolver, _raise_input_flags, certified_solve
from flexsat.qp.timing import monotonic_ns

__all__ = [
    "continuous_error_model",
    "discretize",
    "lyapunov_matrix",
    "braking_authority",
    "unconstrained_move_ratio",
    "shape_error",
    "LMPCData",
    "LyapunovBuffers",
    "LyapunovTerms",
    "assemble_qp",
    "assemble_qp_at_state",
    "QPRecord",
    "LMPC",
    "LMPCRun",
    "lmpc_branch0_done",
    "lmpc_branch1_done",
    "lmpc_finish_step",
    "lmpc_solve_step",
    "lmpc_step_at_state",
]


def continuous_error_model() -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of docs/model.md §3.4 (Eq. 65)."""
    A = np.zeros((6, 6))
    A[0:3, 3:6] = np.eye(3)
    B = np.zeros((6, 3))
    B[3:6, :] = np.eye(3)
    return A, B


def discretize(t_s: float, method: str = "zoh") -> tuple[np.ndarray, np.ndarray]:
    """``(A_d, B_d)`` of the error dynamics at sample time ``t_s`` (docs/model.md §4.1).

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


def lyapunov_matrix(K_e: float, K_edot: float) -> np.ndarray:
    """``P_L`` with ``A_cl^T P_L + P_L A_cl = -I_6``, ``A_cl = A - B [K_e I, K_edot I]`` (docs/model.md §4.5).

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


def braking_authority(M: np.ndarray, G_pinv: np.ndarray, tau_max: float, margin: float) -> np.ndarray:
    """Per-axis deceleration ``alpha_i`` of the MRP error the braking profile assumes, MRP/s^2.

    ``alpha_i = margin tau_i (M^-1)_ii / 4``: ``tau_i = tau_max / max_j |G^+_ji|`` is the largest body torque
    about axis ``i`` that the minimum-norm allocation delivers inside the per-wheel box, ``(M^-1)_ii`` the
    nominal angular acceleration per unit torque, and ``1/4`` the smallest MRP rate per body rate
    (``G(sigma) = I/4`` at ``sigma = 0``, larger elsewhere). ``margin`` (``controller.authority_margin``)
    is the fraction of that authority the truth is assumed to keep (faults, inertia error, disturbance).
    """
    M_inv = np.linalg.inv(np.asarray(M, dtype=float))
    G_pinv = np.asarray(G_pinv, dtype=float)
    tau_axis = float(tau_max) / np.max(np.abs(G_pinv), axis=0)
    return np.ascontiguousarray(0.25 * float(margin) * tau_axis * np.diag(M_inv))


def unconstrained_move_ratio(H: np.ndarray, K_z: np.ndarray, K_v: np.ndarray, axis: int = 0) -> float:
    """``kappa = k_e / k_edot`` of the unconstrained first move ``dv_0 = -H^-1 (K_z z + K_v v_prev)`` on ``axis``:
    the unconstrained MPC stops accelerating where ``e_dot = -kappa e`` (0.6485 for the paper's weights)."""
    K = -np.linalg.solve(H, np.hstack([K_z, K_v]))[axis]
    return float(K[axis] / K[3 + axis])


@njit(**KERNEL)
def shape_error(z, brake_alpha, kappa):
    """``z_s = [e_s; e_dot]`` of the braking-distance shaping (module docstring); a fresh array."""
    zs = np.empty(6)
    for k in range(6):
        zs[k] = z[k]
    g = 1.0 + z[0] * z[0] + z[1] * z[1] + z[2] * z[2]
    for k in range(3):
        e = z[k]
        ae = abs(e)
        lim = g * np.sqrt(2.0 * brake_alpha[k] * np.arctan(ae)) / kappa
        if ae > lim:
            zs[k] = lim if e > 0.0 else -lim
    return zs


#: Relative slack added to the normalised Lyapunov row. When ``v_aux,sat`` is the vertex of the
#: mapped torque box that minimises ``a^T v``, the feasible set of the first move is a single point;
#: the slack gives it an interior so that every backend finds it (the guarantee changes by 1e-10).
LYAP_ROW_SLACK = 1e-10

class LMPCData(NamedTuple):
    """The constant data of the LMPC's compiled assembly (built in :class:`LMPC` only).

    K_z (3 N_u, 6), K_v (3 N_u, 3) : linear cost ``f = K_z z + K_v v_prev``.   P_L (6, 6) : Lyapunov matrix.
    G (3, n), G_pinv (n, 3) : wheel axes and ``W = G^+``.   box_limit, rate_limit (n,) : ``tau_max``, ``du_max``.
    N_u : control horizon.   rate_rows, lyapunov : which row blocks exist.
    tau_max : per-wheel limit, N m.   K_e, K_edot : auxiliary law.   eps_L : Lyapunov margin.
    shape : braking-distance shaping on (robust variant).   brake_alpha (3,) : its ``alpha_i``, MRP/s^2.
    kappa : its ``k_e / k_edot``.
    """

    K_z: np.ndarray
    K_v: np.ndarray
    P_L: np.ndarray
    G: np.ndarray
    G_pinv: np.ndarray
    box_limit: np.ndarray
    rate_limit: np.ndarray
    N_u: int
    rate_rows: bool
    lyapunov: bool
    tau_max: float
    K_e: float
    K_edot: float
    eps_L: float
    shape: bool
    brake_alpha: np.ndarray
    kappa: float


class LyapunovBuffers(NamedTuple):
    """Per-step arrays the compiled assembly writes in place (owned by :class:`LMPC`).

    z (6,) : error state ``[sigma; G(sigma) omega]`` (written by :func:`assemble_qp_at_state` only).
    v_aux_sat (3,) : saturated auxiliary law ``v_aux,sat``.   a (3,) : *unnormalised* Lyapunov row
    ``a = 2 B^T P_L z``.
    """

    z: np.ndarray
    v_aux_sat: np.ndarray
    a: np.ndarray


class LyapunovTerms(NamedTuple):
    """The Lyapunov data of one assembled step (:meth:`LMPC.build`): ``v_aux,sat`` (3,), ``a = 2 B^T P_L z``
    (3,), ``rhs = a^T (v_aux,sat - v_prev) - eps_L z^T z`` and ``V = z^T P_L z``."""

    v_aux_sat: np.ndarray
    a: np.ndarray
    rhs: float
    V: float


@by_reference
@njit(**KERNEL)
def assemble_qp(qp, lyap, data, z, v_prev, u_prev, E_eff, D):
    """Fill the :class:`~flexsat.control.mpc_core.QPBuffers` ``qp`` and ``lyap.v_aux_sat``, ``lyap.a``
    (:class:`LyapunovBuffers`) in place (module docstring) for the :class:`LMPCData` ``data``.

    Returns ``(rhs, V)``: ``rhs = a^T (v_aux,sat - v_prev) - eps_L z^T z`` (before the row's
    normalisation) and ``V = z^T P_L z``. Only the structurally nonzero entries of ``A`` are written
    (``A`` is zeroed once by the caller). With ``data.shape`` every use of ``z`` (cost, ``v_aux``,
    ``a``, ``V``) is the shaped ``z_s`` (:func:`shape_error`).
    """
    if data.shape:
        z = shape_error(z, data.brake_alpha, data.kappa)
    A, b, f = qp.A, qp.b, qp.f
    N_u = data.N_u
    G, G_pinv = data.G, data.G_pinv
    nw = G_pinv.shape[0]
    Kz, Kv, P_L = data.K_z, data.K_v, data.P_L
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
    c_rate = np.empty(nw)  # c - w_prev: the offset of the first move's rate rows
    for j in range(nw):
        for k in range(3):
            WDinv[j, k] = G_pinv[j, 0] * D_inv[0, k] + G_pinv[j, 1] * D_inv[1, k] + G_pinv[j, 2] * D_inv[2, k]
        c[j] = (WDinv[j, 0] * (v_prev[0] - E_eff[0]) + WDinv[j, 1] * (v_prev[1] - E_eff[1])
                + WDinv[j, 2] * (v_prev[2] - E_eff[2]))
        w_prev = G_pinv[j, 0] * u_prev[0] + G_pinv[j, 1] * u_prev[1] + G_pinv[j, 2] * u_prev[2]
        c_rate[j] = c[j] - w_prev
    for r in range(nv):
        s = 0.0
        for k in range(6):
            s += Kz[r, k] * z[k]
        for k in range(3):
            s += Kv[r, k] * v_prev[k]
        f[r] = s
    fill_move_rows(A, WDinv, N_u, data.rate_rows)
    fill_move_bounds(b, data.box_limit, c, data.rate_limit, c_rate, N_u, data.rate_rows)
    # saturated auxiliary law (docs/model.md §4.5): v_aux,sat = E + D box_sat(D^-1 (v_aux - E))
    r3 = np.empty(3)
    for k in range(3):
        r3[k] = -data.K_e * z[k] - data.K_edot * z[3 + k] - E_eff[k]
    u_aux = np.empty(3)
    for k in range(3):
        u_aux[k] = D_inv[k, 0] * r3[0] + D_inv[k, 1] * r3[1] + D_inv[k, 2] * r3[2]
    u_sat = box_saturate(u_aux, G, G_pinv, data.tau_max)
    v_aux_sat = lyap.v_aux_sat
    for k in range(3):
        v_aux_sat[k] = E_eff[k] + D[k, 0] * u_sat[0] + D[k, 1] * u_sat[1] + D[k, 2] * u_sat[2]
    a = lyap.a
    V = 0.0
    zz = 0.0
    for i in range(6):
        pz = 0.0
        for k in range(6):
            pz += P_L[i, k] * z[k]
        V += z[i] * pz
        zz += z[i] * z[i]
        if i >= 3:
            a[i - 3] = 2.0 * pz
    rhs = 0.0
    for k in range(3):
        rhs += a[k] * (v_aux_sat[k] - v_prev[k])
    rhs -= data.eps_L * zz
    if data.lyapunov:
        r = (4 if data.rate_rows else 2) * N_u * nw
        na = np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        if na > 1e-200:
            A[r, 0] = a[0] / na
            A[r, 1] = a[1] / na
            A[r, 2] = a[2] / na
            bn = rhs / na
            b[r] = bn + LYAP_ROW_SLACK * (1.0 + abs(bn))
        else:  # z = 0: the row is void
            A[r, 0] = 0.0
            A[r, 1] = 0.0
            A[r, 2] = 0.0
            b[r] = 1.0
    return rhs, V


@by_reference
@njit(**KERNEL)
def assemble_qp_at_state(qp, lyap, data, model, sigma, omega, eta, eta_dot, h_w, v_prev, u_prev, eso_state, with_xi,
                         omega_RN_B, domega_RN_B):
    """FBL terms on the tracking error (:func:`~flexsat.control.fbl.fbl_tracking_terms` of the
    :class:`~flexsat.control.fbl.NominalModelData` ``model``; ``sigma`` is ``sigma_BR``, ``omega`` the
    body rate ``omega_BN_B``, ``omega_RN_B``, ``domega_RN_B`` the reference feed-forward, zero when
    regulating) and :func:`assemble_qp` in one compiled call.

    Writes ``lyap.z = [sigma; G(sigma) omega_BR]``; ``E_eff = E + xi_hat`` with the prior ESO estimate
    ``xi_hat`` of ``eso_state`` (:func:`~flexsat.control.eso.eso_estimate`) when ``with_xi`` (the ESO is
    on), else ``E``. Returns ``(rhs, V)`` of :func:`assemble_qp`.
    """
    E, D, D_inv, ydot, u_p = fbl_tracking_terms(model, sigma, omega, eta, eta_dot, h_w, omega_RN_B, domega_RN_B)
    if with_xi:
        xi_hat = eso_estimate(eso_state)
        for k in range(3):
            E[k] += xi_hat[k]
    z = lyap.z
    for k in range(3):
        z[k] = sigma[k]
        z[3 + k] = ydot[k]
    return assemble_qp(qp, lyap, data, z, v_prev, u_prev, E, D)


class LMPCRun(NamedTuple):
    """Everything the MPC step's compiled kernels (:func:`lmpc_solve_step`, :func:`lmpc_step_at_state` and the
    fallback chain's steps :func:`lmpc_branch0_done`, :func:`lmpc_branch1_done`, :func:`lmpc_finish_step`) read and
    write, passed as one :class:`~flexsat.handles.RunHandle` (built by :class:`LMPC`; the arrays are its own).

    qp, lyap, data : :class:`~flexsat.control.mpc_core.QPBuffers`, :class:`LyapunovBuffers`, :class:`LMPCData`.
    Hdata, params, max_iter : the active-set solver's ``[H, L^-1, L^-T]``, tolerances and iteration cap
    (``-1``: ``10 (n + m)``, :class:`~flexsat.qp.active_set.ActiveSetSolver`).   fw, fm, iw : its work arrays.
    x0_none (n,) : zeros (the start point of a cold solve, not read).   x (n,), lam (m,), info : the last
    solve's point, multipliers and ``info`` (``[status code, iterations, rows, ...]``,
    :func:`~flexsat.qp.active_set.active_set_kernel`).   active (max(n, m),) int64 : its rows (``active[:info[2]]``;
    the certified solve writes at most ``n``, another backend's answer may hold more).   x_ref (n,),
    w_ref (n,) int64 : the refinement pass's start.
    row_support (m, 2), keep1 (m1,), rs1 (m1, 2), full_to_1 (m,), shift (m,) int64 : the layout
    (:class:`~flexsat.control.mpc_core.ConstraintLayout`; branch 1 keeps the rows ``keep1``, ``full_to_1`` maps a
    row to its branch-1 index or -1).   A1 (m1, n), b1 (m1,), w1 (m,) int64 : the branch-1 QP and its warm rows.
    act_full (max(n, m),) int64 : the applied solution's active rows.   chain (5,) int64 : the fallback chain's
    state ``[branch, accepted, n_active, iterations, branch-1 warm rows]`` (:data:`CHAIN_BRANCH` ...).
    warm_x (n,), warm_act (m,) int64, warm_n (4,) int64 : the warm start, the only copy of it (``warm_n =
    [present, has x, rows, has rows]``; :class:`~flexsat.control.mpc_core.CondensedMPC` builds its
    :class:`~flexsat.qp.WarmStart` from them).   v (3,) : the step's virtual input.
    rec (8,) : its record ``[t, status code, iterations, n_active, branch, solve time s, V, lyapunov_active]``.
    """

    qp: object
    lyap: object
    data: object
    Hdata: np.ndarray
    params: np.ndarray
    max_iter: int
    fw: np.ndarray
    fm: np.ndarray
    iw: np.ndarray
    x0_none: np.ndarray
    x: np.ndarray
    lam: np.ndarray
    active: np.ndarray
    info: np.ndarray
    x_ref: np.ndarray
    w_ref: np.ndarray
    row_support: np.ndarray
    keep1: np.ndarray
    rs1: np.ndarray
    full_to_1: np.ndarray
    shift: np.ndarray
    A1: np.ndarray
    b1: np.ndarray
    w1: np.ndarray
    act_full: np.ndarray
    chain: np.ndarray
    warm_x: np.ndarray
    warm_act: np.ndarray
    warm_n: np.ndarray
    v: np.ndarray
    rec: np.ndarray


#: Length of :attr:`LMPCRun.rec` (the fields :data:`flexsat.control.compiled.MPC_RECORD_FIELDS`).
REC_SIZE = len(MPC_RECORD_FIELDS)

#: The entries of :attr:`LMPCRun.chain`: the branch of the step (0, 1, 2), whether a QP solution was accepted,
#: the applied solution's active rows (in ``act_full``), the iterations of the step's solves and how many warm
#: rows of ``w1`` branch 1 starts from.
CHAIN_BRANCH, CHAIN_ACCEPTED, CHAIN_N_ACTIVE, CHAIN_ITERATIONS, CHAIN_Q1 = 0, 1, 2, 3, 4
CHAIN_SIZE = 5

@njit(**BORROW_HELPER)  # (passing the payload to a reference-counted helper: +0.5 us per MPC step)
def _branch0_done(p):
    """The fallback chain (docs/model.md §4.6) after branch 0, the full QP, was solved into the
    :class:`LMPCRun` ``p`` (``x``, ``active`` and ``info``'s status code, iterations and rows, by the certified
    solve of :func:`lmpc_solve_step` or by :meth:`LMPC._solve_chain` from another backend's answer).

    Optimal (status code 0): the solution is accepted (its rows into ``act_full``). Else, if the layout has rate
    rows, branch 1 is prepared: ``A1``, ``b1`` = the rows ``keep1`` of ``qp`` (the move-0 rate rows dropped) and
    ``w1[:chain[CHAIN_Q1]]`` = the warm start's rows mapped through ``full_to_1`` (rows of move 0's rate blocks
    dropped; the same start point ``warm_x``). Returns whether branch 1 is to be solved."""
    info, ch = p.info, p.chain
    ch[CHAIN_BRANCH] = 0
    ch[CHAIN_ACCEPTED] = 0
    ch[CHAIN_N_ACTIVE] = 0
    ch[CHAIN_ITERATIONS] = int(info[1])
    ch[CHAIN_Q1] = 0
    if int(info[0]) == 0:
        nact = int(info[2])
        act_full, active = p.act_full, p.active
        for i in range(nact):
            act_full[i] = active[i]
        ch[CHAIN_ACCEPTED] = 1
        ch[CHAIN_N_ACTIVE] = nact
        return False
    if not p.data.rate_rows:
        return False
    A, b = p.qp.A, p.qp.b
    keep = p.keep1
    A1, b1, w1 = p.A1, p.b1, p.w1
    ncol = A.shape[1]
    for r in range(keep.shape[0]):
        row = keep[r]
        for c in range(ncol):
            A1[r, c] = A[row, c]
        b1[r] = b[row]
    wn = p.warm_n
    q0 = wn[2] if wn[0] != 0 else 0
    warm_act = p.warm_act
    f1 = p.full_to_1
    q1 = 0
    for i in range(q0):
        mm = f1[warm_act[i]]
        if mm >= 0:
            w1[q1] = mm
            q1 += 1
    ch[CHAIN_Q1] = q1
    return True


@njit(**BORROW_HELPER)
def _branch1_done(p):
    """The fallback chain after branch 1 (the QP ``A1``, ``b1`` of :func:`_branch0_done`) was solved into
    ``p`` (as branch 0): its iterations are added; optimal, its rows mapped back to the full QP's
    (``keep1``) are accepted."""
    info, ch = p.info, p.chain
    ch[CHAIN_ITERATIONS] += int(info[1])
    ch[CHAIN_BRANCH] = 1
    if int(info[0]) == 0:
        nact = int(info[2])
        act_full, active, keep = p.act_full, p.active, p.keep1
        for i in range(nact):
            act_full[i] = keep[active[i]]
        ch[CHAIN_ACCEPTED] = 1
        ch[CHAIN_N_ACTIVE] = nact


@njit(**BORROW_HELPER)
def _finish_step(p, t, v_prev, rhs, V, solve_time):
    """The end of the step on ``p`` after the chain's last solve: ``v = v_prev + dv_0`` of the accepted solution
    and the warm start of the next step (the solution and its rows shifted one move,
    :func:`~flexsat.control.mpc_core.shift_warm_start_into`), or branch 2: ``v = v_aux,sat`` (read from ``lyap``)
    and no warm start; then whether the Lyapunov row is active at ``v`` (``rhs`` and ``a`` of the assembly) and
    the record ``rec`` (:class:`LMPCRun`; the status is the last solve's, ``solve_time`` in s)."""
    data, lyap, ch = p.data, p.lyap, p.chain
    wn = p.warm_n
    v = p.v
    branch = ch[CHAIN_BRANCH]
    nact = ch[CHAIN_N_ACTIVE]
    if ch[CHAIN_ACCEPTED] != 0:
        x = p.x
        for k in range(3):
            v[k] = v_prev[k] + x[k]
        # the warm start of the next step
        q = shift_warm_start_into(x, p.act_full, nact, p.shift, p.warm_x, p.warm_act)
        wn[0] = 1
        wn[1] = 1
        wn[2] = q
        wn[3] = 1
    else:
        branch = 2
        for k in range(3):
            v[k] = lyap.v_aux_sat[k]
        wn[0] = 0
        nact = 0
    ch[CHAIN_BRANCH] = branch
    ch[CHAIN_N_ACTIVE] = nact
    lyap_active = False
    if data.lyapunov:
        a = lyap.a
        slack = rhs - (a[0] * (v[0] - v_prev[0]) + a[1] * (v[1] - v_prev[1]) + a[2] * (v[2] - v_prev[2]))
        lyap_active = slack <= 1e-9 * (1.0 + abs(rhs) + abs(a[0]) + abs(a[1]) + abs(a[2]))
    rec = p.rec  # the structured record (flexsat.control.compiled.REC names its columns)
    rec[REC.t] = t
    rec[REC.status] = p.info[0]
    rec[REC.iterations] = ch[CHAIN_ITERATIONS]
    rec[REC.active_set_size] = nact
    rec[REC.branch] = branch
    rec[REC.solve_time] = solve_time
    rec[REC.V] = V
    rec[REC.lyapunov_active] = 1.0 if lyap_active else 0.0


@njit(**KERNEL)
def lmpc_branch0_done(h):
    """:func:`_branch0_done` on the payload of the :class:`LMPCRun` handle ``h`` (the Python path,
    :meth:`LMPC._solve_chain`; :func:`lmpc_solve_step` calls it on its payload)."""
    return _branch0_done(h.payload)


@njit(**KERNEL)
def lmpc_branch1_done(h):
    """:func:`_branch1_done` on the payload of the :class:`LMPCRun` handle ``h`` (as :func:`lmpc_branch0_done`)."""
    _branch1_done(h.payload)


@njit(**KERNEL)
def lmpc_finish_step(h, t, v_prev, rhs, V, solve_time):
    """:func:`_finish_step` on the payload of the :class:`LMPCRun` handle ``h`` (as :func:`lmpc_branch0_done`)."""
    _finish_step(h.payload, t, v_prev, rhs, V, solve_time)


@by_reference
@njit(**KERNEL)
def lmpc_solve_step(h, t, v_prev, rhs, V):
    """Solve the QP in ``qp``, run the fallback chain (docs/model.md §4.6) and shift the warm start, in one
    compiled call on the :class:`LMPCRun` handle ``h`` (:meth:`LMPC.step`).

    The certified solve (:func:`~flexsat.qp.active_set.certified_solve` on the handle's workspace) of branch 0,
    the full QP, warm from the shifted solution and active set of the last step (or cold); then the chain's
    steps, the one implementation that the Python path of another backend or ``record_qps``
    (:meth:`LMPC._solve_chain`) runs too (through :func:`lmpc_branch0_done`, :func:`lmpc_branch1_done`,
    :func:`lmpc_finish_step`; here on the payload directly): :func:`_branch0_done` (accept, or prepare branch 1:
    the QP without the rate rows of move 0, warm-started with the same point and the mapped rows), the certified
    solve of branch 1 and :func:`_branch1_done` (accept, or branch 2), and :func:`_finish_step` (``p.v`` =
    ``v_prev + dv_0`` or ``v_aux,sat`` with the warm start dropped, the warm start, the Lyapunov-activity test,
    the record ``p.rec``; the solve time is the ``CLOCK_MONOTONIC`` time of the certified solves, the
    branch-1 copy of the rows excluded). ``v_aux,sat`` and the Lyapunov row ``a`` are read from ``lyap``.
    Returns the QP kernel's input flags (0; otherwise nothing but ``qp`` and ``info`` was changed and
    :class:`LMPC` raises the solver's ``ValueError``).
    """
    p = h.payload
    qp = p.qp
    f, A, b = qp.f, qp.A, qp.b
    wn = p.warm_n
    warm = wn[0] != 0
    has_x = warm and wn[1] != 0
    q0 = wn[2] if warm else 0
    x0 = p.warm_x if has_x else p.x0_none
    n = f.shape[0]
    m = b.shape[0]
    t0 = monotonic_ns()
    flags = certified_solve(p.Hdata, f, A, b, p.row_support, x0, has_x, p.warm_act[:q0], p.params,
                            p.max_iter if p.max_iter > 0 else 10 * (n + m), p.x, p.lam, p.active, p.info, p.fw, p.fm,
                            p.iw, p.x0_none, p.x_ref, p.w_ref)
    solve_ns = monotonic_ns() - t0
    if flags != 0:
        return flags
    if _branch0_done(p):
        b1 = p.b1
        m1 = b1.shape[0]
        t0 = monotonic_ns()
        flags = certified_solve(p.Hdata, f, p.A1, b1, p.rs1, x0, has_x, p.w1[:p.chain[CHAIN_Q1]], p.params,
                                p.max_iter if p.max_iter > 0 else 10 * (n + m1), p.x, p.lam, p.active, p.info, p.fw,
                                p.fm, p.iw, p.x0_none, p.x_ref, p.w_ref)
        solve_ns += monotonic_ns() - t0
        if flags != 0:
            return flags
        _branch1_done(p)
    _finish_step(p, t, v_prev, rhs, V, solve_ns * 1e-9)
    return 0


@by_reference
@njit(**KERNEL)
def lmpc_step_at_state(h, t, model, sigma, omega, eta, eta_dot, h_w, v_prev, u_prev, eso_state, with_xi, omega_RN_B,
                       domega_RN_B):
    """One whole LMPC step from a measured state, compiled: :func:`assemble_qp_at_state` into the
    buffers of the :class:`LMPCRun` handle ``h``, then :func:`lmpc_solve_step`. The one implementation of
    the step, called by :meth:`LMPC.step_at_state` (the controller's Python path) and by the closed
    loop's compiled periods (:mod:`flexsat.fused`). Returns the input flags of :func:`lmpc_solve_step`."""
    p = h.payload
    rhs, V = assemble_qp_at_state(p.qp, p.lyap, p.data, model, sigma, omega, eta, eta_dot, h_w, v_prev, u_prev,
                                  eso_state, with_xi, omega_RN_B, domega_RN_B)
    return lmpc_solve_step(h, t, v_prev, rhs, V)


class LMPC(CondensedMPC, ResolvedKernels):
    """Condensed Lyapunov MPC of docs/model.md §4 (interface of docs/model.md §10: ``step(z, v_prev, u_prev, E, D)``).

    Parameters
    ----------
    config : horizons ``N_p, N_u``, ``t_s``, weights ``Q (6,)``, ``R (3,)``, gains
        ``K_e, K_edot``, ``du_max``, ``discretization``, ``lyapunov``, ``eps_L``,
        ``rate_rows`` and ``qp_backend``.
    allocation : wheel set whose per-wheel limit ``tau_max`` defines the torque box.
    record_qps : keep every QP attempted in :attr:`records` (:class:`QPRecord`).
    brake_alpha : (3,) per-axis braking authority (:func:`braking_authority`) of the braking-distance
        shaping (module docstring), the robust variant; ``None``: no shaping (the paper's LMPC).

    The set-up (prediction, cost, Lyapunov matrix, the solver's factor of ``H``) runs inside
    :func:`~flexsat.blas.single_threaded_blas`. The compiled assembly reads :attr:`data`
    (:class:`LMPCData`) and fills :attr:`qp`.
    """

    def __init__(self, config: ControllerConfig, allocation: WheelAllocation, *, record_qps: bool = False,
                 brake_alpha: np.ndarray | None = None):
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
        with single_threaded_blas():
            self.A_d, self.B_d = discretize(self.t_s, config.discretization)
            self.Psi, self.Gamma, self.Theta = prediction_matrices(self.A_d, self.B_d, N_p, N_u)
            H, K_z, K_v = cost_matrices(self.Psi, self.Gamma, self.Theta, Q, R, N_p, N_u)
            P_L = np.ascontiguousarray(lyapunov_matrix(config.K_e, config.K_edot))
            layout = ConstraintLayout(N_u, allocation.n_wheels, bool(config.rate_rows), bool(config.lyapunov))
            super().__init__(H, K_z, K_v, layout, config.qp_backend, record_qps=record_qps)
        nw = allocation.n_wheels
        self.data = LMPCData(
            K_z=K_z, K_v=K_v, P_L=P_L, G=allocation.G, G_pinv=allocation.G_pinv,
            box_limit=np.full(nw, float(allocation.tau_max)), rate_limit=np.full(nw, float(config.du_max)),
            N_u=N_u, rate_rows=bool(config.rate_rows), lyapunov=bool(config.lyapunov),
            tau_max=float(allocation.tau_max), K_e=float(config.K_e), K_edot=float(config.K_edot),
            eps_L=float(config.eps_L), shape=brake_alpha is not None,
            brake_alpha=np.ascontiguousarray(np.zeros(3) if brake_alpha is None else brake_alpha, dtype=float),
            kappa=unconstrained_move_ratio(H, K_z, K_v) if brake_alpha is not None else 1.0)
        self.lyap = LyapunovBuffers(z=np.zeros(6), v_aux_sat=np.zeros(3), a=np.zeros(3))
        self._compiled = isinstance(self.solver, ActiveSetSolver)
        self._run = self._make_run()
        self._resolve_kernels()

    def _make_run(self) -> LMPCRun:
        """The :class:`LMPCRun` of the compiled step, on this MPC's buffers and its solver's data and work
        arrays (another backend's MPC gets an own active-set factor: the closed loop's compiled periods take
        the handle's type, the step itself then runs the Python path)."""
        s = self.solver if self._compiled else ActiveSetSolver(self.H)
        n, m = 3 * self.N_u, self.layout.n_rows
        s._ensure(m)  # the workspace the solver's first solve would size (for m rows)
        keep = np.ascontiguousarray(self.layout.keep_branch1, dtype=np.int64)
        row_support = np.ascontiguousarray(self._row_support, dtype=np.int64)
        full_to_1 = np.full(m, -1, dtype=np.int64)
        full_to_1[keep] = np.arange(keep.size)
        return LMPCRun(
            qp=self.qp, lyap=self.lyap, data=self.data, Hdata=s._Hdata, params=s._params,
            max_iter=-1 if s.max_iter is None else int(s.max_iter), fw=s._fw, fm=s._fm, iw=s._iw,
            x0_none=np.zeros(n), x=np.zeros(n), lam=np.zeros(m), active=np.zeros(max(n, m), dtype=np.int64),
            info=np.zeros(INFO_SIZE), x_ref=np.zeros(n), w_ref=np.zeros(n, dtype=np.int64),
            row_support=row_support, keep1=keep, rs1=np.ascontiguousarray(row_support[keep]), full_to_1=full_to_1,
            shift=np.ascontiguousarray(self._shift, dtype=np.int64), A1=np.zeros((keep.size, n)),
            b1=np.zeros(keep.size), w1=np.zeros(m, dtype=np.int64), act_full=np.zeros(max(n, m), dtype=np.int64),
            chain=np.zeros(CHAIN_SIZE, dtype=np.int64), warm_x=self._warm_x, warm_act=self._warm_act,
            warm_n=self._warm_n, v=np.zeros(3), rec=np.zeros(REC_SIZE))

    def _resolve_kernels(self) -> None:
        """The run handle (:class:`LMPCRun`; a handle does not pickle, so it is rebuilt here); the kernels
        of :meth:`step_at_state` and :meth:`step` are resolved on their first calls (they need the model's type)."""
        self._k_handle = make_handle(self._run)
        self._k_at_state = None
        self._k_step = None
        self._k_solve = None
        self._k_chain = None  # the chain's kernels on the handle (the Python path, _solve_chain)

    @property
    def compiled(self) -> bool:
        """Whether a step runs compiled (:func:`lmpc_step_at_state`): the own active-set solver and no QP
        recording (with ``record_qps`` or another backend the QPs are solved in Python through :attr:`solver`
        and the rest of the step runs the same compiled kernels, :meth:`_solve_chain`)."""
        return self._compiled and not self.record_qps

    @property
    def handle(self):
        """The :class:`~flexsat.handles.RunHandle` of :class:`LMPCRun` (for :func:`lmpc_step_at_state`)."""
        return self._k_handle

    @property
    def P_L(self) -> np.ndarray:
        return self.data.P_L

    def V(self, z) -> float:
        """Lyapunov function ``z^T P_L z``."""
        z = np.asarray(z, dtype=float)
        return float(z @ self.P_L @ z)

    # ------------------------------------------------------------------- step
    def build(self, z, v_prev, u_prev, E, D, xi_hat=None):
        """Assemble the QP of the step; returns ``(f, A, b, terms)`` (``A, b, f`` are the internal
        buffers :attr:`qp`, ``terms`` the :class:`LyapunovTerms` of :func:`assemble_qp`)."""
        E_eff = np.asarray(E, dtype=float) if xi_hat is None else np.asarray(E, dtype=float) + np.asarray(xi_hat, float)
        rhs, V = assemble_qp(
            self.qp, self.lyap, self.data,
            np.ascontiguousarray(z, dtype=float), np.ascontiguousarray(v_prev, dtype=float),
            np.ascontiguousarray(u_prev, dtype=float), np.ascontiguousarray(E_eff, dtype=float),
            np.ascontiguousarray(D, dtype=float),
        )
        terms = LyapunovTerms(v_aux_sat=self.lyap.v_aux_sat.copy(), a=self.lyap.a.copy(), rhs=rhs, V=V)
        return self.qp.f, self.qp.A, self.qp.b, terms

    def step(self, z, v_prev, u_prev, E, D, xi_hat=None, t: float = 0.0) -> tuple[np.ndarray, MPCRecord]:
        """One receding-horizon step (docs/model.md §4.6).

        Parameters
        ----------
        z : (6,) error state ``[e; e_dot]``.   v_prev : (3,) virtual input applied since the last step.
        u_prev : (3,) last applied (saturated) body torque, N m (rate rows).
        E, D : FBL terms at the current state (docs/model.md §3.2).   xi_hat : (3,) ESO estimate (``None``: 0).
        t : time stamp for the record, s.

        Returns
        -------
        v : (3,) virtual input to hold until the next step, ``v_{k-1} + dv_0`` (or ``v_aux,sat`` on branch 2).
        record : :class:`~flexsat.control.base.MPCRecord`.
        """
        z = np.array(z, dtype=float)
        v_prev = np.array(v_prev, dtype=float)
        terms = self.build(z, v_prev, u_prev, E, D, xi_hat)[3]
        if self.compiled:
            args = (self._k_handle, float(t), v_prev, float(terms.rhs), float(terms.V))
            if self._k_solve is None:
                self._k_solve = resolve_kernel(lmpc_solve_step, *args)
            return self._compiled_result(self._k_solve(*args), t, z)
        return self._solve_chain(t, z, v_prev, terms.rhs, terms.V)

    def step_at_state(self, t: float, model, sigma, omega, eta, eta_dot, h_w, v_prev, u_prev, eso_state,
                      with_xi: bool, omega_RN_B=None, domega_RN_B=None) -> tuple[np.ndarray, MPCRecord]:
        """:meth:`step` from a measured state: the FBL terms of ``model``
        (:class:`~flexsat.control.fbl.NominalModelData`) and the assembly in one compiled call
        (:func:`assemble_qp_at_state`), then the solve and the fallback chain.

        ``sigma, omega, eta, eta_dot, h_w`` are the arrays of
        :func:`~flexsat.control.base.measurement_arrays`, ``v_prev``, ``u_prev`` (3,) float
        arrays, ``eso_state`` the (12,) ESO state and ``with_xi`` a bool, the same types on every call
        (the kernel is resolved once, :func:`~flexsat.control.base.resolve_kernel`); ``v_prev`` must be
        an array the caller will not modify (it goes into the record); the ESO estimate of
        ``eso_state`` is added to ``E`` when ``with_xi``. When tracking, ``sigma`` is ``sigma_BR`` and
        ``omega_RN_B``, ``domega_RN_B`` the reference feed-forward of the measurement
        (:func:`~flexsat.control.base.tracking_arrays`; ``None``: zero, regulation).
        """
        lyap = self.lyap
        w = np.zeros(3) if omega_RN_B is None else omega_RN_B
        dw = np.zeros(3) if domega_RN_B is None else domega_RN_B
        if self.compiled:  # the one compiled step (lmpc_step_at_state), as the closed loop's compiled periods
            args = (self._k_handle, float(t), model, sigma, omega, eta, eta_dot, h_w, v_prev, u_prev, eso_state,
                    with_xi, w, dw)
            if self._k_step is None:
                self._k_step = resolve_kernel(lmpc_step_at_state, *args)
            return self._compiled_result(self._k_step(*args), t, lyap.z.copy())
        args = (self.qp, lyap, self.data, model, sigma, omega, eta, eta_dot, h_w, v_prev, u_prev, eso_state, with_xi,
                w, dw)
        if self._k_at_state is None:
            self._k_at_state = resolve_kernel(assemble_qp_at_state, *args)
        rhs, V = self._k_at_state(*args)
        return self._solve_chain(t, lyap.z.copy(), v_prev, rhs, V)

    def _compiled_result(self, flags: int, t: float, z: np.ndarray):
        """``(v, record)`` of a compiled step from :attr:`LMPCRun.v` and :attr:`LMPCRun.rec`; the solver's
        ``ValueError`` if the QP data were rejected (``flags``, :func:`~flexsat.qp.active_set.active_set_kernel`)."""
        if flags:
            _raise_input_flags(int(flags), self.layout.n_rows)
        return self._result(t, z, None)

    def _result(self, t: float, z: np.ndarray, status: str | None):
        """``(v, record)`` of the step from :attr:`LMPCRun.v` and :attr:`LMPCRun.rec`; the record's status is
        ``status`` (the Python path: the backend's own string) or, ``None``, the name of the code in the record."""
        r = self._run.rec.tolist()
        st, its, na, br, st_time, V, la = (r[REC.status], r[REC.iterations], r[REC.active_set_size], r[REC.branch],
                                           r[REC.solve_time], r[REC.V], r[REC.lyapunov_active])
        v = self._run.v.copy()
        rec = make_mpc_record(float(t), STATUS_CODES[int(st)] if status is None else status, int(its), int(na),
                              int(br), st_time, V, bool(la), v.copy(), z)
        return v, rec

    def _put_solution(self, sol) -> None:
        """Write a backend's :class:`~flexsat.qp.QPSolution` into the handle's arrays as the certified solve
        writes its own: ``x``, ``active[:q]`` and ``info[:3] = [status code, iterations, q]`` (the code of
        :data:`~flexsat.qp.active_set.STATUS_CODES`; a status outside them counts as not optimal, code 2)."""
        p = self._run
        if sol.x is not None:
            p.x[:] = sol.x
        act = np.asarray(sol.active, dtype=np.int64).reshape(-1)
        p.active[:act.size] = act
        p.info[0] = _STATUS_CODE.get(str(sol.status), 2)
        p.info[1] = int(sol.iterations)
        p.info[2] = act.size

    def _solve_chain(self, t: float, z: np.ndarray, v_prev: np.ndarray, rhs: float, V: float):
        """The step after the assembly when the QPs are solved in Python (``record_qps`` or another backend):
        each QP of the fallback chain through :attr:`solver` (:meth:`_solve`, timed with
        ``time.perf_counter`` and recorded when recording), its answer written into the handle
        (:meth:`_put_solution`), and between and after the solves the chain's compiled kernels that
        :func:`lmpc_solve_step` runs (:func:`lmpc_branch0_done`, :func:`lmpc_branch1_done`,
        :func:`lmpc_finish_step`): one implementation of the chain, the warm start and the record. The
        warm start passed to the backend is built from the handle's arrays."""
        p = self._run
        h = self._k_handle
        if self._k_chain is None:
            self._k_chain = (resolve_kernel(lmpc_branch0_done, h), resolve_kernel(lmpc_branch1_done, h),
                             resolve_kernel(lmpc_finish_step, h, 0.0, p.v, 0.0, 0.0, 0.0))
        k_branch0, k_branch1, k_finish = self._k_chain
        f, A, b = self.qp.f, self.qp.A, self.qp.b
        warm = self._warm  # a WarmStart of copies of the handle's warm start (None: cold)
        sol, solve_time = self._solve(t, 0, f, A, b, warm, p.row_support)
        self._put_solution(sol)
        if k_branch0(h):
            warm1 = None
            if warm is not None:  # the same point, the rows mapped by lmpc_branch0_done
                warm1 = WarmStart(x=warm.x, active=None if warm.active is None else p.w1[:p.chain[CHAIN_Q1]].copy())
            sol, dt = self._solve(t, 1, f, p.A1, p.b1, warm1, p.rs1)
            solve_time += dt
            self._put_solution(sol)
            k_branch1(h)
        # (a fresh float64 array: the resolved entry point does not check its argument types)
        k_finish(h, float(t), np.array(v_prev, dtype=float), float(rhs), float(V), float(solve_time))
        return self._result(t, z, str(sol.status))


#: The status code of each name of :data:`~flexsat.qp.active_set.STATUS_CODES` (the Python path's answers).
_STATUS_CODE = {name: code for code, name in STATUS_CODES.items()}
