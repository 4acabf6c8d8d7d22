"""Requirements in campaign and scenario files, margins of real runs, falsification, counterexamples reproduced
bit for bit, the unit-cube dispersion space and the importance-sampling estimator (docs/verification.md)."""

import dataclasses
import json
import math

import numpy as np
import pytest

from flexsat.campaign import builtin_campaign_names, builtin_campaign_path, load_campaign, loads_campaign
from flexsat.campaign.cases import build_case, evaluate, simulate_and_measure
from flexsat.campaign.spec import Criterion
from flexsat.errors import ConfigError
from flexsat.verification.requirements import evaluate_requirements, parse_requirements
from flexsat.verification.space import DispersionSpace, UnitCubeGenerator

TINY = """
[campaign]
name = "tiny"
scenario = "S2"
runs = 4
seed = 11

[overrides.sim]
t_final = 20.0

[[variant]]
name = "hybrid_paper"
controller = { variant = "paper" }

[requirements]
late = { formula = "always[15, end] (att_error_deg <= 25.0)", description = "within 25 deg from 15 s" }
torque = { formula = "always (torque_over_limit <= 0)", falsify = false }

[dispersion.inertia_scale]
dist = "uniform"
low = 0.7
high = 1.3

[dispersion.attitude]
mode = "random_axis"
angle_deg = { dist = "uniform", low = 10.0, high = 90.0 }
"""


@pytest.fixture(scope="module")
def tiny():
    return loads_campaign(TINY, "tiny.toml")


# ------------------------------------------------------------------------------------------ the file format


@pytest.mark.parametrize("table, msg", [
    ('x = "setle_time <= 60"', "did you mean 'settle_time'"),
    ('x = "always[0, end (att_error_deg <= 1)"', "expected ']'"),
    ('x = { formula = "settle_time <= 60", falsfy = true }', "did you mean 'falsify'"),
    ('x = { description = "no formula" }', "missing key 'requirements.x.formula'"),
    ('x = { formula = "settle_time <= 60", scale = -1 }', "scale: must be a number > 0"),
    ('x = "always[slew_ed, end] (att_error_deg <= 1)"', "did you mean 'slew_end'"),
    ('x = "always[slew_end, end] (att_error_deg <= 1)"', "has no slew_end"),
    ('x = "always (rpe_arcsec <= 5)"', "needs a parameter"),
    ('x = "always (mode_rel(0) <= 5)"', "integer >= 1"),
    ('x = 3', "expected a formula string"),
    ('"2x" = "settle_time <= 60"', "letters, digits and _"),
])
def test_bad_requirements_are_one_line_errors(tiny, table, msg):
    text = TINY.split("[requirements]")[0] + "[requirements]\n" + table + "\n[dispersion.inertia_scale]\n" \
        + TINY.split("[dispersion.inertia_scale]")[1]
    with pytest.raises(ConfigError) as e:
        loads_campaign(text, "bad.toml")
    assert msg in str(e.value) and "\n" not in str(e.value) and "bad.toml" in str(e.value)


def test_every_shipped_campaign_states_its_success_criteria_as_requirements():
    for name in builtin_campaign_names():
        c = load_campaign(builtin_campaign_path(name))
        assert c.requirements, name
        assert {cr.metric for cr in c.success} == {f"met_{r.name}" for r in c.requirements}
        if not any(d.name.startswith("wheel_faults") for d in c.dispersions):  # (an injected runaway pushes past
            assert any(r.name == "torque" and not r.falsify for r in c.requirements), name  # tau_max by design)


#: the cube coordinates of paper_faults_s4 run #157 (rounded to 6 digits), which the robust hybrid fails by 0.86 s
S4_FAIL = [0.999561, 0.550492, 0.993984, 0.918616, 0.312113]

# the success criteria of the shipped files before they became requirements (same numbers)
OLD = {
    "paper_faults": [("settle_time", "le", 60.0), ("final_error_deg", "le", 0.1), ("torque_limit_breach", "eq", 0.0)],
    "paper_faults_s4": [("settle_time", "le", 60.0), ("final_error_deg", "le", 0.1),
                        ("torque_limit_breach", "eq", 0.0)],
}


