"""Side-by-side comparison of closed-loop runs: overlay figures and a metric table with differences.

:func:`compare_runs` takes ``(label, result)`` pairs (:class:`flexsat.sim.SimResult`, run now or
loaded with :meth:`~flexsat.sim.SimResult.load`) and returns a :class:`Comparison`, in memory:

* :attr:`Comparison.rows`: one :class:`MetricRow` per metric of :data:`COMPARE_METRICS`, the value
  of every run and its difference against the first run (``value - value of the first run``);
* :meth:`Comparison.to_markdown`, :meth:`Comparison.to_csv`: the table as text;
* :meth:`Comparison.figures`: overlay figures (attitude error on a log scale, body torques, wheel
  momentum, modal coordinates), one colour and line style of
  :data:`flexsat.report.figures.PALETTE` per run;
* :meth:`Comparison.to_html`: a self-contained page (figures embedded as ``data:`` URIs, no script).

:func:`resolve_input` / :func:`load_or_run` turn the command-line inputs of ``flexsat compare`` (scenario files, built-in
scenario names, result folders written by ``flexsat simulate --out``) into results. Nothing here
prints or writes a file; the CLI (:mod:`flexsat.cli.compare_cmd`) writes what this returns.

The metrics are those of :func:`flexsat.metrics.run_metrics` (a settling time is the last time
the signal is outside its band: 0.1° absolute or 2 % of its peak), plus the torque effort ``∫ ‖u(t)‖² dt`` of the delivered body torque and the
electrical energy ``∫ Σ_i e_i i_i dt`` of DC-motor wheels (trapezoidal rule on the logged samples).
A run that did not succeed has NaN metrics (never numbers from a truncated log), shown as ``n/a``.
"""

from __future__ import annotations

import csv
import html
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from flexsat.report import figures as F

__all__ = ["COMPARE_METRICS", "MetricRow", "CompareRun", "Comparison", "compare_runs", "compare_metrics",
           "run_label", "unique_labels", "resolve_input", "load_or_run", "is_result_dir",
           "render_compare_html", "plot_modes_overlay", "with_controller"]

#: The compared metrics, in table order: ``(key, description, unit)``. ``key`` is a key of
#: ``compute_metrics(result).as_dict()`` or one of the few computed here (``settle_2pct``,
#: ``torque_effort``, ``electrical_energy``, ``wall_time``).
_COMPARED = (
    ("settle_time", "attitude settling time, 0.1° band (slowest Euler angle)"),
    ("settle_2pct", "attitude settling time, 2 % band (slowest Euler angle)"),
    ("rise_time", "rise time, 90 % to 10 % of the initial error"),
    ("overshoot_pct", "overshoot past the target (largest axis)"),
    ("final_error_deg", "final attitude error"),
    ("max_error_late_deg", "largest attitude error over the last 10 % of the run"),
    ("peak_tracking_error_deg", "peak tracking error |σ_BR| (principal angle)"),
    ("peak_rate_deg_s", "peak body rate ‖ω_BN‖"),
    ("peak_torque", "peak delivered body torque |u|"),
    ("peak_torque_cmd", "peak commanded body torque |u_c|"),
    ("torque_effort", "torque effort ∫‖u‖² dt"),
    ("electrical_energy", "electrical energy of the wheels ∫Σ e_i i_i dt"),
    ("peak_eta", "peak modal displacement |η|"),
    ("eta_settle", "modal settling time, 2 % band (slowest mode)"),
    ("peak_wheel_speed", "peak wheel speed |Ω|"),
    ("peak_hw_norm", "peak wheel momentum ‖h_w‖"),
    ("final_hw_norm", "final wheel momentum ‖h_w(T)‖"),
    ("time_torque_limit", "time at the wheel torque limit"),
    ("time_voltage_limit", "time at the wheel voltage limit"),
    ("time_speed_limit", "time at the wheel speed limit"),
    ("ape_p95_arcsec", "hold phase APE, 95th percentile"),
    ("rpe_p95_arcsec", "hold phase RPE, 95th percentile"),
    ("knowledge_p95_arcsec", "hold phase knowledge error, 95th percentile"),
    ("track_peak_error_slew_deg", "tracking: peak error during the slew"),
    ("track_settle_time", "tracking: settling time on the final target, 0.1° band"),
    ("wall_time", "wall time of the run"),
)


def _compare_metrics_table():
    from flexsat.metrics import metric_unit

    return tuple((k, d, metric_unit(k)) for k, d in _COMPARED)


