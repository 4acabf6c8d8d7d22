"""The loop kernels of the closed loop: what one inner period does after the controller's update, compiled.

One floor below both drivers of the loop, the Python driver :func:`flexsat.sim.simulate` and the
compiled periods :mod:`flexsat.fused`, so that both call the same kernels and neither imports the
other's floor (``tests/test_architecture.py``): the log layout (:data:`LOGGED_SIGNALS`,
:class:`LogLayout`, :func:`log_layout`), the reference sampled on the update grid
(:class:`ReferenceGrid`), the run's constant data (:class:`LoopRun`), the flight software's error
block (:func:`measure_error`), one logged sample (:func:`log_sample`), one period
(:func:`loop_step`: log, RK4 steps, checks, next measurement) and the attitude columns computed from
the log afterwards (:func:`attitude_columns`). docs/model.md §8 describes the loop's execution.
"""

from __future__ import annotations

from collections import namedtuple
from typing import NamedTuple

import numpy as np
from numba import njit

from flexsat import signals
from flexsat.attitude import mrp_principal_angle, mrp_to_euler321
from flexsat.dynamics.model import (
    N_DIAG_EXTRA,
    N_ENV,
    N_EXT,
    diagnostics_into,
    disturbance_torque,
    tachometer_into,
    environment_inputs_into,
    environment_into,
    imbalance_torque,
    motor_voltage,
    piezo_input,
    rk4_advance,
    speed_gate_into,
    wheel_speed,
    wheel_torques_into,
)
from flexsat.guidance.tracking import TRACKING_SIZE, mrp_set_switched, tracking_error_into
from flexsat.jit import KERNEL, by_reference

__all__ = ["DIVERGED_TURN_PER_STEP", "LOOP_OK", "LOOP_NONFINITE", "LOOP_DIVERGED", "LOOP_STATUS_NAMES",
           "SWITCH_COUNT_MASK", "LOOP_STATUS_BIT", "LOOP_STATUS_MASK", "ERROR_SWITCH_BIT", "LoopCode",
           "loop_code_fields", "LOGGED_SIGNALS", "LogLayout", "log_layout", "ReferenceGrid", "measure_error",
           "log_sample", "ERROR_BLOCK", "MeasurementLayout", "measurement_layout", "LoopRun", "loop_step",
           "attitude_columns"]

#: A run has diverged when the hub turns more than this per RK4 step (``|omega| dt``, rad): the fixed
#: step no longer resolves the motion, so nothing after that point means anything.
DIVERGED_TURN_PER_STEP = 0.5

# The code loop_step returns (one integer: a tuple would cost a boxing per call from Python), by name:
# ``code & SWITCH_COUNT_MASK`` the shadow-set switches of its RK4 steps, ``(code >> LOOP_STATUS_BIT) &
# LOOP_STATUS_MASK`` the status of the new state (LOOP_OK, LOOP_NONFINITE, LOOP_DIVERGED) and ``code >>
# ERROR_SWITCH_BIT`` whether the regulated error switched its MRP set (loop_code_fields splits it in Python).
LOOP_OK, LOOP_NONFINITE, LOOP_DIVERGED = 0, 1, 2
#: The run status of each loop status but LOOP_OK (:data:`flexsat.sim.STATUSES`).
LOOP_STATUS_NAMES = {LOOP_NONFINITE: "nonfinite", LOOP_DIVERGED: "diverged"}
SWITCH_COUNT_MASK = (1 << 32) - 1
LOOP_STATUS_BIT = 32
LOOP_STATUS_MASK = 3
ERROR_SWITCH_BIT = 34
_LOOP_OK, _LOOP_NONFINITE, _LOOP_DIVERGED = LOOP_OK, LOOP_NONFINITE, LOOP_DIVERGED
_LOOP_STATUS = LOOP_STATUS_NAMES
_SWITCH_MASK = SWITCH_COUNT_MASK
_ERROR_SWITCH_BIT = ERROR_SWITCH_BIT


