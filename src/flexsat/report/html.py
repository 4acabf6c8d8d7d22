"""Self-contained HTML report: tables, base64-embedded PNG figures, deviations, provenance.

:func:`render_report` returns one HTML string with no external resource (no
scripts, no stylesheets, no remote images): every figure is a ``data:image/png;base64``
URI. The CLI writes it as ``report.html``.
"""

from __future__ import annotations

import base64
import html
import json
import math
from typing import Mapping, Sequence

from flexsat.report import deviations as DEV
from flexsat.report.paper_data import COLUMNS
from flexsat.report.tables import ReproTable, disagreements, format_value

__all__ = ["table_to_html", "render_report", "png_data_uri"]

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#1b1b1b;line-height:1.45}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}h3{margin-top:1.4em}
table{border-collapse:collapse;margin:.8em 0;font-size:.86em}th,td{border:1px solid #c8c8c8;padding:.25em .5em;
text-align:right;vertical-align:top}th{background:#f0f0f0;text-align:center}td.l,th.l{text-align:left}
tr.src-paper td{background:#fff8e6}tr.src-bound td{background:#eef5ff;color:#334}tr.nr td{background:#fdecec}
figure{margin:1.6em 0;padding:0}figure img{max-width:100%;height:auto;border:1px solid #ddd}
figcaption{font-size:.9em;color:#333;margin-top:.3em}code{background:#f4f4f4;padding:0 .2em}
.dev dl{display:grid;grid-template-columns:6em 1fr;gap:.15em .8em;margin:.3em 0 1em}.dev dt{font-weight:600}
.dev dd{margin:0}.note{color:#444;font-size:.9em}.tag{font-size:.8em;color:#555}
"""


def png_data_uri(png: bytes) -> str:
    """``data:image/png;base64,...`` for PNG bytes (checks the PNG signature)."""
    if not png.startswith(b"\x89PNG\r\n\x1a\n"):
        raise ValueError("not a PNG image (bad signature)")
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _e(s) -> str:
    return html.escape(str(s), quote=True)


_HEAD = ("φ", "θ", "ψ", "max torque (N m)", "η₁", "η₂", "η₃", "η₁", "η₂", "η₃")


def table_to_html(table: ReproTable) -> str:
    """HTML of a reproduced table (same cells as :func:`flexsat.report.tables.to_markdown`)."""
    out = [f'<section class="table" id="{_e(table.key)}"><h3>{_e(table.title)}</h3><p class="note">{_e(table.caption)}</p>',
           "<table><thead><tr><th class=l rowspan=2>case</th><th class=l rowspan=2>source</th>"
           "<th colspan=3>Euler settling (s)</th><th rowspan=2>max torque (N m)</th>"
           "<th colspan=3>max vibration (kg<sup>1/2</sup> m)</th><th colspan=3>vibration settling (s)</th></tr><tr>"
           + "".join(f"<th>{h}</th>" for i, h in enumerate(_HEAD) if i != 3) + "</tr></thead><tbody>"]
    for r in table.rows:
        cls = f"src-{r.source}" + ("" if r.reproducible else " nr")
        cells = [f"<td class=l>{_e(r.case)}</td>", f"<td class=l>{_e(r.label)}</td>"]
        for k in COLUMNS:
            v = r.values.get(k)
            txt = format_value(k, v, r.t_final)
            if k == "max_torque" and r.source == "flexsat":
                txt += f" ({format_value(k, r.values.get('max_torque_delivered'))} delivered)"
            cells.append(f"<td>{_e(txt)}</td>")
        out.append(f'<tr class="{cls}">' + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    fx = [r for r in table.rows if r.source == "flexsat"]
    if fx:
        out.append("<table><thead><tr><th class=l>case</th><th class=l>run</th><th>settling, 0.1° band φ / θ / ψ (s)</th>"
                   "<th>settling ÷ bound φ / θ / ψ</th><th>torque limit breached</th><th>final error (deg)</th>"
                   "<th>‖h_w(T)‖ (N m s)</th></tr></thead><tbody>")
        for r in fx:
            v = r.values
            band = " / ".join(format_value(k, v[k], r.t_final) for k in ("settle_abs_phi", "settle_abs_theta", "settle_abs_psi"))
            ratios = []
            for a, b in (("settle_phi", "bound_phi"), ("settle_theta", "bound_theta"), ("settle_psi", "bound_psi")):
                ratios.append(f"{v[a] / v[b]:.2f}" if math.isfinite(v[a]) and math.isfinite(v[b]) and v[b] > 0 else "∞")
            out.append(f'<tr class="{"" if r.reproducible else "nr"}"><td class=l>{_e(r.case)}</td><td class=l>{_e(r.run)}</td>'
                       f"<td>{_e(band)}</td><td>{_e(' / '.join(ratios))}</td>"
                       f"<td>{_e(format_value('torque_limit_breach', v['torque_limit_breach']))}</td>"
                       f"<td>{_e(format_value('final_error_deg', v['final_error_deg']))}</td>"
                       f"<td>{_e(format_value('final_hw_norm', v['final_hw_norm']))}</td></tr>")
        out.append("</tbody></table>")
    notes = list(table.notes) + [f"{r.case}: {r.note}" for r in table.rows if r.note]
    if notes:
        out.append("<ul class=note>" + "".join(f"<li>{_e(n)}</li>" for n in notes) + "</ul>")
    out.append("</section>")
    return "\n".join(out)


def _momentum_html(rows: Sequence[Mapping]) -> str:
    out = ["<table><thead><tr><th class=l>run</th><th>T (s)</th><th>G h_w(T) (N m s)</th>"
           "<th>C_BN(H_N(0) + ∫C_BNᵀd dt) (N m s)</th><th>‖difference‖ (N m s)</th><th>relative</th>"
           "<th>‖ω(T)‖ (rad/s)</th></tr></thead><tbody>"]
    for r in rows:
        hw = ", ".join(f"{r[f'hw_{i}']:.4g}" for i in (1, 2, 3))
        ex = ", ".join(f"{r[f'expected_{i}']:.4g}" for i in (1, 2, 3))
        out.append(f"<tr><td class=l>{_e(r['label'])}</td><td>{r['t_final']:g}</td><td>[{_e(hw)}]</td><td>[{_e(ex)}]</td>"
                   f"<td>{r['residual']:.3g}</td><td>{r['rel_residual']:.2e}</td><td>{r['omega_norm']:.2e}</td></tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def render_report(
    *,
    tables: Sequence[ReproTable],
    figures: Sequence[tuple[str, bytes, str, str]],
    momentum: Sequence[Mapping] = (),
    runs: Sequence[tuple[str, str, str]] = (),
    provenance: Mapping | None = None,
    title: str = "flexsat: reproduction of the paper's Tables 2-4 and Figs. 4-22",
    banner: str = "",
) -> str:
    """The whole report as one HTML string.

    Parameters
    ----------
    tables : the reproduced tables, in order.
    figures : ``(name, png_bytes, caption, group)`` per figure, in order; figures of one group
        are listed under one heading.
    momentum : rows of :func:`flexsat.report.reproduce.momentum_summary`.
    runs : ``(key, label, purpose)`` per run, for the scenario list.
    provenance : the provenance record (printed as JSON at the end).
    banner : a highlighted line under the title (e.g. the quick-mode warning).
    """
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>", f"<h1>{_e(title)}</h1>"]
    if banner:
        parts.append(f'<p class="note"><strong>{_e(banner)}</strong></p>')
    parts.append(
        "<p>Salehipour, Malekzadeh and Mortazavi, “Hybrid Fault-Tolerant Controller Based Nonlinear Model Predictive "
        "Control For a Flexible Satellite”, reproduced by flexsat. Every flexsat number sits beside the paper's "
        "printed number (rows marked <em>paper</em>) and the rigid time-optimal bound (rows marked <em>bound</em>). "
        "The paper's tables contradict one another and some of its cases are physically impossible; see "
        '<a href="#deviations">Deviations from the paper</a>.</p>')
    parts.append('<nav><ul><li><a href="#tables">Tables</a></li><li><a href="#figures">Figures</a></li>'
                 '<li><a href="#momentum">Momentum ledger</a></li><li><a href="#deviations">Deviations from the paper</a>'
                 '</li><li><a href="#provenance">Provenance</a></li></ul></nav>')
    if runs:
        parts.append("<h2 id=runs>Runs</h2><table><thead><tr><th class=l>run</th><th class=l>legend label</th>"
                     "<th class=l>used for</th></tr></thead><tbody>"
                     + "".join(f"<tr><td class=l><code>{_e(k)}</code></td><td class=l>{_e(lab)}</td><td class=l>{_e(p)}</td></tr>"
                               for k, lab, p in runs) + "</tbody></table>")
    parts.append('<h2 id="tables">Tables</h2>')
    parts += [table_to_html(t) for t in tables]
    dis = disagreements(tables)
    if dis:
        parts.append("<h3>Where flexsat and the paper differ most</h3><p class=note>Cells of the reproducible rows with "
                     "the largest ratio flexsat ÷ paper (either way). The paper's tables contradict each other "
                     '(<a href="#dev-12-26">§12 #26</a>), so none of these is a target.</p>'
                     "<table><thead><tr><th class=l>table</th><th class=l>case</th><th class=l>column</th>"
                     "<th>flexsat</th><th>paper</th><th>flexsat ÷ paper</th></tr></thead><tbody>")
        for d in dis:
            parts.append(f"<tr><td class=l>{_e(d['table'])}</td><td class=l>{_e(d['case'])}</td>"
                         f"<td class=l>{_e(d['column'])}</td><td>{_e(format_value(d['column'], d['flexsat'], d['t_final']))}</td>"
                         f"<td>{_e(format_value(d['column'], d['paper']))}</td><td>{d['ratio']:.3g}</td></tr>")
        parts.append("</tbody></table>")
    parts.append('<h2 id="figures">Figures</h2>')
    group = None
    for name, png, caption, grp in figures:
        if grp != group:
            parts.append(f"<h3>{_e(grp)}</h3>")
            group = grp
        parts.append(f'<figure id="{_e(name)}"><img src="{png_data_uri(png)}" alt="{_e(name)}">'
                     f"<figcaption><strong>{_e(name)}.png</strong> — {_e(caption)}</figcaption></figure>")
    if momentum:
        parts.append('<h2 id="momentum">Momentum ledger</h2><p>At rest all of the body momentum '
                     "H_B = C_BN H_N sits in the wheels, and H_N changes only by the disturbance's impulse "
                     "(docs/deviations.md §13 #1). S0 (d = 0, H_N(0) = 0): the wheels return to zero. S3b (A_d = 2): they end on "
                     "the ledger, which no controller can dump.</p>")
        parts.append(_momentum_html(momentum))
    parts.append(DEV.to_html(heading_level=2))
    if provenance is not None:
        parts.append('<h2 id="provenance">Provenance</h2><pre>'
                     + _e(json.dumps(provenance, indent=2, sort_keys=True, allow_nan=True)) + "</pre>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
