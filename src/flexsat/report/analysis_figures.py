"""Figures and tables of ``flexsat analyze`` (docs/analysis.md): Bode and Nichols plots of the broken loops with
the flexible modes marked, the margin and pole tables (Markdown, CSV) and a self-contained HTML report."""

from __future__ import annotations

import html

import numpy as np

from flexsat.analysis.margins import AnalysisResult, frequency_grid

__all__ = ["plot_bode", "plot_nichols", "margins_markdown", "margins_csv", "poles_markdown", "render_analysis_html"]


def _resp(lm, modes):
    w = frequency_grid(lm.loop.dt, modes)
    H = lm.loop.frequency_response(w)[:, 0, 0]
    return w, H


def _mark_modes(ax, modes):
    for k, wf in enumerate(modes):
        ax.axvline(wf, color="0.6", ls=":", lw=0.8)
        ax.text(wf, 1.0, f" mode {k + 1}", transform=ax.get_xaxis_transform(), fontsize=7, color="0.4",
                va="top", rotation=90)


def plot_bode(res: AnalysisResult, where: str = "input", ax=None):
    """Bode magnitude and phase of every loop broken at ``where`` (``input``: actuators, ``output``: sensors),
    the structural modes as dotted lines; returns ``(fig, axes)``."""
    import matplotlib.pyplot as plt

    if ax is None:
        fig, ax = plt.subplots(2, 1, figsize=(6.8, 4.6), sharex=True)
    else:
        fig = ax[0].figure
    for lm in res.loops:
        if lm.where != where:
            continue
        w, H = _resp(lm, res.modes)
        ax[0].semilogx(w, 20 * np.log10(np.abs(H)), lw=1.0, label=lm.name)
        ax[1].semilogx(w, np.degrees(np.unwrap(np.angle(H))), lw=1.0)
    ax[0].axhline(0.0, color="k", lw=0.6)
    ax[1].axhline(-180.0, color="k", lw=0.6)
    for a in ax:
        _mark_modes(a, res.modes)
        a.grid(True, which="both", alpha=0.3)
    ax[0].set_ylabel("|L| (dB)")
    ax[1].set_ylabel("arg L (deg)")
    ax[1].set_xlabel("frequency (rad/s)")
    ax[0].legend(fontsize=7, loc="best")
    ax[0].set_title(f"{res.kind}: loop broken at the {'actuators' if where == 'input' else 'sensors'}", fontsize=9)
    fig.tight_layout()
    return fig, ax


