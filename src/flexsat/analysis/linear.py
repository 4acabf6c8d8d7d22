"""Linear models of the flexible plant, of the controllers and of the closed loop (docs/analysis.md §1).

:func:`linearize_plant` returns the Jacobian of the truth plant's derivative
(:func:`flexsat.dynamics.model.derivative_into`, through :class:`flexsat.dynamics.plant.Plant`) about a stated
operating point (:class:`OperatingPoint`), derived analytically from the equations of docs/model.md §2.2 to
§2.5 (hub, modes, wheels with their motor model, the piezo loop in its linear region)::

    Omega   = h_w / I_w - G^T omega
    tau_w   = e_f tau_c - b_f Omega                         (ideal; b_f the viscous friction, 0 without friction)
    tau_w   = e_f K_m i_a - b Omega,  di_a/dt = (R_a/L_a + 1/tau_c) ((tau_c + b_hat Omega)/K_m - i_a)   (dc_motor)
    u_p     = u_p,ext + K_p eta_dot
    m       = C eta_dot + K eta + delta_p u_p
    omega_dot = M^-1 ( [H_0 x] omega + delta^T m - G tau_w + L_ext ),   H_0 = J_b omega_0 + delta^T eta_dot_0 + G h_w,0
    eta_ddot  = -m - delta omega_dot
    sigma_dot = G(sigma_0) omega,   h_w_dot = tau_w

at a point of rest of the hub (``omega_0 = 0``, ``eta_0 = eta_dot_0 = 0``; the wheels may spin), so that the
gyroscopic term is ``[H_0 x]`` and the kinematics ``G(sigma_0)``. The ledger, the friction-law flags and the
wheel angles do not feed back and are left out; Coulomb friction has zero slope away from ``Omega = 0`` and the
environment torques (gravity gradient, magnetic) are not linearised (they are off in the paper's scenarios):
:func:`linearize_plant` refuses them. States, inputs and outputs are named, with units (:class:`LinearModel`).

The controllers' linear forms (:func:`controller_linear`) are discrete-time at their own sample time: the PD and
the LQR of :mod:`flexsat.control.standard` at ``controller.dt_c``; the hybrid's loop is lifted to the MPC period
``t_s`` (:func:`hybrid_lifted_loop`), broken at the virtual input ``v`` the MPC holds over each period (the inner
FBL + ESO loop at ``dt_c`` folded into the plant), with the MPC's unconstrained gain
(:func:`flexsat.control.hybrid.unconstrained_mpc_gain`), the same model as
:func:`flexsat.control.hybrid.small_signal_loop` but with the flexible modes and the full 3-axis plant.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from flexsat.attitude import mrp_G
from flexsat.dynamics.plant import Plant, piezo_gain_matrix
from flexsat.params import ParameterError

__all__ = ["OperatingPoint", "LinearModel", "linearize_plant", "plant_state_point", "finite_difference_jacobian",
           "discretize_zoh", "body_torque_plant", "reduce_conserved", "require_control"]

_AX = "xyz"


def require_control():
    """Import python-control, or raise a one-line :class:`flexsat.errors.FlexsatError` naming the extra."""
    try:
        import control  # noqa: F401
    except ImportError:
        from flexsat.errors import FlexsatError

        raise FlexsatError("python-control is not installed: pip install 'flexsat[analysis]' (or pip install "
                           "control)") from None
    return control


@dataclass(frozen=True)
class OperatingPoint:
    """Where the plant is linearised: the hub at rest at ``sigma_BN``, the wheels at relative speeds ``Omega``
    (rad/s, one per wheel; ``None``: at rest) and time ``t`` (s; after ``faults.onset`` the wheels' effectiveness
    applies). The modes are at rest (``eta = eta_dot = 0``)."""

    sigma_BN: tuple = (0.0, 0.0, 0.0)
    Omega: tuple | None = None
    t: float = 0.0


@dataclass(frozen=True)
class LinearModel:
    """A continuous (``dt = 0``) or discrete (``dt > 0``) state-space model with named signals and units.

    ``x_dot = A x + B u``, ``y = C x + D u`` (or ``x[k+1] = A x[k] + B u[k]``). ``state_names``,
    ``input_names``, ``output_names`` and the matching ``*_units`` list every signal in order.
    :meth:`to_control` gives the python-control ``StateSpace`` with the same names.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    state_names: tuple
    input_names: tuple
    output_names: tuple
    state_units: tuple = ()
    input_units: tuple = ()
    output_units: tuple = ()
    dt: float = 0.0
    meta: dict = field(default_factory=dict)

    def to_control(self):
        """The python-control ``StateSpace`` (named states, inputs, outputs; ``dt`` kept)."""
        ct = require_control()
        kw = {} if self.dt == 0.0 else {"dt": self.dt}
        return ct.ss(self.A, self.B, self.C, self.D, states=list(self.state_names), inputs=list(self.input_names),
                     outputs=list(self.output_names), **kw)

    def frequency_response(self, omega) -> np.ndarray:
        """``H(j w)`` (continuous) or ``H(e^{j w dt})`` (discrete), shape ``(len(omega), n_out, n_in)``."""
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        n = self.A.shape[0]
        out = np.empty((omega.size, self.C.shape[0], self.B.shape[1]), dtype=complex)
        for k, w in enumerate(omega):
            s = 1j * w if self.dt == 0.0 else np.exp(1j * w * self.dt)
            out[k] = self.C @ np.linalg.solve(s * np.eye(n) - self.A, self.B) + self.D
        return out

    def select(self, inputs=None, outputs=None) -> "LinearModel":
        """The sub-model of the named ``inputs`` and ``outputs`` (``None``: all)."""
        ii = [self.input_names.index(n) for n in inputs] if inputs is not None else list(range(self.B.shape[1]))
        oo = [self.output_names.index(n) for n in outputs] if outputs is not None else list(range(self.C.shape[0]))
        pick = lambda t, idx: tuple(t[i] for i in idx) if t else ()  # noqa: E731
        return LinearModel(self.A, self.B[:, ii], self.C[oo], self.D[np.ix_(oo, ii)], self.state_names,
                           pick(self.input_names, ii), pick(self.output_names, oo), self.state_units,
                           pick(self.input_units, ii), pick(self.output_units, oo), self.dt, dict(self.meta))


