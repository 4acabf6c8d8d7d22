"""Open-loop propagation of the truth plant under piecewise-constant inputs (docs/model.md §8, §16).

Two integrators, both with the inputs held (zero-order hold) on each row of the
:class:`~flexsat.dynamics.inputs.InputSchedule`:

* ``"rk4"``: the compiled fixed-step classical RK4 of
  :func:`flexsat.dynamics.model.rk4_advance`, with the shadow-set switch of
  ``sigma_BN`` after every step (docs/model.md §2.1). The time axis is cut at every
  output time, every input change and the fault onset; each piece is covered
  by ``ceil(len / dt)`` equal steps, so no step is longer than ``dt`` and the
  steps are exactly ``dt`` when the cuts lie on the ``dt`` grid.
* ``"solve_ivp"``: :func:`scipy.integrate.solve_ivp` (``LSODA`` by default, or
  ``DOP853``) restarted on every ZOH segment (input change, fault onset), with a
  terminal event at ``|sigma| = 1`` that performs the shadow switch and restarts.
  ``DOP853`` is explicit: with ``dc_motor`` (armature-current pole near -300 1/s) it runs at
  its stability limit and its current error stays ~1e-6 A even at ``rtol = 1e-12``; use the
  default ``LSODA`` (stiff-capable) there.

:func:`propagate` builds the truth plant of a scenario and returns a
:class:`Trajectory`. Nothing here prints or writes files; :func:`trajectory_to_csv`
returns text that the command line writes.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from flexsat import signals
from flexsat.dynamics import model as K
from flexsat.dynamics.inputs import InputSchedule
from flexsat.dynamics.plant import Plant, StateLayout
from flexsat.params import MAX_STEP_COUNT, ParameterError, gib, memory_budget

__all__ = ["Trajectory", "propagate", "integrate", "trajectory_to_csv", "output_times", "METHODS", "IVP_METHODS"]

log = logging.getLogger(__name__)

METHODS = ("rk4", "solve_ivp")
IVP_METHODS = ("LSODA", "DOP853")


def _ro(a) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False, repr=False)
class Trajectory:
    """Sampled open-loop trajectory of the truth plant (rows = output times).

    Attributes
    ----------
    t : (K,) output times, s.
    sigma_BN : (K, 3) MRP of B relative to N (``|sigma| <= 1``).
    omega_BN_B : (K, 3) body rate, rad/s.
    Omega : (K, n) wheel speeds relative to the hub, rad/s.
    h_w : (K, n) absolute axial wheel momenta, N m s.
    eta, eta_dot : (K, N) modal coordinates and rates.
    i_a : (K, n) armature currents, A (``(K, 0)`` for the ideal actuator).
    H_N : (K, 3) total inertial angular momentum ``C_BN^T H_B``, N m s.
    H_norm : (K,) its norm.
    E_kin : (K,) kinetic energy (hub, appendages and wheels), J.
    E_pot : (K,) modal strain energy ``1/2 eta^T K eta``, J.
    E_mag : (K,) magnetic energy ``1/2 L_a |i|^2``, J (0 for ideal).
    ledger_N : (K, 3) ``int_0^t C_BN^T d`` (external torque impulse in N), N m s.
    theta_w : (K, n) wheel angles, rad (``(K, 0)`` without the wheel imbalance).
    friction_stribeck : (K, n) each wheel's friction law, 1 Stribeck, 0 Coulomb (``(K, 0)`` without Stribeck
        friction; :func:`flexsat.dynamics.model.stribeck_flag`).
    x : (K, size) the raw states (layout :attr:`layout`).
    layout : the state layout.
    method : ``"rk4"`` or ``"solve_ivp/<method>"``.
    success, message : whether the integration reached ``t_final``, and why not.
    n_switches : shadow-set switches performed.
    nfev : right-hand-side evaluations.
    wall_time : seconds spent integrating.
    """

    t: np.ndarray
    sigma_BN: np.ndarray
    omega_BN_B: np.ndarray
    Omega: np.ndarray
    h_w: np.ndarray
    eta: np.ndarray
    eta_dot: np.ndarray
    i_a: np.ndarray
    H_N: np.ndarray
    H_norm: np.ndarray
    E_kin: np.ndarray
    E_pot: np.ndarray
    E_mag: np.ndarray
    ledger_N: np.ndarray
    x: np.ndarray
    layout: StateLayout
    method: str = "rk4"
    success: bool = True
    message: str = ""
    n_switches: int = 0
    nfev: int = 0
    wall_time: float = 0.0
    theta_w: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    friction_stribeck: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def __post_init__(self):
        for name in (
            "t", "sigma_BN", "omega_BN_B", "Omega", "h_w", "eta", "eta_dot", "i_a",
            "H_N", "H_norm", "E_kin", "E_pot", "E_mag", "ledger_N", "x", "theta_w", "friction_stribeck",
        ):
            object.__setattr__(self, name, _ro(getattr(self, name)))

    def __repr__(self) -> str:
        n = self.n_samples
        t_end = f"{float(self.t[-1]):.6g} s" if n else "-"
        status = "ok" if self.success else "failed"
        return f"Trajectory({self.method}, {status}, t_final={t_end}, samples={n}, states={self.layout.size})"

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])

    def columns(self) -> dict[str, np.ndarray]:
        """Named 1-D columns of :data:`flexsat.signals.PLANT_SIGNALS`, in its order.

        ``t, sigma1..3, omega1..3, eta1..N, etadot1..N, hw1..n, [ia1..n,] ledgerN1..3, Omega1..n,
        HN1..3, Hnorm, Ekin, Epot, Emag`` (``ia`` only with the dc_motor actuator; ``stribeck1..n`` after the
        ledger with Stribeck friction, ``thetaw1..n`` with the wheel imbalance): the same
        names, order and units as the plant block of :meth:`flexsat.sim.SimResult.columns`.
        """
        return signals.columns(self, signals.PLANT_SIGNALS)

    def units(self) -> dict[str, str]:
        """``column -> unit`` of :meth:`columns` (from :data:`flexsat.signals.PLANT_SIGNALS`)."""
        return signals.units(signals.PLANT_SIGNALS, self.columns())

    def to_pandas(self):
        """A :class:`pandas.DataFrame` of :meth:`columns`, units in ``attrs["units"]`` (pandas imported lazily)."""
        cols = self.columns()
        return signals.to_pandas(cols, signals.units(signals.PLANT_SIGNALS, cols))

    def to_csv(self) -> str:
        """CSV text of :meth:`columns` (see :func:`trajectory_to_csv`)."""
        return trajectory_to_csv(self)

    def to_parquet(self, path) -> None:
        """Write :meth:`columns` to a Parquet file, each field's unit in its metadata (key ``unit``)."""
        cols = self.columns()
        signals.write_parquet(path, cols, signals.units(signals.PLANT_SIGNALS, cols),
                              {"method": self.method, "success": self.success, "message": self.message,
                               "partial": "false" if self.success else "true"})


