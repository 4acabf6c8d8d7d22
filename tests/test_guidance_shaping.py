"""Input shaping of planned slews: ZV/ZVD impulse trains and the residual modal energy they leave.

The open-loop check of the issue: each nominal mode driven by the planned body acceleration,
``eta_ddot + 2 zeta w eta_dot + w^2 eta = -delta_j . alpha(t)``, from rest; the modal energy left when the slew
ends must drop at least 10x with the shaper on the nominal modes and at least 3x with every modal frequency
20 % off in either direction (ZVD; the truth model disperses the frequencies the planner does not know).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flexsat.config import load_builtin
from flexsat.guidance import build_reference
from flexsat.guidance.shaping import convolve, modal_energy, modal_response, mode_shaper, zv, zvd


@pytest.mark.parametrize("fn", [zv, zvd])
@pytest.mark.parametrize("zeta", [0.0, 0.0086, 0.1])
def test_single_mode_shaper_cancels_its_mode(fn, zeta):
    w = 1.1038
    s = fn(w, zeta)
    assert s.amplitudes.sum() == pytest.approx(1.0, abs=1e-15) and np.all(s.amplitudes > 0)
    half_period = math.pi / (w * math.sqrt(1 - zeta**2))
    assert s.times[0] == 0.0 and s.duration == pytest.approx((1 if fn is zv else 2) * half_period)
    assert s.residual_ratio(w, zeta) <= 1e-14
    assert s.residual_ratio(1.2 * w, zeta) > 1e-3  # not a shaper for every frequency


def test_zvd_is_flatter_than_zv_at_a_frequency_error():
    w = 0.7681
    for r in (0.8, 1.2):
        assert zvd(w).residual_ratio(r * w) < zv(w).residual_ratio(r * w) < 1.0
        # undamped closed forms: |cos(pi r / 2)| for ZV, cos^2(pi r / 2) for ZVD
        assert zv(w).residual_ratio(r * w) == pytest.approx(abs(math.cos(math.pi * r / 2)), rel=1e-12)
        assert zvd(w).residual_ratio(r * w) == pytest.approx(math.cos(math.pi * r / 2) ** 2, rel=1e-12)


def test_multi_mode_shaper_is_the_convolution_and_cancels_every_mode():
    w, z = np.array([0.7681, 1.1038, 1.8733]), np.array([0.0056, 0.0086, 0.0128])
    s = mode_shaper("zvd", w, z)
    assert s.times.size == 27 and s.amplitudes.sum() == pytest.approx(1.0, abs=1e-14)
    assert s.duration == pytest.approx(sum(zvd(wi, zi).duration for wi, zi in zip(w, z)), rel=1e-14)
    for wi, zi in zip(w, z):
        assert s.residual_ratio(wi, zi) <= 1e-13
    c = convolve(zv(1.0), zv(1.0))  # coincident impulses are merged: [1, 2K, K^2] / (1 + K)^2 = ZVD
    np.testing.assert_allclose(c.amplitudes, zvd(1.0).amplitudes, rtol=1e-15)
    assert mode_shaper("none", w, z).times.tolist() == [0.0]


def _residual_energy(scn, shaper: str, freq_scale: float, profile: str = "jerk_limited") -> tuple[float, float]:
    """Total modal energy when the planned slew ends (modes with frequencies ``freq_scale`` times nominal)."""
    ref = dataclasses.replace(scn.reference, kind="slew", target=np.array([-20.0, 35.0, 60.0]), shaper=shaper,
                              profile=profile)
    plan = build_reference(scn.replace(reference=ref)).plan
    t = np.arange(0.0, plan.duration + 5e-3, 5e-3)
    _, _, alpha = plan.angle_profile(t)
    m = scn.spacecraft.modes
    w = m.omega_f * freq_scale
    eta, eta_dot = modal_response(t, alpha[:, None] * plan.axis[None, :], w, m.zeta, m.delta)
    return float(modal_energy(eta, eta_dot, w)[-1].sum()), plan.duration


def test_modal_response_matches_the_closed_form_of_a_step():
    """An undamped mode under a constant acceleration step a: eta = -(d.a) (1 - cos w t) / w^2."""
    t = np.linspace(0.0, 20.0, 2001)
    a = np.tile([0.01, -0.02, 0.005], (t.size, 1))
    d = np.array([[6.45637, 1.27814, 2.15629]])
    eta, eta_dot = modal_response(t, a, [0.7681], [0.0], d)
    f = float(d[0] @ a[0])
    np.testing.assert_allclose(eta[:, 0], -f * (1 - np.cos(0.7681 * t)) / 0.7681**2, atol=1e-9 * abs(f))
    np.testing.assert_allclose(eta_dot[:, 0], -f * np.sin(0.7681 * t) / 0.7681, atol=1e-9 * abs(f))


@pytest.mark.parametrize("profile", ["jerk_limited", "versine"])
def test_shaped_slew_leaves_ten_times_less_modal_energy_on_the_nominal_modes(profile):
    scn = load_builtin("S2")
    e0, d0 = _residual_energy(scn, "none", 1.0, profile)
    for shaper in ("zv", "zvd"):
        e1, d1 = _residual_energy(scn, shaper, 1.0, profile)
        assert e1 <= e0 / 10.0, (shaper, e0, e1)
        assert d1 > d0  # the shaper lengthens the slew by its own duration


@pytest.mark.parametrize("freq_scale", [0.8, 1.2])
def test_zvd_shaped_slew_stays_three_times_quieter_with_frequencies_20_percent_off(freq_scale):
    scn = load_builtin("S2")
    e0, _ = _residual_energy(scn, "none", freq_scale)
    e1, _ = _residual_energy(scn, "zvd", freq_scale)
    assert e1 <= e0 / 3.0, (e0, e1)


def test_shaping_keeps_the_angle_and_the_peaks_of_the_profile():
    scn = load_builtin("S2")
    out = {}
    for shaper in ("none", "zvd"):
        ref = dataclasses.replace(scn.reference, kind="slew", shaper=shaper, rate_limit=math.inf)
        plan = build_reference(scn.replace(reference=ref)).plan
        t = np.linspace(0.0, plan.duration, 20001)
        out[shaper] = (plan, plan.angle_profile(t))
    (p0, (th0, w0, a0)), (p1, (th1, w1, a1)) = out["none"], out["zvd"]
    assert th1[-1] == th0[-1] == p0.angle
    assert np.max(np.abs(a1)) <= np.max(np.abs(a0)) * (1 + 1e-12)
    assert np.max(w1) <= np.max(w0) * (1 + 1e-12)
    assert p1.duration == pytest.approx(p0.duration + p1.shaper.duration, rel=1e-14)
