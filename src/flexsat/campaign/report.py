"""The campaign HTML report: one self-contained page (figures embedded as base64 PNG).

:func:`build_report_html` returns the page as a string; the CLI writes it.
"""

from __future__ import annotations

import base64
import html
import io
import math
from typing import Sequence

from .stats import VariantSummary

__all__ = ["figure_to_png", "figure_to_data_uri", "build_report_html"]


def figure_to_png(fig, dpi: int = 110) -> bytes:
    """PNG bytes of a matplotlib figure (Agg canvas)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def figure_to_data_uri(fig, dpi: int = 110) -> str:
    """``data:image/png;base64,...`` of a figure."""
    return "data:image/png;base64," + base64.b64encode(figure_to_png(fig, dpi)).decode("ascii")


def _fmt(x) -> str:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return html.escape(str(x))
    if math.isnan(x):
        return "&ndash;"
    if math.isinf(x):
        return "&infin;" if x > 0 else "&minus;&infin;"
    return f"{x:.4g}"


def _pct(x) -> str:
    """A fraction as a percentage, ``"97.5 %"``."""
    try:
        x = float(x)
    except (TypeError, ValueError):
        return html.escape(str(x))
    return "&ndash;" if math.isnan(x) else f"{100.0 * x:.1f} %"


def _shown_path(path, full: bool) -> str:
    """The campaign file's name (``full``: the path as recorded)."""
    import os

    if path is None:
        return "None"
    return str(path) if full else os.path.basename(str(path).rstrip("/\\")) or str(path)


def _table(headers: Sequence[str], rows: Sequence[Sequence], cls: str = "") -> str:
    h = "".join(f"<th>{html.escape(str(c))}</th>" for c in headers)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f'<table class="{cls}"><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>'


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,sans-serif;margin:2em auto;max-width:1100px;color:#222;padding:0 1em}
h1{font-size:1.6em}h2{font-size:1.25em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.85em}td,th{border:1px solid #ccc;padding:.25em .5em;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}
pre{background:#f7f7f7;padding:.8em;overflow-x:auto;font-size:.8em}
figure{margin:1em 0}figure img{max-width:100%}figcaption{font-size:.85em;color:#555}
.small{font-size:.85em;color:#555}
"""


def build_report_html(provenance: dict, summaries: Sequence[VariantSummary], *, figures: Sequence[tuple] = (),
                      worst: dict | None = None, errors: Sequence[tuple] = (), dpi: int = 110,
                      full_paths: bool = False) -> str:
    """The report page.

    Parameters
    ----------
    provenance : the folder's ``provenance.json``.
    summaries : per-variant statistics (:func:`flexsat.campaign.stats.summarize`).
    figures : ``[(caption, matplotlib Figure), ...]``, embedded in order.
    worst : ``{variant: DataFrame}`` of the worst runs (index, status, metrics, dispersed values).
    errors : ``[(variant, status, message, count), ...]`` of failed and invalid rows.
    full_paths : show the campaign file's path as recorded; by default its file name only (a report is shared;
        the full path stays in ``provenance.json``).
    """
    camp = provenance.get("campaign", {})
    name = html.escape(str(camp.get("name", "campaign")))
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>flexsat campaign {name}</title>"
             f"<style>{_CSS}</style></head><body>", f"<h1>Monte Carlo campaign <code>{name}</code></h1>"]
    if camp.get("description"):
        parts.append(f"<p>{html.escape(camp['description'])}</p>")
    sessions = provenance.get("sessions", [])
    last = sessions[-1] if sessions else {}
    meta = [
        ("base scenario", camp.get("scenario")), ("runs", camp.get("runs")), ("master seed", provenance.get("master_seed")),
        ("flexsat", provenance.get("flexsat_version")), ("created (UTC)", provenance.get("created_utc")),
        ("last session", f"{last.get('started_utc')} to {last.get('finished_utc')}, {last.get('executor')}"),
        ("fingerprint", provenance.get("fingerprint")),
        ("campaign file", f"{_shown_path(provenance.get('campaign_file', {}).get('path'), full_paths)} "
                          f"(sha256 {provenance.get('campaign_file', {}).get('sha256', '')[:16]}...)"),
        ("platform", provenance.get("platform", {}).get("platform")),
        ("seeding", provenance.get("seeding")),
    ]
    parts.append(_table(["item", "value"], [(html.escape(k), html.escape(str(v))) for k, v in meta], "meta"))
    crit = camp.get("success", [])
    parts.append("<h2>Success criteria</h2><p>" + (
        "A run succeeds when it is <code>ok</code> and " + ", ".join(f"<code>{html.escape(c)}</code>" for c in crit)
        if crit else "No criteria: every <code>ok</code> run succeeds.") +
        ". Rates are over valid runs (ok + failed) with Wilson 95 % intervals; invalid dispersed cases are "
        "counted apart.</p>")
    metrics = list(dict.fromkeys(m for s in summaries for m in s.percentiles))
    from flexsat.metrics import metric_unit

    def unit(m):
        u = metric_unit(m)
        return f" ({u})" if u and u != "-" else ""

    headers = ["variant", "valid", "ok", "failed", "invalid", "success", "success rate", "95 % CI"] + [
        f"{m}{unit(m)} p5 / p50 / p95" for m in metrics]
    rows = []
    for s in summaries:
        row = [html.escape(s.variant), s.n_valid, s.n_ok, s.n_failed, s.n_invalid, s.n_success,
               _pct(s.success_rate), f"[{_pct(s.ci_low)}, {_pct(s.ci_high)}]"]
        row += [" / ".join(_fmt(x) for x in s.percentiles.get(m, ())) for m in metrics]
        rows.append(row)
    parts.append("<h2>Summary per variant</h2>" + _table(headers, rows))
    if figures:
        parts.append("<h2>Figures</h2>")
        for caption, fig in figures:
            parts.append(f"<figure><img alt='{html.escape(caption)}' src='{figure_to_data_uri(fig, dpi)}'>"
                         f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    if worst:
        k = max((len(w) for w in worst.values()), default=0)
        parts.append(f"<h2>Worst runs</h2><p class='small'>Up to {k} per variant (output.worst of the campaign file): "
                     "failed runs first, then by the ranking metric.</p>")
        for v, wdf in worst.items():
            cols = [c + unit(c[len("metric."):]) if c.startswith("metric.") else c for c in wdf.columns]
            parts.append(f"<h3>{html.escape(v)}</h3>")
            parts.append(_table(cols, [[_fmt(x) if not isinstance(x, str) else html.escape(x) for x in r]
                                       for r in wdf.itertuples(index=False)]))
    if errors:
        parts.append("<h2>Failed and invalid runs</h2>")
        parts.append(_table(["variant", "status", "message", "count"],
                            [(html.escape(v), html.escape(s), html.escape(m or ""), c) for v, s, m, c in errors]))
    parts.append("<h2>Campaign file</h2><pre>" + html.escape(provenance.get("campaign_file", {}).get("text", ""))
                 + "</pre>")
    parts.append("<p class='small'>Generated by <code>flexsat campaign-report</code>.</p></body></html>")
    return "\n".join(parts)
