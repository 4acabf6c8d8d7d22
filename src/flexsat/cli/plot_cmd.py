"""``flexsat plot RESULT_DIR``: the standard figures and a one-run report.html of a saved run.

Also what ``flexsat simulate --plots`` calls after a run: ``DIR/figures/*.png`` (the figures of
:func:`flexsat.report.quicklook.standard_figures` that apply to the run) and ``DIR/report.html``
(summary, metrics, the figures embedded; self-contained).
"""

from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("plot", help="write the standard figures and a one-run report.html of a result folder",
                       description="Read a result folder written by `flexsat simulate --out DIR` and write "
                                   "DIR/figures/*.png and DIR/report.html.")
    p.add_argument("dir", metavar="RESULT_DIR", help="result folder (holds result.json)")
    p.add_argument("--dpi", type=int, default=110, help="PNG resolution (default 110)")
    p.set_defaults(func=run)


def write_quicklook(result, out: Path, *, metrics: dict | None = None, dpi: int = 110) -> list[Path]:
    """Write ``out/figures/<name>.png`` and ``out/report.html`` for one run; return the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    from flexsat.report.figures import figure_to_png
    from flexsat.report.quicklook import run_report_html, standard_figures

    fdir = out / "figures"
    fdir.mkdir(parents=True, exist_ok=True)
    pngs, written = [], []
    for name, fig, caption in standard_figures(result):
        png = figure_to_png(fig, dpi=dpi)
        path = fdir / f"{name}.png"
        path.write_bytes(png)
        written.append(path)
        pngs.append((name, png, caption))
    page = run_report_html(result, pngs, metrics=metrics, provenance=result.provenance)
    (out / "report.html").write_text(page, encoding="utf-8")
    return written + [out / "report.html"]


def run(args) -> int:
    from flexsat.errors import FlexsatError
    from flexsat.report.compare import load_or_run

    if args.dpi < 30:
        raise FlexsatError("--dpi must be >= 30")
    d = Path(args.dir)
    if not d.is_dir():
        raise FlexsatError(f"{args.dir}: no such result folder")
    (item,) = load_or_run(str(d))  # a folder: loaded, never run; one line for a folder without result.json
    written = write_quicklook(item.result, d, dpi=args.dpi)
    print(f"wrote {len(written) - 1} figures in {d / 'figures'} and {d / 'report.html'}")
    return 0
