"""The multi-rate closed loop (docs/model.md §0, §8) and its result object.

Rates, all from the scenario:

* the MPC runs every ``controller.t_s`` (inside the controller, counted in inner updates);
* FBL, ESO and allocation run every ``controller.dt_c`` (one :meth:`Controller.update` call);
* the truth plant is integrated by RK4 at ``sim.dt`` with the wheel commands held (ZOH)
  over each inner period.

Guidance (docs/guidance.md): the reference of the scenario's ``[reference]`` section
(``flexsat.guidance.build_reference``, nominal data only) is sampled once per run on the update grid;
each measurement carries it and the tracking error ``sigma_BR``, ``omega_BR_B``
(:mod:`flexsat.guidance.tracking`), computed on the flight-software side inside the compiled step.
Kind ``regulate`` (the default) skips that work: the error is the attitude itself.

The controller is built from the *nominal* parameters (``scenario.spacecraft``,
``scenario.wheels``, ``scenario.piezo``, ``scenario.controller``); the plant from
the truth model (``scenario.truth_spacecraft()``, faults, disturbance). The two
exchange only :class:`~flexsat.control.base.Measurement` and wheel torque
commands.

Performance: per inner period the Python side builds the measurement and calls
the controller; everything else (logging every signal of :class:`SimResult`
into one preallocated matrix whose columns are the table :data:`~flexsat.loop.LOGGED_SIGNALS`
with offsets :class:`~flexsat.loop.LogLayout`, the RK4 steps in place, the finiteness and
divergence checks and the next measurement) is one compiled call, :func:`~flexsat.loop.loop_step`,
which takes the run's constant data as one handle (:class:`~flexsat.loop.LoopRun`,
:mod:`flexsat.handles`). With the built-in hybrid controller the periods between two
magnetorquer updates need no Python at all: :func:`flexsat.fused.fused_periods`
(:func:`~flexsat.fused.fused_periods_nav` on estimates) runs them in one compiled call, the
navigation step, the controller's MPC step (the compiled
:func:`~flexsat.control.lmpc.lmpc_step_at_state` that its ``update`` runs too) and inner update and
:func:`~flexsat.loop.loop_step` in the order of the Python loop, so the result is bit-identical to it
(``simulate(..., fused=False)``, ``tests/test_sim_fused.py``); the loop returns to Python for a
magnetorquer update, a switch of the MRP set, a used-up noise block, the last sample or a stopped
run, and for every MPC step when the LMPC is not compiled (``record_qps``, another QP backend); and
every :data:`CHUNK_WALL_S` or so of wall time (the number of periods per call adapts; the result does not
depend on it), so that Ctrl-C stops a run within a fraction of a second (:class:`flexsat.errors.Interrupted`
carries the partial result). A user controller's calls are guarded: its failure is a failed result naming
its entry, the method and the time (docs/controllers.md).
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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexsat import __version__, signals
from flexsat.blas import single_threaded_blas
from flexsat.dynamics.model import RK4_BUFFER_ROWS
from flexsat.dynamics.plant import Plant
from flexsat.handles import make_handle
from flexsat.loop import (
    _ERROR_SWITCH_BIT,
    _LOOP_NONFINITE,
    _LOOP_STATUS,
    _SWITCH_MASK,
    DIVERGED_TURN_PER_STEP,
    ERROR_BLOCK,
    LOGGED_SIGNALS,
    LOOP_STATUS_BIT,
    LOOP_STATUS_MASK,
    LogLayout,
    LoopRun,
    ReferenceGrid,
    attitude_columns,
    log_layout,
    loop_step,
    measurement_layout,
)
from flexsat.params import Scenario

__all__ = ["SimResult", "simulate", "build_plant", "build_controller", "single_threaded_blas", "STATUSES",
           "DIVERGED_TURN_PER_STEP", "CONTROLLER_TIMEOUT_ENV", "CONTROLLER_TIMEOUT_S"]

log = logging.getLogger(__name__)

#: ``SimResult.status`` values and what they mean (``success`` is ``status == "ok"``).
STATUSES = {
    "ok": "the run reached t_final with a finite state",
    "nonfinite": "the plant state became non-finite; the run stopped and the log ends before it",
    "diverged": "the body rate exceeded DIVERGED_TURN_PER_STEP rad per RK4 step; the run stopped there",
    "controller_error": "the user's controller raised an exception, returned a malformed output or exceeded its "
                        "time limit (CONTROLLER_TIMEOUT_ENV); the message names its entry, the method and the time",
    "interrupted": "Ctrl-C (SIGINT) stopped the run at a period boundary; simulate raises "
                   "flexsat.errors.Interrupted carrying this partial result",
}

#: Environment variable of the time limit, s, of one call of a user controller's ``reset`` or ``update``
#: (``0`` turns it off); default :data:`CONTROLLER_TIMEOUT_S`. It holds where the run is in a process's main
#: thread (``flexsat simulate``, the campaign's process pool), not in the threads of a Dask worker.
CONTROLLER_TIMEOUT_ENV = "FLEXSAT_CONTROLLER_TIMEOUT_S"
#: Default time limit of one call of a user controller, s (an update is due every ``controller.dt_c``).
CONTROLLER_TIMEOUT_S = 60.0
#: Wall time one compiled call of the built-in hybrid's periods aims at, s: between two calls Python
#: handles signals (Ctrl-C); the number of periods per call adapts to it (the result does not depend on it).
CHUNK_WALL_S = 0.05



def build_plant(scenario: Scenario) -> Plant:
    """The truth plant of a scenario: :meth:`flexsat.dynamics.plant.Plant.from_scenario` (the one builder).

    Truth inertia, faults, disturbance (docs/model.md §2.5 to §2.7); the piezo loop runs when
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
        from flexsat.control.tuning import tuned_scenario

        return HybridController.from_scenario(tuned_scenario(scenario))  # tuning.mode = "spacecraft" (docs/analysis.md)
    if kind in ("pd", "lqr"):  # the standard controllers (flexsat.control.standard, docs/analysis.md)
        from flexsat.control.standard import LQRController, PDController

        return (PDController if kind == "pd" else LQRController).from_scenario(scenario)
    if kind == "baseline":
        from flexsat.control.baseline_smc import BaselineController

        return BaselineController.from_scenario(scenario)
    if kind == "python":  # the user's controller named by controller.entry (docs/controllers.md)
        from flexsat.control.plugin import build_python_controller

        return build_python_controller(scenario)
    return None