def _names(base, n):
    return [f"{base}[{i}]" for i in range(n)]


def plant_state_point(plant: Plant, op: OperatingPoint) -> np.ndarray:
    """The full plant state (module layout of :mod:`flexsat.dynamics.model`) of an operating point: the wheels'
    absolute momenta ``I_w Omega`` and, with the dc_motor actuator, the current that holds zero command
    (``i_a = b_hat Omega / K_m``)."""
    L = plant.layout
    x = np.zeros(L.size)
    x[L.sigma] = np.asarray(op.sigma_BN, dtype=float)
    Om = np.zeros(L.n_wheels) if op.Omega is None else np.asarray(op.Omega, dtype=float).reshape(-1)
    if Om.shape != (L.n_wheels,):
        raise ParameterError("analysis.Omega", f"needs {L.n_wheels} wheel speeds, got {Om.size}")
    x[L.h_w] = plant.I_w * Om
    if L.dc_motor:
        x[L.i_a] = plant.model.motor.b_hat * Om / plant.model.motor.K_m
    return x


def linearize_plant(plant: Plant, op: OperatingPoint = OperatingPoint()) -> LinearModel:
    """The analytic linearisation of ``plant`` about ``op`` (module docstring).

    States ``[sigma_BN (3) | omega_BN_B (3) | eta (N) | eta_dot (N) | h_w (n) | i_a (n, dc_motor)]``, inputs
    ``[tau_cmd (n) | u_p_ext (3) | L_ext (3)]`` (wheel motor commands, external piezo inputs, external body
    torque), outputs the measurement the controllers get ``[sigma_BN | omega_BN_B | eta | eta_dot | h_w]`` and
    the wheel speeds ``Omega``. ``meta["x0"]`` is the full plant state of the point (:func:`plant_state_point`),
    ``meta["state_index"]`` the plant-state index of each linear state.

    Raises
    ------
    ParameterError
        Environment torques on, the wheel imbalance on, or Stribeck friction (not linearised here).
    """
    m = plant.model
    if m.env_on:
        raise ParameterError("environment", "the gravity-gradient / magnetic torques are not linearised "
                             "(turn them off for the analysis)")
    if m.jit_on:
        raise ParameterError("wheels.imbalance", "the wheel imbalance is not linearised (set it to \"none\")")
    if m.fr_kind == 2:
        raise ParameterError("wheels.friction", "Stribeck friction is not linearised (coulomb or none)")
    L = plant.layout
    N, n, dc = L.n_modes, L.n_wheels, L.dc_motor
    x0 = plant_state_point(plant, op)
    sigma0 = x0[L.sigma]
    h0 = x0[L.h_w]
    G, Iw = m.G, m.I_w
    H0 = G @ h0
    Mi = m.M_inv
    delta, delta_p = m.delta, m.delta_p
    Cm, Km = np.diag(m.c_diag), np.diag(m.k_diag)
    Kp = m.K_p
    faulted = op.t >= m.t_fault
    eff = m.eff if faulted else np.ones(n)
    nx = 6 + 2 * N + n + (n if dc else 0)
    nu = n + 6
    i_s, i_w, i_e, i_p, i_h = 0, 3, 6, 6 + N, 6 + 2 * N
    i_i = i_h + n
    A = np.zeros((nx, nx))
    B = np.zeros((nx, nu))
    # wheel speeds Omega = Sh x  (rows: wheels)
    Sh = np.zeros((n, nx))
    Sh[:, i_h:i_h + n] = np.diag(1.0 / Iw)
    Sh[:, i_w:i_w + 3] = -G.T
    # net wheel torque tau_w = Tx x + Tu u
    Tx = np.zeros((n, nx))
    Tu = np.zeros((n, nu))
    if dc:
        mot = m.motor
        Tx[:, i_i:i_i + n] = mot.K_m * np.diag(eff)
        Tx -= m.b * Sh
        rate = mot.R_a / mot.L_a + 1.0 / mot.tau_c
        # di/dt = rate ((tau_c + b_hat Omega)/K_m - i)
        A[i_i:i_i + n] = rate * (mot.b_hat / mot.K_m) * Sh
        A[i_i:i_i + n, i_i:i_i + n] -= rate * np.eye(n)
        B[i_i:i_i + n, 0:n] = rate / mot.K_m * np.eye(n)
    else:
        Tu[:, 0:n] = np.diag(eff)
        if m.fr_kind != 0:
            Tx -= m.b * Sh
    # piezo u_p = up_ext + K_p eta_dot; modal force m = C eta_dot + K eta + delta_p u_p
    Mx = np.zeros((N, nx))
    Mu = np.zeros((N, nu))
    Mx[:, i_e:i_e + N] = Km
    Mx[:, i_p:i_p + N] = Cm + delta_p @ Kp
    Mu[:, n:n + 3] = delta_p
    # omega_dot = M^-1 ([H0 x] omega + delta^T m - G tau_w + L_ext)
    Wx = np.zeros((3, nx))
    Wu = np.zeros((3, nu))
    Wx[:, i_w:i_w + 3] = np.array([[0.0, -H0[2], H0[1]], [H0[2], 0.0, -H0[0]], [-H0[1], H0[0], 0.0]])
    Wx += delta.T @ Mx - G @ Tx
    Wu += delta.T @ Mu - G @ Tu
    Wu[:, n + 3:n + 6] += np.eye(3)
    Wx, Wu = Mi @ Wx, Mi @ Wu
    A[i_s:i_s + 3, i_w:i_w + 3] = mrp_G(np.ascontiguousarray(sigma0))
    A[i_w:i_w + 3] = Wx
    B[i_w:i_w + 3] = Wu
    A[i_e:i_e + N, i_p:i_p + N] = np.eye(N)
    A[i_p:i_p + N] = -Mx - delta @ Wx
    B[i_p:i_p + N] = -Mu - delta @ Wu
    A[i_h:i_h + n] = Tx
    B[i_h:i_h + n] = Tu
    ny = 6 + 2 * N + n
    C = np.zeros((ny + n, nx))
    C[:ny, :ny] = np.eye(ny)
    C[ny:] = Sh
    D = np.zeros((ny + n, nu))
    sn = (_names("sigma_BN", 3) + _names("omega_BN_B", 3) + _names("eta", N) + _names("eta_dot", N)
          + _names("h_w", n) + (_names("i_a", n) if dc else []))
    su = (["-"] * 3 + ["rad/s"] * 3 + ["kg^1/2 m"] * N + ["kg^1/2 m/s"] * N + ["N m s"] * n
          + (["A"] * n if dc else []))
    inn = _names("tau_cmd", n) + _names("u_p_ext", 3) + _names("L_ext", 3)
    inu = ["N m"] * n + ["-"] * 3 + ["N m"] * 3
    on = sn[:ny] + _names("Omega", n)
    ou = su[:ny] + ["rad/s"] * n
    idx = list(range(6 + 2 * N + n)) + ([L.i_a.start + j for j in range(n)] if dc else [])
    return LinearModel(A, B, C, D, tuple(sn), tuple(inn), tuple(on), tuple(su), tuple(inu), tuple(ou), 0.0,
                       {"x0": x0, "state_index": idx, "op": op, "omega_f": np.sqrt(m.k_diag),
                        "zeta": m.c_diag / (2.0 * np.sqrt(m.k_diag)) if N else np.zeros(0)})


