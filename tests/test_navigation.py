"""Sensor models, the MEKF, the modal observer and the navigation metrics (flexsat.navigation)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from numba import njit

from conftest import IDENTITY_RTOL, INVARIANT_RTOL, PATH_RTOL, assert_close_to_signal
from flexsat.attitude import dcm_to_mrp, mrp_G, mrp_switch, mrp_to_dcm
from flexsat.config import load_builtin
from flexsat.navigation import metrics, sensors
from flexsat.navigation.mekf import MEKFTuning, measurement_covariance, run_mekf
from flexsat.navigation.modal_observer import continuous_modal_model, modal_model, run_modal_observer
from flexsat.navigation.sensors import (ARCSEC, ARW_UNIT, DEG_PER_H, RRW_UNIT, GyroModel, StarTrackerModel,
                                        rotation_dcm, rotation_vector)

RUNS = 50


# --------------------------------------------------------------------------------------------- helpers


@njit(cache=True)
def _mrp_truth(omega_of_t_coeffs, t_grid, n_fine):
    """Truth attitude on ``t_grid`` from sigma_dot = G(sigma) omega (RK4, n_fine substeps, shadow switch),
    ``omega(t) = a + b sin(c t)`` per axis with coeffs rows a, b, c."""
    a, b, c = omega_of_t_coeffs[0], omega_of_t_coeffs[1], omega_of_t_coeffs[2]
    n = t_grid.shape[0]
    S = np.empty((n, 3))
    s = np.zeros(3)
    S[0] = s
    for k in range(n - 1):
        h = (t_grid[k + 1] - t_grid[k]) / n_fine
        t = t_grid[k]
        for _ in range(n_fine):
            k1 = mrp_G(s) @ (a + b * np.sin(c * t))
            k2 = mrp_G(s + 0.5 * h * k1) @ (a + b * np.sin(c * (t + 0.5 * h)))
            k3 = mrp_G(s + 0.5 * h * k2) @ (a + b * np.sin(c * (t + 0.5 * h)))
            k4 = mrp_G(s + h * k3) @ (a + b * np.sin(c * (t + h)))
            s = s + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            s, _ = mrp_switch(s)
            t += h
        S[k + 1] = s
    return S


def _dcms(S):
    return np.array([mrp_to_dcm(s) for s in S])


def _increments(C):
    """True rotation vectors between consecutive DCMs (what an integrating gyro sees)."""
    return np.array([rotation_vector(C[k + 1] @ C[k].T) for k in range(len(C) - 1)])


def _fraction_in_band(avg, lo, hi):
    return float(np.mean((avg >= lo) & (avg <= hi)))


# --------------------------------------------------------------------------------------------- rotations


def test_rotation_vector_inverts_rotation_dcm_and_matches_small_angle_convention():
    rng = np.random.default_rng(1)
    for _ in range(20):
        u = rng.normal(size=3)
        phi = u / np.linalg.norm(u) * rng.uniform(1e-9, 3.0)  # |phi| < pi
        C = rotation_dcm(phi)
        assert_close_to_signal(C @ C.T, np.eye(3), IDENTITY_RTOL, "orthonormal")
        assert_close_to_signal(rotation_vector(C), phi, 1e-10, "round trip")
    # C = exp(-[phi x]) maps N components to the turned frame: a frame turned about z by +a sees x_N at -a
    C = rotation_dcm(np.array([0.0, 0.0, 0.3]))
    assert_close_to_signal(C @ np.array([1.0, 0, 0]), np.array([np.cos(0.3), -np.sin(0.3), 0.0]), IDENTITY_RTOL)


# --------------------------------------------------------------------------------------------- sensors


def test_sensor_streams_are_reproducible_and_independent_per_sensor():
    a = sensors.sensor_rng(7, "gyro").standard_normal(5)
    assert np.array_equal(a, sensors.sensor_rng(7, "gyro").standard_normal(5))
    assert not np.allclose(a, sensors.sensor_rng(7, "star_tracker").standard_normal(5))
    assert not np.allclose(a, sensors.sensor_rng(8, "gyro").standard_normal(5))
    with pytest.raises(ValueError, match="unknown sensor"):
        sensors.sensor_rng(0, "magnetometer")
    # blocks of draws do not change the stream
    nb = sensors.NoiseBlock(sensors.sensor_rng(3, "strain"), 3, chunk=4)
    rows = np.array([nb.next().copy() for _ in range(10)])
    assert np.array_equal(rows.ravel(), sensors.sensor_rng(3, "strain").standard_normal((12, 3))[:10].ravel())


def test_star_tracker_noise_across_and_about_the_mounted_boresight():
    C_SB = rotation_dcm(np.array([0.4, -0.2, 1.0]))
    m = StarTrackerModel(5 * ARCSEC, 40 * ARCSEC, 0.25, 0.0, C_SB, np.array([[10.0, 20.0]]))
    rng = np.random.default_rng(2)
    C_BN = mrp_to_dcm(np.array([0.1, -0.2, 0.3]))
    errs = np.array([rotation_vector(sensors.star_tracker_sample(C_BN, m, rng.standard_normal(3))
                                     @ (C_SB @ C_BN).T) for _ in range(4000)])
    std = errs.std(axis=0) / ARCSEC  # in S components
    assert std[0] == pytest.approx(5, rel=0.06) and std[1] == pytest.approx(5, rel=0.06)
    assert std[2] == pytest.approx(40, rel=0.06)
    R_B = measurement_covariance(m.sigma_cross, m.sigma_about, C_SB)
    errs_B = errs @ C_SB  # B components of the error: C_BS v_S
    assert_close_to_signal(np.cov(errs_B.T), R_B, 0.08, "R_B")
    assert sensors.star_tracker_available(9.99, m) and not sensors.star_tracker_available(10.0, m)
    assert sensors.star_tracker_available(20.0, m)


def test_tachometer_and_strain_sensors():
    from flexsat.navigation.sensors import StrainModel, TachometerModel

    rng = np.random.default_rng(3)
    Om = np.array([10.0, -3.3, 0.004])
    q = sensors.tachometer_sample(Om, TachometerModel(0.0, 0.01), np.zeros(3))
    assert_close_to_signal(q, np.array([10.0, -3.3, 0.0]), IDENTITY_RTOL)
    draws = np.array([sensors.tachometer_sample(Om, TachometerModel(0.02, 0.0), rng.standard_normal(3))
                      for _ in range(4000)])
    assert draws.std(axis=0) == pytest.approx([0.02] * 3, rel=0.06)
    dp = np.asarray(load_builtin("S2").spacecraft.modes.delta_p)
    eta = np.array([0.1, -0.05, 0.02])
    y = sensors.strain_sample(eta, StrainModel(dp, 0.0), np.zeros(3))
    assert_close_to_signal(y, dp.T @ eta, IDENTITY_RTOL)


def test_gyro_quantisation_keeps_the_angle_and_scale_factor_misalignment_apply():
    S = np.eye(3) + np.diag([1e-3, -2e-3, 0.0]) + np.array([[0, 1e-3, 0], [0, 0, 0], [-2e-3, 0, 0]])
    m = GyroModel(0.01, 0.0, 0.0, 0.0, 1.0, np.array([1.0, 0.0, -1.0]) * DEG_PER_H, S, 1.0 * ARCSEC)
    phis = np.tile(np.array([1e-4, -2e-4, 3e-5]), (1000, 1))
    out, bias = sensors.gyro_series(phis, m, np.zeros((1000, 9)), np.zeros(9))
    exact = (phis @ S.T) / 0.01 + m.bias0
    # every output is a whole number of quanta; the integrated angle is within one quantum of the truth
    assert_close_to_signal(np.round(out * 0.01 / ARCSEC), out * 0.01 / ARCSEC, 1e-9)
    assert np.max(np.abs(np.cumsum(out - exact, axis=0) * 0.01)) <= ARCSEC * (0.5 + 1e-9)
    assert_close_to_signal(bias, np.tile(m.bias0, (1000, 1)), IDENTITY_RTOL)


def test_gyro_allan_deviation_reproduces_configured_arw_and_rrw():
    """The overlapping Allan deviation (allantools) of a still gyro follows N / sqrt(tau) and K sqrt(tau / 3):
    a relative least-squares fit of sigma^2 = N^2 / tau + K^2 tau / 3 over octave taus gives N and K within
    10 %. The taus stop at 1/100 of the record: beyond, one record holds too few independent averages and the
    deviation is biased low (about -10 % at 1/30 over seeds 11 to 14; within 3 % at 1/100)."""
    allantools = pytest.importorskip("allantools")
    N, K = 0.005 * ARW_UNIT, 0.5 * RRW_UNIT  # crossover sqrt(3) N / K = 62 s: a decade of each slope
    dt, n = 0.1, 4_000_000  # 10 Hz for 4e5 s
    m = GyroModel(dt, N, K, 0.0, 1.0, np.zeros(3), np.eye(3), 0.0)
    rng = sensors.sensor_rng(11, "gyro")
    Z = np.zeros((n, 9))
    Z[:, 0] = rng.standard_normal(n)
    Z[:, 3] = rng.standard_normal(n)
    out, _ = sensors.gyro_series(np.zeros((n, 3)), m, Z, np.zeros(9))
    taus = dt * 2.0 ** np.arange(0, 18)
    taus = taus[taus <= n * dt / 100]
    t2, ad, ade, _ = allantools.oadev(out[:, 0], rate=1.0 / dt, data_type="freq", taus=taus)
    A = np.column_stack([1.0 / t2, t2 / 3.0]) / ad[:, None] ** 2
    coef, *_ = np.linalg.lstsq(A, np.ones_like(ad), rcond=None)
    N_fit, K_fit = np.sqrt(coef)
    assert N_fit == pytest.approx(N, rel=0.10)
    assert K_fit == pytest.approx(K, rel=0.10)
    # and at tau = 1 s the ARW term dominates: the deviation there is N within 10 %
    i1 = int(np.argmin(np.abs(t2 - 1.6)))
    assert ad[i1] * np.sqrt(t2[i1]) == pytest.approx(N, rel=0.10)


# --------------------------------------------------------------------------------------------- MEKF

_SV, _SU = 0.005 * ARW_UNIT, 0.05 * RRW_UNIT
_DT_G, _ST_EVERY, _T = 0.05, 5, 300.0  # gyro 20 Hz, star tracker 4 Hz


def _mekf_case(slewing: bool):
    t = np.arange(0.0, _T + 1e-9, _DT_G)
    coeffs = np.zeros((3, 3))
    if slewing:  # about 1 deg/s with a slow sinusoidal component
        coeffs[0] = np.deg2rad([0.5, -0.3, 0.8])
        coeffs[1] = np.deg2rad([0.3, 0.2, -0.2])
        coeffs[2] = [0.05, 0.03, 0.07]
    S = _mrp_truth(coeffs, t, 10)
    C = _dcms(S)
    phis = _increments(C)
    C_SB = rotation_dcm(np.array([0.3, 0.0, 0.1]))
    st = StarTrackerModel(5 * ARCSEC, 40 * ARCSEC, _DT_G * _ST_EVERY, 0.0, C_SB, np.zeros((0, 2)))
    tun = MEKFTuning(_SV, _SU, measurement_covariance(st.sigma_cross, st.sigma_about, C_SB), C_SB.T.copy(), 0.0)
    sb0, sth0 = 1.0 * DEG_PER_H, 30 * ARCSEC
    P0 = np.diag([sth0**2] * 3 + [sb0**2] * 3)
    gm = GyroModel(_DT_G, _SV, _SU, 0.0, 1.0, np.zeros(3), np.eye(3), 0.0)
    n = len(phis)
    st_idx = np.arange(_ST_EVERY - 1, n, _ST_EVERY)
    nees, nis, bias_err0, bias_err_end = [], [], [], []
    for r in range(RUNS):
        rng = np.random.default_rng([r, int(slewing)])
        state = np.zeros(9)
        state[:3] = rng.normal(size=3) * sb0  # the random-walk bias starts at a draw from the prior
        b_init = state[:3].copy()
        Z = rng.standard_normal((n, 9))
        Z[:, 6:] = 0.0
        om, bias = sensors.gyro_series(phis, gm, Z, state)
        C_m = np.array([sensors.star_tracker_sample(C[k + 1], st, rng.standard_normal(3)) for k in st_idx])
        dth0 = rng.normal(size=3) * sth0
        C0 = rotation_dcm(-dth0) @ C[0]  # C_true = exp(-[dth x]) C_hat
        Cs, bs, Ps, ni = run_mekf(C0, np.zeros(3), P0, om, _DT_G, st_idx, C_m, tun)
        dth = np.array([rotation_vector(C[k + 1] @ Cs[k].T) for k in range(n)])
        err = np.hstack([dth, bias - bs])
        nees.append(metrics.nees(err, Ps))
        nis.append(ni)
        bias_err0.append(np.abs(b_init))
        bias_err_end.append(np.abs(bias[-1] - bs[-1]))
    return np.array(nees), np.array(nis), np.array(bias_err0), np.array(bias_err_end), Ps[-1]


@pytest.mark.parametrize("slewing", [False, True], ids=["static", "slewing"])
def test_mekf_is_consistent_over_50_runs_and_its_bias_converges(slewing):
    nees, nis, b0, b_end, P_last = _mekf_case(slewing)
    lo, hi = metrics.chi2_band(6, RUNS)
    assert _fraction_in_band(nees.mean(axis=0), lo, hi) >= 0.90
    lo3, hi3 = metrics.chi2_band(3, RUNS)
    assert _fraction_in_band(nis.mean(axis=0), lo3, hi3) >= 0.90
    # bias: the final error is well inside its 3-sigma and far below the initial (prior) error
    sb_end = np.sqrt(np.diag(P_last)[3:])
    assert np.mean(b_end <= 3 * sb_end) >= 0.95
    assert np.sqrt(np.mean(b_end**2)) < 0.2 * np.sqrt(np.mean(b0**2))


# --------------------------------------------------------------------------------------------- modal observer


def test_modal_model_is_the_plant_linearised_at_rest():
    """At omega = 0, h_w = 0 the plant's eta_ddot is exactly A x + B u (ideal wheels, u = -G tau)."""
    from flexsat.dynamics.model import derivative
    from flexsat.dynamics.plant import Plant

    scn = load_builtin("S2")
    plant = Plant(scn.spacecraft, replace(scn.wheels, actuator="ideal"), scn.piezo)
    A, B = continuous_modal_model(scn.spacecraft, scn.wheels, scn.piezo)
    N = scn.spacecraft.modes.n_modes
    rng = np.random.default_rng(4)
    L = plant.layout
    for _ in range(5):
        x = np.zeros(L.size)
        x[L.sigma] = [0.1, -0.1, 0.2]
        x[L.eta] = rng.normal(size=N) * 0.05
        x[L.eta_dot] = rng.normal(size=N) * 0.05
        tau = rng.normal(size=3)
        xd = derivative(0.0, x, tau, np.zeros(3), np.zeros(3), np.zeros(3), plant.model)
        u = -np.asarray(scn.wheels.axes) @ tau
        want = A @ np.concatenate([x[L.eta], x[L.eta_dot]]) + B @ u
        assert_close_to_signal(np.concatenate([xd[L.eta], xd[L.eta_dot]]), want, INVARIANT_RTOL)


