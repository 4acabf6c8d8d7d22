"""Modal-state observer: a discrete Kalman filter on the nominal modal model (flight-software side).

The nominal plant linearised about rest (the gyroscopic term ``omega x H_B`` dropped), with the body
torque ``u`` (the controller's command ``u_c``) and the nominal strain-rate piezo loop
``u_p = K_p eta_dot`` folded in (``flexsat.dynamics.plant.piezo_gain_matrix``; docs/model.md)::

    omega_dot = M^-1 [ delta^T (C eta_dot + K eta + delta_p u_p) + u ],   M = J_b - delta^T delta
    eta_ddot  = -C eta_dot - K eta - delta omega_dot - delta_p u_p

i.e. ``x_dot = A x + B u`` with ``x = [eta (N) | eta_dot (N)]``. Discretised with a zero-order hold
on ``u`` over the filter period ``dt`` (``Phi = e^{A dt}``, ``Gamma = int_0^dt e^{A s} ds B``) and
the process noise of a white torque uncertainty of ``torque_sigma`` N m (1 sigma, per axis, held
over ``dt``: ``Q_d = Gamma Gamma^T torque_sigma^2`` plus ``modal_sigma^2 dt`` on ``eta_dot``).
Measurements: the strain sensors ``y = delta_p^T eta + v``, ``R = strain_sigma^2 I``.

Torque mismatch (``mismatch_sigma > 0``): the torque that excites the modes is ``u_c + d``, with
``d`` (3, N m) the mismatch between the effective and the commanded torque (effectiveness loss and
bias of the actuators, the truth inertia, disturbances, all seen through the nominal model), a
first-order Gauss-Markov process estimated as three more states (an input-disturbance observer;
colored process noise by state augmentation: Simon, *Optimal State Estimation*, 2006, §7.2)::

    d_dot = -d / tau_d + w_d,   E[w_d w_d^T] = (2 sigma_d^2 / tau_d) I       (stationary 1-sigma sigma_d)
    x_a = [eta | eta_dot | d],  A_a = [[A, B], [0, -I / tau_d]],  B_a = [B; 0]

``Phi_a``, ``Gamma_a`` by the same zero-order hold, the Gauss-Markov part of ``Q`` by Van Loan's method
(IEEE TAC 23(3), 1978: ``expm([[-A_a, G q G^T], [0, A_a^T]] dt)``, ``G = [0; I]``), the white-torque
and modal parts as above; ``H_a = [delta_p^T | 0 | 0]``. ``d`` is observable from the strain: a constant ``d`` gives
a static deflection ``eta = -A^-1 B d`` seen by full-rank ``delta_p^T``.

Joseph-form update; the filter gives ``eta_hat``, ``eta_dot_hat`` (and ``d_hat``). Once the covariance
has reached the fixed point of the Riccati recursion the filter keeps its gain (:func:`modal_step`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg
from numba import njit

from flexsat.jit import KERNEL
from flexsat.navigation.small import inv3, mm, mm_bt, mv, sym_into

__all__ = ["ModalModel", "modal_model", "modal_step", "run_modal_observer", "ModalObserver", "STEADY_RTOL"]


class ModalModel(NamedTuple):
    """The discrete modal model of :func:`modal_model` with ``n = 2N + n_d`` states: ``Phi`` (n, n),
    ``Gamma`` (n, 3), ``Q`` (n, n), ``H`` (3, n), ``R`` (3, 3), ``dt`` (s), ``n_d`` the number of
    torque-mismatch states (0 or 3, last in the state)."""

    Phi: np.ndarray
    Gamma: np.ndarray
    Q: np.ndarray
    H: np.ndarray
    R: np.ndarray
    dt: float
    n_d: int


def continuous_modal_model(spacecraft, wheels, piezo) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of the module docstring from the *nominal* spacecraft, wheels and piezo loop."""
    from flexsat.dynamics.plant import piezo_gain_matrix

    modes = spacecraft.modes
    N = modes.n_modes
    G = np.asarray(wheels.axes, dtype=float)
    J_b = np.asarray(spacecraft.J_s, dtype=float) - G @ np.diag(np.asarray(wheels.I_w, dtype=float)) @ G.T
    d = np.asarray(modes.delta, dtype=float)
    dp = np.asarray(modes.delta_p, dtype=float)
    C, K = modes.C, modes.K
    Kp = np.reshape(np.asarray(piezo_gain_matrix(modes, piezo), dtype=float), (3, N))
    Minv = np.linalg.inv(J_b - d.T @ d)
    # omega_dot = Minv [d^T K eta + d^T (C + dp Kp) eta_dot + u]
    W_eta = Minv @ d.T @ K
    W_psi = Minv @ d.T @ (C + dp @ Kp)
    A = np.zeros((2 * N, 2 * N))
    A[:N, N:] = np.eye(N)
    A[N:, :N] = -K - d @ W_eta
    A[N:, N:] = -C - dp @ Kp - d @ W_psi
    B = np.zeros((2 * N, 3))
    B[N:, :] = -d @ Minv
    return A, B


