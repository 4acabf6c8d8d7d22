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
into one preallocated matrix, the RK4 steps in place, the finiteness check and
the next measurement) is one compiled call, :func:`loop_step`. The plant
equations are those of :mod:`flexsat.dynamics.model` (the same kernels
``Plant.step`` runs), so the trajectory is bit-identical to the plain loop over
``Plant`` methods; diagnostics computed with other arithmetic (wheel speeds,
voltages, ``u_delivered``, ``H_N``) agree to rounding (``tests/test_sim_reference.py``).
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from flexsat import __version__
from flexsat.attitude import mrp_principal_angle, mrp_to_euler321
from flexsat.dynamics.model import (
    RK4_BUFFER_ROWS,
    SC_ACT,
    SC_UPMAX,
    derivative_into,
    disturbance_torque,
    motor_voltage,
    piezo_input,
    rk4_advance,
    total_momentum_B,
    wheel_speed,
)
from flexsat.dynamics.plant import Plant
from flexsat.blas import single_threaded_blas
from flexsat.params import Piezo, Scenario

__all__ = ["SimResult", "simulate", "build_plant", "build_controller", "single_threaded_blas"]

log = logging.getLogger(__name__)

STATUS_CODES = {"optimal": 0, "infeasible": 1, "max_iterations": 2, "fallback": 3}


def build_plant(scenario: Scenario) -> Plant:
    """The truth plant of a scenario (truth inertia, faults, disturbance; spec §2.5 to §2.7).

    The piezo strain-rate loop runs as an analog loop inside the plant when the
    controller enables it (``controller.piezo``) and the controller is not ``none``.
    """
    piezo_on = scenario.controller.piezo and scenario.controller.kind != "none"
    piezo = scenario.piezo if piezo_on else Piezo(mode="off")
    return Plant(scenario.truth_spacecraft(), scenario.wheels, piezo, scenario.faults, scenario.disturbance)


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