def _modal_mc(filt, truth, *, sigma_d0=0.0, u_offset=None, seed=99):
    """50 runs of ``filt`` on data drawn from the model ``truth`` (its own process and strain noise, initial
    state from the filter's prior) driven by the square-wave torque ``U`` (plus ``u_offset``, N m, on the truth
    only). Returns the truth and estimates (runs, n, .), the covariances of the last run, the NIS (runs, n)."""
    dt = filt.dt
    n = 3000
    t = np.arange(n) * dt
    U = np.column_stack([2.0 * np.sign(np.sin(0.4 * t)), -1.5 * np.sign(np.sin(0.25 * t)), np.sin(0.7 * t)])
    U_true = U if u_offset is None else U + np.asarray(u_offset)
    nf, nt = filt.Phi.shape[0], truth.Phi.shape[0]
    s0 = np.full(max(nf, nt), 0.05)
    s0[nf - filt.n_d:] = sigma_d0
    P0 = np.diag(s0[:nf] ** 2)
    Lq = np.linalg.cholesky(truth.Q + 1e-30 * np.eye(nt))
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(RUNS, nt)) * s0[:nt]  # all runs at once
    X, Y = np.empty((RUNS, n, nt)), np.empty((RUNS, n, 3))
    for k in range(n):
        x = x @ truth.Phi.T + U_true[k] @ truth.Gamma.T + rng.standard_normal((RUNS, nt)) @ Lq.T
        X[:, k] = x
        Y[:, k] = x @ truth.H.T + 1e-3 * rng.standard_normal((RUNS, 3))
    Xh, nis = np.empty((RUNS, n, nf)), np.empty((RUNS, n))
    nees_modal, nees = np.empty((RUNS, n)), np.empty((RUNS, n))
    N2 = nf - filt.n_d
    for r in range(RUNS):
        Xh[r], Ps, nis[r] = run_modal_observer(np.zeros(nf), P0, U, np.ascontiguousarray(Y[r]), filt)
        nees_modal[r] = metrics.nees(X[r, :, :N2] - Xh[r, :, :N2], Ps[:, :N2, :N2])
        nees[r] = metrics.nees(X[r] - Xh[r], Ps) if nt == nf else np.nan
    return X, Xh, Ps, nis, nees_modal, nees


