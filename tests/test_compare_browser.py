"""The compare report.html in headless Chromium: every image renders, the metric table is there, no error.

Uses the harness of tests/test_report_browser.py (skips cleanly when no Chromium is installed) with a
check of its own for the tables: the page carries no script; the copy under test gets one that counts
the rows of the runs and metrics tables and writes the counts into the DOM.
"""

from __future__ import annotations

import re
from dataclasses import replace

import pytest

try:
    from test_figures import fake_result
    from test_report_browser import CHROMIUM, render
except ImportError:  # tests/ imported as a package
    from tests.test_figures import fake_result
    from tests.test_report_browser import CHROMIUM, render

pytestmark = pytest.mark.browser

_TABLES = ("<script>window.addEventListener('load',function(){var d=document.createElement('div');"
           "d.id='compare-check';d.textContent='RUNS '+document.querySelectorAll('#runs-table tbody tr').length"
           "+' METRICS '+document.querySelectorAll('#metrics-table tbody tr').length"
           "+' COLS '+document.querySelectorAll('#metrics-table thead th').length;"
           "document.body.appendChild(d);});</script>")


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed")
def test_compare_report_renders_images_and_table(tmp_path):
    from flexsat.report.compare import compare_runs

    a = fake_result("S2")
    b = replace(fake_result("S2", scale=0.5), mpc={})
    rigid = replace(fake_result("S0"), eta=a.eta[:, :0], eta_dot=a.eta_dot[:, :0])
    comp = compare_runs([("hybrid", a), ("user", b), ("rigid", rigid)])
    page = comp.to_html(dpi=50, provenance={"inputs": ["a", "b", "c"]})
    assert "<script" not in page
    ok, n, n_err, err, console = render(page.replace("</body>", _TABLES + "</body>", 1), tmp_path)
    assert n == 4 and ok == n, f"only {ok}/{n} images rendered"
    assert n_err == 0, err
    assert len(console) == 1 and "flexsat-check done" in console[0], console


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed")
def test_compare_report_table_shape_in_the_browser(tmp_path):
    import subprocess

    from flexsat.report.compare import COMPARE_METRICS, compare_runs

    comp = compare_runs([("A", fake_result("S2")), ("B", fake_result("S2", scale=0.5))])
    page = tmp_path / "cmp.html"
    page.write_text(comp.to_html(dpi=40).replace("</body>", _TABLES + "</body>", 1), encoding="utf-8")
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=15000", "--dump-dom", page.as_uri()]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    m = re.search(r'<div id="compare-check">RUNS (\d+) METRICS (\d+) COLS (\d+)</div>', p.stdout)
    assert m, p.stdout[-500:]
    # 2 runs; one row per metric; metric, unit, A, B, Δ B − A
    assert (int(m[1]), int(m[2]), int(m[3])) == (2, len(COMPARE_METRICS), 5)
    assert "Δ B − A" in p.stdout
