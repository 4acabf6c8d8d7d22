"""The compiled-controller protocol: a controller whose update is a numba kernel runs inside the compiled periods.

Any controller may offer, besides its Python ``reset`` / ``update`` (:class:`flexsat.control.base.Controller`),
a compiled update: a method ``compiled_update()`` returning a :class:`CompiledUpdate`. The closed loop
(:func:`flexsat.sim.simulate`) then runs its periods in one compiled call each chunk
(:mod:`flexsat.fused`: the controller's kernel, the navigation step on estimates and
:func:`flexsat.loop.loop_step`), and drives it through its Python ``update`` only where the compiled periods
hand a period back (a switch of the MRP set, a magnetorquer update, the last sample, the kernel's
:data:`UPDATE_PYTHON`). The built-in :class:`~flexsat.control.hybrid.HybridController` offers one (its
``update`` calls the same kernel), and so may a user's controller (``controller.kind = "python"``;
docs/controllers.md, "A compiled controller"; :class:`CompiledController` builds the Python side from the
kernel alone).

Calling convention of the kernel (an ``@njit(cache=True)`` function of a module-level name)::

    code = update(state, t, meas, out, rec)

* ``state``: the controller's own data and memory, anything numba can type (a NamedTuple of arrays and
  scalars, or a :class:`~flexsat.handles.RunHandle` of one); the kernel updates its arrays in place.
  Options (gains, limits) belong there too.
* ``t``: the time of the update, s (``k dt_c``).
* ``meas``: a :class:`MeasurementArrays` (named inputs: the fields of
  :class:`~flexsat.control.base.Measurement` as float64 arrays, ``switched`` a bool).
* ``out``: a :class:`ControlArrays` (named outputs) the kernel writes in place: ``tau_cmd`` (n,) the wheel
  commands (required), ``u_c``, ``u_c_raw``, ``v``, ``v_eff``, ``xi_hat``, ``u_p`` (3,) the logged
  controller signals (arrive as zeros and NaN where a Python controller's output would leave them unset:
  ``u_c = u_c_raw = -G_nom tau_cmd`` is *not* filled in for a kernel, it writes what it wants logged).
* ``rec``: a float64 row of :data:`MPC_RECORD_FIELDS` the kernel may fill with the record of an outer
  (MPC) step; it then returns :data:`UPDATE_RECORDED`.

It returns :data:`UPDATE_OK` (done), :data:`UPDATE_RECORDED` (done, ``rec`` written) or :data:`UPDATE_PYTHON`
(not done and nothing changed: the closed loop hands this update to the controller's Python ``update``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = ["MeasurementArrays", "ControlArrays", "CompiledUpdate", "CompiledController", "MPC_RECORD_FIELDS",
           "REC", "UPDATE_OK", "UPDATE_RECORDED", "UPDATE_PYTHON", "measurement_view", "control_arrays",
           "measurement_arrays_of"]

#: The kernel did the update.
UPDATE_OK = 0
#: The kernel did the update and wrote an MPC record into ``rec``.
UPDATE_RECORDED = 1
#: The kernel did nothing (no state changed): the closed loop calls the controller's Python ``update`` instead.
UPDATE_PYTHON = 2

#: The fields of one MPC record row (:attr:`flexsat.sim.SimResult.mpc`, :class:`~flexsat.control.base.MPCRecord`):
#: ``status`` as the code of :data:`flexsat.qp.active_set.STATUS_CODES`, ``lyapunov_active`` 0 or 1.
MPC_RECORD_FIELDS = ("t", "status", "iterations", "active_set_size", "branch", "solve_time", "V", "lyapunov_active")


class _RecordColumns(NamedTuple):
    t: int
    status: int
    iterations: int
    active_set_size: int
    branch: int
    solve_time: int
    V: int
    lyapunov_active: int


#: Column of each field in a record row: ``rec[REC.t]``, ``rec[REC.status]``, ... (the structured MPC record).
REC = _RecordColumns(*range(len(MPC_RECORD_FIELDS)))


class MeasurementArrays(NamedTuple):
    """The named inputs of a compiled update: :class:`~flexsat.control.base.Measurement` as float64 arrays
    (views of the loop's measurement vector inside the compiled periods)."""

    sigma_BN: np.ndarray
    omega_BN_B: np.ndarray
    eta: np.ndarray
    eta_dot: np.ndarray
    h_w: np.ndarray
    Omega: np.ndarray
    sigma_BR: np.ndarray
    omega_BR_B: np.ndarray
    omega_RN_B: np.ndarray
    domega_RN_B: np.ndarray
    sigma_RN: np.ndarray
    omega_RN_N: np.ndarray
    switched: bool


class ControlArrays(NamedTuple):
    """The named outputs of a compiled update, written in place: ``tau_cmd`` (n,), the rest (3,)
    (:class:`~flexsat.control.base.ControlOutput`'s fields)."""

    tau_cmd: np.ndarray
    u_c: np.ndarray
    u_c_raw: np.ndarray
    v: np.ndarray
    v_eff: np.ndarray
    xi_hat: np.ndarray
    u_p: np.ndarray


class CompiledUpdate(NamedTuple):
    """What a controller's ``compiled_update()`` returns.

    kernel : the numba dispatcher (module-level ``@njit(cache=True)`` function; calling convention in the module
        docstring).   state : its first argument.   record_every : at most one record per this many updates
        (sizes the record array; 0: the kernel never records).   user : a user's kernel: the loop checks its
        wheel command for finite values after every update (a non-finite one stops the run naming the entry).
    """

    kernel: object
    state: object
    record_every: int = 0
    user: bool = True


@njit(cache=True)
def measurement_view(y, nm, nw, switched):
    """The :class:`MeasurementArrays` of the loop's measurement vector ``y`` (:func:`flexsat.loop.loop_step`'s
    layout ``[sigma | omega | eta | eta_dot | h_w | Omega | sigma_BR | omega_BR_B | omega_RN_B | domega_RN_B |
    sigma_RN | omega_RN_N]``; ``nm`` modes, ``nw`` wheels): views, no copy."""
    o_h = 6 + 2 * nm
    o_e = o_h + 2 * nw
    return MeasurementArrays(y[0:3], y[3:6], y[6:6 + nm], y[6 + nm:o_h], y[o_h:o_h + nw], y[o_h + nw:o_e],
                             y[o_e:o_e + 3], y[o_e + 3:o_e + 6], y[o_e + 6:o_e + 9], y[o_e + 9:o_e + 12],
                             y[o_e + 12:o_e + 15], y[o_e + 15:o_e + 18], switched)


def measurement_arrays_of(meas) -> MeasurementArrays:
    """The :class:`MeasurementArrays` of a :class:`~flexsat.control.base.Measurement` (C-contiguous float64)."""
    a = np.ascontiguousarray
    return MeasurementArrays(a(meas.sigma_BN, float), a(meas.omega_BN_B, float), a(meas.eta, float),
                             a(meas.eta_dot, float), a(meas.h_w, float), a(meas.Omega, float),
                             a(meas.sigma_BR, float), a(meas.omega_BR_B, float), a(meas.omega_RN_B, float),
                             a(meas.domega_RN_B, float), a(meas.sigma_RN, float), a(meas.omega_RN_N, float),
                             bool(meas.switched))


def control_arrays(nw: int) -> ControlArrays:
    """Fresh :class:`ControlArrays` for ``nw`` wheels: ``tau_cmd`` and ``u_p`` zeros, the FBL signals NaN."""
    nan3 = np.full(3, np.nan)
    return ControlArrays(np.zeros(nw), np.zeros(3), np.zeros(3), nan3.copy(), nan3.copy(), nan3.copy(), np.zeros(3))


class CompiledController:
    """A controller built from a compiled update alone (a user's kernel): the Python ``update`` calls the
    same kernel on the :class:`~flexsat.control.base.Measurement`, so the closed loop may run it either way
    with the same numbers.

    Parameters
    ----------
    kernel : the update kernel (module docstring).   state : its state (options included).
    n_wheels : the number of wheels (the length of ``tau_cmd``).
    reset : optional ``reset(state, t0, meas)`` in Python (e.g. zero the memory arrays); default: nothing.
    """

    #: The closed loop guards it as a user's controller (its calls, its output, its kernel's exceptions).
    user_code = True

    def __init__(self, kernel, state, n_wheels: int, reset=None):
        self.kernel, self.state, self.n_wheels, self._reset = kernel, state, int(n_wheels), reset

    def compiled_update(self) -> CompiledUpdate:
        return CompiledUpdate(self.kernel, self.state, 0, True)

    def reset(self, t0: float, meas) -> None:
        if self._reset is not None:
            self._reset(self.state, t0, meas)

    def update(self, t: float, meas):
        from flexsat.control.base import make_control_output

        out = control_arrays(self.n_wheels)
        code = self.kernel(self.state, float(t), measurement_arrays_of(meas), out, np.zeros(len(MPC_RECORD_FIELDS)))
        if code not in (UPDATE_OK, UPDATE_RECORDED):
            raise RuntimeError(f"the compiled update returned {code!r} (expected UPDATE_OK = 0 from a user kernel)")
        return make_control_output(out.tau_cmd, out.u_c, out.u_c_raw, out.v, out.v_eff, out.xi_hat, out.u_p)
