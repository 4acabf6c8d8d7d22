"""The kernel cache is never stale (:mod:`flexsat.jit`): a cached kernel recompiles when any file it can link changes.

numba keys a cache entry on the kernel's own file; flexsat keys it on the file's module import closure.
The end-to-end test edits a *callee's* file (``attitude.mrp_to_dcm``) in a copy of the package and
shows that its caller in another file (``guidance.tracking.tracking_error_into``) is recompiled and
returns the new callee's result, where plain numba would load the stale entry.
"""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from flexsat import jit

PKG = jit.PACKAGE_DIR


def _rel(paths):
    return {str(p.relative_to(PKG)) for p in paths}


def test_closure_follows_module_level_imports():
    assert _rel(jit.import_closure(PKG / "guidance" / "tracking.py")) == {"guidance/tracking.py", "attitude.py"}
    fused = _rel(jit.import_closure(PKG / "fused.py"))
    # the compiled periods link the QP kernel, the plant, the controllers and the estimators
    for dep in ("qp/active_set.py", "dynamics/model.py", "control/lmpc.py", "control/hybrid.py",
                "navigation/navigator.py", "attitude.py", "loop.py"):
        assert dep in fused
    assert "sim.py" not in fused  # the loop kernels sit below both drivers: the compiled periods never import sim
    # a lazy import inside a function is not followed (sim.py draws with the report floor lazily)
    assert not any(p.startswith(("report/", "cli/", "campaign/")) for p in _rel(jit.import_closure(PKG / "sim.py")))


def test_no_flexsat_import_hidden_in_a_top_level_block():
    """The closure scan reads column-0 imports: a flexsat import inside a top-level if/try/with would be missed."""
    offenders = []
    for path in sorted(PKG.rglob("*.py")):
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, (ast.If, ast.Try, ast.With)):
                for sub in ast.walk(node):
                    if isinstance(sub, ast.ImportFrom) and (sub.module or "").startswith("flexsat") or \
                            isinstance(sub, ast.Import) and any(a.name.startswith("flexsat") for a in sub.names):
                        offenders.append(f"{path.relative_to(PKG)}:{sub.lineno}")
    assert offenders == []


def test_stamp_changes_with_a_callee_only(tmp_path):
    """In a copy of the package: editing a callee changes its callers' stamps, editing a report file does not."""
    copy = tmp_path / "flexsat"
    shutil.copytree(PKG, copy, ignore=shutil.ignore_patterns("__pycache__"))
    code = ("import json, sys; sys.path.insert(0, sys.argv[1]); from flexsat import jit;"
            "print(json.dumps({f: jit.closure_stamp(jit.PACKAGE_DIR / f) for f in sys.argv[2:]}))")
    files = ["guidance/tracking.py", "fused.py", "qp/active_set.py"]

    def stamps():
        out = subprocess.run([sys.executable, "-c", code, str(tmp_path), *files], capture_output=True, text=True,
                             check=True, env={**os.environ, "PYTHONPATH": str(tmp_path)})
        return json.loads(out.stdout)

    s0 = stamps()
    (copy / "report" / "figures.py").write_text((copy / "report" / "figures.py").read_text() + "\n# edited\n")
    assert stamps() == s0
    (copy / "attitude.py").write_text((copy / "attitude.py").read_text() + "\n# edited\n")
    s2 = stamps()
    assert s2["guidance/tracking.py"] != s0["guidance/tracking.py"]
    assert s2["fused.py"] != s0["fused.py"]
    assert s2["qp/active_set.py"] == s0["qp/active_set.py"]  # the QP kernel does not reach attitude.py


_PROBE = """
import json, sys
import numpy as np
from flexsat.guidance.tracking import tracking_error_into
out = np.zeros(12)
tracking_error_into(np.array([0.1, -0.2, 0.05]), np.zeros(3), np.zeros(3), np.array([0.0, 0.0, 1.0]), np.zeros(3), out)
st = tracking_error_into.stats
print(json.dumps({"out": out.tolist(), "hits": sum(st.cache_hits.values()), "misses": sum(st.cache_misses.values())}))
"""


@pytest.mark.parametrize("cache_dir", [False, True], ids=["pycache", "NUMBA_CACHE_DIR"])
def test_editing_a_callee_recompiles_its_caller(tmp_path, cache_dir):
    copy = tmp_path / "pkg" / "flexsat"
    shutil.copytree(PKG, copy, ignore=shutil.ignore_patterns("__pycache__"))
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT")}
    env["PYTHONPATH"] = str(tmp_path / "pkg")
    if cache_dir:
        env["NUMBA_CACHE_DIR"] = str(tmp_path / "cache")

    def probe():
        r = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, env=env, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout.strip().splitlines()[-1])

    first = probe()
    assert first["misses"] == 1 and first["hits"] == 0  # compiled, into the cache
    again = probe()
    assert again["hits"] == 1 and again["misses"] == 0 and again["out"] == first["out"]  # loaded from the cache
    # edit the callee only (another file than the caller): the DCM's off-diagonal terms change sign
    src = (copy / "attitude.py").read_text()
    edited = src.replace("(8.0 * SS[i, j] - c4 * S[i, j]) / den", "(8.0 * SS[i, j] + c4 * S[i, j]) / den")
    assert edited != src
    (copy / "attitude.py").write_text(edited)
    after = probe()
    assert after["misses"] == 1 and after["hits"] == 0  # the caller's entry is stale: recompiled
    assert after["out"][3:6] != first["out"][3:6]  # omega_RN_B = C_BN omega_RN_N now uses the edited DCM
