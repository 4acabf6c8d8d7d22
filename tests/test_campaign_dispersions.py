"""Every dispersion changes exactly the field it targets, draws what it claims, and never clips."""

import math

import numpy as np
import pytest

from flexsat import attitude as att
from flexsat.campaign import build_case, loads_campaign
from flexsat.campaign.cases import evaluate
from flexsat.campaign.dispersions import APPLY_ORDER, SENSOR_DISPERSIONS, Distribution
from flexsat.campaign.fakes import fake_run
from flexsat.campaign.seeding import dispersion_rng
from flexsat.config import load_builtin, scenario_diff
from flexsat.errors import ConfigError

HEAD = """
[campaign]
name = "t"
scenario = "S2"
runs = 8
seed = 7

[[variant]]
name = "hybrid"
"""

# kind -> (table body, expected changed fields of the S2 scenario)
CASES = {
    "inertia_scale": ('dist = "uniform"\nlow = 0.7\nhigh = 1.3', ["uncertainty.inertia_scale"]),
    "inertia_perturbation": ('dist = "normal"\nmean = 0.0\nstd = 0.02', ["uncertainty.delta_J"]),
    "attitude": ('mode = "uniform"', ["initial.attitude_kind", "initial.attitude"]),
    "body_rate": ('dist = "normal"\nmean = 0.0\nstd = 0.01', ["initial.omega_BN_B"]),
    "wheel_effectiveness": ('dist = "uniform"\nlow = 0.3\nhigh = 0.9', ["faults.effectiveness"]),
    "wheel_bias": ('dist = "normal"\nmean = 0.0\nstd = 0.02', ["faults.bias"]),
    "fault_onset": ('dist = "uniform"\nlow = 0.0\nhigh = 20.0', ["faults.onset"]),
    "disturbance_amplitude": ('dist = "truncnormal"\nmean = 0.1\nstd = 0.05\nlow = 0.0\nhigh = 0.2',
                              ["disturbance.amplitude"]),
    "disturbance_phase": ('dist = "uniform"\nlow = 0.0\nhigh = 6.283185307179586', ["disturbance.phase"]),
    "modal_frequency": ('dist = "uniform"\nlow = -10.0\nhigh = 10.0', ["uncertainty.omega_f_scale"]),
    "modal_damping": ('dist = "normal"\nmean = 0.0\nstd = 20.0', ["uncertainty.zeta_scale"]),
    "reference_target": ('mode = "random_axis"\nangle_deg = { dist = "so3_angle", high = 90.0 }',
                         ["reference.attitude_kind", "reference.target"]),
    "star_tracker_noise": ('dist = "uniform"\nlow = 2.0\nhigh = 10.0', ["sensors.star_tracker.sigma_cross"]),
    "gyro_arw": ('dist = "uniform"\nlow = 0.001\nhigh = 0.01', ["sensors.gyro.arw"]),
    "gyro_bias_instability": ('dist = "uniform"\nlow = 0.005\nhigh = 0.05', ["sensors.gyro.bias_instability"]),
    "gyro_bias": ('dist = "normal"\nmean = 0.0\nstd = 1.0', ["sensors.gyro.bias"]),
    "strain_noise": ('dist = "uniform"\nlow = 1e-4\nhigh = 1e-2', ["sensors.strain.sigma"]),
    "sensor_seed": ("", ["sensors.seed"]),
}
#: base scenario of the kinds that need another than S2 (a dispersed target needs a reference with a target)
BASES = {"reference_target": "S2_shaped"}
#: the sensor dispersions act on a base with modelled sensors
SENSOR_HEAD = HEAD + '\n[overrides.sensors]\nkind = "modelled"\n'


def _campaign(kind, body, head=None):
    if head is None:
        head = SENSOR_HEAD if kind in SENSOR_DISPERSIONS else HEAD
    head = head.replace('scenario = "S2"', f'scenario = "{BASES[kind]}"') if kind in BASES else head
    return loads_campaign(head + f"\n[dispersion.{kind}]\n{body}\n")


