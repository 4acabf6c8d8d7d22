"""The robust (authority-aware) hybrid variant and the paper-literal one (control/lmpc.py, control/hybrid.py;
docs/deviations.md), and ``flexsat campaign-rerun`` beyond the file's ``runs``."""

from dataclasses import replace

import numpy as np
import pytest
from conftest import IDENTITY_RTOL, PATH_RTOL, assert_close_to_signal

from flexsat.attitude import mrp_G
from flexsat.campaign import builtin_campaign_path, case_scenario, load_campaign
from flexsat.config import dumps_scenario, load_builtin
from flexsat.control.base import Measurement
from flexsat.control.hybrid import HybridController, unconstrained_mpc_gain
from flexsat.control.lmpc import braking_authority, shape_error
from flexsat.params import ControllerConfig, Scenario


def _meas(sigma, omega, nw=3):
    z3 = np.zeros(3)
    return Measurement(sigma_BN=np.asarray(sigma, float), omega_BN_B=np.asarray(omega, float), eta=z3,
                       eta_dot=z3, h_w=np.zeros(nw), Omega=np.zeros(nw), switched=False)


def _controller(variant: str, **over) -> HybridController:
    return HybridController.from_scenario(Scenario(controller=ControllerConfig(variant=variant, **over)))


# ------------------------------------------------------------------------------ variants
def test_default_is_robust_and_the_paper_scenarios_select_paper():
    assert ControllerConfig().variant == "robust"
    for name in ("S0", "S1", "S2", "S3a", "S3b", "S4"):
        assert load_builtin(name).controller.variant == "paper", name


def test_braking_authority_is_the_margin_of_the_nominal_box():
    ctl = _controller("robust")
    M = ctl.model.M
    al = ctl.model.allocation
    alpha = braking_authority(M, al.G_pinv, al.tau_max, 0.25)
    assert_close_to_signal(alpha, 0.25 * al.tau_max * np.diag(np.linalg.inv(M)) / 4.0, IDENTITY_RTOL, "alpha")
    assert_close_to_signal(ctl.lmpc.data.brake_alpha, alpha, IDENTITY_RTOL, "LMPC alpha")
    k_e, k_edot, _ = unconstrained_mpc_gain(ctl.config)
    assert ctl.lmpc.data.kappa == pytest.approx(k_e / k_edot, rel=1e-12)
    assert 0.6 < ctl.lmpc.data.kappa < 0.7  # the paper's weights
    assert not _controller("paper").lmpc.data.shape and ctl.lmpc.data.shape


def test_shape_error_follows_the_braking_curve():
    alpha = np.array([1e-3, 2e-3, 5e-4])
    kappa = 0.65
    lin = 2.0 * alpha / kappa**2  # inside the linear zone |e| <= 2 alpha / kappa^2
    rng = np.random.default_rng(3)
    for _ in range(200):
        z = np.concatenate([rng.uniform(-0.8, 0.8, 3) * rng.choice([1e-3, 1e-2, 1.0], 3), rng.normal(0, 0.01, 3)])
        zs = shape_error(z, alpha, kappa)
        e, es = z[:3], zs[:3]
        assert np.array_equal(zs[3:], z[3:])
        assert np.all(np.sign(es) == np.sign(e)) and np.all(np.abs(es) <= np.abs(e))
        inside = np.abs(e) <= lin
        assert np.array_equal(es[inside], e[inside])
        # the unconstrained MPC's cruise rate kappa |e_s| is the MRP image of the body braking rate
        # theta_dot = sqrt(2 a theta), a = 4 alpha, theta = 4 atan|e|: |e|_dot = (1 + |e|^2) theta_dot / 4
        w = (1.0 + e @ e) / 4.0 * np.sqrt(2.0 * 4.0 * alpha * 4.0 * np.arctan(np.abs(e)))
        clamped = np.abs(e) > w / kappa
        assert np.array_equal(es[~clamped], e[~clamped])
        assert_close_to_signal(kappa * np.abs(es[clamped]), w[clamped], IDENTITY_RTOL)


def test_robust_equals_paper_near_the_target():
    """Inside the linear zone and without saturation the two variants compute the same commands (the
    realised v equals the held v up to rounding)."""
    outs = {}
    for variant in ("paper", "robust"):
        ctl = _controller(variant, eso=False)
        meas = [_meas(1e-5 * np.array([1.0, -0.5, 0.3]) * (1.0 - 0.01 * k), -1e-7 * np.array([1.0, -0.5, 0.3]))
                for k in range(40)]
        ctl.reset(0.0, meas[0])
        outs[variant] = np.array([ctl.update(0.01 * k, m).tau_cmd for k, m in enumerate(meas)])
    assert 0.0 < np.max(np.abs(outs["paper"])) < 0.9 * 5.0  # unsaturated
    assert_close_to_signal(outs["robust"], outs["paper"], PATH_RTOL, "tau_cmd")


