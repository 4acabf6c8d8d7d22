"""Hardening, second pass (issue 28): the features of the last round (user controllers, IGRF, shaping, guidance,
sensors, campaigns) answer every bad input and every failing user controller with one line and the right exit code.

The bank is judged as tests/test_cli_errors.py judges the first one: run in process (``flexsat.cli.main``), the
exit code, exactly one line on stderr with the expected prefix and fragment, no traceback, never "internal error".

* :data:`BAD_INPUTS`: exit 2 and one ``flexsat: error: ...`` line;
* :data:`FAILING_CONTROLLERS`: a valid file whose controller fails while the loop runs: exit 1, one
  ``flexsat: warning: the controller ENTRY: METHOD(t = ...)`` line and a failed, partial result on disk.

Then the items of the issue one by one: the work budget, Ctrl-C of a long compiled run (a subprocess gets
SIGINT; its latency is measured), the compiled periods' chunks (bit-identical), no empty ``--out`` folder left,
one warning per failed run, untrusted mode.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flexsat import config as cfg
from flexsat.cli import EXIT_USER_ERROR, NOTICE, main

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent


def _stderr_lines(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(NOTICE)]  # (a cold kernel cache)


def _user(entry: str, options: str = "", base: str = "S0", t_final: float = 1.0) -> str:
    return (f'base = "{base}"\nname = "user"\n[controller]\nkind = "python"\nentry = "{entry}"\n'
            + (f"[controller.options]\n{options}\n" if options else "") + f"[sim]\nt_final = {t_final}\ndt_log = 0.1\n")


IGRF = 'base = "S2_dump"\n[sim]\nt_final = 20.0\n[environment]\nmagnetic_field = "igrf"\n'
SLEW = ('base = "S2_shaped"\n' if "S2_shaped" in cfg.builtin_names() else 'base = "S2"\n[reference]\nkind = "slew"\n')
PYRAMID = ('base = "S0"\n[wheels]\nlayout = "pyramid"\npyramid_angle = {a}\nI_w = [0.01, 0.01, 0.01, 0.01]\n'
           "[faults]\neffectiveness = [1.0, 1.0, 1.0, 1.0]\nbias = [0.0, 0.0, 0.0, 0.0]\n[initial]\n"
           "Omega = [0.0, 0.0, 0.0, 0.0]\n")

#: (id, scenario text or None, extra argv, environment, fragment of the one error line)
BAD_INPUTS = [
    # IGRF: checked by config check as simulate would refuse it
    ("igrf_not_a_date", IGRF + 'igrf_epoch = "not-a-date"\n', [], {}, "environment.igrf_epoch: 'not-a-date' is not an ISO date"),
    ("igrf_empty", IGRF + 'igrf_epoch = ""\n', [], {}, "environment.igrf_epoch: '' is not an ISO date"),
    ("igrf_number", IGRF + "igrf_epoch = 2025\n", [], {}, "igrf_epoch: expected a string"),
    ("igrf_before_1900", IGRF + 'igrf_epoch = "1800-01-01"\n', [], {}, "outside the years of the IGRF coefficients, 1900 to 2030"),
    ("igrf_after_2030", IGRF + 'igrf_epoch = "2100-06-01"\n', [], {}, "outside the years of the IGRF coefficients"),
    ("igrf_time_zone", IGRF + 'igrf_epoch = "2025-01-01T00:00+01:00"\n', [], {}, "has a time zone"),
    ("igrf_month_13", IGRF + 'igrf_epoch = "2025-13-01"\n', [], {}, "is not an ISO date"),
    ("igrf_dt_zero", IGRF + "igrf_dt = 0.0\n", [], {}, "environment.igrf_dt: must be > 0"),
    ("igrf_no_extra", IGRF, [], {"__no_ppigrf__": "1"}, "needs the ppigrf package, which is not installed: pip install 'flexsat[igrf]'"),
    # shaping
    ("zv_critically_damped", SLEW + '[reference]\nshaper = "zv"\n[spacecraft.modes]\nzeta = [1.0, 0.005, 0.005]\n', [], {},
     "spacecraft.modes.zeta: mode 0 has zeta = 1.0 >= 1"),
    ("zvd_overdamped", SLEW + '[reference]\nshaper = "zvd"\n[spacecraft.modes]\nzeta = [0.005, 0.005, 2.5]\n', [], {},
     "mode 2 has zeta = 2.5 >= 1 (not underdamped)"),
    ("shaper_unknown", SLEW + '[reference]\nshaper = "zvdd"\n', [], {}, "reference.shaper: 'zvdd' is not one of"),
    ("shaper_modes_negative", SLEW + "[reference]\nshaper_modes = -1\n", [], {}, "reference.shaper_modes: must be >= 0"),
    ("shaper_modes_float", SLEW + "[reference]\nshaper_modes = 1.5\n", [], {}, "expected an integer"),
    # guidance
    ("slew_unbounded_box", 'base = "S2"\n[controller]\nkind = "none"\n[wheels]\ntau_max = inf\n[reference]\nkind = "slew"\n',
     [], {}, "wheels.tau_max: inf (no limit)"),
    ("ramp_fraction_zero", SLEW + "[reference]\nramp_fraction = 0.0\n", [], {}, "reference.ramp_fraction"),
    ("rate_limit_zero", SLEW + "[reference]\nrate_limit = 0.0\n", [], {}, "reference.rate_limit: must be > 0"),
    ("schedule_decreasing", 'base = "S2"\n[reference]\nkind = "schedule"\ntimes = [0.0, 50.0, 40.0]\n'
     "targets = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0]]\n", [], {}, "reference.times: must be strictly increasing"),
    ("reference_quaternion_not_unit", 'base = "S2"\n[reference]\nkind = "inertial"\nattitude_kind = "quaternion"\n'
     "target = [1.0, 0.5, 0.0, 0.0]\n", [], {}, "reference.target"),
    # sensors
    ("estimated_without_sensors", 'base = "S2"\n[navigation]\nmode = "estimated"\n', [], {}, 'navigation.mode: "estimated" needs sensors.kind'),
    ("gyro_rate_zero", 'base = "S2"\n[sensors]\nkind = "modelled"\n[sensors.gyro]\nrate = 0.0\n', [], {},
     "sensors.gyro.rate: must be > 0"),
    ("star_tracker_rate_not_multiple", 'base = "S2"\n[sensors]\nkind = "modelled"\n[sensors.star_tracker]\nrate = 7.0\n',
     [], {}, "sensors.star_tracker.rate: the period 1/rate"),
    ("star_tracker_latency", 'base = "S2"\n[sensors]\nkind = "modelled"\n[sensors.star_tracker]\nlatency = 0.015\n', [], {},
     "sensors.star_tracker.latency"),
    # wheel layouts: one error for one mistake
    ("pyramid_angle_95", PYRAMID.format(a=95.0), [], {}, "wheels.pyramid_angle: must be in (0, 90), got 95.0 deg"),
    ("pyramid_angle_nan", PYRAMID.format(a="nan"), [], {}, "wheels.pyramid_angle: must be finite"),
    # the work and memory budgets
    ("work_budget", 'base = "S0"\n[controller]\nkind = "none"\n[sim]\nt_final = 1e9\ndt_log = 1e9\n', [], {},
     "more than the work budget of 1e+09 steps"),
    ("work_budget_env", 'base = "S0"\n[controller]\nkind = "none"\n[sim]\nt_final = 200.0\n', [],
     {"FLEXSAT_MAX_RK4_STEPS": "1e5"}, "sim.t_final: 200.0 s is 2e+05 RK4 steps"),
    ("work_budget_env_bad", 'base = "S0"\n', [], {"FLEXSAT_MAX_RK4_STEPS": "lots"},
     "FLEXSAT_MAX_RK4_STEPS: expected a positive number of RK4 steps, got 'lots'"),
    ("memory_mpc_records", 'base = "S0"\n[sim]\nt_final = 1e9\ndt_log = 1e9\n', [], {},
     "the records of 1e+10 MPC steps (t_final = 1000000000.0 s / controller.t_s = 0.1 s)"),
    # user controllers: what validation and the loader see
    ("controller_timeout_env_bad", _user("plugin_failing_controllers:ReturnsInf"), [], {"FLEXSAT_CONTROLLER_TIMEOUT_S": "soon"},
     "FLEXSAT_CONTROLLER_TIMEOUT_S: expected a time limit in s"),
    ("untrusted_python_env", _user("plugin_failing_controllers:MarksImport"), [], {"FLEXSAT_UNTRUSTED": "1"},
     'controller.kind: "python" (controller.entry = \'plugin_failing_controllers:MarksImport\') would import and run'),
    ("untrusted_python_flag", _user("plugin_failing_controllers:MarksImport"), ["--untrusted"], {},
     "files are untrusted ($FLEXSAT_UNTRUSTED / flexsat --untrusted; docs/security.md)"),
    ("python_entry_malformed", _user("not a module:X"), [], {}, "controller.entry: 'not a module:X' is neither"),
]


@pytest.fixture
def no_ppigrf(monkeypatch):
    monkeypatch.setitem(sys.modules, "ppigrf", None)  # find_spec and import see it as not installed


def _run_cli(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("case", BAD_INPUTS, ids=[c[0] for c in BAD_INPUTS])
@pytest.mark.parametrize("command", ["config check", "simulate"])
def test_bank_bad_input_is_one_error_line_exit_2(case, command, tmp_path, capsys, monkeypatch):
    name, text, extra, env, fragment = case
    monkeypatch.delenv("FLEXSAT_DEBUG", raising=False)
    marker = tmp_path / "imported"
    monkeypatch.setenv("FLEXSAT_TEST_IMPORT_MARKER", str(marker))
    monkeypatch.syspath_prepend(str(TESTS))
    monkeypatch.delitem(sys.modules, "plugin_failing_controllers", raising=False)  # an import would run it again
    for k, v in env.items():
        if k == "__no_ppigrf__":
            monkeypatch.setitem(sys.modules, "ppigrf", None)
        else:
            monkeypatch.setenv(k, v)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    out_dir = tmp_path / "out"
    argv = extra + (["config", "check", str(path)] if command == "config check"
                    else ["simulate", str(path), "--out", str(out_dir)])
    rc, out, err = _run_cli(argv, capsys)
    lines = _stderr_lines(err)
    assert rc == EXIT_USER_ERROR, (rc, err)
    assert len(lines) == 1, err
    assert lines[0].startswith("flexsat: error: ") and fragment in lines[0], lines[0]
    assert "Traceback" not in err + out and "internal error" not in err
    assert not marker.exists(), "the user's module was imported"
    assert not out_dir.exists(), "simulate left an --out folder behind"


#: (entry, options, status of the result, fragment of the one warning line after "the controller ENTRY: ")
FAILING_CONTROLLERS = [
    ("plugin_failing_controllers:ReturnsInf", "", "nonfinite",
     "update(t = 0.3 s) returned a non-finite wheel command (taucmd2 = inf)"),
    ("plugin_failing_controllers:ReturnsMinusInf", "t_bad = 0.5", "nonfinite", "update(t = 0.5 s) returned a non-finite "
     "wheel command (taucmd3 = -inf)"),
    ("plugin_failing_controllers:ReturnsNaN", "", "nonfinite", "update(t = 0.3 s) returned a non-finite wheel command "
     "(taucmd1 = nan)"),
    ("plugin_failing_controllers:RaisesInUpdate", "", "controller_error",
     "update(t = 0.3 s) raised ZeroDivisionError: gain schedule has no entry for this rate"),
    ("plugin_failing_controllers:RaisesInReset", "", "controller_error", "reset(t = 0 s) raised KeyError: 'x0'"),
    ("plugin_failing_controllers:ExitsZero", "", "controller_error", "update(t = 0.3 s) raised SystemExit(0)"),
    ("plugin_failing_controllers:ExitsInReset", "", "controller_error", "reset(t = 0 s) raised SystemExit('bye')"),
    ("plugin_failing_controllers:RaisesBaseException", "", "controller_error", "update(t = 0.3 s) raised _Custom: escape"),
    ("plugin_failing_controllers:RecursesForever", "", "controller_error", "update(t = 0 s) raised RecursionError"),
    ("plugin_failing_controllers:ReturnsDict", "", "controller_error",
     "update(t = 0 s) returned dict, not a flexsat.control.base.ControlOutput"),
    ("plugin_failing_controllers:ReturnsNone", "", "controller_error", "update(t = 0 s) returned NoneType, not a"),
    ("plugin_failing_controllers:ReturnsStrings", "", "controller_error",
     "update(t = 0 s) returned ControlOutput.tau_cmd = ndarray, not a float array of shape (3,)"),
    ("plugin_failing_controllers:ReturnsMatrix", "", "controller_error",
     "update(t = 0.3 s) returned ControlOutput.tau_cmd of shape (3, 2), expected (3,)"),
    ("plugin_failing_controllers:ReturnsBadUc", "", "controller_error",
     "update(t = 0 s) returned ControlOutput.u_c of shape (4,), expected (3,)"),
    ("plugin_failing_controllers:SlowForever", "", "controller_error",
     "update(t = 0.2 s) did not return within its time limit of 0.3 s ($FLEXSAT_CONTROLLER_TIMEOUT_S)"),
    ("plugin_controllers:ReturnsTuple", "", "controller_error", "update(t = 0 s) returned tuple"),
    ("plugin_controllers:WrongShape", "t_bad = 0.5", "controller_error",
     "update(t = 0.5 s) returned ControlOutput.tau_cmd of shape (2,), expected (3,)"),
]


@pytest.mark.parametrize("entry, options, status, fragment", FAILING_CONTROLLERS,
                         ids=[f"{c[0].split(':')[1]}-{i}" for i, c in enumerate(FAILING_CONTROLLERS)])
def test_bank_failing_controller_is_a_failed_run_exit_1(entry, options, status, fragment, tmp_path, capsys,
                                                         monkeypatch):
    monkeypatch.delenv("FLEXSAT_DEBUG", raising=False)
    monkeypatch.syspath_prepend(str(TESTS))
    monkeypatch.setenv("FLEXSAT_CONTROLLER_TIMEOUT_S", "0.3")
    path = tmp_path / "user.toml"
    path.write_text(_user(entry, options))
    out_dir = tmp_path / "out"
    t0 = time.perf_counter()
    rc, out, err = _run_cli(["simulate", str(path), "--out", str(out_dir)], capsys)
    assert time.perf_counter() - t0 < 15.0  # (a controller that never returns is stopped by its time limit)
    lines = _stderr_lines(err)
    assert rc == 1, (rc, err)
    assert len(lines) == 1, err  # one warning: not the library's log line too
    assert lines[0].startswith(f"flexsat: warning: the controller {entry}: ") and fragment in lines[0], lines[0]
    assert "Traceback" not in err + out and "internal error" not in err
    meta = json.loads((out_dir / "result.json").read_text())
    assert meta["status"] == status and meta["success"] is False and meta["partial"] is True
    assert meta["message"] in lines[0]
    metrics = json.loads((out_dir / "metrics.json").read_text())
    assert metrics["has_nan"] == 1.0 and np.isnan(metrics["final_error_deg"])
    if status == "nonfinite":
        assert meta["bad_signal"].startswith("taucmd")


def test_bank_size():
    """The counts the issue's report quotes: every case of both banks runs (twice for the bad inputs)."""
    assert len(BAD_INPUTS) == 33 and len(FAILING_CONTROLLERS) == 17


