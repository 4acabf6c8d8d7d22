"""``flexsat config dump``: the output of every shipped scenario loads back to the same scenario, every numeric
field carries its unit as a comment, and the comments of the scenario's own file (and its base chain) are kept.

Also the standard wheel layouts (``wheels.layout``): the computed axes, their round trip through the dump and the
loader's checks.
"""

from __future__ import annotations

import math
import re
import tomllib
from importlib import resources

import numpy as np
import pytest

from flexsat import config as cfg
from flexsat.cli import main
from flexsat.control.allocation import pyramid_axes
from flexsat.params import AXIS_NORM_TOL, PYRAMID_ISOTROPIC_DEG, ScenarioErrors, wheel_layout_axes

TIGHT = 1e-15  # rounding of one cos/sin pair


def _dump_cli(capsys, *argv) -> str:
    assert main(["config", "dump", *argv]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    return out


def _key_comments(text: str) -> dict[str, str]:
    """``{dotted.key: the comment block right above it}`` of a dump."""
    lines = text.splitlines()
    out, section = {}, ""
    for i, ln in enumerate(lines):
        if ln.startswith("["):
            section = ln.strip("[]") + "."
        elif " = " in ln and not ln.startswith(("#", " ")):
            j = i
            while j > 0 and lines[j - 1].startswith("#"):
                j -= 1
            out[section + ln.split(" = ")[0]] = " ".join(c.lstrip("# ") for c in lines[j:i])
    return out


@pytest.mark.parametrize("name", cfg.builtin_names())
def test_dump_of_every_shipped_scenario_loads_back_with_a_unit_on_every_number(capsys, name):
    text = _dump_cli(capsys, name)
    scn = cfg.load_builtin(name)
    back = cfg.loads_scenario(text, source=f"dump-{name}.toml")
    assert cfg.scenario_diff(back, scn) == []
    comments = _key_comments(text)
    assert set(comments) == set(cfg._LEAVES)  # every field is written, each with a comment
    for path, leaf in cfg._LEAVES.items():
        if leaf.kind in ("float", "int", "array"):
            unit = "dimensionless" if leaf.spec.unit == "-" else leaf.spec.unit
            assert comments[path].startswith(unit + ";") or comments[path].startswith(unit + "."), path


@pytest.mark.parametrize("name", cfg.builtin_names())
def test_dump_keeps_the_comments_of_the_shipped_file_and_its_base(capsys, name):
    text = _dump_cli(capsys, name)
    comments = _key_comments(text)
    chain, n = [], name
    while True:  # the scenario's file and its bases, nearest first
        d = tomllib.loads((resources.files("flexsat") / "scenarios" / f"{n}.toml").read_text(encoding="utf-8"))
        chain.append((n, d))
        if "base" not in d:
            break
        n = d["base"]
    expected = {}
    for n, d in reversed(chain):
        src = (resources.files("flexsat") / "scenarios" / f"{n}.toml").read_text(encoding="utf-8")
        inline, section = {}, ""
        for ln in src.splitlines():  # one-line `key = value  # comment` in a table (no '#' in these values)
            if re.match(r"\[[\w.]+\]$", ln):
                section = ln.strip("[]") + "."
            elif section and re.match(r"\w+ *=[^#]*#", ln):
                inline[section + ln.split("=")[0].strip()] = ln.split("#", 1)[1].strip()
        for path in cfg._leaf_paths({k: v for k, v in d.items() if k != "base"}):
            expected.pop(path, None)
            if path in inline:
                expected[path] = (f"{n}.toml:", inline[path])
    assert expected, f"{name}: the shipped file comments none of its keys"
    for path, (source, note) in expected.items():  # a block comment above the key may come first in the note
        assert source in comments[path] and note in comments[path].split(source, 1)[1], (path, comments[path])


def test_inline_and_block_comments_of_a_user_file_are_notes(tmp_path):
    base = tmp_path / "base.toml"
    base.write_text('base = "S2"\n[faults]\n# lost 60 % on wheel 3\neffectiveness = [1.0, 1.0, 0.4]\n'
                    '[disturbance]\namplitude = 0.05  # N m, measured "#3"\n', encoding="utf-8")
    child = tmp_path / "child.toml"
    child.write_text('base = "base.toml"\nname = "c"\n[disturbance]\namplitude = 0.02\n'
                     '[spacecraft]\nJ_s = [  # from the CAD model\n  [350.0, 3.0, 4.0],  # row 1, no note\n'
                     '  [3.0, 270.0, 10.0],\n  [4.0, 10.0, 190.0],\n]\n[piezo]\nk_p = 1e-3\n', encoding="utf-8")
    notes = cfg.scenario_notes(str(child))
    assert notes["faults.effectiveness"] == "base.toml: lost 60 % on wheel 3"
    assert "disturbance.amplitude" not in notes  # the child sets it again, without a comment
    assert notes["disturbance.kind"] == "S2.toml: paper Eq. 78 [P form]"
    assert "piezo.k_p" not in notes  # the key after a multi-line value is read again
    assert notes["spacecraft.J_s"] == "child.toml: from the CAD model"  # on the line that opens the array
    text = cfg.dumps_scenario(cfg.load_scenario(child), comments=True, notes=notes)
    assert cfg.scenario_diff(cfg.loads_scenario(text), cfg.load_scenario(child)) == []


# ---------------------------------------------------------------------------- wheel layouts


@pytest.mark.parametrize("layout, n", [("orthogonal", 3), ("orthogonal_skew", 4), ("pyramid", 4)])
def test_layout_axes_are_unit_and_span(layout, n):
    G = wheel_layout_axes(layout, 30.0)
    assert G.shape == (3, n)
    np.testing.assert_allclose(np.linalg.norm(G, axis=0), 1.0, rtol=0, atol=TIGHT)
    assert np.linalg.svd(G, compute_uv=False)[-1] > 0.5


def test_isotropic_pyramid_and_skew_geometry():
    G = wheel_layout_axes("pyramid", PYRAMID_ISOTROPIC_DEG)
    np.testing.assert_allclose(G @ G.T, 4.0 / 3.0 * np.eye(3), rtol=0, atol=1e-15)
    for i in range(4):  # azimuths 0, 90, 180, 270 deg about z, cant 30 deg from z
        g = wheel_layout_axes("pyramid", 30.0)[:, i]
        assert math.degrees(math.acos(g[2])) == pytest.approx(30.0, abs=1e-12)
        assert math.degrees(math.atan2(g[1], g[0])) % 360.0 == pytest.approx(90.0 * i, abs=1e-12)
    skew = wheel_layout_axes("orthogonal_skew")[:, 3]
    np.testing.assert_allclose(np.degrees(np.arccos(skew)), math.degrees(math.acos(1 / math.sqrt(3))), atol=1e-12)
    # the one pyramid convention: the allocation module's helper gives the same axes
    np.testing.assert_allclose(wheel_layout_axes("pyramid", 40.0), pyramid_axes(40.0), rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="custom"):
        wheel_layout_axes("custom")


def test_pyramid_file_computes_axes_and_its_dump_round_trips(capsys, tmp_path):
    f = tmp_path / "pyr.toml"
    f.write_text('base = "S2"\nname = "pyr"\n[wheels]\nlayout = "pyramid"  # the flight layout\npyramid_angle = 40.0\n'
                 'I_w = [0.1, 0.1, 0.1, 0.1]\n[faults]\neffectiveness = [1.0, 0.5, 1.0, 1.0]\n'
                 'bias = [0.0, 0.0, 0.0, 0.0]\n', encoding="utf-8")
    scn = cfg.load_scenario(f)
    assert scn.wheels.n_wheels == 4
    np.testing.assert_array_equal(scn.wheels.axes, wheel_layout_axes("pyramid", 40.0))
    text = _dump_cli(capsys, str(f))
    assert "# pyr.toml: the flight layout" in text
    assert cfg.scenario_diff(cfg.loads_scenario(text), scn) == []


def test_a_layout_inherited_from_a_base_is_recomputed(tmp_path):
    (tmp_path / "a.toml").write_text('[wheels]\nlayout = "orthogonal_skew"\nI_w = [1.0, 1.0, 1.0, 1.0]\n',
                                     encoding="utf-8")
    (tmp_path / "b.toml").write_text('base = "a.toml"\n[wheels]\nlayout = "pyramid"\n', encoding="utf-8")
    b = cfg.load_scenario(tmp_path / "b.toml")
    np.testing.assert_array_equal(b.wheels.axes, wheel_layout_axes("pyramid"))
    (tmp_path / "c.toml").write_text('base = "a.toml"\n[wheels]\nlayout = "custom"\n', encoding="utf-8")
    c = cfg.load_scenario(tmp_path / "c.toml")  # custom keeps the (inherited) axes as they are
    np.testing.assert_array_equal(c.wheels.axes, wheel_layout_axes("orthogonal_skew"))


def test_axes_that_match_the_layout_are_accepted_others_are_not():
    good = wheel_layout_axes("pyramid", 20.0) + 0.5 * AXIS_NORM_TOL
    scn = cfg.loads_scenario(f'[wheels]\nlayout = "pyramid"\npyramid_angle = 20.0\naxes = {good.tolist()}\n'
                             "I_w = [1.0, 1.0, 1.0, 1.0]\n")
    assert scn.wheels.n_wheels == 4
    with pytest.raises(ScenarioErrors) as ei:
        cfg.loads_scenario('[wheels]\nlayout = "orthogonal_skew"\naxes = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]\n')
    assert [e.field for e in ei.value.errors] == ["wheels.axes"]
    assert "omit wheels.axes" in str(ei.value)


def test_bad_layout_values_are_one_line_cli_errors(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text('[wheels]\nlayout = "pyramidal"\npyramid_angle = 90.0\n', encoding="utf-8")
    assert main(["config", "check", str(f)]) == 2
    _, err = capsys.readouterr()
    lines = err.splitlines()
    assert any("wheels.layout" in ln and "pyramid" in ln for ln in lines)
    assert any("wheels.pyramid_angle" in ln and "(0, 90)" in ln for ln in lines)
    assert all(ln.startswith("flexsat: error: ") for ln in lines)
