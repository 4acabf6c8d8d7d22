"""1c: wall time of the 100 s S2 closed loop, real-time factor, first-call compilation.

* Steady state: ``simulate`` of S2 with the ideal actuator (RK4 at 10 ms) and with the dc_motor
  actuator (RK4 at 1 ms), after one short warm-up run (compilation / cache loading excluded),
  repeated and interleaved (ideal, dc_motor, ideal, ...). Real-time factor = simulated / wall time.
* Split: one more run of each with a timing proxy around ``controller.update`` gives the time spent in
  the controller; the rest is the simulator (measurements, logging, plant integration).
* First run: fresh interpreters import flexsat and run a 1 s S2 case (dc_motor), a 1 s S4 case and the
  S2 case again, side by side on one temporary ``NUMBA_CACHE_DIR``: first on the empty folder (every
  kernel is compiled: the cold start of a fresh install), then on the same folder, now filled (the
  kernels are loaded: every later run). Reported per process: import time, first ``simulate`` of
  S2 (compile or load + run), first ``simulate`` of S4 after it (the kernels S2 did not need), the
  second S2, and the process wall and CPU time (CPU time is the compile work, whatever else shares
  the cores). In quick mode only the warm process runs, on the normal cache.
* Cold start of the CLI (:func:`cold_start`): ``flexsat simulate S2`` and ``flexsat warmup``, each in a fresh
  process on an empty ``NUMBA_CACHE_DIR``, as a user's first commands after an install: with the default
  ``FLEXSAT_COMPILE_JOBS`` (two processes, :func:`flexsat.kernels.compile_ahead`) and, for ``simulate``, with one
  process beside it. Wall and CPU time (the process and its helper together).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

from flexsat.sim import build_controller, simulate

from .common import clock, s2_variant, stats_s

__all__ = ["run", "first_call", "controllers", "cold_start"]

_FIRST_CALL_SCRIPT = r"""
import json, time
t0 = time.perf_counter()
from dataclasses import replace
from flexsat.config import load_builtin, validate_scenario
from flexsat.sim import simulate
t1 = time.perf_counter()
s2, s4 = (load_builtin(n) for n in ("S2", "S4"))
s2, s4 = (replace(s, sim=replace(s.sim, t_final=1.0)) for s in (s2, s4))
validate_scenario(s2)
validate_scenario(s4)
t2 = time.perf_counter()
simulate(s2)
t3 = time.perf_counter()
simulate(s4)
t4 = time.perf_counter()
simulate(s2)
t5 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_simulate_s": t3 - t2, "first_simulate_S4_s": t4 - t3,
                  "second_simulate_s": t5 - t4}))