@dataclass(repr=False)
class SimResult:
    """Time histories of one closed-loop run (logged every ``sim.dt_log``) and how the run ended.

    Arrays are indexed by log sample along axis 0; their names, units and columns are the table
    :data:`flexsat.signals.SIM_SIGNALS` (the plant block first, the same as ``propagate`` writes).
    Torques are body torques in N m unless named ``tau_`` (wheel axial, Basilisk sign).
    ``u_delivered`` is the torque the wheels actually exert on the body, ``-G tau_w``; ``u_c``
    the saturated command of the controller. ``sigma_RN`` is the reference, ``sigma_BR`` and
    ``omega_BR_B`` the tracking error the controller was given (``0``, ``sigma_BN`` and
    ``omega_BN_B`` when regulating) and ``att_error_deg`` the principal angle of ``sigma_BR``.

    Result contract: ``status`` is one of :data:`STATUSES` (``"ok"``, ``"nonfinite"``,
    ``"diverged"``, ``"controller_error"`` for a user controller that failed, ``"interrupted"`` for
    Ctrl-C, carried by :class:`flexsat.errors.Interrupted`), ``success`` is ``status == "ok"`` and
    ``message`` says what happened and when (empty when ``ok``; for a user controller its entry, the
    method and the time). A run that did not succeed keeps the samples logged before it stopped: its
    output is *partial* (:attr:`partial`; ``result.json`` and the Parquet metadata say so),
    ``bad_signal`` names the first non-finite signal (a state column such as ``omega2``, or the
    controller's ``taucmd1``; the fastest state for ``diverged``) and ``t_stop`` is the time the
    run stopped.
    ``mpc`` holds one entry per MPC step (``t``, ``status`` as strings, ``iterations``,
    ``active_set_size``, ``branch`` 0/1/2, ``solve_time``, ``V``, ``lyapunov_active``); ``qps`` the
    QPs the MPC solved when ``simulate(..., record_qps=True)`` (``None`` otherwise; not saved).
    ``navigation`` (``navigation.mode = "estimated"`` only, else ``None``; :meth:`save` writes it to
    ``navigation.parquet``, :meth:`load` reads it back) holds the estimates
    at the log samples (:data:`flexsat.navigation.navigator.NAV_LOG_NAMES`) and the knowledge error
    ``knowledge_error_arcsec`` (n, 3) of the attitude estimate.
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
    sigma_RN: np.ndarray | None = None
    sigma_BR: np.ndarray | None = None
    omega_BR_B: np.ndarray | None = None
    mpc: dict = field(default_factory=dict)
    success: bool = True
    status: str = "ok"
    message: str = ""
    qps: list | None = None
    navigation: dict | None = None
    n_switches: int = 0
    wall_time: float = 0.0
    provenance: dict = field(default_factory=dict)
    bad_signal: str = ""
    t_stop: float = float("nan")
    T_env: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    T_mtb: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    B_B: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    m_mtb: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    theta_w: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    friction_stribeck: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    T_jit: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    events: list = field(default_factory=list)

    @property
    def partial(self) -> bool:
        """The log stops before ``sim.t_final``: the run did not succeed (``success`` false)."""
        return not self.success

    def __post_init__(self):
        # regulation defaults for results built without the tracking signals: R = N
        if self.sigma_RN is None:
            self.sigma_RN = np.zeros_like(np.asarray(self.sigma_BN, dtype=float))
        if self.sigma_BR is None:
            self.sigma_BR = self.sigma_BN
        if self.omega_BR_B is None:
            self.omega_BR_B = self.omega_BN_B
        if self.status not in STATUSES:
            raise ValueError(f"unknown status {self.status!r} (one of {', '.join(STATUSES)})")
        self.success = self.status == "ok"

    def __repr__(self) -> str:
        n = int(np.shape(self.t)[0])
        t_end = f"{float(self.t[-1]):.6g} s" if n else "-"
        err = f"{float(self.att_error_deg[-1]):.3g} deg" if n else "-"
        name = getattr(self.scenario, "name", "?")
        return f"SimResult({name!r}, status={self.status!r}, t_final={t_end}, samples={n}, final_error={err})"

    # --------------------------------------------------------------- quick look
    def plot(self, which: str = "overview", ax=None, **style):
        """``(fig, axes)`` of a standard figure of this run (matplotlib, no pyplot; nothing shown or saved).

        ``which``: ``"overview"`` (attitude error, delivered torque, wheel momentum, modes in one
        figure) or a name of :data:`flexsat.report.quicklook.FIGURES` (``"euler_angles"``,
        ``"torques"``, ...). ``ax`` and ``style`` as for :mod:`flexsat.report.figures`. The plotting
        lives one floor up, in :mod:`flexsat.report.quicklook`, imported only when called.
        """
        from flexsat.report.quicklook import plot  # lazy, sanctioned upward import (tests/test_architecture.py)

        return plot(self, which, ax, **style)

    def _repr_html_(self) -> str:
        """A short HTML table for notebooks: status, duration, final error, settling (no figures)."""
        from flexsat.report.quicklook import summary_html  # lazy, sanctioned upward import (test_architecture)

        return summary_html(self)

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
        """Write ``trajectory.parquet`` (units in the field metadata), ``mpc.parquet``, ``result.json`` and, for a
        run on estimates, ``navigation.parquet``.

        ``result.json`` holds the provenance, the status, success and message, and the scenario.
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        from flexsat.config import dumps_scenario

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        self.to_parquet(d / "trajectory.parquet")
        pq.write_table(signals.with_units(pa.table({k: np.asarray(v) for k, v in self.mpc.items()}),
                                          signals.MPC_UNITS), d / "mpc.parquet")
        if self.navigation is not None:  # the estimates, one column per component (sigma_hat1, ...)
            cols, widths = {"t": np.asarray(self.t)}, {}
            for k, v in self.navigation.items():
                v = np.asarray(v)
                widths[k] = 0 if v.ndim == 1 else int(v.shape[1])  # 0: one column named k
                cols.update({k: v} if v.ndim == 1 else {f"{k}{i + 1}": v[:, i] for i in range(v.shape[1])})
            tab = pa.table(cols).replace_schema_metadata({b"flexsat.navigation": json.dumps(widths).encode()})
            pq.write_table(signals.with_units(tab, signals.navigation_units(widths)), d / "navigation.parquet")
        meta = dict(self.provenance)
        meta.update(status=self.status, success=self.success, partial=self.partial, message=self.message)
        if not self.success:
            meta.update(bad_signal=self.bad_signal, t_stop=self.t_stop)
        if self.events:  # fault and FDIR events (docs/fdir.md)
            meta.update(events=self.events)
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
        for name in ("sigma_RN", "sigma_BR", "omega_BR_B"):  # a result saved before tracking: regulation
            if arrays[name].shape[1] == 0:
                arrays[name] = None
        navigation = None
        if (d / "navigation.parquet").exists():  # a run on estimates: the columns regrouped as save wrote them
            tab = pq.read_table(d / "navigation.parquet")
            widths = json.loads((tab.schema.metadata or {}).get(b"flexsat.navigation", b"{}"))
            ncols = tab.to_pydict()
            navigation = {k: np.asarray(ncols[k], dtype=float) if w == 0 else
                          np.column_stack([np.asarray(ncols[f"{k}{i + 1}"], dtype=float) for i in range(w)])
                          for k, w in widths.items()}
        meta.pop("success", None)
        meta.pop("partial", None)
        return cls(
            navigation=navigation,
            bad_signal=str(meta.pop("bad_signal", "")), t_stop=float(meta.pop("t_stop", float("nan"))),
            scenario=scn, mpc=mpc, status=str(meta.pop("status", "ok")), message=str(meta.pop("message", "")),
            n_switches=int(meta.pop("n_switches", 0)), wall_time=float(meta.pop("wall_time", 0.0)),
            events=list(meta.pop("events", [])), provenance=meta, **arrays,
        )


