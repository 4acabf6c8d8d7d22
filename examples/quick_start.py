"""Quick start: load a shipped scenario, simulate it, print a few metrics.

Run it:  python examples/quick_start.py [--quick] [--scenario S2]

``flexsat scenarios`` lists the shipped scenarios (S0 nominal ... S4 against the baseline); docs/parameters.md
describes every field of a scenario and docs/controllers.md how to run your own controller instead.
"""

from __future__ import annotations

import argparse
from dataclasses import replace


def run(scenario: str = "S2", quick: bool = False) -> dict:
    """Simulate the shipped ``scenario`` (20 s with ``quick``, else its own ``sim.t_final``); return its metrics."""
    from flexsat.config import load_builtin, validate_scenario
    from flexsat.metrics import compute_metrics
    from flexsat.sim import simulate

    scn = load_builtin(scenario)
    if quick:
        scn = replace(scn, sim=replace(scn.sim, t_final=20.0))
        validate_scenario(scn)  # a scenario changed in code is validated by the caller
    res = simulate(scn)  # the SimResult: time histories (res.t, res.att_error_deg, ...), res.to_pandas()
    m = compute_metrics(res, scn).as_dict()
    return {"scenario": scn.name, "status": res.status, "t_final": float(res.t[-1]), "wall_s": res.wall_time,
            **{k: m[k] for k in ("settle_time", "final_error_deg", "peak_torque", "peak_eta")}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="S2", help="a shipped scenario (default S2: faults and a disturbance)")
    ap.add_argument("--quick", action="store_true", help="20 s of simulated time")
    args = ap.parse_args(argv)
    out = run(args.scenario, args.quick)
    print(f"{out['scenario']}: {out['t_final']:g} s simulated in {out['wall_s']:.2f} s wall ({out['status']})")
    for k in ("settle_time", "final_error_deg", "peak_torque", "peak_eta"):
        print(f"  {k:<16s} {out[k]:.6g}")
    return 0 if out["status"] == "ok" else 1


if __name__ == "__main__":
    raise SystemExit(main())
