"""First run: the cold-cache notice of the CLI, ``flexsat warmup`` and the cache probe (flexsat.kernels).

Each subprocess gets its own ``NUMBA_CACHE_DIR`` (a temporary folder), so that "cold" really means an
empty cache whatever the state of the source tree's ``__pycache__``.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

from flexsat import kernels

SRC = Path(__file__).resolve().parents[1] / "src"
NOTICE = "compiling flexsat kernels, first run only"  # flexsat.cli.NOTICE, spelled out as users read it


def _flexsat(args, cache_dir, timeout=900):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(SRC), env.get("PYTHONPATH", "")) if p)
    env.pop("NUMBA_DISABLE_JIT", None)
    return subprocess.run([sys.executable, "-m", "flexsat.cli", *args], env=env, capture_output=True, text=True,
                          timeout=timeout, check=False)


def test_key_kernels_are_cached_numba_dispatchers():
    """Every entry of KEY_KERNELS names a cache=True dispatcher at the line the probe computes."""
    for rel, name in kernels.KEY_KERNELS:
        module = importlib.import_module("flexsat." + rel[:-3].replace("/", "."))
        disp = getattr(module, name)
        assert disp._cache.__class__.__name__ == "FunctionCache", (rel, name)  # cache=True
        assert kernels._kernel_lineno(kernels._PKG / rel, name) == disp.py_func.__code__.co_firstlineno


def test_empty_cache_is_cold_and_check_compiles_nothing(tmp_path):
    proc = _flexsat(["warmup", "--check"], tmp_path, timeout=120)
    assert proc.returncode == 1, proc.stderr
    assert "kernel cache: cold" in proc.stdout and NOTICE not in proc.stderr
    assert not list(tmp_path.rglob("*.nbc"))  # the probe compiled nothing


def test_no_notice_when_the_command_fails_before_compiling(tmp_path):
    """A scenario error on a cold cache: the one-line error alone (the notice comes with compilation)."""
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "S0"\n[controller]\nN_p = 0\nN_u = 0\n')
    proc = _flexsat(["simulate", str(bad), "--out", str(tmp_path / "o")], tmp_path / "cache", timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    # both errors of the file, one line each, and no first-run notice
    assert len(lines) == 2 and all(line.startswith("flexsat: error: ") for line in lines)
    assert "controller.N_p" in lines[0] and "controller.N_u" in lines[1]
    assert NOTICE not in proc.stderr


def test_missing_backend_package_is_one_clear_error(monkeypatch):
    import numpy as np

    from flexsat.errors import FlexsatError
    from flexsat.qp import BackendUnavailableError, backend_available, make_solver

    monkeypatch.setitem(sys.modules, "daqp", None)  # import daqp -> ImportError
    assert not backend_available("daqp") and backend_available("active_set")
    with pytest.raises(BackendUnavailableError, match=r"QP backend 'daqp' needs the package 'daqp'.*flexsat\[qp\]"):
        make_solver("daqp", np.eye(2))
    assert issubclass(BackendUnavailableError, FlexsatError)  # the CLI prints it as one line
    with pytest.raises(ValueError, match="unknown QP backend"):
        backend_available("cvxopt")


@pytest.mark.slow
def test_notice_on_a_cold_cache_only_and_warmup_fills_it(tmp_path):
    """Cold: ``flexsat warmup`` prints the notice once on stderr and compiles every kernel; then the
    cache is warm and a closed loop says nothing about compiling."""
    cache = tmp_path / "cache"
    cold = _flexsat(["warmup"], cache)
    assert cold.returncode == 0, cold.stderr[-2000:]
    assert cold.stderr.count(NOTICE) == 1
    assert f"about {kernels.COLD_COMPILE_S:.0f} s" in cold.stderr
    assert "flexsat kernels ready" in cold.stdout
    check = _flexsat(["warmup", "--check"], cache, timeout=120)
    assert check.returncode == 0 and "kernel cache: warm" in check.stdout
    warm = _flexsat(["simulate", "S2", "--t-final", "0.05", "--out", str(tmp_path / "run")], cache)
    assert warm.returncode == 0, warm.stderr[-2000:]
    assert NOTICE not in warm.stderr
    assert (tmp_path / "run" / "metrics.json").exists()
