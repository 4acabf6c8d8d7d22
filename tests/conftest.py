"""Tolerance tiers, assertion helpers and scenario fixtures shared by the flexsat test suite.

The tiers (README.md, "Tests"; the house style's three tiers plus the rule for two code paths):

* **Bit equality** where the *same code path runs twice*: determinism, resume, one worker vs N,
  a save/load round trip, a function against its own earlier output. Nothing may differ there.
* **Identity tier** (:data:`IDENTITY_RTOL` to :data:`INVARIANT_RTOL`, 1e-12 to 1e-9, relative to the
  scale of the signal): identities and invariants evaluated in floating point: MRP algebra,
  momentum conservation, FBL exactness, KKT conditions, a formula against its expansion.
* **Cross-check tier** (:data:`CROSS_CHECK_RTOL`, 1e-8): independent software (Basilisk for the plant,
  DAQP and quadprog for the QP, SciPy for Lyapunov equations).
* **Different code path tier** (:data:`PATH_RTOL`, :data:`CLOSED_LOOP_PATH_RTOL`): the same numbers
  computed along two code paths of flexsat itself (the compiled loop vs the Python reference loop,
  row supports vs dense rows, warm vs cold start, one backend vs another, a controller built
  inside vs outside :func:`flexsat.blas.single_threaded_blas`, OpenBLAS at one thread vs two,
  AVX-512 vs AVX2 vs a generic x86-64). The two paths round differently (another summation order,
  a fused multiply-add, another LAPACK kernel), so they agree to a few ulp per operation, amplified
  by the conditioning of the problem and, in a closed loop, by the feedback over the run. Compare
  with :func:`assert_close_to_signal` (the tolerance is relative to the largest magnitude of the
  signal, so that a signal crossing zero is not held to a relative error at its zero crossings) and
  iteration counts with :func:`assert_iterations_close` (within :data:`ITERATION_SLACK`: a rounding
  difference can flip the tie-break between two equally good rows and cost one more iteration).
* **Loose tier**: the paper's printed digits (tables, figure metrics), stated in each test.

Every tier is far below the size of a real error (a wrong sign, a missing term, an off-by-one
sample or an unconverged solve is off by 1e-6 to 1 of the signal), so loosening bit equality to a
tier keeps each test able to fail.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

__all__ = [
    "IDENTITY_RTOL",
    "INVARIANT_RTOL",
    "CROSS_CHECK_RTOL",
    "PATH_RTOL",
    "CLOSED_LOOP_PATH_RTOL",
    "ITERATION_SLACK",
    "signal_scale",
    "assert_close_to_signal",
    "assert_iterations_close",
    "builtin_case",
]

#: Identity tier, tightest: an identity evaluated once in floating point (a few thousand ulp of the
#: signal's scale; no reordering of a sum of a few hundred terms reaches it).
IDENTITY_RTOL = 1e-12
#: Identity tier, loosest: invariants of an integrated or iterated quantity (momentum conservation
#: over a run, a KKT residual of a solve, a finite-difference derivative).
INVARIANT_RTOL = 1e-9
#: Cross-check tier: flexsat against independent software (Basilisk, DAQP, quadprog, SciPy).
CROSS_CHECK_RTOL = 1e-8
#: Different code path tier for one evaluation (a QP solve, a controller step, a matrix build) along
#: two paths of flexsat: roundoff of the two paths (~1e-16) times the conditioning of small
#: problems (QP Hessians of condition ~1e4), with two decades of margin.
PATH_RTOL = 1e-10
#: Different code path tier for a closed-loop trajectory (seconds of simulated time) along two
#: paths: the per-period roundoff difference is fed back through the controller at every period
#: (measured: 1e-14 of the signal after 1.5 s of the baseline, controller built outside vs inside
#: ``single_threaded_blas``); five decades of margin, still four below the smallest real error.
CLOSED_LOOP_PATH_RTOL = 1e-9
#: Iterations by which two code paths of the active-set solver may differ on the same QP.
ITERATION_SLACK = 1


def signal_scale(expected, *, floor: float = 0.0) -> float:
    """The scale of a signal: the largest finite magnitude of ``expected``, at least ``floor``."""
    e = np.asarray(expected, dtype=float)
    finite = e[np.isfinite(e)]
    return max(float(np.max(np.abs(finite), initial=0.0)), float(floor))


def assert_close_to_signal(actual, expected, rtol: float, what: str = "", *, scale: float | None = None,
                           floor: float = 0.0) -> None:
    """Assert ``max |actual - expected| <= rtol * scale`` with the scale of the signal.

    Parameters
    ----------
    actual, expected : arrays of one shape (``expected`` is the reference).
    rtol : one of the tiers of this module.
    what : name of the signal, for the message.
    scale : the signal's scale; default :func:`signal_scale` of ``expected`` (at least ``floor``).
        A zero scale asks for exact equality (a signal that is zero must stay zero).
    floor : lower bound of the default scale, for a signal that is physically of a known size but
        may be near zero in a case (e.g. the inertial momentum of a rest-to-rest slew).

    Non-finite entries must sit at the same places with the same values (NaN where NaN, +inf where
    +inf); the finite ones are compared.
    """
    a = np.asarray(actual, dtype=float)
    e = np.asarray(expected, dtype=float)
    assert a.shape == e.shape, f"{what}: shape {a.shape} != {e.shape}"
    np.testing.assert_array_equal(np.isnan(a), np.isnan(e), err_msg=f"{what}: NaN at other places")
    inf = np.isinf(e) | np.isinf(a)
    np.testing.assert_array_equal(a[inf], e[inf], err_msg=f"{what}: infinities differ")
    ok = np.isfinite(e) & np.isfinite(a)
    s = signal_scale(e, floor=floor) if scale is None else float(scale)
    err = float(np.max(np.abs(a[ok] - e[ok]), initial=0.0))
    assert err <= rtol * s, f"{what}: max |actual - expected| = {err:.3g} > {rtol:g} x scale {s:.3g}"


def assert_iterations_close(actual, expected, what: str = "", *, slack: int = ITERATION_SLACK) -> None:
    """Assert that two iteration counts (or arrays of them) of two code paths differ by at most ``slack``."""
    a = np.asarray(actual, dtype=np.int64)
    e = np.asarray(expected, dtype=np.int64)
    diff = int(np.max(np.abs(a - e), initial=0))
    assert diff <= slack, f"{what}: iteration counts {actual} vs {expected} differ by {diff} > {slack}"


def builtin_case(name: str, *, t_final: float, actuator: str | None = None, dt: float | None = None,
                 dt_log: float | None = None, kind: str | None = None, initial=None):
    """A built-in scenario shortened to ``t_final`` (validated), optionally with another actuator
    (``dt`` defaults to 10 ms for ``ideal``, 1 ms for ``dc_motor``), log period, controller kind
    or initial state."""
    from flexsat.config import load_builtin, validate_scenario

    scn = load_builtin(name)
    if actuator is not None:
        scn = replace(scn, wheels=replace(scn.wheels, actuator=actuator))
        if dt is None:
            dt = 1e-2 if actuator == "ideal" else 1e-3
    sim = replace(scn.sim, t_final=t_final)
    if dt is not None:
        sim = replace(sim, dt=dt)
    if dt_log is not None:
        sim = replace(sim, dt_log=dt_log)
    scn = replace(scn, sim=sim)
    if kind is not None:
        scn = replace(scn, controller=replace(scn.controller, kind=kind))
    if initial is not None:
        scn = replace(scn, initial=initial)
    validate_scenario(scn)
    return scn


@pytest.fixture
def make_case():
    """The :func:`builtin_case` factory, as a fixture."""
    return builtin_case
