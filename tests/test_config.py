"""TOML scenario files: round trips, built-in scenarios (docs/model.md §9, §14), strict validation.

Every validation rule of :func:`flexsat.config.validate_scenario` and every
loader error has a case here that checks the message names the dotted field.
"""

from __future__ import annotations

import dataclasses
import json
import math
from importlib import resources

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexsat import config as cfg
from flexsat.errors import ConfigError
from flexsat.params import ParameterError, Scenario, ScenarioErrors

BUILTINS = ["S0", "S1", "S2", "S2_Ad2_rods", "S2_dump", "S2_gyro_fail", "S2_jitter", "S2_nodump", "S2_planned", "S2_runaway", "S2_shaped",
            "S2_st_frozen", "S2_wheel_dead", "S2_wheel_dropout", "S2_wheel_friction", "S2_wheel_loss", "S2_wheel_stuck", "S2_wheel_tach", "S3a", "S3b",
            "S4", "nadir_orbit", "slew_sequence"]


def load(text: str):
    return cfg.loads_scenario(text, source="t.toml")


def perr(text: str) -> ScenarioErrors:
    """The aggregate error of ``text``: one line per error, each naming its field and the file."""
    with pytest.raises(ScenarioErrors) as ei:
        load(text)
    e = ei.value
    assert str(e).splitlines() == [str(x) for x in e.errors]
    for x in e.errors:
        assert "\n" not in str(x) and str(x).startswith(f"{x.field}: ") and str(x).endswith("(in t.toml)")
    assert (e.field, e.reason) == (e.errors[0].field, e.errors[0].reason)
    return e


def has(e: ScenarioErrors, field: str, fragment: str = "") -> bool:
    """``e`` reports ``field`` with ``fragment`` in the reason."""
    return any(x.field == field and fragment in x.reason for x in e.errors)


def cerr(text: str) -> ConfigError:
    with pytest.raises(ConfigError) as ei:
        load(text)
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith("t.toml: ")
    return ei.value


# ============================================================================ round trips


@pytest.mark.parametrize("name", [None] + BUILTINS)
def test_round_trip_lossless(name):
    scn = Scenario() if name is None else cfg.load_builtin(name)
    text = cfg.dumps_scenario(scn)
    back = cfg.loads_scenario(text)
    assert cfg.scenario_diff(scn, back) == []
    assert cfg.dumps_scenario(back) == text  # fixed point
    # every field is written: the dump parses as a complete tree equal to scenario_to_dict
    import tomllib

    assert tomllib.loads(text) == cfg.scenario_to_dict(scn)


def test_scenario_to_dict_is_plain_and_ordered():
    d = cfg.scenario_to_dict(Scenario())
    json.dumps(d)  # plain Python types only
    assert list(d) == [f.name for f in dataclasses.fields(Scenario)]
    assert d["spacecraft"]["modes"]["delta"][0] == [6.45637, 1.27814, 2.15629]
    assert isinstance(d["controller"]["N_p"], int) and isinstance(d["controller"]["eso"], bool)


finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(finite, min_size=3, max_size=3), finite, st.lists(finite, min_size=3, max_size=3))
def test_round_trip_exact_floats(const, phase, w0):
    """Arbitrary doubles (subnormal, huge, -0.0) survive dumps/loads bit for bit."""
    base = Scenario()
    scn = base.replace(
        disturbance=dataclasses.replace(base.disturbance, constant=np.array(const), phase=phase),
        initial=dataclasses.replace(base.initial, omega_BN_B=np.array(w0)),
    )
    back = cfg.loads_scenario(cfg.dumps_scenario(scn))
    assert cfg.scenario_diff(scn, back) == []
    assert back.disturbance.constant.tobytes() == np.array(const, dtype=float).tobytes()


def test_scenario_diff_detects_changes():
    a = Scenario()
    b = a.replace(faults=dataclasses.replace(a.faults, bias=np.array([0.0, -0.0, 0.0])))
    assert cfg.scenario_diff(a, b) == ["faults.bias"]  # -0.0 is a different bit pattern
    c = a.replace(name="x", controller=dataclasses.replace(a.controller, N_p=11))
    assert cfg.scenario_diff(a, c) == ["name", "controller.N_p"]
    assert cfg.scenario_diff(a, Scenario()) == []


def test_string_escapes_round_trip():
    s = Scenario(name='odd "name" \\ é', description="line1\nline2\ttab")
    back = cfg.loads_scenario(cfg.dumps_scenario(s))
    assert back.name == s.name and back.description == s.description


# ============================================================================ partial files, base, resizing


def test_partial_file_takes_defaults():
    scn = load("[wheels]\ntau_max = 4\n")
    assert scn.wheels.tau_max == 4.0 and isinstance(scn.wheels.tau_max, float)
    assert cfg.scenario_diff(scn, Scenario()) == ["wheels.tau_max"]
    assert cfg.scenario_diff(load(""), Scenario()) == []


