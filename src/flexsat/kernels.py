"""The compiled kernels' on-disk cache: is it cold, and warming it (``flexsat warmup``).

Every flexsat kernel is ``@njit(cache=True)``: numba compiles it on its first call (the QP's kernels for their
one signature, :func:`flexsat.qp.active_set.compile_certified_solve`) and stores the machine code in its
cache (``__pycache__`` beside the source, or ``$NUMBA_CACHE_DIR``); later processes load it in
milliseconds. The first closed loop in a fresh environment therefore pays the compilation
(:data:`COLD_COMPILE_S`), every later one does not.

:func:`cold_kernels` tells, without importing or compiling anything, which of the
:data:`KEY_KERNELS` (kernels that every closed loop compiles) have no fresh cache entry for this
machine: it reads numba's index file of each one (the file numba itself reads, found by numba's own
cache locators, with flexsat's import-closure stamp of :mod:`flexsat.jit`; an entry counts only if the
kernel's file and every flexsat file it imports are unchanged since, the numba version is
the same and it was compiled for this CPU). :func:`on_first_compile` calls back when this process
starts compiling a flexsat kernel (numba's ``numba:compile`` event fires on a cache miss only), so
that the CLI can say so exactly when it happens, and never when the kernels are loaded or the
command fails before reaching them. :func:`warm_up` runs every variant of the closed loop
that ``flexsat reproduce`` runs, plus an open-loop propagation, for a few controller periods, so
that every kernel lands in the cache. The library only logs; the CLI prints the announcement.

On two cores a cold compilation runs in two processes (:func:`compile_ahead`, used by ``flexsat simulate``, by
:func:`warm_up` and so ``flexsat warmup``): a helper process compiles the plants' kernels while this one compiles
the controllers'; the runs then load both. ``FLEXSAT_COMPILE_JOBS=1`` keeps it to one process
(:func:`compile_jobs`). The processes share the cache safely: each index update is locked and each kernel is
compiled by one process while the others wait for it (:mod:`flexsat.jit`).
"""

from __future__ import annotations

import ast
import logging
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

__all__ = ["KEY_KERNELS", "REPRODUCE_SCENARIOS", "COLD_COMPILE_S", "cold_kernels", "cache_is_cold", "on_first_compile", "warm_up",
           "warmup_scenarios", "compile_ahead", "compile_jobs", "ahead_state"]

log = logging.getLogger(__name__)

_PKG = Path(__file__).resolve().parent

#: Kernels every closed loop compiles, as (source file relative to the package, function name):
#: the loop step, the plant's RK4 (the derivative is inlined into it) and the QP kernel. The cache counts as cold when one of them
#: has no fresh entry. ``tests/test_kernels.py`` checks that each names a cached numba dispatcher.
KEY_KERNELS = (
    ("loop.py", "loop_step"),
    ("dynamics/model.py", "rk4_advance"),
    ("qp/active_set.py", "active_set_kernel"),
)

#: The built-in scenarios ``flexsat reproduce`` runs (with the hybrid controller; :func:`warmup_scenarios`).
REPRODUCE_SCENARIOS = ("S0", "S1", "S2", "S3a", "S3b", "S4")

#: Seconds of a cold compilation, as the first-run notice announces it before this machine has measured one (the
#: CLI then says the figure it measured at its last cold compile): the first ``flexsat simulate S2`` of a fresh
#: install (the hybrid with DC-motor wheels) took 15 s wall on the project's 2-core AMD EPYC, its kernels compiled in
#: two processes (27 s of CPU in both; 26 s wall in one process); ``flexsat warmup``, every kernel of
#: ``flexsat reproduce`` and the loop on estimates, 30 s wall (``python -m benchmarks.run --only closed_loop``, the
#: "CLI on an empty kernel cache" lines). More when other work shares the cores.
COLD_COMPILE_S = 20


