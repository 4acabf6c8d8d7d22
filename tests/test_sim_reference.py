"""The compiled closed loop of ``flexsat.sim.simulate`` against a plain reference loop (issue "Speed").

The reference below is the straightforward loop (Plant methods per sample, a fresh
:class:`~flexsat.control.base.Measurement` of copied state slices, ``Plant.step``) that
``simulate`` replaced. The two are different code paths (one compiled call per period against
Plant methods and BLAS products; the derived diagnostics such as wheel speeds, voltages, delivered
torque and inertial momentum are evaluated with other arithmetic), so every logged signal must
agree to ``CLOSED_LOOP_PATH_RTOL`` of its scale (conftest.py), MPC iteration counts within
``ITERATION_SLACK``, and the discrete outcomes (status, branch, switches) exactly.
"""

from dataclasses import fields, replace

import numpy as np
import pytest
from conftest import CLOSED_LOOP_PATH_RTOL, assert_close_to_signal, assert_iterations_close, signal_scale

from flexsat.attitude import mrp_principal_angle, mrp_to_euler321
from flexsat.config import load_builtin, validate_scenario
from flexsat.control.base import Measurement
from flexsat.params import InitialState
from flexsat.sim import (
    SimResult,
    _mpc_columns,
    _ratio,
    build_controller,
    build_plant,
    simulate,
    single_threaded_blas,
)

def reference_simulate(scenario, controller=None):
    """The closed loop written plainly (docs/model.md §8): dict of logged arrays, MPC columns and switch count."""
    with single_threaded_blas():  # simulate builds both so (LAPACK results depend on the thread count)
        plant = build_plant(scenario)
        if controller is None:
            controller = build_controller(scenario)
    L = plant.layout
    cfg, simc = scenario.controller, scenario.sim
    dt_c = cfg.dt_c
    n_sub = _ratio(dt_c, simc.dt, "sim.dt")
    n_inner = int(round(simc.t_final / dt_c))
    log_every = _ratio(simc.dt_log, dt_c, "sim.dt_log") if simc.dt_log > dt_c else 1
    nw = L.n_wheels
    rows = {k: [] for k in ("t", "sigma_BN", "omega_BN_B", "eta", "eta_dot", "h_w", "Omega", "i_a", "voltage",
                            "tau_cmd", "tau_w", "u_c", "u_c_raw", "u_delivered", "u_p", "v", "v_eff", "xi_hat", "d",
                            "H_N", "ledger_N", "H_norm", "E_kin", "E_pot", "E_mag", "P_elec", "T_env", "T_mtb",
                            "B_B", "m_mtb", "theta_w", "T_jit", "friction_stribeck")}

    def measure(x, switched):
        return Measurement(x[L.sigma].copy(), x[L.omega].copy(), x[L.eta].copy(), x[L.eta_dot].copy(),
                           x[L.h_w].copy(), plant.wheel_speed(x), switched)

    x = plant.initial_state(scenario.initial)
    tau = np.zeros(nw)
    if controller is not None:
        controller.reset(0.0, measure(x, False))
    out, switched, n_sw, mpc_rows = None, False, 0, []
    for k in range(n_inner + 1):
        t = k * dt_c
        if controller is not None:
            out = controller.update(t, measure(x, switched))
            tau = np.asarray(out.tau_cmd, float)
            if out.mpc is not None:
                mpc_rows.append(out.mpc)
        if k % log_every == 0:
            xd = plant.derivative(t, x, tau)
            tw = xd[L.h_w]
            zero = np.zeros(3)
            env = plant.environment_torques(t, x)  # no rods in this reference (momentum management off)
            vals = dict(T_env=env[0:3], T_mtb=env[3:6], B_B=env[6:9], m_mtb=zero,t=t, sigma_BN=x[L.sigma], omega_BN_B=x[L.omega], eta=x[L.eta], eta_dot=x[L.eta_dot],
                        h_w=x[L.h_w], Omega=plant.wheel_speed(x),
                        i_a=x[L.i_a] if L.dc_motor else np.zeros(0),
                        voltage=plant.motor_voltage(x, tau) if L.dc_motor else np.zeros(0),
                        tau_cmd=tau, tau_w=tw, u_delivered=-plant.G @ tw, u_p=plant.piezo_input(x),
                        d=plant.disturbance(t), H_N=plant.momentum_N(x), ledger_N=x[L.ledger],
                        H_norm=np.linalg.norm(plant.momentum_N(x)), E_kin=plant.kinetic_energy(x),
                        E_pot=plant.potential_energy(x), E_mag=plant.magnetic_energy(x),
                        P_elec=plant.electrical_power(x, tau),
                        u_c=out.u_c if out is not None else zero, u_c_raw=out.u_c_raw if out is not None else zero,
                        v=out.v if out is not None else zero, v_eff=out.v_eff if out is not None else zero,
                        xi_hat=out.xi_hat if out is not None else zero,
                        theta_w=x[L.theta_w] if L.jitter else np.zeros(0),
                        friction_stribeck=x[L.stribeck_flags] if L.stribeck else np.zeros(0),
                        T_jit=plant.jitter_torque(x) if L.jitter else np.zeros(0))
            for key, val in vals.items():
                rows[key].append(np.array(val, dtype=float, copy=True))
        if k == n_inner:
            break
        x, nsw = plant.step(t, x, simc.dt, n_sub, tau)
        switched = nsw > 0
        n_sw += nsw
        if not np.all(np.isfinite(x)):
            break
    rec = {k: np.array(v) for k, v in rows.items()}
    rec["euler_deg"] = np.array([np.rad2deg(mrp_to_euler321(s)) for s in rec["sigma_BN"]])
    rec["att_error_deg"] = np.array([np.rad2deg(mrp_principal_angle(s)) for s in rec["sigma_BN"]])
    # regulation (the built-in scenarios): R = N, the tracking error is the attitude itself
    rec["sigma_RN"] = np.zeros_like(rec["sigma_BN"])
    rec["sigma_BR"], rec["omega_BR_B"] = rec["sigma_BN"], rec["omega_BN_B"]
    return rec, _mpc_columns(mpc_rows), n_sw


