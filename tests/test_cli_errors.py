"""Bad-CLI-input bank: every bad argument or input file gives exit code 2 and ``flexsat: error: ...`` lines only.

Run in process (``flexsat.cli.main`` with ``capsys``): no traceback, no usage block, one line for one problem;
an unexpected exception is an internal error (exit 3, one line saying so), never dressed up as a user error.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from flexsat import config as cfg
from flexsat.cli import EXIT_INTERNAL_ERROR, EXIT_USER_ERROR, main


@pytest.fixture
def files(tmp_path):
    """Bad inputs on disk: non-UTF-8, broken TOML, a folder, a deep nesting, a good inputs CSV."""
    f = {}
    f["binary_toml"] = tmp_path / "bin.toml"
    f["binary_toml"].write_bytes(b"name = \"\xff\xfe\"\n")
    f["binary_csv"] = tmp_path / "bin.csv"
    f["binary_csv"].write_bytes(b"t,us1,us2,us3\n0,\xff,0,0\n")
    f["syntax"] = tmp_path / "syntax.toml"
    f["syntax"].write_text("[sim\nt_final = 1\n")
    f["deep"] = tmp_path / "deep.toml"
    f["deep"].write_text("x = " + "[" * 3000 + "]" * 3000 + "\n")
    f["folder"] = tmp_path / "a_folder.toml"
    f["folder"].mkdir()
    f["csv_folder"] = tmp_path / "csvdir.csv"
    f["csv_folder"].mkdir()
    f["file"] = tmp_path / "plain_file"
    f["file"].write_text("x")
    f["bad_csv"] = tmp_path / "bad.csv"
    f["bad_csv"].write_text("t,us1,us2,us3\n0,abc,0,0\n")
    f["huge_np"] = tmp_path / "huge.toml"
    f["huge_np"].write_text(f'base = "S0"\n[controller]\nN_p = {2**70}\n')
    f["long"] = tmp_path / "long.toml"
    f["long"].write_text('base = "S0"\n[sim]\nt_final = 1e7\n')
    f["overflow"] = tmp_path / "overflow.toml"
    f["overflow"].write_text('base = "S0"\n[sim]\nt_final = 1e308\n')
    f["big_int"] = tmp_path / "bigint.toml"
    f["big_int"].write_text('base = "S0"\n[controller]\nN_p = 1' + "0" * 400 + "\n")
    f["modes"] = tmp_path / "modes.toml"
    f["modes"].write_text('base = "S2"\n[wheels]\nactuator = "ideal"\n[uncertainty]\n'
                          'omega_f_scale = [600.0, 1.0, 1.0]\n[sim]\ndt = 0.01\n')
    f["out"] = tmp_path / "out"
    return f


def _cases(f):
    out = str(f["out"])
    return [
        ([], "the following arguments are required"),
        (["nosuchcommand"], "invalid choice"),
        (["simulate"], "required"),
        (["simulate", "S0"], "--out"),
        (["simulate", "S0", "--out", ""], "non-empty"),
        (["simulate", "S0", "--out", "   "], "non-empty"),
        (["simulate", "S9", "--out", out], "unknown built-in scenario"),
        (["simulate", "no_such_file.toml", "--out", out], "No such file"),
        (["simulate", str(f["folder"]), "--out", out], "Is a directory"),
        (["simulate", str(f["binary_toml"]), "--out", out], "bin.toml: not UTF-8"),
        (["simulate", str(f["syntax"]), "--out", out], "TOML syntax error"),
        (["simulate", str(f["deep"]), "--out", out], "nesting too deep"),
        (["simulate", str(f["huge_np"]), "--out", out], "more than the budget"),
        (["simulate", str(f["big_int"]), "--out", out], "out of the float range"),
        (["simulate", str(f["long"]), "--out", out], "GiB of memory"),
        (["simulate", str(f["overflow"]), "--out", out], "2^53"),
        (["simulate", str(f["modes"]), "--out", out], "RK4 stability region"),
        (["simulate", "S0", "--out", out, "--t-final", "abc"], "invalid float value"),
        (["simulate", "S0", "--out", out, "--t-final", "nan"], "must be finite"),
        (["simulate", "S0", "--out", out, "--t-final", "inf"], "must be finite"),
        (["simulate", "S0", "--out", out, "--t-final", "-1"], "must be > 0"),
        (["simulate", "S0", "--out", out, "--t-final", "0"], "must be > 0"),
        (["simulate", "S0", "--out", out, "--t-final", "1e308"], "2^53"),
        (["simulate", "S0", "--out", out, "--t-final", "1e7"], "GiB of memory"),
        (["simulate", "S0", "--out", str(f["file"])], "plain_file"),
        (["propagate", "S0", "--out", ""], "non-empty"),
        (["propagate", "S0", "--out", str(f["out"] / "x.txt")], "unknown file type"),
        (["propagate", "S0", "--out", str(f["out"] / "missing" / "x.csv")], "does not exist"),
        (["propagate", "S0", "--out", str(f["csv_folder"])], "is a folder"),
        (["propagate", "S0", "--inputs", "no_such.csv", "--out", str(f["file"].parent / "x.csv")], "No such file"),
        (["propagate", "S0", "--inputs", str(f["binary_csv"]), "--out", str(f["file"].parent / "x.csv")],
         "bin.csv: not UTF-8"),
        (["propagate", "S0", "--inputs", str(f["csv_folder"]), "--out", str(f["file"].parent / "x.csv")],
         "Is a directory"),
        (["propagate", "S0", "--inputs", str(f["bad_csv"]), "--out", str(f["file"].parent / "x.csv")],
         "is not a number"),
        (["propagate", "S0", "--out", str(f["file"].parent / "x.csv"), "--t-final", "1e308"], "2^53"),
        (["propagate", "S0", "--out", str(f["file"].parent / "x.csv"), "--t-final", "1e9"], "GiB of memory"),
        (["propagate", "S0", "--out", str(f["file"].parent / "x.csv"), "--dt", "0"], "must be a finite number"),
        (["propagate", "S0", "--out", str(f["file"].parent / "x.csv"), "--dt", "nan"], "must be a finite number"),
        (["propagate", "nope", "--out", str(f["file"].parent / "x.csv")], "neither a built-in"),
        (["config", "check", "S9"], "neither a built-in scenario"),
        (["config", "check", str(f["binary_toml"])], "not UTF-8"),
        (["config", "check", str(f["deep"])], "nesting too deep"),
        (["reproduce", "--out", ""], "non-empty"),
        (["campaign", "smoke", "--out", ""], "non-empty"),
        (["campaign", "smoke", "--out", "x", "--chunk-size", "0"], "--chunk-size must be >= 1"),
        (["simulate", "S0", "--out", out, "--bogus"], "unrecognized arguments"),
    ]


CASE_IDS = [f"case{i}" for i in range(45)]


@pytest.mark.parametrize("i", range(45), ids=CASE_IDS)
def test_bad_input_gives_one_error_line_and_exit_2(i, files, capsys, monkeypatch):
    monkeypatch.delenv("FLEXSAT_DEBUG", raising=False)
    cases = _cases(files)
    assert len(cases) == len(CASE_IDS)
    argv, fragment = cases[i]
    rc = main(argv)
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert rc == EXIT_USER_ERROR, (argv, rc, err)
    assert len(lines) == 1, err
    assert lines[0].startswith("flexsat: error: ") and fragment in lines[0], lines[0]
    assert "Traceback" not in err + out and "usage:" not in err
    assert not (Path.cwd() / "trajectory.parquet").exists()


def test_empty_out_writes_nothing_into_the_current_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "S0", "--out", ""]) == EXIT_USER_ERROR
    assert list(tmp_path.iterdir()) == []


def test_an_unexpected_exception_is_an_internal_error(monkeypatch, capsys):
    import flexsat.config

    def boom():
        raise ValueError("a bug, not the user's fault")

    monkeypatch.setattr(flexsat.config, "parameters_markdown", boom)
    monkeypatch.delenv("FLEXSAT_DEBUG", raising=False)
    assert main(["config", "docs"]) == EXIT_INTERNAL_ERROR
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("flexsat: internal error: ValueError: a bug")
    assert "FLEXSAT_DEBUG=1" in err[0]
    monkeypatch.setenv("FLEXSAT_DEBUG", "1")
    with pytest.raises(ValueError, match="a bug"):
        main(["config", "docs"])


def test_out_of_memory_is_a_resource_error_not_a_bug(monkeypatch, capsys):
    import flexsat.config

    def oom():
        raise MemoryError("Unable to allocate 1.31 TiB")

    monkeypatch.setattr(flexsat.config, "parameters_markdown", oom)
    monkeypatch.delenv("FLEXSAT_DEBUG", raising=False)
    assert main(["config", "docs"]) == EXIT_USER_ERROR
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("flexsat: error: out of memory (Unable to allocate 1.31 TiB)")


def test_help_still_exits_zero(capsys):
    with pytest.raises(SystemExit) as ei:
        main(["simulate", "--help"])
    assert ei.value.code == 0 and "usage:" in capsys.readouterr().out


def test_memory_budget_from_the_environment(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("FLEXSAT_MEMORY_BUDGET_GIB", "0.001")
    assert main(["simulate", "S0", "--out", str(tmp_path / "o")]) == EXIT_USER_ERROR
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "more than the budget of 0.001 GiB ($FLEXSAT_MEMORY_BUDGET_GIB)" in err[0]
    monkeypatch.setenv("FLEXSAT_MEMORY_BUDGET_GIB", "lots")
    assert main(["simulate", "S0", "--out", str(tmp_path / "o")]) == EXIT_USER_ERROR
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "FLEXSAT_MEMORY_BUDGET_GIB: expected a positive number of GiB" in err[0]


def test_a_diverged_run_exits_1_with_success_false_and_no_metrics(files, capsys, monkeypatch, tmp_path):
    """The flexible-mode check refuses this case; with the check bypassed the run diverges and is reported so."""
    import flexsat.config

    text = files["modes"].read_text().replace("[sim]\n", "[sim]\nt_final = 1.0\n")
    path = tmp_path / "diverges.toml"
    path.write_text(text)
    monkeypatch.setattr(flexsat.config, "validate_scenario", lambda scn, **kw: None)
    monkeypatch.setattr(flexsat.config, "scenario_errors", lambda scn, **kw: [])
    out_dir = tmp_path / "run"
    rc = main(["simulate", str(path), "--out", str(out_dir)])
    out, err = capsys.readouterr()
    assert rc == 1
    assert "diverged" in out and "no metrics" in out and "final_error_deg" not in out
    assert err.splitlines()[-1].startswith("flexsat: warning: the plant state diverged")
    meta = json.loads((out_dir / "result.json").read_text())
    assert meta["success"] is False and meta["partial"] is True and meta["status"] == "diverged"
    assert meta["bad_signal"].startswith("omega") and meta["t_stop"] < 1.0
    metrics = json.loads((out_dir / "metrics.json").read_text())
    finite = {k for k, v in metrics.items() if isinstance(v, float) and math.isfinite(v)}
    assert finite == {"has_nan", "t_min_bound", "t_min_phi", "t_min_theta", "t_min_psi", "t_min_eigen"}
    import pyarrow.parquet as pq

    schema_meta = pq.read_schema(out_dir / "trajectory.parquet").metadata
    assert schema_meta[b"partial"] == b"true" and schema_meta[b"status"] == b"diverged"
    assert np.all(np.isfinite(pq.read_table(out_dir / "trajectory.parquet").column("omega1").to_numpy()))


def test_builtin_scenarios_validate_with_the_new_rules():
    for name in cfg.builtin_names():
        assert cfg.scenario_errors(cfg.load_builtin(name)) == []