def _ratio(a: float, b: float, what: str) -> int:
    n = int(round(a / b))
    if n < 1 or abs(n * b - a) > 1e-9 * max(1.0, a):
        from flexsat.params import ParameterError

        raise ParameterError(what, f"{a} is not an integer multiple of {b}")
    return n


_object_new = object.__new__


def _entry_point(dispatcher, args):
    """The compiled entry of ``dispatcher`` for the types of ``args`` (the dispatcher itself if none).

    Calling the entry directly skips the dispatcher's per-call type resolution, which for the named
    tuples :class:`~flexsat.dynamics.model.PlantModel` and :class:`~flexsat.loop.LogLayout` has no fast path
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


def _stopped(scenario, code: int, t: float, dt_c: float, j: int, log_every: int, x, tau, layout):
    """``(message, bad signal, t_stop)`` of a run whose period at ``t`` ended with the loop status ``code``
    (logged as a warning)."""
    t_stop = t + dt_c
    bad_signal = _first_bad_signal(code, x, tau, layout)
    what = f"became non-finite (first: {bad_signal})" if code == _LOOP_NONFINITE else (
        f"diverged (|omega| dt > {DIVERGED_TURN_PER_STEP} rad per RK4 step; fastest: {bad_signal})")
    t_log = (j - 1) * log_every * dt_c
    message = f"the plant state {what} at t = {t_stop:.6g} s; the log stops at t = {t_log:.6g} s (partial output)"
    log.info("%s: %s", scenario.name, message)  # (the result carries it; the CLI prints it once)
    return message, bad_signal, t_stop


class _ControllerTimeout(BaseException):
    """Raised by the SIGALRM handler inside a user controller's call that ran past its time limit (a
    BaseException: the controller's own ``except Exception`` does not swallow it)."""


class _UserStop(Exception):
    """A user controller's call failed: ``status`` of the run and its ``message``."""

    def __init__(self, status: str, message: str, t: float):
        super().__init__(message)
        self.status, self.message, self.t = status, message, t


def controller_timeout() -> float:
    """The time limit of one call of a user controller, s (``$FLEXSAT_CONTROLLER_TIMEOUT_S``, else
    :data:`CONTROLLER_TIMEOUT_S`; ``0`` or ``inf``: none)."""
    import math
    import os

    env = os.environ.get(CONTROLLER_TIMEOUT_ENV, "").strip()
    if not env:
        return CONTROLLER_TIMEOUT_S
    try:
        v = float(env)
    except ValueError:
        v = math.nan
    if not v >= 0.0:
        from flexsat.params import ParameterError

        raise ParameterError(CONTROLLER_TIMEOUT_ENV, f"expected a time limit in s (0: none), got {env!r}")
    return v


def _controller_name(scenario, controller) -> str:
    """How a message names a user controller: its ``controller.entry`` (``kind = "python"``), else its class."""
    entry = getattr(scenario.controller, "entry", "")
    if scenario.controller.kind == "python" and entry:
        return entry
    return f"{type(controller).__module__}.{type(controller).__qualname__}"


def _exc_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    text = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    if isinstance(exc, SystemExit):
        text = f"SystemExit({exc.code!r})"
    return text if len(text) <= 300 else text[:297] + "..."


class _Guard:
    """The run's signal handling, in the main thread only (elsewhere, or where the caller installed its own
    handlers, nothing is installed: Ctrl-C is then the caller's KeyboardInterrupt).

    * SIGINT: the first Ctrl-C sets ``hits``; the loop stops at the next period boundary (the compiled periods
      return every :data:`CHUNK_WALL_S` or so) and :func:`simulate` raises :class:`flexsat.errors.Interrupted`
      with the partial result. A Ctrl-C during a user controller's call, or a second one, raises at once.
    * SIGALRM: the time limit of each call of a user controller (:func:`controller_timeout`).
    """

    def __init__(self, limit: float):
        import signal
        import threading

        self.hits = 0
        self.in_user = False
        self.limit = limit if 0.0 < limit < float("inf") else 0.0
        self._old = {}
        if threading.current_thread() is not threading.main_thread():
            self.limit = 0.0
            return
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self._old[signal.SIGINT] = signal.signal(signal.SIGINT, self._on_sigint)
        if self.limit and hasattr(signal, "SIGALRM") and signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, None):
            self._old[signal.SIGALRM] = signal.signal(signal.SIGALRM, self._on_alarm)
        else:
            self.limit = 0.0

    def _on_sigint(self, signum, frame):
        self.hits += 1
        if self.in_user or self.hits > 1:
            raise KeyboardInterrupt

    def _on_alarm(self, signum, frame):
        if self.in_user:
            raise _ControllerTimeout

    def call(self, who: str, method: str, fn, t: float, meas):
        """``fn(t, meas)`` of the user controller ``who``; its failure is a :class:`_UserStop` naming it."""
        import signal

        self.in_user = True
        if self.limit:
            signal.setitimer(signal.ITIMER_REAL, self.limit)
        try:
            return fn(t, meas)
        except _ControllerTimeout:
            raise _UserStop("controller_error", f"the controller {who}: {method}(t = {t:.6g} s) did not return "
                                                f"within its time limit of {self.limit:g} s "
                                                f"(${CONTROLLER_TIMEOUT_ENV})", t) from None
        except KeyboardInterrupt:
            self.hits += 1
            raise _UserStop("interrupted", f"interrupted (Ctrl-C) in the controller {who}: {method}(t = {t:.6g} "
                                           "s)", t) from None
        except BaseException as exc:  # the user's code: any exception is theirs (SystemExit too)
            raise _UserStop("controller_error", f"the controller {who}: {method}(t = {t:.6g} s) raised "
                                                f"{_exc_line(exc)}", t) from None
        finally:
            self.in_user = False  # first: an alarm from now on is ignored
            if self.limit:
                signal.setitimer(signal.ITIMER_REAL, 0.0)

    def restore(self) -> None:
        import signal

        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}


