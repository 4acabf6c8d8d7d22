"""The controllers' linear forms, the loops broken at one channel and the closed loop (docs/analysis.md §1, §2).

Everything here is discrete-time at the controller's own sample time:

* ``pd``, ``lqr``: the plant (:func:`flexsat.analysis.linear.linearize_plant` of the *nominal* spacecraft with the
  scenario's wheels and its analog piezo loop, no fault) discretised with a zero-order hold at ``controller.dt_c``
  and seen from the body torque ``u_c`` through the nominal allocation ``tau = -G^+ u_c`` (saturation inactive);
  the controller's linear form (:func:`standard_linear`) is the law of :mod:`flexsat.control.standard` linearised
  at the operating point (the integral state of the PID is its only state).
* ``hybrid``: lifted to the MPC period ``t_s`` (:func:`hybrid_loop`): over one period the inner loop (nominal FBL
  linearised at the point, ``u = M G(sigma_0)^-1 (v - xi_hat) - N_lin(x)``, the cascade ESO's forward-Euler step
  in its linear region, the plant's ZOH at ``dt_c``) is linear and time-invariant with the held virtual input
  ``v`` as its input; the MPC's unconstrained first move ``v <- v + k_e y + k_edot y_dot + k_v v``
  (:func:`flexsat.control.hybrid.unconstrained_mpc_gain`) closes it at the start of each period (the order of
  :func:`flexsat.control.hybrid.small_signal_loop`, here with the flexible modes and the three coupled axes).
  Its "actuator" channels are the three entries of ``v``; its "sensor" channels the MPC's attitude inputs ``y_i``.

:func:`broken_loop` breaks one channel with every other loop closed (loop-at-a-time) and returns ``L`` with the
negative-feedback convention of python-control (the closed loop is ``L / (1 + L)`` at that channel).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexsat.analysis.linear import (LinearModel, OperatingPoint, body_torque_plant, discretize_zoh,
                                     linearize_plant, reduce_conserved)
from flexsat.attitude import mrp_G
from flexsat.dynamics.plant import Plant, truth_piezo
from flexsat.params import ParameterError

__all__ = ["LoopSystem", "analysis_plant", "standard_linear", "hybrid_loop", "loop_system", "broken_loop",
           "closed_loop"]


@dataclass(frozen=True)
class LoopSystem:
    """A discrete plant ``(A, B, C)`` (no feed-through) and controller ``(Ac, Bc, Cc, Dc)`` at sample time ``dt``
    closed as ``u = controller(y)``. ``input_names`` name the plant inputs (the actuator channels),
    ``output_names`` its outputs (the sensor channels); ``sensor_channels`` the output indices a sensor break may
    open (the attitude measurements); ``modes`` the structural frequencies (rad/s) and ``kind`` the controller."""

    plant: LinearModel
    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray
    dt: float
    sensor_channels: tuple
    modes: np.ndarray
    kind: str
    note: str = ""

    def controller_model(self) -> LinearModel:
        """The controller's linear form (discrete at ``dt``): inputs the plant's outputs (the sensors), outputs the
        plant's inputs (the actuators); ``to_control()`` gives the python-control ``StateSpace``."""
        nc = self.Ac.shape[0]
        return LinearModel(self.Ac, self.Bc, self.Cc, self.Dc, tuple(f"xc[{i}]" for i in range(nc)),
                           self.plant.output_names, self.plant.input_names, dt=self.dt, meta={"kind": self.kind})

    def closed_loop_model(self) -> LinearModel:
        """The closed loop (discrete at ``dt``): inputs a disturbance added at the actuators, outputs the sensors;
        states the plant's then the controller's."""
        A, B, C = self.plant.A, self.plant.B, self.plant.C
        nc = self.Ac.shape[0]
        Bcl = np.vstack([B, np.zeros((nc, B.shape[1]))])
        Ccl = np.hstack([C, np.zeros((C.shape[0], nc))])
        names = tuple(self.plant.state_names) + tuple(f"xc[{i}]" for i in range(nc))
        return LinearModel(closed_loop(self), Bcl, Ccl, np.zeros((C.shape[0], B.shape[1])), names,
                           tuple(f"d:{n}" for n in self.plant.input_names), self.plant.output_names, dt=self.dt,
                           meta={"kind": self.kind})