@pytest.mark.parametrize("variant", ["paper", "robust"])
def test_mpc_memory_is_the_realised_input_in_the_robust_variant(variant):
    """Anti-windup: while the inner loop saturates, the robust LMPC plans its increment from the realised
    ``v_eff + xi_hat`` of the last inner update; the paper's from the held ``v``. The MPC keeps its own plan
    inside the torque box, so the inner loop saturates when ``xi_hat`` moves between MPC steps (as when the
    ESO picks up a fault): here the ESO's ``z2`` is pushed by 0.05 mid-period."""
    ctl = _controller(variant)
    rng = np.random.default_rng(2)
    ms = [_meas([0.4, -0.3, 0.2] + rng.normal(0, 1e-3, 3), [0.02, 0.0, -0.01] + rng.normal(0, 1e-3, 3))
          for _ in range(25)]
    ctl.reset(0.0, ms[0])
    last = None
    for k, m in enumerate(ms):
        if k % ctl.ratio == ctl.ratio // 2:
            ctl._state.eso[3:6] += 0.05  # z2 (control/eso.py layout [z1 | z2 | s1 | s2])
        if k % ctl.ratio == 0 and k > 0:
            expect_real = last.v_eff + last.xi_hat
        v_hold = ctl.v_hold  # (the held v before this update's MPC step)
        out = ctl.update(0.01 * k, m)
        if k % ctl.ratio == 0 and k > 0:
            v_prev = ctl.mpc_v_prev  # what the step planned from
            assert np.max(np.abs(expect_real - v_hold)) > 1e-6  # saturated: realised != held
            assert_close_to_signal(v_prev, expect_real if variant == "robust" else v_hold, IDENTITY_RTOL, "v_prev")
        last = out
    assert np.any(np.abs(last.tau_cmd) >= 5.0 - 1e-12)  # saturated


# -------------------------------------------------------------- Lyapunov along the truth
def _truth_V(res, data, shaped: bool):
    """``V = z^T P_L z`` (``z_s`` with the shaping) of the TRUTH state at every MPC sample (0.1 s)."""
    step = int(round(0.1 / (res.t[1] - res.t[0])))
    V = []
    for k in range(0, res.t.size, step):
        s, w = res.sigma_BN[k], res.omega_BN_B[k]
        z = np.concatenate([s, mrp_G(s) @ w])
        if shaped:
            z = shape_error(z, data.brake_alpha, data.kappa)
        V.append(z @ data.P_L @ z)
    return np.array(V)


#: Bound on the rise of the robust LMPC's Lyapunov function along the truth trajectory, relative to V(0):
#: ``V(t_k) - min_{j <= k} V(t_j) <= LYAP_TRUTH_RISE V(0)`` (measured 1.9e-15 on paper_faults #162, 1.5e-17
#: on paper_faults_s4 #84, 8.5e-6 on robustness_wide #294: a rise only at the noise floor of the
#: disturbance and the modes, 0.01 deg; the paper variant rises 0.25 to 1.3 V(0) on the same runs).
LYAP_TRUTH_RISE = 1e-5


def test_lyapunov_decreases_along_the_truth_of_a_saturated_large_slew():
    """paper_faults #162 (the issue's worst run: 83 deg, J_true = 1.18 J, E_f = diag(0.6, 0.5, 0.4)): the
    wheels saturate, yet the shaped Lyapunov function of the robust LMPC never rises along the truth by more
    than :data:`LYAP_TRUTH_RISE` V(0); the paper variant's own V rises by a large fraction of V(0)."""
    from flexsat.sim import simulate

    c = load_campaign(builtin_campaign_path("paper_faults"))
    results = {}
    for variant in ("hybrid", "hybrid_paper"):
        scn = case_scenario(c, 162, variant)
        res = simulate(scn)
        ctl = HybridController.from_scenario(scn)
        results[variant] = (res, ctl.lmpc.data, scn)
    res, data, scn = results["hybrid"]
    assert data.shape
    sat = np.mean(np.any(np.abs(res.tau_cmd) >= scn.wheels.tau_max - 1e-9, axis=1))
    assert sat > 0.03  # a saturated slew
    V = _truth_V(res, data, shaped=True)
    rise = np.max(V - np.minimum.accumulate(V)) / V[0]
    assert rise <= LYAP_TRUTH_RISE, rise
    assert V[-1] < 1e-12 * V[0]
    res_p, data_p, _ = results["hybrid_paper"]
    assert not data_p.shape
    Vp = _truth_V(res_p, data_p, shaped=False)
    assert np.max(Vp - np.minimum.accumulate(Vp)) / Vp[0] > 0.1  # the check can fail: the paper design does


# ------------------------------------------------------------------------------ campaign-rerun
def test_campaign_rerun_accepts_an_index_beyond_the_files_runs(tmp_path, capsys):
    """A campaign run with ``--runs N`` has indices beyond the file's ``runs``; campaign-rerun rebuilds them."""
    from flexsat.cli import main

    c = load_campaign(builtin_campaign_path("smoke"))
    i = c.runs + 2
    out = tmp_path / "case.toml"
    assert main(["campaign-rerun", "smoke", "--index", str(i), "--variant", "hybrid", "--scenario-out", str(out)]) == 0
    assert "final_error_deg = " in capsys.readouterr().out
    assert out.read_text(encoding="utf-8") == dumps_scenario(case_scenario(c.with_runs(i + 1), i, "hybrid"))
    assert main(["campaign-rerun", "smoke", "--index", "-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--index -1" in err[0]
