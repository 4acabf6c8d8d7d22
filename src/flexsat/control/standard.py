"""Standard controllers to start from: an MRP PD/PID (Basilisk ``mrpFeedback``'s law) and an LQR on the flexible
linear model (docs/analysis.md §2). Nominal data only; ``controller.kind = "pd"`` / ``"lqr"``, settings in
``[standard]``, gains from the spacecraft by :mod:`flexsat.control.tuning` unless ``tuning.mode = "manual"``.

PD/PID (the MRP feedback law of Schaub & Junkins, as Basilisk's ``mrpFeedback`` states it; restated here, per
body axis, in flexsat's sign convention ``J_b omega_dot = u - omega x H + ...``)::

    delta_omega = omega_BN_B - omega_RN_B
    u = -K sigma_BR - P delta_omega - sat(K_i z) + omega x (J_b omega + G h_w) + J_b (domega_RN_B - omega x omega_RN_B)
    z <- z + dt_c K sigma_BR                 (after the update; each entry of K_i z clipped to +-integral_limit)

with ``K``, ``P`` per axis (Basilisk's scalar ``K`` and diagonal ``[P]``; docs/deviations.md), ``h_w`` the
measured absolute wheel momenta and the last term the reference's feed-forward (zero when regulating).

LQR: ``u = -K_lqr [sigma_BR; delta_omega; eta; eta_dot]`` plus the same gyroscopic and feed-forward terms, with
``K_lqr`` the discrete-time LQR at ``dt_c`` (ZOH) of the nominal flexible model linearised at rest
(:func:`design_model`): the modal coordinates are measured (docs/model.md §0), so the wheels damp the modes.

Both allocate with :func:`saturating_allocation`: ``scale`` (``standard.allocation``, the default) shrinks the
whole torque until every wheel is within ``tau_max`` (the direction is kept, control/allocation.py
:func:`~flexsat.control.allocation.box_saturate`), ``clip`` clips each wheel.

The update of each is one compiled kernel of the compiled-controller protocol (:mod:`flexsat.control.compiled`,
docs/controllers.md "A compiled controller"): :func:`pd_update` and :func:`lqr_update` run inside the compiled
periods, and the controllers' Python ``update`` calls the same kernel (one implementation).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg as sla
from numba import njit

from flexsat.blas import single_threaded_blas
from flexsat.control.allocation import WheelAllocation, allocate_saturate, box_saturate
from flexsat.control.base import ControlOutput, Measurement, make_control_output
from flexsat.control.compiled import (
    MPC_RECORD_FIELDS,
    UPDATE_OK,
    CompiledUpdate,
    control_arrays,
    measurement_arrays_of,
)
from flexsat.jit import KERNEL, by_reference

__all__ = ["PDController", "LQRController", "PDState", "LQRState", "pd_update", "lqr_update", "pd_law_into",
           "lqr_law_into",
           "saturating_allocation", "design_model",
           "lqr_gain", "lqr_weights", "lqr_tuning", "standard_gains"]


@njit(**KERNEL)
def saturating_allocation(u_raw, G, G_pinv, tau_max, scale):
    """``(tau_cmd, u_c)``: the wheel commands and the body torque they give (module docstring)."""
    if scale:
        u = box_saturate(u_raw, G, G_pinv, tau_max)
        n = G.shape[1]
        tau = np.empty(n)
        for j in range(n):
            s = 0.0
            for k in range(3):
                s += G_pinv[j, k] * u[k]
            s = -s
            if s > tau_max:  # rounding only
                s = tau_max
            elif s < -tau_max:
                s = -tau_max
            tau[j] = s
        uc = np.empty(3)
        for k in range(3):
            s = 0.0
            for j in range(n):
                s += G[k, j] * tau[j]
            uc[k] = -s
        return tau, uc
    return allocate_saturate(u_raw, G, G_pinv, tau_max)


@njit(**KERNEL)
def _gyro_ff(J_b, G, h_w, omega, omega_RN_B, domega_RN_B):
    """``omega x (J_b omega + G h_w) + J_b (domega_RN_B - omega x omega_RN_B)``."""
    H = np.empty(3)
    a = np.empty(3)
    for i in range(3):
        s = 0.0
        for k in range(3):
            s += J_b[i, k] * omega[k]
        for j in range(G.shape[1]):
            s += G[i, j] * h_w[j]
        H[i] = s
    a[0] = domega_RN_B[0] - (omega[1] * omega_RN_B[2] - omega[2] * omega_RN_B[1])
    a[1] = domega_RN_B[1] - (omega[2] * omega_RN_B[0] - omega[0] * omega_RN_B[2])
    a[2] = domega_RN_B[2] - (omega[0] * omega_RN_B[1] - omega[1] * omega_RN_B[0])
    out = np.empty(3)
    out[0] = omega[1] * H[2] - omega[2] * H[1]
    out[1] = omega[2] * H[0] - omega[0] * H[2]
    out[2] = omega[0] * H[1] - omega[1] * H[0]
    for i in range(3):
        for k in range(3):
            out[i] += J_b[i, k] * a[k]
    return out


@njit(**KERNEL)
def _write(tau, uc, u, tau_out, uc_out, uraw_out):
    for j in range(tau.shape[0]):
        tau_out[j] = tau[j]
    for k in range(3):
        uc_out[k] = uc[k]
        uraw_out[k] = u[k]


@njit(**KERNEL)
def pd_law_into(K, P, K_i, i_lim, dt, J_b, G, G_pinv, tau_max, scale, z, sigma, omega, h_w, omega_RN_B, domega_RN_B,
                tau_out, uc_out, uraw_out):
    """One PD/PID update (module docstring) on plain arrays, written in place: ``tau_out`` (n,) the wheel
    commands, ``uc_out`` (3,) the body torque they give, ``uraw_out`` (3,) the law before the allocation; ``z``
    (3,) the integral state, updated in place. The core of :func:`pd_update` and of a compiled-controller kernel
    (docs/analysis.md §2.3)."""
    ff = _gyro_ff(J_b, G, h_w, omega, omega_RN_B, domega_RN_B)
    u = np.empty(3)
    for i in range(3):
        ui = K_i * z[i]
        if ui > i_lim:
            ui = i_lim
        elif ui < -i_lim:
            ui = -i_lim
        u[i] = -K[i] * sigma[i] - P[i] * (omega[i] - omega_RN_B[i]) - ui + ff[i]
    tau, uc = saturating_allocation(u, G, G_pinv, tau_max, scale)
    if K_i > 0.0:
        for i in range(3):
            z[i] += dt * K[i] * sigma[i]
    _write(tau, uc, u, tau_out, uc_out, uraw_out)


class PDState(NamedTuple):
    """The state of :func:`pd_update`: the gains, the nominal ``J_b`` and allocation, and the integral ``z`` (3,),
    updated in place (:meth:`PDController.kernel_args` gives the leading fields)."""

    K: np.ndarray
    P: np.ndarray
    K_i: float
    i_lim: float
    dt: float
    J_b: np.ndarray
    G: np.ndarray
    G_pinv: np.ndarray
    tau_max: object
    scale: bool
    z: np.ndarray


@njit(**KERNEL)
def _no_feedback_linearisation(out):
    """The logged FBL signals of a controller without feedback linearisation: ``v``, ``v_eff`` NaN, ``xi_hat`` and
    ``u_p`` zero."""
    for i in range(3):
        out.v[i] = np.nan
        out.v_eff[i] = np.nan
        out.xi_hat[i] = 0.0
        out.u_p[i] = 0.0


@by_reference
@njit(**KERNEL)
def pd_update(state, t, meas, out, rec):
    """The PD/PID's compiled update (:mod:`flexsat.control.compiled` calling convention): :func:`pd_law_into` on
    the named measurement, the commands into ``out``; returns ``UPDATE_OK``."""
    st = state
    pd_law_into(st.K, st.P, st.K_i, st.i_lim, st.dt, st.J_b, st.G, st.G_pinv, st.tau_max, st.scale, st.z,
                meas.sigma_BR, meas.omega_BN_B, meas.h_w, meas.omega_RN_B, meas.domega_RN_B, out.tau_cmd, out.u_c,
                out.u_c_raw)
    _no_feedback_linearisation(out)
    return UPDATE_OK


@njit(**KERNEL)
def lqr_law_into(K_lqr, J_b, G, G_pinv, tau_max, scale, sigma, omega, eta, eta_dot, h_w, omega_RN_B, domega_RN_B,
                 tau_out, uc_out, uraw_out):
    """One LQR update (module docstring) on plain arrays, written in place as :func:`pd_law_into`;
    ``K_lqr`` (3, 6 + 2N)."""
    ff = _gyro_ff(J_b, G, h_w, omega, omega_RN_B, domega_RN_B)
    N = eta.shape[0]
    u = np.empty(3)
    for i in range(3):
        s = ff[i]
        for k in range(3):
            s -= K_lqr[i, k] * sigma[k] + K_lqr[i, 3 + k] * (omega[k] - omega_RN_B[k])
        for k in range(N):
            s -= K_lqr[i, 6 + k] * eta[k] + K_lqr[i, 6 + N + k] * eta_dot[k]
        u[i] = s
    tau, uc = saturating_allocation(u, G, G_pinv, tau_max, scale)
    _write(tau, uc, u, tau_out, uc_out, uraw_out)


class LQRState(NamedTuple):
    """The state of :func:`lqr_update` (no memory): ``K_lqr`` (3, 6 + 2N), the nominal ``J_b`` and allocation."""

    K_lqr: np.ndarray
    J_b: np.ndarray
    G: np.ndarray
    G_pinv: np.ndarray
    tau_max: object
    scale: bool


@by_reference
@njit(**KERNEL)
def lqr_update(state, t, meas, out, rec):
    """The LQR's compiled update (as :func:`pd_update`): :func:`lqr_law_into` on the named measurement."""
    st = state
    lqr_law_into(st.K_lqr, st.J_b, st.G, st.G_pinv, st.tau_max, st.scale, meas.sigma_BR, meas.omega_BN_B, meas.eta,
                 meas.eta_dot, meas.h_w, meas.omega_RN_B, meas.domega_RN_B, out.tau_cmd, out.u_c, out.u_c_raw)
    _no_feedback_linearisation(out)
    return UPDATE_OK