def test_every_kind_is_covered():
    assert set(CASES) == set(APPLY_ORDER)


@pytest.mark.parametrize("kind", sorted(CASES))
def test_dispersion_changes_only_its_field(kind):
    body, expected = CASES[kind]
    c = _campaign(kind, body)
    base = load_builtin(BASES.get(kind, "S2"))
    assert scenario_diff(base, c.base) == ([] if kind not in SENSOR_DISPERSIONS else ["sensors.kind"])
    for i in range(3):
        case = build_case(c, i)
        assert case.error is None
        assert sorted(scenario_diff(c.base, case.scenario)) == sorted(expected), (kind, i)
        assert case.values and all(k.startswith(f"disp.{kind}") for k in case.values)
        assert all(math.isfinite(v) for v in case.values.values())
    # different runs draw different values
    v0, v1 = build_case(c, 0).values, build_case(c, 1).values
    assert any(v0[k] != v1[k] for k in v0)


@pytest.mark.parametrize("kind", sorted(CASES))
def test_dispersion_reaches_the_run_function(kind):
    """The fake run function reads every dispersed field: its metrics move with each dispersion."""
    body, _ = CASES[kind]
    c = _campaign(kind, body)
    base_metrics = fake_run(c.base)
    case = build_case(c, 0)
    row = evaluate(c, case, "hybrid", fake_run)
    assert row["status"] == "ok"
    assert any(row[f"metric.{k}"] != v for k, v in base_metrics.items() if not math.isnan(v))


def test_recorded_values_are_the_scenario_values():
    body = "\n".join([
        "[dispersion.inertia_scale]", CASES["inertia_scale"][0],
        "[dispersion.wheel_effectiveness]", CASES["wheel_effectiveness"][0],
        "[dispersion.modal_frequency]", CASES["modal_frequency"][0],
        "[dispersion.fault_onset]", CASES["fault_onset"][0],
        "[dispersion.body_rate]", CASES["body_rate"][0],
    ])
    c = loads_campaign(HEAD + body)
    case = build_case(c, 5)
    s, v = case.scenario, case.values
    assert v["disp.inertia_scale"] == s.uncertainty.inertia_scale
    assert [v[f"disp.wheel_effectiveness.{k}"] for k in range(3)] == list(s.faults.effectiveness)
    assert [v[f"disp.modal_frequency.{k}"] for k in range(3)] == list(s.uncertainty.omega_f_scale)
    # the plant's modes move, the controller's nominal modes do not (the controller never sees the truth)
    np.testing.assert_array_equal(s.spacecraft.modes.omega_f, c.base.spacecraft.modes.omega_f)
    np.testing.assert_array_equal(s.truth_spacecraft().modes.omega_f, c.base.spacecraft.modes.omega_f * s.uncertainty.omega_f_scale)
    assert v["disp.fault_onset"] == s.faults.onset
    assert [v[f"disp.body_rate.{a}"] for a in "xyz"] == list(s.initial.omega_BN_B)


def test_percent_op_and_index_subset():
    c = _campaign("modal_frequency", 'dist = "uniform"\nlow = -10.0\nhigh = 10.0\nindex = [1]')
    base = c.base.truth_spacecraft().modes.omega_f
    case = build_case(c, 0)
    w = case.scenario.truth_spacecraft().modes.omega_f
    assert w[0] == base[0] and w[2] == base[2] and w[1] != base[1]
    x = dispersion_rng(7, 0, "modal_frequency").uniform(-10.0, 10.0, 1)[0]
    assert w[1] == pytest.approx(base[1] * (1 + x / 100), rel=1e-15)
    assert list(case.values) == ["disp.modal_frequency.1"]