def modal_model(spacecraft, wheels, piezo, dt: float, *, torque_sigma: float, modal_sigma: float,
                strain_sigma: float, mismatch_sigma: float = 0.0, mismatch_tau: float = 1.0) -> ModalModel:
    """The :class:`ModalModel` at period ``dt`` (ZOH; process noise of the module docstring); with
    ``mismatch_sigma > 0`` (N m) augmented by the Gauss-Markov torque mismatch of correlation time
    ``mismatch_tau`` (s)."""
    A, B = continuous_modal_model(spacecraft, wheels, piezo)
    n = A.shape[0]
    N = n // 2
    nd = 3 if mismatch_sigma > 0.0 else 0
    if nd:
        Aa = np.zeros((n + nd, n + nd))
        Aa[:n, :n] = A
        Aa[:n, n:] = B
        Aa[n:, n:] = -np.eye(nd) / mismatch_tau
        A, B = Aa, np.vstack([B, np.zeros((nd, 3))])
    na = n + nd
    Maug = np.zeros((na + 3, na + 3))
    Maug[:na, :na] = A
    Maug[:na, na:] = B
    E = scipy.linalg.expm(Maug * dt)
    Phi, Gamma = E[:na, :na], E[:na, na:]
    Q = torque_sigma**2 * Gamma @ Gamma.T
    Q[N:n, N:n] += modal_sigma**2 * dt * np.eye(N)
    if nd:  # Van Loan: Q_gm = int_0^dt e^{A s} G q G^T e^{A^T s} ds
        F = np.zeros((2 * na, 2 * na))
        F[:na, :na] = -A
        F[n:na, na + n:] = 2.0 * mismatch_sigma**2 / mismatch_tau * np.eye(nd)
        F[na:, na:] = A.T
        EF = scipy.linalg.expm(F * dt)
        Q += EF[na:, na:].T @ EF[:na, na:]
    Q = 0.5 * (Q + Q.T)
    dp = np.asarray(spacecraft.modes.delta_p, dtype=float)
    H = np.zeros((3, na))
    H[:, :N] = dp.T
    R = strain_sigma**2 * np.eye(3)
    c = np.ascontiguousarray
    return ModalModel(c(Phi), c(Gamma), c(Q), c(H), c(R), float(dt), nd)


#: Relative change of ``P`` over one period below which the Riccati recursion has reached its fixed
#: point (rounding level): the filter then keeps its gain and covariance (:func:`modal_step`).
STEADY_RTOL = 1e-13


