"""Compiled units and the cold start on two cores (:mod:`flexsat.jit`, :func:`flexsat.kernels.compile_ahead`).

- ``@by_reference``: a caller declares, and does not copy, a large callee's code; its disk-cache entry loads in a
  new process (the callee first, numba's ``reload_init``), also after the callee alone was recompiled there, under
  another symbol name, and computes the same numbers.
- ``compile_ahead``: a cold run compiled in two processes (the plant's kernels in a helper, the controller's here)
  compiles each kernel once, leaves no process behind, and gives the same bits as a run compiled in one process.
"""

from __future__ import annotations

import glob
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from flexsat import jit

SRC = str(jit.PACKAGE_DIR.parent)

UNIT = textwrap.dedent('''
    import flexsat  # puts flexsat.jit's hooks in place before numba compiles anything
    import numpy as np
    from numba import njit
    from flexsat.jit import KERNEL, by_reference

    @by_reference
    @njit(**KERNEL)
    def callee(x, out):
        for i in range(x.shape[0]):
            out[i] = 3.0 * x[i] * x[i] - 1.0
        return out.sum()

    @njit(**KERNEL)
    def caller(x, out):
        return callee(x, out) + callee(out, x)
''')

RUN_UNIT = textwrap.dedent('''
    import json, sys
    import numpy as np
    import unit
    from numba.core import event
    compiled = []

    class L(event.Listener):
        def on_start(self, ev):
            py = getattr(ev.data["dispatcher"], "py_func", None)
            if py is not None and py.__module__ == "unit":
                compiled.append(py.__name__)

        def on_end(self, ev):
            pass

    event.register("numba:compile", L())
    x, out = np.linspace(0.0, 1.0, 5), np.empty(5)
    value = unit.caller(x, out)
    sig = unit.caller.signatures[0]
    ir = unit.caller.inspect_llvm(sig) if "caller" in compiled else ""
    callee_sym = unit.callee.overloads[unit.callee.signatures[0]].fndesc.mangled_name
    print(json.dumps({"value": value, "x": x.tolist(), "out": out.tolist(), "compiled": compiled,
                      "defines_callee": ("define" in ir and any(line.startswith("define") and callee_sym in line
                                                                for line in ir.splitlines())),
                      "declares_callee": any(line.startswith("declare") and callee_sym in line
                                             for line in ir.splitlines())}))
''')


def _run(code: str, cwd: Path, cache: Path, extra_env: dict | None = None) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(cwd), SRC]), "NUMBA_CACHE_DIR": str(cache),
           **(extra_env or {})}
    p = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def _expected():
    x, out = np.linspace(0.0, 1.0, 5), np.empty(5)
    a = 3.0 * x * x - 1.0
    s1 = a.sum()
    b = 3.0 * a * a - 1.0
    return s1 + b.sum(), b, a


def test_by_reference_caller_declares_the_callee_and_reloads_it_first(tmp_path):
    (tmp_path / "unit.py").write_text(UNIT, encoding="utf-8")
    cache = tmp_path / "cache"
    value, x_new, out_new = _expected()

    cold = _run(RUN_UNIT, tmp_path, cache)
    assert set(cold["compiled"]) == {"caller", "callee"}
    assert cold["declares_callee"] and not cold["defines_callee"]  # the caller calls the one copy, it has none
    np.testing.assert_allclose([cold["value"]], [value], rtol=1e-15)
    np.testing.assert_allclose(cold["x"], x_new, rtol=1e-15)
    np.testing.assert_allclose(cold["out"], out_new, rtol=1e-15)

    warm = _run(RUN_UNIT, tmp_path, cache)
    assert warm["compiled"] == []  # both from the cache: the caller's entry loads the callee's first
    assert warm["value"] == cold["value"] and warm["x"] == cold["x"]

    # the callee's entry gone: the caller's entry still loads, its callee compiled anew (another symbol's id)
    removed = [f for f in glob.glob(str(cache / "**" / "*callee*"), recursive=True) if not f.endswith(".lock")]
    assert removed
    for f in removed:
        os.remove(f)
    again = _run(RUN_UNIT, tmp_path, cache)
    assert again["compiled"] == ["callee"]
    assert again["value"] == cold["value"] and again["out"] == cold["out"]


