"""Falsification against random sampling, and rare-failure probabilities against plain Monte Carlo.

``python -m benchmarks.falsification --out DIR [--trials 10] [--quick]`` (docs/verification.md quotes its
output). Two cases of the issue:

(a) the paper-literal hybrid (``hybrid_paper``) on ``paper_faults`` (about 4 % of random runs fail);
(b) the robust hybrid (``hybrid``) on ``paper_faults_s4`` (about 0.3 %).

For each case:

1. plain Monte Carlo: the campaign's own runs ``0 .. M-1`` (its PCG64 streams,
   :func:`flexsat.verification.rare.monte_carlo`); the failure rate ``p`` with its Wilson 95 % interval;
2. random sampling: the median number of simulations to the first failure of a geometric law, ``ceil(ln 0.5 /
   ln(1 - p))`` (with the interval from ``p``'s), checked on the same runs: the gaps between successive
   failures of the run sequence are samples of it; and 10 trials on the falsification budget ``B`` (trial
   ``k`` is runs ``kB .. (k+1)B - 1`` of the sequence): how many find a failure, and when;
3. falsification: ``flexsat falsify`` (Bayesian optimisation, batch 1) with seeds ``0 .. 9`` and budget ``B``
   (case (a): 50; case (b): a fifth of the random-sampling median, so that "found within B" is the issue's
   test); the falsification rate and the median runs to the first counterexample;
4. the first counterexample of seed 0 and its minimal counterexample written as scenario files, loaded back and
   simulated: every logged signal equal bit for bit to the search's run;
5. importance sampling around the counterexamples of the 10 trials and their 20 closest misses
   (:func:`importance_sampling`, 3 stages),
   its failure probability and interval beside plain Monte Carlo's (overlap), and the probabilities of
   rarer events from the same runs (the settling time later than 60 s by more than 1, 2, 5, 10, 20 s),
   beside the fraction of the plain Monte Carlo runs; and a second importance sampling targeted at a rarer event
   (settling later than 62 s for (b), 80 s for (a)) around the 20 deepest failures of the first.

Plain Monte Carlo rows are cached in ``DIR/mc_<campaign>_<variant>_<M>.pkl`` (the same rows for the same code;
delete it to recompute).
"""

from __future__ import annotations

import argparse
import json
import math
import pickle
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from flexsat.campaign import builtin_campaign_path, load_campaign
from flexsat.verification.falsify import counterexample_toml, falsify
from flexsat.verification.rare import importance_sampling, margin_event, mc_estimate, monte_carlo
from flexsat.verification.space import DispersionSpace

CASES = {
    "a": ("paper_faults", "hybrid_paper", 1000, 50),
    "b": ("paper_faults_s4", "hybrid", 2000, None),
}


def geometric_median(p: float) -> float:
    """Median of the number of Bernoulli(p) trials to the first success."""
    if not p > 0:
        return math.inf
    if p >= 1:
        return 1.0
    return float(math.ceil(math.log(0.5) / math.log1p(-p)))


def _median_censored(firsts, budget: int) -> str:
    """Median of runs to the first failure over trials, a trial that found none counted as more than ``budget``."""
    v = sorted(math.inf if f is None else f for f in firsts)
    m = float(np.median(v))
    return f"> {budget}" if math.isinf(m) else f"{m:g}"


def first_failure(rows) -> int | None:
    for k, r in enumerate(rows):
        if not r["success"]:
            return k + 1
    return None


def gaps(rows) -> list[int]:
    """Runs from one failure to the next (the first counted from run 1): geometric samples."""
    out, last = [], 0
    for k, r in enumerate(rows):
        if not r["success"]:
            out.append(k + 1 - last)
            last = k + 1
    return out


def bit_for_bit(campaign, variant, ev) -> bool:
    from flexsat.config import load_scenario
    from flexsat.sim import simulate

    space = DispersionSpace.of(campaign)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "ce.toml"
        p.write_text(counterexample_toml(campaign, variant, ev), encoding="utf-8")
        a = simulate(load_scenario(p))
    b = simulate(space.scenario(ev.u, variant, ev.nominal))
    keys = ("t", "sigma_BN", "omega_BN_B", "eta", "eta_dot", "h_w", "Omega", "tau_w", "tau_cmd", "u_c",
            "att_error_deg", "euler_deg")
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in keys)