# ---------------------------------------------------------------------------- the library's contract


def test_an_inf_command_is_not_a_success():
    """Before: +inf torque commands were clipped by the torque limit and the run succeeded, with a NaN u_c."""
    import plugin_failing_controllers as pfc

    from flexsat.sim import simulate

    s = cfg.load_builtin("S0")
    scn = dataclasses.replace(s, sim=dataclasses.replace(s.sim, t_final=1.0, dt_log=0.1))
    res = simulate(scn, controller=pfc.ReturnsInf(scn, t_bad=0.5))
    assert res.status == "nonfinite" and not res.success and res.partial
    assert res.bad_signal == "taucmd2 (the controller's wheel command)" and res.t_stop == pytest.approx(0.51)
    assert float(res.t[-1]) == pytest.approx(0.5) and np.all(np.isfinite(res.omega_BN_B))
    assert "plugin_failing_controllers.ReturnsInf: update(t = 0.5 s)" in res.message


def test_an_exception_in_update_keeps_the_samples_before_it():
    import plugin_failing_controllers as pfc

    from flexsat.sim import simulate

    s = cfg.load_builtin("S0")
    scn = dataclasses.replace(s, sim=dataclasses.replace(s.sim, t_final=1.0, dt_log=0.1))
    res = simulate(scn, controller=pfc.RaisesInUpdate(scn, t_bad=0.45))
    assert res.status == "controller_error" and res.t_stop == 0.45
    np.testing.assert_allclose(res.t, [0.0, 0.1, 0.2, 0.3, 0.4], rtol=0, atol=1e-12)
    assert "update(t = 0.45 s) raised ZeroDivisionError" in res.message and "log stops at t = 0.4 s" in res.message