@pytest.mark.parametrize("name, variant, points", [
    ("paper_faults", "hybrid_paper", [[0.99, 0.5, 0.2, 0.88, 0.09], [0.2, 0.3, 0.6, 0.4, 0.3]]),
    ("paper_faults_s4", "hybrid", [S4_FAIL, [0.5, 0.5, 0.6, 0.5, 0.5]]),
])
def test_requirements_reproduce_the_old_success_test_exactly(name, variant, points):
    """Campaign rows (indices 0..5) and chosen points, one known to fail each: met == the old criteria."""
    c = load_campaign(builtin_campaign_path(name))
    old = [Criterion(m, op, v) for m, op, v in OLD[name]]
    space = DispersionSpace.of(c)
    seen = set()
    scns = [space.scenario(np.array(u), variant) for u in points]
    from flexsat.campaign.cases import case_scenario

    scns += [case_scenario(c, i, variant) for i in range(5)]
    for scn in scns:
        m = simulate_and_measure(scn, c.requirements)
        new = all(m[f"met_{r.name}"] == 1.0 for r in c.requirements)
        assert new == all(cr.passes(m) for cr in old)
        assert m["margin_settle"] == 60.0 - m["settle_time"]
        assert m["margin_final_error"] == 0.1 - m["final_error_deg"]
        seen.add(new)
    assert seen == {True, False}  # both outcomes exercised
    row = evaluate(c, build_case(c, 0), variant, lambda s: simulate_and_measure(s, c.requirements))
    assert row["status"] == "ok" and "metric.margin_settle" in row


