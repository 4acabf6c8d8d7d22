"""The compiled clock of the MPC solve times (flexsat.qp.timing) is CLOCK_MONOTONIC, Python's time.monotonic_ns."""

import time

from numba import njit

from flexsat.qp.timing import monotonic_ns


@njit(cache=True)
def _read_twice():
    a = monotonic_ns()
    s = 0.0
    for i in range(200_000):
        s += 1.0 / (i + 1.0)
    return a, monotonic_ns(), s


def test_compiled_clock_is_pythons_monotonic_clock():
    _read_twice()
    t0 = time.monotonic_ns()
    a, b, _ = _read_twice()
    t1 = time.monotonic_ns()
    assert t0 <= a <= b <= t1  # the same clock: bracketed by Python's readings, never decreasing
    assert b > a  # the loop between the readings takes time
