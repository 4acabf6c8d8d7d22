"""Campaign file loading, seeding and statistics."""

import math

import numpy as np
import pytest

from flexsat.campaign import builtin_campaign_names, builtin_campaign_path, build_case, load_campaign, loads_campaign
from flexsat.campaign.seeding import dispersion_rng, dispersion_stream_id, run_seed_sequence, seed_columns
from flexsat.campaign.stats import ecdf, empirical_percentiles, summarize, wilson_interval, worst_runs
from flexsat.config import scenario_diff
from flexsat.errors import ConfigError
from flexsat.params import ParameterError

GOOD = """
[campaign]
name = "demo"
scenario = "S2"
runs = 10
seed = 99

[overrides.sim]
t_final = 20.0
dt = 0.01

[overrides.wheels]
actuator = "ideal"

[[variant]]
name = "hybrid"

[[variant]]
name = "hybrid_no_eso"
controller = { eso = false }

[[variant]]
name = "baseline"
kind = "baseline"
baseline = { omega_max = 0.04 }

[success]
settle_time = { le = 60.0 }
final_error_deg = { le = 0.1 }
torque_limit_breach = { eq = 0 }

[dispersion.inertia_scale]
dist = "uniform"
low = 0.7
high = 1.3

[dispersion.attitude]
mode = "random_axis"
angle_deg = { dist = "so3_angle", high = 90.0 }

[output]
worst = 2
sample = 3
"""


def test_good_campaign_loads():
    c = loads_campaign(GOOD, "demo.toml")
    assert c.variant_names == ("hybrid", "hybrid_no_eso", "baseline")
    assert c.base.sim.t_final == 20.0 and c.base.wheels.actuator == "ideal"
    assert c.base.faults.effectiveness.tolist() == [0.6, 0.5, 0.4]  # S2 inherited
    v = {x.name: x for x in c.variants}
    assert scenario_diff(c.base, v["hybrid"].scenario) == []
    assert scenario_diff(c.base, v["hybrid_no_eso"].scenario) == ["controller.eso"]
    assert sorted(scenario_diff(c.base, v["baseline"].scenario)) == ["baseline.omega_max", "controller.kind"]
    assert [str(k) for k in c.success] == ["settle_time <= 60", "final_error_deg <= 0.1", "torque_limit_breach == 0"]
    assert [d.name for d in c.dispersions] == ["inertia_scale", "attitude"]
    assert c.output.worst == 2 and c.output.sample == 3


def test_variant_sees_the_dispersed_case_not_the_base():
    c = loads_campaign(GOOD)
    case = build_case(c, 3)
    for v in c.variants:
        s = v.apply_to(case.scenario)
        assert scenario_diff(case.scenario, s) == scenario_diff(c.base, v.scenario)


def test_fingerprint_ignores_runs_and_output_but_not_the_physics():
    a = loads_campaign(GOOD)
    assert a.fingerprint() == loads_campaign(GOOD.replace("runs = 10", "runs = 500")).fingerprint()
    assert a.fingerprint() == loads_campaign(GOOD.replace("worst = 2", "worst = 9")).fingerprint()
    assert a.fingerprint() == a.with_runs(3).fingerprint()
    for old, new in [("seed = 99", "seed = 98"), ("high = 1.3", "high = 1.31"), ("t_final = 20.0", "t_final = 21.0"),
                     ("eso = false", "eso = true"), ("le = 60.0", "le = 61.0")]:
        assert loads_campaign(GOOD.replace(old, new)).fingerprint() != a.fingerprint(), old