@njit(**KERNEL)
def modal_step(x, P, u, y, m, gain, steady):
    """One filter period in place on ``x`` (n,), ``P`` (n, n): predict with ``u`` (3,) held, then update
    with the strain measurement ``y`` (3,) taken at the end of the period (Joseph form). Returns the NIS.

    The model is time invariant, so ``P`` converges to the fixed point of the Riccati recursion; once one
    period changes it by less than :data:`STEADY_RTOL` of its size, ``steady[0]`` is set, the gain and
    ``S^-1`` are kept in ``gain`` ((n + 3, 3): ``K`` then ``S^-1``) and later periods skip the covariance
    recursion (the same numbers to rounding, for a fraction of the work).
    """
    n = x.shape[0]
    xp = mv(m.Phi, x) + mv(m.Gamma, u)
    r = y - mv(m.H, xp)
    if steady[0]:
        K = gain[:n]
        S_inv = gain[n:]
        xn = xp + mv(K, r)
        for i in range(n):
            x[i] = xn[i]
        v = mv(S_inv, r)
        return r[0] * v[0] + r[1] * v[1] + r[2] * v[2]
    Pp = mm_bt(mm(m.Phi, P), m.Phi) + m.Q
    PHt = mm_bt(Pp, m.H)  # (n, 3)
    S = mm(m.H, PHt) + m.R
    S_inv = inv3(S)
    K = mm(PHt, S_inv)
    IKH = np.eye(n) - mm(K, m.H)
    Pn = mm_bt(mm(IKH, Pp), IKH) + mm_bt(mm(K, m.R), K)
    xn = xp + mv(K, r)
    for i in range(n):
        x[i] = xn[i]
    dmax, pmax = 0.0, 0.0
    for i in range(n):
        for j in range(n):
            pij = 0.5 * (Pn[i, j] + Pn[j, i])
            dmax = max(dmax, abs(pij - P[i, j]))
            pmax = max(pmax, abs(pij))
            P[i, j] = pij
    if dmax <= STEADY_RTOL * pmax:
        steady[0] = 1
        for i in range(n):
            for j in range(3):
                gain[i, j] = K[i, j]
        for i in range(3):
            for j in range(3):
                gain[n + i, j] = S_inv[i, j]
    v = mv(S_inv, r)
    return r[0] * v[0] + r[1] * v[1] + r[2] * v[2]


@njit(**KERNEL)
def run_modal_observer(x0, P0, U, Y, m):
    """The filter over inputs ``U`` (n, 3) and measurements ``Y`` (n, 3); returns the estimates after each
    period (n, n_x), the covariances (n, n_x, n_x) and the NIS (n,)."""
    n = U.shape[0]
    x = x0.copy()
    P = P0.copy()
    X = np.empty((n, x.shape[0]))
    Ps = np.empty((n, x.shape[0], x.shape[0]))
    nis = np.empty(n)
    gain = np.zeros((x.shape[0] + 3, 3))
    steady = np.zeros(1, dtype=np.int64)
    for k in range(n):
        nis[k] = modal_step(x, P, U[k], Y[k], m, gain, steady)
        X[k] = x
        Ps[k] = P
    return X, Ps, nis


class ModalObserver:
    """The filter as an object: :meth:`step` once per period; :attr:`eta_hat`, :attr:`eta_dot_hat`,
    :attr:`d_hat` (empty without the mismatch state) are views."""

    def __init__(self, model: ModalModel, x0, P0):
        self.model = model
        self.x = np.array(x0, dtype=float)
        self.P = np.array(P0, dtype=float)
        N = (self.x.shape[0] - model.n_d) // 2
        self.eta_hat = self.x[:N]
        self.eta_dot_hat = self.x[N:2 * N]
        self.d_hat = self.x[2 * N:]
        self.nis = float("nan")
        self.gain = np.zeros((self.x.shape[0] + 3, 3))
        self.steady = np.zeros(1, dtype=np.int64)

    def step(self, u, y) -> float:
        self.nis = modal_step(self.x, self.P, np.ascontiguousarray(u, dtype=float),
                              np.ascontiguousarray(y, dtype=float), self.model, self.gain, self.steady)
        return self.nis
