"""The plant's feature sub-models (docs/model.md §2.11): a run compiles only the features it uses.

:class:`~flexsat.dynamics.model.PlantModel` holds the core and one slot per optional feature (DC motor, speed
limit, friction, disturbance, environment, imbalance), ``None`` when the run does not use it; the kernels pick each
feature's code from the slot's numba type, so an absent feature is not compiled. Checked here: the slots follow the
scenario; a cold compile of the RK4 step of the paper's S2 compiles none of the environment, friction or
imbalance kernels while S2_dump's compiles them (numba's compile events, in a fresh interpreter on an empty
cache); and where a present feature with zero strength is the identity (a zero constant torque, a zero Coulomb
friction with the DC motor, a speed limit never reached, a zero imbalance, a field with no dipole in it), the
pruned model gives the same bits as the model carrying that feature.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flexsat.config import load_builtin
from flexsat.dynamics import model as K
from flexsat.dynamics.plant import Plant


def _slots(name: str) -> dict:
    return {k: type(v).__name__ for k, v in Plant.from_scenario(load_builtin(name)).model.features().items()}


def test_the_feature_slots_follow_the_scenario():
    assert _slots("S2") == {"motor": "DCMotor", "disturbance": "Eq78Torque"}
    assert _slots("S0") == {"motor": "DCMotor"}
    assert _slots("S2_dump") == {"motor": "DCMotor", "speed_limit": "SpeedLimit", "friction": "Friction",
                                 "disturbance": "ConstantTorque", "environment": "EnvironmentModel"}
    assert _slots("S2_jitter") == {"speed_limit": "SpeedLimit", "disturbance": "Eq78Torque", "imbalance": "Imbalance"}
    m = Plant.from_scenario(load_builtin("S2_dump")).model
    assert type(m.environment.gravity).__name__ == "GravityGradient"
    assert type(m.environment.field).__name__ == "DipoleField"
    assert m.friction.stribeck is None
    assert (m.dc_motor, m.env_on, m.jit_on, m.stribeck, m.fr_kind, m.mag_kind, m.d_kind) == (
        True, True, False, False, 1, 1, 1)
    assert m.Omega_max == 5.0
    s2 = Plant.from_scenario(load_builtin("S2")).model
    assert (s2.env_on, s2.jit_on, s2.fr_kind, s2.mag_kind, s2.d_kind, s2.Omega_max) == (False, False, 0, 0, 2, np.inf)


_COMPILE_EVENTS = r"""
import json, sys
import numpy as np
from numba.core import event
from flexsat.config import load_builtin
from flexsat.dynamics import model as K
from flexsat.dynamics.plant import Plant

names = []

class _Rec(event.Listener):
    def on_start(self, ev):
        py = getattr(ev.data["dispatcher"], "py_func", None)
        if py is not None:
            names.append(f"{py.__module__}.{py.__qualname__}")

    def on_end(self, ev):
        pass

event.register("numba:compile", _Rec())
out = {}
for name in sys.argv[1:]:
    del names[:]
    p = Plant.from_scenario(load_builtin(name))
    x = p.initial_state(load_builtin(name).initial)
    p.advance(0.0, x, 0.01, 2, np.zeros(p.n_wheels))
    out[name] = sorted(set(names))
