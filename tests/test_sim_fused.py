"""The compiled periods of the closed loop (flexsat.fused.fused_periods) against the loop's Python path.

``simulate(..., fused=True)`` (the default) runs the built-in hybrid controller's periods, MPC steps
included, inside one compiled call; ``fused=False`` runs every period through ``HybridController.update``.
The two run the same kernels in the same order, so every logged signal, the MPC log, the navigation
log, the switch count and the status must be *identical* (bit for bit), not merely close.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flexsat.config import load_builtin, validate_scenario
from flexsat.control.hybrid import HybridController
from flexsat.sim import simulate


def _case(name, t_final, **changes):
    scn = load_builtin(name)
    scn = replace(scn, sim=replace(scn.sim, t_final=t_final), **changes)
    validate_scenario(scn)
    return scn


def _estimated(scn, latency=0.0):
    st = replace(scn.sensors.star_tracker, latency=latency)
    return replace(scn, sensors=replace(scn.sensors, kind="modelled", star_tracker=st),
                   navigation=replace(scn.navigation, mode="estimated"))


def _assert_identical(a, b):
    assert (a.status, a.message, a.n_switches, a.bad_signal) == (b.status, b.message, b.n_switches, b.bad_signal)
    np.testing.assert_equal(a.t_stop, b.t_stop)
    cols_a, cols_b = a.columns(), b.columns()
    assert list(cols_a) == list(cols_b)
    for name in cols_a:
        np.testing.assert_array_equal(cols_a[name], cols_b[name], err_msg=name)
    for name in a.mpc:
        if name != "solve_time":  # a wall-clock time, not a result
            np.testing.assert_array_equal(a.mpc[name], b.mpc[name], err_msg=name)
    assert (a.navigation is None) == (b.navigation is None)
    if a.navigation is not None:
        for name in a.navigation:
            np.testing.assert_array_equal(a.navigation[name], b.navigation[name], err_msg=name)


CASES = {
    # regulation, paper variant, ideal wheels, eq78 disturbance and faults
    "S2": lambda: _case("S2", 12.0),
    # robust variant tracking a planned slew
    "S2_planned": lambda: _case("S2_planned", 12.0),
    # DC-motor wheels (ten RK4 steps per period), environment and magnetorquer updates between blocks
    "S2_dump": lambda: _case("S2_dump", 20.0),
    # the controller on estimates: sensors, MEKF and modal observer inside the compiled periods, with
    # star-tracker latency and a log every 5 periods (rows and noise blocks counted across blocks)
    "S2_estimated": lambda: _estimated(_case("S2", 12.0), latency=0.05),
    # wheel imbalance: the wheel angles appended to the state, the imbalance torque on the hub
    "S2_jitter": lambda: _case("S2_jitter", 12.0),
    # a spin reference: the plant's MRP switches its shadow set inside compiled blocks
    "spin": lambda: _case("S2_planned", 30.0),
    # every update an MPC step (dt_c = t_s) and a Lyapunov margin the torque box cannot always meet: the
    # fallback branches 1 and 2 inside the compiled periods (and on estimates)
    "fallbacks": lambda: _fallbacks(_case("S2_dump", 10.0)),
    "fallbacks_estimated": lambda: _estimated(_fallbacks(_case("S2_dump", 10.0))),
}


def _fallbacks(scn):
    return replace(scn, controller=replace(scn.controller, eps_L=0.005))


def _python_updates(scn, record_qps=False):
    """``simulate`` with the controller's Python-path updates counted."""
    ctl = HybridController.from_scenario(scn, record_qps=record_qps)
    calls = []
    update = ctl.update

    def counted(t, meas):
        calls.append(t)
        return update(t, meas)

    ctl.update = counted
    return simulate(scn, controller=ctl), calls


def _spin(scn):
    ref = replace(scn.reference, kind="spin", omega_RN_N=np.array([0.0, 0.0, 0.3]))
    return replace(scn, reference=ref)


@pytest.mark.parametrize("name", sorted(CASES))
def test_compiled_periods_are_bit_identical_to_the_python_loop(name):
    scn = CASES[name]()
    if name == "spin":
        scn = _spin(scn)
        validate_scenario(scn)
    if name == "S2_estimated":
        scn = replace(scn, sim=replace(scn.sim, dt_log=0.05))
        validate_scenario(scn)
    a, b = simulate(scn), simulate(scn, fused=False)
    assert a.status == "ok"
    if name == "spin":
        assert a.n_switches > 0  # the shadow switches counted inside the compiled periods
    if name.startswith("fallbacks"):
        k = np.rint(a.mpc["t"] / scn.controller.dt_c).astype(int)
        inside = k % round(scn.momentum.dt / scn.controller.dt_c) != 0  # not a magnetorquer update (Python)
        for br in (0, 1, 2) if name == "fallbacks" else (0, 2):  # (on estimates branch 1 comes at t = 0 only)
            assert np.any((a.mpc["branch"] == br) & inside), f"no branch-{br} step inside a compiled block"
    _assert_identical(a, b)