def test_the_torque_requirement_is_the_breach_metric_sample_by_sample():
    from flexsat.config import load_builtin
    from flexsat.metrics import compute_metrics
    from flexsat.sim import simulate

    scn = load_builtin("S2")
    scn = dataclasses.replace(scn, sim=dataclasses.replace(scn.sim, t_final=5.0))
    res = simulate(scn)
    reqs = parse_requirements({"torque": "always (torque_over_limit <= 0)"}, "t")
    for scale in (1.0, 1.0 + 1e-12, 1.5):  # at, just above and far above the delivered allowance
        tau = np.array(res.tau_w, copy=True)
        if scale != 1.0:
            w = scn.wheels
            allow = w.tau_max + float(np.max(np.abs(scn.faults.bias))) + 1e-6 * w.tau_max \
                + w.b * float(np.max(np.abs(res.Omega)))
            tau[len(tau) // 2, 0] = allow * scale
        r2 = dataclasses.replace(res, tau_w=tau)
        m = compute_metrics(r2, scn).as_dict()
        g = evaluate_requirements(reqs, r2, m)[0]
        assert g.met == (m["torque_limit_breach"] == 0.0)
        if scale == 1.5:
            assert not g.met and g.crit_time == pytest.approx(float(res.t[len(tau) // 2]))


def test_signals_and_events_on_a_planned_slew():
    from flexsat.config import load_builtin
    from flexsat.sim import simulate

    scn = load_builtin("S2_planned")
    res = simulate(scn)
    reqs = parse_requirements({
        "hold": "always[slew_end + 10, end] (att_error_deg <= 0.5)",
        "modes": "eventually[slew_end, slew_end + 20] (mode_rel(1) <= 0.1)",
        "rpe": {"formula": "always[slew_end + 10, end] (rpe_arcsec(1.0) <= 1000)", "scale": 5.0},
        "wheels": "always (wheel_torque <= 10) and always (wheel_speed <= 1e4)",
    }, "planned")
    got = {g.name: g for g in evaluate_requirements(reqs, res)}
    plan_end = [e for e in (getattr(res.scenario.reference, "t_end", None),) if e]
    assert got["hold"].crit_time >= got["modes"].crit_time - 20.0 or plan_end == []
    k = (res.t >= got["hold"].crit_time - 1e-9)
    assert got["hold"].margin == pytest.approx(0.5 - float(np.max(np.asarray(res.att_error_deg)[k])), abs=0.0)
    assert got["wheels"].unit == "mixed" and got["rpe"].unit == "arcsec"


# ------------------------------------------------------------------------------------------ the unit cube


def test_unit_cube_points_follow_the_campaign_distribution():
    """Uniform points of the cube are draws of the campaign's law: the attitude angle's so3 law (KS test)."""
    from scipy.stats import kstest

    c = load_campaign(builtin_campaign_path("paper_faults"))
    space = DispersionSpace.of(c)
    assert space.labels == ("inertia_scale", "attitude[0]", "attitude[1]", "attitude[2]", "disturbance_phase")
    rng = np.random.default_rng(0)
    ang = np.array([space.case(u)[1]["disp.attitude.angle_deg"] for u in rng.random((400, space.dim))])
    X = np.deg2rad(90.0)
    res = kstest(np.deg2rad(ang), lambda x: (x - np.sin(x)) / (X - np.sin(X)))
    assert res.pvalue > 1e-3
    pcg = np.array([build_case(c, i).values["disp.attitude.angle_deg"] for i in range(400)])
    assert abs(np.median(ang) - np.median(pcg)) < 5.0
    # the axis: uniform on the sphere (each component uniform on [-1, 1], Archimedes)
    ax = np.array([space.case(u)[1]["disp.attitude.axis_x"] for u in rng.random((400, space.dim))])
    assert kstest(ax, "uniform", args=(-1.0, 2.0)).pvalue > 1e-3


def test_unit_cube_generator_maps_coordinates_by_inverse_cdfs():
    g = UnitCubeGenerator([0.25, 0.975, 0.3, 0.999, 0.75, 0.25, 0.5, 0.1, 0.2])
    assert g.uniform(2.0, 6.0) == 3.0
    assert g.normal(1.0, 2.0) == pytest.approx(1.0 + 2.0 * 1.959963984540054)
    assert g.integers(0, 10) == 3
    assert g.random() == 0.999
    v = g.standard_normal(3)  # z = 2 * 0.75 - 1, longitude 2 pi 0.25
    assert v == pytest.approx([0.0, math.sqrt(0.75), 0.5], abs=1e-15)
    q = g.standard_normal(4)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
    with pytest.raises(IndexError):
        g.random()


# ------------------------------------------------------------------------------------------ falsification


@pytest.fixture(scope="module")
def searched(tiny):
    pytest.importorskip("sklearn")
    from flexsat.verification.falsify import falsify

    return falsify(tiny, budget=12, seed=3)


def test_falsification_finds_a_counterexample_and_a_minimal_one(tiny, searched):
    assert searched.found
    f = searched.first_counterexample
    assert f.objective < 0 and f.margins()["late"]["met"] is False
    assert searched.runs == f.number and searched.runs <= 12  # it stops at the first one
    assert searched.minimal is not None and searched.minimal.counterexample
    assert searched.minimisation_runs == len(tiny.dispersions)
    h = searched.history()
    assert np.all(np.diff(h[:, 1]) <= 0) and h[-1, 1] == searched.best.objective


def test_the_search_is_deterministic(tiny, searched):
    from flexsat.verification.falsify import falsify

    again = falsify(tiny, budget=12, seed=3, minimise=False)
    assert [e.objective for e in again.evaluations] == [e.objective for e in searched.evaluations]


def test_counterexample_files_reproduce_the_run_bit_for_bit(tiny, searched, tmp_path):
    from flexsat.config import load_scenario
    from flexsat.sim import simulate
    from flexsat.verification.falsify import counterexample_toml
    from flexsat.verification.requirements import requirements_from_file

    space = DispersionSpace.of(tiny)
    for ev in (searched.first_counterexample, searched.minimal):
        p = tmp_path / "ce.toml"
        p.write_text(counterexample_toml(tiny, "hybrid_paper", ev), encoding="utf-8")
        scn_file = load_scenario(p)
        scn_search = space.scenario(ev.u, "hybrid_paper", ev.nominal)
        a, b = simulate(scn_file), simulate(scn_search)
        for k in ("t", "sigma_BN", "omega_BN_B", "eta", "h_w", "tau_w", "tau_cmd", "att_error_deg"):
            assert np.array_equal(getattr(a, k), getattr(b, k)), k
        margins = {g.name: g.margin for g in evaluate_requirements(requirements_from_file(p), a)}
        assert margins == {n: m["margin"] for n, m in ev.margins().items()}


def test_flexsat_falsify_and_simulate_from_the_command_line(tmp_path, capsys):
    pytest.importorskip("sklearn")
    from flexsat.cli import main

    camp = tmp_path / "tiny.toml"
    camp.write_text(TINY, encoding="utf-8")
    out = tmp_path / "f"
    assert main(["falsify", str(camp), "--budget", "0", "--out", str(out)]) == 2
    assert "--budget must be >= 1" in capsys.readouterr().err
    assert main(["falsify", str(camp), "--budget", "12", "--seed", "3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "first counterexample: run" in text
    rep = json.loads((out / "falsification.json").read_text())
    assert rep["found"] and rep["runs"] == rep["runs_to_first_counterexample"]
    assert main(["simulate", str(out / "counterexample.toml"), "--out", str(tmp_path / "s")]) == 0
    text = capsys.readouterr().out
    m = json.loads((tmp_path / "s" / "metrics.json").read_text())
    assert m["met_late"] == 0.0 and "late" in text and "VIOLATED" in text
    assert m["margin_late"] == rep["first_counterexample"]["margins"]["late"]["margin"]


# ------------------------------------------------------------------------------------------ rare events


def test_importance_sampling_of_a_known_small_box_agrees_with_its_volume():
    """A synthetic failure set, the box [0.9, 1]^3 (p = 1e-3), sampled around two centres in it: the estimate's
    interval covers the true volume and is far narrower than plain Monte Carlo's with the same runs."""
    from flexsat.verification.rare import ISRun, Proposal

    rng = np.random.default_rng(1)
    prop = Proposal(np.array([[0.95, 0.95, 0.95], [0.93, 0.97, 0.92]]), np.full(3, 0.05), 0.2)
    U = prop.sample(rng, 400)
    w = 1.0 / prop.density(U)
    fails = np.all(U >= 0.9, axis=1)
    run = ISRun(("a", "b", "c"), U, w, np.zeros(400, int), [{"met_x": 0.0 if f else 1.0} for f in fails])
    est = run.estimate()
    assert est.low <= 1e-3 <= est.high
    assert est.high - est.low < 1e-3  # plain MC with 400 runs: [0, 9.5e-3]


def test_the_proposal_density_integrates_to_one():
    from flexsat.verification.rare import Proposal

    prop = Proposal(np.array([[0.1, 0.9], [0.5, 0.5]]), np.array([0.05, 0.2]), 0.3)
    g = (np.arange(400) + 0.5) / 400
    X, Y = np.meshgrid(g, g)
    q = prop.density(np.column_stack([X.ravel(), Y.ravel()]))
    assert q.mean() == pytest.approx(1.0, abs=2e-3)


def test_campaign_margin_rows_report_the_worst_run_and_its_critical_time():
    import pandas as pd

    from flexsat.verification.summary import margin_rows

    df = pd.DataFrame({"index": [0, 1, 2, 3], "variant": ["h"] * 4, "status": ["ok", "ok", "failed", "invalid"],
                       "metric.margin_settle": [3.0, -0.9, np.nan, np.nan],
                       "metric.crit_t_settle": [57.0, 60.9, 12.0, np.nan],
                       "metric.met_settle": [1.0, 0.0, 0.0, np.nan]})
    (r,) = margin_rows(df, ["h"], {"settle": "s"})
    assert r["runs"] == 3 and r["violated"] == 2 and r["min"] == -math.inf and r["worst_index"] == 2
    assert r["worst_crit_time"] == 12.0 and r["p50"] == -0.9


def test_importance_sampling_and_plain_monte_carlo_run_the_campaigns_cases(tiny):
    from flexsat.campaign.cases import case_scenario
    from flexsat.verification.rare import importance_sampling, mc_estimate, monte_carlo

    rows = monte_carlo(tiny, "hybrid_paper", 4)
    assert [r["index"] for r in rows] == [0, 1, 2, 3]
    m = simulate_and_measure(case_scenario(tiny, 2, "hybrid_paper"), tiny.requirements)
    assert rows[2]["metric.margin_late"] == m["margin_late"] and rows[2]["success"] == (m["met_late"] == 1.0)
    est = mc_estimate(rows)
    assert est.runs == 4 and est.low <= est.p <= est.high
    space = DispersionSpace.of(tiny)
    run = importance_sampling(tiny, "hybrid_paper", np.full((1, space.dim), 0.9), runs=6, stages=2, seed=2)
    assert run.U.shape == (6, space.dim) and list(run.stage) == [0, 0, 0, 1, 1, 1]
    assert np.allclose(run.weights[:3], 1.0 / run.proposals[0].density(run.U[:3]))
    assert np.all(run.weights <= 1.0 / 0.2 + 1e-12)  # the defensive part bounds every weight
    e = run.estimate()
    assert e.runs == 6 and 0.0 <= e.low <= e.p <= e.high


def test_cma_es_searches_the_same_space(tiny):
    pytest.importorskip("cma")
    from flexsat.verification.falsify import falsify

    f = falsify(tiny, budget=20, seed=1, method="cma", minimise=False)
    assert 1 <= f.runs <= 20 and all(np.all((e.u >= 0) & (e.u <= 1)) for e in f.evaluations)
    assert f.found == any(e.counterexample for e in f.evaluations)
    with pytest.raises(ConfigError, match="unknown search method"):
        falsify(tiny, budget=5, method="nelder")


@pytest.mark.slow
def test_a_batch_gives_the_same_search_on_a_process_pool(tiny):
    """Two worker processes and the serial executor, batch 2: the same runs in the same order, bit for bit."""
    pytest.importorskip("sklearn")
    from flexsat.campaign import ProcessExecutor
    from flexsat.verification.falsify import falsify

    serial = falsify(tiny, budget=10, seed=5, batch=2, minimise=False, stop_at_first=False)
    with ProcessExecutor(2) as ex:
        pooled = falsify(tiny, budget=10, seed=5, batch=2, minimise=False, stop_at_first=False, executor=ex)
    assert [e.metrics for e in pooled.evaluations] == [e.metrics for e in serial.evaluations]
    assert all(np.array_equal(a.u, b.u) for a, b in zip(pooled.evaluations, serial.evaluations))