def _kernel_lineno(path: Path, name: str) -> int | None:
    """``co_firstlineno`` numba uses for the module-level function ``name`` (its first decorator's line)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name == name:
            return min([d.lineno for d in node.decorator_list] + [node.lineno])
    return None


def _index_entries(path: Path, name: str, lineno: int) -> dict:
    """The entries of numba's cache index for ``name`` defined at ``path:lineno`` ({} if none or stale).

    A stand-in function with the same file, line and qualified name is handed to numba's
    ``FunctionCache``, which finds the index through numba's locators (``NUMBA_CACHE_DIR``,
    ``__pycache__``, the user-wide cache) and discards it when the source changed.
    """
    from numba.core.caching import FunctionCache

    ns: dict = {}
    exec(compile("\n" * (lineno - 1) + f"def {name}():\n    pass\n", str(path), "exec"), ns)
    cache = FunctionCache(ns[name])
    return cache._cache_file._load_index()


def cold_kernels() -> list[str]:
    """The :data:`KEY_KERNELS` (``"file:function"``) without a fresh cache entry for this machine.

    Cheap (reads three small index files; imports numba but no flexsat kernel module). An empty
    list means the closed loop loads its kernels instead of compiling them. With
    ``NUMBA_DISABLE_JIT=1`` nothing is compiled and the list is empty. A numba whose cache
    internals differ from the ones read here makes every kernel count as cold (logged).
    """
    from numba.core import config

    if config.DISABLE_JIT:
        return []
    try:
        from numba.core.registry import cpu_target

        magic = cpu_target.target_context.codegen().magic_tuple()
    except Exception as exc:  # pragma: no cover - depends on numba internals
        log.debug("cannot read numba's target description (%s); cache taken as cold", exc)
        magic = None
    cold = []
    for rel, name in KEY_KERNELS:
        path = _PKG / rel
        label = f"{rel}:{name}"
        try:
            lineno = _kernel_lineno(path, name)
            entries = {} if lineno is None else _index_entries(path, name, lineno)
        except Exception as exc:  # pragma: no cover - depends on numba internals
            log.debug("cannot read the numba cache index of %s (%s); taken as cold", label, exc)
            entries = {}
        if lineno is None:
            log.debug("kernel %s not found in its module; taken as cold", label)
        fresh = [k for k in entries if magic is None or (isinstance(k, tuple) and len(k) > 1 and k[1] == magic)]
        if not fresh:
            cold.append(label)
    log.debug("numba cache: cold key kernels %s", cold)
    return cold


def cache_is_cold() -> bool:
    """True when a closed loop would compile its kernels (:func:`cold_kernels` is not empty)."""
    return bool(cold_kernels())


class _FirstCompile:
    """The process's one ``numba:compile`` listener of :func:`on_first_compile` (built lazily)."""

    listener = None
    callback = None
    fired = False
    pid = None


def on_first_compile(callback) -> None:
    """Call ``callback()`` once, when this process first compiles a flexsat kernel (not on cache loads).

    Registers (once per process) a listener for numba's ``numba:compile`` event
    (:mod:`numba.core.event`), which numba fires only when a signature is compiled, not when it is
    loaded from the cache. A later call replaces the callback; after it has fired, nothing more is
    called in this process. The callback runs in the registering process only (a forked worker
    inherits the listener but stays silent) and before the compilation it announces; the library
    logs the same at INFO level.
    """
    import os

    from numba.core import event

    state = _FirstCompile
    state.callback = callback
    if state.listener is not None:
        return
    state.pid = os.getpid()

    class _Listener(event.Listener):
        def on_start(self, ev):
            if state.fired or os.getpid() != state.pid:
                return
            py = getattr(ev.data.get("dispatcher"), "py_func", None)
            if py is None or not getattr(py, "__module__", "").startswith("flexsat."):
                return
            state.fired = True
            log.info("compiling flexsat kernels (first: %s.%s), about %d s", py.__module__, py.__qualname__,
                     COLD_COMPILE_S)
            if state.callback is not None:
                state.callback()

        def on_end(self, ev):
            pass

    state.listener = _Listener()
    event.register("numba:compile", state.listener)