@pytest.mark.parametrize(
    "old, new, msg",
    [
        ("seed = 99", "seed = 99\nseeed = 1", "unknown key 'campaign.seeed'"),
        ("[output]", "[outputs]\nx = 1\n[output]", "unknown key 'outputs'"),
        ("worst = 2", "worst = 2\nbest = 1", "unknown key 'output.best'"),
        ('name = "hybrid"\n', 'name = "hybrid"\ncontroler = { eso = false }\n', "unknown key 'variant\\[0\\].controler'"),
        ("controller = { eso = false }", "controller = { esso = false }", "controller.esso"),
        ("t_final = 20.0", "t_final = 20.0\nt_end = 3.0", "sim.t_end"),
        ("settle_time = { le = 60.0 }", "settle_time = { below = 60.0 }", "unknown key 'success.settle_time.below'"),
        ("settle_time = { le = 60.0 }", "settle_tim = { le = 60.0 }", "unknown metric"),
        ("runs = 10", "runs = 0", "runs must be >= 1"),
        ("runs = 10", "runs = 10.0", "must be an integer"),
        ("seed = 99", "seed = -1", "seed must be >= 0"),
        ('scenario = "S2"', 'scenario = "S9"', "neither a built-in"),
        ('name = "hybrid_no_eso"', 'name = "hybrid"', "duplicate variant"),
        ('kind = "baseline"', 'kind = "baseline"\ncontroller = { kind = "hybrid" }', "both given"),
        ("[overrides.wheels]", "[overrides.wheel]", "wheel"),
        ("sample = 3", "sample = 3\ntrajectory_dt_log = 0.03", "trajectory_dt_log = 0.03: sim.dt_log"),
    ],
)
def test_bad_campaign_files_fail_with_one_line(old, new, msg):
    text = GOOD.replace(old, new, 1)
    assert text != GOOD
    with pytest.raises(ConfigError, match=msg) as ei:
        loads_campaign(text, "bad.toml")
    assert "\n" not in str(ei.value)
    assert "bad.toml" in str(ei.value)


def test_a_trajectory_step_breaking_several_rules_reports_each_on_its_own_line():
    text = GOOD.replace("sample = 3", "sample = 3\ntrajectory_dt_log = 0.015", 1)
    with pytest.raises(ConfigError) as ei:
        loads_campaign(text, "bad.toml")
    lines = str(ei.value).splitlines()
    assert len(lines) >= 2 and len(lines) == len(ei.value.errors)
    assert all(line.startswith("bad.toml: output.trajectory_dt_log = 0.015: ") for line in lines)


def test_invalid_variant_value_is_a_parameter_error():
    with pytest.raises(ParameterError, match="controller.kind"):
        loads_campaign(GOOD.replace('kind = "baseline"', 'kind = "pid"'), "bad.toml")


def test_scenario_path_is_relative_to_campaign_file(tmp_path):
    (tmp_path / "my.toml").write_text('base = "S1"\nname = "mine"\n[sim]\nt_final = 7.0\n')
    (tmp_path / "c.toml").write_text(GOOD.replace('scenario = "S2"', 'scenario = "my.toml"')
                                     .replace("t_final = 20.0\n", ""))
    c = load_campaign(tmp_path / "c.toml")
    assert c.base.name == "mine" and c.base.sim.t_final == 7.0


@pytest.mark.parametrize("name", builtin_campaign_names())
def test_shipped_campaigns_load(name):
    c = load_campaign(builtin_campaign_path(name))
    assert c.runs >= 1 and c.variants
    case = build_case(c, 0)
    assert case.error is None


def test_shipped_paper_campaign_conditions():
    c = load_campaign(builtin_campaign_path("paper_faults"))
    assert c.base.faults.effectiveness.tolist() == [0.6, 0.5, 0.4]
    assert c.base.disturbance.kind == "eq78" and c.base.disturbance.amplitude == 0.1
    assert set(c.variant_names) == {"hybrid", "hybrid_no_eso", "hybrid_paper", "baseline"}
    kinds = {v.name: (v.scenario.controller.kind, v.scenario.controller.eso, v.scenario.controller.variant)
             for v in c.variants}
    assert kinds == {"hybrid": ("hybrid", True, "robust"), "hybrid_no_eso": ("hybrid", False, "robust"),
                     "hybrid_paper": ("hybrid", True, "paper"), "baseline": ("baseline", True, "paper")}
    d = {x.name: x for x in c.dispersions}
    assert (d["inertia_scale"].dist.low, d["inertia_scale"].dist.high) == (0.7, 1.3)
    assert d["attitude"].angle.high == 90.0
    assert "disturbance_phase" in d
    for i in range(50):
        v = build_case(c, i).values
        assert 0.7 <= v["disp.inertia_scale"] <= 1.3
        assert v["disp.attitude.error_angle_deg"] <= 90.0 + 1e-9


# ------------------------------------------------------------------------------ seeding


@pytest.mark.parametrize("master, n", [(0, 5), (12345, 40), (2**70 + 3, 3)])
def test_spawn_key_equals_spawn(master, n):
    children = np.random.SeedSequence(master).spawn(n)
    for i, ch in enumerate(children):
        ss = run_seed_sequence(master, i)
        assert ss.entropy == ch.entropy and ss.spawn_key == ch.spawn_key
        assert np.array_equal(ss.generate_state(8), ch.generate_state(8))
        assert np.array_equal(np.random.default_rng(ss).random(4), np.random.default_rng(ch).random(4))


