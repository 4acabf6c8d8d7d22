"""``flexsat reproduce --out DIR [--quick]``: the paper's Tables 2-4 and Figs. 4-22, report.html, provenance.

Writes, under ``DIR``:

* ``tables/table2.md`` ... ``table4.md`` and ``.csv`` (flexsat beside the paper and the
  time-optimal bound), ``tables/tables.md`` (all three), ``tables/momentum.csv``;
* ``figures/fig04_*.png`` ... ``fig22_*.png`` (the paper's figure numbers) and
  ``figures/extra*.png``;
* ``report.html`` (self-contained, images base64-embedded) and ``provenance.json``.

``--write-deviations PATH`` writes only ``docs/deviations.md`` from
:mod:`flexsat.report.deviations` and exits.
"""

from __future__ import annotations

import csv
import io
import json
import time
from pathlib import Path

from flexsat.cli import output_path


def register(sub) -> None:
    p = sub.add_parser("reproduce", help="reproduce the paper's Tables 2-4 and Figs. 4-22 with report.html")
    p.add_argument("--out", type=output_path, help="output directory (created)")
    p.add_argument("--quick", action="store_true",
                   help="CI mode: ideal actuator at dt = 10 ms (lower fidelity; same 100 s window)")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes for the runs (default 1: each run takes ~1 s, a pool costs more than it saves)")
    p.add_argument("--t-final", type=float, default=None, help="override every run's duration (s)")
    p.add_argument("--dpi", type=int, default=110, help="PNG resolution (default 110)")
    p.add_argument("--write-deviations", metavar="PATH", default=None,
                   help="only write the deviations Markdown (docs/deviations.md) to PATH and exit")
    p.set_defaults(func=run)


def _momentum_csv(rows) -> str:
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def _momentum_md(rows) -> str:
    lines = ["### Wheel momentum at the end of the run vs the momentum ledger", "",
             "| run | T (s) | G h_w(T) (N m s) | C_BN(H_N(0) + ∫C_BNᵀd dt) (N m s) | ‖difference‖ | ‖ω(T)‖ (rad/s) |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        hw = ", ".join(f"{r[f'hw_{i}']:.4g}" for i in (1, 2, 3))
        ex = ", ".join(f"{r[f'expected_{i}']:.4g}" for i in (1, 2, 3))
        lines.append(f"| {r['label']} | {r['t_final']:g} | [{hw}] | [{ex}] | {r['residual']:.3g} | {r['omega_norm']:.2e} |")
    return "\n".join(lines) + "\n"


def _disagreement_md(rows) -> str:
    from flexsat.report.tables import format_value

    lines = ["### Where flexsat and the paper differ most (reproducible rows; the paper's tables contradict "
             "each other, so none of these is a target)", "",
             "| table | case | column | flexsat | paper | flexsat / paper |", "|---|---|---|---|---|---|"]
    for d in rows:
        lines.append(f"| {d['table']} | {d['case']} | {d['column']} | {format_value(d['column'], d['flexsat'], d['t_final'])} | "
                     f"{format_value(d['column'], d['paper'])} | {d['ratio']:.3g} |")
    return "\n".join(lines) + "\n"


def run(args) -> int:
    from flexsat.errors import FlexsatError
    from flexsat.report import deviations

    if args.write_deviations:
        path = Path(args.write_deviations)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(deviations.to_markdown(), encoding="utf-8")
        print(f"wrote {path}")
        return 0
    if not args.out:
        raise FlexsatError("reproduce needs --out DIR (or --write-deviations PATH)")
    jobs = args.jobs
    if jobs < 1:
        raise FlexsatError("--jobs must be >= 1")
    if args.dpi < 30:
        raise FlexsatError("--dpi must be >= 30")

    import matplotlib

    matplotlib.use("Agg")
    from flexsat.report import html as H
    from flexsat.report import tables as T
    from flexsat.report.figures import figure_to_png
    from flexsat.report.reproduce import reproduce

    t0 = time.perf_counter()
    out = Path(args.out)
    (out / "tables").mkdir(parents=True, exist_ok=True)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    mode = "quick (ideal actuator, dt = 10 ms)" if args.quick else "full (DC-motor wheels, dt = 1 ms)"
    print(f"flexsat reproduce: {mode}, {jobs} worker(s)", flush=True)
    from flexsat.cli.progress import ProgressBar

    bar = ProgressBar("reproduce", "run")  # drawn only when stderr is a terminal
    try:
        rep = reproduce(quick=args.quick, jobs=jobs, t_final=args.t_final, command=_argv(args),
                        progress=lambda msg: bar.write(f"  {msg}"), counter=bar)
    finally:
        bar.finish()

    md_all = []
    for key, tab in rep.tables.items():
        md = T.to_markdown(tab)
        md_all.append(md)
        (out / "tables" / f"{key}.md").write_text(md, encoding="utf-8")
        (out / "tables" / f"{key}.csv").write_text(T.to_csv(tab), encoding="utf-8")
    md_all.append(_momentum_md(rep.momentum))
    md_all.append(_disagreement_md(T.disagreements(list(rep.tables.values()))))
    (out / "tables" / "tables.md").write_text("\n".join(md_all), encoding="utf-8")
    (out / "tables" / "momentum.csv").write_text(_momentum_csv(rep.momentum), encoding="utf-8")

    pngs = []
    for item in rep.figures:
        png = figure_to_png(item.figure, dpi=args.dpi)
        (out / "figures" / f"{item.name}.png").write_bytes(png)
        pngs.append((item.name, png, item.caption, item.group))
    banner = ("Quick mode (CI): ideal actuator at dt = 10 ms instead of DC-motor wheels at 1 ms; numbers differ "
              "slightly from the full run."
              if args.quick else "")
    page = H.render_report(
        tables=list(rep.tables.values()), figures=pngs, momentum=rep.momentum,
        runs=[(k, sp.label, sp.purpose) for k, sp in rep.runs.items()],
        provenance=rep.provenance, banner=banner,
    )
    (out / "report.html").write_text(page, encoding="utf-8")
    prov = dict(rep.provenance)
    prov["wall_time_s"] = dict(prov["wall_time_s"], command_total=time.perf_counter() - t0)
    (out / "provenance.json").write_text(json.dumps(prov, indent=2, sort_keys=True, allow_nan=True), encoding="utf-8")

    for md in md_all:
        print()
        print(md, end="")
    print(f"\nwrote {len(rep.tables)} tables, {len(pngs)} figures, report.html and provenance.json under {out} "
          f"in {time.perf_counter() - t0:.1f} s")
    return 0


def _argv(args) -> list[str]:
    cmd = ["flexsat", "reproduce", "--out", str(args.out)]
    if args.quick:
        cmd.append("--quick")
    if args.jobs != 1:
        cmd += ["--jobs", str(args.jobs)]
    if args.t_final is not None:
        cmd += ["--t-final", repr(args.t_final)]
    if args.dpi != 110:
        cmd += ["--dpi", str(args.dpi)]
    return cmd
