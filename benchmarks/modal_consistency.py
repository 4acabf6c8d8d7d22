"""Consistency of the modal observer with and without its torque-mismatch state: NIS (and NEES) statistics.

``python -m benchmarks.modal_consistency [--t-final 100]`` prints, for the observer without the
mismatch state (``navigation.torque_mismatch_sigma = 0``, the filter of the first navigation
release) and with it (the defaults):

* **nominal plant, 50 runs** (the setup of tests/test_navigation.py: S2's nominal modal model at
  10 ms, square-wave torques, truth drawn from the filter's model without mismatch, strain noise
  1e-3, ``torque_sigma = 0.2``): mean NIS, the fraction of the run-averaged NIS inside its 95 %
  chi-square band (50 runs) and of the single NIS samples inside the one-run band, and the same
  for the NEES of ``eta, eta_dot``;
* **S2 closed loop on estimates** (benchmarks.navigation's ``estimated``: modelled sensors, the
  shipped faults E_f = diag(0.6, 0.5, 0.4), 30 % inertia error, eq78 disturbance; dc_motor, RK4 at
  1 ms) and the same loop on the **nominal plant** (no faults, no disturbance, no inertia error):
  mean NIS over the run and over the slew (t < 20 s), the fraction of NIS samples inside the
  one-run 95 % band, and the fraction of ``eta`` errors inside the filter's 3-sigma.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

import numpy as np

from flexsat.config import load_builtin, validate_scenario
from flexsat.navigation import metrics
from flexsat.navigation.modal_observer import modal_model, run_modal_observer
from flexsat.sim import simulate

from .navigation import estimated

RUNS = 50


def _band_fraction(x, lo, hi) -> float:
    return float(np.mean((x >= lo) & (x <= hi)))


def nominal_monte_carlo(mismatch_sigma: float, mismatch_tau: float, *, runs: int = RUNS) -> dict:
    """The 50-run nominal-plant case of the module docstring for one filter."""
    scn = load_builtin("S2")
    kw = dict(torque_sigma=0.2, modal_sigma=1e-3, strain_sigma=1e-3)
    truth = modal_model(scn.spacecraft, scn.wheels, scn.piezo, 0.01, **kw)
    filt = modal_model(scn.spacecraft, scn.wheels, scn.piezo, 0.01, mismatch_sigma=mismatch_sigma,
                       mismatch_tau=mismatch_tau, **kw)
    n2, nf, n = truth.Phi.shape[0], filt.Phi.shape[0], 3000
    t = np.arange(n) * 0.01
    U = np.column_stack([2.0 * np.sign(np.sin(0.4 * t)), -1.5 * np.sign(np.sin(0.25 * t)), np.sin(0.7 * t)])
    P0 = np.eye(nf) * 0.05**2
    P0[n2:, n2:] = np.eye(nf - n2) * mismatch_sigma**2
    Lq = np.linalg.cholesky(truth.Q + 1e-30 * np.eye(n2))
    rng = np.random.default_rng(99)
    x = rng.normal(size=(runs, n2)) * 0.05
    X, Y = np.empty((runs, n, n2)), np.empty((runs, n, 3))
    for k in range(n):
        x = x @ truth.Phi.T + U[k] @ truth.Gamma.T + rng.standard_normal((runs, n2)) @ Lq.T
        X[:, k] = x
        Y[:, k] = x @ truth.H.T + 1e-3 * rng.standard_normal((runs, 3))
    nis, nees = np.empty((runs, n)), np.empty((runs, n))
    for r in range(runs):
        Xh, Ps, nis[r] = run_modal_observer(np.zeros(nf), P0, U, np.ascontiguousarray(Y[r]), filt)
        nees[r] = metrics.nees(X[r] - Xh[:, :n2], Ps[:, :n2, :n2])
    lo3, hi3 = metrics.chi2_band(3, runs)
    lo1, hi1 = metrics.chi2_band(3, 1)
    lo6, hi6 = metrics.chi2_band(n2, runs)
    return {"nis_mean": float(nis.mean()), "nis_avg_in_band": _band_fraction(nis.mean(axis=0), lo3, hi3),
            "nis_samples_in_band": _band_fraction(nis, lo1, hi1), "nees_mean": float(nees.mean()),
            "nees_avg_in_band": _band_fraction(nees.mean(axis=0), lo6, hi6)}


def closed_loop(scn) -> dict:
    """NIS and 3-sigma statistics of the modal observer in one closed-loop run of ``scn``."""
    r = simulate(scn)
    nv = r.navigation
    nis, t = nv["nis_modal"], r.t
    ok = np.isfinite(nis)
    lo1, hi1 = metrics.chi2_band(3, 1)
    nm = r.eta.shape[1]
    err = nv["eta_hat"] - r.eta
    inside = np.abs(err) <= 3.0 * np.sqrt(nv["P_modal_diag"][:, :nm])
    return {"status": r.status, "nis_mean": float(nis[ok].mean()), "nis_mean_slew": float(nis[ok & (t < 20.0)].mean()),
            "nis_samples_in_band": _band_fraction(nis[ok], lo1, hi1), "eta_in_3sigma": float(inside[ok].mean()),
            "eta_err_rms": float(np.sqrt(np.mean(err[ok] ** 2)))}


def nominal_plant(scn):
    """``scn`` without faults, disturbance and inertia error."""
    return replace(scn, faults=replace(scn.faults, effectiveness=(1.0, 1.0, 1.0), bias=(0.0, 0.0, 0.0)),
                   disturbance=replace(scn.disturbance, kind="none"),
                   uncertainty=replace(scn.uncertainty, inertia_scale=1.0))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--t-final", type=float, default=100.0)
    a = p.parse_args(argv)
    s2 = load_builtin("S2")
    est = estimated(replace(s2, sim=replace(s2.sim, t_final=a.t_final)))
    nv = est.navigation
    filters = {"without mismatch state": dict(torque_mismatch_sigma=0.0),
               f"with mismatch state (sigma {nv.torque_mismatch_sigma:g} N m, tau {nv.torque_mismatch_tau:g} s)": {}}
    print(f"Nominal plant, {RUNS} runs (tests/test_navigation.py setup)")
    print("| filter | mean NIS | run-avg NIS in band | NIS samples in band | mean NEES (eta, eta_dot) | "
          "run-avg NEES in band |")
    print("|---|---|---|---|---|---|")
    for name, kw in filters.items():
        sd = kw.get("torque_mismatch_sigma", nv.torque_mismatch_sigma)
        m = nominal_monte_carlo(sd, nv.torque_mismatch_tau)
        print(f"| {name} | {m['nis_mean']:.2f} | {m['nis_avg_in_band']:.3f} | {m['nis_samples_in_band']:.3f} | "
              f"{m['nees_mean']:.2f} | {m['nees_avg_in_band']:.3f} |")
    print(f"\nS2 closed loop on estimates, {a.t_final:g} s (expected mean NIS 3; one-run 95 % band per sample)")
    print("| plant | filter | status | mean NIS | mean NIS t < 20 s | NIS samples in band | eta in 3-sigma | "
          "eta error rms |")
    print("|---|---|---|---|---|---|---|---|")
    for plant, scn in (("S2 (faults)", est), ("nominal", nominal_plant(est))):
        for name, kw in filters.items():
            s = replace(scn, navigation=replace(scn.navigation, **kw))
            validate_scenario(s)
            m = closed_loop(s)
            print(f"| {plant} | {name} | {m['status']} | {m['nis_mean']:.2f} | {m['nis_mean_slew']:.2f} | "
                  f"{m['nis_samples_in_band']:.3f} | {m['eta_in_3sigma']:.3f} | {m['eta_err_rms']:.2e} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