def trajectory_to_csv(traj: Trajectory, float_format: str = "%.17g") -> str:
    """CSV text (header line, one row per sample) of ``traj.columns()``; round-trip exact by default."""
    return signals.to_csv(traj.columns(), float_format)


# ------------------------------------------------------------------ diagnostics


def _trajectory(plant: Plant, t, X, **info) -> Trajectory:
    L = plant.layout
    nw = L.n_wheels
    X = np.ascontiguousarray(X, dtype=float)
    D = K.diagnostics(X, plant.model)  # [Omega | H_N | |H_N| | E_kin | E_pot | E_mag], one implementation
    i_a = X[:, L.i_a] if L.dc_motor else np.zeros((X.shape[0], 0))
    theta_w = X[:, L.theta_w] if L.jitter else np.zeros((X.shape[0], 0))
    flags = X[:, L.stribeck_flags] if L.stribeck else np.zeros((X.shape[0], 0))
    return Trajectory(
        t=t, sigma_BN=X[:, L.sigma], omega_BN_B=X[:, L.omega], Omega=D[:, :nw], h_w=X[:, L.h_w], eta=X[:, L.eta],
        eta_dot=X[:, L.eta_dot], i_a=i_a, H_N=D[:, nw:nw + 3], H_norm=D[:, nw + 3], E_kin=D[:, nw + 4],
        E_pot=D[:, nw + 5], E_mag=D[:, nw + 6], ledger_N=X[:, L.ledger], x=X, layout=L, theta_w=theta_w,
        friction_stribeck=flags, **info,
    )


# ------------------------------------------------------------------ time grids


#: Copies of the output a propagation holds at its peak (state history, columns with diagnostics, written table).
OUTPUT_COPIES = 3