#: The compared metrics, in table order: ``(key, description, unit)``. ``key`` is a key of
#: :func:`flexsat.metrics.run_metrics` (the one metric set; units from :data:`flexsat.metrics.METRIC_UNITS`) or
#: one of the few computed here (``settle_2pct``, ``torque_effort``, ``electrical_energy``, ``wall_time``). A
#: metric a run does not have (APE on the truth, ``track_*`` when regulating) is n/a in its column.
COMPARE_METRICS: tuple[tuple[str, str, str], ...] = _compare_metrics_table()

#: Metrics whose value ``inf`` means "still outside its band at the end of the run".
_SETTLING = frozenset({"settle_time", "settle_2pct", "eta_settle", "track_settle_time"})


# ------------------------------------------------------------------------------------ metrics
def _integral(t: np.ndarray, y: np.ndarray) -> float:
    """Trapezoidal ``∫ y dt`` over the logged samples (0 for fewer than two)."""
    if t.size < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def compare_metrics(result) -> dict[str, float]:
    """The metrics of :data:`COMPARE_METRICS` of one run (NaN for a run that did not succeed)."""
    from flexsat.metrics import run_metrics

    m = run_metrics(result)
    failed = m.get("has_nan", 0.0) != 0.0
    t = np.asarray(result.t, float)
    out = {k: float(m.get(k, math.nan)) for k, _, _ in COMPARE_METRICS}
    out["settle_2pct"] = max(m["settle_2pct_phi"], m["settle_2pct_theta"], m["settle_2pct_psi"])
    u = np.asarray(result.u_delivered, float)
    out["torque_effort"] = math.nan if failed else _integral(t, np.sum(u * u, axis=1))
    dc = getattr(result.scenario.wheels, "actuator", "") == "dc_motor"
    out["electrical_energy"] = math.nan if failed or not dc else _integral(t, np.asarray(result.P_elec, float))
    out["wall_time"] = float(result.wall_time)
    return {k: out[k] for k, _, _ in COMPARE_METRICS}


def _difference(a: float, b: float) -> float:
    """``b - a``; NaN where either is NaN or both are the same infinity."""
    if math.isnan(a) or math.isnan(b) or (math.isinf(a) and math.isinf(b) and a == b):
        return math.nan
    return b - a


def _fmt(key: str, v: float, *, diff: bool = False) -> str:
    if math.isnan(v):
        return "n/a"
    if math.isinf(v):
        if key in _SETTLING and not diff:
            return "not settled"
        return ("+" if v > 0 else "-") + "inf"
    s = f"{v:.4g}"
    return ("+" + s if v > 0 else s) if diff else s


def _csv_float(v: float) -> str:
    return repr(float(v)) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))


# ------------------------------------------------------------------------------------- labels
def run_label(result) -> str:
    """Default label of a run: its scenario name and controller kind (``"S1 hybrid"``).

    For a user controller (``kind = "python"`` with an ``entry``) the class name of the entry is
    added (``"S1 python MyPD"``).
    """
    scn = result.scenario
    kind = str(getattr(scn.controller, "kind", "?"))
    entry = str(getattr(scn.controller, "entry", "") or "")
    if kind == "python" and entry:
        kind += " " + entry.rpartition(":")[2]
    return f"{scn.name} {kind}"


def unique_labels(labels: Sequence[str]) -> list[str]:
    """The labels, with ``" (2)"``, ``" (3)"``, ... added to the second and later copies of a label."""
    seen: dict[str, int] = {}
    taken = set(labels)
    out = []
    for lab in labels:
        n = seen.get(lab, 0) + 1
        seen[lab] = n
        if n == 1:
            out.append(lab)
            continue
        k = n
        while f"{lab} ({k})" in taken:
            k += 1
        new = f"{lab} ({k})"
        taken.add(new)
        out.append(new)
    return out


# -------------------------------------------------------------------------------- comparison
@dataclass(frozen=True)
class MetricRow:
    """One metric of every run and its differences against the first run (``values[i] - values[0]``)."""

    key: str
    description: str
    unit: str
    values: tuple[float, ...]
    differences: tuple[float, ...]  # one per run after the first