# ----------------------------------------------------------------------------------------------- design
def design_model(scenario) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of the nominal flexible model at rest, state ``[sigma; omega; eta; eta_dot]``, input ``u``::

        sigma_dot = omega / 4,  M omega_dot = delta^T (C eta_dot + K eta) + u,
        eta_ddot = -C eta_dot - K eta - delta omega_dot

    with the nominal ``M = J_s - G I_w G^T - delta^T delta`` and, when ``controller.piezo``, the nominal piezo loop
    in ``C`` (``C + delta_p K_p``). Nominal data only (``scenario.spacecraft``, ``wheels``, ``piezo``)."""
    from flexsat.dynamics.plant import piezo_gain_matrix

    sc, wh = scenario.spacecraft, scenario.wheels
    md = sc.modes
    N = md.n_modes
    G = np.asarray(wh.axes, dtype=float)
    J_b = np.asarray(sc.J_s, dtype=float) - G @ np.diag(np.asarray(wh.I_w, dtype=float)) @ G.T
    delta = np.asarray(md.delta, dtype=float).reshape(N, 3)
    M = J_b - delta.T @ delta
    Mi = np.linalg.inv(M)
    wf = np.asarray(md.omega_f, dtype=float)
    C = np.diag(2.0 * np.asarray(md.zeta, dtype=float) * wf)
    if scenario.controller.piezo and scenario.piezo.mode != "off":
        C = C + np.asarray(md.delta_p, dtype=float).reshape(N, 3) @ piezo_gain_matrix(md, scenario.piezo)
    Kk = np.diag(wf**2)
    n = 6 + 2 * N
    A = np.zeros((n, n))
    B = np.zeros((n, 3))
    A[0:3, 3:6] = 0.25 * np.eye(3)
    A[3:6, 6:6 + N] = Mi @ delta.T @ Kk
    A[3:6, 6 + N:] = Mi @ delta.T @ C
    B[3:6] = Mi
    A[6:6 + N, 6 + N:] = np.eye(N)
    A[6 + N:, 6:6 + N] = -Kk - delta @ A[3:6, 6:6 + N]
    A[6 + N:, 6 + N:] = -C - delta @ A[3:6, 6 + N:]
    B[6 + N:] = -delta @ Mi
    return A, B


def lqr_weights(scenario, omega_c: float, q_sigma: float, q_omega: float, q_modes: float, r_torque: float):
    """``(Q, R)`` of the scaled LQR cost (docs/analysis.md §2.2), per axis ``i`` and mode ``k``::

        q_sigma (4 omega_c^2 J_ii sigma_i)^2 + q_omega (omega_c J_ii dw_i)^2
        + q_modes J_bar omega_c^2 (eta_dot_k^2 + omega_k^2 eta_k^2) + r_torque u_i^2

    (``J_bar`` the mean of ``J_ii``): with ``q_sigma = r_torque = 1``, ``q_modes = 0`` a rigid axis closes at
    ``omega_c`` with damping ``sqrt(q_omega + 2) / 2``."""
    J = np.diag(np.asarray(scenario.spacecraft.J_s, dtype=float))
    wf = np.asarray(scenario.spacecraft.modes.omega_f, dtype=float)
    N = wf.size
    q = np.concatenate([q_sigma * (4.0 * omega_c**2 * J) ** 2, q_omega * (omega_c * J) ** 2,
                        q_modes * np.mean(J) * omega_c**2 * wf**2, q_modes * np.mean(J) * omega_c**2 * np.ones(N)])
    return np.diag(q), r_torque * np.eye(3)


def lqr_gain(A, B, Q, R, dt):
    """The discrete-time LQR gain at ``dt`` of the ZOH discretisation of ``(A, B)``; ``(K, A_d, B_d)``."""
    n, m = B.shape
    Mx = np.zeros((n + m, n + m))
    Mx[:n, :n] = A
    Mx[:n, n:] = B
    E = sla.expm(Mx * dt)
    Ad, Bd = E[:n, :n], E[:n, n:]
    X = sla.solve_discrete_are(Ad, Bd, Q, R)
    K = np.linalg.solve(R + Bd.T @ X @ Bd, Bd.T @ X @ Ad)
    return K, Ad, Bd


def _modal_damping(Ad, Bd, K, dt, wf):
    """The smallest damping ratio of the closed-loop poles near the modes (continuous equivalents)."""
    lam = np.linalg.eigvals(Ad - Bd @ K)
    s = np.log(lam.astype(complex)) / dt
    wn = np.abs(s)
    zeta = -s.real / np.maximum(wn, 1e-300)
    out = []
    for w in wf:
        near = np.abs(wn - w) < 0.5 * w
        out.append(np.min(zeta[near]) if np.any(near) else 1.0)
    return float(min(out)) if out else 1.0


def lqr_tuning(scenario):
    """LQR weights from the spacecraft (:mod:`flexsat.control.tuning`): ``q_modes`` by bisection on the
    design model until each mode's closed-loop damping ratio reaches ``tuning.modal_damping``."""
    from flexsat.control.tuning import Tuning, bandwidth

    w, why = bandwidth(scenario)
    z = float(scenario.tuning.damping)
    tu = Tuning(w)
    q_om = max(4.0 * z * z - 2.0, 0.0)
    A, B = design_model(scenario)
    dt = float(scenario.controller.dt_c)
    wf = np.asarray(scenario.spacecraft.modes.omega_f, dtype=float)
    target = float(scenario.tuning.modal_damping)
    qm, note = 0.0, "no flexible modes"
    if wf.size:
        def damp(q):
            Q, R = lqr_weights(scenario, w, 1.0, q_om, q, 1.0)
            K, Ad, Bd = lqr_gain(A, B, Q, R, dt)
            return _modal_damping(Ad, Bd, K, dt, wf)

        lo, hi = 0.0, 1.0
        if damp(0.0) >= target:
            qm, note = 0.0, f"the modes already reach zeta = {target:g} without a modal weight"
        else:
            while damp(hi) < target and hi < 1e12:
                lo, hi = hi, hi * 10.0
            for _ in range(40):
                mid = np.sqrt(lo * hi) if lo > 0 else hi / 10.0
                if damp(mid) >= target:
                    hi = mid
                else:
                    lo = mid
                if hi / max(lo, 1e-300) < 1.01:
                    break
            qm = hi
            note = f"bisection: each mode's closed-loop damping ratio >= tuning.modal_damping = {target:g}"
            if damp(hi) < target:
                note = f"the largest weight tried (modal damping {damp(hi):.3g} < {target:g})"
    tu.put("standard.q_sigma", 1.0, f"scaled: the rigid axis closes at omega_c = {w:.4g} rad/s ({why})")
    tu.put("standard.q_omega", q_om, f"max(4 zeta^2 - 2, 0): damping ratio zeta = {z:g}")
    tu.put("standard.q_modes", float(qm), note)
    tu.put("standard.r_torque", 1.0, "scaled (the torque weight the others are relative to)")
    return tu


