"""Tracking metrics on arrays with known answers (docs/guidance.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexsat import attitude as att
from flexsat.metrics import tracking_metrics

TARGET = att.euler321_to_mrp(*np.deg2rad([20.0, -10.0, 35.0]))


def _case(decay=5.0, a0_deg=2.0, lam=0.05, w=0.7681, T=100.0):
    t = np.linspace(0.0, T, 10001)
    a = np.deg2rad(a0_deg) * np.exp(-t / decay)  # error about body x, so phi alone is off
    sigma_BN = np.array([att.mrp_add(TARGET, np.array([math.tan(ai / 4.0), 0.0, 0.0])) for ai in a])
    sigma_RN = np.tile(TARGET, (t.size, 1))
    eta = (0.05 * np.exp(-lam * t) * np.cos(w * t))[:, None]
    eta_dot = (0.05 * np.exp(-lam * t) * (-lam * np.cos(w * t) - w * np.sin(w * t)))[:, None]
    tau = np.column_stack([np.sin(t), -2.5 * np.exp(-t), np.zeros_like(t)])
    return t, a, sigma_BN, sigma_RN, eta, eta_dot, tau


def test_tracking_metrics_of_a_decaying_error():
    t, a, sigma_BN, sigma_RN, eta, eta_dot, tau = _case()
    m = tracking_metrics(t, sigma_BN, sigma_RN, eta, eta_dot, tau, omega_f=[0.7681], t_slew_start=0.0,
                         t_slew_end=10.0, lower_bound=7.0)
    dt = t[1] - t[0]
    assert m.settle_phi == pytest.approx(5.0 * math.log(20.0), abs=dt)  # 2 exp(-t/5) = 0.1 deg
    assert m.settle_theta == m.settle_psi == 0.0
    assert m.settle_time == m.settle_phi
    assert m.peak_error_slew_deg == pytest.approx(2.0, rel=1e-9)
    assert m.final_error_deg == pytest.approx(math.degrees(a[-1]), rel=1e-6)
    assert m.peak_torque == pytest.approx(2.5)
    E10 = 0.5 * (eta_dot[1000, 0] ** 2 + 0.7681**2 * eta[1000, 0] ** 2)
    assert m.modal_energy_end == pytest.approx(E10, rel=1e-12)
    # sqrt(E) ~ exp(-lam t): below 2 % of its peak after about ln(50) / lam, within a period of ripple
    assert abs(m.vib_settle - math.log(50.0) / 0.05) < 2 * math.pi / 0.7681
    assert m.vib_settle_after_slew == pytest.approx(m.vib_settle - 10.0)
    assert m.lower_bound == 7.0 and m.as_dict()["t_slew_end"] == 10.0


def test_an_error_still_outside_the_band_never_settles():
    t, _, sigma_BN, sigma_RN, eta, eta_dot, tau = _case(decay=1e9)
    m = tracking_metrics(t, sigma_BN, sigma_RN, eta, eta_dot, tau, omega_f=[0.7681])
    assert math.isinf(m.settle_phi) and math.isinf(m.settle_time)
    assert m.final_error_deg == pytest.approx(2.0, rel=1e-6)


def test_settling_is_measured_against_the_final_target_not_the_moving_reference():
    """A body that follows a moving reference exactly has zero tracking error but settles only when the
    reference stops."""
    t = np.linspace(0.0, 50.0, 5001)
    ang = np.deg2rad(30.0) * np.clip(t / 20.0, 0.0, 1.0)
    sigma = np.column_stack([np.tan(ang / 4.0), np.zeros_like(t), np.zeros_like(t)])
    z = np.zeros((t.size, 1))
    m = tracking_metrics(t, sigma, sigma, z, z, np.zeros((t.size, 3)), omega_f=[1.0], t_slew_end=20.0)
    assert m.peak_error_slew_deg == 0.0 and m.final_error_deg == 0.0
    assert m.settle_phi == pytest.approx(20.0 * (1 - 0.1 / 30.0), abs=2 * (t[1] - t[0]))
