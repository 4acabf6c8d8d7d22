"""``flexsat simulate SCENARIO --out DIR``: one closed-loop run, its result files and a metrics table."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from flexsat.cli import output_folder, output_path


def register(sub) -> None:
    p = sub.add_parser("simulate", help="run one closed-loop scenario and write the result and its metrics")
    p.add_argument("scenario", help="scenario TOML file or built-in name (see `flexsat scenarios`)")
    p.add_argument("--out", required=True, type=output_path, help="output directory")
    p.add_argument("--t-final", type=float, default=None, help="override sim.t_final (s)")
    p.add_argument("--plots", action="store_true",
                   help="also write the standard figures (DIR/figures/*.png) and a one-run DIR/report.html")
    p.set_defaults(func=run)


def load_any(spec: str):
    """A scenario from a TOML path or a built-in name."""
    from flexsat import config

    if Path(spec).suffix.lower() == ".toml" or Path(spec).exists():
        return config.load_scenario(spec)
    return config.load_builtin(spec)


def scenario_requirements(spec: str, scn) -> tuple:
    """The ``[requirements]`` of a scenario file (none for a built-in), checked against the scenario."""
    from flexsat.verification.requirements import check_events, requirements_from_file

    if not (Path(spec).suffix.lower() == ".toml" or Path(spec).exists()):
        return ()
    reqs = requirements_from_file(spec)
    check_events(reqs, scn, spec)
    return reqs


def format_margins(margins) -> str:
    """One line per requirement: margin (unit), critical time, met or VIOLATED."""
    lines = ["  requirement margins (positive = met):"]
    for g in margins:
        unit = f" {g.unit}" if g.unit and g.unit != "mixed" else ""
        lines.append(f"  {g.name:<24s} {g.margin:.6g}{unit} at t = {g.crit_time:.6g} s "
                     f"({'met' if g.met else 'VIOLATED'})")
    return "\n".join(lines)


_NEVER = ("t_speed_limit", "t_saturation_est")  # inf: the wheels never reach (or approach) their speed limit

#: The metrics of the ``flexsat simulate`` table, in order (those the run has; all in metrics.json).
TABLE_METRICS = (
    "settle_2pct_phi", "settle_2pct_theta", "settle_2pct_psi", "settle_abs_phi", "settle_abs_theta",
    "settle_abs_psi", "t_min_phi", "t_min_theta", "t_min_psi", "rise_time", "overshoot_pct", "peak_torque",
    "peak_rate_deg_s", "peak_eta", "eta_settle", "final_error_deg", "peak_tracking_error_deg", "final_hw_norm",
    "ledger_residual", "mpc_branch_fraction_0", "mpc_branch_fraction_1", "mpc_branch_fraction_2", "peak_hw_norm",
    "peak_wheel_speed", "frac_torque_limit", "frac_voltage_limit", "frac_speed_limit", "time_torque_limit",
    "time_voltage_limit", "time_speed_limit", "t_speed_limit", "t_saturation_est", "hold_from_s", "ape_p95_arcsec",
    "rpe_p95_arcsec", "knowledge_p95_arcsec", "knowledge_rms_arcsec", "hold_error_p95_arcsec",
    "hold_rate_jitter_rms", "T_jit_max", "track_peak_error_slew_deg", "track_settle_time",
    "track_vib_settle_after_slew", "track_lower_bound",
)


def format_metric_value(key: str, v: float) -> str:
    """``"12.3 s"``; ``not settled`` / ``never`` for an infinite settling or limit time, ``n/a`` for NaN."""
    from flexsat.metrics import metric_unit

    if math.isnan(v):
        return "n/a"
    if math.isinf(v):
        return "never" if key in _NEVER else "not settled"
    unit = metric_unit(key)
    return f"{v:.6g}" + (f" {unit}" if unit and unit != "-" else "")


def format_metrics_table(metrics: dict[str, float]) -> str:
    """A two-column text table of the main metrics, each value with its unit (flexsat.metrics.METRIC_UNITS)."""
    return "\n".join(f"  {k:<27s} {format_metric_value(k, metrics[k])}" for k in TABLE_METRICS if k in metrics)


#: ``flexsat simulate`` warns when the wheels spent at least this fraction of the run at their voltage or speed
#: limit (a current-loop transient at a step command touches the voltage limit for a few samples: S2 0.5 %).
SATURATION_WARN_FRACTION = 0.01


def saturation_warning(metrics: dict[str, float]) -> str:
    """``"the wheels were at their voltage limit 12.5 % of the time, ..."`` when the voltage or speed limit held for
    at least ``SATURATION_WARN_FRACTION`` of the run (authority lost; flexsat.metrics.limit_fractions), with the
    torque limit beside them; ``""`` otherwise."""
    what = {"frac_voltage_limit": "voltage", "frac_speed_limit": "speed", "frac_torque_limit": "torque"}
    if not any(metrics.get(k, 0.0) >= SATURATION_WARN_FRACTION for k in ("frac_voltage_limit", "frac_speed_limit")):
        return ""
    parts = [f"{name} limit {100.0 * metrics[k]:.3g} %" for k, name in what.items() if metrics.get(k, 0.0) > 0.0]
    return ("the wheels were at their " + ", ".join(parts) + " of the time: the commanded torque was not delivered "
            "(see frac_*_limit in metrics.json)")


def run(args) -> int:
    from dataclasses import replace

    from flexsat.config import validate_scenario
    from flexsat.errors import Interrupted
    from flexsat.sim import simulate

    scn = load_any(args.scenario)
    reqs = scenario_requirements(args.scenario, scn)
    if args.t_final is not None:
        scn = replace(scn, sim=replace(scn.sim, t_final=args.t_final))
    validate_scenario(scn)
    with output_folder(args.out) as out:  # an unusable --out fails now, not after the run; no empty one is left
        try:
            from flexsat.kernels import compile_ahead

            compile_ahead(scn)  # a cold kernel cache: the plant's and the controller's kernels on two cores
            res = simulate(scn)
        except Interrupted as exc:  # Ctrl-C: the partial result, marked so, then exit 130
            return _interrupted(exc.result, out)
        return _write(args, scn, res, out, reqs)


def _samples_note(res) -> str:
    return f"partial output up to t = {float(res.t[-1]):.6g} s" if len(res.t) else "no samples"


def _interrupted(res, out: Path) -> int:
    from flexsat.metrics import metric_units, run_metrics

    res.save(out)
    m = run_metrics(res)  # all NaN but the bounds: the run did not succeed
    (out / "metrics.json").write_text(json.dumps(m, indent=2, default=float, allow_nan=True))
    (out / "metric_units.json").write_text(json.dumps(metric_units(m), indent=2))
    print(f"wrote {out}/trajectory.parquet, mpc.parquet, result.json (status interrupted, "
          f"{_samples_note(res)}), metrics.json (NaN)")
    print(f"flexsat: {res.message}", file=sys.stderr)
    return 130


def _write(args, scn, res, out: Path, reqs=()) -> int:
    from flexsat.metrics import metric_units, run_metrics

    res.save(out)
    m = run_metrics(res)  # all NaN but the bounds when the run did not succeed
    margins = []
    if reqs:  # the file's [requirements]: each one's margin and critical time (docs/verification.md)
        from flexsat.verification.requirements import evaluate_requirements, margins_as_metrics

        margins = evaluate_requirements(reqs, res, m)
        m.update(margins_as_metrics(margins))
    (out / "metrics.json").write_text(json.dumps(m, indent=2, default=float, allow_nan=True))
    (out / "metric_units.json").write_text(json.dumps(metric_units(m), indent=2))
    print(f"scenario {scn.name}: {scn.sim.t_final:g} s simulated in {res.wall_time:.2f} s wall ({res.status})")
    from flexsat.cli.origin import controller_line

    print(controller_line(args.scenario, scn))
    for e in res.events:  # fault onsets and the FDIR step's detections, isolations, reconfigurations
        kind = f" ({e['kind']})" if e.get("kind") else ""
        unit = e["unit"] if "unit" in e else f"wheel {e['wheel']}"  # (a sensor's event names its unit)
        print(f"  event t = {e['t']:8.3f} s: {e['event']} {unit}{kind}")
    if getattr(args, "plots", False):
        from flexsat.cli.plot_cmd import write_quicklook

        n_png = len(write_quicklook(res, out, metrics=m)) - 1
        print(f"wrote {n_png} figures in {out}/figures and {out}/report.html")
    if margins:
        print(format_margins(margins))
    if res.success:
        print(format_metrics_table(m))
        print(f"wrote {out}/trajectory.parquet, mpc.parquet, result.json, metrics.json, metric_units.json")
        sat = saturation_warning(m)
        if sat:
            print(f"flexsat: warning: {sat}", file=sys.stderr)
        return 0
    why = f"{res.status}, {res.bad_signal}" if res.bad_signal else res.status
    print(f"  no metrics: the run stopped at t = {res.t_stop:.6g} s ({why})")
    print(f"wrote {out}/trajectory.parquet, mpc.parquet, result.json ({_samples_note(res)}), "
          "metrics.json (NaN)")
    print(f"flexsat: warning: {res.message}", file=sys.stderr)
    return 1
