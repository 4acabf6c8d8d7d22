"""Resource bounds, the RK4 check of every fast truth pole, and failed runs reported as failures (issue 15)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flexsat import config as cfg
from flexsat.errors import ConfigError
from flexsat.metrics import compute_metrics
from flexsat.params import MAX_STEP_COUNT, ScenarioErrors, memory_budget, physical_memory
from flexsat.sim import simulate

MODES = '[wheels]\nactuator = "ideal"\n[uncertainty]\nomega_f_scale = [{s}, 1.0, 1.0]\n[sim]\ndt = 0.01\n'


def _errors(text: str) -> list[str]:
    try:
        cfg.loads_scenario('base = "S2"\n' + text, source="t.toml")
    except ScenarioErrors as e:
        return [str(x) for x in e.errors]
    return []


# ---------------------------------------------------------------------------- RK4 stability of the truth poles


def test_rk4_region_limits_are_the_stated_ones():
    assert cfg._rk4_radius(-1.0 + 0j) == pytest.approx(2.7853, abs=1e-3)
    assert cfg._rk4_radius(1j) == pytest.approx(2.0 * math.sqrt(2.0), abs=1e-3)


@pytest.mark.parametrize("scale, stable", [(1.0, True), (300.0, True), (400.0, False), (600.0, False)])
def test_fast_truth_modes_are_checked_against_the_rk4_step(scale, stable):
    """|lambda| of the coupled mode is about 0.82 scale 1/s here: dt = 0.01 holds up to about 345."""
    errs = _errors(MODES.format(s=scale))
    assert (errs == []) is stable, errs
    if not stable:
        assert len(errs) == 1 and errs[0].startswith("sim.dt: 0.01 s is outside the RK4 stability region")
        assert "2.785 on the real axis, 2.828 on the imaginary one" in errs[0]


def test_the_suggested_step_is_stable():
    errs = _errors(MODES.format(s=600.0))
    dt_max = float(errs[0].split("use sim.dt <= ")[1].split(" s")[0])
    scn = cfg.load_builtin("S2")
    u, w = scn.uncertainty, scn.wheels
    ok = dataclasses.replace(scn, wheels=dataclasses.replace(w, actuator="ideal"),
                             uncertainty=dataclasses.replace(u, omega_f_scale=np.array([600.0, 1.0, 1.0])),
                             sim=dataclasses.replace(scn.sim, dt=0.98 * dt_max))
    assert not any(e.field == "sim.dt" and "flexible" in e.reason for e in cfg.scenario_errors(ok))
    bad = dataclasses.replace(ok, sim=dataclasses.replace(ok.sim, dt=1.02 * dt_max))
    assert any(e.field == "sim.dt" and "flexible" in e.reason for e in cfg.scenario_errors(bad))


def test_a_stiff_piezo_loop_is_a_fast_pole():
    """The paper_literal law with a large gain adds a fast real pole to the modes."""
    errs = _errors('[wheels]\nactuator = "ideal"\n[piezo]\nmode = "paper_literal"\nP_gain = 5000.0\n[sim]\ndt = 0.01\n')
    assert any("outside the RK4 stability region" in e for e in errs), errs


def test_many_modes_are_checked_mode_by_mode():
    n = cfg._RK4_EXACT_MODES + 5
    scn = cfg.load_builtin("S0")
    md = dataclasses.replace(scn.spacecraft.modes, omega_f=np.full(n, 1.0), zeta=np.full(n, 0.01),
                             delta=np.zeros((n, 3)), delta_p=np.zeros((n, 3)))
    lam = cfg._flexible_poles(dataclasses.replace(scn, spacecraft=dataclasses.replace(scn.spacecraft, modes=md),
                                                  uncertainty=dataclasses.replace(scn.uncertainty,
                                                                                  omega_f_scale=np.full(n, 1.0),
                                                                                  zeta_scale=np.full(n, 1.0))))
    assert lam.shape == (2 * n,) and np.allclose(np.abs(lam), 1.0)


# ---------------------------------------------------------------------------- resource bounds


def test_memory_budget_default_and_api_override(monkeypatch):
    monkeypatch.delenv("FLEXSAT_MEMORY_BUDGET_GIB", raising=False)
    assert memory_budget() == pytest.approx(0.25 * physical_memory())
    s0 = cfg.load_builtin("S0")
    est = cfg.memory_estimate(s0)
    assert 1e6 < sum(est.values()) < 1e9
    cfg.validate_scenario(s0, memory_budget_bytes=2 * sum(est.values()))
    with pytest.raises(ScenarioErrors, match=r"sim.t_final: the run would need about 0.0\d+ GiB"):
        cfg.validate_scenario(s0, memory_budget_bytes=0.5 * sum(est.values()))


@pytest.mark.parametrize("text, field, fragment", [
    ("[controller]\nN_p = 100000\nN_u = 100000\n", "controller.N_p", "GiB of memory"),
    (f"[controller]\nN_p = {2**70}\n", "controller.N_p", "GiB of memory"),
    ('[controller]\nkind = "baseline"\n[baseline]\nN_p = 100000\n', "baseline.N_p", "GiB of memory"),
    ("[sim]\nt_final = 1e7\n", "sim.t_final", "GiB of memory"),
    ("[sim]\nt_final = 1e308\n", "sim.t_final", "2^53"),
    ("[sim]\ndt = 1e-300\n", "sim.t_final", "2^53"),
    ("[controller]\nt_s = 1e300\n", "controller.t_s", "2^53"),
])
def test_absurd_sizes_are_one_validation_error(text, field, fragment):
    errs = _errors(text)
    hits = [e for e in errs if e.startswith(f"{field}: ") and fragment in e]
    assert hits, errs
    assert not any("integer multiple" in e or "must divide" in e for e in errs)  # no false timing alarms


def test_integers_beyond_the_float_range_are_config_errors():
    with pytest.raises(ConfigError, match="out of the float range"):
        cfg.scenario_from_dict({"sim": {"t_final": 10**400}})
    with pytest.raises(ScenarioErrors, match="controller.N_p: out of the float range"):
        cfg.scenario_from_dict({"controller": {"N_p": 10**400}})


def test_absurd_nesting_is_refused_cleanly():
    with pytest.raises(ConfigError, match="nesting too deep"):
        cfg.loads_scenario("x = " + "[" * 3000 + "]" * 3000, source="t.toml")
    deep: object = 1.0
    for _ in range(3000):
        deep = [deep]
    with pytest.raises(ConfigError, match="nested more than 16 levels"):
        cfg.scenario_from_dict({"spacecraft": {"modes": {"omega_f": deep}}})


def test_extreme_values_give_a_validation_error_not_linalg_error():
    for text in ("[wheels]\nI_w = [1e308, 1e308, 1e308]\n",
                 "[spacecraft]\nJ_s = [[1e308, 0, 0], [0, 1e308, 0], [0, 0, 1e308]]\n"):
        with pytest.raises(ScenarioErrors, match="numerical failure"):
            cfg.loads_scenario(text)


def test_step_count_limit_is_exact_integers():
    assert MAX_STEP_COUNT == 2.0**53 and float(2**53) + 1.0 == float(2**53)


# ---------------------------------------------------------------------------- failed runs


class _NaNAfter:
    """A controller that commands NaN on the first wheel from ``t_bad`` on."""

    def __init__(self, n, t_bad):
        self.n, self.t_bad = n, t_bad

    def reset(self, t0, meas):
        pass

    def update(self, t, meas):
        from flexsat.control.base import ControlOutput

        tau = np.zeros(self.n)
        if t >= self.t_bad:
            tau[0] = np.nan
        z = np.zeros(3)
        return ControlOutput(tau_cmd=tau, u_c=z, u_c_raw=z, v=z, v_eff=z, xi_hat=z, u_p=z, mpc=None)


def test_a_non_finite_run_names_the_first_bad_signal_and_has_no_metrics(tmp_path):
    import json

    s = cfg.load_builtin("S0")
    scn = dataclasses.replace(s, wheels=dataclasses.replace(s.wheels, actuator="ideal"),
                              controller=dataclasses.replace(s.controller, kind="none"),
                              sim=dataclasses.replace(s.sim, t_final=1.0, dt=0.01))
    res = simulate(scn, controller=_NaNAfter(3, 0.5))
    assert not res.success and res.status == "nonfinite" and res.partial
    assert res.bad_signal.startswith("taucmd1") and res.t_stop == pytest.approx(0.51)
    assert "taucmd1" in res.message and "t = 0.51 s" in res.message
    m = compute_metrics(res).as_dict()
    assert m["has_nan"] == 1.0 and math.isnan(m["final_error_deg"]) and math.isnan(m["peak_torque"])
    assert all(math.isnan(v) for k, v in m.items() if not k.startswith("t_min") and k != "has_nan")
    res.save(tmp_path)
    meta = json.loads((tmp_path / "result.json").read_text())
    assert meta["partial"] is True and meta["bad_signal"].startswith("taucmd1")


def test_a_successful_run_keeps_its_metrics():
    s = cfg.load_builtin("S0")
    scn = dataclasses.replace(s, wheels=dataclasses.replace(s.wheels, actuator="ideal"),
                              controller=dataclasses.replace(s.controller, kind="none"),
                              sim=dataclasses.replace(s.sim, t_final=1.0, dt=0.01))
    res = simulate(scn)
    assert res.success and not res.partial and res.bad_signal == "" and math.isnan(res.t_stop)
    m = compute_metrics(res)
    assert m.has_nan == 0.0 and math.isfinite(m.final_error_deg)