def _is_vec(a, n: int) -> bool:
    return isinstance(a, np.ndarray) and a.dtype == np.float64 and a.shape == (n,) and a.flags.c_contiguous


def _as_vec(a, n: int, name: str) -> np.ndarray:
    """``a`` as a C-contiguous float64 ``(n,)`` vector, else a one-line :class:`ControllerError` naming it."""
    from flexsat.errors import ControllerError

    try:
        v = np.ascontiguousarray(a, dtype=float)
    except (TypeError, ValueError):
        raise ControllerError(f"the controller returned ControlOutput.{name} = {type(a).__name__}, not a float "
                              f"array of shape ({n},) (docs/controllers.md)") from None
    if v.shape != (n,):
        raise ControllerError(f"the controller returned ControlOutput.{name} of shape {v.shape}, expected ({n},) "
                              "(docs/controllers.md)")
    return v


def _controller_signals(out, nw: int, G_nom: np.ndarray, nan3: np.ndarray, first: bool):
    """``(tau_cmd, (u_c, u_c_raw, v, v_eff, xi_hat), convert)`` of a controller's output ``out``.

    On the ``first`` output of a built-in controller (``first`` true), if every signal is already a
    C-contiguous float64 vector of its shape, they are passed as they are and ``convert`` is false: the
    loop then reads them directly every period. Otherwise (and for every user controller, whose later
    outputs might change type) every output is checked and converted here, and the optional
    fields left ``None`` are filled (:class:`flexsat.control.base.ControlOutput`): ``u_c = -G_nom
    tau_cmd`` with the nominal spin axes, ``u_c_raw = u_c``, ``v``, ``v_eff``, ``xi_hat`` NaN.
    A wrong type or shape is a one-line :class:`flexsat.errors.ControllerError`.
    """
    from flexsat.control.base import ControlOutput
    from flexsat.errors import ControllerError

    if not isinstance(out, ControlOutput):
        raise ControllerError(f"the controller's update() returned {type(out).__name__}, not a "
                              "flexsat.control.base.ControlOutput (docs/controllers.md)")
    tau, ctl = out.tau_cmd, (out.u_c, out.u_c_raw, out.v, out.v_eff, out.xi_hat)
    if first and _is_vec(tau, nw) and all(_is_vec(a, 3) for a in ctl):
        return tau, ctl, False
    tau = _as_vec(tau, nw, "tau_cmd")
    if out.u_c is None:
        with np.errstate(invalid="ignore", over="ignore"):  # a non-finite command is reported by the loop
            u_c = -(G_nom @ tau)
    else:
        u_c = _as_vec(out.u_c, 3, "u_c")
    u_c_raw = u_c if out.u_c_raw is None else _as_vec(out.u_c_raw, 3, "u_c_raw")
    rest = tuple(nan3 if a is None else _as_vec(a, 3, name)
                 for a, name in zip(ctl[2:], ("v", "v_eff", "xi_hat")))
    return tau, (u_c, u_c_raw) + rest, True


def simulate(scenario: Scenario, *, controller=None, record_qps: bool = False, reference=None,
             fused: bool = True) -> SimResult:
    """Run the closed loop of ``scenario`` and return a :class:`SimResult`.

    Parameters
    ----------
    scenario : the complete case; validated by the caller (``flexsat.config.validate_scenario``).
    controller : an object with the :class:`flexsat.control.base.Controller` interface (yours too:
        only ``tau_cmd`` of its output is required, docs/controllers.md); default
        :func:`build_controller` (nominal parameters only; ``kind = "python"`` builds ``controller.entry``).
    record_qps : keep the QPs the MPC solved (controller permitting) for cross-checks.
    reference : the commanded attitude, an object with ``kind`` and ``sample(t) -> (sigma_RN,
        omega_RN_N, domega_RN_N)`` (:class:`flexsat.guidance.Reference`); default
        ``flexsat.guidance.build_reference(scenario)`` (nominal data only). Kind ``"regulate"``
        skips the tracking work: ``sigma_BR = sigma_BN``, the arithmetic of regulation.
    fused : let the built-in hybrid controller's periods, MPC steps included, run compiled, several
        per call (:func:`flexsat.fused.fused_periods`; the result is bit-identical either way, false is the reference
        path of the tests).

    Notes
    -----
    Per inner period ``k`` (``t = k dt_c``): the controller gets the measurement of ``x_k``
    (``switched`` if the previous period switched the MRP set) and returns ``tau_cmd``; the sample
    ``k`` is logged if ``k`` is a multiple of ``dt_log / dt_c``; then the plant advances ``dt_c / dt``
    RK4 steps with ``tau_cmd`` held (docs/model.md §8). A non-finite or diverged state stops the run: the
    log keeps the samples before it and ``status`` / ``message`` say why (:data:`STATUSES`). The logging, the RK4 steps and the next measurement are one compiled call
    (:func:`~flexsat.loop.loop_step`) writing into one preallocated log matrix; the Python side only builds the
    :class:`~flexsat.control.base.Measurement` and calls the controller. The reference is sampled
    once per run on the grid ``t_k = k dt_c`` (:class:`~flexsat.loop.ReferenceGrid`); the tracking error of each
    measurement (:mod:`flexsat.guidance.tracking`) is part of the same compiled call.
    """
    t_wall0 = time.perf_counter()
    # the whole run, set-up and loop, with one BLAS thread: a result never depends on the caller's pool
    with single_threaded_blas():
        plant = build_plant(scenario)
        if controller is None:
            if scenario.controller.kind == "python":
                controller_timeout()  # a bad $FLEXSAT_CONTROLLER_TIMEOUT_S is refused before the user's module runs
            controller = build_controller(scenario)
            if controller is not None and record_qps and hasattr(controller, "record_qps"):
                controller.record_qps = True
        if reference is None:
            from flexsat.guidance import build_reference

            reference = build_reference(scenario)
        res = _run(scenario, plant, controller, t_wall0, reference_grid(scenario, reference), fused)
        if reference.kind != "regulate":
            res.provenance["reference"] = reference.describe() if hasattr(reference, "describe") else {
                "kind": reference.kind}
        return res