def standard_gains(scenario) -> dict:
    """The ``[standard]`` values the controller of ``scenario.controller.kind`` uses: the section as written
    (``tuning.mode = "manual"``) or derived from the spacecraft (``auto``, ``spacecraft``); a dict field -> value,
    plus ``"omega_c"`` (the LQR's design bandwidth, NaN for the manual PD)."""
    st = scenario.standard
    vals = {f: getattr(st, f) for f in ("K", "P", "K_i", "integral_limit", "q_sigma", "q_omega", "q_modes",
                                        "r_torque")}
    omega_c = np.nan
    if scenario.tuning.mode != "manual":
        from flexsat.control.tuning import pd_tuning

        tu = pd_tuning(scenario) if scenario.controller.kind == "pd" else lqr_tuning(scenario)
        for k, v in tu.values.items():
            vals[k.split(".", 1)[1]] = v
        omega_c = tu.omega_c
    if np.isnan(omega_c):
        from flexsat.control.tuning import bandwidth

        omega_c = bandwidth(scenario)[0]
    vals["omega_c"] = float(omega_c)
    return vals


# ----------------------------------------------------------------------------------------- controllers
class _StandardBase:
    """Shared set-up: nominal ``J_b``, the allocation; the compiled update (:meth:`compiled_update`) and the Python
    ``update`` that calls the same kernel."""

    _kernel = None  # the compiled update of the subclass

    def __init__(self, scenario):
        sc, wh = scenario.spacecraft, scenario.wheels
        with single_threaded_blas():
            self.allocation = WheelAllocation.from_wheels(wh)
        G = self.allocation.G
        self.J_b = np.ascontiguousarray(np.asarray(sc.J_s, dtype=float) - G @ np.diag(np.asarray(wh.I_w, float)) @ G.T)
        self.scale = scenario.standard.allocation == "scale"
        self.dt_c = float(scenario.controller.dt_c)
        self.gains = standard_gains(scenario)
        self._nw = self.allocation.n_wheels
        self._ready = False
        self._rec = np.zeros(len(MPC_RECORD_FIELDS))

    @classmethod
    def from_scenario(cls, scn):
        """Build from a scenario's nominal sections (``spacecraft``, ``wheels``, ``piezo``, ``controller``,
        ``standard``, ``tuning``); faults, disturbance and uncertainty are never read."""
        return cls(scn)

    def kernel_state(self):
        raise NotImplementedError

    def compiled_update(self) -> CompiledUpdate:
        """The compiled-controller protocol (:mod:`flexsat.control.compiled`): the kernel and its state; never
        records (no MPC); a built-in, so not guarded as user code."""
        return CompiledUpdate(type(self)._kernel, self.kernel_state(), 0, False)

    def update(self, t: float, meas: Measurement) -> ControlOutput:
        """One update: the compiled kernel on the measurement (the one implementation)."""
        if not self._ready:
            raise RuntimeError(f"{type(self).__name__}.update called before reset")
        out = control_arrays(self._nw)
        type(self)._kernel(self.kernel_state(), float(t), measurement_arrays_of(meas), out, self._rec)
        return make_control_output(out.tau_cmd, out.u_c, out.u_c_raw, out.v, out.v_eff, out.xi_hat, out.u_p)


