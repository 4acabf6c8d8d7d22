"""User controllers: ``controller.kind = "python"`` (flexsat.control.plugin, docs/controllers.md).

The well-behaved controller is the PD of examples/own_controller.py (``own_controller:MrpPD``,
importable once examples/ is on the path); the broken ones are in tests/plugin_controllers.py.
"""

from __future__ import annotations

import dataclasses
import os
from importlib import metadata
from pathlib import Path

import numpy as np
import pandas as pd
import plugin_controllers
import pytest

from conftest import IDENTITY_RTOL, assert_close_to_signal
from flexsat import config as cfg
from flexsat.cli import EXIT_USER_ERROR, NOTICE, main
from flexsat.errors import ControllerError
from flexsat.params import ParameterError

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"


@pytest.fixture
def examples_on_path(monkeypatch):
    """examples/ importable here and in every worker process (spawned workers inherit PYTHONPATH)."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    paths = [str(EXAMPLES), str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in paths if p))


def _python_scenario(entry: str, options: str = "", t_final: float = 1.0) -> str:
    return (f'base = "S0"\nname = "user"\n[controller]\nkind = "python"\nentry = "{entry}"\n'
            + (f"[controller.options]\n{options}\n" if options else "")
            + f"[sim]\nt_final = {t_final}\ndt_log = 0.1\n")


def _short(scn, t_final=2.0):
    return dataclasses.replace(scn, sim=dataclasses.replace(scn.sim, t_final=t_final, dt_log=0.1))


# ---------------------------------------------------------------------------- entry resolution errors

BAD_ENTRIES = [
    ("no_such_module_for_flexsat:PD", "", "controller.entry", "cannot import module 'no_such_module_for_flexsat'"),
    ("plugin_broken_module:X", "", "controller.entry", "RuntimeError: this module cannot be imported"),
    ("plugin_controllers:Exploder", "", "controller.entry", "has no attribute 'Exploder' (did you mean 'Exploding'?)"),
    ("plugin_controllers:Exploding", "", "controller.entry", "failed: RuntimeError: no gains for this spacecraft"),
    ("plugin_controllers:NoUpdate", "", "controller.entry", "no callable update"),
    ("own_controller:MrpPD", "gain = 2.0", "controller.options", "unexpected keyword argument 'gain'"),
    ("plugin_controllers:NoUpdate", "gain = 2.0", "controller.options", "does not accept the options ['gain']"),
    ("no_such_flexsat_entry_point", "", "controller.entry", "entry point of the group flexsat.controllers"),
]

#: Outputs that break the contract during the run: a failed result naming the entry, the method and the time
#: (exit 1), not a user error of the file (the file is valid; the code is not).
BAD_OUTPUTS = [
    ("plugin_controllers:ReturnsTuple", "", "update(t = 0 s) returned tuple, not a flexsat.control.base.ControlOutput"),
    ("plugin_controllers:WrongShape", "", "update(t = 0 s) returned ControlOutput.tau_cmd of shape (2,), expected (3,)"),
    ("plugin_controllers:WrongShape", "t_bad = 0.5", "update(t = 0.5 s) returned ControlOutput.tau_cmd of shape (2,)"),
]


@pytest.mark.parametrize("entry, options, fragment", BAD_OUTPUTS, ids=[f"{i}-{b[0]}" for i, b in enumerate(BAD_OUTPUTS)])
def test_a_bad_output_is_a_failed_run_naming_entry_method_and_time(entry, options, fragment, tmp_path, capsys):
    import json

    path = tmp_path / "user.toml"
    path.write_text(_python_scenario(entry, options))
    assert main(["simulate", str(path), "--out", str(tmp_path / "out")]) == 1
    out, err = capsys.readouterr()
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith(NOTICE)]  # (a cold kernel cache)
    assert len(lines) == 1 and lines[0].startswith(f"flexsat: warning: the controller {entry}: "), err
    assert fragment in lines[0] and "Traceback" not in err + out
    meta = json.loads((tmp_path / "out" / "result.json").read_text())
    assert meta["status"] == "controller_error" and meta["success"] is False and meta["partial"] is True


@pytest.mark.parametrize("entry, options, field, fragment", BAD_ENTRIES, ids=[f"{i}-{b[0]}" for i, b in enumerate(BAD_ENTRIES)])
def test_a_bad_entry_is_one_line_naming_the_field_and_exit_2(entry, options, field, fragment, tmp_path, capsys,
                                                             examples_on_path):
    path = tmp_path / "user.toml"
    path.write_text(_python_scenario(entry, options))
    assert main(["simulate", str(path), "--out", str(tmp_path / "out")]) == EXIT_USER_ERROR
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexsat: error: "), err
    assert fragment in lines[0] and "Traceback" not in err
    if field is not None:
        assert lines[0].startswith(f"flexsat: error: {field}: ")


def test_the_library_errors_are_typed():
    from flexsat.sim import build_controller, simulate

    with pytest.raises(ParameterError) as ei:
        build_controller(cfg.loads_scenario(_python_scenario("plugin_controllers:NoUpdate")))
    assert ei.value.field == "controller.entry"
    res = simulate(_short(cfg.load_builtin("S0"), 1.0), controller=plugin_controllers.WrongShape(None, 0.5))
    assert res.status == "controller_error" and not res.success and res.t_stop == 0.5  # a later output, too
    assert "update(t = 0.5 s) returned ControlOutput.tau_cmd of shape (2,), expected (3,)" in res.message
    assert issubclass(ControllerError, ValueError)


def test_an_entry_point_of_the_group_is_found(monkeypatch, examples_on_path):
    from flexsat.control import plugin

    ep = metadata.EntryPoint(name="own_pd", value="own_controller:MrpPD", group="flexsat.controllers")
    monkeypatch.setattr(plugin.metadata, "entry_points", lambda group: [ep] if group == ep.group else [])
    ctl = plugin.build_python_controller(cfg.loads_scenario(_python_scenario("own_pd", "zeta = 0.7")))
    assert type(ctl).__name__ == "MrpPD" and ctl.P[0, 0] == pytest.approx(2 * 0.7 * 0.1 * 350.0, rel=1e-15)


def test_a_factory_function_with_options_builds_the_controller():
    from flexsat.sim import simulate

    res = simulate(cfg.loads_scenario(_python_scenario("plugin_controllers:make_zero", "scale = 2")))
    assert res.success and not np.any(res.tau_cmd)


# ---------------------------------------------------------------------------- outputs: only tau_cmd


def test_a_controller_returning_only_tau_cmd_runs_and_the_rest_is_filled(examples_on_path):
    from flexsat.metrics import compute_metrics
    from flexsat.sim import simulate

    scn = cfg.loads_scenario(_python_scenario("own_controller:MrpPD", "omega_n = 0.1", t_final=5.0))
    res = simulate(scn)
    assert res.success and res.att_error_deg[-1] < res.att_error_deg[0]
    G = np.asarray(scn.wheels.axes)
    assert_close_to_signal(res.u_c, -(res.tau_cmd @ G.T), IDENTITY_RTOL)  # u_c = -G_nom tau_cmd
    assert np.array_equal(res.u_c_raw, res.u_c) and np.any(res.u_c)
    assert np.isnan(res.v).all() and np.isnan(res.v_eff).all() and np.isnan(res.xi_hat).all()
    assert res.mpc["t"].size == 0
    m = compute_metrics(res)
    assert m.has_nan == 0.0 and m.peak_torque_cmd == pytest.approx(float(np.max(np.abs(res.u_c))), rel=0)


def test_the_python_and_the_scenario_file_controller_are_the_same_run(examples_on_path):
    from own_controller import MrpPD

    from flexsat.sim import simulate

    scn = cfg.loads_scenario(_python_scenario("own_controller:MrpPD", "omega_n = 0.15", t_final=3.0))
    by_entry = simulate(scn)
    by_object = simulate(scn, controller=MrpPD.from_scenario(scn, omega_n=0.15))
    for name in ("sigma_BN", "omega_BN_B", "tau_cmd", "u_c", "eta"):
        assert np.array_equal(getattr(by_entry, name), getattr(by_object, name)), name


def test_dump_and_load_keep_the_entry_and_options(examples_on_path):
    scn = cfg.loads_scenario(_python_scenario("own_controller:MrpPD", 'omega_n = 0.1\nlabel = "x"\n'
                                              "gains = [1, 2.5]\nnested = { a = true }"))
    back = cfg.loads_scenario(cfg.dumps_scenario(scn, comments=True))
    assert cfg.scenario_diff(back, scn) == []
    assert dict(back.controller.options) == {"omega_n": 0.1, "label": "x", "gains": [1, 2.5], "nested": {"a": True}}
    assert isinstance(back.controller.options["gains"][0], int)


# ---------------------------------------------------------------------------- campaigns: pool and Dask

CAMPAIGN = """
[campaign]
name = "user_pd"
scenario = "S0"
runs = 3
seed = 11