def reference_grid(scenario: Scenario, reference=None) -> ReferenceGrid:
    """The :class:`~flexsat.loop.ReferenceGrid` of a run: ``reference`` (default
    ``flexsat.guidance.build_reference(scenario)``) sampled at ``t_k = k dt_c``, ``k = 0 .. n_inner``
    (the times of the loop's updates, computed as the loop computes them). Kind ``"regulate"``: no
    samples, ``on`` false."""
    if reference is None:
        from flexsat.guidance import build_reference

        reference = build_reference(scenario)
    zeros = np.zeros((1, 3))
    if reference.kind == "regulate":
        return ReferenceGrid(sigma_RN=zeros, omega_RN_N=zeros.copy(), domega_RN_N=zeros.copy(), on=False)
    dt_c = scenario.controller.dt_c
    n_inner = int(round(scenario.sim.t_final / dt_c))
    t_grid = np.array([k * dt_c for k in range(n_inner + 1)])
    smp = reference.sample(t_grid)
    arrs = []
    for name, a in zip(("sigma_RN", "omega_RN_N", "domega_RN_N"), smp):
        a = np.ascontiguousarray(a, dtype=float)
        if a.shape != (n_inner + 1, 3) or not np.all(np.isfinite(a)):
            raise ValueError(f"reference sample {name} must be a finite ({n_inner + 1}, 3) array, got shape {a.shape}")
        arrs.append(a)
    return ReferenceGrid(sigma_RN=arrs[0], omega_RN_N=arrs[1], domega_RN_N=arrs[2], on=True)