def warmup_scenarios(t_final: float = 0.05, scenarios=None, *, same_type: bool = True) -> dict:
    """The closed loops :func:`warm_up` runs, each for ``t_final`` seconds with its own actuator and step.
    Name -> :class:`~flexsat.params.Scenario`.

    Default (``scenarios`` None): the runs of ``flexsat reproduce``: the paper's scenarios S0, S1, S2, S3a, S3b, S4
    with the hybrid controller, S2 with the ESO off and S4 with the ref[17]-style baseline, plus S2 with the
    ideal actuator at 10 ms (``reproduce --quick``) and that case on estimates (modelled sensors,
    ``navigation.mode = "estimated"``), and every other built-in scenario whose loop is of the same type as one of
    these (plant features, navigation, FDIR: S2_planned, S2_shaped, slew_sequence, for their guidance). The built-ins with other plant
    features (the environment, friction, a speed limit, the imbalance: docs/model.md §2.11) are each a plant
    type of its own and a compilation of its own: they are compiled on their first run, or here when named. ``scenarios``: names
    of built-in scenarios to run instead (each with the controller of its file). ``same_type`` false leaves out
    the other built-ins of the same loop types (:func:`warm_up` adds them while its kernels compile)."""
    from flexsat.config import load_builtin

    def short(scn, **ctrl):
        return replace(scn, sim=replace(scn.sim, t_final=t_final), controller=replace(scn.controller, **ctrl))

    if scenarios is not None:
        return {name: short(load_builtin(name)) for name in scenarios}
    out = {}
    for name in REPRODUCE_SCENARIOS:
        out[name] = short(load_builtin(name), kind="hybrid")
    s2, s4 = load_builtin("S2"), load_builtin("S4")
    out["S2_eso_off"] = short(s2, kind="hybrid", eso=False)
    out["S2_ideal"] = replace(short(s2, kind="hybrid"), wheels=replace(s2.wheels, actuator="ideal"),
                              sim=replace(s2.sim, t_final=t_final, dt=0.01))
    out["S4_baseline"] = short(s4, kind="baseline")
    # the controller on estimates (docs/navigation.md): sensors, MEKF, modal observer, compiled periods
    out["S2_estimated"] = replace(out["S2_ideal"], sensors=replace(s2.sensors, kind="modelled"),
                                  navigation=replace(s2.navigation, mode="estimated"))
    if same_type:
        out.update(_same_type_builtins(out, t_final))
    return out


def _same_type_builtins(runs: dict, t_final: float) -> dict:
    """The other built-ins whose loop is of the type of one of ``runs`` (:func:`_loop_type`), with the hybrid,
    each for ``t_final`` seconds (their guidance: loading those with slews plans them, which compiles the
    guidance's kernels)."""
    from flexsat.config import builtin_names, load_builtin

    types = {_loop_type(scn) for scn in runs.values()}
    out = {}
    for name in builtin_names():
        if name in runs:
            continue
        scn = load_builtin(name)
        if _loop_type(scn) in types:
            out[name] = replace(scn, sim=replace(scn.sim, t_final=t_final),
                                controller=replace(scn.controller, kind="hybrid"))
    return out


def _plant_type(plant) -> tuple:
    """The plant's feature slots (each combination is a compiled plant type of its own, docs/model.md §2.11)."""
    return tuple(sorted(plant.model.features()))


def _loop_type(scn) -> tuple:
    """What makes a closed loop's kernels types of their own besides the controller: the plant's features, the
    navigation and its sensor faults and tests (docs/fdir.md §6), the wheel FDIR step (docs/fdir.md §2)."""
    from flexsat.dynamics.plant import Plant

    return (_plant_type(Plant.from_scenario(scn)), scn.navigation.mode, scn.sensor_faults.any,
            bool(scn.sensor_fdir.enabled), bool(scn.fdir.enabled))


def warm_up(t_final: float = 0.05, scenarios=None) -> dict:
    """Compile (or load) every kernel ``flexsat reproduce`` and ``propagate`` use (or those of ``scenarios``).

    Runs :func:`warmup_scenarios` (``scenarios``: built-in scenario names, default the runs of ``reproduce``)
    through :func:`flexsat.sim.simulate` and a short open-loop propagation of S2 with zero inputs. Returns the
    wall time of each, s (the first one carries the compilation of the shared kernels), and ``"total"``.
    """
    from flexsat.config import load_builtin
    from flexsat.dynamics.inputs import InputSchedule
    from flexsat.dynamics.integrate import propagate
    from flexsat.sim import simulate

    times = {}
    t_all = time.perf_counter()
    runs = warmup_scenarios(t_final, scenarios, same_type=False)
    more = {}

    def meanwhile():
        t0 = time.perf_counter()
        scn = load_builtin("S2")
        propagate(scn, InputSchedule.zeros(scn.wheels.n_wheels), t_final=10 * scn.sim.dt, method="rk4")
        times["propagate"] = time.perf_counter() - t0
        if scenarios is None:
            more.update(_same_type_builtins(runs, t_final))

    # on two cores: the plants in a helper, the controllers here, then the propagation and the other built-ins
    ahead = compile_ahead(list(runs.values()), meanwhile=meanwhile)
    if ahead is not None:
        times["ahead"] = ahead["total_s"]
    else:
        meanwhile()
    runs.update(more)
    for name, scn in runs.items():
        t0 = time.perf_counter()
        simulate(scn)
        times[name] = time.perf_counter() - t0
        log.info("warm-up %s: %.2f s", name, times[name])
    times["total"] = time.perf_counter() - t_all
    log.info("warm-up done in %.2f s", times["total"])
    return times