print(json.dumps(out))
"""

#: Kernels only an environment, a friction law, a speed limit or the imbalance call.
_FEATURE_KERNELS = ("flexsat.environment.", "flexsat.dynamics.model._env_node", "flexsat.dynamics.model._env_stage",
                    "flexsat.dynamics.model.orbit_and_field", "flexsat.dynamics.model._coulomb",
                    "flexsat.dynamics.model._stribeck", "flexsat.dynamics.model.jitter_torque")


def test_s2_compiles_no_environment_friction_or_imbalance_code(tmp_path):
    """A cold compile (empty ``NUMBA_CACHE_DIR``) of the RK4 step: S2's compiles none of the feature kernels,
    S2_dump's (environment, Coulomb friction) compiles them, then S2_jitter's adds the imbalance's."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    root = Path(__file__).resolve().parents[1]
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(root / "src"), env.get("PYTHONPATH", "")) if p)
    proc = subprocess.run([sys.executable, "-c", _COMPILE_EVENTS, "S2", "S2_dump", "S2_jitter"], env=env,
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    compiled = json.loads(proc.stdout.strip().splitlines()[-1])
    s2 = compiled["S2"]
    assert "flexsat.dynamics.model.rk4_advance" in s2
    assert [k for k in s2 if k.startswith(_FEATURE_KERNELS)] == []
    dump = compiled["S2_dump"]
    for k in ("flexsat.environment.orbit.orbit_rv", "flexsat.environment.field.dipole_field_N",
              "flexsat.environment.torques.gravity_gradient_torque", "flexsat.dynamics.model._env_node",
              "flexsat.dynamics.model._coulomb"):
        assert k in dump, k
    assert "flexsat.dynamics.model.jitter_torque" not in dump
    assert "flexsat.dynamics.model.jitter_torque" in compiled["S2_jitter"]
    assert "flexsat.dynamics.model._stribeck" not in compiled["S2_jitter"]


def test_s2_kernel_types_carry_no_feature_it_does_not_use():
    """The numba type of S2's model: ``none`` in the friction, speed-limit, environment and imbalance slots."""
    from numba import typeof

    ty = typeof(Plant.from_scenario(load_builtin("S2")).model)
    slots = dict(zip(ty.fields, ty.types))
    for k in ("speed_limit", "friction", "environment", "imbalance"):
        assert str(slots[k]) == "none", k
    assert "DCMotor" in str(slots["motor"]) and "Eq78Torque" in str(slots["disturbance"])
    dump = dict(zip(*(lambda t: (t.fields, t.types))(typeof(Plant.from_scenario(load_builtin("S2_dump")).model))))
    assert "EnvironmentModel" in str(dump["environment"]) and "Friction" in str(dump["friction"])


def _with_zero_features(scn):
    """``scn`` (S0: DC motors, no disturbance) with every feature present at a strength that changes nothing: a
    zero constant torque, a zero Coulomb friction, a speed limit never reached, a zero imbalance, a tilted
    dipole field with no dipole in it."""
    w = scn.wheels
    return replace(
        scn,
        disturbance=replace(scn.disturbance, kind="constant", constant=np.zeros(3)),
        wheels=replace(w, friction="coulomb", f_coulomb=0.0, Omega_max=1e300, imbalance="jitter_simple",
                       U_s=np.zeros(w.n_wheels), U_d=np.zeros(w.n_wheels)),
        environment=replace(scn.environment, magnetic_field="tilted_dipole", gravity_gradient=False,
                            residual_dipole=np.zeros(3)),
    )


def test_a_present_zero_feature_gives_the_bits_of_the_absent_one():
    """The documented identities of the feature boundaries hold bit for bit: the pruned S0 plant and the same
    plant with every feature present at zero strength give the same RK4 trajectory (common state entries) and
    derivative. Same arithmetic on the shared terms; each present feature adds an exact ``+ 0.0`` (or
    ``- 0.0``) to a torque."""
    base = load_builtin("S0")
    a, b = Plant.from_scenario(base), Plant.from_scenario(_with_zero_features(base))
    assert a.model.features().keys() == {"motor"}
    assert b.model.features().keys() == {"motor", "speed_limit", "friction", "disturbance", "environment",
                                         "imbalance"}
    xa = a.initial_state(base.initial)
    xa[3:6] = [0.02, -0.01, 0.015]
    xb = np.zeros(b.layout.size)
    n_common = a.layout.size
    xb[:n_common] = xa
    tau = np.array([0.05, -0.02, 0.01])
    ya, _ = a.step(0.0, xa, 0.01, 300, tau)
    yb, _ = b.step(0.0, xb, 0.01, 300, tau)
    np.testing.assert_array_equal(ya, yb[:n_common])
    np.testing.assert_array_equal(a.derivative(1.0, ya, tau), b.derivative(1.0, yb, tau)[:n_common])
    assert np.any(yb[n_common:] != 0.0)  # the wheel angles of the present imbalance did move