def analysis_plant(scenario, op: OperatingPoint = OperatingPoint()) -> tuple[Plant, LinearModel]:
    """The plant the analysis designs against: the *nominal* spacecraft, the scenario's wheels and actuator, its
    analog piezo loop (:func:`flexsat.dynamics.plant.truth_piezo`), no fault, no disturbance, no environment;
    and its linearisation about ``op``."""
    p = Plant(scenario.spacecraft, scenario.wheels, truth_piezo(scenario))
    return p, linearize_plant(p, op)


def _loop_plant(lin: LinearModel, G_pinv) -> LinearModel:
    """The body-torque plant the loops use: outputs ``[sigma | omega | eta | eta_dot]`` (the linearised controllers
    do not read ``h_w``: it enters their laws only through the point's constant ``h_w,0``), restricted to zero
    conserved momentum (:func:`flexsat.analysis.linear.reduce_conserved`)."""
    bt = body_torque_plant(lin, G_pinv)
    N = int(lin.meta["omega_f"].size)
    return reduce_conserved(bt.select(outputs=bt.output_names[:6 + 2 * N]))


def standard_linear(scenario, controller, plant_lin: LinearModel) -> tuple:
    """``(Ac, Bc, Cc, Dc)`` of the PD or LQR controller on the measurement ``[sigma | omega | eta | eta_dot |
    h_w]`` (body torque out), linearised at the plant's operating point: the gyroscopic term gives
    ``-[(G h_w,0) x] omega``, the PID's integral ``z[k+1] = z[k] + dt_c K sigma`` and ``u = -K_i z``."""
    N = int(plant_lin.meta["omega_f"].size)
    nw = controller.allocation.n_wheels
    ny = 6 + 2 * N
    x0 = plant_lin.meta["x0"]
    h0 = x0[6 + 2 * N:6 + 2 * N + nw]
    v = controller.allocation.G @ h0
    Sv = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    D = np.zeros((3, ny))
    D[:, 3:6] -= Sv
    from flexsat.control.standard import PDController

    if isinstance(controller, PDController):
        D[:, 0:3] -= np.diag(controller.K)
        D[:, 3:6] -= np.diag(controller.P)
        if controller.K_i > 0.0:
            Ac = np.eye(3)
            Bc = np.zeros((3, ny))
            Bc[:, 0:3] = controller.dt_c * np.diag(controller.K)
            Cc = -controller.K_i * np.eye(3)
            return Ac, Bc, Cc, D
    else:
        D[:, 0:6 + 2 * N] -= controller.K_lqr
    return np.zeros((0, 0)), np.zeros((0, ny)), np.zeros((3, 0)), D


