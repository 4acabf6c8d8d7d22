"""Campaign figures (matplotlib). Every function takes ``ax=None`` / ``fig=None`` and returns
``(fig, ax)``; nothing is shown or saved here.

* :func:`plot_metric_cdf`: empirical CDF of a metric (settling time) per variant;
* :func:`plot_success_rates`: success rate per variant with its Wilson interval;
* :func:`plot_metric_vs_parameters`: a metric against every dispersed value;
* :func:`plot_error_envelopes`: percentile envelopes of the attitude error over time.

Runs whose metric is ``inf`` (never settled) or that failed are part of the
denominator of the CDF, which therefore stays below 1 when some runs never
settle; in scatter plots they are drawn as ``x`` on the top edge.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .stats import VariantSummary, ecdf

__all__ = ["plot_metric_cdf", "plot_success_rates", "plot_metric_vs_parameters", "plot_error_envelopes",
           "scatter_style",
           "dispersed_columns"]



def metric_label(metric: str) -> str:
    """``"settle_time [s]"``-style axis label for a metric name (the unit of :func:`flexsat.metrics.metric_unit`;
    none when unknown or dimensionless)."""
    from flexsat.metrics import metric_unit

    unit = metric_unit(metric)
    return f"{metric} [{unit}]" if unit and unit != "-" else metric


def _new(ax=None, figsize=(6.4, 4.0)):
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.add_subplot()


def _colors(variants):
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return {v: cmap(i % 10) for i, v in enumerate(variants)}


def _variants(df, variants):
    return list(variants) if variants is not None else list(dict.fromkeys(df["variant"]))


def plot_metric_cdf(df, metric: str = "settle_time", *, variants: Sequence[str] | None = None, ax=None,
                    xlabel: str | None = None):
    """Empirical CDF of ``metric.<metric>`` per variant over its valid (ok + failed) runs."""
    fig, ax = _new(ax)
    col = f"metric.{metric}"
    vs = _variants(df, variants)
    colors = _colors(vs)
    for v in vs:
        sub = df[(df["variant"] == v) & (df["status"] != "invalid")]
        ok = sub[sub["status"] == "ok"]
        x = ok[col].to_numpy(dtype=float) if col in ok.columns else np.zeros(0)
        xs, ps = ecdf(x, n_total=len(sub))
        if xs.size:
            ax.step(np.concatenate([[xs[0]], xs]), np.concatenate([[0.0], ps]), where="post",
                    color=colors[v], label=f"{v} (n = {len(sub)})")
        else:
            ax.plot([], [], color=colors[v], label=f"{v} (n = {len(sub)}, none finite)")
    ax.set_xlabel(xlabel or metric_label(metric))
    ax.set_ylabel("fraction of runs")
    ax.set_ylim(0.0, 1.02)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize="small")
    ax.set_title(f"Empirical CDF of {metric}")
    return fig, ax


def plot_success_rates(summaries: Sequence[VariantSummary], *, ax=None):
    """Bars of the success rate per variant with Wilson 95 % error bars."""
    fig, ax = _new(ax, (5.0, 3.5))
    names = [s.variant for s in summaries]
    colors = _colors(names)
    rate = np.array([s.success_rate for s in summaries], dtype=float)
    lo = np.array([s.ci_low for s in summaries], dtype=float)
    hi = np.array([s.ci_high for s in summaries], dtype=float)
    x = np.arange(len(names))
    rate, lo, hi = 100.0 * rate, 100.0 * lo, 100.0 * hi
    ax.bar(x, np.nan_to_num(rate), color=[colors[n] for n in names], alpha=0.8)
    ax.errorbar(x, rate, yerr=[rate - lo, hi - rate], fmt="none", ecolor="k", capsize=4)
    ax.set_xticks(x, names)
    ax.set_ylim(0.0, 105.0)
    ax.set_ylabel("success rate (%, Wilson 95 %)")
    ax.grid(True, axis="y", alpha=0.3)
    return fig, ax


def dispersed_columns(df, *, derived: bool = False) -> list[str]:
    """The ``disp.*`` columns that actually vary in ``df``.

    Unless ``derived``, the attitude's axis and MRP components, the components of a
    random-direction body rate (its magnitude stays), the elements of a row drawn by a choice (its ``.choice``
    index stays) and a column equal to one already listed
    (``error_angle_deg`` of a ``random_axis`` attitude) are left out.
    """
    cols, seen = [], []
    names = set(df.columns)
    for c in df.columns:
        if not c.startswith("disp."):
            continue
        if not derived and (".axis_" in c or ".sigma_" in c):
            continue
        if not derived and c.rsplit(".", 1)[-1] in "xyz" and c.rsplit(".", 1)[0] + ".magnitude" in names:
            continue
        if not derived and c.endswith("]") and "[" in c and c[:c.rindex("[")] + ".choice" in names:
            continue  # an element of a drawn row: its index column (.choice) says which row
        x = df[c].to_numpy(dtype=float)
        fin = x[np.isfinite(x)]
        if not fin.size or np.ptp(fin) == 0:
            continue
        if not derived and any(np.allclose(x, y, rtol=1e-9, atol=0.0, equal_nan=True) for y in seen):
            continue
        cols.append(c)
        seen.append(x)
    return cols


def plot_metric_vs_parameters(df, metric: str = "settle_time", *, params: Sequence[str] | None = None,
                              variants: Sequence[str] | None = None, ncols: int = 4, fig=None):
    """Scatter of ``metric`` (ok runs) against each dispersed value; one panel per parameter.

    Readable at a few hundred runs: the marker size and opacity fall with the number of points per variant
    (:func:`scatter_style`), each variant gets its binned median as a line (gid ``"median"``: ten bins of equal
    count), a discrete parameter (a choice, at most ten distinct values) is spread a little about each value,
    and a metric spanning more than two decades of positive values is drawn on a log scale.

    Returns ``(fig, axes)`` with ``axes`` a flat list.
    """
    from matplotlib.figure import Figure

    params = list(params) if params is not None else dispersed_columns(df)
    vs = _variants(df, variants)
    colors = _colors(vs)
    n = max(1, len(params))
    ncols = min(ncols, n)
    nrows = int(np.ceil(n / ncols))
    if fig is None:
        fig = Figure(figsize=(max(2.8 * ncols, 4.5), 2.2 * nrows + 0.6), layout="constrained")
    axes = list(np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel())
    col = f"metric.{metric}"
    units = dict(getattr(df, "attrs", {}).get("units", {}))
    ok = df[df["status"] == "ok"]
    y_all = ok[col].to_numpy(dtype=float) if col in ok.columns else np.zeros(0)
    fin = y_all[np.isfinite(y_all)]
    top = (fin.max() * 1.05 if fin.size else 1.0) if fin.size else 1.0
    for ax, p in zip(axes, params):
        for v in vs:
            sub = ok[ok["variant"] == v]
            if col not in sub.columns or p not in sub.columns:
                continue
            x = sub[p].to_numpy(dtype=float)
            y = sub[col].to_numpy(dtype=float)
            f = np.isfinite(y) & np.isfinite(x)
            size, alpha = scatter_style(int(f.sum()))
            levels = np.unique(x[np.isfinite(x)])
            discrete = 1 < levels.size <= 10
            xs = x
            if discrete:  # a choice: spread the points about each value, a fixed pattern (reproducible figures)
                step = float(np.min(np.diff(levels)))
                xs = x + 0.15 * step * np.sin(np.arange(x.size) * 2.399963)
            ax.scatter(xs[f], y[f], s=size, alpha=alpha, color=colors[v], label=f"{v} (n = {int(f.sum())})",
                       rasterized=True, linewidths=0)
            if f.sum() >= 20:
                bx, by = _binned_median(x[f], y[f], levels if discrete else None)
                ax.plot(bx, by, color=colors[v], linewidth=1.4, gid="median")
            inf = np.isinf(y)
            if inf.any():
                ax.scatter(xs[inf], np.full(inf.sum(), top), marker="x", s=14, color=colors[v])
        ax.set_xlabel(_unit_label(p.removeprefix("disp."), units.get(p, "")), fontsize="small")
        ax.set_ylabel(metric_label(metric), fontsize="small")
        if fin.size and fin.min() > 0 and fin.max() / fin.min() > 100.0:
            ax.set_yscale("log")
        ax.tick_params(labelsize="x-small")
        ax.grid(True, alpha=0.3)
    for ax in axes[len(params):]:
        ax.set_visible(False)
    if params:
        axes[0].legend(fontsize="x-small")
    else:
        axes[0].text(0.5, 0.5, "no dispersed parameter", ha="center", va="center", transform=axes[0].transAxes)
    fig.suptitle(f"{metric} against the dispersed values\n(lines: binned medians; x: never settled)",
                 fontsize="medium")
    return fig, axes


def scatter_style(n: int) -> tuple[float, float]:
    """``(marker size in pt^2, alpha)`` for ``n`` points of one variant: 16 and 0.8 up to 25 points, falling as
    ``1 / sqrt(n)`` to 3 and 0.15, so that a few hundred runs show their density rather than a blot."""
    k = np.sqrt(25.0 / max(int(n), 1))
    return float(np.clip(16.0 * k, 3.0, 16.0)), float(np.clip(0.8 * k, 0.15, 0.8))


def _binned_median(x: np.ndarray, y: np.ndarray, levels=None) -> tuple[np.ndarray, np.ndarray]:
    """Median of ``y`` per value of a discrete ``x`` (``levels``), else in ten bins of equal count."""
    if levels is not None:
        keep = [lv for lv in levels if np.any(x == lv)]
        return np.asarray(keep), np.array([np.median(y[x == lv]) for lv in keep])
    order = np.argsort(x, kind="stable")
    bins = np.array_split(order, min(10, max(1, x.size // 5)))
    return np.array([np.median(x[b]) for b in bins]), np.array([np.median(y[b]) for b in bins])


def _unit_label(name: str, unit: str) -> str:
    return f"{name} ({unit})" if unit and unit != "-" else name


def plot_error_envelopes(trajectories: dict, *, q: Sequence[float] = (5, 50, 95), ax=None,
                         column: str = "att_error_deg", log: bool = True):
    """Percentile envelopes over time of ``column`` per variant.

    ``trajectories``: ``{variant: [DataFrame with 't' and column, ...]}``. Every run is
    interpolated on the time grid of the first; the band is ``q[0]..q[-1]``, the line the middle
    percentile.
    """
    fig, ax = _new(ax)
    colors = _colors(list(trajectories))
    for v, frames in trajectories.items():
        frames = [f for f in frames if f is not None and column in f.columns and "t" in f.columns]
        if not frames:
            continue
        t = frames[0]["t"].to_numpy(dtype=float)
        Y = np.vstack([np.interp(t, f["t"].to_numpy(dtype=float), f[column].to_numpy(dtype=float)) for f in frames])
        P = np.nanpercentile(Y, list(q), axis=0)
        ax.fill_between(t, P[0], P[-1], color=colors[v], alpha=0.25, linewidth=0)
        ax.plot(t, P[len(q) // 2], color=colors[v], label=f"{v} (n = {len(frames)})")
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("attitude error [deg]")
    ax.set_title(f"Attitude error envelopes: median and {q[0]:g} to {q[-1]:g} percentiles")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return fig, ax
