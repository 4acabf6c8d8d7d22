"""What a GNC engineer reads and scripts (issue 26): results that follow the run's reference, faults, wheel layout
and navigation; one metric set with units; units in every Parquet file; the campaign tables; the flat Python
namespace; dispersions by field path; one orbit and one momentum capacity; the first-run notice.

Fast: synthetic results (no closed loop) except a few short runs of S0 with ideal wheels (about a second each).
The closed-loop checks of a tracking run on estimates with a fault on a pyramid are in
tests/test_report_tracking_browser.py.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flexsat import config as cfg
from flexsat.attitude import mrp_to_euler321
from flexsat.errors import ConfigError
from flexsat.metrics import compute_metrics, per_axis_reference_time
from flexsat.report import figures as F
from flexsat.sim import SimResult

REPO = Path(__file__).resolve().parents[1]

PYRAMID = """
base = "S0"
name = "pyr"
[wheels]
layout = "pyramid"
actuator = "ideal"
I_w = [10.0, 10.0, 10.0, 10.0]
[faults]
effectiveness = [1.0, 0.5, 1.0, 1.0]
onset = 20.0
[initial]
attitude = [0.0, 0.0, 0.0]
omega_BN_B = [0.0, 0.0, 0.0]
[reference]
kind = "slew"
target = [30.0, 0.0, 0.0]
[sim]
t_final = 40.0
dt = 0.01
dt_log = 0.1
"""


def synthetic(scn, *, T_end: float | None = None, dt: float = 0.1, target_deg=(0.0, 0.0, 0.0)) -> SimResult:
    """A smooth synthetic run of ``scn``: the attitude goes from the identity to the Euler target exponentially."""
    from flexsat.attitude import euler321_to_mrp, mrp_principal_angle

    t = np.arange(0.0, (scn.sim.t_final if T_end is None else T_end) + 1e-9, dt)
    n = t.size
    tgt = np.radians(np.asarray(target_deg, float))
    frac = 1.0 - np.exp(-t / 5.0)
    sigma = np.array([euler321_to_mrp(*(f * tgt)) for f in frac])
    eul = np.degrees(np.array([mrp_to_euler321(s) for s in sigma]))
    nw = np.shape(scn.wheels.axes)[1]
    nm = np.size(scn.spacecraft.modes.omega_f)
    G = np.asarray(scn.wheels.axes, float)
    u = np.outer(np.exp(-t / 5.0), [6.0, 6.0, 9.0])  # body torques above one wheel's tau_max = 5 N m
    tau = -(np.linalg.pinv(G) @ u.T).T
    z3 = np.zeros((n, 3))
    eta = 0.01 * np.sin(t)[:, None] * np.ones(nm)
    return SimResult(
        scenario=scn, t=t, sigma_BN=sigma, omega_BN_B=np.gradient(sigma, dt, axis=0), eta=eta,
        eta_dot=np.gradient(eta, dt, axis=0), h_w=np.zeros((n, nw)), i_a=np.zeros((n, 0)), ledger_N=z3,
        Omega=np.zeros((n, nw)), H_N=z3, H_norm=np.zeros(n), E_kin=np.zeros(n), E_pot=np.zeros(n),
        E_mag=np.zeros(n), voltage=np.zeros((n, 0)), P_elec=np.zeros(n), tau_cmd=tau, tau_w=tau, u_c=u, u_c_raw=u,
        u_delivered=u, u_p=z3, v=z3, v_eff=z3, xi_hat=z3, d=z3, euler_deg=eul,
        att_error_deg=np.degrees([mrp_principal_angle(s) for s in sigma]),
        sigma_RN=np.broadcast_to(euler321_to_mrp(*tgt), (n, 3)).copy(), sigma_BR=sigma, omega_BR_B=z3, mpc={})


@pytest.fixture(scope="module")
def pyramid():
    return cfg.loads_scenario(PYRAMID, "pyramid")


@pytest.fixture(scope="module")
def short_s0():
    """S0, ideal wheels, 2 s at 10 ms: a closed loop of about a second."""
    from flexsat.sim import simulate

    scn = cfg.loads_scenario('base = "S0"\n[wheels]\nactuator = "ideal"\n[sim]\ndt = 0.01\nt_final = 2.0\n', "s0")

    return simulate(scn)


# ----------------------------------------------------------------------------- the reference time, the figures
def test_per_axis_reference_time_is_measured_from_the_initial_attitude_to_the_target(pyramid):
    t = per_axis_reference_time(pyramid)  # identity -> 30 deg about x: only phi moves
    J = pyramid.truth_spacecraft().J_s
    u = pyramid.wheels.tau_max * np.abs(np.asarray(pyramid.wheels.axes)) @ np.asarray(pyramid.faults.effectiveness)
    assert t["t_min_phi"] == pytest.approx(2.0 * math.sqrt(math.radians(30.0) * J[0, 0] / u[0]), rel=1e-12)
    assert t["t_min_theta"] == pytest.approx(0.0, abs=1e-6) and t["t_min_eigen"] > 0.0
    # regulating: the rotation to the origin, as before (the reproduction tables' "time-optimal bound")
    s1 = cfg.load_builtin("S1")
    ang = np.abs(mrp_to_euler321(s1.initial.sigma_BN))
    assert per_axis_reference_time(s1)["t_min_theta"] == pytest.approx(
        2.0 * math.sqrt(ang[1] * s1.truth_spacecraft().J_s[1, 1] / s1.wheels.tau_max), rel=1e-12)


def test_settling_over_the_reference_time_is_finite_for_a_settled_slew(pyramid):
    m = compute_metrics(synthetic(pyramid, target_deg=(30.0, 0.0, 0.0)))
    assert math.isfinite(m.settle_time) and 0.0 < m.settle_over_bound < math.inf


def test_euler_zoom_panels_are_centred_on_the_target(pyramid):
    res = synthetic(pyramid, target_deg=(30.0, 0.0, 0.0))
    _, axes = F.plot_euler_angles(res)
    lo, hi = axes[0, 1].get_ylim()
    assert (lo + hi) / 2 == pytest.approx(30.0, abs=1e-9) and hi - lo == pytest.approx(2.0)
    assert axes[1, 1].get_ylim() == pytest.approx((-1.0, 1.0))


def _const_lines(a):
    return [ln for ln in a.get_lines() if len(set(np.round(ln.get_ydata(), 12))) == 1]


def test_torque_figure_draws_the_faulted_authority_only_after_onset_and_the_body_capacity_of_a_pyramid(pyramid):
    res = synthetic(pyramid)
    _, axes = F.plot_torques(res)
    G = np.abs(np.asarray(pyramid.wheels.axes, float))
    cap = 5.0 * G.sum(axis=1)
    auth = 5.0 * G @ np.asarray(pyramid.faults.effectiveness)
    for i, a in enumerate(axes[:, 0]):
        levels = {round(abs(float(ln.get_ydata()[0])), 9) for ln in _const_lines(a)}
        assert round(5.0, 9) not in levels  # the per-wheel limit is no body-axis limit for a pyramid
        assert round(float(cap[i]), 9) in levels
        for ln in _const_lines(a):
            if "authority" in ln.get_label():
                assert min(ln.get_xdata()) == pytest.approx(20.0)  # from the fault's onset on
                assert abs(float(ln.get_ydata()[0])) == pytest.approx(auth[i])
    assert any("authority" in ln.get_label() for a in axes[:, 0] for ln in a.get_lines())
    _, ax2 = F.plot_delivered_vs_commanded(res)
    labels = {ln.get_label() for ln in ax2[0, 0].get_lines()}
    assert "fault model G E_f G⁺ u_c + G ū" in labels and "fault model E_f u_c + ū" not in labels


def test_quick_look_set_follows_what_the_run_contains(pyramid):
    from flexsat.report.quicklook import FIGURES

    res = synthetic(pyramid, target_deg=(30.0, 0.0, 0.0))
    applies = {k for k, (_, _, ok) in FIGURES.items() if ok(res)}
    assert {"reference_vs_actual", "pointing_error", "delivered_vs_commanded"} <= applies
    assert not applies & {"estimation_errors", "pointing_spectrum", "wheel_momentum", "imbalance_jitter"}
    nav = replace(res, navigation={"knowledge_error_arcsec": np.zeros((res.t.size, 3))})
    speed = replace(res, scenario=res.scenario.with_(**{"wheels.Omega_max": 100.0}))
    jit = replace(res, scenario=res.scenario.with_(**{"wheels.imbalance": "jitter_simple"}),
                  T_jit=np.ones((res.t.size, 3)))
    assert {"estimation_errors", "pointing_spectrum"} <= {k for k, (_, _, ok) in FIGURES.items() if ok(nav)}
    assert {"wheel_momentum", "wheel_speed_limits"} <= {k for k, (_, _, ok) in FIGURES.items() if ok(speed)}
    assert "imbalance_jitter" in {k for k, (_, _, ok) in FIGURES.items() if ok(jit)}
    regulate = synthetic(cfg.load_builtin("S0"), T_end=10.0)
    assert not {k for k, (_, _, ok) in FIGURES.items() if ok(regulate)} & {"reference_vs_actual", "pointing_error"}


# ----------------------------------------------------------------------------- one metric set with units
STEP = ("overshoot_pct", "rise_time", "peak_rate_deg_s", "peak_wheel_speed", "peak_hw_norm", "time_torque_limit",
        "time_voltage_limit", "time_speed_limit", "peak_tracking_error_deg")


def test_step_response_figures_of_a_known_response():
    from flexsat.attitude import euler321_to_mrp
    from flexsat.metrics import step_response

    t = np.arange(0.0, 20.0, 0.01)
    # phi: 10 deg -> 0 with a 10 % undershoot past the target (a damped cosine), others at rest
    phi = 10.0 * np.exp(-t / 3.0) * np.cos(np.pi * t / 6.0)
    err = np.array([euler321_to_mrp(math.radians(p), 0.0, 0.0) for p in phi])
    sr = step_response(t, err)
    assert sr["overshoot_pct"] == pytest.approx(100.0 * np.max(-phi) / 10.0, rel=1e-6)
    i90, i10 = np.flatnonzero(np.abs(phi) <= 9.0)[0], np.flatnonzero(np.abs(phi) <= 1.0)[0]
    assert sr["rise_time"] == pytest.approx(t[i10] - t[i90], abs=1e-9)
    assert math.isnan(step_response(t, np.zeros((t.size, 3)))["rise_time"])


def test_one_metric_set_with_units_for_simulate_compare_campaigns_and_python(short_s0, tmp_path):
    from flexsat.metrics import METRIC_UNITS, metric_unit, run_metrics

    m = run_metrics(short_s0)
    assert set(STEP) <= set(m)
    missing = [k for k in m if not metric_unit(k)]
    assert not missing, f"metrics without a unit: {missing}"
    from flexsat.campaign.cases import simulate_and_measure
    from flexsat.report.compare import COMPARE_METRICS, compare_metrics

    assert set(STEP) - {"time_voltage_limit"} <= {k for k, _, _ in COMPARE_METRICS}
    assert all(u == METRIC_UNITS[k] for k, _, u in COMPARE_METRICS)
    cm = compare_metrics(short_s0)
    assert cm["rise_time"] == m["rise_time"] and cm["peak_rate_deg_s"] == m["peak_rate_deg_s"]
    assert simulate_and_measure(short_s0.scenario).keys() == m.keys()  # the same set; same numbers below
    assert simulate_and_measure(short_s0.scenario)["peak_rate_deg_s"] == m["peak_rate_deg_s"]
    import flexsat

    assert flexsat.run_metrics(short_s0) == m


def test_tracking_metrics_are_in_the_one_set(pyramid):
    from flexsat.metrics import metric_unit, run_metrics

    res = synthetic(pyramid, target_deg=(30.0, 0.0, 0.0))
    m = run_metrics(res)
    assert "track_settle_time" in m and metric_unit("track_settle_time") == "s"
    from flexsat.report.compare import COMPARE_METRICS

    assert "track_settle_time" in {k for k, _, _ in COMPARE_METRICS}


def test_simulate_cli_writes_units_and_prints_them(tmp_path, capsys):
    from flexsat.cli import main

    out = tmp_path / "run"
    assert main(["simulate", "S0", "--out", str(out), "--t-final", "0.2"]) == 0
    printed = capsys.readouterr().out
    assert " s\n" in printed and "peak_torque" in printed and " N m" in printed
    units = json.loads((out / "metric_units.json").read_text())
    assert set(units) == set(json.loads((out / "metrics.json").read_text()))
    _assert_every_numeric_column_has_a_unit(out / "trajectory.parquet")
    _assert_every_numeric_column_has_a_unit(out / "mpc.parquet")


def _assert_every_numeric_column_has_a_unit(path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = pq.read_schema(path)
    numeric = [f for f in schema if pa.types.is_integer(f.type) or pa.types.is_floating(f.type)
               or pa.types.is_boolean(f.type)]
    assert numeric
    bad = [f.name for f in numeric if not (f.metadata and f.metadata.get(b"unit"))]
    assert not bad, f"{path.name}: numeric columns without a unit: {bad}"


# ----------------------------------------------------------------------------- campaigns
CAMPAIGN = """
[campaign]
name = "zeta_wheel"
scenario = "S0"
runs = 3
seed = 26

