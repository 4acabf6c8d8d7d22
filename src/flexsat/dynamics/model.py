"""Compiled equations of motion of the flexible spacecraft (docs/model.md §2).

This is the single implementation of the plant right-hand side, used by the
open-loop propagator, the closed-loop simulator and (through
:func:`nonlinear_term`) by the nominal feedback linearisation.

State layout (``x``, length ``6 + 2N + n (+ n) + 3 (+ n) (+ n)``)::

    x = [ sigma_BN (3) | omega_BN_B (3) | eta (N) | eta_dot (N) | h_w (n) | i_a (n, dc_motor only) | ledger (3)
          | s_f (n, Stribeck friction only) | theta_w (n, wheel imbalance only) ]

``h_w`` are the *absolute* axial wheel momenta ``h_i = I_w,i (g_i . omega + Omega_i)``;
``ledger`` is the quadrature ``int_0^t C_BN^T d dt`` (inertial frame), integrated
with the same RK4 stages so that the momentum ledger of docs/model.md §2.8 (T2) can be
checked to integration accuracy. ``N = 0`` modes (a rigid hub) is supported:
the modal blocks are then empty (``delta`` of shape ``(0, 3)``). ``theta_w`` are the wheel angles,
``theta_dot = Omega``, present only with the wheel imbalance (``jit_on``, :func:`jitter_torque`): they
come last, so that no other offset depends on it. ``s_f`` are the wheels' friction-law flags (Basilisk's
``frictionStribeck``, 1.0 on the Stribeck law, 0.0 on the Coulomb law; :func:`stribeck_flag`), present only with
``friction = "stribeck"``: a discrete part of the plant state, constant within a derivative (``s_f_dot = 0``)
and switched by the integrator at each RK4 stage (:func:`rk4_advance`).

Equations (docs/model.md §2.2, generalised to n wheels with spin axes ``G = [g_1..g_n]``)::

    H_B    = J_b omega + delta^T eta_dot + G h_w,          J_b = J_s - G diag(I_w) G^T
    N(x)   = -omega x H_B + delta^T (C eta_dot + K eta + delta_p u_p)
    omega_dot = M^-1 [ N(x) - G tau_w + d ],                M = J_b - delta^T delta
    eta_ddot  = -C eta_dot - K eta - delta omega_dot - delta_p u_p
    h_w_dot   = tau_w                                       (net axial torque on each wheel)

so the body torque of the wheels is ``u = -G tau_w`` (Basilisk convention, docs/model.md §16).
Actuators (docs/model.md §2.3, §2.5), with the motor torque command ``tau_c`` clipped to
``+-tau_max`` (the driver's command limit, :attr:`flexsat.params.Wheels.tau_max`;
``inf`` disables it, in these kernels and so in ``propagate`` and the plant of ``simulate``):

* ``ideal``: ``tau_w = tau_c`` before the fault onset, ``tau_w = e_f tau_c - u_bar`` after it;
* ``dc_motor``: ``tau_m = K_m i_a`` (``e_f K_m i_a - u_bar`` after the onset), ``tau_w = tau_m - b Omega``,
  ``L_a di/dt = e - R_a i - K_b Omega``, with the analog current loop
  ``e = sat_{e_max}(R_a i_c + K_b Omega + (L_a/tau_c)(i_c - i))``, ``i_c = (tau_c + b_hat Omega)/K_m``.

The piezo inputs are ``u_p = sat(u_p,ext + K_p eta_dot)`` with ``K_p`` the
strain-rate feedback matrix (docs/model.md §2.4; zero when the loop is off). The
external torque is ``d(t) + L_ext`` (docs/model.md §2.6 plus a user torque).

Every kernel takes the plant as one named argument, a :class:`PlantModel` built by
:func:`flexsat.dynamics.plant.plant_model`: a core and one slot per optional feature (DC motor, speed limit,
friction, disturbance, environment, imbalance), ``None`` when the run does not use it. Each feature's terms are
chosen from the slot's numba type when a kernel is compiled (the ``_f_*`` functions, ``numba.extending.overload``),
so a run compiles only the features it uses (docs/model.md §2.11). The diagnostics (:func:`wheel_speed`,
:func:`motor_voltage`, and in :func:`diagnostics_into` the inertial momentum and the
energies) are written once here and used by ``Plant``, the open-loop trajectory and
the closed-loop log.

Performance notes: every kernel is written with explicit loops on small
arrays (no ``@`` on 3-vectors, no temporaries). :func:`derivative_into` and
:func:`rk4_advance` write into caller-owned buffers and allocate nothing; they
are the hot path of the simulators, compiled without reference counting (``_JIT_BORROW``). The derivative's
body (``_derivative_body``) is inlined by numba into :func:`derivative_into` and into :func:`rk4_advance`, whose
four stages run in one loop around it (the body compiled once there, not four times); a log sample takes only
its wheels' part (:func:`wheel_torques_into`).
:func:`derivative` and :func:`rk4_steps` are allocating conveniences.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.extending import overload, overload_attribute

from flexsat.environment.field import dipole_field_N, dipole_field_rate_N, table_field_N
from flexsat.environment.orbit import orbit_rv
from flexsat.environment.torques import dcm_BN_apply, gravity_gradient_torque, magnetic_torque
from flexsat.jit import BORROW, KERNEL, by_reference


class DCMotor(NamedTuple):
    """The DC-motor feature (``wheels.actuator = "dc_motor"``, docs/model.md §2.3): ``R_a`` (ohm), ``L_a`` (H),
    ``K_m`` (N m/A), ``K_b`` (V s/rad), ``e_max`` (V), ``tau_c`` (current-loop time constant, s), ``b_hat``
    (friction feed-forward, N m s/rad). Absent (``None``) with the ideal actuator: no armature-current state."""

    R_a: float
    L_a: float
    K_m: float
    K_b: float
    e_max: float
    tau_c: float
    b_hat: float


class SpeedLimit(NamedTuple):
    """The wheel speed limit (finite ``wheels.Omega_max``, rad/s; :func:`speed_gate_into`). ``None``: no limit."""

    Omega_max: float


class StribeckLaw(NamedTuple):
    """The Stribeck part of the friction (``wheels.friction = "stribeck"``): ``f_static`` (N m), ``beta_static``
    (rad/s). Present, it adds the per-wheel friction-law flags ``s_f`` to the state (:func:`stribeck_flag`)."""

    f_static: float
    beta_static: float


class Friction(NamedTuple):
    """Bearing friction (``wheels.friction`` not ``"none"``, :func:`friction_torque`): ``f_coulomb`` (N m),
    ``omega_lc`` (the ramp's half-width, rad/s) and ``stribeck`` (:class:`StribeckLaw`, or ``None`` for the
    Coulomb law alone)."""

    f_coulomb: float
    omega_lc: float
    stribeck: object


class ConstantTorque(NamedTuple):
    """``disturbance.kind = "constant"``: ``d`` (3,), N m in B."""

    d: np.ndarray


class Eq78Torque(NamedTuple):
    """``disturbance.kind = "eq78"`` (paper Eq. 78): ``amplitude`` (N m), ``omega0`` (rad/s), ``phase`` (rad)."""

    amplitude: float
    omega0: float
    phase: float


class GravityGradient(NamedTuple):
    """The gravity-gradient torque (``environment.gravity_gradient``): ``J`` (3, 3), its inertia (the truth ``J_s``)."""

    J: np.ndarray


class DipoleField(NamedTuple):
    """A dipole field (``centred_dipole``, ``tilted_dipole``; :func:`~flexsat.environment.field.dipole_field_N`):
    ``X`` (3,) ``[g11, h11, g10]`` (T), ``R_ref`` (m), ``theta0`` (rad), ``omega_E`` (rad/s)."""

    X: np.ndarray
    R_ref: float
    theta0: float
    omega_E: float


class FieldTable(NamedTuple):
    """A tabulated field (``igrf``; :func:`~flexsat.environment.field.table_field_N`): ``B`` (K, 3) in N (T)
    sampled at ``t0 + k dt`` (s)."""

    t0: float
    dt: float
    B: np.ndarray


class EnvironmentModel(NamedTuple):
    """The orbit-dependent torques (present when the gravity gradient or a field is on, docs/model.md §2.10): the
    orbit ``mu`` (m^3/s^2), ``a`` (m), ``e``, ``n`` (rad/s), ``M0`` (rad), ``P``, ``Q`` (3,) perifocal axes in N;
    ``m_res`` (3,) residual dipole in B, A m^2; ``gravity`` (:class:`GravityGradient` or ``None``) and ``field``
    (:class:`DipoleField`, :class:`FieldTable` or ``None``)."""

    mu: float
    a: float
    e: float
    n: float
    M0: float
    P: np.ndarray
    Q: np.ndarray
    m_res: np.ndarray
    gravity: object
    field: object


class Imbalance(NamedTuple):
    """The wheel imbalance (``wheels.imbalance = "jitter_simple"``, :func:`jitter_torque`): ``A``, ``B`` (n, 3),
    N m s^2, the hub torque per Omega^2 of each wheel at ``theta = 0`` and ``pi/2``:
    ``A_i = U_s,i r_i x w2_i + U_d,i w2_i``, ``B_i = U_s,i r_i x w3_i + U_d,i w3_i`` (``w2_i = w2Hat0_B``,
    ``w3_i = g_i x w2_i``, ``r_i = r_WB_B``). Present, it adds the wheel angles to the state."""

    A: np.ndarray
    B: np.ndarray


class WheelFaultModel(NamedTuple):
    """Per-wheel faults (``[wheel_faults]``, docs/fdir.md §1) and the flight software's power switch of each wheel.

    ``kind`` (n,) codes of :data:`flexsat.params.WHEEL_FAULT_KINDS` (as floats); ``onset``, ``end`` (n,) the
    window ``[onset, end)``, s; ``eff`` (n,) remaining fraction (kind 1); ``runaway`` (n,) uncommanded motor
    torque, N m (kind 3); ``seize`` (n,) seized-bearing friction limit, N m, over ``seize_omega`` rad/s (kind 4);
    ``rate`` (n,) friction growth, N m/s (kind 5); ``drop_period`` (s), ``drop_duty`` the intermittent dropout
    (kind 6: dead for the first ``drop_duty`` of every period from the onset); ``tach_bias`` (n,) rad/s (kind 7); ``off`` (n,) the wheels'
    power switches (1.0: commanded off by the flight software, no motor torque; written by the FDIR step, so
    mutable: the one array the loop shares between the flight software's command and the plant)."""

    kind: np.ndarray
    onset: np.ndarray
    end: np.ndarray
    eff: np.ndarray
    runaway: np.ndarray
    seize: np.ndarray
    seize_omega: float
    rate: np.ndarray
    tach_bias: np.ndarray
    off: np.ndarray
    drop_period: float = 2.0
    drop_duty: float = 0.5


class PlantModel(NamedTuple):
    """Everything the compiled kernels know about the truth plant (built by :func:`flexsat.dynamics.plant.plant_model`):
    a core that every run uses and one slot per optional feature, holding the feature's own named tuple when the
    run uses it and ``None`` when it does not (docs/model.md, "The plant's compiled structure").

    numba types ``None`` as a type of its own, so a model without a feature is a different numba type from one
    with it, and every kernel is compiled for the features present: the feature code is chosen at compile time
    (:func:`_feature`, ``numba.extending.overload`` on the slot's type) and the code of an absent feature is
    never typed, lowered or optimised. The paper's S2 (DC motors, the Eq. 78 disturbance) compiles no
    environment, friction, speed-limit or imbalance code.

    Core arrays (C-contiguous float64 copies): ``J_b`` (3, 3) hub inertia without the wheels' axial inertia,
    kg m^2; ``M_inv`` (3, 3) ``(J_b - delta^T delta)^-1``; ``delta``, ``delta_p`` (N, 3) coupling and piezo
    influence; ``c_diag = 2 zeta omega_f`` (N,), 1/s; ``k_diag = omega_f^2`` (N,), 1/s^2; ``G`` (3, n) spin
    axes; ``I_w`` (n,) axial wheel inertias, kg m^2; ``K_p`` (3, N) piezo strain-rate gain; ``eff``, ``bias``
    (n,) fault effectiveness and bias torque, N m. Core scalars: ``b`` viscous bearing friction, N m s/rad (with
    the DC motor, or with a friction law); ``up_max`` piezo input limit; ``t_fault`` fault onset, s;
    ``tau_max`` motor torque command limit, N m (``inf``: none).

    Feature slots: ``motor`` (:class:`DCMotor`), ``speed_limit`` (:class:`SpeedLimit`), ``friction``
    (:class:`Friction`), ``disturbance`` (:class:`ConstantTorque` or :class:`Eq78Torque`), ``environment``
    (:class:`EnvironmentModel`), ``imbalance`` (:class:`Imbalance`).

    The read-only properties ``dc_motor``, ``env_on``, ``jit_on``, ``stribeck``, ``Omega_max`` (``inf``
    without a limit), ``fr_kind``, ``mag_kind`` and ``d_kind`` say which features are present (in compiled code
    too, as compile-time constants, for the first four and ``Omega_max``).
    """

    J_b: np.ndarray
    M_inv: np.ndarray
    delta: np.ndarray
    delta_p: np.ndarray
    c_diag: np.ndarray
    k_diag: np.ndarray
    G: np.ndarray
    I_w: np.ndarray
    K_p: np.ndarray
    eff: np.ndarray
    bias: np.ndarray
    b: float
    up_max: float
    t_fault: float
    tau_max: float
    motor: object
    speed_limit: object
    friction: object
    disturbance: object
    environment: object
    imbalance: object
    wheel_faults: object = None  # WheelFaultModel (docs/fdir.md §1), last so that every other builder is unchanged

    @property
    def dc_motor(self) -> bool:
        """Whether the wheels have the DC-motor model (else the ideal actuator)."""
        return self.motor is not None

    @property
    def env_on(self) -> bool:
        """Whether orbit-dependent torques are modelled."""
        return self.environment is not None

    @property
    def jit_on(self) -> bool:
        """Whether the wheel imbalance is modelled (the state then holds the wheel angles)."""
        return self.imbalance is not None

    @property
    def stribeck(self) -> bool:
        """Whether the friction has the Stribeck law (the state then holds the friction-law flags)."""
        return self.friction is not None and self.friction.stribeck is not None

    @property
    def Omega_max(self) -> float:
        """The wheel speed limit, rad/s (``inf``: none)."""
        return np.inf if self.speed_limit is None else self.speed_limit.Omega_max

    @property
    def fr_kind(self) -> int:
        """:data:`FRICTION_KINDS` value of the friction (0 none, 1 coulomb, 2 stribeck)."""
        return 0 if self.friction is None else (2 if self.friction.stribeck is not None else 1)

    @property
    def mag_kind(self) -> int:
        """0 without a magnetic field, 1 for a dipole, 2 for a field table."""
        f = None if self.environment is None else self.environment.field
        return 0 if f is None else (1 if isinstance(f, DipoleField) else 2)

    @property
    def d_kind(self) -> int:
        """:data:`DISTURBANCE_KINDS` value of the disturbance (0 none, 1 constant, 2 eq78)."""
        d = self.disturbance
        return 0 if d is None else (1 if isinstance(d, ConstantTorque) else 2)

    def features(self) -> dict:
        """The feature slots that are present, name -> sub-model (``None`` slots left out)."""
        return {k: v for k in _FEATURE_SLOTS if (v := getattr(self, k)) is not None}


#: The feature slots of :class:`PlantModel` (every other field is the core).
_FEATURE_SLOTS = ("motor", "speed_limit", "friction", "disturbance", "environment", "imbalance", "wheel_faults")


#: ``PlantModel.d_kind`` of each ``Disturbance.kind``.
DISTURBANCE_KINDS = {"none": 0, "constant": 1, "eq78": 2}
#: ``PlantModel.fr_kind`` of each ``Wheels.friction``.
FRICTION_KINDS = {"none": 0, "coulomb": 1, "stribeck": 2}
#: ``PlantModel.mag_kind`` of each ``Environment.magnetic_field``.
FIELD_KINDS = {"none": 0, "centred_dipole": 1, "tilted_dipole": 1, "igrf": 2}

#: Number of state-sized rows of the RK4 work buffer of :func:`rk4_advance`: rows 0 to 3 the stages, 4 the stage
#: state, 5 the speed-gated wheel commands (n) and the wheel speeds at the step's start (n, Stribeck friction),
#: 6 to 8 the environment inputs at ``t``, ``t + dt/2`` and ``t + dt`` (``N_EXT`` each), 9 and 10 the two exact
#: environment nodes (``N_NODE`` each; a state has at least 12 entries).
RK4_BUFFER_ROWS = 11

#: Spacing of the exact orbit / field evaluations of :func:`rk4_advance`, s. In between, position and field are
#: cubic Hermite interpolants of the nodes' values and time derivatives, evaluated at every RK4 stage time: a
#: relative error of ``(k n ENV_NODE_S)^4 / 384`` for a signal turning at ``k`` times the orbit rate ``n`` (about
#: 4e-15 for the position, 3e-13 for a dipole field in LEO), and the forcing is a polynomial within each step,
#: so RK4 keeps its fourth order.
ENV_NODE_S = 1.0

#: Values of one environment node of :func:`rk4_advance`: ``r_N`` (3) | ``v_N`` (3) | ``B_N`` (3) | ``dB_N/dt`` (3).
N_NODE = 12

#: Width of the output of :func:`environment_into`: ``T_env`` (3) | ``T_mtb`` (3) | ``B_B`` (3).
N_ENV = 9
#: Width of the environment inputs of :func:`derivative_into`: ``m_B`` (3) | ``r_N`` (3) | ``B_N`` (3).
N_EXT = 9

_JIT = KERNEL
#: The hot path (:func:`derivative_into`, :func:`rk4_advance`, :func:`speed_gate_into`, :func:`_env_node`) is
#: compiled without numba's reference counting (its private ``_nrt=False`` option, which numba uses for its own
#: hot helpers, ``numba/cpython/unicode.py``). These kernels allocate nothing, return no array and keep no
#: reference: their arrays are borrowed from the caller for the call. Without it every call made about 24
#: atomic reference-count operations, for the model's arrays and the arguments: 490 against 300 ns per
#: derivative on a 2-core AMD EPYC, with the same arithmetic. (A kernel compiled so cannot allocate: numba
#: refuses to compile ``np.empty`` there.) The presets are those of :mod:`flexsat.jit`.
_JIT_BORROW = BORROW



def state_size(n_modes: int, n_wheels: int, dc_motor: bool, jitter: bool = False, stribeck: bool = False) -> int:
    """Length of the state vector, ``6 + 2N + n (+ n) + 3 (+ n) (+ n)`` (the friction-law flags with ``stribeck``,
    then the wheel angles with ``jitter``)."""
    return (6 + 2 * n_modes + n_wheels * (2 if dc_motor else 1) + 3 + (n_wheels if stribeck else 0)
            + (n_wheels if jitter else 0))


@njit(**_JIT)
def piezo_input(psi, up_ext, Kp, up_max):
    """``u_p = clip(u_p,ext + K_p eta_dot, +-u_p,max)`` (docs/model.md §2.4); allocates the result."""
    m = up_ext.shape[0]
    up = np.empty(m)
    for i in range(m):
        v = up_ext[i]
        for k in range(psi.shape[0]):
            v += Kp[i, k] * psi[k]
        if v > up_max:
            v = up_max
        elif v < -up_max:
            v = -up_max
        up[i] = v
    return up


@njit(**_JIT)
def total_momentum_B(omega, psi, h_w, J_b, delta, G):
    """``H_B = J_b omega + delta^T eta_dot + G h_w`` (docs/model.md §2.2), N m s."""
    H = np.empty(3)
    for r in range(3):
        v = J_b[r, 0] * omega[0] + J_b[r, 1] * omega[1] + J_b[r, 2] * omega[2]
        for k in range(psi.shape[0]):
            v += delta[k, r] * psi[k]
        for j in range(h_w.shape[0]):
            v += G[r, j] * h_w[j]
        H[r] = v
    return H


@njit(**_JIT)
def nonlinear_term(omega, eta, psi, h_w, u_p, J_b, delta, delta_p, c_diag, k_diag, G):
    """``N(x) = -omega x H_B + delta^T (C eta_dot + K eta + delta_p u_p)`` (docs/model.md §2.2, §3.2)."""
    H = total_momentum_B(omega, psi, h_w, J_b, delta, G)
    out = np.empty(3)
    out[0] = -(omega[1] * H[2] - omega[2] * H[1])
    out[1] = -(omega[2] * H[0] - omega[0] * H[2])
    out[2] = -(omega[0] * H[1] - omega[1] * H[0])
    for k in range(psi.shape[0]):
        m = c_diag[k] * psi[k] + k_diag[k] * eta[k]
        for i in range(u_p.shape[0]):
            m += delta_p[k, i] * u_p[i]
        out[0] += delta[k, 0] * m
        out[1] += delta[k, 1] * m
        out[2] += delta[k, 2] * m
    return out


@njit(**_JIT)
def disturbance_torque(t, m):
    """External torque ``d(t)`` in B of the model ``m`` (docs/model.md §2.6, paper Eq. 78); allocates the result.

    ``eq78``: ``d = A_d [cos a + 1; cos a + sin a; sin a + 1]``, ``a = omega_0 t + phase``.
    """
    v = _f_disturbance_value(m.disturbance, t)
    d = np.empty(3)
    d[0] = v[0]
    d[1] = v[1]
    d[2] = v[2]
    return d



@njit(**_JIT)
def wheel_speed(omega, h_w, G, Iw):
    """Relative wheel speeds ``Omega = h_w / I_w - G^T omega``, rad/s."""
    nw = h_w.shape[0]
    Om = np.empty(nw)
    for j in range(nw):
        Om[j] = h_w[j] / Iw[j] - (G[0, j] * omega[0] + G[1, j] * omega[1] + G[2, j] * omega[2])
    return Om


@njit(**_JIT)
def jitter_torque(x, G, Iw, jA, jB, o_h, o_t):
    """Wheel-imbalance torque on the hub in B, N m, a 3-tuple (Basilisk ``reactionWheelStateEffector``, RWModel
    ``JitterSimple``, ``updateContributions``: ``vecRot += r_WB_B x F_s + U_d Omega^2 w2Hat_B``, ``F_s = U_s
    Omega^2 w2Hat_B``; ``updateEffectorMassProps``: ``w2Hat_B = cos(theta) w2Hat0_B + sin(theta) w3Hat0_B``, the
    second column of ``[g w2Hat0 w3Hat0] M1(theta)^T``)::

        T = sum_i Omega_i^2 (cos(theta_i) A_i + sin(theta_i) B_i)

    with ``A_i``, ``B_i`` of :class:`PlantModel` (``jit_A``, ``jit_B``), ``Omega_i = h_i / I_w,i - g_i . omega``,
    ``theta_i = x[o_t + i]``, ``h_i = x[o_h + i]``. Basilisk also pushes the hub's centre of mass with ``F_s``;
    this plant has no translation, so only the moment ``r_WB_B x F_s`` about B is kept. The torque does not come
    from a momentum exchange inside the spacecraft (Basilisk's simple model applies it as an outside torque): it
    changes the total angular momentum, and the ledger counts it like any external torque.
    """
    T0 = 0.0
    T1 = 0.0
    T2 = 0.0
    w0, w1, w2 = x[3], x[4], x[5]
    for j in range(G.shape[1]):
        Om = x[o_h + j] / Iw[j] - (G[0, j] * w0 + G[1, j] * w1 + G[2, j] * w2)
        th = x[o_t + j]
        q = Om * Om
        c = q * np.cos(th)
        s = q * np.sin(th)
        T0 += c * jA[j, 0] + s * jB[j, 0]
        T1 += c * jA[j, 1] + s * jB[j, 1]
        T2 += c * jA[j, 2] + s * jB[j, 2]
    return T0, T1, T2


@njit(**_JIT)
def _clip(v, lim):
    if v > lim:
        return lim
    if v < -lim:
        return -lim
    return v



@njit(**_JIT)
def _stribeck(w, f_c, f_s, beta):
    """Stribeck curve of Basilisk's RW model without the viscous term:
    ``sqrt(2e) (f_s - f_c) exp(-(w/beta)^2/2) w/(beta sqrt 2) + f_c tanh(10 w/beta)``."""
    x = w / beta
    return (np.sqrt(2.0 * np.e) * (f_s - f_c) * np.exp(-0.5 * x * x) * w / (beta * np.sqrt(2.0))
            + f_c * np.tanh(10.0 * w / beta))


@njit(**_JIT)
def _coulomb(Om, f_c, w_lc):
    """The Coulomb law of :func:`friction_torque` (``kind`` 1)."""
    if abs(Om) < w_lc:
        return f_c * Om / w_lc
    return f_c if Om > 0.0 else -f_c


@njit(**_JIT)
def _stribeck_ramp(Om, f_c, f_s, beta, w_lc):
    """The Stribeck law of :func:`friction_torque` (``kind`` 2)."""
    if abs(Om) < w_lc:
        return _stribeck(w_lc, f_c, f_s, beta) * Om / w_lc
    return _stribeck(Om, f_c, f_s, beta)


@njit(**_JIT)
def friction_torque(Om, kind, f_c, f_s, beta, w_lc):
    """Non-viscous bearing friction of one wheel, N m, opposing ``Om`` (Basilisk ``reactionWheelStateEffector``).

    ``kind`` 1 (the Coulomb law): ``f_c sign(Om)``; 2 (the Stribeck law): :func:`_stribeck`. Both are replaced by
    the ramp ``F(w_lc) Om / w_lc`` for ``|Om| < w_lc``. The viscous part ``b Om`` is added by the caller (it is
    linear, so Basilisk's ramp of the sum is the sum of the ramps). 0 for ``kind`` 0. Which law a wheel of a
    ``friction = "stribeck"`` plant is on is its flag ``s_f`` (:func:`stribeck_flag`): the Stribeck law only while
    it spins up from rest, the Coulomb law once it has slowed down (docs/model.md §2.9). The plant's derivative
    calls the two laws (:func:`_coulomb`, :func:`_stribeck_ramp`) through its friction feature.
    """
    if kind == 0:
        return 0.0
    if kind == 1:
        return _coulomb(Om, f_c, w_lc)
    return _stribeck_ramp(Om, f_c, f_s, beta, w_lc)



#: A wheel returns to the Stribeck law when ``|Omega| < STRIBECK_RESET omega_limit_cycle`` (Basilisk
#: ``reactionWheelStateEffector::updateContributions``).
STRIBECK_RESET = 0.1


@njit(**_JIT)
def stribeck_flag(flag, Om, Om_before, w_lc):
    """The friction-law flag of one wheel after a stage evaluation at the speed ``Om`` (Basilisk's
    ``frictionStribeck`` rule, ``reactionWheelStateEffector::updateContributions``): set to 1.0 (Stribeck) if
    ``|Om| < STRIBECK_RESET w_lc``; then kept at 1.0 only while ``sign(Om) sign(Om - Om_before) >= 0`` (the wheel
    is not slowing down since the step's start speed ``Om_before``), else 0.0 (Coulomb). A 0.0 stays 0.0 until
    the wheel is back near rest and no longer slowing down: a wheel braked through zero is on the Coulomb law
    until it has crossed zero, and on the Stribeck law while it spins up the other way."""
    f = flag
    if abs(Om) < STRIBECK_RESET * w_lc:
        f = 1.0
    if f == 0.0:
        return 0.0
    d = Om - Om_before
    if (Om > 0.0 and d < 0.0) or (Om < 0.0 and d > 0.0):
        return 0.0
    return 1.0



# ----------------------------------------------------------------------------------------------------------------
# Compile-time feature dispatch. Each ``_f_*`` stub below is a compiled-only function whose overload
# (``numba.extending.overload``, inlined into its caller) picks the implementation from the Python class of its
# first argument, a feature slot of :class:`PlantModel`: ``None`` (the feature is absent) or the slot's named tuple.
# numba sees only the chosen implementation, so an absent feature's code is never compiled.


def _absent(ty) -> bool:
    """Whether the numba type ``ty`` of a feature slot is ``None`` (the feature is absent)."""
    return ty is None or isinstance(ty, (types.NoneType, types.Omitted))


def _pick(ty, table: dict):
    """The implementation in ``table`` for the feature slot type ``ty``: key ``None`` when absent, else the slot's
    named-tuple class."""
    return table[None if _absent(ty) else ty.instance_class]


def _slot(m, name: str):
    """The numba type of the field ``name`` of the :class:`PlantModel` type ``m``."""
    return m.types[m.fields.index(name)]


def _plant_flag(name: str, present):
    """Compile-time flag ``m.<name>`` of a :class:`PlantModel` in compiled code (a constant of the model's type)."""

    @overload_attribute(types.NamedTuple, name, inline="always")
    def _ol(m):
        if getattr(m, "instance_class", None) is not PlantModel:
            return None
        value = present(m)
        return lambda m: value

    return _ol


_plant_flag("dc_motor", lambda m: not _absent(_slot(m, "motor")))
_plant_flag("env_on", lambda m: not _absent(_slot(m, "environment")))
_plant_flag("jit_on", lambda m: not _absent(_slot(m, "imbalance")))


@overload_attribute(types.NamedTuple, "Omega_max", inline="always")
def _ol_omega_max(m):
    if getattr(m, "instance_class", None) is not PlantModel:
        return None
    if _absent(_slot(m, "speed_limit")):
        return lambda m: np.inf
    return lambda m: m.speed_limit.Omega_max


def _f_count(feature, n):
    """``n`` if the feature is present, else 0 (state entries a feature adds)."""


@overload(_f_count, inline="always")
def _ol_count(feature, n):
    if _absent(feature):
        return lambda feature, n: 0
    return lambda feature, n: n


def _f_flag_count(friction, n):
    """``n`` with the Stribeck law (its friction-law flags), else 0."""


@overload(_f_flag_count, inline="always")
def _ol_flag_count(friction, n):
    if _absent(friction) or _absent(_slot(friction, "stribeck")):
        return lambda friction, n: 0
    return lambda friction, n: n


# --- actuator: the net axial torque of one wheel before friction (docs/model.md §2.3, §2.5)
def _f_wheel_torque(motor, x, xd, j, o_i, tc, h, Iwj, g0, g1, g2, w0, w1, w2, faulted, effj, biasj, bw):
    """Net axial torque of wheel ``j`` (and ``xd[o_i + j] = di/dt`` with the DC motor)."""


def _wheel_torque_ideal(motor, x, xd, j, o_i, tc, h, Iwj, g0, g1, g2, w0, w1, w2, faulted, effj, biasj, bw):
    if faulted:
        return effj * tc - biasj
    return tc


def _wheel_torque_dc(motor, x, xd, j, o_i, tc, h, Iwj, g0, g1, g2, w0, w1, w2, faulted, effj, biasj, bw):
    R, La, Km, Kb = motor.R_a, motor.L_a, motor.K_m, motor.K_b
    Om = h / Iwj - (g0 * w0 + g1 * w1 + g2 * w2)
    ia = x[o_i + j]
    e = _voltage(Om, ia, tc, R, La, Km, Kb, motor.b_hat, motor.tau_c, motor.e_max)
    xd[o_i + j] = (e - R * ia - Kb * Om) / La
    tm = Km * ia
    if faulted:
        tm = effj * tm - biasj
    return tm - bw * Om


@overload(_f_wheel_torque, inline="always")
def _ol_wheel_torque(motor, x, xd, j, o_i, tc, h, Iwj, g0, g1, g2, w0, w1, w2, faulted, effj, biasj, bw):
    return _pick(motor, {None: _wheel_torque_ideal, DCMotor: _wheel_torque_dc})


# --- per-wheel faults and the power switch (docs/fdir.md §1)
def _f_wheel_fault(wf, t, j, tw, tm, Om, tmax):
    """The net axial torque of wheel ``j`` under its fault: ``tw`` (with the motor torque ``tm`` in it) with the
    motor torque replaced as the fault and the power switch say, plus a fault's friction; ``tw`` unchanged
    without the feature."""


def _wheel_fault_none(wf, t, j, tw, tm, Om, tmax):
    return tw


def _wheel_fault_on(wf, t, j, tw, tm, Om, tmax):
    kind = wf.kind[j]
    active = kind != 0.0 and t >= wf.onset[j] and t < wf.end[j]
    off = wf.off[j] >= 0.5
    if not active and not off:
        return tw
    tm_new = tm
    fr = 0.0
    if active:
        if kind == 1.0:
            tm_new = wf.eff[j] * tm
        elif kind == 2.0:
            tm_new = 0.0
        elif kind == 6.0:
            ph = (t - wf.onset[j]) / wf.drop_period
            if ph - np.floor(ph) < wf.drop_duty:
                tm_new = 0.0
        elif kind == 3.0:
            tm_new = _clip(wf.runaway[j], tmax)
        elif kind == 4.0:
            fr = wf.seize[j] * _clip(Om / wf.seize_omega, 1.0)
        elif kind == 5.0:
            fr = wf.rate[j] * (t - wf.onset[j]) * _clip(Om, 1.0)
    if off:
        tm_new = 0.0
    return tw - tm + tm_new - fr


@overload(_f_wheel_fault, inline="always")
def _ol_wheel_fault(wf, t, j, tw, tm, Om, tmax):
    return _pick(wf, {None: _wheel_fault_none, WheelFaultModel: _wheel_fault_on})


def _f_tach(wf, t, j, Om):
    """The tachometer's reading of wheel ``j``'s speed ``Om`` (a biased one under kind 7)."""


def _tach_none(wf, t, j, Om):
    return Om


def _tach_on(wf, t, j, Om):
    if wf.kind[j] == 7.0 and t >= wf.onset[j] and t < wf.end[j]:
        return Om + wf.tach_bias[j]
    return Om


@overload(_f_tach, inline="always")
def _ol_tach(wf, t, j, Om):
    return _pick(wf, {None: _tach_none, WheelFaultModel: _tach_on})


@njit(**_JIT)
def tachometer_into(t, Om, m, out):
    """The tachometers' readings of the wheel speeds ``Om`` at ``t`` into ``out`` (``Om`` itself but under a
    tachometer fault of :class:`WheelFaultModel`)."""
    for j in range(Om.shape[0]):
        out[j] = _f_tach(m.wheel_faults, t, j, Om[j])


def _f_wheel_fault_of(wf, motor, t, j, tw, h, Iwj, g0, g1, g2, w0, w1, w2, bw, tmax):
    """:func:`_f_wheel_fault` of wheel ``j`` (its speed and motor torque from the state; nothing without faults)."""


def _wheel_fault_of_none(wf, motor, t, j, tw, h, Iwj, g0, g1, g2, w0, w1, w2, bw, tmax):
    return tw


def _wheel_fault_of_on(wf, motor, t, j, tw, h, Iwj, g0, g1, g2, w0, w1, w2, bw, tmax):
    Om = h / Iwj - (g0 * w0 + g1 * w1 + g2 * w2)
    tm = _f_motor_part(motor, tw, Om, bw)
    return _f_wheel_fault(wf, t, j, tw, tm, Om, tmax)


@overload(_f_wheel_fault_of, inline="always")
def _ol_wheel_fault_of(wf, motor, t, j, tw, h, Iwj, g0, g1, g2, w0, w1, w2, bw, tmax):
    return _pick(wf, {None: _wheel_fault_of_none, WheelFaultModel: _wheel_fault_of_on})


def _f_motor_part(motor, tw, Om, bw):
    """The motor torque in ``tw`` (the DC motor's ``tw = tm - b Omega``; the ideal actuator's ``tw = tm``)."""


def _motor_part_ideal(motor, tw, Om, bw):
    return tw


def _motor_part_dc(motor, tw, Om, bw):
    return tw + bw * Om


@overload(_f_motor_part, inline="always")
def _ol_motor_part(motor, tw, Om, bw):
    return _pick(motor, {None: _motor_part_ideal, DCMotor: _motor_part_dc})


# --- friction (docs/model.md §2.9)
def _f_friction_pre(friction, x, xd, G, Iw, w0, w1, w2, o_h, o_f, nw):
    """The friction torque of every wheel into ``xd[o_h:o_h + n]`` (and ``s_f_dot = 0``), before the wheel loop."""


def _friction_pre_none(friction, x, xd, G, Iw, w0, w1, w2, o_h, o_f, nw):
    pass


def _friction_pre_on(friction, x, xd, G, Iw, w0, w1, w2, o_h, o_f, nw):
    f_c, f_lc, law = friction.f_coulomb, friction.omega_lc, friction.stribeck
    for j in range(nw):
        Omf = x[o_h + j] / Iw[j] - (G[0, j] * w0 + G[1, j] * w1 + G[2, j] * w2)
        xd[o_h + j] = _f_law_torque(law, Omf, x[o_f + j], f_c, f_lc)
    _f_flags_zero(law, xd, o_f, nw)


@overload(_f_friction_pre, inline="always")
def _ol_friction_pre(friction, x, xd, G, Iw, w0, w1, w2, o_h, o_f, nw):
    return _pick(friction, {None: _friction_pre_none, Friction: _friction_pre_on})


def _f_law_torque(law, Om, flag, f_c, w_lc):
    """One wheel's friction: the Coulomb law without a Stribeck law, else the law of its flag."""


def _law_torque_coulomb(law, Om, flag, f_c, w_lc):
    return _coulomb(Om, f_c, w_lc)


def _law_torque_stribeck(law, Om, flag, f_c, w_lc):
    if flag == 0.0:  # this wheel has slowed down since it was last near rest: the Coulomb law
        return _coulomb(Om, f_c, w_lc)
    return _stribeck_ramp(Om, f_c, law.f_static, law.beta_static, w_lc)


@overload(_f_law_torque, inline="always")
def _ol_law_torque(law, Om, flag, f_c, w_lc):
    return _pick(law, {None: _law_torque_coulomb, StribeckLaw: _law_torque_stribeck})


def _f_flags_zero(law, xd, o_f, nw):
    """``s_f_dot = 0`` with the Stribeck law."""


def _flags_zero_none(law, xd, o_f, nw):
    pass


def _flags_zero_on(law, xd, o_f, nw):
    for j in range(nw):
        xd[o_f + j] = 0.0


@overload(_f_flags_zero, inline="always")
def _ol_flags_zero(law, xd, o_f, nw):
    return _pick(law, {None: _flags_zero_none, StribeckLaw: _flags_zero_on})


def _f_friction_wheel(friction, motor, tw, fj, h, Iwj, g0, g1, g2, w0, w1, w2, bw):
    """The wheel torque ``tw`` minus its friction ``fj`` (and the viscous ``b Omega`` with the ideal actuator)."""


def _friction_wheel_none(friction, motor, tw, fj, h, Iwj, g0, g1, g2, w0, w1, w2, bw):
    return tw


def _friction_wheel_dc(friction, motor, tw, fj, h, Iwj, g0, g1, g2, w0, w1, w2, bw):
    return tw - fj


def _friction_wheel_ideal(friction, motor, tw, fj, h, Iwj, g0, g1, g2, w0, w1, w2, bw):
    tw -= fj
    tw -= bw * (h / Iwj - (g0 * w0 + g1 * w1 + g2 * w2))
    return tw


@overload(_f_friction_wheel, inline="always")
def _ol_friction_wheel(friction, motor, tw, fj, h, Iwj, g0, g1, g2, w0, w1, w2, bw):
    if _absent(friction):
        return _friction_wheel_none
    return _friction_wheel_ideal if _absent(motor) else _friction_wheel_dc


# --- external torques: the disturbance (docs/model.md §2.6), the environment (§2.10), the imbalance
def _f_disturbance_add(dist, t, d0, d1, d2):
    """``(d0, d1, d2) + d(t)``."""


def _disturbance_add_none(dist, t, d0, d1, d2):
    return d0, d1, d2


def _disturbance_add_constant(dist, t, d0, d1, d2):
    c = dist.d
    return d0 + c[0], d1 + c[1], d2 + c[2]


def _disturbance_add_eq78(dist, t, d0, d1, d2):
    a = dist.omega0 * t + dist.phase
    A = dist.amplitude
    ca = np.cos(a)
    sa = np.sin(a)
    return d0 + A * (ca + 1.0), d1 + A * (ca + sa), d2 + A * (sa + 1.0)


@overload(_f_disturbance_add, inline="always")
def _ol_disturbance_add(dist, t, d0, d1, d2):
    return _pick(dist, {None: _disturbance_add_none, ConstantTorque: _disturbance_add_constant,
                        Eq78Torque: _disturbance_add_eq78})


def _f_disturbance_value(dist, t):
    """``d(t)`` as a 3-tuple (zeros without a disturbance)."""


def _disturbance_value_none(dist, t):
    return 0.0, 0.0, 0.0


def _disturbance_value_constant(dist, t):
    c = dist.d
    return c[0], c[1], c[2]


def _disturbance_value_eq78(dist, t):
    a = dist.omega0 * t + dist.phase
    A = dist.amplitude
    ca = np.cos(a)
    sa = np.sin(a)
    return A * (ca + 1.0), A * (ca + sa), A * (sa + 1.0)


@overload(_f_disturbance_value, inline="always")
def _ol_disturbance_value(dist, t):
    return _pick(dist, {None: _disturbance_value_none, ConstantTorque: _disturbance_value_constant,
                        Eq78Torque: _disturbance_value_eq78})


def _f_env_torque_add(env, s0, s1, s2, ext, d0, d1, d2):
    """``(d0, d1, d2)`` plus the gravity-gradient and magnetic torques at the attitude ``s`` (inputs ``ext``)."""


def _env_torque_add_none(env, s0, s1, s2, ext, d0, d1, d2):
    return d0, d1, d2


def _env_torque_add_on(env, s0, s1, s2, ext, d0, d1, d2):
    d0, d1, d2 = _f_gravity_add(env.gravity, env.mu, s0, s1, s2, ext, d0, d1, d2)
    return _f_magnetic_add(env.field, s0, s1, s2, ext, d0, d1, d2)


@overload(_f_env_torque_add, inline="always")
def _ol_env_torque_add(env, s0, s1, s2, ext, d0, d1, d2):
    return _pick(env, {None: _env_torque_add_none, EnvironmentModel: _env_torque_add_on})


def _f_gravity_add(grav, mu, s0, s1, s2, ext, d0, d1, d2):
    """``(d0, d1, d2)`` plus the gravity-gradient torque."""


def _gravity_add_none(grav, mu, s0, s1, s2, ext, d0, d1, d2):
    return d0, d1, d2


def _gravity_add_on(grav, mu, s0, s1, s2, ext, d0, d1, d2):
    rb = dcm_BN_apply(s0, s1, s2, ext[3], ext[4], ext[5])
    g = gravity_gradient_torque(mu, grav.J, rb[0], rb[1], rb[2])
    return d0 + g[0], d1 + g[1], d2 + g[2]


@overload(_f_gravity_add, inline="always")
def _ol_gravity_add(grav, mu, s0, s1, s2, ext, d0, d1, d2):
    return _pick(grav, {None: _gravity_add_none, GravityGradient: _gravity_add_on})


def _f_magnetic_add(field, s0, s1, s2, ext, d0, d1, d2):
    """``(d0, d1, d2)`` plus the magnetic torque ``m_B x B_B``."""


def _magnetic_add_none(field, s0, s1, s2, ext, d0, d1, d2):
    return d0, d1, d2


def _magnetic_add_on(field, s0, s1, s2, ext, d0, d1, d2):
    bb = dcm_BN_apply(s0, s1, s2, ext[6], ext[7], ext[8])
    q = magnetic_torque(ext[0], ext[1], ext[2], bb[0], bb[1], bb[2])
    return d0 + q[0], d1 + q[1], d2 + q[2]


@overload(_f_magnetic_add, inline="always")
def _ol_magnetic_add(field, s0, s1, s2, ext, d0, d1, d2):
    return _pick(field, {None: _magnetic_add_none, DipoleField: _magnetic_add_on, FieldTable: _magnetic_add_on})


def _f_imbalance_add(imb, x, xd, G, Iw, o_h, o_t, w0, w1, w2, d0, d1, d2):
    """With the imbalance: ``theta_dot = Omega`` into ``xd[o_t:]`` and ``(d0, d1, d2)`` plus its torque."""


def _imbalance_add_none(imb, x, xd, G, Iw, o_h, o_t, w0, w1, w2, d0, d1, d2):
    return d0, d1, d2


def _imbalance_add_on(imb, x, xd, G, Iw, o_h, o_t, w0, w1, w2, d0, d1, d2):
    for j in range(G.shape[1]):
        xd[o_t + j] = x[o_h + j] / Iw[j] - (G[0, j] * w0 + G[1, j] * w1 + G[2, j] * w2)
    T = jitter_torque(x, G, Iw, imb.A, imb.B, o_h, o_t)
    return d0 + T[0], d1 + T[1], d2 + T[2]


@overload(_f_imbalance_add, inline="always")
def _ol_imbalance_add(imb, x, xd, G, Iw, o_h, o_t, w0, w1, w2, d0, d1, d2):
    return _pick(imb, {None: _imbalance_add_none, Imbalance: _imbalance_add_on})


def _f_imbalance_torque(imb, x, m, o_h, o_t):
    """:func:`imbalance_torque` of the imbalance slot."""


def _imbalance_torque_none(imb, x, m, o_h, o_t):
    return 0.0, 0.0, 0.0


def _imbalance_torque_on(imb, x, m, o_h, o_t):
    return jitter_torque(x, m.G, m.I_w, imb.A, imb.B, o_h, o_t)


@overload(_f_imbalance_torque, inline="always")
def _ol_imbalance_torque(imb, x, m, o_h, o_t):
    return _pick(imb, {None: _imbalance_torque_none, Imbalance: _imbalance_torque_on})


@njit(**_JIT)
def imbalance_torque(x, m, o_h, o_t):
    """The wheel-imbalance torque of the model ``m`` at the state ``x`` (:func:`jitter_torque`, wheel momenta at
    ``o_h``, angles at ``o_t``), N m, a 3-tuple; zeros without the imbalance."""
    return _f_imbalance_torque(m.imbalance, x, m, o_h, o_t)



def _f_speed_gate(limit, x, tau_cmd, m, out):
    """:func:`speed_gate_into` of the speed-limit slot (without a limit ``out`` is left as it is)."""


def _speed_gate_none(limit, x, tau_cmd, m, out):
    pass


def _speed_gate_on(limit, x, tau_cmd, m, out):
    G = m.G
    Iw = m.I_w
    wmax = limit.Omega_max
    nm = m.delta.shape[0]
    nw = G.shape[1]
    o_h = 6 + 2 * nm
    for j in range(nw):
        Om = x[o_h + j] / Iw[j] - (G[0, j] * x[3] + G[1, j] * x[4] + G[2, j] * x[5])
        u = tau_cmd[j]
        if abs(Om) >= wmax and Om * u >= 0.0:
            u = 0.0
        out[j] = u


@overload(_f_speed_gate, inline="always")
def _ol_speed_gate(limit, x, tau_cmd, m, out):
    return _pick(limit, {None: _speed_gate_none, SpeedLimit: _speed_gate_on})


@njit(**_JIT_BORROW)
def speed_gate_into(x, tau_cmd, m, out):
    """Wheel commands after the speed limit (Basilisk RW): ``0`` where ``|Omega| >= Omega_max`` and
    ``Omega tau_cmd >= 0`` (the command would spin the wheel further up), else ``tau_cmd``; into ``out[:n]``.
    Without a speed limit (no :class:`SpeedLimit`) ``out`` is not written: the caller copies the commands."""
    _f_speed_gate(m.speed_limit, x, tau_cmd, m, out)


def _f_stribeck_step(friction, xs, x, ob, m, o_f, first):
    """With the Stribeck law: at a step's first stage (``first``) the wheel speeds of ``x`` into ``ob``; then
    :func:`_stribeck_update` of the stage state ``xs``. Nothing otherwise."""


def _stribeck_step_none(friction, xs, x, ob, m, o_f, first):
    pass


def _stribeck_step_on(friction, xs, x, ob, m, o_f, first):
    _f_stribeck_law_step(friction.stribeck, friction.omega_lc, xs, x, ob, m, o_f, first)


@overload(_f_stribeck_step, inline="always")
def _ol_stribeck_step(friction, xs, x, ob, m, o_f, first):
    return _pick(friction, {None: _stribeck_step_none, Friction: _stribeck_step_on})


def _f_stribeck_law_step(law, w_lc, xs, x, ob, m, o_f, first):
    """:func:`_f_stribeck_step` of the Stribeck-law slot."""


def _stribeck_law_step_none(law, w_lc, xs, x, ob, m, o_f, first):
    pass


def _stribeck_law_step_on(law, w_lc, xs, x, ob, m, o_f, first):
    if first:
        G = m.G
        Iw = m.I_w
        o_h = 6 + 2 * m.delta.shape[0]
        for j in range(G.shape[1]):
            ob[j] = x[o_h + j] / Iw[j] - (G[0, j] * x[3] + G[1, j] * x[4] + G[2, j] * x[5])
    _stribeck_update(xs, x, ob, m.G, m.I_w, 6 + 2 * m.delta.shape[0], w_lc, o_f)


@overload(_f_stribeck_law_step, inline="always")
def _ol_stribeck_law_step(law, w_lc, xs, x, ob, m, o_f, first):
    return _pick(law, {None: _stribeck_law_step_none, StribeckLaw: _stribeck_law_step_on})


@njit(**_JIT_BORROW)
def _stribeck_update(xs, x, ob, G, Iw, o_h, w_lc, o_f):
    """:func:`stribeck_flag` of every wheel at the stage state ``xs`` (speeds at the step's start ``ob``), written
    into ``xs`` and the step's state ``x`` at ``o_f`` (the stage's derivative then uses it, and it persists)."""
    for j in range(G.shape[1]):
        Om = xs[o_h + j] / Iw[j] - (G[0, j] * xs[3] + G[1, j] * xs[4] + G[2, j] * xs[5])
        f = stribeck_flag(xs[o_f + j], Om, ob[j], w_lc)
        xs[o_f + j] = f
        x[o_f + j] = f



def _f_field_at(field, t, r0, r1, r2):
    """``B_N`` (T) at time ``t`` and position ``r`` (zeros without a field)."""


def _field_at_none(field, t, r0, r1, r2):
    return 0.0, 0.0, 0.0


def _field_at_dipole(field, t, r0, r1, r2):
    bn = dipole_field_N(r0, r1, r2, field.theta0 + field.omega_E * t, field.X, field.R_ref)
    return bn[0], bn[1], bn[2]


def _field_at_table(field, t, r0, r1, r2):
    bn = table_field_N(t, field.t0, field.dt, field.B)
    return bn[0], bn[1], bn[2]


@overload(_f_field_at, inline="always")
def _ol_field_at(field, t, r0, r1, r2):
    return _pick(field, {None: _field_at_none, DipoleField: _field_at_dipole, FieldTable: _field_at_table})


@njit(**_JIT)
def orbit_and_field(t, env):
    """``r_N`` (m) and ``B_N`` (T) at time ``t`` of the :class:`EnvironmentModel` ``env``: a 6-tuple (orbit of
    :func:`flexsat.environment.orbit.orbit_rv`; field of :func:`flexsat.environment.field.dipole_field_N` for a
    :class:`DipoleField`, the table for a :class:`FieldTable`, zero without a field)."""
    r = orbit_rv(t, env.mu, env.a, env.e, env.n, env.M0, env.P, env.Q)
    b = _f_field_at(env.field, t, r[0], r[1], r[2])
    return r[0], r[1], r[2], b[0], b[1], b[2]


def _f_env_inputs(env, t, mtb_B, ext):
    """:func:`environment_inputs_into` of the environment slot."""


def _env_inputs_none(env, t, mtb_B, ext):
    for i in range(N_EXT):
        ext[i] = 0.0


def _env_inputs_on(env, t, mtb_B, ext):
    v = orbit_and_field(t, env)
    m_res = env.m_res
    for i in range(3):
        ext[i] = mtb_B[i] + m_res[i]
    for i in range(6):
        ext[3 + i] = v[i]


@overload(_f_env_inputs, inline="always")
def _ol_env_inputs(env, t, mtb_B, ext):
    return _pick(env, {None: _env_inputs_none, EnvironmentModel: _env_inputs_on})


@njit(**_JIT)
def environment_inputs_into(t, mtb_B, m, ext):
    """The environment inputs of :func:`derivative_into` at time ``t`` into ``ext[:N_EXT]``:
    ``[mtb_B + m_res (3) | r_N (3) | B_N (3)]`` (:func:`orbit_and_field`); zeros without an environment.

    :func:`rk4_advance` evaluates ``r_N`` and ``B_N`` at every stage time, interpolated between exact evaluations
    every ``ENV_NODE_S`` (cubic Hermite, fourth order); the dipole ``mtb_B + m_res`` is held over the call.
    """
    _f_env_inputs(m.environment, t, mtb_B, ext)


def _f_field_node(field, t, r0, r1, r2, v0, v1, v2, out):
    """``B_N``, ``dB_N/dt`` of a dipole field into ``out[6:12]`` (the table and no field: zeros stay)."""


def _field_node_none(field, t, r0, r1, r2, v0, v1, v2, out):
    pass


def _field_node_dipole(field, t, r0, r1, r2, v0, v1, v2, out):
    th = field.theta0 + field.omega_E * t
    b = dipole_field_N(r0, r1, r2, th, field.X, field.R_ref)
    bd = dipole_field_rate_N(r0, r1, r2, v0, v1, v2, th, field.omega_E, field.X, field.R_ref)
    for i in range(3):
        out[6 + i] = b[i]
        out[9 + i] = bd[i]


@overload(_f_field_node, inline="always")
def _ol_field_node(field, t, r0, r1, r2, v0, v1, v2, out):
    return _pick(field, {None: _field_node_none, DipoleField: _field_node_dipole, FieldTable: _field_node_none})


@njit(**_JIT_BORROW)
def _env_node(t, env, out):
    """An exact environment node at ``t`` into ``out[:N_NODE]``: ``r_N`` | ``v_N`` (:func:`orbit_rv`) | ``B_N`` |
    ``dB_N/dt`` (:func:`dipole_field_N`, :func:`dipole_field_rate_N` for a :class:`DipoleField`; zeros otherwise:
    the table field is evaluated at each stage, :func:`_env_stage`)."""
    r = orbit_rv(t, env.mu, env.a, env.e, env.n, env.M0, env.P, env.Q)
    for i in range(6):
        out[i] = r[i]
    for i in range(6, N_NODE):
        out[i] = 0.0
    _f_field_node(env.field, t, r[0], r[1], r[2], r[3], r[4], r[5], out)


def _f_field_stage(field, t, a0, a1, b0, b1, na, nb, ext):
    """The field at a stage time into ``ext[6:9]``: Hermite for a dipole, the table itself for a table."""


def _field_stage_none(field, t, a0, a1, b0, b1, na, nb, ext):
    pass


def _field_stage_dipole(field, t, a0, a1, b0, b1, na, nb, ext):
    for i in range(3):
        ext[6 + i] = a0 * na[6 + i] + a1 * na[9 + i] + b0 * nb[6 + i] + b1 * nb[9 + i]


def _field_stage_table(field, t, a0, a1, b0, b1, na, nb, ext):
    b = table_field_N(t, field.t0, field.dt, field.B)
    for i in range(3):
        ext[6 + i] = b[i]


@overload(_f_field_stage, inline="always")
def _ol_field_stage(field, t, a0, a1, b0, b1, na, nb, ext):
    return _pick(field, {None: _field_stage_none, DipoleField: _field_stage_dipole, FieldTable: _field_stage_table})


@njit(**_JIT_BORROW)
def _env_stage(t, w, H, na, nb, env, ext):
    """Position and field at the stage time ``t`` into ``ext[3:9]``: the cubic Hermite interpolant of the nodes
    ``na``, ``nb`` (:func:`_env_node`, ``H`` apart) at ``w = (t - t_a) / H`` (exactly the nodes at ``w = 0, 1``),
    the field table itself for a :class:`FieldTable` (:func:`table_field_N`)."""
    u = 1.0 - w
    a0 = (1.0 + 2.0 * w) * u * u
    a1 = H * w * u * u
    b0 = w * w * (3.0 - 2.0 * w)
    b1 = H * w * w * (w - 1.0)
    for i in range(3):
        ext[3 + i] = a0 * na[i] + a1 * na[3 + i] + b0 * nb[i] + b1 * nb[3 + i]
    _f_field_stage(env.field, t, a0, a1, b0, b1, na, nb, ext)


def _f_env_torques(env, t, x, mtb_B, out):
    """:func:`environment_into` of the environment slot (``out`` already zero)."""


def _env_torques_none(env, t, x, mtb_B, out):
    pass


def _env_torques_on(env, t, x, mtb_B, out):
    v = orbit_and_field(t, env)
    s0, s1, s2 = x[0], x[1], x[2]
    _f_gravity_out(env.gravity, env.mu, s0, s1, s2, v[0], v[1], v[2], out)
    _f_magnetic_out(env.field, env.m_res, mtb_B, s0, s1, s2, v[3], v[4], v[5], out)


@overload(_f_env_torques, inline="always")
def _ol_env_torques(env, t, x, mtb_B, out):
    return _pick(env, {None: _env_torques_none, EnvironmentModel: _env_torques_on})


def _f_gravity_out(grav, mu, s0, s1, s2, r0, r1, r2, out):
    """The gravity-gradient torque into ``out[0:3]``."""


def _gravity_out_none(grav, mu, s0, s1, s2, r0, r1, r2, out):
    pass


def _gravity_out_on(grav, mu, s0, s1, s2, r0, r1, r2, out):
    rb = dcm_BN_apply(s0, s1, s2, r0, r1, r2)
    g = gravity_gradient_torque(mu, grav.J, rb[0], rb[1], rb[2])
    out[0], out[1], out[2] = g[0], g[1], g[2]


@overload(_f_gravity_out, inline="always")
def _ol_gravity_out(grav, mu, s0, s1, s2, r0, r1, r2, out):
    return _pick(grav, {None: _gravity_out_none, GravityGradient: _gravity_out_on})


def _f_magnetic_out(field, m_res, mtb_B, s0, s1, s2, B0, B1, B2, out):
    """The residual dipole's torque added to ``out[0:3]``, the rods' into ``out[3:6]``, ``B_B`` into ``out[6:9]``."""


def _magnetic_out_none(field, m_res, mtb_B, s0, s1, s2, B0, B1, B2, out):
    pass


def _magnetic_out_on(field, m_res, mtb_B, s0, s1, s2, B0, B1, B2, out):
    bb = dcm_BN_apply(s0, s1, s2, B0, B1, B2)
    q = magnetic_torque(m_res[0], m_res[1], m_res[2], bb[0], bb[1], bb[2])
    out[0] += q[0]
    out[1] += q[1]
    out[2] += q[2]
    q = magnetic_torque(mtb_B[0], mtb_B[1], mtb_B[2], bb[0], bb[1], bb[2])
    out[3], out[4], out[5] = q[0], q[1], q[2]
    out[6], out[7], out[8] = bb[0], bb[1], bb[2]


@overload(_f_magnetic_out, inline="always")
def _ol_magnetic_out(field, m_res, mtb_B, s0, s1, s2, B0, B1, B2, out):
    return _pick(field, {None: _magnetic_out_none, DipoleField: _magnetic_out_on, FieldTable: _magnetic_out_on})


@njit(**_JIT)
def environment_into(t, x, mtb_B, m, out):
    """The environment torques and field in B at ``(t, x)`` into ``out[:N_ENV]``:
    ``T_env`` (gravity gradient + residual dipole) | ``T_mtb`` (``mtb_B x B_B``) | ``B_B``; zeros without an
    environment.

    The same terms as :func:`derivative_into` adds to the external torque (for the logs and :meth:`Plant.environment_torques`).
    """
    for i in range(N_ENV):
        out[i] = 0.0
    _f_env_torques(m.environment, t, x, mtb_B, out)



@njit(**_JIT)
def _voltage(Om, i_a, tau_cmd, R, L, Km, Kb, b_hat, tau_c, e_max):
    """Current-loop voltage of one wheel (docs/model.md §2.3); ``tau_cmd`` already clipped.

    Scalars, not the model: a call passes no arrays, so it costs no reference counting.
    """
    ic = (tau_cmd + b_hat * Om) / Km
    v = R * ic + Kb * Om + (L / tau_c) * (ic - i_a)
    return _clip(v, e_max)




@njit(**_JIT)
def motor_voltage(Omega, i_a, tau_cmd, m):
    """Current-loop voltage (docs/model.md §2.3): ``e = sat(R i_c + K_b Omega + (L/tau_c)(i_c - i))``.

    ``i_c = (sat_{tau_max}(tau_cmd) + b_hat Omega) / K_m``; allocates the result (zeros with the ideal actuator).
    """
    nw = Omega.shape[0]
    e = np.empty(nw)
    _f_voltages(m.motor, Omega, i_a, tau_cmd, m.tau_max, e)
    return e


def _f_voltages(motor, Omega, i_a, tau_cmd, tau_max, e):
    """:func:`motor_voltage` of the motor slot."""


def _voltages_none(motor, Omega, i_a, tau_cmd, tau_max, e):
    for j in range(e.shape[0]):
        e[j] = 0.0


def _voltages_dc(motor, Omega, i_a, tau_cmd, tau_max, e):
    for j in range(e.shape[0]):
        e[j] = _voltage(Omega[j], i_a[j], _clip(tau_cmd[j], tau_max), motor.R_a, motor.L_a, motor.K_m, motor.K_b,
                        motor.b_hat, motor.tau_c, motor.e_max)


@overload(_f_voltages, inline="always")
def _ol_voltages(motor, Omega, i_a, tau_cmd, tau_max, e):
    return _pick(motor, {None: _voltages_none, DCMotor: _voltages_dc})


def _f_magnetic_energy(motor, x, o_h, nw):
    """``1/2 L_a sum_i i_i^2`` (0 with the ideal actuator)."""


def _magnetic_energy_none(motor, x, o_h, nw):
    return 0.0


def _magnetic_energy_dc(motor, x, o_h, nw):
    E = 0.0
    for j in range(nw):
        E += x[o_h + nw + j] * x[o_h + nw + j]
    E *= 0.5 * motor.L_a
    return E


@overload(_f_magnetic_energy, inline="always")
def _ol_magnetic_energy(motor, x, o_h, nw):
    return _pick(motor, {None: _magnetic_energy_none, DCMotor: _magnetic_energy_dc})



@njit(**_JIT_BORROW)
def _momentum(x, J, delta, G, nm, nw, o_h):
    """:func:`total_momentum_B` at the state ``x``, a 3-tuple (the same sums in the same order)."""
    H0 = 0.0
    H1 = 0.0
    H2 = 0.0
    for r in range(3):
        v = J[r, 0] * x[3] + J[r, 1] * x[4] + J[r, 2] * x[5]
        for k in range(nm):
            v += delta[k, r] * x[6 + nm + k]
        for j in range(nw):
            v += G[r, j] * x[o_h + j]
        if r == 0:
            H0 = v
        elif r == 1:
            H1 = v
        else:
            H2 = v
    return H0, H1, H2


#: Columns of :func:`diagnostics_into` after the ``n`` wheel speeds: ``H_N`` (3), ``|H_N|``, ``E_kin``,
#: ``E_pot``, ``E_mag``.
N_DIAG_EXTRA = 7


@by_reference
@njit(**_JIT)
def diagnostics_into(x, m, out):
    """Plant diagnostics of the state ``x`` into ``out``: ``[Omega (n) | H_N (3) | |H_N| | E_kin | E_pot | E_mag]``.

    The one implementation of the diagnostics, shared by ``Plant``, the open-loop trajectory and
    the closed-loop log (docs/model.md §2.2, §2.3, §2.8):

    * ``Omega = h_w / I_w - G^T omega`` (:func:`wheel_speed`), rad/s;
    * ``H_N = C_BN^T H_B = H + [8 s x (s x H) + 4 (1 - s.s) s x H] / (1 + s.s)^2`` with ``H = H_B``
      of :func:`total_momentum_B` and ``s = sigma_BN``, N m s, and its norm;
    * ``E_kin = 1/2 w^T J_b w + w^T delta^T eta_dot + 1/2 |eta_dot|^2 + 1/2 sum_i h_i^2 / I_w,i``, J;
    * ``E_pot = 1/2 sum_k omega_f,k^2 eta_k^2``, J;
    * ``E_mag = 1/2 L_a sum_i i_i^2`` (0 for ``ideal``), J.

    One compiled function (not one per quantity): each function taking the model costs compile time.
    """
    J = m.J_b
    delta = m.delta
    G = m.G
    Iw = m.I_w
    k_diag = m.k_diag
    nm = delta.shape[0]
    nw = G.shape[1]
    o_h = 6 + 2 * nm
    # wheel_speed and total_momentum_B written out (same arithmetic): no slices, no allocation to compile
    for j in range(nw):
        out[j] = x[o_h + j] / Iw[j] - (G[0, j] * x[3] + G[1, j] * x[4] + G[2, j] * x[5])
    H0, H1, H2 = _momentum(x, J, delta, G, nm, nw, o_h)
    s0, s1, s2 = x[0], x[1], x[2]
    ss = s0 * s0 + s1 * s1 + s2 * s2
    sh = s0 * H0 + s1 * H1 + s2 * H2
    c1 = 4.0 * (1.0 - ss)
    q = 1.0 / ((1.0 + ss) * (1.0 + ss))
    HN0 = H0 + q * (8.0 * (s0 * sh - ss * H0) + c1 * (s1 * H2 - s2 * H1))
    HN1 = H1 + q * (8.0 * (s1 * sh - ss * H1) + c1 * (s2 * H0 - s0 * H2))
    HN2 = H2 + q * (8.0 * (s2 * sh - ss * H2) + c1 * (s0 * H1 - s1 * H0))
    out[nw] = HN0
    out[nw + 1] = HN1
    out[nw + 2] = HN2
    out[nw + 3] = np.sqrt(HN0 * HN0 + HN1 * HN1 + HN2 * HN2)
    w0, w1, w2 = x[3], x[4], x[5]
    T = 0.5 * (w0 * (J[0, 0] * w0 + J[0, 1] * w1 + J[0, 2] * w2)
               + w1 * (J[1, 0] * w0 + J[1, 1] * w1 + J[1, 2] * w2)
               + w2 * (J[2, 0] * w0 + J[2, 1] * w1 + J[2, 2] * w2))
    V = 0.0
    for k in range(nm):
        p = x[6 + nm + k]
        T += p * (delta[k, 0] * w0 + delta[k, 1] * w1 + delta[k, 2] * w2) + 0.5 * p * p
        V += 0.5 * k_diag[k] * x[6 + k] * x[6 + k]
    for j in range(nw):
        h = x[o_h + j]
        T += 0.5 * h * h / Iw[j]
    E = _f_magnetic_energy(m.motor, x, o_h, nw)
    out[nw + 4] = T
    out[nw + 5] = V
    out[nw + 6] = E


@njit(**_JIT)
def diagnostics(X, m):
    """:func:`diagnostics_into` of each row of the states ``X`` (``(K, size)``); returns ``(K, n + N_DIAG_EXTRA)``."""
    nw = m.G.shape[1]
    D = np.empty((X.shape[0], nw + N_DIAG_EXTRA))
    for k in range(X.shape[0]):
        diagnostics_into(X[k], m, D[k])
    return D



@njit(inline="always", **_JIT_BORROW)
def _wheels_body(t, x, tau_cmd, m, xd):
    """The wheels' part of the derivative (inlined by numba): the net axial torque of each wheel into
    ``xd[o_h:o_h + n]`` (with the DC motor ``di/dt``, with the Stribeck law ``s_f_dot = 0``); returns ``G tau_w``
    and ``G h_w`` (3 + 3)."""
    G = m.G
    Iw = m.I_w
    eff = m.eff
    bias = m.bias
    bw = m.b
    motor, friction = m.motor, m.friction
    nw = G.shape[1]
    faulted = t >= m.t_fault
    tmax = m.tau_max
    o_h = 6 + 2 * m.delta.shape[0]
    o_i = o_h + nw
    o_f = o_i + _f_count(motor, nw) + 3
    w0, w1, w2 = x[3], x[4], x[5]
    Gt0 = 0.0
    Gt1 = 0.0
    Gt2 = 0.0
    Gh0 = 0.0
    Gh1 = 0.0
    Gh2 = 0.0
    _f_friction_pre(friction, x, xd, G, Iw, w0, w1, w2, o_h, o_f, nw)  # into xd, overwritten below
    for j in range(nw):
        g0 = G[0, j]
        g1 = G[1, j]
        g2 = G[2, j]
        h = x[o_h + j]
        tc = _clip(tau_cmd[j], tmax)
        tw = _f_wheel_torque(motor, x, xd, j, o_i, tc, h, Iw[j], g0, g1, g2, w0, w1, w2, faulted, eff[j], bias[j], bw)
        tw = _f_wheel_fault_of(m.wheel_faults, motor, t, j, tw, h, Iw[j], g0, g1, g2, w0, w1, w2, bw, tmax)
        tw = _f_friction_wheel(friction, motor, tw, xd[o_h + j], h, Iw[j], g0, g1, g2, w0, w1, w2, bw)
        xd[o_h + j] = tw
        Gt0 += g0 * tw
        Gt1 += g1 * tw
        Gt2 += g2 * tw
        Gh0 += g0 * h
        Gh1 += g1 * h
        Gh2 += g2 * h
    return Gt0, Gt1, Gt2, Gh0, Gh1, Gh2




@njit(**_JIT_BORROW)
def wheel_torques_into(t, x, tau_cmd, m, xd):
    """The net axial torque of each wheel, ``h_w_dot`` of :func:`derivative_into` (the same code), into
    ``xd[o_h:o_h + n]`` (``o_h = 6 + 2N``; with the DC motor ``di/dt`` after it, and with the Stribeck law
    ``s_f_dot = 0``; nothing else of ``xd`` is written). For a log sample: the wheels' part of the derivative
    without compiling the rest of it a second time (:func:`rk4_advance` inlines the derivative)."""
    _wheels_body(t, x, tau_cmd, m, xd)



@njit(inline="always", **_JIT_BORROW)
def _derivative_body(t, x, tau_cmd, up_ext, L_ext, ext, m, xd):
    """The body of :func:`derivative_into`, inlined into its callers by numba (:func:`rk4_advance`,
    :func:`derivative_into`): it reads no feature slot itself, it hands each to its feature's function."""
    J_b = m.J_b
    M_inv = m.M_inv
    delta = m.delta
    delta_p = m.delta_p
    c_diag = m.c_diag
    k_diag = m.k_diag
    G = m.G
    Iw = m.I_w
    Kp = m.K_p
    motor, friction, dist, env, imb = m.motor, m.friction, m.disturbance, m.environment, m.imbalance  # noqa: F841
    Nm = delta.shape[0]
    nw = G.shape[1]
    upm = m.up_max
    o_eta = 6
    o_psi = 6 + Nm
    o_h = 6 + 2 * Nm
    o_i = o_h + nw
    o_l = o_i + _f_count(motor, nw)  # the ledger (3), the friction-law flags (Stribeck), the wheel angles (imbalance)
    o_f = o_l + 3
    o_t = o_f + _f_flag_count(friction, nw)

    s0, s1, s2 = x[0], x[1], x[2]
    w0, w1, w2 = x[3], x[4], x[5]

    # --- wheels: net axial torque tau_w, accumulate G tau_w and G h_w
    Gt0, Gt1, Gt2, Gh0, Gh1, Gh2 = _wheels_body(t, x, tau_cmd, m, xd)

    # --- piezo inputs (3), saturated
    u0 = up_ext[0]
    u1 = up_ext[1]
    u2 = up_ext[2]
    for k in range(Nm):
        p = x[o_psi + k]
        u0 += Kp[0, k] * p
        u1 += Kp[1, k] * p
        u2 += Kp[2, k] * p
    u0 = _clip(u0, upm)
    u1 = _clip(u1, upm)
    u2 = _clip(u2, upm)

    # --- modal forces m_k = C psi + K eta + delta_p u_p; delta^T m and delta^T psi
    dm0 = 0.0
    dm1 = 0.0
    dm2 = 0.0
    dp0 = 0.0
    dp1 = 0.0
    dp2 = 0.0
    for k in range(Nm):
        p = x[o_psi + k]
        mk = c_diag[k] * p + k_diag[k] * x[o_eta + k] + delta_p[k, 0] * u0 + delta_p[k, 1] * u1 + delta_p[k, 2] * u2
        xd[o_eta + k] = p
        xd[o_psi + k] = -mk  # completed below with -delta omega_dot
        dk0 = delta[k, 0]
        dk1 = delta[k, 1]
        dk2 = delta[k, 2]
        dm0 += dk0 * mk
        dm1 += dk1 * mk
        dm2 += dk2 * mk
        dp0 += dk0 * p
        dp1 += dk1 * p
        dp2 += dk2 * p

    # --- external torque d(t) + L_ext (body frame), the environment's and the imbalance's torques
    d0 = L_ext[0]
    d1 = L_ext[1]
    d2 = L_ext[2]
    d0, d1, d2 = _f_disturbance_add(dist, t, d0, d1, d2)
    d0, d1, d2 = _f_env_torque_add(env, s0, s1, s2, ext, d0, d1, d2)
    d0, d1, d2 = _f_imbalance_add(imb, x, xd, G, Iw, o_h, o_t, w0, w1, w2, d0, d1, d2)

    # --- H_B, N(x), omega_dot = M^-1 (N - G tau_w + d)
    H0 = J_b[0, 0] * w0 + J_b[0, 1] * w1 + J_b[0, 2] * w2 + dp0 + Gh0
    H1 = J_b[1, 0] * w0 + J_b[1, 1] * w1 + J_b[1, 2] * w2 + dp1 + Gh1
    H2 = J_b[2, 0] * w0 + J_b[2, 1] * w1 + J_b[2, 2] * w2 + dp2 + Gh2
    r0 = -(w1 * H2 - w2 * H1) + dm0 - Gt0 + d0
    r1 = -(w2 * H0 - w0 * H2) + dm1 - Gt1 + d1
    r2 = -(w0 * H1 - w1 * H0) + dm2 - Gt2 + d2
    a0 = M_inv[0, 0] * r0 + M_inv[0, 1] * r1 + M_inv[0, 2] * r2
    a1 = M_inv[1, 0] * r0 + M_inv[1, 1] * r1 + M_inv[1, 2] * r2
    a2 = M_inv[2, 0] * r0 + M_inv[2, 1] * r1 + M_inv[2, 2] * r2
    xd[3] = a0
    xd[4] = a1
    xd[5] = a2
    for k in range(Nm):
        xd[o_psi + k] -= delta[k, 0] * a0 + delta[k, 1] * a1 + delta[k, 2] * a2

    # --- MRP kinematics sigma_dot = 1/4 [(1 - s.s) w + 2 s x w + 2 s (s.w)]  (docs/model.md §2.1)
    ss = s0 * s0 + s1 * s1 + s2 * s2
    sw = s0 * w0 + s1 * w1 + s2 * w2
    c1 = 1.0 - ss
    xd[0] = 0.25 * (c1 * w0 + 2.0 * (s1 * w2 - s2 * w1) + 2.0 * s0 * sw)
    xd[1] = 0.25 * (c1 * w1 + 2.0 * (s2 * w0 - s0 * w2) + 2.0 * s1 * sw)
    xd[2] = 0.25 * (c1 * w2 + 2.0 * (s0 * w1 - s1 * w0) + 2.0 * s2 * sw)

    # --- ledger: C_BN^T d = d + [8 s x (s x d) + 4 (1 - s.s) s x d] / (1 + s.s)^2
    x0 = s1 * d2 - s2 * d1
    x1 = s2 * d0 - s0 * d2
    x2 = s0 * d1 - s1 * d0
    sd = s0 * d0 + s1 * d1 + s2 * d2
    q = 1.0 / ((1.0 + ss) * (1.0 + ss))
    xd[o_l] = d0 + q * (8.0 * (s0 * sd - ss * d0) + 4.0 * c1 * x0)
    xd[o_l + 1] = d1 + q * (8.0 * (s1 * sd - ss * d1) + 4.0 * c1 * x1)
    xd[o_l + 2] = d2 + q * (8.0 * (s2 * sd - ss * d2) + 4.0 * c1 * x2)





@njit(**_JIT_BORROW)
def derivative_into(t, x, tau_cmd, up_ext, L_ext, ext, m, xd):
    """Write the state derivative ``x_dot`` into ``xd`` (module docstring); allocates nothing.

    Parameters
    ----------
    t : time, s (for the disturbance and the fault onset).
    x : state (module layout).
    tau_cmd : (n,) commanded wheel motor torques (Basilisk sign: + spins the wheel up), N m.
    up_ext : (3,) external piezo inputs (added to the strain-rate feedback).
    L_ext : (3,) external body torque, N m, added to ``d(t)``.
    ext : (N_EXT,) environment inputs ``[m_B (3) | r_N (3) | B_N (3)]`` of :func:`environment_inputs_into`
        (total magnetic dipole in B, A m^2; orbit position, m; field in N, T); unused without an environment.
    m : the plant (:class:`PlantModel`).
    xd : output, same length as ``x`` (must not alias ``x``).

    The wheel command ``tau_cmd`` is used as given: the speed limit is applied by the callers at the
    start of each step (:func:`speed_gate_into`, as Basilisk decides it once per update). With
    ``friction = "stribeck"`` each wheel's law is its flag ``s_f`` in ``x`` (switched by the integrator,
    :func:`rk4_advance`), and ``s_f_dot = 0``. The
    external torque on the ledger is ``d(t) + L_ext`` plus the environment:
    ``3 mu/|r|^5 (r_B x J r_B) + m_B x B_B`` with ``r_B = C_BN r_N``, ``B_B = C_BN B_N`` at this
    stage's attitude (:mod:`flexsat.environment.torques`), plus the wheel imbalance torque
    (:func:`jitter_torque`, with ``theta_dot = Omega``) with the imbalance. Each feature's terms are
    compiled only when the model has it (:class:`PlantModel`).
    """
    _derivative_body(t, x, tau_cmd, up_ext, L_ext, ext, m, xd)




@njit(**_JIT)
def derivative(t, x, tau_cmd, up_ext, L_ext, mtb_B, m):
    """State derivative ``x_dot`` of the plant (allocating wrapper of :func:`derivative_into`).

    Parameters
    ----------
    t : time, s (for the disturbance and the fault onset).
    x : state (module layout).
    tau_cmd : (n,) commanded wheel motor torques (Basilisk sign: + spins the wheel up), N m.
    up_ext : (3,) external piezo inputs (added to the strain-rate feedback).
    L_ext : (3,) external body torque, N m, added to ``d(t)``.
    mtb_B : (3,) magnetorquer dipole in B, A m^2 (the environment inputs are evaluated at ``t``).
    m : the plant (:class:`PlantModel`).
    """
    xd = np.empty(x.shape[0])
    ext = np.empty(N_EXT)
    environment_inputs_into(t, mtb_B, m, ext)
    derivative_into(t, x, tau_cmd, up_ext, L_ext, ext, m, xd)
    return xd


@njit(**_JIT)
def shadow_switch_state(x):
    """Shadow-set switch of ``x[0:3]`` in place if ``|sigma| > 1``; returns whether it switched."""
    s2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2]
    if s2 > 1.0:
        x[0] = -x[0] / s2
        x[1] = -x[1] / s2
        x[2] = -x[2] / s2
        return True
    return False