"""


def _first_call_process(cache_dir: str | None, timeout: float) -> dict:
    """One fresh interpreter running :data:`_FIRST_CALL_SCRIPT` (``cache_dir``: its ``NUMBA_CACHE_DIR``)."""
    env = dict(os.environ)
    root = Path(__file__).resolve().parents[1]
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(root / "src"), env.get("PYTHONPATH", "")) if p)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = clock()
    try:
        proc = subprocess.run([sys.executable, "-c", _FIRST_CALL_SCRIPT], env=env, capture_output=True,
                              text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:g} s", "process_wall_s": clock() - t0}
    wall = clock() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else f"rc {proc.returncode}"}
    lines = proc.stdout.strip().splitlines()
    last = lines[-1] if lines else ""
    try:
        out = json.loads(last)
        out["compile_or_load_s"] = out["first_simulate_s"] - out["second_simulate_s"]
    except (ValueError, TypeError, KeyError) as exc:
        return {"error": f"unexpected output ({type(exc).__name__}): last stdout line {last[:200]!r}",
                "process_wall_s": wall}
    out["process_wall_s"] = wall
    out["process_cpu_s"] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return out


def first_call(*, cold: bool, timeout: float = 900.0) -> dict:
    """The first-run processes (module docstring): ``{"cold_cache": ..., "warm_cache": ...}``.

    ``cold``: an empty temporary numba cache, compiled into by the first process and loaded from by the
    second; else only the warm process, on the normal cache. Each entry holds the times of
    :data:`_FIRST_CALL_SCRIPT` (seconds), the process wall and CPU time and the compile/load share, or
    ``{"error": ...}`` when the process fails, runs past ``timeout`` seconds or does not end its output
    with the JSON line (the suite goes on either way).
    """
    if not cold:
        return {"cold_cache": {"skipped": "quick mode"}, "warm_cache": _first_call_process(None, timeout)}
    with tempfile.TemporaryDirectory(prefix="flexsat-numba-cache-") as tmp:
        out = {"cold_cache": _first_call_process(tmp, timeout)}
        out["warm_cache"] = _first_call_process(tmp, timeout)
    c, w = out["cold_cache"], out["warm_cache"]
    if "error" not in c and "error" not in w:
        out["cold_minus_warm"] = {"wall_s": c["process_wall_s"] - w["process_wall_s"],
                                  "cpu_s": c["process_cpu_s"] - w["process_cpu_s"]}
    return out


def _cli_cold(args: list[str], jobs: int | None, timeout: float) -> dict:
    """``python -m flexsat ARGS`` in a fresh process on an empty numba cache: wall and CPU (children included)."""
    env = dict(os.environ)
    root = Path(__file__).resolve().parents[1]
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(root / "src"), env.get("PYTHONPATH", "")) if p)
    if jobs is not None:
        env["FLEXSAT_COMPILE_JOBS"] = str(jobs)
    with tempfile.TemporaryDirectory(prefix="flexsat-numba-cache-") as tmp, \
            tempfile.TemporaryDirectory(prefix="flexsat-out-") as out:
        env["NUMBA_CACHE_DIR"] = tmp
        argv = [a.replace("{out}", str(Path(out) / "run")) for a in args]
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = clock()
        try:
            proc = subprocess.run([sys.executable, "-m", "flexsat", *argv], env=env, capture_output=True, text=True,
                                  timeout=timeout, check=False)
        except subprocess.TimeoutExpired:
            return {"error": f"timed out after {timeout:g} s", "wall_s": clock() - t0}
        wall = clock() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        return {"error": (proc.stderr.strip().splitlines() or [f"rc {proc.returncode}"])[-1]}
    return {"wall_s": wall, "cpu_s": (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime),
            "jobs": jobs if jobs is not None else "default"}


def cold_start(*, timeout: float = 900.0) -> dict:
    """The CLI's cold start (module docstring): ``simulate_S2`` (default jobs), ``simulate_S2_one_process`` and
    ``warmup`` (default jobs), each ``{"wall_s", "cpu_s", "jobs"}`` or ``{"error": ...}``."""
    sim = ["simulate", "S2", "--out", "{out}"]
    return {"simulate_S2": _cli_cold(sim, None, timeout),
            "simulate_S2_one_process": _cli_cold(sim, 1, timeout),
            "warmup": _cli_cold(["warmup"], None, timeout)}


class _TimedController:
    """Forwards to a controller and accumulates the wall time of its ``update`` calls."""

    def __init__(self, controller):
        self.controller = controller
        self.time_s = 0.0

    def reset(self, t0, meas):
        return self.controller.reset(t0, meas)

    def update(self, t, meas):
        t0 = clock()
        out = self.controller.update(t, meas)
        self.time_s += clock() - t0
        return out


def run(*, t_final: float = 100.0, reps: int = 5, cold_compile: bool = True) -> dict:
    """Benchmark 1c; returns a JSON-ready dict."""
    cases = {"ideal": s2_variant(actuator="ideal", t_final=t_final),
             "dc_motor": s2_variant(actuator="dc_motor", t_final=t_final)}
    for scn in cases.values():  # warm-up: compilation / cache loading excluded from the timings
        simulate(s2_variant(actuator=scn.wheels.actuator, t_final=min(1.0, t_final)))
    walls = {k: [] for k in cases}
    for _ in range(reps):
        for k, scn in cases.items():
            t0 = clock()
            simulate(scn)
            walls[k].append(clock() - t0)
    out = {"t_final": t_final, "reps": reps, "cases": {}}
    for k, scn in cases.items():
        proxy = _TimedController(build_controller(scn))
        t0 = clock()
        simulate(scn, controller=proxy)
        wall_split = clock() - t0
        st = stats_s(walls[k])
        out["cases"][k] = dict(
            st, dt=scn.sim.dt, rk4_steps=int(round(t_final / scn.sim.dt)),
            real_time_factor=t_final / st["median_s"],
            split={"wall_s": wall_split, "controller_s": proxy.time_s, "simulator_s": wall_split - proxy.time_s,
                   "inner_periods": int(round(t_final / scn.controller.dt_c)) + 1},
        )
    out["controllers"] = controllers(t_final=t_final, reps=reps)
    out["first_call"] = first_call(cold=cold_compile)
    if cold_compile:
        out["cold_start"] = cold_start()
    return out


def controllers(*, t_final: float = 100.0, reps: int = 5) -> dict:
    """The S2 loop (dc_motor wheels, RK4 at 1 ms) with each kind of controller, interleaved, after a warm-up run
    each: the built-in hybrid, the ref[17]-style baseline, the compiled MRP PD of
    ``examples/own_compiled_controller.py`` (its update inside the compiled periods) and the Python PD of
    ``examples/own_controller.py`` (one Python call per update). Reports each median wall time and its ratio to
    the hybrid's (docs/controllers.md quotes them)."""
    import sys
    from dataclasses import replace
    from pathlib import Path

    examples = str(Path(__file__).resolve().parents[1] / "examples")
    if examples not in sys.path:
        sys.path.insert(0, examples)
    import own_compiled_controller
    import own_controller

    base = s2_variant(actuator="dc_motor", t_final=t_final)
    kinds = {
        "hybrid": (base, lambda: None),
        "baseline": (replace(base, controller=replace(base.controller, kind="baseline")), lambda: None),
        "compiled_pd": (base, lambda: own_compiled_controller.build(base)),
        "python_pd": (base, lambda: own_controller.MrpPD.from_scenario(base)),
    }
    for scn, make in kinds.values():  # warm-up: compilation / cache loading excluded
        simulate(replace(scn, sim=replace(scn.sim, t_final=min(1.0, t_final))), controller=make())
    walls = {k: [] for k in kinds}
    for _ in range(reps):
        for k, (scn, make) in kinds.items():
            ctl = make()
            t0 = clock()
            res = simulate(scn, controller=ctl)
            walls[k].append(clock() - t0)
            if res.status != "ok":
                walls[k][-1] = float("nan")
    out = {k: stats_s(v) for k, v in walls.items()}
    h = out["hybrid"]["median_s"]
    for k in out:
        out[k]["ratio_to_hybrid"] = out[k]["median_s"] / h
    return out