[overrides.wheels]
layout = "pyramid"
actuator = "ideal"
I_w = [10.0, 10.0, 10.0, 10.0]

[overrides.sim]
t_final = 0.5
dt = 0.01

[[variant]]
name = "hybrid"

[dispersion."spacecraft.modes.zeta[1]"]
dist = "uniform"
low = 0.002
high = 0.02

[dispersion."faults.effectiveness"]   # which wheel fails (one of four, at 10 %)
dist = "choice"
values = [[0.1, 1.0, 1.0, 1.0], [1.0, 0.1, 1.0, 1.0], [1.0, 1.0, 0.1, 1.0], [1.0, 1.0, 1.0, 0.1]]

[output]
worst = 2
sample = 1
"""


def test_dispersions_by_field_path_and_a_discrete_wheel_failure(tmp_path):
    from flexsat.campaign import build_case, loads_campaign

    c = loads_campaign(CAMPAIGN, "zeta.toml")
    seen = set()
    for i in range(12):
        case = build_case(c, i)
        z = case.values["disp.spacecraft.modes.zeta[1]"]
        assert 0.002 <= z <= 0.02 and case.scenario.spacecraft.modes.zeta[1] == z
        assert case.scenario.spacecraft.modes.zeta[0] == c.base.spacecraft.modes.zeta[0]
        k = int(case.values["disp.faults.effectiveness.choice"])
        eff = np.asarray(case.scenario.faults.effectiveness)
        assert eff[k] == 0.1 and np.count_nonzero(eff == 1.0) == 3
        assert [case.values[f"disp.faults.effectiveness[{j}]"] for j in range(4)] == eff.tolist()
        seen.add(k)
        cfg.validate_scenario(case.scenario)
    assert len(seen) >= 3  # the choice draws every wheel over a dozen runs (p of missing two: < 1 %)
    again = build_case(loads_campaign(CAMPAIGN, "zeta.toml"), 5)
    assert again.values == build_case(c, 5).values  # a case depends on (campaign, index) only


@pytest.mark.parametrize("table, fragment", [
    ('[dispersion."spacecraft.modes.zetta[1]"]\ndist = "uniform"\nlow = 0.0\nhigh = 1.0\n', "did you mean 'spacecraft.modes.zeta'"),
    ('[dispersion."spacecraft.modes.zeta[7]"]\ndist = "uniform"\nlow = 0.0\nhigh = 1.0\n', "index [7] is outside"),
    ('[dispersion."faults.effectiveness"]\ndist = "choice"\nvalues = [[1.0, 0.0], [0.0, 1.0]]\n', "each row needs 3"),
    ('[dispersion."faults.effectiveness[0]"]\ndist = "choice"\nvalues = [[1.0, 0.0, 1.0]]\n', "takes finite numbers"),
    ('[dispersion."wheels.actuator"]\ndist = "uniform"\nlow = 0.0\nhigh = 1.0\n', "is a str field"),
    ('[dispersion."faults.onset"]\ndist = "choice"\nvalues = [0.0, 1.0]\nweights = [1.0]\n', "need 2 finite numbers"),
    ('[dispersion."faults.onset"]\ndist = "choice"\nvalues = [0.0, 1.0]\nlow = 0.0\n', "does not apply"),
    ('[dispersion."sensors.seed"]\ndist = "uniform"\nlow = 0.0\nhigh = 9.0\n', "is an integer"),
    ('[dispersion.modal_dampin]\ndist = "uniform"\nlow = 0.0\nhigh = 1.0\n', "did you mean 'modal_damping'"),
])
def test_field_path_dispersion_errors_are_one_line(table, fragment):
    from flexsat.campaign import loads_campaign

    head = '[campaign]\nname = "x"\nscenario = "S2"\nruns = 2\nseed = 1\n[[variant]]\nname = "a"\n'
    with pytest.raises(ConfigError) as exc:
        loads_campaign(head + table, "bad.toml")
    msg = str(exc.value)
    assert fragment in msg and "\n" not in msg and msg.startswith("bad.toml: dispersion."), msg


def test_campaign_parquet_files_carry_units_and_the_tables_read_like_a_report(tmp_path, capsys):
    from flexsat.cli import main

    camp = tmp_path / "zeta.toml"
    camp.write_text(CAMPAIGN, encoding="utf-8")
    out = tmp_path / "c"
    assert main(["campaign", str(camp), "--out", str(out), "--jobs", "1"]) == 0
    text = capsys.readouterr().out
    assert "success 3/3 = 100.0 %" in text
    assert "2 worst runs" in text  # output.worst, the one count
    for p in [out / "summary.parquet", *sorted((out / "parts").glob("*.parquet")),
              *sorted((out / "trajectories").glob("*.parquet"))]:
        _assert_every_numeric_column_has_a_unit(p)
    import pyarrow.parquet as pq

    units = {f.name: f.metadata[b"unit"].decode() for f in pq.read_schema(out / "summary.parquet") if f.metadata}
    assert units["metric.settle_time"] == "s" and units["disp.spacecraft.modes.zeta[1]"] == "-"
    assert units["metric.peak_rate_deg_s"] == "deg/s" and units["wall_time_s"] == "s"
    assert main(["campaign-report", str(out)]) == 0
    page = (out / "report.html").read_text(encoding="utf-8")
    assert "100.0 %" in page and ">1<" not in page.split("Summary per variant")[1].split("</table>")[0]
    assert str(camp) not in page and "zeta.toml" in page  # the file name, not the absolute path
    worst = page.split("<h2>Worst runs</h2>")[1].split("<h3>")[1].split("</table>")[0]
    assert worst.count("<tr>") == 1 + 2  # header + output.worst rows
    assert main(["campaign-report", str(out), "--full-paths"]) == 0
    assert str(camp) in (out / "report.html").read_text(encoding="utf-8")


def test_scatter_plots_stay_readable_at_a_few_hundred_runs():
    import pandas as pd

    from flexsat.campaign.plots import plot_metric_vs_parameters, scatter_style

    rng = np.random.default_rng(0)
    n = 400
    df = pd.DataFrame({"index": np.arange(n), "variant": "a", "status": "ok",
                       "disp.x": rng.uniform(0, 1, n), "disp.k": rng.integers(0, 4, n).astype(float)})
    df["metric.settle_time"] = 10 + 5 * df["disp.x"] + rng.normal(0, 1, n)
    fig, axes = plot_metric_vs_parameters(df, "settle_time")
    coll = axes[0].collections[0]
    assert coll.get_alpha() <= 0.2 and float(np.max(coll.get_sizes())) <= 4.0
    assert scatter_style(10) == (16.0, 0.8)
    med = [ln for ln in axes[0].get_lines() if ln.get_gid() == "median"]
    assert med and np.all(np.diff(med[0].get_ydata()) > -1.0)  # the binned median follows the trend
    xk = axes[1].collections[0].get_offsets()[:, 0]
    assert len(np.unique(np.round(xk, 6))) > 4  # a discrete parameter is spread about its values


# ----------------------------------------------------------------------------- compare with a user controller
def test_compare_with_controller_hybrid_on_a_python_controller_scenario(tmp_path):
    from flexsat.report.compare import resolve_input

    p = tmp_path / "user.toml"
    p.write_text('base = "S0"\n[controller]\nkind = "python"\nentry = "plugin_controllers:make_zero"\n'
                 '[controller.options]\nscale = 1.0\n', encoding="utf-8")
    (hyb, base), = [resolve_input(str(p), controllers=["hybrid", "baseline"])]
    assert hyb.controller.kind == "hybrid" and hyb.controller.entry == "" and dict(hyb.controller.options) == {}
    assert base.controller.kind == "baseline"
    (own,) = resolve_input(str(p), controllers=["python"])
    assert own.controller.entry == "plugin_controllers:make_zero" and dict(own.controller.options) == {"scale": 1.0}


# ----------------------------------------------------------------------------- one orbit, one momentum capacity
def test_the_orbit_frames_read_the_one_orbit_of_the_run():
    from flexsat.guidance import build_reference

    scn = cfg.loads_scenario('[reference]\nkind = "nadir"\n[environment.orbit]\na = 7078137.0\ni_deg = 51.6\n'
                             'raan_deg = 10.0\nargp_deg = 5.0\nf0_deg = 15.0\n', "nadir")
    o = build_reference(scn).orbit
    assert (o.a, o.inclination, o.raan, o.arg_latitude) == (7078137.0, math.radians(51.6), math.radians(10.0),
                                                            math.radians(20.0))
    for old in ("altitude = 500e3", "inclination = 45.0", "raan = 0.0", "arg_latitude = 0.0", "h_w_max = 10.0"):
        with pytest.raises(ConfigError, match=r"no longer a key: .*(environment\.orbit|Omega_max)"):
            cfg.loads_scenario(f"[reference]\n{old}\n", "old")
    nadir = cfg.load_builtin("nadir_orbit")  # its numbers kept: 500 km, 45 deg
    assert nadir.environment.orbit.a == 6378137.0 + 500e3 and nadir.environment.orbit.i_deg == 45.0
    with pytest.raises(cfg.ScenarioErrors, match="needs a circular orbit"):
        cfg.loads_scenario('[reference]\nkind = "hill"\n[environment.orbit]\nkind = "keplerian"\ne = 0.1\n', "e")


def test_the_planner_reads_the_wheels_momentum_capacity():
    from flexsat.guidance import build_reference
    from flexsat.params import wheel_momentum_capacity

    base = cfg.loads_scenario('[reference]\nkind = "slew"\ntarget = [60.0, 0.0, 0.0]\nrate_limit = 1.0\n'
                              '[initial]\nattitude = [0.0, 0.0, 0.0]\n', "slew")
    free = build_reference(base).plan
    capped = build_reference(base.with_(**{"wheels.Omega_max": 0.2})).plan
    h = wheel_momentum_capacity(base.with_(**{"wheels.Omega_max": 0.2}).wheels)
    assert h == pytest.approx(0.2 * float(np.min(base.wheels.I_w)))
    assert capped.describe()["limited_by"] == "momentum" and capped.duration > free.duration
    assert capped.describe()["peak_wheel_momentum_fraction"] == pytest.approx(base.reference.momentum_margin, rel=1e-9)
    assert wheel_momentum_capacity(base.wheels) == math.inf


# ----------------------------------------------------------------------------- the flat namespace
def test_import_flexsat_exposes_a_flat_lazy_namespace():
    code = ("import sys, flexsat as fs; heavy = [m for m in ('numba', 'matplotlib', 'flexsat.sim') if m in sys.modules];"
            "print(heavy, callable(fs.load), callable(fs.simulate), callable(fs.compare), callable(fs.run_metrics),"
            " callable(fs.run_campaign), fs.METRIC_UNITS['rise_time'])")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={**__import__("os").environ, "PYTHONPATH": str(REPO / "src")})
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[] True True True True True s"


def test_load_takes_a_name_or_a_path_with_one_clear_error_for_neither(tmp_path):
    import flexsat as fs

    assert fs.load("S2").name == "S2"
    p = tmp_path / "mine.toml"
    p.write_text('base = "S2"\nname = "mine"\n', encoding="utf-8")
    assert fs.load(p).name == "mine" and fs.load(str(p)).name == "mine"
    with pytest.raises(ConfigError, match=r"'S22' is neither a built-in scenario .* nor an existing file"):
        fs.load("S22")
    with pytest.raises(ConfigError, match="built-in scenario: flexsat.load"):
        cfg.load_scenario("S2")  # once a raw FileNotFoundError


def test_with_validates_dotted_overrides_and_the_repr_is_short():
    import flexsat as fs

    sc = fs.load("S2")
    s2 = sc.with_(**{"spacecraft.modes.zeta[1]": 0.01})
    assert s2.spacecraft.modes.zeta.tolist() == [0.0056, 0.01, 0.0128] and sc.spacecraft.modes.zeta[1] == 0.0086
    assert sc.with_({"sim.t_final": 20.0}).sim.t_final == 20.0 == sc.with_(sim__t_final=20.0).sim.t_final
    assert sc.with_(**{"faults.effectiveness[2]": 0.3}).faults.effectiveness.tolist() == [0.6, 0.5, 0.3]
    with pytest.raises(cfg.ScenarioErrors, match="J_s is not symmetric"):  # one element of a matrix: checked
        sc.with_(**{"spacecraft.J_s[0][1]": 2.0})
    with pytest.raises(cfg.ScenarioErrors, match="spacecraft.modes.zeta: must be >= 0"):
        sc.with_(**{"spacecraft.modes.zeta[1]": -0.01})
    with pytest.raises(ConfigError, match="index 5 is out of range"):
        sc.with_(**{"spacecraft.modes.zeta[5]": 0.01})
    with pytest.raises(ConfigError, match="did you mean 'sim.t_final'"):
        sc.with_(**{"sim.tfinal": 1.0})
    r = repr(sc)
    assert len(r) < 200 and r.startswith("Scenario('S2': controller='hybrid'") and "faults from 0 s" in r


# ----------------------------------------------------------------------------- the first-run notice
def test_first_run_notice_gives_a_figure_only_for_a_cold_cache_and_the_measured_one(tmp_path, monkeypatch):
    from flexsat import cli
    from flexsat.kernels import COLD_COMPILE_S

    assert "about" not in cli.compile_notice(False, 95.0)
    assert cli.compile_notice(True, None).endswith(f"about {COLD_COMPILE_S:.0f} s")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert cli.measured_compile_s() is None
    from flexsat import kernels

    monkeypatch.setattr(cli._CompileTimer, "cold", True)
    monkeypatch.setattr(cli._CompileTimer, "total", 97.4)
    monkeypatch.setattr(kernels._Ahead, "total_s", 0.0)  # (no two-process compilation in this process)
    cli.record_compile_time()
    assert cli.measured_compile_s() == 97.4
    monkeypatch.setattr(cli._CompileTimer, "total", 2.5)  # a cold run compiled mostly in two processes: both counted
    monkeypatch.setattr(kernels._Ahead, "total_s", 15.0)
    cli.record_compile_time()
    assert cli.measured_compile_s() == 17.5
    monkeypatch.setattr(cli._CompileTimer, "total", 97.4)
    monkeypatch.setattr(kernels._Ahead, "total_s", 0.0)
    cli.record_compile_time()
    assert cli.compile_notice(True, cli.measured_compile_s()).endswith("about 97 s")
