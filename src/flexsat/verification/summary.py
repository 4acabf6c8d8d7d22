"""Requirement margins over many runs: the table that campaign summaries print and their reports plot."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .requirements import CRIT_PREFIX, MARGIN_PREFIX, MET_PREFIX

__all__ = ["requirement_names", "margin_rows"]


def requirement_names(df) -> list[str]:
    """The requirements whose margins a campaign table holds (``metric.margin_<name>`` columns)."""
    pre = f"metric.{MARGIN_PREFIX}"
    return [c[len(pre):] for c in df.columns if c.startswith(pre)]


def margin_rows(df, variants, units: dict[str, str] | None = None) -> list[dict[str, Any]]:
    """Per variant and requirement, over the runs that ran (ok or failed, not invalid): the number of runs, of
    violations, the smallest margin with its run index and critical time, and the 5th and 50th percentiles."""
    units = units or {}
    out = []
    for v in variants:
        sub = df[(df["variant"] == v) & (df["status"] != "invalid")]
        for name in requirement_names(df):
            col = f"metric.{MARGIN_PREFIX}{name}"
            m = sub[col].to_numpy(dtype=float) if col in sub else np.array([])
            m = np.where(np.isnan(m), -np.inf, m)  # a run that failed before its margins: the worst
            met = sub.get(f"metric.{MET_PREFIX}{name}")
            n_bad = int(np.count_nonzero(met.to_numpy(dtype=float) != 1.0)) if met is not None else 0
            row = {"variant": v, "requirement": name, "unit": units.get(name, ""), "runs": int(m.size),
                   "violated": n_bad, "min": math.nan, "p5": math.nan, "p50": math.nan, "worst_index": None,
                   "worst_crit_time": math.nan}
            if m.size:
                k = int(np.argmin(m))
                with np.errstate(invalid="ignore"):  # -inf samples: the percentile interpolates to -inf or NaN
                    p5, p50 = (float(np.percentile(m, q, method="lower")) for q in (5, 50))
                row.update(min=float(m[k]), worst_index=int(sub["index"].iloc[k]),
                           worst_crit_time=float(sub[f"metric.{CRIT_PREFIX}{name}"].iloc[k]), p5=p5, p50=p50)
            out.append(row)
    return out


def margins_table(labels, reqs, results) -> tuple[str, str]:
    """Markdown and CSV of each requirement's margin and critical time on each run (``flexsat compare``):
    one row per requirement, two columns per run."""
    import math

    from .requirements import evaluate_requirements

    per_run = [{g.name: g for g in evaluate_requirements(reqs, r)} for r in results]

    def cell(g) -> str:
        if g is None or math.isinf(g.margin) and g.margin < 0 and not g.met:
            return "n/a (run failed)" if g is not None else "n/a"
        return f"{g.margin:.6g} at {g.crit_time:.6g} s{'' if g.met else ' VIOLATED'}"

    head = "| requirement | unit | " + " | ".join(labels) + " |"
    md = [head, "|" + "---|" * (len(labels) + 2)]
    csv = ["requirement,unit,formula," + ",".join(f"{lab} margin,{lab} critical time s,{lab} met" for lab in labels)]
    for r in reqs:
        md.append(f"| {r.name} (`{r.formula}`) | {r.unit or '-'} | "
                  + " | ".join(cell(p.get(r.name)) for p in per_run) + " |")
        vals = []
        for p in per_run:
            g = p[r.name]
            vals += [repr(float(g.margin)), repr(float(g.crit_time)), "1" if g.met else "0"]
        csv.append(f"{r.name},{r.unit},\"{r.formula}\"," + ",".join(vals))
    return "\n".join(md) + "\n", "\n".join(csv) + "\n"
