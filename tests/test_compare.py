"""``flexsat compare`` and :mod:`flexsat.report.compare`: tables against the runs' own metrics, differences,
mixed scenario / result inputs, duplicate labels, runs without FBL signals, bad inputs (one line, exit 2)."""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from flexsat.cli import main
from flexsat.metrics import compute_metrics
from flexsat.report import compare as C

try:
    from test_figures import fake_result
except ImportError:  # tests/ imported as a package
    from tests.test_figures import fake_result

T_FINAL = 2.0  # s: short real runs (about a second each on a warm cache)


def _csv(text: str) -> dict[str, list[str]]:
    rows = list(csv.reader(io.StringIO(text)))
    return {"header": rows[0], **{r[0]: r for r in rows[1:]}}


def _num(s: str) -> float:
    return float(s)  # repr of a float, "inf" or "nan"


def _fake(name: str = "S2", scale: float = 1.0, **changes):
    """A synthetic run (tests/test_figures.py) whose scenario ends where its log ends (so it has metrics)."""
    r = fake_result(name, scale=scale)
    scn = r.scenario
    scn = replace(scn, sim=replace(scn.sim, t_final=float(r.t[-1]), dt_log=float(r.t[1] - r.t[0])))
    return replace(r, scenario=scn, **changes)


@pytest.fixture(scope="module")
def two():
    a, b = _fake(scale=1.0), _fake(scale=0.5, wall_time=1.5)
    assert compute_metrics(a).has_nan == 0.0 and math.isfinite(compute_metrics(a).settle_2pct_phi)
    return a, b


def test_table_values_are_each_runs_own_metrics_and_differences_against_the_first(two):
    a, b = two
    comp = C.compare_runs([("big", a), ("small", b)])
    assert comp.labels == ["big", "small"]
    own = [compute_metrics(r).as_dict() for r in (a, b)]
    for row in comp.rows:
        for k, (r, m) in enumerate(zip((a, b), own)):
            want = C.compare_metrics(r)[row.key]
            if row.key in m:  # the metrics of compute_metrics pass through unchanged
                want = m[row.key]
            assert row.values[k] == want or (math.isnan(want) and math.isnan(row.values[k])), row.key
        d = row.values[1] - row.values[0]
        if math.isfinite(d):
            assert row.differences == (d,), row.key
    by = {r.key: r for r in comp.rows}
    assert by["settle_2pct"].values[0] == max(own[0][f"settle_2pct_{ax}"] for ax in ("phi", "theta", "psi"))
    assert by["wall_time"].values == (a.wall_time, 1.5)
    # the effort of the delivered torque, independently: the trapezoidal rule of numpy
    u = a.u_delivered
    assert by["torque_effort"].values[0] == pytest.approx(np.trapezoid(np.sum(u * u, axis=1), a.t), rel=1e-12)
    # fake runs use the ideal-actuator columns of a DC-motor scenario: P_elec is all zero
    assert by["electrical_energy"].values[0] == 0.0
    # the smaller run needs less torque: a negative difference
    assert by["peak_torque"].differences[0] < 0


def test_csv_and_markdown_carry_the_same_numbers(two):
    a, b = two
    comp = C.compare_runs([("big", a), ("small", b)])
    rows = _csv(comp.to_csv())
    assert rows["header"] == ["metric", "unit", "big", "small", "delta small"]
    assert rows["status"][2:] == ["ok", "ok", ""]
    for row in comp.rows:
        line = rows[row.key]
        assert line[1] == row.unit
        got = [_num(x) for x in line[2:]]
        want = [row.values[0], row.values[1], row.differences[0]]
        for g, w in zip(got, want):
            assert g == w or (math.isnan(g) and math.isnan(w)), row.key
    md = comp.to_markdown()
    assert "| metric | unit | big | small | Δ small − big |" in md
    fe = next(r for r in comp.rows if r.key == "final_error_deg")
    line = next(ln for ln in md.splitlines() if ln.startswith("| final attitude error |"))
    assert line == (f"| final attitude error | deg | {fe.values[0]:.4g} | {fe.values[1]:.4g} | "
                    f"{fe.differences[0]:+.4g} |")


