"""The multi-rate closed loop (spec §0, §8) and its result object.

Rates, all from the scenario:

* the MPC runs every ``controller.t_s`` (inside the controller, counted in inner updates);
* FBL, ESO and allocation run every ``controller.dt_c`` (one :meth:`Controller.update` call);
* the truth plant is integrated by RK4 at ``sim.dt`` with the wheel commands held (ZOH)
  over each inner period.

The controller is built from the *nominal* parameters (``scenario.spacecraft``,
``scenario.wheels``, ``scenario.piezo``, ``scenario.controller``); the plant from
the truth model (``scenario.truth_spacecraft()``, faults, disturbance). The two
exchange only :class:`~flexsat.control.base.Measurement` and wheel torque
commands.

Performance: per inner period the Python side builds the measurement and calls
the controller; everything else (logging every signal of :class:`SimResult`
into one preallocated matrix whose columns are the table :data:`LOGGED_SIGNALS`
with offsets :class:`LogLayout`, the RK4 steps in place, the finiteness and
divergence checks and the next measurement) is one compiled call, :func:`loop_step`.
The plant equations and diagnostics are those of :mod:`flexsat.dynamics.model`
(the same kernels ``Plant.step`` and the ``Plant`` diagnostics run), so the
trajectory is bit-identical to the plain loop over ``Plant`` methods; what is
computed with other arithmetic there (``u_delivered`` as a BLAS product) agrees to
rounding (``tests/test_sim_reference.py``).
"""

from __future__ import annotations

import json
import logging
import time
from collections import namedtuple
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from flexsat import __version__, signals
from flexsat.attitude import mrp_principal_angle, mrp_to_euler321
from flexsat.blas import single_threaded_blas
from flexsat.dynamics.model import (
    N_DIAG_EXTRA,
    N_ENV,
    N_EXT,
    RK4_BUFFER_ROWS,
    derivative_into,
    diagnostics_into,
    disturbance_torque,
    environment_inputs_into,
    environment_into,
    motor_voltage,
    piezo_input,
    rk4_advance,
    speed_gate_into,
    wheel_speed,
)
from flexsat.dynamics.plant import Plant
from flexsat.params import Scenario

__all__ = ["SimResult", "simulate", "build_plant", "build_controller", "single_threaded_blas", "STATUSES",
           "DIVERGED_TURN_PER_STEP"]

log = logging.getLogger(__name__)

#: ``SimResult.status`` values and what they mean (``success`` is ``status == "ok"``).
STATUSES = {
    "ok": "the run reached t_final with a finite state",
    "nonfinite": "the plant state became non-finite; the run stopped and the log ends before it",
    "diverged": "the body rate exceeded DIVERGED_TURN_PER_STEP rad per RK4 step; the run stopped there",
}

#: A run has diverged when the hub turns more than this per RK4 step (``|omega| dt``, rad): the fixed
#: step no longer resolves the motion, so nothing after that point means anything.
DIVERGED_TURN_PER_STEP = 0.5

# status codes of loop_step (high 32 bits of its return value; the low bits count shadow switches)
_LOOP_OK, _LOOP_NONFINITE, _LOOP_DIVERGED = 0, 1, 2
_LOOP_STATUS = {_LOOP_NONFINITE: "nonfinite", _LOOP_DIVERGED: "diverged"}
_SWITCH_MASK = (1 << 32) - 1


def build_plant(scenario: Scenario) -> Plant:
    """The truth plant of a scenario: :meth:`flexsat.dynamics.plant.Plant.from_scenario` (the one builder).

    Truth inertia, faults, disturbance (spec §2.5 to §2.7); the piezo loop runs when
    ``controller.piezo`` is true (:func:`flexsat.dynamics.plant.truth_piezo`), the same plant
    ``propagate`` integrates.
    """
    return Plant.from_scenario(scenario)