# ------------------------------------------------------------------------------------------------
# a cold compilation on two cores: the plant's kernels in a helper process, the controller's here
# ------------------------------------------------------------------------------------------------

#: Longest wait for the helper process of :func:`compile_ahead`, s (then it is stopped and this process compiles
#: what it did not finish).
HELPER_TIMEOUT_S = 300.0


class _Ahead:
    """This process's :func:`compile_ahead` calls: whether one is running, and their wall time in all, s."""

    active = False
    total_s = 0.0


def ahead_state() -> tuple[bool, float]:
    """``(running, seconds)``: whether :func:`compile_ahead` is running in this process, and the wall time its calls
    took in all (the CLI adds it to the compilation time it measures for the first-run notice)."""
    return _Ahead.active, _Ahead.total_s


def compile_jobs() -> int:
    """Processes a cold compilation may use: ``$FLEXSAT_COMPILE_JOBS`` (1 turns the helper off), else 2 where the
    machine has at least 2 CPUs and the platform can lock numba's cache index (POSIX), else 1."""
    raw = os.environ.get("FLEXSAT_COMPILE_JOBS", "").strip()
    if raw:
        try:
            return max(1, int(raw))
        except ValueError:
            log.warning("FLEXSAT_COMPILE_JOBS=%r is not an integer; compiling in one process", raw)
            return 1
    return 2 if os.name == "posix" and (os.cpu_count() or 1) >= 2 else 1