def hybrid_loop(scenario, op: OperatingPoint = OperatingPoint()) -> LoopSystem:
    """The hybrid's loop lifted to ``t_s`` (module docstring). Plant state ``[x_plant (ZOH at dt_c) | ESO (4 per
    axis)]``, input ``v`` (3), outputs ``[y (3) | y_dot (3)]``; controller state ``v_prev`` (3)."""
    from flexsat.control.eso import eso_parameters
    from flexsat.control.hybrid import mpc_ratio, unconstrained_mpc_gain
    from flexsat.control.tuning import tuned_scenario

    scn = tuned_scenario(scenario)
    c = scn.controller
    plant, lin = analysis_plant(scn, op)
    dt = float(c.dt_c)
    ratio = mpc_ratio(float(c.t_s), dt)
    N, nw = plant.n_modes, plant.n_wheels
    from flexsat.control.allocation import pseudo_inverse
    from flexsat.control.fbl import NominalModel

    nom = NominalModel.from_parameters(scn.spacecraft, scn.wheels, scn.piezo, piezo_on=bool(c.piezo))
    Pd = discretize_zoh(_loop_plant(lin, pseudo_inverse(np.asarray(scn.wheels.axes, float))), dt)
    nx = Pd.A.shape[0]
    sig0 = np.ascontiguousarray(np.asarray(op.sigma_BN, dtype=float))
    Gs = mrp_G(sig0)
    Gs_inv = np.linalg.inv(Gs)
    M = np.asarray(nom.M)
    # N_lin(x) on the linear state: [H0 x] omega + delta^T (C eta_dot + K eta + delta_p u_p), nominal model
    x0 = lin.meta["x0"]
    H0 = np.asarray(nom.G) @ x0[6 + 2 * N:6 + 2 * N + nw]
    V = Pd.meta.get("V")
    Nl = np.zeros((3, lin.A.shape[0]))
    Nl[:, 3:6] = np.array([[0.0, -H0[2], H0[1]], [H0[2], 0.0, -H0[0]], [-H0[1], H0[0], 0.0]])
    delta = np.asarray(nom.delta).reshape(N, 3)
    Cm = np.diag(np.asarray(nom.c_diag))
    if nom.piezo_on:
        Cm = Cm + np.asarray(nom.delta_p).reshape(N, 3) @ np.asarray(nom.K_p).reshape(3, N)
    Nl[:, 6:6 + N] = delta.T @ np.diag(np.asarray(nom.k_diag))
    Nl[:, 6 + N:6 + 2 * N] = delta.T @ Cm
    if V is not None:
        Nl = Nl @ V
    MG = M @ Gs_inv
    p = eso_parameters(c)
    eso_on = bool(c.eso)
    ne = 12 if eso_on else 0
    nX = nx + ne
    # inner step on X = [x | eso(axis-major: z1, z2, s1, s2 per axis)], input v:
    #   xi = z2 + s2;  u = MG (v - xi) - Nl x;  x+ = Ad x + Bd u;  eso+ = eso + dt (Ae eso + Bw ydot + Bu v_eff)
    Xi = np.zeros((3, nX))
    if eso_on:
        for a in range(3):
            Xi[a, nx + 4 * a + 1] = 1.0
            Xi[a, nx + 4 * a + 3] = 1.0
    Ux = -MG @ Xi
    Ux[:, :nx] -= Nl
    Uv = MG.copy()
    S = np.zeros((nX, nX))
    Sv = np.zeros((nX, 3))
    S[:nx, :nx] = Pd.A
    S[:nx] += Pd.B @ Ux
    Sv[:nx] = Pd.B @ Uv
    if eso_on:
        b1, b3 = p.beta1, p.beta3
        g1, g2 = p.beta2 * p.lin1, p.beta4 * p.lin2
        Ae = np.array([[-b1, 1.0, 0.0, 0.0], [-g1, 0.0, 0.0, 0.0], [0.0, 1.0, -b3, 1.0], [0.0, 0.0, -g2, 0.0]])
        Bw = np.array([b1, g1, b3, g2])
        Bu = p.b0 * np.array([1.0, 0.0, 1.0, 0.0])
        Ydot = np.zeros((3, nX))
        Ydot[:, :nx] = Gs @ Pd.C[3:6]
        # v_eff = E + D u_c = v - xi in the linear region (the FBL identity)
        Veff_x, Veff_v = -Xi, np.eye(3)
        for a in range(3):
            r = slice(nx + 4 * a, nx + 4 * a + 4)
            S[r, r] += np.eye(4) + dt * Ae
            S[r] += dt * (np.outer(Bw, Ydot[a]) + np.outer(Bu, Veff_x[a]))
            Sv[r] += dt * np.outer(Bu, Veff_v[a])
    # lift over one MPC period: X[k+1] = Phi X[k] + Gam v[k]
    Phi = np.eye(nX)
    Gam = np.zeros((nX, 3))
    for _ in range(ratio):
        Gam = S @ Gam + Sv
        Phi = S @ Phi
    Cz = np.zeros((6, nX))
    Cz[0:3, :nx] = Pd.C[0:3]
    Cz[3:6, :nx] = Gs @ Pd.C[3:6]
    names_x = tuple(Pd.state_names) + tuple(f"eso[{i}]" for i in range(ne))
    P = LinearModel(Phi, Gam, Cz, np.zeros((6, 3)), names_x, ("v[0]", "v[1]", "v[2]"),
                    ("y[0]", "y[1]", "y[2]", "y_dot[0]", "y_dot[1]", "y_dot[2]"), (), ("1/s^2",) * 3,
                    ("-",) * 3 + ("1/s",) * 3, float(c.t_s), dict(lin.meta))
    K = np.array([unconstrained_mpc_gain(c, a) for a in range(3)])  # (3, 3): k_e, k_edot, k_v per axis
    # controller: xc = v_prev; v = (1 + k_v) xc + k_e y + k_edot y_dot (output = next state)
    Ac = np.diag(1.0 + K[:, 2])
    Bc = np.hstack([np.diag(K[:, 0]), np.diag(K[:, 1])])
    return LoopSystem(P, Ac, Bc, Ac.copy(), Bc.copy(), float(c.t_s), (0, 1, 2), np.asarray(lin.meta["omega_f"]),
                      "hybrid", note=f"lifted to t_s = {c.t_s:g} s ({ratio} inner updates of {dt:g} s); actuator "
                      "channels: the virtual input v")


