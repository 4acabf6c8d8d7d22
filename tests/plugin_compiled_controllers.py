"""User controllers with a compiled update (flexsat.control.compiled) that fail while the loop runs, one way each
(tests/test_compiled_controller.py names them by ``controller.entry``; importable as ``plugin_compiled_controllers``:
pytest puts tests/ on sys.path). Each commands zero torque until ``t_bad`` (option, s) and then fails."""

from typing import NamedTuple

import numpy as np
from numba import njit

from flexsat.control.compiled import UPDATE_OK, CompiledController


class BadState(NamedTuple):
    t_bad: float


@njit(cache=True)
def nan_update(state, t, meas, out, rec):
    for j in range(out.tau_cmd.shape[0]):
        out.tau_cmd[j] = 0.0
    if t >= state.t_bad:
        out.tau_cmd[1] = np.nan
    return UPDATE_OK


@njit(cache=True)
def raising_update(state, t, meas, out, rec):
    for j in range(out.tau_cmd.shape[0]):
        out.tau_cmd[j] = 0.0
    if t >= state.t_bad:
        raise ValueError("no solution for this attitude")
    return UPDATE_OK


def ReturnsNaN(scenario, t_bad=0.3):
    return CompiledController(nan_update, BadState(float(t_bad)), np.asarray(scenario.wheels.axes).shape[1])


def Raises(scenario, t_bad=0.3):
    return CompiledController(raising_update, BadState(float(t_bad)), np.asarray(scenario.wheels.axes).shape[1])


def NotModuleLevel(scenario):
    @njit
    def local_update(state, t, meas, out, rec):
        return UPDATE_OK

    return CompiledController(local_update, BadState(0.0), np.asarray(scenario.wheels.axes).shape[1])