def test_base_builtin_and_override():
    scn = load('base = "S2"\nname = "S2b"\n[faults]\nbias = [0.05, -0.05, 0.05]\n')
    assert cfg.scenario_diff(scn, cfg.load_builtin("S2")) == ["name", "faults.bias"]
    assert load('base = "S2"\n').name == "S2"  # name inherited from the base


def test_base_file_relative_and_cycle(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "parent.toml").write_text('base = "S1"\nname = "parent"\n[sim]\nt_final = 20.0\n')
    (tmp_path / "child.toml").write_text('base = "sub/parent.toml"\nname = "child"\n[wheels]\ntau_max = 4.5\n')
    scn = cfg.load_scenario(tmp_path / "child.toml")
    assert scn.name == "child" and scn.sim.t_final == 20.0 and scn.wheels.tau_max == 4.5
    assert scn.disturbance.kind == "eq78"
    (tmp_path / "a.toml").write_text('base = "b.toml"\n')
    (tmp_path / "b.toml").write_text('base = "a.toml"\n')
    with pytest.raises(ConfigError, match=r"base: circular"):
        cfg.load_scenario(tmp_path / "a.toml")
    (tmp_path / "c.toml").write_text('base = "missing.toml"\n')
    with pytest.raises(ConfigError, match=r"c\.toml: base: no such file"):
        cfg.load_scenario(tmp_path / "c.toml")


def test_base_errors():
    e = cerr('base = "S9"\n')
    assert "base" in str(e) and ", ".join(BUILTINS) in str(e)
    assert "base: expected a string" in str(cerr("base = 2\n"))


BENCH4 = """
[spacecraft.modes]
omega_f = [0.7681, 1.1038, 1.8733, 2.5496]
zeta = [0.0056, 0.0086, 0.0128, 0.0252]
delta = [[6.45637, 1.27814, 2.15629], [-1.25819, 0.91756, -1.67264],
         [1.11687, 2.48901, -0.83674], [1.23637, -2.6581, -1.1253]]
delta_p = [[70.26, -4.23, 2.34], [4.8, 31.96, 1.24], [-1.05, 2.55, 29.84], [1.0, 1.0, 1.0]]
"""

PYRAMID = """
[wheels]
axes = [[0.5773502691896258, -0.5773502691896258, -0.5773502691896258, 0.5773502691896258],
        [0.5773502691896258, 0.5773502691896258, -0.5773502691896258, -0.5773502691896258],
        [0.5773502691896258, 0.5773502691896258, 0.5773502691896258, 0.5773502691896258]]
I_w = [10.0, 10.0, 10.0, 10.0]
"""


def test_autosize_modes():
    scn = load(BENCH4)
    assert scn.spacecraft.modes.n_modes == 4
    np.testing.assert_array_equal(scn.initial.eta, np.zeros(4))
    np.testing.assert_array_equal(scn.initial.eta_dot, np.zeros(4))
    assert cfg.loads_scenario(cfg.dumps_scenario(scn)).initial.eta.shape == (4,)


def test_autosize_modes_physical_data_never_guessed():
    e = perr("[spacecraft.modes]\nomega_f = [0.7681, 1.1038, 1.8733, 2.5496]\n")
    assert e.field == "spacecraft.modes.zeta"
    assert "expected shape (4,)" in e.reason and "n_modes = 4" in e.reason and "explicitly" in e.reason
    # every physical array that no longer fits is reported at once
    assert [x.field for x in e.errors] == ["spacecraft.modes.zeta", "spacecraft.modes.delta", "spacecraft.modes.delta_p"]


def test_autosize_wheels():
    scn = load(PYRAMID)
    assert scn.wheels.n_wheels == 4
    np.testing.assert_array_equal(scn.faults.effectiveness, np.ones(4))
    for a in (scn.faults.bias, scn.initial.Omega, scn.initial.i_a):
        np.testing.assert_array_equal(a, np.zeros(4))


def test_autosize_refuses_non_neutral_inherited():
    e = perr('base = "S2"\n' + PYRAMID)
    assert e.field == "faults.effectiveness" and "n_wheels = 4" in e.reason


def test_no_autosize_of_explicit_value():
    e = perr("[faults]\neffectiveness = [1.0, 1.0]\n")
    assert e.field == "faults.effectiveness" and "expected shape (3,)" in e.reason


def test_validate_never_resizes():
    s = Scenario()
    w = dataclasses.replace(s.wheels, axes=load(PYRAMID).wheels.axes, I_w=np.full(4, 10.0))
    with pytest.raises(ParameterError) as ei:
        cfg.validate_scenario(s.replace(wheels=w))
    assert "faults.effectiveness" in {e.field for e in ei.value.errors}  # (after the wheels' own arrays)


