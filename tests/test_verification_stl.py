"""The requirement language's robustness semantics (flexsat.verification.stl) against an independent monitor.

Reference: rtamt (Nickovic & Yamaguchi, "RTAMT: online robustness monitors from STL", ATVA 2020), its discrete-time
offline monitor, on random traces with integer sample times (rtamt's bounds count samples there), evaluated at the
first sample with every window inside the trace (rtamt and flexsat then define the same quantity). Hand-worked
traces check the critical time, the Boolean semantics at a threshold and the windows' edges without rtamt.
Agreement at 1e-12: both compute the same min/max of the same differences, so only the order of subtraction
could differ.
"""

import math

import numpy as np
import pytest

from flexsat.verification import stl

# 24 specifications: atoms, Boolean connectives, nested and interval operators, implication, equality
SPECS = [
    "x <= 0.5",
    "x >= -0.2",
    "x == 0.3",
    "not (x < 0.1)",
    "x <= 1 and y >= -1",
    "x > 0.7 or y < -0.4",
    "(x >= 0) implies (y >= 0)",
    "always[0, 10] (x <= 1.5)",
    "always[3, 7] (y > -1.2)",
    "eventually[0, 5] (x >= 0.8)",
    "eventually[2, 9] (y <= -0.9)",
    "always[0, 10] (eventually[0, 3] (y > 0.2))",
    "eventually[0, 12] (always[0, 5] (x <= 1.8))",
    "always[0, 6] ((x >= 0) implies eventually[0, 2] (y >= 0))",
    "not (always[1, 4] (x < 0.3)) and eventually[0, 6] (y <= -0.5)",
    "always[0, 8] (x <= 1 or y <= 1)",
    "eventually[1, 3] (x >= 0.2 and y >= 0.2)",
    "always[0, 4] (not (x > 1.2))",
    "always[2, 2] (x <= 0.4)",
    "eventually[0, 0] (y >= 0.1)",
    "always[0, 5] (eventually[1, 4] (always[0, 2] (x <= 2)))",
    "eventually[0, 10] (x >= 1) implies always[0, 10] (y >= -2)",
    "always[0, 15] (x <= 2)",
    "not (eventually[0, 7] (x >= 1.1 or y <= -1.6))",
]


def _trace(seed, n=40):
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=float)
    sig = {"x": rng.normal(size=n), "y": rng.normal(size=n)}
    return t, sig


def _ours(text, t, sig, metrics=None, events=None):
    tr = stl.Trace(t, lambda name, arg: sig[name], metrics or {}, {}, events or {})
    return stl.evaluate(stl.parse(text), tr)


def test_the_specification_bank_has_at_least_twenty_distinct_formulas():
    assert len(set(SPECS)) >= 20


@pytest.mark.parametrize("spec", SPECS)
def test_robustness_equals_rtamt_on_random_traces(spec):
    rtamt = pytest.importorskip("rtamt")
    for seed in range(3):
        t, sig = _trace(seed)
        m = rtamt.StlDiscreteTimeSpecification()
        m.declare_var("x", "float")
        m.declare_var("y", "float")
        m.spec = spec
        m.parse()
        ref = m.evaluate({"time": list(t), "x": list(sig["x"]), "y": list(sig["y"])})[0][1]
        rho, sat, _ = _ours(spec, t, sig)
        assert rho == pytest.approx(ref, abs=1e-12), (spec, seed)


@pytest.mark.parametrize("spec", SPECS)
def test_the_sign_of_the_margin_agrees_with_the_boolean_semantics(spec):
    for seed in range(5):
        t, sig = _trace(seed + 10)
        rho, sat, crit = _ours(spec, t, sig)
        if rho > 0:
            assert sat, (spec, seed)
        elif rho < 0:
            assert not sat, (spec, seed)
        assert math.isnan(crit) or crit in t


