"""A user's controller with a compiled update (flexsat.control.compiled, docs/controllers.md "A compiled
controller"): named from a scenario file, run inside the compiled periods with the numbers of its Python update,
and guarded as every user controller is (a non-finite command or an exception: a failed run naming the entry)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexsat.config import loads_scenario
from flexsat.sim import simulate

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"


@pytest.fixture
def examples_on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))


def _scn(entry, options="", t_final=2.0):
    text = (f'base = "S2"\nname = "user"\n[controller]\nkind = "python"\nentry = "{entry}"\n'
            + (f"[controller.options]\n{options}\n" if options else "") + f"[sim]\nt_final = {t_final}\n")
    return loads_scenario(text, source="user.toml")


def _same(a, b):
    assert (a.status, a.message, a.bad_signal, a.n_switches) == (b.status, b.message, b.bad_signal, b.n_switches)
    np.testing.assert_equal(a.t_stop, b.t_stop)
    for name, col in a.columns().items():
        np.testing.assert_array_equal(col, b.columns()[name], err_msg=name)


def test_the_compiled_pd_of_the_example_runs_inside_the_compiled_periods(examples_on_path):
    import own_compiled_controller as ex

    scn = _scn("own_compiled_controller:build", "omega_n = 0.1\nzeta = 0.9")
    ctl = ex.build(scn)
    calls = []
    update = ctl.update
    ctl.update = lambda t, meas: (calls.append(t), update(t, meas))[1]
    a = simulate(scn, controller=ctl)
    assert a.status == "ok" and len(calls) <= 3  # the first update and the last sample only
    b = simulate(scn, fused=False)  # built from the file, every update through the kernel's Python side
    _same(a, b)
    # the law itself: a PD on the attitude error brings it down over the run
    assert a.att_error_deg[-1] < a.att_error_deg[0]


@pytest.mark.parametrize("fused", [True, False])
def test_a_non_finite_command_of_a_kernel_is_a_failed_run_naming_the_entry(fused):
    scn = _scn("plugin_compiled_controllers:ReturnsNaN", "t_bad = 0.5", t_final=1.0)
    res = simulate(scn, fused=fused)
    assert res.status == "nonfinite" and res.partial
    assert res.message.startswith("the controller plugin_compiled_controllers:ReturnsNaN: update(t = 0.5 s) returned "
                                  "a non-finite wheel command (taucmd2 = nan)"), res.message
    assert res.bad_signal.startswith("taucmd2")
    np.testing.assert_allclose(res.t_stop, 0.51)


def test_the_compiled_and_the_python_side_of_a_failing_kernel_fail_alike():
    scn = _scn("plugin_compiled_controllers:ReturnsNaN", "t_bad = 0.5", t_final=1.0)
    _same(simulate(scn), simulate(scn, fused=False))


def test_an_exception_in_a_kernel_is_a_controller_error_naming_the_entry():
    scn = _scn("plugin_compiled_controllers:Raises", "t_bad = 0.5", t_final=1.0)
    res = simulate(scn)
    assert res.status == "controller_error"
    assert res.message.startswith("the controller plugin_compiled_controllers:Raises: its compiled update")
    assert "ValueError: no solution for this attitude" in res.message
    py = simulate(scn, fused=False)
    assert py.status == "controller_error" and "update(t = 0.5 s) raised ValueError" in py.message


def test_a_kernel_that_is_not_a_module_level_function_is_refused_by_name():
    scn = _scn("plugin_compiled_controllers:NotModuleLevel", t_final=0.5)
    res = simulate(scn)
    assert res.status == "controller_error"
    assert "compiled_update() a compiled update must be a module-level numba @njit function" in res.message


def test_the_generated_periods_are_named_by_the_kernel_source(tmp_path, monkeypatch):
    """Editing the kernel's module gives a new copy of the periods (a new file, new cache entries): never stale."""
    import importlib
    import sys

    from flexsat import fused

    monkeypatch.setenv("FLEXSAT_PERIODS_DIR", str(tmp_path / "gen"))
    monkeypatch.syspath_prepend(str(tmp_path))
    src = (EXAMPLES / "own_compiled_controller.py").read_text(encoding="utf-8")
    names = []
    for i, gain in enumerate(("4.0", "5.0")):
        mod = f"pd_copy_{i}"
        (tmp_path / f"{mod}.py").write_text(src.replace("K=4.0 *", f"K={gain} *"), encoding="utf-8")
        m = importlib.import_module(mod)
        monkeypatch.setitem(sys.modules, mod, m)
        fused.periods_for(m.pd_update)
        names.append(sorted(p.name for p in (tmp_path / "gen").glob(f"flexsat_periods_{mod}_*.py")))
    assert len(names[0]) == 1 and len(names[1]) == 1
    assert names[0][0].rsplit("_", 1)[1] != names[1][0].rsplit("_", 1)[1]  # another source: another stamp
    text = (tmp_path / "gen" / names[1][0]).read_text(encoding="utf-8")
    assert "from pd_copy_1 import pd_update as controller_update" in text


def test_untrusted_mode_refuses_a_compiled_entry_before_importing_it(monkeypatch):
    import sys

    from flexsat.config import validate_scenario
    from flexsat.params import ScenarioErrors

    scn = _scn("untrusted_compiled_kernel_module:build")  # (no such module: importing it would fail differently)
    monkeypatch.setenv("FLEXSAT_UNTRUSTED", "1")
    with pytest.raises(ScenarioErrors, match="controller.kind"):
        validate_scenario(scn)
    assert "untrusted_compiled_kernel_module" not in sys.modules