def test_the_time_limit_and_the_signal_handlers_are_restored(monkeypatch):
    import plugin_failing_controllers as pfc

    from flexsat.sim import simulate

    monkeypatch.setenv("FLEXSAT_CONTROLLER_TIMEOUT_S", "0.2")
    s = cfg.load_builtin("S0")
    scn = dataclasses.replace(s, sim=dataclasses.replace(s.sim, t_final=1.0, dt_log=0.1))
    t0 = time.perf_counter()
    res = simulate(scn, controller=pfc.SlowForever(scn, t_bad=0.2, hang=30.0))
    assert time.perf_counter() - t0 < 10.0
    assert res.status == "controller_error" and "did not return within its time limit of 0.2 s" in res.message
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, None)
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


# ---------------------------------------------------------------------------- campaigns


def test_campaign_report_on_a_truncated_summary_is_one_line(tmp_path, capsys):
    text = (REPO / "src" / "flexsat" / "campaigns" / "smoke.toml").read_text()
    camp = tmp_path / "c.toml"
    camp.write_text(text)
    d = tmp_path / "camp"
    assert main(["campaign", str(camp), "--out", str(d), "--jobs", "1", "--no-trajectories",
                 "--run-fn", "flexsat.campaign.fakes:fake_run"]) == 0
    summary = d / "summary.parquet"
    data = summary.read_bytes()
    summary.write_bytes(data[: len(data) // 2])
    capsys.readouterr()
    rc, out, err = _run_cli(["campaign-report", str(d)], capsys)
    lines = _stderr_lines(err)
    assert rc == EXIT_USER_ERROR and len(lines) == 1, err
    assert lines[0].startswith(f"flexsat: error: {summary} is damaged (") and "delete it" in lines[0]


def test_untrusted_campaign_refuses_run_fn_and_python_variants(tmp_path, capsys, monkeypatch):
    monkeypatch.syspath_prepend(str(TESTS))
    monkeypatch.delitem(sys.modules, "plugin_failing_controllers", raising=False)
    marker = tmp_path / "imported"
    monkeypatch.setenv("FLEXSAT_TEST_IMPORT_MARKER", str(marker))
    camp = tmp_path / "c.toml"
    camp.write_text((REPO / "src" / "flexsat" / "campaigns" / "smoke.toml").read_text())
    rc, _, err = _run_cli(["--untrusted", "campaign", str(camp), "--out", str(tmp_path / "a"),
                           "--run-fn", "plugin_failing_controllers:MarksImport"], capsys)
    assert rc == EXIT_USER_ERROR and _stderr_lines(err) == [
        "flexsat: error: --run-fn: 'plugin_failing_controllers:MarksImport' would import and run Python code named "
        "in the file, and files are untrusted ($FLEXSAT_UNTRUSTED / flexsat --untrusted; docs/security.md)"]
    text = camp.read_text().replace('[[variant]]\nname = "baseline"',
                                    '[[variant]]\nname = "user"\nkind = "python"\ncontroller = { entry = '
                                    '"plugin_failing_controllers:MarksImport" }\n\n[[variant]]\nname = "baseline"')
    camp.write_text(text)
    rc, _, err = _run_cli(["--untrusted", "campaign", str(camp), "--out", str(tmp_path / "b"), "--jobs", "1"], capsys)
    lines = _stderr_lines(err)
    assert rc == EXIT_USER_ERROR and len(lines) == 1 and "files are untrusted" in lines[0], err
    assert not marker.exists()


# ---------------------------------------------------------------------------- smaller items


def test_simulate_and_compare_leave_no_empty_out_folder(tmp_path, capsys, monkeypatch):
    import flexsat.sim

    def boom(*a, **k):
        raise RuntimeError("a failure after validation")

    monkeypatch.setattr(flexsat.sim, "simulate", boom)
    monkeypatch.delenv("FLEXSAT_DEBUG", raising=False)
    out = tmp_path / "new" / "out"
    assert main(["simulate", "S0", "--out", str(out)]) == 3
    assert not out.exists()
    monkeypatch.undo()
    assert main(["compare", "S0", "no_such_result_or_scenario", "--out", str(out)]) == EXIT_USER_ERROR
    assert not out.exists()
    existing = tmp_path / "mine"
    existing.mkdir()
    assert main(["compare", "no_such_result_or_scenario", "--out", str(existing)]) == EXIT_USER_ERROR
    assert existing.is_dir()  # a folder the user made stays


def test_numpy_scalars_print_as_numbers():
    s = cfg.load_builtin("S0")
    scn = dataclasses.replace(s, sim=dataclasses.replace(s.sim, t_final=np.float64(2.5), dt_log=np.float64(2.0)))
    errs = [str(e) for e in cfg.scenario_errors(scn)]
    assert errs == ["sim.dt_log: must divide sim.t_final = 2.5 s so that the last sample is logged, got 2.0 s"]


def test_an_invalid_pyramid_angle_is_one_error():
    with pytest.raises(cfg.ScenarioErrors if hasattr(cfg, "ScenarioErrors") else Exception) as ei:
        cfg.loads_scenario(PYRAMID.format(a=95.0), source="t.toml")
    assert [e.field for e in ei.value.errors] == ["wheels.pyramid_angle"]
    good = cfg.loads_scenario(PYRAMID.format(a=60.0), source="t.toml")
    assert np.asarray(good.wheels.axes).shape == (3, 4)


# ---------------------------------------------------------------------------- Ctrl-C of a long compiled run


def _sigint_after_start(tmp_path, scenario_text: str, t_final: float, wait: float = 1.0):
    """``flexsat -v simulate`` in a subprocess, SIGINT ``wait`` s after its closed loop started; ``(rc,
    latency from the signal to the exit, stderr, out folder)``."""
    path = tmp_path / "long.toml"
    path.write_text(scenario_text)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO / "src"), os.environ.get("PYTHONPATH", "")]))
    env.pop("FLEXSAT_DEBUG", None)
    p = subprocess.Popen([sys.executable, "-m", "flexsat", "-v", "simulate", str(path), "--t-final", str(t_final),
                          "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    seen = []
    deadline = time.monotonic() + 400.0  # (a cold kernel cache compiles first)
    for line in p.stderr:
        seen.append(line)
        if "closed loop of" in line or time.monotonic() > deadline:
            break
    time.sleep(wait)
    t0 = time.perf_counter()
    p.send_signal(signal.SIGINT)
    try:
        _, rest = p.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        p.kill()
        _, rest = p.communicate()
    return p.returncode, time.perf_counter() - t0, "".join(seen) + rest, out


@pytest.mark.slow
def test_ctrl_c_stops_a_long_compiled_run_within_a_second_with_the_partial_result(tmp_path):
    """S2 (the built-in hybrid, every period compiled) for 20000 s: before, one compiled call that held Ctrl-C
    until the end and then failed with an internal error. Now the run stops at the next chunk boundary."""
    rc, latency, err, out = _sigint_after_start(tmp_path, 'base = "S2"\n[sim]\ndt_log = 10.0\n', 20000.0)
    assert rc == 130, err
    # stop, save the partial result and exit: about 0.5 s measured on a quiet 2-core machine; the bound leaves room
    # for a loaded CI machine and still fails the defect (Ctrl-C held for the whole 20000 s run, 30 s and more)
    assert latency < 5.0, latency
    assert "internal error" not in err and "Traceback" not in err
    assert "flexsat: interrupted (Ctrl-C) at t = " in err
    meta = json.loads((out / "result.json").read_text())
    assert meta["status"] == "interrupted" and meta["partial"] is True and meta["success"] is False
    import pyarrow.parquet as pq

    tab = pq.read_table(out / "trajectory.parquet")
    assert tab.schema.metadata[b"status"] == b"interrupted" and tab.schema.metadata[b"partial"] == b"true"
    t = tab.column("t").to_numpy()
    assert 0 < t[-1] < 20000.0 and np.all(np.diff(t) == 10.0) and np.all(np.isfinite(tab.column("omega1").to_numpy()))


def test_the_chunks_of_the_compiled_periods_do_not_change_the_result(monkeypatch):
    """Every chunk at its minimum length (16 periods) against the default: bit-identical (the issue's
    comparison against main's code, a 20 s S2 and a 600 s S2_dump, is in its report)."""
    import flexsat.sim as sim

    scn = cfg.load_builtin("S2")
    scn = dataclasses.replace(scn, sim=dataclasses.replace(scn.sim, t_final=3.0))
    ref = sim.simulate(scn)
    monkeypatch.setattr(sim, "CHUNK_WALL_S", 1e-12)
    small = sim.simulate(scn)
    assert ref.success and small.success and len(ref.mpc["t"]) == 31
    for name, col in ref.columns().items():
        np.testing.assert_array_equal(col, small.columns()[name], err_msg=name)
    for name in ("t", "status", "iterations", "branch", "V"):
        np.testing.assert_array_equal(ref.mpc[name], small.mpc[name], err_msg=name)


def test_ctrl_c_in_the_library_raises_interrupted_with_the_result():
    """In process: a SIGINT during the compiled periods ends simulate with flexsat.errors.Interrupted at a period
    boundary; the handlers are restored."""
    import threading

    from flexsat.errors import Interrupted
    from flexsat.sim import simulate

    scn = cfg.load_builtin("S2")
    scn = dataclasses.replace(scn, sim=dataclasses.replace(scn.sim, t_final=4000.0, dt_log=10.0))
    simulate(dataclasses.replace(scn, sim=dataclasses.replace(scn.sim, t_final=1.0, dt_log=0.1)))  # kernels loaded
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    t0 = time.perf_counter()
    timer.start()
    with pytest.raises(Interrupted) as ei:
        simulate(scn)
    stop = time.perf_counter() - t0 - 0.5
    timer.join()
    res = ei.value.result
    assert isinstance(ei.value, KeyboardInterrupt) and res.status == "interrupted" and res.partial
    assert stop < 5.0 and 0 < res.t_stop < 4000.0  # about 0.05 s measured; loose for a loaded machine and res.message == str(ei.value)
    assert np.all(np.diff(res.t) == 10.0) and len(res.mpc["t"]) >= 1
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_campaign_row_of_a_failing_user_controller_names_it(monkeypatch):
    """A campaign goes on; the failed row's error names the entry, the method and the time."""
    import plugin_failing_controllers  # noqa: F401 - importable here (tests/ is on sys.path)

    from flexsat.campaign.cases import simulate_and_measure

    scn = cfg.loads_scenario(_user("plugin_failing_controllers:RaisesInUpdate"))
    with pytest.raises(Exception) as ei:
        simulate_and_measure(scn)
    assert type(ei.value).__name__ == "ControllerError"
    assert str(ei.value).startswith("the controller plugin_failing_controllers:RaisesInUpdate: update(t = 0.3 s) "
                                    "raised ZeroDivisionError")


def test_ctrl_c_stops_a_controller_that_never_returns(monkeypatch):
    """Without a time limit ($FLEXSAT_CONTROLLER_TIMEOUT_S = 0), Ctrl-C inside the user's call ends the run at
    once (the controller swallows ordinary exceptions, not KeyboardInterrupt), with the partial result."""
    import threading

    import plugin_failing_controllers as pfc

    from flexsat.errors import Interrupted
    from flexsat.sim import simulate

    monkeypatch.setenv("FLEXSAT_CONTROLLER_TIMEOUT_S", "0")
    s = cfg.load_builtin("S0")
    scn = dataclasses.replace(s, sim=dataclasses.replace(s.sim, t_final=1.0, dt_log=0.1))
    timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    t0 = time.perf_counter()
    with pytest.raises(Interrupted) as ei:
        simulate(scn, controller=pfc.SlowForever(scn, t_bad=0.2, hang=60.0))
    timer.join()
    assert time.perf_counter() - t0 < 10.0
    res = ei.value.result
    assert res.status == "interrupted" and res.t_stop == 0.2 and float(res.t[-1]) == pytest.approx(0.1)
    assert "interrupted (Ctrl-C) in the controller plugin_failing_controllers.SlowForever: update(t = 0.2 s)" \
        in res.message
