"""The [reference] section in scenario files: defaults, round trips, attitude kinds and clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from flexsat import config as cfg
from flexsat.guidance import build_reference
from flexsat.params import ScenarioErrors


def test_paper_scenarios_regulate_by_default():
    for name in ("S0", "S1", "S2", "S3a", "S3b", "S4"):
        scn = cfg.load_builtin(name)
        assert scn.reference.kind == "regulate" and build_reference(scn).kind == "regulate"


@pytest.mark.parametrize("name", ["S2_shaped", "S2_planned", "slew_sequence", "nadir_orbit"])
def test_guidance_scenarios_round_trip(name):
    scn = cfg.load_builtin(name)
    assert cfg.scenario_diff(cfg.loads_scenario(cfg.dumps_scenario(scn, comments=True)), scn) == []


def test_a_quaternion_reference_inherits_the_identity_for_unset_targets():
    scn = cfg.loads_scenario('[reference]\nkind = "inertial"\nattitude_kind = "quaternion"\n'
                             "target = [0.0, 1.0, 0.0, 0.0]\n")
    np.testing.assert_array_equal(scn.reference.targets, [[1.0, 0.0, 0.0, 0.0]])
    back = cfg.loads_scenario('base = "S0"\n[reference]\nkind = "inertial"\nattitude_kind = "quaternion"\n'
                              'target = [0.0, 1.0, 0.0, 0.0]\n')
    assert back.reference.target.shape == (4,)


def test_a_target_of_the_wrong_length_names_the_attitude_kind():
    with pytest.raises(ScenarioErrors) as ei:
        cfg.loads_scenario('[reference]\nattitude_kind = "mrp"\ntarget = [0.1, 0.2, 0.3, 0.4]\n', source="t.toml")
    assert str(ei.value) == ("reference.target: expected shape (3,) for reference.attitude_kind 'mrp', got (4,) "
                             "(in t.toml)")


def test_unknown_reference_key_suggests_the_right_one():
    with pytest.raises(cfg.ConfigErrors, match="reference.shaper_mode: unknown key \\(did you mean 'shaper_modes'"):
        cfg.loads_scenario("[reference]\nshaper_mode = 1\n", source="t.toml")


def test_reference_enums_and_ranges_are_checked():
    with pytest.raises(ScenarioErrors) as ei:
        cfg.loads_scenario('[reference]\nkind = "orbit"\nauthority_margin = 1.5\nramp_fraction = 0.0\n',
                           source="t.toml")
    fields = [e.field for e in ei.value.errors]
    assert fields == ["reference.kind", "reference.ramp_fraction", "reference.authority_margin"]
