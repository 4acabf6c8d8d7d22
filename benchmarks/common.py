"""Shared pieces of the benchmarks: robust statistics, machine description, scenario variants."""

from __future__ import annotations

import contextlib
import io
import os
import platform
import sys
import time
from dataclasses import replace
from importlib import metadata

import numpy as np

from flexsat.config import load_builtin, validate_scenario
from flexsat.params import DELTA_BENCHMARK, OMEGA_F_BENCHMARK, ZETA_BENCHMARK, FlexModes, Scenario

__all__ = [
    "stats_us",
    "stats_s",
    "clock",
    "machine_info",
    "load_average",
    "s2_variant",
    "with_modes",
    "MAX_MODES",
    "MeasurementRecorder",
]

clock = time.perf_counter


def stats_us(samples_s) -> dict:
    """Median, 95th percentile, minimum and count of durations given in seconds, reported in microseconds."""
    a = np.asarray(samples_s, dtype=float) * 1e6
    if a.size == 0:
        return {"median_us": float("nan"), "p95_us": float("nan"), "min_us": float("nan"), "n": 0}
    return {"median_us": float(np.median(a)), "p95_us": float(np.percentile(a, 95)), "min_us": float(a.min()),
            "n": int(a.size)}


def stats_s(samples_s) -> dict:
    """Median, 95th percentile, minimum and count of durations in seconds."""
    a = np.asarray(samples_s, dtype=float)
    if a.size == 0:
        return {"median_s": float("nan"), "p95_s": float("nan"), "min_s": float("nan"), "n": 0}
    return {"median_s": float(np.median(a)), "p95_s": float(np.percentile(a, 95)), "min_s": float(a.min()),
            "n": int(a.size)}


