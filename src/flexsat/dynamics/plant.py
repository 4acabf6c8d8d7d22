"""The truth plant: parameter packing, state layout and diagnostics (docs/model.md §1, §2).

:func:`plant_model` turns the frozen parameter dataclasses into the named
:class:`~flexsat.dynamics.model.PlantModel` that every compiled kernel of
:mod:`flexsat.dynamics.model` takes; :func:`truth_piezo` owns the rule for a
scenario's piezo loop. :class:`Plant` wraps the model and offers the state layout (:class:`StateLayout`), the initial state and the
physical diagnostics (total inertial momentum, energies, wheel speeds,
electrical power).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexsat.dynamics import model as K
from flexsat import params, signals
from flexsat.environment.field import field_table
from flexsat.environment.orbit import orbit_from_params
from flexsat.params import Disturbance, Environment, Faults, InitialState, ParameterError, Piezo, Spacecraft, Wheels

__all__ = ["StateLayout", "Plant", "plant_model", "truth_piezo", "piezo_gain_matrix", "wheel_frame_axes"]


@dataclass(frozen=True)
class StateLayout:
    """Slices of the plant state vector (module docstring of :mod:`flexsat.dynamics.model`)."""

    n_modes: int
    n_wheels: int
    dc_motor: bool
    jitter: bool = False
    stribeck: bool = False

    @property
    def size(self) -> int:
        return K.state_size(self.n_modes, self.n_wheels, self.dc_motor, self.jitter, self.stribeck)

    @property
    def sigma(self) -> slice:
        return slice(0, 3)

    @property
    def omega(self) -> slice:
        return slice(3, 6)

    @property
    def eta(self) -> slice:
        return slice(6, 6 + self.n_modes)

    @property
    def eta_dot(self) -> slice:
        return slice(6 + self.n_modes, 6 + 2 * self.n_modes)

    @property
    def h_w(self) -> slice:
        s = 6 + 2 * self.n_modes
        return slice(s, s + self.n_wheels)

    @property
    def i_a(self) -> slice:
        if not self.dc_motor:
            raise AttributeError("the ideal actuator has no armature-current state")
        s = 6 + 2 * self.n_modes + self.n_wheels
        return slice(s, s + self.n_wheels)

    @property
    def ledger(self) -> slice:
        s = 6 + 2 * self.n_modes + self.n_wheels * (2 if self.dc_motor else 1)
        return slice(s, s + 3)

    @property
    def stribeck_flags(self) -> slice:
        """The wheels' friction-law flags ``s_f`` (after the ledger; only with ``wheels.friction = "stribeck"``)."""
        if not self.stribeck:
            raise AttributeError("no friction-law flags without Stribeck friction (wheels.friction != \"stribeck\")")
        s = self.ledger.stop
        return slice(s, s + self.n_wheels)

    @property
    def theta_w(self) -> slice:
        """The wheel angles (last ``n`` entries; only with the wheel imbalance, ``jitter``)."""
        if not self.jitter:
            raise AttributeError("no wheel-angle state without the wheel imbalance (wheels.imbalance = \"none\")")
        return slice(self.size - self.n_wheels, self.size)

    def names(self) -> list[str]:
        """Names of the state components, in order: the column names of :data:`STATE_SIGNALS`."""
        return signals.column_names(STATE_SIGNALS, self.n_modes, self.n_wheels, self.dc_motor, self.jitter,
                                    self.stribeck)


#: The signals of :data:`flexsat.signals.PLANT_SIGNALS` that make up the state vector, in its order.
STATE_SIGNALS = tuple(s for s in signals.PLANT_SIGNALS if s.name in
                      ("sigma_BN", "omega_BN_B", "eta", "eta_dot", "h_w", "i_a", "ledger_N", "friction_stribeck",
                       "theta_w"))