def test_inertia_perturbation_is_spd_congruence():
    c = _campaign("inertia_perturbation", 'dist = "normal"\nmean = 0.0\nstd = 0.05')
    for i in range(20):
        case = build_case(c, i)
        s = case.scenario
        J = s.truth_spacecraft().J_s
        assert np.allclose(J, J.T, atol=0, rtol=0)
        assert np.linalg.eigvalsh(J).min() > 0
        E = np.zeros((3, 3))
        for name, (a, b) in {"E_xx": (0, 0), "E_yy": (1, 1), "E_zz": (2, 2), "E_xy": (0, 1), "E_xz": (0, 2),
                             "E_yz": (1, 2)}.items():
            E[a, b] = E[b, a] = case.values[f"disp.inertia_perturbation.{name}"]
        J0 = c.base.truth_spacecraft().J_s
        T = np.eye(3) + E
        np.testing.assert_allclose(J, T @ J0 @ T.T, rtol=1e-13, atol=1e-11)


def test_attitude_random_axis_angle_and_about_nominal_distance():
    c = _campaign("attitude", 'mode = "random_axis"\nangle_deg = { dist = "uniform", low = 10.0, high = 90.0 }')
    for i in range(20):
        case = build_case(c, i)
        sig = case.scenario.initial.sigma_BN
        ang = math.degrees(att.mrp_principal_angle(sig))
        assert ang == pytest.approx(case.values["disp.attitude.angle_deg"], abs=1e-10)
        assert 10.0 <= ang <= 90.0
    c = _campaign("attitude", 'mode = "about_nominal"\nangle_deg = { dist = "uniform", low = 0.0, high = 20.0 }')
    s0 = c.base.initial.sigma_BN
    for i in range(20):
        case = build_case(c, i)
        d = att.mrp_subtract(case.scenario.initial.sigma_BN, s0)
        assert math.degrees(att.mrp_principal_angle(d)) == pytest.approx(case.values["disp.attitude.angle_deg"],
                                                                           abs=1e-9)
        # axis of the perturbation is the drawn axis
        axis = np.array([case.values[f"disp.attitude.axis_{a}"] for a in "xyz"])
        np.testing.assert_allclose(d / np.linalg.norm(d), axis, atol=1e-9)


def test_uniform_attitude_is_haar():
    """E[trace C] = 0 and E[C] = 0 under the Haar measure on SO(3)."""
    c = _campaign("attitude", 'mode = "uniform"')
    C = np.array([att.mrp_to_dcm(build_case(c, i).scenario.initial.sigma_BN) for i in range(2000)])
    m = C.mean(axis=0)
    assert np.abs(m).max() < 0.06  # each entry has std 1/sqrt(3)/sqrt(2000) = 0.013
    assert abs(np.trace(m)) < 0.1


def test_so3_angle_law_matches_haar_cdf():
    d = Distribution(kind="so3_angle", high=90.0)
    x = np.deg2rad(d.sample(np.random.default_rng(3), 20000))
    X = np.pi / 2
    assert x.min() >= 0 and x.max() <= X
    for q in (np.pi / 8, np.pi / 4, np.pi / 3):
        F = (q - np.sin(q)) / (X - np.sin(X))
        assert np.mean(x <= q) == pytest.approx(F, abs=0.012)


def test_truncnormal_respects_bounds_and_shape():
    d = Distribution(kind="truncnormal", mean=0.5, std=0.3, low=0.2, high=0.7)
    x = d.sample(np.random.default_rng(0), 20000)
    assert x.min() >= 0.2 and x.max() <= 0.7
    from scipy.stats import truncnorm

    ref = truncnorm(a=-1.0, b=2.0 / 3.0, loc=0.5, scale=0.3)
    assert x.mean() == pytest.approx(ref.mean(), abs=0.005)


def test_out_of_range_draws_are_invalid_rows_not_clipped():
    c = _campaign("wheel_effectiveness", 'dist = "uniform"\nlow = 0.8\nhigh = 1.2\nindex = [0]')
    rows = [evaluate(c, build_case(c, i), "hybrid", fake_run) for i in range(16)]
    bad = [r for r in rows if r["status"] == "invalid"]
    assert bad and len(bad) < len(rows)
    for r in bad:
        assert "faults.effectiveness" in r["error"]
        assert r["disp.wheel_effectiveness.0"] > 1.0
        assert "metric.settle_time" not in r and not r["success"]
    for r in rows:
        if r["status"] == "ok":
            assert r["disp.wheel_effectiveness.0"] <= 1.0