class LoopCode(NamedTuple):
    """The fields of :func:`loop_step`'s code: ``switches`` (shadow-set switches of the RK4 steps),
    ``status`` (:data:`LOOP_OK`, :data:`LOOP_NONFINITE`, :data:`LOOP_DIVERGED`), ``error_switched``."""

    switches: int
    status: int
    error_switched: bool


def loop_code_fields(code: int) -> LoopCode:
    """The :class:`LoopCode` of a code of :func:`loop_step`."""
    return LoopCode(code & SWITCH_COUNT_MASK, (code >> LOOP_STATUS_BIT) & LOOP_STATUS_MASK,
                    (code >> ERROR_SWITCH_BIT) != 0)

#: The signals the compiled loop logs (all of :data:`flexsat.signals.SIM_SIGNALS` but the Euler
#: angles and the attitude error, computed from ``sigma_BN`` and ``sigma_BR`` afterwards), in the
#: column order of the log matrix.
LOGGED_SIGNALS = tuple(sg for sg in signals.SIM_SIGNALS if sg.name not in ("euler_deg", "att_error_deg"))
_LOGGED_NAMES = tuple(sg.name for sg in LOGGED_SIGNALS)

#: Column offset of each logged signal in a row of the log matrix (a numba-compatible NamedTuple;
#: built by :func:`log_layout`), plus ``width``, the row width.
LogLayout = namedtuple("LogLayout", _LOGGED_NAMES + ("width",))

# the kernel copies the state into the row in one block and lets diagnostics_into write its block
_STATE_BLOCK = ("sigma_BN", "omega_BN_B", "eta", "eta_dot", "h_w", "i_a", "ledger_N", "friction_stribeck",
                "theta_w")  # the order of x
_DIAG_BLOCK = ("Omega", "H_N", "H_norm", "E_kin", "E_pot", "E_mag")  # the order of diagnostics_into
for _blk in (_STATE_BLOCK, _DIAG_BLOCK):
    _i = _LOGGED_NAMES.index(_blk[0])
    assert _LOGGED_NAMES[_i:_i + len(_blk)] == _blk, "signals table and the compiled log disagree"


def log_layout(n_modes: int, n_wheels: int, dc_motor: bool, jitter: bool = False, stribeck: bool = False) -> LogLayout:
    """Offsets of :data:`LOGGED_SIGNALS` in a log row (widths from :func:`flexsat.signals.width`)."""
    off, o = [], 0
    for sg in LOGGED_SIGNALS:
        off.append(o)
        o += signals.width(sg, n_modes, n_wheels, dc_motor, jitter, stribeck)
    return LogLayout(*off, o)


class ReferenceGrid(NamedTuple):
    """The reference sampled on the inner-update grid ``t_k = k dt_c`` (built once per run by
    :func:`simulate` from :meth:`flexsat.guidance.Reference.sample`; nominal data only).

    sigma_RN, omega_RN_N, domega_RN_N : (n_inner + 1, 3) (``(1, 3)`` zeros when regulating).
    on : whether the loop computes the tracking error (false: regulation, ``sigma_BR = sigma_BN``
    copied, no other work).
    """

    sigma_RN: np.ndarray
    omega_RN_N: np.ndarray
    domega_RN_N: np.ndarray
    on: bool


@by_reference
@njit(**KERNEL)
def measure_error(x, ref, k, y_prev, y, o):
    """Write the flight-software block ``[sigma_BR | omega_BR_B | omega_RN_B | domega_RN_B | sigma_RN |
    omega_RN_N]`` of the state ``x`` at grid index ``k`` into ``y[o:o + 18]``
    (:func:`flexsat.guidance.tracking.tracking_error_into` with the :class:`ReferenceGrid` ``ref``);
    returns whether ``sigma_BR``'s MRP set switched against ``y_prev[o:o + 3]``
    (:func:`~flexsat.guidance.tracking.mrp_set_switched`). When ``ref.on`` is false: the
    attitude and rate copied, zeros, and no switch (the caller uses the plant's flag).
    """
    if ref.on:
        tracking_error_into(x[0:3], x[3:6], ref.sigma_RN[k], ref.omega_RN_N[k], ref.domega_RN_N[k], y[o:o + 12])
        for i in range(3):
            y[o + 12 + i] = ref.sigma_RN[k, i]
            y[o + 15 + i] = ref.omega_RN_N[k, i]
        return mrp_set_switched(y_prev[o:o + 3], y[o:o + 3])
    for i in range(3):
        y[o + i] = x[i]
        y[o + 3 + i] = x[3 + i]
    for i in range(6, 18):
        y[o + i] = 0.0
    return False