def wheel_frame_axes(G, w2Hat0_B) -> tuple[np.ndarray, np.ndarray]:
    """Wheel-frame axes ``(W2, W3)``, each ``(n, 3)`` (one row per wheel), at ``theta = 0``.

    ``W2[i]`` is row ``i`` of ``w2Hat0_B``, or for an all-zero row Basilisk's ``rwFactory`` choice
    (``simIncludeRW.setGsHat``): ``g_i x e_x`` normalised, or ``g_i x e_y`` normalised if
    ``|g_i x e_x| < 0.01``; ``W3[i] = g_i x W2[i]`` (right-handed ``[g w2 w3]``).
    """
    G = np.asarray(G, dtype=float)
    W = np.array(w2Hat0_B, dtype=float).reshape(G.shape[1], 3)
    W3 = np.empty_like(W)
    for i in range(G.shape[1]):
        g = G[:, i]
        if not np.any(W[i]):
            w = np.cross(g, [1.0, 0.0, 0.0])
            if np.linalg.norm(w) < 0.01:
                w = np.cross(g, [0.0, 1.0, 0.0])
            W[i] = w / np.linalg.norm(w)
        W3[i] = np.cross(g, W[i])
    return W, W3


def piezo_gain_matrix(modes, piezo: Piezo) -> np.ndarray:
    """Strain-rate feedback matrix ``K_p`` (3 x N) with ``u_p = K_p eta_dot`` (docs/model.md §2.4).

    ``strain_rate``: ``K_p = k_p delta_p^T``; ``paper_literal``: ``K_p = P delta^T``
    (paper Eqs. 18-19, non-collocated); ``off``: zero.
    """
    N = modes.n_modes
    if piezo.mode == "strain_rate":
        return piezo.k_p * np.asarray(modes.delta_p, float).reshape(N, 3).T.copy()
    if piezo.mode == "paper_literal":
        return piezo.P_gain * np.asarray(modes.delta, float).reshape(N, 3).T.copy()
    if piezo.mode == "off":
        return np.zeros((3, N))
    raise ParameterError("piezo.mode", f"unknown mode {piezo.mode!r} (strain_rate, paper_literal, off)")


def _c(a, shape=None) -> np.ndarray:
    """A fresh, writable, C-contiguous float64 copy (one numba type for every array)."""
    out = np.array(a, dtype=float, order="C", copy=True)
    if shape is not None:
        out = out.reshape(shape)
    return np.ascontiguousarray(out)


def _vec(a) -> np.ndarray:
    """Contiguous, writable float64 view or copy (keeps one numba signature for the kernels)."""
    a = np.ascontiguousarray(a, dtype=float)
    return a if a.flags.writeable else a.copy()


def _check_len(field: str, a, n: int, what: str) -> np.ndarray:
    a = np.asarray(a, dtype=float).reshape(-1)
    if a.shape[0] != n:
        raise ParameterError(field, f"has {a.shape[0]} entries, expected {n} ({what})")
    if not np.all(np.isfinite(a)):
        raise ParameterError(field, "must be finite")
    return a