class PDController(_StandardBase):
    """MRP PD/PID with reference feed-forward (module docstring); ``controller.kind = "pd"``; its update is
    :func:`pd_update`.

    Attributes: ``K``, ``P`` (3,) gains, ``K_i``, ``integral_limit``, ``z`` (3,) the integral state.
    """

    _kernel = pd_update

    def __init__(self, scenario):
        super().__init__(scenario)
        g = self.gains
        self.K = np.ascontiguousarray(g["K"], dtype=float)
        self.P = np.ascontiguousarray(g["P"], dtype=float)
        self.K_i = float(g["K_i"])
        self.integral_limit = float(g["integral_limit"])
        self.z = np.zeros(3)
        self._state = None

    def kernel_args(self):
        """The constant leading fields of :class:`PDState` (then ``z``)."""
        al = self.allocation
        return (self.K, self.P, self.K_i, self.integral_limit, self.dt_c, self.J_b, al.G, al.G_pinv, al.tau_max,
                self.scale)

    def kernel_state(self) -> PDState:
        """The :class:`PDState` of :func:`pd_update` (built once; it holds ``z`` itself)."""
        if self._state is None:
            self._state = PDState(*self.kernel_args(), self.z)
        return self._state

    def reset(self, t0: float, meas: Measurement) -> None:
        """Integral state to zero."""
        self.z[:] = 0.0
        self._ready = True