def test_rigid_spacecraft_no_modes():
    scn = load(
        "[spacecraft.modes]\nomega_f = []\nzeta = []\ndelta = []\ndelta_p = []\n"
        "[initial]\neta = []\neta_dot = []\n"
    )
    assert scn.spacecraft.modes.delta.shape == (0, 3)
    assert cfg.scenario_diff(cfg.loads_scenario(cfg.dumps_scenario(scn)), scn) == []


def test_attitude_kinds():
    q = load('[initial]\nattitude_kind = "quaternion"\nattitude = [0.0, 0.0, 0.0, 1.0]\n')
    np.testing.assert_allclose(q.initial.sigma_BN, [0.0, 0.0, 1.0])
    m = load('[initial]\nattitude_kind = "mrp"\nattitude = [0.148594, -0.056586, 0.130156]\n')
    np.testing.assert_allclose(m.initial.sigma_BN, Scenario().initial.sigma_BN, atol=1e-6)
    e = perr('[initial]\nattitude_kind = "quaternion"\n')
    assert e.field == "initial.attitude" and "attitude_kind changed" in e.reason
    e = perr('[initial]\nattitude_kind = "quaternion"\nattitude = [0.1, 0.2, 0.3]\n')
    assert e.field == "initial.attitude" and "(4,)" in e.reason and "quaternion" in e.reason


# ============================================================================ built-in scenarios (docs/model.md §9, §14)


def test_list_builtin():
    rows = cfg.list_builtin()
    assert [n for n, _ in rows] == BUILTINS
    assert all(d and d == cfg.load_builtin(n).description for n, d in rows)


def test_load_builtin_unknown_lists_names():
    with pytest.raises(ConfigError) as ei:
        cfg.load_builtin("S5")
    assert ", ".join(BUILTINS) in str(ei.value)


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_files_have_provenance(name):
    """Each value a built-in sets carries a provenance tag; the files cite the project docs, not the spec."""
    import re

    text = (resources.files("flexsat") / "scenarios" / f"{name}.toml").read_text()
    assert "spec §" not in text and "docs/parameters.md" in text
    lines = text.splitlines()
    tag = re.compile(r"\[(P|P-fixed|B|C|D)[ ,\]]")
    for i, ln in enumerate(lines):
        if " = " not in ln or ln.startswith(("#", " ", "name ", "description ", "base ")):
            continue
        where = lines[i - 1] if ln.rstrip().endswith("[") else ln  # a matrix: the comment line above it
        assert tag.search(where), f"{name}.toml: {ln!r} has no provenance tag"


# (faults E_f, A_d (None: d = 0), J_true/J, ESO) per docs/model.md §9
SPEC9 = {
    "S0": (None, None, 1.0, False),
    "S1": (None, 0.1, 1.3, True),
    "S2": ([0.6, 0.5, 0.4], 0.1, 1.3, True),
    "S3a": ([0.6, 0.5, 0.4], 2.0, 1.3, True),
    "S3b": (None, 2.0, 1.3, True),
    "S4": ([0.6, 0.5, 0.4], 0.1, 1.3, True),
}


@pytest.mark.parametrize("name", sorted(SPEC9))
def test_builtin_matches_spec9(name):
    s = cfg.load_builtin(name)
    E_f, A_d, scale, eso = SPEC9[name]
    assert s.name == name
    np.testing.assert_array_equal(s.faults.effectiveness, E_f if E_f is not None else np.ones(3))
    np.testing.assert_array_equal(s.faults.bias, np.zeros(3))
    assert s.faults.onset == 0.0
    if A_d is None:
        assert s.disturbance.kind == "none"
    else:
        assert (s.disturbance.kind, s.disturbance.amplitude, s.disturbance.omega0) == ("eq78", A_d, 0.0011)
    assert s.uncertainty.inertia_scale == scale
    np.testing.assert_array_equal(s.uncertainty.delta_J, np.zeros((3, 3)))
    assert s.controller.eso is eso
    assert s.controller.kind == "hybrid"
    # docs/model.md §8 defaults
    assert (s.wheels.actuator, s.sim.dt, s.sim.t_final, s.sim.integrator) == ("dc_motor", 1e-3, 100.0, "rk4")
    np.testing.assert_allclose(s.initial.sigma_BN, [0.148594, -0.056586, 0.130156], atol=1e-6)


def test_S0_is_the_default_except_eso():
    assert cfg.scenario_diff(cfg.load_builtin("S0"), Scenario()) == ["description", "controller.variant",
                                                                     "controller.eso"]