def plant_model(
    spacecraft: Spacecraft,
    wheels: Wheels,
    piezo: Piezo | None = None,
    faults: Faults | None = None,
    disturbance: Disturbance | None = None,
    environment: Environment | None = None,
    t_final: float | None = None,
    wheel_faults=None,
    power_switch: bool = False,
) -> K.PlantModel:
    """The compiled kernels' view of a plant (:class:`flexsat.dynamics.model.PlantModel`), validated.

    ``J_b = J_s - G diag(I_w) G^T``, ``M = J_b - delta^T delta`` (must be positive definite),
    ``c = 2 zeta omega_f``, ``k = omega_f^2``, ``K_p`` from :func:`piezo_gain_matrix` (docs/model.md §2.2 to §2.6).
    ``None`` means ``Piezo(mode="off")``, no fault, no disturbance, no environment. The environment
    (:mod:`flexsat.environment`) uses the orbit's elements, the truth ``J_s`` as the
    gravity-gradient inertia, and for ``igrf`` a field table over ``[0, t_final]`` (``t_final`` required).

    Raises
    ------
    ParameterError
        Inconsistent sizes (faults vs wheels, modal arrays), spin axes not unit vectors or not
        spanning 3-D, ``J_s`` not symmetric (the tolerances of :mod:`flexsat.params` the validator
        uses: ``AXIS_NORM_TOL``, ``SPAN_SV_MIN``, ``SYMMETRY_RTOL``), ``M`` not positive definite,
        non-positive wheel inertia, motor constants or ``tau_max``.
    """
    piezo = piezo if piezo is not None else Piezo(mode="off")
    G = _c(wheels.axes)
    if G.ndim != 2 or G.shape[0] != 3 or G.shape[1] < 3:
        raise ParameterError("wheels.axes", f"must be 3 x n with n >= 3 (got shape {G.shape})")
    nw = G.shape[1]
    if not params.spans_3d(G):
        raise ParameterError("wheels.axes", f"the spin axes must span 3-D (smallest singular value >= {params.SPAN_SV_MIN:g})")
    if np.any(params.axes_norm_error(G) > params.AXIS_NORM_TOL):
        raise ParameterError("wheels.axes", f"columns must be unit vectors (to {params.AXIS_NORM_TOL:g})")
    Iw = _c(_check_len("wheels.I_w", wheels.I_w, nw, "one per wheel"))
    if np.any(Iw <= 0):
        raise ParameterError("wheels.I_w", "must be > 0")
    faults = faults if faults is not None else Faults(np.ones(nw), np.zeros(nw), 0.0)
    eff = _c(_check_len("faults.effectiveness", faults.effectiveness, nw, "one per wheel"))
    bias = _c(_check_len("faults.bias", faults.bias, nw, "one per wheel"))
    disturbance = disturbance if disturbance is not None else Disturbance(kind="none")
    if disturbance.kind not in K.DISTURBANCE_KINDS:
        raise ParameterError("disturbance.kind", f"unknown kind {disturbance.kind!r} (none, constant, eq78)")
    if wheels.actuator not in ("ideal", "dc_motor"):
        raise ParameterError("wheels.actuator", f"unknown actuator {wheels.actuator!r} (ideal, dc_motor)")
    dc = wheels.actuator == "dc_motor"
    if dc:
        for name in ("R_a", "L_a", "K_m", "tau_c", "e_max"):
            if not getattr(wheels, name) > 0:
                raise ParameterError(f"wheels.{name}", "must be > 0 for the dc_motor actuator")
    if not wheels.tau_max > 0:
        raise ParameterError("wheels.tau_max", "must be > 0 (inf for no limit)")
    modes = spacecraft.modes
    Nm = modes.n_modes
    J_s = _c(spacecraft.J_s)
    if J_s.shape != (3, 3) or not params.is_symmetric(J_s):
        raise ParameterError("spacecraft.J_s", "must be a symmetric 3 x 3 matrix")
    J_b = _c(J_s - G @ np.diag(Iw) @ G.T)
    delta = _c(modes.delta, (Nm, 3))
    M = J_b - delta.T @ delta
    if np.linalg.eigvalsh(0.5 * (M + M.T)).min() <= 0:
        raise ParameterError("spacecraft", "M = J_s - G I_w G^T - delta^T delta is not positive definite")
    if wheels.friction not in K.FRICTION_KINDS:
        raise ParameterError("wheels.friction", f"unknown friction {wheels.friction!r} (none, coulomb, stribeck)")
    if not wheels.Omega_max > 0:
        raise ParameterError("wheels.Omega_max", "must be > 0 (inf for no limit)")
    env = environment if environment is not None else Environment()
    if env.magnetic_field not in K.FIELD_KINDS:
        raise ParameterError("environment.magnetic_field", f"unknown field {env.magnetic_field!r}")
    orb = orbit_from_params(env.orbit)
    mag_kind = K.FIELD_KINDS[env.magnetic_field]
    X = np.array([env.g11, env.h11, env.g10]) if env.magnetic_field != "centred_dipole" else np.array([0.0, 0.0, env.g10])
    B_t0, B_dt, B_tab = 0.0, 1.0, np.zeros((1, 3))
    if mag_kind == 2:
        if t_final is None:
            raise ParameterError("environment.magnetic_field", "igrf needs the run's t_final to tabulate the field")
        B_t0, B_dt, B_tab = field_table(orb, float(t_final), float(env.igrf_dt), env.igrf_epoch, float(env.theta0),
                                        float(env.omega_E))
    _c(disturbance.constant, (3,))  # validated whatever the kind (as the parameters' shapes are)
    _c(env.residual_dipole, (3,))
    jit_A, jit_B = _imbalance_arrays(wheels, G)
    return K.PlantModel(
        J_b=J_b,
        M_inv=_c(np.linalg.inv(M)),
        delta=delta,
        delta_p=_c(modes.delta_p, (Nm, 3)),
        c_diag=_c(2.0 * np.asarray(modes.zeta, float) * np.asarray(modes.omega_f, float), (Nm,)),
        k_diag=_c(np.asarray(modes.omega_f, float) ** 2, (Nm,)),
        G=G,
        I_w=Iw,
        K_p=_c(piezo_gain_matrix(modes, piezo), (3, Nm)),
        eff=eff,
        bias=bias,
        b=float(wheels.b),
        up_max=float(piezo.u_max),
        t_fault=float(faults.onset),
        tau_max=float(wheels.tau_max),
        motor=K.DCMotor(R_a=float(wheels.R_a), L_a=float(wheels.L_a), K_m=float(wheels.K_m), K_b=float(wheels.K_b),
                        e_max=float(wheels.e_max), tau_c=float(wheels.tau_c), b_hat=float(wheels.b_hat))
        if dc else None,
        speed_limit=K.SpeedLimit(Omega_max=float(wheels.Omega_max)) if np.isfinite(wheels.Omega_max) else None,
        friction=_friction(wheels),
        disturbance=_disturbance(disturbance),
        environment=_environment(env, orb, mag_kind, X, B_t0, B_dt, B_tab, J_s),
        imbalance=K.Imbalance(A=jit_A, B=jit_B) if wheels.imbalance != "none" else None,
        wheel_faults=wheel_fault_model(wheel_faults, nw, power_switch),
    )