def finite_difference_jacobian(plant: Plant, lin: LinearModel, *, h_rel: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """``(A_fd, B_fd)``: central differences of :meth:`Plant.derivative` at ``lin.meta["x0"]`` on the linear
    model's states and inputs (step ``h_rel`` times the entry's scale, at least ``h_rel``)."""
    x0 = lin.meta["x0"]
    idx = lin.meta["state_index"]
    t = float(lin.meta["op"].t)
    n = plant.layout.n_wheels
    nx, nu = len(idx), lin.B.shape[1]

    def f(x, u):
        return plant.derivative(t, x, u[:n], u[n:n + 3], u[n + 3:n + 6])[idx]

    u0 = np.zeros(nu)
    A = np.empty((nx, nx))
    B = np.empty((nx, nu))
    for j, k in enumerate(idx):
        h = h_rel * max(1.0, abs(x0[k]))
        xp, xm = x0.copy(), x0.copy()
        xp[k] += h
        xm[k] -= h
        A[:, j] = (f(xp, u0) - f(xm, u0)) / (2.0 * h)
    for j in range(nu):
        up, um = u0.copy(), u0.copy()
        up[j] += h_rel
        um[j] -= h_rel
        B[:, j] = (f(x0, up) - f(x0, um)) / (2.0 * h_rel)
    return A, B


def discretize_zoh(lin: LinearModel, dt: float) -> LinearModel:
    """The exact zero-order-hold discretisation at ``dt`` (inputs held over each period)."""
    nx, nu = lin.B.shape
    Mx = np.zeros((nx + nu, nx + nu))
    Mx[:nx, :nx] = lin.A
    Mx[:nx, nx:] = lin.B
    E = sla.expm(Mx * dt)
    return LinearModel(E[:nx, :nx], E[:nx, nx:], lin.C, lin.D, lin.state_names, lin.input_names, lin.output_names,
                       lin.state_units, lin.input_units, lin.output_units, float(dt), dict(lin.meta))


def body_torque_plant(lin: LinearModel, G_pinv_nominal: np.ndarray) -> LinearModel:
    """The plant seen from a body-torque command ``u_c`` (3): ``tau_cmd = -G^+ u_c`` with the controller's
    nominal allocation (docs/model.md §16), outputs the measurement (no wheel speeds)."""
    n = G_pinv_nominal.shape[0]
    B = -lin.B[:, :n] @ G_pinv_nominal
    ny = len(lin.output_names) - n
    return LinearModel(lin.A, B, lin.C[:ny], np.zeros((ny, 3)), lin.state_names, tuple(_names("u_c", 3)),
                       lin.output_names[:ny], lin.state_units, ("N m",) * 3, lin.output_units[:ny], lin.dt,
                       dict(lin.meta))


def piezo_matrix(scenario) -> np.ndarray:
    """``K_p`` of the scenario's truth piezo loop (docs/model.md §2.4)."""
    from flexsat.dynamics.plant import truth_piezo

    return piezo_gain_matrix(scenario.spacecraft.modes, truth_piezo(scenario))


def reduce_conserved(lin: LinearModel, *, rtol: float = 1e-9) -> LinearModel:
    """The model restricted to the subspace where its conserved, uncontrollable quantities are zero.

    A row vector ``w`` with ``w^T [A B] = 0`` is a quantity no input changes (with the body-torque input: the total
    angular momentum ``J_b omega + delta^T eta_dot + G h_w``, and the wheels' null-space momentum, which the
    minimum-norm allocation never commands). Its poles sit at ``s = 0`` whatever the controller; perturbations
    with zero momentum stay in the invariant subspace ``{x : W^T x = 0}``, and the model on it (``x = V xi``,
    ``V`` an orthonormal basis, ``xi_dot = V^T A V xi + V^T B u``) is what the loop analysis uses (the margins are
    then computed without exact pole-zero cancellations at ``z = 1``). ``meta["V"]`` keeps the basis.
    """
    AB = np.hstack([lin.A, lin.B])
    U, sv, _ = np.linalg.svd(AB, full_matrices=True)
    tol = rtol * max(sv[0] if sv.size else 1.0, 1.0)
    rank = int(np.sum(sv > tol))
    W = U[:, rank:]  # left null space of [A B]: (n, k)
    if W.shape[1] == 0:
        return lin
    V = U[:, :rank]  # its orthogonal complement
    meta = dict(lin.meta)
    meta["V"] = V
    meta["conserved"] = W
    n = V.shape[1]
    return LinearModel(V.T @ lin.A @ V, V.T @ lin.B, lin.C @ V, lin.D, tuple(f"xi[{i}]" for i in range(n)),
                       lin.input_names, lin.output_names, (), lin.input_units, lin.output_units, lin.dt, meta)
