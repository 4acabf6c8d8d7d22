"""Input schedules, the inputs CSV, the trajectory CSV and ``flexsat propagate``."""

from __future__ import annotations

import io
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flexsat.cli import main
from flexsat.dynamics.inputs import InputSchedule, inputs_to_csv, parse_inputs_csv, read_inputs_csv
from flexsat.dynamics.integrate import propagate, trajectory_to_csv
from flexsat.errors import InputFileError
from flexsat.params import ParameterError, Scenario

GOOD = """# a comment
t, us1, us2, us3, L1, L2, L3
0, 0.1, 0, 0, 0, 0, 0

1.5, 0, -0.2, 0.3, 0.01, 0, 0
4, 0, 0, 0, 0, 0, 0.02
"""


def test_parse_good_table():
    s = parse_inputs_csv(GOOD, 3)
    assert s.n_rows == 3 and s.n_wheels == 3
    assert np.array_equal(s.t, [0, 1.5, 4])
    assert np.array_equal(s.us[1], [0, -0.2, 0.3]) and np.array_equal(s.L[2], [0, 0, 0.02])
    assert np.all(s.up == 0)
    # held from its t to the next t; the last row forever
    assert s.index_at(0.0) == 0 and s.index_at(1.4999) == 0 and s.index_at(1.5) == 1 and s.index_at(99.0) == 2
    assert np.array_equal(s.change_times(3.0), [1.5])


def test_round_trip_and_column_order():
    s = InputSchedule.from_arrays([0, 0.25, 1 / 3], np.random.default_rng(0).normal(size=(3, 4)),
                                  up=np.ones((3, 3)) * 1e-3, mtb=np.random.default_rng(1).normal(size=(3, 3)))
    back = parse_inputs_csv(inputs_to_csv(s), 4)
    for name in ("t", "us", "L", "up", "mtb"):
        assert np.array_equal(getattr(back, name), getattr(s, name))
    shuffled = "us2,t,us1,us3\n0.5,0,1,2\n"
    assert np.array_equal(parse_inputs_csv(shuffled, 3).us[0], [1, 0.5, 2])


@pytest.mark.parametrize(
    "text, n, pattern",
    [
        ("", 3, r"empty inputs table"),
        ("t,us1,us2\n0,1,2\n", 3, r"line 1 \(header\): missing column 'us3' \(the scenario has 3 wheels\)"),
        ("us1,us2,us3\n1,2,3\n", 3, r"missing column 't'"),
        ("t,us1,us2,us3,us4\n0,1,2,3,4\n", 3, r"column 'us4' but the scenario has 3 wheels"),
        ("t,us1,us2,us3,foo\n0,1,2,3,4\n", 3, r"unknown column 'foo'"),
        ("t,us1,us2,us3,up4\n0,1,2,3,4\n", 3, r"unknown column 'up4'"),
        ("t,us1,us2,us3,L1,L2\n0,1,2,3,0,0\n", 3, r"missing column 'L3' \(L1, L2, L3 go together\)"),
        ("t,us1,us2,us3,mtb1,mtb3\n0,1,2,3,0,0\n", 3, r"missing column 'mtb2' \(mtb1, mtb2, mtb3 go together\)"),
        ("t,us1,us2,us3,mtb4\n0,1,2,3,4\n", 3, r"unknown column 'mtb4' \(mtb1..mtb3 only\)"),
        ("t,us1,us2,us3,mtb1,mtb2,mtb3\n0,1,2,3,0,nan,0\n", 3, r"line 2, column mtb2: value 'nan' is not finite"),
        ("t,us1,us1,us2,us3\n0,1,1,2,3\n", 3, r"duplicate column 'us1'"),
        ("t,us1,us2,us3\n", 3, r"no data rows"),
        ("t,us1,us2,us3\n0,1,2,3\n2,1,2\n", 3, r"line 3: 3 fields, the header has 4"),
        ("t,us1,us2,us3\n0,1,2,3\n2,1,abc,3\n", 3, r"line 3, column us2: 'abc' is not a number"),
        ("t,us1,us2,us3\n0,1,2,3\n2,1,nan,3\n", 3, r"line 3, column us2: value 'nan' is not finite"),
        ("t,us1,us2,us3\n0,1,2,3\n2,inf,0,3\n", 3, r"line 3, column us1: value 'inf' is not finite"),
        ("t,us1,us2,us3\n0,1,2,3\n2,1,2,3\n1,1,2,3\n", 3, r"line 4, column t: times must increase strictly"),
        ("t,us1,us2,us3\n0,1,2,3\n0,1,2,3\n", 3, r"line 3, column t: times must increase strictly"),
        ("t,us1,us2,us3\n0.5,1,2,3\n", 3, r"line 2, column t: the first row must be at t = 0"),
    ],
)
def test_malformed_tables_name_the_problem(text, n, pattern):
    with pytest.raises(InputFileError, match=pattern) as info:
        parse_inputs_csv(text, n, source="in.csv")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("in.csv")