def check_resources(plant: Plant, t_final: float, dt: float, dt_out: float) -> None:
    """Refuse a run whose step counts overflow (``t_final / dt`` or ``/ dt_out`` above 2^53) or whose output,
    ``OUTPUT_COPIES * 8 * (t_final / dt_out + 1) * columns`` bytes (the columns of
    :meth:`Trajectory.columns`), exceeds :func:`flexsat.params.memory_budget`: a :class:`ParameterError`."""
    for name, step in (("dt", dt), ("dt_out", dt_out)):
        n = t_final / step
        if not n <= MAX_STEP_COUNT:
            raise ParameterError("t_final", f"{t_final!r} s is {n:.3g} steps of {name} = {step!r} s, more than "
                                 "the 2^53 a step count can hold")
    L = plant.layout
    cols = sum(signals.width(sg, L.n_modes, L.n_wheels, L.dc_motor, L.jitter, L.stribeck)
               for sg in signals.PLANT_SIGNALS)
    need = OUTPUT_COPIES * 8.0 * (t_final / dt_out + 1.0) * cols
    budget = memory_budget()
    if need > budget:
        raise ParameterError("t_final", f"the output of {t_final / dt_out + 1:.3g} samples would need about "
                             f"{gib(need)} of memory, more than the budget of {gib(budget)} (set "
                             "$FLEXSAT_MEMORY_BUDGET_GIB to change it)")


def output_times(t_final: float, dt_out: float) -> np.ndarray:
    """``0, dt_out, 2 dt_out, ...`` up to ``t_final``, with ``t_final`` itself always last."""
    n = int(math.floor(t_final / dt_out * (1.0 + 1e-12)))
    t = np.arange(n + 1) * dt_out
    t = t[t <= t_final * (1.0 + 1e-12)]
    if t_final - t[-1] > 1e-9 * dt_out:
        t = np.append(t, t_final)
    else:
        t[-1] = t_final if n > 0 else t[-1]
    return t


def _merge(t_out: np.ndarray, extra: np.ndarray, tol: float) -> np.ndarray:
    """Cut points: ``t_out`` plus those ``extra`` times not within ``tol`` of another cut."""
    pts = list(t_out)
    for e in np.sort(extra):
        j = int(np.searchsorted(t_out, e))
        near = (j < len(t_out) and abs(t_out[j] - e) <= tol) or (j > 0 and abs(t_out[j - 1] - e) <= tol)
        if not near:
            pts.append(float(e))
    pts = np.array(sorted(pts))
    keep = np.concatenate([[True], np.diff(pts) > tol])
    return pts[keep]


def _zoh_changes(plant: Plant, inputs: InputSchedule, t_final: float) -> np.ndarray:
    ch = list(inputs.change_times(t_final))
    tf = plant.faults.onset
    if 0.0 < tf < t_final:
        ch.append(tf)
    return np.array(sorted(set(ch)))


# ------------------------------------------------------------------ integrators


def _run_rk4(plant, x0, inputs, t_out, dt, changes):
    tol = 1e-9 * dt
    cuts = _merge(t_out, changes, tol)
    # each output time is one of the cuts (the nearest one)
    j = np.clip(np.searchsorted(cuts, t_out), 0, len(cuts) - 1)
    left = np.clip(j - 1, 0, None)
    j = np.where(np.abs(cuts[left] - t_out) < np.abs(cuts[j] - t_out), left, j)
    is_out = np.zeros(len(cuts), dtype=np.bool_)
    is_out[j] = True
    mid = 0.5 * (cuts[:-1] + cuts[1:])
    seg_row = np.maximum(np.searchsorted(inputs.t, mid, side="right") - 1, 0).astype(np.int64)
    X = np.empty((len(t_out), x0.shape[0]))
    x = np.array(x0, dtype=float, copy=True)
    buf = np.empty((K.RK4_BUFFER_ROWS, x.shape[0]))
    US = np.ascontiguousarray(inputs.us, dtype=float)
    UP = np.ascontiguousarray(inputs.up, dtype=float)
    LE = np.ascontiguousarray(inputs.L, dtype=float)
    MT = np.ascontiguousarray(inputs.mtb, dtype=float)
    if not US.flags.writeable:
        US, UP, LE = US.copy(), UP.copy(), LE.copy()
    if not MT.flags.writeable:
        MT = MT.copy()
    rows, nsw, nst, ok = K.rk4_schedule(cuts, seg_row, is_out, float(dt), x, US, UP, LE, MT, plant.model, X, buf)
    msg = "" if ok else f"state became non-finite before t = {t_out[min(rows, len(t_out) - 1)]:.6g} s"
    return X[:rows], nsw, 4 * nst, bool(ok), msg


