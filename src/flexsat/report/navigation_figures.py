"""Figures of a run flown on estimates: estimation errors with their 3-sigma bounds, pointing-error spectrum.

Same form as :mod:`flexsat.report.figures`: ``plot_x(result, ax=None, **style) -> (fig, axes)``, no pyplot.
"""

from __future__ import annotations

import numpy as np

from flexsat.navigation.sensors import ARCSEC
from flexsat.report.figures import RC, _axes, _finish, _label, _line_kw, _style, _styled, _t_final, figure_legend

__all__ = ["plot_estimation_errors", "plot_pointing_spectrum"]


def _nav(result):
    nav = getattr(result, "navigation", None)
    if nav is None:
        raise ValueError("the result has no estimates (navigation.mode = \"truth\"): nothing to plot")
    return nav


@_styled
def plot_estimation_errors(result, ax=None, **style):
    """Knowledge error per body axis (arcsec) and the first mode's ``eta_hat - eta``, each with the filter's
    ``+-3 sigma`` (4 rows)."""
    nav = _nav(result)
    st = _style(style)
    fig, axes, new = _axes(ax, 4)
    t = result.t
    ke = nav["knowledge_error_arcsec"]
    s3 = 3.0 * np.sqrt(nav["P_att_beta_diag"][:, :3]) / ARCSEC
    for i in range(3):
        a = axes[i, 0]
        a.plot(t, ke[:, i], label=_label(st, "error"), **_line_kw(st))
        a.plot(t, s3[:, i], label=_label(st, "+-3 sigma"), **_line_kw(st, linestyle=":"))
        a.plot(t, -s3[:, i], **_line_kw(st, linestyle=":"))
    e1 = nav["eta_hat"][:, 0] - result.eta[:, 0]
    nm = result.eta.shape[1]
    s31 = 3.0 * np.sqrt(nav["P_modal_diag"][:, 0]) if nm else np.zeros_like(t)
    a = axes[3, 0]
    a.plot(t, e1, **_line_kw(st))
    a.plot(t, s31, **_line_kw(st, linestyle=":"))
    a.plot(t, -s31, **_line_kw(st, linestyle=":"))
    _finish(fig, axes, ["x (arcsec)", "y (arcsec)", "z (arcsec)", "eta_1 error (kg^1/2 m)"], _t_final(result), new)
    return fig, axes


@_styled
def plot_pointing_spectrum(result, ax=None, *, t_from: float = 0.0, **style):
    """Welch power spectral density of the per-axis pointing error ``4 sigma_BR`` (arcsec^2/Hz) over
    ``t >= t_from`` (1 row, log-log)."""
    from scipy.signal import welch

    st = _style(style)
    fig, axes, new = _axes(ax, 1, height=2.4)
    t = result.t
    sel = t >= t_from
    e = 4.0 * np.asarray(result.sigma_BR)[sel] / ARCSEC
    fs = 1.0 / float(np.median(np.diff(t))) if t.size > 1 else 1.0
    a = axes[0, 0]
    for i, name in enumerate("xyz"):
        f, p = welch(e[:, i], fs=fs, nperseg=min(1024, e.shape[0]))
        a.loglog(f[1:], p[1:], label=_label(st, name), **_line_kw(st, linestyle=("-", "--", ":")[i]))
    import matplotlib

    with matplotlib.rc_context(RC):
        a.set_xlabel("frequency (Hz)")
        a.set_ylabel("PSD (arcsec^2/Hz)")
        a.grid(True, alpha=RC["grid.alpha"], linewidth=RC["grid.linewidth"])
        figure_legend(fig)
    return fig, axes