def wheel_fault_model(wheel_faults, nw: int, power_switch: bool = False):
    """The per-wheel fault feature (:class:`~flexsat.dynamics.model.WheelFaultModel`, docs/fdir.md §1) of the
    ``[wheel_faults]`` section, validated; ``None`` (nothing compiled) when no wheel has a fault and the flight
    software has no power switch to command (``power_switch``: the FDIR step is on)."""
    from flexsat.params import WheelFaults

    wf = wheel_faults if wheel_faults is not None else WheelFaults(*(np.zeros(nw),) * 2)
    kind = np.asarray(wf.kind, float)
    if not np.any(kind != 0.0) and not power_switch:
        return None
    arrs = {}
    for name in ("kind", "onset", "end", "effectiveness", "runaway_torque", "seize_torque", "friction_rate",
                 "tach_bias"):
        a = np.asarray(getattr(wf, name), dtype=float).reshape(-1)
        if a.shape[0] != nw:
            raise ParameterError(f"wheel_faults.{name}", f"has {a.shape[0]} entries, expected {nw} (one per wheel)")
        if np.any(np.isnan(a)) or (name != "end" and not np.all(np.isfinite(a))):
            raise ParameterError(f"wheel_faults.{name}", "must be finite" + (" or inf" if name == "end" else ""))
        arrs[name] = _c(a)
    bad = [int(i) + 1 for i in np.flatnonzero((kind != np.round(kind)) | (kind < 0) | (kind > 7))]
    if bad:
        raise ParameterError("wheel_faults.kind", f"wheel {bad[0]}: {kind[bad[0] - 1]!r} is not a fault code "
                             "(an integer 0 to 7, docs/fdir.md)")
    late = np.flatnonzero(arrs["end"] <= arrs["onset"])
    late = [int(i) for i in late if kind[i] != 0.0]
    if late:
        raise ParameterError("wheel_faults.end", f"wheel {late[0] + 1}: end {arrs['end'][late[0]]:g} s is not after "
                             f"its onset {arrs['onset'][late[0]]:g} s")
    return K.WheelFaultModel(kind=arrs["kind"], onset=arrs["onset"], end=arrs["end"], eff=arrs["effectiveness"],
                             runaway=arrs["runaway_torque"], seize=arrs["seize_torque"],
                             seize_omega=float(wf.seize_omega), rate=arrs["friction_rate"],
                             tach_bias=arrs["tach_bias"], off=np.zeros(nw), drop_period=float(wf.dropout_period),
                             drop_duty=float(wf.dropout_duty))


