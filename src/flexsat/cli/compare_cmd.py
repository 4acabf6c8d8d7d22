"""``flexsat compare SCENARIO_OR_RESULT... --out DIR``: several runs side by side.

Each input is a scenario TOML file or a built-in scenario name (validated and simulated; with
``--controller KIND`` once per kind) or a result folder written by ``flexsat simulate --out``
(loaded). Writes, under ``DIR``:

* ``metrics.md`` and ``metrics.csv``: the metric table, every run beside the first and its
  difference against the first (:mod:`flexsat.report.compare`);
* ``figures/*.png``: overlays of the attitude error (log scale), body torques, wheel momentum and
  modal coordinates;
* ``report.html``: the tables and figures in one self-contained page;
* ``runs/<n>/``: the result of every simulated input (``flexsat compare runs/1 ...`` reloads it).
"""

from __future__ import annotations

import json
import re
import time
from dataclasses import replace
from pathlib import Path

from flexsat.cli import output_folder, output_path


def register(sub) -> None:
    p = sub.add_parser(
        "compare", help="run or load several runs and compare them (overlay figures, metric table, report.html)",
        description="Compare runs side by side. Each input is a scenario TOML file, a built-in scenario name or a "
                    "result folder written by `flexsat simulate --out DIR`. Differences are against the first run.")
    p.add_argument("inputs", nargs="+", metavar="SCENARIO_OR_RESULT",
                   help="scenario file, built-in scenario name or result folder")
    p.add_argument("--out", required=True, type=output_path, metavar="DIR", help="output directory")
    p.add_argument("--controller", action="append", default=[], metavar="KIND",
                   help="run every scenario input with this controller.kind (repeat for several, e.g. "
                        "--controller hybrid --controller baseline); result folders are unaffected")
    p.add_argument("--label", action="append", default=[], metavar="TEXT",
                   help="legend label of each run in order (repeat once per run; default: scenario name and "
                        "controller kind, made unique)")
    p.add_argument("--t-final", type=float, default=None, help="override sim.t_final of the scenario inputs (s)")
    p.add_argument("--dpi", type=int, default=110, help="PNG resolution (default 110)")
    p.set_defaults(func=run)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "run"


def _requirement_margins(inputs, comp, out: Path) -> str:
    """The ``[requirements]`` of the scenario files among ``inputs`` (the first definition of a name wins),
    evaluated on every run: ``requirements.md`` and ``requirements.csv``; their Markdown ("" without any)."""
    from flexsat.verification.requirements import requirements_from_file
    from flexsat.verification.summary import margins_table

    reqs = {}
    for spec in inputs:
        for r in requirements_from_file(spec):
            reqs.setdefault(r.name, r)
    if not reqs:
        return ""
    md, csv = margins_table([r.label for r in comp.runs], list(reqs.values()), [r.result for r in comp.runs])
    (out / "requirements.md").write_text(md, encoding="utf-8")
    (out / "requirements.csv").write_text(csv, encoding="utf-8")
    return md


def run(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from flexsat.errors import FlexsatError

    if args.dpi < 30:
        raise FlexsatError("--dpi must be >= 30")
    if args.t_final is not None and not args.t_final > 0:
        raise FlexsatError(f"--t-final must be > 0 s, got {args.t_final}")
    t0 = time.perf_counter()
    with output_folder(args.out) as out:  # an unusable --out fails now, not after the runs; no empty one is left
        return _compare(args, out, t0)


def _compare(args, out: Path, t0: float) -> int:
    from flexsat import __version__
    from flexsat.errors import FlexsatError
    from flexsat.report.compare import CompareRun, compare_runs, resolve_input, run_label
    from flexsat.report.figures import figure_to_png
    from flexsat.sim import simulate

    # every input checked (files read, scenarios validated) before the first run
    todo = [(spec, item) for spec in args.inputs
            for item in resolve_input(spec, controllers=args.controller, t_final=args.t_final)]
    if args.label and len(args.label) != len(todo):
        raise FlexsatError(f"--label given {len(args.label)} times for {len(todo)} runs (give one per run)")
    items, ran = [], []
    for spec, item in todo:
        if isinstance(item, CompareRun):
            it = item
        else:
            # a few periods first (two MPC steps), so that the wall time reported is the run's own and
            # not numba loading or compiling the kernels on the process's first run of this kind
            simulate(replace(item, sim=replace(item.sim, t_final=min(item.sim.t_final, 2 * item.controller.t_s))))
            res = simulate(item)
            it = CompareRun(label=run_label(res), result=res, source=f"scenario {spec}")
            ran.append(len(items))
        items.append(it)
        print(f"{'ran' if len(ran) and ran[-1] == len(items) - 1 else 'loaded'} {it.label} from {spec} "
              f"({it.result.status}, {it.result.wall_time:.2f} s wall)", flush=True)
    if args.label:
        items = [replace(it, label=lab) for it, lab in zip(items, args.label)]
    comp = compare_runs(items)
    for k in ran:
        r = comp.runs[k]
        r.result.save(out / "runs" / f"{k + 1}_{_slug(r.label)}")
    (out / "metrics.md").write_text(comp.to_markdown(), encoding="utf-8")
    (out / "metrics.csv").write_text(comp.to_csv(), encoding="utf-8")
    req_md = _requirement_margins(args.inputs, comp, out)
    fdir = out / "figures"
    fdir.mkdir(exist_ok=True)
    pngs = []
    for name, fig, caption in comp.figures():
        png = figure_to_png(fig, dpi=args.dpi)
        (fdir / f"{name}.png").write_bytes(png)
        pngs.append((name, png, caption))
    from flexsat.report.compare import render_compare_html

    prov = {"flexsat_version": __version__, "inputs": list(args.inputs), "controllers": list(args.controller),
            "t_final_override": args.t_final,
            "runs": [{"label": r.label, "source": r.source, "status": r.result.status,
                      "scenario": r.result.scenario.name, "controller": r.result.scenario.controller.kind}
                     for r in comp.runs]}
    (out / "report.html").write_text(render_compare_html(comp, pngs, provenance=prov), encoding="utf-8")
    (out / "provenance.json").write_text(json.dumps(prov, indent=2, allow_nan=True), encoding="utf-8")
    print()
    print(comp.to_markdown(), end="")
    if req_md:
        print("\nrequirement margins (positive = met; docs/verification.md):")
        print(req_md, end="")
    print(f"\nwrote metrics.md, metrics.csv, {len(pngs)} figures, report.html under {out} "
          f"in {time.perf_counter() - t0:.1f} s")
    failed = [r.label for r in comp.runs if not r.result.success]
    if failed:
        import sys

        print(f"flexsat: warning: run(s) without success: {', '.join(failed)} (their metrics are n/a)",
              file=sys.stderr)
        return 1
    return 0