CHAIN = textwrap.dedent('''
    import flexsat
    from numba import njit
    from flexsat.jit import KERNEL, by_reference

    @by_reference
    @njit(**KERNEL)
    def callee(x):
        return 2.0 * x + 1.0

    @njit(**KERNEL)
    def middle(x):  # a plain kernel that calls a by-reference one (as the baseline's outer step calls the QP)
        return callee(x) * 3.0

    @njit(**KERNEL)
    def top(x):
        return middle(x) - 1.0
''')


def test_a_caller_compiled_over_a_loaded_callee_records_its_by_reference_callees(tmp_path):
    # middle (and callee) compiled and cached by one process; top compiled by a second, which loads middle from
    # the cache and links it: top's entry must still record callee (numba leaves a loaded library's reload_init
    # empty), or a third process that loads top first calls an unresolved symbol (a segfault before the fix)
    (tmp_path / "chain.py").write_text(CHAIN, encoding="utf-8")
    cache = tmp_path / "cache"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), SRC]), "NUMBA_CACHE_DIR": str(cache)}
    for call, expected in (("middle(1.0)", 9.0), ("top(1.0)", 8.0), ("top(2.0)", 14.0)):
        p = subprocess.run([sys.executable, "-c", f"import chain; print(chain.{call})"], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, (call, p.returncode, p.stderr[-2000:])
        assert float(p.stdout.split()[-1]) == expected


HOOK = textwrap.dedent('''
    import atexit, json, os
    from numba.core import event
    _seen = []

    class _L(event.Listener):
        def on_start(self, ev):
            py = getattr(ev.data["dispatcher"], "py_func", None)
            if py is not None and (py.__module__ or "").startswith("flexsat"):
                _seen.append([py.__module__ + "." + py.__qualname__, str(ev.data["args"])])

        def on_end(self, ev):
            pass

    event.register("numba:compile", _L())
    atexit.register(lambda: open(os.path.join(os.environ["FLEXSAT_TEST_EVENTS"], f"{os.getpid()}.json"),
                                 "w").write(json.dumps(_seen)))
''')

AHEAD = textwrap.dedent('''
    import hashlib, json, sys
    import numpy as np
    from flexsat.config import load_builtin
    from flexsat.kernels import compile_ahead
    from flexsat.sim import simulate
    scn = load_builtin("S2").with_(**{"controller.kind": "pd", "sim.t_final": 2.0})
    times = compile_ahead(scn)
    res = simulate(scn)
    h = hashlib.sha256()
    for k in sorted(vars(res)):
        v = getattr(res, k)
        if isinstance(v, np.ndarray):
            h.update(v.tobytes())
    print(json.dumps({"ahead": times, "digest": h.hexdigest(), "status": res.status}))
''')


@pytest.mark.slow
@pytest.mark.skipif(os.name != "posix", reason="the compile helper needs POSIX file locks")
def test_compile_ahead_splits_a_cold_compilation_and_keeps_the_bits(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(HOOK, encoding="utf-8")
    events = tmp_path / "events"
    events.mkdir()
    env = {"FLEXSAT_TEST_EVENTS": str(events), "PYTHONPATH": os.pathsep.join([str(site), SRC])}

    def run(cache, jobs):
        e = {**os.environ, **env, "NUMBA_CACHE_DIR": str(cache), "FLEXSAT_COMPILE_JOBS": str(jobs)}
        p = subprocess.run([sys.executable, "-c", AHEAD], env=e, capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stderr[-3000:]
        return json.loads(p.stdout.strip().splitlines()[-1])

    two = run(tmp_path / "c2", 2)
    assert two["ahead"] is not None and two["status"] == "ok"
    logs = {int(Path(f).stem): json.loads(Path(f).read_text()) for f in glob.glob(str(events / "*.json"))}
    assert len(logs) == 2  # this process and the helper, which has exited (its log is written at exit)
    main_pid = max(logs, key=lambda pid: any(k.endswith("pd_update") for k, _ in logs[pid]))
    helper = [pid for pid in logs if pid != main_pid][0]
    compiled = {pid: {(k, s) for k, s in logs[pid]} for pid in logs}
    assert not compiled[main_pid] & compiled[helper]  # no kernel compiled twice
    assert any(k == "flexsat.loop.loop_step" for k, _ in compiled[helper])  # the plant's tree: the helper's
    assert not any(k == "flexsat.loop.loop_step" for k, _ in compiled[main_pid])
    assert any(k.endswith("standard.pd_update") for k, _ in compiled[main_pid])  # the controller's: here
    with pytest.raises(ProcessLookupError):
        os.kill(helper, 0)  # no process left behind

    # the same bits as this process's run, whose kernels one process compiled (or loaded)
    import hashlib

    from flexsat.config import load_builtin
    from flexsat.sim import simulate

    res = simulate(load_builtin("S2").with_(**{"controller.kind": "pd", "sim.t_final": 2.0}))
    h = hashlib.sha256()
    for k in sorted(vars(res)):
        v = getattr(res, k)
        if isinstance(v, np.ndarray):
            h.update(v.tobytes())
    assert h.hexdigest() == two["digest"]



def test_compile_jobs_from_the_environment(monkeypatch):
    from flexsat.config import load_builtin
    from flexsat.kernels import compile_ahead, compile_jobs

    monkeypatch.setenv("FLEXSAT_COMPILE_JOBS", "1")
    assert compile_jobs() == 1
    assert compile_ahead(load_builtin("S2")) is None  # one job: no helper, whatever the cache
    monkeypatch.setenv("FLEXSAT_COMPILE_JOBS", "two")
    assert compile_jobs() == 1  # not a number: one process (logged)
    monkeypatch.setenv("FLEXSAT_COMPILE_JOBS", "3")
    assert compile_jobs() == 3
    monkeypatch.delenv("FLEXSAT_COMPILE_JOBS")
    assert compile_jobs() == (2 if os.name == "posix" and (os.cpu_count() or 1) >= 2 else 1)


def test_compilations_run_on_one_large_frame():
    # every outermost numba compilation runs on one large Python frame (flexsat.jit._install_deep_frame), so that
    # CPython never unmaps and maps again a chunk of its frame stack in numba's recursion; nested ones do not
    # stack another; the compiled code is the ordinary one
    import numba
    from numba.core.dispatcher import Dispatcher
    from numba.extending import overload

    assert getattr(Dispatcher.compile, "_flexsat", False)
    seen = []

    def probe():
        pass

    @overload(probe)
    def _probe_typing():
        frame, deep = sys._getframe(), 0
        while frame is not None:
            if frame.f_code.co_name == "deep_call":
                assert frame.f_code.co_stacksize >= jit.DEEP_FRAME_SLOTS
                deep += 1
            frame = frame.f_back
        seen.append(deep)
        return lambda: None

    @numba.njit
    def inner(x):
        probe()
        return 2.0 * x

    @numba.njit
    def outer(x):
        probe()
        return inner(x) + 1.0

    assert outer(1.5) == 4.0
    assert seen and all(d == 1 for d in seen)  # one large frame under outer's compilation and inner's nested one


@pytest.mark.skipif(os.name != "posix", reason="claims are POSIX file locks")
def test_plant_claims_go_to_one_process_at_a_time(tmp_path):
    # compile_ahead's two processes claim each plant type without waiting (kernels._Claims): a claim held by one
    # (here: another open file of this process, as flock sees it) is refused to the other until it is let go;
    # another plant type is free, and the same type again is the holder's
    from flexsat.config import load_builtin
    from flexsat.kernels import _Claims

    s2, s0, s4 = load_builtin("S2"), load_builtin("S0"), load_builtin("S4")  # S4's plant is S2's type
    a, b = _Claims(str(tmp_path)), _Claims(str(tmp_path))
    assert a.take(s2) and a.take(s4)
    assert not b.take(s2) and not b.take(s4)
    assert b.take(s0) and not a.take(s0)
    a.close()
    assert b.take(s2)
    b.close(remove=True)
    assert not tmp_path.exists()
