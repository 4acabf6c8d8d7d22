"""Figures of verification results: the search's margin history, margin distributions, margin vs parameters.

Each function takes ``ax=None`` (or ``fig=None``), returns ``(fig, axes)`` and never shows or saves a figure.
"""

from __future__ import annotations

import numpy as np

from .requirements import MARGIN_PREFIX

__all__ = ["plot_margin_history", "plot_margin_distributions", "plot_margin_vs_parameters"]


def plot_margin_history(falsification, ax=None, **style):
    """The objective (smallest dimensionless margin) of each search run and its running minimum."""
    import matplotlib.pyplot as plt

    fig, ax = (plt.subplots(figsize=(7, 3.5)) if ax is None else (ax.figure, ax))
    h = falsification.history()
    n = np.arange(1, h.shape[0] + 1)
    ax.plot(n, h[:, 0], "o", ms=3, alpha=0.6, label="run", **style)
    ax.step(n, h[:, 1], where="post", label="best so far")
    ax.axhline(0.0, color="k", lw=0.8)
    f = falsification.first_counterexample
    if f is not None:
        ax.axvline(f.number, color="C3", ls="--", lw=0.8, label=f"first counterexample (run {f.number})")
    ax.set_xlabel("search run")
    ax.set_ylabel("smallest margin / scale (-)")
    ax.set_title(f"falsification of {falsification.campaign} ({falsification.variant})")
    ax.legend(fontsize=8)
    return fig, ax


def plot_margin_distributions(df, requirements, variants, fig=None):
    """One panel per requirement: the empirical CDF of its margin per variant (runs that ran); 0 marked."""
    import matplotlib.pyplot as plt

    reqs = list(requirements)
    fig = fig or plt.figure(figsize=(7, 2.6 * max(1, len(reqs))))
    axes = fig.subplots(len(reqs), 1, squeeze=False)[:, 0] if reqs else []
    for ax, r in zip(axes, reqs):
        col = f"metric.{MARGIN_PREFIX}{r['name']}"
        for v in variants:
            sub = df[(df["variant"] == v) & (df["status"] != "invalid")]
            if col not in sub:
                continue
            m = np.sort(np.where(np.isnan(sub[col].to_numpy(float)), -np.inf, sub[col].to_numpy(float)))
            if m.size:
                ax.step(m, np.arange(1, m.size + 1) / m.size, where="post", label=v)
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_xlabel(f"margin of {r['name']} ({r.get('unit') or '-'}); {r['formula']}")
        ax.set_ylabel("fraction of runs")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig, axes


def plot_margin_vs_parameters(df, requirement: str, variants, unit: str = "", fig=None):
    """The margin of ``requirement`` against each dispersed column (``disp.*``), one panel each, per variant."""
    import matplotlib.pyplot as plt

    cols = [c for c in df.columns if c.startswith("disp.") and df[c].nunique() > 1]
    cols = [c for c in cols if not c.split(".")[-1].startswith(("sigma_", "axis_"))] or cols
    ncol = 3
    nrow = max(1, int(np.ceil(len(cols) / ncol)))
    fig = fig or plt.figure(figsize=(10, 2.8 * nrow))
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    col = f"metric.{MARGIN_PREFIX}{requirement}"
    for ax, c in zip(axes, cols):
        for v in variants:
            sub = df[(df["variant"] == v) & (df["status"] != "invalid")]
            if col in sub:
                ax.plot(sub[c], sub[col], ".", ms=3, alpha=0.6, label=v)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xlabel(c.removeprefix("disp."))
        ax.set_ylabel(f"margin ({unit or '-'})")
    for ax in axes[len(cols):]:
        ax.set_visible(False)
    if cols:
        axes[0].legend(fontsize=7)
    fig.suptitle(f"margin of {requirement} against the dispersed values")
    fig.tight_layout()
    return fig, axes