@by_reference
@njit(**KERNEL)
def log_sample(t, x, tau, mtb, u_c, u_c_raw, v, v_eff, xi_hat, trk, m, lay, row, xd, ml):
    """Write the logged signals of one sample into ``row`` (offsets ``lay``, a :class:`LogLayout`).

    At time ``t``, state ``x`` and held wheel command ``tau``: the state, the plant diagnostics
    (:func:`~flexsat.dynamics.model.diagnostics_into`: wheel speeds, ``H_N``, ``|H_N|``, energies),
    the current-loop voltage (:func:`~flexsat.dynamics.model.motor_voltage`) and the electrical
    power ``sum_i e_i i_i`` (dc_motor, docs/model.md §2.3), the net wheel torque
    ``tau_w = h_w_dot`` (:func:`~flexsat.dynamics.model.wheel_torques_into`, written into the scratch
    ``xd``), the body torque ``u_delivered = -G tau_w``, the piezo input ``u_p`` (docs/model.md §2.4),
    ``d(t)`` (docs/model.md §2.6), the environment torques and field (:func:`~flexsat.dynamics.model.environment_into`)
    with the magnetorquer dipole ``mtb`` (in B), the controller signals passed in and the tracking block ``trk``
    of the sample's measurement (:func:`measure_error`: ``sigma_BR``, ``omega_BR_B``, ``sigma_RN``). ``tau_w``
    is that of the speed-gated command (:func:`~flexsat.dynamics.model.speed_gate_into`) when ``Omega_max`` is
    finite. With the wheel imbalance the wheel angles (in the state block) and its torque ``T_jit``
    (:func:`~flexsat.dynamics.model.imbalance_torque`).
    """
    nw = ml.n_wheels
    n = x.shape[0]
    o_h = ml.h_w  # (the state's blocks: ml, a MeasurementLayout)
    zero3 = np.zeros(3)
    # the calls that take the model first, in one block (its reference counts then cancel)
    diagnostics_into(x, m, row[lay.Omega:lay.Omega + nw + N_DIAG_EXTRA])
    taug = tau
    if m.Omega_max < np.inf:
        taug = np.empty(nw)
        speed_gate_into(x, tau, m, taug)
    env_on = m.env_on
    ext = zero3  # unused by derivative_into without an environment (its torques and field are logged as zeros)
    env = zero3
    if env_on:
        ext = np.empty(N_EXT)
        environment_inputs_into(t, mtb, m, ext)
    wheel_torques_into(t, x, taug, m, xd)  # tau_w = h_w_dot of the derivative
    if env_on:
        env = np.empty(N_ENV)
        environment_into(t, x, mtb, m, env)
    up = piezo_input(x[ml.eta_dot:o_h], zero3, m.K_p, m.up_max)
    d = disturbance_torque(t, m)
    G = m.G
    if m.dc_motor:
        Om = wheel_speed(x[ml.omega_BN_B:ml.omega_BN_B + 3], x[o_h:o_h + nw], G, m.I_w)
        e = motor_voltage(Om, x[ml.i_a:ml.i_a + nw], tau, m)
        oe = lay.voltage
        P = 0.0
        for j in range(nw):
            row[oe + j] = e[j]
            P += e[j] * x[ml.i_a + j]  # electrical power sum_i e_i i_i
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
        row[lay.sigma_BR + i] = trk[i]
        row[lay.omega_BR_B + i] = trk[3 + i]
        row[lay.sigma_RN + i] = trk[12 + i]
        row[lay.m_mtb + i] = mtb[i]
    for i in range(3):
        if env_on:
            row[lay.T_env + i] = env[i]
            row[lay.T_mtb + i] = env[3 + i]
            row[lay.B_B + i] = env[6 + i]
        else:
            row[lay.T_env + i] = 0.0
            row[lay.T_mtb + i] = 0.0
            row[lay.B_B + i] = 0.0
    if m.jit_on:
        T = imbalance_torque(x, m, o_h, n - nw)
        for i in range(3):
            row[lay.T_jit + i] = T[i]