def _s2_modal(**kw):
    scn = load_builtin("S2")
    return modal_model(scn.spacecraft, scn.wheels, scn.piezo, 0.01, torque_sigma=0.2, modal_sigma=1e-3,
                       strain_sigma=1e-3, **kw)


def test_modal_observer_is_consistent_over_50_runs_on_the_nominal_plant():
    m = _s2_modal()
    n2 = m.Phi.shape[0]
    X, Xh, _, nis, nees, _ = _modal_mc(m, m)
    n = X.shape[1]
    lo, hi = metrics.chi2_band(n2, RUNS)
    assert _fraction_in_band(nees.mean(axis=0), lo, hi) >= 0.90
    lo3, hi3 = metrics.chi2_band(3, RUNS)
    assert _fraction_in_band(nis.mean(axis=0), lo3, hi3) >= 0.90
    rms_prior = np.sqrt(np.mean(X[:, n // 2:] ** 2, axis=(1, 2)))
    rms_post = np.sqrt(np.mean((X - Xh)[:, n // 2:] ** 2, axis=(1, 2)))
    assert np.mean(rms_post) < 0.1 * np.mean(rms_prior)


SIGMA_D, TAU_D = 1.0, 10.0  # the defaults navigation.torque_mismatch_sigma, torque_mismatch_tau


def test_torque_mismatch_state_is_a_discretised_gauss_markov_process():
    m0, m = _s2_modal(), _s2_modal(mismatch_sigma=SIGMA_D, mismatch_tau=TAU_D)
    assert m0.n_d == 0 and m.n_d == 3 and m.Phi.shape == (9, 9) and m.H.shape == (3, 9)
    dt, e = m.dt, np.exp(-m.dt / TAU_D)
    assert_close_to_signal(m.Phi[6:, 6:], e * np.eye(3), IDENTITY_RTOL)
    assert_close_to_signal(m.Q[6:, 6:], SIGMA_D**2 * (1 - e**2) * np.eye(3), PATH_RTOL)  # Van Loan = exact GM
    assert np.array_equal(m.Gamma[6:], np.zeros((3, 3))) and np.array_equal(m.H[:, 6:], np.zeros((3, 3)))
    assert_close_to_signal(m.Phi[:6, :6], m0.Phi, PATH_RTOL)  # the modal block: the model without the state
    assert np.all(np.linalg.eigvalsh(m.Q) > -1e-18)
    # observable: the observability matrix of (Phi, H) has full rank (d shows as a static deflection)
    O = np.vstack([m.H @ np.linalg.matrix_power(m.Phi, k) for k in range(9)])
    assert np.linalg.matrix_rank(O / np.abs(O).max(axis=0), tol=1e-9) == 9


def test_modal_observer_with_torque_mismatch_is_consistent_over_50_runs_on_its_own_model():
    m = _s2_modal(mismatch_sigma=SIGMA_D, mismatch_tau=TAU_D)
    _, _, _, nis, _, nees = _modal_mc(m, m, sigma_d0=SIGMA_D)
    lo, hi = metrics.chi2_band(9, RUNS)
    assert _fraction_in_band(nees.mean(axis=0), lo, hi) >= 0.90
    lo3, hi3 = metrics.chi2_band(3, RUNS)
    assert _fraction_in_band(nis.mean(axis=0), lo3, hi3) >= 0.90


def test_torque_mismatch_state_on_the_nominal_plant_is_conservative_and_costs_little():
    """On a plant without mismatch (d = 0) the NIS stays in its band and the modal NEES below its upper bound
    (a little conservative: the filter expects a mismatch that is not there); the estimation error grows
    by at most 15 %."""
    m0, m = _s2_modal(), _s2_modal(mismatch_sigma=SIGMA_D, mismatch_tau=TAU_D)
    X, Xh0, _, _, _, _ = _modal_mc(m0, m0)
    _, Xh, _, nis, nees_modal, _ = _modal_mc(m, m0, sigma_d0=SIGMA_D)
    lo3, hi3 = metrics.chi2_band(3, RUNS)
    assert _fraction_in_band(nis.mean(axis=0), lo3, hi3) >= 0.90
    lo, hi = metrics.chi2_band(6, RUNS)
    avg = nees_modal.mean(axis=0)
    assert np.mean(avg <= hi) >= 0.975 and 0.8 * 6 < avg.mean() < 6.0
    n = X.shape[1]
    e0 = np.sqrt(np.mean((X - Xh0)[:, n // 2:] ** 2))
    e1 = np.sqrt(np.mean((X - Xh[..., :6])[:, n // 2:] ** 2))
    assert e1 < 1.15 * e0


def test_torque_mismatch_state_estimates_a_constant_torque_offset():
    """A constant offset of the torque that drives the modes (a bias the command does not contain): the filter
    without the mismatch state is inconsistent (NIS far above 3), the one with it estimates the offset."""
    d0 = np.array([0.8, -0.5, 0.3])
    m0, m = _s2_modal(), _s2_modal(mismatch_sigma=SIGMA_D, mismatch_tau=TAU_D)
    _, _, _, nis0, _, _ = _modal_mc(m0, m0, u_offset=d0)
    _, Xh, Ps, nis, _, _ = _modal_mc(m, m0, u_offset=d0, sigma_d0=SIGMA_D)
    n = nis.shape[1]
    lo3, hi3 = metrics.chi2_band(3, RUNS)
    assert nis0[:, n // 2:].mean() > 2 * 3 and _fraction_in_band(nis0[:, n // 2:].mean(axis=0), lo3, hi3) < 0.05
    assert _fraction_in_band(nis[:, n // 2:].mean(axis=0), lo3, hi3) >= 0.90
    err = Xh[:, -1, 6:] - d0
    assert np.mean(np.abs(err) <= 3 * np.sqrt(np.diag(Ps[-1])[6:])) >= 0.95
    # the time-and-run average over the second half: the offset within 5 % (each sample also carries the
    # estimate of the white torque noise of the truth, 0.2 N m per period)
    assert_close_to_signal(Xh[:, n // 2:, 6:].mean(axis=(0, 1)), d0, 0.05)


# --------------------------------------------------------------------------------------------- metrics


def test_ape_rpe_and_knowledge_error():
    t = np.arange(0, 10, 0.01)
    sig = np.column_stack([np.full_like(t, np.tan(np.deg2rad(1.0 / 3600) / 4)), 0 * t, 0 * t])
    assert_close_to_signal(metrics.ape_arcsec(sig), np.ones_like(t), 1e-9)
    e = np.column_stack([5 + np.sin(2 * np.pi * t), 0 * t, 0 * t])
    rpe = metrics.rpe_arcsec(t, e, 1.0)  # whole periods per window: the offset goes, the sine stays
    assert_close_to_signal(rpe[:, 0], np.sin(2 * np.pi * t), 1e-9)
    with pytest.raises(ValueError, match="window"):
        metrics.rpe_arcsec(t, e, 0.0)
    s_true = np.array([[0.1, 0.2, -0.1]])
    s_est = dcm_to_mrp(rotation_dcm(np.array([2.0, -1.0, 3.0]) * ARCSEC).T @ mrp_to_dcm(s_true[0]))[None, :]
    assert_close_to_signal(metrics.knowledge_error_arcsec(s_true, s_est)[0], np.array([2.0, -1.0, 3.0]), 1e-6)
    lo, hi = metrics.chi2_band(6, 50)
    assert lo < 6 < hi and hi - lo < 2.0
