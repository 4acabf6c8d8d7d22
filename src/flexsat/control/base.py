"""The controller contract: measurements in, commands out (docs/model.md §0, §10).

Every flexsat controller (:class:`~flexsat.control.hybrid.HybridController`,
:class:`~flexsat.control.baseline_smc.BaselineController`, ...) satisfies the
:class:`Controller` protocol. The closed-loop simulator and a controller
exchange only the two frozen records below: the controller keeps its own
*nominal* copy of the spacecraft parameters and never sees the truth plant,
its faults, its disturbance or its inertia uncertainty (Basilisk-style
separation of plant and flight software, docs/model.md).

Sign convention (Basilisk, docs/model.md §16): a positive wheel motor torque spins the
wheel up and pushes the hub by ``-tau g``; the body torque of the controller is
``u_c`` and the wheel commands are ``tau_cmd = -G^+ u_c``
(:mod:`flexsat.control.allocation`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numba
import numpy as np
from numba import njit

from flexsat.jit import HELPER

__all__ = ["Measurement", "MPCRecord", "ControlOutput", "Controller", "make_control_output", "make_mpc_record",
           "measurement_arrays", "tracking_arrays", "pack_output", "split_output", "resolve_kernel", "ResolvedKernels"]


@dataclass(frozen=True)
class Measurement:
    """Full-state measurement handed to a controller at every inner update (docs/model.md §0).

    Attributes
    ----------
    sigma_BN : (3,) MRP of B relative to N, ``|sigma| <= 1`` (after the plant's shadow switch).
    omega_BN_B : (3,) body rate, rad/s.
    eta : (N,) modal coordinates, kg^1/2 m.
    eta_dot : (N,) modal velocities, kg^1/2 m/s.
    h_w : (n,) *absolute* axial wheel momenta ``I_w,i (g_i . omega + Omega_i)``, N m s.
    Omega : (n,) wheel speeds relative to the hub, rad/s.
    switched : the MRP set of the regulated error ``sigma_BR`` switched since the previous update
        (with a zero reference: the plant's shadow switch of ``sigma_BN``, docs/model.md §2.1;
        :func:`flexsat.guidance.tracking.mrp_set_switched`).
    sigma_RN : (3,) reference attitude, MRP of R relative to N (default 0).
    omega_RN_N : (3,) reference rate in N, rad/s (default 0).
    sigma_BR : (3,) tracking error ``sigma_BN (-) sigma_RN``, ``|sigma_BR| <= 1`` (default ``sigma_BN``).
    omega_BR_B : (3,) rate error ``omega_BN_B - omega_RN_B``, rad/s (default ``omega_BN_B``).
    omega_RN_B : (3,) reference rate in B, ``C_BN omega_RN_N``, rad/s (default 0).
    domega_RN_B : (3,) reference acceleration in B, ``C_BN domega_RN_N``, rad/s^2 (default 0).

    Tracking protocol (docs/guidance.md): a controller regulates ``sigma_BR`` and ``omega_BR_B`` to
    zero and uses ``omega_RN_B``, ``domega_RN_B`` as the reference's feed-forward; the error's
    kinematics are ``sigma_BR_dot = G(sigma_BR) omega_BR_B`` and
    ``d/dt_B omega_BR_B = omega_BN_dot - domega_RN_B + omega_BN_B x omega_RN_B``
    (:mod:`flexsat.guidance.tracking`). The defaults are regulation (``sigma_RN = 0``): then the
    error is the attitude itself, as for every controller before tracking existed. The reference is
    sampled from nominal data only (``flexsat.guidance.build_reference``); it tells the controller
    nothing about the truth plant.
    """

    sigma_BN: np.ndarray
    omega_BN_B: np.ndarray
    eta: np.ndarray
    eta_dot: np.ndarray
    h_w: np.ndarray
    Omega: np.ndarray
    switched: bool = False
    sigma_RN: np.ndarray | None = None
    omega_RN_N: np.ndarray | None = None
    sigma_BR: np.ndarray | None = None
    omega_BR_B: np.ndarray | None = None
    omega_RN_B: np.ndarray | None = None
    domega_RN_B: np.ndarray | None = None

    def __post_init__(self):
        # regulation defaults: the error is the attitude itself, the reference at rest at N
        put = object.__setattr__
        for name in ("sigma_RN", "omega_RN_N", "omega_RN_B", "domega_RN_B"):
            if getattr(self, name) is None:
                put(self, name, np.zeros(3))
        if self.sigma_BR is None:
            put(self, "sigma_BR", self.sigma_BN)
        if self.omega_BR_B is None:
            put(self, "omega_BR_B", self.omega_BN_B)


@dataclass(frozen=True)
class MPCRecord:
    """What one outer (MPC) step did (docs/model.md §4.6: log the branch taken).

    Attributes
    ----------
    t : time of the step, s.
    status : status of the last QP solved in the step (``"optimal"``, ``"infeasible"``,
        ``"max_iterations"``); ``"skipped"`` when no QP was attempted.
    iterations : solver iterations, summed over the fallback tries.
    active_set_size : number of active rows at the applied solution (0 on branch 2).
    branch : 0 = full QP, 1 = the i = 0 rate rows dropped, 2 = bounded fallback ``v_aux,sat``.
    solve_time : wall time spent in the QP solver(s), s: the solver kernel's calls only when the step runs compiled
        (``CLOCK_MONOTONIC``, :mod:`flexsat.qp.timing`), the solver's Python call otherwise (``time.perf_counter``).
    V : Lyapunov function ``z^T P_L z`` at the step (docs/model.md §4.5); for the baseline see its docstring.
    lyapunov_active : the Lyapunov row holds with equality (slack <= tolerance) at the applied move.
    v : (3,) virtual input applied until the next step.
    z : (6,) error state ``[e; e_dot]`` at the step.
    """

    t: float
    status: str
    iterations: int
    active_set_size: int
    branch: int
    solve_time: float
    V: float
    lyapunov_active: bool
    v: np.ndarray
    z: np.ndarray


@dataclass(frozen=True)
class ControlOutput:
    """Commands and internal signals of one inner update.

    Only ``tau_cmd`` is required; every other field is optional (``None``: not computed by this
    controller) and :func:`flexsat.sim.simulate` logs in its place (docs/controllers.md):

    * ``u_c``: ``-G_nom tau_cmd`` with the *nominal* spin axes ``G_nom = scenario.wheels.axes`` (the
      controller's own model; the torque the truth wheels deliver is logged as ``u_delivered``);
    * ``u_c_raw``: ``u_c`` (no saturation stage);
    * ``v``, ``v_eff``, ``xi_hat``: NaN (the feedback-linearisation signals do not apply);
    * ``u_p``, ``mpc``: not logged from here (the plant logs the piezo input it applies).

    Attributes
    ----------
    tau_cmd : (n,) wheel motor torque commands (Basilisk sign: + spins the wheel up), N m.
    u_c : (3,) saturated body torque command ``-G tau_cmd``, N m.
    u_c_raw : (3,) body torque before saturation, N m.
    v : (3,) virtual input held from the last MPC step (before the ESO correction).
    v_eff : (3,) realised virtual input ``E + D u_c`` (docs/model.md §3.3; what the ESO is fed).
    xi_hat : (3,) disturbance estimate subtracted in the FBL law (zero when the ESO is off).
    u_p : (3,) piezo inputs the controller assumes in ``N(x)`` (docs/model.md §2.4).
    mpc : the record of the MPC step run at this update, ``None`` between MPC samples.
    """

    tau_cmd: np.ndarray
    u_c: np.ndarray | None = None
    u_c_raw: np.ndarray | None = None
    v: np.ndarray | None = None
    v_eff: np.ndarray | None = None
    xi_hat: np.ndarray | None = None
    u_p: np.ndarray | None = None
    mpc: MPCRecord | None = None


_object_new = object.__new__


def make_control_output(tau_cmd, u_c=None, u_c_raw=None, v=None, v_eff=None, xi_hat=None, u_p=None,
                        mpc=None) -> ControlOutput:
    """A :class:`ControlOutput` equal to ``ControlOutput(...)``, built without the frozen ``__init__``.

    The inner loop runs 10^4 times per simulated 100 s; the frozen-dataclass
    ``__init__`` (one ``object.__setattr__`` per field) costs about 1 us of the
    few-microsecond budget. The fields are the same; the arrays are not copied.
    """
    o = _object_new(ControlOutput)
    o.__dict__.update(tau_cmd=tau_cmd, u_c=u_c, u_c_raw=u_c_raw, v=v, v_eff=v_eff, xi_hat=xi_hat, u_p=u_p, mpc=mpc)
    return o


@njit(**HELPER)  # called from kernels only
def pack_output(tau, u_c, u_c_raw, v, v_eff, xi_hat, u_p):
    """One fresh array ``[tau_cmd (n) | u_c | u_c_raw | v | v_eff | xi_hat | u_p]`` (inside a kernel)."""
    nw = tau.shape[0]
    out = np.empty(nw + 18)
    for j in range(nw):
        out[j] = tau[j]
    for k in range(3):
        out[nw + k] = u_c[k]
        out[nw + 3 + k] = u_c_raw[k]
        out[nw + 6 + k] = v[k]
        out[nw + 9 + k] = v_eff[k]
        out[nw + 12 + k] = xi_hat[k]
        out[nw + 15 + k] = u_p[k]
    return out


def split_output(out: np.ndarray, nw: int, mpc=None) -> ControlOutput:
    """The :class:`ControlOutput` of an array of :func:`pack_output` (fields are views of ``out``)."""
    return make_control_output(out[0:nw], out[nw:nw + 3], out[nw + 3:nw + 6], out[nw + 6:nw + 9],
                               out[nw + 9:nw + 12], out[nw + 12:nw + 15], out[nw + 15:nw + 18], mpc)


def make_mpc_record(t, status, iterations, active_set_size, branch, solve_time, V, lyapunov_active, v, z) -> MPCRecord:
    """An :class:`MPCRecord` equal to ``MPCRecord(...)``, built without the frozen ``__init__`` (hot path)."""
    o = _object_new(MPCRecord)
    o.__dict__.update(t=t, status=status, iterations=iterations, active_set_size=active_set_size, branch=branch,
                      solve_time=solve_time, V=V, lyapunov_active=lyapunov_active, v=v, z=z)
    return o


#: Key of a :class:`Measurement`'s ``__dict__`` (not a field) set by the closed loop
#: (:func:`flexsat.sim.simulate`) on the measurements it builds: their arrays are already C-contiguous float64
#: of the documented shapes, so :func:`measurement_arrays` and :func:`tracking_arrays` return them unconverted
#: (about 2 us per update). ``Measurement(...)`` and ``dataclasses.replace`` never set it.
CHECKED_ARRAYS = "_arrays_checked"


def measurement_arrays(meas: Measurement) -> tuple:
    """``(sigma_BN, omega_BN_B, eta, eta_dot, h_w)`` as C-contiguous 1-D float64 arrays (the types the
    controllers' kernels are resolved for, :func:`resolve_kernel`); other shapes raise ``ValueError``."""
    d = meas.__dict__
    if CHECKED_ARRAYS in d:
        return (d["sigma_BN"], d["omega_BN_B"], d["eta"], d["eta_dot"], d["h_w"])
    out = (np.ascontiguousarray(meas.sigma_BN, dtype=float), np.ascontiguousarray(meas.omega_BN_B, dtype=float),
           np.ascontiguousarray(meas.eta, dtype=float), np.ascontiguousarray(meas.eta_dot, dtype=float),
           np.ascontiguousarray(meas.h_w, dtype=float))
    if out[0].shape != (3,) or out[1].shape != (3,) or out[2].ndim != 1 or out[3].ndim != 1 or out[4].ndim != 1:
        raise ValueError("Measurement: sigma_BN and omega_BN_B must have shape (3,), eta, eta_dot and h_w be 1-D")
    return out


def tracking_arrays(meas: Measurement) -> tuple:
    """``(sigma_BR, omega_BN_B, eta, eta_dot, h_w, omega_RN_B, domega_RN_B)`` as C-contiguous 1-D
    float64 arrays: the error system a tracking controller's kernels take (the body rate itself, for
    the nominal dynamics, and the reference feed-forward; :class:`Measurement`). With the regulation
    defaults the first five are :func:`measurement_arrays`. Other shapes raise ``ValueError``."""
    d = meas.__dict__
    if CHECKED_ARRAYS in d:
        return (d["sigma_BR"], d["omega_BN_B"], d["eta"], d["eta_dot"], d["h_w"], d["omega_RN_B"], d["domega_RN_B"])
    base = measurement_arrays(meas)
    sig = np.ascontiguousarray(meas.sigma_BR, dtype=float)
    w = np.ascontiguousarray(meas.omega_RN_B, dtype=float)
    dw = np.ascontiguousarray(meas.domega_RN_B, dtype=float)
    if sig.shape != (3,) or w.shape != (3,) or dw.shape != (3,):
        raise ValueError("Measurement: sigma_BR, omega_RN_B and domega_RN_B must have shape (3,)")
    return (sig, base[1], base[2], base[3], base[4], w, dw)


def resolve_kernel(dispatcher, *args):
    """The entry point of a numba ``dispatcher`` for the numba types of ``args``, compiled now (or
    loaded from the cache).

    Calling the entry point skips numba's per-call type resolution, which types every field of a
    NamedTuple argument on every call (about 1 us per NamedTuple: the named structures of the
    controllers would otherwise double the cost of the 100 Hz inner update). The caller must pass
    arguments of exactly these types on every call: the entry point does not check dtype, rank or
    layout. The controllers pass only their own structures and the arrays of
    :func:`measurement_arrays`.
    """
    return dispatcher.compile(tuple(numba.typeof(a) for a in args))


class ResolvedKernels:
    """Mixin for objects that keep :func:`resolve_kernel` entry points in attributes named ``_k_*``.

    Entry points do not pickle: they are dropped from the pickled state and resolved again by the
    subclass's ``_resolve_kernels()`` (which it also calls at the end of its set-up).
    """

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_k_")}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._resolve_kernels()


@runtime_checkable
class Controller(Protocol):
    """A discrete-time attitude controller (docs/model.md §0).

    Contract
    --------
    * ``reset(t0, meas)`` initialises every internal state (ESO, MPC memory,
      counters) from the first measurement; it must be called before ``update``.
    * ``update(t, meas)`` is called every inner period ``dt_c`` and returns the
      commands to hold until the next call. A controller with an outer loop runs
      it every ``t_s / dt_c`` calls, counted with an integer counter starting
      with the first call after ``reset`` (never a float modulo on ``t``).
    * A controller sees only nominal parameters (the scenario's ``spacecraft``,
      ``wheels``, ``piezo`` and its own configuration), never the truth plant.
    * ``update`` returns a :class:`ControlOutput`; only ``tau_cmd`` is required.

    A user controller (``controller.kind = "python"``, :mod:`flexsat.control.plugin`) follows the
    same contract; docs/controllers.md has a worked example.
    """

    def reset(self, t0: float, meas: Measurement) -> None: ...

    def update(self, t: float, meas: Measurement) -> ControlOutput: ...