@by_reference
@njit(**_JIT_BORROW)
def rk4_advance(t0, x, dt, n_steps, tau_cmd, up_ext, L_ext, mtb_B, m, buf):
    """``n_steps`` classical RK4 steps **in place** on ``x``; allocates nothing.

    Inputs ``tau_cmd``, ``up_ext``, ``L_ext`` and ``mtb_B`` are held (zero-order hold)
    over the whole call; ``d(t)`` and the fault onset are evaluated at each
    stage time ``t0 + k dt (+ dt/2, + dt)``. After every step ``sigma`` is
    switched to its shadow set if ``|sigma| > 1`` (docs/model.md §2.1). With a finite ``Omega_max`` the
    wheel commands are speed-gated at the start of each step (:func:`speed_gate_into`) and held over it.
    With an environment, the orbit position and the field are evaluated at every stage time
    (:func:`_env_stage`: cubic Hermite between exact nodes every ``ENV_NODE_S`` and at the end of the call), so
    the orbit-dependent torques keep RK4's fourth order (docs/model.md §2.10).
    With ``friction = "stribeck"`` each wheel's flag ``s_f`` is updated before every stage evaluation from the
    stage's wheel speed and the speed at the step's start (:func:`stribeck_flag`, Basilisk's rule, in Basilisk's
    stage order): a wheel that starts to slow down within a step is on the Coulomb law from that stage on.

    Parameters
    ----------
    mtb_B : (3,) magnetorquer dipole in B, A m^2, held like the other inputs.
    buf : (RK4_BUFFER_ROWS, len(x)) scratch array owned by the caller.

    Returns
    -------
    n_switches : number of shadow-set switches.
    """
    n = x.shape[0]
    k1 = buf[0]
    k2 = buf[1]
    k3 = buf[2]
    k4 = buf[3]
    xt = buf[4]
    nw = tau_cmd.shape[0]
    env = m.environment
    fr = m.friction
    tau = buf[5][:nw]
    ob = buf[5][nw:2 * nw]  # the wheel speeds at the step's start (Stribeck friction)
    e_s = buf[6][:N_EXT]  # environment inputs at t, t + dt/2, t + dt
    e_m = buf[7][:N_EXT]
    e_e = buf[8][:N_EXT]
    na = buf[9][:N_NODE]
    nb = buf[10][:N_NODE]
    for j in range(nw):
        tau[j] = tau_cmd[j]
    for i in range(N_EXT):
        e_s[i] = 0.0
    o_f = 6 + 2 * m.delta.shape[0] + nw + _f_count(m.motor, nw) + 3
    seg = _f_env_begin(env, mtb_B, dt, e_s, e_m, e_e)
    s_a = 0
    s_b = 0
    H = 0.0
    h2 = 0.5 * dt
    h6 = dt / 6.0
    nsw = 0
    for s in range(n_steps):
        t = t0 + s * dt
        _f_speed_gate(m.speed_limit, x, tau_cmd, m, tau)
        s_a, s_b, H = _f_env_step(env, s, t, t0, dt, h2, n_steps, seg, s_a, s_b, H, na, nb, e_s, e_m, e_e)
        # the four stages in one loop: the derivative is compiled (inlined) once
        for st in range(4):
            if st == 0:
                ts = t
                e = e_s
                k = k1
                for i in range(n):
                    xt[i] = x[i]
            elif st == 1:
                ts = t + h2
                e = e_m
                k = k2
                for i in range(n):
                    xt[i] = x[i] + h2 * k1[i]
            elif st == 2:
                ts = t + h2
                e = e_m
                k = k3
                for i in range(n):
                    xt[i] = x[i] + h2 * k2[i]
            else:
                ts = t + dt
                e = e_e
                k = k4
                for i in range(n):
                    xt[i] = x[i] + dt * k3[i]
            _f_stribeck_step(fr, xt, x, ob, m, o_f, st == 0)
            _derivative_body(ts, xt, tau, up_ext, L_ext, e, m, k)
        for i in range(n):
            x[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
        if shadow_switch_state(x):
            nsw += 1
    return nsw


def _f_env_begin(env, mtb_B, dt, e_s, e_m, e_e):
    """:func:`rk4_advance`'s environment set-up: the held dipole ``mtb_B + m_res`` into the three input rows;
    returns the steps between exact nodes (1 without an environment)."""


def _env_begin_none(env, mtb_B, dt, e_s, e_m, e_e):
    return 1


def _env_begin_on(env, mtb_B, dt, e_s, e_m, e_e):
    seg = max(1, int(ENV_NODE_S / dt))
    m_res = env.m_res
    for i in range(3):
        v = mtb_B[i] + m_res[i]
        e_s[i] = v
        e_m[i] = v
        e_e[i] = v
    return seg


@overload(_f_env_begin, inline="always")
def _ol_env_begin(env, mtb_B, dt, e_s, e_m, e_e):
    return _pick(env, {None: _env_begin_none, EnvironmentModel: _env_begin_on})


def _f_env_step(env, s, t, t0, dt, h2, n_steps, seg, s_a, s_b, H, na, nb, e_s, e_m, e_e):
    """:func:`rk4_advance`'s environment inputs of step ``s``: exact nodes every ``seg`` steps (and at the call's
    end), Hermite in between; returns the node interval ``(s_a, s_b, H)``."""


def _env_step_none(env, s, t, t0, dt, h2, n_steps, seg, s_a, s_b, H, na, nb, e_s, e_m, e_e):
    return s_a, s_b, H


def _env_step_on(env, s, t, t0, dt, h2, n_steps, seg, s_a, s_b, H, na, nb, e_s, e_m, e_e):
    if s % seg == 0:  # exact nodes at this step and seg steps on (or the call's end), Hermite in between
        s_a = s
        s_b = min(s + seg, n_steps)
        H = (t0 + s_b * dt) - t
        if s == 0:
            _env_node(t, env, na)
            _env_stage(t, 0.0, H, na, na, env, e_s)
        else:
            for i in range(N_NODE):
                na[i] = nb[i]
        _env_node(t0 + s_b * dt, env, nb)
    if s > 0:
        for i in range(3, N_EXT):
            e_s[i] = e_e[i]
    q = float(s_b - s_a)  # a division, so that the interval's last step ends at w = 1 exactly
    _env_stage(t + h2, (s - s_a + 0.5) / q, H, na, nb, env, e_m)
    _env_stage(t + dt, (s - s_a + 1.0) / q, H, na, nb, env, e_e)
    return s_a, s_b, H


@overload(_f_env_step, inline="always")
def _ol_env_step(env, s, t, t0, dt, h2, n_steps, seg, s_a, s_b, H, na, nb, e_s, e_m, e_e):
    return _pick(env, {None: _env_step_none, EnvironmentModel: _env_step_on})



@njit(**_JIT)
def rk4_steps(t0, x0, dt, n_steps, tau_cmd, up_ext, L_ext, mtb_B, m):
    """``n_steps`` classical RK4 steps with zero-order-hold inputs and shadow switching.

    Inputs ``tau_cmd``, ``up_ext`` and ``L_ext`` are held constant over the
    whole call; the disturbance ``d(t)`` and fault onset are evaluated at each
    stage time. After every step ``sigma`` is switched to its shadow set if
    ``|sigma| > 1`` (docs/model.md §2.1). Returns ``(x, n_switches)`` with a new ``x``
    (``x0`` is not modified). See :func:`rk4_advance` for the in-place form.
    """
    x = x0.copy()
    buf = np.empty((RK4_BUFFER_ROWS, x.shape[0]))
    nsw = rk4_advance(t0, x, dt, n_steps, tau_cmd, up_ext, L_ext, mtb_B, m, buf)
    return x, nsw


@njit(**_JIT)
def rk4_schedule(cuts, seg_row, is_out, dt, x, US, UP, LE, MT, m, X, buf):
    """RK4 across a piecewise-constant input table, in place on ``x``; allocates nothing.

    Interval ``[cuts[i], cuts[i+1]]`` is covered by ``ceil(len / dt)`` equal steps
    with inputs ``US[seg_row[i]]``, ``UP[...]``, ``LE[...]``, ``MT[...]`` (magnetorquer dipole in B) held; after the
    interval, ``x`` is stored in the next row of ``X`` if ``is_out[i + 1]``.
    Row 0 of ``X`` is the initial state.

    Returns
    -------
    (rows, n_switches, n_steps, ok) : rows of ``X`` filled, shadow switches, RK4
    steps taken, and ``False`` if the state became non-finite (the run stops there).
    """
    n = x.shape[0]
    for i in range(n):
        X[0, i] = x[i]
    row = 1
    nsw = 0
    nst = 0
    for c in range(cuts.shape[0] - 1):
        a = cuts[c]
        b = cuts[c + 1]
        ns = int(np.ceil((b - a) / dt - 1e-9))
        if ns < 1:
            ns = 1
        r = seg_row[c]
        nsw += rk4_advance(a, x, (b - a) / ns, ns, US[r], UP[r], LE[r], MT[r], m, buf)
        nst += ns
        if is_out[c + 1]:
            for i in range(n):
                X[row, i] = x[i]
            row += 1
        ok = True
        for i in range(n):
            if not np.isfinite(x[i]):
                ok = False
        if not ok:
            return row, nsw, nst, False
    return row, nsw, nst, True