def compile_ahead(scenarios, jobs: int | None = None, *, meanwhile=None) -> dict | None:
    """Compile the kernels of the closed loops of ``scenarios`` (a :class:`~flexsat.params.Scenario` or several)
    on two cores when the cache is cold; ``None`` otherwise.

    numba compiles in one thread, and a cold first run spends its time in two independent trees of kernels: the
    plant's (the loop step, RK4, the log; the navigation and FDIR kernels when on) and the controller's (the
    QP, the MPC step, the controller update). Here a helper process (``python -m flexsat.kernels``, the scenarios
    on its standard input as TOML) runs each scenario open loop (``controller.kind = "none"``) for a few periods,
    which compiles the plants' trees into the cache, after the controllers' kernels that do not call the QP solver
    (``precompile``), while this process compiles the QP and the controllers' by one update on a zero measurement
    each, then the plants the helper has not claimed (:class:`_Claims`). The runs that follow load what both
    compiled and compile only the periods that join plant and controller. The
    helper's results are machine code in numba's cache, nothing else: a run's results are those of a run
    without it (bit for bit). Each index update is locked (:func:`flexsat.jit._install_index_lock`).

    Does nothing (returns ``None``) with a warm cache, with one job (:func:`compile_jobs`), or for a user's
    controller (``controller.kind = "python"``: the user's code runs in one process only). A helper that fails
    or outlives :data:`HELPER_TIMEOUT_S` is stopped, and the runs compile what is missing themselves.
    ``meanwhile``: a callable this process runs after the controllers' kernels, while the helper compiles
    (:func:`warm_up` propagates S2 open loop and loads the other built-ins there); it runs only when the helper
    does. Returns the wall times,
    s: the controllers' half (here) and the total.
    """
    from flexsat.params import Scenario

    scns = [scenarios] if isinstance(scenarios, Scenario) else list(scenarios)
    scns = [s for s in scns if s.controller.kind != "python"]
    jobs = compile_jobs() if jobs is None else int(jobs)
    if jobs < 2 or not scns or not cache_is_cold():
        return None
    import json

    from flexsat.config import dumps_scenario

    t0 = time.perf_counter()
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(_PKG.parent), *filter(None, [env.get("PYTHONPATH")])])
    env["FLEXSAT_COMPILE_JOBS"] = "1"
    err = tempfile.TemporaryFile()  # the helper's stderr (a pipe could fill while this process compiles)
    try:
        helper = subprocess.Popen([sys.executable, "-m", "flexsat.kernels"], stdin=subprocess.PIPE,
                                  stdout=subprocess.DEVNULL, stderr=err, env=env)
    except OSError as exc:
        err.close()
        log.info("no helper process for the compilation (%s); compiling in this one", exc)
        return None
    times = {}
    _Ahead.active = True
    claims = _Claims(tempfile.mkdtemp(prefix="flexsat-compile-"))
    try:
        try:
            with helper.stdin:
                helper.stdin.write(json.dumps({"scenarios": [dumps_scenario(s) for s in scns],
                                               "claims": claims.folder}).encode("utf-8"))
        except OSError:  # the helper died at once: this process compiles everything
            pass
        t1 = time.perf_counter()
        for scn in scns:
            try:
                _compile_controller(scn)
            except Exception as exc:  # the run itself reports what is wrong with the controller, in its own words
                log.debug("compiling the controller of %s ahead failed (%s)", scn.name, exc)
        times["controller_s"] = time.perf_counter() - t1
        if meanwhile is not None:
            meanwhile()
        # then the plants the helper has not come to: it goes forward (the runs on estimates first, the
        # navigation's kernels are the largest share of a plant's), this process backward
        for scn in reversed(_plant_order(scns)):
            if helper.poll() is not None:
                break
            if not claims.take(scn):  # the helper compiles it: on to the next
                continue
            try:
                _open_loop(scn)
            except Exception as exc:
                log.debug("compiling the plant of %s ahead failed (%s)", scn.name, exc)
            log.debug("plant of %s compiled or loaded here at %.1f s", scn.name, time.perf_counter() - t0)
        try:
            helper.wait(timeout=max(1.0, HELPER_TIMEOUT_S - (time.perf_counter() - t0)))
        except subprocess.TimeoutExpired:
            log.warning("the compile helper took over %.0f s; stopped, this process compiles the rest",
                        HELPER_TIMEOUT_S)
        if helper.returncode not in (0, None):
            err.seek(0)
            last = err.read().decode("utf-8", "replace").strip().splitlines()[-1:] or [""]
            log.info("the compile helper stopped with code %s (%s); this process compiles the rest",
                     helper.returncode, last[0])
    finally:
        _Ahead.active = False
        _Ahead.total_s += time.perf_counter() - t0
        if helper.poll() is None:  # timed out, interrupted (Ctrl-C) or failed here: no process left behind
            helper.kill()
            helper.wait()
        err.close()
        claims.close(remove=True)
    times["total_s"] = time.perf_counter() - t0
    log.info("compiled ahead in two processes: %.1f s (controller %.1f s here)", times["total_s"],
             times["controller_s"])
    return times


class _Claims:
    """Which process of :func:`compile_ahead` compiles which plant: an exclusive ``flock`` on one file per plant type
    (:func:`_plant_type`) in ``folder``, taken without waiting and held until the process closes it (or ends). The
    process that does not get a plant's claim goes on to the next plant instead of waiting for numba's lock on it
    (:mod:`flexsat.jit`) while the other compiles it."""

    def __init__(self, folder: str):
        self.folder = folder
        self._held = {}

    def take(self, scn) -> bool:
        """Claim the plant of ``scn``: True if this process has it (or claims cannot be taken here)."""
        import fcntl
        import hashlib

        from flexsat.dynamics.plant import Plant

        key = hashlib.sha1(repr(_plant_type(Plant.from_scenario(scn))).encode("utf-8")).hexdigest()[:16]
        if key in self._held:
            return True
        try:
            f = open(os.path.join(self.folder, key), "a")  # noqa: SIM115 - held until close()
        except OSError:
            return True
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            return False
        self._held[key] = f
        return True

    def close(self, remove: bool = False) -> None:
        """Let the claims go (and remove their folder)."""
        for f in self._held.values():
            f.close()
        self._held.clear()
        if remove:
            import shutil

            shutil.rmtree(self.folder, ignore_errors=True)