#: Length of the flight-software block of the measurement vector (:func:`measure_error`).
ERROR_BLOCK = TRACKING_SIZE + 6


class MeasurementLayout(NamedTuple):
    """Offsets of the blocks of the loop's measurement vector ``y`` (built with the plant by
    :func:`measurement_layout` from its modes and wheels; a numba-compatible NamedTuple the kernels read by name):
    ``[sigma_BN (3) | omega_BN_B (3) | eta (N) | eta_dot (N) | h_w (n) | Omega (n) | error block
    (:data:`ERROR_BLOCK`: sigma_BR | omega_BR_B | omega_RN_B | domega_RN_B | sigma_RN | omega_RN_N)]``, ``size``
    its length. The first five blocks are those of the plant state ``x`` (docs/model.md §2.8, the state table),
    whose motor currents follow at ``i_a``; ``n_modes``, ``n_wheels`` the block widths."""

    sigma_BN: int
    omega_BN_B: int
    eta: int
    eta_dot: int
    h_w: int
    Omega: int
    error: int
    size: int
    i_a: int
    n_modes: int
    n_wheels: int


def measurement_layout(n_modes: int, n_wheels: int) -> MeasurementLayout:
    """The :class:`MeasurementLayout` of a plant with ``n_modes`` modes and ``n_wheels`` wheels."""
    nm, nw = int(n_modes), int(n_wheels)
    h_w = 6 + 2 * nm
    error = h_w + 2 * nw
    return MeasurementLayout(sigma_BN=0, omega_BN_B=3, eta=6, eta_dot=6 + nm, h_w=h_w, Omega=h_w + nw, error=error,
                             size=error + ERROR_BLOCK, i_a=h_w + nw, n_modes=nm, n_wheels=nw)


class LoopRun(NamedTuple):
    """The per-run data of :func:`loop_step`, passed as one :class:`~flexsat.handles.RunHandle`.

    model : the truth :class:`~flexsat.dynamics.model.PlantModel`.   layout : the :class:`LogLayout`.
    log : (n_log, layout.width) the log matrix, written in place.   rk4_buffer : (``RK4_BUFFER_ROWS``, n)
    RK4 scratch.   reference : the :class:`ReferenceGrid`.   x : (n,) the plant state, advanced in
    place.   dt : the RK4 step, s.   meas_layout : the :class:`MeasurementLayout` of ``y``.
    """

    model: object
    layout: object
    log: np.ndarray
    rk4_buffer: np.ndarray
    reference: object
    x: np.ndarray
    dt: float
    meas_layout: object