def plot_nichols(res: AnalysisResult, where: str = "input", ax=None):
    """Nichols chart (gain in dB against phase in deg, phase wrapped to [-360, 0]) of the loops broken at
    ``where``, the critical point (-180 deg, 0 dB) and each mode's peak marked; returns ``(fig, ax)``."""
    import matplotlib.pyplot as plt

    if ax is None:
        fig, ax = plt.subplots(figsize=(6.0, 4.6))
    else:
        fig = ax.figure
    for lm in res.loops:
        if lm.where != where:
            continue
        w, H = _resp(lm, res.modes)
        ph = np.degrees(np.angle(H))
        ph = np.where(ph > 0.0, ph - 360.0, ph)
        (line,) = ax.plot(ph, 20 * np.log10(np.abs(H)), ".", ms=0.8, label=lm.name)
        for mm in lm.modes:
            h = lm.loop.frequency_response([mm.omega])[0, 0, 0]
            p = np.degrees(np.angle(h))
            ax.plot(p - 360.0 if p > 0 else p, 20 * np.log10(abs(h)), "o", mfc="none", color=line.get_color())
            ax.annotate(f"m{mm.mode + 1}", (p - 360.0 if p > 0 else p, 20 * np.log10(abs(h))), fontsize=7)
    ax.plot([-180.0], [0.0], "r+", ms=12, mew=2)
    ax.set_xlim(-360.0, 0.0)
    ax.set_xlabel("arg L (deg)")
    ax.set_ylabel("|L| (dB)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, markerscale=10)
    ax.set_title(f"{res.kind}: Nichols, loop broken at the {'actuators' if where == 'input' else 'sensors'}",
                 fontsize=9)
    fig.tight_layout()
    return fig, ax


def _f(x, nd=2):
    if x is None:
        return "-"
    if isinstance(x, float) and np.isinf(x):
        return "inf" if x > 0 else "-inf"
    if isinstance(x, float) and np.isnan(x):
        return "n/a"
    return f"{x:.{nd}f}" if isinstance(x, float) else str(x)


def _margin_rows(res):
    rows = []
    for lm in res.loops:
        modes = "; ".join(f"mode {m.mode + 1} ({m.omega_f:.3g} rad/s) {m.stabilised}-stabilised "
                          f"{_f(m.margin)} {'dB' if m.stabilised == 'gain' else 'deg'} (peak {_f(m.peak_db)} dB)"
                          for m in lm.modes)
        rows.append([lm.name, "actuator" if lm.where == "input" else "sensor", _f(lm.gm_db), _f(lm.pm_deg),
                     _f(lm.w_pm, 4), _f(lm.rigid_gm_db), _f(lm.rigid_pm_deg), _f(lm.w_rigid_pm, 4), modes])
    return rows


_HEAD = ["loop", "break", "GM (dB)", "PM (deg)", "w_PM (rad/s)", "rigid GM (dB)", "rigid PM (deg)",
         "rigid w_c (rad/s)", "modes"]


def margins_markdown(res: AnalysisResult) -> str:
    """The margin table and the rule checks as Markdown."""
    lines = ["| " + " | ".join(_HEAD) + " |", "|" + "---|" * len(_HEAD)]
    lines += ["| " + " | ".join(r) + " |" for r in _margin_rows(res)]
    lines += ["", "| check | value | rule | pass |", "|---|---|---|---|"]
    lines += [f"| {c[0]} | {_f(float(c[1]), 3)} | {c[2]} | {'yes' if c[3] else 'NO'} |" for c in res.checks]
    lines += ["", f"**{'PASS' if res.passed else 'FAIL'}**: {sum(c[3] for c in res.checks)} of {len(res.checks)} "
              "checks hold"]
    return "\n".join(lines) + "\n"


def margins_csv(res: AnalysisResult) -> str:
    """One row per loop (the margin table; modes as ``k:kind:margin``)."""
    out = ["loop,break,gm_db,pm_deg,w_pm,rigid_gm_db,rigid_pm_deg,w_rigid_pm,modes"]
    for lm in res.loops:
        modes = " ".join(f"{m.mode + 1}:{m.stabilised}:{m.margin:.6g}" for m in lm.modes)
        out.append(",".join([lm.name, lm.where, f"{lm.gm_db:.6g}", f"{lm.pm_deg:.6g}", f"{lm.w_pm:.6g}",
                             f"{lm.rigid_gm_db:.6g}", f"{lm.rigid_pm_deg:.6g}", f"{lm.w_rigid_pm:.6g}", modes]))
    return "\n".join(out) + "\n"


def poles_markdown(res: AnalysisResult) -> str:
    """The closed-loop poles (upper half-plane and real ones): natural frequency, damping, the mode nearest."""
    lines = ["| omega_n (rad/s) | zeta | Re s (1/s) | Im s (rad/s) | mode |", "|---|---|---|---|---|"]
    for p in res.poles:
        if p.s.imag < -1e-12:
            continue
        lines.append(f"| {p.omega_n:.5g} | {p.zeta:.4g} | {p.s.real:.5g} | {p.s.imag:.5g} | "
                     f"{'mode ' + str(p.mode + 1) if p.mode >= 0 else '-'} |")
    return "\n".join(lines) + "\n"


def render_analysis_html(res: AnalysisResult, pngs, *, title: str, provenance: dict) -> str:
    """One self-contained page: the verdict, the tables and the figures (PNG data URIs)."""
    from flexsat.report.html import png_data_uri

    def table(md: str) -> str:
        rows = [r.strip().strip("|").split("|") for r in md.strip().splitlines() if r.startswith("|")]
        rows = [r for r in rows if not set("".join(r)) <= set("-: ")]
        if not rows:
            return ""
        h = "".join(f"<th>{html.escape(c.strip())}</th>" for c in rows[0])
        body = "".join("<tr>" + "".join(f"<td>{html.escape(c.strip())}</td>" for c in r) + "</tr>" for r in rows[1:])
        return f"<table><tr>{h}</tr>{body}</table>"

    mk = margins_markdown(res).split("\n\n")
    figs = "".join(f"<figure><img src='{png_data_uri(png)}' alt='{html.escape(name)}'><figcaption>"
                   f"{html.escape(cap)}</figcaption></figure>" for name, png, cap in pngs)
    prov = "".join(f"<li><b>{html.escape(str(k))}</b>: {html.escape(str(v))}</li>" for k, v in provenance.items())
    verdict = "PASS" if res.passed else "FAIL"
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}}table{{border-collapse:collapse;font-size:12px}}
td,th{{border:1px solid #ccc;padding:2px 6px}}.PASS{{color:#070}}.FAIL{{color:#b00}}img{{max-width:100%}}</style>
</head><body><h1>{html.escape(title)}</h1><p class="{verdict}"><b>{verdict}</b>
({sum(c[3] for c in res.checks)} of {len(res.checks)} checks hold). {html.escape(res.note)}</p>
<h2>Margins</h2>{table(mk[0])}<h2>Rules</h2>{table(mk[1])}<h2>Closed-loop poles</h2>{table(poles_markdown(res))}
<h2>Figures</h2>{figs}<h2>Provenance</h2><ul>{prov}</ul></body></html>
"""