def _run(scenario: Scenario, plant: Plant, controller, t_wall0: float, ref: ReferenceGrid,
         fused_ok: bool = True) -> SimResult:
    """The closed loop of :func:`simulate` (inside its BLAS context)."""
    from flexsat.control.base import CHECKED_ARRAYS, Measurement
    from flexsat.errors import ControllerError

    L = plant.layout
    cfg, simc = scenario.controller, scenario.sim
    dt_c = cfg.dt_c
    n_sub = _ratio(dt_c, simc.dt, "sim.dt")
    n_inner = int(round(simc.t_final / dt_c))
    log_every = _ratio(simc.dt_log, dt_c, "sim.dt_log") if simc.dt_log > dt_c else 1
    n_log = n_inner // log_every + 1
    nw, nm = L.n_wheels, L.n_modes
    lay = log_layout(nm, nw, L.dc_motor, L.jitter, L.stribeck)
    R = np.zeros((n_log, lay.width))
    m, buf = plant.model, np.empty((RK4_BUFFER_ROWS, L.size))
    dt = float(simc.dt)
    mpc_rows: list = []

    x = np.ascontiguousarray(plant.initial_state(scenario.initial), dtype=float)
    # measurement slices of the vector that loop_step fills
    s_sig, s_om, s_eta, s_psi, s_hw = L.sigma, L.omega, L.eta, L.eta_dot, L.h_w
    ml = measurement_layout(nm, nw)  # the measurement vector's blocks (the plant's modes and wheels)
    assert (ml.h_w, ml.i_a) == (L.h_w.start, L.h_w.stop), "the measurement layout and the plant's state disagree"
    s_Om = slice(ml.Omega, ml.Omega + nw)
    o_e = ml.error  # the flight-software block (measure_error)
    s_sBR, s_wBR, s_wRB, s_dwRB, s_sRN, s_wRN = (slice(o_e + 3 * i, o_e + 3 * i + 3) for i in range(6))
    tracking, checked = ref.on, {CHECKED_ARRAYS: True}

    tau = np.zeros(nw)
    zero3 = np.zeros(3)
    ctl = (zero3, zero3, zero3, zero3, zero3)  # u_c, u_c_raw, v, v_eff, xi_hat
    n_y = ml.size
    y = np.empty(n_y)
    y_prev = np.zeros(n_y)
    mtb = np.zeros(3)  # magnetorquer dipole in B, held between momentum-management updates
    manager = build_momentum_manager(scenario)
    mm_every = _ratio(scenario.momentum.dt, dt_c, "momentum.dt") if manager is not None else 0
    run = make_handle(LoopRun(model=m, layout=lay, log=R, rk4_buffer=buf, reference=ref, x=x, dt=dt, meas_layout=ml))
    fd = None  # the FDIR step (docs/fdir.md; fdir.enabled), sharing the plant's power switches
    if scenario.fdir.enabled and m.wheel_faults is not None:
        from flexsat.control.fdir import allocation_inverses, fdir_model, fdir_step_py

        fd = fdir_model(scenario, m.wheel_faults.off, allocation_inverses(controller))
    loop_step(0.0, tau, mtb, *ctl, -1, 0, y_prev, y, 0, run)
    step = _entry_point(loop_step, (0.0, tau, mtb, *ctl, -1, 0, y_prev, y, 0, run))
    k_last = ref.sigma_RN.shape[0] - 1 if ref.on else 0
    nav = None
    if scenario.navigation.mode == "estimated":  # the controller flies on estimates (flexsat.navigation)
        from flexsat.navigation.navigator import Navigator

        nav = Navigator(scenario, n_log, ml)
        y_est = np.empty(n_y)
        nav.reset(y, ref, y_est)

    def measurement_of(yy, switched):
        # Measurement(...) with fresh arrays (views of this period's y), without the frozen __init__; the
        # views are C-contiguous float64 of the documented shapes, marked so that the controllers' array
        # helpers skip their conversions (flexsat.control.base.CHECKED_ARRAYS)
        meas = _object_new(Measurement)
        sig, om = yy[s_sig], yy[s_om]
        if tracking:
            meas.__dict__.update(sigma_BN=sig, omega_BN_B=om, eta=yy[s_eta], eta_dot=yy[s_psi], h_w=yy[s_hw],
                                 Omega=yy[s_Om], switched=switched, sigma_RN=yy[s_sRN], omega_RN_N=yy[s_wRN],
                                 sigma_BR=yy[s_sBR], omega_BR_B=yy[s_wBR], omega_RN_B=yy[s_wRB],
                                 domega_RN_B=yy[s_dwRB], **checked)
        else:  # regulation: sigma_BR, omega_BR_B equal sigma_BN, omega_BN_B and the reference block is zero
            z = yy[s_sRN]  # (measure_error), one view for the four zero vectors
            meas.__dict__.update(sigma_BN=sig, omega_BN_B=om, eta=yy[s_eta], eta_dot=yy[s_psi], h_w=yy[s_hw],
                                 Omega=yy[s_Om], switched=switched, sigma_RN=z, omega_RN_N=z, sigma_BR=sig,
                                 omega_BR_B=om, omega_RN_B=z, domega_RN_B=z, **checked)
        return meas

    builtin = (controller is not None and type(controller).__module__.startswith("flexsat.control.")
               and not getattr(controller, "user_code", False))  # (a CompiledController runs the user's kernel)
    user = controller is not None and not builtin  # a user's controller: every call guarded (_Guard)
    who = _controller_name(scenario, controller) if user else ""
    guard = _Guard(controller_timeout() if user else 0.0)
    chunk = 256  # periods per compiled call (adapted to CHUNK_WALL_S; the result does not depend on it)
    status, message, bad_signal, t_stop = "ok", "", "", float("nan")
    j, k, n_switches, mpc_log = 0, -1, 0, None  # (what the result reads, also when the controller's reset fails)
    log.info("%s: closed loop of %d periods started", scenario.name, n_inner)
    try:
        if user:
            guard.call(who, "reset", controller.reset, 0.0, measurement_of(y if nav is None else y_est, False))
            update = controller.update
        elif controller is not None:
            controller.reset(0.0, measurement_of(y if nav is None else y_est, False))
            update = controller.update
        G_nom = np.ascontiguousarray(scenario.wheels.axes, dtype=float)  # the controller's (nominal) spin axes
        nan3 = np.full(3, np.nan)
        empty = np.empty
        convert = None  # decided on the first output: pass its arrays as they are, or convert them every period
        low_bits = (1 << _ERROR_SWITCH_BIT) - 1  # switch count and status of loop_step's return value
        fused_periods = fused_periods_nav = c_state = c_out = c_check = None
        switched = False
        # a controller with a compiled update (flexsat.control.compiled: the built-in hybrid, a user's kernel) runs
        # its periods compiled, several per call (flexsat.fused: its kernel and the loop's, in this loop's order)
        compiled = getattr(controller, "compiled_update", None) if fused_ok and controller is not None else None
        compiled = compiled() if compiled is not None else None
        fused = compiled is not None
        mpc_log, n_rec = None, 0  # the MPC records written by the compiled periods (rows of MPC_RECORD_FIELDS)
        if fused:
            from flexsat.control.compiled import MPC_RECORD_FIELDS, control_arrays
            from flexsat.fused import periods_for

            if user:
                try:  # the user's kernel: a module-level numba function (the copy of the periods imports it)
                    fused_periods, fused_periods_nav = periods_for(compiled.kernel)
                except TypeError as exc:
                    raise _UserStop("controller_error", f"the controller {who}: compiled_update() {exc}", 0.0) \
                        from None
            else:
                fused_periods, fused_periods_nav = periods_for(compiled.kernel)
            every = int(compiled.record_every)
            mpc_log = np.empty(((n_inner // every + 2) if every > 0 else 1, len(MPC_RECORD_FIELDS)))
            c_state, c_out, c_check = compiled.state, control_arrays(nw), bool(compiled.user)
        nav_done = False  # the navigation step of period k already ran inside fused_periods_nav
        python_next = False  # period k runs in Python (the kernel handed its update back: UPDATE_PYTHON)
        while k < n_inner:
            if guard.hits:  # Ctrl-C: stop at this period boundary (the state and the log are those of period k)
                status = "interrupted"
                t_stop = (k + 1) * dt_c if k >= 0 else 0.0
                message = _interrupted_message(t_stop, j, log_every, dt_c)
                break
            k += 1
            if (fused and not switched and not nav_done and not python_next and 0 < k < n_inner
                    and (manager is None or k % mm_every != 0)):
                k_stop = n_inner
                if manager is not None:
                    k_stop = min(k_stop, k + mm_every - k % mm_every)
                k_stop = min(k_stop, k + chunk)  # back to Python every CHUNK_WALL_S or so: Ctrl-C is handled there
                handed = bad = False
                t_chunk = time.perf_counter()
                try:
                    if nav is None:
                        done, j, nsw, code, y, n_rec1, handed, bad = fused_periods(
                            k, k_stop, j, log_every, dt_c, k_last, n_sub, y, mtb, run, c_state, c_out, c_check,
                            mpc_log, n_rec, fd)
                    else:
                        c_out.u_c[:] = ctl[0]  # the last command, the navigation step's input (then the kernel's)
                        done, j, nsw, code, y, y_est, nav_done, refill, n_rec1, handed, bad = fused_periods_nav(
                            k, k_stop, j, log_every, dt_c, k_last, n_sub, y, y_est, mtb, run, c_state, c_out, c_check,
                            nav.run, mpc_log, n_rec, fd)
                        if refill:
                            nav.refill()
                except Exception as exc:  # a user's kernel raised (numba: an explicit raise, a bounds check)
                    if not user:
                        raise
                    raise _UserStop("controller_error", f"the controller {who}: its compiled update in the periods "
                                                        f"from t = {k * dt_c:.6g} s raised {_exc_line(exc)}",
                                    k * dt_c) from None
                if done == k_stop - k and done == chunk:  # a full chunk: adapt its length to the wall-time aim
                    wall = time.perf_counter() - t_chunk
                    chunk = max(16, min(1 << 20, int(chunk * CHUNK_WALL_S / max(wall, 1e-6))))
                if n_rec1 > n_rec:
                    mpc_rows.append((n_rec, n_rec1))
                    n_rec = n_rec1
                python_next = handed and nav is None
                if done:
                    tau, ctl = c_out.tau_cmd.copy(), (c_out.u_c.copy(), c_out.u_c_raw.copy(), c_out.v.copy(),
                                                      c_out.v_eff.copy(), c_out.xi_hat.copy())
                    n_switches += nsw & _SWITCH_MASK
                    switched = (code >> _ERROR_SWITCH_BIT) > 0
                    status_code = (code >> LOOP_STATUS_BIT) & LOOP_STATUS_MASK
                    if bad:  # the user's kernel returned a non-finite wheel command: as the Python path reports it
                        k += done - 1
                        t = k * dt_c
                        status = "nonfinite"
                        i_bad = int(np.flatnonzero(~np.isfinite(tau))[0])
                        bad_signal = f"taucmd{i_bad + 1} (the controller's wheel command)"
                        t_stop = t + dt_c
                        message = (f"the controller {who}: update(t = {t:.6g} s) returned a non-finite wheel command "
                                   f"(taucmd{i_bad + 1} = {float(tau[i_bad])!r}); the run stopped at t = "
                                   f"{t_stop:.6g} s; the log stops at t = {(j - 1) * log_every * dt_c:.6g} s "
                                   "(partial output)")
                        log.info("%s: %s", scenario.name, message)
                        break
                    if status_code:
                        k += done - 1
                        t = k * dt_c
                        status = _LOOP_STATUS[status_code]
                        message, bad_signal, t_stop = _stopped(scenario, status_code, t, dt_c, j, log_every, x, tau, L)
                        break
                k += done
                if nav_done:
                    switched = not handed  # the estimate switched its MRP set (else: the kernel handed the update)
                else:
                    k -= 1
                    continue
            python_next = False
            t = k * dt_c
            if nav is not None and k > 0 and not nav_done:  # sensors from the truth y, estimates from the sensors
                y_est_prev, y_est = y_est, empty(n_y)  # and the last u_c
                switched = nav.step(k, y, ctl[0], k if k < k_last else k_last, y_est_prev, y_est,
                                    j if k % log_every == 0 else -1)
            nav_done = False
            bad_tau = False
            if user:  # every call guarded; its output checked and converted, a non-finite command stops the run
                out = guard.call(who, "update", update, t, measurement_of(y if nav is None else y_est, switched))
                try:
                    tau, ctl, convert = _controller_signals(out, nw, G_nom, nan3, False)
                except ControllerError as exc:
                    raise _UserStop("controller_error", f"the controller {who}: update(t = {t:.6g} s) "
                                                        f"{_contract_breach(exc)}", t) from None
                bad_tau = not np.isfinite(tau).all()
                if getattr(out, "mpc", None) is not None:
                    mpc_rows.append(out.mpc)
            elif controller is not None:
                out = update(t, measurement_of(y if nav is None else y_est, switched))
                if convert is False:  # the built-ins: float64 vectors of the right shapes (checked on the first)
                    tau = out.tau_cmd
                    ctl = (out.u_c, out.u_c_raw, out.v, out.v_eff, out.xi_hat)
                else:
                    tau, ctl, convert = _controller_signals(out, nw, G_nom, nan3, convert is None and builtin)
                if out.mpc is not None:
                    mpc_rows.append(out.mpc)
            if fd is not None and controller is not None:  # the FDIR step on the new command (docs/fdir.md)
                tau = np.array(tau, dtype=float)
                yf = y if nav is None else y_est  # flight software's gyro and tachometers (docs/fdir.md §2)
                fdir_step_py(fd, t, yf[s_om], yf[s_Om], tau)
            if manager is not None and k % mm_every == 0:  # the flight software's data, as the controller's
                yy = y if nav is None else y_est
                mtb = manager.update(t, yy[s_sig], yy[s_Om])
            row = j if k % log_every == 0 else -1
            last = k == n_inner
            y_prev, y = y, empty(n_y)  # fresh: the controller may keep the arrays of its measurements
            nsw = step(t, tau, mtb, *ctl, row, 0 if last else n_sub, y_prev, y, k + 1 if k < k_last else k_last, run)
            if row >= 0:  # (counted once the row is written: an interrupted run's log holds whole rows only)
                j += 1
            if bad_tau:  # the user's command is not finite (a NaN, or an inf that the torque limit would hide)
                status = "nonfinite"
                i_bad = int(np.flatnonzero(~np.isfinite(tau))[0])
                bad_signal = f"taucmd{i_bad + 1} (the controller's wheel command)"
                t_stop = t if last else t + dt_c
                message = (f"the controller {who}: update(t = {t:.6g} s) returned a non-finite wheel command "
                           f"(taucmd{i_bad + 1} = {float(tau[i_bad])!r}); the run stopped at t = {t_stop:.6g} s; the "
                           f"log stops at t = {(j - 1) * log_every * dt_c:.6g} s (partial output)")
                log.info("%s: %s", scenario.name, message)
                break
            if last:
                break
            switched = (nsw >> _ERROR_SWITCH_BIT) > 0
            nsw &= low_bits
            if nsw > _SWITCH_MASK:
                code, nsw = nsw >> 32, nsw & _SWITCH_MASK
                n_switches += nsw
                status = _LOOP_STATUS[code]
                message, bad_signal, t_stop = _stopped(scenario, code, t, dt_c, j, log_every, x, tau, L)
                break
            n_switches += nsw
    except _UserStop as stop:  # the user's controller failed (or Ctrl-C in its call): the run stops there
        status = stop.status
        message = f"{stop.message}; the log stops at t = {(j - 1) * log_every * dt_c:.6g} s (partial output)" if j \
            else f"{stop.message}; nothing was logged"
        bad_signal, t_stop = "", stop.t
        log.info("%s: %s", scenario.name, message)
    except (KeyboardInterrupt, SystemError) as exc:  # Ctrl-C where no handler of ours runs (not the main
        # thread), or a second one; inside a compiled call CPython reports it as a SystemError caused by it
        if isinstance(exc, SystemError) and not isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt):
            raise
        status = "interrupted"
        t_stop = (k + 1) * dt_c if k >= 0 else 0.0
        message, bad_signal = _interrupted_message(t_stop, j, log_every, dt_c), ""
    finally:
        guard.restore()
        if fd is not None:  # the controller's allocation as it was (the FDIR step may have reduced it)
            from flexsat.control.fdir import restore_allocation

            restore_allocation(fd)

    R = R[:j]
    rec = {}
    for sg, o in zip(LOGGED_SIGNALS, lay):
        w = signals.width(sg, nm, nw, L.dc_motor, L.jitter, L.stribeck)
        rec[sg.name] = R[:, o].copy() if sg.width == "1" else np.ascontiguousarray(R[:, o:o + w])

    sig = rec["sigma_BN"]
    if len(sig):
        e_rad, err_rad = attitude_columns(sig, rec["sigma_BR"])
        euler, err = np.rad2deg(e_rad), np.rad2deg(err_rad)
    else:
        euler, err = np.zeros((0, 3)), np.zeros(0)
    mpc = _mpc_columns(mpc_rows, mpc_log)
    navigation = None
    if nav is not None:
        from flexsat.navigation.metrics import knowledge_error_arcsec

        navigation = nav.columns(j)
        navigation["knowledge_error_arcsec"] = knowledge_error_arcsec(sig, navigation["sigma_hat"])
    qps = getattr(controller, "recorded_qps", None) if controller is not None else None
    res = SimResult(
        scenario=scenario, euler_deg=euler, att_error_deg=err, mpc=mpc, status=status, message=message,
        qps=list(qps) if qps is not None else None, n_switches=n_switches,
        wall_time=time.perf_counter() - t_wall0, bad_signal=bad_signal, t_stop=t_stop,
        provenance=dict(flexsat_version=__version__, scenario_name=scenario.name, created_unix=time.time()),
        navigation=navigation, events=_events(scenario, fd, t_stop if status != "ok" else simc.t_final, nav), **rec,
    )
    if fd is not None:  # the FDIR test's design and its largest statistics (docs/fdir.md §2)
        from flexsat.control.fdir import fdir_summary
        from flexsat.params import wheel_momentum_capacity

        res.provenance["fdir"] = fdir_summary(fd, wheel_momentum_capacity(scenario.wheels))
    if nav is not None and nav.sfd is not None:  # the sensor tests' thresholds and closest approach (docs/fdir.md §6)
        from flexsat.navigation.sensor_fdir import sensor_fdir_summary

        res.provenance["sensor_fdir"] = sensor_fdir_summary(nav.sfd)
    log.info("simulated %s: %.1f s in %.2f s wall (%s)", scenario.name, simc.t_final, res.wall_time, status)
    if status == "interrupted":
        from flexsat.errors import Interrupted

        raise Interrupted(res, message)
    return res


def _events(scenario: Scenario, fd, t_end: float, nav=None) -> list[dict]:
    """The run's fault and FDIR events in time order: each wheel fault's onset (and end) from the scenario (the
    truth), then the FDIR step's detections, isolations and reconfigurations (docs/fdir.md); the sensor faults'
    onsets and the sensor FDIR's events (``unit`` instead of ``wheel``, docs/fdir.md §6) when flying on estimates."""
    from flexsat.params import WHEEL_FAULT_KINDS

    wf = scenario.wheel_faults
    ev = []
    for j, kind in enumerate(np.asarray(wf.kind, float)):
        if kind != 0.0:
            name = WHEEL_FAULT_KINDS[int(kind)]
            if wf.onset[j] <= t_end:
                ev.append(dict(t=float(wf.onset[j]), event="onset", wheel=j + 1, kind=name))
            if np.isfinite(wf.end[j]) and wf.end[j] <= t_end:
                ev.append(dict(t=float(wf.end[j]), event="end", wheel=j + 1, kind=name))
    if fd is not None:
        from flexsat.control.fdir import fdir_events

        ev.extend(dict(e, kind="") for e in fdir_events(fd))
    if nav is not None:
        from flexsat.navigation.sensor_faults import sensor_fault_events
        from flexsat.navigation.sensor_fdir import sensor_fdir_events

        ev.extend(sensor_fault_events(scenario, t_end) + sensor_fdir_events(nav.sfd))
    ev.sort(key=lambda e: e["t"])
    return ev


def _contract_breach(exc) -> str:
    """The :class:`ControllerError` of a user controller's output without its subject ("returned ...")."""
    text = str(exc)
    for prefix in ("the controller's update() ", "the controller "):
        text = text.removeprefix(prefix)
    return text


def _interrupted_message(t_stop: float, j: int, log_every: int, dt_c: float) -> str:
    t_log = max(j - 1, 0) * log_every * dt_c
    return (f"interrupted (Ctrl-C) at t = {t_stop:.6g} s; the log stops at t = {t_log:.6g} s (partial output)"
            if j else f"interrupted (Ctrl-C) at t = {t_stop:.6g} s, before the first sample (empty output)")


#: Columns of :attr:`SimResult.mpc` (one entry per MPC step; ``status`` holds the solver's status strings).
MPC_COLUMNS = ("t", "status", "iterations", "active_set_size", "branch", "solve_time", "V", "lyapunov_active")


def _mpc_columns(rows, log=None) -> dict:
    """The columns of :attr:`SimResult.mpc` from the run's records in order: :class:`MPCRecord` objects
    (the Python path) and ``(start, stop)`` row ranges of ``log``, the compiled periods' records (the columns
    :data:`flexsat.control.compiled.MPC_RECORD_FIELDS`, read by name through
    :data:`~flexsat.control.compiled.REC`; every entry a float holding the record's value exactly)."""
    if not rows:
        out = {k: np.zeros(0) for k in MPC_COLUMNS}
        out["status"] = np.zeros(0, dtype=str)
        return out
    if any(type(r) is tuple for r in rows):
        from flexsat.control.compiled import REC
        from flexsat.qp.active_set import STATUS_CODES

        parts, status = [], []
        for r in rows:
            if type(r) is tuple:
                blk = log[r[0]:r[1]]
                parts.append(blk)
                status.extend(STATUS_CODES[int(c)] for c in blk[:, REC.status])
            else:
                row = np.zeros((1, len(REC)))
                for name, value in (("t", r.t), ("iterations", r.iterations), ("active_set_size", r.active_set_size),
                                    ("branch", r.branch), ("solve_time", r.solve_time), ("V", r.V),
                                    ("lyapunov_active", 1.0 if r.lyapunov_active else 0.0)):
                    row[0, getattr(REC, name)] = value
                parts.append(row)
                status.append(str(r.status))
        M = np.concatenate(parts)
        return dict(
            t=M[:, REC.t].copy(), status=np.array(status, dtype=str), iterations=M[:, REC.iterations].astype(np.int64),
            active_set_size=M[:, REC.active_set_size].astype(np.int64), branch=M[:, REC.branch].astype(np.int64),
            solve_time=M[:, REC.solve_time].copy(), V=M[:, REC.V].copy(),
            lyapunov_active=M[:, REC.lyapunov_active] != 0.0,
        )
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
