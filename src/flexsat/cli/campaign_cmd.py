"""``flexsat campaign``, ``flexsat campaign-report`` and ``flexsat campaign-rerun``: Monte Carlo campaigns.

* ``flexsat campaign CAMPAIGN --out DIR [--jobs N | --scheduler ADDR] [--resume] [--runs N]``
  runs a campaign file (or a shipped one by name, e.g. ``smoke``) into ``DIR``, with a
  progress bar and ETA on a terminal (:mod:`flexsat.cli.progress`; one line per phase everywhere), then prints per variant the success rate with its
  Wilson 95 % interval, the 5/50/95 percentiles of the key metrics and the worst runs.
* ``flexsat campaign-report DIR`` writes ``DIR/figures/*.png`` and a self-contained
  ``DIR/report.html``.
* ``flexsat campaign-rerun CAMPAIGN --index I --variant V`` reproduces one run exactly
  (metrics on stdout; ``--out`` its trajectory as Parquet, ``--scenario-out`` its scenario TOML).

See :mod:`flexsat.campaign.spec` for the campaign file format.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from pathlib import Path

from flexsat.cli import output_path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "campaign",
        help="run a Monte Carlo robustness campaign",
        description="Run (or resume) a Monte Carlo campaign file into an output folder.",
    )
    p.add_argument("campaign", metavar="CAMPAIGN", help="campaign TOML file, or a shipped campaign name (e.g. smoke)")
    p.add_argument("--out", required=True, type=output_path, metavar="DIR", help="output folder (parts, summary.parquet, provenance)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--jobs", "-j", type=int, default=1, metavar="N",
                   help="local worker processes (default 1: in-process; 0: one per CPU core)")
    g.add_argument("--scheduler", metavar="ADDR", default=None,
                   help="address of a running dask.distributed scheduler (tcp://host:8786)")
    p.add_argument("--scheduler-timeout", type=float, default=None, metavar="S",
                   help="seconds to reach the --scheduler before giving up (default 5)")
    p.add_argument("--resume", action="store_true",
                   help="continue DIR: skip the (index, variant) pairs already done; unreadable parts are moved to "
                        "DIR/parts/damaged/ and rerun, a damaged provenance.json is rebuilt (with a warning)")
    p.add_argument("--no-host-info", action="store_true",
                   help="leave the host name and absolute paths out of DIR/provenance.json (default: recorded, "
                        "unless FLEXSAT_NO_HOST_INFO=1)")
    p.add_argument("--runs", type=int, default=None, metavar="N", help="override the number of runs of the file")
    p.add_argument("--chunk-size", type=int, default=None, metavar="N", help="runs per work unit (default: automatic)")
    p.add_argument("--no-trajectories", action="store_true", help="do not re-run the worst/sampled runs for trajectories")
    p.add_argument("--worst", type=int, default=None, metavar="K",
                   help="worst runs to print per variant (default: output.worst of the campaign file, 5 unless set; "
                        "the same K the report lists and the trajectories keep)")
    p.add_argument("--run-fn", default=None, metavar="MODULE:FUNC",
                   help="advanced: run function scenario -> {metric: float} (default: simulate + compute_metrics)")
    p.add_argument("--trajectory-fn", default=None, metavar="MODULE:FUNC",
                   help="advanced: trajectory function scenario -> DataFrame (default: simulate().to_pandas())")
    p.set_defaults(func=_campaign)

    r = subparsers.add_parser(
        "campaign-report",
        help="figures and an HTML report of a campaign folder",
        description="Plot a campaign folder and write DIR/figures/*.png and DIR/report.html.",
    )
    r.add_argument("dir", metavar="DIR", help="campaign output folder")
    r.add_argument("--html", default=None, metavar="FILE", help="report path (default DIR/report.html)")
    r.add_argument("--metric", default=None, metavar="NAME",
                   help="metric of the CDF and scatter plots (default: output.cdf_metric of the campaign)")
    r.add_argument("--worst", type=int, default=None, metavar="K",
                   help="worst runs to list per variant (default: output.worst of the campaign file, 5 unless set)")
    r.add_argument("--full-paths", action="store_true",
                   help="show the campaign file's path as recorded (default: its file name only)")
    r.set_defaults(func=_report)

    q = subparsers.add_parser(
        "campaign-rerun",
        help="reproduce one run of a campaign exactly",
        description="Rebuild the dispersed scenario of one (index, variant) and simulate it.",
    )
    q.add_argument("campaign", metavar="CAMPAIGN", help="campaign TOML file or shipped name")
    q.add_argument("--index", type=int, required=True, metavar="I",
                   help="run index, >= 0; a run depends on the seed and its index only, so an index beyond the "
                        "file's runs (a campaign run with --runs N) is reproduced too")
    q.add_argument("--variant", default=None, metavar="NAME", help="variant (default: the first)")
    q.add_argument("--out", default=None, metavar="FILE", help="write the trajectory as Parquet")
    q.add_argument("--scenario-out", default=None, metavar="FILE", help="write the run's full scenario as TOML")
    q.set_defaults(func=_rerun)


# ------------------------------------------------------------------------------------ helpers


def _resolve_campaign_path(arg: str) -> Path:
    from flexsat.campaign import builtin_campaign_names, builtin_campaign_path

    p = Path(arg)
    if p.is_file():
        return p
    if arg in builtin_campaign_names():
        return builtin_campaign_path(arg)
    raise OSError(f"no such campaign file {arg!r} (shipped campaigns: {', '.join(builtin_campaign_names())})")


def _import_callable(spec: str):
    from flexsat.errors import ConfigError, untrusted_mode, untrusted_refusal

    if untrusted_mode():  # nothing named on the command line of an untrusted campaign is imported either
        raise ConfigError(f"--run-fn: {untrusted_refusal(repr(spec))}")
    mod, sep, name = spec.partition(":")
    if not sep or not mod or not name:
        raise ConfigError(f"expected MODULE:FUNC, got {spec!r}")
    try:
        obj = getattr(importlib.import_module(mod), name)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"cannot import {spec!r}: {exc}") from None
    if not callable(obj):
        raise ConfigError(f"{spec!r} is not callable")
    return obj


def _fmtv(x) -> str:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.4g}"


def print_summary(df, summaries, campaign_desc: dict, *, worst: int = 5, rank_by: str = "final_error_deg",
                  rank_order: str = "desc", out=None) -> None:
    """Per variant: success rate with Wilson 95 % CI, percentiles, worst runs with dispersed values."""
    out = sys.stdout if out is None else out  # resolved per call: sys.stdout may be replaced
    from flexsat.campaign.stats import worst_runs

    crit = campaign_desc.get("success", [])
    print(f"campaign {campaign_desc.get('name')}: {df['index'].nunique()} runs x {len(summaries)} variants; "
          f"success = ok and " + (", ".join(crit) if crit else "(no criteria)"), file=out)
    from flexsat.campaign.plots import dispersed_columns

    disp_cols = dispersed_columns(df)
    for s in summaries:
        print(f"\n{s.variant}: {s.n_valid} valid ({s.n_ok} ok, {s.n_failed} failed), {s.n_invalid} invalid; "
              f"success {s.n_success}/{s.n_valid} = {100 * s.success_rate:.1f} % "
              f"[{100 * s.ci_low:.1f}, {100 * s.ci_high:.1f}] (Wilson 95 %)", file=out)
        if s.percentiles:
            from flexsat.metrics import metric_unit

            w = max(len(m) for m in s.percentiles)
            print(f"  {'metric (ok runs)':<{w}}  {'p5':>10} {'p50':>10} {'p95':>10}  unit", file=out)
            for m, (a, b, c) in s.percentiles.items():
                print(f"  {m:<{w}}  {_fmtv(a):>10} {_fmtv(b):>10} {_fmtv(c):>10}  {metric_unit(m)}", file=out)
        _print_margins(df, s.variant, campaign_desc, out)
        if worst > 0:
            from flexsat.metrics import metric_unit

            wr = worst_runs(df, s.variant, rank_by, worst, rank_order)
            if len(wr):
                unit = metric_unit(rank_by)
                print(f"  {len(wr)} worst runs (failed first, then by {rank_by}{f' ({unit})' if unit else ''} "
                      f"{rank_order}):", file=out)
            col = f"metric.{rank_by}"
            for _, r in wr.iterrows():
                val = _fmtv(r[col]) if col in r.index and not (r["status"] != "ok" and math.isnan(r[col])) else "n/a"
                head = f"    #{int(r['index'])} {r['status']} {rank_by}={val}"
                if r["status"] != "ok" and r.get("error"):
                    head += f" ({r['error']})"
                vals = " ".join(f"{c.removeprefix('disp.')}={_fmtv(r[c])}" for c in disp_cols)
                print(head, file=out)
                if vals:
                    print(f"      {vals}", file=out)
    bad = df[df["status"] != "ok"]
    if len(bad):
        counts = bad.groupby(["status", "error"], dropna=False).size().sort_values(ascending=False).head(5)
        print("\nmost frequent failure/invalid messages:", file=out)
        for (st, msg), n in counts.items():
            print(f"  {n} x {st}: {msg}", file=out)


def _margin_figures(df, requirements, variants) -> list:
    """The report's requirement figures (docs/verification.md): margin distributions, margin vs each dispersed
    value."""
    from flexsat.verification.plots import plot_margin_distributions, plot_margin_vs_parameters
    from flexsat.verification.summary import requirement_names

    have = set(requirement_names(df))
    reqs = [r for r in requirements if r["name"] in have]
    if not reqs:
        return []
    fig, _ = plot_margin_distributions(df, reqs, variants)
    out = [("Requirement margins: empirical CDF per variant (positive = met; the runs left of 0 violate it)", fig,
            "margins")]
    for r in reqs:
        fig, _ = plot_margin_vs_parameters(df, r["name"], variants, r.get("unit", ""))
        out.append((f"Margin of {r['name']} ({r['formula']}) against each dispersed value", fig,
                    f"margin_{r['name']}"))
    return out


def _print_margins(df, variant: str, campaign_desc: dict, out) -> None:
    """Each requirement's margins over the variant's runs (docs/verification.md): smallest (run, critical
    time), p5, p50, violations."""
    from flexsat.verification.summary import margin_rows

    units = {r["name"]: r.get("unit", "") for r in campaign_desc.get("requirements", [])}
    rows = margin_rows(df, [variant], units)
    if not rows:
        return
    w = max(len(r["requirement"]) + len(r["unit"]) + 3 for r in rows)
    print(f"  {'requirement margin':<{w}}  {'min':>10} {'p5':>10} {'p50':>10}  violated  worst run (critical time)",
          file=out)
    for r in rows:
        label = f"{r['requirement']} [{r['unit']}]" if r["unit"] else r["requirement"]
        worst = (f"#{r['worst_index']} (t = {_fmtv(r['worst_crit_time'])} s)" if r["worst_index"] is not None
                 else "-")
        print(f"  {label:<{w}}  {_fmtv(r['min']):>10} {_fmtv(r['p5']):>10} {_fmtv(r['p50']):>10}  "
              f"{r['violated']:>4}/{r['runs']:<4} {worst}", file=out)


# ------------------------------------------------------------------------------------ commands


def _campaign(args: argparse.Namespace) -> int:
    from flexsat.campaign import load_campaign, make_executor, run_campaign

    path = _resolve_campaign_path(args.campaign)
    run_fn = _import_callable(args.run_fn) if args.run_fn else None
    traj_fn = _import_callable(args.trajectory_fn) if args.trajectory_fn else None
    campaign = load_campaign(path, metric_names=None if run_fn else True)
    if args.runs is not None:
        campaign = campaign.with_runs(args.runs)
    from flexsat.campaign.executors import DEFAULT_CONNECT_TIMEOUT_S
    from flexsat.errors import ConfigError

    if args.chunk_size is not None and args.chunk_size < 1:
        raise ConfigError("--chunk-size must be >= 1")
    timeout = DEFAULT_CONNECT_TIMEOUT_S if args.scheduler_timeout is None else args.scheduler_timeout
    if not (math.isfinite(timeout) and timeout > 0):
        raise ConfigError(f"--scheduler-timeout must be a positive number of seconds, got {timeout}")
    from flexsat.cli.progress import ProgressBar

    bar = ProgressBar("campaign", "row")  # drawn only when stderr is a terminal
    out = Path(args.out)
    try:
        with make_executor(args.jobs, args.scheduler, connect_timeout=timeout) as ex:
            outcome = run_campaign(campaign, out, executor=ex, resume=args.resume, run_fn=run_fn,
                                   trajectory_fn=traj_fn, trajectories=not args.no_trajectories,
                                   chunk_size=args.chunk_size, progress=bar, command=sys.argv,
                                   campaign_path=str(path.resolve()),
                                   host_info=False if args.no_host_info else None)
    except KeyboardInterrupt:
        bar.finish()
        print(f"flexsat: interrupted; finished runs are saved in {out / 'parts'}; continue with --resume",
              file=sys.stderr)
        return 130
    bar.finish()
    if outcome.summary is None:
        print("no runs", file=sys.stderr)
        return 0
    print(f"{outcome.n_new} rows run, {outcome.n_skipped} already done, in {outcome.elapsed_s:.1f} s; "
          f"results in {out}/summary.parquet", file=sys.stderr)
    print_summary(outcome.summary, outcome.summaries, campaign.describe(),
                  worst=campaign.output.worst if args.worst is None else args.worst,
                  rank_by=campaign.output.rank_by, rank_order=campaign.output.rank_order)
    ntraj = sum(1 for e in outcome.trajectories if e.get("file"))
    if outcome.trajectories:
        print(f"\n{ntraj} trajectories saved in {out / 'trajectories'}", file=sys.stderr)
    return 0


def _report(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from flexsat.campaign import plots, read_provenance, read_summary, read_trajectories
    from flexsat.campaign.report import build_report_html, figure_to_png
    from flexsat.campaign.stats import summarize, worst_runs

    d = Path(args.dir)
    prov = read_provenance(d)
    df = read_summary(d)
    camp = prov.get("campaign", {})
    outp = camp.get("output", {})
    variants = prov.get("variant_order") or list(dict.fromkeys(df["variant"]))
    metric = args.metric or outp.get("cdf_metric", "settle_time")
    summaries = summarize(df, variants, outp.get("percentiles_of", ()))
    figs = []
    fig, _ = plots.plot_metric_cdf(df, metric, variants=variants)
    figs.append((f"Empirical CDF of {metric} per variant (denominator: valid runs; never settled or failed "
                 "runs keep the curve below 1)", fig, "cdf"))
    fig, _ = plots.plot_success_rates(summaries)
    figs.append(("Success rate per variant with Wilson 95 % intervals", fig, "success"))
    for m in dict.fromkeys([metric, outp.get("rank_by", "final_error_deg")]):
        if f"metric.{m}" in df.columns:
            fig, _ = plots.plot_metric_vs_parameters(df, m, variants=variants)
            figs.append((f"{m} against each dispersed value (ok runs)", fig, f"scatter_{m}"))
    figs += _margin_figures(df, camp.get("requirements", []), variants)
    entries = read_trajectories(d)
    for role in ("sample", "worst"):
        groups = {v: [e["data"] for e in entries if e["variant"] == v and role in e["roles"] and e["data"] is not None]
                  for v in variants}
        groups = {v: f for v, f in groups.items() if f}
        if groups:
            fig, _ = plots.plot_error_envelopes(groups)
            what = "a subsample of the first valid runs" if role == "sample" else "the worst runs"
            figs.append((f"Attitude-error envelopes over time from {what}", fig, f"envelope_{role}"))
    fdir = d / "figures"
    fdir.mkdir(exist_ok=True)
    for _, fig, stem in figs:
        (fdir / f"{stem}.png").write_bytes(figure_to_png(fig))
    rank_by = outp.get("rank_by", "final_error_deg")
    show = ["index", "status", f"metric.{rank_by}"] + [c for c in (f"metric.{metric}",) if c != f"metric.{rank_by}"]
    show += plots.dispersed_columns(df)
    worst = {}
    from flexsat.campaign.spec import OutputPlan

    k = int(outp.get("worst", OutputPlan.worst)) if args.worst is None else args.worst
    for v in variants:
        w = worst_runs(df, v, rank_by, k, outp.get("rank_order", "desc"))
        worst[v] = w[[c for c in show if c in w.columns]]
    bad = df[df["status"] != "ok"]
    errors = []
    if len(bad):
        for (v, st, msg), n in bad.groupby(["variant", "status", "error"], dropna=False).size().items():
            errors.append((v, st, None if isinstance(msg, float) else msg, int(n)))
    page = build_report_html(prov, summaries, figures=[(c, f) for c, f, _ in figs], worst=worst, errors=errors,
                             full_paths=args.full_paths)
    html_path = Path(args.html) if args.html else d / "report.html"
    html_path.write_text(page, encoding="utf-8")
    print(f"wrote {html_path} and {len(figs)} figures in {fdir}")
    return 0


def _rerun(args: argparse.Namespace) -> int:
    from flexsat.campaign import case_scenario, load_campaign
    from flexsat.metrics import metric_unit, run_metrics
    from flexsat.sim import simulate

    path = _resolve_campaign_path(args.campaign)
    campaign = load_campaign(path)
    variant = args.variant or campaign.variant_names[0]
    if args.index < 0:  # no upper bound: `flexsat campaign --runs N` runs indices beyond the file's `runs`
        from flexsat.errors import ConfigError

        raise ConfigError(f"--index {args.index}: a run index is >= 0")
    scn = case_scenario(campaign, args.index, variant)
    if args.scenario_out:
        from flexsat.config import dumps_scenario

        Path(args.scenario_out).write_text(dumps_scenario(scn), encoding="utf-8")
    res = simulate(scn)
    for k, v in run_metrics(res, scn).items():
        unit = metric_unit(k)
        print(f"{k} = {_fmtv(v)}" + (f" {unit}" if unit and unit != "-" and math.isfinite(v) else ""))
    if args.out:
        res.to_parquet(args.out)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0
