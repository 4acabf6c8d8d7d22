"""1f: one orbit of momentum management: the S2_dump scenario for ``t_final`` (default 5700 s, about one
orbit) with the environment and dumping, dc_motor wheels at ``sim.dt = 1 ms``.

Reported: the median wall time of ``reps`` runs (compilation excluded by a short warm-up run), the split
between the controller (a timing proxy around ``controller.update``) and the simulator (plant, logging,
measurements, the dumping law) of one more run on the period-by-period path (a proxy is not the built-in
controller, so that run has no compiled periods and is slower than the timed ones), the counts of RK4 steps and controller updates, and the memory of the
result: the bytes of every array of the :class:`~flexsat.sim.SimResult` (``sim.dt_log = 10 s``: 571
samples) and of the log matrix the loop preallocates (the same size).
"""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np

from flexsat.config import load_builtin, validate_scenario
from flexsat.sim import build_controller, simulate

from .closed_loop import _TimedController
from .common import clock, stats_s

__all__ = ["run", "one_orbit", "result_bytes"]


def one_orbit(t_final: float = 5700.0):
    """S2_dump cut to ``t_final`` (dc_motor, 1 ms; dumping and environment on)."""
    s = load_builtin("S2_dump")
    s = replace(s, sim=replace(s.sim, t_final=float(t_final)))
    validate_scenario(s)
    return s


def result_bytes(res) -> int:
    """Bytes of the arrays of a :class:`~flexsat.sim.SimResult` (trajectory and MPC records)."""
    n = 0
    for f in fields(res):
        v = getattr(res, f.name)
        if isinstance(v, np.ndarray):
            n += v.nbytes
    n += sum(np.asarray(v).nbytes for v in res.mpc.values())
    return int(n)


def run(*, t_final: float = 5700.0, reps: int = 3) -> dict:
    """Benchmark 1f; returns a JSON-ready dict."""
    scn = one_orbit(t_final)
    simulate(one_orbit(10.0))  # warm-up: compilation / cache loading excluded
    walls = []
    res = None
    for _ in range(reps):
        t0 = clock()
        res = simulate(scn)
        walls.append(clock() - t0)
    proxy = _TimedController(build_controller(scn))
    t0 = clock()
    simulate(scn, controller=proxy)
    wall_split = clock() - t0
    st = stats_s(walls)
    hw = np.linalg.norm(res.h_w, axis=1)
    return dict(
        st, t_final=float(t_final), reps=reps, dt=scn.sim.dt, dt_c=scn.controller.dt_c, dt_log=scn.sim.dt_log,
        rk4_steps=int(round(t_final / scn.sim.dt)), controller_updates=int(round(t_final / scn.controller.dt_c)) + 1,
        samples=int(res.t.shape[0]), result_bytes=result_bytes(res), status=res.status,
        peak_hw_norm=float(hw.max()), final_hw_norm=float(hw[-1]),
        split={"wall_s": wall_split, "controller_s": proxy.time_s, "simulator_s": wall_split - proxy.time_s},
    )
