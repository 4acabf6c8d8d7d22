"""docs/spacecraft.md stays true: its FEM script gives the modal data of its scenario file, the file loads, and the
page's failure example is refused with the message the page quotes."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from flexsat import config as cfg
from flexsat.params import ScenarioErrors, wheel_layout_axes

PAGE = Path(__file__).resolve().parents[1] / "docs" / "spacecraft.md"


def _block(lang: str) -> str:
    blocks = re.findall(rf"```{lang}\n(.*?)```", PAGE.read_text(encoding="utf-8"), flags=re.S)
    assert len(blocks) == 1, f"expected one {lang} block in {PAGE.name}"
    return blocks[0]


def test_the_fem_script_gives_the_modal_data_of_the_scenario():
    ns: dict = {}
    exec(compile(_block("python"), str(PAGE), "exec"), ns)  # noqa: S102 - the page's own example
    scn = cfg.loads_scenario(_block("toml"), source="boom_sat.toml")
    np.testing.assert_allclose(scn.spacecraft.modes.omega_f, ns["omega_f"], rtol=0, atol=5e-7)
    # a mode shape's sign is arbitrary: compare each row up to its sign
    for row_file, row_fem in zip(scn.spacecraft.modes.delta, ns["delta"]):
        sign = np.sign(row_fem @ row_file)
        np.testing.assert_allclose(row_file, sign * row_fem, rtol=0, atol=5e-7)
    assert ns["effective"].sum() == pytest.approx(100.0, rel=1e-12)  # the boom's whole m y^2


def test_the_scenario_loads_with_a_computed_pyramid_and_the_quoted_inertia():
    scn = cfg.loads_scenario(_block("toml"), source="boom_sat.toml")
    np.testing.assert_array_equal(scn.wheels.axes, wheel_layout_axes("pyramid"))
    assert scn.spacecraft.modes.n_modes == 2 and scn.wheels.n_wheels == 4
    G, Iw, d = scn.wheels.axes, scn.wheels.I_w, scn.spacecraft.modes.delta
    M = scn.spacecraft.J_s - G @ np.diag(Iw) @ G.T - d.T @ d
    assert M[2, 2] == pytest.approx(199.93, abs=5e-3)


def test_the_page_failure_example_is_refused_as_quoted():
    text = _block("toml").replace("[0.0, 0.0, 300.0],", "[0.0, 0.0, 90.0],")
    with pytest.raises(ScenarioErrors) as ei:
        cfg.loads_scenario(text, source="boom_sat.toml")
    quoted = re.search(r"refused\s+with `([^`]+) \.\.\.`", PAGE.read_text(encoding="utf-8")).group(1)
    assert any(str(e).startswith(quoted) for e in ei.value.errors), str(ei.value)