@dataclass(frozen=True)
class CompareRun:
    """One compared run: its label, where it came from, the result and its metrics."""

    label: str
    result: object  # flexsat.sim.SimResult
    source: str = ""
    metrics: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Comparison:
    """Several runs side by side (:func:`compare_runs`)."""

    runs: tuple[CompareRun, ...]
    rows: tuple[MetricRow, ...]

    @property
    def labels(self) -> list[str]:
        return [r.label for r in self.runs]

    # ---------------------------------------------------------------- tables
    def to_markdown(self) -> str:
        """The runs and the metric table as Markdown (``Δ`` columns: difference against the first run)."""
        first = self.runs[0].label
        lines = ["| run | source | status | controller | simulated (s) |", "|---|---|---|---|---|"]
        for r in self.runs:
            res = r.result
            lines.append(f"| {_md(r.label)} | {_md(r.source)} | {res.status} | {_md(res.scenario.controller.kind)} | "
                         f"{_duration(res):g} |")
        head = ["metric", "unit"]
        for i, r in enumerate(self.runs):
            head.append(_md(r.label))
            if i:
                head.append(f"Δ {_md(r.label)} − {_md(first)}")
        lines += ["", "| " + " | ".join(head) + " |", "|" + "---|" * 2 + "---:|" * (len(head) - 2)]
        for row in self.rows:
            cells = [_md(row.description), _md(row.unit)]
            for i, v in enumerate(row.values):
                cells.append(_fmt(row.key, v))
                if i:
                    cells.append(_fmt(row.key, row.differences[i - 1], diff=True))
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def to_csv(self) -> str:
        """The metric table as CSV: ``metric, unit, <label>...`` and ``delta <label>`` columns (full precision)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        head = ["metric", "unit"]
        for i, r in enumerate(self.runs):
            head.append(r.label)
            if i:
                head.append(f"delta {r.label}")
        w.writerow(head)
        w.writerow(["status", "-"] + [x for i, r in enumerate(self.runs)
                                      for x in ([r.result.status] if i == 0 else [r.result.status, ""])])
        for row in self.rows:
            cells = [row.key, row.unit]
            for i, v in enumerate(row.values):
                cells.append(_csv_float(v))
                if i:
                    cells.append(_csv_float(row.differences[i - 1]))
            w.writerow(cells)
        return buf.getvalue()

    # --------------------------------------------------------------- figures
    def figures(self) -> list[tuple[str, object, str]]:
        """Overlay figures ``(name, matplotlib Figure, caption)``: attitude error, torques, wheel momentum, modes."""
        cases = [(r.label, r.result) for r in self.runs]
        t_end = max((_duration(r.result) for r in self.runs), default=0.0) or 1.0
        out = []
        fig, axes = F.compare(F.plot_attitude_error, cases, title="Principal-angle attitude error")
        out.append(("attitude_error", fig, "Principal-angle attitude error (deg, log scale) with the 0.1° band."))
        fig, axes = F.compare(F.plot_torques, cases, which="delivered", title="Delivered body torque")
        out.append(("torques", fig, "Body torque the wheels deliver, u = −G τ_w (N m), per body axis, with the "
                                    "command limit."))
        fig, axes = F.compare(F.plot_momentum, cases, hub=False, title="Wheel momentum in body axes")
        out.append(("wheel_momentum", fig, "Wheel angular momentum in body axes, G h_w (N m s)."))
        if any(r.result.eta.shape[1] for r in self.runs):
            fig, axes = plot_modes_overlay(cases)
            out.append(("modes", fig, "Modal coordinates η_j (kg^1/2 m, mass-normalised) per mode."))
        for _, fig, _ in out:
            for a in fig.axes:
                a.set_xlim(0.0, t_end)
        return out

    def _repr_html_(self) -> str:
        """The runs and metric tables for notebooks (no figures)."""
        return _tables_html(self)

    def to_html(self, *, dpi: int = 110, provenance: dict | None = None) -> str:
        """A self-contained HTML page: runs, metric table, embedded overlay figures, provenance."""
        from flexsat.report.figures import figure_to_png

        pngs = [(name, figure_to_png(fig, dpi=dpi), cap) for name, fig, cap in self.figures()]
        return render_compare_html(self, pngs, provenance=provenance)


def _duration(result) -> float:
    t = np.asarray(result.t)
    return float(t[-1]) if t.size else 0.0


def _md(s) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def compare_runs(runs: Sequence[tuple[str, object]] | Sequence[CompareRun]) -> Comparison:
    """Compare runs given as ``(label, SimResult)`` pairs or :class:`CompareRun` (labels made unique).

    The differences are against the first run: ``values[i] - values[0]``.
    """
    items = [r if isinstance(r, CompareRun) else CompareRun(label=str(r[0]), result=r[1]) for r in runs]
    if not items:
        raise ValueError("compare_runs needs at least one run")
    labels = unique_labels([r.label for r in items])
    items = [CompareRun(label=lab, result=r.result, source=r.source, metrics=r.metrics or compare_metrics(r.result))
             for lab, r in zip(labels, items)]
    rows = []
    for key, desc, unit in COMPARE_METRICS:
        vals = tuple(float(r.metrics[key]) for r in items)
        rows.append(MetricRow(key, desc, unit, vals, tuple(_difference(vals[0], v) for v in vals[1:])))
    return Comparison(tuple(items), tuple(rows))


# ------------------------------------------------------------------------------------ figures
@F._styled
def plot_modes_overlay(cases: Sequence[tuple[str, object]], ax=None):
    """Modal coordinates η_j of several runs (kg^1/2 m), one panel per mode (the most any run has).

    A run with fewer modes draws only its own. ``ax``: ``None`` or one axes per mode.
    """
    nm = max(int(r.eta.shape[1]) for _, r in cases)
    fig, axes, new = F._axes(ax, max(nm, 1))
    for k, (label, res) in enumerate(cases):
        color, ls = F.PALETTE[k % len(F.PALETTE)]
        for j in range(res.eta.shape[1]):
            axes[j, 0].plot(res.t, res.eta[:, j], label=label, color=color, linestyle=ls)
    t_end = max((_duration(r) for _, r in cases), default=1.0) or 1.0
    F._finish(fig, axes, [f"$\\eta_{j + 1}$ (kg$^{{1/2}}$ m)" for j in range(nm)], t_end, new)
    fig.suptitle("Modal coordinates", fontsize=10)
    return fig, axes


# --------------------------------------------------------------------------------------- html
def render_compare_html(comp: Comparison, figures: Sequence[tuple[str, bytes, str]], *,
                        provenance: dict | None = None) -> str:
    """The comparison page as one HTML string (figures as PNG bytes, embedded as ``data:`` URIs)."""
    from flexsat.report.html import _CSS, png_data_uri

    e = _e
    title = "flexsat compare: " + " vs ".join(comp.labels)
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>{e(title)}</title><style>{_CSS}</style></head><body>", f"<h1>{e(title)}</h1>",
             _tables_html(comp)]
    parts.append('<h2 id="figures">Figures</h2>')
    for name, png, caption in figures:
        parts.append(f'<figure id="{e(name)}"><img src="{png_data_uri(png)}" alt="{e(name)}">'
                     f"<figcaption><strong>{e(name)}.png</strong> — {e(caption)}</figcaption></figure>")
    if provenance is not None:
        parts.append('<h2 id="provenance">Provenance</h2><pre>'
                     + e(json.dumps(provenance, indent=2, sort_keys=True, allow_nan=True, default=str)) + "</pre>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def _tables_html(comp: Comparison) -> str:
    """The note, the runs table and the metric table of a comparison (HTML fragment)."""
    e = _e
    first = comp.runs[0].label
    parts = ["<p class=note>Metrics of flexsat.metrics: a settling time is the last time the signal is outside its band "
             "(0.1° absolute, or 2 % of its peak); not settled: still outside at the end of the run. "
             f"Δ columns are the difference against the first run, <strong>{e(first)}</strong> "
             "(negative: smaller than the first run). n/a: the run did not succeed or the metric does not "
             "apply.</p>",
             '<h2 id="runs">Runs</h2><table id="runs-table"><thead><tr><th class=l>run</th><th class=l>source</th>'
             "<th class=l>status</th><th class=l>controller</th><th>simulated (s)</th><th class=l>message</th>"
             "</tr></thead><tbody>"]
    for r in comp.runs:
        res = r.result
        parts.append(f"<tr><td class=l>{e(r.label)}</td><td class=l><code>{e(r.source)}</code></td>"
                     f"<td class=l>{e(res.status)}</td><td class=l>{e(res.scenario.controller.kind)}</td>"
                     f"<td>{_duration(res):g}</td><td class=l>{e(res.message)}</td></tr>")
    parts.append("</tbody></table>")
    head = "<th class=l>metric</th><th class=l>unit</th>"
    for i, r in enumerate(comp.runs):
        head += f"<th>{e(r.label)}</th>" + (f"<th>Δ {e(r.label)} − {e(first)}</th>" if i else "")
    parts.append(f'<h2 id="metrics">Metrics</h2><table id="metrics-table"><thead><tr>{head}</tr></thead><tbody>')
    for row in comp.rows:
        cells = f"<td class=l>{e(row.description)}</td><td class=l>{e(row.unit)}</td>"
        for i, v in enumerate(row.values):
            cells += f"<td>{e(_fmt(row.key, v))}</td>"
            if i:
                cells += f"<td>{e(_fmt(row.key, row.differences[i - 1], diff=True))}</td>"
        parts.append(f'<tr id="m-{e(row.key)}">{cells}</tr>')
    parts.append("</tbody></table>")
    return "\n".join(parts)


def _e(s) -> str:
    return html.escape(str(s), quote=True)


# ------------------------------------------------------------------------------------- inputs
def is_result_dir(path) -> bool:
    """A folder written by ``flexsat simulate --out`` / :meth:`SimResult.save` (it holds ``result.json``)."""
    p = Path(path)
    return p.is_dir() and (p / "result.json").is_file()


def resolve_input(spec: str, *, controllers: Sequence[str] = (), t_final: float | None = None) -> list:
    """What one ``flexsat compare`` input stands for, checked but not run yet.

    Returns a list of :class:`CompareRun` (a loaded result folder) and validated
    :class:`flexsat.params.Scenario` objects (to simulate; one per controller kind of ``controllers``).

    Parameters
    ----------
    spec : a result folder (:func:`is_result_dir`; loaded), a scenario TOML file or a built-in
        scenario name (validated).
    controllers : for a scenario, one copy per controller kind given (``controller.kind`` replaced);
        empty: its own controller. Ignored for a result folder (its run is fixed).
    t_final : for a scenario, override ``sim.t_final`` (s).

    Raises :class:`flexsat.errors.FlexsatError` (one line naming the input) for a path that does not
    exist, a folder that is not a result folder or a result folder that cannot be read, and
    :class:`flexsat.params.ParameterError` / :class:`flexsat.errors.ConfigError` for a bad scenario.
    """
    from dataclasses import replace

    from flexsat import config
    from flexsat.errors import FlexsatError
    from flexsat.sim import SimResult

    p = Path(spec)
    if p.is_dir():
        if not is_result_dir(p):
            raise FlexsatError(f"{spec}: not a result folder (no result.json; write one with "
                               "`flexsat simulate SCENARIO --out DIR`)")
        try:
            res = SimResult.load(p)
        except (KeyError, ValueError, TypeError, OSError) as exc:  # a damaged result.json or Parquet file
            raise FlexsatError(f"{spec}: cannot read the result folder ({type(exc).__name__}: "
                               f"{' '.join(str(exc).split())[:200]})") from None
        return [CompareRun(label=run_label(res), result=res, source=f"result {spec}")]
    if p.suffix.lower() == ".toml" or p.exists():
        if not p.is_file():
            raise FlexsatError(f"{spec}: no such scenario file or result folder")
        scn = config.load_scenario(p)
    else:
        try:
            scn = config.load_builtin(spec)
        except config.ConfigError as exc:
            raise FlexsatError(f"{spec}: not a scenario file, a result folder or a built-in scenario "
                               f"({' '.join(str(exc).split())[:300]})") from None
    if t_final is not None:
        scn = replace(scn, sim=replace(scn.sim, t_final=float(t_final)))
    variants = [with_controller(scn, k) for k in controllers] or [scn]
    for v in variants:
        config.validate_scenario(v)
    return variants


def with_controller(scn, kind: str):
    """``scn`` flown by controller ``kind``: ``controller.kind`` replaced, and the user controller's ``entry`` and
    ``options`` (which only ``kind = "python"`` reads) reset to their defaults for any other kind, so that a
    scenario with a user controller compares against ``hybrid`` or ``baseline`` on the same plant."""
    from dataclasses import replace

    from flexsat.params import ControllerConfig

    ctrl = replace(scn.controller, kind=kind)
    if kind != "python":
        dflt = ControllerConfig()
        ctrl = replace(ctrl, entry=dflt.entry, options=dflt.options)
    return replace(scn, controller=ctrl)


def load_or_run(spec: str, *, controllers: Sequence[str] = (), t_final: float | None = None) -> list[CompareRun]:
    """The runs of one ``flexsat compare`` input (:func:`resolve_input`), scenarios simulated."""
    from flexsat.sim import simulate

    out = []
    for item in resolve_input(spec, controllers=controllers, t_final=t_final):
        if isinstance(item, CompareRun):
            out.append(item)
        else:
            res = simulate(item)
            out.append(CompareRun(label=run_label(res), result=res, source=f"scenario {spec}"))
    return out
