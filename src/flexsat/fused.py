"""Compiled periods of the closed loop: the built-in hybrid controller's periods, MPC steps included,
run in one compiled call instead of one Python iteration each (:func:`flexsat.sim.simulate`).

In such a period the Python loop only builds the measurement, calls
:meth:`flexsat.control.hybrid.HybridController.update` (which runs the compiled LMPC step
:func:`~flexsat.control.lmpc.lmpc_step_at_state` every ``t_s / dt_c`` updates and the compiled
:func:`~flexsat.control.hybrid.inner_update`), and calls the compiled :func:`~flexsat.loop.loop_step`
(and, on estimates, the compiled :func:`~flexsat.navigation.navigator.navigation_step` first).
:func:`fused_periods` and :func:`fused_periods_nav` call the same kernels on the same arrays in the
same order, so a run is bit-identical either way (``simulate(..., fused=False)`` is the reference,
``tests/test_sim_fused.py``); the MPC records go into a preallocated array (rows of
:data:`~flexsat.control.lmpc.REC_SIZE`, :class:`~flexsat.control.lmpc.LMPCRun`) that the loop turns into
the columns of ``SimResult.mpc``. The loop leaves them for whatever needs Python: a magnetorquer
update, a switch of the MRP set (the controller's shadow-set handling), a used-up noise block, QP data
the solver rejects (the Python path raises its error), an MPC step while the LMPC is not compiled
(``record_qps``, another QP backend), the final sample or a stopped run.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flexsat.control.hybrid import inner_update
from flexsat.control.lmpc import lmpc_step_at_state
from flexsat.navigation.navigator import navigation_step
from flexsat.loop import loop_step

__all__ = ["fused_periods", "fused_periods_nav"]

_JIT = dict(cache=True, error_model="numpy")


@njit(**_JIT)
def _hybrid_period(t, y_ctl, y, n_sub, k_ref, log_row, mtb, run, ctrl, v_real, robust):
    """Period ``t = k dt_c`` of the hybrid controller without an MPC step, compiled (:func:`fused_periods`):
    the controller's inner update on its measurement ``y_ctl`` (the truth ``y``, or the estimate) with
    :func:`flexsat.control.hybrid.inner_update` on the arrays :func:`flexsat.control.base.tracking_arrays`
    hands it, taken from the tracking block (with regulation it holds the same values as the attitude
    and zeros), the robust variant's ``v_real = v_eff + xi_hat``, then :func:`~flexsat.loop.loop_step` with the truth
    ``y`` as the previous measurement. Returns ``(packed output, next truth measurement, code)``."""
    m = run.payload.model
    nw = m.G.shape[1]
    nm = m.delta.shape[0]
    o_h = 6 + 2 * nm
    o_e = o_h + 2 * nw
    out = inner_update(ctrl, y_ctl[o_e:o_e + 3], y_ctl[3:6], y_ctl[6:6 + nm], y_ctl[6 + nm:o_h], y_ctl[o_h:o_h + nw],
                       y_ctl[o_e + 6:o_e + 9], y_ctl[o_e + 9:o_e + 12])
    if robust:
        for i in range(3):
            v_real[i] = out[nw + 9 + i] + out[nw + 12 + i]
    y_next = np.empty(y.shape[0])
    code = loop_step(t, out[0:nw], mtb, out[nw:nw + 3], out[nw + 3:nw + 6], out[nw + 6:nw + 9], out[nw + 9:nw + 12],
                     out[nw + 12:nw + 15], log_row, n_sub, y, y_next, k_ref, run)
    return out, y_next, code


@njit(**_JIT)
def _hybrid_mpc(t, y_ctl, run, lrun, v_real, robust, recs, irec):
    """The MPC step of :meth:`flexsat.control.hybrid.HybridController.update` at ``t``, compiled: ``v_prev``
    (a copy of the robust variant's ``v_real`` or of the held ``v``),
    :func:`~flexsat.control.lmpc.lmpc_step_at_state` on the measurement ``y_ctl`` (the arrays of
    :func:`flexsat.control.base.tracking_arrays`, as :func:`_hybrid_period`), the new ``v`` held, the
    record copied to row ``irec`` of ``recs``. Returns the step's input flags (0: done; otherwise
    nothing was held or recorded)."""
    p = run.payload
    m, st = p.model, p.state
    nw = m.G.shape[1]
    nm = m.delta.shape[0]
    o_h = 6 + 2 * nm
    o_e = o_h + 2 * nw
    v_prev = np.empty(3)
    src = v_real if robust else st.v_hold
    for i in range(3):
        v_prev[i] = src[i]
    flags = lmpc_step_at_state(lrun, t, m, y_ctl[o_e:o_e + 3], y_ctl[3:6], y_ctl[6:6 + nm], y_ctl[6 + nm:o_h],
                               y_ctl[o_h:o_h + nw], v_prev, st.u_prev, st.eso, p.eso_on, y_ctl[o_e + 6:o_e + 9],
                               y_ctl[o_e + 9:o_e + 12])
    if flags == 0:
        lp = lrun.payload
        for i in range(3):
            st.v_hold[i] = lp.v[i]
        for i in range(recs.shape[1]):
            recs[irec, i] = lp.rec[i]
    return flags


@njit(**_JIT)
def fused_periods(k0, k_stop, j, log_every, dt_c, k_last, n_sub, y, mtb, run, ctrl, v_real, robust, lrun, count,
                  ratio, mpc_ok, recs, irec):
    """Periods ``k0 .. k_stop - 1`` of the closed loop with the built-in hybrid controller and truth
    feedback, in one compiled call: exactly what :func:`simulate`'s Python loop of :func:`~flexsat.sim.simulate` does in those periods
    when none of them has a magnetorquer update or the final sample (the caller chooses ``k_stop`` so),
    and the measurement ``y`` of ``x_k0`` did not switch its MRP set (same kernels, same order, same
    arithmetic: bit-identical; ``tests/test_sim_fused.py``).

    ``j`` is the next log row (logged when ``k % log_every == 0``). The controller's update number of
    period ``k0`` is ``count``; an update with ``count % ratio == 0`` starts with the MPC step
    (:func:`_hybrid_mpc` on the :class:`~flexsat.control.lmpc.LMPCRun` handle ``lrun``, its record in row
    ``irec`` of ``recs``, then ``irec + 1``); without ``mpc_ok`` the call stops before such a period.
    Stops early after a period whose new state switched the regulated error's MRP set (the controller
    handles a switch in Python) or is not finite / diverged, and before a period whose MPC step's QP
    data the solver rejected (``mpc_err``: the caller runs it in Python). Returns ``(periods done, next
    log row, shadow switches, last code of loop_step, last packed controller output, measurement of the
    new state, next record row, mpc_err)``."""
    n_sw = 0
    code = 0
    out = np.empty(0)
    mpc_err = False
    k = k0
    while k < k_stop:
        if (count + k - k0) % ratio == 0:
            if not mpc_ok or irec >= recs.shape[0]:  # (a full record array: the Python path records it)
                break
            if _hybrid_mpc(k * dt_c, y, ctrl, lrun, v_real, robust, recs, irec) != 0:
                mpc_err = True
                break
            irec += 1
        row = -1
        if k % log_every == 0:
            row = j
            j += 1
        out, y, code = _hybrid_period(k * dt_c, y, y, n_sub, k + 1 if k < k_last else k_last, row, mtb, run, ctrl,
                                      v_real, robust)
        k += 1
        low = code & ((1 << 34) - 1)
        n_sw += low & ((1 << 32) - 1)
        if (low >> 32) != 0 or (code >> 34) != 0:
            break
    return k - k0, j, n_sw, code, out, y, irec, mpc_err


@njit(**_JIT)
def fused_periods_nav(k0, k_stop, j, log_every, dt_c, k_last, n_sub, y, y_est, u_c, mtb, run, ctrl, v_real, robust,
                      nav, lrun, count, ratio, mpc_ok, recs, irec):
    """:func:`fused_periods` with the controller on estimates: each period starts with the navigation
    step (:func:`flexsat.navigation.navigator.navigation_step` on the truth ``y`` and the previous
    command ``u_c``, writing a fresh estimate) and the controller runs on the estimate. Also stops
    after a period whose navigation step used up a noise block (the caller refills it), and *before*
    the controller's update when the estimate switched its MRP set or the MPC step's QP data were
    rejected: then the returned ``nav_done`` is true and the caller goes on with that period's update
    (``mpc_err`` tells which). Returns ``(periods done, next log row, shadow switches, last code of
    loop_step, last packed output, truth measurement, estimate, nav_done, refill, next record row,
    mpc_err)``."""
    n_sw = 0
    code = 0
    out = np.empty(0)
    nw = ctrl.payload.model.G.shape[1]
    k = k0
    nav_done = False
    refill = False
    mpc_err = False
    while k < k_stop:
        due = (count + k - k0) % ratio == 0
        if due and (not mpc_ok or irec >= recs.shape[0]):  # (a full record array: the Python path records it)
            break
        row = -1
        if k % log_every == 0:
            row = j
        y_new = np.empty(y_est.shape[0])
        c = navigation_step(k, y, u_c, k if k < k_last else k_last, y_est, y_new, row, nav)
        y_est = y_new
        refill = c > 1
        if (c & 1) == 1:
            nav_done = True
            break
        if due:
            if _hybrid_mpc(k * dt_c, y_est, ctrl, lrun, v_real, robust, recs, irec) != 0:
                nav_done = True
                mpc_err = True
                break
            irec += 1
        if row >= 0:
            j += 1
        out, y, code = _hybrid_period(k * dt_c, y_est, y, n_sub, k + 1 if k < k_last else k_last, row, mtb, run,
                                      ctrl, v_real, robust)
        u_c = out[nw:nw + 3]
        k += 1
        low = code & ((1 << 34) - 1)
        n_sw += low & ((1 << 32) - 1)
        if (low >> 32) != 0 or refill:
            break
    return k - k0, j, n_sw, code, out, y, y_est, nav_done, refill, irec, mpc_err
