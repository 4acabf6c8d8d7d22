"""ref[17]-style baseline (reconstructed): kinematic MPC outer loop + fixed-time SMC inner loop (docs/model.md §7).

**This is a reconstruction, not a reproduction.** Ref. [17] (Khodaverdian &
Malekzadeh 2023) was not accessible; its structure is taken from the paper's
description and every detail is a [C] choice of docs/model.md §7, made here into a *fair,
competent* competitor (docs/deviations.md). Label every plot and table
"ref[17]-style baseline (reconstructed)". The docs/model.md §7 literal design is kept as
:func:`spec_literal_baseline`.

Outer loop, every ``t_s = baseline.t_s`` (a condensed QP solved with the same QP
layer as the hybrid controller, :func:`flexsat.qp.make_solver`)::

    w = sigma_dot = G(sigma) omega_d,   w_{k-1} := G(sigma_k) omega_d,k-1   (re-mapped every step)
    foh: sigma_{k+1} = sigma_k + t_s (w_{k-1} + w_k) / 2      zoh: sigma_{k+1} = sigma_k + t_s w_k
    min  sum_{j=1..N_p} |sigma_{k+j}|^2_{Q_o} + sum_{l<N_u} |dw_{k+l}|^2_{R_o}
    s.t. |G(sigma_k)^-1 w_{k+i}|_inf <= omega_max                 (rate box, every move)
         |G(sigma_k)^-1 dw_{k+i}|     <= alpha_max t_s  per axis  (acceleration box, every move)
    omega_d,k = G(sigma_k)^-1 w_k

The acceleration bound comes from the *nominal* model only: every body
acceleration in the box ``|omega_dot_j| <= alpha_max,j`` needs at most
``accel_margin tau_max`` per wheel on the nominal rigid inertia ``J_b``
(:func:`acceleration_limits`). It makes the plan one the inner loop can follow:
without it the rate command reverses long before the wheels have reached it (on
the faulted J17 plant ~13 s to reach 0.05 rad/s) and the loop limit-cycles. The
horizon ``N_u t_s`` (25 s) is longer than the longest stop ``omega_max /
alpha_max`` (20.8 s on the J17 plant; a shorter one is logged as a warning) so
that the plan always contains the deceleration. With ``Q_o = I``, ``R_o = 0.1 I``
and ``t_s = 0.5 s`` the unconstrained small-signal loop has ``omega_n = 2.5
rad/s``, damping 0.68; large slews are shaped by the rate and acceleration
boxes (near time-optimal for the planned authority). Because
``w_{k-1}`` is re-mapped from the body-rate command, ``dw = 0`` is always
feasible (the QP never becomes infeasible, also across a shadow-set switch).

Between outer samples the command is either ramped (``rate_hold = "foh"``,
default)::

    omega_d(t) = omega_d,k-1 + (t - t_k) omega_d_dot,   omega_d_dot = (omega_d,k - omega_d,k-1) / t_s

(continuous, with the exact feedforward; the prediction above uses the same
hold), or held (``"zoh_filter"``, spec literal) with ``omega_d_dot`` the
difference quotient low-pass filtered with ``tau_filter`` (exact first-order
hold at ``dt_c``).

Inner loop, every ``dt_c`` (one compiled call), with ``s = omega - omega_d``::

    u_c = -N(x) + M omega_d_dot - M [k1 sig_phi^a(s) + k2 sig^b(s)] - k3 tanh(s / eps)
    sig^p(s) = |s|^p sign(s);   sig_phi^a(s) = sig^a(s) for |s| >= phi_bl,  s phi_bl^(a-1) inside
    (element-wise); then the per-wheel allocation and saturation

(nominal reaching time to the boundary layer ``T <= 1/(k1 (1-a)) + 1/(k2 (b-1))``,
Polyakov 2012 [R]; inside it the ``a`` term is linear with gain ``k1 phi_bl^(a-1)``,
so the loop is practically fixed-time stable and free of the discrete-time
chattering that ``|s|^a`` (infinite gain at ``s = 0``) causes at ``dt_c``;
``phi_bl = 0`` restores the pure law). ``N(x)`` and ``M`` are the nominal ones of
:mod:`flexsat.control.fbl` (same physics kernel as the plant); the piezo loop is
the same as the hybrid controller's (docs/model.md §2.4).

Tracking (docs/guidance.md): ``sigma`` above is the tracking error ``sigma_BR`` of the measurement and
``omega_d`` the commanded rate of B relative to R; the inner loop commands the body rate
``omega_d + omega_RN_B`` with ``s = omega_BR - omega_d`` and the feed-forward
``omega_d_dot + domega_RN_B - omega x omega_RN_B`` (its B-frame derivative). The rate box
``omega_max`` bounds the rate relative to the reference. With a zero reference this is the law above.

Fields of :class:`~flexsat.control.base.ControlOutput` for this controller:
``v`` is the desired body rate ``omega_d`` applied at this update (rad/s),
``v_eff`` the nominal ``y_ddot = E + D u_c`` produced by the applied torque,
``xi_hat = 0``. In :class:`~flexsat.control.base.MPCRecord`:
``z = [sigma; G(sigma) omega]``, ``v = omega_d,k`` (the new outer command),
``V = sigma^T Q_o sigma``, ``lyapunov_active = False``, ``branch`` 0 (QP
solved) or 2 (QP failed: the previous ``omega_d`` is held, clipped to
``omega_max``).
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from numba import njit

from flexsat.attitude import mrp_G, mrp_G_inv
from flexsat.blas import single_threaded_blas
from flexsat.control.allocation import allocate_saturate
from flexsat.control.base import (
    ControlOutput,
    Measurement,
    ResolvedKernels,
    make_control_output,
    make_mpc_record,
    pack_output,
    resolve_kernel,
    split_output,
    tracking_arrays,
)
from flexsat.control.fbl import NominalModel, fbl_tracking_terms, matvec
from flexsat.control.compiled import (
    REC,
    UPDATE_OK,
    UPDATE_PYTHON,
    UPDATE_RECORDED,
    CompiledUpdate,
    control_arrays,
    measurement_arrays_of,
)
from flexsat.control.hybrid import mpc_ratio
from flexsat.control.mpc_core import (
    CondensedMPC,
    ConstraintLayout,
    cost_matrices,
    fill_move_bounds,
    fill_move_rows,
    prediction_matrices,
    shift_warm_start_into,
)
from flexsat.dynamics.model import nonlinear_term
from flexsat.handles import make_handle
from flexsat.jit import HELPER, KERNEL, by_reference
from flexsat.qp.active_set import INFO_SIZE, STATUS_CODES, ActiveSetSolver, _raise_input_flags, certified_solve
from flexsat.qp.timing import monotonic_ns
from flexsat.params import BaselineConfig, ControllerConfig, ParameterError, Piezo, Spacecraft, Wheels

__all__ = [
    "BaselineController",
    "BaselineState",
    "SMCParameters",
    "KinematicMPCData",
    "KinematicMPC",
    "smc_inner_update",
    "assemble_kinematic_qp",
    "kinematic_step",
    "baseline_update",
    "KinematicRun",
    "BaselineKernelState",
    "kinematic_prediction",
    "acceleration_limits",
    "spec_literal_baseline",
    "SPEC_LITERAL",
]

log = logging.getLogger(__name__)

#: The docs/model.md §7 literal design (every value as printed there; ``t_s``, ``N_p``, ``N_u`` are the
#: shared ``controller`` values). It limit-cycles on the faulted J17 plant (S4) and chatters
#: at rest; kept for comparison (docs/deviations.md).
SPEC_LITERAL = dict(
    Q_o=(1.0, 1.0, 1.0), R_o=(0.1, 0.1, 0.1), omega_max=0.05, k1=0.5, k2=0.5, a=0.5, b_exp=1.5, k3=0.5,
    eps=0.01, tau_filter=0.5, t_s=0.1, N_p=10, N_u=10, accel_margin=0.0, phi_bl=0.0, rate_hold="zoh_filter",
)


def spec_literal_baseline(**overrides) -> BaselineConfig:
    """:class:`~flexsat.params.BaselineConfig` of the docs/model.md §7 literal design (:data:`SPEC_LITERAL`),
    with ``overrides`` applied (unknown names raise ``TypeError``)."""
    kw = dict(SPEC_LITERAL)
    kw["Q_o"], kw["R_o"] = np.array(kw["Q_o"]), np.array(kw["R_o"])
    return replace(BaselineConfig(**kw), **overrides)


class BaselineState(NamedTuple):
    """The baseline's memory, updated in place by :func:`smc_inner_update` and the outer step.

    omega_d : (3,) body-rate command applied at the next update, rad/s (``foh``: the ramp's current
    value, advanced by ``dt_c omega_d_dot_raw`` after each update).   omega_d_dot_raw : (3,) difference
    quotient of the outer commands, rad/s^2.   omega_d_dot : (3,) the feedforward used (``foh``: the raw
    one; ``zoh_filter``: low-pass filtered).   u_prev : (3,) last applied body torque, N m.
    """

    omega_d: np.ndarray
    omega_d_dot_raw: np.ndarray
    omega_d_dot: np.ndarray
    u_prev: np.ndarray


class SMCParameters(NamedTuple):
    """Gains of the fixed-time SMC inner loop (module docstring); built in :class:`BaselineController`.

    ``k1, k2, a, b_exp, k3, eps, phi_bl`` as :class:`~flexsat.params.BaselineConfig`;
    ``alpha = 1 - exp(-dt_c / tau_filter)`` (used when not ``foh``); ``foh``: first-order hold of the
    outer command; ``dt_c``: inner period, s.
    """

    k1: float
    k2: float
    a: float
    b_exp: float
    k3: float
    eps: float
    alpha: float
    phi_bl: float
    foh: bool
    dt_c: float


@njit(**KERNEL)
def _sig(s, p):
    return abs(s) ** p * (1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0))


@njit(**KERNEL)
def _sig_bl(s, p, phi):
    """``sig^p(s)`` outside ``|s| < phi``, the continuous linear ``s phi^(p-1)`` inside (``phi = 0``: pure)."""
    if abs(s) < phi:
        return s * phi ** (p - 1.0)
    return _sig(s, p)


@njit(**KERNEL)
def smc_inner_update(model, gains, state, sigma, omega, eta, eta_dot, h_w, omega_RN_B, domega_RN_B):
    """Fixed-time SMC inner update (module docstring), in place on the :class:`BaselineState` ``state``.

    Tracking (module docstring): ``sigma`` is ``sigma_BR``, ``omega`` the body rate; the sliding
    variable is ``s = omega_BR - omega_d`` and the feed-forward gains ``domega_RN_B - omega x omega_RN_B``
    (skipped when the reference feed-forward is exactly zero: regulation, today's arithmetic).

    ``model`` is :class:`~flexsat.control.fbl.NominalModelData`, ``gains`` :class:`SMCParameters`. With
    ``gains.foh`` the feedforward is ``omega_d_dot_raw`` exactly and ``omega_d`` is advanced by
    ``dt_c omega_d_dot`` after the update; otherwise ``omega_d_dot`` is the filtered zero-order hold.
    Returns one fresh array (:func:`~flexsat.control.base.pack_output`)
    ``[tau_cmd (n) | u_c | u_c_raw | omega_d | v_eff | xi_hat (= 0) | u_p]``.
    """
    g = gains
    E, D, D_inv, ydot, u_p = fbl_tracking_terms(model, sigma, omega, eta, eta_dot, h_w, omega_RN_B, domega_RN_B)
    Nx = nonlinear_term(omega, eta, eta_dot, h_w, u_p, model.J_b, model.delta, model.delta_p, model.c_diag,
                        model.k_diag, model.G)
    wdd = state.omega_d_dot
    wdd_raw = state.omega_d_dot_raw
    if g.foh:
        for k in range(3):
            wdd[k] = wdd_raw[k]
    else:  # low-pass filter of omega_d_dot (exact for a signal held over dt_c)
        for k in range(3):
            wdd[k] += g.alpha * (wdd_raw[k] - wdd[k])
    ff = False
    for k in range(3):
        if omega_RN_B[k] != 0.0 or domega_RN_B[k] != 0.0:
            ff = True
    wdd_b = wdd.copy()  # d/dt_B of the body-rate command omega_d + omega_RN_B
    if ff:
        wdd_b[0] += domega_RN_B[0] - (omega[1] * omega_RN_B[2] - omega[2] * omega_RN_B[1])
        wdd_b[1] += domega_RN_B[1] - (omega[2] * omega_RN_B[0] - omega[0] * omega_RN_B[2])
        wdd_b[2] += domega_RN_B[2] - (omega[0] * omega_RN_B[1] - omega[1] * omega_RN_B[0])
    r = np.empty(3)
    tanh_s = np.empty(3)
    wd = state.omega_d.copy()
    for k in range(3):
        s = (omega[k] - omega_RN_B[k]) - wd[k]
        r[k] = wdd_b[k] - g.k1 * _sig_bl(s, g.a, g.phi_bl) - g.k2 * _sig(s, g.b_exp)
        tanh_s[k] = np.tanh(s / g.eps)
    Mr = matvec(model.M, r)
    u_raw = np.empty(3)
    for k in range(3):
        u_raw[k] = -Nx[k] + Mr[k] - g.k3 * tanh_s[k]
    tau, u_c = allocate_saturate(u_raw, model.G, model.G_pinv, model.tau_max)
    Du = matvec(D, u_c)
    v_eff = np.empty(3)
    for k in range(3):  # loops, not array expressions (compile faster, same sums)
        v_eff[k] = E[k] + Du[k]
        state.u_prev[k] = u_c[k]
        if g.foh:
            state.omega_d[k] = wd[k] + g.dt_c * wdd_raw[k]
    return pack_output(tau, u_c, u_raw, wd, v_eff, np.zeros(3), u_p)


def acceleration_limits(J_b, G_pinv, tau_max: float, margin: float) -> np.ndarray:
    """Per-axis body-acceleration bound ``alpha_max`` (rad/s^2) of the outer loop (module docstring).

    ``alpha_max,j = rho tau_max / J_b,jj`` with ``rho = margin / max_i sum_j |(G^+ J_b)_ij| / J_b,jj``,
    so that every ``omega_dot`` with ``|omega_dot_j| <= alpha_max,j`` needs a rigid-body torque
    ``u = J_b omega_dot`` whose minimum-norm wheel allocation satisfies
    ``|G^+ u|_inf <= margin tau_max`` (the bound is attained on the worst wheel). Nominal ``J_b``,
    ``G``, ``tau_max`` only.
    """
    J_b = np.asarray(J_b, dtype=float)
    d = np.diag(J_b)
    W = np.abs(np.asarray(G_pinv, dtype=float) @ J_b)
    rho = float(margin) / float(np.max(W @ (1.0 / d)))
    return rho * float(tau_max) / d


def kinematic_prediction(t_s: float, N_p: int, N_u: int, hold: str = "foh"):
    """``(Psi, Gamma, Theta)`` of the kinematic model in incremental form (module docstring).

    ``zoh``: :func:`flexsat.control.lmpc.prediction_matrices` with ``A_d = I_3``, ``B_d = t_s I_3``,
    block ``(j, l)`` of ``Theta`` = ``(j - l) t_s I_3``. ``foh`` (``w`` ramps from ``w_{k+i-1}`` to
    ``w_{k+i}`` over move ``i``): the same ``Psi``, ``Gamma`` and block ``(j - l - 1/2) t_s I_3``
    for ``l < min(j, N_u)`` (``j`` 1-based).
    """
    Psi, Gamma, Theta = prediction_matrices(np.eye(3), t_s * np.eye(3), int(N_p), int(N_u))
    if hold == "foh":
        mask = np.zeros_like(Theta)
        for j in range(1, int(N_p) + 1):
            for l in range(min(j, int(N_u))):
                mask[3 * (j - 1):3 * j, 3 * l:3 * l + 3] = np.eye(3)
        Theta = Theta - 0.5 * t_s * mask
    elif hold != "zoh":
        raise ParameterError("baseline.rate_hold", f"unknown hold {hold!r}")
    return Psi, Gamma, Theta


class KinematicMPCData(NamedTuple):
    """The constant data of the kinematic MPC's compiled assembly (built in :class:`KinematicMPC` only).

    K_z (3 N_u, 3), K_v (3 N_u, 3) : linear cost ``f = K_z sigma + K_v w_prev``.
    box_limit (3,) : ``omega_max`` per axis, rad/s.   rate_limit (3,) : ``alpha_max t_s`` per axis, rad/s
    (zero without acceleration rows).   N_u : control horizon.   accel_rows : whether the acceleration rows exist.
    """

    K_z: np.ndarray
    K_v: np.ndarray
    box_limit: np.ndarray
    rate_limit: np.ndarray
    N_u: int
    accel_rows: bool


@njit(**KERNEL)
def assemble_kinematic_qp(qp, data, sigma, omega_d_prev):
    """Fill the :class:`~flexsat.control.mpc_core.QPBuffers` ``qp`` of the kinematic MPC in place for the
    :class:`KinematicMPCData` ``data``; returns ``(G(sigma)^-1, w_prev)``.

    ``w_prev = G(sigma) omega_d_prev`` (the previous body-rate command in the current MRP set).
    Rows (:mod:`flexsat.control.mpc_core` with ``M = G(sigma)^-1``): rate box ``+-G^-1 L_i dW <=
    omega_max -+ omega_d_prev`` and, with ``accel_rows``, acceleration box ``+-G^-1 E_i dW <= dw_max``
    (no first-move offset: ``dw = 0`` is always feasible); ``f = K_z sigma + K_v w_prev``.
    """
    A, b, f = qp.A, qp.b, qp.f
    Kz, Kv = data.K_z, data.K_v
    N_u = data.N_u
    Ginv = mrp_G_inv(sigma)
    w_prev = matvec(mrp_G(sigma), omega_d_prev)
    for r in range(3 * N_u):
        s = 0.0
        for k in range(3):
            s += Kz[r, k] * sigma[k] + Kv[r, k] * w_prev[k]
        f[r] = s
    fill_move_rows(A, Ginv, N_u, data.accel_rows)
    fill_move_bounds(b, data.box_limit, omega_d_prev, data.rate_limit, np.zeros(3), N_u, data.accel_rows)
    return Ginv, w_prev


class KinematicRun(NamedTuple):
    """Everything the compiled outer step (:func:`kinematic_step`) reads and writes, passed as one
    :class:`~flexsat.handles.RunHandle` (built by :class:`KinematicMPC`; the arrays are its own).

    qp, data : the :class:`~flexsat.control.mpc_core.QPBuffers` and :class:`KinematicMPCData`.   Hdata, params,
    max_iter, fw, fm, iw, x0_none, x, lam, active, info, x_ref, w_ref : the certified solve's workspace and
    outputs (:func:`~flexsat.qp.active_set.certified_solve`).   row_support, shift : the layout.   warm_x,
    warm_act, warm_n : the warm start (as :class:`~flexsat.control.lmpc.LMPCRun`).   omega_max : the rate box.
    omega_d (3,) : the step's body-rate command.   solve_ns (1,) int64 : the certified solve's time.
    """

    qp: object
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
    shift: np.ndarray
    warm_x: np.ndarray
    warm_act: np.ndarray
    warm_n: np.ndarray
    omega_max: float
    omega_d: np.ndarray
    solve_ns: np.ndarray


@njit(**KERNEL)
def kinematic_step(h, sigma, omega_d_prev):
    """One outer step of the kinematic MPC, compiled (:meth:`KinematicMPC.step` with the own solver): the
    assembly (:func:`assemble_kinematic_qp`), the certified solve warm-started from the shifted last plan, and
    on "optimal" ``omega_d = G(sigma)^-1 (w_prev + dw_0)`` with the warm start shifted; otherwise ``omega_d`` the
    previous command clipped to ``omega_max`` and the warm start dropped. ``omega_d`` goes into
    ``h.payload.omega_d``; status, iterations and active rows stay in ``info``. Returns the solver's input
    flags (0; otherwise nothing but the QP buffers and ``info`` changed)."""
    p = h.payload
    qp = p.qp
    Ginv, w_prev = assemble_kinematic_qp(qp, p.data, sigma, omega_d_prev)
    f, A, b = qp.f, qp.A, qp.b
    wn = p.warm_n
    warm = wn[0] != 0
    has_x = warm and wn[1] != 0
    q0 = wn[2] if warm else 0
    x0 = p.warm_x if has_x else p.x0_none
    n = f.shape[0]
    m = b.shape[0]
    mi = p.max_iter if p.max_iter > 0 else 10 * (n + m)
    t0 = monotonic_ns()
    flags = certified_solve(p.Hdata, f, A, b, p.row_support, x0, has_x, p.warm_act[:q0], p.params, mi, p.x, p.lam,
                            p.active, p.info, p.fw, p.fm, p.iw, p.x0_none, p.x_ref, p.w_ref)
    p.solve_ns[0] = monotonic_ns() - t0
    if flags != 0:
        return flags
    _kinematic_finish(p, Ginv, w_prev, omega_d_prev)
    return 0


@njit(**HELPER)
def _kinematic_finish(p, Ginv, w_prev, omega_d_prev):
    """The end of an outer step after its QP (solved compiled, or in Python and written into the payload ``p`` by
    :meth:`KinematicMPC.step`: ``x``, ``active``, ``info[0]`` the status code, ``info[2]`` the active rows): on
    "optimal" ``omega_d = G(sigma)^-1 (w_prev + dw_0)`` and the warm start shifted; otherwise ``omega_d`` the previous
    command clipped to ``omega_max`` and the warm start dropped. The one implementation of both paths."""
    wn = p.warm_n
    wd = p.omega_d
    if p.info[0] == 0.0:
        x = p.x
        w0 = np.empty(3)
        for k in range(3):
            w0[k] = w_prev[k] + x[k]
        q = shift_warm_start_into(x, p.active, int(p.info[2]), p.shift, p.warm_x, p.warm_act)
        wn[0] = 1
        wn[1] = 1
        wn[2] = q
        wn[3] = 1
        od = Ginv @ w0
        for k in range(3):
            wd[k] = od[k]
    else:
        wn[0] = 0
        for k in range(3):
            wd[k] = min(max(omega_d_prev[k], -p.omega_max), p.omega_max)


@njit(**KERNEL)
def kinematic_finish(h, Ginv, w_prev, omega_d_prev):
    """:func:`_kinematic_finish` on the :class:`KinematicRun` handle ``h`` (the Python path of
    :meth:`KinematicMPC.step`, after another backend's or a recorded solve)."""
    _kinematic_finish(h.payload, Ginv, w_prev, omega_d_prev)


class KinematicMPC(CondensedMPC, ResolvedKernels):
    """Outer kinematic MPC of the baseline (module docstring).

    Parameters
    ----------
    config : ``qp_backend`` from :class:`~flexsat.params.ControllerConfig`.
    baseline : ``t_s``, ``N_p``, ``N_u``, ``Q_o``, ``R_o``, ``omega_max``, ``rate_hold`` from
        :class:`~flexsat.params.BaselineConfig`.
    accel_max : (3,) body-acceleration bound ``alpha_max``, rad/s^2 (:func:`acceleration_limits`);
        ``None`` for no acceleration rows (spec literal).

    The set-up (prediction, cost, the solver's factor of ``H``) runs inside
    :func:`~flexsat.blas.single_threaded_blas`.
    """

    def __init__(self, config: ControllerConfig, baseline: BaselineConfig, *, accel_max=None,
                 record_qps: bool = False):
        self.t_s = float(baseline.t_s)
        self.N_p, self.N_u = int(baseline.N_p), int(baseline.N_u)
        if not self.t_s > 0.0:
            raise ParameterError("baseline.t_s", "must be > 0")
        if not 1 <= self.N_u <= self.N_p:
            raise ParameterError("baseline.N_u", f"need 1 <= N_u <= N_p, got N_u={self.N_u}, N_p={self.N_p}")
        Q = np.asarray(baseline.Q_o, dtype=float)
        R = np.asarray(baseline.R_o, dtype=float)
        if Q.shape != (3,) or np.any(Q < 0) or R.shape != (3,) or np.any(R <= 0):
            raise ParameterError("baseline.Q_o/R_o", "need 3 non-negative (Q_o) and 3 positive (R_o) weights")
        if not baseline.omega_max > 0.0:
            raise ParameterError("baseline.omega_max", "must be > 0")
        self.omega_max = float(baseline.omega_max)
        self.hold = "foh" if baseline.rate_hold == "foh" else "zoh"
        if baseline.rate_hold not in ("foh", "zoh_filter"):
            raise ParameterError("baseline.rate_hold", f"must be 'foh' or 'zoh_filter', got {baseline.rate_hold!r}")
        if accel_max is None:
            self.accel_max = None
            dw_max = np.zeros(3)
        else:
            am = np.asarray(accel_max, dtype=float)
            if am.shape != (3,) or not np.all(am > 0.0) or not np.all(np.isfinite(am)):
                raise ParameterError("baseline.accel_margin", "acceleration bounds must be 3 finite values > 0")
            self.accel_max = am
            dw_max = np.ascontiguousarray(am * self.t_s)
        self.Q_o = Q
        with single_threaded_blas():
            self.Psi, self.Gamma, self.Theta = kinematic_prediction(self.t_s, self.N_p, self.N_u, self.hold)
            H, K_z, K_v = cost_matrices(self.Psi, self.Gamma, self.Theta, Q, R, self.N_p, self.N_u)
            # the LMPC's row layout with three "wheels" (the body axes): rate box rows of move i touch
            # moves 0..i, acceleration rows (the LMPC's rate rows) move i only; no Lyapunov row
            layout = ConstraintLayout(self.N_u, 3, self.accel_max is not None, False)
            super().__init__(H, K_z, K_v, layout, config.qp_backend, record_qps=record_qps)
        self.data = KinematicMPCData(K_z=K_z, K_v=K_v, box_limit=np.full(3, self.omega_max), rate_limit=dw_max,
                                     N_u=self.N_u, accel_rows=self.accel_max is not None)
        self._resolve_kernels()

    def _resolve_kernels(self) -> None:
        """The assembly's entry point (:func:`~flexsat.control.base.resolve_kernel`) and the handle of the compiled
        step (:class:`KinematicRun`; a handle does not pickle, so it is rebuilt here)."""
        self._k_assemble = resolve_kernel(assemble_kinematic_qp, self.qp, self.data, np.zeros(3), np.zeros(3))
        self._run = self._make_run()
        self._k_handle = make_handle(self._run)
        self._k_finish = None

    def _make_run(self) -> KinematicRun:
        """The :class:`KinematicRun` on this MPC's buffers and its solver's data (another backend's MPC gets an own
        active-set factor: the compiled periods take the handle's type, the step itself then runs in Python)."""
        own = isinstance(self.solver, ActiveSetSolver)
        sv = self.solver if own else ActiveSetSolver(self.H)
        n, m = 3 * self.N_u, self.layout.n_rows
        sv._ensure(m)
        return KinematicRun(
            qp=self.qp, data=self.data, Hdata=sv._Hdata, params=sv._params,
            max_iter=-1 if sv.max_iter is None else int(sv.max_iter), fw=sv._fw, fm=sv._fm, iw=sv._iw,
            x0_none=np.zeros(n), x=np.zeros(n), lam=np.zeros(m), active=np.zeros(max(n, m), dtype=np.int64),
            info=np.zeros(INFO_SIZE), x_ref=np.zeros(n), w_ref=np.zeros(n, dtype=np.int64),
            row_support=np.ascontiguousarray(self._row_support, dtype=np.int64),
            shift=np.ascontiguousarray(self._shift, dtype=np.int64), warm_x=self._warm_x, warm_act=self._warm_act,
            warm_n=self._warm_n, omega_max=float(self.omega_max), omega_d=np.zeros(3),
            solve_ns=np.zeros(1, dtype=np.int64))

    @property
    def compiled(self) -> bool:
        """Whether a step runs compiled (:func:`kinematic_step`): the own active-set solver, no QP recording."""
        return isinstance(self.solver, ActiveSetSolver) and not self.record_qps

    @property
    def handle(self):
        """The :class:`~flexsat.handles.RunHandle` of :class:`KinematicRun`."""
        return self._k_handle

    def step(self, sigma, omega_d_prev, t: float = 0.0):
        """One outer step from ``sigma`` and the previous body-rate command.

        Returns ``(omega_d, w0, status, iterations, n_active, branch, solve_time)`` with
        ``w0 = G(sigma) omega_d``.
        """
        sigma = np.ascontiguousarray(sigma, dtype=float)
        wd_prev = np.ascontiguousarray(omega_d_prev, dtype=float)
        if sigma.shape != (3,) or wd_prev.shape != (3,):
            raise ValueError("KinematicMPC.step: sigma and omega_d_prev must have shape (3,)")
        Ginv, w_prev = self._k_assemble(self.qp, self.data, sigma, wd_prev)
        sol, solve_time = self._solve(t, 0, self.qp.f, self.qp.A, self.qp.b, self._warm, self._row_support)
        # the answer into the handle, then the compiled end of the step (kinematic_finish, as kinematic_step)
        p = self._run
        ok = sol.status == "optimal"
        p.info[0] = 0.0 if ok else 1.0
        nact = 0
        if ok:
            p.x[:] = np.asarray(sol.x, dtype=float)
            act = np.asarray(sol.active, dtype=np.int64).reshape(-1)
            nact = act.size
            p.active[:nact] = act
        p.info[2] = nact
        if self._k_finish is None:
            self._k_finish = resolve_kernel(kinematic_finish, self._k_handle, Ginv, w_prev, wd_prev)
        self._k_finish(self._k_handle, Ginv, w_prev, wd_prev)
        omega_d = p.omega_d.copy()
        if ok:
            return omega_d, w_prev + p.x[0:3], sol.status, int(sol.iterations), nact, 0, solve_time
        return omega_d, mrp_G(sigma) @ omega_d, sol.status, int(sol.iterations), 0, 2, solve_time


class BaselineKernelState(NamedTuple):
    """The state of the baseline's compiled update (:func:`baseline_update`), passed as one
    :class:`~flexsat.handles.RunHandle`: the nominal model ``model``, the SMC ``gains``, the memory ``state``
    (:class:`BaselineState`), the outer step's :class:`KinematicRun` handle ``mpc``, whether it runs compiled
    ``mpc_compiled``, the outer updates' ratio ``ratio``, its period ``t_s``, the output weights ``Q_o`` (3,),
    the last outer command ``wd_cmd`` (3,) and the update counter ``count`` (1,) int64."""

    model: object
    gains: object
    state: BaselineState
    mpc: object
    mpc_compiled: bool
    ratio: int
    t_s: float
    Q_o: np.ndarray
    wd_cmd: np.ndarray
    count: np.ndarray


@by_reference
@njit(**KERNEL)
def baseline_update(h, t, meas, out, rec):
    """The baseline's update as one compiled call (the calling convention of :mod:`flexsat.control.compiled`),
    the one implementation :meth:`BaselineController.update` and the compiled periods run: every ``ratio``-th
    update first the outer step (:func:`kinematic_step` from the last command ``wd_cmd``; ``foh``: the ramp
    restarts at the previous command, else the new one is held; ``omega_d_dot_raw`` the difference quotient; the
    record with ``V = sigma_BR' diag(Q_o) sigma_BR``), then :func:`smc_inner_update`. Returns
    ``UPDATE_RECORDED`` after an outer step, ``UPDATE_OK`` without, ``UPDATE_PYTHON`` (nothing but the QP buffers
    changed) when the outer step cannot run here (recording QPs, another backend, rejected QP data)."""
    p = h.payload
    st = p.state
    due = p.count[0] % p.ratio == 0
    if due:
        if not p.mpc_compiled:
            return UPDATE_PYTHON
        sigma = meas.sigma_BR
        wd_old = p.wd_cmd.copy()
        if kinematic_step(p.mpc, sigma, wd_old) != 0:
            return UPDATE_PYTHON
        mp = p.mpc.payload
        od = mp.omega_d
        for k in range(3):
            st.omega_d[k] = wd_old[k] if p.gains.foh else od[k]
            st.omega_d_dot_raw[k] = (od[k] - wd_old[k]) / p.t_s
            p.wd_cmd[k] = od[k]
        info = mp.info
        rec[REC.t] = t
        rec[REC.status] = info[0]
        rec[REC.iterations] = info[1]
        rec[REC.active_set_size] = info[2] if info[0] == 0.0 else 0.0
        rec[REC.branch] = 0.0 if info[0] == 0.0 else 2.0
        rec[REC.solve_time] = mp.solve_ns[0] * 1e-9
        rec[REC.V] = np.dot(sigma, p.Q_o * sigma)  # (numpy's product in the Python path: the same BLAS ddot)
        rec[REC.lyapunov_active] = 0.0
    r = smc_inner_update(p.model, p.gains, st, meas.sigma_BR, meas.omega_BN_B, meas.eta, meas.eta_dot, meas.h_w,
                         meas.omega_RN_B, meas.domega_RN_B)
    nw = out.tau_cmd.shape[0]
    for j in range(nw):
        out.tau_cmd[j] = r[j]
    for i in range(3):
        out.u_c[i] = r[nw + i]
        out.u_c_raw[i] = r[nw + 3 + i]
        out.v[i] = r[nw + 6 + i]
        out.v_eff[i] = r[nw + 9 + i]
        out.xi_hat[i] = r[nw + 12 + i]
        out.u_p[i] = r[nw + 15 + i]
    p.count[0] += 1
    return UPDATE_RECORDED if due else UPDATE_OK


class BaselineController(ResolvedKernels):
    """ref[17]-style baseline (reconstructed, docs/model.md §7): kinematic MPC + fixed-time SMC.

    Parameters
    ----------
    spacecraft, wheels, piezo : *nominal* parameters (never the truth plant).
    config : :class:`~flexsat.params.ControllerConfig` (``dt_c``, ``qp_backend``, ``piezo``).
    baseline : :class:`~flexsat.params.BaselineConfig` (outer rate, horizons, weights, rate and
        acceleration limits, SMC gains, boundary layer, hold).
    record_qps : keep the outer-loop QPs (:attr:`recorded_qps`).

    Attributes
    ----------
    accel_max : (3,) planned body-acceleration bound, rad/s^2 (``None`` with ``accel_margin = 0``).
    """

    def __init__(self, spacecraft: Spacecraft, wheels: Wheels, piezo: Piezo, config: ControllerConfig,
                 baseline: BaselineConfig, *, record_qps: bool = False):
        self.config, self.baseline = config, baseline
        with single_threaded_blas():
            self._setup(spacecraft, wheels, piezo, config, baseline, record_qps)
        self._state = BaselineState(omega_d=np.zeros(3), omega_d_dot_raw=np.zeros(3), omega_d_dot=np.zeros(3),
                                    u_prev=np.zeros(3))
        self._wd_cmd = np.zeros(3)  # the last outer command (BaselineKernelState.wd_cmd)
        self._counter = np.zeros(1, dtype=np.int64)  # the update number (BaselineKernelState.count)
        self._rec = np.zeros(len(REC))
        self._ready = False
        self._nw = self.model.n_wheels
        self._resolve_kernels()

    def _resolve_kernels(self) -> None:
        """The inner update's entry point (:func:`~flexsat.control.base.resolve_kernel`)."""
        N, n = self.model.n_modes, self.model.n_wheels
        self._k_inner = resolve_kernel(smc_inner_update, self.model.data, self.gains, self._state,
                                       np.zeros(3), np.zeros(3), np.zeros(N), np.zeros(N), np.zeros(n),
                                       np.zeros(3), np.zeros(3))
        self._k_state = make_handle(BaselineKernelState(
            self.model.data, self.gains, self._state, self.mpc.handle, self.mpc.compiled, self.ratio,
            float(self.mpc.t_s), np.ascontiguousarray(self.mpc.Q_o, dtype=float), self._wd_cmd, self._counter))
        self._k_update = None  # resolved on the first update (it needs the measurement's types)

    def compiled_update(self) -> CompiledUpdate:
        """The compiled update (:mod:`flexsat.control.compiled`): :func:`baseline_update` on the
        :class:`BaselineKernelState` handle, one record per outer step."""
        if self._k_state.payload.mpc_compiled != self.mpc.compiled:  # record_qps set after the build
            self._resolve_kernels()
        return CompiledUpdate(baseline_update, self._k_state, self.ratio, False)

    @property
    def compiled_qp(self) -> bool:
        """Whether the outer steps solve their QPs with the compiled active-set solver
        (:func:`~flexsat.qp.active_set.certified_solve`; :attr:`KinematicQP.compiled`)."""
        return self.mpc.compiled

    @property
    def count(self) -> int:
        """The number of updates since :meth:`reset` (the compiled periods count theirs in the same counter)."""
        return int(self._counter[0])

    def _setup(self, spacecraft, wheels, piezo, config, baseline, record_qps) -> None:
        """Validate the gains and build the nominal model, the outer MPC and the SMC gains."""
        b = baseline
        if not (0.0 < b.a < 1.0 and b.b_exp > 1.0 and b.k1 > 0 and b.k2 > 0 and b.k3 >= 0 and b.eps > 0):
            raise ParameterError("baseline", "need k1, k2 > 0, 0 < a < 1 < b_exp, k3 >= 0, eps > 0")
        if b.tau_filter < 0:
            raise ParameterError("baseline.tau_filter", "must be >= 0")
        if not (0.0 <= b.accel_margin <= 1.0):
            raise ParameterError("baseline.accel_margin", f"must lie in [0, 1], got {b.accel_margin!r}")
        if not (b.phi_bl >= 0.0 and np.isfinite(b.phi_bl)):
            raise ParameterError("baseline.phi_bl", f"must be >= 0, got {b.phi_bl!r}")
        self.model = NominalModel.from_parameters(spacecraft, wheels, piezo, piezo_on=bool(config.piezo))
        alloc = self.model.allocation
        self.accel_max = (None if b.accel_margin == 0.0 else
                          acceleration_limits(self.model.J_b, alloc.G_pinv, alloc.tau_max, b.accel_margin))
        self.mpc = KinematicMPC(config, baseline, accel_max=self.accel_max, record_qps=record_qps)
        if self.accel_max is not None:
            t_stop = float(np.max(b.omega_max / self.accel_max))
            if self.mpc.N_u * self.mpc.t_s < t_stop:
                log.warning("baseline: control horizon N_u t_s = %.3g s is shorter than the longest stop "
                            "omega_max / alpha_max = %.3g s; the plan cannot contain the whole deceleration",
                            self.mpc.N_u * self.mpc.t_s, t_stop)
        try:
            self.ratio = mpc_ratio(float(b.t_s), float(config.dt_c))
        except ParameterError as exc:
            raise ParameterError("baseline.t_s", str(exc)) from None
        self.foh = self.mpc.hold == "foh"
        alpha = 1.0 if b.tau_filter == 0 else 1.0 - np.exp(-float(config.dt_c) / b.tau_filter)
        self.gains = SMCParameters(k1=float(b.k1), k2=float(b.k2), a=float(b.a), b_exp=float(b.b_exp),
                                   k3=float(b.k3), eps=float(b.eps), alpha=float(alpha), phi_bl=float(b.phi_bl),
                                   foh=bool(self.foh), dt_c=float(config.dt_c))

    @classmethod
    def from_scenario(cls, scn, *, record_qps: bool = False) -> "BaselineController":
        """Build from ``scn.spacecraft`` (nominal), ``scn.wheels``, ``scn.piezo``, ``scn.controller``, ``scn.baseline``."""
        return cls(scn.spacecraft, scn.wheels, scn.piezo, scn.controller, scn.baseline, record_qps=record_qps)

    @property
    def record_qps(self) -> bool:
        return self.mpc.record_qps

    @record_qps.setter
    def record_qps(self, value: bool) -> None:
        self.mpc.record_qps = bool(value)

    @property
    def recorded_qps(self):
        return self.mpc.records if self.mpc.record_qps else None

    @property
    def omega_d(self) -> np.ndarray:
        """Body-rate command ``omega_d,k`` of the last outer step, rad/s (the ramp's end with ``foh``)."""
        return self._wd_cmd.copy()

    def reset(self, t0: float, meas: Measurement) -> None:
        """``omega_d = 0``, filter and ``omega_d_dot`` zero, counter and warm start cleared."""
        for a in self._state:
            a[:] = 0.0
        self._wd_cmd[:] = 0.0
        self._counter[0] = 0
        self.mpc.reset()
        if self._k_state.payload.mpc_compiled != self.mpc.compiled:
            self._resolve_kernels()
        self._ready = True

    def update(self, t: float, meas: Measurement) -> ControlOutput:
        """One update: the compiled :func:`baseline_update` (the Python outer step of :meth:`KinematicMPC.step`
        and :func:`smc_inner_update` where the outer step cannot run compiled)."""
        if not self._ready:
            raise RuntimeError("BaselineController.update called before reset")
        if meas.switched:  # the QP data jump with the MRP set; omega_d (body frame) is unchanged
            self.mpc.invalidate_warm_start()
        ma = measurement_arrays_of(meas)
        out = control_arrays(self._nw)
        if self._k_update is None:
            self._k_update = resolve_kernel(baseline_update, self._k_state, float(t), ma, out, self._rec)
        code = self._k_update(self._k_state, float(t), ma, out, self._rec)
        sigma = ma.sigma_BR  # (= sigma_BN when regulating)
        rec = None
        if code == UPDATE_RECORDED:
            r = self._rec
            rec = make_mpc_record(float(t), STATUS_CODES[int(r[REC.status])], int(r[REC.iterations]),
                                  int(r[REC.active_set_size]), int(r[REC.branch]), float(r[REC.solve_time]),
                                  float(r[REC.V]), False, self._wd_cmd.copy(),
                                  np.concatenate([sigma, mrp_G(sigma) @ (ma.omega_BN_B - ma.omega_RN_B)]))
        elif code == UPDATE_PYTHON:
            if self.mpc.compiled:  # the solver rejected the QP data: its error
                _raise_input_flags(int(self.mpc.handle.payload.info[8]), self.mpc.layout.n_rows)
            wd_old = self._wd_cmd.copy()
            omega_d, w0, status, iters, n_act, branch, solve_time = self.mpc.step(sigma, wd_old, t)
            omega_d = np.asarray(omega_d, dtype=float)
            self._wd_cmd[:] = omega_d
            # foh: the ramp restarts exactly at the previous command; zoh: the new command is held
            self._state.omega_d[:] = wd_old if self.foh else omega_d
            self._state.omega_d_dot_raw[:] = (omega_d - wd_old) / self.mpc.t_s
            z = np.concatenate([sigma, mrp_G(sigma) @ (ma.omega_BN_B - ma.omega_RN_B)])
            rec = make_mpc_record(float(t), str(status), iters, n_act, branch, solve_time,
                                  float(sigma @ (self.mpc.Q_o * sigma)), False, omega_d.copy(), z)
            self._counter[0] += 1
            packed = self._k_inner(self.model.data, self.gains, self._state, *tracking_arrays(meas))
            return split_output(packed, self._nw, rec)
        return make_control_output(out.tau_cmd, out.u_c, out.u_c_raw, out.v, out.v_eff, out.xi_hat, out.u_p, rec)