def _friction(wheels: Wheels):
    """The friction feature of :class:`~flexsat.dynamics.model.PlantModel` (``None`` for ``friction = "none"``)."""
    if wheels.friction == "none":
        return None
    law = None
    if wheels.friction == "stribeck":
        law = K.StribeckLaw(f_static=float(wheels.f_static), beta_static=float(wheels.beta_static))
    return K.Friction(f_coulomb=float(wheels.f_coulomb), omega_lc=float(wheels.omega_limit_cycle), stribeck=law)


def _disturbance(disturbance: Disturbance):
    """The disturbance feature (``None`` for ``kind = "none"``)."""
    if disturbance.kind == "constant":
        return K.ConstantTorque(d=_c(disturbance.constant, (3,)))
    if disturbance.kind == "eq78":
        return K.Eq78Torque(amplitude=float(disturbance.amplitude), omega0=float(disturbance.omega0),
                            phase=float(disturbance.phase))
    return None


def _environment(env: Environment, orb, mag_kind: int, X, B_t0, B_dt, B_tab, J_s):
    """The environment feature (``None`` without the gravity gradient and a magnetic field)."""
    if not (env.gravity_gradient or mag_kind != 0):
        return None
    field = None
    if mag_kind == 1:
        field = K.DipoleField(X=_c(X), R_ref=float(env.R_ref), theta0=float(env.theta0), omega_E=float(env.omega_E))
    elif mag_kind == 2:
        field = K.FieldTable(t0=float(B_t0), dt=float(B_dt), B=_c(B_tab))
    return K.EnvironmentModel(mu=float(orb.mu), a=float(orb.a), e=float(orb.e), n=float(orb.n), M0=float(orb.M0),
                              P=_c(orb.P), Q=_c(orb.Q), m_res=_c(env.residual_dipole, (3,)),
                              gravity=K.GravityGradient(J=_c(J_s)) if env.gravity_gradient else None, field=field)


