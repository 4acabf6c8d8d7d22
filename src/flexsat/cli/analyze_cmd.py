"""``flexsat analyze SCENARIO --out DIR`` (frequency-domain analysis, stability margins, rules) and
``flexsat tune SCENARIO`` (the controller section derived from the spacecraft). docs/analysis.md.

``analyze`` writes, under ``DIR``: ``margins.md`` and ``margins.csv`` (every loop broken at one actuator or
sensor channel: margins, the modes' margins, the rule checks), ``poles.md`` (closed-loop poles with their damping),
``figures/{bode,nichols}_{actuators,sensors}.png`` and ``report.html`` (self-contained). Its exit code is 0 when
every rule of the scenario's ``[analysis]`` section holds, 1 when one fails, 2 for bad input.
"""

from __future__ import annotations

import json
import time

import numpy as np

from flexsat.cli import output_folder, output_path


def register(sub) -> None:
    p = sub.add_parser("analyze", help="linearise the closed loop, Bode/Nichols plots, stability margins against "
                                       "the scenario's [analysis] rules (exit 1 when one fails)",
                       description="Frequency-domain analysis of the scenario's controller (pd, lqr or hybrid) on "
                                   "the flexible plant linearised at rest: loops broken at the actuators and at the "
                                   "sensors, rigid-body and modal margins, closed-loop poles (docs/analysis.md).")
    p.add_argument("scenario", help="scenario TOML file or built-in name")
    p.add_argument("--out", required=True, type=output_path, metavar="DIR", help="output directory")
    p.add_argument("--controller", default=None, metavar="KIND", choices=("pd", "lqr", "hybrid"),
                   help="analyse this controller.kind instead of the scenario's")
    p.add_argument("--dpi", type=int, default=110, help="PNG resolution (default 110)")
    p.set_defaults(func=run)
    t = sub.add_parser("tune", help="print the controller settings derived from the spacecraft (TOML, commented)",
                       description="Derive the gains of a controller from the nominal spacecraft (inertia, torque "
                                   "and momentum authority, wanted bandwidth, first flexible mode; the rules of "
                                   "docs/analysis.md) and print them as TOML with a comment on each number.")
    t.add_argument("scenario", help="scenario TOML file or built-in name")
    t.add_argument("--controller", default=None, metavar="KIND", choices=("pd", "lqr", "hybrid"),
                   help="tune this controller.kind instead of the scenario's")
    t.add_argument("--out", default=None, type=output_path, metavar="FILE", help="also write the TOML to FILE")
    t.set_defaults(func=run_tune)


def _scenario(args):
    from dataclasses import replace

    from flexsat.cli.simulate_cmd import load_any
    from flexsat.config import validate_scenario

    scn = load_any(args.scenario)
    if args.controller:
        scn = replace(scn, controller=replace(scn.controller, kind=args.controller))
    validate_scenario(scn)
    return scn


def run(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from flexsat.analysis.linear import require_control
    from flexsat.errors import FlexsatError

    require_control()  # one line naming the extra, before anything is written
    if args.dpi < 30:
        raise FlexsatError("--dpi must be >= 30")
    t0 = time.perf_counter()
    scn = _scenario(args)
    if scn.controller.kind not in ("pd", "lqr", "hybrid"):
        raise FlexsatError(f"controller.kind = {scn.controller.kind!r} has no linear form; analyze takes pd, lqr or "
                           "hybrid (--controller KIND)")
    from flexsat.analysis.loops import loop_system
    from flexsat.analysis.margins import analyze

    ls = loop_system(scn)
    res = analyze(ls, scn.analysis)
    with output_folder(args.out) as out:
        from flexsat import __version__
        from flexsat.report.analysis_figures import (margins_csv, margins_markdown, plot_bode, plot_nichols,
                                                     poles_markdown, render_analysis_html)
        from flexsat.report.figures import figure_to_png

        (out / "margins.md").write_text(margins_markdown(res), encoding="utf-8")
        (out / "margins.csv").write_text(margins_csv(res), encoding="utf-8")
        (out / "poles.md").write_text(poles_markdown(res), encoding="utf-8")
        fdir = out / "figures"
        fdir.mkdir(exist_ok=True)
        pngs = []
        import matplotlib.pyplot as plt

        for where, tag in (("input", "actuators"), ("output", "sensors")):
            for name, fn in (("bode", plot_bode), ("nichols", plot_nichols)):
                fig, _ = fn(res, where)
                png = figure_to_png(fig, dpi=args.dpi)
                plt.close(fig)
                (fdir / f"{name}_{tag}.png").write_bytes(png)
                pngs.append((f"{name}_{tag}", png, f"{name.capitalize()} of the loops broken at the {tag} "
                                                   "(dotted: the structural modes)"))
        prov = {"flexsat_version": __version__, "scenario": scn.name, "input": args.scenario,
                "controller.kind": scn.controller.kind, "controller.variant": scn.controller.variant,
                "tuning.mode": scn.tuning.mode, "sample_time_s": ls.dt, "loop": ls.note,
                "rules": json.dumps(res.rules)}
        (out / "report.html").write_text(render_analysis_html(res, pngs, title=f"flexsat analyze: {scn.name} "
                                                              f"({scn.controller.kind})", provenance=prov),
                                         encoding="utf-8")
        (out / "provenance.json").write_text(json.dumps(prov, indent=2), encoding="utf-8")
        print(f"scenario {scn.name}: controller {scn.controller.kind} ({ls.note})")
        print(margins_markdown(res), end="")
        print(f"wrote margins.md, margins.csv, poles.md, {len(pngs)} figures, report.html under {out} in "
              f"{time.perf_counter() - t0:.1f} s")
    return 0 if res.passed else 1


def _toml_value(v) -> str:
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(f"{float(x):.6g}" for x in np.asarray(v).ravel()) + "]"
    if isinstance(v, float):
        return f"{v:.6g}"
    return repr(v)


def tune_toml(scn) -> str:
    """The tuned section of ``scn.controller.kind`` as TOML, one comment line per number (its rule)."""
    from flexsat.control.tuning import authority, tuned_sections

    tu = tuned_sections(scn)
    au = authority(scn)
    lines = [f"# flexsat tune: {scn.name}, controller.kind = {scn.controller.kind!r} (docs/analysis.md)",
             f"# nominal J_ii = {_toml_value(au.J_diag)} kg m^2; torque authority per axis "
             f"{_toml_value(au.tau_axis)} N m; momentum authority {_toml_value(au.h_axis)} N m s; first mode "
             f"{au.omega_f1:.4g} rad/s",
             f"# bandwidth omega_c = {tu.omega_c:.4g} rad/s"]
    by = {}
    for path, v in tu.values.items():
        sec, key = path.split(".", 1)
        by.setdefault(sec, []).append((key, v, tu.notes[path]))
    run_mode = "spacecraft" if scn.controller.kind == "hybrid" else '"auto" (the default) or "spacecraft"'
    lines += ["[tuning]", f"# the values below are what mode = {run_mode} derives at run time; with mode = "
              '"manual" the values as written are used', 'mode = "manual"']
    for sec, items in by.items():
        lines.append(f"[{sec}]")
        for key, v, note in items:
            lines.append(f"# {note}")
            lines.append(f"{key} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"


def run_tune(args) -> int:
    scn = _scenario(args)
    text = tune_toml(scn)
    print(text, end="")
    if args.out:
        from pathlib import Path

        Path(args.out).write_text(text, encoding="utf-8")
        print(f"# wrote {args.out}")
    return 0
