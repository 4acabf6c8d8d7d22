"""Compare the hybrid controller with the ref[17]-style baseline on a shipped scenario.

The library way (this file)::

    python examples/compare_controllers.py --scenario S1 --t-final 30 --out /tmp/compare-S1

The command-line way, same runs and the same files::

    flexsat compare S1 --controller hybrid --controller baseline --t-final 30 --out /tmp/compare-S1

:func:`run` simulates the scenario once per controller kind, compares the runs with
:func:`flexsat.report.compare.compare_runs` and returns the comparison (metric table with the
differences against the first run, overlay figures). Nothing is shown; ``--out`` writes
``metrics.md``, ``metrics.csv``, ``figures/*.png`` and a self-contained ``report.html``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from flexsat.config import load_builtin, validate_scenario
from flexsat.report.compare import compare_runs, run_label
from flexsat.sim import simulate


def run(scenario: str = "S1", *, kinds=("hybrid", "baseline"), t_final: float | None = None):
    """Simulate ``scenario`` with each controller kind and return the :class:`~flexsat.report.compare.Comparison`."""
    base = load_builtin(scenario)
    if t_final is not None:
        base = replace(base, sim=replace(base.sim, t_final=t_final))
    runs = []
    for kind in kinds:
        scn = replace(base, controller=replace(base.controller, kind=kind))
        validate_scenario(scn)  # a bad combination is one clear error, before any run
        res = simulate(scn)
        runs.append((run_label(res), res))
    return compare_runs(runs)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="S1", help="built-in scenario (default S1)")
    p.add_argument("--t-final", type=float, default=None, help="shorten the runs (s)")
    p.add_argument("--out", default=None, help="write metrics.md, metrics.csv, figures/ and report.html here")
    args = p.parse_args(argv)

    comp = run(args.scenario, t_final=args.t_final)
    print(comp.to_markdown())
    by = {row.key: row for row in comp.rows}
    final = by["final_error_deg"]
    print(f"final attitude error: {comp.labels[0]} {final.values[0]:.4g} deg, {comp.labels[1]} "
          f"{final.values[1]:.4g} deg (difference {final.differences[0]:+.4g} deg)")
    if args.out:
        import matplotlib

        matplotlib.use("Agg")
        from flexsat.report.figures import figure_to_png

        out = Path(args.out)
        (out / "figures").mkdir(parents=True, exist_ok=True)
        (out / "metrics.md").write_text(comp.to_markdown(), encoding="utf-8")
        (out / "metrics.csv").write_text(comp.to_csv(), encoding="utf-8")
        for name, fig, _ in comp.figures():
            (out / "figures" / f"{name}.png").write_bytes(figure_to_png(fig))
        (out / "report.html").write_text(comp.to_html(), encoding="utf-8")
        print(f"wrote {out}/metrics.md, metrics.csv, figures/ and report.html")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