def test_dispersion_stream_is_a_child_of_the_run_sequence():
    run = run_seed_sequence(5, 3)
    j = dispersion_stream_id("inertia_scale")
    child = np.random.SeedSequence(run.entropy, spawn_key=run.spawn_key + (j,))
    assert np.array_equal(dispersion_rng(5, 3, "inertia_scale").random(3),
                          np.random.Generator(np.random.PCG64(child)).random(3))
    assert dispersion_rng(5, 3, "a").random() != dispersion_rng(5, 3, "b").random()
    assert dispersion_rng(5, 3, "a").random() != dispersion_rng(5, 4, "a").random()
    assert seed_columns(2**70, 4) == {"seed_entropy": str(2**70), "seed_spawn_key": "4"}


def test_adding_a_dispersion_leaves_the_others_unchanged():
    a = loads_campaign(GOOD)
    b = loads_campaign(GOOD + '\n[dispersion.disturbance_phase]\ndist = "uniform"\nlow = 0.0\nhigh = 1.0\n')
    for i in range(5):
        va, vb = build_case(a, i).values, build_case(b, i).values
        assert {k: vb[k] for k in va} == va
        assert "disp.disturbance_phase" in vb


def test_case_is_reproducible():
    c = loads_campaign(GOOD)
    for i in (0, 7, 10**9):
        a, b = build_case(c, i), build_case(c, i)
        assert a.values == b.values
        assert scenario_diff(a.scenario, b.scenario) == []


# ------------------------------------------------------------------------------ statistics


def test_wilson_interval_reference_values():
    # Wilson (1927) with z = 1.959964: closed forms for k = 0 and k = n/2
    z2 = 1.959963984540054**2
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx((z2 / 10) / (1 + z2 / 10), rel=1e-12)
    lo, hi = wilson_interval(5, 10)
    assert (lo, hi) == pytest.approx((0.2365931, 0.7634069), abs=1e-6)  # Brown, Cai & DasGupta (2001) tables
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0 and lo == pytest.approx(1 - (z2 / 10) / (1 + z2 / 10), rel=1e-12)
    lo, hi = wilson_interval(81, 263)
    assert (lo, hi) == pytest.approx((0.2553, 0.3662), abs=5e-5)  # Newcombe (1998) example 81/263
    assert all(math.isnan(x) for x in wilson_interval(0, 0))
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def test_percentiles_are_observed_values():
    x = np.array([1.0, 2.0, 3.0, np.inf, np.nan])
    assert empirical_percentiles(x, (5, 50, 95)) == (1.0, 2.0, np.inf)
    assert all(math.isnan(v) for v in empirical_percentiles([np.nan]))
    xs, ps = ecdf([3.0, 1.0, np.inf, 2.0], n_total=5)
    assert xs.tolist() == [1.0, 2.0, 3.0] and ps.tolist() == [0.2, 0.4, 0.6]


def test_summarize_and_worst():
    import pandas as pd

    df = pd.DataFrame({
        "index": [0, 1, 2, 3, 0, 1, 2, 3],
        "variant": ["a"] * 4 + ["b"] * 4,
        "status": ["ok", "ok", "failed", "invalid", "ok", "ok", "ok", "invalid"],
        "success": [True, False, False, False, True, True, True, False],
        "error": [None, None, "x", "y", None, None, None, "y"],
        "metric.final_error_deg": [0.1, 0.5, np.nan, np.nan, 0.2, 0.3, 0.9, np.nan],
    })
    sa, sb = summarize(df, ["a", "b"], ["final_error_deg"])
    assert (sa.n_ok, sa.n_failed, sa.n_invalid, sa.n_success, sa.n_valid) == (2, 1, 1, 1, 3)
    assert sa.success_rate == pytest.approx(1 / 3)
    assert (sa.ci_low, sa.ci_high) == wilson_interval(1, 3)
    assert sb.percentiles["final_error_deg"] == (0.2, 0.3, 0.9)
    assert worst_runs(df, "a", "final_error_deg", 2)["index"].tolist() == [2, 1]
    assert worst_runs(df, "b", "final_error_deg", 3)["index"].tolist() == [2, 1, 0]
    assert worst_runs(df, "b", "final_error_deg", 1, "asc")["index"].tolist() == [0]
