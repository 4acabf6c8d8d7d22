"""Compiled periods of the closed loop: the periods of any controller with a compiled update
(:mod:`flexsat.control.compiled`), its outer steps included, run in one compiled call instead of one Python
iteration each (:func:`flexsat.sim.simulate`).

A period is the controller's compiled update (``controller_update``, the kernel of its
:class:`~flexsat.control.compiled.CompiledUpdate`, on the views :func:`~flexsat.control.compiled.measurement_view`
of the measurement) and the compiled :func:`~flexsat.loop.loop_step` (on estimates the compiled
:func:`~flexsat.navigation.navigator.navigation_step` first): the kernels the Python driver calls for a
controller's period, with the controller's update being the same kernel its Python ``update`` calls (the
built-in hybrid: :func:`~flexsat.control.hybrid.hybrid_update`). The loop hands a period back to the Python
driver for a magnetorquer update, a switch of the MRP set (the controller's shadow-set handling), a used-up
noise block, an update the kernel returns ``UPDATE_PYTHON`` for (an MPC step while the LMPC is not compiled,
QP data the solver rejected: the Python ``update`` raises its error), the final sample or a stopped run. The
MPC records go into a preallocated array (rows of :data:`~flexsat.control.compiled.MPC_RECORD_FIELDS`) that
the loop turns into the columns of ``SimResult.mpc``.

One module per controller kernel: numba links the kernel a compiled function calls into that function's
cache entry, so the periods of each kernel are their own functions. This file's functions call the built-in
hybrid's kernel; :func:`periods_for` gives those of any other kernel from a copy of this file with the one
import of ``controller_update`` replaced (written once into :func:`generated_dir`, named by a hash of the
sources it depends on, so the copy and its numba cache entries are never stale; docs/model.md §8).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flexsat.control.compiled import UPDATE_PYTHON, UPDATE_RECORDED, measurement_view
from flexsat.control.fdir import fdir_step
from flexsat.control.hybrid import hybrid_update as controller_update
from flexsat.jit import KERNEL
from flexsat.loop import LOOP_STATUS_BIT, LOOP_STATUS_MASK, SWITCH_COUNT_MASK, loop_step
from flexsat.navigation.navigator import navigation_step

__all__ = ["fused_periods", "fused_periods_nav", "periods_for", "generated_dir"]


@njit(**KERNEL)
def _bad_output(tau):
    for j in range(tau.shape[0]):
        if not np.isfinite(tau[j]):
            return True
    return False


@njit(**KERNEL)
def fused_periods(k0, k_stop, j, log_every, dt_c, k_last, n_sub, y, mtb, run, state, out, check_out, recs, irec,
                  fd=None):
    """Periods ``k0 .. k_stop - 1`` of the closed loop with truth feedback, in one compiled call: exactly what
    :func:`~flexsat.sim.simulate`'s Python driver does in those periods (the same kernels in the same order),
    when none of them has a magnetorquer update or the final sample (the caller chooses ``k_stop`` so) and the
    measurement ``y`` of ``x_k0`` did not switch its MRP set.

    ``j`` is the next log row (logged when ``k % log_every == 0``); ``state`` and ``out`` the controller's
    kernel state and :class:`~flexsat.control.compiled.ControlArrays`; a record it writes goes into row ``irec``
    of ``recs`` (then ``irec + 1``; a full array stops the call). With ``check_out`` (a user's kernel) a
    non-finite wheel command stops the call after its period (``bad``). Stops early after a period whose new
    state switched the regulated error's MRP set or is not finite / diverged, and before an update the kernel
    hands back (``UPDATE_PYTHON``: ``handed``, the caller runs that period in Python). ``fd``: the FDIR step's
    :class:`~flexsat.control.fdir.FdirModel` (after each update, on the command; ``None``: none). Returns ``(periods
    done, next log row, shadow switches, last code of loop_step, measurement of the new state, next record
    row, handed, bad)``."""
    n_sw = 0
    code = 0
    bad = False
    handed = False
    ml = run.payload.meas_layout
    k = k0
    while k < k_stop:
        if irec >= recs.shape[0]:
            break
        c = controller_update(state, k * dt_c, measurement_view(y, ml, False), out, recs[irec])
        if c == UPDATE_PYTHON:
            handed = True
            break
        if c == UPDATE_RECORDED:
            irec += 1
        fdir_step(fd, k * dt_c, y[ml.omega_BN_B:ml.omega_BN_B + 3], y[ml.Omega:ml.error], out.tau_cmd)
        row = -1
        if k % log_every == 0:
            row = j
            j += 1
        y_next = np.empty(y.shape[0])
        code = loop_step(k * dt_c, out.tau_cmd, mtb, out.u_c, out.u_c_raw, out.v, out.v_eff, out.xi_hat, row,
                         n_sub, y, y_next, k + 1 if k < k_last else k_last, run)
        y = y_next
        k += 1
        n_sw += code & SWITCH_COUNT_MASK
        if check_out and _bad_output(out.tau_cmd):
            bad = True
            break
        if (code >> LOOP_STATUS_BIT) != 0:
            break
    return k - k0, j, n_sw, code, y, irec, handed, bad


@njit(**KERNEL)
def fused_periods_nav(k0, k_stop, j, log_every, dt_c, k_last, n_sub, y, y_est, mtb, run, state, out, check_out,
                      nav, recs, irec, fd=None):
    """:func:`fused_periods` with the controller on estimates: each period starts with the navigation step
    (:func:`flexsat.navigation.navigator.navigation_step` on the truth ``y`` and the previous command
    ``out.u_c``, writing a fresh estimate) and the controller runs on the estimate, the FDIR step on the
    estimate's gyro and tachometers (the navigation's noisy ones). Also stops after a period whose navigation
    step used up a noise block (the caller refills it), and *before* the controller's update
    when the estimate switched its MRP set or the kernel hands the update back: then the returned ``nav_done``
    is true and the caller goes on with that period's update (``handed`` tells which). Returns ``(periods done,
    next log row, shadow switches, last code of loop_step, truth measurement, estimate, nav_done, refill, next
    record row, handed, bad)``."""
    n_sw = 0
    code = 0
    ml = run.payload.meas_layout
    k = k0
    nav_done = False
    refill = False
    handed = False
    bad = False
    while k < k_stop:
        if irec >= recs.shape[0]:
            break
        row = -1
        if k % log_every == 0:
            row = j
        y_new = np.empty(y_est.shape[0])
        c = navigation_step(k, y, out.u_c, k if k < k_last else k_last, y_est, y_new, row, nav)
        y_est = y_new
        refill = c > 1
        if (c & 1) == 1:
            nav_done = True
            break
        u = controller_update(state, k * dt_c, measurement_view(y_est, ml, False), out, recs[irec])
        if u == UPDATE_PYTHON:
            nav_done = True
            handed = True
            break
        if u == UPDATE_RECORDED:
            irec += 1
        fdir_step(fd, k * dt_c, y_est[ml.omega_BN_B:ml.omega_BN_B + 3], y_est[ml.Omega:ml.error], out.tau_cmd)
        if row >= 0:
            j += 1
        y_next = np.empty(y.shape[0])
        code = loop_step(k * dt_c, out.tau_cmd, mtb, out.u_c, out.u_c_raw, out.v, out.v_eff, out.xi_hat, row,
                         n_sub, y, y_next, k + 1 if k < k_last else k_last, run)
        y = y_next
        k += 1
        n_sw += code & SWITCH_COUNT_MASK
        if check_out and _bad_output(out.tau_cmd):
            bad = True
            break
        if ((code >> LOOP_STATUS_BIT) & LOOP_STATUS_MASK) != 0 or refill:
            break
    return k - k0, j, n_sw, code, y, y_est, nav_done, refill, irec, handed, bad


# ------------------------------------------------------------------------------------------------
# the periods of other kernels: a copy of this file per kernel
# ------------------------------------------------------------------------------------------------

_THIS_IMPORT = "from flexsat.control.hybrid import hybrid_update as controller_update\n"
_LOADED: dict = {}


def generated_dir():
    """The folder of the generated period modules: ``$FLEXSAT_PERIODS_DIR``, else ``flexsat-periods`` in
    ``$NUMBA_CACHE_DIR`` if set, else in ``$XDG_CACHE_HOME`` (``~/.cache``)."""
    import os
    from pathlib import Path

    d = os.environ.get("FLEXSAT_PERIODS_DIR", "").strip()
    if d:
        return Path(d)
    base = os.environ.get("NUMBA_CACHE_DIR", "").strip() or os.environ.get("XDG_CACHE_HOME", "").strip()
    return Path(base or Path.home() / ".cache") / "flexsat-periods"


def _source_stamp(module) -> str:
    """The stamp of the kernel's module: flexsat's import-closure stamp for a flexsat module, else the SHA-256 of
    the module's file and of the flexsat closure of this file (what the copy imports besides the kernel)."""
    import hashlib
    from pathlib import Path

    from flexsat import jit

    f = Path(getattr(module, "__file__", "") or "")
    if f.is_file() and jit._in_package(f):
        return jit.closure_stamp(f.resolve())
    return hashlib.sha256(f.read_bytes() if f.is_file() else repr(module).encode()).hexdigest()