def test_infinite_and_missing_values_are_named_not_subtracted():
    assert math.isnan(C._difference(math.inf, math.inf))
    assert C._difference(1.0, math.inf) == math.inf and math.isnan(C._difference(math.nan, 1.0))
    assert C._fmt("settle_time", math.inf) == "not settled" and C._fmt("peak_torque", math.nan) == "n/a"
    assert C._fmt("settle_time", math.inf, diff=True) == "+inf" and C._fmt("peak_torque", -2.0, diff=True) == "-2"


def test_duplicate_labels_are_made_unique():
    assert C.unique_labels(["a", "b", "a", "a"]) == ["a", "b", "a (2)", "a (3)"]
    assert C.unique_labels(["a", "a (2)", "a"]) == ["a", "a (2)", "a (3)"]
    r = _fake("S0")
    comp = C.compare_runs([("S0 hybrid", r), ("S0 hybrid", r)])
    assert comp.labels == ["S0 hybrid", "S0 hybrid (2)"]
    assert all(d == 0.0 or math.isnan(d) for row in comp.rows for d in row.differences)
    assert C.run_label(r) == "S0 hybrid"


def test_a_run_without_fbl_signals_or_mpc_records_is_compared_and_reported(two, tmp_path):
    """A user controller may log NaN for v, xi_hat, u_c_raw and no MPC step: figures and tables still work."""
    a, _ = two
    nan3 = np.full_like(a.v, np.nan)
    user = replace(a, v=nan3, v_eff=nan3, xi_hat=nan3, u_c_raw=nan3, mpc={})
    comp = C.compare_runs([("hybrid", a), ("user", user)])
    names = [n for n, _, _ in comp.figures()]
    assert names == ["attitude_error", "torques", "wheel_momentum", "modes"]
    page = comp.to_html(dpi=40)
    assert page.count("data:image/png;base64,") == 4 and "<script" not in page
    from flexsat.report import quicklook

    assert "qp_stats" not in [n for n, _, _ in quicklook.standard_figures(user)]


def test_a_failed_run_has_no_numbers_and_says_so(two):
    a, _ = two
    bad = replace(a, status="diverged", message="the plant state diverged at t = 3 s")
    comp = C.compare_runs([("ok", a), ("bad", bad)])
    for row in comp.rows:
        if row.key != "wall_time":
            assert math.isnan(row.values[1]) and math.isnan(row.differences[0]), row.key
    rows = _csv(comp.to_csv())
    assert rows["status"][2:] == ["ok", "diverged", ""] and rows["final_error_deg"][3:] == ["nan", "nan"]
    line = next(ln for ln in comp.to_markdown().splitlines() if ln.startswith("| final attitude error |"))
    assert line.endswith("| n/a | n/a |")
    assert "the plant state diverged at t = 3 s" in comp._repr_html_() and "<img" not in comp._repr_html_()


def test_modes_overlay_with_runs_of_different_mode_counts():
    a = _fake("S0")
    rigid = replace(a, eta=a.eta[:, :0], eta_dot=a.eta_dot[:, :0])
    fig, axes = C.plot_modes_overlay([("flexible", a), ("rigid", rigid)])
    assert axes.shape == (3, 1)
    assert [ln.get_label() for ln in axes[0, 0].get_lines()] == ["flexible"]
    assert all("(kg$^{1/2}$ m)" in ax.get_ylabel() for ax in axes[:, 0])


# --------------------------------------------------------------------------------------- CLI
@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """``flexsat simulate S0 --t-final 2 --out DIR`` once."""
    d = tmp_path_factory.mktemp("cmp") / "s0"
    assert main(["simulate", "S0", "--t-final", str(T_FINAL), "--out", str(d)]) == 0
    return d