@dataclass
class SimResult:
    """Time histories of one closed-loop run (logged every ``sim.dt_log``).

    Arrays are indexed by log sample along axis 0. Torques are body torques in
    N m unless named ``tau_`` (wheel axial, Basilisk sign). ``u_delivered`` is
    the torque the wheels actually exert on the body, ``-G tau_w``; ``u_c`` the
    saturated command of the controller.
    """

    scenario: Scenario
    t: np.ndarray
    sigma_BN: np.ndarray
    omega_BN_B: np.ndarray
    eta: np.ndarray
    eta_dot: np.ndarray
    h_w: np.ndarray
    Omega: np.ndarray
    i_a: np.ndarray
    voltage: np.ndarray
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
    H_N: np.ndarray
    ledger_N: np.ndarray
    euler_deg: np.ndarray
    att_error_deg: np.ndarray
    mpc: dict = field(default_factory=dict)
    n_switches: int = 0
    wall_time: float = 0.0
    provenance: dict = field(default_factory=dict)

    # --------------------------------------------------------------- export
    def columns(self) -> dict[str, np.ndarray]:
        """Flat named columns (``sigma1``, ``omega2``, ``Omega1``, ``hw1``, ``eta1`` ...)."""
        cols: dict[str, np.ndarray] = {"t": self.t}
        spec = [
            ("sigma", self.sigma_BN), ("omega", self.omega_BN_B), ("eta", self.eta), ("etadot", self.eta_dot),
            ("hw", self.h_w), ("Omega", self.Omega), ("ia", self.i_a), ("volt", self.voltage),
            ("taucmd", self.tau_cmd), ("tauw", self.tau_w), ("uc", self.u_c), ("ucraw", self.u_c_raw),
            ("u", self.u_delivered), ("up", self.u_p), ("v", self.v), ("veff", self.v_eff), ("xihat", self.xi_hat),
            ("d", self.d), ("HN", self.H_N), ("ledger", self.ledger_N), ("euler", self.euler_deg),
        ]
        for name, arr in spec:
            for j in range(arr.shape[1]):
                cols[f"{name}{j + 1}"] = arr[:, j]
        cols["att_error_deg"] = self.att_error_deg
        return cols

    def to_pandas(self):
        """Time histories as a :class:`pandas.DataFrame` (one row per log sample)."""
        import pandas as pd

        return pd.DataFrame(self.columns())

    def mpc_to_pandas(self):
        """Per-MPC-step records as a :class:`pandas.DataFrame`."""
        import pandas as pd

        return pd.DataFrame(self.mpc)

    def save(self, directory) -> Path:
        """Write ``trajectory.parquet``, ``mpc.parquet`` and ``result.json`` (provenance) into ``directory``."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        from flexsat.config import dumps_scenario

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.table(self.columns()), d / "trajectory.parquet")
        pq.write_table(pa.table({k: np.asarray(v) for k, v in self.mpc.items()}), d / "mpc.parquet")
        meta = dict(self.provenance)
        meta.update(n_switches=self.n_switches, wall_time=self.wall_time, scenario_toml=dumps_scenario(self.scenario))
        (d / "result.json").write_text(json.dumps(meta, indent=2, default=float))
        return d

    @classmethod
    def load(cls, directory) -> "SimResult":
        """Read a result written by :meth:`save` (scenario from the JSON sidecar)."""
        import pyarrow.parquet as pq

        from flexsat.config import loads_scenario

        d = Path(directory)
        meta = json.loads((d / "result.json").read_text())
        scn = loads_scenario(meta.pop("scenario_toml"), source=str(d / "result.json"))
        cols = pq.read_table(d / "trajectory.parquet").to_pydict()
        mpc = {k: np.asarray(v) for k, v in pq.read_table(d / "mpc.parquet").to_pydict().items()}

        def stack(prefix):
            keys = sorted(
                (k for k in cols if k.startswith(prefix) and k[len(prefix):].isdigit()),
                key=lambda k: int(k[len(prefix):]),
            )
            if not keys:
                return np.zeros((len(cols["t"]), 0))
            return np.column_stack([np.asarray(cols[k], float) for k in keys])

        return cls(
            scenario=scn, t=np.asarray(cols["t"], float), sigma_BN=stack("sigma"), omega_BN_B=stack("omega"),
            eta=stack("eta"), eta_dot=stack("etadot"), h_w=stack("hw"), Omega=stack("Omega"), i_a=stack("ia"),
            voltage=stack("volt"), tau_cmd=stack("taucmd"), tau_w=stack("tauw"), u_c=stack("uc"),
            u_c_raw=stack("ucraw"), u_delivered=stack("u"), u_p=stack("up"), v=stack("v"), v_eff=stack("veff"),
            xi_hat=stack("xihat"), d=stack("d"), H_N=stack("HN"), ledger_N=stack("ledger"),
            euler_deg=stack("euler"), att_error_deg=np.asarray(cols["att_error_deg"], float), mpc=mpc,
            n_switches=int(meta.pop("n_switches", 0)), wall_time=float(meta.pop("wall_time", 0.0)), provenance=meta,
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

#: Logged signals, in the column order of the log matrix (one row per log sample); widths from
#: :func:`_log_widths`, column offsets (``off``) from :func:`_log_offsets`.
_LOG_FIELDS = ("t", "sigma_BN", "omega_BN_B", "eta", "eta_dot", "h_w", "Omega", "i_a", "voltage", "tau_cmd",
               "tau_w", "u_c", "u_c_raw", "u_delivered", "u_p", "v", "v_eff", "xi_hat", "d", "H_N", "ledger_N")
(_F_T, _F_SIGMA, _F_OMEGA, _F_ETA, _F_PSI, _F_HW, _F_OM, _F_IA, _F_VOLT, _F_TAUC, _F_TAUW, _F_UC, _F_UCRAW,
 _F_UDEL, _F_UP, _F_V, _F_VEFF, _F_XI, _F_D, _F_HN, _F_LEDGER) = range(len(_LOG_FIELDS))

_JIT = dict(cache=True, error_model="numpy")


def _log_widths(n_modes: int, n_wheels: int, dc_motor: bool) -> tuple[int, ...]:
    """Width of each :data:`_LOG_FIELDS` entry (``i_a`` and ``voltage`` are empty for the ideal actuator)."""
    nm, nw, ne = n_modes, n_wheels, (n_wheels if dc_motor else 0)
    return (1, 3, 3, nm, nm, nw, nw, ne, ne, nw, nw, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3)


def _log_offsets(widths) -> np.ndarray:
    """Column offsets of the log fields (``len(widths) + 1`` entries, the last one the row width)."""
    return np.concatenate([[0], np.cumsum(widths)]).astype(np.int64)


@njit(**_JIT)
def log_sample(t, x, tau, u_c, u_c_raw, v, v_eff, xi_hat, mats, sc, off, row, xd):
    """Write the logged signals of one sample into ``row`` (layout :data:`_LOG_FIELDS`, offsets ``off``).

    At time ``t``, state ``x`` and held wheel command ``tau``: the state blocks, the wheel speeds
    ``Omega = h_w / I_w - G^T omega``, the current-loop voltage (dc_motor, spec §2.3), the net wheel
    torque ``tau_w = h_w_dot`` (:func:`~flexsat.dynamics.model.derivative_into`, written into the
    scratch ``xd``), the body torque ``u_delivered = -G tau_w``, the piezo input ``u_p`` (spec §2.4),
    ``d(t)`` (spec §2.6), the inertial momentum (spec §2.2, §2.8)
    ``H_N = C_BN^T H_B = H_B + [8 s x (s x H_B) + 4 (1 - s.s) s x H_B] / (1 + s.s)^2`` and the
    ledger, and the controller signals passed in.
    """
    J_b, M_inv, delta, delta_p, c_diag, k_diag, G, Iw, Kp, eff, bias, d_const = mats
    nm = delta.shape[0]
    nw = G.shape[1]
    n = x.shape[0]
    o_h = 6 + 2 * nm
    zero3 = np.zeros(3)
    row[off[_F_T]] = t
    o = off[_F_SIGMA]  # sigma | omega | eta | eta_dot | h_w: the same order in x and in the row
    for i in range(o_h + nw):
        row[o + i] = x[i]
    omega = x[3:6]
    psi = x[6 + nm:o_h]
    h_w = x[o_h:o_h + nw]
    Om = wheel_speed(omega, h_w, G, Iw)
    o = off[_F_OM]
    for j in range(nw):
        row[o + j] = Om[j]
    if sc[SC_ACT] == 1.0:
        i_a = x[o_h + nw:o_h + 2 * nw]
        e = motor_voltage(Om, i_a, tau, sc)
        oi = off[_F_IA]
        oe = off[_F_VOLT]
        for j in range(nw):
            row[oi + j] = i_a[j]
            row[oe + j] = e[j]
    derivative_into(t, x, tau, zero3, zero3, mats, sc, xd)
    oc = off[_F_TAUC]
    ow = off[_F_TAUW]
    for j in range(nw):
        row[oc + j] = tau[j]
        row[ow + j] = xd[o_h + j]
    up = piezo_input(psi, zero3, Kp, sc[SC_UPMAX])
    d = disturbance_torque(t, sc, d_const)
    H = total_momentum_B(omega, psi, h_w, J_b, delta, G)
    s0, s1, s2 = x[0], x[1], x[2]
    ss = s0 * s0 + s1 * s1 + s2 * s2
    sh = s0 * H[0] + s1 * H[1] + s2 * H[2]
    c1 = 4.0 * (1.0 - ss)
    q = 1.0 / ((1.0 + ss) * (1.0 + ss))
    HN0 = H[0] + q * (8.0 * (s0 * sh - ss * H[0]) + c1 * (s1 * H[2] - s2 * H[1]))
    HN1 = H[1] + q * (8.0 * (s1 * sh - ss * H[1]) + c1 * (s2 * H[0] - s0 * H[2]))
    HN2 = H[2] + q * (8.0 * (s2 * sh - ss * H[2]) + c1 * (s0 * H[1] - s1 * H[0]))
    o = off[_F_HN]
    row[o] = HN0
    row[o + 1] = HN1
    row[o + 2] = HN2
    for i in range(3):
        acc = 0.0
        for j in range(nw):
            acc += -G[i, j] * xd[o_h + j]
        row[off[_F_UDEL] + i] = acc
        row[off[_F_UP] + i] = up[i]
        row[off[_F_D] + i] = d[i]
        row[off[_F_LEDGER] + i] = x[n - 3 + i]
        row[off[_F_UC] + i] = u_c[i]
        row[off[_F_UCRAW] + i] = u_c_raw[i]
        row[off[_F_V] + i] = v[i]
        row[off[_F_VEFF] + i] = v_eff[i]
        row[off[_F_XI] + i] = xi_hat[i]


@njit(**_JIT)
def loop_step(t, x, tau, u_c, u_c_raw, v, v_eff, xi_hat, log_row, n_sub, dt, mats, sc, off, R, buf, y):
    """One inner period of the closed loop after the controller update, in one compiled call.

    1. if ``log_row >= 0``: log the sample ``(t, x, tau)`` and the controller signals
       ``u_c, u_c_raw, v, v_eff, xi_hat`` into ``R[log_row]`` (:func:`log_sample`);
    2. if ``n_sub > 0``: ``n_sub`` RK4 steps of ``dt`` in place on ``x`` with ``tau`` held
       (:func:`~flexsat.dynamics.model.rk4_advance`; zero external piezo input and user torque);
    3. write the measurement of the (new) state into ``y``, ``[sigma | omega | eta | eta_dot | h_w | Omega]``.

    Returns the number of shadow-set switches ``n_sw`` of the RK4 steps, or ``-1 - n_sw`` if the
    state became non-finite (an integer: returning an array would cost a boxing per call).
    ``buf`` is the RK4 scratch (``RK4_BUFFER_ROWS`` rows); its first row doubles as the scratch of
    :func:`log_sample` (used before the RK4 steps overwrite it).
    """
    G = mats[6]
    Iw = mats[7]
    nm = mats[2].shape[0]
    nw = G.shape[1]
    n = x.shape[0]
    if log_row >= 0:
        log_sample(t, x, tau, u_c, u_c_raw, v, v_eff, xi_hat, mats, sc, off, R[log_row], buf[0])
    nsw = 0
    if n_sub > 0:
        zero3 = np.zeros(3)
        nsw = rk4_advance(t, x, dt, n_sub, tau, zero3, zero3, mats, sc, buf)
    ok = True
    for i in range(n):
        if not np.isfinite(x[i]):
            ok = False
    o_h = 6 + 2 * nm
    for i in range(o_h + nw):
        y[i] = x[i]
    Om = wheel_speed(x[3:6], x[o_h:o_h + nw], G, Iw)
    for j in range(nw):
        y[o_h + nw + j] = Om[j]
    return nsw if ok else -1 - nsw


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
    RK4 steps with ``tau_cmd`` held (spec §8). A non-finite state stops the run (the log keeps the
    samples before it). The logging, the RK4 steps and the next measurement are one compiled call
    (:func:`loop_step`) writing into one preallocated log matrix; the Python side only builds the
    :class:`~flexsat.control.base.Measurement` and calls the controller.
    """
    from flexsat.control.base import Measurement

    t_wall0 = time.perf_counter()
    with single_threaded_blas():
        plant = build_plant(scenario)
        if controller is None:
            controller = build_controller(scenario)
            if controller is not None and record_qps and hasattr(controller, "record_qps"):
                controller.record_qps = True
    L = plant.layout
    cfg, simc = scenario.controller, scenario.sim
    dt_c = cfg.dt_c
    n_sub = _ratio(dt_c, simc.dt, "sim.dt")
    n_inner = int(round(simc.t_final / dt_c))
    log_every = _ratio(simc.dt_log, dt_c, "sim.dt_log") if simc.dt_log > dt_c else 1
    n_log = n_inner // log_every + 1
    nw, nm = L.n_wheels, L.n_modes
    widths = _log_widths(nm, nw, L.dc_motor)
    off = _log_offsets(widths)
    R = np.zeros((n_log, int(off[-1])))
    mats, sc, buf = plant.mats, plant.sc, np.empty((RK4_BUFFER_ROWS, L.size))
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
    loop_step(0.0, x, tau, *ctl, -1, 0, dt, mats, sc, off, R, buf, y)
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
        row = -1
        if k % log_every == 0:
            row = j
            j += 1
        last = k == n_inner
        y = empty(n_y)  # fresh: the controller may keep the arrays of its measurements
        nsw = loop_step(t, x, tau, *ctl, row, 0 if last else n_sub, dt, mats, sc, off, R, buf, y)
        if last:
            break
        finite = nsw >= 0
        if not finite:
            nsw = -1 - nsw
        switched = nsw > 0
        n_switches += nsw
        if not finite:
            log.warning("state became non-finite at t = %.3f s; stopping the run", t + dt_c)
            break
    R = R[:j]
    rec = {name: np.ascontiguousarray(R[:, off[i]:off[i + 1]]) for i, name in enumerate(_LOG_FIELDS)}
    rec["t"] = rec["t"][:, 0].copy()

    sig = rec["sigma_BN"]
    if len(sig):
        e_rad, err_rad = attitude_columns(sig)
        euler, err = np.rad2deg(e_rad), np.rad2deg(err_rad)
    else:
        euler, err = np.zeros((0, 3)), np.zeros(0)
    mpc = _mpc_columns(mpc_rows)
    res = SimResult(
        scenario=scenario, euler_deg=euler, att_error_deg=err, mpc=mpc, n_switches=n_switches,
        wall_time=time.perf_counter() - t_wall0,
        provenance=dict(flexsat_version=__version__, scenario_name=scenario.name, created_unix=time.time()),
        **rec,
    )
    if controller is not None and getattr(controller, "recorded_qps", None) is not None:
        res.qps = controller.recorded_qps
    log.info("simulated %s: %.1f s in %.2f s wall", scenario.name, simc.t_final, res.wall_time)
    return res


def _mpc_columns(rows) -> dict:
    if not rows:
        return {k: np.zeros(0) for k in ("t", "status", "iterations", "active_set_size", "branch", "solve_time", "V", "lyapunov_active")}
    return dict(
        t=np.array([r.t for r in rows], float),
        status=np.array([STATUS_CODES.get(r.status, 9) for r in rows], np.int64),
        iterations=np.array([r.iterations for r in rows], np.int64),
        active_set_size=np.array([r.active_set_size for r in rows], np.int64),
        branch=np.array([r.branch for r in rows], np.int64),
        solve_time=np.array([r.solve_time for r in rows], float),
        V=np.array([r.V for r in rows], float),
        lyapunov_active=np.array([bool(r.lyapunov_active) for r in rows], bool),
    )