def build_momentum_manager(scenario: Scenario):
    """The flight software's momentum-dumping law (:class:`flexsat.control.momentum.MomentumManager`,
    nominal data only), or ``None`` when ``momentum.enabled`` is false."""
    if not scenario.momentum.enabled:
        return None
    from flexsat.control.momentum import MomentumManager

    return MomentumManager.from_scenario(scenario)


def build_controller(scenario: Scenario):
    """The flight controller, from nominal parameters only; ``None`` for ``kind = "none"``."""
    kind = scenario.controller.kind
    if kind == "hybrid":
        from flexsat.control.hybrid import HybridController

        return HybridController.from_scenario(scenario)
    if kind == "baseline":
        from flexsat.control.baseline_smc import BaselineController

        return BaselineController.from_scenario(scenario)
    return None


@dataclass(repr=False)
class SimResult:
    """Time histories of one closed-loop run (logged every ``sim.dt_log``) and how the run ended.

    Arrays are indexed by log sample along axis 0; their names, units and columns are the table
    :data:`flexsat.signals.SIM_SIGNALS` (the plant block first, the same as ``propagate`` writes).
    Torques are body torques in N m unless named ``tau_`` (wheel axial, Basilisk sign).
    ``u_delivered`` is the torque the wheels actually exert on the body, ``-G tau_w``; ``u_c``
    the saturated command of the controller.

    Result contract: ``status`` is one of :data:`STATUSES` (``"ok"``, ``"nonfinite"``,
    ``"diverged"``), ``success`` is ``status == "ok"`` and ``message`` says what happened and when
    (empty when ``ok``). A run that did not succeed keeps the samples logged before it stopped: its
    output is *partial* (:attr:`partial`; ``result.json`` and the Parquet metadata say so),
    ``bad_signal`` names the first non-finite signal (a state column such as ``omega2``, or the
    controller's ``taucmd1``; the fastest state for ``diverged``) and ``t_stop`` is the time the
    run stopped.
    ``mpc`` holds one entry per MPC step (``t``, ``status`` as strings, ``iterations``,
    ``active_set_size``, ``branch`` 0/1/2, ``solve_time``, ``V``, ``lyapunov_active``); ``qps`` the
    QPs the MPC solved when ``simulate(..., record_qps=True)`` (``None`` otherwise; not saved).
    """

    scenario: Scenario
    t: np.ndarray
    sigma_BN: np.ndarray
    omega_BN_B: np.ndarray
    eta: np.ndarray
    eta_dot: np.ndarray
    h_w: np.ndarray
    i_a: np.ndarray
    ledger_N: np.ndarray
    Omega: np.ndarray
    H_N: np.ndarray
    H_norm: np.ndarray
    E_kin: np.ndarray
    E_pot: np.ndarray
    E_mag: np.ndarray
    voltage: np.ndarray
    P_elec: np.ndarray
    tau_cmd: np.ndarray
    tau_w: np.ndarray
    u_c: np.ndarray
    u_c_raw: np.ndarray
    u_delivered: np.ndarray
    u_p: np.ndarray
    v: np.ndarray
    v_eff: np.ndarray
    xi_hat: np.ndarray
    d: np.ndarray
    euler_deg: np.ndarray
    att_error_deg: np.ndarray
    mpc: dict = field(default_factory=dict)
    success: bool = True
    status: str = "ok"
    message: str = ""
    qps: list | None = None
    n_switches: int = 0
    wall_time: float = 0.0
    provenance: dict = field(default_factory=dict)
    bad_signal: str = ""
    t_stop: float = float("nan")
    T_env: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    T_mtb: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    B_B: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    m_mtb: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def partial(self) -> bool:
        """The log stops before ``sim.t_final``: the run did not succeed (``success`` false)."""
        return not self.success

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"unknown status {self.status!r} (one of {', '.join(STATUSES)})")
        self.success = self.status == "ok"

    def __repr__(self) -> str:
        n = int(np.shape(self.t)[0])
        t_end = f"{float(self.t[-1]):.6g} s" if n else "-"
        err = f"{float(self.att_error_deg[-1]):.3g} deg" if n else "-"
        name = getattr(self.scenario, "name", "?")
        return f"SimResult({name!r}, status={self.status!r}, t_final={t_end}, samples={n}, final_error={err})"

    # --------------------------------------------------------------- export
    def columns(self) -> dict[str, np.ndarray]:
        """Flat named columns of :data:`flexsat.signals.SIM_SIGNALS` (``t``, ``sigma1``, ..., ``att_error_deg``)."""
        return signals.columns(self, signals.SIM_SIGNALS)

    def units(self) -> dict[str, str]:
        """``column -> unit`` of :meth:`columns`."""
        return signals.units(signals.SIM_SIGNALS, self.columns())

    def to_pandas(self):
        """Time histories as a :class:`pandas.DataFrame` (one row per log sample; units in ``attrs["units"]``)."""
        cols = self.columns()
        return signals.to_pandas(cols, signals.units(signals.SIM_SIGNALS, cols))

    def to_csv(self, float_format: str = "%.17g") -> str:
        """CSV text of :meth:`columns` (header line, one row per sample)."""
        return signals.to_csv(self.columns(), float_format)

    def to_parquet(self, path) -> None:
        """Write :meth:`columns` to a Parquet file, each field's unit in its metadata (key ``unit``)."""
        cols = self.columns()
        signals.write_parquet(path, cols, signals.units(signals.SIM_SIGNALS, cols),
                              {"status": self.status, "message": self.message,
                               "partial": "true" if self.partial else "false"})

    def mpc_to_pandas(self):
        """Per-MPC-step records as a :class:`pandas.DataFrame`."""
        import pandas as pd

        return pd.DataFrame(self.mpc)

    def save(self, directory) -> Path:
        """Write ``trajectory.parquet`` (units in the field metadata), ``mpc.parquet`` and ``result.json``.

        ``result.json`` holds the provenance, the status, success and message, and the scenario.
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        from flexsat.config import dumps_scenario

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        self.to_parquet(d / "trajectory.parquet")
        pq.write_table(pa.table({k: np.asarray(v) for k, v in self.mpc.items()}), d / "mpc.parquet")
        meta = dict(self.provenance)
        meta.update(status=self.status, success=self.success, partial=self.partial, message=self.message)
        if not self.success:
            meta.update(bad_signal=self.bad_signal, t_stop=self.t_stop)
        meta.update(n_switches=self.n_switches, wall_time=self.wall_time, scenario_toml=dumps_scenario(self.scenario))
        (d / "result.json").write_text(json.dumps(meta, indent=2, default=float))
        return d

    @classmethod
    def load(cls, directory) -> "SimResult":
        """Read a result written by :meth:`save` (scenario from the JSON sidecar; ``qps`` is not saved)."""
        import pyarrow.parquet as pq

        from flexsat.config import loads_scenario

        d = Path(directory)
        meta = json.loads((d / "result.json").read_text())
        scn = loads_scenario(meta.pop("scenario_toml"), source=str(d / "result.json"))
        cols = pq.read_table(d / "trajectory.parquet").to_pydict()
        mpc = {k: np.asarray(v) for k, v in pq.read_table(d / "mpc.parquet").to_pydict().items()}
        if "status" in mpc:
            mpc["status"] = np.asarray(mpc["status"], dtype=str)
        arrays = signals.stack_columns(cols, signals.SIM_SIGNALS, len(cols["t"]))
        meta.pop("success", None)
        meta.pop("partial", None)
        return cls(
            bad_signal=str(meta.pop("bad_signal", "")), t_stop=float(meta.pop("t_stop", float("nan"))),
            scenario=scn, mpc=mpc, status=str(meta.pop("status", "ok")), message=str(meta.pop("message", "")),
            n_switches=int(meta.pop("n_switches", 0)), wall_time=float(meta.pop("wall_time", 0.0)), provenance=meta,
            **arrays,
        )


def _ratio(a: float, b: float, what: str) -> int:
    n = int(round(a / b))
    if n < 1 or abs(n * b - a) > 1e-9 * max(1.0, a):
        from flexsat.params import ParameterError

        raise ParameterError(what, f"{a} is not an integer multiple of {b}")
    return n


# ------------------------------------------------------------------------------------------------
# compiled per-sample work of the loop (one call per inner period)
# ------------------------------------------------------------------------------------------------

_JIT = dict(cache=True, error_model="numpy")

#: The signals the compiled loop logs (all of :data:`flexsat.signals.SIM_SIGNALS` but the Euler
#: angles and the attitude error, computed from ``sigma_BN`` afterwards), in the column order of
#: the log matrix.
LOGGED_SIGNALS = tuple(sg for sg in signals.SIM_SIGNALS if sg.name not in ("euler_deg", "att_error_deg"))
_LOGGED_NAMES = tuple(sg.name for sg in LOGGED_SIGNALS)

#: Column offset of each logged signal in a row of the log matrix (a numba-compatible NamedTuple;
#: built by :func:`log_layout`), plus ``width``, the row width.
LogLayout = namedtuple("LogLayout", _LOGGED_NAMES + ("width",))

# the kernel copies the state into the row in one block and lets diagnostics_into write its block
_STATE_BLOCK = ("sigma_BN", "omega_BN_B", "eta", "eta_dot", "h_w", "i_a", "ledger_N")  # the order of x
_DIAG_BLOCK = ("Omega", "H_N", "H_norm", "E_kin", "E_pot", "E_mag")  # the order of diagnostics_into
for _blk in (_STATE_BLOCK, _DIAG_BLOCK):
    _i = _LOGGED_NAMES.index(_blk[0])
    assert _LOGGED_NAMES[_i:_i + len(_blk)] == _blk, "signals table and the compiled log disagree"


def log_layout(n_modes: int, n_wheels: int, dc_motor: bool) -> LogLayout:
    """Offsets of :data:`LOGGED_SIGNALS` in a log row (widths from :func:`flexsat.signals.width`)."""
    off, o = [], 0
    for sg in LOGGED_SIGNALS:
        off.append(o)
        o += signals.width(sg, n_modes, n_wheels, dc_motor)
    return LogLayout(*off, o)


@njit(**_JIT)
def log_sample(t, x, tau, mtb, u_c, u_c_raw, v, v_eff, xi_hat, m, lay, row, xd):
    """Write the logged signals of one sample into ``row`` (offsets ``lay``, a :class:`LogLayout`).

    At time ``t``, state ``x`` and held wheel command ``tau``: the state, the plant diagnostics
    (:func:`~flexsat.dynamics.model.diagnostics_into`: wheel speeds, ``H_N``, ``|H_N|``, energies),
    the current-loop voltage (:func:`~flexsat.dynamics.model.motor_voltage`) and the electrical
    power ``sum_i e_i i_i`` (dc_motor, spec §2.3), the net wheel torque
    ``tau_w = h_w_dot`` (:func:`~flexsat.dynamics.model.derivative_into`, written into the scratch
    ``xd``), the body torque ``u_delivered = -G tau_w``, the piezo input ``u_p`` (spec §2.4),
    ``d(t)`` (spec §2.6), the environment torques and field (:func:`~flexsat.dynamics.model.environment_into`)
    with the magnetorquer dipole ``mtb`` (in B), and the controller signals passed in. ``tau_w`` is
    that of the speed-gated command (:func:`~flexsat.dynamics.model.speed_gate_into`) when ``Omega_max`` is finite.
    """
    nm = m.delta.shape[0]
    nw = m.G.shape[1]
    n = x.shape[0]
    o_h = 6 + 2 * nm
    zero3 = np.zeros(3)
    # the calls that take the model first, in one block (its reference counts then cancel)
    diagnostics_into(x, m, row[lay.Omega:lay.Omega + nw + N_DIAG_EXTRA])
    taug = tau
    if m.Omega_max < np.inf:
        taug = np.empty(nw)
        speed_gate_into(x, tau, m, taug)
    ext = np.empty(N_EXT)
    environment_inputs_into(t, mtb, m, ext)
    derivative_into(t, x, taug, zero3, zero3, ext, m, xd)
    env = np.empty(N_ENV)
    environment_into(t, x, mtb, m, env)
    up = piezo_input(x[6 + nm:o_h], zero3, m.K_p, m.up_max)
    d = disturbance_torque(t, m)
    G = m.G
    if m.dc_motor:
        Om = wheel_speed(x[3:6], x[o_h:o_h + nw], G, m.I_w)
        e = motor_voltage(Om, x[o_h + nw:o_h + 2 * nw], tau, m)
        oe = lay.voltage
        P = 0.0
        for j in range(nw):
            row[oe + j] = e[j]
            P += e[j] * x[o_h + nw + j]  # electrical power sum_i e_i i_i
        row[lay.P_elec] = P
    else:
        row[lay.P_elec] = 0.0
    row[lay.t] = t
    o = lay.sigma_BN  # sigma | omega | eta | eta_dot | h_w | i_a | ledger: the order of x
    for i in range(n):
        row[o + i] = x[i]
    oc = lay.tau_cmd
    ow = lay.tau_w
    for j in range(nw):
        row[oc + j] = tau[j]
        row[ow + j] = xd[o_h + j]
    for i in range(3):
        acc = 0.0
        for j in range(nw):
            acc += -G[i, j] * xd[o_h + j]
        row[lay.u_delivered + i] = acc
        row[lay.u_p + i] = up[i]
        row[lay.d + i] = d[i]
        row[lay.u_c + i] = u_c[i]
        row[lay.u_c_raw + i] = u_c_raw[i]
        row[lay.v + i] = v[i]
        row[lay.v_eff + i] = v_eff[i]
        row[lay.xi_hat + i] = xi_hat[i]
        row[lay.T_env + i] = env[i]
        row[lay.T_mtb + i] = env[3 + i]
        row[lay.B_B + i] = env[6 + i]
        row[lay.m_mtb + i] = mtb[i]


@njit(**_JIT)
def loop_step(t, x, tau, mtb, u_c, u_c_raw, v, v_eff, xi_hat, log_row, n_sub, dt, m, lay, R, buf, y):
    """One inner period of the closed loop after the controller update, in one compiled call.

    1. if ``log_row >= 0``: log the sample ``(t, x, tau)`` and the controller signals
       ``u_c, u_c_raw, v, v_eff, xi_hat`` into ``R[log_row]`` (:func:`log_sample`);
    2. if ``n_sub > 0``: ``n_sub`` RK4 steps of ``dt`` in place on ``x`` with ``tau`` and the
       magnetorquer dipole ``mtb`` (in B) held (:func:`~flexsat.dynamics.model.rk4_advance`; zero
       external piezo input and user torque);
    3. write the measurement of the (new) state into ``y``, ``[sigma | omega | eta | eta_dot | h_w | Omega]``.

    Returns ``n_sw + (status << 32)``: ``n_sw`` shadow-set switches of the RK4 steps and the status
    of the new state, 0 finite, 1 non-finite, 2 diverged (``|omega| dt > DIVERGED_TURN_PER_STEP``)
    (an integer: returning a tuple would cost a boxing per call). ``buf`` is the RK4 scratch
    (``RK4_BUFFER_ROWS`` rows); its first row doubles as the scratch of :func:`log_sample`.
    """
    G = m.G
    nm = m.delta.shape[0]
    nw = G.shape[1]
    n = x.shape[0]
    if log_row >= 0:
        log_sample(t, x, tau, mtb, u_c, u_c_raw, v, v_eff, xi_hat, m, lay, R[log_row], buf[0])
    nsw = 0
    if n_sub > 0:
        zero3 = np.zeros(3)
        nsw = rk4_advance(t, x, dt, n_sub, tau, zero3, zero3, mtb, m, buf)
    status = 0
    for i in range(n):
        if not np.isfinite(x[i]):
            status = 1
    if status == 0:
        ww = x[3] * x[3] + x[4] * x[4] + x[5] * x[5]
        if ww * dt * dt > DIVERGED_TURN_PER_STEP * DIVERGED_TURN_PER_STEP:
            status = 2
    o_h = 6 + 2 * nm
    for i in range(o_h + nw):
        y[i] = x[i]
    Om = wheel_speed(x[3:6], x[o_h:o_h + nw], G, m.I_w)
    for j in range(nw):
        y[o_h + nw + j] = Om[j]
    return nsw + (status << 32)


@njit(**_JIT)
def attitude_columns(sigma):
    """3-2-1 Euler angles and principal angle (radians) of each row of ``sigma`` (``(n, 3)``, ``(n,)``)."""
    n = sigma.shape[0]
    euler = np.empty((n, 3))
    err = np.empty(n)
    for k in range(n):
        e = mrp_to_euler321(sigma[k])
        euler[k, 0] = e[0]
        euler[k, 1] = e[1]
        euler[k, 2] = e[2]
        err[k] = mrp_principal_angle(sigma[k])
    return euler, err


_object_new = object.__new__


def _entry_point(dispatcher, args):
    """The compiled entry of ``dispatcher`` for the types of ``args`` (the dispatcher itself if none).

    Calling the entry directly skips the dispatcher's per-call type resolution, which for the named
    tuples :class:`~flexsat.dynamics.model.PlantModel` and :class:`LogLayout` has no fast path
    (about 17 us of 25 per inner period). The caller guarantees the argument types do not change
    between calls (``simulate`` passes its own buffers and checked float64 vectors).
    """
    sig = tuple(dispatcher.typeof_pyval(a) for a in args)
    cres = dispatcher.overloads.get(sig)
    return cres.entry_point if cres is not None else dispatcher


def _first_bad_signal(code: int, x: np.ndarray, tau: np.ndarray, layout) -> str:
    """The column name of the signal that stopped a run: for a non-finite state the first non-finite
    wheel command of the controller (``taucmd1``, ...) if any, else the first non-finite state column;
    for a diverged run the largest body-rate component."""
    names = layout.names()
    if code == _LOOP_NONFINITE:
        bad_tau = np.flatnonzero(~np.isfinite(np.asarray(tau, dtype=float)))
        if bad_tau.size:
            return f"taucmd{int(bad_tau[0]) + 1} (the controller's wheel command)"
        bad = np.flatnonzero(~np.isfinite(x))
        return names[int(bad[0])] if bad.size else "?"
    om = layout.omega
    return names[om.start + int(np.argmax(np.abs(x[om])))]


def _is_vec(a, n: int) -> bool:
    return isinstance(a, np.ndarray) and a.dtype == np.float64 and a.shape == (n,) and a.flags.c_contiguous


def _as_vec3(a) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    if a.shape != (3,):
        raise ValueError(f"controller signals u_c, u_c_raw, v, v_eff, xi_hat must have shape (3,), got {a.shape}")
    return a


def simulate(scenario: Scenario, *, controller=None, record_qps: bool = False) -> SimResult:
    """Run the closed loop of ``scenario`` and return a :class:`SimResult`.

    Parameters
    ----------
    scenario : the complete case; validated by the caller (``flexsat.config.validate_scenario``).
    controller : an object with the :class:`flexsat.control.base.Controller` interface; default
        :func:`build_controller` (nominal parameters only).
    record_qps : keep the QPs the MPC solved (controller permitting) for cross-checks.

    Notes
    -----
    Per inner period ``k`` (``t = k dt_c``): the controller gets the measurement of ``x_k``
    (``switched`` if the previous period switched the MRP set) and returns ``tau_cmd``; the sample
    ``k`` is logged if ``k`` is a multiple of ``dt_log / dt_c``; then the plant advances ``dt_c / dt``
    RK4 steps with ``tau_cmd`` held (spec §8). A non-finite or diverged state stops the run: the
    log keeps the samples before it and ``status`` / ``message`` say why (:data:`STATUSES`). The logging, the RK4 steps and the next measurement are one compiled call
    (:func:`loop_step`) writing into one preallocated log matrix; the Python side only builds the
    :class:`~flexsat.control.base.Measurement` and calls the controller.
    """
    t_wall0 = time.perf_counter()
    # the whole run, set-up and loop, with one BLAS thread: a result never depends on the caller's pool
    with single_threaded_blas():
        plant = build_plant(scenario)
        if controller is None:
            controller = build_controller(scenario)
            if controller is not None and record_qps and hasattr(controller, "record_qps"):
                controller.record_qps = True
        return _run(scenario, plant, controller, t_wall0)


def _run(scenario: Scenario, plant: Plant, controller, t_wall0: float) -> SimResult:
    """The closed loop of :func:`simulate` (inside its BLAS context)."""
    from flexsat.control.base import Measurement

    L = plant.layout
    cfg, simc = scenario.controller, scenario.sim
    dt_c = cfg.dt_c
    n_sub = _ratio(dt_c, simc.dt, "sim.dt")
    n_inner = int(round(simc.t_final / dt_c))
    log_every = _ratio(simc.dt_log, dt_c, "sim.dt_log") if simc.dt_log > dt_c else 1
    n_log = n_inner // log_every + 1
    nw, nm = L.n_wheels, L.n_modes
    lay = log_layout(nm, nw, L.dc_motor)
    R = np.zeros((n_log, lay.width))
    m, buf = plant.model, np.empty((RK4_BUFFER_ROWS, L.size))
    dt = float(simc.dt)
    mpc_rows: list = []

    x = np.ascontiguousarray(plant.initial_state(scenario.initial), dtype=float)
    # measurement slices of the vector that loop_step fills
    s_sig, s_om, s_eta, s_psi, s_hw = L.sigma, L.omega, L.eta, L.eta_dot, L.h_w
    s_Om = slice(L.h_w.stop, L.h_w.stop + nw)

    tau = np.zeros(nw)
    zero3 = np.zeros(3)
    ctl = (zero3, zero3, zero3, zero3, zero3)  # u_c, u_c_raw, v, v_eff, xi_hat
    n_y = L.h_w.stop + nw
    y = np.empty(n_y)
    mtb = np.zeros(3)  # magnetorquer dipole in B, held between momentum-management updates
    manager = build_momentum_manager(scenario)
    mm_every = _ratio(scenario.momentum.dt, dt_c, "momentum.dt") if manager is not None else 0
    loop_step(0.0, x, tau, mtb, *ctl, -1, 0, dt, m, lay, R, buf, y)
    step = _entry_point(loop_step, (0.0, x, tau, mtb, *ctl, -1, 0, dt, m, lay, R, buf, y))
    if controller is not None:
        controller.reset(0.0, Measurement(sigma_BN=y[s_sig], omega_BN_B=y[s_om], eta=y[s_eta], eta_dot=y[s_psi],
                                          h_w=y[s_hw], Omega=y[s_Om], switched=False))
        update = controller.update
    asarray = np.ascontiguousarray
    empty = np.empty
    new = _object_new
    convert = None  # decided on the first output: pass its arrays as they are, or convert them every period
    j = 0
    n_switches = 0
    switched = False
    status, message, bad_signal, t_stop = "ok", "", "", float("nan")
    for k in range(n_inner + 1):
        t = k * dt_c
        if controller is not None:
            # Measurement(...) with fresh arrays (views of this period's y), without the frozen __init__
            meas = new(Measurement)
            meas.__dict__.update(sigma_BN=y[s_sig], omega_BN_B=y[s_om], eta=y[s_eta], eta_dot=y[s_psi],
                                 h_w=y[s_hw], Omega=y[s_Om], switched=switched)
            out = update(t, meas)
            if out.mpc is not None:
                mpc_rows.append(out.mpc)
            tau = out.tau_cmd
            ctl = (out.u_c, out.u_c_raw, out.v, out.v_eff, out.xi_hat)
            if convert is None:
                convert = not (_is_vec(tau, nw) and all(_is_vec(a, 3) for a in ctl))
            if convert:
                tau = asarray(tau, dtype=float)
                if tau.shape != (nw,):
                    raise ValueError(f"tau_cmd must have shape ({nw},), got {tau.shape}")
                ctl = tuple(_as_vec3(a) for a in ctl)
        if manager is not None and k % mm_every == 0:
            mtb = manager.update(t, y[s_sig], y[s_Om])
        row = -1
        if k % log_every == 0:
            row = j
            j += 1
        last = k == n_inner
        y = empty(n_y)  # fresh: the controller may keep the arrays of its measurements
        nsw = step(t, x, tau, mtb, *ctl, row, 0 if last else n_sub, dt, m, lay, R, buf, y)
        if last:
            break
        if nsw > _SWITCH_MASK:
            code, nsw = nsw >> 32, nsw & _SWITCH_MASK
            n_switches += nsw
            status = _LOOP_STATUS[code]
            t_stop = t + dt_c
            bad_signal = _first_bad_signal(code, x, tau, L)
            what = f"became non-finite (first: {bad_signal})" if code == _LOOP_NONFINITE else (
                f"diverged (|omega| dt > {DIVERGED_TURN_PER_STEP} rad per RK4 step; fastest: {bad_signal})")
            t_log = (j - 1) * log_every * dt_c
            message = (f"the plant state {what} at t = {t_stop:.6g} s; the log stops at t = {t_log:.6g} s "
                       "(partial output)")
            log.warning("%s: %s", scenario.name, message)
            break
        switched = nsw > 0
        n_switches += nsw
    R = R[:j]
    rec = {}
    for sg, o in zip(LOGGED_SIGNALS, lay):
        w = signals.width(sg, nm, nw, L.dc_motor)
        rec[sg.name] = R[:, o].copy() if sg.width == "1" else np.ascontiguousarray(R[:, o:o + w])

    sig = rec["sigma_BN"]
    if len(sig):
        e_rad, err_rad = attitude_columns(sig)
        euler, err = np.rad2deg(e_rad), np.rad2deg(err_rad)
    else:
        euler, err = np.zeros((0, 3)), np.zeros(0)
    mpc = _mpc_columns(mpc_rows)
    qps = getattr(controller, "recorded_qps", None) if controller is not None else None
    res = SimResult(
        scenario=scenario, euler_deg=euler, att_error_deg=err, mpc=mpc, status=status, message=message,
        qps=list(qps) if qps is not None else None, n_switches=n_switches,
        wall_time=time.perf_counter() - t_wall0, bad_signal=bad_signal, t_stop=t_stop,
        provenance=dict(flexsat_version=__version__, scenario_name=scenario.name, created_unix=time.time()),
        **rec,
    )
    log.info("simulated %s: %.1f s in %.2f s wall (%s)", scenario.name, simc.t_final, res.wall_time, status)
    return res


#: Columns of :attr:`SimResult.mpc` (one entry per MPC step; ``status`` holds the solver's status strings).
MPC_COLUMNS = ("t", "status", "iterations", "active_set_size", "branch", "solve_time", "V", "lyapunov_active")


def _mpc_columns(rows) -> dict:
    if not rows:
        out = {k: np.zeros(0) for k in MPC_COLUMNS}
        out["status"] = np.zeros(0, dtype=str)
        return out
    return dict(
        t=np.array([r.t for r in rows], float),
        status=np.array([str(r.status) for r in rows], dtype=str),
        iterations=np.array([r.iterations for r in rows], np.int64),
        active_set_size=np.array([r.active_set_size for r in rows], np.int64),
        branch=np.array([r.branch for r in rows], np.int64),
        solve_time=np.array([r.solve_time for r in rows], float),
        V=np.array([r.V for r in rows], float),
        lyapunov_active=np.array([bool(r.lyapunov_active) for r in rows], bool),
    )
