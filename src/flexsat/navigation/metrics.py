"""Pointing and estimation metrics: APE, RPE, knowledge error (ECSS-E-ST-60-10C vocabulary), NEES and NIS.

* **APE** (absolute performance error): the pointing error against the target at each time, here the
  principal angle of ``sigma_BR`` (or its per-axis small-angle vector ``4 sigma_BR``), arcsec.
* **RPE** (relative performance error) over a window ``Delta``: the error minus its mean over the
  window that contains the sample (consecutive windows of ``Delta``; ECSS-E-ST-60-10C §C.2.3),
  arcsec.
* **Knowledge error**: estimated minus true attitude, the rotation vector ``a`` with
  ``C_BN,true C_hat^T = exp(-[a x])``, arcsec.
* **NEES** ``e^T P^-1 e`` and **NIS** ``r^T S^-1 r``; averaged over ``M`` runs, ``M`` times the mean
  is chi-square with ``M n`` degrees of freedom, so the two-sided ``1 - alpha`` band of the mean is
  ``chi2.ppf(alpha / 2, M n) / M`` to ``chi2.ppf(1 - alpha / 2, M n) / M`` (Bar-Shalom, Li &
  Kirubarajan, *Estimation with Applications to Tracking and Navigation*, 2001, §5.4.2).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flexsat.attitude import mrp_principal_angle, mrp_to_dcm
from flexsat.jit import KERNEL
from flexsat.navigation.sensors import ARCSEC, rotation_vector

__all__ = ["ape_arcsec", "rpe_arcsec", "knowledge_error_arcsec", "nees", "chi2_band", "percentile_stats", "pointing_summary",
           "attitude_error_vectors"]


@njit(**KERNEL)
def _angles(sigma):
    out = np.empty(sigma.shape[0])
    for k in range(sigma.shape[0]):
        out[k] = mrp_principal_angle(sigma[k])
    return out


def ape_arcsec(sigma_BR) -> np.ndarray:
    """APE: principal angle of each row of ``sigma_BR`` (n, 3), arcsec."""
    return _angles(np.ascontiguousarray(sigma_BR, dtype=float)) / ARCSEC


def rpe_arcsec(t, err_axes_arcsec, window: float) -> np.ndarray:
    """RPE per axis: ``e(t) - mean(e over the window of length window containing t)``.

    ``t`` (n,) sample times, ``err_axes_arcsec`` (n, 3) per-axis pointing error (e.g. ``4 sigma_BR`` in
    arcsec); windows are ``[t0 + i window, t0 + (i + 1) window)``. Returns (n, 3).
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(err_axes_arcsec, dtype=float)
    if window <= 0:
        raise ValueError(f"RPE window must be > 0, got {window}")
    idx = np.floor((t - t[0]) / window + 1e-9).astype(np.int64)
    out = np.empty_like(e)
    for w in np.unique(idx):
        sel = idx == w
        out[sel] = e[sel] - e[sel].mean(axis=0)
    return out


@njit(**KERNEL)
def attitude_error_vectors(sigma_true, sigma_est):
    """Rotation vector ``a`` of ``C(sigma_true) C(sigma_est)^T = exp(-[a x])`` per row (rad)."""
    n = sigma_true.shape[0]
    out = np.empty((n, 3))
    for k in range(n):
        E = mrp_to_dcm(sigma_true[k]) @ mrp_to_dcm(sigma_est[k]).T
        a = rotation_vector(E)
        for i in range(3):  # (a loop: a row assignment compiles numba's shape-mismatch messages)
            out[k, i] = a[i]
    return out


def knowledge_error_arcsec(sigma_true, sigma_est) -> np.ndarray:
    """Knowledge error per axis (n, 3), arcsec: the rotation from the estimate to the truth (:func:`attitude_error_vectors`)."""
    return attitude_error_vectors(np.ascontiguousarray(sigma_true, dtype=float),
                                  np.ascontiguousarray(sigma_est, dtype=float)) / ARCSEC


def nees(err, P) -> np.ndarray:
    """``e_k^T P_k^-1 e_k`` for ``err`` (..., n) and ``P`` (..., n, n)."""
    err = np.asarray(err, dtype=float)
    sol = np.linalg.solve(np.asarray(P, dtype=float), err[..., None])[..., 0]
    return np.einsum("...i,...i->...", err, sol)


def chi2_band(dof: int, runs: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided band of the run-averaged NEES/NIS of a ``dof``-dimensional error over ``runs`` runs."""
    from scipy.stats import chi2

    a = 1.0 - confidence
    return (float(chi2.ppf(a / 2, dof * runs) / runs), float(chi2.ppf(1 - a / 2, dof * runs) / runs))


def percentile_stats(x, q: float = 95.0) -> float:
    """The ``q``-th percentile of ``|x|`` over all entries (NaN ignored)."""
    return float(np.nanpercentile(np.abs(np.asarray(x, dtype=float)), q))


def pointing_summary(result, *, t_from: float = 0.0, window: float | None = None,
                     q: float = 95.0) -> dict[str, float]:
    """APE, RPE and knowledge error of a closed-loop result over the hold phase ``t >= t_from``, arcsec.

    ``result`` is a :class:`flexsat.sim.SimResult` (``t``, ``sigma_BR`` truth error, and
    ``navigation`` when the run flew on estimates); ``t_from`` is typically a settling time
    (:func:`flexsat.metrics.settling_time`); ``window`` defaults to ``navigation.rpe_window``.
    Returned: the ``q``-th percentiles of the APE (principal angle), of the per-axis RPE (small-angle
    error ``4 sigma_BR``, :func:`rpe_arcsec`) and of the knowledge error norm (NaN on the truth),
    and their RMS.
    """
    t = np.asarray(result.t, dtype=float)
    win = float(result.scenario.navigation.rpe_window if window is None else window)
    sel = t >= float(t_from)
    out = {"t_from_s": float(t_from)}
    if not np.any(sel):
        return out | {k: float("nan") for k in ("ape_p", "ape_rms", "rpe_p", "rpe_rms", "ke_p", "ke_rms")}
    sBR = np.asarray(result.sigma_BR, dtype=float)[sel]
    ape = ape_arcsec(sBR)
    rpe = rpe_arcsec(t[sel], 4.0 * sBR / ARCSEC, win)
    out.update(ape_p=percentile_stats(ape, q), ape_rms=float(np.sqrt(np.mean(ape**2))),
               rpe_p=percentile_stats(rpe, q), rpe_rms=float(np.sqrt(np.mean(rpe**2))))
    nav = getattr(result, "navigation", None)
    if nav is not None:
        ke = np.linalg.norm(nav["knowledge_error_arcsec"][sel], axis=1)
        out.update(ke_p=percentile_stats(ke, q), ke_rms=float(np.sqrt(np.mean(ke**2))))
    else:
        out.update(ke_p=float("nan"), ke_rms=float("nan"))
    return out
