"""A small Monte Carlo campaign with your own controller as a variant beside the hybrid, on two workers.

Run it:  python examples/campaign_user_controller.py [--quick] [--out DIR] [--jobs 2]

The PD controller of examples/own_controller.py is named by its entry, ``own_controller:MrpPD``; every
worker imports it by that name, so this folder must be importable there: running this script puts it on
``sys.path`` (local workers inherit it). The same campaign from the command line:
``PYTHONPATH=examples flexsat campaign CAMPAIGN.toml --out DIR --jobs 2`` (docs/controllers.md).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

CAMPAIGN_TOML = """
[campaign]
name = "own_pd_vs_hybrid"
description = "The PD of examples/own_controller.py beside the hybrid, +-20 % inertia, random attitude"
scenario = "S0"
runs = {runs}
seed = 2024

[overrides.sim]
t_final = {t_final}
dt_log = 0.1

[[variant]]
name = "hybrid"

[[variant]]
name = "own_pd"
kind = "python"
controller = {{ entry = "own_controller:MrpPD", options = {{ omega_n = 0.12, zeta = 0.9 }} }}

[success]
final_error_deg = {{ le = 1.0 }}

[dispersion.inertia_scale]
dist = "uniform"
low = 0.8
high = 1.2

[dispersion.attitude]
mode = "random_axis"
angle_deg = {{ dist = "uniform", low = 10.0, high = 60.0 }}
"""


def run(out_dir, quick: bool = False, jobs: int = 2):
    """Run the campaign into ``out_dir``; return the per-variant summaries."""
    from flexsat.campaign import ProcessExecutor, SerialExecutor, loads_campaign, run_campaign

    here = str(Path(__file__).resolve().parent)
    if here not in sys.path:  # own_controller must be importable here and in the workers
        sys.path.insert(0, here)
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH", "")) if p)
    text = CAMPAIGN_TOML.format(runs=2 if quick else 8, t_final=5.0 if quick else 100.0)
    campaign = loads_campaign(text, "campaign_user_controller.toml")  # checks the entry imports
    with (ProcessExecutor(jobs) if jobs > 1 else SerialExecutor()) as ex:
        outcome = run_campaign(campaign, out_dir, executor=ex, trajectories=False)
    return outcome


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 runs of 5 s instead of 8 runs of 100 s")
    ap.add_argument("--out", default=None, help="output folder (default: a temporary one, removed)")
    ap.add_argument("--jobs", type=int, default=2, help="local worker processes (default 2)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp) / "campaign"
        outcome = run(out, args.quick, args.jobs)
        df = outcome.summary
        print(f"{len(df)} rows in {outcome.elapsed_s:.1f} s" + (f", written to {out}" if args.out else ""))
        for variant, g in df.groupby("variant", sort=False):
            err = g["metric.final_error_deg"]
            print(f"  {variant:<8s} ok {int((g['status'] == 'ok').sum())}/{len(g)}, success "
                  f"{int(g['success'].sum())}/{len(g)}, final error median {err.median():.4g} deg, "
                  f"max {err.max():.4g} deg")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
