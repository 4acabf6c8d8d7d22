"""The benchmark suite (``benchmarks/``, ``make bench``) runs end to end in its ``--quick`` mode.

A smoke run so that the suite cannot rot: tiny counts, the real command line in a fresh interpreter,
the outputs checked for structure and for the correctness numbers they carry (solution differences,
statuses), never for timings.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # benchmarks/ lives at the repository root, next to src/

from benchmarks.common import stats_us, with_modes  # noqa: E402
from benchmarks.scaling import slope  # noqa: E402


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    for package in ("daqp", "quadprog", "osqp"):  # the `bench` extra; `make test` installs it
        pytest.importorskip(package)
    out = tmp_path_factory.mktemp("bench")
    proc = subprocess.run([sys.executable, "-m", "benchmarks.run", "--out", str(out), "--quick"], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc.stdout


@pytest.mark.slow
def test_quick_suite_writes_results_table_and_plot(quick_run):
    out, stdout = quick_run
    res = json.loads((out / "results.json").read_text())  # strict JSON (no NaN)
    assert res["mode"] == "quick"
    assert set(res["benchmarks"]) == {"qp", "controller", "closed_loop", "scaling", "campaign", "navigation", "orbit"}
    m = res["machine"]
    assert m["cpu_model"] and m["blas"]["name"] and m["versions"]["numpy"]
    for section in ("1a", "1b", "1c", "1d", "1e", "1f", "targets", "BLAS:"):
        assert section in stdout
    assert (out / "table.txt").read_text().strip() == stdout.strip()
    assert (out / "scaling.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_quick_suite_numbers_are_sane(quick_run):
    out, _ = quick_run
    b = json.loads((out / "results.json").read_text())["benchmarks"]
    for N, d in b["qp"]["by_N"].items():
        assert d["n_vars"] == 3 * int(N)
        s = d["solvers"]
        for name in ("active_set", "daqp:native", "daqp", "quadprog:native", "osqp:native"):
            assert s[name]["n"] == d["n_qps"] and s[name]["median_us"] > 0
        # the same QPs, the same answers: own solver and DAQP agree to 1e-9 and on every status
        assert s["active_set"]["max_dx_vs_daqp"] < 1e-9
        assert s["active_set"]["status_mismatch_vs_daqp"] == 0
        assert s["daqp"]["max_dx_vs_daqp"] < 1e-12
    c = b["controller"]
    assert c["mpc_step"]["n"] > 0 and c["inner_only"]["n"] > c["mpc_step"]["n"]
    cl = b["closed_loop"]
    assert set(cl["cases"]) == {"ideal", "dc_motor"}
    assert "import_s" in cl["first_call"]["warm_cache"]
    sc = b["scaling"]
    assert [h["N"] for h in sc["horizon"]] == [5, 10] and [d["n_modes"] for d in sc["modes"]] == [3, 5]
    ob = b["orbit"]
    assert ob["status"] == "ok" and ob["samples"] == 3 and ob["result_bytes"] > 0 and ob["rk4_steps"] == 20000
    cp = b["campaign"]
    for k in ("jobs1", "jobs2", "blas1_jobs1", "blas1_jobs2"):
        assert sum(cp[k]["status_counts"].values()) == cp[k]["rows"] == cp["runs"] * cp["variants"]
        assert 1 <= cp[k]["workers_seen"] <= cp[k]["jobs"]
    nv = b["navigation"]
    assert set(nv["cases"]) == {"ideal", "dc_motor"}
    for c in nv["cases"].values():
        assert c["status"] == "ok" and c["controller_plus_nav_step"]["n"] > 0
        assert c["knowledge_error_rms_arcsec"] < 100.0


def test_with_modes_builds_valid_spacecraft():
    from flexsat.config import load_builtin

    base = load_builtin("S2")
    three = with_modes(base, 3)
    np.testing.assert_array_equal(three.spacecraft.modes.delta, base.spacecraft.modes.delta)
    np.testing.assert_array_equal(three.spacecraft.modes.omega_f, base.spacecraft.modes.omega_f)
    for n in (1, 4, 20):
        scn = with_modes(base, n)  # validate_scenario inside
        modes = scn.spacecraft.modes
        assert modes.n_modes == n and scn.initial.eta.shape == (n,)
        assert np.all(np.diff(modes.omega_f) > 0) and modes.omega_f.max() <= 10.0 + 1e-12
        G = np.asarray(scn.wheels.axes)
        J_b = np.asarray(scn.spacecraft.J_s) - G @ np.diag(scn.wheels.I_w) @ G.T
        M = J_b - modes.delta.T @ modes.delta
        assert np.linalg.eigvalsh(M).min() >= 0.5 * np.linalg.eigvalsh(J_b).min() - 1e-9


def test_statistics_helpers():
    s = stats_us([1e-6, 2e-6, 3e-6, 4e-6, 100e-6])
    assert s["median_us"] == pytest.approx(3.0) and s["min_us"] == pytest.approx(1.0) and s["n"] == 5
    assert s["p95_us"] == pytest.approx(np.percentile([1, 2, 3, 4, 100], 95))
    assert math.isnan(stats_us([])["median_us"])
    x = np.array([5.0, 10.0, 20.0, 40.0])
    assert slope(x, 3.0 * x**1.5) == pytest.approx(1.5, abs=1e-12)
    assert math.isnan(slope([1.0, 2.0], [float("nan"), 1.0]))
