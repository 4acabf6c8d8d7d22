"""Every error of a scenario is reported at once; the field declarations drive the checks, the dump and the docs.

One case per validation rule (each file has two or more independent violations, and every one must be
reported), plus generated cases that break every declared range, every finiteness requirement, every
enum and every TOML type of the schema in a single file.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from flexsat import config as cfg
from flexsat.cli import main
from flexsat.params import (
    AXIS_NORM_TOL,
    DIMENSIONS,
    ParameterError,
    Scenario,
    ScenarioErrors,
    param_spec,
)

REPO = Path(__file__).resolve().parents[1]

#: An independent second violation added to the rule cases that break a single field.
OTHER = "[piezo]\nu_max = 0.0\n"
OTHER_HIT = ("piezo.u_max", "must be > 0")


def errors_of(text: str) -> ScenarioErrors:
    with pytest.raises(ScenarioErrors) as ei:
        cfg.loads_scenario(text, source="t.toml")
    e = ei.value
    assert str(e).splitlines() == [str(x) for x in e.errors]
    for x in e.errors:
        assert str(x).startswith(f"{x.field}: ") and str(x).endswith(" (in t.toml)")
    return e


def reported(e, field: str, fragment: str) -> bool:
    return any(x.field == field and fragment in x.reason for x in e.errors)


# (rule names it covers, TOML text, [(field, fragment), ...]): every listed error must be reported
RULE_CASES = [
    (["name_nonempty"], 'name = "  "\n' + OTHER, [("name", "non-empty"), OTHER_HIT]),
    (["wheel_count"], "[wheels]\naxes = [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]\n" + OTHER,
     [("wheels.axes", "at least 3 wheels"), ("wheels.I_w", "expected shape (2,)"), OTHER_HIT]),
    (["axes_unit"], "[wheels]\naxes = [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.5]]\n" + OTHER,
     [("wheels.axes", "column 0"), ("wheels.axes", "column 2"), OTHER_HIT]),
    (["layout_axes"], '[wheels]\nlayout = "pyramid"\naxes = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n'
     + OTHER, [("wheels.axes", "differ from the axes of wheels.layout = 'pyramid'"), OTHER_HIT]),
    (["axes_span"], "[wheels]\naxes = [[1.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]\n" + OTHER,
     [("wheels.axes", "do not span 3-D"), OTHER_HIT]),
    (["inertia_spd", "delta_J_symmetric"],
     "[spacecraft]\nJ_s = [[350.0, 3.0, 4.0], [3.5, 270.0, 10.0], [4.0, 10.0, 190.0]]\n"
     "[uncertainty]\ndelta_J = [[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]\n",
     [("spacecraft.J_s", "not symmetric"), ("uncertainty.delta_J", "must be symmetric")]),
    (["inertia_spd"], "[spacecraft]\nJ_s = [[1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0]]\n" + OTHER,
     [("spacecraft.J_s", "not positive definite"), OTHER_HIT]),
    (["nominal_M", "bias_below_limit"],
     "[spacecraft.modes]\ndelta = [[20.0, 0, 0], [0, 0, 0], [0, 0, 0]]\n[faults]\nbias = [5.0, 0.0, 0.0]\n",
     [("spacecraft.modes.delta", "M = J_b - delta^T delta"), ("faults.bias", "could never cancel")]),
    (["nominal_M"], "[wheels]\nI_w = [400.0, 10.0, 10.0]\n" + OTHER,
     [("wheels.I_w", "J_b = J - G diag(I_w) G^T"), OTHER_HIT]),
    (["truth_inertia", "quaternion_unit"],
     '[uncertainty]\ninertia_scale = 0.1\n[initial]\nattitude_kind = "quaternion"\nattitude = [1.0, 0.1, 0, 0]\n',
     [("uncertainty.inertia_scale", "truth M"), ("initial.attitude", "unit norm")]),
    (["finite_torque_box"], "[wheels]\ntau_max = inf\n" + OTHER,
     [("wheels.tau_max", "needs controller.kind"), OTHER_HIT]),
    (["controller_horizons", "baseline_horizons"], "[controller]\nN_u = 11\n[baseline]\nN_u = 60\n",
     [("controller.N_u", "exceeds the prediction horizon"), ("baseline.N_u", "N_u <= N_p")]),
    (["controller_t_s_multiple_of_controller_dt_c", "sim_t_final_multiple_of_controller_dt_c"],
     "[controller]\nt_s = 0.105\n[sim]\nt_final = 20.005\n",
     [("controller.t_s", "integer multiple of controller.dt_c"), ("sim.t_final", "integer multiple of controller.dt_c"),
      ("sim.dt_log", "must divide sim.t_final")]),
    (["controller_dt_c_multiple_of_sim_dt"], "[controller]\nt_s = 0.105\ndt_c = 0.0105\n",
     [("controller.dt_c", "integer multiple of sim.dt"), ("sim.t_final", "integer multiple of controller.dt_c")]),
    (["sim_dt_log_multiple_of_sim_dt", "last_sample_logged"], "[sim]\ndt_log = 0.0015\n" + OTHER,
     [("sim.dt_log", "integer multiple of sim.dt"), ("sim.dt_log", "must divide sim.t_final"), OTHER_HIT]),
    (["sim_dt_log_multiple_of_controller_dt_c"], "[sim]\ndt_log = 0.015\n" + OTHER,
     [("sim.dt_log", "integer multiple of controller.dt_c"), OTHER_HIT]),
    (["baseline_t_s_multiple_of_controller_dt_c"], '[controller]\nkind = "baseline"\n[baseline]\nt_s = 0.505\n' + OTHER,
     [("baseline.t_s", "integer multiple of controller.dt_c"), OTHER_HIT]),
    (["last_sample_logged"], "[sim]\nt_final = 20.0\ndt_log = 0.3\n" + OTHER,
     [("sim.dt_log", "must divide sim.t_final"), OTHER_HIT]),
    (["rk4_stable"], "[sim]\ndt = 0.01\n" + OTHER, [("sim.dt", "RK4 stability limit"), OTHER_HIT]),
    (["rk4_stable_modes"], '[wheels]\nactuator = "ideal"\n[uncertainty]\nomega_f_scale = [600.0, 1.0, 1.0]\n'
     "[sim]\ndt = 0.01\n" + OTHER, [("sim.dt", "outside the RK4 stability region"), OTHER_HIT]),
    (["step_counts"], "[sim]\nt_final = 1e308\n" + OTHER, [("sim.t_final", "more than the 2^53"), OTHER_HIT]),
    (["memory_budget"], "[controller]\nN_p = 100000\nN_u = 100000\n" + OTHER,
     [("controller.N_p", "more than the budget"), OTHER_HIT]),
    (["stribeck_peak"], '[wheels]\nfriction = "stribeck"\nf_coulomb = 0.02\nf_static = 0.01\n' + OTHER,
     [("wheels.f_static", "must be >= wheels.f_coulomb"), OTHER_HIT]),
    (["speed_limit_rk4"], '[wheels]\nOmega_max = 600.0\n[sim]\nintegrator = "solve_ivp"\n' + OTHER,
     [("wheels.Omega_max", "needs sim.integrator"), OTHER_HIT]),
    (["imbalance_axes"], '[wheels]\nimbalance = "jitter_simple"\n'
     "w2Hat0_B = [[1.0, 0.0, 0.0], [0.0, 0.0, 2.0], [0.0, 0.0, 0.0]]\n" + OTHER,
     [("wheels.w2Hat0_B", "row 0 (wheel 0) is not perpendicular"), ("wheels.w2Hat0_B", "row 1 (wheel 1) has norm 2"),
      OTHER_HIT]),
    (["imbalance_off"], "[wheels]\nU_s = [1e-5, 0.0, 0.0]\n[initial]\ntheta_w = [0.1, 0.0, 0.0]\n",
     [("wheels.U_s", 'wheels.imbalance is "none"'), ("initial.theta_w", 'wheels.imbalance is "none"')]),
    (["rod_axes_unit"], '[magnetorquers]\nenabled = true\naxes = [[2.0, 0.0], [0.0, 1.0], [0.0, 0.0]]\n'
     'm_max = [50.0, 50.0]\n' + OTHER, [("magnetorquers.axes", "column 1 is not a unit vector"), OTHER_HIT]),
    (["dumping_needs_rods", "momentum_period"], '[momentum]\nenabled = true\ndt = 0.015\n',
     [("momentum.enabled", "needs magnetorquers.enabled"), ("momentum.enabled", "needs environment.magnetic_field"),
      ("momentum.dt", "integer multiple of controller.dt_c")]),
    (["orbit_above_ground"], '[environment]\ngravity_gradient = true\n[environment.orbit]\nkind = "keplerian"\n'
     'a = 7000000.0\ne = 0.2\n' + OTHER, [("environment.orbit.a", "is not above"), OTHER_HIT]),
    (["python_controller_entry"], '[controller]\nentry = "pkg.mod:PD"\n[controller.options]\ngain = 1.0\n' + OTHER,
     [("controller.entry", 'set kind = "python"'), ("controller.options", 'for kind = "python" only'), OTHER_HIT]),
    (["python_controller_entry"], '[controller]\nkind = "python"\nentry = "pkg mod:PD"\n' + OTHER,
     [("controller.entry", "is neither"), OTHER_HIT]),
    (["python_controller_entry"], '[controller]\nkind = "python"\n' + OTHER, [("controller.entry", "is empty"), OTHER_HIT]),
    (["reference_quaternion_unit"], '[reference]\nattitude_kind = "quaternion"\ntarget = [1.0, 0.2, 0.0, 0.0]\n'
     "times = [0.0, 50.0]\ntargets = [[1.0, 0.0, 0.0, 0.0], [0.9, 0.0, 0.0, 0.0]]\n" + OTHER,
     [("reference.target", "unit norm"), ("reference.targets", "row 1"), OTHER_HIT]),
    (["schedule_increasing"], "[reference]\ntimes = [0.0, 50.0, 50.0]\n"
     "targets = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0]]\n" + OTHER,
     [("reference.times", "strictly increasing"), OTHER_HIT]),
    (["planned_needs_box"], '[controller]\nkind = "none"\n[wheels]\ntau_max = inf\n[reference]\nkind = "slew"\n'
     + OTHER, [("wheels.tau_max", "need a finite box"), OTHER_HIT]),
    (["schedule_slews_fit"], '[reference]\nkind = "schedule"\ntimes = [0.0, 5.0, 10.0]\n'
     "targets = [[0.0, 0.0, 0.0], [60.0, 0.0, 0.0], [0.0, 0.0, 0.0]]\n" + OTHER,
     [("reference.times", "after times[1] = 5.0 s"), ("reference.times", "after times[2] = 10.0 s"), OTHER_HIT]),
    (["gyro_period", "star_tracker_timing"],
     '[sensors]\nkind = "modelled"\n[sensors.gyro]\nrate = 30.0\n[sensors.star_tracker]\nrate = 7.0\n'
     "latency = 0.015\n",
     [("sensors.gyro.rate", "integer multiple of controller.dt_c"),
      ("sensors.star_tracker.rate", "integer multiple of the gyro period"),
      ("sensors.star_tracker.latency", "whole number of controller.dt_c")]),
    (["outage_windows", "estimated_needs_sensors"],
     '[navigation]\nmode = "estimated"\n[sensors.star_tracker]\noutage_start = [0.0, 5.0]\n'
     "outage_end = [2.0, 4.0]\n",
     [("sensors.star_tracker.outage_end", "window 1 ends"), ("sensors.star_tracker.outage_start", "covers t = 0"),
      ("navigation.mode", "needs sensors.kind")]),
    (["sensor_faults"], '[sensor_faults]\ngyro_kind = [1.5, 0.0, 0.0]\nstrain_kind = [1.0, 0.0, 0.0]\n'
     "strain_onset = [5.0, 0.0, 0.0]\nstrain_end = [4.0, 1.0, 1.0]\n[sensor_fdir]\nenabled = true\n",
     [("sensor_faults.gyro_kind", "is not a fault code"), ("sensor_faults.strain_end", "is not after its onset"),
      ("sensor_faults.gyro_kind", 'need navigation.mode = "estimated"'),
      ("sensor_fdir.enabled", 'needs navigation.mode = "estimated"')]),
    (["orbit_frames_circular"], '[reference]\nkind = "nadir"\n[environment.orbit]\nkind = "keplerian"\ne = 0.01\n'
     + OTHER, [("environment.orbit.e", "needs a circular orbit"), OTHER_HIT]),
    (["igrf_epoch"], '[environment]\nmagnetic_field = "igrf"\nigrf_epoch = "1899-12-31"\n' + OTHER,
     [("environment.igrf_epoch", "outside the years of the IGRF coefficients, 1900 to 2030"), OTHER_HIT]),
    (["igrf_epoch"], '[environment]\nmagnetic_field = "igrf"\nigrf_epoch = "the first of May"\n' + OTHER,
     [("environment.igrf_epoch", "is not an ISO date"), OTHER_HIT]),
    (["shaper_underdamped"], '[reference]\nkind = "slew"\nshaper = "zvd"\n[spacecraft.modes]\n'
     "zeta = [0.005, 1.5, 0.005]\n" + OTHER, [("spacecraft.modes.zeta", "mode 1 has zeta = 1.5 >= 1"), OTHER_HIT]),
    (["work_budget"], '[controller]\nkind = "none"\n[sim]\nt_final = 1e9\ndt_log = 1e9\n' + OTHER,
     [("sim.t_final", "more than the work budget of 1e+09 steps"), OTHER_HIT]),
]


def test_every_rule_has_a_multi_error_case():
    covered = {name for names, _, _ in RULE_CASES for name in names}
    assert covered == {r.name for r in cfg._RULES}


@pytest.mark.parametrize("names, text, expected", RULE_CASES,
                         ids=["+".join(c[0]) + f"-{i}" for i, c in enumerate(RULE_CASES)])
def test_rule_reports_every_error_of_the_file(names, text, expected):
    assert len(expected) >= 2
    e = errors_of(text)
    for field, fragment in expected:
        assert reported(e, field, fragment), f"{field}: {fragment!r} missing from\n{e}"


# ---------------------------------------------------------------------------- generated from the declarations


def _default_shape(shape: tuple) -> tuple:
    sizes = {"n_modes": 3, "n_wheels": 3, "n_attitude": 3, "n_schedule": 1, "n_ref_attitude": 3, "n_outages": 1,
             "n_rods": 3}
    return tuple(sizes[s] if isinstance(s, str) else s for s in shape)


def _override(d: dict, path: str, value) -> None:
    *secs, key = path.split(".")
    for s in secs:
        d = d.setdefault(s, {})
    d[key] = value


def _outside(rng) -> float:
    if math.isfinite(rng.lo):
        return rng.lo if rng.lo_open else rng.lo - 1.0
    return rng.hi if rng.hi_open else rng.hi + 1.0


def _value(leaf, x):
    if leaf.kind == "array":
        return np.full(_default_shape(leaf.spec.shape), x).tolist()
    return int(x) if leaf.kind == "int" else float(x)


def test_every_range_violation_is_reported_at_once():
    leaves = [leaf for leaf in cfg._LEAVES.values() if leaf.spec.range is not None]
    assert len(leaves) > 40
    d: dict = {}
    for leaf in leaves:
        _override(d, leaf.path, _value(leaf, _outside(leaf.spec.range)))
    with pytest.raises(ScenarioErrors) as ei:
        cfg.scenario_from_dict(d, "t.toml")
    for leaf in leaves:
        assert reported(ei.value, leaf.path, leaf.spec.range.requirement()), leaf.path


def test_every_non_finite_number_is_reported_at_once():
    leaves = [leaf for leaf in cfg._LEAVES.values() if leaf.kind in ("float", "array")]
    d: dict = {}
    for leaf in leaves:
        _override(d, leaf.path, _value(leaf, math.nan))
    with pytest.raises(ScenarioErrors) as ei:
        cfg.scenario_from_dict(d, "t.toml")
    for leaf in leaves:
        assert reported(ei.value, leaf.path, "must be finite"), leaf.path


def test_every_bad_enum_is_reported_at_once():
    leaves = [leaf for leaf in cfg._LEAVES.values() if leaf.choices is not None]
    assert {leaf.path for leaf in leaves} >= {"wheels.actuator", "piezo.mode", "controller.kind", "sim.integrator"}
    d: dict = {}
    for leaf in leaves:
        _override(d, leaf.path, leaf.choices[0] + "x")
    with pytest.raises(ScenarioErrors) as ei:
        cfg.scenario_from_dict(d, "t.toml")
    for leaf in leaves:
        assert reported(ei.value, leaf.path, "is not one of"), leaf.path


def test_every_wrong_toml_type_and_unknown_key_is_reported_at_once():
    d: dict = {"nmae": "x", "wheels": {"tau_mx": 1.0}}
    for leaf in cfg._LEAVES.values():
        _override(d, leaf.path, {"float": "x", "int": 1.5, "bool": 1, "str": 3, "array": "x", "table": "x"}[leaf.kind])
    with pytest.raises(cfg.ConfigErrors) as ei:
        cfg.scenario_from_dict(d, "t.toml")
    lines = ei.value.errors
    assert str(ei.value).splitlines() == lines
    assert len(lines) == len(cfg._LEAVES) + 2
    for leaf in cfg._LEAVES.values():
        assert any(ln.startswith(f"t.toml: {leaf.path}: expected") for ln in lines), leaf.path
    assert any("nmae: unknown key (did you mean 'name'?)" in ln for ln in lines)


def test_values_are_checked_once_the_structure_is_sound():
    """A misspelt table would make the values it meant to set look wrong: structure first, all of it."""
    text = "[wheel]\nactuator = \"ideal\"\n[sim]\ndt = 0.01\ndt_lg = 0.01\n[controller]\nN_p = 1.5\n"
    with pytest.raises(cfg.ConfigErrors) as ei:
        cfg.loads_scenario(text, source="t.toml")
    assert [ln.split(": ")[1] for ln in ei.value.errors] == ["wheel", "sim.dt_lg", "controller.N_p"]
    assert "RK4" not in str(ei.value)  # dt = 0.01 is fine with the ideal actuator the file meant to set
    e = errors_of(text.replace("[wheel]", "[wheels]").replace("dt_lg = 0.01\n", "").replace("1.5", "0"))
    assert [x.field for x in e.errors] == ["controller.N_p"]


def test_every_shape_error_is_reported_at_once():
    e = errors_of("[initial]\neta = [0.0]\nOmega = [0.0, 0.0]\n[controller]\nQ = [1.0]\nbeta = [1.0]\n")
    for field in ("initial.eta", "initial.Omega", "controller.Q", "controller.beta"):
        assert reported(e, field, "expected shape"), field


def test_programmatic_validation_lists_every_error():
    s = Scenario()
    bad = s.replace(wheels=dataclasses.replace(s.wheels, R_a=-1.0, L_a=0.0),
                    sim=dataclasses.replace(s.sim, t_final=math.inf))
    with pytest.raises(ParameterError) as ei:  # the aggregate is a ParameterError: old callers keep working
        cfg.validate_scenario(bad)
    e = ei.value
    assert isinstance(e, ScenarioErrors)
    assert [x.field for x in e.errors] == ["wheels.R_a", "wheels.L_a", "sim.t_final"]
    assert (e.field, e.reason) == (e.errors[0].field, e.errors[0].reason)
    assert len(cfg.scenario_errors(bad)) == 3
    assert cfg.scenario_errors(Scenario()) == []


def test_integer_fields_print_as_integers():
    e = errors_of("[controller]\nN_p = 0\nN_u = 0\n")
    assert [str(x) for x in e.errors] == ["controller.N_p: must be >= 1, got 0 (in t.toml)",
                                          "controller.N_u: must be >= 1, got 0 (in t.toml)"]


def test_errors_pickle():
    e = ScenarioErrors([ParameterError("a.b", "bad"), ParameterError("c", "worse")])
    back = pickle.loads(pickle.dumps(e))
    assert str(back) == str(e) and [x.field for x in back.errors] == ["a.b", "c"]
    p = pickle.loads(pickle.dumps(ParameterError("x.y", "why")))
    assert (p.field, p.reason) == ("x.y", "why")
    c = pickle.loads(pickle.dumps(cfg.ConfigErrors(["f: a: b", "f: c: d"])))
    assert c.errors == ["f: a: b", "f: c: d"]


def test_a_rule_whose_inputs_are_wrong_is_skipped():
    """A malformed J_s is reported once: the rules that use it (M, truth inertia) do not pile on."""
    e = errors_of("[spacecraft]\nJ_s = [[1.0, 0], [0, 1.0]]\n")
    assert [x.field for x in e.errors] == ["spacecraft.J_s"]


# ---------------------------------------------------------------------------- tolerances, inf


def _axes_scaled(col_norm: float) -> Scenario:
    s = Scenario()
    G = np.eye(3)
    G[:, 1] *= col_norm
    return s.replace(wheels=dataclasses.replace(s.wheels, axes=G))


def test_axis_norm_tolerance_is_the_shared_constant():
    cfg.validate_scenario(_axes_scaled(1.0 + 0.5 * AXIS_NORM_TOL))
    with pytest.raises(ScenarioErrors, match=r"column 1 .* must be a unit vector \(tolerance 1e-09\)"):
        cfg.validate_scenario(_axes_scaled(1.0 + 2.0 * AXIS_NORM_TOL))


def test_tau_max_inf_validates_and_round_trips():
    s = cfg.loads_scenario("[wheels]\ntau_max = inf\n[faults]\nbias = [0.5, 0.0, 0.0]\n[controller]\nkind = \"none\"\n")
    assert s.wheels.tau_max == math.inf
    cfg.validate_scenario(s)
    for comments in (False, True):
        text = cfg.dumps_scenario(s, comments=comments)
        assert "tau_max = inf" in text
        back = cfg.loads_scenario(text)
        assert cfg.scenario_diff(back, s) == [] and back.wheels.tau_max == math.inf
    assert "or inf" in str(param_spec(s.wheels, "tau_max").range)


def test_inf_is_refused_where_the_range_does_not_allow_it():
    e = errors_of("[wheels]\ne_max = inf\n[controller]\ndu_max = inf\n")
    assert reported(e, "wheels.e_max", "must be finite") and reported(e, "controller.du_max", "must be finite")


# ---------------------------------------------------------------------------- declarations, dump, docs


def test_every_field_declares_its_facts():
    for leaf in cfg._LEAVES.values():
        spec = leaf.spec
        assert spec.unit and spec.description.endswith((".", ")")), leaf.path
        assert (leaf.kind == "array") == bool(spec.shape), leaf.path
        if leaf.kind in ("bool", "str"):
            assert spec.range is None, leaf.path
        if spec.fill is not None:
            assert spec.shape and spec.shape[0] in DIMENSIONS and np.all(np.asarray(leaf.default) == spec.fill)
    assert cfg.ARRAY_SHAPES["wheels.axes"] == (3, "n_wheels")
    assert cfg.ARRAY_SHAPES["spacecraft.modes.delta"] == ("n_modes", 3)


def test_declaration_rejects_unknown_provenance_and_dimension():
    from flexsat.params import ParamSpec

    with pytest.raises(ValueError, match="provenance"):
        ParamSpec("s", "x.", "Q")
    with pytest.raises(ValueError, match="dimension"):
        ParamSpec("s", "x.", "C", shape=("n_things",))


@pytest.mark.parametrize("name", [None, "S2", "S4"])
def test_commented_dump_documents_every_key_and_is_lossless(name):
    scn = Scenario() if name is None else cfg.load_builtin(name)
    text = cfg.dumps_scenario(scn, comments=True)
    assert tomllib.loads(text) == cfg.scenario_to_dict(scn)
    back = cfg.loads_scenario(text)
    assert cfg.scenario_diff(back, scn) == []
    lines = text.splitlines()
    section = ""
    for i, ln in enumerate(lines):
        if ln.startswith("["):
            section = ln.strip("[]") + "."
        elif " = " in ln and not ln.startswith(("#", " ")):
            key = ln.split(" = ")[0]
            j = i
            while lines[j - 1].startswith("#"):
                j -= 1
            comment = " ".join(c.lstrip("# ") for c in lines[j:i])
            leaf = cfg._LEAVES[section + key if section else key]
            assert f"[{leaf.spec.source}]" in comment, leaf.path
            assert " ".join(leaf.spec.description.split()) in comment, leaf.path
            if leaf.spec.unit != "-":
                assert comment.startswith(leaf.spec.unit), leaf.path
            if leaf.spec.range is not None:
                assert str(leaf.spec.range) in comment, leaf.path
    assert all(len(ln) <= 100 for ln in lines if ln.startswith("#"))


def test_docs_parameters_page_is_generated():
    page = (REPO / "docs" / "parameters.md").read_text(encoding="utf-8")
    assert page == cfg.parameters_markdown(), "regenerate: flexsat config docs > docs/parameters.md"
    for leaf in cfg._LEAVES.values():
        assert f"| `{leaf.path.rsplit('.', 1)[-1]}` |" in page
    for r in cfg._RULES:
        assert r.doc.replace("|", "\\|") in page


def _user_texts():
    for sub in ("scenarios", "campaigns"):
        for entry in (resources.files("flexsat") / sub).iterdir():
            if entry.name.endswith(".toml"):
                yield f"{sub}/{entry.name}", entry.read_text(encoding="utf-8")
    yield "dump", cfg.dumps_scenario(Scenario(), comments=True)
    yield "docs", cfg.parameters_markdown()


@pytest.mark.parametrize("where, text", list(_user_texts()), ids=[w for w, _ in _user_texts()])
def test_user_visible_text_cites_project_docs_not_the_spec(where, text):
    assert "spec §" not in " ".join(text.replace("#", " ").split())


def test_config_help_cites_no_spec(capsys):
    for argv in (["config", "--help"], ["config", "dump", "--help"], ["config", "check", "--help"],
                 ["config", "docs", "--help"]):
        with pytest.raises(SystemExit):
            main(argv)
        out, _ = capsys.readouterr()
        assert "spec §" not in out and "usage:" in out


def test_shared_tolerance_predicates():
    from flexsat.params import MULTIPLE_RTOL, SYMMETRY_RTOL, axes_norm_error, integer_multiple, is_symmetric, spans_3d

    assert integer_multiple(0.3, 0.1) == 3 and integer_multiple(100.0, 0.01) == 10000  # 2.9999999999999996
    assert integer_multiple(0.105, 0.01) is None and integer_multiple(0.005, 0.01) is None
    assert integer_multiple(1.0 + 0.5 * MULTIPLE_RTOL, 1.0) == 1 and integer_multiple(1.0 + 2 * MULTIPLE_RTOL, 1.0) is None
    J = np.array([[350.0, 3.0], [3.0 + 0.5 * SYMMETRY_RTOL * 350.0, 270.0]])
    assert is_symmetric(J) and not is_symmetric(J + np.array([[0.0, 0.0], [2 * SYMMETRY_RTOL * 350.0, 0.0]]))
    assert spans_3d(np.eye(3)) and not spans_3d(np.array([[1.0, 0, 1], [0, 1, 0], [0, 0, 0]]))
    assert not spans_3d(np.eye(3)[:, :2])
    np.testing.assert_allclose(axes_norm_error(np.diag([1.0, 2.0, 0.5])), [0.0, 1.0, 0.5])