def _imbalance_arrays(wheels: Wheels, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Imbalance.A``, ``B`` (n, 3): ``U_s r_i x w_i + U_d w_i`` for ``w_i`` = W2, W3 of
    :func:`wheel_frame_axes` (zeros with ``imbalance = "none"``), validated."""
    nw = G.shape[1]
    if wheels.imbalance not in ("none", "jitter_simple"):
        raise ParameterError("wheels.imbalance", f"unknown imbalance {wheels.imbalance!r} (none, jitter_simple)")
    if wheels.imbalance == "none":
        return np.zeros((nw, 3)), np.zeros((nw, 3))
    U_s = _check_len("wheels.U_s", wheels.U_s, nw, "one per wheel")
    U_d = _check_len("wheels.U_d", wheels.U_d, nw, "one per wheel")
    if np.any(U_s < 0) or np.any(U_d < 0):
        raise ParameterError("wheels.U_s" if np.any(U_s < 0) else "wheels.U_d", "must be >= 0")
    r = _check_len("wheels.r_WB_B", wheels.r_WB_B, 3 * nw, "one row (x, y, z) per wheel").reshape(nw, 3)
    W = _check_len("wheels.w2Hat0_B", wheels.w2Hat0_B, 3 * nw, "one row (x, y, z) per wheel").reshape(nw, 3)
    for i in range(nw):
        if np.any(W[i]) and (abs(np.linalg.norm(W[i]) - 1.0) > params.AXIS_NORM_TOL
                             or abs(W[i] @ G[:, i]) > params.AXIS_NORM_TOL):
            raise ParameterError("wheels.w2Hat0_B", f"row {i} must be a unit vector perpendicular to spin axis {i} "
                                 f"(to {params.AXIS_NORM_TOL:g}), or all zero for the default")
    W2, W3 = wheel_frame_axes(G, W)
    A = U_s[:, None] * np.cross(r, W2) + U_d[:, None] * W2
    B = U_s[:, None] * np.cross(r, W3) + U_d[:, None] * W3
    return _c(A), _c(B)


def truth_piezo(scenario) -> Piezo:
    """The piezo loop of a scenario's truth plant: ``scenario.piezo`` if ``controller.piezo``, else off.

    The strain-rate loop is an analog loop of its own (docs/model.md §1: independent of the flight
    controller), so it runs whatever ``controller.kind`` is, ``"none"`` included. The one rule,
    used by ``simulate`` and ``propagate`` alike (:meth:`Plant.from_scenario`).
    """
    return scenario.piezo if scenario.controller.piezo else Piezo(mode="off")


class Plant:
    """Flexible spacecraft with reaction wheels (truth model, docs/model.md §2).

    Parameters
    ----------
    spacecraft : mass properties of the *truth* plant (use ``Scenario.truth_spacecraft()``,
        or :meth:`from_scenario`). ``N = 0`` modes (rigid hub) is allowed.
    wheels : wheel and motor parameters (n >= 3 wheels, any spin axes);
        ``wheels.actuator`` selects ``ideal`` / ``dc_motor``.
    piezo : piezo loop; its feedback runs inside the plant as an analog loop.
        ``None`` means ``Piezo(mode="off")`` (pure open-loop inputs).
    faults, disturbance : docs/model.md §2.5, §2.6 (``None``: no fault, no disturbance). They are kept as
        the attributes ``faults`` and ``disturbance_params`` (``disturbance(t)`` is the torque).

    Attributes
    ----------
    model : the :class:`~flexsat.dynamics.model.PlantModel` every kernel takes (:func:`plant_model`).
    layout : the :class:`StateLayout`.
    G, I_w, J_b, M, M_inv, K_p : views of the model's arrays (``M = J_b - delta^T delta``).

    Raises
    ------
    ParameterError
        See :func:`plant_model`.
    """

    def __init__(
        self,
        spacecraft: Spacecraft,
        wheels: Wheels,
        piezo: Piezo | None = None,
        faults: Faults | None = None,
        disturbance: Disturbance | None = None,
        environment: Environment | None = None,
        t_final: float | None = None,
        wheel_faults=None,
        power_switch: bool = False,
    ):
        piezo = piezo if piezo is not None else Piezo(mode="off")
        m = plant_model(spacecraft, wheels, piezo, faults, disturbance, environment, t_final, wheel_faults,
                        power_switch)
        self.environment = environment if environment is not None else Environment()
        nw = m.G.shape[1]
        self.spacecraft, self.wheels, self.piezo = spacecraft, wheels, piezo
        # ``disturbance`` is a method (d(t)); the parameters live in ``disturbance_params``
        self.faults = faults if faults is not None else Faults(np.ones(nw), np.zeros(nw), 0.0)
        self.disturbance_params = disturbance if disturbance is not None else Disturbance(kind="none")
        self.model = m
        self.layout = StateLayout(spacecraft.modes.n_modes, nw, m.dc_motor, m.jit_on, m.stribeck)
        self.G, self.I_w, self.J_b, self.M_inv, self.K_p = m.G, m.I_w, m.J_b, m.M_inv, m.K_p
        self.M = m.J_b - m.delta.T @ m.delta
        self._buf = np.empty((K.RK4_BUFFER_ROWS, self.layout.size))
        self._zero3 = np.zeros(3)

    @classmethod
    def from_scenario(cls, scenario, *, piezo: Piezo | None = None) -> "Plant":
        """The truth plant of a scenario (docs/model.md §2.5 to §2.7): the one builder ``simulate`` and ``propagate`` use.

        Truth inertia ``Scenario.truth_spacecraft()``, the scenario's wheels,
        faults, disturbance and environment (tabulated to ``sim.t_final`` for IGRF); the piezo loop of :func:`truth_piezo` (``piezo`` overrides it).
        """
        if piezo is None:
            piezo = truth_piezo(scenario)
        return cls(scenario.truth_spacecraft(), scenario.wheels, piezo, scenario.faults, scenario.disturbance,
                   scenario.environment, scenario.sim.t_final, scenario.wheel_faults, scenario.fdir.enabled)

    # ------------------------------------------------------------------ state
    @property
    def n_modes(self) -> int:
        return self.layout.n_modes

    @property
    def n_wheels(self) -> int:
        return self.layout.n_wheels

    def initial_state(self, initial: InitialState) -> np.ndarray:
        """Pack an :class:`InitialState` into the plant state (absolute wheel momenta).

        ``h_w = I_w (G^T omega + Omega)``; the ledger starts at zero. ``i_a`` is
        ignored for the ideal actuator. With Stribeck friction a wheel starts on the Stribeck law (flag 1.0) if
        ``|Omega| < STRIBECK_RESET omega_limit_cycle`` (at rest), else on the Coulomb law (0.0): Basilisk's
        ``frictionStribeck`` starts at 0 and its first evaluation sets it so
        (:func:`~flexsat.dynamics.model.stribeck_flag`).
        """
        L = self.layout
        x = np.zeros(L.size)
        x[L.sigma] = initial.sigma_BN
        w = _check_len("initial.omega_BN_B", initial.omega_BN_B, 3, "body rate")
        x[L.omega] = w
        x[L.eta] = _check_len("initial.eta", initial.eta, L.n_modes, "one per mode")
        x[L.eta_dot] = _check_len("initial.eta_dot", initial.eta_dot, L.n_modes, "one per mode")
        Om = _check_len("initial.Omega", initial.Omega, L.n_wheels, "one per wheel")
        x[L.h_w] = self.I_w * (self.G.T @ w + Om)
        if L.dc_motor:
            x[L.i_a] = _check_len("initial.i_a", initial.i_a, L.n_wheels, "one per wheel")
        if L.stribeck:
            x[L.stribeck_flags] = np.where(np.abs(Om) < K.STRIBECK_RESET * self.model.friction.omega_lc, 1.0, 0.0)
        if L.jitter:
            x[L.theta_w] = _check_len("initial.theta_w", initial.theta_w, L.n_wheels, "one per wheel")
        return x

    def _u(self, tau_cmd, up_ext, L_ext, mtb_B=None):
        tau = _vec(tau_cmd)
        if tau.shape != (self.layout.n_wheels,):
            raise ValueError(f"tau_cmd must have shape ({self.layout.n_wheels},), got {tau.shape}")
        up = self._zero3 if up_ext is None else _vec(up_ext)
        Le = self._zero3 if L_ext is None else _vec(L_ext)
        mb = self._zero3 if mtb_B is None else _vec(mtb_B)
        return tau, up, Le, mb

    def derivative(self, t, x, tau_cmd, up_ext=None, L_ext=None, mtb_B=None) -> np.ndarray:
        """``x_dot`` (see :func:`flexsat.dynamics.model.derivative`; ``mtb_B`` the rods' body dipole, A m^2)."""
        tau, up, Le, mb = self._u(tau_cmd, up_ext, L_ext, mtb_B)
        return K.derivative(float(t), _vec(x), tau, up, Le, mb, self.model)

    def step(self, t, x, dt, n_steps, tau_cmd, up_ext=None, L_ext=None, mtb_B=None):
        """``n_steps`` RK4 steps with held inputs; returns ``(x_new, n_switches)`` (``x`` untouched)."""
        tau, up, Le, mb = self._u(tau_cmd, up_ext, L_ext, mtb_B)
        xn = np.array(x, dtype=float, copy=True)
        nsw = K.rk4_advance(float(t), xn, float(dt), int(n_steps), tau, up, Le, mb, self.model, self._buf)
        return xn, nsw

    def advance(self, t, x, dt, n_steps, tau_cmd, up_ext=None, L_ext=None, mtb_B=None) -> int:
        """Like :meth:`step` but in place on ``x`` (float64, contiguous); returns ``n_switches``."""
        tau, up, Le, mb = self._u(tau_cmd, up_ext, L_ext, mtb_B)
        return K.rk4_advance(float(t), x, float(dt), int(n_steps), tau, up, Le, mb, self.model, self._buf)

    def environment_torques(self, t, x, mtb_B=None) -> np.ndarray:
        """``[T_env (3) | T_mtb (3) | B_B (3)]`` at ``(t, x)`` (:func:`~flexsat.dynamics.model.environment_into`)."""
        out = np.empty(K.N_ENV)
        K.environment_into(float(t), _vec(x), self._zero3 if mtb_B is None else _vec(mtb_B), self.model, out)
        return out

    # ----------------------------------------------------------- diagnostics
    # (one implementation: the compiled functions of flexsat.dynamics.model, shared with the logs)
    def wheel_speed(self, x) -> np.ndarray:
        """Relative wheel speeds ``Omega = h_w / I_w - G^T omega`` (rad/s)."""
        L = self.layout
        x = _vec(x)
        return K.wheel_speed(x[L.omega], x[L.h_w], self.G, self.I_w)

    def diagnostics(self, x) -> np.ndarray:
        """``[Omega (n) | H_N (3) | |H_N| | E_kin | E_pot | E_mag]`` of the state ``x`` (:func:`~flexsat.dynamics.model.diagnostics_into`)."""
        out = np.empty(self.layout.n_wheels + K.N_DIAG_EXTRA)
        K.diagnostics_into(_vec(x), self.model, out)
        return out

    def momentum_B(self, x) -> np.ndarray:
        """Total angular momentum in B, ``H_B = J_b omega + delta^T eta_dot + G h_w`` (docs/model.md §2.2)."""
        L = self.layout
        x = _vec(x)
        return K.total_momentum_B(x[L.omega], x[L.eta_dot], x[L.h_w], self.J_b, self.model.delta, self.G)

    def momentum_N(self, x) -> np.ndarray:
        """Total inertial angular momentum ``H_N = C_BN^T H_B``, N m s."""
        nw = self.layout.n_wheels
        return self.diagnostics(x)[nw:nw + 3].copy()

    def kinetic_energy(self, x) -> float:
        """``T = 1/2 w^T J_b w + w^T delta^T eta_dot + 1/2 |eta_dot|^2 + 1/2 sum h_i^2 / I_w,i``, J."""
        return float(self.diagnostics(x)[self.layout.n_wheels + 4])

    def potential_energy(self, x) -> float:
        """Modal strain energy ``1/2 eta^T K eta``, J."""
        return float(self.diagnostics(x)[self.layout.n_wheels + 5])

    def magnetic_energy(self, x) -> float:
        """Energy stored in the armature inductances, ``1/2 L_a sum i^2``, J (0 for ``ideal``)."""
        return float(self.diagnostics(x)[self.layout.n_wheels + 6])

    def piezo_input(self, x, up_ext=None) -> np.ndarray:
        """Delivered piezo inputs ``u_p = sat(u_p,ext + K_p eta_dot)`` (docs/model.md §2.4)."""
        up = self._zero3 if up_ext is None else _vec(up_ext)
        psi = _vec(np.array(x[self.layout.eta_dot], dtype=float))
        return K.piezo_input(psi, up, self.K_p, self.model.up_max)

    def jitter_torque(self, x) -> np.ndarray:
        """Wheel-imbalance torque on the hub in B, N m (:func:`~flexsat.dynamics.model.jitter_torque`; zeros
        without the imbalance)."""
        if not self.layout.jitter:
            return np.zeros(3)
        L, m = self.layout, self.model
        x = _vec(x)
        return np.array(K.jitter_torque(x, m.G, m.I_w, m.imbalance.A, m.imbalance.B, L.h_w.start, L.theta_w.start))

    def disturbance(self, t) -> np.ndarray:
        """External disturbance ``d(t)`` in B (docs/model.md §2.6), without any user torque."""
        return K.disturbance_torque(float(t), self.model)

    def wheel_torque(self, t, x, tau_cmd) -> np.ndarray:
        """Net axial torque on each wheel (``h_w_dot``); the body receives ``-G tau_w``."""
        L = self.layout
        xd = self.derivative(t, x, tau_cmd)
        return xd[L.h_w]

    def motor_voltage(self, x, tau_cmd) -> np.ndarray:
        """Armature voltages of the current loop (dc_motor only)."""
        L = self.layout
        x = _vec(x)
        Om = _vec(self.wheel_speed(x))
        return K.motor_voltage(Om, _vec(x[L.i_a]), _vec(tau_cmd), self.model)

    def electrical_power(self, x, tau_cmd) -> float:
        """Electrical power into the motors, ``sum_i e_i i_i`` (voltages of :meth:`motor_voltage`), W (0 for ``ideal``)."""
        if not self.layout.dc_motor:
            return 0.0
        x = _vec(x)
        e, i = self.motor_voltage(x, tau_cmd), x[self.layout.i_a]
        P = 0.0
        for j in range(e.shape[0]):  # the order of the closed-loop log's sum
            P += e[j] * i[j]
        return P