[overrides.sim]
t_final = 2.0
dt_log = 0.1

[[variant]]
name = "pd"
kind = "python"
controller = { entry = "own_controller:MrpPD", options = { omega_n = 0.12 } }

[[variant]]
name = "pd_soft"
kind = "python"
controller = { entry = "own_controller:MrpPD", options = { omega_n = 0.05, zeta = 1.0 } }

[dispersion.inertia_scale]
dist = "uniform"
low = 0.8
high = 1.2
"""


def _cmp(df):
    return df.drop(columns=["wall_time_s"]).sort_values(["index", "variant"]).reset_index(drop=True)


def test_a_campaign_refuses_a_bad_entry_when_it_loads(examples_on_path):
    from flexsat.campaign import loads_campaign

    with pytest.raises(ParameterError) as ei:
        loads_campaign(CAMPAIGN.replace("MrpPD", "MrpPID", 1), "c.toml")
    assert ei.value.field == "controller.entry" and "[variant pd]" in str(ei.value)
    assert "did you mean 'MrpPD'" in str(ei.value) and len(str(ei.value).splitlines()) == 1


@pytest.mark.slow
def test_a_python_controller_campaign_on_two_workers_and_on_dask_gives_identical_summaries(tmp_path,
                                                                                         examples_on_path):
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    from flexsat.campaign import DaskExecutor, ProcessExecutor, loads_campaign, run_campaign

    camp = loads_campaign(CAMPAIGN, "c.toml")
    with ProcessExecutor(2) as ex:
        pool = run_campaign(camp, tmp_path / "pool", executor=ex, trajectories=False, chunk_size=1)
    # processes=True: separate worker processes that must import the entry themselves (from PYTHONPATH)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        with DaskExecutor(cluster.scheduler_address) as ex:
            dask = run_campaign(camp, tmp_path / "dask", executor=ex, trajectories=False, chunk_size=1)
    assert (pool.summary["status"] == "ok").all(), pool.summary["error"].tolist()
    assert len(pool.summary) == 6 and np.isfinite(pool.summary["metric.final_error_deg"]).all()
    pd.testing.assert_frame_equal(_cmp(pool.summary), _cmp(dask.summary), check_exact=True)
    # the two variants differ (the options reached the controllers)
    s = pool.summary.set_index(["index", "variant"])["metric.final_error_deg"]
    assert s[(0, "pd")] != s[(0, "pd_soft")]


def test_the_campaign_command_runs_a_python_variant_and_refuses_a_bad_one(tmp_path, capsys, examples_on_path):
    good = tmp_path / "c.toml"
    good.write_text(CAMPAIGN.replace("runs = 3", "runs = 1").replace("t_final = 2.0", "t_final = 0.5"))
    assert main(["campaign", str(good), "--out", str(tmp_path / "out"), "--no-trajectories"]) == 0
    import pyarrow.parquet as pq

    df = pq.read_table(tmp_path / "out" / "summary.parquet").to_pandas()
    assert sorted(df["variant"]) == ["pd", "pd_soft"] and (df["status"] == "ok").all(), df["error"].tolist()
    capsys.readouterr()
    bad = tmp_path / "bad.toml"
    bad.write_text(CAMPAIGN.replace("own_controller:MrpPD", "own_controller:Nope", 1))
    assert main(["campaign", str(bad), "--out", str(tmp_path / "bad_out")]) == EXIT_USER_ERROR
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("flexsat: error: controller.entry: ") and "[variant pd]" in err[0]
    assert not (tmp_path / "bad_out").exists()


def test_config_check_resolves_the_entry(tmp_path, capsys, examples_on_path):
    good, bad = tmp_path / "good.toml", tmp_path / "bad.toml"
    good.write_text(_python_scenario("own_controller:MrpPD", "omega_n = 0.2"))
    bad.write_text(_python_scenario("own_controller:MrpPD", "omega = 0.2"))
    assert main(["config", "check", str(good)]) == 0 and capsys.readouterr().out.strip() == "ok: user"
    assert main(["config", "check", str(bad)]) == EXIT_USER_ERROR
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("flexsat: error: controller.") and "omega" in err[0]


def test_the_filled_u_c_is_the_nominal_command_not_the_faulty_delivered_torque(examples_on_path):
    """S2's wheel faults (effectiveness, bias) are truth: u_c = -G_nom tau_cmd ignores them, u_delivered does not."""
    from own_controller import MrpPD

    from flexsat.sim import simulate

    scn = _short(cfg.load_builtin("S2"), 4.0)
    assert np.any(np.asarray(scn.faults.effectiveness) != 1.0) and scn.faults.onset < 2.0
    res = simulate(scn, controller=MrpPD.from_scenario(scn))
    assert_close_to_signal(res.u_c, -(res.tau_cmd @ np.asarray(scn.wheels.axes).T), IDENTITY_RTOL)
    late = res.t > scn.faults.onset + 0.5
    assert np.max(np.abs(res.u_delivered[late] - res.u_c[late])) > 0.05 * np.max(np.abs(res.u_c[late]))