def test_S0_M_eigenvalues():
    """docs/model.md §2.2 / §14 [D]: eig M = 169.6, 251.3, 297.8."""
    s = cfg.load_builtin("S0")
    M = s.spacecraft.J_s - np.diag(s.wheels.I_w) - s.spacecraft.modes.delta.T @ s.spacecraft.modes.delta
    np.testing.assert_allclose(np.linalg.eigvalsh(M), [169.6, 251.3, 297.8], atol=0.05)


def test_S4_plant():
    s, s0 = cfg.load_builtin("S4"), cfg.load_builtin("S0")
    J17 = np.array([[487, 15, -1.2], [14.9, 177, -7.3], [-1.2, -7.3, 404]])
    np.testing.assert_allclose(s.spacecraft.J_s, 0.5 * (J17 + J17.T), rtol=1e-15)
    np.testing.assert_array_equal(s.spacecraft.J_s, s.spacecraft.J_s.T)
    np.testing.assert_array_equal(s.spacecraft.modes.delta, [[1, 0.1, 0.1], [0.5, 0.1, 0.01], [-1, 0.3, 0.01]])
    for f in ("omega_f", "zeta", "delta_p"):
        np.testing.assert_array_equal(getattr(s.spacecraft.modes, f), getattr(s0.spacecraft.modes, f))
    d = s.spacecraft.modes.delta
    M17 = s.spacecraft.J_s - np.diag(s.wheels.I_w) - d.T @ d
    np.testing.assert_allclose(np.linalg.eigvalsh(M17), [166, 394, 476], atol=0.5)  # docs/model.md §7


def test_load_builtin_is_cached_and_immutable():
    a = cfg.load_builtin("S2")
    assert a is cfg.load_builtin("S2")
    with pytest.raises(ValueError):
        a.faults.effectiveness[0] = 1.0


def test_resolve_scenario(tmp_path):
    assert cfg.resolve_scenario("S3b") is cfg.load_builtin("S3b")
    p = tmp_path / "x.toml"
    p.write_text('name = "x"\n')
    assert cfg.resolve_scenario(str(p)).name == "x"
    with pytest.raises(ConfigError, match="neither a built-in"):
        cfg.resolve_scenario("nope")


def test_validate_scenario_accepts_defaults_and_builtins():
    cfg.validate_scenario(Scenario())
    for n in BUILTINS:
        cfg.validate_scenario(cfg.load_builtin(n))
    with pytest.raises(ParameterError, match="^wheels.tau_max: must be > 0"):
        cfg.validate_scenario(Scenario().replace(wheels=dataclasses.replace(Scenario().wheels, tau_max=-1.0)))


def test_every_array_default_fits_its_declared_shape():
    arrays = {p for p, leaf in cfg._LEAVES.items() if leaf.kind == "array"}
    assert arrays == set(cfg.ARRAY_SHAPES)
    assert set(cfg.AUTO_SIZED) <= arrays
    s = Scenario()
    sizes = {"n_modes": s.spacecraft.modes.n_modes, "n_wheels": s.wheels.n_wheels, "n_attitude": 3,
             "n_schedule": 1, "n_ref_attitude": 3, "n_outages": 0, "n_rods": s.magnetorquers.axes.shape[1]}
    for path, shape in cfg.ARRAY_SHAPES.items():
        want = tuple(sizes[d] if isinstance(d, str) else d for d in shape)
        assert cfg._getattr_path(s, path).shape == want, path


# ============================================================================ loader errors (ConfigError)


def test_syntax_error_names_file_and_line():
    e = cerr("name = 'a'\n[wheels]\ntau_max = = 5\n")
    assert "TOML syntax error" in str(e) and "line 3" in str(e)


