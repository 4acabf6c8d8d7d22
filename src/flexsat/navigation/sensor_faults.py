"""Sensor faults on the truth side (``[sensor_faults]``, docs/fdir.md §6): what a failed gyro axis, star tracker
or strain channel outputs, applied to the healthy samples of :mod:`flexsat.navigation.sensors` inside the
navigation step's truth part (:func:`flexsat.navigation.navigator.sensors_step`).

Per unit a kind (a number, :data:`flexsat.params.SENSOR_FAULT_KINDS`) and a window ``[onset, end)`` on the sample
time ``t``:

* gyro axis ``i``: **dead** ``omega_m,i = 0``; **bias jump** ``omega_m,i += b_i``; **stuck** ``omega_m,i`` = the
  output of the last sample before the onset, held;
* star tracker: **frozen** it delivers, flagged valid, its first sample at or after the onset again and again
  (the hard case: nothing but the data says it failed); **blinded** no sample is taken (as an outage window);
* strain channel ``i``: **dead** ``y_i = 0``.

The healthy models run underneath unchanged (their noise streams advance as without the fault), so a fault
changes nothing before its onset. ``faults`` is ``None`` when no sensor has a fault: every function here then
compiles to nothing and the run is bit-identical to one without this module.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from numba.core import types
from numba.extending import overload

from flexsat.jit import KERNEL
from flexsat.navigation.small import copy_into

__all__ = ["SensorFaultModel", "sensor_fault_model", "gyro_faults", "star_tracker_blinded", "star_tracker_frozen",
           "strain_faults", "sensor_fault_events"]


class SensorFaultModel(NamedTuple):
    """The truth faults of the sensors (SI units) and their memory.

    ``g_kind``, ``g_on``, ``g_end`` (3,) gyro axes' kind codes and windows (s), ``g_jump`` (3,) bias jumps (rad/s);
    ``st`` (3,) the star tracker's ``[kind, onset, end]``; ``s_kind``, ``s_on``, ``s_end`` (3,) strain channels;
    memory: ``g_last`` (3,) the last healthy gyro output, ``g_held`` (3,) ``[stuck value]``, ``g_latched`` (3,),
    ``st_held`` (3, 3) the frozen sample, ``st_latched`` (1,)."""

    g_kind: np.ndarray
    g_on: np.ndarray
    g_end: np.ndarray
    g_jump: np.ndarray
    st: np.ndarray
    s_kind: np.ndarray
    s_on: np.ndarray
    s_end: np.ndarray
    g_last: np.ndarray
    g_held: np.ndarray
    g_latched: np.ndarray
    st_held: np.ndarray
    st_latched: np.ndarray


def sensor_fault_model(scenario) -> SensorFaultModel | None:
    """The :class:`SensorFaultModel` of ``scenario.sensor_faults``; ``None`` when no sensor has a fault."""
    f = scenario.sensor_faults
    if not f.any:
        return None
    a = lambda v: np.ascontiguousarray(np.asarray(v, dtype=float).reshape(3))  # noqa: E731
    return SensorFaultModel(
        g_kind=a(f.gyro_kind), g_on=a(f.gyro_onset), g_end=a(f.gyro_end),
        g_jump=a(np.deg2rad(np.asarray(f.gyro_bias_jump, dtype=float))),
        st=np.array([float(f.star_tracker_kind), float(f.star_tracker_onset), float(f.star_tracker_end)]),
        s_kind=a(f.strain_kind), s_on=a(f.strain_onset), s_end=a(f.strain_end),
        g_last=np.zeros(3), g_held=np.zeros(3), g_latched=np.zeros(3), st_held=np.eye(3), st_latched=np.zeros(1))


def _none(x) -> bool:
    return x is None or isinstance(x, (types.NoneType, types.Omitted))


@njit(**KERNEL)
def _gyro_on(f, t, w):
    for i in range(3):
        kind = f.g_kind[i]
        if kind != 0.0 and f.g_on[i] <= t < f.g_end[i]:
            if kind == 1.0:
                w[i] = 0.0
            elif kind == 2.0:
                w[i] += f.g_jump[i]
                f.g_last[i] = w[i]
            else:
                if f.g_latched[i] == 0.0:
                    f.g_held[i] = f.g_last[i]
                    f.g_latched[i] = 1.0
                w[i] = f.g_held[i]
        else:
            f.g_last[i] = w[i]


def gyro_faults(f, t, w):
    """The gyro faults active at the sample time ``t`` applied in place to the output ``w`` (3,), rad/s."""


@overload(gyro_faults, inline="always")
def _ol_gyro_faults(f, t, w):
    if _none(f):
        return lambda f, t, w: None
    return lambda f, t, w: _gyro_on(f, t, w)


def star_tracker_blinded(f, t):
    """Whether the star tracker is blinded at the sample time ``t`` (no sample taken)."""


@overload(star_tracker_blinded, inline="always")
def _ol_st_blinded(f, t):
    if _none(f):
        return lambda f, t: False
    return lambda f, t: f.st[0] == 2.0 and f.st[1] <= t < f.st[2]


@njit(**KERNEL)
def _st_frozen_on(f, t, C):
    if f.st[0] == 1.0 and f.st[1] <= t < f.st[2]:
        if f.st_latched[0] == 0.0:
            copy_into(C, f.st_held)
            f.st_latched[0] = 1.0
        else:
            copy_into(f.st_held, C)


def star_tracker_frozen(f, t, C):
    """A frozen star tracker's output at the sample time ``t``: the sample ``C`` (3, 3) replaced in place by the
    first sample of the fault window."""


@overload(star_tracker_frozen, inline="always")
def _ol_st_frozen(f, t, C):
    if _none(f):
        return lambda f, t, C: None
    return lambda f, t, C: _st_frozen_on(f, t, C)


@njit(**KERNEL)
def _strain_on(f, t, y):
    for i in range(3):
        if f.s_kind[i] == 1.0 and f.s_on[i] <= t < f.s_end[i]:
            y[i] = 0.0


def strain_faults(f, t, y):
    """The strain faults active at ``t`` applied in place to the strain sample ``y`` (3,)."""


@overload(strain_faults, inline="always")
def _ol_strain_faults(f, t, y):
    if _none(f):
        return lambda f, t, y: None
    return lambda f, t, y: _strain_on(f, t, y)


def sensor_fault_events(scenario, t_end: float) -> list[dict]:
    """The onsets (and ends) of the scenario's sensor faults up to ``t_end``: ``{"t", "event", "unit", "kind"}``."""
    from flexsat.params import SENSOR_FAULT_KINDS

    f = scenario.sensor_faults
    units = [(f"gyro {'xyz'[i]}", "gyro", f.gyro_kind[i], f.gyro_onset[i], f.gyro_end[i]) for i in range(3)]
    units.append(("star tracker", "star_tracker", f.star_tracker_kind, f.star_tracker_onset, f.star_tracker_end))
    units += [(f"strain {i + 1}", "strain", f.strain_kind[i], f.strain_onset[i], f.strain_end[i]) for i in range(3)]
    ev = []
    for unit, sensor, kind, on, end in units:
        if float(kind) == 0.0:
            continue
        name = SENSOR_FAULT_KINDS[sensor][int(kind)]
        if on <= t_end:
            ev.append(dict(t=float(on), event="onset", unit=unit, kind=name))
        if np.isfinite(end) and end <= t_end:
            ev.append(dict(t=float(end), event="end", unit=unit, kind=name))
    return ev