class LQRController(_StandardBase):
    """LQR on the nominal flexible model (module docstring); ``controller.kind = "lqr"``; its update is
    :func:`lqr_update`.

    Attributes: ``K_lqr`` (3, 6 + 2N) the gain on ``[sigma_BR; delta_omega; eta; eta_dot]``, ``omega_c`` the
    design bandwidth, ``Q``, ``R`` the weights (:func:`lqr_weights`).
    """

    _kernel = lqr_update

    def __init__(self, scenario):
        super().__init__(scenario)
        g = self.gains
        self.omega_c = float(g["omega_c"])
        with single_threaded_blas():
            A, B = design_model(scenario)
            self.Q, self.R = lqr_weights(scenario, self.omega_c, float(g["q_sigma"]), float(g["q_omega"]),
                                         float(g["q_modes"]), float(g["r_torque"]))
            K, _, _ = lqr_gain(A, B, self.Q, self.R, self.dt_c)
        self.K_lqr = np.ascontiguousarray(K)
        self._state = None

    def kernel_args(self):
        """The fields of :class:`LQRState`."""
        al = self.allocation
        return (self.K_lqr, self.J_b, al.G, al.G_pinv, al.tau_max, self.scale)

    def kernel_state(self) -> LQRState:
        """The :class:`LQRState` of :func:`lqr_update`."""
        if self._state is None:
            self._state = LQRState(*self.kernel_args())
        return self._state

    def reset(self, t0: float, meas: Measurement) -> None:
        """No internal state."""
        self._ready = True