@pytest.mark.parametrize("name", ["S2_dump", "S2_estimated"])
def test_the_mpc_steps_run_inside_the_compiled_periods(name):
    """Only the first update, the magnetorquer updates and the refills leave the compiled periods: most MPC
    steps never reach ``HybridController.update``; with ``record_qps`` every one does (the Python path), with
    the same numbers."""
    scn = CASES[name]()
    a, calls = _python_updates(scn)
    n_mpc = a.mpc["t"].size
    ratio = round(scn.controller.t_s / scn.controller.dt_c)
    assert n_mpc == int(round(scn.sim.t_final / scn.controller.t_s)) + 1
    assert len(calls) < n_mpc * ratio / 4
    b, calls_b = _python_updates(scn, record_qps=True)
    assert set(b.mpc["t"].tolist()) <= set(calls_b) and len(b.qps) >= n_mpc  # every MPC step in Python
    _assert_identical(a, b)


def test_a_divergence_inside_a_compiled_block_of_mpc_steps_is_reported_as_the_python_loop_reports_it():
    scn = _case("S2_dump", 10.0)  # dt_c = t_s: every period an MPC step
    scn = replace(scn, disturbance=replace(scn.disturbance, kind="constant", constant=np.array([0.0, 0.0, 1e5])))
    validate_scenario(scn)
    a, b = simulate(scn), simulate(scn, fused=False)
    assert a.status == "diverged" and "diverged" in a.message
    k_stop = round(a.t_stop / scn.controller.dt_c) - 1  # the period whose new state diverged
    assert k_stop > 1 and k_stop % round(scn.momentum.dt / scn.controller.dt_c) != 0  # inside a compiled block
    _assert_identical(a, b)


def test_a_divergence_inside_the_compiled_periods_is_reported_as_the_python_loop_reports_it():
    scn = _case("S2", 3.0)
    scn = replace(scn, disturbance=replace(scn.disturbance, kind="constant", constant=np.array([0.0, 0.0, 1e7])))
    validate_scenario(scn)
    a, b = simulate(scn), simulate(scn, fused=False)
    assert a.status == "diverged" and "diverged" in a.message
    _assert_identical(a, b)


def test_the_compiled_periods_and_the_python_update_share_one_update_counter():
    """The update number lives in the kernel's state (HybridKernelState.count): the compiled periods and
    HybridController.update advance the same counter, one per period."""
    scn = _case("S2", 1.0)
    ctl = HybridController.from_scenario(scn)
    res = simulate(scn, controller=ctl)
    assert res.status == "ok"
    assert ctl.count == round(scn.sim.t_final / scn.controller.dt_c) + 1
    ctl2 = HybridController.from_scenario(scn)
    simulate(scn, controller=ctl2, fused=False)
    assert ctl2.count == ctl.count


def test_any_controller_with_a_compiled_update_runs_in_the_compiled_periods():
    """Not the class but the protocol decides: a subclass of the hybrid (its compiled update inherited) runs its
    periods compiled, with the numbers of the Python path."""
    from flexsat.control.hybrid import hybrid_update

    class Mine(HybridController):
        pass

    scn = _case("S2", 2.0)
    ctl = Mine.from_scenario(scn)
    assert ctl.compiled_update().kernel is hybrid_update
    calls = []
    update = ctl.update
    ctl.update = lambda t, meas: (calls.append(t), update(t, meas))[1]
    a = simulate(scn, controller=ctl)
    assert len(calls) <= 3  # the first update and the last sample; the rest ran compiled
    _assert_identical(a, simulate(scn, fused=False))


@pytest.mark.parametrize("record_qps", [False, True])
def test_the_baseline_runs_its_compiled_update_in_the_compiled_periods(record_qps):
    """The ref[17]-style baseline offers a compiled update too (baseline_update: the kinematic MPC's outer step,
    certified solve included, and the SMC): its periods run compiled with the numbers of its Python update; with
    ``record_qps`` its outer steps go back to the Python step (the QPs recorded), same numbers."""
    from flexsat.control.baseline_smc import BaselineController, baseline_update

    scn = _case("S4", 6.0)
    scn = replace(scn, controller=replace(scn.controller, kind="baseline"))
    validate_scenario(scn)
    ctl = BaselineController.from_scenario(scn, record_qps=record_qps)
    assert ctl.compiled_update().kernel is baseline_update
    calls = []
    update = ctl.update
    ctl.update = lambda t, meas: (calls.append(t), update(t, meas))[1]
    a = simulate(scn, controller=ctl)
    assert a.status == "ok" and a.mpc["t"].size == round(scn.sim.t_final / scn.baseline.t_s) + 1
    n_out = a.mpc["t"].size if record_qps else 0
    assert len(calls) <= 3 + n_out  # the first update, the last sample (and the recorded outer steps)
    if record_qps:
        assert len(ctl.recorded_qps) >= n_out  # every outer step's QP, recorded by the Python step
    _assert_identical(a, simulate(scn, fused=False))
