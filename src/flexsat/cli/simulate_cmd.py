"""``flexsat simulate SCENARIO --out DIR``: one closed-loop run, its result files and a metrics table."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from flexsat.cli import output_path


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


def format_metrics_table(metrics: dict[str, float]) -> str:
    """A two-column text table of the main metrics."""
    keys = [
        "settle_2pct_phi", "settle_2pct_theta", "settle_2pct_psi", "settle_abs_phi", "settle_abs_theta",
        "settle_abs_psi", "t_min_phi", "t_min_theta", "t_min_psi", "peak_torque", "peak_eta", "eta_settle",
        "final_error_deg", "final_hw_norm", "ledger_residual", "mpc_branch_fraction_0", "mpc_branch_fraction_1",
        "mpc_branch_fraction_2", "peak_hw_norm", "frac_torque_limit", "frac_voltage_limit", "frac_speed_limit",
        "t_speed_limit", "t_saturation_est", "hold_from_s", "ape_p95_arcsec", "rpe_p95_arcsec",
        "knowledge_p95_arcsec", "knowledge_rms_arcsec", "hold_error_p95_arcsec", "hold_rate_jitter_rms",
        "T_jit_max",
    ]
    lines = []
    for k in keys:
        if k in metrics:
            v = metrics[k]
            s = ("never" if k in _NEVER else "not settled") if math.isinf(v) else f"{v:.6g}"
            lines.append(f"  {k:<24s} {s}")
    return "\n".join(lines)


def pointing_metrics(res, metrics: dict[str, float]) -> dict[str, float]:
    """APE, RPE (over ``navigation.rpe_window``) and knowledge error, 95th percentiles in arcsec, over the hold
    phase from the slowest 0.1 deg settling time to the end (flexsat.navigation.metrics.pointing_summary)."""
    from flexsat.navigation.metrics import pointing_summary

    settle = [metrics.get(f"settle_abs_{a}", math.nan) for a in ("phi", "theta", "psi")]
    t_from = max(settle) if all(math.isfinite(v) for v in settle) else math.inf
    if not math.isfinite(t_from) or t_from >= float(res.t[-1]):
        return {}
    ps = pointing_summary(res, t_from=t_from, q=95.0)
    return {"hold_from_s": t_from, "ape_p95_arcsec": ps["ape_p"], "rpe_p95_arcsec": ps["rpe_p"],
            "knowledge_p95_arcsec": ps.get("ke_p", math.nan), "knowledge_rms_arcsec": ps.get("ke_rms", math.nan)}


def jitter_metrics(res, metrics: dict[str, float]) -> dict[str, float]:
    """With the wheel imbalance on: the hold phase's pointing stability (docs/momentum.md, "Wheel imbalance
    (jitter)"; flexsat.metrics.hold_jitter) from the slowest 0.1 deg settling time to the end: the 95th
    percentile of the error (arcsec), the RMS rate jitter faster than 1 Hz (rad/s) and the peak imbalance
    torque (N m). Empty when the run did not settle or the hold is shorter than a few seconds."""
    from flexsat.metrics import hold_jitter

    settle = [metrics.get(f"settle_abs_{a}", math.nan) for a in ("phi", "theta", "psi")]
    t_from = max(settle) if all(math.isfinite(v) for v in settle) else math.inf
    if not math.isfinite(t_from):
        return {}
    try:
        hj = hold_jitter(res, t_from=t_from)
    except ValueError:  # too short a hold
        return {}
    return {"hold_from_s": t_from, "hold_error_p95_arcsec": hj["err_p95_arcsec"],
            "hold_rate_jitter_rms": hj["rate_jitter_rms"], "T_jit_max": hj["T_jit_max"]}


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
    from flexsat.metrics import compute_metrics
    from flexsat.sim import simulate

    scn = load_any(args.scenario)
    reqs = scenario_requirements(args.scenario, scn)
    if args.t_final is not None:
        scn = replace(scn, sim=replace(scn.sim, t_final=args.t_final))
    validate_scenario(scn)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)  # an unusable --out fails now, not after the run
    res = simulate(scn)
    res.save(out)
    m = compute_metrics(res).as_dict()  # all NaN but the bounds when the run did not succeed
    if res.success and res.navigation is not None:  # flown on estimates: pointing metrics of the hold phase
        m.update(pointing_metrics(res, m))
    if res.success and scn.wheels.imbalance != "none":  # wheel imbalance: the hold phase's jitter
        m.update(jitter_metrics(res, m))
    margins = []
    if reqs:  # the file's [requirements]: each one's margin and critical time (docs/verification.md)
        from flexsat.verification.requirements import evaluate_requirements, margins_as_metrics

        margins = evaluate_requirements(reqs, res, m)
        m.update(margins_as_metrics(margins))
    (out / "metrics.json").write_text(json.dumps(m, indent=2, default=float, allow_nan=True))
    print(f"scenario {scn.name}: {scn.sim.t_final:g} s simulated in {res.wall_time:.2f} s wall ({res.status})")
    if getattr(args, "plots", False):
        from flexsat.cli.plot_cmd import write_quicklook

        n_png = len(write_quicklook(res, out, metrics=m)) - 1
        print(f"wrote {n_png} figures in {out}/figures and {out}/report.html")
    if margins:
        print(format_margins(margins))
    if res.success:
        print(format_metrics_table(m))
        print(f"wrote {out}/trajectory.parquet, mpc.parquet, result.json, metrics.json")
        sat = saturation_warning(m)
        if sat:
            print(f"flexsat: warning: {sat}", file=sys.stderr)
        return 0
    print(f"  no metrics: the run stopped at t = {res.t_stop:.6g} s ({res.status}, {res.bad_signal})")
    print(f"wrote {out}/trajectory.parquet, mpc.parquet, result.json (partial output up to t = "
          f"{float(res.t[-1]) if len(res.t) else 0.0:.6g} s), metrics.json (NaN)")
    print(f"flexsat: warning: {res.message}", file=sys.stderr)
    return 1