def test_hand_worked_trace_margin_and_critical_time():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    e = np.array([5.0, 2.0, 0.30, 0.08, 0.12, 0.05])
    sig = {"e": e}
    # from 2 s on, e <= 0.1: the worst sample is t = 2 (0.30): margin -0.2 at 2 s
    rho, sat, crit = _ours("always[2, 5] (e <= 0.1)", t, sig)
    assert (rho, sat, crit) == (pytest.approx(-0.2), False, 2.0)
    # from 3 s on: worst is 0.12 at t = 4
    assert _ours("always[3, 5] (e <= 0.1)", t, sig) == (pytest.approx(-0.02), False, 4.0)
    # eventually within [0, 5] below 0.1: best is 0.05 at t = 5
    assert _ours("eventually[0, 5] (e <= 0.1)", t, sig) == (pytest.approx(0.05), True, 5.0)
    # events: "end" is 5 s
    assert _ours("always[3, end] (e <= 0.2)", t, sig, events={"end": 5.0}) == (pytest.approx(0.08), True, 4.0)
    assert _ours("always[end - 1, end] (e <= 0.2)", t, sig, events={"end": 5.0})[2] == 4.0


def test_a_value_exactly_on_its_threshold_is_met_with_margin_zero():
    t = np.arange(3.0)
    rho, sat, crit = _ours("settle_time <= 60", t, {}, metrics={"settle_time": 60.0})
    assert rho == 0.0 and sat
    rho, sat, _ = _ours("settle_time < 60", t, {}, metrics={"settle_time": 60.0})
    assert rho == 0.0 and not sat
    rho, sat, _ = _ours("x == 0", t, {"x": np.zeros(3)})
    assert rho == 0.0 and sat


def test_a_nan_sample_satisfies_no_comparison_and_is_the_worst_margin():
    t = np.arange(4.0)
    x = np.array([0.0, np.nan, 0.0, 0.0])
    rho, sat, crit = _ours("always[0, 3] (x <= 1)", t, {"x": x})
    assert not sat and crit == 1.0


def test_a_window_past_the_end_is_cut_and_an_empty_one_gives_the_identity():
    t = np.arange(5.0)
    x = np.array([0.0, 0.0, 0.0, 0.0, 3.0])
    assert _ours("always[2, 100] (x <= 1)", t, {"x": x})[:2] == (pytest.approx(-2.0), False)
    rho, sat, crit = _ours("always[10, 20] (x <= 1)", t, {"x": x})
    assert rho == math.inf and sat and math.isnan(crit)
    rho, sat, _ = _ours("eventually[10, 20] (x <= 1)", t, {"x": x})
    assert rho == -math.inf and not sat


def test_window_bounds_allow_for_grid_rounding():
    t = np.arange(0, 101) * 0.1  # 6.000000000000001 and the like
    x = np.where(t < 5.95, 1.0, 0.0)
    assert _ours("always[6, 10] (x <= 0)", t, {"x": x})[1]


def test_sliding_windows_match_a_direct_loop():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.05, 0.3, 200))
    x = rng.normal(size=200)
    v = stl.evaluate_all(stl.parse("always[0.4, 2.2] (x <= 0.5)"), stl.Trace(t, lambda n, a: x, {}, {}, {}))
    for k in range(0, 200, 7):
        w = (t >= t[k] + 0.4 - stl.TIME_TOL) & (t <= t[k] + 2.2 + stl.TIME_TOL)
        if w.any():
            assert v.rho[k] == np.min(0.5 - x[w])
            assert v.crit[k] == t[w][np.argmin(0.5 - x[w])]


@pytest.mark.parametrize("bad, where", [
    ("always[0, 10 (x <= 1)", "']'"),
    ("x <=", "a number"),
    ("always (x)", "comparison"),
    ("x <= 1 y", "unexpected"),
    ("x ~ 1", "unexpected character"),
    ("", "empty"),
])
def test_malformed_formulas_are_one_line_errors(bad, where):
    with pytest.raises(stl.STLSyntaxError) as e:
        stl.parse(bad)
    assert where in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("spec", SPECS)
def test_the_canonical_text_parses_back_to_the_same_tree(spec):
    f = stl.parse(spec)
    assert stl.parse(str(f)) == f
