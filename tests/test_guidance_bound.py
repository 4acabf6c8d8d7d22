"""The true lower bound on a rest-to-rest slew's time, against planned slews and the old per-axis figure.

``T >= 2 sqrt(Theta J_min / u_max)`` holds for any path of a rigid body whose torque norm is at most ``u_max``
(docs/guidance.md). A planned slew inside the same box can never beat it; the old per-axis "time-optimal bound"
(now :func:`flexsat.metrics.per_axis_reference_time`) is beaten by S1's theta settling at 0.74x it, which a
bound must never allow: the true bound is below that settling.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexsat import attitude as att
from flexsat.config import load_builtin
from flexsat.guidance.slew import max_torque_norm, plan_slew, slew_time_lower_bound
from flexsat.metrics import per_axis_reference_time, slew_lower_bound


def _random_rotation(rng, max_angle):
    e = rng.normal(size=3)
    e /= np.linalg.norm(e)
    return e * math.tan(rng.uniform(0.01, max_angle) / 4.0)


def test_no_planned_slew_beats_the_lower_bound():
    rng = np.random.default_rng(11)
    for _ in range(200):
        A = rng.normal(size=(3, 3))
        J = A @ A.T + np.diag(rng.uniform(50.0, 400.0, 3))
        G = rng.normal(size=(3, 4))
        G /= np.linalg.norm(G, axis=0)
        s0, sf = _random_rotation(rng, math.pi), _random_rotation(rng, math.pi)
        for margin, f in ((1.0, 0.01), (0.25, 0.25)):
            plan = plan_slew(s0, sf, J=J, G=G, tau_max=5.0, authority_margin=margin, ramp_fraction=f)
            assert plan.duration >= plan.lower_bound * (1 - 1e-12)
            assert plan.lower_bound == pytest.approx(
                slew_time_lower_bound(plan.angle, J, max_torque_norm(G, 5.0)), rel=1e-14)


def test_max_torque_norm_of_the_box():
    assert max_torque_norm(np.eye(3), 5.0) == pytest.approx(5.0 * math.sqrt(3.0), rel=1e-15)
    assert max_torque_norm(np.eye(3), 5.0, [0.6, 0.5, 0.4]) == pytest.approx(math.sqrt(3**2 + 2.5**2 + 2**2), rel=1e-15)
    rng = np.random.default_rng(2)
    G = rng.normal(size=(3, 5))
    G /= np.linalg.norm(G, axis=0)
    taus = rng.uniform(-1.0, 1.0, size=(20000, 5)) * 2.0
    assert np.max(np.linalg.norm(taus @ G.T, axis=1)) <= max_torque_norm(G, 2.0) * (1 + 1e-12)


def test_bang_bang_about_a_principal_axis_meets_the_bound_exactly():
    """The bound is tight for a single-axis slew about the smallest principal axis with the torque along it."""
    J = np.diag([100.0, 200.0, 300.0])
    theta = 1.2
    T_bb = 2.0 * math.sqrt(theta * 100.0 / 5.0)
    assert slew_time_lower_bound(theta, J, 5.0) == pytest.approx(T_bb, rel=1e-14)


def test_s2_bound_is_below_the_solved_minimum_time():
    """S2 (truth 1.3 J, faulted box 3/2.5/2 N m, eq78 disturbance): the true bound is below the 17.8 s minimum
    time solved numerically for the rigid body (docs/guidance.md)."""
    scn = load_builtin("S2")
    b = slew_lower_bound(scn)
    assert 0.0 < b < 17.8
    ang = float(att.mrp_principal_angle(scn.initial.sigma_BN))
    J_min = float(np.linalg.eigvalsh(scn.truth_spacecraft().J_s)[0])
    d_max = 0.1 * math.sqrt(5.0 + 2.0 * math.sqrt(2.0))  # eq78 at A_d = 0.1
    u = max_torque_norm(scn.wheels.axes, scn.wheels.tau_max, scn.faults.effectiveness) + d_max
    assert b == pytest.approx(2.0 * math.sqrt(ang * J_min / u), rel=1e-14)


def test_per_axis_reference_time_is_no_bound_but_the_true_bound_is():
    """S1 in the reproduction (docs/reproducing.md, table 2 physical checks): theta's 2 % settling 7.3 s is 0.74x
    its per-axis reference time, so that time is no bound; every axis inside 0.1 deg took 22.0 s (phi), above the
    true bound of the whole slew. (A single Euler angle may settle before the whole attitude: the bound is on the
    time the attitude as a whole reaches its target.)"""
    scn = load_builtin("S1")
    per_axis = per_axis_reference_time(scn)
    assert 7.3 / per_axis["t_min_theta"] == pytest.approx(0.74, abs=0.005)
    bound = slew_lower_bound(scn)
    assert bound < 22.0
    assert bound < per_axis["t_min_eigen"]  # the eigen-axis time with the per-axis box is a path, not a bound