def test_schedule_validation_and_wheel_count():
    with pytest.raises(ParameterError, match="inputs.t"):
        InputSchedule.from_arrays([0, 2, 1], np.zeros((3, 3)))
    with pytest.raises(ParameterError, match="must start at 0"):
        InputSchedule.from_arrays([1.0], np.zeros((1, 3)))
    with pytest.raises(ParameterError, match="inputs.us"):
        InputSchedule.from_arrays([0.0], [[np.nan, 0, 0]])
    with pytest.raises(ParameterError, match=r"inputs.mtb.*shape \(1, 3\)"):
        InputSchedule(np.zeros(1), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 2)))
    with pytest.raises(ParameterError, match=r"inputs.mtb.*row 1 \(t = 1.0 s\).*magnetic_field is \"none\""):
        propagate(Scenario(), InputSchedule.from_arrays([0.0, 1.0], np.zeros((2, 3)), mtb=[[0, 0, 0], [1, 0, 0]]),
                  t_final=0.1)
    with pytest.raises(ParameterError, match="4 wheel columns, the plant has 3"):
        propagate(Scenario(), InputSchedule.zeros(4), t_final=0.1)
    with pytest.raises(ParameterError, match="method"):
        propagate(Scenario(), InputSchedule.zeros(3), t_final=0.1, method="euler")
    with pytest.raises(TypeError):
        propagate(Scenario(), InputSchedule.zeros(3), t_fnial=0.1)  # misspelt keyword is an error


def test_trajectory_columns_and_csv():
    scn = Scenario()
    traj = propagate(scn, parse_inputs_csv(GOOD, 3), dt_out=0.5, t_final=2.0)
    cols = traj.columns()
    required = (["t"] + [f"sigma{i}" for i in (1, 2, 3)] + [f"omega{i}" for i in (1, 2, 3)]
                + [f"eta{i}" for i in (1, 2, 3)] + [f"etadot{i}" for i in (1, 2, 3)] + [f"hw{i}" for i in (1, 2, 3)]
                + [f"ia{i}" for i in (1, 2, 3)] + [f"ledgerN{i}" for i in (1, 2, 3)] + [f"Omega{i}" for i in (1, 2, 3)]
                + [f"HN{i}" for i in (1, 2, 3)] + ["Hnorm", "Ekin", "Epot", "Emag"])
    assert list(cols) == required  # the plant block of flexsat.signals, in order
    text = trajectory_to_csv(traj)
    header, *rows = text.strip().splitlines()
    assert header.split(",") == list(cols)
    assert len(rows) == traj.n_samples == 5
    back = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1)
    assert np.array_equal(back, np.column_stack(list(cols.values())))
    df = traj.to_pandas()
    assert list(df.columns) == list(cols) and len(df) == 5
    ideal = propagate(replace(scn, wheels=replace(scn.wheels, actuator="ideal")), InputSchedule.zeros(3),
                      dt=0.01, dt_out=0.5, t_final=1.0)
    assert "ia1" not in ideal.columns() and np.all(ideal.columns()["Emag"] == 0.0)