def test_cli_mixed_scenario_and_result_inputs(saved, tmp_path, capsys):
    out = tmp_path / "cmp"
    rc = main(["compare", str(saved), "S0", "--controller", "baseline", "--t-final", str(T_FINAL),
               "--out", str(out), "--dpi", "40"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "loaded S0 hybrid from" in cap.out and "ran S0 baseline from S0" in cap.out
    rows = _csv((out / "metrics.csv").read_text())
    assert rows["header"] == ["metric", "unit", "S0 hybrid", "S0 baseline", "delta S0 baseline"]
    # the loaded run's column is the metrics `flexsat simulate` wrote for it
    mj = json.loads((saved / "metrics.json").read_text())
    for key in ("final_error_deg", "peak_torque", "peak_eta", "final_hw_norm", "settle_time"):
        assert _num(rows[key][2]) == mj[key], key
    # the simulated run is saved and reloads to the same column
    (run_dir,) = (out / "runs").iterdir()
    assert run_dir.name == "2_S0_baseline"
    from flexsat.sim import SimResult

    again = C.compare_metrics(SimResult.load(run_dir))
    for key in ("final_error_deg", "peak_torque", "torque_effort", "electrical_energy"):
        assert _num(rows[key][3]) == again[key], key
        assert _num(rows[key][4]) == pytest.approx(again[key] - _num(rows[key][2]), rel=1e-12, abs=1e-15)
    assert sorted(p.name for p in (out / "figures").iterdir()) == [
        "attitude_error.png", "modes.png", "torques.png", "wheel_momentum.png"]
    page = (out / "report.html").read_text(encoding="utf-8")
    assert page.count("data:image/png;base64,") == 4
    assert "http://" not in page and "https://" not in page and "<script" not in page
    assert (out / "metrics.md").read_text().count("\n| ") >= 14


def test_cli_same_result_twice_gets_unique_labels_and_zero_differences(saved, tmp_path, capsys):
    out = tmp_path / "dup"
    assert main(["compare", str(saved), str(saved), "--out", str(out), "--dpi", "40"]) == 0
    rows = _csv((out / "metrics.csv").read_text())
    assert rows["header"][2:] == ["S0 hybrid", "S0 hybrid (2)", "delta S0 hybrid (2)"]
    assert _num(rows["final_error_deg"][4]) == 0.0
    assert main(["compare", str(saved), str(saved), "--label", "A", "--label", "B", "--out", str(out),
                 "--dpi", "40"]) == 0
    assert _csv((out / "metrics.csv").read_text())["header"][2:] == ["A", "B", "delta B"]


@pytest.mark.parametrize("case", ["missing", "not_result", "bad_scenario", "unknown_name", "labels", "damaged",
                                  "controller"])
def test_cli_bad_input_is_one_line_and_exit_2(case, saved, tmp_path, capsys):
    other = tmp_path / "plain"
    other.mkdir()
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "S0"\nname = "bad"\n[controller]\ndt_c = -1.0\n')
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    (damaged / "result.json").write_text("{not json")
    args = {"missing": [str(tmp_path / "nope.toml")], "not_result": [str(other)], "bad_scenario": [str(bad)],
            "unknown_name": ["S9x"], "labels": [str(saved), "--label", "only-one"],
            "damaged": [str(damaged)], "controller": ["S0", "--controller", "bogus"]}[case]
    rc = main(["compare", str(saved), *args, "--out", str(tmp_path / "o")])
    cap = capsys.readouterr()
    assert rc == 2
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexsat: error: "), cap.err
    assert "Traceback" not in cap.err + cap.out
    want = {"missing": "nope.toml", "not_result": "not a result folder", "bad_scenario": "dt_c",
            "unknown_name": "S9x", "labels": "--label", "damaged": "cannot read the result folder",
            "controller": "controller.kind: 'bogus'"}[case]
    assert want in lines[0]
    assert "ran " not in cap.out  # every input is checked before the first run
