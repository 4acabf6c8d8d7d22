"""``simulate`` owns its BLAS threading: the result does not depend on how the caller built the controller.

A controller built by the caller outside :func:`flexsat.blas.single_threaded_blas` (the caller's
thread pool: OpenBLAS at one thread per core, or forced to two threads here) and one built inside
it, or by ``simulate`` itself (``controller=None``), are different code paths: their LAPACK calls may
round differently. The closed-loop runs must agree to ``CLOSED_LOOP_PATH_RTOL`` of each signal's
scale (conftest.py), MPC iteration counts within ``ITERATION_SLACK``, and the discrete outcomes exactly.
"""

import contextlib
from dataclasses import fields, replace

import numpy as np
import pytest
from conftest import (
    CLOSED_LOOP_PATH_RTOL,
    assert_close_to_signal,
    assert_iterations_close,
    builtin_case,
    signal_scale,
)

from flexsat.sim import SimResult, build_controller, simulate, single_threaded_blas


def _two_blas_threads():
    """Two BLAS threads (whatever the core count), or the caller's pool without threadpoolctl."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency of scipy's test extras
        return contextlib.nullcontext()
    return threadpool_limits(limits=2, user_api="blas")


def _assert_same_run(a: SimResult, b: SimResult):
    momentum = signal_scale(b.h_w)
    for f in fields(SimResult):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(y, np.ndarray):
            floor = momentum if f.name in ("H_N", "H_norm", "ledger_N") else 0.0
            assert_close_to_signal(x, y, CLOSED_LOOP_PATH_RTOL, f.name, floor=floor)
    assert a.n_switches == b.n_switches
    assert set(a.mpc) == set(b.mpc)
    for k in b.mpc:
        x, y = np.asarray(a.mpc[k]), np.asarray(b.mpc[k])
        assert x.shape == y.shape, k
        if k == "solve_time":
            continue
        if k in ("iterations", "active_set_size"):
            assert_iterations_close(x, y, k)
        elif np.issubdtype(y.dtype, np.floating):
            assert_close_to_signal(x, y, CLOSED_LOOP_PATH_RTOL, k)
        else:
            np.testing.assert_array_equal(x, y, err_msg=k)


@pytest.mark.parametrize("case", [
    dict(name="S2", t_final=1.5, actuator="ideal"),
    dict(name="S0", t_final=1.5, actuator="ideal", kind="baseline"),
], ids=["S2-hybrid", "baseline"])
@pytest.mark.parametrize("outside", ["caller-pool", "two-threads"])
def test_controller_built_outside_the_blas_context_gives_the_same_run(case, outside):
    scn = builtin_case(**case)
    pool = contextlib.nullcontext() if outside == "caller-pool" else _two_blas_threads()
    with pool:
        ctl_outside = build_controller(scn)
    with single_threaded_blas():
        ctl_inside = build_controller(scn)
    assert ctl_outside is not None and ctl_inside is not None
    by_simulate = simulate(scn)  # controller=None: simulate builds it inside the context
    outside_run = simulate(scn, controller=ctl_outside)
    inside_run = simulate(scn, controller=ctl_inside)
    assert len(by_simulate.mpc["t"]) > 0 and len(by_simulate.t) == 151
    _assert_same_run(inside_run, by_simulate)
    _assert_same_run(outside_run, by_simulate)
    # the comparison can fail: a start attitude off by 1e-6 of itself is far outside the tolerance
    nudged = replace(scn, initial=replace(scn.initial, attitude=np.asarray(scn.initial.attitude) * (1 + 1e-6)))
    with pytest.raises(AssertionError):
        _assert_same_run(simulate(nudged), by_simulate)
