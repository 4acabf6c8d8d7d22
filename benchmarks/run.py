"""Command line of the benchmark suite: ``python -m benchmarks.run --out DIR [--quick] [--only ...]``.

Writes ``DIR/results.json`` (every number, the machine description with numpy's BLAS build
configuration, the settings), ``DIR/table.txt`` (the table printed to stdout) and
``DIR/scaling.png`` (benchmark 1d). ``--quick`` runs every benchmark with tiny counts (a smoke run:
the numbers are not meaningful, the code paths are the same); its targets get no verdict
("n/a (quick mode)" in the table, ``"met": null`` in the JSON).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path

from .common import blas_line, load_average, machine_info

BENCHMARKS = ("qp", "controller", "closed_loop", "scaling", "campaign", "navigation", "orbit")

#: Settings per mode: full (``make bench``) and ``--quick`` (smoke run).
SETTINGS = {
    "full": {
        "qp": dict(horizons=(5, 10, 20), t_final=100.0, reps=5, osqp_reps=1),
        "controller": dict(N=10, t_final=100.0, reps=5),
        "closed_loop": dict(t_final=100.0, reps=5, cold_compile=True),
        "scaling": dict(horizons=(5, 10, 20, 30, 40), modes=(3, 5, 10, 15, 20), t_final=100.0, reps=3, qp_reps=3,
                        rk4_steps=20000),
        "campaign": dict(runs=10, t_final=None, blas_single=True),
        "orbit": dict(t_final=5700.0, reps=3),
        "navigation": dict(t_final=100.0, reps=3),
    },
    "quick": {
        "qp": dict(horizons=(5, 10, 20), t_final=2.0, reps=2, osqp_reps=1),
        "controller": dict(N=10, t_final=2.0, reps=2),
        "closed_loop": dict(t_final=2.0, reps=1, cold_compile=False),
        "scaling": dict(horizons=(5, 10), modes=(3, 5), t_final=1.0, reps=1, qp_reps=1, rk4_steps=1000),
        "campaign": dict(runs=2, t_final=0.5, blas_single=True),
        "orbit": dict(t_final=20.0, reps=1),
        "navigation": dict(t_final=2.0, reps=1),
    },
}

#: Targets of the issue "Speed" (this 2-core machine).
TARGETS = {
    "qp_ratio_N10": 1.0,            # own median / DAQP native median at N = 10
    "qp_dx_N10": 1e-9,              # max |x_own - x_daqp|
    "mpc_step_median_us": 200.0,    # hybrid update() with an MPC step, N = 10
    "tracking_step_median_us": 100.0,  # hybrid update() tracking a shaped slew (guidance), all calls
    "wall_dc_motor_s": 1.0,         # 100 s S2, dc_motor, RK4 at 1 ms
    "wall_ideal_s": 0.3,            # 100 s S2, ideal, RK4 at 10 ms
    "campaign_1000_min": 10.0,      # 1000 runs with --jobs 2
    "campaign_efficiency": 0.8,     # 1 -> 2 workers
    "wall_orbit_s": 15.0,           # one orbit (5700 s) of S2_dump: environment, dumping, dc_motor at 1 ms
    "wall_estimated_ideal_s": 0.5,  # 100 s S2 on estimates (sensors, MEKF, modal observer), ideal, RK4 at 10 ms
    "nav_ctrl_step_median_us": 100.0,  # controller update + navigation step per inner update
    "nav_ctrl_fdir_step_median_us": 100.0,  # controller update + navigation step (its sensor FDIR in) + FDIR step
    "cold_simulate_S2_s": 20.0,     # first `flexsat simulate S2` on an empty kernel cache, wall
    "cold_warmup_s": 40.0,          # `flexsat warmup` on an empty kernel cache, wall
}


def _run_one(name: str, settings: dict) -> dict:
    if name == "qp":
        from . import qp

        return qp.run(**settings)
    if name == "controller":
        from . import controller

        return controller.run(**settings)
    if name == "closed_loop":
        from . import closed_loop

        return closed_loop.run(**settings)
    if name == "scaling":
        from . import scaling

        return scaling.run(**settings)
    if name == "campaign":
        from . import campaign

        return campaign.run(**settings)
    if name == "orbit":
        from . import orbit

        return orbit.run(**settings)
    if name == "navigation":
        from . import navigation

        return navigation.run(**settings)
    raise ValueError(name)


# ------------------------------------------------------------------------------------------------
# table
# ------------------------------------------------------------------------------------------------


def _f(v, fmt="{:.1f}") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return fmt.format(v)


def _e(v) -> str:
    return _f(v, "{:.1e}")


def format_table(results: dict) -> str:
    """The human-readable table of a results dict."""
    L: list[str] = []
    m = results["machine"]
    L.append(f"flexsat benchmarks ({results['mode']} mode), {results['created']}")
    L.append(f"machine: {m['cpu_model']}, {m['cpu_count']} CPUs, {m['platform']}")
    L.append(f"BLAS: {blas_line(m)}")
    v = m["versions"]
    L.append("versions: " + ", ".join(f"{k} {v[k]}" for k in ("numpy", "scipy", "numba", "daqp", "quadprog", "osqp")))
    L.append(f"load average (1/5/15 min): start {m.get('load_average_start')}, end {results.get('load_average_end')}")
    b = results["benchmarks"]

    if "qp" in b:
        r = b["qp"]
        L.append("")
        L.append(f"1a  QP solve on recorded S2 QPs (ideal, {r['t_final']:g} s; {r['reps']} interleaved reps, "
                 f"OSQP in {r['osqp_reps']}); times in us")
        L.append(f"    {'N':>3} {'solver':<18} {'median':>9} {'p95':>9} {'iter med':>8} {'optimal':>8} "
                 f"{'max|dx| vs DAQP':>16}")
        for N, d in r["by_N"].items():
            for name, s in d["solvers"].items():
                it = _f(s.get("iterations_median"), "{:.0f}")
                opt = f"{s['n_optimal']}/{s['n']}" if "n_optimal" in s else ""
                L.append(f"    {N:>3} {name:<18} {_f(s['median_us']):>9} {_f(s['p95_us']):>9} {it:>8} {opt:>8} "
                         f"{_e(s.get('max_dx_vs_daqp')) if 'max_dx_vs_daqp' in s else '':>16}")
            kr = d.get("ratio_own_kernel_over_daqp_native")
            rw = d.get("ratio_own_W_over_daqp_native")
            ref = d.get("daqp_native_reference", "daqp:native")
            L.append(f"    {N:>3} n = {d['n_vars']}, m = {d['row_counts']}, {d['n_qps']} QPs "
                     f"({d['n_branch1']} branch 1); reference: the faster DAQP path, {ref}")
            L.append(f"    {N:>3} own / {ref} = {d['ratio_own_over_daqp_native']:.3f} "
                     f"(per-QP median {d['ratio_own_over_daqp_native_per_qp_median']:.3f}); "
                     f"working-set warm start only (as DAQP) {_f(rw, '{:.3f}')}; "
                     f"kernel call / {ref} {_f(kr, '{:.3f}')}")
            if "head_to_head_median_us" in d:
                hh = d["head_to_head_median_us"]
                hw = d.get("head_to_head_ratio_W")
                L.append(f"    {N:>3} head-to-head (own and DAQP only, interleaved): "
                         + ", ".join(f"{k} {v:.1f}" for k, v in hh.items())
                         + f" us; own / faster DAQP = {d['head_to_head_ratio']:.3f}"
                         + (f" (working set only: {hw:.3f})" if hw is not None else ""))

    if "controller" in b:
        r = b["controller"]
        L.append("")
        L.append(f"1b  hybrid controller update(), N = {r['N']}, {r['n_calls']} calls of a {r['t_final']:g} s S2 run, "
                 f"{r['reps']} reps; us")
        for key, lab in (("mpc_step", "with MPC step"), ("inner_only", "inner only"),
                         ("qp_solve_in_mpc_step", "QP solve inside MPC")):
            s = r[key]
            L.append(f"    {lab:<22} median {_f(s['median_us']):>8}  p95 {_f(s['p95_us']):>8}  (n = {s['n']})")
        L.append(f"    controller total per simulated second: {r['total_per_simulated_s_us'] / 1e3:.1f} ms")
        tr = r.get("tracking")
        if tr:
            L.append(f"    tracking {tr['scenario']} ({tr['reference']} reference), {tr['n_calls']} calls:")
            for key, lab in (("mpc_step", "with MPC step"), ("inner_only", "inner only"), ("all_calls", "all calls")):
                s = tr[key]
                L.append(f"    {lab:<22} median {_f(s['median_us']):>8}  p95 {_f(s['p95_us']):>8}  (n = {s['n']})")

    if "closed_loop" in b:
        r = b["closed_loop"]
        L.append("")
        L.append(f"1c  {r['t_final']:g} s S2 closed loop, {r['reps']} reps interleaved (compilation excluded)")
        for k, c in r["cases"].items():
            sp = c["split"]
            L.append(f"    {k:<9} dt = {c['dt']:g}: median {c['median_s']:.3f} s  min {c['min_s']:.3f} s  "
                     f"p95 {c['p95_s']:.3f} s  real-time x{c['real_time_factor']:.0f}  "
                     f"(controller {sp['controller_s']:.3f} s + simulator {sp['simulator_s']:.3f} s)")
        cc = r.get("controllers")
        if cc:
            L.append("    by controller (dc_motor, medians; ratio to the hybrid's):")
            for k, c in cc.items():
                L.append(f"      {k:<12} {c['median_s']:.3f} s  min {c['min_s']:.3f} s  x{c['ratio_to_hybrid']:.2f}")
        fc = r["first_call"]
        L.append("    first run in a fresh process (1 s S2, then 1 s S4, then S2 again), cold vs warm numba cache:")
        for k in ("cold_cache", "warm_cache"):
            c = fc.get(k, {})
            lab = f"      {k.replace('_', ' '):<10}"
            if "error" in c:
                L.append(f"{lab} error: {c['error']}")
            elif "skipped" in c:
                L.append(f"{lab} skipped ({c['skipped']})")
            elif "import_s" in c:
                L.append(f"{lab} process {c['process_wall_s']:6.2f} s wall {c['process_cpu_s']:6.2f} s CPU | import "
                         f"{c['import_s']:.2f} s, first S2 {c['first_simulate_s']:.2f} s, first S4 "
                         f"{c['first_simulate_S4_s']:.2f} s, second S2 {c['second_simulate_s']:.3f} s")
            else:
                L.append(f"{lab} {c}")
        if "cold_minus_warm" in fc:
            d = fc["cold_minus_warm"]
            L.append(f"      compilation (cold - warm): {d['wall_s']:.1f} s wall, {d['cpu_s']:.1f} s CPU")
        cs = r.get("cold_start")
        if cs:
            L.append("    CLI on an empty kernel cache (fresh process; CPU includes the compile helper):")
            for k, c in cs.items():
                if "error" in c:
                    L.append(f"      {k:<24} error: {c['error']}")
                else:
                    L.append(f"      {k:<24} {c['wall_s']:6.1f} s wall {c['cpu_s']:6.1f} s CPU (jobs {c['jobs']})")

    if "scaling" in b:
        r = b["scaling"]
        L.append("")
        L.append(f"1d  scaling ({r['t_final']:g} s S2 runs); us, medians; wall per simulated second; "
                 f"n, m: recorded QP size (m: most rows)")
        L.append(f"    {'N':>3} {'n':>4} {'m':>4} {'QP own':>9} {'QP DAQP':>9} {'iter':>5} {'MPC step':>9} "
                 f"{'inner':>7} {'wall/s':>9}")
        for h in r["horizon"]:
            L.append(f"    {h['N']:>3} {h['n_vars']:>4} {h['n_rows']:>4} {_f(h['qp_own_us']):>9} "
                     f"{_f(h['qp_daqp_native_us']):>9} {_f(h['qp_own_iterations'], '{:.0f}'):>5} "
                     f"{_f(h['mpc_step_us']):>9} {_f(h['inner_only_us']):>7} {_f(h['wall_per_sim_s_us']):>9}"
                     + ("" if h["completed"] else "  (run stopped early)"))
        L.append("    log-log slopes: " + ", ".join(f"{k} {_f(v, '{:.2f}')}" for k, v in r["slopes_horizon"].items()))
        L.append(f"    {'modes':>5} {'wall/s ideal':>13} {'wall/s dc':>11} {'inner':>7} {'MPC step':>9} {'RK4 step':>9}")
        for d in r["modes"]:
            L.append(f"    {d['n_modes']:>5} {_f(d['wall_ideal_per_sim_s_us']):>13} "
                     f"{_f(d['wall_dc_motor_per_sim_s_us']):>11} {_f(d['inner_only_us']):>7} "
                     f"{_f(d['mpc_step_us']):>9} {_f(d['rk4_step_dc_motor_us'], '{:.2f}'):>9}"
                     + ("" if d["completed"] else "  (run stopped early)"))
        L.append("    log-log slopes: " + ", ".join(f"{k} {_f(v, '{:.2f}')}" for k, v in r["slopes_modes"].items()))
        if results.get("plot"):
            L.append(f"    plot: {results['plot']}")

    if "navigation" in b:
        from . import navigation

        L.append("")
        L.extend(navigation.format_lines(b["navigation"]))

    if "campaign" in b:
        r = b["campaign"]
        L.append("")
        L.append(f"1e  campaign {r['campaign']}: {r['runs']} runs x {r['variants']} variants, {r['t_final']:g} s, "
                 f"{r['actuator']} dt = {r['dt']:g}")
        for k in ("jobs1", "jobs2", "blas1_jobs1", "blas1_jobs2"):
            if k not in r:
                continue
            c = r[k]
            tag = "1-thread BLAS, " if k.startswith("blas1") else ""
            L.append(f"    {tag}jobs {c['jobs']}: start-up {c['startup_s']:.2f} s ({c['workers_seen']} workers), "
                     f"campaign {c['wall_s']:.2f} s, {c['sims_per_min']:.0f} sims/min, {c['runs_per_min']:.1f} runs/min, "
                     f"{c['s_per_sim_per_worker']:.3f} s per sim per worker, {c['status_counts']}")
        L.append(f"    scaling efficiency 1 -> 2 workers: {100 * r['scaling_efficiency']:.0f} %")
        L.append(f"    extrapolated, --jobs 2: 1000 runs {r['extrapolated_1000_runs_jobs2_min']:.1f} min, "
                 f"1000 simulations {r['extrapolated_1000_sims_jobs2_min']:.1f} min")
        if "blas1_scaling_efficiency" in r:
            L.append(f"    with 1-thread BLAS workers: efficiency {100 * r['blas1_scaling_efficiency']:.0f} %, "
                     f"1000 runs {r['blas1_extrapolated_1000_runs_jobs2_min']:.1f} min")

    if "orbit" in b:
        r = b["orbit"]
        sp = r["split"]
        L.append("")
        L.append(f"1f  S2_dump for {r['t_final']:g} s (environment, dumping, dc_motor dt = {r['dt']:g}, dt_c = "
                 f"{r['dt_c']:g}), {r['reps']} reps (compilation excluded)")
        L.append(f"    median {r['median_s']:.2f} s  min {r['min_s']:.2f} s  ({r['rk4_steps']} RK4 steps, "
                 f"{r['controller_updates']} controller updates)")
        L.append(f"    split, period by period (a timing proxy around the controller: no compiled periods): "
                 f"{sp['wall_s']:.2f} s = controller {sp['controller_s']:.2f} s + simulator {sp['simulator_s']:.2f} s")
        L.append(f"    result: {r['samples']} samples (dt_log = {r['dt_log']:g} s), {r['result_bytes'] / 2**20:.2f} MiB; "
                 f"|h_w| peak {r['peak_hw_norm']:.3g}, final {r['final_hw_norm']:.3g} N m s ({r['status']})")

    t = results.get("targets", {})
    if t:
        L.append("")
        L.append("targets")
        quick = results.get("mode") == "quick"
        for name, d in t.items():
            if quick:
                mark = "n/a (quick mode)"
            else:
                mark = "n/a" if d["met"] is None else ("MET" if d["met"] else "NOT MET")
            L.append(f"    {name:<40} {d['value']:<14} target {d['target']:<12} {mark}")
    return "\n".join(L)


def evaluate_targets(b: dict, *, full: bool = True) -> dict:
    """Each target of the issue with the measured value and whether it is met.

    ``met`` is ``None`` where the value was not measured and, for every target, when ``full`` is false
    (``--quick``: tiny runs, no verdict). The 100 s wall times and the campaign extrapolations are
    taken only from 100 s runs (their value is ``"n/a"`` otherwise).
    """
    out = {}

    def put(name, value, target, ok, fmt="{:.3g}"):
        out[name] = {"value": "n/a" if value is None else fmt.format(value), "target": target,
                     "met": None if value is None or not full else bool(ok)}

    q = b.get("qp", {}).get("by_N", {}).get("10")
    put("QP own / DAQP native median, N = 10", q and q["ratio_own_over_daqp_native"], "<= 1.0",
        q and q["ratio_own_over_daqp_native"] <= TARGETS["qp_ratio_N10"])
    rw = q and q.get("ratio_own_W_over_daqp_native")
    put("  same, working-set warm start only", rw, "<= 1.0", rw is not None and rw <= TARGETS["qp_ratio_N10"])
    hh = q and q.get("head_to_head_ratio")
    put("  same, head-to-head pass", hh, "<= 1.0", hh is not None and hh <= TARGETS["qp_ratio_N10"])
    own = q and q["solvers"]["active_set"]
    dx = own and own["max_dx_vs_daqp"]
    # identical solutions: the same verdict on every QP (status mismatches would drop out of max|dx|)
    same = own and own["status_mismatch_vs_daqp"] == 0 and own["n_optimal"] == q["solvers"]["daqp:native"]["n_optimal"]
    put("QP max |x_own - x_daqp|, N = 10", dx, "< 1e-9", dx is not None and dx < TARGETS["qp_dx_N10"] and same,
        "{:.1e}")
    put("  QPs with a different status, N = 10", own and own["status_mismatch_vs_daqp"], "0", same, "{:d}")
    c = b.get("controller")
    v = c and c["mpc_step"]["median_us"]
    put("hybrid update() with MPC, median us", v, "<= 200", v is not None and v <= TARGETS["mpc_step_median_us"],
        "{:.1f}")
    tr = c and c.get("tracking")
    v = tr and tr["all_calls"]["median_us"]
    put("hybrid update() tracking S2_shaped, median us", v, "<= 100",
        v is not None and v <= TARGETS["tracking_step_median_us"], "{:.1f}")
    cl = b.get("closed_loop")
    cl_100 = cl is not None and cl["t_final"] == 100.0
    v = cl and cl_100 and cl["cases"]["dc_motor"]["median_s"]
    put("100 s S2 dc_motor (1 ms) wall, s", v or None, "<= 1.0", v and v <= TARGETS["wall_dc_motor_s"])
    v = cl and cl_100 and cl["cases"]["ideal"]["median_s"]
    put("100 s S2 ideal (10 ms) wall, s", v or None, "<= 0.3", v and v <= TARGETS["wall_ideal_s"])
    cp = b.get("campaign")
    cp_100 = cp is not None and cp["t_final"] == 100.0
    v = cp and cp_100 and cp["extrapolated_1000_runs_jobs2_min"]
    put("1000 campaign runs, --jobs 2, min", v or None, "<= 10", v and v <= TARGETS["campaign_1000_min"], "{:.1f}")
    v = cp and cp_100 and cp["scaling_efficiency"]
    put("campaign scaling efficiency 1 -> 2", v or None, ">= 0.8", v and v >= TARGETS["campaign_efficiency"],
        "{:.2f}")
    ob = b.get("orbit")
    v = ob and ob["t_final"] == 5700.0 and ob["median_s"]
    put("one orbit S2_dump dc_motor (1 ms) wall, s", v or None, "<= 15", v and v <= TARGETS["wall_orbit_s"])
    nv = b.get("navigation")
    nv_100 = nv is not None and nv["t_final"] == 100.0
    v = nv and nv_100 and nv["cases"]["ideal"]["estimated"]["median_s"]
    put("100 s S2 ideal on estimates wall, s", v or None, "<= 0.5", v and v <= TARGETS["wall_estimated_ideal_s"])
    v = nv and nv_100 and nv["cases"]["ideal"]["controller_plus_nav_step"]["median_us"]
    put("controller + navigation step, median us", v or None, "<= 100", v and v <= TARGETS["nav_ctrl_step_median_us"])
    v = nv and nv_100 and nv["cases"]["ideal"].get("controller_plus_nav_fdir_step", {}).get("median_us")
    put("controller + navigation + FDIR step, median us", v or None, "<= 100",
        v and v <= TARGETS["nav_ctrl_fdir_step_median_us"])
    cs = (b.get("closed_loop") or {}).get("cold_start") or {}
    v = cs.get("simulate_S2", {}).get("wall_s")
    put("first flexsat simulate S2, empty cache, wall s", v, "<= 20",
        v is not None and v <= TARGETS["cold_simulate_S2_s"], "{:.1f}")
    v = cs.get("warmup", {}).get("wall_s")
    put("flexsat warmup, empty cache, wall s", v, "<= 40", v is not None and v <= TARGETS["cold_warmup_s"], "{:.1f}")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.run", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="output folder (results.json, table.txt, scaling.png)")
    p.add_argument("--quick", action="store_true", help="tiny counts (smoke run; numbers not meaningful)")
    p.add_argument("--only", default=",".join(BENCHMARKS),
                   help=f"comma-separated subset of {','.join(BENCHMARKS)} (default: all)")
    args = p.parse_args(argv)
    names = [n.strip() for n in args.only.split(",") if n.strip()]
    bad = [n for n in names if n not in BENCHMARKS]
    if bad:
        p.error(f"unknown benchmark(s) {', '.join(bad)}; choose from {', '.join(BENCHMARKS)}")
    logging.basicConfig(level=logging.WARNING)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mode = "quick" if args.quick else "full"
    results = {"mode": mode, "created": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": machine_info(),
               "settings": {n: SETTINGS[mode][n] for n in names}, "benchmarks": {}, "elapsed_s": {}}
    for n in names:
        print(f"[bench] {n} ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        results["benchmarks"][n] = _run_one(n, SETTINGS[mode][n])
        results["elapsed_s"][n] = time.perf_counter() - t0
    results["load_average_end"] = load_average()
    if "scaling" in results["benchmarks"]:
        from .scaling import plot

        png = out / "scaling.png"
        plot(results["benchmarks"]["scaling"], png)
        results["plot"] = str(png)
    results["targets"] = evaluate_targets(results["benchmarks"], full=mode == "full")
    table = format_table(results)
    (out / "results.json").write_text(json.dumps(_finite(results), indent=2, default=_json_default, allow_nan=False))
    (out / "table.txt").write_text(table + "\n")
    print(table)
    return 0


def _finite(o):
    """``o`` with every non-finite float replaced by ``None`` (strict JSON)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {str(k): _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


def _json_default(o):
    """What ``json.dumps`` cannot encode itself: numpy scalars and arrays, sets (non-finite floats to
    ``None``, as :func:`_finite`); anything else as its ``str``."""
    import numpy as np

    if isinstance(o, np.generic):
        return _finite(o.item())
    if isinstance(o, np.ndarray):
        return _finite(o.tolist())
    if isinstance(o, (set, frozenset, tuple)):
        return _finite(list(o))
    return str(o)


if __name__ == "__main__":
    sys.exit(main())
