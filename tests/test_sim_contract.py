"""The result contract (issue 10, items 4 to 6): one truth plant, one signal table, status on every run.

``simulate`` and ``propagate`` build the same truth plant (one piezo rule) and write the same
columns, order and units for the plant's state; a run that goes non-finite or diverges says so;
units travel with the files; the MPC branch has one numbering; ``tau_max = inf`` works in the
kernel and is refused clearly by the closed loop.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pyarrow.parquet as pq
import pytest

from flexsat import signals
from flexsat.cli import main
from flexsat.config import load_builtin
from flexsat.dynamics.inputs import InputSchedule
from flexsat.dynamics.integrate import propagate
from flexsat.dynamics.plant import Plant
from flexsat.metrics import compute_metrics
from flexsat.params import ParameterError
from flexsat.sim import STATUSES, SimResult, build_controller, build_plant, simulate


def _no_controller(name="S2", t_final=2.0, **wheels):
    scn = load_builtin(name)
    return replace(scn, controller=replace(scn.controller, kind="none", piezo=True),
                   wheels=replace(scn.wheels, **wheels), sim=replace(scn.sim, t_final=t_final, dt=1e-3, dt_log=0.1))


@pytest.fixture(scope="module")
def free_pair():
    """A ``kind = "none"`` scenario (zero wheel commands) run by simulate and by propagate."""
    scn = _no_controller(actuator="dc_motor")
    res = simulate(scn)
    traj = propagate(scn, InputSchedule.zeros(scn.wheels.n_wheels))
    return scn, res, traj


def test_simulate_and_propagate_build_the_same_truth_plant():
    scn = _no_controller()
    a, b = build_plant(scn), Plant.from_scenario(scn)
    for name, x in a.model._asdict().items():
        np.testing.assert_array_equal(x, getattr(b.model, name), err_msg=name)
    assert np.any(a.model.K_p != 0)  # controller.piezo = true: the analog loop runs without a flight controller
    off = build_plant(replace(scn, controller=replace(scn.controller, piezo=False)))
    assert np.all(off.model.K_p == 0)


def test_simulate_and_propagate_write_the_same_columns_for_the_same_state(free_pair, tmp_path):
    scn, res, traj = free_pair
    sim_cols, prop_cols = res.columns(), traj.columns()
    plant_names = signals.column_names(signals.PLANT_SIGNALS, 3, 3, True)
    assert list(prop_cols) == plant_names
    assert list(sim_cols)[: len(plant_names)] == plant_names  # the plant block first, same order
    assert {c: u for c, u in res.units().items() if c in prop_cols} == traj.units()
    assert {"Ekin", "Epot", "Emag", "Hnorm"} <= set(prop_cols)
    # the same state: the two integrators cut the time axis differently, so agreement is to rounding
    np.testing.assert_allclose(res.t, traj.t, rtol=1e-12, atol=0)  # k dt_c vs k dt_out
    for c in plant_names:
        a, b = sim_cols[c], prop_cols[c]
        scale = max(float(np.max(np.abs(b))), 1e-12)
        assert np.max(np.abs(a - b)) <= 1e-9 * scale, c
    assert np.max(np.abs(res.u_p)) > 0  # the piezo loop acted in both
    # and the files: same names and units in both Parquet schemas
    res.save(tmp_path / "sim")
    traj.to_parquet(tmp_path / "prop.parquet")
    s_units = signals.read_parquet_units(tmp_path / "sim" / "trajectory.parquet")
    p_units = signals.read_parquet_units(tmp_path / "prop.parquet")
    assert pq.read_schema(tmp_path / "prop.parquet").names == plant_names
    assert pq.read_schema(tmp_path / "sim" / "trajectory.parquet").names[: len(plant_names)] == plant_names
    assert p_units == {c: s_units[c] for c in plant_names} and p_units["HN1"] == "N m s"


def test_units_travel_in_dataframe_attrs(free_pair):
    _, res, traj = free_pair
    df, dp = res.to_pandas(), traj.to_pandas()
    assert df.attrs["units"]["omega1"] == "rad/s" and df.attrs["units"]["volt2"] == "V"
    assert dp.attrs["units"] == traj.units() and set(dp.attrs["units"]) == set(dp.columns)


def test_energies_of_the_log_match_the_plant_methods(free_pair):
    scn, res, traj = free_pair
    plant = build_plant(scn)
    k = len(traj.t) // 2
    x = traj.x[k]
    assert np.isclose(traj.E_kin[k], plant.kinetic_energy(x), rtol=1e-13, atol=0)
    assert np.isclose(traj.E_pot[k], plant.potential_energy(x), rtol=1e-13, atol=0)
    assert np.isclose(traj.E_mag[k], plant.magnetic_energy(x), rtol=1e-13, atol=0)
    np.testing.assert_allclose(traj.H_N[k], plant.momentum_N(x), rtol=0, atol=1e-13 * np.linalg.norm(traj.H_N[k]))
    xs = np.concatenate([res.sigma_BN[k], res.omega_BN_B[k], res.eta[k], res.eta_dot[k], res.h_w[k], res.i_a[k],
                         res.ledger_N[k]])  # the state block of the log is x
    np.testing.assert_allclose(xs, x, rtol=0, atol=1e-9 * np.max(np.abs(x)))
    assert len(repr(traj)) < 200
    assert res.P_elec[k] == pytest.approx(plant.electrical_power(xs, res.tau_cmd[k]), rel=1e-13, abs=0)
    assert res.E_kin[k] == pytest.approx(plant.kinetic_energy(xs), rel=1e-13, abs=0)
    assert res.E_mag[k] == pytest.approx(plant.magnetic_energy(xs), rel=1e-13, abs=0) and res.E_mag[k] > 0


class _Command:
    """A controller holding one wheel command (``value`` from ``t_bad`` on, zero before)."""

    def __init__(self, n, value, t_bad):
        self.n, self.value, self.t_bad = n, value, t_bad

    def reset(self, t0, meas):
        pass

    def update(self, t, meas):
        from flexsat.control.base import ControlOutput

        tau = np.full(self.n, self.value if t >= self.t_bad else 0.0)
        z = np.zeros(3)
        return ControlOutput(tau_cmd=tau, u_c=z, u_c_raw=z, v=z, v_eff=z, xi_hat=z, u_p=z, mpc=None)


def test_a_non_finite_run_is_reported_as_such(caplog):
    scn = _no_controller(actuator="ideal", t_final=1.0)
    res = simulate(scn, controller=_Command(3, np.nan, 0.5))
    assert res.status == "nonfinite" and not res.success and "non-finite" in res.message
    assert "t = 0.5" in res.message and res.t[-1] <= 0.5
    assert compute_metrics(res).has_nan == 1.0
    assert "nonfinite" in repr(res) and len(repr(res)) < 200


def test_a_diverged_run_is_reported_as_such():
    scn = _no_controller(actuator="ideal", t_final=5.0, tau_max=np.inf)
    res = simulate(scn, controller=_Command(3, 1e7, 0.2))
    assert res.status == "diverged" and not res.success and "diverged" in res.message
    assert res.t[-1] < 5.0 and np.all(np.isfinite(res.omega_BN_B))


def test_an_ok_run_and_its_short_repr(free_pair):
    _, res, _ = free_pair
    assert res.status == "ok" and res.success and res.message == "" and res.qps is None
    r = repr(res)
    assert r.startswith("SimResult(") and "status='ok'" in r and "samples=21" in r and len(r) < 200
    assert set(STATUSES) >= {"ok", "nonfinite", "diverged"}
    with pytest.raises(ValueError, match="status"):
        replace(res, status="fine")


def test_save_load_round_trips_the_contract(tmp_path):
    scn = _no_controller(actuator="ideal", t_final=1.0)
    res = simulate(scn, controller=_Command(3, np.nan, 0.5))
    res.save(tmp_path / "r")
    meta = json.loads((tmp_path / "r" / "result.json").read_text())
    assert meta["status"] == "nonfinite" and meta["success"] is False
    back = SimResult.load(tmp_path / "r")
    assert (back.status, back.success, back.message) == (res.status, res.success, res.message)
    assert list(back.columns()) == list(res.columns())
    for name in ("E_kin", "E_pot", "E_mag", "H_norm", "P_elec", "Omega", "i_a"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name), err_msg=name)


def test_mpc_statuses_are_strings_and_branches_keep_their_number():
    scn = load_builtin("S2")
    scn = replace(scn, sim=replace(scn.sim, t_final=1.0))
    res = simulate(scn, record_qps=True)
    st = res.mpc["status"]
    assert st.dtype.kind == "U" and set(st) <= {"optimal", "infeasible", "max_iterations", "fallback"}
    assert isinstance(res.qps, list) and len(res.qps) >= len(st)
    m = compute_metrics(res).as_dict()
    br = np.asarray(res.mpc["branch"])
    for b in (0, 1, 2):
        assert m[f"mpc_branch_fraction_{b}"] == pytest.approx(float(np.mean(br == b)), abs=0)
    assert "mpc_branch_fraction_3" not in m
    assert m["mpc_branch_fraction_0"] > 0.5  # the full QP is the common case


@pytest.mark.parametrize("actuator", ["ideal", "dc_motor"])
def test_tau_max_inf_works_in_the_kernel(actuator):
    """``tau_max = inf`` disables the command limit in the kernel: the same numbers as a limit never reached."""
    big = InputSchedule.from_arrays([0.0, 0.5], [[40.0, -30.0, 25.0], [-10.0, 5.0, 0.0]])
    runs = []
    for lim in (np.inf, 1e300):
        scn = _no_controller(actuator=actuator, t_final=1.0, tau_max=lim)
        runs.append(propagate(scn, big, dt_out=0.1))
    a, b = runs
    assert a.success and np.all(np.isfinite(a.x))
    np.testing.assert_array_equal(a.x, b.x)  # the same code path: clip at inf is the identity
    clipped = propagate(_no_controller(actuator=actuator, t_final=1.0, tau_max=2.0), big, dt_out=0.1)
    assert not np.allclose(a.x, clipped.x)


def test_tau_max_inf_in_the_closed_loop_is_refused_by_the_validator():
    """The plant takes ``inf``; the controllers size their torque box from the limit, so validation refuses it
    (one line naming the key) before anything runs."""
    from flexsat.config import validate_scenario

    scn = load_builtin("S2")
    scn = replace(scn, wheels=replace(scn.wheels, tau_max=np.inf), sim=replace(scn.sim, t_final=0.3))
    with pytest.raises(ParameterError, match="wheels.tau_max: inf .*needs controller.kind"):
        validate_scenario(scn)
    validate_scenario(replace(scn, controller=replace(scn.controller, kind="none")))  # open loop: accepted


def test_propagate_out_picks_the_format_from_the_suffix(tmp_path, capsys):
    base = ["propagate", "S2", "--t-final", "0.2", "--dt-out", "0.1"]
    assert main(base + ["--out", str(tmp_path / "x.parquet")]) == 0
    table = pq.read_table(tmp_path / "x.parquet")
    assert table.schema.names[:4] == ["t", "sigma1", "sigma2", "sigma3"] and table.num_rows == 3
    assert table.schema.field("omega1").metadata[b"unit"] == b"rad/s"
    assert main(base + ["--out", str(tmp_path / "x.csv")]) == 0
    assert (tmp_path / "x.csv").read_text().splitlines()[0].split(",") == table.schema.names
    capsys.readouterr()
    assert main(base + ["--out", str(tmp_path / "x.txt")]) == 2
    err = capsys.readouterr().err
    assert "x.txt" in err and ".parquet" in err and "Traceback" not in err
    assert not (tmp_path / "x.txt").exists()