def _case(name, *, actuator, t_final, dt_log=None, kind=None, initial=None):
    scn = load_builtin(name)
    dt = 1e-2 if actuator == "ideal" else 1e-3
    scn = replace(scn, wheels=replace(scn.wheels, actuator=actuator),
                  sim=replace(scn.sim, dt=dt, t_final=t_final, dt_log=dt_log or scn.sim.dt_log))
    if kind is not None:
        scn = replace(scn, controller=replace(scn.controller, kind=kind))
    if initial is not None:
        scn = replace(scn, initial=initial)
    validate_scenario(scn)
    return scn


def _shadow_initial():
    axis = np.array([1.0, 2.0, -1.5]) / np.linalg.norm([1.0, 2.0, -1.5])
    return InitialState(attitude_kind="mrp", attitude=axis * np.tan(np.deg2rad(179.5) / 4), omega_BN_B=0.05 * axis)


def _compare(res: SimResult, ref, mpc, n_sw):
    arrays = [f.name for f in fields(SimResult) if isinstance(getattr(res, f.name), np.ndarray)]
    assert set(arrays) == set(ref), "the reference logs every array of SimResult"
    momentum = signal_scale(ref["h_w"])  # H_N, ledger_N: near zero in a rest-to-rest slew; wheel momentum's scale
    for name in arrays:
        a, b = getattr(res, name), ref[name]
        if b.ndim == 1 and a.ndim == 2:
            b = b.reshape(a.shape)
        floor = momentum if name in ("H_N", "ledger_N") else 0.0
        assert_close_to_signal(a, b, CLOSED_LOOP_PATH_RTOL, name, floor=floor)
    assert res.n_switches == n_sw
    assert set(res.mpc) == set(mpc)
    for k in mpc:
        a, b = np.asarray(res.mpc[k]), np.asarray(mpc[k])
        assert a.shape == b.shape, k
        if k == "solve_time":
            continue
        if k in ("iterations", "active_set_size"):
            assert_iterations_close(a, b, k)
        elif np.issubdtype(b.dtype, np.floating):
            assert_close_to_signal(a, b, CLOSED_LOOP_PATH_RTOL, k)
        else:  # status, branch, whether the Lyapunov row is active: discrete outcomes
            np.testing.assert_array_equal(a, b, err_msg=k)


@pytest.mark.parametrize("case", [
    dict(name="S2", actuator="ideal", t_final=2.0),
    dict(name="S2", actuator="dc_motor", t_final=0.6),
    dict(name="S2", actuator="ideal", t_final=0.99, dt_log=0.03),
    dict(name="S0", actuator="ideal", t_final=1.0, kind="none"),
    dict(name="S0", actuator="ideal", t_final=1.5, kind="baseline"),
    dict(name="S2_jitter", actuator="ideal", t_final=2.0),
], ids=["S2-ideal", "S2-dc_motor", "S2-dt_log", "no-controller", "baseline", "S2_jitter"])
def test_simulate_matches_reference_loop(case):
    scn = _case(**case)
    res = simulate(scn)
    ref, mpc, n_sw = reference_simulate(scn)
    _compare(res, ref, mpc, n_sw)
    if case.get("kind") != "none":
        assert len(res.mpc["t"]) > 0