def test_load_scenario_syntax_error_names_path(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[wheels\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: TOML syntax error.*line 1"):
        cfg.load_scenario(p)


def test_missing_file_is_oserror(tmp_path):
    with pytest.raises(OSError):
        cfg.load_scenario(tmp_path / "none.toml")


@pytest.mark.parametrize(
    "text, key, fragment",
    [
        ('nme = "x"\n', "nme", "did you mean 'name'"),
        ("[wheel]\ntau_max = 1\n", "wheel", "did you mean 'wheels'"),
        ("[wheels]\ntau_mx = 1\n", "wheels.tau_mx", "did you mean 'tau_max'"),
        ("[wheels]\nk_p = 1\n", "wheels.k_p", "it belongs in [piezo]"),
        ("[spacecraft.mode]\nzeta = [0, 0, 0]\n", "spacecraft.mode", "did you mean 'modes'"),
        ("[spacecraft.modes]\nomega = [1, 2, 3]\n", "spacecraft.modes.omega", "unknown key"),
        ('[wheels]\ntau_max = "five"\n', "wheels.tau_max", "expected a number, got string"),
        ("[wheels]\ntau_max = true\n", "wheels.tau_max", "expected a number, got boolean"),
        ("[controller]\nN_p = 10.0\n", "controller.N_p", "expected an integer, got float"),
        ("[controller]\nN_u = true\n", "controller.N_u", "expected an integer, got boolean"),
        ("[controller]\neso = 1\n", "controller.eso", "expected true or false, got integer"),
        ("[wheels]\nactuator = 3\n", "wheels.actuator", "expected a string"),
        ("name = 3\n", "name", "expected a string"),
        ("[wheels]\nI_w = 10.0\n", "wheels.I_w", "expected an array of numbers, got float"),
        ("[spacecraft]\nJ_s = 350\n", "spacecraft.J_s", "expected an array of arrays"),
        ("[spacecraft]\nJ_s = [[1, 2, 3], [1, 2]]\n", "spacecraft.J_s", "ragged"),
        ("[spacecraft]\nJ_s = [[1, 2, 3], 4, [1, 2, 3]]\n", "spacecraft.J_s", "ragged"),
        ('[wheels]\nI_w = [10, "a", 10]\n', "wheels.I_w", "found a string element"),
        ("[wheels]\nI_w = [10, true, 10]\n", "wheels.I_w", "found a boolean element"),
        ("wheels = 3\n", "wheels", "expected a table [wheels]"),
        ("[wheels.tau_max]\nx = 1\n", "wheels.tau_max", "expected a number, got a table"),
        ("[spacecraft]\nmodes = 1\n", "spacecraft.modes", "expected a table"),
    ],
)
def test_config_errors(text, key, fragment):
    msg = str(cerr(text))
    assert f"t.toml: {key}: " in msg
    assert fragment in msg


# ============================================================================ value errors (ParameterError)

J_ASYM = "[[350.0, 3.0, 4.0], [3.5, 270.0, 10.0], [4.0, 10.0, 190.0]]"
AXES = "[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]"

PARAM_CASES = [
    # spacecraft
    (f"[spacecraft]\nJ_s = {J_ASYM}\n", "spacecraft.J_s", "not symmetric"),
    ("[spacecraft]\nJ_s = [[1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0]]\n", "spacecraft.J_s", "not positive definite"),
    ("[spacecraft]\nJ_s = [[1.0, 0], [0, 1.0]]\n", "spacecraft.J_s", "expected shape (3, 3)"),
    ("[spacecraft]\nJ_s = [[350.0, 3, 4], [3, nan, 10], [4, 10, 190]]\n", "spacecraft.J_s", "must be finite"),
    ("[spacecraft.modes]\nomega_f = [0.7681, -1.1038, 1.8733]\n", "spacecraft.modes.omega_f", "must be > 0"),
    ("[spacecraft.modes]\nomega_f = [[0.7681, 1.1038, 1.8733]]\n", "spacecraft.modes.omega_f", "1-D"),
    ("[spacecraft.modes]\nzeta = [0.0056, -0.0086, 0.0128]\n", "spacecraft.modes.zeta", "must be >= 0"),
    ("[spacecraft.modes]\ndelta = [[20.0, 0, 0], [0, 0, 0], [0, 0, 0]]\n", "spacecraft.modes.delta", "M = J_b - delta^T delta"),
    ("[spacecraft.modes]\ndelta = [[1.0, 0, 0], [0, 0, 0]]\n", "spacecraft.modes.delta", "expected shape (3, 3)"),
    ("[spacecraft.modes]\ndelta_p = [[1.0, 0], [0, 0], [0, 0]]\n", "spacecraft.modes.delta_p", "expected shape (3, 3)"),
    # wheels
    ("[wheels]\nI_w = [400.0, 10.0, 10.0]\n", "wheels.I_w", "J_b = J - G diag(I_w) G^T is not positive definite"),
    ("[wheels]\nI_w = [10.0, 0.0, 10.0]\n", "wheels.I_w", "must be > 0"),
    ("[wheels]\nI_w = [10.0, 10.0]\n", "wheels.I_w", "expected shape (3,)"),
    ("[wheels]\naxes = [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n", "wheels.axes", "unit vector"),
    ("[wheels]\naxes = [[1.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]\n", "wheels.axes", "do not span 3-D (rank 2"),
    ("[wheels]\naxes = [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]\n", "wheels.axes", "at least 3 wheels"),
    ("[wheels]\naxes = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]\n", "wheels.axes", "expected shape (3, n_wheels)"),
    ('[wheels]\nactuator = "dcmotor"\n', "wheels.actuator", "did you mean 'dc_motor'"),
    ("[wheels]\ntau_max = 0.0\n", "wheels.tau_max", "must be > 0"),
    ("[wheels]\ntau_max = nan\n", "wheels.tau_max", "must be finite"),
    ("[wheels]\ntau_max = -inf\n", "wheels.tau_max", "must be > 0 or inf, got -inf"),
    ("[wheels]\nR_a = 0.0\n", "wheels.R_a", "must be > 0"),
    ("[wheels]\nL_a = -1e-3\n", "wheels.L_a", "must be > 0"),
    ("[wheels]\nK_m = 0.0\n", "wheels.K_m", "must be > 0"),
    ("[wheels]\nK_b = -0.2\n", "wheels.K_b", "must be >= 0"),
    ("[wheels]\nb = -1e-3\n", "wheels.b", "must be >= 0"),
    ("[wheels]\nb_hat = -1e-3\n", "wheels.b_hat", "must be >= 0"),
    ("[wheels]\ne_max = 0.0\n", "wheels.e_max", "must be > 0"),
    ("[wheels]\ntau_c = 0.0\n", "wheels.tau_c", "must be > 0"),
    # piezo
    ('[piezo]\nmode = "strainrate"\n', "piezo.mode", "did you mean 'strain_rate'"),
    ("[piezo]\nk_p = -1e-4\n", "piezo.k_p", "must be >= 0"),
    ("[piezo]\nP_gain = -0.3\n", "piezo.P_gain", "must be >= 0"),
    ("[piezo]\nu_max = 0.0\n", "piezo.u_max", "must be > 0"),
    # faults
    ("[faults]\neffectiveness = [1.2, 1.0, 1.0]\n", "faults.effectiveness", "[0, 1]"),
    ("[faults]\neffectiveness = [1.0, -0.1, 1.0]\n", "faults.effectiveness", "[0, 1]"),
    ("[faults]\nbias = [5.0, 0.0, 0.0]\n", "faults.bias", "wheels.tau_max"),
    ("[faults]\nbias = [0.0, 0.0, -6.0]\n[wheels]\ntau_max = 5.5\n", "faults.bias", "could never cancel"),
    ("[faults]\nonset = -1.0\n", "faults.onset", "must be >= 0"),
    # disturbance
    ('[disturbance]\nkind = "eq87"\n', "disturbance.kind", "did you mean 'eq78'"),
    ("[disturbance]\namplitude = -0.1\n", "disturbance.amplitude", "must be >= 0"),
    ("[disturbance]\nomega0 = -0.0011\n", "disturbance.omega0", "must be >= 0"),
    ("[disturbance]\nphase = nan\n", "disturbance.phase", "must be finite"),
    ("[disturbance]\nconstant = [0.0, 0.0]\n", "disturbance.constant", "expected shape (3,)"),
    # uncertainty
    ("[uncertainty]\ninertia_scale = 0.0\n", "uncertainty.inertia_scale", "must be > 0"),
    ("[uncertainty]\ninertia_scale = 0.1\n", "uncertainty.inertia_scale", "truth M = J_b - delta^T delta"),
    ("[uncertainty]\ninertia_scale = 0.04\n", "uncertainty.inertia_scale", "truth J_b"),
    ("[uncertainty]\ndelta_J = [[0.0, 1.0, 0], [0, 0, 0], [0, 0, 0]]\n", "uncertainty.delta_J", "must be symmetric"),
    ("[uncertainty]\ndelta_J = [[-500.0, 0, 0], [0, 0, 0], [0, 0, 0]]\n", "uncertainty.delta_J", "truth inertia"),
    # initial
    ('[initial]\nattitude_kind = "euler"\nattitude = [1.0, 2.0, 3.0]\n', "initial.attitude_kind", "did you mean 'euler321_deg'"),
    ('[initial]\nattitude_kind = "quaternion"\nattitude = [1.0, 0.1, 0, 0]\n', "initial.attitude", "unit norm"),
    ("[initial]\nomega_BN_B = [0.0, 0.0]\n", "initial.omega_BN_B", "expected shape (3,)"),
    ("[initial]\neta = [0.0, 0.0]\n", "initial.eta", "n_modes = 3 from spacecraft.modes.omega_f"),
    ("[initial]\neta_dot = [0.0, inf, 0.0]\n", "initial.eta_dot", "must be finite"),
    ("[initial]\nOmega = [0.0, 0.0]\n", "initial.Omega", "n_wheels = 3 from wheels.axes"),
    ("[initial]\ni_a = [0.0, 0.0, 0.0, 0.0]\n", "initial.i_a", "expected shape (3,)"),
    # controller
    ('[controller]\nkind = "mpc"\n', "controller.kind", "is not one of 'hybrid', 'baseline', 'none'"),
    ('[controller]\nqp_backend = "osqp"\n', "controller.qp_backend", "is not one of"),
    ('[controller]\ndiscretization = "tustin"\n', "controller.discretization", "is not one of 'zoh', 'euler'"),
    ("[controller]\nN_p = 0\nN_u = 0\n", "controller.N_p", "must be >= 1"),
    ("[controller]\nN_u = 0\n", "controller.N_u", "must be >= 1"),
    ("[controller]\nN_u = 11\n", "controller.N_u", "exceeds the prediction horizon"),
    ("[controller]\nQ = [1500.0, 1500.0, -1.0, 1500.0, 1500.0, 1500.0]\n", "controller.Q", "must be >= 0"),
    ("[controller]\nQ = [1500.0, 1500.0, 1500.0]\n", "controller.Q", "expected shape (6,)"),
    ("[controller]\nR = [10.0, -10.0, 10.0]\n", "controller.R", "must be > 0"),
    ("[controller]\nR = [10.0, 0.0, 10.0]\n", "controller.R", "Hessian"),
    ("[controller]\nK_e = 0.0\n", "controller.K_e", "Hurwitz"),
    ("[controller]\nK_edot = -7.0\n", "controller.K_edot", "Hurwitz"),
    ("[controller]\ndu_max = 0.0\n", "controller.du_max", "must be > 0"),
    ("[controller]\neps_L = -0.1\n", "controller.eps_L", "must be >= 0"),
    ("[controller]\nbeta = [10.0, 50.0, 0.0, 50.0]\n", "controller.beta", "must be > 0"),
    ("[controller]\nbeta = [10.0, 50.0, 50.0]\n", "controller.beta", "expected shape (4,)"),
    ("[controller]\nalpha_fal = [0.0, 0.1]\n", "controller.alpha_fal", "(0, 1]"),
    ("[controller]\nalpha_fal = [0.1, 1.5]\n", "controller.alpha_fal", "(0, 1]"),
    ("[controller]\ndelta_fal = [0.1, 0.0]\n", "controller.delta_fal", "must be > 0"),
    ("[controller]\nb0 = 0.0\n", "controller.b0", "must be > 0"),
    ("[controller]\nalpha_output = 0.1\n", "controller.alpha_output", "relative degree 1"),
    ("[controller]\nt_s = 0.0\n", "controller.t_s", "must be > 0"),
    ("[controller]\ndt_c = 0.0\n", "controller.dt_c", "must be > 0"),
    ("[controller]\nt_s = 0.105\n", "controller.t_s", "integer multiple of controller.dt_c"),
    ("[controller]\nt_s = 0.005\n", "controller.t_s", "integer multiple of controller.dt_c"),
    ("[controller]\nt_s = 0.105\ndt_c = 0.0105\n", "controller.dt_c", "integer multiple of sim.dt"),
    # baseline
    ("[baseline]\nQ_o = [1.0, -1.0, 1.0]\n", "baseline.Q_o", "must be >= 0"),
    ("[baseline]\nR_o = [0.1, 0.0, 0.1]\n", "baseline.R_o", "must be > 0"),
    ("[baseline]\nomega_max = 0.0\n", "baseline.omega_max", "must be > 0"),
    ("[baseline]\nk1 = 0.0\n", "baseline.k1", "must be > 0"),
    ("[baseline]\nk2 = -0.5\n", "baseline.k2", "must be > 0"),
    ("[baseline]\na = 1.0\n", "baseline.a", "(0, 1)"),
    ("[baseline]\nb_exp = 1.0\n", "baseline.b_exp", "must be > 1"),
    ("[baseline]\nk3 = -0.5\n", "baseline.k3", "must be >= 0"),
    ("[baseline]\neps = 0.0\n", "baseline.eps", "must be > 0"),
    ("[baseline]\ntau_filter = 0.0\n", "baseline.tau_filter", "must be > 0"),
    # sim
    ("[sim]\nt_final = 0.0\n", "sim.t_final", "must be > 0"),
    ("[sim]\ndt = 0.0\n", "sim.dt", "must be > 0"),
    ("[sim]\ndt = -1e-3\n", "sim.dt", "must be > 0"),
    ("[sim]\ndt_log = 0.0\n", "sim.dt_log", "must be > 0"),
    ("[sim]\ndt_log = 0.0015\n", "sim.dt_log", "integer multiple of sim.dt"),
    ('[sim]\nintegrator = "rk45"\n', "sim.integrator", "is not one of 'rk4', 'solve_ivp'"),
    ("[sim]\ndt = 0.01\n", "sim.dt", "RK4 stability limit"),
    # top level
    ('name = "  "\n', "name", "non-empty"),
]


@pytest.mark.parametrize("text, field, fragment", PARAM_CASES, ids=[f"{c[1]}-{i}" for i, c in enumerate(PARAM_CASES)])
def test_parameter_errors(text, field, fragment):
    e = perr(text)
    assert has(e, field, fragment), str(e)


def test_ideal_actuator_allows_10ms():
    """The RK4 current-pole limit only applies to dc_motor (docs/model.md §8: dt = 10 ms with ideal)."""
    s = load('[wheels]\nactuator = "ideal"\n[sim]\ndt = 0.01\n')
    assert s.sim.dt == 0.01
    load('[sim]\ndt = 0.01\nintegrator = "solve_ivp"\n')


def test_bias_below_limit_accepted():
    s = load("[faults]\nbias = [0.05, -0.05, 0.05]\n")
    np.testing.assert_array_equal(s.faults.bias, [0.05, -0.05, 0.05])


def test_integer_multiples_tolerate_roundoff():
    s = load("[controller]\nt_s = 0.3\ndt_c = 0.1\n[sim]\ndt = 0.1\ndt_log = 0.3\nt_final = 90.0\n" + '[wheels]\nactuator = "ideal"\n')
    assert s.controller.t_s == 0.3  # 0.3 / 0.1 = 2.9999999999999996


# ---------------------------------------------------------------------------- programmatic validation


def _with(section: str, **kw) -> Scenario:
    s = Scenario()
    return s.replace(**{section: dataclasses.replace(getattr(s, section), **kw)})


@pytest.mark.parametrize(
    "scn, field, fragment",
    [
        (_with("wheels", tau_max="5"), "wheels.tau_max", "expected a number, got string"),
        (_with("wheels", tau_max=True), "wheels.tau_max", "expected a number, got boolean"),
        (_with("controller", N_p=10.0), "controller.N_p", "expected an integer, got float"),
        (_with("controller", eso=1), "controller.eso", "expected true or false"),
        (_with("piezo", mode="Off"), "piezo.mode", "did you mean 'off'"),
        (_with("sim", t_final=math.nan), "sim.t_final", "must be finite"),
        (_with("controller", alpha_output=-1e-3), "controller.alpha_output", "not supported"),
        (Scenario(name=5), "name", "expected a string"),
        (Scenario().replace(sim=Scenario().controller), "sim", "expected a SimConfig"),
    ],
)
def test_validate_scenario_programmatic(scn, field, fragment):
    with pytest.raises(ParameterError) as ei:
        cfg.validate_scenario(scn)
    assert ei.value.field == field and fragment in ei.value.reason
    assert "(in " not in str(ei.value)  # no file involved


def test_validate_scenario_rejects_non_scenario():
    with pytest.raises(ParameterError, match="^scenario: expected a flexsat.params.Scenario"):
        cfg.validate_scenario({"name": "S0"})


def test_scenario_from_dict_accepts_numpy():
    d = {"wheels": {"I_w": np.array([5.0, 5.0, 5.0]), "tau_max": np.float64(4.0)}, "controller": {"N_p": np.int64(8), "N_u": 8}}
    s = cfg.scenario_from_dict(d, "campaign")
    assert s.wheels.I_w.tolist() == [5.0, 5.0, 5.0] and s.controller.N_p == 8
    with pytest.raises(ConfigError, match=r"^campaign: expected a table"):
        cfg.scenario_from_dict([1, 2], "campaign")


@pytest.mark.parametrize(
    "body, field",
    [
        ("[baseline]\naccel_margin = 1.5\n", "baseline.accel_margin"),
        ("[baseline]\nN_p = 0\nN_u = 0\n", "baseline.N_p"),
        ("[baseline]\nN_u = 60\n", "baseline.N_u"),
        ("[controller]\nkind = \"baseline\"\n[baseline]\nt_s = 0.505\n", "baseline.t_s"),
        ("[baseline]\nphi_bl = -1.0\n", "baseline.phi_bl"),
    ],
)
def test_baseline_settings_rejected_with_field(body, field):
    from flexsat.config import loads_scenario
    from flexsat.params import ParameterError

    with pytest.raises(ParameterError) as exc:
        loads_scenario('base = "S0"\n' + body)
    assert field in str(exc.value)


@pytest.mark.parametrize(
    "body, field",
    [
        ("[sim]\nt_final = 20.005\n", "sim.t_final"),
        ("[sim]\nt_final = 20.0\ndt_log = 0.3\n", "sim.dt_log"),
        ("[sim]\ndt_log = 0.015\n", "sim.dt_log"),
    ],
)
def test_timing_that_would_drop_the_last_sample_is_rejected(body, field):
    """A run whose last logged sample falls short of t_final would be scored as truncated (review P1)."""
    from flexsat.config import loads_scenario
    from flexsat.params import ParameterError

    with pytest.raises(ParameterError) as exc:
        loads_scenario('base = "S0"\n' + body)
    assert exc.value.field == field


def test_non_utf8_scenario_file_names_the_file(tmp_path):
    from flexsat.config import load_scenario
    from flexsat.errors import ConfigError

    p = tmp_path / "bin.toml"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigError) as exc:
        load_scenario(p)
    assert "bin.toml" in str(exc.value) and "UTF-8" in str(exc.value)
