"""Paper-shaped tables: flexsat's numbers beside the paper's and the time-optimal bound.

Every reproduced table has the paper's rows and columns (Tables 2 to 4 of the
paper's §5): Euler settling time per axis (s), max torque (N m), max modal
displacement per mode (kg^1/2 m), modal settling time per mode (s). Each case of
the paper appears as up to three rows:

* ``flexsat``: flexsat's metrics of the scenario that feeds the case
  (:func:`flexsat.metrics.compute_metrics`; settling = last exit from the 2 %-of-peak
  band, docs/model.md §8; max torque = peak commanded ``|u_c,i|``);
* ``paper``: the printed numbers (:mod:`flexsat.report.paper_data`, tag (paper));
* ``bound``: the rigid bang-bang time-optimal bound per axis
  (:func:`flexsat.metrics.time_optimal_bound`, truth inertia, delivered authority).

A settling time that never happens (still outside the band at the last sample)
is ``inf``: Markdown prints ``not settled (> T s)``, CSV prints ``inf``. Cells
that do not apply are ``nan``: Markdown prints an em dash, CSV leaves them empty.

The library only builds strings; :mod:`flexsat.cli.reproduce_cmd` writes them.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

from flexsat.report.paper_data import COLUMNS, paper_row

__all__ = [
    "COLUMNS",
    "EXTRA_COLUMNS",
    "TableRow",
    "ReproTable",
    "flexsat_row",
    "paper_table_row",
    "bound_row",
    "to_markdown",
    "to_csv",
    "format_value",
    "disagreements",
]

#: Extra flexsat columns written to CSV and to the "physical checks" part of the Markdown.
EXTRA_COLUMNS = (
    "max_torque_delivered",
    "settle_abs_phi", "settle_abs_theta", "settle_abs_psi",
    "bound_phi", "bound_theta", "bound_psi",
    "final_error_deg",
    "torque_limit_breach",
    "final_hw_norm",
)

_HEAD = {
    "settle_phi": "φ settling (s)", "settle_theta": "θ settling (s)", "settle_psi": "ψ settling (s)",
    "max_torque": "max torque (N m)",
    "eta1_max": "max η₁", "eta2_max": "max η₂", "eta3_max": "max η₃",
    "eta1_settle": "η₁ settling (s)", "eta2_settle": "η₂ settling (s)", "eta3_settle": "η₃ settling (s)",
}
_SETTLE_KEYS = {"settle_phi", "settle_theta", "settle_psi", "eta1_settle", "eta2_settle", "eta3_settle",
                "settle_abs_phi", "settle_abs_theta", "settle_abs_psi"}


@dataclass(frozen=True)
class TableRow:
    """One row of a reproduced table.

    Attributes
    ----------
    case : the paper's case name (``"No fault"``) the row belongs to.
    source : ``"flexsat"``, ``"paper"`` or ``"bound"``.
    label : first-column text (who / which scenario).
    run : key of the flexsat run that feeds the row (``""`` for the paper's rows).
    values : column key -> value (:data:`COLUMNS`, plus :data:`EXTRA_COLUMNS` for flexsat rows).
    reproducible : the case can physically be reproduced (false for the paper-literal S3a row).
    t_final : simulated duration of the run, s (for ``not settled (> T s)``).
    note : short remark printed under the table.
    """

    case: str
    source: str
    label: str
    run: str
    values: Mapping[str, float]
    reproducible: bool = True
    t_final: float = float("nan")
    note: str = ""

    def __post_init__(self):
        if self.source not in ("flexsat", "paper", "bound"):
            raise ValueError(f"TableRow.source must be flexsat, paper or bound (got {self.source!r})")
        object.__setattr__(self, "values", MappingProxyType(dict(self.values)))


@dataclass(frozen=True)
class ReproTable:
    """A reproduced paper table (key ``table2`` / ``table3`` / ``table4``)."""

    key: str
    title: str
    caption: str
    rows: tuple[TableRow, ...]
    notes: tuple[str, ...] = field(default_factory=tuple)

    def flexsat_rows(self, *, reproducible_only: bool = True) -> tuple[TableRow, ...]:
        """The flexsat rows (only the reproducible ones by default)."""
        return tuple(r for r in self.rows if r.source == "flexsat" and (r.reproducible or not reproducible_only))


def flexsat_row(
    case: str, label: str, run: str, metrics, *, t_final: float, reproducible: bool = True, note: str = ""
) -> TableRow:
    """A flexsat row from a :class:`flexsat.metrics.Metrics` (docs/model.md §8 definitions).

    Settling columns use the 2 %-of-peak rule (``settle_2pct_*``); the 0.1 deg band
    (``settle_abs_*``) and the time-optimal bound go to the extra columns.
    """
    m = metrics
    pe = tuple(m.peak_eta_modes) + (float("nan"),) * 3
    se = tuple(m.eta_settle_modes) + (float("nan"),) * 3
    vals = {
        "settle_phi": m.settle_2pct_phi, "settle_theta": m.settle_2pct_theta, "settle_psi": m.settle_2pct_psi,
        "max_torque": m.peak_torque_cmd,
        "eta1_max": pe[0], "eta2_max": pe[1], "eta3_max": pe[2],
        "eta1_settle": se[0], "eta2_settle": se[1], "eta3_settle": se[2],
        "max_torque_delivered": m.peak_torque,
        "settle_abs_phi": m.settle_abs_phi, "settle_abs_theta": m.settle_abs_theta, "settle_abs_psi": m.settle_abs_psi,
        "bound_phi": m.t_min_phi, "bound_theta": m.t_min_theta, "bound_psi": m.t_min_psi,
        "final_error_deg": m.final_error_deg,
        "torque_limit_breach": m.torque_limit_breach,
        "final_hw_norm": m.final_hw_norm,
    }
    return TableRow(case, "flexsat", label, run, vals, reproducible, t_final, note)


def paper_table_row(table: str, case: str, *, label: str = "paper (as printed)") -> TableRow:
    """The printed row of the paper (tag (paper))."""
    return TableRow(case, "paper", label, "", dict(paper_row(table, case)))


def bound_row(case: str, run: str, bound: Mapping[str, float]) -> TableRow:
    """The time-optimal bound row: ``t_min`` per axis of :func:`flexsat.metrics.time_optimal_bound`."""
    nan = float("nan")
    vals = {k: nan for k in COLUMNS}
    vals.update(settle_phi=bound["t_min_phi"], settle_theta=bound["t_min_theta"], settle_psi=bound["t_min_psi"])
    return TableRow(case, "bound", "time-optimal bound (rigid bang-bang)", run, vals)


# ----------------------------------------------------------------------------- formatting
def format_value(key: str, v: float, t_final: float = float("nan")) -> str:
    """Markdown/HTML text of one cell: ``not settled (> T s)`` for inf settling, ``—`` for nan."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    v = float(v)
    if math.isinf(v):
        if key in _SETTLE_KEYS:
            return f"not settled (> {t_final:g} s)" if math.isfinite(t_final) else "not settled"
        return "∞"
    if key == "torque_limit_breach":
        return "yes" if v else "no"
    if key in _SETTLE_KEYS or key.startswith("bound_"):
        return f"{v:.1f}"
    if abs(v) >= 100:
        return f"{v:.0f}"
    if v == 0:
        return "0"
    return f"{v:.3g}"


def _md_escape(s: str) -> str:
    return s.replace("|", "\\|")


def _torque_cell(r: TableRow) -> str:
    s = format_value("max_torque", r.values.get("max_torque", float("nan")))
    if r.source == "flexsat":
        d = r.values.get("max_torque_delivered", float("nan"))
        s += f" (delivered {format_value('max_torque', d)})"
    return s


def to_markdown(table: ReproTable) -> str:
    """Markdown of a reproduced table: main (paper-shaped) table, physical checks, notes."""
    head = ["case", "source"] + [_HEAD[k] for k in COLUMNS]
    lines = [f"### {table.title}", "", table.caption, "",
             "| " + " | ".join(head) + " |", "|" + "|".join(["---"] * len(head)) + "|"]
    for r in table.rows:
        cells = [_md_escape(r.case), _md_escape(r.label)]
        for k in COLUMNS:
            cells.append(_torque_cell(r) if k == "max_torque" else format_value(k, r.values.get(k), r.t_final))
        lines.append("| " + " | ".join(cells) + " |")
    fx = [r for r in table.rows if r.source == "flexsat"]
    if fx:
        lines += ["", "Physical checks of the flexsat rows (0.1° absolute band, settling / time-optimal bound, "
                  "torque limit, final attitude error):", ""]
        h2 = ["case", "run", "φ / θ / ψ settling, 0.1° band (s)", "settling ÷ bound φ / θ / ψ",
              "torque limit breached", "final error (deg)", "‖h_w(T)‖ (N m s)"]
        lines += ["| " + " | ".join(h2) + " |", "|" + "|".join(["---"] * len(h2)) + "|"]
        for r in fx:
            v = r.values
            absb = " / ".join(format_value(k, v[k], r.t_final) for k in ("settle_abs_phi", "settle_abs_theta", "settle_abs_psi"))
            ratio = " / ".join(
                _ratio_text(v[a], v[b]) for a, b in
                (("settle_phi", "bound_phi"), ("settle_theta", "bound_theta"), ("settle_psi", "bound_psi"))
            )
            lines.append("| " + " | ".join([
                _md_escape(r.case), r.run, absb, ratio, format_value("torque_limit_breach", v["torque_limit_breach"]),
                format_value("final_error_deg", v["final_error_deg"]), format_value("final_hw_norm", v["final_hw_norm"]),
            ]) + " |")
    notes = list(table.notes) + [f"{r.case} ({r.label}): {r.note}" for r in table.rows if r.note]
    if notes:
        lines += [""] + [f"- {_md_escape(n)}" for n in notes]
    return "\n".join(lines) + "\n"


def _ratio_text(a: float, b: float) -> str:
    if not (math.isfinite(a) and math.isfinite(b)) or b <= 0:
        return "—" if math.isnan(a) else "∞"
    return f"{a / b:.2f}"


def _csv_cell(v) -> str:
    if v is None:
        return ""
    v = float(v)
    if math.isnan(v):
        return ""
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return repr(v)


def to_csv(table: ReproTable) -> str:
    """CSV of a reproduced table: one line per row, every column of :data:`COLUMNS` and :data:`EXTRA_COLUMNS`.

    ``inf`` = not settled within the run; empty = not applicable. ``reproducible``
    is ``1``/``0``; ``t_final`` is the run length in s.
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["table", "case", "source", "label", "run", "reproducible", "t_final", *COLUMNS, *EXTRA_COLUMNS])
    for r in table.rows:
        w.writerow([
            table.key, r.case, r.source, r.label, r.run, int(r.reproducible), _csv_cell(r.t_final),
            *(_csv_cell(r.values.get(k)) for k in COLUMNS), *(_csv_cell(r.values.get(k)) for k in EXTRA_COLUMNS),
        ])
    return buf.getvalue()


def disagreements(tables, *, top: int = 8) -> list[dict]:
    """Where flexsat and the paper differ most: the cells of the reproducible flexsat rows with the largest
    ``|log(flexsat / paper)|``.

    Returns dicts ``table, case, column, flexsat, paper, ratio, t_final`` (``ratio = flexsat / paper``; ``inf``
    when flexsat never settles), largest first.
    """
    out = []
    for tab in tables:
        paper = {r.case: r for r in tab.rows if r.source == "paper"}
        for r in tab.flexsat_rows():
            p = paper.get(r.case)
            if p is None:
                continue
            for k in COLUMNS:
                a, b = float(r.values.get(k, math.nan)), float(p.values.get(k, math.nan))
                if math.isnan(a) or math.isnan(b) or b <= 0:
                    continue
                ratio = a / b
                score = math.inf if not math.isfinite(ratio) or ratio <= 0 else abs(math.log(ratio))
                out.append(dict(table=tab.key, case=r.case, column=k, flexsat=a, paper=b, ratio=ratio, t_final=r.t_final,
                                _s=score))
    out.sort(key=lambda d: -d["_s"])
    for d in out:
        d.pop("_s")
    return out[:top]