def _run_ivp(plant, x0, inputs, t_out, changes, ivp_method, rtol, atol, t_final):
    from scipy.integrate import solve_ivp

    m = plant.model
    edges = np.concatenate([[0.0], changes, [t_final]])
    X = np.empty((len(t_out), x0.shape[0]))
    X[0] = x0
    row = 1
    x = np.array(x0, dtype=float, copy=True)
    nsw = 0
    nfev = 0

    def shadow_event(t, y):
        return y[0] * y[0] + y[1] * y[1] + y[2] * y[2] - 1.0

    shadow_event.terminal = True
    shadow_event.direction = 1.0

    for i in range(len(edges) - 1):
        a, b = float(edges[i]), float(edges[i + 1])
        us, Le, up, mt = inputs.at(0.5 * (a + b))

        def fun(t, y, us=us, Le=Le, up=up, mt=mt):
            return K.derivative(t, np.ascontiguousarray(y), us, up, Le, mt, m)

        while True:
            pending = t_out[row:]
            t_eval = pending[(pending > a) & (pending <= b)]
            if t_eval.shape[0] == 0 or t_eval[-1] != b:
                t_eval = np.append(t_eval, b)
            sol = solve_ivp(
                fun, (a, b), x, method=ivp_method, t_eval=t_eval, events=shadow_event, rtol=rtol, atol=atol
            )
            nfev += sol.nfev
            # a terminal event before the first of t_eval: SciPy returns sol.t as an empty list (and sol.y
            # as an empty list too), so their lengths, not their shapes
            for k in range(len(sol.t)):
                if row < len(t_out) and sol.t[k] == t_out[row]:
                    X[row] = sol.y[:, k]
                    row += 1
            if sol.status == 1:  # shadow event: switch at |sigma| = 1 and restart
                a = float(sol.t_events[0][0])
                x = np.array(sol.y_events[0][0], dtype=float)
                s2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2]
                x[0:3] = -x[0:3] / s2
                nsw += 1
                continue
            if sol.status < 0:
                return X[:row], nsw, nfev, False, f"solve_ivp failed on [{a:.6g}, {b:.6g}] s: {sol.message}"
            x = np.array(sol.y[:, -1], dtype=float)
            break
    return X[:row], nsw, nfev, True, ""