def run_case(key: str, out: Path, trials: int, mc_runs: int | None, is_runs: int, log) -> dict:
    name, variant, M, B = CASES[key]
    M = mc_runs or M
    camp = load_campaign(builtin_campaign_path(name))
    res: dict = {"campaign": name, "variant": variant}
    # 1. plain Monte Carlo
    cache = out / f"mc_{name}_{variant}_{M}.pkl"
    t0 = time.perf_counter()
    if cache.is_file():
        rows = pickle.loads(cache.read_bytes())
    else:
        rows = monte_carlo(camp, variant, M)
        cache.write_bytes(pickle.dumps(rows))
    mc = mc_estimate(rows)
    res["mc"] = mc.describe()
    res["mc"]["failing_indices"] = [r["index"] for r in rows if not r["success"]]
    log(f"({key}) {name} / {variant}: plain MC {mc}  [{time.perf_counter() - t0:.0f} s]")
    # 2. random sampling
    med = geometric_median(mc.p)
    med_lo, med_hi = geometric_median(mc.high), geometric_median(mc.low)
    g = gaps(rows)
    res["random"] = {"median_geometric": med, "median_geometric_interval": [med_lo, med_hi],
                     "gaps": g, "median_gap": float(np.median(g)) if g else None}
    if B is None:
        B = max(10, int(med // 5))
    res["budget"] = B
    firsts = [first_failure(rows[k * B:(k + 1) * B]) for k in range(trials)]
    have = len(rows) >= trials * B
    res["random"]["trials"] = firsts if have else None
    log(f"({key}) random sampling: median runs to first failure {med:g} (geometric, from p; "
        f"[{med_lo:g}, {med_hi:g}]); gaps between failures in the run sequence: n = {len(g)}, median "
        f"{res['random']['median_gap']}; on budget {B}: "
        + (f"{sum(f is not None for f in firsts)}/{trials} trials find one, firsts {firsts}, median "
           f"{_median_censored(firsts, B)}" if have else
           "not enough runs for the trials"))
    # 3. falsification
    t0 = time.perf_counter()
    fr, runs_first, ces, near = [], [], [], []
    for s in range(trials):
        f = falsify(camp, variant, budget=B, seed=s, minimise=(s == 0))
        fr.append(f)
        fc = f.first_counterexample
        runs_first.append(fc.number if fc else None)
        ces += [e.u for e in f.evaluations if e.counterexample]
        near += [(e.objective, e.u) for e in f.evaluations if not e.counterexample and e.status == "ok"]
    found = [r for r in runs_first if r is not None]
    med_f = float(np.median([r if r is not None else math.inf for r in runs_first]))
    res["falsification"] = {"method": "bo", "budget": B, "runs_to_first": runs_first,
                            "rate": len(found) / trials, "median_runs_to_first": med_f,
                            "runs_spent": [x.runs for x in fr], "wall_s": time.perf_counter() - t0}
    log(f"({key}) falsification (bo, budget {B}): {len(found)}/{trials} trials find a counterexample; runs to "
        f"the first: {runs_first}; median {med_f:g} ({med_f / med:.3f} of random sampling's {med:g})"
        f"  [{time.perf_counter() - t0:.0f} s]")
    # 4. counterexamples reproduced bit for bit
    f0 = fr[0]
    if f0.found:
        res["bit_for_bit"] = {"first": bit_for_bit(camp, variant, f0.first_counterexample),
                              "minimal": bit_for_bit(camp, variant, f0.minimal) if f0.minimal else None,
                              "minimal_moved": [d.name for d in camp.dispersions
                                                if f0.minimal and d.name not in f0.minimal.nominal]}
        (out / f"counterexample_{key}.toml").write_text(counterexample_toml(camp, variant, f0.first_counterexample))
        log(f"({key}) seed 0: counterexample and minimal counterexample (moved: "
            f"{', '.join(res['bit_for_bit']['minimal_moved'])}) reproduced bit for bit from their scenario files: "
            f"{res['bit_for_bit']['first']}, {res['bit_for_bit']['minimal']}")
    # 5. importance sampling around the counterexamples
    if ces:
        t0 = time.perf_counter()
        # centres: every counterexample of the trials and the 20 closest misses (the failure set may have
        # parts that no trial reached; a miss near it widens the proposal there)
        close = [u for _, u in sorted(near, key=lambda x: x[0])[:20]]
        isr = importance_sampling(camp, variant, np.array(ces + close), runs=is_runs, stages=3, seed=1)
        est = isr.estimate()
        res["is"] = {"fail": est.describe(), "overlaps_mc": est.overlaps(mc), "centres": len(ces)}
        log(f"({key}) importance sampling around {len(ces)} counterexamples and {len(close)} near misses: {est}; "
            f"plain MC {mc}; "
            f"intervals overlap: {est.overlaps(mc)}  [{time.perf_counter() - t0:.0f} s]")
        for below in (-1.0, -2.0, -5.0, -10.0, -20.0):
            e2 = isr.estimate(margin_event("settle", below))
            k = sum(1 for r in rows if not r["metric.margin_settle"] >= below)
            from flexsat.campaign.stats import wilson_interval

            lo, hi = wilson_interval(k, len(rows))
            res["is"][f"settle_margin_below_{below:g}"] = {**e2.describe(), "mc": [k / len(rows), lo, hi]}
            log(f"({key})   P(settle margin < {below:g} s, i.e. settle_time > {60 - below:g} s): {e2}; plain MC "
                f"{k}/{len(rows)} = {k / len(rows):.3g} [{lo:.3g}, {hi:.3g}]")
        # a rarer event, targeted: the refits follow the runs that settle 2 s late (case b) or 20 s (case a)
        below = -2.0 if key == "b" else -20.0
        ev = margin_event("settle", below)
        deep = isr.U[np.argsort([m.get("margin_settle", math.inf) for m in isr.metrics])[:20]]  # invalid: last
        t0 = time.perf_counter()
        tr = importance_sampling(camp, variant, deep, runs=is_runs, stages=3, seed=2, event=ev)
        e3 = tr.estimate(ev)
        res["is"]["targeted"] = {"below": below, **e3.describe()}
        log(f"({key}) targeted importance sampling of P(settle_time > {60 - below:g} s) around the 20 deepest "
            f"failures: {e3}  [{time.perf_counter() - t0:.0f} s]")
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--cases", default="ab")
    ap.add_argument("--is-runs", type=int, default=300)
    ap.add_argument("--mc-runs", type=int, default=None, help="plain Monte Carlo runs per case (default 1000, 2000)")
    ap.add_argument("--quick", action="store_true", help="tiny sizes (a smoke run)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    lines = []

    def log(s):
        print(s, flush=True)
        lines.append(s)

    if a.quick:
        a.trials, a.is_runs, a.mc_runs = 2, 30, 60
    results = {k: run_case(k, out, a.trials, a.mc_runs, a.is_runs, log) for k in a.cases}
    (out / "falsification.json").write_text(json.dumps(results, indent=1, default=float))
    (out / "falsification.txt").write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