def test_simulate_matches_reference_through_a_shadow_switch():
    scn = _case("S0", actuator="ideal", t_final=1.0, initial=_shadow_initial())
    res = simulate(scn)
    ref, mpc, n_sw = reference_simulate(scn)
    assert n_sw >= 1  # the case does exercise the switched measurement
    _compare(res, ref, mpc, n_sw)


class _NaNAfter:
    """Wraps a controller; from ``t_bad`` on its wheel command is NaN (drives the state non-finite)."""

    def __init__(self, inner, t_bad):
        self.inner, self.t_bad = inner, t_bad

    def reset(self, t0, meas):
        self.inner.reset(t0, meas)

    def update(self, t, meas):
        out = self.inner.update(t, meas)
        if t >= self.t_bad:
            object.__setattr__(out, "tau_cmd", np.full_like(out.tau_cmd, np.nan))
        return out


def test_non_finite_state_stops_the_run_like_the_reference(caplog):
    scn = _case("S2", actuator="ideal", t_final=1.0)
    res = simulate(scn, controller=_NaNAfter(build_controller(scn), 0.5))
    ref, mpc, n_sw = reference_simulate(scn, controller=_NaNAfter(build_controller(scn), 0.5))
    assert len(res.t) == len(ref["t"]) < 101
    assert "non-finite" in caplog.text
    _compare(res, ref, mpc, n_sw)


def test_measurements_are_fresh_arrays():
    """A controller may keep its measurements: each one owns its arrays (no buffer reused across calls)."""
    scn = _case("S2", actuator="ideal", t_final=0.1)

    class Keep:
        def __init__(self, inner):
            self.inner, self.seen = inner, []

        def reset(self, t0, meas):
            self.inner.reset(t0, meas)

        def update(self, t, meas):
            self.seen.append((meas, meas.sigma_BN.copy(), meas.h_w.copy(), meas.Omega.copy()))
            return self.inner.update(t, meas)

    k = Keep(build_controller(scn))
    res = simulate(scn, controller=k)
    for i, (meas, s, h, om) in enumerate(k.seen):
        np.testing.assert_array_equal(meas.sigma_BN, s)
        np.testing.assert_array_equal(meas.h_w, h)
        np.testing.assert_array_equal(meas.Omega, om)
        np.testing.assert_array_equal(meas.sigma_BN, res.sigma_BN[i])
        assert isinstance(meas, Measurement) and meas.switched is False


def test_single_threaded_blas_limits_and_restores():
    threadpoolctl = pytest.importorskip("threadpoolctl")
    before = [p["num_threads"] for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas"]
    with single_threaded_blas():
        inside = [p["num_threads"] for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas"]
    after = [p["num_threads"] for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas"]
    assert inside and all(n == 1 for n in inside)
    assert after == before


class _AsLists:
    """Wraps a controller and hands its output vectors back as Python lists (the conversion path)."""

    def __init__(self, inner):
        self.inner = inner

    def reset(self, t0, meas):
        self.inner.reset(t0, meas)

    def update(self, t, meas):
        out = self.inner.update(t, meas)
        for name in ("tau_cmd", "u_c", "u_c_raw", "v", "v_eff", "xi_hat"):
            object.__setattr__(out, name, [float(v) for v in getattr(out, name)])
        return out


def test_controller_outputs_other_than_float_arrays_are_converted():
    scn = _case("S2", actuator="ideal", t_final=0.5)
    res = simulate(scn, controller=_AsLists(build_controller(scn)))
    ref, mpc, n_sw = reference_simulate(scn)
    _compare(res, ref, mpc, n_sw)


def test_wrong_command_shape_is_an_error():
    scn = _case("S2", actuator="ideal", t_final=0.1)

    class Bad(_AsLists):
        def update(self, t, meas):
            out = self.inner.update(t, meas)
            object.__setattr__(out, "tau_cmd", np.zeros(4))
            return out

    with pytest.raises(ValueError, match="tau_cmd"):
        simulate(scn, controller=Bad(build_controller(scn)))