def integrate(
    plant: Plant,
    x0,
    inputs: InputSchedule,
    t_final: float,
    *,
    dt: float,
    dt_out: float,
    method: str = "rk4",
    ivp_method: str = "LSODA",
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> Trajectory:
    """Propagate ``plant`` from ``x0`` over ``[0, t_final]`` under ``inputs`` (module docstring).

    Parameters
    ----------
    plant : the plant (use :meth:`Plant.from_scenario` for a scenario's truth plant).
    x0 : initial state (``plant.layout``).
    inputs : piecewise-constant inputs; its last row is held to ``t_final``, rows after it are unused.
    t_final : end of the run, s (> 0).
    dt : RK4 step, s (upper bound on every step; ignored by ``solve_ivp``).
    dt_out : output period, s; ``t_final`` is always an output time.
    method : ``"rk4"`` or ``"solve_ivp"``.
    ivp_method : ``"LSODA"`` or ``"DOP853"`` (``solve_ivp`` only).
    rtol, atol : ``solve_ivp`` tolerances.
    """
    if method not in METHODS:
        raise ParameterError("method", f"unknown integrator {method!r} (rk4, solve_ivp)")
    if ivp_method not in IVP_METHODS:
        raise ParameterError("ivp_method", f"unknown solve_ivp method {ivp_method!r} (LSODA, DOP853)")
    for name, v in (("t_final", t_final), ("dt", dt), ("dt_out", dt_out), ("rtol", rtol), ("atol", atol)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ParameterError(name, f"must be a finite number > 0, got {v!r}")
    if method == "solve_ivp" and math.isfinite(plant.model.Omega_max):
        raise ParameterError("wheels.Omega_max", "a finite speed limit needs the rk4 integrator (it is decided per "
                             "RK4 step)")
    if method == "solve_ivp" and plant.layout.stribeck:
        raise ParameterError("wheels.friction", "Stribeck friction needs the rk4 integrator (each wheel's switch to "
                             "the Coulomb law is decided per RK4 stage, as Basilisk decides it)")
    if inputs.n_wheels != plant.n_wheels:
        raise ParameterError(
            "inputs.us", f"has {inputs.n_wheels} wheel columns, the plant has {plant.n_wheels} wheels"
        )
    if plant.model.mag_kind == 0 and np.any(inputs.mtb != 0.0):
        k = int(np.argmax(np.any(inputs.mtb != 0.0, axis=1)))
        raise ParameterError("inputs.mtb", f"row {k} (t = {float(inputs.t[k])!r} s) has a magnetorquer dipole but "
                             "environment.magnetic_field is \"none\": it would exert no torque")
    x0 = np.ascontiguousarray(x0, dtype=float)
    if x0.shape != (plant.layout.size,):
        raise ParameterError("x0", f"must have shape ({plant.layout.size},), got {x0.shape}")
    check_resources(plant, float(t_final), float(dt), float(dt_out))
    t_out = output_times(float(t_final), float(dt_out))
    changes = _zoh_changes(plant, inputs, float(t_final))
    w0 = time.perf_counter()
    if method == "rk4":
        X, nsw, nfev, ok, msg = _run_rk4(plant, x0, inputs, t_out, float(dt), changes)
        label = "rk4"
    else:
        X, nsw, nfev, ok, msg = _run_ivp(plant, x0, inputs, t_out, changes, ivp_method, rtol, atol, float(t_final))
        label = f"solve_ivp/{ivp_method}"
    wall = time.perf_counter() - w0
    if not ok:
        log.warning("%s", msg)
    log.info("%s: %.6g s propagated in %.3f s wall (%d rhs evaluations)", label, t_final, wall, nfev)
    return _trajectory(
        plant, t_out[: X.shape[0]], X, method=label, success=ok, message=msg, n_switches=int(nsw),
        nfev=int(nfev), wall_time=wall,
    )


def propagate(
    scenario,
    inputs: InputSchedule,
    *,
    dt: float | None = None,
    dt_out: float | None = None,
    t_final: float | None = None,
    method: str | None = None,
    ivp_method: str = "LSODA",
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> Trajectory:
    """Open-loop propagation of a scenario's truth plant (docs/model.md §2, §8, §16).

    The plant is :meth:`Plant.from_scenario`: truth inertia
    (``Scenario.truth_spacecraft()``, docs/model.md §2.7), the scenario's wheels and
    actuator model (``wheels.actuator``: ``ideal`` or ``dc_motor``), faults
    (docs/model.md §2.5), disturbance (docs/model.md §2.6, added to the inputs' ``L``) and environment (the
    inputs' ``mtb`` dipole adds to the residual dipole), the same plant ``simulate`` runs. The piezo strain-rate loop runs inside the plant
    only if ``scenario.controller.piezo`` is true, whatever ``controller.kind``
    (:func:`~flexsat.dynamics.plant.truth_piezo`); for pure torque comparisons set
    ``controller.piezo = false`` (or ``piezo.mode = "off"``). The initial state
    is ``scenario.initial``.

    Parameters
    ----------
    scenario : :class:`flexsat.params.Scenario`.
    inputs : :class:`InputSchedule`; the last row is held until the end.
    dt : RK4 step, default ``scenario.sim.dt``.
    dt_out : output period, default ``scenario.sim.dt_log``.
    t_final : end of the run, default ``scenario.sim.t_final``.
    method : ``"rk4"`` or ``"solve_ivp"``, default ``scenario.sim.integrator``.
    ivp_method, rtol, atol : see :func:`integrate`.
    """
    plant = Plant.from_scenario(scenario)
    x0 = plant.initial_state(scenario.initial)
    sim = scenario.sim
    return integrate(
        plant, x0, inputs,
        float(sim.t_final if t_final is None else t_final),
        dt=float(sim.dt if dt is None else dt),
        dt_out=float(sim.dt_log if dt_out is None else dt_out),
        method=sim.integrator if method is None else method,
        ivp_method=ivp_method, rtol=rtol, atol=atol,
    )