@pytest.mark.parametrize(
    "body, msg",
    [
        ('[dispersion.inertia_scale]\ndist = "uniform"\nlow = 1.0\nhigh = 1.0', "low < high"),
        ('[dispersion.inertia_scale]\ndist = "normal"\nmean = 1.0\nstd = 0.0', "std"),
        ('[dispersion.inertia_scale]\ndist = "gauss"\nmean = 1.0\nstd = 0.1', "unknown distribution"),
        ('[dispersion.inertia_scale]\ndist = "uniform"\nlow = 0.9\nhigh = 1.1\nstd = 3.0', "does not apply"),
        ('[dispersion.inertia_scale]\ndist = "uniform"\nlow = 0.9', "needs key 'high'"),
        ('[dispersion.inertia_scale]\ndist = "uniform"\nlow = 0.9\nhigh = 1.1\nspread = 2', "unknown key 'spread'"),
        ('[dispersion.inertia_scale]\ndist = "so3_angle"\nhigh = 90.0', "unknown distribution"),
        ('[dispersion.attitude]\nmode = "cone"', "unknown mode"),
        ('[dispersion.attitude]\nmode = "random_axis"', "needs a table angle_deg"),
        ('[dispersion.attitude]\nmode = "random_axis"\nangle_deg = { dist = "so3_angle", high = 200.0 }', "180"),
        ('[dispersion.wheel_effectiveness]\ndist = "uniform"\nlow = 0.1\nhigh = 0.9\nindex = [3]', "index"),
        ('[dispersion.wheel_bias]\ndist = "uniform"\nlow = 0.1\nhigh = 0.9\nop = "scale"', "does nothing"),
        ('[dispersion.inertia_scale]\ndist = "uniform"\nlow = 0.9\nhigh = 1.1\nop = "times"', "unknown operation"),
        ('[dispersion.wobble]\ndist = "uniform"\nlow = 0.9\nhigh = 1.1', "unknown dispersion 'wobble'"),
    ],
)
def test_bad_dispersion_tables(body, msg):
    with pytest.raises(ConfigError, match=msg) as ei:
        loads_campaign(HEAD + body)
    assert "\n" not in str(ei.value)


def test_dispersions_that_would_do_nothing_are_rejected():
    s0 = HEAD.replace('"S2"', '"S0"')
    with pytest.raises(ConfigError, match="only acts with kind = 'eq78'"):
        loads_campaign(s0 + '[dispersion.disturbance_phase]\ndist = "uniform"\nlow = 0.0\nhigh = 1.0')
    with pytest.raises(ConfigError, match="fault onset does nothing"):
        loads_campaign(s0 + '[dispersion.fault_onset]\ndist = "uniform"\nlow = 0.0\nhigh = 1.0')
    # with the effectiveness dispersed too, the onset acts
    loads_campaign(s0 + '[dispersion.fault_onset]\ndist = "uniform"\nlow = 0.0\nhigh = 1.0\n'
                   '[dispersion.wheel_effectiveness]\ndist = "uniform"\nlow = 0.4\nhigh = 0.6')


def test_sensor_dispersions_need_modelled_sensors_and_the_seed_differs_per_run():
    with pytest.raises(ConfigError, match="sensors.kind"):
        _campaign("gyro_arw", CASES["gyro_arw"][0], head=HEAD)
    c = _campaign("sensor_seed", "")
    seeds = {build_case(c, i).scenario.sensors.seed for i in range(8)}
    assert len(seeds) == 8
    assert build_case(c, 3).scenario.sensors.seed == build_case(c, 3).scenario.sensors.seed
