"""Tracking figures (flexsat.report.tracking_figures) on synthetic results: (fig, axes), units, legends, no show."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexsat.config import load_builtin
from flexsat.guidance import build_reference
from flexsat.report import figures as F
from flexsat.report import tracking_figures as TF
from flexsat.sim import SimResult


def _tracking_result(name="S2_shaped", T_end=60.0, dt=0.1):
    """A synthetic run that follows the planned slew with a small lag (fields a tracking run logs)."""
    scn = load_builtin(name)
    ref = build_reference(scn)
    t = np.arange(0.0, T_end + 1e-9, dt)
    n = t.size
    s_ref = ref.sample(t).sigma_RN
    s_body = ref.sample(np.maximum(t - 0.3, 0.0)).sigma_RN
    z3 = np.zeros((n, 3))
    eta = 0.01 * (np.sin(t) * np.exp(-t / 20.0))[:, None] * np.array([1.0, 0.5, 0.2])
    res = SimResult(
        scenario=scn, t=t, sigma_BN=s_body, omega_BN_B=z3, eta=eta, eta_dot=np.gradient(eta, dt, axis=0),
        h_w=z3, Omega=z3, i_a=np.zeros((n, 0)), voltage=np.zeros((n, 0)), tau_cmd=z3, tau_w=z3, u_c=z3, u_c_raw=z3,
        u_delivered=z3, u_p=z3, v=z3, v_eff=z3, xi_hat=z3, d=z3, H_N=z3, ledger_N=z3, H_norm=np.zeros(n),
        E_kin=np.zeros(n), E_pot=np.zeros(n), E_mag=np.zeros(n), P_elec=np.zeros(n), euler_deg=z3,
        att_error_deg=np.zeros(n), mpc={})
    res.sigma_RN = s_ref  # the logged reference (a SimResult field once the closed loop tracks)
    return res


@pytest.fixture(scope="module")
def res():
    return _tracking_result()


def _labels(fig):
    return [t.get_text() for leg in fig.legends for t in leg.get_texts()]


def test_reference_vs_actual(res):
    fig, axes = TF.plot_reference_vs_actual(res, label="S2_shaped")
    assert axes.shape == (3, 1)
    assert all("(deg)" in a.get_ylabel() for a in axes[:, 0])
    labels = _labels(fig)
    assert "actual — S2_shaped" in labels and "reference — S2_shaped" in labels
    assert any(lab.startswith("end of the planned slew") for lab in labels)


def test_pointing_error_and_modal_energy(res):
    fig, axes = TF.plot_pointing_error(res)
    assert axes.shape == (2, 1) and axes[0, 0].get_yscale() == "log"
    assert "0.1° band" in _labels(fig)
    fig, axes = F.compare(TF.plot_modal_energy, [("shaped", res), ("again", res)])
    labels = _labels(fig)
    assert "modal energy — shaped" in labels and "modal energy — again" in labels
    assert axes[0, 0].get_ylabel() == "modal energy (J)"


def test_shaping_modal_response_overlays_each_shaper():
    fig, axes = TF.plot_shaping_modal_response(load_builtin("S2_shaped"), freq_scale=1.2, dt=0.05)
    assert axes.shape == (3, 1)
    labels = _labels(fig)
    assert sum(lab.startswith("shaper ") for lab in labels) == 3
    assert "frequencies x 1.2" in axes[0, 0].get_title()
    with pytest.raises(ValueError, match="needs reference.kind"):
        TF.plot_shaping_modal_response(load_builtin("S2"))


def test_unknown_style_keyword_is_an_error(res):
    with pytest.raises(TypeError, match="unknown style"):
        TF.plot_reference_vs_actual(res, colour="red")