DATA = Path(__file__).parent / "data"


def test_cli_propagate_writes_trajectory(tmp_path, capsys):
    inp = DATA / "inputs_3wheel.csv"
    out = tmp_path / "traj.csv"
    rc = main(["propagate", "S0", "--inputs", str(inp), "--out", str(out), "--dt-out", "0.5", "--t-final", "2"])
    assert rc == 0
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert data.shape == (5,) and data["t"][-1] == 2.0
    from flexsat.config import load_builtin

    ref = propagate(load_builtin("S0"), read_inputs_csv(inp, 3), dt_out=0.5, t_final=2.0)
    assert np.array_equal(data["hw1"], ref.h_w[:, 0]) and np.array_equal(data["sigma3"], ref.sigma_BN[:, 2])
    assert np.any(read_inputs_csv(inp, 3).up != 0)
    assert np.max(np.abs(data["hw2"])) > 0.09 and np.max(np.abs(data["etadot1"])) > 0
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize("text, needle", [("t,us1,us2\n0,1,2\n", "missing column 'us3'"),
                                          ("t,us1,us2,us3\n0,1,2,3\n1,x,2,3\n", "line 3, column us1"),
                                          ("t,us1,us2,us3,mtb1,mtb2,mtb3\n0,0,0,0,5,0,0\n",
                                           "environment.magnetic_field is \"none\"")])
def test_cli_bad_inputs_exit_2(tmp_path, capsys, text, needle):
    inp = tmp_path / "in.csv"
    inp.write_text(text)
    rc = main(["propagate", "S0", "--inputs", str(inp), "--out", str(tmp_path / "o.csv"), "--t-final", "1"])
    assert rc == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o.csv").exists()


def test_cli_propagate_magnetorquer_dipole_column(tmp_path):
    """The dipole column drives the plant's magnetorquer torque m x B_B in the scenario's field (the S2_dump
    environment): the trajectory of the CLI is that of ``propagate`` with the same table, and over the 5 s the
    dipole is on the momentum ledger gains the impulse of its torque, int C_BN^T (m x B_B) dt (trapezoid on the
    0.1 s samples; a zero dipole leaves only the environment's)."""
    from flexsat.attitude import mrp_to_dcm
    from flexsat.config import load_builtin
    from flexsat.dynamics.plant import Plant

    scn = load_builtin("S2_dump")
    inp = tmp_path / "in.csv"
    inp.write_text("t,us1,us2,us3,mtb1,mtb2,mtb3\n0,0,0,0,40,-30,20\n5,0,0,0,0,0,0\n")
    out = tmp_path / "traj.csv"
    assert main(["propagate", "S2_dump", "--inputs", str(inp), "--out", str(out), "--dt-out", "0.1", "--t-final",
                 "10"]) == 0
    data = np.genfromtxt(out, delimiter=",", names=True)
    ref = propagate(scn, read_inputs_csv(inp, 3), dt_out=0.1, t_final=10.0)
    assert np.array_equal(data["omega2"], ref.omega_BN_B[:, 1]) and np.array_equal(data["ledgerN1"], ref.ledger_N[:, 0])
    zero = propagate(scn, InputSchedule.zeros(3), dt_out=0.1, t_final=10.0)
    plant, m = Plant.from_scenario(scn), np.array([40.0, -30.0, 20.0])
    T = np.array([mrp_to_dcm(ref.sigma_BN[k]).T @ plant.environment_torques(ref.t[k], ref.x[k], m)[3:6]
                  for k in range(51)])
    impulse = np.sum(0.5 * (T[1:] + T[:-1]) * np.diff(ref.t[:51])[:, None], axis=0)
    assert np.linalg.norm(impulse) > 1e-3
    np.testing.assert_allclose(ref.ledger_N[50] - zero.ledger_N[50], impulse, rtol=1e-4)
    np.testing.assert_allclose(ref.ledger_N[-1] - ref.ledger_N[50], zero.ledger_N[-1] - zero.ledger_N[50], rtol=1e-3)
