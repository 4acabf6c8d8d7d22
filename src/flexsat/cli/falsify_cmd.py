"""``flexsat falsify CAMPAIGN --budget N --out DIR``: search a campaign's dispersion space for a counterexample.

Writes ``DIR/falsification.json`` (the report: every run's point, dispersed values, margins and objective, the
best, the first and the minimal counterexample), ``DIR/history.csv``, ``DIR/margin_history.png`` and, when
one is found, ``DIR/counterexample.toml`` and ``DIR/minimal_counterexample.toml``: scenario files that
``flexsat simulate`` re-runs bit for bit, with the campaign's requirements (docs/verification.md).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from flexsat.cli import output_path


def register(sub) -> None:
    p = sub.add_parser("falsify", help="search a campaign's dispersions for a case that breaks a requirement",
                       description="Minimise the smallest requirement margin over the campaign's dispersion space "
                                   "(docs/verification.md).")
    p.add_argument("campaign", metavar="CAMPAIGN", help="campaign TOML file, or a shipped campaign name")
    p.add_argument("--budget", type=int, required=True, metavar="N", help="the most simulations the search spends")
    p.add_argument("--out", required=True, type=output_path, metavar="DIR", help="output folder")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the search (default 0)")
    p.add_argument("--variant", default=None, metavar="NAME", help="campaign variant (default: the first)")
    p.add_argument("--method", choices=("bo", "cma"), default="bo",
                   help="bo: Bayesian optimisation (default); cma: CMA-ES")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--jobs", "-j", type=int, default=1, metavar="J",
                   help="local worker processes (default 1; 0: one per CPU core)")
    g.add_argument("--scheduler", metavar="ADDR", default=None, help="a dask.distributed scheduler address")
    p.add_argument("--batch", type=int, default=None, metavar="Q",
                   help="runs per search step, evaluated in parallel (default: the number of workers); the search "
                        "depends on Q, not on the executor")
    p.add_argument("--full-budget", action="store_true",
                   help="spend the whole budget looking for the worst case (default: stop at the first counterexample)")
    p.add_argument("--no-minimise", action="store_true", help="do not seek a minimal counterexample")
    p.set_defaults(func=run)


def _need(module: str) -> None:
    import importlib.util

    from flexsat.errors import ConfigError

    if importlib.util.find_spec(module) is None:
        pkg = {"sklearn": "scikit-learn"}.get(module, module)
        raise ConfigError(f"flexsat falsify needs the package {pkg!r}: pip install \"flexsat[verification]\"")


def run(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from flexsat.campaign import load_campaign, make_executor
    from flexsat.cli.campaign_cmd import _resolve_campaign_path
    from flexsat.errors import ConfigError
    from flexsat.verification.falsify import counterexample_toml, falsify

    _need("sklearn" if args.method == "bo" else "cma")
    if args.budget < 1:
        raise ConfigError(f"--budget must be >= 1, got {args.budget}")
    if args.batch is not None and args.batch < 1:
        raise ConfigError(f"--batch must be >= 1, got {args.batch}")
    path = _resolve_campaign_path(args.campaign)
    campaign = load_campaign(path)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from flexsat.cli.progress import ProgressBar

    bar = ProgressBar("falsify", "run")

    def progress(done, total, best):
        bar(done, total)

    with make_executor(args.jobs, args.scheduler) as ex:
        q = args.batch or ex.workers
        res = falsify(campaign, args.variant, budget=args.budget, seed=args.seed, executor=ex, method=args.method,
                      batch=q, stop_at_first=not args.full_budget, minimise=not args.no_minimise,
                      progress=progress)
    bar.finish()
    report = res.describe()
    report["method"] = args.method
    report["batch"] = q
    report["command"] = sys.argv
    (out / "falsification.json").write_text(json.dumps(report, indent=1, default=float, allow_nan=True))
    with open(out / "history.csv", "w", encoding="utf-8") as fh:
        names = [r.name for r in campaign.requirements]
        fh.write("run,objective,counterexample," + ",".join(res.labels) + ","
                 + ",".join(f"margin_{n}" for n in names) + "\n")
        for e in res.evaluations:
            m = e.margins()
            fh.write(f"{e.number},{e.objective!r},{int(e.counterexample)}," + ",".join(repr(float(x)) for x in e.u)
                     + "," + ",".join(repr(m.get(n, {}).get("margin", math.nan)) for n in names) + "\n")
    from flexsat.campaign.report import figure_to_png
    from flexsat.verification.plots import plot_margin_history

    fig, _ = plot_margin_history(res)
    (out / "margin_history.png").write_bytes(figure_to_png(fig))
    print(f"falsify {campaign.name} ({res.variant}, {args.method}, seed {args.seed}): {res.runs} runs"
          + (f" + {res.minimisation_runs} to minimise" if res.minimisation_runs else ""))
    best = res.best
    if best is not None:
        print(f"  best: run {best.number}, smallest margin / scale = {best.objective:.6g}")
        for n, m in best.margins().items():
            print(f"    {n}: margin {m['margin']:.6g} at t = {m['crit_time']:.6g} s ({'met' if m['met'] else 'VIOLATED'})")
    f = res.first_counterexample
    if f is None:
        print(f"  no counterexample in {res.runs} runs (every requirement met); wrote {out}/falsification.json, "
              "history.csv, margin_history.png")
        return 0
    (out / "counterexample.toml").write_text(counterexample_toml(campaign, res.variant, f), encoding="utf-8")
    files = ["counterexample.toml"]
    print(f"  first counterexample: run {f.number} of {res.runs}")
    if res.minimal is not None:
        (out / "minimal_counterexample.toml").write_text(
            counterexample_toml(campaign, res.variant, res.minimal, title="minimal counterexample"), encoding="utf-8")
        files.append("minimal_counterexample.toml")
        moved = [d.name for d in campaign.dispersions if d.name not in res.minimal.nominal]
        print(f"  minimal counterexample: {len(moved)} of {len(campaign.dispersions)} dispersions moved from "
              f"nominal ({', '.join(moved)})")
    print(f"wrote {out}/falsification.json, history.csv, margin_history.png, {', '.join(files)} "
          f"(re-run one with: flexsat simulate {out}/{files[0]} --out DIR)")
    return 0