def _controller_and_measurement(scenario):
    """The controller of ``scenario`` (``None`` for none) and a zero :class:`~flexsat.control.base.Measurement`."""
    import numpy as np

    from flexsat.control.base import Measurement
    from flexsat.sim import build_controller, build_plant

    layout = build_plant(scenario).layout
    controller = build_controller(scenario)
    z3, zm, zw = np.zeros(3), np.zeros(layout.n_modes), np.zeros(layout.n_wheels)
    return controller, Measurement(sigma_BN=z3, omega_BN_B=z3.copy(), eta=zm, eta_dot=zm.copy(), h_w=zw,
                                   Omega=zw.copy())


def _compile_controller(scenario) -> None:
    """Compile (into the cache) the controller of ``scenario``: the QP's kernels first where it solves QPs with the
    compiled active-set solver (``compiled_qp``; :func:`~flexsat.qp.active_set.compile_certified_solve`: the
    longest chain of a cold start, the helper meanwhile compiles what does not depend on it), then one reset and
    one update on a zero measurement."""
    controller, meas = _controller_and_measurement(scenario)
    if controller is None:
        return
    if getattr(controller, "compiled_qp", False):
        from flexsat.qp.active_set import compile_certified_solve

        compile_certified_solve()
    controller.reset(0.0, meas)
    controller.update(0.0, meas)


def _precompile_controller(scenario) -> None:
    """The helper's share of a controller: its ``precompile(meas)`` (the kernels that do not call the QP solver:
    :meth:`HybridController.precompile <flexsat.control.hybrid.HybridController.precompile>`), where it has one."""
    controller, meas = _controller_and_measurement(scenario)
    precompile = getattr(controller, "precompile", None)
    if precompile is not None:
        precompile(meas)


def _plant_order(scns) -> list:
    """The plants to compile, one scenario per loop type (:func:`_loop_type`; the others load its kernels), in the
    helper's order (this process goes the other way): the runs on estimates first, the navigation's kernels being
    the largest share of a plant's, then as given."""
    first = {}
    for scn in scns:
        first.setdefault(_loop_type(scn), scn)
    return sorted(first.values(), key=lambda s: s.navigation.mode != "estimated")


def _open_loop(scn) -> None:
    """``scn`` open loop (``controller.kind = "none"``) for three controller periods: its plant's kernels."""
    from flexsat.sim import simulate

    simulate(scn.with_(**{"controller.kind": "none", "sim.t_final": 3 * scn.controller.dt_c}))


def _closed_loop(scn) -> None:
    """``scn`` closed loop for three controller periods: the compiled periods that join its plant and controller."""
    from flexsat.sim import simulate

    simulate(scn.with_(**{"sim.t_final": 3 * scn.controller.dt_c}))


def _compile_plants(texts: list[str], claims: str) -> None:
    """The helper's half of :func:`compile_ahead`: the kernels of each kind of controller that do not call the QP
    solver (:func:`_precompile_controller`), each scenario (TOML) open loop for three controller periods where it
    claims the plant (:class:`_Claims`, in the folder ``claims``; the plants' kernels), then each closed loop for
    three periods, last first (the periods that join a plant and a controller). The other process meanwhile
    compiles the controllers, then the plants the other way round: whichever process comes to a kernel first
    compiles it, the other loads it (:mod:`flexsat.jit`)."""
    from flexsat.config import loads_scenario

    scns = [loads_scenario(text, source="<compile helper>") for text in texts]
    kinds = {}
    for scn in scns:  # first the controllers' kernels that do not wait for the QP's (compiled in the other process)
        kinds.setdefault(scn.controller.kind, scn)
    for scn in kinds.values():
        _precompile_controller(scn)
    held = _Claims(claims)
    for scn in _plant_order(scns):
        if held.take(scn):  # else the other process compiles it
            _open_loop(scn)
    for scn in reversed(scns):
        _closed_loop(scn)
    held.close()


if __name__ == "__main__":  # the helper process of compile_ahead
    import json

    logging.basicConfig(level=logging.WARNING)
    _job = json.loads(sys.stdin.read())
    _compile_plants(_job["scenarios"], _job["claims"])
