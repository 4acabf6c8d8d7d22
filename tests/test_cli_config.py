"""``flexsat config dump|check`` and ``flexsat scenarios``: output and error handling (exit code 2, one line)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from flexsat import config as cfg
from flexsat.cli import main
from flexsat.params import Scenario


@pytest.fixture(autouse=True)
def _no_debug(monkeypatch):
    monkeypatch.delenv("FLEXSAT_DEBUG", raising=False)


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def assert_clean_error(rc, out, err, fragment):
    assert rc == 2
    assert out == ""
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("flexsat: error: ")
    assert fragment in lines[0]


def test_dump_default(capsys):
    rc, out, err = run(capsys, "config", "dump")
    assert rc == 0 and err == ""
    assert cfg.scenario_diff(cfg.loads_scenario(out), Scenario()) == []
    assert out == cfg.dumps_scenario(Scenario(), comments=True)
    assert "# N m; > 0 or inf. Per-wheel motor torque command limit" in out
    rc, bare, _ = run(capsys, "config", "dump", "--no-comments")
    assert rc == 0 and bare == cfg.dumps_scenario(Scenario())


def test_docs_prints_the_parameter_page(capsys):
    rc, out, err = run(capsys, "config", "docs")
    assert (rc, err) == (0, "") and out == cfg.parameters_markdown()


def test_check_reports_every_error_one_line_each(capsys, tmp_path):
    p = tmp_path / "many.toml"
    p.write_text("[wheels]\nI_w = [10.0, -1.0, 10.0]\nR_a = 0.0\n[controller]\nt_s = 0.105\n[sim]\ndt_log = 0.0015\n")
    rc, out, err = run(capsys, "config", "check", str(p))
    assert rc == 2 and out == "" and "Traceback" not in err
    lines = err.strip().splitlines()
    assert all(ln.startswith("flexsat: error: ") and ln.endswith(f"(in {p})") for ln in lines)
    for fragment in ("wheels.I_w: must be > 0", "wheels.R_a: must be > 0", "controller.t_s: must be an integer multiple",
                     "sim.dt_log: must be an integer multiple of sim.dt"):
        assert sum(fragment in ln for ln in lines) == 1, (fragment, err)
    p.write_text("[wheels]\ntau_mx = 5\nR_a = \"x\"\nI_w = [10.0, -1.0, 10.0]\n")
    rc, out, err = run(capsys, "config", "dump", str(p))
    lines = err.strip().splitlines()
    assert rc == 2 and out == "" and len(lines) == 2  # structure first; the values once it is sound
    assert "wheels.tau_mx: unknown key" in lines[0] and "wheels.R_a: expected a number" in lines[1]


@pytest.mark.parametrize("name", ["S2", "S4"])
def test_dump_builtin(capsys, name):
    rc, out, _ = run(capsys, "config", "dump", name)
    assert rc == 0
    assert cfg.scenario_diff(cfg.loads_scenario(out), cfg.load_builtin(name)) == []


def test_dump_partial_file_is_full(capsys, tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text('name = "mine"\n[wheels]\ntau_max = 4.0\n')
    rc, out, _ = run(capsys, "config", "dump", str(p))
    assert rc == 0
    assert "[baseline]" in out and "tau_max = 4.0" in out
    assert cfg.loads_scenario(out).name == "mine"


def test_check_ok(capsys, tmp_path):
    p = tmp_path / "ok.toml"
    p.write_text('base = "S3a"\nname = "mine"\n')
    rc, out, err = run(capsys, "config", "check", str(p))
    assert (rc, out, err) == (0, "ok: mine\n", "")
    rc, out, _ = run(capsys, "config", "check", "S1")
    assert (rc, out) == (0, "ok: S1\n")


def test_scenarios_lists_builtins(capsys):
    rc, out, _ = run(capsys, "scenarios")
    assert rc == 0
    lines = out.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == ["S0", "S1", "S2", "S2_Ad2_rods", "S2_dump", "S2_gyro_fail", "S2_jitter",
                                              "S2_nodump", "S2_planned", "S2_runaway", "S2_shaped", "S2_st_frozen",
                                              "S2_wheel_dead", "S2_wheel_dropout", "S2_wheel_friction", "S2_wheel_loss", "S2_wheel_stuck", "S2_wheel_tach", "S3a", "S3b", "S4", "nadir_orbit",
                                              "slew_sequence"]
    for (name, desc), ln in zip(cfg.list_builtin(), lines):
        assert ln.endswith(desc)


@pytest.mark.parametrize(
    "content, fragment",
    [
        ("[wheels]\ntau_mx = 5\n", "wheels.tau_mx: unknown key (did you mean 'tau_max'?)"),
        ("[wheels\n", "TOML syntax error"),
        ("[wheels]\nI_w = [10.0, -1.0, 10.0]\n", "wheels.I_w: must be > 0"),
        ("[controller]\nalpha_output = 0.5\n", "controller.alpha_output: must be 0"),
        ('[wheels]\ntau_max = "x"\n', "wheels.tau_max: expected a number"),
    ],
)
def test_check_bad_file(capsys, tmp_path, content, fragment):
    p = tmp_path / "bad.toml"
    p.write_text(content)
    assert_clean_error(*run(capsys, "config", "check", str(p)), fragment)
    assert_clean_error(*run(capsys, "config", "dump", str(p)), fragment)


def test_check_names_the_file(capsys, tmp_path):
    p = tmp_path / "named.toml"
    p.write_text("[wheels]\nfoo = 1\n")
    rc, out, err = run(capsys, "config", "check", str(p))
    assert_clean_error(rc, out, err, str(p))


def test_missing_file_and_unknown_builtin(capsys, tmp_path):
    assert_clean_error(*run(capsys, "config", "check", str(tmp_path / "none.toml")), "neither a built-in")
    assert_clean_error(*run(capsys, "config", "dump", "S9"),
                       "S0, S1, S2, S2_Ad2_rods, S2_dump, S2_gyro_fail, S2_jitter, S2_nodump, S2_planned, S2_runaway, S2_shaped, "
                       "S2_st_frozen, S2_wheel_dead, S2_wheel_dropout, S2_wheel_friction, S2_wheel_loss, S2_wheel_stuck, "
                       "S2_wheel_tach, S3a, S3b, S4")


def test_unreadable_path_is_clean(capsys, tmp_path):
    d = tmp_path / "dir.toml"
    d.mkdir()
    assert_clean_error(*run(capsys, "config", "check", str(d)), "neither a built-in")


def test_subprocess_exit_code_and_no_traceback(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[faults]\neffectiveness = [1.5, 1.0, 1.0]\n")
    code = "import sys; from flexsat.cli import main; sys.exit(main(sys.argv[1:]))"
    env = {k: v for k, v in __import__("os").environ.items() if k != "FLEXSAT_DEBUG"}
    r = subprocess.run([sys.executable, "-c", code, "config", "check", str(p)], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert r.stderr.strip().startswith("flexsat: error: faults.effectiveness: ")
    assert len(r.stderr.strip().splitlines()) == 1
    r = subprocess.run([sys.executable, "-c", code, "scenarios"], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0 and "S3b" in r.stdout
