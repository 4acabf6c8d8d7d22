"""The hybrid fault-tolerant controller: LMPC + nominal FBL + cascade ESO + piezo (docs/model.md §0, §3 to §6).

Rates (docs/model.md §0): :meth:`HybridController.update` is called every ``dt_c``; every
``t_s / dt_c``-th call (an integer counter, the first call included) runs the
LMPC (:mod:`flexsat.control.lmpc`), which sets the virtual input ``v`` held until
the next MPC step. Every call runs the *inner update*, one compiled kernel
(:func:`inner_update`)::

    E, D         nominal FBL terms at the measurement (fbl.py)
    xi_hat       prior ESO estimate (0 when the ESO is off)
    u_c,raw      D^-1 (v - xi_hat - E)
    tau_cmd      clip(-G^+ u_c,raw, +-tau_max);  u_c = -G tau_cmd
    v_eff        E + D u_c                   (fed to the ESO, docs/model.md §3.3)
    ESO          one forward-Euler step with (y_dot, v_eff)

Tracking (docs/guidance.md): the controller regulates the tracking error of the measurement,
``y = sigma_BR`` with ``y_dot = G(sigma_BR) omega_BR_B``; ``E`` carries the reference's feed-forward
(:func:`~flexsat.control.fbl.fbl_tracking_terms`: ``G (omega_BN x omega_RN_B - domega_RN_B)``), so the
LMPC and the ESO run on the same double-integrator error system as in regulation. With the regulation
defaults of :class:`~flexsat.control.base.Measurement` every number is the regulation one.

The piezo loop itself runs in the plant (an analog strain-rate loop); the
controller evaluates the same ``u_p = clip(K_p eta_dot)`` with the nominal ``K_p``
because ``N(x)`` contains it, and reports it (``ControllerConfig.piezo``).

Shadow switch (docs/model.md §2.1), when ``meas.switched`` (the set of ``sigma_BR`` switched; the plant's
switch of ``sigma_BN`` when regulating): with ``x-`` the same physical
state in the old MRP set (``sigma- = -sigma+ / |sigma+|^2``, ``sigma = sigma_BR``) the ESO is reset to
``z1 = s1 = y_dot+``, ``z2 = D(x+) D(x-)^-1 xi_hat-``, ``s2 = 0``; the MPC memory
becomes ``v_prev = E(x+) + xi_hat+ + D(x+) u_prev`` (the last torque reproduced;
the formula of docs/model.md §2.1 plus ``xi_hat+``, which is what the inner law subtracts), and
the MPC warm start is dropped.

Variants (``ControllerConfig.variant``): ``"paper"`` is the above exactly. ``"robust"`` (the default;
docs/deviations.md) adds two authority-aware changes, still from nominal data only: the LMPC regulates the
braking-distance-shaped error (control/lmpc.py, with ``alpha_i`` from
:func:`~flexsat.control.lmpc.braking_authority` and ``controller.authority_margin``), and the MPC plans its
increment from the *realised* virtual input ``v_real = E + xi_hat + D u_c = v_eff + xi_hat`` of the last
inner update instead of the held ``v`` (anti-windup: while the inner loop saturates, the held ``v`` is not
what the plant got; without saturation the two are equal).

The controller is built from nominal parameters only (the scenario's
``spacecraft``, ``wheels``, ``piezo`` and ``controller`` sections).

Small-signal analysis (:func:`small_signal_loop`, :func:`small_signal_radius`): the
per-axis linear model of the loop exactly as sampled here (MPC at ``t_s`` with its
unconstrained gain, ESO forward Euler and FBL at ``dt_c``, the plant's ZOH) for a
hypothetical plant gain ``b`` (``y_ddot = b v_eff``), the quantity that faults and
inertia errors change (control/eso.py). It is a design tool; the controller itself
never knows ``b``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg as sla
from numba import njit

from flexsat.attitude import mrp_G_inv
from flexsat.blas import single_threaded_blas
from flexsat.control.allocation import allocate_saturate
from flexsat.control.base import (
    ControlOutput,
    Measurement,
    ResolvedKernels,
    make_control_output,
    resolve_kernel,
    tracking_arrays,
)
from flexsat.control.compiled import (
    UPDATE_OK,
    UPDATE_PYTHON,
    UPDATE_RECORDED,
    CompiledUpdate,
    control_arrays,
    measurement_arrays_of,
)
from flexsat.control.eso import ESO_STATE_SIZE, eso_estimate, eso_parameters, eso_reset, eso_step
from flexsat.control.fbl import NominalModel, fbl_tracking_terms, matvec
from flexsat.control.lmpc import LMPC, REC_SIZE, braking_authority, discretize, lmpc_step_at_state
from flexsat.handles import make_handle
from flexsat.control.mpc_core import cost_matrices, prediction_matrices
from flexsat.jit import KERNEL, by_reference
from flexsat.params import ControllerConfig, ParameterError, Piezo, Spacecraft, Wheels, integer_multiple

__all__ = ["HybridController", "HybridRun", "HybridState", "HybridKernelState", "inner_update", "hybrid_update",
           "hybrid_inner", "mpc_ratio", "small_signal_loop",
           "small_signal_radius", "unconstrained_mpc_gain"]


class HybridState(NamedTuple):
    """The hybrid controller's memory, updated in place by the compiled kernels.

    eso : (12,) ESO state ``[z1 | z2 | s1 | s2]`` (control/eso.py).   u_prev : (3,) last applied body
    torque, N m.   v_hold : (3,) virtual input held from the last MPC step.
    """

    eso: np.ndarray
    u_prev: np.ndarray
    v_hold: np.ndarray


def mpc_ratio(t_s: float, dt_c: float) -> int:
    """Integer number of inner updates per MPC step; ``t_s`` must be a multiple of ``dt_c``."""
    if not (0.0 < dt_c < np.inf and 0.0 < t_s < np.inf):
        raise ParameterError("controller.t_s/dt_c", "must be finite and > 0")
    r = integer_multiple(t_s, dt_c)  # the validator's rule and tolerance (flexsat.params.MULTIPLE_RTOL)
    if r is None:
        raise ParameterError("controller.t_s", f"t_s = {t_s} must be an integer multiple of dt_c = {dt_c}")
    return r


def unconstrained_mpc_gain(config: ControllerConfig, axis: int = 0) -> np.ndarray:
    """``(k_e, k_edot, k_v)`` of the unconstrained first move ``dv_0 = k_e e + k_edot e_dot + k_v v_prev`` on ``axis``.

    From the condensed cost of docs/model.md §4.3: ``dV* = -H^-1 (K_z z + K_v v_prev)``; the error model and the
    diagonal weights decouple the axes, so the first move of one axis depends on that axis only.
    For the paper's weights (``Q = 1500``, ``R = 10``, ``t_s = 0.1``, ``N = 10``, ZOH): ``(-3.753, -5.787, -0.8174)``.
    """
    A_d, B_d = discretize(float(config.t_s), config.discretization)
    N_p, N_u = int(config.N_p), int(config.N_u)
    Psi, Gam, Th = prediction_matrices(A_d, B_d, N_p, N_u)
    H, Kz, Kv = cost_matrices(Psi, Gam, Th, np.asarray(config.Q, float), np.asarray(config.R, float), N_p, N_u)
    K = -np.linalg.solve(H, np.hstack([Kz, Kv]))[axis]
    return np.array([K[axis], K[3 + axis], K[6 + axis]])


def small_signal_loop(config: ControllerConfig, b: float, *, axis: int = 0, actuator_tau: float = 0.0) -> np.ndarray:
    """Monodromy matrix over one MPC period of the linearised hybrid loop on one axis.

    Model (all constraints inactive, fal in its linear region, rest-to-rest regulation near ``z = 0``):

    * plant ``y_dot = w``, ``w_dot = b a`` with the actuator output ``a = u`` (ideal) or
      ``tau a_dot = u - a`` (``actuator_tau > 0``, e.g. the DC-motor current loop, 1/300 s), ``u`` held
      over each inner period ``dt_c`` (exact discretisation); ``b`` is the truth/nominal gain of the
      channel ``y_ddot = b v_eff`` (``b = 1``: exact model; faults and inertia errors give ``b ~ e_i
      (M M_true^-1)_ii``; the remaining mismatch ``E_true - b E`` and ``d`` are exogenous inputs that do
      not enter stability);
    * inner law ``u = v_eff = v - xi_hat`` with the prior estimate ``xi_hat = z2 + s2`` (ESO on) and one
      forward-Euler ESO step with the slopes ``g_j = beta_even delta^(alpha-1)`` (control/eso.py);
    * the MPC first, at the start of each period: ``v <- v + k_e y + k_edot w + k_v v``
      (:func:`unconstrained_mpc_gain`), held for ``t_s / dt_c`` inner steps.

    State ``[y, w, (z1, z2, s1, s2 if config.eso), v, (a if actuator_tau > 0)]``. The loop is
    asymptotically stable iff the spectral radius (:func:`small_signal_radius`) is below 1.
    Cross-axis coupling (inertia products, gyroscopic ``omega x h_w``) and the flexible modes are neglected.
    """
    dt = float(config.dt_c)
    ratio = mpc_ratio(float(config.t_s), dt)
    K = unconstrained_mpc_gain(config, axis)
    p = eso_parameters(config)
    b0 = p.b0
    b1, b3 = p.beta1, p.beta3
    g1, g2 = p.beta2 * p.lin1, p.beta4 * p.lin2
    eso_on = bool(config.eso)
    lag = actuator_tau > 0.0
    ne = 4 if eso_on else 0
    iv = 2 + ne
    ia = iv + 1
    n = iv + 1 + (1 if lag else 0)
    U = np.zeros(n)  # u = v - xi_hat as a row on the state
    U[iv] = 1.0
    if eso_on:
        U[3] -= 1.0
        U[5] -= 1.0
    # plant (+ actuator) with u held: exact discretisation of [[Ap, Bp], [0, 0]]
    if lag:
        Ap = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, b], [0.0, 0.0, -1.0 / actuator_tau]])
        Bp = np.array([0.0, 0.0, 1.0 / actuator_tau])
        pidx = [0, 1, ia]
    else:
        Ap = np.array([[0.0, 1.0], [0.0, 0.0]])
        Bp = np.array([0.0, b])
        pidx = [0, 1]
    npl = len(pidx)
    Mx = np.zeros((npl + 1, npl + 1))
    Mx[:npl, :npl] = Ap
    Mx[:npl, npl] = Bp
    Ex = sla.expm(Mx * dt)
    S = np.zeros((n, n))
    for r, i in enumerate(pidx):
        for c, j in enumerate(pidx):
            S[i, j] += Ex[r, c]
        S[i] += Ex[r, npl] * U
    if eso_on:  # forward Euler of the ESO (eso_step), measurement w, input b0 u
        Ae = np.array([[-b1, 1.0, 0.0, 0.0], [-g1, 0.0, 0.0, 0.0], [0.0, 1.0, -b3, 1.0], [0.0, 0.0, -g2, 0.0]])
        Bw = np.array([b1, g1, b3, g2])
        Bu = b0 * np.array([1.0, 0.0, 1.0, 0.0])
        for r in range(4):
            for c in range(4):
                S[2 + r, 2 + c] += (1.0 if r == c else 0.0) + dt * Ae[r, c]
            S[2 + r, 1] += dt * Bw[r]
            S[2 + r] += dt * Bu[r] * U
    S[iv, iv] = 1.0
    Mpc = np.eye(n)
    Mpc[iv, :] = 0.0
    Mpc[iv, 0] = K[0]
    Mpc[iv, 1] = K[1]
    Mpc[iv, iv] = 1.0 + K[2]
    return np.linalg.matrix_power(S, ratio) @ Mpc


def small_signal_radius(config: ControllerConfig, b: float, *, axis: int = 0, actuator_tau: float = 0.0) -> float:
    """Spectral radius of :func:`small_signal_loop` (``< 1``: the linearised loop is stable at gain ``b``)."""
    return float(np.max(np.abs(np.linalg.eigvals(small_signal_loop(config, b, axis=axis, actuator_tau=actuator_tau)))))


class HybridRun(NamedTuple):
    """The constant data and the memory of :func:`inner_update`, passed as one
    :class:`~flexsat.handles.RunHandle` (built by the controller; the arrays are its own).

    model : :class:`~flexsat.control.fbl.NominalModelData`.   eso : the
    :class:`~flexsat.control.eso.ESOParameters`.   eso_on : whether the ESO runs.   state : the
    :class:`HybridState`, updated in place.
    """

    model: object
    eso: object
    eso_on: bool
    state: HybridState


@by_reference
@njit(**KERNEL)
def inner_update(run, sigma, omega, eta, eta_dot, h_w, omega_RN_B, domega_RN_B, out):
    """The inner update (module docstring) as one compiled call, on the tracking error: ``sigma`` is
    ``sigma_BR``, ``omega`` the body rate, ``omega_RN_B``, ``domega_RN_B`` the reference
    feed-forward (:func:`~flexsat.control.fbl.fbl_tracking_terms`; zero when regulating).

    ``run`` is the :class:`~flexsat.handles.RunHandle` of the controller's :class:`HybridRun`: the
    model ``model``, the ESO gains ``eso`` and switch ``eso_on``, the state ``state``, updated in
    place (ESO propagated, ``u_prev <- u_c``). Writes ``tau_cmd``, ``u_c``, ``u_c_raw``, ``v``, ``v_eff``,
    ``xi_hat`` and ``u_p`` into ``out`` (a :class:`~flexsat.control.compiled.ControlArrays`, the named outputs).
    """
    p = run.payload
    model, eso, eso_on, state = p.model, p.eso, p.eso_on, p.state
    E, D, D_inv, ydot, u_p = fbl_tracking_terms(model, sigma, omega, eta, eta_dot, h_w, omega_RN_B, domega_RN_B)
    if eso_on:
        xi = eso_estimate(state.eso)
    else:
        xi = np.zeros(3)
    r = np.empty(3)
    for k in range(3):
        r[k] = state.v_hold[k] - xi[k] - E[k]
    u_raw = matvec(D_inv, r)
    tau, u_c = allocate_saturate(u_raw, model.G, model.G_pinv, model.tau_max)
    Du = matvec(D, u_c)
    v_eff = np.empty(3)
    for k in range(3):  # a loop, not an array expression (compiles faster, same sums)
        v_eff[k] = E[k] + Du[k]
    if eso_on:
        eso_step(state.eso, ydot, v_eff, eso)
    for k in range(3):
        state.u_prev[k] = u_c[k]
    nw = tau.shape[0]
    for j in range(nw):
        out.tau_cmd[j] = tau[j]
    for k in range(3):
        out.u_c[k] = u_c[k]
        out.u_c_raw[k] = u_raw[k]
        out.v[k] = state.v_hold[k]
        out.v_eff[k] = v_eff[k]
        out.xi_hat[k] = xi[k]
        out.u_p[k] = u_p[k]


class HybridKernelState(NamedTuple):
    """The state of the hybrid's compiled update (:func:`hybrid_update`), passed as one
    :class:`~flexsat.handles.RunHandle`: the inner update's :class:`HybridRun` handle ``inner``, the LMPC's
    :class:`~flexsat.control.lmpc.LMPCRun` handle ``lmpc``, the robust variant's realised virtual input
    ``v_real`` (3,) and switch ``robust``, the inner updates per MPC step ``ratio``, whether the MPC step runs
    compiled ``mpc_compiled`` (:attr:`LMPC.compiled <flexsat.control.lmpc.LMPC.compiled>`), the update
    counter ``count`` (1,) int64 (the first update after ``reset`` is number 0; an MPC step every ``ratio``) and
    ``v_prev`` (3,), the MPC memory of the last step (``v_real`` or the held ``v``, as the step got it)."""

    inner: object
    lmpc: object
    v_real: np.ndarray
    robust: bool
    ratio: int
    mpc_compiled: bool
    count: np.ndarray
    v_prev: np.ndarray


@by_reference
@njit(**KERNEL)
def hybrid_inner(h, meas, out):
    """The inner update of :func:`hybrid_update` (no MPC step): :func:`inner_update` on the tracking error of
    ``meas`` (a :class:`~flexsat.control.compiled.MeasurementArrays`), its outputs written into ``out`` (a
    :class:`~flexsat.control.compiled.ControlArrays`), the robust variant's ``v_real = v_eff + xi_hat`` and the
    update counter advanced."""
    p = h.payload
    inner_update(p.inner, meas.sigma_BR, meas.omega_BN_B, meas.eta, meas.eta_dot, meas.h_w, meas.omega_RN_B,
                 meas.domega_RN_B, out)
    if p.robust:
        for i in range(3):
            p.v_real[i] = out.v_eff[i] + out.xi_hat[i]
    p.count[0] += 1
    return UPDATE_OK


@by_reference
@njit(**KERNEL)
def hybrid_update(h, t, meas, out, rec):
    """The hybrid controller's update (module docstring) as one compiled call, the one implementation that
    :meth:`HybridController.update` and the closed loop's compiled periods (:mod:`flexsat.fused`) run: every
    ``ratio``-th update first the MPC step (:func:`~flexsat.control.lmpc.lmpc_step_at_state` from ``v_prev``, a
    copy of the robust variant's ``v_real`` or of the held ``v``; the new ``v`` held, the step's record copied
    into ``rec``), then :func:`hybrid_inner`. ``h`` is the :class:`HybridKernelState` handle; the calling
    convention is that of :mod:`flexsat.control.compiled`. Returns ``UPDATE_RECORDED`` after an MPC step,
    ``UPDATE_OK`` without one, and ``UPDATE_PYTHON`` (nothing but the QP buffers changed) when the step is due but
    cannot run here: the LMPC is not compiled (``record_qps``, another QP backend), or the solver rejected the
    QP data (its input flags in the LMPC's ``info[8]``; the Python ``update`` raises the solver's error)."""
    p = h.payload
    due = p.count[0] % p.ratio == 0
    if due:
        if not p.mpc_compiled:
            return UPDATE_PYTHON
        ip = p.inner.payload
        st = ip.state
        v_prev = p.v_prev
        src = p.v_real if p.robust else st.v_hold
        for i in range(3):
            v_prev[i] = src[i]
        flags = lmpc_step_at_state(p.lmpc, t, ip.model, meas.sigma_BR, meas.omega_BN_B, meas.eta, meas.eta_dot,
                                   meas.h_w, v_prev, st.u_prev, st.eso, ip.eso_on, meas.omega_RN_B, meas.domega_RN_B)
        if flags != 0:
            return UPDATE_PYTHON
        lp = p.lmpc.payload
        for i in range(3):
            st.v_hold[i] = lp.v[i]
        for i in range(REC_SIZE):
            rec[i] = lp.rec[i]
    hybrid_inner(h, meas, out)
    return UPDATE_RECORDED if due else UPDATE_OK


class HybridController(ResolvedKernels):
    """LMPC + FBL + cascade ESO (+ piezo) controller of the paper, as fixed by the spec.

    Parameters
    ----------
    spacecraft : *nominal* mass properties (a scenario's ``spacecraft``; never ``truth_spacecraft()``).
    wheels : wheel set (axes, ``I_w``, ``tau_max``); the design model is the ideal actuator (docs/model.md §2.3).
    piezo : piezo description; its ``K_p`` and ``u_max`` give the ``u_p`` assumed in ``N(x)``.
    config : :class:`~flexsat.params.ControllerConfig` (switches ``eso``, ``piezo``, ``lyapunov``,
        ``rate_rows``, ``qp_backend``; horizons, weights, ``t_s``, ``dt_c``).
    record_qps : keep every QP (:attr:`LMPC.records <flexsat.control.lmpc.LMPC.records>`).

    Raises
    ------
    NotImplementedError : ``config.alpha_output != 0`` (docs/model.md §3.1: relative degree 1).
    ParameterError : inconsistent settings (``t_s`` not a multiple of ``dt_c``, ...).
    """

    def __init__(self, spacecraft: Spacecraft, wheels: Wheels, piezo: Piezo, config: ControllerConfig,
                 *, record_qps: bool = False):
        if config.alpha_output != 0.0:
            raise NotImplementedError("output y = sigma + alpha h_w with alpha != 0 has relative degree 1 (docs/model.md §3.1)")
        self.config = config
        with single_threaded_blas():
            self.model = NominalModel.from_parameters(spacecraft, wheels, piezo, piezo_on=bool(config.piezo))
            self._robust = config.variant == "robust"
            alpha = None
            if self._robust:
                al = self.model.allocation
                alpha = braking_authority(self.model.M, al.G_pinv, al.tau_max, float(config.authority_margin))
            self.lmpc = LMPC(config, self.model.allocation, record_qps=record_qps, brake_alpha=alpha)
        self._v_real = np.zeros(3)  # robust variant: realised virtual input of the last inner update
        self.eso_on = bool(config.eso)
        self.eso = eso_parameters(config)
        self.ratio = mpc_ratio(float(config.t_s), float(config.dt_c))
        self._state = HybridState(eso=np.zeros(ESO_STATE_SIZE), u_prev=np.zeros(3), v_hold=np.zeros(3))
        self._nw = self.model.n_wheels
        self._counter = np.zeros(1, dtype=np.int64)  # the update number (HybridKernelState.count)
        self._v_prev = np.zeros(3)  # the MPC memory of the last step (HybridKernelState.v_prev)
        self._rec = np.zeros(REC_SIZE)  # the record row of the Python update's compiled call
        self._resolve_kernels()
        self._ready = False

    @classmethod
    def from_scenario(cls, scn, *, record_qps: bool = False) -> "HybridController":
        """Build from a :class:`~flexsat.params.Scenario`'s nominal sections only.

        Uses ``scn.spacecraft`` (nominal), ``scn.wheels``, ``scn.piezo`` and
        ``scn.controller``; faults, disturbance and uncertainty are never read.
        """
        return cls(scn.spacecraft, scn.wheels, scn.piezo, scn.controller, record_qps=record_qps)

    @property
    def record_qps(self) -> bool:
        """Whether every QP is kept (settable; the simulator's ``record_qps=True`` sets it)."""
        return self.lmpc.record_qps

    @record_qps.setter
    def record_qps(self, value: bool) -> None:
        self.lmpc.record_qps = bool(value)

    @property
    def recorded_qps(self):
        """The :class:`~flexsat.control.lmpc.QPRecord` list when recording, else ``None``."""
        return self.lmpc.records if self.lmpc.record_qps else None

    # ---------------------------------------------------------------- helpers
    def _resolve_kernels(self) -> None:
        """The inner update's entry point (:func:`~flexsat.control.base.resolve_kernel`) and its run handle
        (:class:`HybridRun`; a handle does not pickle, so it is rebuilt here as the entry points are)."""
        self._k_run = make_handle(HybridRun(self.model.data, self.eso, self.eso_on, self._state))
        self._k_state = make_handle(HybridKernelState(self._k_run, self.lmpc.handle, self._v_real, self._robust,
                                                      self.ratio, self.lmpc.compiled, self._counter, self._v_prev))
        self._k_update = None  # resolved on the first update (it needs the measurement's types)
        self._k_inner = None

    _arrays = staticmethod(tracking_arrays)

    def allocation_inverses(self) -> tuple:
        """The ``G^+`` arrays the update reads (the allocation's and the MPC's torque box, docs/fdir.md §3): the
        FDIR step writes the remaining wheels' ``G^+`` into them at a reconfiguration."""
        return (self.model.data.G_pinv, self.lmpc.data.G_pinv)

    def compiled_update(self) -> CompiledUpdate:
        """The compiled update (:mod:`flexsat.control.compiled`): :func:`hybrid_update` on the
        :class:`HybridKernelState` handle, one record per MPC step. :meth:`update` calls the same kernel; the
        closed loop's compiled periods call it in place of :meth:`update` between the periods it hands back."""
        if self._k_state_compiled != self.lmpc.compiled:  # record_qps was set after the build: a fresh handle
            self._resolve_kernels()
        return CompiledUpdate(hybrid_update, self._k_state, self.ratio, False)

    @property
    def compiled_qp(self) -> bool:
        """Whether the MPC steps solve their QPs with the compiled active-set solver
        (:func:`~flexsat.qp.active_set.certified_solve`; :attr:`LMPC.compiled <flexsat.control.lmpc.LMPC.compiled>`)."""
        return self.lmpc.compiled

    def precompile(self, meas: Measurement) -> None:
        """Compile (or load) the kernels of the update that do not call the QP solver: the FBL terms
        (:func:`~flexsat.control.fbl.fbl_tracking_terms`, as :meth:`reset` calls them) and :func:`hybrid_inner`,
        for the types of ``meas``; nothing is run or changed. The compile helper of
        :func:`flexsat.kernels.compile_ahead` calls it while the other process compiles the QP's kernels, which
        the MPC step (:func:`~flexsat.control.lmpc.lmpc_step_at_state`) and :func:`hybrid_update` then join."""
        ma = measurement_arrays_of(meas)
        resolve_kernel(fbl_tracking_terms, self.model.data, *self._arrays(meas))
        resolve_kernel(hybrid_inner, self._k_state, ma, control_arrays(self._nw))

    @property
    def _k_state_compiled(self) -> bool:
        return self._k_state.payload.mpc_compiled

    @property
    def mpc_v_prev(self) -> np.ndarray:
        """The MPC memory ``v_prev`` the last MPC step planned its increment from (a copy): the robust variant's
        realised ``v_real``, the paper's held ``v``."""
        return self._v_prev.copy()

    @property
    def count(self) -> int:
        """The number of updates since :meth:`reset` (the compiled periods count theirs in the same counter)."""
        return int(self._counter[0])

    @property
    def xi_hat(self) -> np.ndarray:
        """Current (prior) ESO estimate, zero when the ESO is off."""
        if not self.eso_on:
            return np.zeros(3)
        return eso_estimate(self._state.eso)

    @property
    def v_hold(self) -> np.ndarray:
        """Virtual input held from the last MPC step."""
        return self._state.v_hold.copy()

    @property
    def u_prev(self) -> np.ndarray:
        """Last applied (saturated) body torque."""
        return self._state.u_prev.copy()

    # --------------------------------------------------------------- protocol
    def reset(self, t0: float, meas: Measurement) -> None:
        """Initialise: ESO ``z1 = s1 = y_dot(0)``, ``z2 = s2 = 0`` (docs/model.md §6); ``u_prev = 0``;
        ``v_prev = E(x0)`` (the virtual input of zero torque); MPC counter and warm start cleared."""
        arr = self._arrays(meas)
        E, D, D_inv, ydot, u_p = fbl_tracking_terms(self.model.data, *arr)
        st = self._state
        for a in st:
            a[:] = 0.0
        eso_reset(st.eso, ydot, np.zeros(3))
        st.v_hold[:] = E
        self._v_real[:] = E
        self._counter[0] = 0
        if self._k_state_compiled != self.lmpc.compiled:
            self._resolve_kernels()
        self.lmpc.reset()
        self._ready = True

    def _on_switch(self, arr) -> None:
        """Shadow-switch handling of docs/model.md §2.1 (module docstring)."""
        sigma_p = arr[0]
        E_p, D_p, Dinv_p, ydot_p, _ = fbl_tracking_terms(self.model.data, *arr)
        s2 = float(sigma_p @ sigma_p)
        sigma_m = -sigma_p / s2
        st = self._state
        if self.eso_on:
            xi_m = eso_estimate(st.eso)
            Dinv_m = self.model.M @ mrp_G_inv(sigma_m)  # D(x-)^-1 = M G(sigma-)^-1
            xi_p = D_p @ (Dinv_m @ xi_m)
        else:
            xi_p = np.zeros(3)
        eso_reset(st.eso, ydot_p, xi_p)
        st.v_hold[:] = E_p + xi_p + D_p @ st.u_prev
        self._v_real[:] = st.v_hold
        self.lmpc.invalidate_warm_start()

    def update(self, t: float, meas: Measurement) -> ControlOutput:
        """One inner update (and the MPC step every ``ratio`` calls); see the module docstring: the shadow
        switch here, then the compiled :func:`hybrid_update` (the Python MPC step of
        :meth:`LMPC.step_at_state <flexsat.control.lmpc.LMPC.step_at_state>` and :func:`hybrid_inner` where the
        LMPC is not compiled)."""
        if not self._ready:
            raise RuntimeError("HybridController.update called before reset")
        if meas.switched:
            self._on_switch(self._arrays(meas))
        ma = measurement_arrays_of(meas)
        out = control_arrays(self._nw)
        if self._k_update is None:
            self._k_update = resolve_kernel(hybrid_update, self._k_state, float(t), ma, out, self._rec)
        code = self._k_update(self._k_state, float(t), ma, out, self._rec)
        rec = None
        if code == UPDATE_RECORDED:
            rec = self.lmpc._compiled_result(0, t, self.lmpc.lyap.z.copy())[1]
        elif code == UPDATE_PYTHON:
            if self.lmpc.compiled:  # the solver rejected the QP data: its error
                self.lmpc._compiled_result(int(self.lmpc._run.info[8]), t, self.lmpc.lyap.z.copy())
            st = self._state
            self._v_prev[:] = self._v_real if self._robust else st.v_hold
            v_prev = self._v_prev.copy()
            v, rec = self.lmpc.step_at_state(t, self.model.data, ma.sigma_BR, ma.omega_BN_B, ma.eta, ma.eta_dot,
                                             ma.h_w, v_prev, st.u_prev, st.eso, self.eso_on, ma.omega_RN_B,
                                             ma.domega_RN_B)
            st.v_hold[:] = v
            if self._k_inner is None:
                self._k_inner = resolve_kernel(hybrid_inner, self._k_state, ma, out)
            self._k_inner(self._k_state, ma, out)
        return make_control_output(out.tau_cmd, out.u_c, out.u_c_raw, out.v, out.v_eff, out.xi_hat, out.u_p, rec)
