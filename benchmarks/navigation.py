"""1f: the 100 s S2 closed loop flown on estimates (sensors, MEKF, modal observer) and its per-step cost.

* Wall time of ``simulate`` for S2 (ideal actuator, RK4 at 10 ms; and dc_motor, RK4 at 1 ms) with
  ``sensors.kind = "modelled"`` and ``navigation.mode = "estimated"``, beside the same case on the
  truth, interleaved, after one warm-up run of each (compilation excluded).
* Per inner update: the time of the navigation step (sensors + MEKF + modal observer,
  :meth:`flexsat.navigation.navigator.Navigator.step`) plus the controller's ``update``, measured in
  one more run with timing wrappers around both; reported as median and 95th percentile.
* The same with the FDIR step on (docs/fdir.md): controller + navigation + FDIR step per inner update, the
  navigation step with the sensor FDIR's tests in it (docs/fdir.md §6).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

import flexsat.navigation.navigator as navmod
from flexsat.sim import build_controller, simulate

from .common import clock, s2_variant, stats_s, stats_us

__all__ = ["run", "estimated"]


def estimated(scn):
    """``scn`` with modelled sensors and the controller on the estimates."""
    return replace(scn, sensors=replace(scn.sensors, kind="modelled"),
                   navigation=replace(scn.navigation, mode="estimated"))


class _Timed:
    def __init__(self, controller):
        self.controller, self.times = controller, []

    def reset(self, t0, meas):
        return self.controller.reset(t0, meas)

    def update(self, t, meas):
        t0 = clock()
        out = self.controller.update(t, meas)
        self.times.append(clock() - t0)
        return out


def _step_times(scn) -> tuple[np.ndarray, np.ndarray]:
    """Per-update navigation and controller times (s) of one estimated run of ``scn``."""
    nav_times: list = []
    base = navmod.Navigator

    class TimedNavigator(base):
        def step(self, *a):
            t0 = clock()
            sw = base.step(self, *a)
            nav_times.append(clock() - t0)
            return sw

    ctrl = _Timed(build_controller(scn))
    navmod.Navigator = TimedNavigator
    try:
        simulate(scn, controller=ctrl)
    finally:
        navmod.Navigator = base
    n = min(len(nav_times), len(ctrl.times) - 1)
    return np.asarray(nav_times[:n]), np.asarray(ctrl.times[1:n + 1])


def _fdir_step_times(scn) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-update navigation, controller and FDIR step times (s) of one estimated run of ``scn`` with
    ``fdir.enabled`` (docs/fdir.md; the FDIR step called from the Python driver, its call overhead included) and
    ``sensor_fdir.enabled`` (its tests inside the navigation step, docs/fdir.md §6)."""
    import flexsat.control.fdir as fdmod

    fd_times: list = []
    base = fdmod.fdir_step_py

    def timed(*a):
        t0 = clock()
        base(*a)
        fd_times.append(clock() - t0)

    fdmod.fdir_step_py = timed
    try:
        tn, tc = _step_times(replace(scn, fdir=replace(scn.fdir, enabled=True),
                                     sensor_fdir=replace(scn.sensor_fdir, enabled=True)))  # (in the navigation step)
    finally:
        fdmod.fdir_step_py = base
    n = min(len(tn), len(fd_times) - 1)
    return tn[:n], tc[:n], np.asarray(fd_times[1:n + 1])


def run(*, t_final: float = 100.0, reps: int = 3) -> dict:
    """Benchmark 1f; returns a JSON-ready dict."""
    cases = {}
    for act, dt in (("ideal", 0.01), ("dc_motor", 0.001)):
        truth = s2_variant(actuator=act, t_final=t_final)
        est = estimated(truth)
        simulate(replace(est, sim=replace(est.sim, t_final=1.0)))  # warm-up (compile / load the kernels)
        simulate(replace(truth, sim=replace(truth.sim, t_final=1.0)))
        wt, we = [], []
        for _ in range(reps):
            t0 = clock()
            simulate(truth)
            wt.append(clock() - t0)
            t0 = clock()
            r = simulate(est)
            we.append(clock() - t0)
        tn, tc = _step_times(est)
        ke = r.navigation["knowledge_error_arcsec"]
        cases[act] = {"dt": dt, "truth": stats_s(wt), "estimated": stats_s(we), "status": r.status,
                      "nav_step": stats_us(tn), "controller_step": stats_us(tc),
                      "controller_plus_nav_step": stats_us(tn + tc),
                      "knowledge_error_rms_arcsec": float(np.sqrt(np.mean(ke**2)))}
        fn, fc, ff = _fdir_step_times(est)
        cases[act].update(fdir_step=stats_us(ff), controller_plus_nav_fdir_step=stats_us(fn + fc + ff))
    return {"t_final": t_final, "reps": reps, "cases": cases}


def format_lines(r: dict) -> list[str]:
    """Table lines of :func:`run`'s result."""
    L = [f"1f  {r['t_final']:g} s S2 on estimates (sensors + MEKF + modal observer), {r['reps']} reps interleaved"]
    for k, c in r["cases"].items():
        L.append(f"    {k:<9} dt = {c['dt']:g}: estimated median {c['estimated']['median_s']:.3f} s, truth "
                 f"{c['truth']['median_s']:.3f} s; step (controller + navigation) median "
                 f"{c['controller_plus_nav_step']['median_us']:.1f} us, p95 {c['controller_plus_nav_step']['p95_us']:.1f}"
                 f" us (navigation {c['nav_step']['median_us']:.1f} us); knowledge error rms "
                 f"{c['knowledge_error_rms_arcsec']:.2f} arcsec")
        L.append(f"              with FDIR: controller + navigation + FDIR step median "
                 f"{c['controller_plus_nav_fdir_step']['median_us']:.1f} us (FDIR {c['fdir_step']['median_us']:.1f} us)")
    return L