def periods_for(kernel):
    """``(fused_periods, fused_periods_nav)`` calling ``kernel`` as the controller's update: this module's own
    for the built-in hybrid's kernel, else those of a generated copy of this file (imported, and written first
    if absent) whose name hashes this file's import closure, the kernel's module's sources and its name."""
    if kernel is controller_update:
        return fused_periods, fused_periods_nav
    import hashlib
    import importlib.util
    import os
    import sys
    from pathlib import Path

    from flexsat import jit

    py = getattr(kernel, "py_func", None)
    mod_name, name = getattr(py, "__module__", None), getattr(py, "__name__", None)
    module = sys.modules.get(mod_name) if mod_name else None
    if py is None or module is None or getattr(module, name, None) is not kernel:
        raise TypeError(f"a compiled update must be a module-level numba @njit function, got {kernel!r}")
    key = (mod_name, name)
    if key in _LOADED:
        return _LOADED[key]
    this = Path(__file__).resolve()
    src = this.read_text(encoding="utf-8")
    stamps = f"{jit.closure_stamp(this)} {_source_stamp(module)} {mod_name}:{name}"
    digest = hashlib.sha256(stamps.encode()).hexdigest()[:16]
    text = (f"# generated by flexsat.fused.periods_for: the compiled periods of {mod_name}:{name} (do not edit)\n"
            f"# stamps: {stamps}\n"
            + src.replace(_THIS_IMPORT, f"from {mod_name} import {name} as controller_update\n"))
    safe = "".join(ch if ch.isalnum() else "_" for ch in f"{mod_name}_{name}")[:80]
    folder = generated_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"flexsat_periods_{safe}_{digest}.py"
    if not path.is_file() or path.read_text(encoding="utf-8") != text:
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    gen_name = path.stem
    spec = importlib.util.spec_from_file_location(gen_name, path)
    gen = importlib.util.module_from_spec(spec)
    sys.modules[gen_name] = gen
    spec.loader.exec_module(gen)
    _LOADED[key] = (gen.fused_periods, gen.fused_periods_nav)
    return _LOADED[key]