def load_average() -> list[float] | None:
    """1, 5 and 15 min load averages (the machine is shared: read timings against them)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def machine_info() -> dict:
    """CPU model and count, OS, package versions and the BLAS/LAPACK numpy was built with.

    The BLAS description comes from ``numpy.show_config(mode="dicts")``; if ``threadpoolctl`` is
    installed its ``threadpool_info()`` (the libraries actually loaded, thread counts) is added.
    """
    info = {
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "versions": {d: _version(d) for d in ("flexsat", "numpy", "scipy", "numba", "llvmlite", "daqp", "quadprog",
                                               "osqp", "matplotlib", "pandas", "pyarrow")},
        "load_average_start": load_average(),
        "env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                               "NUMBA_NUM_THREADS", "NUMBA_CACHE_DIR")},
    }
    try:
        cfg = np.show_config(mode="dicts")
    except TypeError:  # numpy < 2: show_config prints only
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            np.show_config()
        cfg = {"text": buf.getvalue()}
    deps = cfg.get("Build Dependencies", {}) if isinstance(cfg, dict) else {}
    blas = deps.get("blas", {})
    info["blas"] = {
        "name": blas.get("name"),
        "version": blas.get("version"),
        "config": blas.get("openblas configuration"),
        "lapack": deps.get("lapack", {}).get("name"),
    }
    info["numpy_config"] = cfg
    try:
        import scipy.linalg  # noqa: F401  (load scipy's BLAS too: numba's kernels call it)
        from threadpoolctl import threadpool_info

        info["threadpools"] = threadpool_info()
    except ImportError:
        info["threadpools"] = None
    return info


def blas_line(machine: dict) -> str:
    """One line: numpy's BLAS build (name, version, configuration) and, with threadpoolctl, the BLAS
    libraries loaded at run time with their thread counts."""
    b = machine.get("blas", {})
    line = f"numpy built with {b.get('name')} {b.get('version')} ({b.get('config')})"
    pools = machine.get("threadpools")
    if pools:
        libs = [f"{p.get('internal_api')} {p.get('version')} {p.get('num_threads')} threads "
                f"({str(p.get('filepath', '')).split('/')[-1]})" for p in pools]
        line += "; loaded: " + ", ".join(libs)
    return line


# ------------------------------------------------------------------------------------------------
# scenarios
# ------------------------------------------------------------------------------------------------


def s2_variant(*, actuator: str = "ideal", t_final: float | None = None, N: int | None = None,
               base: Scenario | None = None) -> Scenario:
    """S2 (or ``base``) with the given actuator (``ideal``: RK4 at 10 ms, ``dc_motor``: 1 ms), duration and
    horizon ``N_p = N_u = N``; validated."""
    scn = base if base is not None else load_builtin("S2")
    dt = 1e-2 if actuator == "ideal" else 1e-3
    scn = replace(scn, wheels=replace(scn.wheels, actuator=actuator), sim=replace(scn.sim, dt=dt))
    if t_final is not None:
        scn = replace(scn, sim=replace(scn.sim, t_final=float(t_final)))
    if N is not None:
        scn = replace(scn, controller=replace(scn.controller, N_p=int(N), N_u=int(N)))
    validate_scenario(scn)
    return scn


#: Largest number of flexible modes :func:`with_modes` builds (the largest the scaling benchmark asks for).
#: The extra modes are generated for this whole set, so changing it changes every extra mode.
MAX_MODES = 20


def with_modes(scn: Scenario, n_modes: int, *, seed: int = 7) -> Scenario:
    """``scn`` with ``n_modes`` flexible modes (benchmark data extended), nominal and truth alike.

    Modes 1 to 4 are the benchmark's (``flexsat.params``: ``OMEGA_F_BENCHMARK``, ``ZETA_BENCHMARK``,
    ``DELTA_BENCHMARK``; the piezo rows of modes 1-3 are the paper's). The further modes 5 to
    :data:`MAX_MODES` are generated once, for the whole set, from ``seed``; a call takes the first
    ``n_modes`` of them, so the sets are nested (the 10-mode system's modes are the first 10 of the
    15-mode one's, mode for mode). Over the full set, the extra modes get frequencies log-spaced from
    3.2 to 10 rad/s (the whole :data:`MAX_MODES` set spans 0.7 to 10 rad/s; a smaller set stops at
    the frequency of its last mode), damping ratios rising from 0.025 to 0.05, coupling rows of
    random direction with norm drawn from U(0.5, 2.5) kg^1/2 m (the benchmark rows have norms 2.3 to
    7.0) and piezo rows of random direction with norm U(20, 40) (paper rows: 30 to 70). The extra
    coupling rows share one scale factor, chosen (from ``scn``'s ``J_b``, not from ``n_modes``) so
    that the full set keeps ``M = J_b - delta^T delta`` at least half of the smallest eigenvalue of
    ``J_b``; a subset then does too (dropping rows removes positive semidefinite terms from
    ``delta^T delta``). Initial modal states are zero. The result passes
    :func:`flexsat.config.validate_scenario`. ``n_modes`` outside 1 to :data:`MAX_MODES`: ``ValueError``.
    """
    if not 1 <= n_modes <= MAX_MODES:
        raise ValueError(f"n_modes must be between 1 and MAX_MODES = {MAX_MODES}, got {n_modes}")
    rng = np.random.default_rng(seed)
    m0 = scn.spacecraft.modes
    n_cap = MAX_MODES - 4  # extra modes of the full set
    om = list(OMEGA_F_BENCHMARK) + list(np.geomspace(3.2, 10.0, n_cap))
    ze = list(ZETA_BENCHMARK) + list(np.linspace(0.025, 0.05, n_cap))
    dp = [list(r) for r in np.asarray(m0.delta_p, float)]
    dp.append(list(_random_rows(rng, 1, 20.0, 40.0)[0]))  # piezo row of the benchmark's 4th mode
    de_extra = _random_rows(rng, n_cap, 0.5, 2.5)
    dp += [list(r) for r in _random_rows(rng, n_cap, 20.0, 40.0)]
    G = np.asarray(scn.wheels.axes, float)
    J_b = np.asarray(scn.spacecraft.J_s, float) - G @ np.diag(np.asarray(scn.wheels.I_w, float)) @ G.T
    base = np.asarray(DELTA_BENCHMARK, float)
    floor = 0.5 * np.linalg.eigvalsh(J_b).min()
    scale = 1.0
    while np.linalg.eigvalsh(J_b - base.T @ base - scale**2 * de_extra.T @ de_extra).min() < floor:
        scale *= 0.9
    de = [list(r) for r in DELTA_BENCHMARK] + [list(r) for r in scale * de_extra]
    modes = FlexModes(omega_f=np.array(om[:n_modes]), zeta=np.array(ze[:n_modes]), delta=np.array(de[:n_modes]),
                      delta_p=np.array(dp[:n_modes]))
    out = replace(scn, spacecraft=replace(scn.spacecraft, modes=modes),
                  initial=replace(scn.initial, eta=np.zeros(n_modes), eta_dot=np.zeros(n_modes)),
                  uncertainty=replace(scn.uncertainty, omega_f_scale=np.ones(n_modes), zeta_scale=np.ones(n_modes)))
    validate_scenario(out)
    return out


def _random_rows(rng, n: int, lo: float, hi: float) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v * rng.uniform(lo, hi, size=(n, 1))


class MeasurementRecorder:
    """A controller proxy that forwards every call and keeps ``(t, measurement)`` of each ``update``.

    The simulator hands a fresh measurement to every call, so the records can be replayed later into
    a fresh controller (which then reproduces the same outputs exactly: it is deterministic).
    """

    def __init__(self, controller):
        self.controller = controller
        self.reset_args = None
        self.calls: list = []

    def reset(self, t0, meas):
        self.reset_args = (t0, meas)
        return self.controller.reset(t0, meas)

    def update(self, t, meas):
        self.calls.append((t, meas))
        return self.controller.update(t, meas)
