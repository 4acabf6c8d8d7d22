"""1c: wall time of the 100 s S2 closed loop, real-time factor, first-call compilation.

* Steady state: ``simulate`` of S2 with the ideal actuator (RK4 at 10 ms) and with the dc_motor
  actuator (RK4 at 1 ms), after one short warm-up run (compilation / cache loading excluded),
  repeated and interleaved (ideal, dc_motor, ideal, ...). Real-time factor = simulated / wall time.
* Split: one more run of each with a timing proxy around ``controller.update`` gives the time spent in
  the controller; the rest is the simulator (measurements, logging, plant integration).
* First call: a fresh interpreter imports flexsat and runs a 1 s S2 case (dc_motor) twice, with
  ``NUMBA_CACHE_DIR`` pointing at an empty temporary folder (every kernel is compiled: the cold
  start) and with the normal on-disk cache (the kernels are loaded: what a user sees after the first
  run). Reported: import time, first ``simulate`` (compile or load + run), second ``simulate``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from flexsat.sim import build_controller, simulate

from .common import clock, s2_variant, stats_s

__all__ = ["run", "first_call"]

_FIRST_CALL_SCRIPT = r"""
import json, time
t0 = time.perf_counter()
from dataclasses import replace
from flexsat.config import load_builtin, validate_scenario
from flexsat.sim import simulate
t1 = time.perf_counter()
scn = load_builtin("S2")
scn = replace(scn, sim=replace(scn.sim, t_final=1.0))
validate_scenario(scn)
t2 = time.perf_counter()
simulate(scn)
t3 = time.perf_counter()
simulate(scn)
t4 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_simulate_s": t3 - t2, "second_simulate_s": t4 - t3}))
"""


def first_call(*, cold: bool, timeout: float = 900.0) -> dict:
    """Run :data:`_FIRST_CALL_SCRIPT` in a fresh interpreter (``cold``: with an empty numba cache).

    Import time, first and second ``simulate`` (seconds), the process wall time and the compile/load
    share; or ``{"error": ...}`` when the process fails, runs past ``timeout`` seconds or does not end
    its output with the JSON line (the suite goes on either way).
    """
    env = dict(os.environ)
    root = Path(__file__).resolve().parents[1]
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(root / "src"), env.get("PYTHONPATH", "")) if p)
    with tempfile.TemporaryDirectory(prefix="flexsat-numba-cache-") as tmp:
        if cold:
            env["NUMBA_CACHE_DIR"] = tmp
        t0 = clock()
        try:
            proc = subprocess.run([sys.executable, "-c", _FIRST_CALL_SCRIPT], env=env, capture_output=True,
                                  text=True, timeout=timeout, check=False)
        except subprocess.TimeoutExpired:
            return {"error": f"timed out after {timeout:g} s", "process_wall_s": clock() - t0}
        wall = clock() - t0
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
    return out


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
    out["first_call"] = {"warm_cache": first_call(cold=False)}
    out["first_call"]["cold_cache"] = first_call(cold=True) if cold_compile else {"skipped": "quick mode"}
    return out