def loop_system(scenario, op: OperatingPoint = OperatingPoint()) -> LoopSystem:
    """The :class:`LoopSystem` of ``scenario.controller.kind`` (pd, lqr or hybrid)."""
    kind = scenario.controller.kind
    if kind == "hybrid":
        return hybrid_loop(scenario, op)
    if kind not in ("pd", "lqr"):
        raise ParameterError("controller.kind", f"{kind!r} has no linear form (pd, lqr, hybrid)")
    from flexsat.control.standard import LQRController, PDController

    ctl = (PDController if kind == "pd" else LQRController).from_scenario(scenario)
    plant, lin = analysis_plant(scenario, op)
    dt = float(scenario.controller.dt_c)
    Pd = discretize_zoh(_loop_plant(lin, ctl.allocation.G_pinv), dt)
    Ac, Bc, Cc, Dc = standard_linear(scenario, ctl, lin)
    return LoopSystem(Pd, Ac, Bc, Cc, Dc, dt, (0, 1, 2), np.asarray(lin.meta["omega_f"]), kind,
                      note=f"ZOH at dt_c = {dt:g} s; actuator channels: the body torque u_c (tau = -G^+ u_c)")


def broken_loop(ls: LoopSystem, where: str, channel: int) -> LinearModel:
    """The loop broken at actuator (``where = "input"``) or sensor (``"output"``) ``channel``, all others closed;
    SISO ``L`` with the negative-feedback convention (module docstring)."""
    A, B, C = ls.plant.A, ls.plant.B, ls.plant.C
    Ac, Bc, Cc, Dc = ls.Ac, ls.Bc, ls.Cc, ls.Dc
    n, nc = A.shape[0], Ac.shape[0]
    if where == "input":
        e = np.zeros((B.shape[1], 1))
        e[channel] = 1.0
        S = np.eye(B.shape[1]) - e @ e.T
        AA = np.block([[A + B @ S @ Dc @ C, B @ S @ Cc], [Bc @ C, Ac]])
        BB = np.vstack([B @ e, np.zeros((nc, 1))])
        CC = -np.hstack([e.T @ Dc @ C, e.T @ Cc])
        name = ls.plant.input_names[channel]
    elif where == "output":
        e = np.zeros((C.shape[0], 1))
        e[channel] = 1.0
        S = np.eye(C.shape[0]) - e @ e.T
        AA = np.block([[A + B @ Dc @ S @ C, B @ Cc], [Bc @ S @ C, Ac]])
        BB = np.vstack([B @ Dc @ e, Bc @ e])
        CC = -np.hstack([e.T @ C, np.zeros((1, nc))])
        name = ls.plant.output_names[channel]
    else:
        raise ValueError(f"where must be 'input' or 'output', got {where!r}")
    return LinearModel(AA, BB, CC, np.zeros((1, 1)), tuple(f"x[{i}]" for i in range(n + nc)), (f"w:{name}",),
                       (f"r:{name}",), dt=ls.dt, meta={"where": where, "channel": channel, "name": name})


def closed_loop(ls: LoopSystem) -> np.ndarray:
    """The closed-loop state matrix ``[[A + B Dc C, B Cc], [Bc C, Ac]]`` (discrete at ``ls.dt``)."""
    A, B, C = ls.plant.A, ls.plant.B, ls.plant.C
    return np.block([[A + B @ ls.Dc @ C, B @ ls.Cc], [ls.Bc @ C, ls.Ac]])