@by_reference
@njit(**KERNEL)
def loop_step(t, tau, mtb, u_c, u_c_raw, v, v_eff, xi_hat, log_row, n_sub, y_prev, y, k_ref, run):
    """One inner period of the closed loop after the controller update, in one compiled call.

    ``run`` is the :class:`~flexsat.handles.RunHandle` of the run's :class:`LoopRun` (the state ``x``,
    the model ``m``, the log ``R``, the RK4 scratch ``buf``, the reference ``ref`` and the step ``dt``
    below): one pointer to unbox per call instead of every array of the model.

    1. if ``log_row >= 0``: log the sample ``(t, x, tau)``, the controller signals
       ``u_c, u_c_raw, v, v_eff, xi_hat`` and the tracking block of ``x``'s measurement ``y_prev``
       into ``R[log_row]`` (:func:`log_sample`);
    2. if ``n_sub > 0``: ``n_sub`` RK4 steps of ``dt`` in place on ``x`` with ``tau`` and the magnetorquer
       dipole ``mtb`` (in B) held (:func:`~flexsat.dynamics.model.rk4_advance`; zero external piezo input and
       user torque);
    3. write the measurement of the (new) state into ``y``, ``[sigma | omega | eta | eta_dot | h_w | Omega |
       tracking block]``, the tracking block against the reference at grid index ``k_ref``
       (:func:`measure_error`, the flight software's side).

    Returns ``n_sw + (status << 32) + (switched << 34)``: ``n_sw`` shadow-set switches of the RK4
    steps, the status of the new state, 0 finite, 1 non-finite, 2 diverged (``|omega| dt >
    DIVERGED_TURN_PER_STEP``) and whether the MRP set of the regulated error switched (tracking:
    :func:`measure_error`; regulation: ``n_sw > 0``, the plant's own switch) (an integer: returning
    a tuple would cost a boxing per call). ``buf`` is the RK4 scratch
    (``RK4_BUFFER_ROWS`` rows); its first row doubles as the scratch of :func:`log_sample`.
    """
    p = run.payload
    m, lay, R, buf, ref, x, dt, ml = p.model, p.layout, p.log, p.rk4_buffer, p.reference, p.x, p.dt, p.meas_layout
    G = m.G
    nw = ml.n_wheels
    n = x.shape[0]
    o_e = ml.error
    if log_row >= 0:
        log_sample(t, x, tau, mtb, u_c, u_c_raw, v, v_eff, xi_hat, y_prev[o_e:o_e + ERROR_BLOCK], m, lay, R[log_row],
                   buf[0], ml)
    nsw = 0
    if n_sub > 0:
        zero3 = np.zeros(3)
        nsw = rk4_advance(t, x, dt, n_sub, tau, zero3, zero3, mtb, m, buf)
    status = LOOP_OK
    for i in range(n):
        if not np.isfinite(x[i]):
            status = LOOP_NONFINITE
    if status == 0:
        ww = x[3] * x[3] + x[4] * x[4] + x[5] * x[5]
        if ww * dt * dt > DIVERGED_TURN_PER_STEP * DIVERGED_TURN_PER_STEP:
            status = LOOP_DIVERGED
    o_h, o_w = ml.h_w, ml.omega_BN_B
    for i in range(ml.Omega):  # sigma | omega | eta | eta_dot | h_w: the state's first blocks
        y[i] = x[i]
    Om = wheel_speed(x[o_w:o_w + 3], x[o_h:o_h + nw], G, m.I_w)
    if m.wheel_faults is not None:  # the tachometers' readings (a tachometer fault, docs/fdir.md §1)
        tachometer_into(t + n_sub * dt, Om, m, Om)
    for j in range(nw):
        y[ml.Omega + j] = Om[j]
    sw = measure_error(x, ref, k_ref, y_prev, y, o_e)
    if not ref.on:
        sw = nsw > 0
    return nsw + (status << LOOP_STATUS_BIT) + ((1 if sw else 0) << ERROR_SWITCH_BIT)


@njit(**KERNEL)
def attitude_columns(sigma, sigma_err):
    """3-2-1 Euler angles of each row of ``sigma`` (``(n, 3)``) and the principal angle (radians) of each
    row of ``sigma_err`` (``(n,)``; the tracking error ``sigma_BR``, ``sigma_BN`` when regulating)."""
    n = sigma.shape[0]
    euler = np.empty((n, 3))
    err = np.empty(n)
    for k in range(n):
        e = mrp_to_euler321(sigma[k])
        euler[k, 0] = e[0]
        euler[k, 1] = e[1]
        euler[k, 2] = e[2]
        err[k] = mrp_principal_angle(sigma_err[k])
    return euler, err

